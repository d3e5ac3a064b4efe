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
    out, merged = materials.regions(recipe, keys, "depth", copies, whole, [], 4, 1.2 * CHORD)
    assert merged == 0 and [k for k, _ in out] == [0, 1]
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


def test_one_colour_is_the_solid_itself_and_colours_past_the_limit_merge_into_the_last():
    recipe, keys = _branch()
    whole = m3d.Manifold.batch_boolean(recipe.parts(), m3d.OpType.Add)
    out, merged = materials.regions(recipe, np.zeros(2, np.int64), "depth", 1, whole, [], 4,
                                    1.2 * CHORD)
    assert merged == 0 and len(out) == 1 and out[0][1] is whole
    out, merged = materials.regions(recipe, keys, "depth", 1, whole, [], 1, 1.2 * CHORD)
    assert merged == 1 and len(out) == 1 and out[0][0] == 0
    assert out[0][1].volume() == pytest.approx(whole.volume(), rel=1e-12)


def test_grown_parts_hold_their_parts_with_the_margin_to_spare():
    recipe, _ = _branch()
    for part, grown in zip(recipe.parts(), recipe.parts(0.01)):
        assert (part - grown).is_empty()
        # a scaled ball: every facet at least grow cos(pi / sides) farther out
        assert grown.volume() > part.volume() + 0.009 * part.surface_area()
