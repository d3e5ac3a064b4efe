"""Printer-aware finishing: thickness, base, islands, orientation, fit; and `fabricate check`."""

from __future__ import annotations

import math

import manifold3d as m3d
import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from fabricate import checks, finish, pipeline, profiles, spec, turtle
from fabricate.cli import app
from fabricate.errors import GeometryError

from conftest import paper_flower

MK4 = profiles.load("prusa-mk4")
FDM = [p for p in profiles.known() if profiles.load(p).technology == "fdm"]


def flat_spec(axiom, extra="", iterations=0, rules="[]"):
    return spec.loads(f'[lsystem]\naxiom = "{axiom}"\niterations = {iterations}\nangle = 60\n'
                      f"rules = {rules}\n[turtle]\nstep = 10\nradius = 1\nheading = [1, 0, 0]\n"
                      f"up = [0, 0, 1]\n{extra}")


def sample_surface(mesh, count, seed=0):
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pts, _ = trimesh.sample.sample_surface(tm, count, seed=seed)
    return pts


def distance_to_segments(p, a, b):
    d = b - a
    t = np.clip(np.einsum("pij,ij->pi", p[:, None, :] - a[None], d) / np.einsum("ij,ij->i", d, d), 0, 1)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=2).min(axis=1)


def test_thin_radius_is_thickened_to_the_minimum_feature_everywhere():
    s = spec.loads('[lsystem]\naxiom = "F[+F][-F]F[&F]"\niterations = 0\nangle = 40\n'
                   "[turtle]\nstep = 8\nradius = 0.1\n[print]\nbase = \"none\"\n")
    b = pipeline.build(s, MK4, None)
    seg, _ = turtle.interpret(s.lsystem.axiom, s.turtle, s.lsystem.angle, 0)
    r = MK4.min_feature / 2
    # the skeleton as placed: same shift as the mesh (centred on the bed, on z = 0)
    lo_s = np.minimum(seg.start, seg.end).min(0) - r
    hi_s = np.maximum(seg.start, seg.end).max(0) + r
    lo_m, hi_m = b.mesh.bounds()
    shift = (lo_m + hi_m) / 2 - (lo_s + hi_s) / 2
    shift[2] = lo_m[2] - lo_s[2]
    pts = sample_surface(b.mesh, 4000)
    dist = distance_to_segments(pts, seg.start + shift, seg.end + shift)
    # every surface point is at least the minimum radius (less the chord tolerance) from
    # the skeleton: each strand is at least the minimum feature thick
    assert dist.min() >= r - MK4.tolerance - 0.02
    assert b.report["thickened"] == 5
    assert b.report["thinnest_strand_mm"] == {"drawn": pytest.approx(0.2), "printed": pytest.approx(0.45)}


@pytest.mark.parametrize("base", ["flat", "plinth"])
def test_bases_stand_on_z0_with_the_reported_contact_area(base, tmp_path):
    s = spec.loads('name = "b"\n[lsystem]\naxiom = "F[&F][^F]"\niterations = 0\nangle = 40\n'
                   f'[turtle]\nstep = 20\nradius = 1.5\n[print]\nbase = "{base}"\n')
    b = pipeline.build(s, MK4, tmp_path)
    tm = trimesh.load(tmp_path / "b.stl")
    assert tm.bounds[0][2] == pytest.approx(0.0, abs=1e-6)
    on_bed = np.all(tm.triangles[:, :, 2] < 1e-4, axis=1)
    assert on_bed.any()
    area = float(tm.area_faces[on_bed].sum())
    assert b.report["base"] == base
    assert area == pytest.approx(b.report["base_contact_mm2"], rel=0.02)
    if base == "plinth":
        assert area >= math.pi * 8 ** 2 * 0.98  # a disc at least 16 mm across
    else:
        assert area > 1.0
    centre = (tm.bounds[0][:2] + tm.bounds[1][:2]) / 2
    np.testing.assert_allclose(centre, np.array(MK4.build_volume[:2]) / 2, atol=1e-3)


