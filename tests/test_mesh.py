from types import SimpleNamespace

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from fabricate import checks
from fabricate import mesh as mesh_module
from fabricate.mesh import (GRID, _runs, box, collapse_near, collapse_short, cross, flat_bed,
                            from_manifold, weld)

from conftest import mesh_from


def folded_ball():
    """An icosphere with one face split at a point 0.4 µm off a corner, on the wrong
    side: the three small faces fold over their neighbours, as rounding leaves them."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    v = np.asarray(ball.vertices, dtype=np.float64)
    f = np.asarray(ball.faces, dtype=np.int64)
    a, b, c = f[0]
    off = np.array([0.742, 0.539, -0.4])
    p = v[a] + 4e-4 * off / np.linalg.norm(off)
    v = np.vstack([v, p])
    q = len(v) - 1
    f = np.vstack([f[1:], [[a, b, q], [b, c, q], [c, a, q]]])
    return weld(np.round(v / GRID) * GRID, f), len(ball.faces)


def test_a_rounding_fold_is_flagged_and_mended():
    mesh, faces = folded_ball()
    v = checks.measure(mesh)
    assert v.watertight and v.self_intersecting_faces > 0
    mended, suspect = collapse_near(mesh, np.asarray(v.bad_faces), 1e-3)
    m = checks.measure(mended)
    assert m.ok and len(mended.faces) == faces
    # the faces it reports as moved are where the fold was, and a check limited to
    # them agrees with the whole check
    assert 0 < len(suspect) < 20
    assert checks.measure(mended, near=suspect) == m
    assert checks.measure(mesh, near=np.asarray(v.bad_faces)) == v
    # only the fold's vertex went: every other vertex is where it was
    assert len(mended.vertices) == len(mesh.vertices) - 1


def test_nothing_near_enough_leaves_the_mesh_alone():
    mesh, _ = folded_ball()
    v = checks.measure(mesh)
    same, suspect = collapse_near(mesh, np.asarray(v.bad_faces), 1e-5)
    assert same is mesh and list(suspect) == list(v.bad_faces)


def needled_ball(step):
    """An icosphere on the grid with one face split at the grid point ``step`` (3,)
    grid steps off a corner: three faces where there was one, two of them needles on
    an edge between neighbouring grid points."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    v = np.round(np.asarray(ball.vertices, dtype=np.float64) / GRID) * GRID
    f = np.asarray(ball.faces, dtype=np.int64)
    a, b, c = f[0]
    v = np.vstack([v, v[a] + GRID * np.asarray(step, dtype=np.float64)])
    q = len(v) - 1
    return weld(v, np.vstack([f[1:], [[a, b, q], [b, c, q], [c, a, q]]])), weld(v[:-1], f)


