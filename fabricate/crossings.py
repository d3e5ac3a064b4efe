"""Whether triangles cross, decided exactly: pymeshlab's finds, confirmed.

pymeshlab's self-intersection filter (vcglib's triangle-triangle test, in floating
point with an absolute epsilon on unnormalised distances) finds every crossing the
builds have shown, but also reports faces that cross nothing: on a planar leafy plant
turned 45° about z, coplanar triangles of one leaf 0.26-0.74 mm apart, and faces of one
convex capsule 0.1 mm apart (the same pair moved by a few millimetres was clear).
Each face it reports is kept here only if it crosses another reported face when the
two are tested in integers: every position (a float) is an integer multiple of one
power of two, so the orientation tests below are exact.

Two faces cross where they share a stretch of line of some length and each has
corners strictly on both sides of the other's plane, or one lies on one side with an
edge on the other and the face beyond that edge on the other side; coplanar faces,
where they overlap with some area. Faces that only touch (at a point, or lying on
one side of each other) do not. As in pymeshlab's test, faces on one edge never
cross (the topology's flipped edges find a face folded over its neighbour), and faces
on the same three corners always do.
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction

import numpy as np

from .kdtree import cKDTree

# Above this many reported faces their pairs are not confirmed (one Python test a
# pair): they are reported as pymeshlab found them.
CONFIRM_LIMIT = 20_000

Point = tuple[int, int, int]
Beyond = Callable[[list[int], int, int], "Point | None"]


def confirmed(vertices: np.ndarray, faces: np.ndarray, flagged: np.ndarray) -> np.ndarray:
    """(c,) int64 sorted faces of ``flagged`` (k,) int64 that cross another of them
    (all of them, unconfirmed, past CONFIRM_LIMIT).

    vertices : (v, 3) float64; faces : (f, 3) int64.
    """
    flagged = np.unique(np.asarray(flagged, dtype=np.int64))
    if len(flagged) < 2 or len(flagged) > CONFIRM_LIMIT:
        return flagged if len(flagged) > CONFIRM_LIMIT else flagged[:0]
    tri = np.take(faces, flagged, axis=0)
    corners = vertices[tri]  # (k, 3, 3)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    # pairs whose boxes meet: their centres within the widest box of either, per axis
    reach = float((hi - lo).max())
    pairs = cKDTree((lo + hi) / 2.0).query_pairs(reach, p=np.inf, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    meet = np.all((lo[a] <= hi[b]) & (lo[b] <= hi[a]), axis=1)
    a, b = a[meet], b[meet]
    used = np.unique(tri[np.concatenate([a, b])]) if len(a) else np.zeros(0, np.int64)
    shift = max(_shift(vertices), 0)  # of every vertex: beyond() may read any
    exact = dict(zip(used.tolist(), _integers(vertices[used], shift)))

    def beyond(face: list[int], x: int, y: int) -> Point | None:
        # rare (an edge lying exactly on another face): a search of every face
        other = np.flatnonzero((faces == x).any(axis=1) & (faces == y).any(axis=1))
        for o in other.tolist():
            theirs = faces[o].tolist()
            if sorted(theirs) != sorted(face):
                (z,) = [c for c in theirs if c not in (x, y)]
                return _integers(vertices[[z]], shift)[0]
        return None

    crossing = np.zeros(len(flagged), dtype=bool)
    for i, j in zip(a.tolist(), b.tolist()):
        if crossing[i] and crossing[j]:
            continue
        if cross(tri[i].tolist(), tri[j].tolist(), exact, beyond):
            crossing[i] = crossing[j] = True
    return flagged[crossing]


def _shift(values: np.ndarray) -> int:
    """A power of two that makes every one of ``values`` (float64) an integer: the
    floats are m 2^e with 53-bit m."""
    nonzero = values[values != 0]
    return int(53 - np.frexp(nonzero)[1].min()) if len(nonzero) else 0


def _integers(points: np.ndarray, shift: int) -> list[Point]:
    """``points`` (n, 3) float64 times 2^``shift`` (>= 0, which makes them integers), exactly."""
    out = []
    for row in points.tolist():
        ratios = [x.as_integer_ratio() for x in row]
        out.append(tuple(num << shift >> (den.bit_length() - 1) for num, den in ratios))
    return out


def cross(f: list[int], g: list[int], at: dict[int, Point], beyond: Beyond) -> bool:
    """Whether faces ``f`` and ``g`` (three vertex indices each) cross, their corners'
    integer positions in ``at``; ``beyond(face, a, b)``: the far corner of the face
    across the edge a-b of ``face`` (None if there is none)."""
    shared = set(f) & set(g)
    if len(shared) == 3:
        return True
    if len(shared) == 2:
        return False
    P = [at[i] for i in f]
    Q = [at[i] for i in g]
    if _coplanar(P, Q):
        P2, Q2 = _project(P, Q)
        if shared:
            v = shared.pop()
            return _sectors_meet(P2[f.index(v)], *(P2[k] for k in range(3) if f[k] != v),
                                 *(Q2[k] for k in range(3) if g[k] != v))
        return _overlap_2d(P2, Q2)
    if _normal(P) == (0, 0, 0) or _normal(Q) == (0, 0, 0):  # a face without area: edges
        return (any(_pierces(P[k], P[(k + 1) % 3], Q) for k in range(3))
                or any(_pierces(Q[k], Q[(k + 1) % 3], P) for k in range(3)))
    return _transversal(P, Q, f, g, beyond)


def _transversal(P: list[Point], Q: list[Point], f: list[int], g: list[int],
                 beyond: Beyond) -> bool:
    """Faces ``P``, ``Q`` (of corners ``f``, ``g``) in planes that meet in a line L
    cross where each meets the other's plane in a stretch of L, the stretches
    overlap over some length, and each has corners strictly on both sides of the
    other's plane; or where one lies on one side with an edge on the other's plane,
    and the face beyond that edge (``beyond``) lies strictly on the other side: the
    surface goes on through there."""
    dp = [_distance(Q, p) for p in P]
    dq = [_distance(P, q) for q in Q]
    if min(dp) > 0 or max(dp) < 0 or min(dq) > 0 or max(dq) < 0:
        return False
    through_p, through_q = min(dp) < 0 < max(dp), min(dq) < 0 < max(dq)
    if not (through_p or through_q):
        return False
    nP, nQ = _normal(P), _normal(Q)
    line = (nP[1] * nQ[2] - nP[2] * nQ[1], nP[2] * nQ[0] - nP[0] * nQ[2],
            nP[0] * nQ[1] - nP[1] * nQ[0])
    a0, a1 = _stretch(P, dp, line)
    b0, b1 = _stretch(Q, dq, line)
    if not min(a1, b1) > max(a0, b0):
        return False
    if through_p and through_q:
        return True
    # the one that stays on one side, its edge on the other's plane
    d, corners, other = (dp, f, Q) if through_q else (dq, g, P)
    on = [k for k in range(3) if d[k] == 0]
    if len(on) != 2:
        return False
    side = next(x for x in d if x != 0)
    far = beyond(corners, corners[on[0]], corners[on[1]])
    return far is not None and _distance(other, far) * side < 0


def _distance(t: list[Point], p: Point) -> int:
    """``p``'s distance from the plane of ``t``, times |normal| (an integer)."""
    n, d = _normal(t), _sub(p, t[0])
    return n[0] * d[0] + n[1] * d[1] + n[2] * d[2]


