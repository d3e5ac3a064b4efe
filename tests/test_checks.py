import numpy as np
import trimesh

from fabricate import checks
from fabricate import mesh as mesh_module
from fabricate.mesh import weld

from conftest import mesh_from


def mesh_of(tm: trimesh.Trimesh):
    return mesh_from(tm.vertices, tm.faces)


def test_cube_passes():
    v = checks.measure(mesh_of(trimesh.creation.box((10, 10, 10))))
    assert v.ok and v.bodies == 1 and v.genus == 0
    assert abs(v.volume_mm3 - 1000.0) < 1e-9


def test_missing_face_is_open():
    cube = trimesh.creation.box((10, 10, 10))
    v = checks.measure(mesh_from(cube.vertices, cube.faces[1:]))
    assert not v.ok and v.boundary_edges == 3
    assert "3 open (boundary) edges" in v.problems()


def test_a_face_turned_inside_out_is_found():
    cube = trimesh.creation.box((10, 10, 10))
    f = np.asarray(cube.faces, np.int64).copy()
    f[0] = f[0, ::-1]
    v = checks.measure(mesh_from(cube.vertices, f))
    # still closed and manifold; its three edges now run the same way
    # as in the neighbours
    assert v.watertight and v.non_manifold_vertices == 0
    assert v.flipped_edges == 3 and not v.ok
    assert "3 edges where the two faces disagree on orientation" in v.problems()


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


def test_a_limited_check_finds_the_crossings_around_its_faces():
    # two balls overlapping: the faces along the crossing circle cross each other,
    # and are far apart in the face order (one ball's faces come after the other's)
    a = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    b = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    b.apply_translation((7.0, 0.0, 0.0))
    mesh = mesh_of(trimesh.util.concatenate([a, b]))
    whole = checks.measure(mesh)
    crossing = np.asarray(whole.bad_faces)
    assert whole.self_intersecting_faces > 0
    one = crossing[:1]  # a face of the first ball; what it crosses is in the second
    assert one[0] < len(a.faces) and (crossing >= len(a.faces)).any()
    near = checks.measure(mesh, near=one)
    found = set(near.bad_faces)
    assert one[0] in found and found <= set(crossing.tolist())
    assert any(f >= len(a.faces) for f in found)
    # topology and volume are still the whole mesh's
    assert (near.boundary_edges, near.bodies, near.volume_mm3) == \
        (whole.boundary_edges, whole.bodies, whole.volume_mm3)
    # faces with nothing in their box: no crossing found, though the mesh has some
    far = np.flatnonzero(mesh.triangles[:, :, 0].max(axis=1) < -4.0)
    assert len(far) and checks.measure(mesh, near=far).self_intersecting_faces == 0


def test_meeting_boxes_holds_the_faces_and_what_touches_them():
    cube = mesh_of(trimesh.creation.box((10, 10, 10)))
    # a cube's face box meets the four sides around it at their edges, not the
    # opposite side
    got = checks.meeting_boxes(cube, np.array([0]))
    t = cube.triangles
    axis = int(np.flatnonzero(np.ptp(t[0], axis=0) == 0)[0])
    opposite = np.flatnonzero(np.all(t[:, :, axis] == -t[0, 0, axis], axis=1))
    assert len(got) == 10 and set(got.tolist()) == set(range(12)) - set(opposite.tolist())
    assert len(checks.meeting_boxes(cube, np.zeros(0, dtype=np.int64))) == 0


def test_enclosed_volume_matches_trimesh_and_sign():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=7.0)
    ball.apply_translation((40.0, -3.0, 11.0))  # away from the origin: no cancellation help
    assert abs(checks.enclosed_volume(mesh_of(ball)) - ball.volume) < 1e-9 * ball.volume
    ball.invert()
    v = checks.measure(mesh_of(ball))
    assert v.volume_mm3 < 0 and not v.ok


