import math

import manifold3d as m3d
import numpy as np
import pytest

from fabricate import solids
from fabricate.solids import capsule_points, capsules, facets_for, sides_for
from fabricate.segments import Segments


def seg_of(starts, ends, radius):
    n = len(starts)
    return Segments(np.asarray(starts, float), np.asarray(ends, float), np.full(n, float(radius)),
                    np.zeros(n, np.int64), np.zeros(n, np.int64))


def _hull_depth(sides, rings, r=1.0):
    """How deep the facets of scipy's hull of a capsule's points cut into the round
    capsule: r less the least distance from the axis segment to a facet plane."""
    from scipy.spatial import ConvexHull

    a, b = np.zeros(3), np.array([0.0, 0.0, 3.0])
    h = ConvexHull(capsule_points(a, b, r, sides, rings, 0.0))
    n, d = h.equations[:, :3], -h.equations[:, 3]
    return r - float(np.min(d - np.maximum(n @ a, n @ b)))


@pytest.mark.parametrize("r, tol", [(0.3, 0.02), (1.0, 0.02), (5.0, 0.01)])
def test_sides_keep_chord_error_within_tolerance(r, tol):
    n = int(sides_for(np.array([r]), tol)[0])
    assert r * (1 - math.cos(math.pi / n) ** 2) <= tol
    assert n == 8 or r * (1 - math.cos(math.pi / (n - 1)) ** 2) > tol  # no more sides than needed


@pytest.mark.parametrize("r, tol", [(0.4, 0.05), (0.4, 0.2), (0.3, 0.02), (1.0, 0.02),
                                    (5.0, 0.01), (0.8, 0.05)])
def test_rings_are_the_fewest_that_keep_the_caps_within_tolerance(r, tol):
    # scipy's hulls of the points, not our sums
    sides, rings = (int(x) for x in facets_for(np.array([r]), tol)[0])
    assert sides == int(sides_for(np.array([r]), tol)[0])
    assert _hull_depth(sides, rings, r) <= tol
    assert rings == 1 or _hull_depth(sides, rings - 1, r) > tol
    assert solids.facet_depth([r], [[sides, rings]])[0] == pytest.approx(
        _hull_depth(sides, rings, r), abs=1e-12)


def test_a_strand_of_radius_04_mm_at_005_mm_takes_two_rings_not_three():
    # the caps' trapezoids, not a bound on them: 0.0497 mm deep with 2 rings on 9 sides
    assert facets_for(np.array([0.4]), 0.05).tolist() == [[9, 2]]
    cap = capsules(seg_of([[0, 0, 0]], [[5, 1, 0]], 0.4), 0.05, np.zeros(1))[0]
    assert cap.num_tri() == solids.triangle_count([[9, 2]])[0] == 72


@pytest.mark.parametrize("sides, rings", [(8, 1), (9, 2), (12, 3), (31, 8), (64, 16)])
def test_triangle_counts_and_depths_are_those_of_the_hull(sides, rings):
    seg = seg_of([[0, 0, 0]], [[2, -1, 3]], 1.0)
    cap = capsules(seg, 0.05, np.array([0.7]), np.array([[sides, rings]]))[0]
    assert cap.num_tri() == solids.triangle_count([[sides, rings]])[0]
    assert solids.facet_depth([2.0], [[sides, rings]])[0] == pytest.approx(
        2.0 * _hull_depth(sides, rings), abs=1e-12)


def test_the_finest_tolerance_is_that_of_the_finest_hull():
    depth = solids.facet_depth([1.0], [[solids.MAX_SIDES, solids.MAX_RINGS]])[0]
    assert solids.finest_tolerance(7.0) == pytest.approx(7.0 * depth, rel=1e-12)
    assert facets_for(np.array([7.0]), 1e-6).tolist() == [[solids.MAX_SIDES, solids.MAX_RINGS]]


# 5 mm at 0.005 mm takes 100 sides: past the 96 that clipped it before
@pytest.mark.parametrize("r, tol", [(0.3, 0.02), (1.0, 0.02), (5.0, 0.01), (5.0, 0.005),
                                    (0.4, 0.05), (0.4, 0.2)])
