"""Repeated sub-structures of a D0L derivation, so each is unioned once.

After n rewrites of a D0L system every module X of the string from k steps
before has become the same substring, X rewritten k times; the turtle draws it
wherever X stood, moved and turned with the turtle. The seed flower at n = 6 is
five moved copies of one drawing of F rewritten five times, each of those five
of F rewritten four times, and so on: one section of 7,813 kept capsules is
built from ten. A batched union of all capsules redoes each sub-structure
everywhere it appears (manifold3d's union costs about the triangles times the
depth of its merge tree); unioning each once and placing rigid copies costs
about the triangles of the result (flower n = 6: 25 s -> 2.3 s).

What is built is still exactly the kept capsules of :mod:`reduce`: a
placement is used as a copy only when every kept capsule inside it is, to
1e-7 mm, the image under one rigid motion of the kept capsule in the same place
of a representative placement of that sub-structure (same radius and facets).
Merged trunks that run across placements, capsules absorbed in one place and
not in another, tropism, ``$``: any of these make placements differ, and those
are then built from their own capsules, as without this module. A shared solid
that is an earlier one under one more motion is made as that one moved
(:func:`_as_moved`): each such step adds at most 1e-7 mm. The copy's
polygonal capsules are turned with it, so its facets differ from the ones built
in place, within the same tolerance. Depth and colour may differ: once meshed,
every placed capsule's triangles are named after the kept capsule they stand for
(mesh.Sources, from each copy's motion), whose colour they then take.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lsystem import Grammar
from .segments import Polygons, Segments

# Derivations with this many placements (the tree's nodes) or more are not walked:
# the walk is Python, about 0.7 µs a placement; the count is known from the grammar.
MAX_NODES = 400_000
# Two placements are copies when their capsules' end points agree to this (mm).
EPS = 1e-7
# Different kept contents tried per sub-structure before the rest are built in place
# (ABOP 1.24c, whose trunks merge across placements: 4 -> 1,575 of 2,642 capsules
# built, 9.2-9.5 s; 16 -> 797, 7.7-7.8 s; the flower needs 2).
MAX_CLASSES = 16
# Drawn segments of a placement used to fit its rigid motion (the fit is checked on
# every kept capsule afterwards).
FIT_SEGMENTS = 32


@dataclass(frozen=True)
class Item:
    """One part of a union: kept capsule ``index`` (``group`` -1; from the number of
    kept capsules on, the plate of polygon ``index`` minus that number), or shared
    solid ``group`` moved by ``transform`` ((3, 4) float64, columns the images of x,
    y, z and the translation; None: where it was built)."""

    index: int
    group: int = -1
    transform: np.ndarray | None = None


@dataclass(frozen=True)
class Shared:
    """How to union one section's kept capsules, shared sub-structures built once.

    Attributes
    ----------
    groups : tuple of tuple of Item
        The shared solids, each the union of its items; a group's items refer only
        to groups before it.
    root : tuple of Item
        The section: the union of these.
    build : (b,) int64
        Sorted kept capsules the items use; the others are only present as copies
        (plates are all made, and used where the items say).
    copies : int
        Items that place a shared solid somewhere other than where it was built.
    plates : bool
        Whether the items hold the section's plates (Placements.polygons); if not,
        they are joined to the section's own union.
    """

    groups: tuple[tuple[Item, ...], ...]
    root: tuple[Item, ...]
    build: np.ndarray
    copies: int
    plates: bool = False


@dataclass(frozen=True)
class Placements:
    """Where a D0L derivation places each sub-structure (:class:`_Tree`), and for each
    one placed more than once the rigid motions that best take its first placement
    onto the others (:class:`_Group`). Read off the drawn segments alone, before they
    are reduced: found while they are (flower n = 7: 0.13 s of fits beside 0.43 s).
    ``polygons``: the section's polygons where each ``}`` of the derived string closed
    one (the tree's polygon ranges then name them), else None: their plates are then
    not shared, but joined to the section's own union."""

    tree: _Tree
    groups: tuple[_Group, ...]
    polygons: Polygons | None = None


@dataclass(frozen=True)
class _Group:
    """The placements of one sub-structure: ``nodes`` (g,) int64 in the tree, in
    drawing order; ``points`` (g, 2q + c, 3) float64 the ends of q of the drawn
    segments of each, then c of its polygons' corners (where Placements.polygons
    are named), the same ones in each; ``first`` :func:`_fit` of the first onto each."""

    nodes: np.ndarray
    points: np.ndarray
    first: tuple[np.ndarray, np.ndarray, np.ndarray]


def placements(axiom: str, grammar: Grammar, iterations: int,
               drawn: Segments, polygons: Polygons | None = None) -> Placements | None:
    """The placements of the derivation of ``axiom`` by ``grammar`` that drew ``drawn``
    and ``polygons`` (the turtle's segments and polygons of one section, in drawing
    order), or None where nothing can be shared: the grammar must be plain (D0L) and
    the derived string free of ``%`` (a cut changes which of a substring's segments
    are drawn)."""
    succ = {r.predecessor.symbol: r.successor_text for r in grammar.rules}
    if not grammar.plain or "%" in axiom or any("%" in t for t in succ.values()):
        return None
    tree = _tree(axiom, succ, iterations)
    if tree is None or tree.s1[0] != len(drawn):
        return None
    # the turtle drops polygons of fewer than three distinct vertices, and a ``}`` with
    # none open closes nothing: then the ranges do not name the polygons
    named = polygons is not None and 0 < len(polygons) == tree.p1[0]
    groups = []
    order = np.lexsort((tree.s0[1:], tree.key[1:])) + 1
    bounds = np.flatnonzero(np.diff(tree.key[order])) + 1
    for nodes in np.split(order, bounds):
        if len(nodes) < 2:
            continue
        size = int(tree.s1[nodes[0]] - tree.s0[nodes[0]])
        pick = np.unique(np.linspace(0, size - 1, min(size, FIT_SEGMENTS)).astype(np.int64))
        at = tree.s0[nodes][:, None] + pick[None, :]
        points = np.concatenate([drawn.start[at], drawn.end[at]], axis=1)  # (g, 2q, 3)
        if named:
            # and polygons' corners: a placement's segments may all lie on one line
            # (the bush's F -> S/////F), which leaves the roll about it to the fit
            v0 = polygons.offsets[tree.p0[nodes]]
            corners = int(polygons.offsets[tree.p1[nodes[0]]] - v0[0])
            if corners:
                pick = np.unique(np.linspace(0, corners - 1, min(corners, FIT_SEGMENTS))
                                 .astype(np.int64))
                # clipped: a placement with fewer corners then fits badly (not a copy)
                at = np.minimum(v0[:, None] + pick[None, :], len(polygons.vertices) - 1)
                points = np.concatenate([points, polygons.vertices[at]], axis=1)
        groups.append(_Group(nodes, points, _fit(points[0], points)))
    return Placements(tree, tuple(groups), polygons if named else None)


def regions(placed: Placements, span: np.ndarray | None = None) -> np.ndarray:
    """(s,) int64 the deepest placement of each drawn segment of ``placed``; with
    ``span`` (reduce.Reduced.span of the kept capsules), the deepest that holds a kept
    capsule wholly inside it (else the root, 0).

    Runs cut at these (reduce.cut) become each placement's own, so placements a trunk
    runs through can be copies. Only at placements that hold a kept capsule: where
    all they hold was absorbed, the trunk's piece would be all of them, and a copy
    of one capsule saves nothing (the flower at n = 7 cut at every placement keeps
    15,625 capsules a section, at these 9,375; requiring two kept capsules gave the
    same cuts on the flower at n = 5 to 7).
    """
    tree = placed.tree
    if span is None:
        return _deepest(tree)
    held = np.bincount(_owners(tree, span), minlength=len(tree.key))
    for node in range(len(tree.key) - 1, 0, -1):  # children come after their parents
        held[tree.parent[node]] += held[node]
    return _deepest(tree, among=np.flatnonzero(held[1:]) + 1)


def find(placed: Placements | None, kept: Segments, facets: np.ndarray,
         span: np.ndarray) -> Shared | None:
    """The shared sub-structures of one section, or None where nothing repeats.

    placed : :func:`placements` of the section's drawn segments (None: nothing is).
    kept, facets, span : the reduced capsules (:class:`reduce.Reduced`): each covers
        drawn segments span[i, 0] .. span[i, 1].
    """
    if placed is None:
        return None
    tree = placed.tree
    owner = _owners(tree, span)
    cls, rep, motion = _classes(placed, kept, facets, span)
    members = np.bincount(cls[cls >= 0], minlength=len(rep))
    shared = members >= 2
    if not shared.any():
        return None
    owned: dict[int, list[int]] = {}
    for c in np.argsort(span[:, 0], kind="stable"):
        owned.setdefault(int(owner[c]), []).append(int(c))
    if placed.polygons is not None:  # polygons after the kept capsules (Item)
        for q, node in enumerate(_deepest(tree, polygons=True)):
            owned.setdefault(int(node), []).append(len(kept) + q)
    children: dict[int, list[int]] = {}
    for node in range(1, len(tree.parent)):
        children.setdefault(int(tree.parent[node]), []).append(node)

    groups: list[tuple[Item, ...]] = []
    group_of: dict[int, int] = {}  # class -> group

    def expand(node: int) -> list[Item]:
        items = [Item(c) for c in owned.get(node, ())]
        for ch in children.get(node, ()):
            k = int(cls[ch])
            if k >= 0 and shared[k]:
                if k not in group_of:
                    groups.append(tuple(expand(int(rep[k]))))
                    group_of[k] = len(groups) - 1
                moved = bool(ch != rep[k])
                items.append(Item(-1, group_of[k], motion[ch] if moved else None))
            else:
                items += expand(ch)
        return items

    root = tuple(expand(0))
    corners = _corners(kept, placed.polygons)
    found = groups  # each matched against the groups as found, not as rewritten
    groups = [_as_moved(items, found[:k], corners) for k, items in enumerate(found)]
    copies = sum(it.transform is not None for g in (*groups, root) for it in g)
    build = sorted({it.index for g in (*groups, root) for it in g
                    if it.group < 0 and it.index < len(kept)})
    return Shared(tuple(groups), root, np.asarray(build, dtype=np.int64), copies,
                  placed.polygons is not None)


def _corners(kept: Segments, polygons: Polygons | None = None) -> np.ndarray:
    """(8, 3) float64 the corners of the box holding every kept capsule's axis (and
    every vertex of ``polygons``)."""
    ends = np.vstack([kept.start, kept.end]
                     + ([polygons.vertices] if polygons is not None else []))
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    return np.array([[(lo, hi)[(k >> a) & 1][a] for a in range(3)] for k in range(8)])


def _as_moved(items: tuple[Item, ...], earlier: list[tuple[Item, ...]],
              corners: np.ndarray) -> tuple[Item, ...]:
    """``items`` of a shared solid, its shared solids replaced by one moved copy of an
    ``earlier`` group made of the same ones, in the same order and nothing else, where
    one rigid motion takes each of that group's placements onto this one's (to EPS at
    ``corners``, the kept capsules' box: two affine maps differ most at a corner of a
    box); otherwise ``items`` as they are.

    The seed flower's sub-structure drawn as a branch is its axis capsule and the same
    five placed solids as the one drawn along a trunk, whose axis the trunk holds:
    moved, the one is the other's union but for the axis, which joins it in a union of
    two (flower n = 7: that sub-structure's union 0.33 -> 0.22 s, the section's 1.77 ->
    1.59 s, 3 runs each). Both are made anyway, each placed at least twice.
    """
    own = tuple(it for it in items if it.group < 0)
    sub = [it for it in items if it.group >= 0]
    if len(sub) < 2:
        return items
    key = [it.group for it in sub]
    for j, other in enumerate(earlier):
        if [it.group for it in other] != key:
            continue
        move = _after(_motion(sub[0]), _undone(_motion(other[0])))
        if all(_near(_after(move, _motion(o)), _motion(s), corners) for o, s in zip(other, sub)):
            still = _near(move, np.eye(3, 4), corners)
            return own + (Item(-1, j, None if still else move),)
    return items


def _motion(item: Item) -> np.ndarray:
    return np.eye(3, 4) if item.transform is None else np.asarray(item.transform, dtype=np.float64)


def _after(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 4) the motion ``b``, then ``a`` (each (3, 4): p -> R p + t)."""
    return np.concatenate([a[:, :3] @ b[:, :3], (a[:, :3] @ b[:, 3] + a[:, 3])[:, None]], axis=1)


def _undone(a: np.ndarray) -> np.ndarray:
    """(3, 4) the inverse of the rigid motion ``a``."""
    r = a[:, :3].T
    return np.concatenate([r, (-r @ a[:, 3])[:, None]], axis=1)


def _near(a: np.ndarray, b: np.ndarray, corners: np.ndarray) -> bool:
    """Whether the motions ``a`` and ``b`` take each of ``corners`` (k, 3) within EPS of
    the same point."""
    gap = corners @ (a[:, :3] - b[:, :3]).T + (a[:, 3] - b[:, 3])
    return bool(np.all(np.linalg.norm(gap, axis=1) <= EPS))


@dataclass(frozen=True)
class _Tree:
    """The derivation's placements (nodes): node 0 is the axiom, every other one a
    module that still had ``k`` rewrites to go and drew at least two segments.
    key (p,) int64 the (symbol, k) of each; s0, s1 (p,) int64 the drawn segments
    s0 .. s1 - 1 it drew; parent (p,) int64 (-1 for the axiom); parents come first;
    p0, p1 (p,) int64 the polygons p0 .. p1 - 1 it closed."""

    key: np.ndarray
    s0: np.ndarray
    s1: np.ndarray
    parent: np.ndarray
    p0: np.ndarray
    p1: np.ndarray


def _tree(axiom: str, succ: dict[str, str], n: int) -> _Tree | None:
    drawn: dict[tuple[str, int], tuple[int, int]] = {}

    def count(sym: str, k: int) -> tuple[int, int]:
        """(segments, polygons) drawn by ``sym`` with k rewrites to go: its F and G,
        and its ``}``, each of which closes a polygon (turtle.interpret)."""
        got = drawn.get((sym, k))
        if got is None:
            if k == 0 or sym not in succ:
                got = (int(sym in "FG"), int(sym == "}"))
            else:
                parts = [count(c, k - 1) for c in succ[sym]]
                got = (sum(d for d, _ in parts), sum(q for _, q in parts))
            drawn[(sym, k)] = got
        return got

    def placement(sym: str, k: int) -> bool:
        return k >= 1 and sym in succ and count(sym, k)[0] >= 2

    nodes: dict[tuple[str, int], int] = {}  # placements at and under (sym, k)
    for k in range(n + 1):  # bottom up: no deep recursion
        for sym in set(succ) | set(axiom):
            nodes[(sym, k)] = (1 + sum(nodes.get((c, k - 1), 0) for c in succ[sym])
                               if placement(sym, k) else 0)
    if sum(nodes.get((c, n), 0) for c in axiom) >= MAX_NODES:
        return None  # known before walking them

    def children(body: str, k: int) -> list[tuple[int, int, str, int, int]]:
        """(segment offset, polygon offset, symbol, segments, polygons) of the
        placements in ``body`` with k rewrites to go."""
        out, off, poff = [], 0, 0
        for c in body:
            d, q = count(c, k)
            if placement(c, k):
                out.append((off, poff, c, d, q))
            off += d
            poff += q
        return out

    # every placement of (sym, k) has the same children: read once (the flower n = 7
    # has 19,532 placements of 7 kinds; walking each one's body took 0.13 s, 0.03 now)
    made: dict[tuple[str, int], list[tuple[int, int, str, int, int]]] = {}
    keys: dict[tuple[str, int], int] = {}
    key, s0, s1, parent = [-1], [0], [sum(count(c, n)[0] for c in axiom)], [-1]
    p0, p1 = [0], [sum(count(c, n)[1] for c in axiom)]
    todo = [(0, children(axiom, n), n)]
    while todo:
        node, kids, k = todo.pop()
        off, poff = s0[node], p0[node]
        for at, pat, c, d, q in kids:
            key.append(keys.setdefault((c, k), len(keys)))
            s0.append(off + at)
            s1.append(off + at + d)
            p0.append(poff + pat)
            p1.append(poff + pat + q)
            parent.append(node)
            sub = made.get((c, k))
            if sub is None:
                sub = made[(c, k)] = children(succ[c], k - 1)
            todo.append((len(key) - 1, sub, k - 1))
    return _Tree(*(np.asarray(a, dtype=np.int64) for a in (key, s0, s1, parent, p0, p1)))


def _deepest(tree: _Tree, polygons: bool = False,
             among: np.ndarray | None = None) -> np.ndarray:
    """(s,) int64 the deepest placement that draws each drawn segment (or closes
    each polygon), of all or only ``among`` (sorted node indices; else the root, 0)."""
    lo, hi = (tree.p0, tree.p1) if polygons else (tree.s0, tree.s1)
    deepest = np.zeros(int(hi[0]), dtype=np.int64)
    for node in range(1, len(tree.key)) if among is None else among:
        deepest[lo[node]:hi[node]] = node  # parents first: children overwrite them
    return deepest


def _owners(tree: _Tree, span: np.ndarray) -> np.ndarray:
    """(m,) int64 the deepest placement that holds every drawn segment of each capsule."""
    owner = _deepest(tree)[span[:, 0]] if len(span) else np.zeros(0, np.int64)
    out = tree.s1[owner] <= span[:, 1]
    while out.any():
        owner[out] = tree.parent[owner[out]]
        out = tree.s1[owner] <= span[:, 1]
    return owner


def _classes(placed: Placements, kept: Segments, facets: np.ndarray,
             span: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sort the placements of each sub-structure into copies of a few representatives.

    Returns (p,) int64 class of each placement (-1: the axiom's), (c,) int64 the
    representative placement of each class, (p, 3, 4) float64 the rigid motion
    from its representative to each placement (identity for the representatives).
    """
    tree = placed.tree
    p = len(tree.key)
    cls = np.full(p, -1, dtype=np.int64)
    motion = np.broadcast_to(np.eye(3, 4), (p, 3, 4)).copy()
    reps: list[int] = []
    ends = np.stack([kept.start, kept.end], axis=1)  # (m, 2, 3)
    attrs = np.column_stack([kept.radius.view(np.int64), facets])
    poly = placed.polygons
    if poly is not None:
        sizes = np.diff(poly.offsets)
    for group in placed.groups:
        nodes, pts = group.nodes, group.points
        if poly is not None:  # each placement's polygons' vertices, one range
            v0, v1 = poly.offsets[tree.p0[nodes]], poly.offsets[tree.p1[nodes]]
        # placements of one sub-structure never nest (they are the same number of
        # rewrites deep): each capsule lies in at most one, found by where it starts
        at = np.searchsorted(tree.s0[nodes], span[:, 0], side="right") - 1
        inside = np.flatnonzero((at >= 0) & (span[:, 1] < tree.s1[nodes][np.maximum(at, 0)]))
        inside = inside[np.lexsort((span[inside, 0], at[inside]))]
        count = np.bincount(at[inside], minlength=len(nodes))
        first = np.cumsum(count) - count
        left = np.arange(len(nodes))
        fitted: tuple | None = group.first  # the first placement onto all of them
        for _ in range(MAX_CLASSES):
            if len(left) < 2:
                break
            r = left[0]
            rot, shift, err = fitted if fitted is not None else _fit(pts[r], pts[left])
            fitted = None
            same = (err <= EPS) & (count[left] == count[r])
            m = int(count[r])
            if m and same.any():
                cand = np.flatnonzero(same)
                mine = inside[first[r] + np.arange(m)]
                theirs = inside[first[left[cand]][:, None] + np.arange(m)]  # (c, m)
                same[cand] = (np.all(attrs[theirs] == attrs[mine], axis=(1, 2))
                              & _maps(rot[cand], shift[cand], ends[mine], ends[theirs]))
            if poly is not None and v1[r] > v0[r]:
                same &= _same_polygons(poly, sizes, tree, nodes[r], nodes[left], v0[r], v1[r],
                                       v0[left], rot, shift, same)
            same[0] = True
            k = len(reps)
            reps.append(int(nodes[r]))
            cls[nodes[left[same]]] = k
            motion[nodes[left[same]]] = np.concatenate([rot[same], shift[same][:, :, None]],
                                                        axis=2)
            motion[nodes[r]] = np.eye(3, 4)
            left = left[~same]
    return cls, np.asarray(reps, dtype=np.int64), motion


