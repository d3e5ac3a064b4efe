"""Reduce the segments before solids are built, without changing the union.

``merge_collinear`` replaces every set of overlapping or touching segments of
equal radius on one straight line by one segment over their union: the
capsule over an interval is exactly the union of the capsules over any
intervals covering it (a capsule is the Minkowski sum of a ball and its
segment). That joins straight chains (F F F), removes exact duplicates
(``F[F]`` drawn twice over) and segments hidden inside longer collinear ones.
Fewer capsules, and no coincident ones, which is where unions of many
capsules produce slivers.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .segments import Segments

# Directions closer than this (radians) and lines closer than this (mm) are the same line.
_ANGLE_EPS = 1e-9
_OFFSET_EPS = 1e-7


def merge_collinear(seg: Segments) -> Segments:
    """Merge overlapping or touching collinear segments of equal radius into one each.

    The merged segment keeps the smallest depth and the colour of the segment
    that starts it; zero-length segments are kept as they are.
    """
    n = len(seg)
    if n < 2:
        return seg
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
    keys = np.column_stack([qd, qf, seg.radius.view(np.int64)])

    lo_t = np.minimum(ta, tb)
    hi_t = np.maximum(ta, tb)
    lo_p = np.where((ta <= tb)[:, None], seg.start, seg.end)
    hi_p = np.where((ta <= tb)[:, None], seg.end, seg.start)

    rows_start, rows_end, rows_src, depth = [], [], [], []
    idx = np.flatnonzero(ok)
    order = np.lexsort((lo_t[idx], *keys[idx].T[::-1]))
    idx = idx[order]
    i = 0
    while i < len(idx):
        j = i
        k0 = keys[idx[i]]
        while j + 1 < len(idx) and np.array_equal(keys[idx[j + 1]], k0):
            j += 1
        group = idx[i:j + 1]  # one line and radius, sorted by where each segment starts
        cur_first, cur_last, cur_hi, cur_depth = group[0], group[0], hi_t[group[0]], seg.depth[group[0]]
        for g in group[1:]:
            if lo_t[g] <= cur_hi + _OFFSET_EPS:
                if hi_t[g] > cur_hi:
                    cur_hi, cur_last = hi_t[g], g
                cur_depth = min(cur_depth, seg.depth[g])
            else:
                rows_start.append(lo_p[cur_first])
                rows_end.append(hi_p[cur_last])
                rows_src.append(cur_first)
                depth.append(cur_depth)
                cur_first, cur_last, cur_hi, cur_depth = g, g, hi_t[g], seg.depth[g]
        rows_start.append(lo_p[cur_first])
        rows_end.append(hi_p[cur_last])
        rows_src.append(cur_first)
        depth.append(cur_depth)
        i = j + 1
    points = np.flatnonzero(~ok)
    src = np.array(rows_src + list(points), dtype=np.int64)
    start = np.vstack(rows_start + [seg.start[points]]) if rows_start else seg.start[points]
    end = np.vstack(rows_end + [seg.end[points]]) if rows_end else seg.end[points]
    # keep drawing order (stable output for a given input)
    order = np.argsort(src, kind="stable")
    return Segments(np.ascontiguousarray(start[order]), np.ascontiguousarray(end[order]),
                    seg.radius[src][order],
                    np.concatenate([np.array(depth, dtype=np.int64),
                                    seg.depth[points]])[order],
                    seg.section[src][order], seg.color[src][order])


def drop_buried(seg: Segments, chord_error: float) -> Segments:
    """Drop every segment whose capsule lies inside one other capsule.

    Capsule i (a, b, r) is inside capsule j when both of i's end points are within
    ``r_j - chord_error - r_i`` of j's axis: distance to a segment is convex along
    a segment, so then every point of i's axis is, and the round capsule of i lies
    in the round capsule of radius r_j - chord_error, which the polygonal capsule j
    contains (solids.sides_for keeps every facet within ``chord_error``). The
    polygonal capsule i lies inside its round one, so the union does not change.
    Containment needs r_i < r_j, so no two segments drop each other.
    Candidate pairs come from a KD-tree over points spaced along the axes.
    """
    n = len(seg)
    if n < 2:
        return seg
    r = seg.radius
    d = seg.end - seg.start
    length = np.linalg.norm(d, axis=1)
    # Points every (smallest radius) along each axis: a buried segment's end points lie
    # within r_j of j's axis, so within r_j + spacing of one of j's points.
    spacing = max(float(r.min()), 1e-6)
    counts = np.minimum(np.ceil(length / spacing).astype(np.int64) + 1, 100_000)
    owner = np.repeat(np.arange(n), counts)
    frac = np.concatenate([np.linspace(0.0, 1.0, c) for c in counts])
    pts = seg.start[owner] + d[owner] * frac[:, None]
    tree = cKDTree(pts)
    reach = float(r.max()) + spacing
    dropped = np.zeros(n, dtype=bool)
    order = np.argsort(r)  # thinnest first; only fatter segments can hold them
    ends = np.concatenate([seg.start, seg.end])
    near = tree.query_ball_point(ends, reach)
    for i in order:
        limit_i = r[i] + chord_error
        cand = np.unique(owner[np.concatenate([near[i], near[i + n]]).astype(np.int64)])
        cand = cand[r[cand] > limit_i]
        if not len(cand):
            continue
        a, dj = seg.start[cand], d[cand]
        dd = np.maximum(np.einsum("ij,ij->i", dj, dj), 1e-300)
        ok = np.ones(len(cand), dtype=bool)
        for p in (seg.start[i], seg.end[i]):
            t = np.clip(np.einsum("ij,ij->i", p - a, dj) / dd, 0.0, 1.0)
            dist = np.linalg.norm(p - (a + t[:, None] * dj), axis=1)
            ok &= dist + limit_i <= r[cand]
        if ok.any():
            dropped[i] = True
    return seg.select(~dropped) if dropped.any() else seg
