"""Printability measures of a placed mesh: overhangs, bed contact, thin walls, material."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kdtree import cKDTree
from .mesh import Mesh

# A face this close to z = 0 lies on the bed.
ON_BED = 1e-4


@dataclass(frozen=True)
class Overhang:
    area_mm2: float
    percent: float
    supports_needed: bool


def steep(normal_z: np.ndarray, height: np.ndarray, max_overhang: float,
          near_bed: float) -> np.ndarray:
    """(f,) bool: faces leaning more than ``max_overhang`` degrees from vertical, facing down,
    centred more than ``near_bed`` mm above the bed (``height``: face centres above it)."""
    return (normal_z < -math.sin(math.radians(max_overhang))) & (height > near_bed)


def underside(mesh: Mesh, max_overhang: float, near_bed: float,
              shape: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Overhang, float]:
    """Downward surface leaning more than ``max_overhang`` degrees from vertical, off the
    bed, and the area in mm² of the faces lying flat on z = 0 (one pass over the faces;
    ``shape``: the mesh's face areas and unit normals, Mesh.areas_normals, if computed).

    A face leans φ = asin(-n_z) from vertical; it needs support when φ > max_overhang.
    Faces centred within ``near_bed`` mm of z = 0 (the profile's nozzle diameter: the
    first layers, squashed onto the bed) are not counted. Supports are reported as
    needed when counted faces cover at least 0.5 % of the surface and 1 mm².
    """
    area, n = mesh.areas_normals() if shape is None else shape
    # each corner's height a column at a time, from a contiguous copy of the heights:
    # the (f, 3) gather and its row means took 0.095 of 0.126 s at 2.26M faces
    z = np.ascontiguousarray(mesh.vertices[:, 2])
    z0, z1, z2 = (np.take(z, mesh.faces[:, k]) for k in range(3))
    over = float(area[steep(n[:, 2], (z0 + z1 + z2) / 3.0, max_overhang, near_bed)].sum())
    total = float(area.sum())
    pct = 100.0 * over / total if total > 0 else 0.0
    flat = (z0 < ON_BED) & (z1 < ON_BED) & (z2 < ON_BED) & (n[:, 2] < -0.999)
    return Overhang(over, pct, bool(pct >= 0.5 and over >= 1.0)), float(area[flat].sum())


@dataclass(frozen=True)
class Thin:
    thinnest_mm: float   # smallest wall thickness found (inf when none below the search radius)
    thin_area_mm2: float  # surface whose wall is thinner than the limit


def thin_walls(mesh: Mesh, limit: float, seed: int = 0,
               shape: tuple[np.ndarray, np.ndarray] | None = None) -> Thin:
    """Find walls thinner than ``limit`` mm by pairing opposite-facing surface samples.

    Points are sampled on the surface (about 16 per limit² of area); a sample is thin
    when a sample on a surface facing the other way lies within ``limit`` of it, inside
    the material as seen from both, near its inward normal. The thickness is the
    distance along the normal. ``shape``: as for :func:`underside`.
    """
    area, n = mesh.areas_normals() if shape is None else shape
    total = float(area.sum())
    if total <= 0:
        return Thin(math.inf, 0.0)
    count = int(min(400_000, max(2_000, 16.0 * total / (limit * limit))))
    rng = np.random.default_rng(seed)
    face = rng.choice(len(area), size=count, p=area / total)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = mesh.triangles[face]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    nrm = n[face]
    tree = cKDTree(pts)
    pairs = tree.query_pairs(limit, output_type="ndarray")
    if len(pairs) == 0:
        return Thin(math.inf, 0.0)
    a, b = pairs[:, 0], pairs[:, 1]
    facing = np.einsum("ij,ij->i", nrm[a], nrm[b]) < -0.7
    a, b = a[facing], b[facing]
    d = pts[b] - pts[a]
    depth = -np.einsum("ij,ij->i", d, nrm[a])  # b lies this far inside a's surface
    back = np.einsum("ij,ij->i", d, nrm[b])    # and a this far inside b's
    lateral = np.linalg.norm(d + depth[:, None] * nrm[a], axis=1)
    spacing = math.sqrt(total / count)
    # Across material both ways (the two faces of a concave crease also face each
    # other, but from outside), and b close to a's inward normal: far off it, a
    # round strand's chord is shorter than its diameter.
    # Depths far below the limit are sample pairs straddling a crease, not walls
    # (zero-thickness sheets are the self-intersection check's business).
    floor = 0.1 * limit
    ok = (depth > floor) & (back > floor) & (lateral <= 0.25 * depth + spacing)
    a, b, depth = a[ok], b[ok], np.minimum(depth[ok], back[ok])
    if len(depth) == 0:
        return Thin(math.inf, 0.0)
    thin = np.unique(np.concatenate([a, b]))
    return Thin(float(depth.min()), total * len(thin) / count)


def material(volume_mm3: float, density: float, filament_diameter: float | None) -> dict:
    """Mass in g and, for FDM, filament length in m."""
    out = {"mass_g": volume_mm3 * density / 1000.0}
    if filament_diameter:
        out["filament_m"] = volume_mm3 / (math.pi * (filament_diameter / 2.0) ** 2) / 1000.0
    return out