def _same_polygons(poly: Polygons, sizes: np.ndarray, tree: _Tree, rep: int, nodes: np.ndarray,
                   lo: int, hi: int, starts: np.ndarray, rot: np.ndarray, shift: np.ndarray,
                   cand: np.ndarray) -> np.ndarray:
    """(g,) bool: which of placements ``nodes`` (g,) hold the polygons of placement
    ``rep`` (vertices lo .. hi - 1) moved by (g, 3, 3) ``rot``, (g, 3) ``shift``: as
    many polygons of as many vertices each, every vertex the image of the same one to
    EPS. Only ``cand`` (g,) bool are compared (the others are False)."""
    out = np.zeros(len(nodes), dtype=bool)
    own = sizes[tree.p0[rep]:tree.p1[rep]]
    for i in np.flatnonzero(cand):
        theirs = sizes[tree.p0[nodes[i]]:tree.p1[nodes[i]]]
        out[i] = len(theirs) == len(own) and bool(np.all(theirs == own))
    idx = np.flatnonzero(out)
    if len(idx):  # each corner a one-point "axis" for _maps
        at = starts[idx][:, None] + np.arange(hi - lo)[None, :]
        out[idx] = _maps(rot[idx], shift[idx], poly.vertices[lo:hi, None],
                         poly.vertices[at][:, :, None])
    return out


