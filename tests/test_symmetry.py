from dataclasses import replace

import numpy as np
import pytest

from fabricate import checks, pipeline, profiles, spec, symmetry
from fabricate.mesh import GRID

from conftest import mesh_from, paper_flower

MK4 = profiles.load("prusa-mk4")


def _placed(copies: int):
    """What the build hands symmetry.covered for the paper's flower, and the faces
    it skipped."""
    seen = []
    real = symmetry.covered

    def spy(*args):
        seen.append((args, real(*args)))
        return seen[-1][1]

    symmetry.covered = spy
    try:
        built = pipeline.build(spec.loads(paper_flower(3, 40.0, 0.6, copies=copies)), MK4,
                               None, preview_png=False)
    finally:
        symmetry.covered = real
    assert built.report["self_intersecting_faces"] == 0 and len(seen) == 1
    return seen[0]


@pytest.fixture(scope="module")
def placed():
    return _placed(6)


def _key(corners: np.ndarray) -> bytes:
    """A face by its corners (3, 3), the same whichever corner it is read from."""
    k = min(range(3), key=lambda i: tuple(corners[i]))
    return np.roll(corners, -k, axis=0).tobytes()


def _images_are_tested(mesh, skipped, image, centre, quarter_turns) -> bool:
    """Every skipped face, turned back clockwise by ``quarter_turns`` (per face), is
    the tested face named its image, to the bit."""
    tested = np.setdiff1d(np.arange(len(mesh.faces)), skipped)
    if not np.all(np.isin(image, tested)):
        return False
    corners = mesh.vertices[mesh.faces]
    back = corners[skipped].copy()
    for _ in range(3):
        turn = quarter_turns > 0
        x, y = back[turn, :, 0] - centre[0], back[turn, :, 1] - centre[1]
        back[turn, :, 0], back[turn, :, 1] = centre[0] + y, centre[1] - x
        quarter_turns = quarter_turns - 1
    return all(_key(a) == _key(b) for a, b in zip(back, corners[image]))


def test_each_skipped_face_is_the_exact_reflection_of_its_image(placed):
    (mesh, piece, copies, centre, clear), (skipped, image) = placed
    # three of the six outer parts, all but their faces next to the core
    assert 0.4 * len(mesh.faces) < len(skipped) < 0.5 * len(mesh.faces)
    assert set(np.unique(piece[skipped]).tolist()) == {3, 4, 5}
    assert set(np.unique(piece[image]).tolist()) == {0, 1, 2}
    assert np.all(np.diff(skipped) > 0) and len(np.unique(image)) == len(image)
    assert np.all(np.round(centre / GRID) * GRID == centre)
    assert _images_are_tested(mesh, skipped, image, centre, np.full(len(skipped), 2))
    assert not _images_are_tested(mesh, skipped, np.roll(image, 1), centre,
                                  np.full(len(skipped), 2))


def test_with_four_copies_three_quarters_are_turned_images():
    (mesh, piece, copies, centre, clear), (skipped, image) = _placed(4)
    assert 0.6 * len(mesh.faces) < len(skipped) < 0.75 * len(mesh.faces)
    assert set(np.unique(piece[skipped]).tolist()) == {1, 2, 3}
    assert _images_are_tested(mesh, skipped, image, centre, piece[skipped])
    assert not _images_are_tested(mesh, skipped, image, centre, 4 - piece[skipped])


def test_skipped_faces_lie_beyond_every_face_of_the_core(placed):
    (mesh, piece, copies, centre, clear), (skipped, _) = placed
    xy = mesh.vertices[:, :2] - centre
    core = np.unique(mesh.faces[piece == -1])
    assert np.hypot(*xy[core].T).max() < clear
    # no point of a face is nearer the axis than the nearest point of its box
    box = xy[mesh.faces[skipped]]
    nearest = np.clip(0.0, box.min(axis=1), box.max(axis=1))
    assert np.hypot(*nearest.T).min() > clear


def test_a_part_one_grid_step_off_its_image_is_tested(placed):
    (mesh, piece, copies, centre, clear), (skipped, image) = placed
    moved = mesh.vertices.copy()
    moved[mesh.faces[np.flatnonzero(piece == 4)[100], 0], 0] += GRID
    again, again_image = symmetry.covered(replace(mesh, vertices=moved), piece, copies,
                                          centre, clear)
    assert set(np.unique(piece[again]).tolist()) == {3, 5}
    assert np.array_equal(again, skipped[piece[skipped] != 4])
    assert np.array_equal(again_image, image[piece[skipped] != 4])


def test_nothing_is_skipped_without_an_exact_half_turn(placed):
    (mesh, piece, copies, centre, clear), _ = placed
    for args in ((piece, copies, centre + GRID), (np.where(piece == 5, 4, piece), 5, centre)):
        skipped, image = symmetry.covered(mesh, *args, clear)
        assert not len(skipped) and not len(image)


def _two_crossing_pairs():
    """Two crossing pairs of triangles, faces 0, 1 and their half turns about z, 2, 3."""
    pair = np.array([[1, 0, 0], [3, 0, 0], [2, 2, 0],
                     [2, 1, -1], [2, 1, 1], [2.5, 3, 0]], dtype=np.float64)
    turned = pair * np.array([-1.0, -1.0, 1.0])
    return mesh_from(np.vstack([pair, turned]), [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]])


def test_a_crossing_among_the_tested_faces_reports_the_skipped_ones_too():
    mesh = _two_crossing_pairs()
    assert checks.measure(mesh).self_intersecting_faces == 4
    assert checks.measure(mesh, skip=(np.array([2, 3]), np.array([0, 1]))
                          ).self_intersecting_faces == 4
    # a skipped face is reported where its image is, not tested: with face 3 skipped,
    # face 2 (tested) crosses none of the tested faces, and 3 is reported as 1 is
    assert checks.measure(mesh, skip=(np.array([3]), np.array([1]))
                          ).self_intersecting_faces == 3
    alone = replace(mesh, vertices=mesh.vertices + np.where(np.arange(12) < 6, 10.0, 0.0)[:, None])
    far = replace(alone, faces=alone.faces[[0, 2, 3]], source=alone.source[:3],
                  section=alone.section[:3])  # its first face crosses nothing, the others each other
    assert checks.measure(far, skip=(np.array([2]), np.array([0]))
                          ).self_intersecting_faces == 0


def test_crossings_read_off_images_are_those_testing_every_face_finds(placed):
    # a fold pushed into a far face of a tested outer part and, turned half a turn,
    # into its image: the measure that skips the image reports what testing every
    # face does
    (mesh, piece, copies, centre, clear), (skipped, image) = placed
    k = len(skipped) // 2
    a, b = mesh.faces[image[k], 0], mesh.faces[skipped[k], 0]
    corners = mesh.vertices[mesh.faces[image[k]]]
    normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    push = np.round(-1.5 * normal / np.linalg.norm(normal) / GRID) * GRID
    moved = mesh.vertices.copy()
    moved[a] += push
    moved[b] += push * np.array([-1.0, -1.0, 1.0])
    folded = replace(mesh, vertices=moved)
    skip = symmetry.covered(folded, piece, copies, centre, clear)
    assert np.array_equal(skip[0], skipped) and skipped[k] in skip[0]
    every = checks.measure(folded)
    assert every.self_intersecting_faces > 0
    assert checks.measure(folded, skip=skip) == every
