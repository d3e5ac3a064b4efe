"""Capsules: one convex solid per segment (a cylinder with hemispherical ends).

Each capsule is the convex hull of two polygonal hemispheres built in the
segment's own frame, ``sides`` vertices around the axis. The ring of every
capsule is turned about its axis by its own ``roll`` angle: with one shared
orientation, parallel overlapping capsules have exactly coplanar facets, and
their union then carries float-precision slivers that fold over (measured:
hundreds of self-intersecting faces on the seed flower at n = 4).
"""

from __future__ import annotations

import math

import manifold3d as m3d
import numpy as np

from .segments import Polygons, Segments

MIN_SIDES = 8
# The most sides a capsule gets. A strand they cannot facet within the tolerance (a
# radius over about 6,600 tolerances: 33 mm at the finest, 0.005 mm) is refused by
# the build (pipeline.check_faceting) rather than faceted deeper than promised.
MAX_SIDES = 256


def sides_for(radius: np.ndarray, chord_error: float) -> np.ndarray:
    """Sides around the axis so no facet lies deeper than ``chord_error`` inside the round capsule.

    The deepest point of a cap facet (a quad spanning π/n in longitude and at
    most that in latitude) lies ``r (1 - cos²(π/n))`` inside the sphere, twice
    the sagitta of the ring alone.

    radius : (n,) float64 -> (n,) int64 in [MIN_SIDES, MAX_SIDES]
    """
    r = np.asarray(radius, dtype=np.float64)
    ratio = np.sqrt(np.clip(1.0 - chord_error / r, 0.0, 1.0))
    with np.errstate(divide="ignore"):
        n = np.ceil(np.pi / np.arccos(ratio))
    return np.clip(np.nan_to_num(n, posinf=MAX_SIDES), MIN_SIDES, MAX_SIDES).astype(np.int64)


def finest_tolerance(radius: float) -> float:
    """The finest tolerance (mm) MAX_SIDES sides keep a strand of ``radius`` mm within."""
    return float(facet_depth(np.array([radius]), np.array([MAX_SIDES]))[0])


def facet_depth(radius: np.ndarray, sides: np.ndarray) -> np.ndarray:
    """How deep (mm) the facets of capsules with ``sides`` sides cut into the round capsule.

    radius : (n,) float64, sides : (n,) int64 -> (n,) float64, ``r sin²(π/n)``.
    """
    return np.asarray(radius, dtype=np.float64) * np.sin(np.pi / np.asarray(sides)) ** 2


def triangle_count(sides: np.ndarray) -> np.ndarray:
    """(n,) int64 triangles of a capsule with ``sides`` sides (its hull has 2v - 4)."""
    s = np.asarray(sides, dtype=np.int64)
    return 2 * (2 * -(-s // 4) * s + 2) - 4


def _template(sides: int) -> np.ndarray:
    """(k, 3) unit hemisphere-pair directions in a local frame (u, v, w), w the axis.

    Rows carry a 4th column: 0 for the start hemisphere, 1 for the end one.
    """
    lat = max(1, math.ceil(sides / 4))
    theta = np.arange(sides) * (2 * np.pi / sides)
    rows = []
    for k in range(lat):
        phi = k * (np.pi / 2) / lat
        c, s = math.cos(phi), math.sin(phi)
        ring = np.column_stack([c * np.cos(theta), c * np.sin(theta)])
        rows.append(np.column_stack([ring, np.full(sides, -s), np.zeros(sides)]))
        rows.append(np.column_stack([ring, np.full(sides, s), np.ones(sides)]))
    rows.append(np.array([[0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 1.0, 1.0]]))
    return np.vstack(rows)


_TEMPLATES: dict[int, np.ndarray] = {}


def capsule_points(start: np.ndarray, end: np.ndarray, radius: float, sides: int,
                   roll: float) -> np.ndarray:
    """(k, 3) float64 vertices of one capsule; its convex hull is the capsule."""
    t = _TEMPLATES.get(sides)
    if t is None:
        t = _TEMPLATES[sides] = _template(sides)
    d = end - start
    length = float(np.linalg.norm(d))
    w = d / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    # The ring's frame depends on the line only, not on the drawing direction.
    if w[np.argmax(np.abs(w) > 1e-12)] < 0:
        w, start, end = -w, end, start
    u, v = _perpendiculars(w)
    c, s = math.cos(roll), math.sin(roll)
    u, v = c * u + s * v, c * v - s * u
    frame = np.vstack([u, v, w]) * radius
    pts = t[:, :3] @ frame
    pts += np.where(t[:, 3:] > 0.5, end, start)
    return pts


def _perpendiculars(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit u, v with (u, v, w) right-handed and orthonormal, for the unit vector ``w``."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, ref)
    u /= np.linalg.norm(u)
    return u, np.cross(w, u)


def capsules(seg: Segments, chord_error: float, roll: np.ndarray,
             sides: np.ndarray | None = None, tolerance: float = 0.0) -> list[m3d.Manifold]:
    """One manifold per segment, in order; each is an original (its own ID).

    roll : (n,) float64 angle of each capsule's ring about its axis, radians.
    sides : (n,) int64 sides of each capsule; by default from ``chord_error``.
    tolerance : manifold3d's tolerance of each capsule (mm; 0: its own, about 1e-12
        of its size). A boolean's result keeps its inputs' largest tolerance and
        simplifies the vertices it makes at it: a union of capsules at the grid step
        collapses the slivers it makes as it makes them (mesh.collapse_slivers).
    """
    if sides is None:
        sides = sides_for(seg.radius, chord_error)
    # as_original: manifold3d 4.0 gives every hull the same original ID (3.x gave each
    # its own), and the colours and the shared copies follow the IDs
    made = (m3d.Manifold.hull_points(capsule_points(a, b, float(r), int(k), float(q)))
            .as_original()
            for a, b, r, k, q in zip(seg.start, seg.end, seg.radius, sides, roll))
    return [p.set_tolerance(tolerance) if tolerance > 0 else p for p in made]


def plates(poly: Polygons, thickness: float) -> tuple[list[m3d.Manifold], list[int]]:
    """Each polygon as one plate ``thickness`` mm thick, centred on the polygon's plane.

    The polygon (convex or not) is projected onto its best-fit plane (Newell's
    normal), filled with manifold3d's cross-section (even-odd: a self-crossing
    outline still gives a valid region), extruded, and moved into place.
    Polygons with no area give nothing.

    Returns the plates and, for each, the index of its polygon.
    """
    parts: list[m3d.Manifold] = []
    owner: list[int] = []
    for i, pts in enumerate(poly):
        c = pts.mean(axis=0)
        normal = np.cross(pts - c, np.roll(pts, -1, axis=0) - c).sum(axis=0)  # Newell
        norm = float(np.linalg.norm(normal))
        if norm <= 1e-12:
            continue
        w = normal / norm
        u, v = _perpendiculars(w)
        flat = np.column_stack([(pts - c) @ u, (pts - c) @ v])
        section = m3d.CrossSection([flat], m3d.FillRule.EvenOdd)
        if section.area() <= 1e-12:
            continue
        plate = section.extrude(thickness).translate((0.0, 0.0, -thickness / 2.0))
        # columns: images of the local x, y, z axes, then the translation
        frame = np.column_stack([u, v, w, c])
        plate = plate.transform(frame)
        if not plate.is_empty():
            parts.append(plate)
            owner.append(i)
    return parts, owner
