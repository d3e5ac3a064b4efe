"""A shaded, coloured picture of a mesh from a three-quarter view, drawn on the CPU.

No display, no GPU, no OpenGL: faces are projected orthographically, back faces
culled, and the rest painted far to near (painter's algorithm) with Lambert
shading by Pillow, at twice the size and then downsampled for smooth edges.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, ImageDraw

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
    order = faces[np.argsort(-depth[mesh.faces[faces]].mean(axis=1))]  # far first
    img = Image.new("RGB", (w * ss, h * ss), BACKGROUND)
    draw = ImageDraw.Draw(img)
    fx, fy = px[mesh.faces], py[mesh.faces]
    for i in order.tolist():
        draw.polygon([(fx[i, 0], fy[i, 0]), (fx[i, 1], fy[i, 1]), (fx[i, 2], fy[i, 2])],
                     fill=tuple(rgb[i]))
    img = img.resize((w, h), Image.LANCZOS)
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def thumbnail(png: bytes, size: tuple[int, int] = (256, 256)) -> bytes:
    """The picture shrunk onto a square canvas, as 3MF package thumbnails are shown."""
    img = Image.open(io.BytesIO(png)).convert("RGB")
    img.thumbnail(size, Image.LANCZOS)
    canvas = Image.new("RGB", size, BACKGROUND)
    canvas.paste(img, ((size[0] - img.width) // 2, (size[1] - img.height) // 2))
    buf = io.BytesIO()
    canvas.save(buf, format="PNG", optimize=True)
    return buf.getvalue()
