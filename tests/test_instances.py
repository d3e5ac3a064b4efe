"""Shared sub-structures: the plan places exactly the kept capsules, each once."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from fabricate import colors, instances, pipeline, profiles, reduce, solids, spec, turtle, union
from fabricate.mesh import Sources, built_behind, from_manifold
from fabricate.profiles import Tolerances
from fabricate.segments import rotation_z

from conftest import paper_flower, write_spec

TOL = Tolerances.from_profile(profiles.load("prusa-mk4"))
SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def _section(text: str):
    s = spec.loads(text)
    mods, n = pipeline.derive(s)
    drawn, _ = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    drawn = replace(drawn, radius=np.maximum(drawn.radius, TOL.min_radius))
    r = reduce.reduce(drawn, TOL.chord_error)
    shared = instances.find(instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn),
                            r.segments, r.facets, r.span)
    return r, shared


def _placed(shared: instances.Shared) -> list[tuple[int, np.ndarray]]:
    """Every capsule the plan puts in the section: (kept index, (3, 4) motion)."""
    out: list[tuple[int, np.ndarray]] = []

    def walk(items, motion):
        for it in items:
            t = motion if it.transform is None else motion @ np.vstack([it.transform,
                                                                         [0, 0, 0, 1]])
            if it.group < 0:
                out.append((it.index, t))
            else:
                walk(shared.groups[it.group], t)

    walk(shared.root, np.eye(4))
    return out


def _assert_covers(r: reduce.Reduced, shared: instances.Shared) -> None:
    """The placed capsules are the kept ones: same count, and each kept capsule is some
    placed capsule's image, with the same radius and sides, to 1e-6 mm."""
    kept = r.segments
    placed = _placed(shared)
    assert len(placed) == len(kept)
    idx = np.array([i for i, _ in placed])
    t = np.array([m for _, m in placed])
    a = np.einsum("kij,kj->ki", t[:, :3, :3], kept.start[idx]) + t[:, :3, 3]
    b = np.einsum("kij,kj->ki", t[:, :3, :3], kept.end[idx]) + t[:, :3, 3]
    dist, match = cKDTree((a + b) / 2).query((kept.start + kept.end) / 2)
    assert dist.max() < 1e-6
    assert len(np.unique(match)) == len(kept)  # one each
    ends = np.minimum(np.linalg.norm(a[match] - kept.start, axis=1)
                      + np.linalg.norm(b[match] - kept.end, axis=1),
                      np.linalg.norm(b[match] - kept.start, axis=1)
                      + np.linalg.norm(a[match] - kept.end, axis=1))
    assert ends.max() < 1e-6
    assert np.array_equal(kept.radius[idx[match]], kept.radius)
    assert np.array_equal(r.facets[idx[match]], r.facets)
    assert np.array_equal(kept.color[idx[match]], kept.color)


@pytest.mark.parametrize("n", [2, 4, 5])
def test_flower_plan_places_every_kept_capsule_once(n):
    r, shared = _section(paper_flower(n, 75, 0.4))
    assert shared is not None and shared.copies > 0
    if n >= 4:
        assert len(shared.build) < len(r.segments) / 4  # most capsules are copies
    _assert_covers(r, shared)


def test_a_branch_is_made_as_the_trunk_placed_one_moved_with_its_own_axis():
    # the flower's sub-structure drawn as a branch holds its axis capsule and the same
    # five solids as the one along a trunk (whose axis the trunk holds): the plan makes
    # it as that one moved, and still places every kept capsule once
    r, shared = _section(paper_flower(4, 75, 0.4))
    made_moved = [g for g in shared.groups
                  if len(g) == 2 and g[0].group < 0 and g[1].group >= 0
                  and g[1].transform is not None]
    assert len(made_moved) == 4 - 2  # a level each, but the lowest and the section's own
    for g in made_moved:
        assert all(it.group >= 0 for it in shared.groups[g[1].group])
    _assert_covers(r, shared)


def _turn(deg: float, shift: tuple) -> np.ndarray:
    return np.column_stack([rotation_z(deg), shift])


