"""A closed triangle mesh as the exporters and checks see it."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import manifold3d as m3d
import numpy as np

from .errors import GeometryError
from .segments import Segments, rotation_z
from .threads import two_at_a_time


@dataclass(frozen=True)
class Mesh:
    """Indexed triangle mesh in millimetres.

    Attributes
    ----------
    vertices : (v, 3) float64
        Exactly representable in float32, as every file format stores them.
    faces : (f, 3) int64
        Counter-clockwise seen from outside.
    source : (f,) int64
        Index of the segment (capsule) each triangle came from, -1 if unknown.
    section : (f,) int64
        Radial copy the triangle's capsule was rotated into (0 without symmetry).
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: np.ndarray
    section: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        f = len(self.faces)
        if self.section is None:
            object.__setattr__(self, "section", np.zeros(f, dtype=np.int64))
        if self.section.shape != (f,):
            raise ValueError("Mesh.section: expected (f,)")
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or self.vertices.dtype != np.float64:
            raise ValueError("Mesh.vertices: expected float64 (v, 3)")
        if self.faces.shape != (f, 3) or self.faces.dtype != np.int64:
            raise ValueError("Mesh.faces: expected int64 (f, 3)")
        if self.source.shape != (f,) or self.source.dtype != np.int64:
            raise ValueError("Mesh.source: expected int64 (f,)")
        for a in (self.vertices, self.faces, self.source, self.section):
            a.flags.writeable = False

    @property
    def triangles(self) -> np.ndarray:
        """(f, 3, 3) float64 corner coordinates."""
        return np.take(self.vertices, self.faces, axis=0)  # 2x faster than vertices[faces]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner of the bounding box, (3,) float64 each."""
        return box(self.vertices)

    def areas_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """(f,) face areas in mm² and (f, 3) unit normals."""
        area, unit = np.empty(len(self.faces)), np.empty((len(self.faces), 3))
        # corners gathered a coordinate at a time, from the positions' transpose: each
        # step then runs along contiguous rows (flower n = 7: 0.24 -> 0.14 s)
        vt = np.ascontiguousarray(self.vertices.T)
        for part in chunks(len(self.faces)):
            c = [np.take(vt, self.faces[part, k], axis=1) for k in range(3)]
            area[part], n = _shape(c[1] - c[0], c[2] - c[0])
            unit[part] = n.T
        return area, unit

    def corner_chunks(self) -> Iterator[tuple[slice, np.ndarray, np.ndarray]]:
        """The faces CHUNK at a time: their slice, (k, 3) int64 faces and (k, 3, 3)
        float64 corners. The corners of all faces at once are 160 MB at 2M faces, and
        the arrays made from them (edges, normals, shades) more: made whole, they were
        each stage's peak memory."""
        for part in chunks(len(self.faces)):
            faces = self.faces[part]
            yield part, faces, np.take(self.vertices, faces, axis=0)


@dataclass(frozen=True)
class Sources:
    """Which segment each triangle of a union comes from, read from its run.

    ``ids`` maps manifold3d original IDs to segment indices (plates after the
    segments). Shared solids (union.shared) are placed as rigid copies, which carry
    the IDs of the capsules built: with ``kept`` (the section's kept capsules), a
    capsule run is named after the kept capsule its motion takes the built one onto,
    and its section is the copy of the section that capsule is in. With ``plates``
    ((q, 2, 3) float64: each plate's centre and first corner, the plates numbered
    after the kept capsules as in ``ids``), so is a plate's run.
    """

    ids: Mapping[int, int]
    kept: Segments | None = None
    plates: np.ndarray | None = None
    # the kept capsules' end points where each (copies, placement) puts them, as a
    # KD-tree: built once for the seven pieces of a placed whole, not seven times
    _targets: dict = field(default_factory=dict, compare=False, repr=False)


# How far (mm) a placed capsule's end points may lie from those of the kept capsule
# it stands for (instances.EPS matched them to 1e-7).
STAND_REACH = 1e-6


def built_behind(solid: m3d.Manifold, sources: Sources) -> np.ndarray:
    """(n,) int64 for each kept capsule the built one its triangles in ``solid`` (a
    section, not moved since its union) were copied from; itself where it was built
    or left no triangle. A re-roll turns a copy by turning what it was copied from."""
    run_ids, _, motion = _runs(solid.to_mesh64())
    built = _run_sources(run_ids, sources)
    cap = (built >= 0) & (built < len(sources.kept))
    stands, _ = _stand_for(built[cap], motion[cap], sources, 1, None)
    canon = np.arange(len(sources.kept), dtype=np.int64)
    canon[stands] = built[cap]
    return canon


