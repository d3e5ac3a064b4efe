"""Faces of a placed symmetric mesh whose self-intersection test another face's covers.

The copies of a section are rounded to the grid each after its own rotation, so
in general no two are congruent as written, and each must be tested for folds
that rounding made. Quarter and half turns are the exception: about an axis
through a grid point they map the grid onto itself. Where the copies come in
such turns of each other (a number of them divisible by 4, or by 2), the outer
part of copy k + j copies/4 (mesh.from_pieces) comes out the exact image of
copy k's, checked here coordinate by coordinate. Two faces of it cross where
their images cross, and pymeshlab decides both alike: the turn only swaps and
negates coordinates, which its sums and products of differences follow exactly.
A face of an outer part farther from the axis than the cut's radius
(union.cut_radius), which no face of the core reaches past, can meet only faces
of its own part, as the outer parts of different copies lie MEET_MARGIN apart
(union.core_radius): it need not be tested, as long as the faces of its image
are, and it crosses another exactly where its image does (the image, as far from
the axis, can meet only faces of its own part too).
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh, row_max, row_min


def turn_step(copies: int) -> int:
    """How many copies apart two copies are whose outer parts can come out exact
    images of each other (a quarter or a half turn), or 0 where none can."""
    if copies >= 4 and copies % 4 == 0:
        return copies // 4
    if copies >= 2 and copies % 2 == 0:
        return copies // 2
    return 0


def covered(mesh: Mesh, piece: np.ndarray, copies: int, centre: np.ndarray,
             clear: float) -> tuple[np.ndarray, np.ndarray]:
    """(k,) int64 sorted faces whose self-intersection test the other faces' covers,
    and (k,) int64 for each the face it is the exact image of among those: a face
    crosses another exactly where its image does (see the module's docstring).

    piece : (f,) int64
        Each face's piece as mesh.from_pieces numbers them: -1 the core, k the outer
        part of copy k, the faces of every outer part in the same order.
    centre : (2,) float64
        Where the axis the copies turn about (counter-clockwise, seen from +z)
        crosses the xy-plane; it must lie on the grid for any part to come out an
        exact image.
    clear : float
        A distance from the axis (mm) beyond which no face of the core reaches.
    """
    none = np.zeros(0, dtype=np.int64)
    step = turn_step(copies)
    if not step:
        return none, none
    c = np.asarray(centre, dtype=np.float64)
    turns = copies // step
    skipped, images = [], []
    for first in range(step):  # each representative part, gathered once for its images
        faces = np.flatnonzero(piece == first)
        theirs = _corners(mesh, faces)
        for j in range(1, turns):
            mine = np.flatnonzero(piece == first + j * step)
            if not len(mine) or len(mine) != len(theirs):
                continue
            corners = _corners(mesh, mine)
            if np.array_equal(corners, _turned(theirs, c, j * 360 // turns)):
                # the parts' faces come in the same order: the face at the same place
                # of the representative part is the image
                far = _beyond(corners, c, clear)
                skipped.append(mine[far])
                images.append(faces[far])
    if not skipped:
        return none, none
    out, of = np.concatenate(skipped), np.concatenate(images)
    order = np.argsort(out)
    return out[order], of[order]


def _beyond(corners: np.ndarray, centre: np.ndarray, clear: float) -> np.ndarray:
    """(k,) bool: the faces of (k, 3, 3) ``corners`` whose box keeps farther than
    ``clear`` from the vertical axis through ``centre`` (2,)."""
    # the nearest point of each face's box to the axis, in the xy-plane
    gap = []
    for axis in range(2):
        x = corners[:, :, axis] - centre[axis]
        gap.append(np.maximum(np.maximum(row_min(x), -row_max(x)), 0.0))
    return np.hypot(gap[0], gap[1]) > clear


def _corners(mesh: Mesh, faces: np.ndarray) -> np.ndarray:
    """(k, 3, 3) float64 corners of ``faces`` (k,)."""
    return np.take(mesh.vertices, np.take(mesh.faces, faces, axis=0), axis=0)


def _turned(p: np.ndarray, centre: np.ndarray, degrees: int) -> np.ndarray:
    """(..., 3) points ``p`` on the grid turned about the vertical axis through
    ``centre`` (2,), on the grid, by 90, 180 or 270 ``degrees``: exactly, as the
    differences and sums of grid values below 2^37 mm are."""
    x, y = p[..., 0] - centre[0], p[..., 1] - centre[1]
    out = p.copy()
    if degrees == 90:
        out[..., 0], out[..., 1] = centre[0] - y, centre[1] + x
    elif degrees == 180:
        out[..., 0], out[..., 1] = centre[0] - x, centre[1] - y
    elif degrees == 270:
        out[..., 0], out[..., 1] = centre[0] + y, centre[1] - x
    else:
        raise ValueError(f"turn by {degrees}°: only quarter and half turns are exact")
    return out