def test_solids_are_made_as_an_earlier_one_moved_only_where_one_motion_fits_each():
    Item = instances.Item
    corners = np.array([[x, y, z] for x in (0, 100) for y in (0, 100) for z in (0, 1.0)])
    a = _turn(30, (1, 2, 0))
    earlier = [(Item(3),), (Item(4),), (Item(-1, 0, None), Item(-1, 1, a))]
    move = _turn(60, (10, -3, 0))
    moved = [instances._after(move, instances._motion(it)) for it in earlier[2]]
    items = (Item(7), Item(-1, 0, moved[0]), Item(-1, 1, moved[1]))
    out = instances._as_moved(items, earlier, corners)
    assert [(it.index, it.group) for it in out] == [(7, -1), (-1, 2)]
    assert np.allclose(out[1].transform, move, atol=1e-12)
    # one placement 1e-6 mm off (EPS is 1e-7): each is placed as it was
    off = moved[1].copy()
    off[0, 3] += 1e-6
    one_off = items[:2] + (Item(-1, 1, off),)
    assert instances._as_moved(one_off, earlier, corners) is one_off
    # other solids, or the same in another order: as they are
    swapped = (items[0], items[2], items[1])
    assert instances._as_moved(swapped, earlier, corners) is swapped
    # the motion that takes the earlier one onto itself places it where it was built
    out = instances._as_moved((Item(8), Item(-1, 0, None), Item(-1, 1, a)), earlier, corners)
    assert [(it.index, it.group, it.transform) for it in out] == [(8, -1, None), (-1, 2, None)]


def test_trunks_merged_across_placements_are_built_once():
    # the flower's trunk F F F is one merged capsule over three placements; it belongs
    # to the placement that holds all three, and the placements under it differ from
    # the branch placements that keep their own trunks
    r, shared = _section(paper_flower(3, 75, 0.4))
    longest = np.argmax(np.linalg.norm(r.segments.end - r.segments.start, axis=1))
    assert np.isclose(np.linalg.norm(r.segments.end[longest] - r.segments.start[longest]), 75)
    assert sum(1 for i, _ in _placed(shared) if i == longest) == 1
    _assert_covers(r, shared)


TRUNKS = ('[lsystem]\naxiom = "F"\niterations = 3\nangle = 22.5\n'
          'rules = ["F -> FF-[-F+F+F]+[+F-F-F]"]\n'
          "[turtle]\nstep = 1\nradius = 0.3\nheading = [0, 1, 0]\nup = [0, 0, 1]\n"
          "[print]\nsize = 60\n")


def test_regions_are_the_deepest_placement_of_each_drawn_segment():
    # F -> FF...: at n = 2 the axiom's F (placement 1) draws F^1 F^1 then two branches
    # of three F^1, each F^1 a placement of 8 segments (2 to 9) deeper than it
    s = spec.loads(TRUNKS.replace("iterations = 3", "iterations = 2"))
    mods, n = pipeline.derive(s)
    drawn, _ = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    region = instances.regions(instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn))
    assert len(drawn) == 64 and region.tolist() == np.repeat(np.arange(2, 10), 8).tolist()
    assert instances.placements(s.lsystem.axiom, s.lsystem.grammar, n,
                                drawn.select(np.arange(63))) is None


def _trunks(n: int):
    """TRUNKS at n, as the build draws it (scaled, thickened), and its placements."""
    s = spec.loads('name = "trunks"\n' + TRUNKS.replace("iterations = 3", f"iterations = {n}"))
    mods, n = pipeline.derive(s)
    drawn, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    drawn = drawn.scaled(pipeline.fit_scale(drawn, poly, 1, 60, TOL.min_radius))
    drawn = replace(drawn, radius=np.maximum(drawn.radius, TOL.min_radius))
    return s, drawn, instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn)


def _lone(placed: instances.Placements, r: reduce.Reduced) -> int:
    return len(instances.find(placed, r.segments, r.facets, r.span).build)