@pytest.mark.parametrize("step", [(1, 0, 0), (1, 1, 0), (1, 1, -1), (-1, 1, 1)])
def test_an_edge_between_neighbouring_grid_points_is_collapsed(step):
    mesh, ball = needled_ball(step)
    assert len(mesh.faces) == len(ball.faces) + 2
    out = collapse_short(mesh)
    # the needles went, and the rest is the ball as it was: closed, clean, one body
    assert len(out.faces) == len(ball.faces) and len(out.vertices) == len(ball.vertices)
    np.testing.assert_array_equal(out.vertices, ball.vertices)
    assert {tuple(sorted(t)) for t in out.faces.tolist()} == {
        tuple(sorted(t)) for t in ball.faces.tolist()}
    assert checks.measure(out).ok
    # and so trimesh reads it: closed, consistently wound, the ball's volume
    tm = trimesh.Trimesh(out.vertices, out.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume == pytest.approx(trimesh.Trimesh(ball.vertices, ball.faces).volume)


def test_edges_two_grid_steps_long_are_kept():
    mesh, _ = needled_ball((2, 0, 0))
    assert collapse_short(mesh) is mesh
    ball = needled_ball((1, 0, 0))[1]
    assert collapse_short(ball) is ball


def test_a_fin_is_removed():
    # a pocket rounded shut leaves two faces back to back on the same three vertices,
    # hanging off an edge of the solid: that edge has four faces
    cube = trimesh.creation.box((4, 4, 4))
    v = np.vstack([cube.vertices, [[0.0, 0.0, 9.0]]])
    f = np.asarray(cube.faces, dtype=np.int64)
    a, b = f[0, 0], f[0, 1]
    q = len(v) - 1
    f = np.vstack([f, [[a, b, q], [b, a, q]]])
    mesh = mesh_from(v, f)
    before = checks.measure(mesh)
    assert before.non_manifold_edges == 1 and before.boundary_edges == 0 and not before.ok
    mended, suspect = collapse_near(mesh, np.asarray(before.bad_faces), 0.0)
    after = checks.measure(mended, near=suspect)
    assert after.ok and len(mended.faces) == 12 and len(mended.vertices) == 8
    assert after == checks.measure(mended)
    assert abs(after.volume_mm3 - 64.0) < 1e-9


def _frame(cut_parts: bool):
    """A square frame of four round bars lying flat, their ends overlapping in balls,
    cut flat 0.3 mm above its lowest point: each part cut before their union
    (``cut_parts``, as union.shared cuts a plant lying flat), or the union cut."""
    bar = m3d.Manifold.cylinder(10.0, 1.0, 1.0, 24)
    along_x = bar.rotate((0.0, 90.0, 0.0)).translate((0.0, 0.0, 1.0))
    along_y = bar.rotate((-90.0, 0.0, 0.0)).translate((0.0, 0.0, 1.0))
    parts = [along_x, along_x.translate((0.0, 10.0, 0.0)),
             along_y, along_y.translate((10.0, 0.0, 0.0))]
    parts += [m3d.Manifold.sphere(1.3, 24).translate((x, y, 1.0)) for x in (0.0, 10.0)
              for y in (0.0, 10.0)]
    cut = 0.3
    if cut_parts:
        solid = m3d.Manifold.batch_boolean([p.trim_by_plane((0.0, 0.0, 1.0), cut)
                                            for p in parts], m3d.OpType.Add)
    else:
        solid = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add).trim_by_plane(
            (0.0, 0.0, 1.0), cut)
    return from_manifold(solid)


def _on_bed(mesh) -> np.ndarray:
    z = mesh.vertices[:, 2]
    return np.flatnonzero(np.all(z[mesh.faces] == z.min(), axis=1))


def test_a_bed_cut_in_parts_is_made_one_triangulation_of_its_outline():
    parts, whole = _frame(True), _frame(False)
    assert len(_on_bed(parts)) > len(_on_bed(whole))  # split where the parts' cuts meet
    bed = flat_bed(parts)
    assert len(_on_bed(bed)) == len(_on_bed(whole))  # outline, hole and all, as one cut
    # no vertex inside the bed: every one lies on a face that is not on it
    inside = np.setdiff1d(bed.faces[_on_bed(bed)], np.delete(bed.faces, _on_bed(bed), axis=0))
    assert len(inside) == 0
    read = trimesh.Trimesh(bed.vertices, bed.faces, process=False)
    assert read.is_watertight and read.is_winding_consistent and read.body_count == 1
    # the bed keeps its plane: the volume of the mesh handed in, and the whole's cut to
    # the rounding of both to the grid
    assert read.volume == pytest.approx(trimesh.Trimesh(parts.vertices, parts.faces).volume,
                                        rel=1e-12)
    assert read.volume == pytest.approx(trimesh.Trimesh(whole.vertices, whole.faces).volume,
                                        rel=1e-6)
    assert np.all(read.face_normals[_on_bed(bed), 2] < -0.999)  # facing the bed
    assert checks.measure(bed).ok and checks.measure(bed).genus == 1
    assert np.all(bed.source == -1) and np.all(bed.section == 0)