def _stretch(t: list[Point], d: list[int], line: Point) -> tuple[Fraction, Fraction]:
    """The ends, as positions along ``line``, of where face ``t`` meets the other
    plane (``d``: its corners' distances from it)."""
    at = [Fraction(sum(a * b for a, b in zip(line, t[k]))) for k in range(3) if d[k] == 0]
    for k in range(3):
        a, b, da, db = t[k], t[(k + 1) % 3], d[k], d[(k + 1) % 3]
        if da * db < 0:  # the point a + (b - a) da / (da - db), along the line
            num = sum(x * (ai * db - bi * da) for x, ai, bi in zip(line, a, b))
            at.append(Fraction(num, db - da))
    return min(at), max(at)


def _sectors_meet(v, p1, p2, q1, q2) -> bool:
    """Coplanar faces (v, p1, p2) and (v, q1, q2) that share the corner v overlap:
    near v each is its corner's sector, and they share some of it."""
    return (_within(v, p1, p2, q1) or _within(v, p1, p2, q2) or _within(v, q1, q2, p1)
            or _within(v, q1, q2, p2) or (_along(v, p1, q1) and _along(v, p2, q2))
            or (_along(v, p1, q2) and _along(v, p2, q1)))


def _sub(a: Point, b: Point) -> Point:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _normal(t: list[Point]) -> Point:
    u, w = _sub(t[1], t[0]), _sub(t[2], t[0])
    return (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])