def test_topology_agrees_with_trimesh():
    # an implementation other than ours: trimesh's watertightness, winding and Euler number
    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0)
    two = trimesh.util.concatenate([trimesh.creation.icosphere(radius=2.0),
                                    trimesh.creation.box((1, 1, 1)).apply_translation((9, 0, 0))])
    for tm, genus in ((torus, 1), (two, 0), (trimesh.creation.box((3, 4, 5)), 0)):
        t = checks.topology(mesh_of(tm))
        assert tm.is_watertight and tm.is_winding_consistent
        assert (t.boundary_edges, t.non_manifold_edges, t.flipped_edges) == (0, 0, 0)
        assert t.bodies == len(tm.split(only_watertight=False))
        assert 2 * (t.bodies - t.genus) == tm.euler_number and t.genus == genus


def test_pinches_are_the_vertices_of_more_than_one_fan():
    # a chain of four icospheres, each touching the next at one vertex, and one that
    # touches nothing: the pinches are the touching vertices, counted against fans
    # found by walking each vertex's corners here, one by one
    ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    top, bottom = np.argmax(ball.vertices[:, 2]), np.argmin(ball.vertices[:, 2])
    parts, z = [], 0.0
    for _ in range(4):
        parts.append(ball.copy().apply_translation((0.0, 0.0, z - ball.vertices[bottom, 2])))
        z += ball.vertices[top, 2] - ball.vertices[bottom, 2]
    parts.append(ball.copy().apply_translation((5.0, 0.0, 0.0)))
    chain = trimesh.util.concatenate(parts)
    mesh = weld(np.asarray(chain.vertices, np.float32), chain.faces)
    t = checks.topology(mesh)
    f = mesh.faces
    fans = []
    for v in range(len(mesh.vertices)):
        ring = {int(f[i, (np.flatnonzero(f[i] == v)[0] + 1) % 3]):
                int(f[i, (np.flatnonzero(f[i] == v)[0] + 2) % 3])
                for i in np.flatnonzero((f == v).any(axis=1))}
        count, left = 0, set(ring)
        while left:  # each fan is a cycle of the next vertex around v
            count += 1
            w = left.pop()
            while ring[w] in left:
                w = ring[w]
                left.discard(w)
        fans.append(count)
    pinch = np.flatnonzero(np.array(fans) > 1)
    assert len(pinch) == 3 and t.non_manifold_vertices == 3
    assert list(t.bad_faces) == list(np.flatnonzero(np.isin(f, pinch).any(axis=1)))
    assert t.bodies == 2  # the chain is one body through its pinches


def test_a_pinch_where_two_bodies_share_a_vertex():
    a = trimesh.creation.box((2, 2, 2))
    corner = np.argmax(a.vertices.sum(axis=1))  # (1, 1, 1)
    b = a.copy()
    b.apply_translation(a.vertices[corner] - b.vertices[np.argmin(b.vertices.sum(axis=1))])
    both = trimesh.util.concatenate([a, b])
    mesh = weld(np.asarray(both.vertices, np.float32), both.faces)  # the shared corner is one
    t = checks.topology(mesh)
    assert (t.boundary_edges, t.non_manifold_edges, t.flipped_edges) == (0, 0, 0)
    assert t.non_manifold_vertices == 1 and t.bodies == 1 and t.genus == -1
    # the faces around the shared corner, from both cubes
    shared = np.flatnonzero(np.all(mesh.vertices == a.vertices[corner], axis=1))
    around = np.flatnonzero((mesh.faces == shared[0]).any(axis=1))
    assert len(shared) == 1 and list(t.bad_faces) == list(around)
    assert (around < 12).any() and (around >= 12).any()
    v = checks.measure(mesh)
    assert not v.ok and "1 non-manifold vertices" in v.problems()


