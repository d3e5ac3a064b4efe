"""Union of all capsules into one solid: one batched manifold3d boolean per stage.

With radial symmetry only the first section is unioned; its N rotated copies
are then unioned in a second batched call. That is exactly symmetric (a
polygonal capsule is not rotation-invariant, so separately built sections
would differ) and costs one section's union plus the seams. Where the copies
meet only near the axis, only that part of them is unioned (:func:`core`), and
the rest of each copy is placed as it is (mesh.from_pieces). Within a section,
sub-structures the derivation repeats (instances.py) are unioned once each and
placed as rigid copies (:func:`shared`); their triangles are named after the
capsules they stand for when meshed (mesh.Sources).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence

import manifold3d as m3d
import numpy as np

from .errors import GeometryError
from .instances import Item, Shared
from .segments import Segments, rotation_z


def solidify(parts: Sequence[m3d.Manifold], copies: int = 1) -> m3d.Manifold:
    """Union ``parts`` (one section), then its ``copies`` rotations about +z by 360°/copies.

    Raises
    ------
    GeometryError
        manifold3d reports a status other than NoError, or the union is empty.
    """
    return around(section(parts), copies)


def section(parts: Sequence[m3d.Manifold]) -> m3d.Manifold:
    """One batched union of the parts of one section (see :func:`solidify`)."""
    _check(enumerate(parts))
    return m3d.Manifold.batch_boolean(list(parts), m3d.OpType.Add)


def _check(parts) -> None:
    """Raise GeometryError for the first (index, part) whose manifold3d status is bad."""
    for i, p in parts:
        if p.status() != m3d.Error.NoError:
            raise GeometryError(f"capsule {i} is invalid: manifold3d status {p.status().name}")


def shared(plan: Shared, parts: Mapping[int, m3d.Manifold],
           extra: Sequence[m3d.Manifold] = (),
           cut_at: Callable[[np.ndarray], float | None] | None = None
           ) -> tuple[m3d.Manifold, float | None]:
    """One section from ``plan`` (:func:`instances.find`): each shared solid unioned
    once, then placed as rigid copies; ``parts`` maps kept capsules to their solids
    (every one in ``plan.build``) and the plan's plates (instances.Item) to theirs
    (a polygon with no area has none), ``extra`` joins the section's own union.

    ``cut_at`` is given the section's bounding box ((6,) float64, lowest corner
    first) and answers a height to cut it flat at, or None. Where every copy placed
    in the section's own union keeps z as it is (a plant lying flat, turned about
    z), each part of that union is cut before it, a shared solid once for all its
    copies: the cut of a union is the union of the cuts, and the cut of a copy the
    copy of the cut. That spares cutting the whole, and the union is of smaller
    parts (ABOP 1.24a n = 6: 1.7 s of union and cut -> 0.9 s). The cut faces of the
    parts are left split where the parts meet (mesh.flat_bed makes them one).
    Returns the section and the height it was cut at, or None where it was not cut
    (the caller then cuts the whole where its base is flat).
    """
    _check(parts.items())
    done: list[m3d.Manifold] = []

    def solid(item: Item, made: list[m3d.Manifold] = done) -> m3d.Manifold:
        if item.group < 0:
            return parts[item.index]
        g = made[item.group]
        return g if item.transform is None else g.transform(item.transform)

    def present(items: tuple[Item, ...]) -> list[Item]:
        return [it for it in items if it.group >= 0 or it.index in parts]

    root = present(plan.root)
    for items in plan.groups:
        done.append(_batch([solid(it) for it in present(items)]))
    flat = cut_at is not None and all(it.transform is None or _keeps_z(it.transform)
                                      for it in root)
    box = _root_box(root, parts, done, extra) if flat else None
    cut = None if box is None else cut_at(box)
    if cut is None:
        return _batch([solid(it) for it in root] + list(extra)), None

    def below(p: m3d.Manifold) -> m3d.Manifold:
        # parts wholly above the plane are left as they are
        return p.trim_by_plane((0.0, 0.0, 1.0), cut) if p.bounding_box()[2] < cut else p

    at_root = {it.group for it in root if it.group >= 0}
    cut_groups = [below(g) if k in at_root else g for k, g in enumerate(done)]
    return _batch([below(parts[it.index]) if it.group < 0 else solid(it, cut_groups)
                   for it in root] + [below(p) for p in extra]), cut


def _root_box(root: Sequence[Item], parts: Mapping[int, m3d.Manifold], done: list[m3d.Manifold],
              extra: Sequence[m3d.Manifold]) -> np.ndarray | None:
    """(6,) float64 lowest then highest corner of the bounding box of the union of
    ``root`` and ``extra`` (None where it is empty): that of their boxes, as
    each part's extremes lie on the union. A placed copy's box is read off the shared
    solid's vertices moved, in numpy: manifold3d would make the moved copy for it,
    and the cut places others."""
    boxes = [p.bounding_box() for p in extra]
    points: dict[int, np.ndarray] = {}
    for it in root:
        if it.group < 0:
            boxes.append(parts[it.index].bounding_box())
        elif it.transform is None:
            boxes.append(done[it.group].bounding_box())
        else:
            if it.group not in points:
                points[it.group] = np.asarray(done[it.group].to_mesh64().vert_properties,
                                              dtype=np.float64)[:, :3]
            if not len(points[it.group]):
                continue  # a sub-structure whose every capsule another holds
            t = np.asarray(it.transform, dtype=np.float64)
            moved = points[it.group] @ t[:, :3].T + t[:, 3]
            boxes.append(np.concatenate([moved.min(axis=0), moved.max(axis=0)]))
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
    b = b[np.all(b[:, :3] <= b[:, 3:], axis=1)]  # empty solids' boxes are inverted
    if not len(b):
        return None
    return np.concatenate([b[:, :3].min(axis=0), b[:, 3:].max(axis=0)])


def _keeps_z(transform: np.ndarray) -> bool:
    """Whether (3, 4) ``transform`` (columns: the images of x, y, z and the translation)
    maps every point to one at the same height, exactly."""
    t = np.asarray(transform, dtype=np.float64)
    return bool(np.all(t[2] == (0.0, 0.0, 1.0, 0.0)) and np.all(t[:2, 2] == 0.0))


def _batch(parts: list[m3d.Manifold]) -> m3d.Manifold:
    return parts[0] if len(parts) == 1 else m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)


def turned(solid: m3d.Manifold, copies: int) -> Iterator[m3d.Manifold]:
    """``solid`` rotated about +z by k·360°/``copies``, k = 0 .. copies - 1, one at a
    time. Every rotated copy is made here or with :func:`turns`: pieces rotated apart
    (:func:`core`, mesh.from_pieces) meet on vertices only the same rotation makes
    the same."""
    for k in range(copies):
        yield solid.rotate((0.0, 0.0, 360.0 * k / copies))


def turns(copies: int) -> np.ndarray:
    """(copies, 3, 3) float64: the matrices :func:`turned` rotates by, as manifold3d
    makes them (its own sine and cosine of degrees, exact at multiples of 90°).

    Read off the images of the unit axes: p -> x c0 + y c1 + z c2 + 0 in float64,
    column by column in that order, is then what manifold3d computes for every
    vertex, to the last bit (measured on every copy of the flower n = 5..7).
    """
    probe = m3d.Manifold.cube((1.0, 1.0, 1.0))
    at = np.asarray(probe.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
    axes = [int(np.flatnonzero(np.all(at == e, axis=1))[0]) for e in np.eye(3)]
    out = np.empty((copies, 3, 3))
    for k, solid in enumerate(turned(probe, copies)):
        moved = np.asarray(solid.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
        out[k] = moved[axes].T  # columns: the images of x, y, z
    return out


def around(one: m3d.Manifold, copies: int, once: m3d.Manifold | None = None
           ) -> m3d.Manifold:
    """Union ``one`` section with its rotations about +z (see :func:`solidify`), and
    (where there are copies) ``once`` as it is: the parts on the axis, the same round
    capsules in every copy."""
    whole = one
    if copies > 1:
        whole = m3d.Manifold.batch_boolean(
            list(turned(one, copies)) + ([once] if once is not None else []), m3d.OpType.Add)
    if whole.status() != m3d.Error.NoError:
        raise GeometryError(f"the union failed: manifold3d status {whole.status().name}")
    if whole.is_empty():
        raise GeometryError("the union is empty: the figure draws nothing solid")
    return drop_slivers(whole)


# Components this small relative to the whole are numerical residue, not material.
SLIVER_VOLUME = 1e-9


def drop_slivers(solid: m3d.Manifold) -> m3d.Manifold:
    """Remove zero-volume components (left where coincident faces of parts met)."""
    whole = bodies(solid, SLIVER_VOLUME)[1]
    return solid if whole is None else whole


def bodies(solid: m3d.Manifold, share: float = 0.0
           ) -> tuple[list[m3d.Manifold], m3d.Manifold | None]:
    """The components of ``solid`` of more volume than ``share`` of their total (0:
    every one that does not face inward, a closed cavity's shell), and the solid they
    make where any were left out (else None)."""
    parts = solid.decompose()
    if len(parts) <= 1:
        return parts, None
    least = share * sum(abs(p.volume()) for p in parts)
    keep = [p for p in parts if p.volume() > least]
    if len(keep) == len(parts) or not keep:
        return parts, None
    return keep, keep[0] if len(keep) == 1 else m3d.Manifold.batch_boolean(keep, m3d.OpType.Add)


# Long capsules are looked at in pieces this long (mm) when finding where copies
# meet: a 75 mm trunk from the centre meets its neighbours only at the centre ...
REACH_PIECE = 1.0
# ... or longer, so that a section is cut into at most this many pieces.
MAX_PIECES = 200_000
# Round capsules this close (mm) count as meeting. The polygonal capsules lie inside
# the round ones and sliver collapse moves surfaces by about the 15 nm grid.
MEET_MARGIN = 1e-3


def core_radius(seg: Segments, copies: int) -> float:
    """A radius about the z axis outside which the section ``seg`` (capsules) and its
    rotations by 360°/``copies`` lie at least MEET_MARGIN apart, or 0.0 where the
    copies do not meet or meet only out there.

    Each capsule is cut into pieces of about REACH_PIECE along its axis, bounded
    by balls; a piece of the first copy whose ball comes within MEET_MARGIN of a
    ball of another copy may meet it, and the radius reaches past all of those. By
    the symmetry, what holds between the first copy and the others holds between
    any two.
    """
    from .kdtree import cKDTree

    if copies < 2 or not len(seg):
        return 0.0
    length = np.linalg.norm(seg.end - seg.start, axis=1)
    step = max(REACH_PIECE, float(length.sum()) / MAX_PIECES)
    pieces = np.maximum(np.ceil(length / step), 1).astype(np.int64)
    owner = np.repeat(np.arange(len(seg)), pieces)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    d = (seg.end - seg.start)[owner]
    a = seg.start[owner] + d * (k / pieces[owner])[:, None]
    b = seg.start[owner] + d * ((k + 1) / pieces[owner])[:, None]
    mid, ball = (a + b) / 2.0, np.linalg.norm(b - a, axis=1) / 2.0 + seg.radius[owner]
    others = np.vstack([mid @ rotation_z(360.0 * c / copies).T for c in range(1, copies)])
    near, _ = cKDTree(others).query(mid, distance_upper_bound=2.0 * ball.max() + MEET_MARGIN)
    meets = near <= ball + ball.max() + MEET_MARGIN
    if not meets.any():
        return 0.0
    reach = np.maximum(np.hypot(a[:, 0], a[:, 1]), np.hypot(b[:, 0], b[:, 1])) + seg.radius[owner]
    rho = float(reach[meets].max()) + MEET_MARGIN
    return rho if rho < float(reach.max()) else 0.0


# The cutting cylinder has this many sides per copy, so that its rotations by
# 360°/copies are the same polygon.
CUT_SIDES_PER_COPY = 16


def cut_radius(radius: float, copies: int) -> float:
    """The corners' distance from the axis of the polygon :func:`core` cuts along for
    ``radius``: its sides reach past the disc, and nothing of the core lies farther."""
    return float(radius / np.cos(np.pi / (CUT_SIDES_PER_COPY * copies)))


def core(one: m3d.Manifold, copies: int, radius: float, once: m3d.Manifold | None = None
         ) -> tuple[m3d.Manifold, m3d.Manifold, int]:
    """``one`` section split by a cylinder about z that holds the disc of ``radius``
    (:func:`core_radius`): the union of its rotated copies inside (and of ``once``,
    see :func:`around`), the section outside, and the cylinder's original ID, which
    the cut faces of both carry. Outside the cylinder the copies meet nothing but
    their own core, so the whole is the core with each copy's outer part placed
    against it (mesh.from_pieces).
    """
    box = np.asarray(one.bounding_box(), dtype=np.float64)
    r = cut_radius(radius, copies)
    cutter = m3d.Manifold.cylinder(float(box[5] - box[2] + 2.0), r, r,
                                   CUT_SIDES_PER_COPY * copies).translate(
        (0.0, 0.0, float(box[2] - 1.0))).as_original()
    inside, outside = one.split(cutter)
    if outside.status() != m3d.Error.NoError:
        raise GeometryError(f"the union failed: manifold3d status {outside.status().name}")
    return around(inside, copies, once), outside, int(cutter.original_id())