def test_regions_holding_kept_capsules_stop_at_placements_that_hold_none():
    # the flower 12 mm across at n = 5: its newest twigs (0.025 mm) are absorbed, so
    # many of its deepest placements (F^1: a stem and two twigs) hold no kept capsule
    # wholly inside them, and the stems' runs are not cut there
    s = spec.loads(paper_flower(5, 6, 0.4))
    mods, n = pipeline.derive(s)
    drawn, _ = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    drawn = replace(drawn, radius=np.maximum(drawn.radius, TOL.min_radius))
    placed = instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn)
    r = reduce.reduce(drawn, TOL.chord_error)
    tree = placed.tree
    depth = np.zeros(len(tree.key), dtype=np.int64)
    for node in range(1, len(tree.key)):
        depth[node] = depth[tree.parent[node]] + 1
    # by the definition: the deepest placement with a kept capsule wholly inside it
    want = np.zeros(len(drawn), dtype=np.int64)
    for node in np.argsort(depth, kind="stable"):
        lo, hi = tree.s0[node], tree.s1[node]
        if node and np.any((r.span[:, 0] >= lo) & (r.span[:, 1] < hi)):
            want[lo:hi] = node
    got = instances.regions(placed, r.span)
    assert got.tolist() == want.tolist()
    plain = instances.regions(placed)
    assert len(np.unique(got)) == 375 < len(np.unique(plain)) == 625


def test_runs_cut_at_placements_let_trunk_placements_be_copies(tmp_path, monkeypatch):
    # merged across placements, the trunks make F^k's placements differ, and most of
    # them are unioned capsule by capsule; cut at the placements they pass through, the
    # same runs make copies again. The solid is the same round one
    s, drawn, placed = _trunks(3)
    across = reduce.reduce(drawn, TOL.chord_error)
    cut = reduce.cut(drawn, across, instances.regions(placed, across.span))
    assert _lone(placed, cut) * 4 < _lone(placed, across)
    _assert_covers(cut, instances.find(placed, cut.segments, cut.facets, cut.span))
    # every kept run is exactly the union of its pieces: collinear, same radius, facets,
    # and covering the same interval
    whole = across.owner[cut.span[:, 0]]
    assert np.array_equal(np.unique(whole), np.arange(len(across.segments)))
    for k in range(len(across.segments)):
        a, b = across.segments.start[k], across.segments.end[k]
        u = (b - a) / np.linalg.norm(b - a)
        mine = np.flatnonzero(whole == k)
        ends = np.concatenate([cut.segments.start[mine], cut.segments.end[mine]])
        off = ends - a
        assert np.abs(off - np.outer(off @ u, u)).max() < 1e-9
        t = np.sort(np.stack([cut.segments.start[mine] - a, cut.segments.end[mine] - a]) @ u,
                    axis=0)
        t = t[:, np.argsort(t[0])]
        assert abs(t[0, 0]) < 1e-9 and abs(t[1].max() - np.linalg.norm(b - a)) < 1e-9
        assert np.all(t[0, 1:] <= np.maximum.accumulate(t[1])[:-1] + 1e-7)  # no gaps
        assert np.all(cut.segments.radius[mine] == across.segments.radius[k])
        assert np.all(cut.facets[mine] == across.facets[k])
    assert (cut.buried, cut.absorbed) == (across.buried, across.absorbed)

    b = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path / "cut")
    assert b.report["shared"]["capsules_built"] == _lone(placed, cut)
    assert b.report["capsules"] == len(cut.segments)
    stl = trimesh.load(tmp_path / "cut" / "trunks.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1
    # without the cut the build merges within placements (fewer one by one than
    # across); with neither, across. All three lie between the round capsules shrunk
    # by the tolerance and the round ones, and differ only where facets meet
    monkeypatch.setattr(reduce, "cut", lambda seg, reduced, region: reduced)
    within = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path / "within")
    w = reduce.reduce(drawn, TOL.chord_error, region=instances.regions(placed))
    assert within.report["capsules"] == len(w.segments)
    assert within.report["shared"]["capsules_built"] == _lone(placed, w) < _lone(placed, across)
    monkeypatch.setattr(pipeline, "LONE_CAPSULES", 10 ** 9)
    plain = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path / "across")
    assert plain.report["shared"]["capsules_built"] == _lone(placed, across)
    for other in (within, plain):
        gap = abs(other.report["volume_mm3"] - b.report["volume_mm3"])
        assert gap <= TOL.chord_error * stl.area and gap <= 1e-3 * b.report["volume_mm3"]


