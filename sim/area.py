"""The in-plane area term's projection and its Hessian factors (see sim/model.py AreaTerm).

Per element E_a = w_a |F - P(F)|^2, F = X^T Q the in-plane deformation gradient (3 x 2) of the
centred corners X (8 x 3), P(F) the nearest 3 x 2 matrix of the target area ratio. On the
constraint set the Hessian of a squared distance is 2 n n^T, n its unit normal, so the term is
stiff only in the direction that changes the area: L's w_a Q Q^T (the projection frozen) is as
stiff in the five other directions too, rotations included, which makes a bending film as slow
under L^-1 as the frozen rotations of shape matching do. The Newton-type preconditioners subtract
those five directions, as they subtract the twists of shape matching.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Newton iterations of the area projection at most; its step tolerance (in lambda).
AREA_ITERATIONS = 20
AREA_STEP_TOL = 1e-13


def area_projection(F: Array, target: Array) -> tuple[Array, Array]:
    """The nearest 3 x 2 matrices of area ratio ``target`` to F, and the squared distances.

    F (k, 3, 2) = U diag(s1, s2) V^T is moved to U diag(s1', s2') V^T with s1' s2' = target,
    the nearest such point: s1' = (s1 + l s2) / (1 - l^2), s2' = (s2 + l s1) / (1 - l^2) for
    the Lagrange multiplier l, the root of p (1 + l^2) + q l = target (1 - l^2)^2 with
    p = s1 s2, q = s1^2 + s2^2. Then P = F M with M = a I + b F^T F (a 2 x 2 function of
    F^T F), a = (1 + l q / p) / (1 - l^2), b = -l / (p (1 - l^2)): no SVD, and no division by
    s1 - s2 (isotropically shrunk elements have s1 = s2).

    Returns:
        P (k, 3, 2) and |F - P|^2 (k,).
    """
    f0, f1 = F[:, :, 0].T, F[:, :, 1].T  # (3, k) each: the columns, as rows for speed
    c00 = np.einsum("ik,ik->k", f0, f0)
    c01 = np.einsum("ik,ik->k", f0, f1)
    c11 = np.einsum("ik,ik->k", f1, f1)
    q = c00 + c11
    p = np.sqrt(np.maximum(c00 * c11 - c01 * c01, 0.0))
    p = np.maximum(p, 1e-12 * q + 1e-300)
    lam = np.zeros_like(q)
    for _ in range(AREA_ITERATIONS):
        one = 1.0 - lam * lam
        f = p * (1.0 + lam * lam) + lam * q - target * one * one
        df = 2.0 * p * lam + q + 4.0 * target * lam * one
        # Newton, but at most halfway to +-1 (where s' blows up) per step
        new = np.clip(lam - f / df, 0.5 * (lam - 1.0), 0.5 * (lam + 1.0))
        moved = np.abs(new - lam).max()
        lam = new
        if moved < AREA_STEP_TOL:
            break
    one = 1.0 - lam * lam
    a = (1.0 + lam * q / p) / one
    b = -lam / (p * one)
    # P = F (a I + b C), column by column
    P = np.empty_like(F)
    P[:, :, 0] = (f0 * (a + b * c00) + f1 * (b * c01)).T
    P[:, :, 1] = (f0 * (b * c01) + f1 * (a + b * c11)).T
    D = (F - P).reshape(len(F), 6)
    return P, np.einsum("mj,mj->m", D, D)


def _unit_normals(x: Array, inplane: Array, targets: Array) -> Array:
    """(k, 6) the constraint set's unit normal at each element's projection P, F's entries
    column by column: the gradient of the area |p0 x p1|, [p1 x m, m x p0], m = P's plane's
    unit normal."""
    F = np.matmul(x.transpose(0, 2, 1), inplane)
    P, _ = area_projection(F, targets)
    p0, p1 = P[:, :, 0], P[:, :, 1]
    m = np.cross(p0, p1)
    m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
    n = np.concatenate([np.cross(p1, m), np.cross(m, p0)], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.asarray(n)


def _to_corners(inplane: Array, directions: Array) -> Array:
    """(k, 24, d) corner-space vectors Q U^T of F-space directions U (k, 6, d)."""
    k, _, d = directions.shape
    T = directions.reshape(k, 2, 3, d)  # (k, column j, row i, direction)
    return np.asarray(np.einsum("kaj,kjid->kaid", inplane, T).reshape(k, 24, d))


def area_normal_factors(x: Array, inplane: Array, weights: Array, targets: Array) -> Array:
    """(k, 24, 1) sqrt(w_a) g, g = Q n^T: the area term's Hessian / 2 on its constraint set is
    w_a g g^T. Arguments as :func:`area_tangent_factors`."""
    n = _unit_normals(x, inplane, targets)
    return np.asarray(_to_corners(inplane, n[:, :, None]) * np.sqrt(weights)[:, None, None])


def area_tangent_factors(x: Array, inplane: Array, weights: Array, targets: Array) -> Array:
    """(k, 24, 5) B with B B^T = w_a (Q Q^T (x) I_3 - g g^T): L's area block minus its normal part.

    Args:
        x: (k, 8, 3) centred corners, mm. inplane: (k, 8, 2) Q. weights: (k,) w_a.
        targets: (k,) target area ratios.

    The five tangent directions are the rest of a Householder basis that starts with the unit
    normal n (:func:`area_normal_factors`).
    """
    n = _unit_normals(x, inplane, targets)
    # Householder H = I - 2 v v^T / v^T v maps e_0 to n (v = e_0 - n, or e_0 + n when n ~ e_0
    # and H maps e_0 to -n): its columns 1..5 span n's complement
    sign = np.where(n[:, 0] > 0, -1.0, 1.0)
    v = -sign[:, None] * n
    v[:, 0] += 1.0
    H = (
        np.eye(6)[None]
        - 2.0 * v[:, :, None] * v[:, None, :] / np.einsum("ki,ki->k", v, v)[:, None, None]
    )
    return np.asarray(_to_corners(inplane, H[:, :, 1:]) * np.sqrt(weights)[:, None, None])


#: Step of the central differences of the projection in F-space (F's entries are about 1).
PROJECTION_STEP = 1e-6


def area_exact_factors(x: Array, inplane: Array, weights: Array, targets: Array) -> Array:
    """(k, 24, 6) B with B B^T = w_a Q J_P Q^T-ish: L's area block less the exact Hessian / 2.

    Off the constraint set the Hessian of w_a dist^2 is 2 w_a (I - J_P), J_P the projection's
    Jacobian, whose tangent eigenvalues are 1 +- (distance x curvature) rather than 1. The
    sensitivities need that (the normal-only Hessian put them 8 % off on a coupon at
    nu = 0.45), so J_P is taken by central differences of :func:`area_projection` in the six
    entries of F (vectorised over the elements), symmetrised, and factored by its eigenvectors
    (eigenvalues clamped at 0; J_P of a projection has none below). Arguments as
    :func:`area_tangent_factors`.
    """
    k = len(x)
    F = np.matmul(x.transpose(0, 2, 1), inplane)
    J = np.empty((k, 6, 6))
    for e in range(6):
        i, j = e % 3, e // 3  # entry e of the column-by-column ordering
        step = np.zeros((3, 2))
        step[i, j] = PROJECTION_STEP
        up, _ = area_projection(F + step, targets)
        down, _ = area_projection(F - step, targets)
        d = (up - down) / (2 * PROJECTION_STEP)
        J[:, :, e] = np.concatenate([d[:, :, 0], d[:, :, 1]], axis=1)
    J = 0.5 * (J + J.transpose(0, 2, 1))
    lam, V = np.linalg.eigh(J)
    directions = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]
    return np.asarray(_to_corners(inplane, directions) * np.sqrt(weights)[:, None, None])
