import numpy as np
import trimesh

from fabricate import checks
from fabricate.mesh import GRID, collapse_near, weld


def folded_ball():
    """An icosphere with one face split at a point 0.4 µm off a corner, on the wrong
    side: the three small faces fold over their neighbours, as rounding leaves them."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    v = np.asarray(ball.vertices, dtype=np.float64)
    f = np.asarray(ball.faces, dtype=np.int64)
    a, b, c = f[0]
    off = np.array([0.742, 0.539, -0.4])
    p = v[a] + 4e-4 * off / np.linalg.norm(off)
    v = np.vstack([v, p])
    q = len(v) - 1
    f = np.vstack([f[1:], [[a, b, q], [b, c, q], [c, a, q]]])
    return weld(np.round(v / GRID) * GRID, f), len(ball.faces)


def test_a_rounding_fold_is_flagged_and_mended():
    mesh, faces = folded_ball()
    v = checks.measure(mesh)
    assert v.watertight and v.self_intersecting_faces > 0
    mended, suspect = collapse_near(mesh, np.asarray(v.bad_faces), 1e-3)
    m = checks.measure(mended)
    assert m.ok and len(mended.faces) == faces
    # the faces it reports as moved are where the fold was, and a check limited to
    # them agrees with the whole check
    assert 0 < len(suspect) < 20
    assert checks.measure(mended, near=suspect) == m
    assert checks.measure(mesh, near=np.asarray(v.bad_faces)) == v
    # only the fold's vertex went: every other vertex is where it was
    assert len(mended.vertices) == len(mesh.vertices) - 1


def test_nothing_near_enough_leaves_the_mesh_alone():
    mesh, _ = folded_ball()
    v = checks.measure(mesh)
    same, suspect = collapse_near(mesh, np.asarray(v.bad_faces), 1e-5)
    assert same is mesh and list(suspect) == list(v.bad_faces)
