"""Reduce the segments before solids are built, without changing the union.

``merge_chains`` joins straight runs: the capsule over a-c is exactly the
union of the capsules over a-b and b-c when a, b, c are collinear and the
radius is equal (a capsule is the Minkowski sum of a ball and its segment).
Fewer, longer capsules mean fewer coincident end caps, which is where unions
of many capsules produce slivers.
"""

from __future__ import annotations

import numpy as np

from .segments import Segments

# Directions closer than this (radians) count as the same line.
_ANGLE_EPS = 1e-9


def merge_chains(seg: Segments) -> Segments:
    """Join every unbranched run of collinear, equal-radius, same-colour segments into one.

    A segment continues another when it starts exactly where the other ends,
    points the same way, and is the only such continuation (and vice versa).
    Zero-length segments are left as they are.
    """
    n = len(seg)
    if n < 2:
        return seg
    d = seg.end - seg.start
    length = np.linalg.norm(d, axis=1)
    ok = length > 0
    u = np.zeros_like(d)
    u[ok] = d[ok] / length[ok, None]
    qdir = np.round(u / _ANGLE_EPS).astype(np.int64)

    def key(p: np.ndarray, i: int) -> tuple:
        return (p[0], p[1], p[2], *qdir[i], seg.radius[i], seg.depth[i], seg.section[i],
                seg.color[i])

    starts: dict[tuple, list[int]] = {}
    for i in np.flatnonzero(ok):
        starts.setdefault(key(seg.start[i], i), []).append(int(i))
    ends: dict[tuple, list[int]] = {}
    for i in np.flatnonzero(ok):
        ends.setdefault(key(seg.end[i], i), []).append(int(i))
    nxt = np.full(n, -1, dtype=np.int64)
    has_prev = np.zeros(n, dtype=bool)
    for k, js in starts.items():
        if len(js) == 1 and len(ends.get(k, ())) == 1:
            i = ends[k][0]
            if i != js[0]:
                nxt[i] = js[0]
                has_prev[js[0]] = True
    keep, last = [], []
    for i in range(n):
        if has_prev[i]:
            continue
        j, steps = i, 0
        while nxt[j] >= 0 and steps < n:
            j, steps = int(nxt[j]), steps + 1
        keep.append(i)
        last.append(j)
    keep_a, last_a = np.array(keep, dtype=np.int64), np.array(last, dtype=np.int64)
    return Segments(seg.start[keep_a], seg.end[last_a], seg.radius[keep_a],
                    seg.depth[keep_a], seg.section[keep_a], seg.color[keep_a])
