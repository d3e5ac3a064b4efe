import io

import numpy as np
import trimesh
from PIL import Image

from conftest import mesh_from
from fabricate import mesh as mesh_module
from fabricate import preview


def rasterize(px, py, depth, faces, w, h):
    """(h, w) int64: per pixel, the face drawn nearest the camera, or -1 (preview._draw
    into fresh buffers, all faces in one call)."""
    zbuf, nearest = preview._buffers(w, h)
    preview._draw(px, py, depth, faces, np.arange(len(faces)), zbuf, nearest, w, h)
    return nearest.reshape(h, w).astype(np.int64)


def square(x0, y0, size, depth):
    """Two triangles covering [x0, x0 + size]² at one depth (pixel coordinates)."""
    px = np.array([x0, x0 + size, x0 + size, x0], dtype=np.float64)
    py = np.array([y0, y0, y0 + size, y0 + size], dtype=np.float64)
    return px, py, np.full(4, float(depth)), np.array([[0, 1, 2], [0, 2, 3]])


def test_every_pixel_centre_inside_is_covered_and_none_outside():
    px, py, d, f = square(2.0, 3.0, 10.0, 1.0)
    near = rasterize(px, py, d, f, 20, 20)
    # centres (i + 0.5) inside [2, 12] x [3, 13]: i = 2..11, j = 3..12, the diagonal too
    expected = np.zeros((20, 20), dtype=bool)
    expected[3:13, 2:12] = True
    assert np.array_equal(near >= 0, expected)


def test_the_nearer_face_wins_whatever_the_order():
    a = square(0.0, 0.0, 10.0, 5.0)
    b = square(5.0, 5.0, 10.0, 1.0)  # nearer, overlapping a's lower right quarter
    for first, second in ((a, b), (b, a)):
        px = np.r_[first[0], second[0]]
        py = np.r_[first[1], second[1]]
        d = np.r_[first[2], second[2]]
        f = np.r_[first[3], second[3] + 4]
        near = rasterize(px, py, d, f, 16, 16)
        owner = np.where(near >= 0, near // 2, -1)  # which square
        nearer = 1 if second is b else 0
        assert (owner[5:10, 5:10] == nearer).all()
        assert (owner[0:5, 0:5] == 1 - nearer).all()


def test_faces_larger_than_one_pass_are_drawn_whole(monkeypatch):
    monkeypatch.setattr(preview, "PASS", 64)  # one face covers more pixels than a pass
    px, py, d, f = square(0.0, 0.0, 40.0, 1.0)
    assert (rasterize(px, py, d, f, 40, 40) >= 0).all()


def test_sphere_is_drawn_whole_in_its_colour_on_the_background():
    s = trimesh.creation.icosphere(subdivisions=5)
    mesh = mesh_from(s.vertices, s.faces)
    rgb = np.tile(np.array([[200, 40, 40]], dtype=np.uint8), (len(s.faces), 1))
    img = np.asarray(Image.open(io.BytesIO(preview.render(mesh, rgb, size=(200, 150)))))
    assert img.shape == (150, 200, 3)
    assert tuple(img[0, 0]) == preview.BACKGROUND and tuple(img[-1, -1]) == preview.BACKGROUND
    centre = img[65:85, 90:110].astype(int)
    assert (centre[..., 0] > 2 * centre[..., 1]).all()  # red, shaded, no background showing
    # the disc is 90% of the height: 135 pixels across
    red = (img[..., 0].astype(int) - img[..., 1]) > 40
    assert abs(red.sum() - np.pi * (135 / 2) ** 2) < 0.05 * np.pi * (135 / 2) ** 2


def test_drawing_a_chunk_of_faces_at_a_time_gives_the_same_picture(monkeypatch):
    s = trimesh.creation.icosphere(subdivisions=4)
    mesh = mesh_from(s.vertices, s.faces)
    rgb = np.random.default_rng(1).integers(0, 255, (len(s.faces), 3)).astype(np.uint8)
    whole = preview.render(mesh, rgb, size=(120, 90))
    monkeypatch.setattr(mesh_module, "CHUNK", 97)  # 5120 faces in 53 chunks
    assert preview.render(mesh, rgb, size=(120, 90)) == whole
