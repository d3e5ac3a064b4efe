from dataclasses import replace

import numpy as np
import pytest
import trimesh

from fabricate import pipeline, profiles, spec, union
from fabricate.errors import SpecError
from fabricate.mesh import GRID

from conftest import MINIMAL, leafy, paper_flower

MK4 = profiles.load("prusa-mk4")


def test_auto_iterations_stop_before_min_step():
    s = spec.loads(MINIMAL.replace("iterations = 1", 'iterations = "auto"')
                   + "[turtle]\nstep = 70\nstep_scale = 0.3333333333333333\nmin_step = 1.0\n")
    mods, n = pipeline.derive(s)
    assert n == 3  # 70/27 = 2.6 mm >= 1 mm; 70/81 = 0.86 mm would not be
    assert mods.count("F") == 3 ** 3


def test_auto_iterations_with_parametric_lengths():
    s = spec.loads('[lsystem]\naxiom = "A(8)"\niterations = "auto"\n'
                   'rules = ["A(l) -> F(l)[+A(l/2)]A(l/2)"]\n[turtle]\nmin_step = 1.0\n')
    _, n = pipeline.derive(s)
    assert n == 4  # F(8), F(4), F(2), F(1); the next would draw F(0.5)


def test_auto_needs_min_step():
    with pytest.raises(SpecError, match=r'"auto" needs turtle\.min_step > 0'):
        spec.loads(MINIMAL.replace("iterations = 1", 'iterations = "auto"'))


def test_print_size_gives_exactly_that_largest_dimension(tmp_path):
    # (a flat base would take up to one layer off the height, a plinth add its disc)
    s = spec.loads(MINIMAL + "[turtle]\nstep = 3\nradius = 0.5\n[print]\nsize = 57.5\n"
                   'base = "none"\n')
    b = pipeline.build(spec.loads('name = "sized"\n' + s.source), MK4, tmp_path)
    stl = trimesh.load(tmp_path / "sized.stl")  # measured on the file, by another reader
    assert float(np.max(stl.extents)) == pytest.approx(57.5, abs=MK4.tolerance)
    assert b.report["scale"] > 1


def test_fit_scale_sizes_every_section_with_its_thickened_strands():
    # mixed radii, some thickened after scaling and some not, three sections and a
    # polygon: the factor found must give exactly ``size`` by the plain definition
    from fabricate.segments import Polygons, Segments, radial_copies, radial_polygons

    rng = np.random.default_rng(7)
    n = 200
    seg = Segments(rng.normal(0, 30, (n, 3)), rng.normal(0, 30, (n, 3)),
                   rng.choice([0.1, 0.5, 2.0, 4.0], n), np.zeros(n, np.int64),
                   np.zeros(n, np.int64))
    z = np.zeros(1, np.int64)
    poly = Polygons(rng.normal(60, 5, (5, 3)), np.array([0, 5]), z, z, z)
    for polygons in (poly, Polygons.empty()):
        f = pipeline.fit_scale(seg, polygons, 3, 50.0, 0.3)
        full = radial_copies(seg, 3)
        r = np.maximum(full.radius * f, 0.3)[:, None]
        pts = [radial_polygons(polygons, 3).vertices * f] if len(polygons) else []
        lo = np.vstack([full.start * f - r, full.end * f - r] + pts).min(axis=0)
        hi = np.vstack([full.start * f + r, full.end * f + r] + pts).max(axis=0)
        assert np.max(hi - lo) == pytest.approx(50.0, rel=1e-9)


def test_thin_strands_are_thickened_to_the_minimum_feature():
    s = spec.loads(MINIMAL + "[turtle]\nradius = 0.05\n")
    b = pipeline.build(s, MK4, None)
    assert b.report["thickened"] == b.report["segments"] == 3
    lo, hi = b.mesh.bounds()
    # a strand lying along the heading (z): its width across is the minimum feature
    assert float(min(hi - lo)) == pytest.approx(MK4.min_feature, abs=2 * MK4.tolerance)


@pytest.mark.parametrize("angle, leaves", [(45, "{+f-f-f}][-A{-f+f+f}"),
                                           (60, "{+f-f-f}][-A{+f-f-f}")])