def test_the_plan_merges_within_placements_where_that_unions_fewest_one_by_one():
    # ABOP 1.24c (n = 4): cut at placements, 39 capsules are still unioned one by one,
    # as branches' pieces inside trunks are kept with their runs; merged within, 18
    s, drawn, placed = _trunks(4)
    across = reduce.reduce(drawn, TOL.chord_error)
    cut = reduce.cut(drawn, across, instances.regions(placed, across.span))
    r, shared = pipeline._shared_plan(drawn, TOL, 1, placed, across)
    assert len(shared.build) == _lone(placed, r) < _lone(placed, cut) < _lone(placed, across)
    assert _lone(placed, cut) > pipeline.LONE_CAPSULES
    _assert_covers(r, shared)


def test_tropism_bends_placements_apart_and_the_plan_still_covers():
    # tropism turns every segment towards the ground by an amount that depends on its
    # absolute heading: placements are no longer rigid copies of each other
    text = paper_flower(4, 75, 0.4, extra="elasticity = 0.05\n")  # tropism defaults to -z
    r, shared = _section(text)
    if shared is not None:
        _assert_covers(r, shared)
    _, straight = _section(paper_flower(4, 75, 0.4))
    assert shared is None or shared.copies < straight.copies


@pytest.mark.parametrize("rules", [
    '["F(x) -> F(x/3)[+F(x/3)]F(x/3)"]',          # parametric: not D0L
    '["F -> F[+F]F : 0.5", "F -> F[-F]F : 0.5"]',   # stochastic
    '["F -> F[+F%F]F"]',                             # a cut
])
def test_only_plain_systems_without_cuts_are_shared(rules):
    axiom = "F(75)" if "x" in rules else "F"
    s = spec.loads(f'[lsystem]\naxiom = "{axiom}"\niterations = 3\nangle = 30\nrules = {rules}\n'
                   "[turtle]\nstep = 75\nstep_scale = 0.3333333333333333\nradius = 0.4\n")
    mods, n = pipeline.derive(s)
    drawn, _ = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    r = reduce.reduce(drawn, TOL.chord_error)
    assert len(r.segments) > 3
    # the grammar alone decides (the pipeline passes string axioms only)
    assert instances.placements("F", s.lsystem.grammar, n, drawn) is None


def test_shared_union_is_the_flat_union_within_the_tolerance():
    r, shared = _section(paper_flower(4, 75, 0.4))
    roll = np.random.default_rng(3).uniform(0, 2 * np.pi, len(r.segments))
    caps = solids.capsules(r.segments, TOL.chord_error, roll, r.facets)
    flat = union.section(caps)
    mine = union.shared(shared, {int(i): caps[i] for i in shared.build})[0]
    assert mine.status() == m3d.Error.NoError and len(mine.decompose()) == 1
    # both lie between the round capsules shrunk by the tolerance and the round ones
    assert abs(mine.volume() - flat.volume()) <= TOL.chord_error * flat.surface_area()
    assert abs(mine.volume() - flat.volume()) / flat.volume() < 0.01


