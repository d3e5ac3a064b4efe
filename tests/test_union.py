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