def test_flat_leaves_that_meet_on_the_plant_s_lattice_make_one_clean_solid(tmp_path, angle,
                                                                             leaves):
    # a planar plant whose angle tiles the plane: its leaves share edges and corners
    # exactly (before plates grew by solids.PLATE_GROWTH, 12 of 60 such plants failed
    # with crossing faces or a non-manifold edge)
    s = spec.loads(f'name = "flat"\n[lsystem]\naxiom = "A"\niterations = 3\n'
                   f'angle = {angle}\nrules = ["A -> FF[+A{leaves}]FF"]\n[turtle]\n'
                   "step = 4\nradius = 0.5\nheading = [1, 0, 0]\nup = [0, 0, 1]\n")
    b = pipeline.build(s, MK4, tmp_path)
    assert b.report["polygons"] == 14 and b.report["bodies"] == 1
    stl = trimesh.load(tmp_path / "flat.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1


@pytest.mark.parametrize("copies, turn", [(6, 0), (3, 0), (5, 0), (1, 17), (1, 45), (1, 60)])
def test_a_planar_leafy_plant_off_the_axes_builds_one_clean_solid(tmp_path, copies, turn):
    # each of these failed as "not a clean solid" (3 to 19 non-manifold edges, up to
    # 30 crossing faces) until coplanar leaves were united in their plane
    # (solids.plate_groups); in the axes' planes (copies 1, 2, 4, unturned) it built
    b = pipeline.build(spec.loads(leafy(copies, turn)), MK4, tmp_path)
    r = b.report
    assert r["polygons"] == 26 * copies and r["bodies"] == 1
    assert r["colors"] == 4  # stems of depths 0-2, leaves of 1-3: each keeps its own
    stl = trimesh.load(tmp_path / "leafy.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1


@pytest.mark.parametrize("rule, angle, radius, copies, base", [
    ("F[+A{+f-f-f-f}]F[-A{+f-f-f}]A", 36, 0.5, 5, "plinth"),
    ("F[+A{+f-ff-f}]F[-A{&f^f^f}]A", 120, 0.2, 3, "auto"),
])
def test_leaves_that_meet_in_defects_are_grown_again(rule, angle, radius, copies, base):
    # two of 120 random leafy plants (turned 45° about z, standing) whose first union
    # kept crossing faces on their leaves that did not mend (5; 1 non-manifold edge
    # and 10); with their plates a micron larger they build
    s = spec.loads(f'[lsystem]\naxiom = "A"\niterations = 2\nangle = {angle}\n'
                   f'rules = ["A -> {rule}"]\n[turtle]\nstep = 2\nradius = {radius}\n'
                   "heading = [0.7071067811865476, 0.7071067811865475, 0]\n"
                   "up = [-0.7071067811865475, 0.7071067811865476, 0]\n"
                   f'[symmetry]\ncopies = {copies}\n[print]\nbase = "{base}"\n')
    b = pipeline.build(s, MK4, None, preview_png=False)
    r = b.report
    assert r["union_attempts"] == 2 and r["bodies"] == 1 and r["self_intersecting_faces"] == 0
    mesh = trimesh.Trimesh(b.mesh.vertices, b.mesh.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1


def test_polygons_become_part_of_the_one_solid():
    s = spec.loads('[lsystem]\naxiom = "F[{f+f+f}]"\niterations = 0\nangle = 90\n'
                   "[turtle]\nstep = 10\nradius = 1\nheading = [1, 0, 0]\nup = [0, 0, 1]\n")
    b = pipeline.build(s, MK4, None)
    assert b.report["polygons"] == 1 and b.report["bodies"] == 1
    lo, hi = b.mesh.bounds()
    np.testing.assert_allclose((hi - lo)[:2], [21.0, 11.0], atol=0.1)  # strand plus leaf


def test_detail_below_the_tolerance_costs_nothing(tmp_path):
    # The paper's flower at n = 6 and n = 5, 12 mm across: the sixth iteration adds
    # twigs 0.03 mm long to 0.8 mm strands. They are absorbed, so n = 6 unions no
    # more capsules than n = 5, and the printed file stays one closed body.
    def tiny(n):
        return spec.loads('name = "tiny"\n' + paper_flower(n, 6, 0.4, copies=6))

    five = pipeline.build(tiny(5), MK4, None)
    six = pipeline.build(tiny(6), MK4, tmp_path)
    r = six.report
    assert r["segments"] == 5 * five.report["segments"] == 93_750
    assert r["reduction"]["absorbed"] >= 0.75 * (r["segments"] - r["reduction"]["merged"])
    assert r["capsules"] <= five.report["capsules"]
    stl = trimesh.load(tmp_path / "tiny.stl")
    assert stl.is_watertight and stl.is_volume and len(stl.split(only_watertight=False)) == 1
    # within the tolerance of n = 5's solid, which lacks only those twigs
    assert r["volume_mm3"] == pytest.approx(five.report["volume_mm3"], rel=0.05)


def test_sections_cut_flat_before_rotation_give_the_whole_cut_flat(tmp_path):
    # With symmetry and no orientation search the flat base is cut on each section
    # before the copies are placed; with --orient the whole is cut. Same solid.
    s = spec.loads('name = "f"\n' + paper_flower(2, 30.0, 0.8, copies=6))
    fast = pipeline.build(s, MK4, tmp_path / "fast").report
    whole = pipeline.build(s, MK4, tmp_path / "whole", orient=True).report
    assert fast["base"] == whole["base"] == "flat" and whole["orientation_deg"] == [0, 0]
    assert fast["volume_mm3"] == pytest.approx(whole["volume_mm3"], rel=1e-6)
    assert fast["base_contact_mm2"] == pytest.approx(whole["base_contact_mm2"], rel=1e-6)
    a = trimesh.load(tmp_path / "fast" / "f.stl")
    b = trimesh.load(tmp_path / "whole" / "f.stl")
    assert np.allclose(a.bounds, b.bounds, atol=1e-5) and a.is_watertight and b.is_watertight
    assert a.volume == pytest.approx(b.volume, rel=1e-6)  # as another reader measures them


def _areas_by(mesh, key):
    area, _ = mesh.areas_normals()
    return np.bincount(key - key.min(), weights=area)


def test_copies_placed_against_their_core_are_the_union_of_the_whole(tmp_path, monkeypatch):
    # The flower's arms meet only at the centre: the copies' core is unioned and the
    # rest of each copy placed against it, not unioned. The same solid as the union of
    # the whole, per capsule and per section, to the 15 nm grid both are rounded to.
    s = spec.loads('name = "f"\n' + paper_flower(3, 30.0, 0.8, copies=6))
    placed = pipeline.build(s, MK4, tmp_path / "placed")
    monkeypatch.setattr(union, "core_radius", lambda seg, copies: 0.0)
    whole = pipeline.build(s, MK4, tmp_path / "whole")
    assert 0 < placed.report["core_radius_mm"] < 10 and whole.report["core_radius_mm"] is None
    a, b = placed.mesh, whole.mesh
    assert a.areas_normals()[0].sum() == pytest.approx(b.areas_normals()[0].sum(), rel=1e-7)
    assert placed.report["volume_mm3"] == pytest.approx(whole.report["volume_mm3"], rel=1e-7)
    np.testing.assert_allclose(_areas_by(a, a.source), _areas_by(b, b.source), atol=1e-4)
    np.testing.assert_allclose(_areas_by(a, a.section), _areas_by(b, b.section), rtol=1e-7)
    assert placed.report["colors"] == whole.report["colors"]
    for m, n in zip(a.bounds(), b.bounds()):
        np.testing.assert_allclose(m, n, atol=2 * GRID)
    stl = trimesh.load(tmp_path / "placed" / "f.stl")  # as another reader sees it
    assert stl.is_watertight and stl.body_count == 1
    assert stl.volume == pytest.approx(placed.report["volume_mm3"], rel=1e-7)


def test_a_core_too_small_is_caught_and_the_whole_unioned(monkeypatch):
    # With a core radius too small the copies' outer parts overlap: the placed mesh
    # fails its checks, and the whole is unioned instead.
    s = spec.loads(paper_flower(3, 30.0, 0.8, copies=6))
    right = pipeline.build(s, MK4, None)
    real, tried = union.core_radius, []
    monkeypatch.setattr(union, "core_radius", lambda seg, copies: 0.3 * real(seg, copies))
    placed = pipeline._placed

    def spy(*args):
        tried.append(placed(*args))
        return tried[-1]

    monkeypatch.setattr(pipeline, "_placed", spy)
    built = pipeline.build(s, MK4, None)
    assert tried == [None] and built.report["core_radius_mm"] is None
    assert built.report["volume_mm3"] == pytest.approx(right.report["volume_mm3"], rel=1e-7)


def test_a_flat_plant_cut_in_its_parts_is_the_plant_cut_whole(tmp_path, monkeypatch):
    # Lying flat with shared sub-structures, the base is cut in the parts of the
    # union (union.shared) and the bed made one again (mesh.flat_bed): the same
    # solid, on the same bed, as the union cut whole.
    s = spec.loads('name = "p"\n' + paper_flower(4, 60.0, 0.4))
    parts = pipeline.build(s, MK4, tmp_path / "parts")
    monkeypatch.setattr(union, "_keeps_z", lambda t: False)  # the union is cut whole
    whole = pipeline.build(s, MK4, tmp_path / "whole")
    assert parts.report["shared"]["copies"] > 0 and parts.report["base"] == "flat"
    assert parts.report["volume_mm3"] == pytest.approx(whole.report["volume_mm3"], rel=1e-6)
    for m, n in zip(parts.mesh.bounds(), whole.mesh.bounds()):
        np.testing.assert_allclose(m, n, atol=2 * GRID)
    beds = []
    for built in (parts, whole):
        stl = trimesh.load(tmp_path / ("parts" if built is parts else "whole") / "p.stl")
        assert stl.is_watertight and stl.is_winding_consistent and stl.body_count == 1
        on = np.all(stl.vertices[stl.faces][:, :, 2] == stl.bounds[0, 2], axis=1)
        beds.append((int(on.sum()), float(stl.area_faces[on].sum())))
    assert beds[0][1] == pytest.approx(beds[1][1], rel=1e-6)
    assert beds[0][0] <= beds[1][0]  # not split where the parts met


def test_sections_are_cut_only_where_the_base_is_known_flat():
    import manifold3d as m3d
    flat = np.asarray(m3d.Manifold.cube((10.0, 10.0, 1.0)).bounding_box())
    tall = np.asarray(m3d.Manifold.cube((10.0, 10.0, 8.0)).bounding_box())
    plan = pipeline._Plan(islands="error", base="auto", orient=False, max_overhang=45.0,
                          near_bed=0.4, cut=0.2, plinth_height=2.0, overlap=0.45,
                          printer="Original Prusa MK4")
    assert pipeline._section_trim(flat, plan) == pytest.approx(0.2)
    assert pipeline._section_trim(tall, plan) is None  # auto might choose a plinth
    for other in ({"orient": True}, {"base": "plinth"}, {"base": "none"}):
        assert pipeline._section_trim(flat, replace(plan, **other)) is None
    assert pipeline._section_trim(tall, replace(plan, base="flat")) == pytest.approx(0.2)


def test_products_made_ahead_are_those_of_the_mesh_built(tmp_path, monkeypatch):
    # The colours, preview and 3MF of a symmetric whole are made while it is checked;
    # where mending hands back another mesh (here the same faces in reverse order),
    # what was made ahead must give way to the products of the mesh returned.
    from test_export import read_3mf_strict

    mend = pipeline._mend
    started, stopped = [], []

    def remade(mesh, tol, ahead=None, skip=None):
        spy = None if ahead is None else (
            lambda m: ((stopped if m is None else started).append(m), ahead(m)))
        m, v, n = mend(mesh, tol, spy, skip)
        if ahead is None:
            return m, v, n
        return replace(m, faces=m.faces[::-1].copy(), source=m.source[::-1].copy(),
                       section=m.section[::-1].copy()), v, n

    monkeypatch.setattr(pipeline, "_mend", remade)
    s = spec.loads('name = "f"\n' + paper_flower(3, 30.0, 0.8, copies=6))
    built = pipeline.build(s, MK4, tmp_path)
    # made ahead once, of a clean whole (nothing stopped them), and in vain
    assert len(started) == 1 and started[0] is not built.mesh and not stopped
    model, warnings = read_3mf_strict((tmp_path / "f.3mf").read_bytes(), tmp_path)
    objs = model.GetMeshObjects()
    assert objs.MoveNext() and warnings == []
    obj = objs.GetCurrentMeshObject()
    assert obj.GetTriangleCount() == len(built.mesh.faces)
    for k in (0, 1, len(built.mesh.faces) - 1):
        assert list(obj.GetTriangle(k).Indices) == built.mesh.faces[k].tolist()


def test_products_of_a_mended_whole_are_made_while_it_is_measured(tmp_path, monkeypatch):
    # The paper's flower at n = 5 and 0.1 mm, its capsules unioned at their own
    # tolerance and its slivers left as they are, leaves 4 folds to mend: the whole's
    # products are not made or are stopped at the first crossing (whichever its
    # topology or the crossing comes first), and those of the mended mesh, started
    # while it is measured, are the ones written, not started again.
    from test_export import read_3mf_strict

    events = []
    start, measure = pipeline._Products.start, pipeline.checks.measure
    capsules = pipeline.solids.capsules
    monkeypatch.setattr(pipeline.solids, "capsules",
                        lambda seg, chord, roll, facets, tolerance: capsules(seg, chord, roll, facets))

    def starting(self, mesh, *args, **kwargs):
        events.append(("start", mesh))
        return start(self, mesh, *args, **kwargs)

    def measuring(mesh, *args, **kwargs):
        v = measure(mesh, *args, **kwargs)
        events.append(("measured", mesh))
        return v

    monkeypatch.setattr(pipeline._Products, "start", starting)
    monkeypatch.setattr(pipeline.checks, "measure", measuring)
    s = spec.loads('name = "f"\n' + paper_flower(5, 75.0, 0.4, copies=6))
    built = pipeline.build(s, profiles.with_tolerance(MK4, 0.1), tmp_path)
    assert built.report["defects_mended"] > 0 and built.report["self_intersecting_faces"] == 0
    mine = [what for what, m in events if m is built.mesh]
    assert mine == ["start", "measured"]  # started once, before its measure ended
    assert events[-1][0] == "measured" and sum(w == "measured" for w, _ in events) == 2
    model, warnings = read_3mf_strict((tmp_path / "f.3mf").read_bytes(), tmp_path)
    objs = model.GetMeshObjects()
    assert objs.MoveNext() and warnings == []
    assert objs.GetCurrentMeshObject().GetTriangleCount() == len(built.mesh.faces)


def test_a_symmetric_flower_that_had_folds_to_mend_comes_out_clean_at_once():
    # before its capsules were unioned at the grid's tolerance, the flower at n = 5 and
    # 0.1 mm had 4 folds to mend (the test above makes them again)
    s = spec.loads('name = "f"\n' + paper_flower(5, 75.0, 0.4, copies=6))
    built = pipeline.build(s, profiles.with_tolerance(MK4, 0.1), None, preview_png=False)
    assert built.report["union_attempts"] == 1 and built.report["defects_mended"] == 0
    assert built.report["self_intersecting_faces"] == 0 and built.report["triangles"] > 400_000


@pytest.mark.parametrize("printer, attempts", [("prusa-mk4", 1), ("elegoo-saturn4-ultra", 2)])
def test_a_trunk_on_the_symmetry_axis_is_unioned_once(printer, attempts):
    # six turned polygons of one trunk on the axis, and the caps on it, met face on
    # face: on the resin profile every union attempt folded, on prusa-mk4 the third
    # came out clean (a random plant of bench/sweep.py, p086)
    s = spec.loads('[lsystem]\naxiom = "FA"\niterations = 3\nangle = 90\n'
                   'rules = ["A -> FAFA\\\\[^F+]", "F -> F"]\n'
                   "[turtle]\nstep = 10\nstep_scale = 0.5\nradius = 1.0\nwidth_scale = 0.6\n"
                   '[symmetry]\ncopies = 6\n[print]\nsize = 60\nbase = "auto"\n')
    built = pipeline.build(s, profiles.load(printer), None, preview_png=False)
    r = built.report
    assert r["watertight"] and r["bodies"] == 1 and r["self_intersecting_faces"] == 0
    assert r["union_attempts"] <= attempts
    mesh = trimesh.Trimesh(built.mesh.vertices, built.mesh.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1


def test_a_figure_wholly_on_the_symmetry_axis_is_built_once():
    # 120 turned copies of one upright stem cut each other's polygons into 42,434
    # triangles of slivers in 12 s; the solid is one round stem
    text = ('[lsystem]\naxiom = "FF"\niterations = 0\nangle = 30\nrules = []\n'
            "[turtle]\nstep = 10\nradius = 1\n[symmetry]\ncopies = {}\n"
            '[print]\nbase = "none"\n')
    one = pipeline.build(spec.loads(text.format(1)), MK4, None, preview_png=False)
    many = pipeline.build(spec.loads(text.format(120)), MK4, None, preview_png=False)
    assert many.report["segments"] == 240 and many.report["capsules"] == 120
    assert many.report["triangles"] == one.report["triangles"] < 500
    assert many.report["volume_mm3"] == one.report["volume_mm3"]
    mesh = trimesh.Trimesh(many.mesh.vertices, many.mesh.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    # the round stem, as faceted within the tolerance: between it shrunk by 0.05 mm and it
    assert np.pi * (0.95 ** 2 * 20 + 4 / 3 * 0.95 ** 3) < mesh.volume < np.pi * (20 + 4 / 3)
