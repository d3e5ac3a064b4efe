"""Printability checks of a mesh, by pymeshlab (an implementation independent of ours)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymeshlab

from .errors import GeometryError
from .mesh import Mesh


@dataclass(frozen=True)
class Verification:
    """What pymeshlab measured on a mesh. ``ok`` is the verdict."""

    triangles: int
    boundary_edges: int
    non_manifold_edges: int
    non_manifold_vertices: int
    self_intersecting_faces: int
    volume_mm3: float
    bodies: int
    genus: int
    bad_faces: tuple[int, ...]  # faces that cross others or touch a non-manifold edge/vertex

    @property
    def watertight(self) -> bool:
        return self.boundary_edges == 0 and self.non_manifold_edges == 0

    @property
    def clean(self) -> bool:
        """Closed, manifold and free of self-intersections (bodies not counted)."""
        return (self.watertight and self.non_manifold_vertices == 0
                and self.self_intersecting_faces == 0)

    @property
    def ok(self) -> bool:
        return self.clean and self.volume_mm3 > 0 and self.bodies == 1

    def problems(self) -> list[str]:
        """Human-readable reasons why ``ok`` is false (empty when it is true)."""
        out = []
        if self.boundary_edges:
            out.append(f"{self.boundary_edges} open (boundary) edges")
        if self.non_manifold_edges:
            out.append(f"{self.non_manifold_edges} non-manifold edges")
        if self.non_manifold_vertices:
            out.append(f"{self.non_manifold_vertices} non-manifold vertices")
        if self.self_intersecting_faces:
            out.append(f"{self.self_intersecting_faces} self-intersecting faces")
        if not self.volume_mm3 > 0:
            out.append(f"volume {self.volume_mm3:.6g} mm³ is not positive")
        if self.bodies != 1:
            out.append(f"{self.bodies} separate bodies instead of one")
        return out


def measure(mesh: Mesh) -> Verification:
    """Run pymeshlab's topology, self-intersection and volume measures on ``mesh``."""
    if len(mesh.faces) == 0:
        return Verification(0, 0, 0, 0, 0, 0.0, 0, 0, ())
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.vertices,
                               face_matrix=mesh.faces.astype(np.int32)))
    topo = ms.get_topological_measures()
    ms.compute_selection_by_self_intersections_per_face()
    crossing = np.flatnonzero(ms.current_mesh().face_selection_array())
    bad = crossing
    if topo["non_two_manifold_edges"] or topo["non_two_manifold_vertices"]:
        ms.compute_selection_by_non_manifold_edges_per_face()
        faces = np.flatnonzero(ms.current_mesh().face_selection_array())
        ms.compute_selection_by_non_manifold_per_vertex()
        verts = np.flatnonzero(ms.current_mesh().vertex_selection_array())
        at_verts = np.flatnonzero(np.isin(mesh.faces, verts).any(axis=1))
        bad = np.union1d(np.union1d(crossing, faces), at_verts)
    closed = topo["boundary_edges"] == 0 and topo["non_two_manifold_edges"] == 0
    volume = enclosed_volume(mesh) if closed else float("nan")
    return Verification(
        triangles=len(mesh.faces),
        boundary_edges=int(topo["boundary_edges"]),
        non_manifold_edges=int(topo["non_two_manifold_edges"]),
        non_manifold_vertices=int(topo["non_two_manifold_vertices"]),
        self_intersecting_faces=int(len(crossing)),
        volume_mm3=volume,
        bodies=int(topo["connected_components_number"]),
        genus=int(topo["genus"]) if closed else -1,
        bad_faces=tuple(int(i) for i in bad),
    )


def enclosed_volume(mesh: Mesh) -> float:
    """Signed volume (mm³) a closed mesh encloses: positive when its faces point outwards.

    The divergence theorem over the faces, as pymeshlab's geometric measures compute
    it; those also compute inertia, centroid and areas, 2 s of the 6 s check on a
    900k-triangle union, and only the volume is used.
    """
    t = mesh.triangles
    return float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0)


def verify(mesh: Mesh) -> Verification:
    """Measure ``mesh`` and raise :class:`GeometryError` unless it is one closed, clean solid."""
    v = measure(mesh)
    if not v.ok:
        raise GeometryError("the mesh is not printable: " + "; ".join(v.problems()))
    return v