def _side(t: list[Point], p: Point) -> int:
    """Sign of ``p`` against the plane of ``t`` (positive on its normal's side)."""
    x = _distance(t, p)
    return (x > 0) - (x < 0)


def _orient(a: Point, b: Point, c: Point, d: Point) -> int:
    return _side([a, b, c], d)


def _pierces(p: Point, q: Point, t: list[Point]) -> bool:
    """The segment pq passes through the interior of the triangle ``t``."""
    if _side(t, p) * _side(t, q) >= 0:
        return False
    o = [_orient(p, q, t[k], t[(k + 1) % 3]) for k in range(3)]
    return o[0] == o[1] == o[2] != 0


def _coplanar(P: list[Point], Q: list[Point]) -> bool:
    """Both faces in one plane (a face without area lies in the other's plane, if any)."""
    if _normal(P) != (0, 0, 0):
        return all(_side(P, q) == 0 for q in Q)
    return _normal(Q) == (0, 0, 0) or all(_side(Q, p) == 0 for p in P)


def _project(P: list[Point], Q: list[Point]) -> tuple[list[tuple[int, int]], ...]:
    """Coplanar ``P`` and ``Q`` in 2D: the axis their plane's normal leans on most
    dropped (their overlaps are kept)."""
    n = _normal(P) if _normal(P) != (0, 0, 0) else _normal(Q)
    drop = max(range(3), key=lambda k: abs(n[k]))
    keep = [k for k in range(3) if k != drop]
    return ([(p[keep[0]], p[keep[1]]) for p in P], [(q[keep[0]], q[keep[1]]) for q in Q])


def _o2(a, b, c) -> int:
    x = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return (x > 0) - (x < 0)


def _inside_2d(p, t) -> bool:
    o = [_o2(t[k], t[(k + 1) % 3], p) for k in range(3)]
    return o[0] == o[1] == o[2] != 0


def _overlap_2d(P, Q) -> bool:
    """Triangles ``P``, ``Q`` in the plane share some area: two edges cross, a corner
    or the centre of one lies strictly inside the other."""
    for k in range(3):
        a, b = P[k], P[(k + 1) % 3]
        for m in range(3):
            c, d = Q[m], Q[(m + 1) % 3]
            if _o2(a, b, c) * _o2(a, b, d) < 0 and _o2(c, d, a) * _o2(c, d, b) < 0:
                return True
    if any(_inside_2d(p, Q) for p in P) or any(_inside_2d(q, P) for q in Q):
        return True
    # centres, three times over to stay in integers
    p3, q3 = [(3 * x, 3 * y) for x, y in P], [(3 * x, 3 * y) for x, y in Q]
    cp = (sum(x for x, _ in P), sum(y for _, y in P))
    cq = (sum(x for x, _ in Q), sum(y for _, y in Q))
    return _inside_2d(cp, q3) or _inside_2d(cq, p3)


def _within(v, a, b, x) -> bool:
    """The ray from ``v`` through ``x`` lies strictly inside the sector a-v-b (< 180°)."""
    s = _o2(v, a, b)
    return s != 0 and _o2(v, a, x) == s and _o2(v, x, b) == s


def _along(v, a, x) -> bool:
    """The rays from ``v`` through ``a`` and ``x`` are one."""
    dot = (a[0] - v[0]) * (x[0] - v[0]) + (a[1] - v[1]) * (x[1] - v[1])
    return _o2(v, a, x) == 0 and dot > 0