def test_auto_base_picks_flat_for_flat_models_and_plinth_for_a_stem():
    assert pipeline.build(flat_spec("F[+F][-F]"), MK4, None).report["base"] == "flat"
    stem = spec.loads('[lsystem]\naxiom = "FF[&F][^F]"\niterations = 0\nangle = 40\n'
                      "[turtle]\nstep = 20\nradius = 1\n")
    assert pipeline.build(stem, MK4, None).report["base"] == "plinth"


def test_floating_piece_is_an_error_with_the_count():
    with pytest.raises(GeometryError, match=r"falls apart into 3 separate pieces .*islands = \"drop\""):
        pipeline.build(flat_spec("FfFfF"), MK4, None)


def test_islands_drop_keeps_the_largest():
    b = pipeline.build(flat_spec("FFfF", '[print]\nislands = "drop"\n'), MK4, None)
    assert b.report["bodies"] == 1 and b.report["islands_dropped"] == 1
    assert b.report["islands_dropped_mm3"] > 0


def test_a_closed_cavity_is_filled_and_is_not_a_piece():
    # a 10 mm cube with a 2 mm pocket sealed inside: two shells, the inner facing in
    hollow = m3d.Manifold.cube((10, 10, 10)) - m3d.Manifold.cube((2, 2, 2)).translate((4, 4, 4))
    assert len(hollow.decompose()) == 2 and hollow.volume() == pytest.approx(992.0)
    solid, dropped, _ = finish.islands(hollow, "error")
    assert dropped == 0 and len(solid.decompose()) == 1
    assert solid.volume() == pytest.approx(1000.0)


