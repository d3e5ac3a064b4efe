"""Reduce the segments before solids are built: fewer capsules, the same solid.

``merge_collinear`` replaces every set of overlapping or touching segments of
equal radius on one straight line by one segment over their union: the
capsule over an interval is exactly the union of the capsules over any
intervals covering it (a capsule is the Minkowski sum of a ball and its
segment). That joins straight chains (F F F), removes exact duplicates
(``F[F]`` drawn twice over) and segments hidden inside longer collinear ones.
Fewer capsules, and no coincident ones, which is where unions of many
capsules produce slivers.

``reduce`` then removes every capsule that another kept capsule contains:
*buried* ones lie inside it exactly (the union does not change at all), and,
unless ``exact``, *absorbed* ones lie inside it once shrunk by the tolerance
(the union stays between the round capsules shrunk by the tolerance and the
round capsules, the promise the polygonal capsules themselves make). Deep
iterations draw detail far below the tolerance, and absorbing it is what makes
the cost follow the printable detail rather than the string length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kdtree import cKDTree
from .segments import Segments
from .solids import facet_depth, facets_for, triangle_count
from .threads import two_at_a_time

# Directions closer than this (radians) and lines closer than this (mm) are the same line.
_ANGLE_EPS = 1e-9
_OFFSET_EPS = 1e-7


def merge_collinear(seg: Segments) -> Segments:
    """Merge overlapping or touching collinear segments of equal radius into one each.

    The merged segment keeps the smallest depth and the colour of the segment
    that starts it; zero-length segments are kept as they are.
    """
    return _merge(seg)[0]


def _merge(seg: Segments, region: np.ndarray | None = None
           ) -> tuple[Segments, np.ndarray, np.ndarray]:
    """:func:`merge_collinear`; (m, 2) int64: the first and last of the drawn segments
    each merged one covers (indices into ``seg``); (n,) int64: the merged segment each
    drawn one is in. With ``region`` (n,) int64, only segments of the same region are
    merged."""
    n = len(seg)
    if n < 2:
        own = np.arange(n, dtype=np.int64)
        return seg, np.repeat(own[:, None], 2, axis=1), own
    d = seg.end - seg.start
    length = np.linalg.norm(d, axis=1)
    ok = length > 1e-12
    u = np.zeros_like(d)
    u[ok] = d[ok] / length[ok, None]
    # one orientation per line: the first non-zero component positive
    first = np.argmax(np.abs(u) > 1e-12, axis=1)
    sign = np.where(u[np.arange(n), first] < 0, -1.0, 1.0)
    u *= sign[:, None]
    ta = np.einsum("ij,ij->i", seg.start, u)
    tb = np.einsum("ij,ij->i", seg.end, u)
    foot = seg.start - ta[:, None] * u
    qd = np.round(u / _ANGLE_EPS).astype(np.int64)
    qf = np.round(foot / _OFFSET_EPS).astype(np.int64)
    keys = np.column_stack([qd, qf, seg.radius.view(np.int64)]
                           + ([np.asarray(region, dtype=np.int64)] if region is not None else []))

    lo_t = np.minimum(ta, tb)
    hi_t = np.maximum(ta, tb)
    lo_p = np.where((ta <= tb)[:, None], seg.start, seg.end)
    hi_p = np.where((ta <= tb)[:, None], seg.end, seg.start)

    idx = np.flatnonzero(ok)
    order = np.lexsort((lo_t[idx], *keys[idx].T[::-1]))
    idx = idx[order]  # grouped by line and radius, each group by where segments start
    m = len(idx)
    k = keys[idx]
    new_group = np.ones(m, dtype=bool)
    new_group[1:] = np.any(k[1:] != k[:-1], axis=1)
    group = np.cumsum(new_group) - 1
    # running maximum of the interval ends within each group, exactly: on ranks,
    # offset by group so one accumulate never carries across groups
    run_max = _running_max(group, hi_t[idx])
    new_run = new_group.copy()
    new_run[1:] |= lo_t[idx[1:]] > run_max[:-1] + _OFFSET_EPS
    run = np.cumsum(new_run) - 1
    firsts = idx[new_run]
    # each run ends at its first segment reaching the run's largest end
    last_pos = np.lexsort((np.arange(m), -hi_t[idx], run))
    lasts = idx[last_pos[np.concatenate([[True], run[last_pos][1:] != run[last_pos][:-1]])]] \
        if m else idx
    starts = np.flatnonzero(new_run)
    depth = np.minimum.reduceat(seg.depth[idx], starts) if m else np.zeros(0, np.int64)
    points = np.flatnonzero(~ok)
    span = np.vstack([np.column_stack([np.minimum.reduceat(idx, starts),
                                       np.maximum.reduceat(idx, starts)]) if m else
                      np.zeros((0, 2), np.int64), np.column_stack([points, points])])
    src = np.concatenate([firsts, points])
    start = np.vstack([lo_p[firsts], seg.start[points]])
    end = np.vstack([hi_p[lasts], seg.end[points]])
    # keep drawing order (stable output for a given input)
    order = np.argsort(src, kind="stable")
    at = np.empty(len(src), dtype=np.int64)
    at[order] = np.arange(len(src))
    owner = np.empty(n, dtype=np.int64)
    owner[idx] = at[run]
    owner[points] = at[len(firsts) + np.arange(len(points))]
    return Segments(np.ascontiguousarray(start[order]), np.ascontiguousarray(end[order]),
                    seg.radius[src][order],
                    np.concatenate([depth, seg.depth[points]]).astype(np.int64)[order],
                    seg.section[src][order], seg.color[src][order]), \
        np.ascontiguousarray(span[order].astype(np.int64)), owner


def _running_max(group: np.ndarray, value: np.ndarray) -> np.ndarray:
    """(m,) float64 the running maximum of ``value`` (m,) within each ``group`` (m,)
    int64, sorted ascending: exactly, on ranks, offset by group so one accumulate
    never carries across groups."""
    m = len(value)
    ordered = np.sort(value)
    rank = np.searchsorted(ordered, value)
    return ordered[np.maximum.accumulate(group * m + rank) - group * m]


# Shares of the tolerance the facets may use; the rest is left for absorbing. Finer
# facets cost triangles on every kept capsule, absorbing saves capsules and the
# overlaps between them: the share with the cheapest union is chosen, priced as its
# triangles plus PAIR_COST per overlapping pair (overlap_counts).
FACET_SHARES = (1.0, 0.8, 0.6, 0.45)
# What one overlapping pair of capsules costs the union, in triangles: a least-squares
# fit of seconds = a * triangles + b * overlapping pairs over six section unions
# measured on this machine (flower n = 5, 6, 7 and ABOP 2.6; b / a = 8.3, every one
# predicted within 10 % but the smallest, 0.6 s, within 30 %).
PAIR_COST = 8.0
# ... counted around at most this many capsules (a fixed sample), then scaled up.
OVERLAP_SAMPLE = 2000


@dataclass(frozen=True)
class Reduced:
    """The capsules to build and union, and what the reduction did.

    Attributes
    ----------
    segments : Segments (m,)
        The kept segments, in drawing order.
    facets : (m, 2) int64
        Sides around the axis and rings per hemisphere of each kept capsule
        (solids.facets_for).
    merged, buried, absorbed : int
        Segments joined into collinear neighbours; capsules inside a kept capsule
        exactly; capsules inside one only once shrunk by the tolerance.
    facet_share : float
        Share of the tolerance the facets use (the rest was available for absorbing).
    span : (m, 2) int64
        The first and last drawn segment (indices into the input) each kept one covers.
    owner : (n,) int64
        The kept segment each drawn one is part of, or -1 where it was removed (or,
        after :func:`cut`, where its piece lies within another piece of its run).
    """

    segments: Segments
    facets: np.ndarray
    merged: int
    buried: int
    absorbed: int
    facet_share: float
    span: np.ndarray
    owner: np.ndarray


def reduce(seg: Segments, tolerance: float, exact: bool = False,
           region: np.ndarray | None = None) -> Reduced:
    """Merge collinear runs, then remove the capsules kept capsules contain.

    ``region`` (n,) int64: merge only segments of the same region (instances.regions:
    a run merged across placements of a sub-structure makes them differ, and each is
    then unioned capsule by capsule).

    Capsule i (a, b, r_i) lies in the polygonal capsule j when both of i's end
    points are within ``r_j - depth_j - r_i`` of j's axis, where depth_j is how
    deep j's facets cut into its round capsule: distance to a segment is convex
    along a segment, so every point of i's axis is that close, and the round
    capsule i lies in the round capsule of radius r_j - depth_j, which the
    polygon j contains. The polygon i lies in the round i, so the union does not
    change: i is *buried*. With ``tolerance`` more on the right (the round capsule
    i shrunk by the tolerance lies in the polygon j) it is *absorbed*, unless
    ``exact``. A capsule is only removed into a fatter, or equally fat and longer,
    capsule that is itself kept, so no two remove each other.
    """
    merged, span, owner = _merge(seg, region)
    n = len(merged)
    r = merged.radius
    shares = (1.0,) if exact else FACET_SHARES
    rank = _rank(merged)
    i, j, gap = _containers(merged, rank, 0.0 if exact else tolerance)
    options = []
    for share in shares:
        facets = facets_for(r, share * tolerance)
        depth = facet_depth(r, facets)
        if share < 1.0 and np.any(depth > share * tolerance):
            continue  # finer than MAX_SIDES sides facet: its promise would not hold
        need = gap + depth[j]
        removed, exact_into = _remove(n, i, j, need, rank, 0.0 if exact else tolerance)
        options.append((share, facets, removed, exact_into))
    cost = np.array([triangle_count(facets)[~removed].sum() for _, facets, removed, _ in options],
                    dtype=np.float64)
    if len({o[2].tobytes() for o in options}) > 1:  # else the same capsules overlap
        cost += PAIR_COST * overlap_counts(merged, [~o[2] for o in options])
    share, facets, removed, exact_into = options[int(np.argmin(cost))]
    keep = ~removed
    renumber = _renumber(keep)
    return Reduced(merged.select(keep) if removed.any() else merged, facets[keep],
                   merged=len(seg) - n, buried=int(exact_into.sum()),
                   absorbed=int(removed.sum() - exact_into.sum()), facet_share=share,
                   span=span[keep], owner=renumber[owner])


def _renumber(keep: np.ndarray) -> np.ndarray:
    """(n,) int64 each kept item's index among the kept ones, -1 for the others."""
    return np.where(keep, np.cumsum(keep) - 1, -1)


