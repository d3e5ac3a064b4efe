from dataclasses import replace

import numpy as np
import pytest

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


def test_a_run_is_merged_only_within_each_region():
    s = seg_of([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]],
               [[1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0]])
    r = reduce.reduce(s, 0.0, exact=True, region=np.array([4, 4, 7, 7]))
    assert sorted(map(tuple, np.column_stack([r.segments.start[:, 0], r.segments.end[:, 0]])
                      .tolist())) == [(0, 2), (2, 4)]
    assert r.span.tolist() == [[0, 1], [2, 3]] and r.merged == 2
    assert len(reduce.reduce(s, 0.0, exact=True).segments) == 1


def test_kept_runs_are_cut_where_the_region_changes_and_removed_ones_stay_removed():
    # a trunk along x drawn in regions 4 and 7, its third segment drawn again in
    # region 9 (the same segment in another placement), and a twig buried in it
    s = seg_of([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [2, 0, 0], [1, 0, 0]],
               [[1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [3, 0, 0], [1, 0.05, 0]])
    s = replace(s, radius=np.array([1, 1, 1, 1, 1, 0.3]))
    whole = reduce.reduce(s, 0.05)
    assert len(whole.segments) == 1 and whole.buried == 1
    assert whole.owner.tolist() == [0, 0, 0, 0, 0, -1]
    r = reduce.cut(s, whole, np.array([4, 4, 7, 7, 9, 7]))
    ends = np.column_stack([r.segments.start[:, 0], r.segments.end[:, 0]])
    assert sorted(map(tuple, ends.tolist())) == [(0, 2), (2, 4)]  # the repeat lies in (2, 4)
    assert r.owner.tolist() == [0, 0, 1, 1, -1, -1] and r.span.tolist() == [[0, 1], [2, 3]]
    assert np.array_equal(r.facets, np.repeat(whole.facets, 2, axis=0))
    assert (r.merged, r.buried, r.absorbed) == (3, 1, 0)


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
    r = reduce.reduce(s, 0.02, exact=True)
    assert (len(r.segments), r.buried, r.absorbed, r.merged) == (2, 2, 0, 0)
    assert r.segments.end.tolist() == [[10, 0, 0], [5, 3, 0]]
    full = union.solidify(solids.capsules(s, 0.02, np.zeros(4))).volume()
    kept = union.solidify(solids.capsules(r.segments, 0.02, np.zeros(2), r.facets)).volume()
    assert abs(full - kept) <= 1e-9 * full


def test_equal_capsules_never_drop_each_other():
    s = seg_of([[0, 0, 0], [0, 0, 0]], [[1, 0, 0], [0, 1, 0]], radius=1.0)
    assert len(reduce.reduce(s, 0.02, exact=True).segments) == 2
    assert len(reduce.reduce(s, 0.02).segments) == 2


def _segments(s):
    """The segments one section of spec ``s`` draws."""
    from fabricate import pipeline, turtle
    mods, n = pipeline.derive(s)
    return turtle.interpret(mods, s.turtle, s.lsystem.angle, n)[0]


def twig(offset):
    """A 10 mm stem of radius 0.4 and a twig from its middle whose tip is ``offset`` off the axis."""
    return seg_of([[0, 0, 0], [5, 0, 0]], [[10, 0, 0], [5 + 2 * offset, offset, 0]], radius=0.4)


def test_a_twig_within_the_tolerance_is_absorbed_only_when_not_exact():
    s = twig(0.01)
    assert len(reduce.reduce(s, 0.05, exact=True).segments) == 2
    r = reduce.reduce(s, 0.05)
    assert (len(r.segments), r.absorbed, r.buried) == (1, 1, 0)
    assert r.facet_share < 1.0  # the facets gave up part of the tolerance to absorb it
    # a twig that shows (3 tolerances off the axis) stays
    assert len(reduce.reduce(twig(0.15), 0.05).segments) == 2


def test_each_capsule_goes_only_into_a_kept_one():
    # a chain of ever shorter twigs, each within the tolerance of the one before:
    # all go into the stem, none into a twig that went
    s = seg_of([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]],
               [[9, 0, 0], [1.5, 0.012, 0], [1.4, 0.015, 0], [1.3, 0.02, 0]], radius=0.4)
    r = reduce.reduce(s, 0.05)
    assert len(r.segments) == 1 and r.segments.end.tolist() == [[9, 0, 0]]


