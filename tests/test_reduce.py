import manifold3d as m3d
import numpy as np

from fabricate import reduce, solids, union
from fabricate.segments import Segments


def seg_of(starts, ends, radius=1.0, depth=None):
    n = len(starts)
    return Segments(np.asarray(starts, float), np.asarray(ends, float), np.full(n, radius),
                    np.zeros(n, np.int64) if depth is None else np.asarray(depth, np.int64),
                    np.zeros(n, np.int64))


def test_straight_run_becomes_one_segment():
    s = seg_of([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[1, 0, 0], [2, 0, 0], [3, 0, 0]])
    m = reduce.merge_collinear(s)
    assert len(m) == 1
    assert m.start.tolist() == [[0, 0, 0]] and m.end.tolist() == [[3, 0, 0]]


def test_branch_point_still_merges_the_straight_line_but_keeps_the_branch():
    # F[+F]F: the two trunk segments are collinear, the branch is not.
    s = seg_of([[0, 0, 0], [1, 0, 0], [1, 0, 0]], [[1, 0, 0], [1, 1, 0], [2, 0, 0]], depth=[0, 1, 0])
    m = reduce.merge_collinear(s)
    assert len(m) == 2
    assert sorted(map(tuple, m.end.tolist())) == [(1, 1, 0), (2, 0, 0)]


def test_duplicates_and_hidden_collinear_segments_are_absorbed():
    # F[F]F-like: the same segment twice, and one inside a longer one.
    s = seg_of([[0, 0, 0], [1, 0, 0], [1, 0, 0], [0.2, 0, 0], [5, 0, 0]],
               [[1, 0, 0], [2, 0, 0], [2, 0, 0], [0.7, 0, 0], [4, 0, 0]])
    m = reduce.merge_collinear(s)
    assert sorted(map(tuple, np.sort(np.stack([m.start[:, 0], m.end[:, 0]], 1), 1).tolist())) == [
        (0, 2), (4, 5)]


def test_parallel_but_offset_segments_stay_apart():
    s = seg_of([[0, 0, 0], [1, 0.5, 0]], [[1, 0, 0], [2, 0.5, 0]])
    assert len(reduce.merge_collinear(s)) == 2


def test_different_radius_or_turn_breaks_the_chain():
    s = Segments(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[1, 0, 0], [2, 0, 0], [2, 1, 0.0]]),
                 np.array([1.0, 0.5, 0.5]), np.zeros(3, np.int64), np.zeros(3, np.int64))
    assert len(reduce.merge_collinear(s)) == 3


def test_merging_keeps_the_union_volume():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(size=(6, 3)), axis=0)
    # A random polyline, every edge cut into three collinear pieces.
    starts, ends = [], []
    for a, b in zip(pts[:-1], pts[1:]):
        for k in range(3):
            starts.append(a + (b - a) * k / 3)
            ends.append(a + (b - a) * (k + 1) / 3)
    s = seg_of(starts, ends, radius=0.4)
    m = reduce.merge_collinear(s)
    assert len(m) == 5
    vol = [union.solidify(solids.capsules(x, 0.02, np.zeros(len(x)))).volume() for x in (s, m)]
    assert abs(vol[0] - vol[1]) <= 1e-6 * vol[0]


def test_buried_capsules_are_dropped_and_the_union_is_unchanged():
    # A fat trunk with thin twigs inside it and one sticking out.
    starts = [[0, 0, 0], [1, 0, 0], [2, 0.3, 0], [5, 0, 0]]
    ends = [[10, 0, 0], [3, 0.5, 0], [4, -0.5, 0.2], [5, 3, 0]]
    s = Segments(np.asarray(starts, float), np.asarray(ends, float),
                 np.array([2.0, 0.5, 0.6, 0.5]), np.zeros(4, np.int64), np.zeros(4, np.int64))
    d = reduce.drop_buried(s, 0.02)
    assert len(d) == 2  # the two twigs inside the trunk are gone
    assert d.end.tolist() == [[10, 0, 0], [5, 3, 0]]
    vol = [union.solidify(solids.capsules(x, 0.02, np.zeros(len(x)))).volume() for x in (s, d)]
    assert abs(vol[0] - vol[1]) <= 1e-9 * vol[0]


def test_equal_capsules_never_drop_each_other():
    s = seg_of([[0, 0, 0], [0, 0, 0]], [[1, 0, 0], [0, 1, 0]], radius=1.0)
    assert len(reduce.drop_buried(s, 0.02)) == 2
