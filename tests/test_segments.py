import numpy as np

from fabricate.segments import Segments, radial_copies


def test_copies_land_at_360_over_n():
    seg = Segments(np.zeros((1, 3)), np.array([[10.0, 0.0, 0.0]]), np.ones(1),
                   np.zeros(1, np.int64), np.zeros(1, np.int64))
    six = radial_copies(seg, 6)
    assert six.section.tolist() == [0, 1, 2, 3, 4, 5]
    angles = np.degrees(np.arctan2(six.end[:, 1], six.end[:, 0])) % 360
    np.testing.assert_allclose(angles, [0, 60, 120, 180, 240, 300], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(six.end, axis=1), 10.0)
    np.testing.assert_allclose(six.start, 0.0)


def test_segments_are_frozen_and_validated():
    seg = Segments(np.zeros((1, 3)), np.ones((1, 3)), np.ones(1),
                   np.zeros(1, np.int64), np.zeros(1, np.int64))
    assert not seg.start.flags.writeable
    try:
        Segments(np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1),
                 np.zeros(1, np.int64), np.zeros(1, np.int64))
    except ValueError as exc:
        assert "radius" in str(exc)
    else:
        raise AssertionError("a zero radius was accepted")