def test_an_edge_of_three_faces_is_non_manifold():
    cube = trimesh.creation.box((2, 2, 2))
    v = np.vstack([cube.vertices, [[3.0, 3.0, 3.0]]])
    f = np.asarray(cube.faces, np.int64)
    a, b = f[0, 0], f[0, 1]
    f = np.vstack([f, [[a, b, len(v) - 1]]])  # a fin on the edge a-b
    t = checks.topology(mesh_from(v, f))
    assert t.non_manifold_edges == 1 and t.boundary_edges == 2 and t.genus == -1
    assert {0, len(f) - 1} <= set(t.bad_faces.tolist())


def test_edges_sorted_with_their_corners_packed_or_not_count_alike(monkeypatch):
    cube = trimesh.creation.box((2, 2, 2))
    f = np.asarray(cube.faces, np.int64)
    fin = (np.vstack([cube.vertices, [[3.0, 3.0, 3.0]]]), np.vstack([f, [[f[0, 0], f[0, 1], 8]]]))
    flipped = (cube.vertices, np.vstack([f[:3], f[3][::-1], f[4:]]))
    meshes = [mesh_of(trimesh.creation.torus(major_radius=10.0, minor_radius=3.0)),
              mesh_from(*fin), mesh_from(*flipped), mesh_from(cube.vertices, f[1:]),
              mesh_of(trimesh.util.concatenate([cube, cube.copy().apply_translation((2, 2, 2))]))]
    packed = [checks.topology(m) for m in meshes]
    monkeypatch.setattr(checks, "PACKED_BITS", 0)  # a stable argsort of the keys instead
    for m, p in zip(meshes, packed):
        t = checks.topology(m)
        assert t.bad_faces.tolist() == p.bad_faces.tolist()
        assert (t.boundary_edges, t.non_manifold_edges, t.flipped_edges, t.non_manifold_vertices,
                t.bodies, t.genus) == (p.boundary_edges, p.non_manifold_edges, p.flipped_edges,
                                       p.non_manifold_vertices, p.bodies, p.genus)
    assert [p.boundary_edges for p in packed] == [0, 2, 0, 3, 0]
    assert [p.flipped_edges for p in packed] == [0, 1, 3, 0, 0]  # the fin runs a -> b too


def test_boxes_tested_in_parallel_find_every_crossing(monkeypatch):
    # a row of overlapping spheres, merely put together: their faces cross along every
    # circle where two meet, and the boxes' cuts (median face centres) fall among them
    balls = [trimesh.creation.icosphere(4, 1.0).apply_translation((1.3 * k, 0.1 * k, 0))
             for k in range(12)]
    mesh = mesh_of(trimesh.util.concatenate(balls))
    monkeypatch.setattr(checks.os, "sched_getaffinity", lambda _: {0, 1}, raising=False)
    one = checks._crossing_among(mesh, np.arange(len(mesh.faces)))
    monkeypatch.setattr(checks, "PARALLEL_FACES", 10)
    told = []
    v = checks.measure(mesh, then=told.append, crossed=lambda: told.append("crossed"))
    # boxes on two threads, the topology counted alongside and handed on
    assert len(one) > 1000 and np.array_equal(np.asarray(v.bad_faces), one)
    assert v.self_intersecting_faces == len(one) and v.bodies == 12 and v.watertight
    topo = [t for t in told if isinstance(t, checks.Topology)]
    assert len(topo) == 1 and topo[0].bodies == 12 and "crossed" in told
    # a clean mesh: the topology is handed on, and no crossing is reported
    told.clear()
    ball = mesh_of(trimesh.creation.icosphere(5, 3.0))
    assert checks.measure(ball, then=told.append, crossed=lambda: told.append("crossed")).ok
    assert len(told) == 1 and isinstance(told[0], checks.Topology)


def test_enclosed_volume_summed_in_chunks_is_the_volume(monkeypatch):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=7.0)
    ball.apply_translation((40.0, -3.0, 11.0))
    monkeypatch.setattr(mesh_module, "CHUNK", 97)  # 1280 faces in 14 chunks
    assert abs(checks.enclosed_volume(mesh_of(ball)) - ball.volume) < 1e-9 * ball.volume