def test_capsule_surface_is_within_tolerance_of_the_round_capsule(r, tol):
    # Every facet plane of the hull is at least r - tol from the axis segment, so the
    # polytope holds the round capsule shrunk by tol (and lies inside the round one).
    a, b = np.zeros(3), np.array([3.0, 1.0, -2.0])
    cap = capsules(seg_of([a], [b], r), tol, np.array([0.4]))[0]
    mesh = cap.to_mesh64()
    v = np.asarray(mesh.vert_properties)[:, :3]
    t = v[np.asarray(mesh.tri_verts)]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # distance from each facet plane to the nearer of the two end centres (the deepest inside)
    offset = np.einsum("ij,ij->i", n, t[:, 0])
    depth = np.maximum(n @ a, n @ b)
    assert np.all(offset - depth >= r - tol - 1e-9)


def test_capsule_is_close_to_the_round_capsule():
    r, length, tol = 1.0, 10.0, 0.02
    caps = capsules(seg_of([[0, 0, 0]], [[length, 0, 0]], r), tol, np.zeros(1))
    exact = math.pi * r * r * length + 4 / 3 * math.pi * r ** 3
    v = caps[0].volume()
    assert v < exact  # inscribed polytope
    assert v > exact * (1 - 2 * tol / r) ** 2 * 0.99


def test_capsule_points_lie_on_the_round_capsule():
    a, b, r = np.array([1.0, 2, 3]), np.array([4.0, -1, 5]), 0.7
    p = capsule_points(a, b, r, 12, 3, 0.3)
    d = b - a
    t = np.clip((p - a) @ d / (d @ d), 0, 1)
    dist = np.linalg.norm(p - (a + t[:, None] * d), axis=1)
    np.testing.assert_allclose(dist, r, atol=1e-12)


def test_zero_length_segment_gives_a_ball():
    caps = capsules(seg_of([[0, 0, 0]], [[0, 0, 0]], 1.0), 0.02, np.zeros(1))
    assert caps[0].status() == m3d.Error.NoError
    assert caps[0].volume() == pytest.approx(4 / 3 * math.pi, rel=0.05)


@pytest.mark.parametrize("a, b", [([10, 0, 0], [0, 0, 0]), ([0, 0, 0], [10, 0, 0]),
                                  ([0, 5, 0], [0, -5, 0]), ([1, 1, 9], [1, 1, -1])])
def test_caps_bulge_outwards_whatever_the_drawing_direction(a, b):
    r = 1.0
    cap = capsules(seg_of([a], [b], r), 0.02, np.zeros(1))[0]
    box = np.asarray(cap.bounding_box())
    lo, hi = np.minimum(a, b) - r, np.maximum(a, b) + r
    np.testing.assert_allclose(box[:3], lo, atol=0.02)
    np.testing.assert_allclose(box[3:], hi, atol=0.02)


def test_capsules_at_a_tolerance_are_the_same_capsules_and_their_union_keeps_it():
    from fabricate.mesh import GRID

    rng = np.random.default_rng(1)
    fewer = 0
    for _ in range(6):
        # two capsules a few grid steps apart: their union is all slivers
        off = rng.normal(size=3) * 3e-5
        seg = seg_of([[0, 0, 0], off], [[10, 0, 0], [10, 0, 0] + off + rng.normal(size=3) * 3e-5],
                     1.0)
        roll, facets = rng.uniform(0, 2 * math.pi, 2), np.array([[12, 3], [12, 3]])
        own, at = capsules(seg, 0.05, roll, facets), capsules(seg, 0.05, roll, facets, GRID)
        for p, q in zip(own, at):
            assert np.array_equal(np.asarray(p.to_mesh64().vert_properties),
                                  np.asarray(q.to_mesh64().vert_properties))
            assert q.get_tolerance() == GRID
        assert len({q.original_id() for q in at}) == 2
        u_own = m3d.Manifold.batch_boolean(own, m3d.OpType.Add)
        u_at = m3d.Manifold.batch_boolean(at, m3d.OpType.Add)
        assert u_at.get_tolerance() == GRID and u_at.genus() == 0
        assert u_at.num_tri() <= u_own.num_tri()
        fewer += u_at.num_tri() < u_own.num_tri()
        assert abs(u_at.volume() - u_own.volume()) <= 1e-6 * u_own.volume()
    assert fewer >= 2  # the slivers collapsed as the union made them


