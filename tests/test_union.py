import numpy as np
import pytest

from fabricate import solids, union
from fabricate.errors import GeometryError
from fabricate.segments import Segments


def test_symmetric_union_is_one_exactly_symmetric_body():
    seg = Segments(np.array([[0.0, 0, 0]]), np.array([[10.0, 0, 0]]), np.ones(1),
                   np.zeros(1, np.int64), np.zeros(1, np.int64))
    parts = solids.capsules(seg, 0.02, np.zeros(1))
    star = union.solidify(parts, copies=4)
    assert len(star.decompose()) == 1
    # Four copies rotated by 90° each: the bounding box is symmetric about the origin.
    box = np.asarray(star.bounding_box())
    np.testing.assert_allclose(box[:2], -box[3:5], atol=1e-9)
    assert star.volume() < 4 * parts[0].volume()


def test_empty_union_is_a_geometry_error():
    import manifold3d as m3d
    with pytest.raises(GeometryError, match="the union is empty"):
        union.solidify([m3d.Manifold()])


def flower_section(n: int, copies: int = 6) -> Segments:
    from fabricate import pipeline, spec, turtle

    from conftest import paper_flower

    s = spec.loads(paper_flower(n, 30.0, 0.8, copies=copies))
    mods, it = pipeline.derive(s)
    return turtle.interpret(mods, s.turtle, s.lsystem.angle, it)[0]


def _gap(points: np.ndarray, seg: Segments) -> np.ndarray:
    """(p,) distance from each point to the nearest round capsule of ``seg``'s surface
    (negative inside)."""
    d = seg.end - seg.start
    t = np.clip(np.einsum("pki,ki->pk", points[:, None, :] - seg.start[None], d)
                / np.maximum(np.einsum("ki,ki->k", d, d), 1e-300), 0.0, 1.0)
    foot = seg.start[None] + t[..., None] * d[None]
    return (np.linalg.norm(points[:, None, :] - foot, axis=2) - seg.radius[None]).min(axis=1)


def test_outside_the_core_radius_the_copies_lie_apart():
    from fabricate.segments import radial_copies

    seg = flower_section(2)
    rho = union.core_radius(seg, 6)
    reach = np.hypot(seg.end[:, 0], seg.end[:, 1]).max()
    assert 0 < rho < 0.2 * reach  # the copies meet at the centre only
    # the round capsules of copy 0 as spheres along their axes, sampled densely
    rng = np.random.default_rng(3)
    u = rng.normal(size=(120, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t = np.linspace(0.0, 1.0, 21)
    axis = (seg.start[:, None] + t[None, :, None] * (seg.end - seg.start)[:, None]).reshape(-1, 3)
    r = np.repeat(seg.radius, len(t))
    pts = (axis[:, None] + r[:, None, None] * u[None]).reshape(-1, 3)
    out = pts[np.hypot(pts[:, 0], pts[:, 1]) >= rho]
    others = radial_copies(seg, 6).select(np.arange(6 * len(seg)) >= len(seg))
    assert _gap(out, others).min() >= union.MEET_MARGIN
    # ... and within it they do meet: the radius is not vacuously large
    inside = pts[np.hypot(pts[:, 0], pts[:, 1]) < rho]
    assert _gap(inside, others).min() < 0


def test_copies_that_never_meet_or_meet_far_out_have_no_core():
    def one(a, b):
        return Segments(np.array([a], float), np.array([b], float), np.full(1, 0.5),
                        np.zeros(1, np.int64), np.zeros(1, np.int64))

    assert union.core_radius(one([5, 0, 0], [10, 0, 0]), 6) == 0.0  # six apart spokes
    assert union.core_radius(one([10, -6, 0], [10, 6, 0]), 6) == 0.0  # a ring: ends meet
    assert union.core_radius(one([0, 0, 0], [10, 0, 0]), 6) > 0.0  # a star: at the centre


@pytest.mark.parametrize("copies", [3, 5, 6, 7])
def test_turns_rotate_to_the_bit_as_manifold3d_does(copies):
    # mesh.from_pieces turns the outer parts in numpy and welds them to a core that
    # manifold3d turned: the seams meet only if both give the same positions, bit for bit
    import manifold3d as m3d

    from fabricate.mesh import turned_points

    solid = m3d.Manifold.sphere(7.3, 40).translate((31.7, -4.1, 2.9))
    v = np.asarray(solid.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
    turns = union.turns(copies)
    assert turns.shape == (copies, 3, 3)
    for turn, rotated in zip(turns, union.turned(solid, copies)):
        theirs = np.asarray(rotated.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
        ours = turned_points(v, turn)
        assert np.array_equal(ours.view(np.uint64), theirs.view(np.uint64))
