"""`fabricate check`: vet any existing STL or 3MF with the same checks and report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import analysis, checks
from .errors import FabricateError
from .mesh import Mesh, weld
from .profiles import Profile


def load_mesh(path: Path) -> Mesh:
    """Read an STL or 3MF as a reader sees it: float32 positions, equal positions welded."""
    path = Path(path)
    if path.is_dir():
        raise FabricateError(f"{path}: is a folder; give the path of an .stl or .3mf file")
    if not path.is_file():
        raise FabricateError(f"{path}: no such mesh file")
    suffix = path.suffix.lower()
    if path.stat().st_size == 0:
        raise FabricateError(f"{path}: the file is empty")
    try:
        if suffix == ".stl":
            import trimesh  # only here: importing it (networkx and all) took 0.2 s of every build

            tm = trimesh.load(path, file_type="stl", process=False)
            if not hasattr(tm, "faces"):  # a Scene: neither binary nor ASCII STL it can read
                raise FabricateError(f"{path}: holds no triangles readable as STL (a binary "
                                     "STL cut short, or not an STL file)")
            verts, faces = np.asarray(tm.vertices), np.asarray(tm.faces)
        elif suffix == ".3mf":
            verts, faces = _read_3mf(path)
        else:
            raise FabricateError(f"{path}: not an .stl or .3mf file")
    except FabricateError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise FabricateError(f"{path}: cannot read it as {suffix[1:].upper()} ({exc})") from None
    if len(faces) == 0:
        raise FabricateError(f"{path}: holds no triangles")
    return weld(verts, faces)


def _read_3mf(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import lib3mf  # here, not at the top: only this reads with it (15 ms of every start)

    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.QueryReader("3mf").ReadFromFile(str(path))
    verts, faces, offset = [], [], 0
    objs = model.GetMeshObjects()
    while objs.MoveNext():
        obj = objs.GetCurrentMeshObject()
        v = np.array([p.Coordinates[0:3] for p in obj.GetVertices()], dtype=np.float64)
        t = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()], dtype=np.int64)
        if len(t):
            verts.append(v)
            faces.append(t + offset)
            offset += len(v)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.vstack(verts), np.vstack(faces)


def check(mesh: Mesh, profile: Profile) -> tuple[dict[str, Any], list[str]]:
    """The build report's measures for ``mesh`` and the list of reasons it will not print."""
    v = checks.measure(mesh)
    lo, hi = mesh.bounds()
    size = hi - lo
    # measure it as it would stand: lowest point on the bed
    placed = Mesh(mesh.vertices - np.array([0.0, 0.0, lo[2]]), mesh.faces, mesh.source)
    shape = mesh.areas_normals()  # once for both: the lift onto the bed changes neither
    over, contact = analysis.underside(placed, profile.max_overhang, profile.nozzle_diameter,
                                       shape)
    # Slicers print walls down to about half the extrusion width as thin beads (PrusaSlicer's
    # Arachne); thinner ones are dropped.
    limit = profile.min_feature / 2.0
    thin = analysis.thin_walls(placed, limit, shape=shape)
    problems = v.problems()
    bv = np.asarray(profile.build_volume)
    if np.any(size > bv):
        problems.append(f"{size[0]:.1f} × {size[1]:.1f} × {size[2]:.1f} mm does not fit the "
                        f"{profile.name} build volume {bv[0]:g} × {bv[1]:g} × {bv[2]:g} mm")
    if thin.thin_area_mm2 >= 1.0:
        problems.append(f"walls thinner than {limit:.2f} mm (down to {thin.thinnest_mm:.2f} mm) "
                        f"over about {thin.thin_area_mm2:.1f} mm²: the slicer will drop them")
    volume = v.volume_mm3 if v.volume_mm3 == v.volume_mm3 else 0.0
    report: dict[str, Any] = {
        "printer": profile.id,
        "triangles": v.triangles,
        "volume_mm3": volume,
        **analysis.material(volume, profile.density, profile.filament_diameter),
        "bbox_mm": [float(x) for x in size],
        "bodies": v.bodies,
        "genus": v.genus,
        "watertight": v.watertight,
        "boundary_edges": v.boundary_edges,
        "non_manifold_edges": v.non_manifold_edges,
        "non_manifold_vertices": v.non_manifold_vertices,
        "flipped_edges": v.flipped_edges,
        "self_intersecting_faces": v.self_intersecting_faces,
        "fits_build_volume": bool(np.all(size <= bv)),
        "thinnest_wall_mm": thin.thinnest_mm if thin.thinnest_mm != float("inf") else None,
        "thin_area_mm2": thin.thin_area_mm2,
        "base_contact_mm2": contact,
        "overhang_mm2": over.area_mm2,
        "overhang_percent": over.percent,
        "supports_needed": over.supports_needed,
        "printable": not problems,
        "problems": problems,
    }
    return report, problems
