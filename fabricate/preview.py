"""A shaded, coloured picture of a mesh from a three-quarter view, drawn on the CPU.

No display, no GPU, no OpenGL: faces are projected orthographically, back faces
culled, and the rest rasterised with a depth buffer in numpy (flat Lambert
shading), at twice the size and then downsampled for smooth edges.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from .mesh import Mesh, areas_normals, chunks, row_max, row_min

BACKGROUND = (246, 246, 242)


def render(mesh: Mesh, face_rgb: np.ndarray, size: tuple[int, int] = (800, 600),
           azimuth: float = -50.0, elevation: float = 35.0) -> bytes:
    """PNG bytes of the :func:`picture` of ``mesh``."""
    return png(picture(mesh, face_rgb, size, azimuth, elevation))


def png(img: Image.Image) -> bytes:
    """PNG bytes of ``img``."""
    buf = io.BytesIO()
    # zlib's default level: ``optimize`` (level 9) took 2.3 times as long for 1 % less
    # (the flower's 800 x 600 preview: 48 -> 21 ms, 161 -> 162 KB), and the preview's
    # PNG is the last of a small build's work
    img.save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def picture(mesh: Mesh, face_rgb: np.ndarray, size: tuple[int, int] = (800, 600),
            azimuth: float = -50.0, elevation: float = 35.0) -> Image.Image:
    """``mesh`` with face colours ``face_rgb`` (f, 3) uint8, ``size`` pixels.

    The camera looks at the model's centre from ``azimuth`` degrees about z
    (0 = from +x) and ``elevation`` degrees above the xy-plane.
    """
    w, h = size
    ss = 2  # supersampling
    az, el = np.radians(azimuth), np.radians(elevation)
    view = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(view, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, view)
    lo, hi = mesh.bounds()
    v = mesh.vertices - (lo + hi) / 2.0
    x, y, depth = v @ right, v @ up, v @ view
    span = max(np.ptp(x) / (w * 0.9), np.ptp(y) / (h * 0.9), 1e-9)
    px = (x / span + w / 2.0) * ss
    py = (h / 2.0 - y / span) * ss
    light = -view + 0.6 * up + 0.3 * right
    light /= np.linalg.norm(light)
    zbuf, nearest = _buffers(w * ss, h * ss)
    # a chunk of faces at a time: the per-face arrays of all of them at once were the
    # build's peak memory (flower n = 5: +224 MB for 613k faces)
    for part in chunks(len(mesh.faces)):
        faces = mesh.faces[part]
        # facing the camera: turning clockwise on the screen (y runs down), which is
        # n . view < 0 for the face's outward normal n
        x, y = px[faces], py[faces]
        turn = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
        facing = np.flatnonzero(turn < 0)
        _draw(px, py, depth, faces[facing], part.start + facing, zbuf, nearest, w * ss, h * ss)
    pixels = np.empty((h * ss, w * ss, 3), dtype=np.uint8)
    # one row filled, then copied down: broadcast from the colour alone, the fill took
    # 13 ms of the flower n = 5's picture, one row at a time 0.2
    row = np.empty((w * ss, 3), dtype=np.uint8)
    row[:] = BACKGROUND
    pixels[:] = row
    hit = np.flatnonzero(nearest >= 0)
    # shaded only where seen: most faces of a large mesh are hidden or below a pixel
    seen, which = np.unique(nearest[hit], return_inverse=True)
    _, n = areas_normals(np.take(mesh.vertices, mesh.faces[seen], axis=0))
    shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
    rgb = np.clip(face_rgb[seen].astype(np.float64) * shade[:, None], 0, 255).astype(np.uint8)
    pixels.reshape(-1, 3)[hit] = rgb[which.reshape(-1)]
    # each pixel the mean of its ss x ss samples: Lanczos' resize took 28 ms of the
    # flower n = 5's 0.2 s picture, this 2 ms
    return Image.fromarray(pixels, "RGB").reduce(ss)


# Pixels drawn per numpy pass (about 60 bytes each while drawn).
PASS = 1 << 18


def _buffers(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """(w h,) float32 depth buffer, all infinity, and (w h,) int32 nearest faces, all -1."""
    # float32 depth, int32 faces: 1600 x 1200 buffers in 15 MB, not 31
    return np.full(w * h, np.inf, dtype=np.float32), np.full(w * h, -1, dtype=np.int32)


def _draw(px: np.ndarray, py: np.ndarray, depth: np.ndarray, faces: np.ndarray,
          ids: np.ndarray, zbuf: np.ndarray, nearest: np.ndarray, w: int, h: int) -> None:
    """Draw ``faces`` (k, 3) int64, called ``ids`` (k,), into ``zbuf`` and ``nearest``.

    A pixel takes the nearest face at its centre; of equally near ones, the last
    drawn, so drawing in chunks gives the picture drawing at once does. Scanlines in
    numpy: every face is cut by the rows of pixel centres it spans, each cut gives
    the run of centres inside it, and the projection being orthographic, depth is a
    plane across the face. A Python loop per face (Pillow's polygon) cost 5 s at 2M
    faces, most of them smaller than a pixel.
    """
    y = py[faces]
    top = np.maximum(np.ceil(row_min(y) - 0.5), 0).astype(np.int64)
    bottom = np.minimum(np.floor(row_max(y) - 0.5), h - 1).astype(np.int64)
    # only faces across a row of pixel centres go on (on a small picture of a large
    # mesh, most lie between two)
    across = np.flatnonzero(bottom >= top)
    faces, y = np.take(faces, across, axis=0), np.take(y, across, axis=0)
    ids, top, bottom = ids[across], top[across], bottom[across]
    x, z = px[faces], depth[faces]
    ex1, ey1 = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0]
    ex2, ey2 = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0]
    area2 = ex1 * ey2 - ex2 * ey1
    drawn = np.flatnonzero(area2 != 0)
    safe = np.where(area2 != 0, area2, 1.0)
    # depth = z0 + zx (x - x0) + zy (y - y0), from the barycentric coordinates
    dz1, dz2 = z[:, 1] - z[:, 0], z[:, 2] - z[:, 0]
    zx = (ey2 * dz1 - ey1 * dz2) / safe
    zy = (ex1 * dz2 - ex2 * dz1) / safe
    # each edge from its upper end (then left), the same way in both faces that share it
    edges = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        flip = (y[:, i] > y[:, j]) | ((y[:, i] == y[:, j]) & (x[:, i] > x[:, j]))
        xa, ya = np.where(flip, x[:, j], x[:, i]), np.where(flip, y[:, j], y[:, i])
        xb, yb = np.where(flip, x[:, i], x[:, j]), np.where(flip, y[:, i], y[:, j])
        edges.append((xa, ya, xb - xa, yb - ya))
    width = np.ceil(row_max(x) - row_min(x)) + 1.0
    load = np.cumsum((bottom - top + 1)[drawn] * width[drawn])  # pixels, at most
    cuts = np.searchsorted(load, np.arange(PASS, load[-1] if len(load) else 0, PASS))
    for part in np.split(drawn, cuts):
        if not len(part):
            continue
        rows = bottom[part] - top[part] + 1
        face = np.repeat(part, rows)
        row = top[face] + np.arange(len(face)) - np.repeat(np.cumsum(rows) - rows, rows)
        centre = row + 0.5
        left = np.full(len(face), np.inf)
        right = np.full(len(face), -np.inf)
        for xa, ya, dx, dy in edges:
            ya_f, dy_f = ya[face], dy[face]
            cut = (dy_f > 0) & (ya_f <= centre) & (centre <= ya_f + dy_f)
            at = xa[face] + (centre - ya_f) / np.where(cut, dy_f, 1.0) * dx[face]
            left = np.where(cut, np.minimum(left, at), left)
            right = np.where(cut, np.maximum(right, at), right)
        first = np.maximum(np.ceil(left - 0.5), 0)
        last = np.minimum(np.floor(right - 0.5), w - 1)
        runs = np.where(last >= first, last - first + 1, 0).astype(np.int64)
        run = np.repeat(np.arange(len(face)), runs)
        col = first[run].astype(np.int64) + np.arange(len(run)) - np.repeat(
            np.cumsum(runs) - runs, runs)
        f, r = face[run], row[run]
        d = (z[f, 0] + (col + 0.5 - x[f, 0]) * zx[f] + (r + 0.5 - y[f, 0]) * zy[f]).astype(
            np.float32)
        pixel = r * w + col
        np.minimum.at(zbuf, pixel, d)
        won = d == zbuf[pixel]
        nearest[pixel[won]] = ids[f[won]]


def thumbnail(img: Image.Image, size: tuple[int, int] = (256, 256)) -> bytes:
    """PNG bytes of the picture ``img`` shrunk onto a square canvas, as 3MF package
    thumbnails are shown."""
    small = img.copy()
    small.thumbnail(size, Image.LANCZOS)
    return _on_canvas(small, size)


def _on_canvas(img: Image.Image, size: tuple[int, int]) -> bytes:
    """PNG bytes of ``img`` centred on a background canvas of ``size``."""
    canvas = Image.new("RGB", size, BACKGROUND)
    canvas.paste(img, ((size[0] - img.width) // 2, (size[1] - img.height) // 2))
    return png(canvas)
