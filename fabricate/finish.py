"""Finishing the exact union: simplification within tolerance, placement on the bed."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np

from .errors import GeometryError


def simplify(solid: m3d.Manifold, tolerance: float) -> m3d.Manifold:
    """Collapse edges while every surface point moves by less than ``tolerance`` mm.

    manifold3d's own simplification keeps the solid manifold and its original
    IDs (so triangle colours survive); pymeshlab's quadric edge collapse was
    measured to introduce self-intersections on these unions (DESIGN.md).
    """
    return solid.simplify(tolerance)


def place(solid: m3d.Manifold, build_volume: tuple[float, float, float]) -> m3d.Manifold:
    """Translate ``solid`` to stand on z = 0, centred on the bed (x, y in [0, size])."""
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    lo, hi = box[:3], box[3:]
    centre = (lo + hi) / 2.0
    shift = (build_volume[0] / 2.0 - centre[0], build_volume[1] / 2.0 - centre[1], -lo[2])
    return solid.translate(shift)


def check_fits(size: np.ndarray, build_volume: tuple[float, float, float], printer: str) -> None:
    """Raise :class:`GeometryError` when a model of ``size`` (3,) mm exceeds the build volume."""
    bv = np.asarray(build_volume, dtype=np.float64)
    if np.any(size > bv):
        largest = float(max(size))
        fit = largest * float(min(bv / np.maximum(size, 1e-12)))
        raise GeometryError(
            f"the model is {size[0]:.1f} × {size[1]:.1f} × {size[2]:.1f} mm, larger than the "
            f"{printer} build volume {bv[0]:g} × {bv[1]:g} × {bv[2]:g} mm; make it smaller "
            f"(a largest dimension of at most {fit:.1f} mm fits, e.g. a smaller turtle.step)")