def test_a_bed_is_left_as_it_is_where_it_names_a_capsule_or_touches_itself():
    parts = _frame(True)
    source = parts.source.copy()
    source[_on_bed(parts)[0]] = 0
    named = mesh_module.Mesh(parts.vertices, parts.faces, source)
    assert flat_bed(named) is named
    # two boxes meeting at one vertical edge: their outline passes one corner twice
    a, b = trimesh.creation.box((1.0, 1.0, 1.0)), trimesh.creation.box((1.0, 1.0, 1.0))
    b.apply_translation((1.0, 1.0, 0.0))
    pinched = weld(np.vstack([a.vertices, b.vertices]).astype(np.float32),
                   np.vstack([a.faces, b.faces + len(a.vertices)]))
    assert flat_bed(pinched) is pinched
    # a square bed split about its centre, where the tip of a cone from above comes down
    corners = [(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0), (0, 0, 1), (2, 0, 1), (2, 2, 1),
               (0, 2, 1), (1, 1, 0), (0.5, 0.5, 0.5), (1.5, 0.5, 0.5), (1.0, 1.5, 0.5)]
    faces = [(0, 8, 1), (1, 8, 2), (2, 8, 3), (3, 8, 0), (4, 5, 6), (4, 6, 7), (0, 1, 5),
             (0, 5, 4), (1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7),
             (8, 9, 10), (8, 10, 11), (8, 11, 9), (9, 11, 10)]
    touched = mesh_from(corners, faces)
    assert flat_bed(touched) is touched


def test_weld_merges_equal_positions_only():
    # two tetrahedra written face by face, as an STL holds them; one corner at -0.0
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    soup = np.concatenate([tet[f].reshape(-1, 3), (tet[f] + 5).reshape(-1, 3)])
    soup[0] = (-0.0, 0.0, -0.0)
    mesh = weld(soup, np.arange(len(soup)).reshape(-1, 3))
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 8
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)  # another reader's view
    assert tm.is_watertight and len(tm.split(only_watertight=False)) == 2
    # the same faces with the positions stored in another order: the same triangles
    again = weld(soup[::-1].copy(), (len(soup) - 1 - np.arange(len(soup))).reshape(-1, 3))
    assert np.array_equal(again.triangles, mesh.triangles)


def test_an_edge_through_a_vertex_of_the_other_side_is_split_there():
    # A box whose two faces along one edge disagree: one is split at a point of the
    # edge (a micron off it, as the grid leaves it), the other is not. That face is
    # split at the point too, which closes the mesh and moves nothing.
    from fabricate.mesh import _split_t_junctions

    box = trimesh.creation.box((4.0, 4.0, 4.0))
    v, f = np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)
    a, b = f[0, 0], f[0, 1]
    other = next(i for i in range(1, len(f)) if {a, b} <= set(f[i].tolist()))
    k = list(f[other]).index(b)  # the other face runs b -> a
    o = f[other][(k + 2) % 3]
    m = (v[a] + v[b]) / 2.0 + np.array([1e-6, 0.0, 0.0])
    v = np.vstack([v, m])
    f = np.vstack([np.delete(f, other, axis=0), [[b, len(v) - 1, o], [len(v) - 1, a, o]]])
    before = checks.topology(mesh_from(v, f))
    assert before.boundary_edges > 0
    n = len(f)
    faces, source, section = _split_t_junctions(f, v.astype(np.float32),
                                                np.array([a, b, len(v) - 1]),
                                                np.arange(n), np.zeros(n, np.int64))
    closed = mesh_from(v, faces)
    assert trimesh.Trimesh(v, faces, process=False).is_watertight  # as another reader sees it
    assert checks.topology(closed).boundary_edges == 0
    assert checks.topology(closed).non_manifold_edges == 0
    assert checks.enclosed_volume(closed) == pytest.approx(64.0, rel=1e-6)
    assert sorted(set(source.tolist())) == list(range(n))  # the split face keeps its source


