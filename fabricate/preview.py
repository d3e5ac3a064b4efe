"""A shaded, coloured picture of a mesh from a three-quarter view, drawn on the CPU.

No display, no GPU, no OpenGL: faces are projected orthographically, back faces
culled, and the rest rasterised with a depth buffer in numpy (flat Lambert
shading), at twice the size and then downsampled for smooth edges.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from .mesh import Mesh

BACKGROUND = (246, 246, 242)


def render(mesh: Mesh, face_rgb: np.ndarray, size: tuple[int, int] = (800, 600),
           azimuth: float = -50.0, elevation: float = 35.0) -> bytes:
    """PNG bytes of ``mesh`` with face colours ``face_rgb`` (f, 3) uint8.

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
    v = mesh.vertices - (mesh.vertices.min(0) + mesh.vertices.max(0)) / 2.0
    x, y, depth = v @ right, v @ up, v @ view
    span = max(np.ptp(x) / (w * 0.9), np.ptp(y) / (h * 0.9), 1e-9)
    px = (x / span + w / 2.0) * ss
    py = (h / 2.0 - y / span) * ss
    _, n = mesh.areas_normals()
    facing = n @ view < 0
    light = -view + 0.6 * up + 0.3 * right
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
    rgb = np.clip(face_rgb.astype(np.float64) * shade[:, None], 0, 255).astype(np.uint8)
    faces = np.flatnonzero(facing)
    nearest = _rasterize(px, py, depth, mesh.faces[faces], w * ss, h * ss)
    pixels = np.empty((h * ss, w * ss, 3), dtype=np.uint8)
    pixels[:] = BACKGROUND
    hit = nearest >= 0
    pixels[hit] = rgb[faces[nearest[hit]]]
    img = Image.fromarray(pixels, "RGB")
    img = img.resize((w, h), Image.LANCZOS)
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


# Candidate pixels tested per numpy pass (memory: about 100 bytes each).
PASS = 1 << 20


def _rasterize(px: np.ndarray, py: np.ndarray, depth: np.ndarray, faces: np.ndarray,
               w: int, h: int) -> np.ndarray:
    """(h, w) int64: per pixel, the face (row of ``faces``) nearest the camera at
    the pixel's centre, or -1.

    px, py : (v,) float64 pixel coordinates, y down; depth : (v,) float64, larger is
    farther; faces : (f, 3) int64. Projection is orthographic, so depth is linear
    across a face. Faces are batched by the size of their pixel box (rounded up to
    powers of two), each batch tested at every pixel centre of its boxes at once:
    a Python loop per face (Pillow's polygon) cost 5 s at 2M faces, most of them
    smaller than a pixel.
    """
    x, y, z = px[faces], py[faces], depth[faces]
    x0 = np.maximum(np.ceil(x.min(axis=1) - 0.5), 0).astype(np.int64)
    x1 = np.minimum(np.floor(x.max(axis=1) - 0.5), w - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(y.min(axis=1) - 0.5), 0).astype(np.int64)
    y1 = np.minimum(np.floor(y.max(axis=1) - 0.5), h - 1).astype(np.int64)
    ex1, ey1 = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0]
    ex2, ey2 = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0]
    area2 = ex1 * ey2 - ex2 * ey1
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    drawn = np.flatnonzero((bw > 0) & (bh > 0) & (area2 != 0))  # else it holds no centre
    inv = np.zeros_like(area2)
    inv[drawn] = 1.0 / area2[drawn]
    # per face: the corner the pixel centres are measured from, the barycentric
    # coefficients and the depth plane
    coef = np.column_stack([x[:, 0] - 0.5, y[:, 0] - 0.5, ey2 * inv, ex2 * inv, ey1 * inv,
                            ex1 * inv, z[:, 0], z[:, 1] - z[:, 0], z[:, 2] - z[:, 0]])
    gw = 1 << np.ceil(np.log2(np.maximum(bw, 1))).astype(np.int64)
    gh = 1 << np.ceil(np.log2(np.maximum(bh, 1))).astype(np.int64)
    key = gw * (1 << 32) + gh
    drawn = drawn[np.argsort(key[drawn], kind="stable")]
    k = key[drawn]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    zbuf = np.full(w * h, np.inf)
    nearest = np.full(w * h, -1, dtype=np.int64)

    def draw(t: np.ndarray, ox: np.ndarray, oy: np.ndarray) -> None:
        # faces t at pixel offsets (ox, oy) from their boxes' corners
        cx, cy = x0[t, None] + ox, y0[t, None] + oy
        inbox = (cx <= x1[t, None]) & (cy <= y1[t, None])
        face = np.broadcast_to(t[:, None], cx.shape)[inbox]
        cx, cy = cx[inbox], cy[inbox]
        c = np.take(coef, face, axis=0)  # fancy row indexing is 10x slower here
        dx, dy = cx - c[:, 0], cy - c[:, 1]
        b1 = dx * c[:, 2] - dy * c[:, 3]
        b2 = dy * c[:, 5] - dx * c[:, 4]
        inside = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)  # edges count: no cracks
        c, b1, b2, face = np.compress(inside, c, axis=0), b1[inside], b2[inside], face[inside]
        d = c[:, 6] + b1 * c[:, 7] + b2 * c[:, 8]
        pixel = cy[inside] * w + cx[inside]
        np.minimum.at(zbuf, pixel, d)
        won = d == zbuf[pixel]
        nearest[pixel[won]] = face[won]

    for s, e in zip(starts, np.r_[starts[1:], len(drawn)]):
        cw, ch = int(gw[drawn[s]]), int(gh[drawn[s]])
        rows = max(1, min(ch, PASS // cw))  # a box taller than a pass goes in strips
        oy, ox = np.divmod(np.arange(cw * rows), cw)
        step = max(1, PASS // (cw * rows))
        for b in range(s, e, step):
            for top in range(0, ch, rows):
                draw(drawn[b:b + step], ox, oy + top)
    return nearest.reshape(h, w)


def thumbnail(png: bytes, size: tuple[int, int] = (256, 256)) -> bytes:
    """The picture shrunk onto a square canvas, as 3MF package thumbnails are shown."""
    img = Image.open(io.BytesIO(png)).convert("RGB")
    img.thumbnail(size, Image.LANCZOS)
    canvas = Image.new("RGB", size, BACKGROUND)
    canvas.paste(img, ((size[0] - img.width) // 2, (size[1] - img.height) // 2))
    buf = io.BytesIO()
    canvas.save(buf, format="PNG", optimize=True)
    return buf.getvalue()
