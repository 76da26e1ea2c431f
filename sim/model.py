"""The simulation Model: per-element target shapes and weights from the material parameters.

The paper's principle (Sec. 3.2, Fig. 8), refined: every film element wants to shrink in-plane by
the film's ratio at the current temperature, its bottom and top faces by slightly different ratios
(the film's side A/B difference, Fig. 6), and to thicken so its volume is kept; a resin element
wants to keep its printed shape (or shrink by the resin's own factor). Resin is its own, stiffer
layer: its weight is the resin/film stiffness ratio times its thickness share. Constrained faces
and the bending come out of the solve, not out of per-element rules.

Model is fixed topology + targets + weights; positions live in the solver's State.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from shrinkfold.sim.mesh import FILM, HexMesh


@dataclass(frozen=True)
class Material:
    """Material parameters of the film stack (dimensionless).

    Attributes:
        shrink_ratio: the film's in-plane length ratio after heating (R; mid-plane).
        side_difference: bottom-face ratio minus top-face ratio of the bare film (Fig. 6's
            side A/B difference; > 0 curls the bare film toward +z).
        resin_stiffness: resin/film stiffness ratio (shape-matching weight per volume).
        resin_shrink: the resin's own length ratio (1 = it keeps its length).
        thicken: the film keeps its volume as it shrinks (thickness x 1/R^2).
        poisson: Poisson's ratio of film and resin (0 = the paper's shape matching, which has
            no coupling between in-plane stretches; see :class:`AreaTerm`).
    """

    shrink_ratio: float = 0.9
    side_difference: float = 0.0
    resin_stiffness: float = 1.0
    resin_shrink: float = 1.0
    thicken: bool = True
    poisson: float = 0.0

    def at(self, progress: float) -> Material:
        """The material part-way through heating: every ratio moved ``progress`` of the way."""
        return replace(
            self,
            shrink_ratio=1 - progress * (1 - self.shrink_ratio),
            side_difference=progress * self.side_difference,
            resin_shrink=1 - progress * (1 - self.resin_shrink),
        )


@dataclass(frozen=True)
class AreaTerm:
    """The in-plane area term that gives the shape matching a Poisson's ratio.

    Shape matching |N V - T R^T|^2 is, for small strains, mu |eps|^2 with no lambda: stretching
    an element in x costs nothing in y, so Poisson's ratio is 0 and a wide bilayer bar curls
    exactly like a narrow one. The plane-stress energy of a Poisson's ratio nu adds
    (lambda* / 2) (tr eps_2D)^2, lambda* = 2 nu / (1 - nu) mu. Per element this is the
    projective term w_a |F - P(F)|^2 on the in-plane deformation gradient F = V^T Q (3 x 2,
    the least-squares affine fit of the corners, ``inplane`` = Q), P(F) the nearest 3 x 2
    matrix whose area ratio sigma_1 sigma_2 is the target's. It is in-plane on purpose: a
    volume term would be relaxed by the (soft, in shape matching) through-thickness stretch.

    Attributes:
        inplane: (m, 8, 2) Q, per element, 1/mm.
        weights: (m,) w_a = lambda*/mu x w x g_x (g_x = sum of the rest corners' x^2: the
            membrane stiffness of the shape matching is w g_x), mm^2 x the weight's unit.
        targets: (m,) the target area ratio (the film's in-plane ratio squared, or the
            resin's).
    """

    inplane: NDArray[np.float64]
    weights: NDArray[np.float64]
    targets: NDArray[np.float64]


@dataclass(frozen=True)
class Model:
    """Targets and weights over a mesh.

    Attributes:
        mesh: the hex mesh.
        targets: (m, 8, 3) float64 centred target shapes of the elements, mm.
        weights: (m,) float64 shape-matching weights.
        material: what produced them.
        area: the in-plane area term (None when Poisson's ratio is 0).
    """

    mesh: HexMesh
    targets: NDArray[np.float64]
    weights: NDArray[np.float64]
    material: Material
    area: AreaTerm | None = None


def element_rest(mesh: HexMesh) -> NDArray[np.float64]:
    """(m, 8, 3) rest corner positions of every element, mm."""
    return mesh.vertices[mesh.hexes]


def build_model(mesh: HexMesh, material: Material) -> Model:
    """Targets for every element of ``mesh`` under ``material``."""
    rest = element_rest(mesh)
    centre = rest.mean(axis=1, keepdims=True)
    local = rest - centre
    t = mesh.film_thickness_mm
    film = mesh.kind == FILM
    # in-plane ratio at each corner: linear through the film thickness (bottom to top face)
    zeta = np.clip(rest[:, :, 2] / t, 0.0, 1.0)
    r_bot = material.shrink_ratio + 0.5 * material.side_difference
    r_top = material.shrink_ratio - 0.5 * material.side_difference
    ratio = np.where(film[:, None], r_bot + (r_top - r_bot) * zeta, material.resin_shrink)
    target = local.copy()
    # scale x, y about the element centre by each corner's ratio (a trapezoid when they differ)
    target[:, :, :2] *= ratio[:, :, None]
    if material.thicken:
        mean_ratio = ratio.mean(axis=1)
        target[:, :, 2] *= np.where(film, 1.0 / mean_ratio**2, 1.0)[:, None]
    target -= target.mean(axis=1, keepdims=True)
    volume = np.prod(local.max(axis=1) - local.min(axis=1), axis=1)
    # a resin element covering part of its column resists in proportion (HexMesh.fill)
    weights = volume * np.where(film, 1.0, material.resin_stiffness * mesh.fills)
    area = None
    if material.poisson > 0:
        area = area_term(local, weights, ratio.mean(axis=1), material.poisson)
    return Model(mesh=mesh, targets=target, weights=weights, material=material, area=area)


def area_term(
    local: NDArray[np.float64],
    weights: NDArray[np.float64],
    ratio: NDArray[np.float64],
    poisson: float,
) -> AreaTerm:
    """The :class:`AreaTerm` of elements with centred rest corners ``local`` (m, 8, 3) mm,
    shape-matching ``weights`` (m,) and in-plane target ratios ``ratio`` (m,)."""
    if not 0 <= poisson < 0.5:
        raise ValueError(f"Poisson's ratio {poisson} is outside [0, 0.5)")
    gram = np.einsum("mai,maj->mij", local, local)
    inplane = np.einsum("mai,mij->maj", local, np.linalg.inv(gram)[:, :, :2])
    membrane = 0.5 * (gram[:, 0, 0] + gram[:, 1, 1])
    lam_over_mu = 2 * poisson / (1 - poisson)
    return AreaTerm(inplane, lam_over_mu * weights * membrane, ratio**2)