def test_a_flat_plant_is_cut_in_its_parts_to_the_solid_cut_whole():
    # Lying flat, every copy in the section's own union keeps z: its parts are cut
    # before that union (a shared solid once for its copies), the same solid as the
    # union cut whole.
    r, shared = _section(paper_flower(4, 75, 0.4))
    assert all(it.transform is None or union._keeps_z(it.transform) for it in shared.root)
    assert any(it.transform is not None for it in shared.root)
    caps = solids.capsules(r.segments.select(shared.build), TOL.chord_error,
                           np.zeros(len(shared.build)), r.facets[shared.build])
    parts = dict(zip(shared.build.tolist(), caps))
    whole, no_cut = union.shared(shared, parts)
    box = np.asarray(whole.bounding_box())
    asked = []

    def cut_at(b):
        asked.append(b)
        return float(b[2]) + 0.2

    cut_parts, height = union.shared(shared, parts, cut_at=cut_at)
    np.testing.assert_allclose(asked[0], box, rtol=0, atol=1e-9)  # the union's box, unmade
    assert no_cut is None and height == pytest.approx(box[2] + 0.2, abs=1e-9)
    cut_whole = whole.trim_by_plane((0.0, 0.0, 1.0), height)
    assert len(cut_parts.decompose()) == 1
    assert cut_parts.volume() == pytest.approx(cut_whole.volume(), rel=1e-9)
    np.testing.assert_allclose(cut_parts.bounding_box(), cut_whole.bounding_box(), atol=1e-9)
    # no cut asked for: the union as it was
    assert union.shared(shared, parts, cut_at=lambda b: None)[1] is None


def test_a_copy_that_changes_heights_is_not_cut_before_the_union():
    turn = rotation_z(30.0)
    keeps = np.column_stack([turn, [4.0, -2.0, 0.0]])
    assert union._keeps_z(keeps)
    assert not union._keeps_z(np.column_stack([turn, [0.0, 0.0, 1e-12]]))  # lifted
    tilted = keeps.copy()
    tilted[2, 0] = 1e-15
    assert not union._keeps_z(tilted)
    # where one does not, nothing is cut: the caller cuts the union (a copy tilted by
    # 20° cut in its own frame would be cut aslant)
    r, shared = _section(paper_flower(3, 75, 0.4))
    assert any(it.transform is not None for it in shared.root)
    caps = solids.capsules(r.segments.select(shared.build), TOL.chord_error,
                           np.zeros(len(shared.build)), r.facets[shared.build])
    parts = dict(zip(shared.build.tolist(), caps))
    a = np.radians(20.0)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    moved = replace(shared, root=tuple(
        it if it.transform is None else
        replace(it, transform=np.column_stack([tilt @ it.transform[:, :3], it.transform[:, 3]]))
        for it in shared.root))
    solid, height = union.shared(moved, parts, cut_at=lambda b: float(b[2]) + 0.2)
    whole = union.shared(moved, parts)[0]
    assert height is None and solid.volume() == pytest.approx(whole.volume(), rel=1e-12)


def _build(tmp_path, text, name):
    s = spec.load(write_spec(tmp_path, text, f"{name}.toml"))
    return pipeline.build(s, profiles.load("prusa-mk4"), tmp_path / name, preview_png=False)


def test_pipeline_builds_shared_and_flat_to_the_same_printable_solid(tmp_path, monkeypatch):
    text = paper_flower(4, 60, 0.4, copies=6)
    shared = _build(tmp_path, text, "shared")
    assert shared.report["shared"]["copies"] > 0
    monkeypatch.setattr(instances, "find", lambda *a, **k: None)
    flat = _build(tmp_path, text, "flat")
    assert flat.report["shared"] is None
    a, b = (trimesh.load(next(p for p in x.outputs if p.suffix == ".stl")) for x in (shared, flat))
    assert a.is_watertight and b.is_watertight and a.body_count == 1
    assert abs(a.volume - b.volume) <= TOL.chord_error * b.area
    rep = json.loads((tmp_path / "shared" / f"{shared.report['name']}.report.json").read_text())
    assert rep["shared"] == shared.report["shared"]


@pytest.mark.parametrize("failures, shared", [(1, True), (2, False)])
def test_failed_shared_attempts_re_roll_then_union_every_capsule(tmp_path, monkeypatch,
                                                                 failures, shared):
    real, calls = pipeline._whole, []

    def failing(*args, **kwargs):
        info, mesh, v = real(*args, **kwargs)
        calls.append(v.self_intersecting_faces)
        if len(calls) <= failures:  # as if a capsule's face had crossed another
            face = int(np.flatnonzero(mesh.source >= 0)[0])
            v = replace(v, self_intersecting_faces=1, bad_faces=(face,))
        return info, mesh, v

    monkeypatch.setattr(pipeline, "_whole", failing)
    built = _build(tmp_path, paper_flower(3, 60, 0.4, copies=6), "fallback")
    assert len(calls) == failures + 1 == built.report["union_attempts"]
    assert (built.report["shared"] is not None) == shared
    assert built.report["bodies"] == 1