def _run_sources(run_ids: np.ndarray, sources: Sources | None) -> np.ndarray:
    ids = sources.ids if sources is not None else {}
    # map the (few) runs, not the triangles
    return np.array([ids.get(int(i), -1) for i in run_ids], dtype=np.int64)


def _stand_for(built: np.ndarray, motion: np.ndarray, sources: Sources, copies: int,
               placement: tuple[np.ndarray, np.ndarray] | None, plates: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
    """(r,) int64 kept capsule (or plate) and (r,) int64 section each run stands for.

    built : (r,) int64 built capsule (with ``plates``, plate) of each run; motion :
    (r, 4, 3) its run transform (rows: the images of x, y, z, then the translation).
    Two points of every kept capsule (its end points) or plate (Sources.plates) of
    every section are moved where the whole went: turned about z into their section,
    then by ``placement`` (R (3, 3), t (3,): p -> R p + t, None for none). Matched by
    both points, as two capsules can share a midpoint.
    """
    first, second = _pairs(sources, plates)
    tree = _targets(sources, copies, placement, plates)
    rot, shift = motion[:, :3], motion[:, 3]
    a = np.einsum("ri,rij->rj", first[built], rot) + shift
    b = np.einsum("ri,rij->rj", second[built], rot) + shift
    d1, s1 = tree.query(np.hstack([a, b]))
    d2, s2 = tree.query(np.hstack([b, a]))
    dist, stands = np.minimum(d1, d2), np.where(d1 <= d2, s1, s2)
    n = len(first)
    if not plates:
        # two capsules can lie on the same axis, in two sections or in one (a twig of
        # one section where a stem of the turned one is): the nearest may be the other
        other = np.flatnonzero(sources.kept.radius[stands % n] != sources.kept.radius[built])
        for r in other:
            for ends in (np.r_[a[r], b[r]], np.r_[b[r], a[r]]):
                near = np.asarray(tree.query_ball_point(ends, STAND_REACH), dtype=np.int64)
                same = near[sources.kept.radius[near % n] == sources.kept.radius[built[r]]]
                if len(same):
                    stands[r] = same.min()
                    break
    if len(dist) and (dist.max() > STAND_REACH or (not plates and np.any(
            sources.kept.radius[stands % n] != sources.kept.radius[built]))):
        raise GeometryError("a shared sub-structure was placed where no capsule is (a bug)")
    return stands % n, stands // n


def _pairs(sources: Sources, plates: bool) -> tuple[np.ndarray, np.ndarray]:
    """The two points :func:`_stand_for` matches, (n, 3) float64 each: the kept
    capsules' end points, or the plates' centres and first corners (views, not copies:
    this runs for every piece of a placed whole)."""
    if plates:
        return sources.plates[:, 0], sources.plates[:, 1]
    return sources.kept.start, sources.kept.end


def _targets(sources: Sources, copies: int, placement: tuple[np.ndarray, np.ndarray] | None,
             plates: bool = False):
    """The KD-tree of the kept capsules' (or plates') two points (6-vectors, _pairs)
    where each section's copy lies, moved by ``placement`` (see :func:`_stand_for`):
    made once."""
    from .kdtree import cKDTree

    key = (plates, copies,
           None if placement is None else placement[0].tobytes() + placement[1].tobytes())
    tree = sources._targets.get(key)
    if tree is None:
        first, second = _pairs(sources, plates)
        r, t = placement if placement is not None else (np.eye(3), np.zeros(3))
        targets = []
        for k in range(copies):
            turn = r @ rotation_z(360.0 * k / copies)
            targets.append(np.hstack([first @ turn.T + t, second @ turn.T + t]))
        tree = sources._targets[key] = cKDTree(np.vstack(targets))
    return tree


# Faces per chunk where per-face arrays of a whole mesh are made a chunk at a time
# (normals, volume, preview, STL): all at once they were each stage's peak memory.
CHUNK = 1 << 16


def row_min(a: np.ndarray) -> np.ndarray:
    """(k,) the smallest of each row of (k, 3) ``a``: the columns compared, as numpy
    reduces short rows (min(axis=1)) several times slower."""
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def row_max(a: np.ndarray) -> np.ndarray:
    """(k,) the largest of each row of (k, 3) ``a`` (see :func:`row_min`)."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corner, (3,) float64 each, of (n, 3) ``points``: a column at a
    time, as numpy reduces (n, 3) along its first axis 9x slower (1.1M points: 75 ms)."""
    return (np.array([points[:, k].min() for k in range(3)]),
            np.array([points[:, k].max() for k in range(3)]))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(k, 3) cross products of the rows of (k, 3) ``a`` and ``b``, the same values
    as np.cross gives, which moves axes about and takes 1.5x as long."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        np.multiply(a[:, i], b[:, j], out=out[:, k])
        out[:, k] -= a[:, j] * b[:, i]
    return out


def chunks(n: int) -> Iterator[slice]:
    """Slices of ``n`` faces, CHUNK at a time."""
    return (slice(lo, min(lo + CHUNK, n)) for lo in range(0, n, CHUNK))


def areas_normals(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (f, 3, 3) -> (f,) areas and (f, 3) unit normals (zero where degenerate)."""
    t = np.asarray(tri, dtype=np.float64)
    area, unit = _shape([t[:, 1, a] - t[:, 0, a] for a in range(3)],
                        [t[:, 2, a] - t[:, 0, a] for a in range(3)])
    return area, unit.T


def _shape(e1, e2) -> tuple[np.ndarray, np.ndarray]:
    """(k,) areas and (3, k) unit normals (zero where degenerate) of the triangles with
    edge vectors ``e1`` and ``e2`` (each indexed by coordinate: three (k,) rows)."""
    n = np.empty((3, len(e1[0])))
    for k in range(3):  # as cross() does it
        i, j = (k + 1) % 3, (k + 2) % 3
        np.multiply(e1[i], e2[j], out=n[k])
        n[k] -= e1[j] * e2[i]
    # summed in the order np.einsum summed them here before: the same lengths to the bit
    length = np.sqrt((n[0] * n[0] + n[2] * n[2]) + n[1] * n[1])
    return length / 2.0, np.divide(n, length, out=np.zeros_like(n), where=length > 0)


# Positions are snapped to multiples of 2^-16 mm (15 nm): exactly representable in
# float32 below 256 mm, and equally spaced everywhere, so a reader that merges
# vertices closer than some small tolerance (trimesh: 1e-8) sees the topology we
# verified, even near 0 where float32 alone would be finer.
GRID = 2.0 ** -16


def from_manifold(solid: m3d.Manifold, sources: Sources | None = None, copies: int = 1,
                  placement: tuple[np.ndarray, np.ndarray] | None = None,
                  collapse: bool = True) -> Mesh:
    """The mesh a file reader will see: snapped float32 positions, equal positions welded.

    Each triangle's source is read from its run (:class:`Sources`), its section from
    the rotation manifold3d recorded for the run (the copies of one section share IDs
    but not transforms), after undoing ``placement`` (R (3, 3), t (3,): p -> R p + t,
    the motion of the whole solid since its copies were turned into place).
    Triangles that welding collapses to zero area are dropped, as STL readers do.
    ``collapse=False``: its slivers are collapsed already (:func:`collapse_slivers`, or
    its unions made at the grid step's tolerance, solids.capsules).
    """
    v, faces, _, source, section = _arrays((collapse_slivers(solid) if collapse else solid)
                                           .to_mesh64(), sources, copies, placement)
    return weld(_snap(v), faces, source, section)


def to_manifold(mesh: Mesh) -> m3d.Manifold:
    """``mesh`` (closed and manifold) as a manifold, at its exact positions."""
    # copies: manifold3d takes no read-only arrays, which a Mesh's may be
    return m3d.Manifold(m3d.Mesh64(vert_properties=np.array(mesh.vertices, dtype=np.float64),
                                   tri_verts=np.array(mesh.faces, dtype=np.uint64)))


def from_pieces(core: m3d.Manifold, outer: m3d.Manifold, turns: np.ndarray, cut_id: int,
                sources: Sources,
                place: Callable[[np.ndarray, np.ndarray], np.ndarray]
                ) -> tuple[Mesh, np.ndarray]:
    """The mesh of ``core`` with ``outer`` turned by each of ``turns`` (copies, 3, 3)
    placed against it (union.core, union.turns), moved by ``place(lo, hi)`` (3,) for
    its bounding box (lo, hi): what :func:`from_manifold` gives for the union of the
    whole, without the union. The faces both carry on the cut (``cut_id``) are left
    out; the cut's vertices are the same in both, as the same rotations made them,
    and weld the pieces into one surface (where they do not, the mesh is left open
    and its checks say so). Also (f,) int64: the piece each face is of, -1 the core,
    k the outer part turned by ``turns[k]`` (in the same order for every k).

    The copies are turned here, in numpy, as manifold3d turns them (union.turns):
    its rotated copies cost a transform and a mesh each (flower n = 6: 0.4 s of
    from_pieces' 1.1), for the same positions to the bit.
    """
    copies = len(turns)
    mm = outer.to_mesh64()
    v_out, f_out = _geometry(mm)
    run_ids, per_run, motion = _runs(mm)
    del mm
    # what every copy of the outer part shares: its faces but the cut's, and the cut's
    # vertices
    keep_out = np.repeat(run_ids, per_run) != cut_id
    f_kept, seam_out = f_out[keep_out], np.unique(f_out[~keep_out])
    del f_out
    if sources.kept is not None:
        _targets(sources, copies, None)  # made here once, not on both threads

    def core_piece() -> tuple:
        v, f, ids, src, sec = _arrays(core.to_mesh64(), sources, copies, None)
        keep = ids != cut_id
        return v, f[keep], src[keep], sec[keep], np.unique(f[~keep])

    def copy_piece(turn: np.ndarray) -> tuple:
        src, sec = _run_meta(run_ids, motion @ turn.T, sources, copies, None)
        return turned_points(v_out, turn), np.repeat(src, per_run)[keep_out], \
            np.repeat(sec, per_run)[keep_out]

    # the pieces are made on two threads: numpy lets go of the GIL, and this ran on
    # one core while the other waited (flower n = 7: 1.1 s)
    with ThreadPoolExecutor(2) as pool:
        made = [pool.submit(core_piece)] + [pool.submit(copy_piece, t) for t in turns]
        v_core, f_core, src_core, sec_core, seam_core = made[0].result()
        pieces = [m.result() for m in made[1:]]
        del made
        n_core, n_out = len(v_core), len(v_out)
        verts = [v_core] + [v for v, _, _ in pieces]
        faces = [f_core] + [f_kept + (n_core + k * n_out) for k in range(copies)]
        source = [src_core] + [src for _, src, _ in pieces]
        section = [sec_core] + [sec for _, _, sec in pieces]
        piece = [np.full(len(f_core), -1, dtype=np.int64)] + [
            np.full(len(f_kept), k, dtype=np.int64) for k in range(copies)]
        seam = [seam_core] + [seam_out + (n_core + k * n_out) for k in range(copies)]
        del pieces, v_core, f_core, src_core, sec_core
        # each list freed once joined: at 2M faces they are 100 MB, and this is the
        # build's peak
        v = np.vstack(verts)
        del verts
        shift = np.asarray(place(*box(v)), dtype=np.float64)
        half = len(v) // 2
        snapped = np.concatenate(list(pool.map(lambda part: _snap(part + shift),
                                               (v[:half], v[half:]))))
    del v
    snapped, first = _merge_equal(snapped)
    f = np.vstack(faces)
    del faces
    f = first[f]
    src, sec, part = np.concatenate(source), np.concatenate(section), np.concatenate(piece)
    del source, section, piece
    f, src, sec, part = _split_t_junctions(f, snapped, np.unique(first[np.concatenate(seam)]),
                                           src, sec, part)
    return _compacted(snapped, f, src, sec, part)


def turned_points(v: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """(n, 3) float64 points ``v`` (n, 3) turned by ``turn`` (3, 3), in manifold3d's
    order of operations (x c0 + y c1 + z c2 + a translation of 0): where ``turn`` is
    one of its rotations (union.turns), the positions it gives, to the bit."""
    out = v[:, 0:1] * turn[:, 0] + v[:, 1:2] * turn[:, 1] + v[:, 2:3] * turn[:, 2]
    out += 0.0
    return out


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3 f,) int64 tail and head of the directed edges of ``faces`` (f, 3), edge
    3 i + k running from corner k of face i to corner k + 1."""
    return faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)


def _open(tail: np.ndarray, head: np.ndarray, nv: int) -> np.ndarray:
    """(k,) bool: the directed edges ``tail`` -> ``head`` ((k,) int64 vertex indices below
    ``nv``) that no other of them runs the other way."""
    return ~np.isin(tail * nv + head, head * nv + tail)


# A vertex this close (mm) to an open edge of the seam lies on it (each end of the
# edge and the vertex are within half a grid step of where they were).
T_JUNCTION_REACH = 4 * GRID


def _split_t_junctions(faces: np.ndarray, verts: np.ndarray, seam: np.ndarray,
                       *per_face: np.ndarray) -> tuple[np.ndarray, ...]:
    """Faces (f, 3) of welded ``verts`` with every open edge between ``seam`` vertices
    that passes through open seam vertices split there, and each of ``per_face``
    (f,) arrays (source, section, ...) with the split faces' values their face's.

    The union of the copies' core cleans away vertices that lie on a straight stretch
    of the cut; the placed outer parts keep them. Their face is split at them, which
    moves nothing.
    """
    nv = len(verts)
    on_seam = np.zeros(nv, dtype=np.uint8)
    on_seam[seam] = 1
    # only faces with two seam vertices can have an edge on the seam (a corner at a
    # time: count_nonzero of the (f, 3) lookup took four times as long)
    rows = np.flatnonzero(on_seam[faces[:, 0]] + on_seam[faces[:, 1]] + on_seam[faces[:, 2]]
                          >= 2)
    near = faces[rows]
    tail, head = _edges(near)
    cand = np.flatnonzero(on_seam[tail] & on_seam[head])
    open_ = cand[_open(tail[cand], head[cand], nv)]
    if not len(open_):
        return (faces, *per_face)
    loose = np.unique(np.concatenate([tail[open_], head[open_]]))
    p = verts[loose].astype(np.float64)
    split: dict[int, list[int]] = {}
    for c in open_.tolist():
        a, b, face = int(tail[c]), int(head[c]), int(rows[c // 3])
        pa, d = verts[a].astype(np.float64), (verts[b] - verts[a]).astype(np.float64)
        t = (p - pa) @ d / float(d @ d)
        off = np.linalg.norm(p - (pa + t[:, None] * d), axis=1)
        on = (t > 0) & (t < 1) & (off <= T_JUNCTION_REACH) & (loose != a) & (loose != b)
        if on.any() and face not in split:
            o = int(near[c // 3, (c % 3 + 2) % 3])
            chain = [a] + loose[on][np.argsort(t[on])].tolist() + [b]
            split[face] = [x for i in range(len(chain) - 1) for x in (chain[i], chain[i + 1], o)]
    if not split:
        return (faces, *per_face)
    old = np.fromiter(split, dtype=np.int64)
    new = [np.asarray(split[i], dtype=np.int64).reshape(-1, 3) for i in old.tolist()]
    # each split face's first part in its place, the others after every face: the
    # arrays are copied once, not masked and joined (flower n = 7: 2.26M faces)
    out = np.concatenate([faces] + [n[1:] for n in new])
    out[old] = [n[0] for n in new]
    owner = np.repeat(old, [len(n) - 1 for n in new])
    return (out, *(np.concatenate([a, a[owner]]) for a in per_face))


def _snap(v: np.ndarray) -> np.ndarray:
    """(v, 3) float64 -> float32 positions on the grid."""
    s = v / GRID
    np.round(s, out=s)
    s *= GRID
    return s.astype(np.float32)


def _arrays(mm, sources: Sources | None, copies: int,
            placement: tuple[np.ndarray, np.ndarray] | None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(v, 3) float64 positions, (f, 3) int64 faces, and (f,) int64 original ID,
    source and section of a manifold3d Mesh64 (see :func:`from_manifold`)."""
    verts, faces = _geometry(mm)
    run_ids, per_run, motion = _runs(mm)
    run_source, run_section = _run_meta(run_ids, motion, sources, copies, placement)
    return (verts, faces, np.repeat(run_ids, per_run), np.repeat(run_source, per_run),
            np.repeat(run_section, per_run))


def _geometry(mm) -> tuple[np.ndarray, np.ndarray]:
    """(v, 3) float64 positions and (f, 3) int64 faces of a manifold3d Mesh64."""
    return (np.asarray(mm.vert_properties, dtype=np.float64)[:, :3],
            np.asarray(mm.tri_verts, dtype=np.int64).reshape(-1, 3))


def _runs(mm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r,) int64 original ID and (r,) int64 triangle count of each run of a Mesh64
    that holds triangles, and (r, 4, 3) float64 its transform (rows: the images of x,
    y, z, then the translation)."""
    run_ids = np.asarray(mm.run_original_id, dtype=np.int64)
    per_run = np.diff(np.asarray(mm.run_index, dtype=np.int64)) // 3
    motion = np.asarray(mm.run_transform, dtype=np.float64)
    # manifold3d 3.5 gives each run's 3 x 4 matrix column by column, (r, 4, 3);
    # 4.0 gives the matrices themselves, (r, 3, 4)
    motion = motion.transpose(0, 2, 1) if motion.shape[1:] == (3, 4) else motion.reshape(-1, 4, 3)
    # a split keeps every run of what it split, with triangles or not: the flower
    # n = 7's core held 504 of its 46,890, and naming the rest took 0.14 s
    keep = per_run > 0
    if keep.all():
        return run_ids, per_run, motion
    return run_ids[keep], per_run[keep], motion[keep]


def _run_meta(run_ids: np.ndarray, motion: np.ndarray, sources: Sources | None, copies: int,
              placement: tuple[np.ndarray, np.ndarray] | None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(r,) int64 source and (r,) int64 section of each run (see :func:`_runs`)."""
    run_source = _run_sources(run_ids, sources)
    run_section = np.zeros(len(run_ids), dtype=np.int64)
    if copies > 1 and len(run_ids):
        # run_transform rows: the images of x, y, z; undo the later whole-solid rotation
        r = placement[0] if placement is not None else np.eye(3)
        rot = np.einsum("ij,rkj->rki", r.T, motion[:, :3])
        angle = np.degrees(np.arctan2(rot[:, 0, 1], rot[:, 0, 0])) % 360.0
        run_section = np.round(angle / (360.0 / copies)).astype(np.int64) % copies
    if sources is not None and sources.kept is not None:
        n = len(sources.kept)
        cap = (run_source >= 0) & (run_source < n)
        run_source[cap], run_section[cap] = _stand_for(run_source[cap], motion[cap],
                                                       sources, copies, placement)
        if sources.plates is not None:
            plate = run_source >= n
            k, run_section[plate] = _stand_for(run_source[plate] - n, motion[plate], sources,
                                               copies, placement, plates=True)
            run_source[plate] = n + k
    return run_source, run_section


def collapse_slivers(solid: m3d.Manifold) -> m3d.Manifold:
    """``solid`` without slivers thinner than the grid, which fold or pinch when rounded to it.

    manifold3d's simplify keeps the solid manifold and the original IDs, and moves
    the surface by about the grid step. Measured on the flower n = 6: 34 non-manifold
    edges and 114 crossing faces after rounding -> 36 crossing faces, all mendable.
    """
    return solid.simplify(GRID)


def weld(verts: np.ndarray, faces: np.ndarray, source: np.ndarray | None = None,
         section: np.ndarray | None = None) -> Mesh:
    """Merge equal float32 positions, as STL readers do, and drop the faces that collapse.

    verts : (v, 3) float32; faces : (f, 3) int; source, section : (f,) int64 or None.
    """
    f = len(faces)
    source = np.full(f, -1, dtype=np.int64) if source is None else source
    section = np.zeros(f, dtype=np.int64) if section is None else section
    verts, first = _merge_equal(verts)
    return _compacted(verts, first[np.asarray(faces, dtype=np.int64)], source, section)[0]


def _merge_equal(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, 3) float32 positions (-0.0 as 0.0) and (v,) int64 the first vertex at each
    one's position."""
    verts = np.asarray(verts, dtype=np.float32) + np.float32(0.0)  # -0.0 is 0.0
    return verts, _first_equal(verts)


def _compacted(verts: np.ndarray, faces: np.ndarray, source: np.ndarray,
               section: np.ndarray, *per_face: np.ndarray) -> tuple:
    """The Mesh of welded ``faces`` without the ones that collapsed or the unused
    vertices, and each of ``per_face`` (f,) without those faces."""
    keep = _proper(faces)
    if not keep.all():
        faces, source, section = faces[keep], source[keep], section[keep]
        per_face = tuple(a[keep] for a in per_face)
    used, faces = compact(faces, len(verts))
    return (Mesh(verts[used].astype(np.float64), faces, source, section), *per_face)


def _first_equal(verts: np.ndarray) -> np.ndarray:
    """(v,) int64: for each position of (v, 3) float32, the first vertex at the same one.

    Positions are grouped by a hash of their bits, sorted (stably, so the first of a
    group comes first), each half of the hash's range on a thread of its own (numpy's
    sort lets go of the GIL: flower n = 7, 1.1M positions, 0.25-0.30 s with np.unique
    on one core, 0.10-0.13 s), and the grouping verified.
    """
    bits = verts.view(np.uint32).astype(np.uint64)
    key = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15) ^ bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F) \
        ^ bits[:, 2] * np.uint64(0x165667B19E3779F9)
    del bits
    high = key >= np.uint64(1 << 63)
    first = np.empty(len(key), dtype=np.int64)
    for at, firsts in two_at_a_time(lambda at: (at, _firsts(key[at], at)),
                                    [np.flatnonzero(~high), np.flatnonzero(high)]):
        first[at] = firsts
    if not np.array_equal(verts[first], verts):  # a hash collision: group exactly
        _, index, inverse = np.unique(verts, axis=0, return_index=True, return_inverse=True)
        first = index[inverse.reshape(-1)].astype(np.int64)
    return first


def _firsts(key: np.ndarray, index: np.ndarray) -> np.ndarray:
    """(k,) int64: for each of ``key`` (k,), the first of ``index`` (k,) increasing with
    the same key."""
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    start = np.empty(len(ordered), dtype=bool)
    start[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=start[1:])
    out = np.empty(len(key), dtype=np.int64)
    out[order] = index[order][start][np.cumsum(start) - 1]
    return out


def _proper(faces: np.ndarray) -> np.ndarray:
    """(f,) bool: faces (f, 3) with three different vertices."""
    return (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])


def compact(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(u,) int64 the vertices ``faces`` (f, 3) use, sorted, and (f, 3) int64 the faces
    renumbered to them."""
    used = np.bincount(faces.reshape(-1), minlength=n_vertices) > 0
    number = np.cumsum(used) - 1
    return np.flatnonzero(used), number[faces].astype(np.int64, copy=False)


def collapse_near(mesh: Mesh, faces: np.ndarray, radius: float) -> tuple[Mesh, np.ndarray]:
    """Merge the vertices closer than ``radius`` around ``faces``, and drop what collapses.

    Rounding a union's vertices to the grid can fold or pinch the tiny triangles
    where several capsule surfaces meet in one spot (a few per million triangles,
    microns across), and can close a thin pocket into a fin: two faces on the same
    three vertices, back to back. Merging each cluster of close vertices into one of
    them (every vertex is a grid point, so the result stays on the grid) removes
    folds and moves the surface by less than ``radius``; a fin encloses nothing and
    both its faces go. Only the vertices of ``faces`` and of the faces around them
    are merged; the caller verifies the result.

    faces : (k,) int64 indices of the faces to mend.
    Returns the mended mesh and (s,) int64 indices in it of the faces that moved or
    were among ``faces`` (what :func:`checks.measure`'s ``near`` needs).
    """
    from .kdtree import cKDTree

    f = mesh.faces
    faces = np.asarray(faces, dtype=np.int64)
    around = np.isin(f, np.unique(f[faces])).any(axis=1)
    region = np.unique(f[around])
    pairs = cKDTree(mesh.vertices[region]).query_pairs(radius, output_type="ndarray")
    return _merged(mesh, region[pairs[:, 0]], region[pairs[:, 1]], faces)


def collapse_short(mesh: Mesh) -> Mesh:
    """``mesh`` with its edges between neighbouring grid points collapsed (no
    coordinate more than one step apart), and what collapses dropped.

    Rounding leaves such edges where manifold3d's vertices lay closer than the grid:
    their triangles are needles less than a step high, which survive collapse_slivers
    (it takes edges shorter than one step) and fold against the faces they lean on
    (ABOP 1.24a n = 6: 8 needles, 40 crossing faces; 2.8: 5; 1.25: 19 -> 3).
    Each vertex moves onto a neighbouring grid point, at most 1.7 steps (26 nm) away
    where such edges do not chain (1.24a n = 6: 426 merges, each of two vertices);
    the caller verifies the result, as ever.
    """
    v, f = mesh.vertices, mesh.faces
    g = f[:, [1, 2, 0]]  # edge k of a face runs from corner k to k + 1
    short = np.ones(f.shape, dtype=bool)
    for axis in range(3):
        x = v[:, axis]
        # grid values differ by whole steps, exactly
        short &= np.abs(np.take(x, g) - np.take(x, f)) < 1.5 * GRID
    if not short.any():
        return mesh
    return _merged(mesh, f[short], g[short], np.zeros(0, dtype=np.int64))[0]


def flat_bed(mesh: Mesh) -> Mesh:
    """``mesh`` with the faces on its lowest plane made again, as one triangulation
    of their outline (manifold3d's ``triangulate``), where all of them are faces of
    no capsule (source -1, the faces of a cut).

    A base cut in parts before their union (union.shared) leaves on the bed the cut
    faces of every part, split where the parts meet: ABOP 1.24c 42,524 triangles
    where one cut of the whole leaves 7,310, and on 1.24a n = 5 edges of four faces
    once rounded. The outline keeps its vertices and edges, so the mesh stays closed
    around it. Without one clean outline (a vertex on two of its loops, or a face off
    the bed touching a vertex inside it), or where the triangulation does not cover
    it whole, the mesh is given back as it is, and the caller's checks decide.
    """
    v, f = mesh.vertices, mesh.faces
    if not len(f):
        return mesh
    on = v[:, 2] == v[:, 2].min()
    is_bed = on[f[:, 0]] & on[f[:, 1]] & on[f[:, 2]]
    bed = np.flatnonzero(is_bed)
    if not len(bed) or np.any(mesh.source[bed] != -1):
        return mesh
    nv = len(v)
    tail, head = _edges(f[bed])
    out = _open(tail, head, nv)  # the outline
    inside = np.setdiff1d(tail, tail[out])
    tail, head = tail[out], head[out]
    if len(np.unique(tail)) != len(tail):
        return mesh  # a vertex where the outline touches itself
    above = np.zeros(nv, dtype=bool)
    above[f[~is_bed]] = True
    if above[inside].any():
        return mesh  # the surface comes down onto the bed inside it: a pinch
    after = dict(zip(tail.tolist(), head.tolist()))
    loops: list[list[int]] = []
    for start in tail.tolist():
        if start not in after:
            continue
        loop = [start]
        w = after.pop(start)
        while w != start:
            if w not in after:
                return mesh  # the outline does not close
            loop.append(w)
            w = after.pop(w)
        # the bed faces down: seen from above its outline runs clockwise round the
        # outside and counter-clockwise round holes, the other way from triangulate's
        loops.append(loop[::-1])
    corner = np.concatenate([np.asarray(loop, dtype=np.int64) for loop in loops])
    polygons = [v[loop, :2] for loop in loops]
    made = np.asarray(m3d.triangulate(polygons), dtype=np.int64).reshape(-1, 3)
    # a triangulation of outlines round r regions with h holes and no vertex inside
    # has (outline vertices) + 2 h - 2 r triangles: anything else left a gap
    ccw = np.array([_signed_area(p) > 0.0 for p in polygons])
    if len(made) != len(corner) + 2 * int(np.sum(~ccw)) - 2 * int(np.sum(ccw)):
        return mesh
    new = corner[made][:, ::-1]  # facing down again
    keep = np.ones(len(f), dtype=bool)
    keep[bed] = False
    faces = np.vstack([f[keep], new])
    used, faces = compact(faces, nv)
    return Mesh(v[used], faces, np.concatenate([mesh.source[keep], np.full(len(new), -1)]),
                np.concatenate([mesh.section[keep], np.zeros(len(new), dtype=np.int64)]))


def _signed_area(p: np.ndarray) -> float:
    """Area of the polygon of (k, 2) points ``p``, positive where they run counter-clockwise."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _merged(mesh: Mesh, a: np.ndarray, b: np.ndarray, faces: np.ndarray
            ) -> tuple[Mesh, np.ndarray]:
    """``mesh`` with vertex ``a[i]`` merged with ``b[i]`` ((k,) int64 each), each cluster
    so joined into its lowest-numbered vertex, and the faces that collapse dropped (fins
    too, see :func:`collapse_near`); and (s,) int64 the faces that moved or were among
    ``faces`` (k,), numbered in it."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = mesh.faces
    nv = len(mesh.vertices)
    _, label = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(nv, nv)),
                                    directed=False)
    keep_vertex = np.full(label.max() + 1, nv)
    np.minimum.at(keep_vertex, label, np.arange(nv))
    merged = keep_vertex[label][f]
    suspect = (merged != f).any(axis=1)
    suspect[faces] = True
    ok = _proper(merged)
    ok[_fins(merged, np.flatnonzero(suspect & ok))] = False
    if ok.all() and not len(a):
        return mesh, faces
    used, faces_ok = compact(merged[ok], nv)
    return (Mesh(mesh.vertices[used], faces_ok, mesh.source[ok], mesh.section[ok]),
            np.flatnonzero(suspect[ok]))


def _fins(faces: np.ndarray, among: np.ndarray) -> np.ndarray:
    """(k,) int64 faces of ``among`` that another of them covers back to back
    (the same three vertices, the opposite orientation)."""
    tri = faces[among]
    key = np.sort(tri, axis=1)
    order = np.lexsort(key.T[::-1])
    key, tri, idx = key[order], tri[order], among[order]
    same = np.flatnonzero((key[1:] == key[:-1]).all(axis=1))
    # a cyclic shift of the same orientation keeps the sorted triple's parity
    parity = lambda t: ((t[:, 0] < t[:, 1]).astype(int) + (t[:, 1] < t[:, 2])  # noqa: E731
                        + (t[:, 2] < t[:, 0])) % 2
    back = same[parity(tri[same]) != parity(tri[same + 1])]
    return np.unique(np.concatenate([idx[back], idx[back + 1]]))