def test_run_transforms_read_the_same_from_either_manifold3d_layout():
    cube = m3d.Manifold.cube((1.0, 2.0, 3.0)).as_original()
    moved = cube.rotate((0.0, 0.0, 90.0)).translate((10.0, 20.0, 30.0))
    mm = m3d.Manifold.batch_boolean([cube, moved], m3d.OpType.Add).to_mesh64()
    ids, per_run, motion = _runs(mm)
    # rows: the images of x, y, z, then the translation
    turned = np.flatnonzero(np.abs(motion[:, 3]).sum(axis=1) > 0)
    np.testing.assert_allclose(motion[turned[0]], [[0, 1, 0], [-1, 0, 0], [0, 0, 1], [10, 20, 30]],
                               atol=1e-12)
    assert per_run.sum() == np.asarray(mm.tri_verts).size // 3 and len(ids) == len(motion)
    # that turn as each version hands it over (printed by 3.5.4 and 4.0.0): 3.5 column
    # by column, (r, 4, 3); 4.0 the matrix itself, (r, 3, 4)
    v35 = [[[0.0, 1, 0], [-1, 0, 0], [0, 0, 1], [10, 20, 30]]]
    v40 = [[[0.0, -1, 0, 10], [1, 0, 0, 20], [0, 0, 1, 30]]]
    for layout in (v35, v40):
        other = SimpleNamespace(run_original_id=[7], run_index=[0, 36],
                                run_transform=np.array(layout))
        np.testing.assert_array_equal(_runs(other)[2], v35)


def test_runs_a_split_leaves_empty_are_left_out():
    # a split keeps every run of what it split: here two of the inside's three are empty
    a = m3d.Manifold.cube((1.0, 1.0, 1.0)).as_original()
    b = m3d.Manifold.cube((1.0, 1.0, 1.0)).translate((5.0, 0.0, 0.0)).as_original()
    inside, _ = (a + b).split(m3d.Manifold.cube((2.0, 2.0, 2.0)).translate((-0.5, -0.5, -0.5)))
    mm = inside.to_mesh64()
    assert len(np.asarray(mm.run_original_id)) > 1
    ids, per_run, motion = _runs(mm)
    assert ids.tolist() == [a.original_id()] and per_run.tolist() == [12] and len(motion) == 1


def test_cross_and_box_give_what_numpy_gives_to_the_bit():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(1000, 3)) * 1e3, rng.normal(size=(1000, 3)) * 1e-3
    assert np.array_equal(cross(a, b), np.cross(a, b))
    lo, hi = box(a)
    assert np.array_equal(lo, a.min(axis=0)) and np.array_equal(hi, a.max(axis=0))
    assert lo.shape == hi.shape == (3,)


@pytest.mark.parametrize("collide", [False, True])
def test_each_vertex_is_welded_to_the_first_at_its_position(monkeypatch, collide):
    # 20,000 positions drawn from 5,000, so most repeat; where the hash groups
    # wrongly (a collision, forced here), the positions are grouped exactly instead
    rng = np.random.default_rng(3)
    pool = rng.integers(-1000, 1000, (5000, 3)).astype(np.float32) * np.float32(GRID)
    v = pool[rng.integers(0, len(pool), 20_000)]
    if collide:
        monkeypatch.setattr(mesh_module, "_firsts", lambda key, index: np.zeros_like(index))
    first = mesh_module._first_equal(v)
    seen: dict = {}
    expect = [seen.setdefault(p.tobytes(), i) for i, p in enumerate(v)]
    assert first.tolist() == expect


def test_face_areas_and_normals_are_trimesh_s(monkeypatch):
    # an implementation other than ours: trimesh's face areas and normals, a chunk of
    # faces at a time, and a degenerate face's normal zero
    ball = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    v = np.asarray(ball.vertices, np.float64)
    f = np.vstack([np.asarray(ball.faces, np.int64), [[0, 0, 1]]])
    monkeypatch.setattr(mesh_module, "CHUNK", 97)
    area, unit = mesh_module.Mesh(v, f, np.full(len(f), -1, np.int64)).areas_normals()
    np.testing.assert_allclose(area[:-1], ball.area_faces, rtol=1e-12)
    np.testing.assert_allclose(unit[:-1], ball.face_normals, atol=1e-12)
    assert area[-1] == 0.0 and (unit[-1] == 0.0).all()
    t_area, t_unit = mesh_module.areas_normals(np.take(v, f, axis=0))  # of corners: the same
    assert np.array_equal(t_area, area) and np.array_equal(t_unit, unit)