def cut(seg: Segments, reduced: Reduced, region: np.ndarray) -> Reduced:
    """``reduced`` (``seg`` reduced) with each kept run cut where ``region`` (n,) int64
    changes: the runs of each region merged on their own, kept where their whole run is.

    The pieces of a run hold the same round capsule (a capsule over an interval is
    the union of the capsules over intervals covering it), each shrunk by its facet
    depth as the whole one was, so what the whole run held it still holds; only
    capsules no longer overlap across a region's border, which lets the placements
    of a sub-structure be copies (instances.find) where a trunk runs through them.
    """
    pieces, span, piece_of = _merge(seg, region)
    whole = reduced.owner[span[:, 0]]
    keep = whole >= 0
    # a piece within another piece of its run is dropped (the same segment drawn in
    # two placements, as ABOP 1.24c's branches are): the run's pieces still cover it
    at = np.flatnonzero(keep)
    w = whole[at]
    a = reduced.segments.start[w]
    d = reduced.segments.end[w] - a
    d /= np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
    ta = np.einsum("ij,ij->i", pieces.start[at] - a, d)
    tb = np.einsum("ij,ij->i", pieces.end[at] - a, d)
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    order = np.lexsort((at, -hi, lo, w))
    w, hi = w[order], hi[order]
    reach = _running_max(w, hi)
    inside = np.zeros(len(at), dtype=bool)
    inside[1:] = (w[1:] == w[:-1]) & (hi[1:] <= reach[:-1] + _OFFSET_EPS)
    keep[at[order][inside]] = False
    renumber = _renumber(keep)
    return Reduced(pieces.select(keep), reduced.facets[whole[keep]],
                   merged=len(seg) - int(keep.sum()) - reduced.buried - reduced.absorbed,
                   buried=reduced.buried, absorbed=reduced.absorbed,
                   facet_share=reduced.facet_share, span=span[keep],
                   owner=renumber[piece_of])


