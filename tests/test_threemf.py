import re
import zipfile
from io import BytesIO

import numpy as np
import pytest
import trimesh

from fabricate import threemf
from fabricate.errors import FabricateError
from test_export import read_3mf_strict


def texts(words):
    """Each row's text from (k,) uint32 word columns, NUL bytes left out."""
    rows = np.stack(words, axis=1).view(np.uint8).reshape(len(words[0]), -1)
    return [bytes(r).replace(b"\0", b"").decode() for r in rows]


def float32_values(rng, n, lo_exp, hi_exp):
    """n float32 values, both signs, magnitudes spread over 10^lo_exp .. 10^hi_exp."""
    x = rng.uniform(1, 10, n) * 10.0 ** rng.integers(lo_exp, hi_exp, n) * rng.choice([-1, 1], n)
    return x.astype(np.float32).astype(np.float64)


# each case is formatted as one chunk: the table's layout follows the chunk's range
@pytest.mark.parametrize("lo_exp, hi_exp", [(0, 3), (-1, 1), (-8, 0), (1, 3), (-44, 8), (0, 1)])
def test_vertex_coordinates_read_back_as_the_same_float32(lo_exp, hi_exp):
    rng = np.random.default_rng([lo_exp + 50, hi_exp + 50])
    x = np.concatenate([float32_values(rng, 20_001, lo_exp, hi_exp),
                        [0.0, -0.0, 1.0, 10.0, 100.0, 0.125, 125.0, 9.99999905, 0.099999994]])
    x = x.astype(np.float32).astype(np.float64)
    rows = threemf._vertex_rows(x.reshape(-1, 3)).decode()
    out = [t for row in re.findall(r'<vertex x="(.*?)" y="(.*?)" z="(.*?)"/>\n', rows)
           for t in row]
    assert len(out) == len(x) and rows.count("\n") == len(x) // 3
    assert np.array_equal(np.array([float(t) for t in out]).astype(np.float32),
                          x.astype(np.float32))
    for t, value in zip(out, x):
        digits = t.lstrip("-").replace(".", "").lstrip("0")
        assert "e" not in t and len(digits) <= 9, t  # positional, nine digits at most
        assert t == "0" or "." not in t or not t.endswith(("0", ".")), t  # no trailing zeros
        assert t.startswith("-") == (value < 0)
    assert out[-9:] == ["0", "0", "1", "10", "100", "0.125", "125", "9.99999905", "0.099999994"]


def test_integers_are_their_decimal_strings():
    n = np.array([0, 7, 9, 10, 99, 100, 9999, 10_000, 123_456, 4_294_967_295, 10 ** 13 + 5])
    assert texts(threemf.integers(n)) == [str(i) for i in n.tolist()]
    rng = np.random.default_rng(3)
    m = rng.integers(0, 10 ** 7, 5000)
    assert texts(threemf.integers(m)) == [str(i) for i in m.tolist()]
    assert texts(threemf.integers(np.zeros(3, dtype=np.int64))) == ["0", "0", "0"]


def lib3mf_arrays(obj):
    v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()], dtype=np.float32)
    f = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()], dtype=np.int64)
    return v, f


def test_package_holds_the_mesh_exactly_as_lib3mf_reads_it(tmp_path, monkeypatch):
    monkeypatch.setattr(threemf, "ROWS", 97)  # many chunks, of different layouts
    ball = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    v = ball.vertices * [1.0, 0.01, 1.0] + [0.0, 0.05, 0.0]
    v[::7, 2] += 1e8
    v = v.astype(np.float32)
    f = np.asarray(ball.faces, dtype=np.int64)
    col = np.arange(len(f)) % 3 + (np.arange(len(f)) % 5 == 0) * 3  # 0..5, 1 the most common
    palette = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (1, 2, 3), (4, 5, 6), (7, 8, 9)]
    part = threemf.Part(v.astype(np.float64), f, col)

    def made(thumbnail=b"\x89PNG fake"):
        return bytes(threemf.package([part], palette, 'a "flöwer" <&>\x01',
                                     {"Application": "x & y", "spec_sha256": "<ab>"},
                                     "urn:test", thumbnail))

    data = made()
    assert made() == data  # deterministic
    # a thumbnail given as a function is read once the model is deflated, as the
    # package's last entry: the same bytes
    asked = []
    assert made(lambda: asked.append(1) or b"\x89PNG fake") == data and asked == [1]
    z = zipfile.ZipFile(BytesIO(data))
    assert z.namelist()[-1] == "Metadata/thumbnail.png"
    assert z.testzip() is None  # every entry's CRC, as Python's zipfile checks it
    assert z.read("Metadata/thumbnail.png") == b"\x89PNG fake"
    model, warnings = read_3mf_strict(data, tmp_path)
    assert warnings == []
    objs = model.GetMeshObjects()
    assert objs.MoveNext()
    obj = objs.GetCurrentMeshObject()
    rv, rf = lib3mf_arrays(obj)
    assert np.array_equal(rv, v) and np.array_equal(rf, f)
    group = model.GetBaseMaterialGroupByID(1)
    ids = list(group.GetAllPropertyIDs())
    got = [ids.index(p.PropertyIDs[0]) for p in obj.GetAllTriangleProperties()]
    assert got == col.tolist()
    colour = group.GetDisplayColor(ids[4])
    assert (colour.Red, colour.Green, colour.Blue, colour.Alpha) == (4, 5, 6, 255)
    assert obj.GetName() == 'a "flöwer" <&>\ufffd'
    meta = model.GetMetaDataGroup()
    found = {(meta.GetMetaData(i).GetNameSpace(), meta.GetMetaData(i).GetName()):
             meta.GetMetaData(i).GetValue() for i in range(meta.GetMetaDataCount())}
    assert found == {("", "Title"): 'a "flöwer" <&>\ufffd', ("", "Application"): "x & y",
                     ("urn:test", "spec_sha256"): "<ab>"}
    # only the triangles off the object's colour name theirs
    xml = z.read("3D/3dmodel.model").decode()
    assert xml.count(" p1=") == int((col != 1).sum()) and 'pindex="1"' in xml


def test_a_package_without_colour_names_no_materials(tmp_path):
    box = trimesh.creation.box((10, 20, 30))
    part = threemf.Part(np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64), None)
    data = bytes(threemf.package([part], [(1, 2, 3)], "box", {}, "urn:test"))
    xml = zipfile.ZipFile(BytesIO(data)).read("3D/3dmodel.model").decode()
    assert "basematerials" not in xml and "pid" not in xml
    assert "thumbnail" not in zipfile.ZipFile(BytesIO(data)).read("_rels/.rels").decode()
    model, warnings = read_3mf_strict(data, tmp_path)
    objs = model.GetMeshObjects()
    assert warnings == [] and objs.MoveNext()
    rv, rf = lib3mf_arrays(objs.GetCurrentMeshObject())
    assert np.array_equal(rv, np.asarray(box.vertices, np.float32))
    assert np.array_equal(rf, box.faces)


def test_a_vertex_no_reader_takes_is_refused():
    part = threemf.Part(np.array([[0.0, 0.0, 0.0], [1e9, 0.0, 0.0], [0.0, 1.0, 0.0]]),
                        np.array([[0, 1, 2]]), None)
    with pytest.raises(FabricateError, match="1e9 mm"):
        threemf.package([part], [], "x", {}, "urn:test")
