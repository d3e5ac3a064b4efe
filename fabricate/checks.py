"""Printability checks of a mesh: its topology (edge and vertex counts, in numpy) and
self-intersections (pymeshlab, an implementation independent of ours)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from . import crossings, meshlab
from .errors import GeometryError
from .mesh import Mesh, compact, cross, row_max, row_min

# Faces a measure need not test for crossings, and the face each is the image of
# (see :func:`measure`, symmetry.covered): two (k,) int64 arrays.
Skip = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Verification:
    """What was measured on a mesh. ``ok`` is the verdict."""

    triangles: int
    boundary_edges: int
    non_manifold_edges: int
    non_manifold_vertices: int
    flipped_edges: int  # edges both faces run the same way: a face turned inside out
    self_intersecting_faces: int
    volume_mm3: float
    bodies: int
    genus: int
    bad_faces: tuple[int, ...]  # faces that cross others or lie on any fault above

    @property
    def watertight(self) -> bool:
        return self.boundary_edges == 0 and self.non_manifold_edges == 0

    @property
    def sound(self) -> bool:
        """Closed, manifold and oriented; self-intersections allowed (they may be mended)."""
        return self.watertight and self.non_manifold_vertices == 0 and self.flipped_edges == 0

    @property
    def clean(self) -> bool:
        """Closed, manifold and free of self-intersections (bodies not counted)."""
        return self.sound and self.self_intersecting_faces == 0

    @property
    def defects(self) -> int:
        """Faults a closed mesh can have: non-manifold edges and vertices, flipped edges,
        self-intersecting faces."""
        return (self.non_manifold_edges + self.non_manifold_vertices + self.flipped_edges
                + self.self_intersecting_faces)

    @property
    def ok(self) -> bool:
        return self.clean and self.volume_mm3 > 0 and self.bodies == 1

    def problems(self) -> list[str]:
        """Human-readable reasons why ``ok`` is false (empty when it is true)."""
        out = []
        if self.boundary_edges:
            out.append(f"{self.boundary_edges} open (boundary) edges")
        if self.non_manifold_edges:
            out.append(f"{self.non_manifold_edges} non-manifold edges")
        if self.non_manifold_vertices:
            out.append(f"{self.non_manifold_vertices} non-manifold vertices")
        if self.flipped_edges:
            out.append(f"{self.flipped_edges} edges where the two faces disagree on orientation")
        if self.self_intersecting_faces:
            out.append(f"{self.self_intersecting_faces} self-intersecting faces")
        # an open mesh's volume is not measured (nan): its edges above say why
        if self.volume_mm3 <= 0:
            out.append(f"volume {self.volume_mm3:.6g} mm³ is not positive")
        if self.bodies != 1:
            out.append(f"{self.bodies} separate bodies instead of one")
        return out


def measure(mesh: Mesh, near: np.ndarray | None = None,
            then: Callable[[Topology], object] | None = None,
            crossed: Callable[[], object] | None = None,
            skip: Skip | Callable[[], Skip] | None = None) -> Verification:
    """Measure the topology, self-intersections and volume of ``mesh``.

    near : (k,) int64 face indices, optional
        Test for self-intersections only these faces and every face whose box meets
        theirs. For a mesh changed in place after a full measure (mending), when
        ``near`` holds every changed face and every face found crossing before: any
        other pair was measured free of crossings already, and a face can only cross
        one its box meets. Topology and volume are always measured on the whole mesh.
    then : called with the topology once it is counted, while the crossing tests go on:
        for work that should share the cores with them, but not add its memory to
        the topology's (the build's peak).
    crossed : called as soon as a crossing is found (once or more), while the
        tests go on: work started by ``then`` may stop there.
    skip : ((k,) int64, (k,) int64), or a function giving them, optional (without ``near``)
        Faces not tested for self-intersections, and for each a tested face that
        crosses another exactly where it does (symmetry.covered): a skipped face is
        reported where that one is. A function is called once the topology is being
        counted, so that the two share the cores.
    """
    if len(mesh.faces) == 0:
        return Verification(0, 0, 0, 0, 0, 0, 0.0, 0, 0, ())

    def count() -> tuple[Topology, float]:
        topo = topology(mesh)
        if then is not None:
            then(topo)
        # measured here, beside the crossing tests, not after them (flower n = 7: 0.1 s)
        closed = topo.boundary_edges == 0 and topo.non_manifold_edges == 0
        return topo, enclosed_volume(mesh) if closed else float("nan")

    def skipped() -> Skip | None:
        return skip() if callable(skip) else skip

    if len(mesh.faces) < PARALLEL_FACES or _workers() < 2:
        # small: one after the other (two threads wanting the GIL for small numpy
        # steps trade it every 5 ms; 3,000 small fuzz builds took 15 % longer)
        topo, volume = count()
        crossing = _crossing(mesh, near, None, crossed, skipped())
    else:
        # the topology (numpy, one core) is counted while pymeshlab tests the boxes:
        # it takes the first worker, the boxes the other and then both (flower n = 6:
        # 1.4 s of topology and 4.3 s of crossing tests one after the other)
        with ThreadPoolExecutor(_workers()) as pool:
            counted = pool.submit(count)
            crossing = _crossing(mesh, near, pool, crossed, skipped())
            topo, volume = counted.result()
    return Verification(
        triangles=len(mesh.faces),
        boundary_edges=topo.boundary_edges,
        non_manifold_edges=topo.non_manifold_edges,
        non_manifold_vertices=topo.non_manifold_vertices,
        flipped_edges=topo.flipped_edges,
        self_intersecting_faces=int(len(crossing)),
        volume_mm3=volume,
        bodies=topo.bodies,
        genus=topo.genus,
        bad_faces=tuple(int(i) for i in np.union1d(crossing, topo.bad_faces)),
    )


@dataclass(frozen=True)
class Topology:
    """Edge and vertex structure of a triangle mesh, as a slicer's reader sees it.

    An edge belongs to one face (boundary), two (manifold) or more (non-manifold);
    a flipped edge is one that two faces run the same way (a face turned inside
    out); a non-manifold vertex is one where separate fans of faces touch (a
    pinch). ``non_manifold_vertices`` and ``genus`` are counted only where every
    edge is manifold and oriented (else 0 and -1). ``bad_faces`` (k,) int64: the
    faces on any of these.
    """

    boundary_edges: int
    non_manifold_edges: int
    flipped_edges: int
    non_manifold_vertices: int
    bodies: int
    genus: int
    bad_faces: np.ndarray


# Edge keys (below nv²) and corners (below 3 f) share one unsigned word where both fit.
PACKED_BITS = 64


def topology(mesh: Mesh) -> Topology:
    """Count boundary, non-manifold and flipped edges, pinched vertices, bodies and genus.

    pymeshlab's topological measures were replaced by these counts: on the same
    mesh they changed from call to call within one process (5, then 20 non-manifold
    edges on a mesh with 5 edges of four faces).

    Corner c = 3 i + k of face i runs the directed edge f[i, k] -> f[i, k + 1].
    Around a vertex v of a closed, oriented mesh, the corner leaving v continues,
    across the edge that comes into v in its face, to the corner on the other side
    of that edge, which leaves v too; following that step from every corner splits
    the corners into cycles, one per fan, and a vertex with more than one fan is a
    pinch.
    """
    from scipy.sparse import coo_matrix, csr_matrix
    from scipy.sparse.csgraph import connected_components

    f = mesh.faces
    nv, nc = len(mesh.vertices), 3 * len(f)
    # int32 indices, in-place keys, and every array freed once used: this runs on the
    # largest mesh of a build, where its arrays were the build's peak memory (flower
    # n = 7: +450 MB over the mesh)
    small = np.int32 if max(nv, nc + 1) < 2 ** 31 else np.int64
    tail = f.reshape(-1).astype(small)
    head = f[:, [1, 2, 0]].reshape(-1).astype(small)
    undirected = np.minimum(tail, head).astype(np.int64)
    undirected *= nv
    undirected += np.maximum(tail, head)
    bits = nc.bit_length()
    if (nv * nv).bit_length() + bits <= PACKED_BITS:
        # the corner in the key's low bits: a plain sort of one array gives the stable
        # order and the sorted keys (flower n = 7: 0.30 -> 0.21 s with the unpacking)
        packed = undirected.astype(np.uint64)
        del undirected
        packed <<= np.uint64(bits)
        packed |= np.arange(nc, dtype=np.uint64)
        packed.sort()
        order = (packed & np.uint64((1 << bits) - 1)).astype(np.int64)
        packed >>= np.uint64(bits)
        u = packed.view(np.int64)
        del packed
    else:
        order = np.argsort(undirected, kind="stable")
        u = undirected[order]
        del undirected
    first = np.flatnonzero(np.r_[True, u[1:] != u[:-1]])
    del u
    edges = len(first)
    per_edge = np.diff(np.r_[first, nc])
    del first
    boundary, non_manifold = int(np.sum(per_edge == 1)), int(np.sum(per_edge > 2))
    bad = [order[np.repeat((per_edge == 1) | (per_edge > 2), per_edge)] // 3]
    del per_edge
    twin = None
    if boundary == 0 and non_manifold == 0:
        a, b = order[0::2], order[1::2]  # the two corners along each edge
        twin = np.empty(nc, dtype=small)
        twin[a], twin[b] = b, a
        same = tail[a] == tail[b]
        flipped = int(np.count_nonzero(same))
        bad.append(np.concatenate([a[same], b[same]]) // 3)
        del a, b, same
    else:
        directed = np.sort(tail.astype(np.int64) * nv + head)
        flipped = int(np.count_nonzero(directed[1:] == directed[:-1]))
        del directed
    del order, head
    used = np.zeros(nv, dtype=bool)  # a scatter: bincount converts int32 (n = 7: 0.08 s)
    used[tail] = True
    pinched, genus, bodies = 0, -1, None
    if twin is not None and flipped == 0:
        # faces across an edge are one body; faces at one vertex are joined through
        # its fan unless the vertex is a pinch. The twin graph is symmetric, so its
        # strong components are its components, found without a transpose.
        bodies = connected_components(
            csr_matrix((np.ones(nc, dtype=np.int8), twin // 3,
                        np.arange(0, nc + 1, 3, dtype=small)), shape=(len(f), len(f))),
            directed=True, connection="strong")[0]
        corner = np.arange(nc, dtype=small)
        into = corner - corner % 3 + (corner + 2) % 3  # the corner before c
        del corner
        # one successor per corner: the cycles are the strongly connected components,
        # which scipy finds without the transpose an undirected graph needs
        successor = twin[into]
        del into, twin
        n_fans, fan = connected_components(
            csr_matrix((np.ones(nc, dtype=np.int8), successor, np.arange(nc + 1, dtype=small)),
                       shape=(nc, nc)), directed=True, connection="strong")
        del successor
        fan_vertex = np.zeros(n_fans, dtype=np.int64)
        fan_vertex[fan] = tail
        del fan
        fans = np.bincount(fan_vertex, minlength=nv)
        pinch = np.flatnonzero(fans > 1)
        pinched = len(pinch)
        if pinched:
            bad.append(np.flatnonzero(np.isin(f, pinch).any(axis=1)))
            bodies = None  # bodies touching at a pinch are one
        else:
            # Euler's formula for closed orientable surfaces: V - E + F = 2 (C - g)
            genus = bodies - (int(np.count_nonzero(used)) - edges + len(f)) // 2
    if bodies is None:
        head = f[:, [1, 2, 0]].reshape(-1).astype(small)
        _, part = connected_components(
            coo_matrix((np.ones(nc, dtype=np.int8), (tail, head)), shape=(nv, nv)),
            directed=False)
        bodies = int(np.count_nonzero(np.bincount(part[used])))
    return Topology(boundary, non_manifold, flipped, pinched, bodies, genus,
                    np.unique(np.concatenate(bad)))


# Below this many faces one pymeshlab call is as fast as splitting the work (at 100,000,
# builds of 57,000-93,000 faces took 10-11 % longer: ABOP 1.24f, 2.6, a random plant
# whose star joints made 5 s of tests; fuzz builds of a few hundred faces test in one).
PARALLEL_FACES = 20_000
# ... and the faces are split into this many boxes per worker: pymeshlab's test is
# faster on smaller meshes, and on compact boxes more than on slabs (flower n = 7,
# 2 workers: 8 slabs across x 4.4 s; boxes 8 3.8 s, 16 3.5 s, 32 3.6 s; n = 5 1.2
# s in slabs, 1.0 s in 16 boxes).
BOXES_PER_WORKER = 8


def _workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1


def _crossing(mesh: Mesh, near: np.ndarray | None, pool: ThreadPoolExecutor | None,
              crossed: Callable[[], object] | None = None,
              skip: Skip | None = None) -> np.ndarray:
    """(c,) int64 sorted faces that cross another (all faces, or ``near``'s region),
    tested in boxes on ``pool``'s threads (None: in one piece here); ``crossed()`` as
    soon as any are found. ``skip``: see :func:`measure`."""
    tested = np.arange(len(mesh.faces))
    skipped, image = skip if skip is not None and near is None else (tested[:0], tested[:0])
    if near is not None:
        groups: Iterable[np.ndarray] = [meeting_boxes(mesh, np.asarray(near, dtype=np.int64))]
    else:
        if len(skipped):
            tested = np.setdiff1d(tested, skipped, assume_unique=True)
        # pymeshlab lets go of the GIL, so boxes are tested in parallel
        groups = [tested] if pool is None else _boxes(mesh, tested,
                                                      BOXES_PER_WORKER * _workers())
    here = pool is None or near is not None  # one group, tested on this thread

    def results() -> Iterator[np.ndarray]:
        if here:
            yield from (_crossing_among(mesh, faces) for faces in groups)
            return
        # each box is tested as soon as it is cut, while the next are cut here (flower
        # n = 7: a core waited 0.25 s for all 16)
        for done in as_completed([pool.submit(_crossing_among, mesh, box) for box in groups]):
            yield done.result()

    found = []
    for faces in results():
        found.append(faces)
        if len(faces) and crossed is not None:
            crossed()
    # what pymeshlab reports, kept where an exact test agrees (crossings.py)
    out = crossings.confirmed(mesh.vertices, mesh.faces, np.unique(np.concatenate(found)))
    if len(out) and len(skipped):
        # the skipped faces that cross: those whose images do (testing every face
        # instead, the flower n = 5 at 0.1 mm, which has 4 folds to mend, was
        # measured in 2.3 s, not 0.8)
        out = np.union1d(out, skipped[np.isin(image, out)])
    return out


def _boxes(mesh: Mesh, faces: np.ndarray, n: int) -> Iterator[np.ndarray]:
    """``faces`` (k,) int64 in about ``n`` groups, each given as soon as it is cut: space
    halved, again and again, at the median face centre across its longest extent,
    each face in every half its box reaches into. Two faces cross at some point p;
    the box holding p holds both."""
    if n < 2 or len(faces) < 2:
        yield faces
        return
    # every face's box once, in float32 (the positions are float32 values), an axis at
    # a time: the corners of all faces at once were 160 MB at 2M faces
    f = np.take(mesh.faces, faces, axis=0)
    lo, hi = zip(*(_span(mesh.vertices[:, axis].astype(np.float32), f) for axis in range(3)))
    del f
    yield from _halves(faces, list(lo), list(hi), n)


def _halves(faces: np.ndarray, lo: list[np.ndarray], hi: list[np.ndarray],
            n: int) -> Iterator[np.ndarray]:
    """:func:`_boxes` of ``faces`` (k,) with their boxes' lower and upper sides ``lo``
    and ``hi`` (three (k,) float32 arrays each)."""
    if n < 2 or len(faces) < 2:
        yield faces
        return
    extent = [float(h.max()) - float(l.min()) for l, h in zip(lo, hi)]
    axis = int(np.argmax(extent))  # the first of equally long ones
    cut = np.median((lo[axis] + hi[axis]) / 2.0)
    for half, m in ((lo[axis] <= cut, n // 2), (hi[axis] >= cut, n - n // 2)):
        yield from _halves(faces[half], [l[half] for l in lo], [h[half] for h in hi], m)


def _crossing_among(mesh: Mesh, faces: np.ndarray) -> np.ndarray:
    """(c,) int64 sorted faces of ``faces`` that cross another of them."""
    if not len(faces):
        return faces
    # only the vertices these faces use: a re-check around a few mended faces would
    # otherwise copy every vertex of the mesh into pymeshlab
    used, local = compact(np.take(mesh.faces, faces, axis=0), len(mesh.vertices))
    ms = meshlab.MeshSet()
    ms.add_mesh(meshlab.Mesh(vertex_matrix=mesh.vertices[used],
                             face_matrix=local.astype(np.int32)))
    ms.apply_filter("compute_selection_by_self_intersections_per_face")
    return faces[np.flatnonzero(ms.current_mesh().face_selection_array())]


def _span(coord: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k,) lowest and (k,) highest of one coordinate ``coord`` (v,) over the corners of
    each of ``faces`` (k, 3)."""
    x = np.take(coord, faces)
    return row_min(x), row_max(x)


def meeting_boxes(mesh: Mesh, faces: np.ndarray) -> np.ndarray:
    """(r,) int64 sorted indices of ``faces`` and every face whose bounding box meets theirs."""
    from scipy.sparse.csgraph import connected_components
    from .kdtree import cKDTree

    if not len(faces):
        return np.zeros(0, dtype=np.int64)
    v, f = mesh.vertices, mesh.faces
    lo_x, hi_x = _span(v[:, 0], f)
    mine = np.take(v, np.take(f, faces, axis=0), axis=0)
    lo, hi = mine.min(axis=1), mine.max(axis=1)
    # one box test per cluster of nearby faces, over the faces its x range meets only
    # (the boxes of every face, 150 MB at 2M faces, cost more than the test itself)
    centres = cKDTree((lo + hi) / 2.0)
    _, label = connected_components(centres.sparse_distance_matrix(
        centres, 1.0, output_type="coo_matrix"), directed=False)
    hit = np.zeros(len(f), dtype=bool)
    for c in range(label.max() + 1):
        c_lo, c_hi = lo[label == c].min(axis=0), hi[label == c].max(axis=0)
        slab = np.flatnonzero((lo_x <= c_hi[0]) & (hi_x >= c_lo[0]))
        t = np.take(v, np.take(f, slab, axis=0), axis=0)
        meet = np.all(t.min(axis=1) <= c_hi, axis=1) & np.all(t.max(axis=1) >= c_lo, axis=1)
        hit[slab[meet]] = True
    hit[faces] = True
    return np.flatnonzero(hit)


def enclosed_volume(mesh: Mesh) -> float:
    """Signed volume (mm³) a closed mesh encloses: positive when its faces point outwards.

    The divergence theorem over the faces, as pymeshlab's geometric measures compute
    it; those also compute inertia, centroid and areas, 2 s of the 6 s check on a
    900k-triangle union, and only the volume is used.
    """
    # a chunk of faces at a time: the three corner arrays of all of them were this
    # check's peak (flower n = 7: +160 MB at 2.3M faces)
    total = 0.0
    for _, _, tri in mesh.corner_chunks():
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        total += float(np.einsum("ij,ij->", a, cross(b, c)))
    return total / 6.0


def verify(mesh: Mesh) -> Verification:
    """Measure ``mesh`` and raise :class:`GeometryError` unless it is one closed, clean solid."""
    v = measure(mesh)
    if not v.ok:
        raise GeometryError("the mesh is not printable: " + "; ".join(v.problems()))
    return v
