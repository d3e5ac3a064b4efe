"""Finishing the exact union: islands, orientation, base and placement on the bed."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np

from . import union
from .analysis import steep
from .errors import GeometryError, TooLarge
from .mesh import areas_normals

BASES = ("none", "flat", "plinth", "auto")
ISLANDS = ("error", "drop")


def place(solid: m3d.Manifold, build_volume: tuple[float, float, float]) -> m3d.Manifold:
    """Translate ``solid`` to stand on z = 0, centred on the bed (x, y in [0, size])."""
    return solid.translate(placement(solid, build_volume))


def placement(solid: m3d.Manifold, build_volume: tuple[float, float, float]) -> tuple:
    """The translation :func:`place` applies."""
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    return bed_shift(box[:3], box[3:], build_volume)


def bed_shift(lo: np.ndarray, hi: np.ndarray, build_volume: tuple[float, float, float]) -> tuple:
    """The translation that stands a box (lo, hi) (3,) each on z = 0, centred on the bed."""
    centre = (lo + hi) / 2.0
    return (float(build_volume[0] / 2.0 - centre[0]), float(build_volume[1] / 2.0 - centre[1]),
            float(-lo[2]))


def check_fits(size: np.ndarray, build_volume: tuple[float, float, float], printer: str) -> None:
    """Raise :class:`TooLarge` when a model of ``size`` (3,) mm exceeds the build volume."""
    bv = np.asarray(build_volume, dtype=np.float64)
    if np.any(size > bv):
        largest = float(max(size))
        fit = largest * float(min(bv / np.maximum(size, 1e-12)))
        raise TooLarge(
            f"the model is {size[0]:.1f} × {size[1]:.1f} × {size[2]:.1f} mm, larger than the "
            f"{printer} build volume {bv[0]:g} × {bv[1]:g} × {bv[2]:g} mm; make it smaller "
            f"(a largest dimension of at most {fit:.1f} mm fits, e.g. a smaller turtle.step, "
            "or build with --fit)", np.array(size, dtype=np.float64))


def fill_voids(solid: m3d.Manifold) -> m3d.Manifold:
    """``solid`` with its closed cavities filled: shells that face inward (negative
    volume), where parts enclose a pocket of air (a flat plant on a plinth: leaves
    over capsules on the disc, pockets up to 0.9 mm³). Sealed inside, a cavity can
    neither be seen nor cleaned (resin stays in it), and it is a body of its own to
    the checks."""
    whole = union.bodies(solid)[1]
    return solid if whole is None else whole


def islands(solid: m3d.Manifold, mode: str) -> tuple[m3d.Manifold, int, float]:
    """Keep one body: error on floating pieces, or (``drop``) keep the largest.
    Closed cavities are filled first (:func:`fill_voids`): they are not pieces.

    Returns (solid, pieces dropped, their volume in mm³).
    """
    parts, filled = union.bodies(solid)
    if filled is not None:
        solid = filled
    if len(parts) <= 1:
        return solid, 0, 0.0
    vols = [p.volume() for p in parts]
    order = sorted(range(len(parts)), key=lambda i: -vols[i])
    rest = float(sum(vols[i] for i in order[1:]))
    if mode != "drop":
        raise GeometryError(
            f"the figure falls apart into {len(parts)} separate pieces (the largest "
            f"{vols[order[0]]:.1f} mm³, the other {len(parts) - 1} together {rest:.2f} mm³): "
            "connect them (f moves and % cuts leave gaps), or set [print] islands = \"drop\" "
            "to print only the largest")
    return parts[order[0]], len(parts) - 1, rest


# The six ways a model can lie: rotations (degrees about x, y) bringing each axis down.
ORIENTATIONS = ((0, 0), (180, 0), (90, 0), (-90, 0), (0, 90), (0, -90))
# ... of which a later one is taken only where it overhangs by this much less (mm²):
# the two sides of a model symmetric about its plane differ by the capsules' facets
# alone (the flower at n = 2: 0.0045 mm² against 0), and a build that changed only
# its facets' rolls turned such a model over.
ORIENT_TIE_MM2 = 0.5


def orient(solid: m3d.Manifold, max_overhang: float, near_bed: float,
           build_volume: tuple[float, float, float] | None = None
           ) -> tuple[m3d.Manifold, tuple[int, int]]:
    """Of the six axis-aligned orientations, the one with the least overhanging area
    (counted as analysis.overhang counts it: faces within ``near_bed`` of the bed rest on
    it), the first of those within ORIENT_TIE_MM2 of the least; only among those in
    which the model fits ``build_volume`` (mm), where it fits in any."""
    mm = solid.to_mesh64()
    v = np.asarray(mm.vert_properties)[:, :3]
    t = v[np.asarray(mm.tri_verts).reshape(-1, 3)]
    area, unit = areas_normals(t)
    centre = t.mean(axis=1)
    over, fits = [], []
    for rx, ry in ORIENTATIONS:
        r = rotation_matrix(rx, ry)
        z = centre @ r.T[:, 2]
        down = steep(unit @ r.T[:, 2], z - z.min(), max_overhang, near_bed)
        over.append(float(area[down].sum()))
        # the turns are quarter turns: the box turns with the model
        size = np.abs(r) @ (v.max(axis=0) - v.min(axis=0)) if len(v) else np.zeros(3)
        fits.append(build_volume is None or bool(np.all(size <= np.asarray(build_volume))))
    allowed = [k for k in range(len(ORIENTATIONS)) if fits[k]] or list(range(len(ORIENTATIONS)))
    least = min(over[k] for k in allowed)
    best = ORIENTATIONS[next(k for k in allowed if over[k] <= least + ORIENT_TIE_MM2)]
    return (solid.rotate((float(best[0]), float(best[1]), 0.0)) if best != (0, 0) else solid), best


def rotation_matrix(rx: float, ry: float) -> np.ndarray:
    """The matrix of manifold3d's rotate((rx, ry, 0)): about x first, then y."""
    a, b = np.radians(rx), np.radians(ry)
    mx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    my = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    return my @ mx


