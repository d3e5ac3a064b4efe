"""Capsules: one convex solid per segment (a cylinder with hemispherical ends).

Each capsule is the convex hull of two polygonal hemispheres built in the
segment's own frame, ``sides`` vertices around the axis. The ring of every
capsule is turned about its axis by its own ``roll`` angle: with one shared
orientation, parallel overlapping capsules have exactly coplanar facets, and
their union then carries float-precision slivers that fold over (measured:
hundreds of self-intersecting faces on the seed flower at n = 4).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import manifold3d as m3d
import numpy as np

from .segments import Polygons, Segments

MIN_SIDES = 8
# The most sides a capsule gets. A strand they cannot facet within the tolerance (a
# radius over about 6,600 tolerances: 33 mm at the finest, 0.005 mm) is refused by
# the build (pipeline.check_faceting) rather than faceted deeper than promised.
MAX_SIDES = 256
# ... and the most rings of latitude in each hemisphere, the equator's included (a
# quarter of the sides, as sides_for counts on).
MAX_RINGS = -(-MAX_SIDES // 4)


def sides_for(radius: np.ndarray, chord_error: float) -> np.ndarray:
    """Sides around the axis so no facet lies deeper than ``chord_error`` inside the
    round capsule, with as many rings of latitude as sides allow (a quarter).

    The deepest point of such a cap facet (a quad spanning π/n in longitude and at
    most that in latitude) lies at most ``r (1 - cos²(π/n))`` inside the sphere,
    twice the sagitta of the ring alone.

    radius : (n,) float64 -> (n,) int64 in [MIN_SIDES, MAX_SIDES]
    """
    r = np.asarray(radius, dtype=np.float64)
    ratio = np.sqrt(np.clip(1.0 - chord_error / r, 0.0, 1.0))
    with np.errstate(divide="ignore"):
        n = np.ceil(np.pi / np.arccos(ratio))
    return np.clip(np.nan_to_num(n, posinf=MAX_SIDES), MIN_SIDES, MAX_SIDES).astype(np.int64)


def facets_for(radius: np.ndarray, chord_error: float) -> np.ndarray:
    """Sides (:func:`sides_for`) and the fewest rings of latitude per hemisphere that
    keep the caps' facets within ``chord_error`` of the round capsule (a quarter of
    the sides where none fewer do).

    The bound that sets the sides is loose for the caps: two rings on 9 sides keep a
    strand of radius 0.4 mm within 0.05 mm (0.0497 mm deep) with 72 triangles, not
    the 108 of three. Fewer sides with more rings, the fewest triangles there, made more
    triangles after the union (the seed tree at n = 5: 1-7 % more over six roll seeds).

    radius : (n,) float64 -> (n, 2) int64: sides and rings (see :func:`capsule_points`).
    """
    r = np.asarray(radius, dtype=np.float64)
    sides = sides_for(r, chord_error)
    most = -(-sides // 4)
    deep = _unit_depths()[sides] * r[:, None]  # (n, MAX_RINGS + 1)
    with np.errstate(invalid="ignore"):
        fine = deep <= chord_error  # nan (no such capsule) is not
    rings = np.where(fine.any(axis=1), np.argmax(fine, axis=1), most)
    return np.column_stack([sides, rings])


def finest_tolerance(radius: float) -> float:
    """The finest tolerance (mm) MAX_SIDES sides keep a strand of ``radius`` mm within."""
    return float(radius * _unit_depths()[MAX_SIDES, MAX_RINGS])


def facet_depth(radius: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """How deep (mm) the facets of capsules with ``facets`` cut into the round capsule:
    the round capsule of radius r minus that lies inside the polygonal one.

    radius : (n,) float64, facets : (n, 2) int64 (:func:`facets_for`) -> (n,) float64.
    """
    f = np.asarray(facets, dtype=np.int64).reshape(-1, 2)
    return np.asarray(radius, dtype=np.float64) * _unit_depths()[f[:, 0], f[:, 1]]


def triangle_count(facets: np.ndarray) -> np.ndarray:
    """(n,) int64 triangles of capsules with ``facets`` (n, 2): its hull has 2v - 4
    for v = 2 s k + 2 vertices."""
    f = np.asarray(facets, dtype=np.int64).reshape(-1, 2)
    return 2 * (2 * f[:, 1] * f[:, 0] + 2) - 4


@functools.cache
def _unit_depths() -> np.ndarray:
    """(MAX_SIDES + 1, MAX_RINGS + 1) float64: how deep the facets of the capsule of
    radius 1 with s sides and k rings (at [s, k]) cut into the round one; nan where
    there is no such capsule, or more rings than a quarter of the sides.

    Its facets are the rectangles of its body, ``cos(π/s)`` from the axis, and on each
    cap the trapezoids between neighbouring rings of latitude (the pole the last):
    each is planar, as its corners pair up across the plane through its middle
    meridian, so its distance from the end's centre is that of its chord in that
    plane, from (x_i, z_i) to (x_i+1, z_i+1), x = cos φ cos(π/s), z = sin φ.
    """
    out = np.full((MAX_SIDES + 1, MAX_RINGS + 1), np.nan)
    for k in range(1, MAX_RINGS + 1):
        first = max(MIN_SIDES, 4 * k - 3)  # the fewest sides a quarter of which is k
        half = np.pi / np.arange(first, MAX_SIDES + 1)  # (s,) half a side's angle
        phi = np.arange(k + 1) * (np.pi / 2 / k)  # the rings', then the pole's latitude
        x = np.cos(phi)[None, :] * np.cos(half)[:, None]
        x[:, -1] = 0.0
        z = np.broadcast_to(np.sin(phi), x.shape)
        chord = (x[:, :-1] * z[:, 1:] - x[:, 1:] * z[:, :-1]) / np.hypot(
            x[:, 1:] - x[:, :-1], z[:, 1:] - z[:, :-1])
        out[first:, k] = 1.0 - np.minimum(np.cos(half), chord.min(axis=1))
    return out


def _template(sides: int, rings: int) -> np.ndarray:
    """(k, 3) unit hemisphere-pair directions in a local frame (u, v, w), w the axis.

    Rows carry a 4th column: 0 for the start hemisphere, 1 for the end one.
    """
    theta = np.arange(sides) * (2 * np.pi / sides)
    rows = []
    for k in range(rings):
        phi = k * (np.pi / 2) / rings
        c, s = math.cos(phi), math.sin(phi)
        ring = np.column_stack([c * np.cos(theta), c * np.sin(theta)])
        rows.append(np.column_stack([ring, np.full(sides, -s), np.zeros(sides)]))
        rows.append(np.column_stack([ring, np.full(sides, s), np.ones(sides)]))
    rows.append(np.array([[0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 1.0, 1.0]]))
    return np.vstack(rows)


_TEMPLATES: dict[tuple[int, int], np.ndarray] = {}


def capsule_points(start: np.ndarray, end: np.ndarray, radius: float, sides: int,
                   rings: int, roll: float) -> np.ndarray:
    """(k, 3) float64 vertices of one capsule; its convex hull is the capsule: ``sides``
    points around the axis on each of ``rings`` rings of latitude per hemisphere, from
    the equator up in equal steps, and the poles."""
    t = _TEMPLATES.get((sides, rings))
    if t is None:
        t = _TEMPLATES[sides, rings] = _template(sides, rings)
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
             facets: np.ndarray | None = None, tolerance: float = 0.0) -> list[m3d.Manifold]:
    """One manifold per segment, in order; each is an original (its own ID).

    roll : (n,) float64 angle of each capsule's ring about its axis, radians.
    facets : (n, 2) int64 sides and rings of each capsule (:func:`facets_for`); by
        default from ``chord_error``.
    tolerance : manifold3d's tolerance of each capsule (mm; 0: its own, about 1e-12
        of its size). A boolean's result keeps its inputs' largest tolerance and
        simplifies the vertices it makes at it: a union of capsules at the grid step
        collapses the slivers it makes as it makes them (mesh.collapse_slivers).
    """
    if facets is None:
        facets = facets_for(seg.radius, chord_error)
    # as_original: manifold3d 4.0 gives every hull the same original ID (3.x gave each
    # its own), and the colours and the shared copies follow the IDs
    made = (m3d.Manifold.hull_points(capsule_points(a, b, float(r), int(n), int(k), float(q)))
            .as_original()
            for a, b, r, (n, k), q in zip(seg.start, seg.end, seg.radius, facets, roll))
    return [p.set_tolerance(tolerance) if tolerance > 0 else p for p in made]


# Plates grow by this much (mm) about their outlines: leaves that share an edge or a
# corner (a planar plant on a lattice of its angles: ABOP-style leaves at 45° or 60°)
# then overlap instead of touching, where the union kept both side walls back to back
# (12 crossing faces once rounded) or met along one edge (non-manifold).
PLATE_GROWTH = 1e-3


def plates(poly: Polygons, thickness: float, grow: float = 0.0,
           which: np.ndarray | None = None) -> tuple[list[m3d.Manifold], list[int]]:
    """Each polygon as one plate ``thickness`` mm thick, centred on the polygon's plane.

    The polygon (convex or not) is projected onto its best-fit plane (Newell's
    normal), filled with manifold3d's cross-section (even-odd: a self-crossing
    outline still gives a valid region), grown by PLATE_GROWTH (mitred, squared past
    twice that: mitres up to 20 times it made 3 % fewer triangles on the bush, but a
    sliver of a leaf at 22.5° a spike whose faces crossed), extruded, and moved into
    place. Polygons with no area give nothing. ``grow`` (mm): each plate grown by that
    much more on every side (materials.regions); ``which`` (k,) int64: only these
    polygons.

    Returns the plates and, for each, the index of its polygon.
    """
    parts: list[m3d.Manifold] = []
    owner: list[int] = []
    for i in range(len(poly)) if which is None else which.tolist():
        pts = poly.vertices[poly.offsets[i]:poly.offsets[i + 1]]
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
        section = section.offset(PLATE_GROWTH + grow, m3d.JoinType.Miter, 2.0)
        plate = section.extrude(thickness + 2.0 * grow).translate(
            (0.0, 0.0, -thickness / 2.0 - grow))
        # columns: images of the local x, y, z axes, then the translation
        frame = np.column_stack([u, v, w, c])
        # an original of its own, whose ID its triangles carry (moved, an extrusion
        # keeps the ID the extrusion made, and reports none)
        plate = plate.transform(frame).as_original()
        if not plate.is_empty():
            parts.append(plate)
            owner.append(i)
    return parts, owner


@dataclass(frozen=True)
class Recipe:
    """How one section's parts were made (:func:`capsules`, then :func:`plates`), to
    make them again, grown.

    seg : the n segments; roll (n,) float64 and facets (n, 2) int64 as they were
    built; poly, thickness and owner ((q,) int64, the polygon of each plate made)
    the plates'; tolerance the capsules' (see :func:`capsules`).
    """

    seg: Segments
    roll: np.ndarray
    facets: np.ndarray
    poly: Polygons
    thickness: float
    owner: np.ndarray
    tolerance: float = 0.0

    def parts(self, grow: float = 0.0,
              which: np.ndarray | None = None) -> list[m3d.Manifold]:
        """The parts (capsules, then plates) with ``which`` (k,) int64 indices among
        them (every one by default), each grown by ``grow`` mm: a capsule's radius
        (its balls scaled about their centres: same sides, rings and roll), a plate's
        outline and thickness."""
        n = len(self.seg)
        if which is None:
            mine, theirs = np.arange(n), None
        else:  # plates numbered among those made, as plate_owner numbers them
            which = np.asarray(which, dtype=np.int64)
            mine, theirs = which[which < n], which[which >= n] - n
        seg = self.seg.select(mine)
        seg = replace(seg, radius=seg.radius + grow)
        out = capsules(seg, 0.0, self.roll[mine], self.facets[mine], self.tolerance)
        if theirs is None or len(theirs):
            polygons = self.owner if theirs is None else self.owner[theirs]
            out += plates(self.poly, self.thickness, grow, polygons)[0]
        return out
