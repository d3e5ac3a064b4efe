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
# (12 crossing faces once rounded) or met along one edge (non-manifold). Not more: at
# 10 µm the bush's shared union kept 4 crossing faces that did not mend (4.6 -> 14 s).
PLATE_GROWTH = 1e-3
# Coplanar plates of different colours that overlap differ in thickness by this much
# (mm) a side, a step per colour (plate_groups' layers): exactly coplanar faces of
# plates turned off the axes come out of the union as crossing faces.
PLATE_STEP = 2e-3
# Polygons whose planes agree to about this (unit normals, and offsets in mm) are
# coplanar (the turtle's rounding is near 1e-15 of the figure's size).
COPLANAR = 1e-7
# Coplanar plates of different colours whose boxes come this near (mm) are layered:
# beyond what plates grow by (PLATE_GROWTH, grown again at most twice by as much).
PLATE_MEET = 0.01


def _frames(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_perpendiculars` of each row of ``w`` (n, 3): (n, 3) u and v."""
    ref = np.where((np.abs(w[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(w, ref)
    u /= np.linalg.norm(u, axis=1)[:, None]
    return u, np.cross(w, u)


def _plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The unit normal (Newell's) and the centre of the polygon ``pts`` (k, 3), or None
    where it has no area."""
    c = pts.mean(axis=0)
    normal = np.cross(pts - c, np.roll(pts, -1, axis=0) - c).sum(axis=0)
    norm = float(np.linalg.norm(normal))
    return None if norm <= 1e-12 else (normal / norm, c)


def _outline(poly: Polygons, i: int, c: np.ndarray, u: np.ndarray,
             v: np.ndarray) -> m3d.CrossSection:
    """Polygon ``i`` projected onto the plane through ``c`` spanned by ``u``, ``v``,
    filled even-odd (a self-crossing outline still gives a valid region)."""
    pts = poly.vertices[poly.offsets[i]:poly.offsets[i + 1]]
    return m3d.CrossSection([np.column_stack([(pts - c) @ u, (pts - c) @ v])],
                            m3d.FillRule.EvenOdd)


def plate_groups(poly: Polygons, keys: np.ndarray | None = None
                 ) -> tuple[list[np.ndarray], np.ndarray]:
    """Which polygons print as one plate, and how thick.

    Polygons with no area print as nothing. Coplanar polygons of the same colour
    (``keys`` (p,) int64, colors.polygon_keys; all one colour by default) whose boxes
    come within PLATE_MEET of each other make one plate (and what comes so near them),
    their outlines united in the plane: a planar plant's leaves overlap in one plane,
    and plates unioned there face to face came out of the union with crossing faces
    and non-manifold edges wherever the plane was not one of the axes' (a plant turned
    about z, or copies at other than quarter turns; 3 to 19 non-manifold edges).
    Coplanar polygons of different colours that come so near keep their own plates,
    a layer apart (PLATE_STEP thicker a side per colour, in the order of the keys of
    all that come near each other): then no faces of theirs are coplanar. (Joining
    every coplanar polygon of a colour, however far apart, failed the same plant with
    five and six copies.)

    Returns each plate's polygons ((m,) int64, in drawing order; plates in the order
    of their first polygon) and (q,) int64 its layer.
    """
    if len(poly) == 0:
        return [], np.zeros(0, dtype=np.int64)
    v, starts = poly.vertices, poly.offsets[:-1]
    count = np.diff(poly.offsets)
    # Newell's normal of every polygon at once: the sum of p_i x p_i+1 around it
    after = np.arange(1, len(v) + 1)
    after[poly.offsets[1:] - 1] = starts
    normal = np.add.reduceat(np.cross(v, v[after]), starts)
    norm = np.linalg.norm(normal, axis=1)
    centre = np.add.reduceat(v, starts) / count[:, None]
    some = np.flatnonzero(norm > 1e-12)
    across, up = _frames(normal[some] / norm[some, None])
    valid = [int(i) for i, a, b in zip(some, across, up)
             if _outline(poly, int(i), centre[i], a, b).area() > 1e-12]
    if not valid:
        return [], np.zeros(0, dtype=np.int64)
    keys = np.zeros(len(poly), dtype=np.int64) if keys is None else np.asarray(keys)
    w = normal[valid] / norm[valid, None]
    # one sign per plane: the largest component positive
    w *= np.sign(w[np.arange(len(w)), np.argmax(np.abs(w), axis=1)])[:, None]
    c = centre[valid]
    lo = np.minimum.reduceat(v, starts)[valid] - PLATE_MEET
    hi = np.maximum.reduceat(v, starts)[valid] + PLATE_MEET
    from .kdtree import cKDTree

    # planes to COPLANAR's grid, neighbouring cells joined: a few planes however many
    # polygons lie in them (all pairs of a flat plant's leaves would be millions)
    cell, plane = np.unique(np.round(np.column_stack([w, np.einsum("ij,ij->i", w, c)])
                                     / COPLANAR).astype(np.int64), axis=0, return_inverse=True)
    plane = _components(len(cell), cKDTree(cell.astype(np.float64)).query_pairs(
        1.5, p=np.inf, output_type="ndarray"))[plane.reshape(-1)]
    # polygons of one plane whose boxes come near each other (each box against those
    # whose centres lie within the widest box of all, per axis)
    pairs = cKDTree((lo + hi) / 2.0).query_pairs(float((hi - lo).max()), p=np.inf,
                                                 output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    near = np.all((lo[a] <= hi[b]) & (lo[b] <= hi[a]), axis=1) & (plane[a] == plane[b])
    a, b = a[near], b[near]
    k = keys[np.asarray(valid)]
    # one plate: near polygons of one colour, and what is near them; a layer each: the
    # colours of polygons near each other, and of what is near them
    same = _components(len(valid), np.column_stack([a, b])[k[a] == k[b]])
    cluster = _components(len(valid), np.column_stack([a, b]))
    members: dict[int, list[int]] = {}  # positions in valid, in drawing order
    for x in range(len(valid)):
        members.setdefault(int(same[x]), []).append(x)
    groups = sorted(members.values())
    colours: dict[int, set[int]] = {}
    for x in range(len(valid)):
        colours.setdefault(int(cluster[x]), set()).add(int(k[x]))
    order = {cl: sorted(ks) for cl, ks in colours.items()}
    layer = [order[int(cluster[g[0]])].index(int(k[g[0]])) for g in groups]
    at = np.asarray(valid, dtype=np.int64)
    return [at[g] for g in groups], np.asarray(layer, dtype=np.int64)


def _components(n: int, pairs: np.ndarray) -> np.ndarray:
    """(n,) int64 a label of the component of each of n items joined by ``pairs``
    (k, 2) int64."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def plates(poly: Polygons, thickness: float, grow: float = 0.0,
           which: np.ndarray | None = None,
           groups: tuple[list[np.ndarray], np.ndarray] | None = None
           ) -> tuple[list[m3d.Manifold], list[int]]:
    """One plate per group of polygons (``groups``, :func:`plate_groups`' answer; by
    default of all polygons as one colour), ``thickness`` mm thick (PLATE_STEP more a
    side per layer), centred on the plane of its first polygon.

    Each polygon is projected onto that plane (Newell's normal) and filled with
    manifold3d's cross-section (even-odd); a group's outlines are united, grown by
    PLATE_GROWTH (mitred, squared past twice that: mitres up to 20 times 1 µm made
    3 % fewer triangles on the bush, but a sliver of a leaf at 22.5° a spike whose
    faces crossed), extruded, and moved into place. ``grow`` (mm): each plate grown
    by that much more on every side (materials.regions); ``which`` (k,) int64: only
    these plates (numbered as :func:`plate_groups` gives them).

    Returns the plates and, for each, its first polygon.
    """
    groups, layer = plate_groups(poly) if groups is None else groups
    parts: list[m3d.Manifold] = []
    owner: list[int] = []
    for g in range(len(groups)) if which is None else which.tolist():
        first = int(groups[g][0])
        w, c = _plane(poly.vertices[poly.offsets[first]:poly.offsets[first + 1]])
        u, v = _perpendiculars(w)
        outlines = [_outline(poly, int(i), c, u, v) for i in groups[g]]
        section = outlines[0] if len(outlines) == 1 else m3d.CrossSection.batch_boolean(
            outlines, m3d.OpType.Add)
        section = section.offset(PLATE_GROWTH + grow, m3d.JoinType.Miter, 2.0)
        t = thickness + 2.0 * (grow + PLATE_STEP * int(layer[g]))
        plate = section.extrude(t).translate((0.0, 0.0, -t / 2.0))
        # columns: images of the local x, y, z axes, then the translation
        frame = np.column_stack([u, v, w, c])
        # an original of its own, whose ID its triangles carry (moved, an extrusion
        # keeps the ID the extrusion made, and reports none)
        parts.append(plate.transform(frame).as_original())
        owner.append(first)
    return parts, owner


@dataclass(frozen=True)
class Recipe:
    """How one section's parts were made (:func:`capsules`, then :func:`plates`), to
    make them again, grown.

    seg : the n segments; roll (n,) float64 and facets (n, 2) int64 as they were
    built; poly, thickness and groups (:func:`plate_groups`' answer, or None: of one
    colour) the plates', grown by plate_grow (mm) as they were built; tolerance the
    capsules' (see :func:`capsules`).
    """

    seg: Segments
    roll: np.ndarray
    facets: np.ndarray
    poly: Polygons
    thickness: float
    tolerance: float = 0.0
    groups: tuple[list[np.ndarray], np.ndarray] | None = None
    plate_grow: float = 0.0

    def parts(self, grow: float = 0.0,
              which: np.ndarray | None = None) -> list[m3d.Manifold]:
        """The parts (capsules, then plates) with ``which`` (k,) int64 indices among
        them (every one by default), each grown by ``grow`` mm: a capsule's radius
        (its balls scaled about their centres: same sides, rings and roll), a plate's
        outline and thickness."""
        n = len(self.seg)
        if which is None:
            mine, theirs = np.arange(n), None
        else:  # plates numbered among those made, as plate_groups numbers them
            which = np.asarray(which, dtype=np.int64)
            mine, theirs = which[which < n], which[which >= n] - n
        seg = self.seg.select(mine)
        seg = replace(seg, radius=seg.radius + grow)
        out = capsules(seg, 0.0, self.roll[mine], self.facets[mine], self.tolerance)
        if theirs is None or len(theirs):
            out += plates(self.poly, self.thickness, self.plate_grow + grow, theirs,
                          self.groups)[0]
        return out