def test_absorbing_keeps_the_solid_within_the_tolerance():
    # The paper's flower, so small at n = 4 that its last twigs are 0.025 mm long:
    # round capsules shrunk by the tolerance must lie inside the union of what is kept,
    # and that union inside the round capsules.
    from fabricate import spec
    from conftest import paper_flower
    seg = _segments(spec.loads(paper_flower(4, 2.0, 0.4, up=None)))
    tol = 0.05
    r = reduce.reduce(seg, tol)
    assert r.absorbed >= 0.75 * (len(seg) - r.merged)  # the last twigs
    kept = union.solidify(solids.capsules(r.segments, tol, np.linspace(0, 6, len(r.segments)),
                                          r.facets))
    shrunk = replace(seg, radius=seg.radius - tol)
    inner = union.solidify(solids.capsules(shrunk, tol, np.zeros(len(seg)),
                                           np.full((len(seg), 2), [24, 6])))
    assert (inner - kept).volume() <= 1e-9 * kept.volume()
    v = np.asarray(kept.to_mesh64().vert_properties)[:, :3]
    d = seg.end - seg.start
    t = np.clip(np.einsum("vsk,sk->vs", v[:, None, :] - seg.start[None], d)
                / np.einsum("sk,sk->s", d, d), 0, 1)
    dist = np.linalg.norm(v[:, None, :] - (seg.start[None] + t[..., None] * d[None]), axis=2)
    assert np.all((dist - seg.radius[None]).min(axis=1) <= 1e-9)




@pytest.mark.parametrize("name, n", [("seed-flower", 3), ("seed-tree", 3), ("abop-1.24c", 2),
                                     ("abop-1.25-bush", 4), ("abop-2.8-ternary", 3),
                                     ("abop-2.6-monopodial", 7)])
def test_exact_reduction_keeps_the_union_volume_of_every_capsule(name, n):
    # Unreduced: every drawn segment its own capsule. Same frames (roll 0), so
    # collinear pieces give exactly the merged capsule and buried ones add nothing.
    from fabricate import profiles
    from conftest import ROOT
    tol = profiles.Tolerances.from_profile(profiles.load("prusa-mk4"))
    from fabricate import spec
    seg = _segments(spec.load(ROOT / "samples" / f"{name}.toml").with_iterations(n))
    seg = replace(seg, radius=np.maximum(seg.radius, tol.min_radius))
    r = reduce.reduce(seg, tol.chord_error, exact=True)
    assert r.absorbed == 0 and len(r.segments) + r.merged + r.buried == len(seg)
    full = union.solidify(solids.capsules(seg, tol.chord_error, np.zeros(len(seg)))).volume()
    kept = union.solidify(solids.capsules(r.segments, tol.chord_error, np.zeros(len(r.segments)),
                                          r.facets)).volume()
    assert abs(full - kept) <= 1e-6 * full


def test_overlaps_are_counted_per_kept_set():
    # a-b and b-c overlap (axes 1.5 apart, radii 1), a and c do not (3 apart), d is alone
    seg = seg_of([[0, 0, 0], [1.5, 0, 0], [3, 0, 0], [20, 0, 0]],
                 [[0, 1, 0], [1.5, 1, 0], [3, 1, 0], [20, 1, 0]])
    every = np.ones(4, dtype=bool)
    outer = np.array([True, False, True, True])
    assert list(reduce.overlap_counts(seg, [every, outer])) == [2.0, 0.0]
    assert list(reduce.overlap_counts(seg, [outer])) == [0.0]  # no pair meets at all


def segment_distances(p0, p1, q0, q1):
    """Exact distances between segments p0-p1 and q0-q1, row by row (clamped closest points)."""
    u, v, w = p1 - p0, q1 - q0, p0 - q0
    a, b, c = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    d, e = (u * w).sum(1), (v * w).sum(1)
    den = a * c - b * b
    s = np.clip(np.where(den > 1e-12, (b * e - c * d) / np.maximum(den, 1e-300), 0.0), 0.0, 1.0)
    t = np.clip((b * s + e) / c, 0.0, 1.0)
    s = np.clip((b * t - d) / a, 0.0, 1.0)  # back to p's segment for the clamped t
    return np.linalg.norm(w + s[:, None] * u - t[:, None] * v, axis=1)


@pytest.mark.parametrize("halves", [False, True])
def test_overlap_count_is_close_to_the_exact_count(halves, monkeypatch):
    if halves:  # the sample queried in two halves, on two threads
        monkeypatch.setattr(reduce, "PARALLEL_POINTS", 0)
    rng = np.random.default_rng(1)
    n = 3000
    a = rng.uniform(0.0, 20.0, (n, 3))
    seg = seg_of(a, a + rng.normal(0.0, 0.5, (n, 3)), radius=0.5)
    kept = [np.ones(n, dtype=bool), rng.random(n) < 0.5]
    i, j = np.triu_indices(n, 1)  # every pair, measured exactly
    hit = segment_distances(seg.start[i], seg.end[i], seg.start[j], seg.end[j]) < 1.0
    exact = np.array([np.count_nonzero(hit & k[i] & k[j]) for k in kept])
    full = reduce.overlap_counts(seg, kept, sample=10**9)
    sampled = reduce.overlap_counts(seg, kept, sample=1000)
    assert exact[0] > 1000 and exact[1] < 0.4 * exact[0]
    assert np.all(full <= exact) and np.all(full >= 0.95 * exact)  # misses only near-misses
    assert np.all(np.abs(sampled - exact) <= 0.1 * exact)