# A model no higher than this share of its width lies flat (and gets a flat base).
FLAT_HEIGHT = 0.25


def lies_flat(size: np.ndarray) -> bool:
    """Whether a model of ``size`` (3,) mm lies flat: ``auto`` gives it a flat base."""
    return bool(size[2] <= FLAT_HEIGHT * max(size[0], size[1]))


def choose_base(solid: m3d.Manifold, base: str, cut: float) -> str:
    """Resolve ``auto``: flat for flat-lying models or ones that stand firmly once cut, else plinth."""
    if base != "auto":
        return base
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    size = box[3:] - box[:3]
    if lies_flat(size):
        return "flat"
    cut_face = solid.slice(box[2] + cut).area()
    footprint = size[0] * size[1]
    return "flat" if cut_face >= 0.05 * footprint else "plinth"


def apply_base(solid: m3d.Manifold, base: str, cut: float, plinth_height: float,
               overlap: float, build_volume: tuple[float, float, float]
               ) -> tuple[m3d.Manifold, list[tuple]]:
    """Give the model something to stand on; the result's lowest point is at z = 0.

    ``flat`` cuts it with the plane ``cut`` mm above its lowest point; ``plinth``
    sinks its lowest ``overlap`` mm into a disc ``plinth_height`` mm thick under its
    lowest region, a third of its width across (at least 16 mm, at most the bed),
    centred on its points near the bottom within half the disc's radius of the lowest:
    centred on all of them, the disc of a figure with low tips at both ends (two
    copies standing) lay between the tips and held nothing.
    Returns the solid and the operations done, for :func:`replay`.
    """
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    ops: list[tuple] = []
    if base == "flat":
        ops.append(("trim", float(box[2] + cut)))
    elif base == "plinth":
        size = box[3:] - box[:3]
        mm = solid.to_mesh64()
        v = np.asarray(mm.vert_properties)[:, :3]
        radius = min(max(8.0, max(size[0], size[1]) / 6.0), min(build_volume[:2]) / 2.0 - 1.0)
        low = v[v[:, 2] <= box[2] + max(overlap, 1.0)]
        # the mean of points within r of the lowest lies within r of it: well inside
        # the disc's polygon at half its radius
        lowest = v[int(np.argmin(v[:, 2])), :2]
        low = low[np.hypot(low[:, 0] - lowest[0], low[:, 1] - lowest[1]) <= radius / 2.0]
        cx, cy = low[:, 0].mean(), low[:, 1].mean()
        disc = m3d.Manifold.cylinder(plinth_height, radius, radius, 96).translate(
            (float(cx), float(cy), 0.0))
        ops += [("translate", (0.0, 0.0, plinth_height - overlap - float(box[2]))),
                ("add", disc)]
    solid = replay(solid, ops)
    if base == "plinth":  # the disc can close pockets under the figure
        solid = fill_voids(solid)
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    ops.append(("translate", (0.0, 0.0, -float(box[2]))))
    return solid.translate(ops[-1][1]), ops


def motion(ops: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3) and t (3,), p -> R p + t: where recorded finishing operations move a
    point (trimming and adding a plinth move none)."""
    r, t = np.eye(3), np.zeros(3)
    for op, arg in ops:
        if op == "rotate":
            m = rotation_matrix(arg[0], arg[1])
            r, t = m @ r, m @ t
        elif op == "translate":
            t = t + np.asarray(arg, dtype=np.float64)
    return r, t


def replay(solid: m3d.Manifold, ops: list[tuple]) -> m3d.Manifold:
    """Apply recorded finishing operations to ``solid`` in the same order."""
    for op, arg in ops:
        if op == "rotate":
            solid = solid.rotate(arg)
        elif op == "translate":
            solid = solid.translate(arg)
        elif op == "trim":
            solid = solid.trim_by_plane((0.0, 0.0, 1.0), arg)
        elif op == "add":
            solid = m3d.Manifold.batch_boolean([solid, arg], m3d.OpType.Add)
    return solid
