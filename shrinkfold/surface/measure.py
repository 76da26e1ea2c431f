"""The paper's per-patch rule (Sec. 4, Fig. 16), measured the way CONTRACT defines phi.

For one patch, segments through its centre in :data:`N_DIRECTIONS` directions are sampled on the
target (points along the segment from boundary to boundary, the centre among them). Each segment
is read like a caliper reads a coupon: ``chord`` = distance between its two ends on the target,
``depth`` = largest distance of the sampled curve from that chord, signed by the side of the
centre of curvature (positive = ``up``, the centre on the film's +z side). A segment is ``L`` long
on the cut film (the coupon's width: a patch is read as the calibration coupon laid on it), so the
target sees ``R L`` of it after the shrink.

* The signed bend 1/radius of every direction is fitted by Euler's form
  ``k(t) = a + b cos 2t + c sin 2t``; its principal directions give the folding axis (the
  direction of least bending, "minimum curvature variation") and the fold direction across it.
* phi (caliper) = (depth + thickness) / chord across the axis; thickness = film + resin when the
  calibration gives the patch a pattern (phi above the uncoated reading), else the film alone.
* flat when that phi is below :data:`~shrinkfold.rules.FLAT_PHI`; a second axis when the caliper
  reading along the axis (film thickness included) also reaches FLAT_PHI on the same side; then
  phi is re-read on the two diagonals of the coupon (length ``L sqrt 2``, CONTRACT).
* opposite sides (negative Gaussian curvature, a saddle): the dominant one-axis code, and the
  depth of the ignored direction is reported as the patch's expected error.
* A nearly umbilic dual-axis patch (anisotropy below :data:`UMBILIC_RATIO`) has no preferred axis:
  its cross is aligned with the grid (axis 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from shrinkfold.rules import FLAT_PHI

#: Directions sampled per patch (every 180 / N degrees).
N_DIRECTIONS: Final = 12
#: Sample points per segment (odd, so the centre is one of them).
N_SAMPLES: Final = 41
#: A direction is used when at least this fraction of its segment lies on the surface.
MIN_INSIDE_FRACTION: Final = 0.4
#: |b, c| / |a| below this: the patch bends the same in every direction (umbilic).
UMBILIC_RATIO: Final = 0.15


def stretch_matrix(stretch: tuple[float, float] | None) -> NDArray[np.float64]:
    """(2, 2) I + (f - 1) a a^T: lengths along the unit axis a (``stretch`` = (f, axis degrees
    from +x)) times f, across it unchanged; the identity for None."""
    if stretch is None:
        return np.eye(2)
    factor, axis_deg = stretch
    a = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg))])
    return np.eye(2) + (factor - 1.0) * np.outer(a, a)


class Sampler:
    """Points of the target at positions of the cut film.

    A cut-film point p maps to the flat image at target size q = c + R (p - c), which lies in one
    triangle of the flattened mesh; its barycentric coordinates there give the target point.
    With a ``stretch`` (f, axis) the cut is also f times longer along the axis: q = c + R (I +
    (1 / f - 1) a a^T) (p - c), a the axis's unit vector.

    Args:
        uv: (n, 2) float64 flat image of the target vertices (mm, target size, aligned).
        vertices: (n, 3) float64 target vertices (mm).
        faces: (m, 3) int64.
        normals: (n, 3) float64 unit vertex normals (the film's +z side).
        center: (2,) float64 the fixed point c of the shrink compensation (mm).
        shrink_ratio: R.
        stretch: (f, axis_deg) or None: the cut's extra stretch along a direction of the cut.
    """

    def __init__(
        self,
        uv: NDArray[np.float64],
        vertices: NDArray[np.float64],
        faces: NDArray[np.int64],
        normals: NDArray[np.float64],
        center: NDArray[np.float64],
        shrink_ratio: float,
        stretch: tuple[float, float] | None = None,
    ) -> None:
        from scipy.spatial import cKDTree

        self.uv, self.vertices, self.faces, self.normals = uv, vertices, faces, normals
        self.center, self.R = np.asarray(center, dtype=np.float64), float(shrink_ratio)
        #: (2, 2) cut offsets -> flat offsets at target size
        self.to_flat_matrix = self.R * np.linalg.inv(stretch_matrix(stretch))
        tri = uv[faces]
        self._a = tri[:, 0]
        self._m = np.linalg.inv(np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], -1))
        self._tree = cKDTree(tri.mean(axis=1))
        self._k = min(16, len(faces))

    def to_flat(self, cut: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k, 2) cut-film points -> (k, 2) flat image at target size."""
        return self.center + (cut - self.center) @ self.to_flat_matrix.T

    def sample(
        self, cut: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """(k, 2) cut-film points -> (k, 3) target points, (k, 3) normals, (k,) inside mask."""
        q = self.to_flat(np.atleast_2d(cut))
        _, cand = self._tree.query(q, k=self._k)
        cand = cand.reshape(len(q), -1)
        lam = np.einsum("kcij,kcj->kci", self._m[cand], q[:, None, :] - self._a[cand])
        bary = np.concatenate([1.0 - lam.sum(-1, keepdims=True), lam], axis=-1)
        score = bary.min(axis=-1)
        best = np.argmax(score, axis=1)
        rows = np.arange(len(q))
        inside = score[rows, best] >= -1e-9
        f = self.faces[cand[rows, best]]
        w = np.clip(bary[rows, best], 0.0, 1.0)
        w /= w.sum(axis=1, keepdims=True)
        pts = (self.vertices[f] * w[:, :, None]).sum(axis=1)
        nrm = (self.normals[f] * w[:, :, None]).sum(axis=1)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        return pts, nrm, inside


@dataclass(frozen=True)
class Reading:
    """A caliper reading of one segment on the target (mm).

    Attributes:
        depth: signed depth of the curve from its chord, + = ``up``, without thickness.
        chord: distance between the segment's ends on the target.
    """

    depth: float
    chord: float

    @property
    def bend(self) -> float:
        """Signed 1/radius (1/mm) of the circle through the ends and the deepest point."""
        s, c = self.depth, self.chord
        return 2.0 * s / (s * s + c * c / 4.0)


def read_segment(
    sampler: Sampler, center: NDArray[np.float64], theta: float, length: float
) -> Reading | None:
    """Caliper reading of a cut-film segment of ``length`` mm through ``center`` at ``theta``
    (radians from +x). A segment that leaves the surface is read over its part on the surface
    (the run containing the centre) and extended to ``length`` along the circle it follows.
    None when less than :data:`MIN_INSIDE_FRACTION` of it lies on the surface."""
    t = np.linspace(-length / 2, length / 2, N_SAMPLES)
    d = np.array([math.cos(theta), math.sin(theta)])
    pts, nrm, inside = sampler.sample(center + t[:, None] * d)
    mid = N_SAMPLES // 2
    if not inside[mid]:
        return None
    lo = mid
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    hi = mid
    while hi < N_SAMPLES - 1 and inside[hi + 1]:
        hi += 1
    if (hi - lo) / (N_SAMPLES - 1) < MIN_INSIDE_FRACTION:
        return None
    run = pts[lo : hi + 1]
    a, b = run[0], run[-1]
    chord = float(np.linalg.norm(b - a))
    e = (b - a) / chord
    rel = run - a
    dev = rel - (rel @ e)[:, None] * e
    k = int(np.argmax(np.linalg.norm(dev, axis=1)))
    depth = float(np.linalg.norm(dev[k]))
    up = float(dev[k] @ nrm[mid]) < 0.0  # curve below its chord on the +z side: cup opens +z
    depth = depth if up else -depth
    if lo == 0 and hi == N_SAMPLES - 1:
        return Reading(depth, chord)
    # extend along the circle to the full length (arc on the target scales with the cut length)
    arc = float(np.linalg.norm(np.diff(run, axis=0), axis=1).sum()) * (N_SAMPLES - 1) / (hi - lo)
    bend = Reading(depth, chord).bend
    if abs(bend) < 1e-9:
        return Reading(0.0, arc)
    radius = 1.0 / abs(bend)
    half = min(arc / (2.0 * radius), math.pi * 0.999)
    full_depth = radius * (1.0 - math.cos(half))
    return Reading(math.copysign(full_depth, bend), 2.0 * radius * math.sin(half))


PatchKind = Literal["flat", "one_axis", "dual_axis"]


@dataclass(frozen=True)
class PatchReading:
    """The code of one patch and what it was read from.

    Attributes:
        type, axis_deg, phi, orientation: the code (CONTRACT ranges).
        bends: (k1, k2) principal signed bends (1/mm, + = up), k1 along the fold direction.
        fold_deg: direction of the fold (across the axis), degrees in [0, 180).
        saddle_error_mm: for a saddle, the depth of the direction the one-axis code ignores.
        directions: how many of the sampled directions were on the surface.
    """

    type: PatchKind
    axis_deg: float
    phi: float
    orientation: Literal["up", "down", "flat"]
    bends: tuple[float, float]
    fold_deg: float
    saddle_error_mm: float | None
    directions: int


def caliper_phi(reading: Reading, film_mm: float, resin_mm: float, uncoated_phi: float) -> float:
    """CONTRACT phi of a reading: thickness = film + resin when that phi is above the uncoated
    coupon's ``uncoated_phi`` (the calibration then gives a pattern), else the film alone."""
    coated = (abs(reading.depth) + film_mm + resin_mm) / reading.chord
    return coated if coated > uncoated_phi else (abs(reading.depth) + film_mm) / reading.chord


def read_patch(
    sampler: Sampler,
    center: NDArray[np.float64],
    patch_size_mm: float,
    film_mm: float,
    resin_mm: float,
    uncoated_phi: dict[str, float],
) -> PatchReading | None:
    """Apply the rule to the patch centred at ``center`` (cut film, mm). None when fewer than 3
    directions lie on the surface (a sliver at the outline)."""
    L = patch_size_mm
    thetas, readings = [], []
    for i in range(N_DIRECTIONS):
        theta = math.pi * i / N_DIRECTIONS
        r = read_segment(sampler, center, theta, L)
        if r is not None:
            thetas.append(theta)
            readings.append(r)
    if len(readings) < 3:
        return None
    th = np.asarray(thetas)
    k = np.array([r.bend for r in readings])
    A = np.c_[np.ones_like(th), np.cos(2 * th), np.sin(2 * th)]
    (a0, b, c), *_ = np.linalg.lstsq(A, k, rcond=None)
    amp = math.hypot(b, c)
    t_max = 0.5 * math.atan2(c, b)  # direction of the algebraically largest bend a0 + amp
    k_max, k_min = a0 + amp, a0 - amp
    if abs(k_max) >= abs(k_min):
        fold, k_fold, k_axis = t_max, k_max, k_min
    else:
        fold, k_fold, k_axis = t_max + math.pi / 2, k_min, k_max
    axis = fold + math.pi / 2
    r_fold = read_segment(sampler, center, fold, L) or _nearest(thetas, readings, fold)
    r_axis = read_segment(sampler, center, axis, L) or _nearest(thetas, readings, axis)
    fold_deg = math.degrees(fold) % 180.0
    bends = (float(k_fold), float(k_axis))
    phi_one = caliper_phi(r_fold, film_mm, resin_mm, uncoated_phi["one_axis"])
    if phi_one < FLAT_PHI:
        return PatchReading("flat", 0.0, 0.0, "flat", bends, fold_deg, None, len(readings))
    up = r_fold.depth > 0
    orientation: Literal["up", "down"] = "up" if up else "down"
    along = (abs(r_axis.depth) + film_mm) / r_axis.chord
    same_side = (r_axis.depth > 0) == up
    if along >= FLAT_PHI and same_side:
        umbilic = amp < UMBILIC_RATIO * abs(a0)
        first = 0.0 if umbilic else axis
        diag = [
            read_segment(sampler, center, first + s * math.pi / 4, L * math.sqrt(2.0))
            for s in (-1, 1)
        ]
        got = [r for r in diag if r is not None]
        if got:
            mean = Reading(
                float(np.mean([abs(r.depth) for r in got])), float(np.mean([r.chord for r in got]))
            )
            phi_dual = caliper_phi(mean, film_mm, resin_mm, uncoated_phi["dual_axis"])
            if phi_dual >= FLAT_PHI:
                return PatchReading(
                    "dual_axis",
                    math.degrees(first) % 90.0,
                    phi_dual,
                    orientation,
                    bends,
                    fold_deg,
                    None,
                    len(readings),
                )
    saddle = abs(r_axis.depth) if (along >= FLAT_PHI and not same_side) else None
    return PatchReading(
        "one_axis",
        math.degrees(axis) % 180.0,
        phi_one,
        orientation,
        bends,
        fold_deg,
        saddle,
        len(readings),
    )


def _nearest(thetas: list[float], readings: list[Reading], theta: float) -> Reading:
    """The sampled reading whose direction is closest to ``theta`` (mod pi)."""
    diff = [abs(math.remainder(t - theta, math.pi)) for t in thetas]
    return readings[int(np.argmin(diff))]