def test_overlap_count_is_close_to_the_exact_count_with_radii_far_apart():
    # each axis is sampled at its own radius: trunks 4.5 mm thick among 0.2 mm twigs
    # (sampled at the twigs' radius, such a plant's count took 10 s of its build)
    rng = np.random.default_rng(2)
    n = 2000
    a = rng.uniform(0.0, 40.0, (n, 3))
    radius = rng.choice([0.2, 0.2, 0.2, 4.5], n)
    seg = Segments(a, a + rng.normal(0.0, 3.0, (n, 3)), radius, np.zeros(n, np.int64),
                   np.zeros(n, np.int64))
    kept = [np.ones(n, dtype=bool), rng.random(n) < 0.5]
    i, j = np.triu_indices(n, 1)
    hit = segment_distances(seg.start[i], seg.end[i], seg.start[j], seg.end[j]) < (
        radius[i] + radius[j])
    exact = np.array([np.count_nonzero(hit & k[i] & k[j]) for k in kept])
    full = reduce.overlap_counts(seg, kept, sample=10**9)
    assert exact[1] > 5000
    assert np.all(full <= exact) and np.all(full >= 0.98 * exact)


def test_overlap_counts_queried_in_halves_on_two_threads_are_the_same(monkeypatch):
    # mixed radii: every pair of radius classes is queried, each half on a thread
    rng = np.random.default_rng(4)
    n = 2000
    a = rng.uniform(0.0, 15.0, (n, 3))
    seg = Segments(a, a + rng.normal(0.0, 0.5, (n, 3)), rng.choice([0.3, 0.5, 1.2], n),
                   np.zeros(n, np.int64), np.zeros(n, np.int64))
    kept = [np.ones(n, dtype=bool), rng.random(n) < 0.5]
    whole = reduce.overlap_counts(seg, kept, sample=500)
    monkeypatch.setattr(reduce, "PARALLEL_POINTS", 0)
    halves = reduce.overlap_counts(seg, kept, sample=500)
    assert whole[0] > 1000
    assert list(halves) == list(whole)


def test_the_split_with_fewer_overlapping_capsules_wins_when_they_cost_more(tmp_path, monkeypatch):
    # The paper's flower at n = 7 and 0.09 mm: eight-sided facets (the fewest triangles)
    # keep the n = 6 twigs, 7,813 capsules per section; ten-sided ones absorb them,
    # 4,688 capsules. (At 0.1 mm, where this was measured as 20.8 s against 11.1 s,
    # the caps' exact depth now lets them absorb more, 1,563 kept, with fewer
    # triangles as well.)
    from fabricate import spec
    from conftest import paper_flower
    path = tmp_path / "f.toml"
    path.write_text(paper_flower(7, 75.0, 0.4, copies=6))
    seg = _segments(spec.load(path))
    seg = replace(seg, radius=np.maximum(seg.radius, 0.225))
    r = reduce.reduce(seg, 0.09)
    assert (len(r.segments), r.facet_share, int(r.facets[:, 0].max())) == (4688, 0.45, 10)
    monkeypatch.setattr(reduce, "FACET_SHARES", (1.0,))
    coarse = reduce.reduce(seg, 0.09)  # what the fewest triangles would have chosen
    assert len(coarse.segments) == 7813
    assert solids.triangle_count(coarse.facets).sum() < solids.triangle_count(r.facets).sum()


def test_span_names_the_first_and_last_drawn_segment_of_each_kept_capsule():
    # F [+F] F F as drawn: the trunk's three pieces (0, 2, 3) merge around the branch (1)
    s = seg_of([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]],
               [[1, 0, 0], [1, 5, 0], [2, 0, 0], [3, 0, 0]])
    r = reduce.reduce(s, 0.02, exact=True)
    assert [tuple(x) for x in r.span.tolist()] == [(0, 3), (1, 1)]