def test_a_flat_plant_on_a_plinth_that_seals_pockets_builds_one_body(tmp_path):
    # one of 120 random leafy plants, on a resin printer: its leaves over its strands
    # on the disc sealed a pocket of 6e-4 mm³, a body of its own ("2 separate bodies")
    s = spec.loads('name = "pocket"\n[lsystem]\naxiom = "A"\niterations = 3\n'
                   'angle = 22.5\nrules = ["A -> F[+A{-f+f+f}]F[-A{.+f.-f.-f.}]A"]\n'
                   "[turtle]\nstep = 2\nradius = 1.0\n"
                   "heading = [6.123233995736766e-17, 1.0, 0]\nup = [0, 0, 1]\n"
                   '[symmetry]\ncopies = 3\n[print]\nbase = "plinth"\n')
    b = pipeline.build(s, profiles.load("elegoo-saturn4-ultra"), tmp_path, preview_png=False)
    assert b.report["base"] == "plinth" and b.report["bodies"] == 1
    stl = trimesh.load(tmp_path / "pocket.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1


def test_fit_scales_a_too_big_model_down():
    s = flat_spec("F", "[print]\nbase = \"none\"\n").with_iterations(0)
    big = spec.loads(s.source.replace("step = 10", "step = 400"))
    with pytest.raises(GeometryError, match=r"larger than the Original Prusa MK4 build volume"):
        pipeline.build(big, MK4, None)
    b = pipeline.build(big, MK4, None, fit=True)
    assert max(b.report["bbox_mm"]) <= 250.0 and max(b.report["bbox_mm"]) > 240.0


def standing(arm, base="plinth"):
    """A stem 170 mm tall with an arm ``arm`` mm long from its top, drawn upright."""
    return spec.loads('[lsystem]\naxiom = "F-(90)G"\niterations = 0\nangle = 90\nrules = []\n'
                      f"[turtle]\nstep = 170\nradius = 1\nheading = [0, 0, 1]\nup = [0, 1, 0]\n"
                      f'[print]\nbase = "{base}"\n'.replace("G", f"F({arm})"))


def inside_bed(built, profile, tmp_path):
    stl = trimesh.load(tmp_path / f"{built.report['name']}.stl")
    size = stl.bounds[1] - stl.bounds[0]
    assert stl.is_watertight and stl.body_count == 1
    return bool(np.all(size <= np.asarray(profile.build_volume)))


@pytest.mark.parametrize("arm", [0, 200])
def test_fit_makes_room_for_the_plinth(tmp_path, arm):
    # at 300 mm a stem fitted to the bed came out 1.6 mm too tall with its plinth
    # (a stick 16 mm wide); a 200 mm arm at its top fitted to the bed's width had a
    # plinth centred under the stem that reached 30 mm past it
    mini = profiles.load("prusa-mini")
    s = standing(arm)
    s = spec.loads(s.source.replace("step = 170", "step = 300")) if arm == 0 else s
    with pytest.raises(GeometryError, match="larger than the Original Prusa MINI"):
        pipeline.build(s, mini, None, preview_png=False)
    b = pipeline.build(s, mini, tmp_path, fit=True, preview_png=False)
    assert b.report["base"] == "plinth"
    assert inside_bed(b, mini, tmp_path)
    assert max(b.report["bbox_mm"]) > 170.0  # fitted, not merely shrunk


def test_a_model_too_large_once_finished_is_refused_before_it_is_checked(monkeypatch):
    # the figure fits the bed, its plinth reaches 27 mm past it: its checks would be
    # in vain, as it is refused (or with --fit built again smaller)
    measured = []
    monkeypatch.setattr(checks, "measure", lambda *a, **k: measured.append(1))
    too_wide = r"is 18\d\.\d × .* larger than the Original Prusa MINI"
    with pytest.raises(GeometryError, match=too_wide):
        pipeline.build(standing(160), profiles.load("prusa-mini"), None, preview_png=False)
    assert measured == []


def test_orient_keeps_the_model_in_the_build_volume(tmp_path):
    # standing, a 10 mm rod overhangs least (its lower cap, not its underside), but
    # 240 mm do not stand in the MK4's 220
    s = flat_spec("F", '[print]\nbase = "none"\n')
    s = spec.loads(s.source.replace("step = 10", "step = 230").replace("radius = 1", "radius = 5"))
    b = pipeline.build(s, MK4, tmp_path, orient=True, preview_png=False)
    assert inside_bed(b, MK4, tmp_path)
    assert b.report["bbox_mm"][2] < 11.0
    rod = m3d.Manifold.cylinder(230, 5.0, 5.0, 32).rotate((0.0, 90.0, 0.0))
    box = finish.orient(rod, 45.0, 0.4)[0].bounding_box()
    assert box[5] - box[2] > 220.0  # where it need not fit, it stands


def test_orient_lays_a_standing_flat_figure_down():
    # The paper's branching drawn in the upright xz-plane overhangs everywhere;
    # lying in the xy-plane it does not.
    s = spec.loads(paper_flower(2, 60, 1, up=(0, 1, 0), extra='[print]\nbase = "none"\n'))
    plain = pipeline.build(s, MK4, None).report
    oriented = pipeline.build(s, MK4, None, orient=True).report
    assert plain["supports_needed"] and not oriented["supports_needed"]
    assert oriented["overhang_mm2"] < 0.2 * plain["overhang_mm2"]
    assert oriented["orientation_deg"] in ([90, 0], [-90, 0])
    assert oriented["bbox_mm"][2] < 2.5


def test_report_has_material_and_overhang_figures():
    r = pipeline.build(flat_spec("F[+F]"), MK4, None).report
    assert r["mass_g"] == pytest.approx(r["volume_mm3"] * MK4.density / 1000)
    assert r["filament_m"] == pytest.approx(r["volume_mm3"] / (math.pi * 0.875 ** 2) / 1000)
    for key in ("overhang_mm2", "overhang_percent", "supports_needed", "genus",
                "base_contact_mm2"):
        assert key in r


def write_stl(path, tm):
    path.write_bytes(trimesh.exchange.stl.export_stl(tm))
    return path


def run_check(path):
    return CliRunner().invoke(app, ["check", str(path), "--printer", "prusa-mk4"])


def test_check_flags_a_cube_with_a_missing_face(tmp_path):
    cube = trimesh.creation.box((20, 20, 20))
    open_cube = trimesh.Trimesh(cube.vertices, cube.faces[2:], process=False)
    r = run_check(write_stl(tmp_path / "open.stl", open_cube))
    assert r.exit_code == 3
    assert "open (boundary) edges" in r.output


def test_check_of_an_open_mesh_names_its_edges_not_a_volume(tmp_path):
    cube = trimesh.creation.box((20, 20, 20))
    r = run_check(write_stl(tmp_path / "open.stl", trimesh.Trimesh(
        cube.vertices, cube.faces[1:], process=False)))
    assert r.exit_code == 3
    problems = [line.split(None, 1)[1] for line in r.output.splitlines()
                if line.startswith("  problem")]
    assert problems == ["3 open (boundary) edges"]  # not "volume nan mm³ is not positive"


def test_check_flags_a_thin_fin(tmp_path):
    body = m3d.Manifold.cube((20, 20, 20))
    fin = m3d.Manifold.cube((10, 0.2, 10)).translate((20, 5, 5))  # sticks out 10 mm
    mesh = (body + fin).to_mesh()
    tm = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))
    r = run_check(write_stl(tmp_path / "fin.stl", tm))
    assert r.exit_code == 3, r.output
    assert "walls thinner than 0.23 mm (down to 0.20 mm)" in r.output


