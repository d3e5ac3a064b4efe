import io

import lib3mf
import numpy as np
import pytest
import trimesh

from fabricate import export
from fabricate import mesh as mesh_module
from fabricate.mesh import Mesh


@pytest.fixture
def cube() -> Mesh:
    tm = trimesh.creation.box((10, 20, 30))
    return Mesh(np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64),
                np.full(len(tm.faces), -1, np.int64))


def test_stl_is_binary_and_read_back_by_trimesh(cube):
    data = export.stl_bytes(cube)
    assert len(data) == 84 + 50 * 12
    tm = trimesh.load(io.BytesIO(data), file_type="stl")
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume == pytest.approx(6000.0)
    np.testing.assert_allclose(tm.extents, [10, 20, 30])


def read_3mf_strict(data: bytes, tmp_path):
    path = tmp_path / "x.3mf"
    path.write_bytes(data)
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    reader = model.QueryReader("3mf")
    reader.SetStrictModeActive(True)
    reader.ReadFromFile(str(path))
    warnings = [reader.GetWarning(i) for i in range(reader.GetWarningCount())]
    return model, warnings


def test_3mf_passes_lib3mf_strict_mode(cube, tmp_path):
    data = export.threemf_bytes(cube, "cube", {"Application": "fabricate test", "spec_sha256": "ab"})
    model, warnings = read_3mf_strict(data, tmp_path)
    assert warnings == []
    assert model.GetUnit() == lib3mf.ModelUnit.MilliMeter
    objs = model.GetMeshObjects()
    assert objs.MoveNext()
    obj = objs.GetCurrentMeshObject()
    assert obj.GetTriangleCount() == 12 and obj.GetVertexCount() == 8
    assert obj.IsManifoldAndOriented()
    meta = model.GetMetaDataGroup()
    names = {meta.GetMetaData(i).GetName(): meta.GetMetaData(i).GetValue()
             for i in range(meta.GetMetaDataCount())}
    assert names["Title"] == "cube" and names["Application"] == "fabricate test"
    assert names["spec_sha256"] == "ab"


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "a.stl"
    target.write_bytes(b"old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(export.os, "replace", boom)
    with pytest.raises(OSError):
        export.atomic_write(target, b"new")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.stl"]


def test_a_publication_appears_whole_or_not_at_all(tmp_path):
    (tmp_path / "a.stl").write_bytes(b"old a")
    (tmp_path / "b.3mf").write_bytes(b"old b")
    with pytest.raises(RuntimeError):
        with export.Publication() as out:
            out.add(tmp_path / "a.stl", b"new a")
            assert (tmp_path / "a.stl").read_bytes() == b"old a"  # not before the end
            raise RuntimeError("the 3MF failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.stl", "b.3mf"]
    assert (tmp_path / "a.stl").read_bytes() == b"old a"
    with export.Publication() as out:
        out.add(tmp_path / "a.stl", b"new a")
        out.add(tmp_path / "b.3mf", b"new b")
    assert out.paths == [tmp_path / "a.stl", tmp_path / "b.3mf"]
    assert [(tmp_path / n).read_bytes() for n in ("a.stl", "b.3mf")] == [b"new a", b"new b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.stl", "b.3mf"]


def test_stl_made_a_chunk_of_faces_at_a_time_is_the_same_file(monkeypatch):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    mesh = Mesh(np.asarray(ball.vertices, np.float64), np.asarray(ball.faces, np.int64),
                np.full(len(ball.faces), -1, np.int64))
    whole = bytes(export.stl_bytes(mesh))
    monkeypatch.setattr(mesh_module, "CHUNK", 97)  # 1280 faces in 14 chunks
    assert bytes(export.stl_bytes(mesh)) == whole
    tm = trimesh.load(io.BytesIO(whole), file_type="stl")
    assert len(tm.faces) == 1280 and tm.is_watertight and tm.volume == pytest.approx(ball.volume)
    rec = np.frombuffer(whole[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    np.testing.assert_allclose(rec["n"], ball.face_normals, atol=1e-6)
    assert (rec["a"] == 0).all()


def test_stl_with_the_normals_given_is_the_same_file():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    mesh = Mesh(np.asarray(ball.vertices, np.float32).astype(np.float64),
                np.asarray(ball.faces, np.int64), np.full(len(ball.faces), -1, np.int64))
    given = bytes(export.stl_bytes(mesh, normals=mesh.areas_normals()[1]))
    assert given == bytes(export.stl_bytes(mesh))
    tm = trimesh.load(io.BytesIO(given), file_type="stl")  # as trimesh reads them
    rec = np.frombuffer(given[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    np.testing.assert_allclose(rec["n"], tm.face_normals, atol=1e-6)
    assert tm.is_watertight and len(tm.faces) == len(ball.faces)


def test_published_files_have_the_mode_open_would_give(tmp_path):
    export.atomic_write(tmp_path / "a.stl", b"x")
    (tmp_path / "b.txt").write_bytes(b"x")  # as open() makes it, under the same umask
    mode = [(tmp_path / n).stat().st_mode & 0o777 for n in ("a.stl", "b.txt")]
    assert mode[0] == mode[1]
