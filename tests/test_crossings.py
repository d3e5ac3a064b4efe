import numpy as np
import pytest

from fabricate import crossings, meshlab


def _pymeshlab(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    ms = meshlab.MeshSet()
    ms.add_mesh(meshlab.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32)))
    ms.apply_filter("compute_selection_by_self_intersections_per_face")
    return np.flatnonzero(ms.current_mesh().face_selection_array())


def _confirmed(v, f):
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    return crossings.confirmed(v, f, np.arange(len(f))).tolist()


def test_two_faces_a_tenth_of_a_millimetre_apart_that_pymeshlab_reports_do_not_cross():
    # two faces of one capsule of a leafy plant turned 120° about z (ABOP-style
    # leaves, six copies; such builds failed as "not a clean solid")
    v = np.array([[-1.6011377927514452, 3.5259162880416923, -5.705103029921179],
                  [-1.7146394071195123, 3.706916975988354, -5.860221311448735],
                  [-1.393349900966542, 3.150427227392695, -3.8825664639404067],
                  [-1.6519515015593897, 3.6258029623996793, -6.431881628927343],
                  [-1.2653747941193156, 2.9483469338962722, -3.77743875478142],
                  [-0.9318305377955034, 2.378516865565161, -1.9992727590255637]])
    f = np.array([[0, 1, 2], [3, 4, 5]])
    assert _pymeshlab(v, f).tolist() == [0, 1]
    assert _confirmed(v, f) == []


def test_a_face_through_another_crosses_it():
    v = [[0, 0, 0], [4, 0, 0], [0, 4, 0], [1, 1, -1], [1, 1, 1], [3, 3, 1]]
    assert _confirmed(v, [[0, 1, 2], [3, 4, 5]]) == [0, 1]


def test_faces_that_cross_only_through_each_other_s_edges_cross():
    # the faces of two overlapping cubes, triangulated: where they cross, the
    # crossing runs from an edge of one to an edge of the other
    v = [[1, -1, -1], [1, 1, 1], [1, -1, 1], [0, 0, 0], [2, 0, 0], [2, 0, 2]]
    assert _confirmed(v, [[0, 1, 2], [3, 4, 5]]) == [0, 1]


@pytest.mark.parametrize("second, what", [
    ([[1, 1, 0], [3, 1, 0], [1, 3, 0]], "a corner strictly inside, coplanar"),
    ([[1, 1, 2], [3, 1, 2], [1, 3, 2]], "parallel, 2 apart"),
    ([[1, 1, 0], [1, 1, 3], [2, 2, 3]], "a corner on the face, the rest above it"),
    ([[5, 5, 0], [6, 5, 0], [5, 6, 0]], "coplanar, apart"),
    ([[4, 0, 0], [8, 0, 0], [4, 4, 0]], "coplanar, touching at a corner"),
])
def test_faces_that_touch_or_are_apart_do_not_cross_unless_they_overlap(second, what):
    v = [[0, 0, 0], [4, 0, 0], [0, 4, 0]] + second
    # vertex 3 equal to vertex 1 in the last case: one shared corner
    f = [[0, 1, 2], [3, 4, 5]]
    if what.endswith("at a corner"):
        v, f = v[:3] + second[1:], [[0, 1, 2], [1, 3, 4]]
    crossing = _confirmed(v, f)
    assert crossing == ([0, 1] if what.startswith("a corner strictly inside") else []), what


def test_faces_on_one_corner_cross_where_their_sectors_overlap():
    v = [[0, 0, 0], [4, 0, 0], [0, 4, 0], [4, 1, 0], [1, 4, 0], [-4, -1, 0]]
    assert _confirmed(v, [[0, 1, 2], [0, 3, 4]]) == [0, 1]  # coplanar, one inside
    assert _confirmed(v, [[0, 1, 2], [0, 2, 5]]) == []  # coplanar, side by side
    w = [[0, 0, 0], [4, 0, 0], [0, 4, 0], [1, 1, -1], [1, 1, 1]]
    assert _confirmed(w, [[0, 1, 2], [0, 3, 4]]) == [0, 1]  # through it, from the corner


def test_a_surface_that_goes_on_through_a_face_along_an_edge_crosses_it():
    # two faces meet along an edge lying inside a third face, one on either side
    v = [[0, 0, 0], [4, 0, 0], [0, 4, 0], [1, 1, 0], [2, 1, 0], [1, 1, 1], [1, 1, -1]]
    assert _confirmed(v, [[0, 1, 2], [3, 4, 5], [4, 3, 6]]) == [0, 1, 2]