def _off_surface(mesh, seg) -> np.ndarray:
    """(f,) how far each triangle's centre lies off the round surface of its source capsule."""
    c = mesh.triangles.mean(axis=1)
    a, b = seg.start[mesh.source], seg.end[mesh.source]
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.maximum(np.einsum("ij,ij->i", d, d),
                                                             1e-300), 0, 1)
    axis = np.linalg.norm(c - (a + t[:, None] * d), axis=1)
    return seg.radius[mesh.source] - axis  # 0 on the round capsule, > 0 inside it


def test_every_triangle_names_the_capsule_it_lies_on():
    # colours, sections and re-rolls read a triangle's capsule from its run: a copy's
    # triangles name the kept capsule they stand for, not the built one
    r, shared = _section(paper_flower(4, 75, 0.4))
    caps = solids.capsules(r.segments.select(shared.build), TOL.chord_error,
                           np.zeros(len(shared.build)), r.facets[shared.build])
    ids = {p.original_id(): int(i) for i, p in zip(shared.build, caps)}
    placed = union.shared(shared, dict(zip(shared.build.tolist(), caps)))[0]
    mesh = from_manifold(placed, Sources(ids, r.segments))
    canon = built_behind(placed, Sources(ids, r.segments))
    assert np.all(mesh.source >= 0)
    off = _off_surface(mesh, r.segments)
    # within the facets' depth, but for faces manifold3d merged across the exactly
    # coplanar facets of two copies, which reach past the end of the one they name
    # (seen: 0.055 mm); a face naming the wrong capsule lies millimetres off
    assert np.all(off >= -1e-4) and np.all(off <= 2 * TOL.chord_error)
    assert np.mean(off <= solids.facet_depth(r.segments.radius, r.facets)[mesh.source]) > 0.999
    assert len(np.unique(mesh.source)) > 0.9 * len(r.segments)  # not just the built ones
    assert set(canon.tolist()) <= set(shared.build.tolist())
    assert np.array_equal(canon[shared.build], shared.build)
    before = from_manifold(placed, Sources(ids))  # by ID alone copies name the built ones
    assert np.min(_off_surface(before, r.segments)) < -1.0
    # every copy stands for a kept capsule it was copied from (same radius, moved onto it)
    copied = canon != np.arange(len(canon))
    assert copied.sum() > 0.5 * len(canon) and not np.isin(np.flatnonzero(copied),
                                                          shared.build).any()