@pytest.mark.parametrize("second, shared", [
    ([[10, 0, 0], [20, 0, 0], [20, 10, 0], [10, 10, 0]], "edge"),
    ([[10, 10, 0], [20, 10, 0], [20, 20, 0], [10, 20, 0]], "corner"),
])
@pytest.mark.parametrize("colours", [(0, 0), (0, 3)])
def test_plates_that_share_an_edge_or_a_corner_overlap_into_one_clean_body(second, shared,
                                                                           colours):
    # flat leaves on a lattice of the plant's angles meet exactly: touching, the union
    # kept both side walls back to back or met along one edge; grown by PLATE_GROWTH
    # they overlap, and the union is one closed body: the two grown squares, less
    # their overlap. Of one colour they are one plate; of two, two plates a layer
    # apart, the second PLATE_STEP thicker a side
    import trimesh

    from fabricate.segments import Polygons
    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]] + second, dtype=float)
    poly = Polygons(v, np.array([0, 4, 8]), np.zeros(2, np.int64), np.zeros(2, np.int64),
                    np.zeros(2, np.int64))
    parts, owner = solids.plates(poly, 0.9, groups=solids.plate_groups(poly, np.array(colours)))
    assert owner == ([0] if colours[0] == colours[1] else [0, 1])
    mm = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add).to_mesh64() if len(parts) > 1 \
        else parts[0].to_mesh64()
    mesh = trimesh.Trimesh(np.asarray(mm.vert_properties)[:, :3], np.asarray(mm.tri_verts))
    assert mesh.is_watertight and mesh.is_volume and len(mesh.split(only_watertight=False)) == 1
    _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    assert np.all(uses == 2)  # no edge where the two plates meet alone
    g = solids.PLATE_GROWTH
    side = 10 + 2 * g
    overlap = 2 * g * side if shared == "edge" else (2 * g) ** 2
    step = 0.0 if len(parts) == 1 else 2 * solids.PLATE_STEP
    assert mesh.volume == pytest.approx(0.9 * (2 * side ** 2 - overlap) + step * side ** 2,
                                        rel=1e-9)


def test_coplanar_leaves_group_by_colour_and_apart_from_other_planes():
    # three squares in z = 0 (the third far off), one in z = 5 over the first, one
    # more in z = 0 of another colour over the first two: the two of one colour that
    # meet in z = 0 make one plate, the far one and the one above their own, the
    # other colour its own a layer thicker; a triangle with no area makes none
    from fabricate.segments import Polygons
    sq = np.array([[0.0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]])
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    v = np.vstack([sq, sq + [2, 2, 0], flat, sq + [50, 0, 0], sq + [0, 0, 5], sq + [1, 1, 0]])
    offsets = np.array([0, 4, 8, 11, 15, 19, 23])
    z = np.zeros(6, np.int64)
    poly = Polygons(v, offsets, z, z, z)
    groups, layer = solids.plate_groups(poly, np.array([1, 1, 1, 1, 1, 2]))
    assert [g.tolist() for g in groups] == [[0, 1], [3], [4], [5]]
    assert layer.tolist() == [0, 0, 0, 1]
    parts, owner = solids.plates(poly, 0.5, groups=(groups, layer))
    assert owner == [0, 3, 4, 5]
    g = solids.PLATE_GROWTH
    # two 4 mm squares overlapping by 2 mm, grown by g (mitred corners stay square)
    union_area = 2 * (4 + 2 * g) ** 2 - (2 + 2 * g) ** 2
    assert parts[0].volume() == pytest.approx(0.5 * union_area, rel=1e-9)
    assert parts[3].volume() == pytest.approx((0.5 + 2 * solids.PLATE_STEP) * (4 + 2 * g) ** 2,
                                              rel=1e-9)


def test_a_flat_plant_s_leaves_print_as_few_plates():
    # 6,560 leaves in one plane, of 8 depths: 20 plates, each of one colour; where
    # all 8 colours come near each other, 8 layers. Planes are found without
    # comparing every pair of polygons
    from fabricate import colors, pipeline, spec, turtle
    s = spec.loads('[lsystem]\naxiom = "A"\niterations = 8\nangle = 30\n'
                   'rules = ["A -> F[+A{+f-f-f}][-A{-f+f+f}]FA"]\n[turtle]\nstep = 4\n'
                   "step_scale = 0.7\nradius = 0.4\nheading = [1, 0, 0]\nup = [0, 0, 1]\n")
    mods, n = pipeline.derive(s)
    drawn, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    keys = colors.polygon_keys(drawn, poly, s.color_by)
    groups, layer = solids.plate_groups(poly, keys)
    assert len(poly) == 6560 and len(groups) == 20 and layer.max() == 7
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(poly)))
    assert all(len(set(keys[g].tolist())) == 1 for g in groups)