def _fit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rotations and translations best taking points ``a`` (q, 3) onto each of
    ``b`` (g, q, 3) (Kabsch, reflections excluded), and the largest distance left.

    Returns (g, 3, 3) rotation, (g, 3) translation, (g,) float64 error (mm).
    """
    ca, cb = a.mean(axis=0), b.mean(axis=1)
    h = np.einsum("qi,gqj->gij", a - ca, b - cb[:, None, :])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("gji,gkj->gik", vt, u)))
    d[d == 0] = 1.0
    fix = np.ones((len(b), 3))
    fix[:, 2] = d
    rot = np.einsum("gji,gj,gkj->gik", vt, fix, u)
    shift = cb - np.einsum("gij,j->gi", rot, ca)
    moved = np.einsum("gij,qj->gqi", rot, a) + shift[:, None, :]
    err = np.sqrt(np.max(np.sum((moved - b) ** 2, axis=2), axis=1))
    return rot, shift, err


def _maps(rot: np.ndarray, shift: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(c,) bool: motion i ((c, 3, 3) ``rot``, (c, 3) ``shift``) takes every capsule axis
    of ``a`` (m, 2, 3) onto the one of ``b[i]`` ((c, m, 2, 3)) in the same row, in either
    direction, to EPS."""
    moved = np.einsum("cij,mej->cmei", rot, a) + shift[:, None, None, :]
    same = np.max(np.linalg.norm(moved - b, axis=3), axis=2)
    turned = np.max(np.linalg.norm(moved - b[:, :, ::-1], axis=3), axis=2)
    return np.all(np.minimum(same, turned) <= EPS, axis=1)