def test_leaves_are_shared_with_the_placements_they_are_drawn_in_and_keep_their_names():
    # ABOP 1.25's bush at n = 5: each leaf (a polygon) is placed with the sub-structure
    # that draws it, so a shared solid holds its leaves; every placed plate is one of
    # the section's, once, and every plate triangle names the leaf it lies on
    s = spec.load(SAMPLES / "abop-1.25-bush.toml")
    s = replace(s, lsystem=replace(s.lsystem, iterations=5))
    mods, n = pipeline.derive(s)
    drawn, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    drawn = replace(drawn, radius=np.maximum(drawn.radius, TOL.min_radius))
    placed = instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn, poly)
    assert placed.polygons is not None and len(poly) == 135
    r = reduce.reduce(drawn, TOL.chord_error)
    shared = instances.find(placed, r.segments, r.facets, r.span)
    assert shared.plates and shared.copies > 0
    m = len(r.segments)
    where = []  # (polygon, motion) of every plate the plan places

    def walk(items, motion):
        for it in items:
            t = motion if it.transform is None else motion @ np.vstack([it.transform,
                                                                         [0, 0, 0, 1]])
            if it.group >= 0:
                walk(shared.groups[it.group], t)
            elif it.index >= m:
                where.append((it.index - m, t))

    walk(shared.root, np.eye(4))
    assert len(where) == len(poly)
    centre = np.array([poly.vertices[poly.offsets[q]:poly.offsets[q + 1]].mean(axis=0)
                       for q in range(len(poly))])
    moved = np.array([t[:3, :3] @ centre[q] + t[:3, 3] for q, t in where])
    dist, hit = cKDTree(centre).query(moved)
    assert dist.max() < 1e-6 and sorted(hit.tolist()) == list(range(len(poly)))
    built = {q for q, t in where if np.allclose(t, np.eye(4))}
    assert len(built) < len(poly) / 2  # most leaves are placed as copies

    caps = solids.capsules(r.segments.select(shared.build), TOL.chord_error,
                           np.zeros(len(shared.build)), r.facets[shared.build])
    thick = pipeline.plate_thickness(TOL)
    # as the build groups them (by colour): one plate a leaf, which sharing needs
    leaves = solids.plate_groups(poly, colors.polygon_keys(drawn, poly, s.color_by))
    assert len(leaves[0]) == len(poly)
    plates, owner = solids.plates(poly, thick, groups=leaves)
    ids = {p.original_id(): int(i) for i, p in zip(shared.build, caps)}
    ids.update({p.original_id(): m + k for k, p in enumerate(plates)})
    table = dict(zip(shared.build.tolist(), caps))
    table.update({m + q: p for q, p in zip(owner, plates)})
    solid = union.shared(shared, table)[0]
    flat = union.section(solids.capsules(r.segments, TOL.chord_error, np.zeros(m), r.facets)
                         + plates)
    assert solid.status() == m3d.Error.NoError
    # the same bodies, the zero-volume residue of coincident faces dropped as the
    # build drops it (union.drop_slivers; its count differs from union to union)
    assert len(union.drop_slivers(solid).decompose()) == \
        len(union.drop_slivers(flat).decompose())
    assert abs(solid.volume() - flat.volume()) / flat.volume() < 0.01
    anchors = pipeline._anchors(poly, np.asarray(owner))
    mesh = from_manifold(solid, Sources(ids, r.segments, anchors))
    leaf = mesh.source >= m
    assert leaf.sum() > 0 and len(np.unique(mesh.source[leaf])) > 0.9 * len(plates)
    # each plate triangle lies on the plate of the polygon it names: within half the
    # plate's thickness of that polygon's plane
    q = np.asarray(owner)[mesh.source[leaf] - m]
    normal = np.array([np.cross(*(poly.vertices[poly.offsets[i] + 1:poly.offsets[i] + 3]
                                  - poly.vertices[poly.offsets[i]])) for i in range(len(poly))])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    c = mesh.triangles[leaf].mean(axis=1)
    off = np.abs(np.einsum("ij,ij->i", c - centre[q], normal[q]))
    assert off.max() <= thick / 2 + 1e-3
    assert np.max(np.linalg.norm(c - centre[q], axis=1)) < 5.0  # its own leaf, not another


