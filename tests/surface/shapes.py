"""Tiny analytic targets for the surface tests (mm)."""

from __future__ import annotations

import math

import numpy as np

from shrinkfold.surface.analytic import HeightField, ParametricSurface, disk, rectangle
from shrinkfold.surface.mesh import TriSurface


def cylinder(
    radius: float = 12.0, axis_deg: float = 30.0, length: float = 40.0, width: float = 30.0
) -> TriSurface:
    """A cylinder strip opening toward +z (centre of curvature above: ``up``), its axis at
    ``axis_deg`` in the xy-plane; ``width`` is the arc length across."""
    a = math.radians(axis_deg)
    ax, bx = np.array([math.cos(a), math.sin(a), 0.0]), np.array([-math.sin(a), math.cos(a), 0.0])
    half = width / (2 * radius)

    def f(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = (
            u[:, None] * ax
            + (radius * np.sin(v))[:, None] * bx
            + (radius * (1 - np.cos(v)))[:, None] * np.array([0.0, 0.0, 1.0])
        )
        return p[:, 0], p[:, 1], p[:, 2]

    return ParametricSurface(f, (-length / 2, length / 2), (-half, half), 51, 41).triangulate(
        "cylinder"
    )


def cap(radius: float = 20.73, rim: float = 13.5) -> TriSurface:
    """A spherical cap (the bowl), cup opening toward +z."""
    return HeightField(
        lambda x, y: radius - np.sqrt(radius**2 - x**2 - y**2), disk(rim)
    ).triangulate("cap")


def plane(width: float = 30.0, height: float = 20.0) -> TriSurface:
    return HeightField(lambda x, y: 0.1 * x + 0.05 * y, rectangle(width, height)).triangulate(
        "plane"
    )


def saddle(radius: float = 25.0, rim: float = 14.0) -> TriSurface:
    """z = (x^2 - y^2) / (2 radius): principal bends +-1/radius at the centre."""
    return HeightField(lambda x, y: (x**2 - y**2) / (2 * radius), disk(rim)).triangulate("saddle")


def caliper_one_axis(radius: float, cut_mm: float, R: float, thickness: float) -> float:
    """CONTRACT phi of a cut_mm coupon folded to ``radius`` across its axis."""
    alpha = R * cut_mm / (2 * radius)
    chord = 2 * radius * math.sin(alpha)
    depth = radius * (1 - math.cos(alpha))
    return (depth + thickness) / chord


def write_stl(path, surface: TriSurface) -> None:  # type: ignore[no-untyped-def]
    import trimesh

    trimesh.Trimesh(surface.vertices, surface.faces, process=False).export(str(path))