def test_check_passes_a_good_mesh_of_ours_and_reads_3mf(tmp_path):
    s = spec.loads('name = "ok"\n' + flat_spec("F[+F][-F]").source)
    pipeline.build(s, MK4, tmp_path)
    for f in ("ok.stl", "ok.3mf"):
        r = run_check(tmp_path / f)
        assert r.exit_code == 0, r.output
        assert "printable" in r.output


def test_fdm_profiles_share_the_geometry_and_contain_the_smallest_bed():
    # Every FDM profile builds the same solid (same minimum feature, tolerance, layer and
    # nozzle), and every bed contains prusa-mini's: test_samples slices each sample on
    # that bed, so each fits every FDM printer.
    ref = profiles.load("prusa-mini")
    for name in FDM:
        p = profiles.load(name)
        assert (p.min_feature, p.tolerance, p.layer_height, p.nozzle_diameter) == (
            ref.min_feature, ref.tolerance, ref.layer_height, ref.nozzle_diameter)
        assert all(a >= b for a, b in zip(p.build_volume, ref.build_volume)), name


def test_motion_moves_points_where_replay_moves_the_solid():
    cube = m3d.Manifold.cube((1.0, 2.0, 3.0))
    ops = [("rotate", (30.0, -45.0, 0.0)), ("translate", (1.0, 2.0, 3.0)), ("trim", -50.0),
           ("rotate", (90.0, 0.0, 0.0)), ("translate", (0.0, 0.0, 7.5))]
    r, t = finish.motion(ops)
    before = np.asarray(cube.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
    after = np.asarray(finish.replay(cube, ops).to_mesh64().vert_properties)[:, :3]
    moved = before @ r.T + t
    # the same points, in whatever order manifold3d keeps them
    assert np.abs(np.sort(moved, axis=0) - np.sort(after, axis=0)).max() < 1e-12


def test_a_plinth_holds_the_lowest_point_of_a_figure_low_at_both_ends(tmp_path):
    # two copies of a strand running out and down from the axis: its lowest points are
    # the two tips, 115 mm apart; a disc centred between them (the mean of every low
    # point) held nothing, and the plinth came out a body of its own
    s = spec.loads('name = "vee"\n[lsystem]\naxiom = "F"\niterations = 0\nangle = 0\n'
                   "[turtle]\nstep = 60\nradius = 1\n"
                   "heading = [0.9578262852, 0, -0.2873478856]\nup = [0, 1, 0]\n"
                   '[symmetry]\ncopies = 2\n[print]\nbase = "plinth"\n')
    b = pipeline.build(s, MK4, tmp_path)
    assert b.report["base"] == "plinth" and b.report["bodies"] == 1
    stl = trimesh.load(tmp_path / "vee.stl")
    assert stl.is_watertight and len(stl.split(only_watertight=False)) == 1
    # the disc (the faces on the bed) lies under one tip, not between the two
    lo, hi = stl.bounds
    bed = stl.triangles_center[stl.triangles_center[:, 2] < 1e-6]
    centre_x = (lo[0] + hi[0]) / 2
    assert len(bed) and np.abs(bed[:, 0] - centre_x).min() > 20