def overlap_counts(seg: Segments, kept: list[np.ndarray], sample: int = OVERLAP_SAMPLE,
                   seed: int = 0) -> np.ndarray:
    """(k,) float64: estimated overlapping pairs among each of ``kept`` ((n,) bool each).

    Two capsules count as overlapping where points spaced along their axes (each
    axis's at most its own radius apart) are closer than the sum of their radii; a
    pair that barely overlaps can be missed, as this prices a union and decides
    nothing about the solid. Above ``sample`` candidate capsules, the neighbours of a
    fixed random sample of them are counted and scaled up (unbiased: each kept set's
    pairs are half the sum of its members' degrees); ``seed`` keeps builds
    reproducible.
    """
    cand = np.flatnonzero(np.logical_or.reduce(kept))
    if len(cand) < 2:
        return np.zeros(len(kept))
    r = seg.radius
    # spaced by the thinnest radius, the points of a fat trunk among thin twigs were
    # 20 times too many, and their pairs within a trunk's reach took 10 s (a random
    # plant of radii 0.2 to 4.5 mm; of one radius, the points are as they were)
    owner, points, _ = _axis_points(seg, cand, r[cand])
    chosen = cand
    if len(cand) > sample:
        chosen = np.sort(np.random.default_rng(seed).choice(cand, sample, replace=False))
    # one query per pair of radius classes, each reaching as far as its two classes'
    # largest radii: a single reach of twice the largest radius would pair every thin
    # twig with every point within a trunk's diameter
    cls = _classes(r[owner])
    groups = [(np.flatnonzero(cls == c), float(r[owner][cls == c].max())) for c in np.unique(cls)]
    trees = [cKDTree(points[g]) for g, _ in groups]
    mine = np.isin(owner, chosen)
    # the sample's points in two halves where there are many to meet, queried on two
    # threads (see _containers)
    halves = 2 if len(points) >= PARALLEL_POINTS else 1
    queries = [(part, reach) for g, reach in groups
               for part in np.array_split(g[mine[g]], halves) if len(part)]

    def close_pairs(query: tuple[np.ndarray, float]) -> np.ndarray:
        g, reach = query
        tree = cKDTree(points[g])
        found = []
        for (h, other), target in zip(groups, trees):
            near = tree.sparse_distance_matrix(target, reach + other, output_type="ndarray")
            a, b = owner[g[near["i"]]], owner[h[near["j"]]]
            close = (a != b) & (near["v"] < r[a] + r[b])
            found.append(a[close] * len(seg) + b[close])
        return _distinct(np.concatenate(found))

    keys = two_at_a_time(close_pairs, queries)
    key = _distinct(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    a, b = key // len(seg), key % len(seg)
    scale = len(cand) / len(chosen) / 2.0
    return np.array([scale * np.count_nonzero(k[a] & k[b]) for k in kept])


def _rank(seg: Segments) -> np.ndarray:
    """(n,) int64 position of each segment when ordered fattest, then longest, first."""
    length = np.linalg.norm(seg.end - seg.start, axis=1)
    order = np.lexsort((np.arange(len(seg)), -length, -seg.radius))
    rank = np.empty(len(seg), dtype=np.int64)
    rank[order] = np.arange(len(seg))
    return rank


def _containers(seg: Segments, rank: np.ndarray,
                slack: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (i, j) where capsule j may hold capsule i, and their gap.

    gap = (largest distance from i's end points to j's axis) + r_i - r_j, so i is
    inside the round capsule j shrunk by s exactly when gap <= -s. Only pairs with
    gap <= slack and j ranked before i (``rank`` from _rank) are returned. Candidates come from a
    KD-tree over points spaced along every axis, queried at every end point.

    Returns (p,) int64 i, (p,) int64 j, (p,) float64 gap.
    """
    n = len(seg)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if n < 2:
        return empty
    r = seg.radius
    d = seg.end - seg.start
    # Any spacing finds every pair; a finer one narrows each query's reach (by half
    # the spacing) and adds points along long axes only. About one point per end
    # point: the flower n = 7 (39,063 axes 0.03 mm long on average, radius 0.4 mm)
    # met 6.8 M candidates at 0.4 mm and took 0.90 s, 0.28 s at 0.05 mm; builds of
    # long axes keep their radius.
    length = np.linalg.norm(d, axis=1)
    spacing = float(np.clip(length.sum() / (2 * n), r.min() / 8.0, r.min()))
    owner, points, spacing = _axis_points(seg, np.arange(n), spacing)
    points = cKDTree(points)
    # An end point of i within r_j - r_i + slack of j's axis is within that plus half a
    # spacing of one of j's points: one query per radius class of the end points.
    ends = np.concatenate([seg.start, seg.end])
    end_r = np.concatenate([r, r])
    # a chunk of end points at a time, each chunk's pairs made distinct before the
    # next: all at once they were 800 MB (flower n = 7 at 0.2 mm), most of them the
    # same pair met at several points of j's axis
    chunks = []
    classes = _classes(end_r)
    for radius in np.unique(classes):
        sel = np.flatnonzero(classes == radius)
        reach = max(float(r.max()) - float(radius) + slack, 0.0) + spacing / 2.0
        chunks += [(sel[lo:lo + QUERY_CHUNK], reach) for lo in range(0, len(sel), QUERY_CHUNK)]

    def pairs(chunk: tuple[np.ndarray, float]) -> np.ndarray:
        part, reach = chunk
        near = cKDTree(ends[part]).sparse_distance_matrix(points, reach, output_type="ndarray")
        return _distinct((part[near["i"]] % n) * n + owner[near["j"]])

    # two chunks at a time (the reduction ran on one core while the other waited: flower
    # n = 7 0.51-0.53 -> 0.38-0.42 s)
    pair = _distinct(np.concatenate(two_at_a_time(pairs, chunks)))
    i, j = pair // n, pair % n
    del pair
    ok = (i != j) & (rank[j] < rank[i])
    i, j = i[ok], j[ok]
    gap = np.empty(len(i))
    # a chunk of pairs at a time: their (p, 3) temporaries were this stage's peak
    for lo in range(0, len(i), PAIR_CHUNK):
        ii, jj = i[lo:lo + PAIR_CHUNK], j[lo:lo + PAIR_CHUNK]
        a, dj = seg.start[jj], d[jj]
        dd = np.maximum(np.einsum("ij,ij->i", dj, dj), 1e-300)
        far = np.zeros(len(ii))
        for p in (seg.start[ii], seg.end[ii]):
            t = np.clip(np.einsum("ij,ij->i", p - a, dj) / dd, 0.0, 1.0)
            far = np.maximum(far, np.linalg.norm(p - (a + t[:, None] * dj), axis=1))
        gap[lo:lo + PAIR_CHUNK] = far + r[ii] - r[jj]
    ok = gap <= slack
    return i[ok], j[ok], gap[ok]


# End points per candidate query of _containers, and candidate pairs per chunk of its
# distance test.
QUERY_CHUNK = 1 << 14
PAIR_CHUNK = 1 << 18
# Axis points from which overlap_counts queries its sample in two halves.
PARALLEL_POINTS = 1 << 15


def _distinct(keys: np.ndarray) -> np.ndarray:
    """(k,) int64 sorted distinct ``keys``; sorting beats np.unique's hashing here (6 M
    keys: 0.4 s against 2.7 s)."""
    keys = np.sort(keys)
    return keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if len(keys) else keys


def _axis_points(seg: Segments, idx: np.ndarray,
                 spacing: float | np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """Points along the axes of segments ``idx``, at most ``spacing`` (one for all, or
    (k,) one per segment; default: their smallest radius) apart, both ends included:
    (p,) int64 owning segment, (p, 3) float64 points, the widest spacing."""
    d = seg.end[idx] - seg.start[idx]
    if spacing is None:
        spacing = float(seg.radius[idx].min())
    spacing = np.maximum(spacing, 1e-6)
    length = np.linalg.norm(d, axis=1)
    counts = np.minimum(np.ceil(length / spacing).astype(np.int64) + 1, 100_000)
    local = np.repeat(np.arange(len(idx)), counts)
    step = np.arange(len(local)) - (np.cumsum(counts) - counts)[local]
    frac = step / np.maximum(counts[local] - 1, 1)
    # the points of an axis too long for 100,000 of them lie further apart
    widest = float((length / np.maximum(counts - 1, 1)).max()) if len(idx) else 0.0
    return (idx[local], seg.start[idx][local] + d[local] * frac[:, None],
            max(float(np.max(spacing)) if np.size(spacing) else 0.0, widest))


def _classes(radius: np.ndarray) -> np.ndarray:
    """Radius classes for the candidate queries: radii rounded down to 1/16 of a
    power of two, so a class's reach (from its smallest radius) is barely wider
    than each member's and there are few classes even when radii vary smoothly."""
    e = np.floor(np.log2(np.maximum(radius, 1e-12)))
    step = 2.0 ** (e - 4)
    return np.floor(radius / step) * step


def _remove(n: int, i: np.ndarray, j: np.ndarray, need: np.ndarray, rank: np.ndarray,
            limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Which capsules go: i goes when some kept j has need <= limit.

    Containers rank before the capsules they hold, so deciding in rank order
    never removes a capsule another was removed into. Returns (n,) bool removed
    and (n,) bool removed into a container with need <= 0 (exactly).
    """
    removed = np.zeros(n, dtype=bool)
    ok = need <= limit
    i, j, need = i[ok], j[ok], need[ok]
    # A container that lies in no other is kept whatever happens, and what it holds
    # goes: decided at once (the flower n = 7: every one of its 31,250 twigs; one at
    # a time they took 0.19-0.30 s a facet share). The rest go in rank order, each
    # after its containers, whose fate is then final as it was in the loop over all.
    held_by_none = np.ones(n, dtype=bool)
    held_by_none[i] = False
    removed[i[held_by_none[j]]] = True
    rest = ~removed[i]
    ri, rj = i[rest], j[rest]
    order = np.argsort(rank[ri], kind="stable")
    ri, rj = ri[order], rj[order]
    bounds = np.flatnonzero(np.diff(ri)) + 1
    for lo, hi in zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [len(ri)]])):
        if not removed[rj[lo:hi]].all():
            removed[ri[lo]] = True
    exact = np.zeros(n, dtype=bool)
    exact[i[removed[i] & ~removed[j] & (need <= 0.0)]] = True
    return removed, exact
