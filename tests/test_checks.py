import numpy as np
import trimesh

from fabricate import checks
from fabricate.mesh import Mesh


def mesh_of(tm: trimesh.Trimesh) -> Mesh:
    return Mesh(np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64),
                np.full(len(tm.faces), -1, np.int64))


def test_cube_passes():
    v = checks.measure(mesh_of(trimesh.creation.box((10, 10, 10))))
    assert v.ok and v.bodies == 1 and v.genus == 0
    assert abs(v.volume_mm3 - 1000.0) < 1e-9


def test_missing_face_is_open():
    cube = trimesh.creation.box((10, 10, 10))
    v = checks.measure(Mesh(np.asarray(cube.vertices, np.float64),
                            np.asarray(cube.faces[1:], np.int64), np.full(11, -1, np.int64)))
    assert not v.ok and v.boundary_edges == 3
    assert "3 open (boundary) edges" in v.problems()


def test_two_bodies_are_not_one():
    a = trimesh.creation.box((1, 1, 1))
    b = trimesh.creation.box((1, 1, 1))
    b.apply_translation((5, 0, 0))
    v = checks.measure(mesh_of(trimesh.util.concatenate([a, b])))
    assert not v.ok and v.bodies == 2


def test_intersecting_bodies_are_self_intersecting():
    a = trimesh.creation.box((2, 2, 2))
    b = trimesh.creation.box((2, 2, 2))
    b.apply_translation((1, 1, 1))
    v = checks.measure(mesh_of(trimesh.util.concatenate([a, b])))
    assert v.self_intersecting_faces > 0 and not v.ok


def test_enclosed_volume_matches_trimesh_and_sign():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=7.0)
    ball.apply_translation((40.0, -3.0, 11.0))  # away from the origin: no cancellation help
    assert abs(checks.enclosed_volume(mesh_of(ball)) - ball.volume) < 1e-9 * ball.volume
    ball.invert()
    v = checks.measure(mesh_of(ball))
    assert v.volume_mm3 < 0 and not v.ok
