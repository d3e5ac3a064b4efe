"""Per-colour regions: disjoint, closed, and together the solid (plinth included)."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from fabricate import materials, mesh, solids
from fabricate.segments import Polygons, Segments

CHORD = 0.05


def _branch(copies: int = 1) -> tuple[solids.Recipe, np.ndarray]:
    """A stem of colour 0 and a branch of colour 1 from its top, equal in radius: the
    two capsules' balls about the joint are equal, where cutting one colour with the
    other's own capsules left slivers."""
    seg = Segments(np.array([[2.0, 0, 1], [2.0, 0, 11]]), np.array([[2.0, 0, 11], [6.0, 0, 15]]),
                   np.full(2, 0.8), np.array([0, 1]), np.zeros(2, np.int64))
    facets = solids.facets_for(seg.radius, CHORD)
    recipe = solids.Recipe(seg, np.array([0.3, 1.9]), facets, Polygons.empty(), 0.8)
    return recipe, np.array([0, 1])


def _as_trimesh(region: m3d.Manifold) -> trimesh.Trimesh:
    m = mesh.from_manifold(region)
    return trimesh.Trimesh(m.vertices, m.faces, process=False)


@pytest.mark.parametrize("copies", [1, 3])
def test_colours_meeting_at_a_joint_are_closed_disjoint_and_make_the_solid(copies):
    recipe, keys = _branch()
    plinth = m3d.Manifold.cube((30, 30, 2), center=True).translate((0, 0, 0.5))
    parts = recipe.parts()
    whole = m3d.Manifold.batch_boolean(
        [m3d.Manifold.batch_boolean(parts, m3d.OpType.Add).rotate((0, 0, 360.0 * k / copies))
         for k in range(copies)] + [plinth], m3d.OpType.Add)
    colours, merged = materials.groups(keys, "depth", copies, 4)
    assert merged == 0 and colours == [[0], [1]]
    out = materials.regions(recipe, keys, "depth", colours, copies, whole, [], 1.2 * CHORD)
    assert [k for k, _ in out] == [0, 1]
    (_, first), (_, second) = out
    for region in (first, second):
        t = _as_trimesh(region)  # trimesh's verdict, on the mesh a file holds
        assert t.is_watertight and t.is_winding_consistent and t.volume > 0
    assert (first ^ second).volume() < 1e-9 * whole.volume()
    assert first.volume() + second.volume() == pytest.approx(whole.volume(), rel=1e-9)
    # the plinth and the stem's foot are the first colour's, the branch's tip the second's
    tip = m3d.Manifold.sphere(0.1, 16).translate((6.0, 0, 15))
    foot = m3d.Manifold.sphere(0.1, 16).translate((2.0, 0, 3))
    low = m3d.Manifold.cube((1, 1, 1), center=True).translate((12, 12, 0))
    for probe in (foot, low):
        assert (first ^ probe).volume() == pytest.approx(probe.volume(), rel=1e-6)
    assert (second ^ tip).volume() == pytest.approx(tip.volume(), rel=1e-6)
    # the second colour holds its capsule but a collar where it leaves the stem, no
    # thicker than the first colour's margin
    branch = parts[1]
    stem_grown = recipe.parts(2 * 1.2 * CHORD, np.array([0]))[0]
    assert (second ^ branch).volume() == pytest.approx((branch - stem_grown).volume(), rel=1e-6)


def test_colours_past_the_limit_merge_into_the_last():
    assert materials.groups(np.array([3, 1, 1, 2, 5]), "depth", 1, 4) == ([[1], [2], [3], [5]], 0)
    assert materials.groups(np.array([3, 1, 1, 2, 5]), "depth", 1, 2) == ([[1], [2, 3, 5]], 2)
    assert materials.groups(np.zeros(4, np.int64), "section", 3, 4) == ([[0], [1], [2]], 0)
    recipe, keys = _branch()
    whole = m3d.Manifold.batch_boolean(recipe.parts(), m3d.OpType.Add)
    # a stem of two colours past a limit of two: the second and third are the second's
    out = materials.regions(recipe, np.array([0, 2]), "depth", [[0], [1, 2]], 1, whole, [],
                            1.2 * CHORD)
    assert [k for k, _ in out] == [0, 1]
    assert sum(r.volume() for _, r in out) == pytest.approx(whole.volume(), rel=1e-9)


def test_grown_parts_hold_their_parts_with_the_margin_to_spare():
    recipe, _ = _branch()
    for part, grown in zip(recipe.parts(), recipe.parts(0.01)):
        assert (part - grown).is_empty()
        # a scaled ball: every facet at least grow cos(pi / sides) farther out
        assert grown.volume() > part.volume() + 0.009 * part.surface_area()


def test_grown_plates_are_those_of_the_polygons_that_made_plates():
    # three polygons, the middle one with no area: plates 0 and 1 are polygons 0 and 2
    sq = np.array([[0.0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]])
    line = np.array([[0.0, 0, 9], [1, 0, 9], [2, 0, 9]])
    poly = Polygons(np.vstack([sq, line, sq * 0.5 + [0, 0, 20]]), np.array([0, 4, 7, 11]),
                    np.zeros(3, np.int64), np.zeros(3, np.int64), np.zeros(3, np.int64))
    made, owner = solids.plates(poly, 0.8)
    assert owner == [0, 2]
    seg = Segments(np.zeros((1, 3)), np.array([[0.0, 0, 1]]), np.full(1, 0.5), np.zeros(1, np.int64),
                   np.zeros(1, np.int64))
    recipe = solids.Recipe(seg, np.zeros(1), solids.facets_for(seg.radius, CHORD), poly, 0.8)
    (grown,) = recipe.parts(0.1, np.array([2]))  # the second plate: polygon 2, 2 mm square
    side = 2.0 + 2 * (solids.PLATE_GROWTH + 0.1)
    assert grown.volume() == pytest.approx(side * side * (0.8 + 0.2), rel=1e-9)
    assert abs(grown.bounding_box()[2] - (20 - 0.5)) < 1e-9
    assert len(recipe.parts(0.1)) == 1 + 2
