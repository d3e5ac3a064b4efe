"""Colour per depth or section in the 3MF, one volume per colour, and the preview picture."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import manifold3d as m3d
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from fabricate import colors, pipeline, preview, profiles, spec, turtle
from fabricate.cli import app
from fabricate.segments import radial_copies

from conftest import leafy, paper_flower, slice_to_gcode, slicer_info
from test_export import read_3mf_strict

X1C = profiles.load("bambu-x1c")  # four filaments
SAMPLES = Path(__file__).resolve().parent.parent / "samples"
def flower(copies, mode):
    return 'name = "c"\n' + paper_flower(
        2, 40, 0.8, copies, extra=f'[print]\nbase = "none"\n[output]\ncolor_by = "{mode}"\n')


def mesh_objects(model):
    objs, out = model.GetMeshObjects(), []
    while objs.MoveNext():
        out.append(objs.GetCurrentMeshObject())
    return out


def triangle_colors(obj, model):
    """(f,) packed RGBA of every triangle, read back by lib3mf."""
    props = obj.GetAllTriangleProperties()
    groups = {}
    out = []
    for p in props:
        g = groups.get(p.ResourceID)
        if g is None:
            g = groups[p.ResourceID] = model.GetBaseMaterialGroupByID(p.ResourceID)
        c = g.GetDisplayColor(p.PropertyIDs[0])
        out.append((c.Red, c.Green, c.Blue, c.Alpha))
    return out


@pytest.fixture(scope="module")
def depth_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("depth")
    s = spec.loads(flower(3, "depth"))
    return s, pipeline.build(s, X1C, out), out


def test_depth_colours_count_the_bracket_depths(depth_build, tmp_path):
    s, b, out = depth_build
    seg, _ = turtle.interpret(pipeline.derive(s)[0], s.turtle, s.lsystem.angle, 2)
    model, warnings = read_3mf_strict((out / "c.3mf").read_bytes(), tmp_path)
    assert warnings == []
    (obj,) = mesh_objects(model)
    colours = set(triangle_colors(obj, model))
    assert len(colours) == len(set(seg.depth.tolist())) == 3
    assert b.report["colors"] == 3


def test_section_colours_count_the_copies(tmp_path):
    s = spec.loads(flower(5, "section"))
    b = pipeline.build(s, X1C, tmp_path)
    # shared sub-structures, and copies placed around their core, not unioned
    assert b.report["shared"] and b.report["core_radius_mm"]
    model, warnings = read_3mf_strict((tmp_path / "c.3mf").read_bytes(), tmp_path)
    assert warnings == []
    (obj,) = mesh_objects(model)
    cols = triangle_colors(obj, model)
    assert len(set(cols)) == 5
    # as lib3mf reads it, each colour covers one of five equal copies
    v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()])
    t = v[np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()])]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1) / 2
    key = {c: i for i, c in enumerate(sorted(set(cols)))}
    per = np.bincount([key[c] for c in cols], weights=area)
    np.testing.assert_allclose(per, per.mean(), rtol=1e-4)


def test_every_triangle_has_the_colour_of_a_capsule_it_touches(depth_build, tmp_path):
    s, b, out = depth_build
    assert b.report["shared"] and b.report["core_radius_mm"]  # copies placed, not unioned
    seg0, _ = turtle.interpret(pipeline.derive(s)[0], s.turtle, s.lsystem.angle, 2)
    seg = radial_copies(seg0, s.copies)
    model, _ = read_3mf_strict((out / "c.3mf").read_bytes(), tmp_path)
    (obj,) = mesh_objects(model)
    v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()])
    f = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()])
    cols = triangle_colors(obj, model)
    palette = [tuple(int(h[i:i + 2], 16) for i in (1, 3, 5)) for h in b.report["palette"]]
    depth_of = {c + (255,): d for d, c in zip(sorted(set(seg.depth.tolist())), palette)}
    # the mesh was moved onto the bed: move the skeleton the same way
    r = seg.radius[0]
    lo = np.minimum(seg.start, seg.end).min(0) - r
    hi = np.maximum(seg.start, seg.end).max(0) + r
    shift = (v.min(0) + v.max(0)) / 2 - (lo + hi) / 2
    shift[2] = v.min(0)[2] - lo[2]
    a, e = seg.start + shift, seg.end + shift
    rng = np.random.default_rng(1)
    for i in rng.choice(len(f), 400, replace=False):
        c = v[f[i]].mean(axis=0)
        mine = seg.depth == depth_of[cols[i]]
        d = e[mine] - a[mine]
        t = np.clip(((c - a[mine]) * d).sum(1) / (d * d).sum(1), 0, 1)
        dist = np.linalg.norm(c - (a[mine] + t[:, None] * d), axis=1)
        # on the surface of one of its colour's capsules (radius r, facets within tolerance)
        assert np.abs(dist - r).min() <= X1C.tolerance + 0.05, i


def test_a_leaf_has_the_colour_of_its_polygon(tmp_path):
    # a strand of colour 0 and a leaf of colour 1 ({f+f+f} after '): the plate's
    # triangles name its polygon, whose colour they take in the 3MF
    s = spec.loads('name = "leaf"\n[lsystem]\naxiom = "F[\'{f+f+f}]"\niterations = 0\n'
                   'angle = 90\n[turtle]\nstep = 10\nradius = 1\nheading = [1, 0, 0]\n'
                   'up = [0, 0, 1]\n[print]\nbase = "none"\n')
    b = pipeline.build(s, X1C, tmp_path)
    assert b.report["colors"] == 2
    model, _ = read_3mf_strict((tmp_path / "leaf.3mf").read_bytes(), tmp_path)
    (obj,) = mesh_objects(model)
    v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()])
    f = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()])
    cols = np.array(triangle_colors(obj, model))
    c = v[f].mean(axis=1) - v.min(axis=0)  # the strand runs 1 .. 11 mm in x, 0 .. 2 in y
    palette = [tuple(int(h[i:i + 2], 16) for i in (1, 3, 5)) + (255,)
               for h in b.report["palette"]]
    strand, leaf = c[:, 0] < 9, (c[:, 0] > 13) & (c[:, 1] > 4)
    assert strand.sum() > 50 and leaf.sum() >= 4
    assert {tuple(x) for x in cols[strand]} == {palette[0]}
    assert {tuple(x) for x in cols[leaf]} == {palette[1]}


def test_thumbnail_is_a_png_with_the_opc_relationship(depth_build):
    _, _, out = depth_build
    z = zipfile.ZipFile(out / "c.3mf")
    rels = z.read("_rels/.rels").decode()
    assert "http://schemas.openxmlformats.org/package/2006/relationships/metadata/thumbnail" in rels
    assert "/Metadata/thumbnail.png" in rels
    img = Image.open(io.BytesIO(z.read("Metadata/thumbnail.png")))
    img.verify()
    assert img.format == "PNG"
    pic = Image.open(out / "c.png")
    assert pic.format == "PNG" and pic.size == (800, 600)
    assert len(pic.convert("RGB").getcolors(maxcolors=1 << 24)) > 50  # shaded, coloured, not blank
    # the thumbnail is the preview itself, shrunk (PNG keeps every pixel)
    assert z.read("Metadata/thumbnail.png") == preview.thumbnail(pic.convert("RGB"))


@pytest.fixture(scope="module")
def multi_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("multi")
    s = spec.loads(flower(3, "depth"))
    return s, pipeline.build(s, X1C, out, multi_material=True), out


def _check_parts(f, report, tmp_path) -> int:
    """The multi-material 3MF ``f`` as lib3mf reads it: each part closed and oriented
    and of one colour, no two overlapping, together the solid's volume. Returns how
    many parts."""
    model, warnings = read_3mf_strict(f.read_bytes(), tmp_path)
    assert warnings == []
    objs = mesh_objects(model)
    assert len(objs) == report["multi_material_parts"]
    solids = []
    for obj in objs:
        assert obj.IsManifoldAndOriented()
        v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()], dtype=np.float32)
        f = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()], dtype=np.uint32)
        m = m3d.Manifold(m3d.Mesh(vert_properties=v, tri_verts=f))
        assert m.status() == m3d.Error.NoError
        solids.append(m)
    total = report["volume_mm3"]
    for i in range(len(solids)):
        for j in range(i + 1, len(solids)):
            assert (solids[i] ^ solids[j]).volume() < 1e-6 * total
    assert sum(m.volume() for m in solids) == pytest.approx(total, rel=1e-3)
    # one colour per part, each its own
    colours = [set(triangle_colors(o, model)) for o in objs]
    assert all(len(c) == 1 for c in colours) and len(set.union(*colours)) == len(objs)
    return len(objs)


def test_multi_material_parts_are_closed_disjoint_and_make_the_solid(multi_build, tmp_path):
    s, b, out = multi_build
    assert _check_parts(out / "c.3mf", b.report, tmp_path) == 3


# samples whose regions came out with non-manifold edges when each colour was cut with
# the other colours' own capsules (2.6: 7 edges, the seed tree 7, 2.8 4)
@pytest.mark.parametrize("name", ["abop-2.6-monopodial", "seed-tree", "abop-2.8-ternary"])
def test_multi_material_samples_give_one_closed_part_per_filament(name, tmp_path):
    s = spec.load(SAMPLES / f"{name}.toml")
    b = pipeline.build(s, X1C, tmp_path, multi_material=True)
    assert _check_parts(tmp_path / f"{name}.3mf", b.report, tmp_path) == X1C.filaments
    assert b.report["multi_material_margin_mm"] > 0


@pytest.mark.parametrize("copies, turn", [(6, 0), (1, 45)])
def test_a_leafy_plant_off_the_axes_gives_one_closed_part_per_filament(tmp_path, copies, turn):
    # its union failed before its coplanar leaves were united (test_pipeline); turned
    # 45°, its whole came out with 2 faces pymeshlab reports crossing that do not
    # (crossings.py)
    b = pipeline.build(spec.loads(leafy(copies, turn)), X1C, tmp_path, multi_material=True)
    assert _check_parts(tmp_path / "leafy.3mf", b.report, tmp_path) == X1C.filaments


@pytest.mark.parametrize("rule, n, angle, radius, copies, heading", [
    ("F[+A{-f++f++f}]F[-A{+f-f-f-f}]A", 3, 60, 0.5, 1, "0.5000000000000001, 0.8660254037844386"),
    ("F[+A{+f-f-f}]F[-A{+f-ff-f}]A", 2, 45, 1.0, 2, "1, 0"),
])
def test_a_flat_plant_on_a_plinth_gives_one_closed_part_per_filament(tmp_path, rule, n, angle,
                                                                     radius, copies, heading):
    # two of 120 random leafy plants: the first colour (the plinth's) was the solid
    # less every territory less its own, whose surface is part of theirs (72 crossing
    # faces), and came out not closed; all 6 such failures were flat plants on plinths
    s = spec.loads(f'name = "flat"\n[lsystem]\naxiom = "A"\niterations = {n}\n'
                   f'angle = {angle}\nrules = ["A -> {rule}"]\n[turtle]\nstep = 4\n'
                   f"radius = {radius}\nheading = [{heading}, 0]\nup = [0, 0, 1]\n"
                   f'[symmetry]\ncopies = {copies}\n[print]\nbase = "plinth"\n')
    b = pipeline.build(s, X1C, tmp_path, multi_material=True)
    assert b.report["base"] == "plinth" and b.report["colors"] >= 3
    assert _check_parts(tmp_path / "flat.3mf", b.report, tmp_path) == min(
        X1C.filaments, b.report["colors"])


def test_filament_count_caps_the_parts(tmp_path):
    s = spec.loads(flower(3, "depth"))
    b = pipeline.build(s, profiles.load("prusa-mk4"), tmp_path, multi_material=True)
    assert b.report["multi_material_parts"] == 1 and b.report["colors_merged"] == 2
    assert b.report["multi_material_margin_mm"] is None  # the whole, not cut


@pytest.mark.parametrize("which", ["single", "multi"])
def test_prusaslicer_loads_and_slices_both_3mf_forms(depth_build, multi_build, which, tmp_path):
    _, b, out = depth_build if which == "single" else multi_build
    f = out / "c.3mf"
    info = slicer_info(f)
    assert info.get("manifold") == "yes"
    # the parts of the multi-material form sit where they belong: do not rearrange them
    slice_to_gcode(f, X1C.build_volume, tmp_path, extra=["--dont-arrange"])


def test_preview_command_for_a_spec_and_a_mesh(tmp_path, depth_build):
    _, _, out = depth_build
    p = tmp_path / "f.toml"
    p.write_text(flower(2, "depth"))
    r = CliRunner().invoke(app, ["preview", str(p), "--out", str(tmp_path / "f.png")])
    assert r.exit_code == 0, r.output
    assert Image.open(tmp_path / "f.png").format == "PNG"
    r = CliRunner().invoke(app, ["preview", str(out / "c.stl"), "--out", str(tmp_path / "m.png")])
    assert r.exit_code == 0, r.output
    assert Image.open(tmp_path / "m.png").size == (800, 600)


def test_palette_is_validated():
    from fabricate.errors import SpecError
    with pytest.raises(SpecError, match=r"output\.palette\[2\]: 'green' is not a colour"):
        spec.loads(flower(1, "depth") + 'palette = ["#00ff00", "green"]\n')
    with pytest.raises(SpecError, match=r"output\.color_by: 'level' is not one of"):
        spec.loads(flower(1, "level"))


@pytest.mark.parametrize("low, high", [(0, 8), (3, 40), (-5, 5), (0, 10 ** 12)])
def test_compact_numbers_the_keys_in_increasing_order(low, high):
    keys = np.random.default_rng(high).integers(low, high, 5000)
    uniq, idx = np.unique(keys, return_inverse=True)
    got, got_keys, merged = colors.compact(keys)
    assert np.array_equal(got, idx) and np.array_equal(got_keys, uniq) and merged == 0
    got, got_keys, merged = colors.compact(keys, limit=3)
    assert np.array_equal(got, np.minimum(idx, 2)) and np.array_equal(got_keys, uniq[:3])
    assert merged == len(uniq) - 3