@pytest.mark.parametrize("leaf, named", [("{+f-f-f}", True), ("{f}", False)])
def test_polygons_are_named_by_placement_only_where_every_one_was_drawn(tmp_path, leaf, named):
    # each } closes a polygon, unless the turtle drops it (fewer than three distinct
    # corners): then the placements' polygon ranges would name the wrong ones, and the
    # plates join the section's own union; either way the build is one closed body
    text = ('name = "leafy"\n[lsystem]\naxiom = "A"\niterations = 3\nangle = 60\n'
            f'rules = ["A -> FF[+A{{+f-f-f}}][-A{leaf}]FF"]\n'
            "[turtle]\nstep = 4\nradius = 0.5\nheading = [1, 0, 0]\nup = [0, 0, 1]\n")
    s = spec.loads(text)
    mods, n = pipeline.derive(s)
    drawn, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    placed = instances.placements(s.lsystem.axiom, s.lsystem.grammar, n, drawn, poly)
    assert len(poly) == (14 if named else 7) and (placed.polygons is not None) == named
    b = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path)
    assert b.report["polygons"] == len(poly) and b.report["shared"]["copies"] > 0
    stl = trimesh.load(tmp_path / "leafy.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1


def test_copies_at_other_depths_keep_their_colours(tmp_path, monkeypatch):
    text = paper_flower(4, 60, 0.4, copies=6)
    built = _build(tmp_path, text, "shared")
    monkeypatch.setattr(instances, "find", lambda *a, **k: None)
    flat = _build(tmp_path, text, "flat")
    assert built.report["shared"]["copies"] > 0
    assert built.report["colors"] == flat.report["colors"] == 5  # depths 0..4


def test_section_colours_come_from_the_rotation_not_the_copies(tmp_path, monkeypatch):
    # copies inside a section are turned too; the section of a triangle must still be
    # the rotation of its section only, as when every capsule is built
    text = paper_flower(3, 60, 0.4, copies=6, extra='[output]\ncolor_by = "section"\n')
    shared = _build(tmp_path, text, "shared")
    monkeypatch.setattr(instances, "find", lambda *a, **k: None)
    flat = _build(tmp_path, text, "flat")
    assert shared.report["shared"]["copies"] > 0 and shared.report["colors"] == 6

    def per_section(b):
        tm = trimesh.Trimesh(b.mesh.vertices, b.mesh.faces, process=False)
        c = tm.triangles_center - tm.bounds.mean(axis=0)  # the axis: the box's centre
        z = (c[:, 0] + 1j * c[:, 1]) * tm.area_faces
        return np.array([[np.sum(tm.area_faces[b.mesh.section == k]),
                          np.angle(np.sum(z[b.mesh.section == k]), deg=True)]
                         for k in range(6)])

    a, f = per_section(shared), per_section(flat)
    assert np.allclose(a[:, 0], f[:, 0], rtol=0.01)  # each section's area
    assert np.all(np.abs((a[:, 1] - f[:, 1] + 180) % 360 - 180) < 1.0)  # and direction
    assert np.allclose(np.diff(np.sort(a[:, 1] % 360)), 60.0, atol=1.0)


def test_multi_material_unions_every_capsule(tmp_path):
    s = spec.load(write_spec(tmp_path, paper_flower(2, 60, 0.4, copies=6), "mm.toml"))
    built = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path / "mm", preview_png=False,
                           multi_material=True)
    assert built.report["shared"] is None


@pytest.mark.parametrize("limit, found", [(156, False), (157, True)])
def test_derivations_with_too_many_placements_are_not_walked(monkeypatch, limit, found):
    # the flower at n = 4 has 1 + 5 + 25 + 125 = 156 placements that draw two segments
    # or more; the count is known from the grammar before any is walked
    monkeypatch.setattr(instances, "MAX_NODES", limit)
    r, shared = _section(paper_flower(4, 75, 0.4))
    assert (shared is not None) == found


def test_a_copy_on_the_axis_of_another_section_s_thinner_twig_names_its_own_capsule():
    # Turned half round, this plant's first stem lies exactly where a thin twig of the
    # unturned section lies: the nearest kept capsule to a copy's run was the twig, and
    # the build stopped with "a shared sub-structure was placed where no capsule is"
    s = spec.loads('[lsystem]\naxiom = "FA"\niterations = 3\nangle = 18\n'
                   'rules = ["A -> [\\\\^F]!-[+!F]A", "F -> F[+F]"]\n'
                   "[turtle]\nstep = 20\nstep_scale = 0.6\nradius = 0.3\nwidth_scale = 0.6\n"
                   '[symmetry]\ncopies = 6\n[print]\nsize = 150\nbase = "plinth"\n')
    built = pipeline.build(s, profiles.load("prusa-mk4"), None, preview_png=False)
    r, mesh = built.report, built.mesh
    assert r["shared"]["copies"] > 0
    assert r["watertight"] and r["bodies"] == 1 and r["self_intersecting_faces"] == 0
    stl = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert stl.is_watertight and stl.body_count == 1