def test_candidate_pairs_found_a_chunk_at_a_time_are_all_of_them(monkeypatch):
    # random twigs of mixed radii about a few thick stems: many containers per twig
    rng = np.random.default_rng(7)
    a = rng.uniform(-3, 3, (400, 3))
    s = Segments(a, a + rng.normal(0, 0.6, (400, 3)), rng.choice([0.2, 0.5, 1.5], 400),
                 np.zeros(400, np.int64), np.zeros(400, np.int64))
    rank = reduce._rank(s)
    whole = reduce._containers(s, rank, 0.3)
    monkeypatch.setattr(reduce, "QUERY_CHUNK", 7)
    monkeypatch.setattr(reduce, "PAIR_CHUNK", 5)
    chunked = reduce._containers(s, rank, 0.3)
    assert len(whole[0]) > 500
    for w, c in zip(whole, chunked):
        assert np.array_equal(w, c)


def test_no_share_is_chosen_whose_facets_the_largest_hull_cannot_keep(monkeypatch):
    # A 30 mm strand with 50 twigs 2 µm off it at 0.005 mm: 0.45 of the tolerance
    # would absorb the twigs, but takes 257 sides, more than solids.MAX_SIDES; with
    # the hull capped there, its facets would cut deeper than that share (measured
    # 0.00226 against 0.00225 mm)
    monkeypatch.setattr(reduce, "FACET_SHARES", (1.0, 0.45))
    k = 50
    s = seg_of([[0, 0, 0]] + [[1.0 + 0.3 * i, 0.002, 0] for i in range(k)],
               [[40, 0, 0]] + [[1.2 + 0.3 * i, 0.002, 0] for i in range(k)], radius=15.0)
    r = reduce.reduce(s, 0.005)
    assert (len(r.segments), r.facet_share) == (k + 1, 1.0)
    assert np.all(solids.facet_depth(r.segments.radius, r.facets) <= r.facet_share * 0.005)


def _point_segment_distance(p, a, b):
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300),
                0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


@pytest.mark.parametrize("twig", [0.03, 0.5, 3.0])
def test_candidate_pairs_are_those_every_pair_compared_gives(twig):
    # twigs far shorter than their radius (the flower n = 7's, where the axis points
    # lie closer than the radius) and longer ones, about a few long stems
    rng = np.random.default_rng(11)
    stems = np.array([[-4.0, 0, 0], [0, -4.0, 0], [0, 0, -4.0]])
    on = rng.integers(0, 3, 300)  # the stem each twig runs along
    axis = -stems[on] / 4.0
    # off the axis by about what a 0.9 mm stem can hold of a 0.85 mm twig (0.1 mm
    # with the slack), anywhere between the points the stem is sampled at: so close
    # to the axis, a reach short of half their spacing misses some
    side = np.cross(axis, rng.normal(size=(300, 3)))
    side /= np.linalg.norm(side, axis=1)[:, None]
    start = stems[on] * rng.uniform(-0.9, 0.2, (300, 1)) + side * rng.uniform(0.0, 0.12, (300, 1))
    a = np.vstack([stems, start])
    b = np.vstack([-stems, start + axis * twig])
    r = np.concatenate([[0.9, 0.9, 0.9], np.full(300, 0.85)])
    s = Segments(a, b, r, np.zeros(len(a), np.int64), np.zeros(len(a), np.int64))
    rank = reduce._rank(s)
    i, j, gap = reduce._containers(s, rank, 0.05)
    n = len(s)
    ii, jj = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
    far = np.maximum(_point_segment_distance(a[ii], a[jj], b[jj]),
                     _point_segment_distance(b[ii], a[jj], b[jj]))
    g = far + r[ii] - r[jj]
    want = (ii != jj) & (rank[jj] < rank[ii]) & (g <= 0.05)
    assert want.sum() > 20
    got = np.sort(i * n + j)
    assert np.array_equal(got, np.flatnonzero(want))
    np.testing.assert_allclose(gap[np.argsort(i * n + j)], g[want], atol=1e-12)


def test_capsules_go_as_deciding_them_one_at_a_time_in_rank_order_gives():
    # containers that are held themselves, in chains, so the order matters
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 30))
        rank = rng.permutation(n)
        pairs = [(x, y) for x in range(n) for y in range(n)
                 if rank[y] < rank[x] and rng.random() < 0.15]
        if not pairs:
            continue
        i, j = (np.array(c, dtype=np.int64) for c in zip(*pairs))
        need = rng.uniform(-0.2, 0.3, len(i))
        removed, exact = reduce._remove(n, i, j, need, rank, 0.1)
        want, want_exact = np.zeros(n, bool), np.zeros(n, bool)
        for x in np.argsort(rank):
            held = [(y, d) for xx, y, d in zip(i, j, need) if xx == x and d <= 0.1
                    and not want[y]]
            if held:
                want[x] = True
                want_exact[x] = any(d <= 0.0 for _, d in held)
        assert np.array_equal(removed, want) and np.array_equal(exact, want_exact)
