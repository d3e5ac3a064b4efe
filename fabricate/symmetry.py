"""Faces of a placed symmetric mesh whose self-intersection test another face's covers.

The copies of a section are rounded to the grid each after its own rotation, so
in general no two are congruent as written, and each must be tested for folds
that rounding made. A half turn is the exception: p -> 2c - p maps the grid onto
itself when 2c is on it, so where the copies come in opposite pairs (an even
number of them), the outer part of copy k + copies/2 (mesh.from_pieces) comes
out as the exact point reflection of copy k's, checked here coordinate by
coordinate. Two faces of it cross where their reflections cross. A face of it
can meet only faces of its own part: the outer parts of different copies lie
MEET_MARGIN apart (union.core_radius), and the core lies within the cut's radius
(union.cut_radius) of the axis. A face farther out than that need not be tested,
as long as the faces of the reflected part are.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh, row_max, row_min


def mirrored(mesh: Mesh, piece: np.ndarray, copies: int, centre: np.ndarray,
             clear: float) -> np.ndarray:
    """(k,) int64 sorted faces whose crossings, if any, are reflections of crossings
    among the other faces (see the module's docstring).

    piece : (f,) int64
        Each face's piece as mesh.from_pieces numbers them: -1 the core, k the outer
        part of copy k, the faces of every outer part in the same order.
    centre : (2,) float64
        Where the axis the copies turn about crosses the xy-plane; 2 ``centre`` must
        lie on the grid for any part to come out reflected.
    clear : float
        A distance from the axis (mm) beyond which no face of the core reaches.
    """
    if copies < 2 or copies % 2:
        return np.zeros(0, dtype=np.int64)
    half = copies // 2
    twice = 2.0 * np.asarray(centre, dtype=np.float64)
    skipped = []
    for k in range(half, copies):
        mine, theirs = np.flatnonzero(piece == k), np.flatnonzero(piece == k - half)
        if len(mine) != len(theirs):
            continue
        corners = mesh.vertices[mesh.faces[mine]]  # (k, 3, 3)
        image = mesh.vertices[mesh.faces[theirs]]
        image[:, :, :2] = twice - image[:, :, :2]  # exact: grid values, 2 c on the grid
        if not np.array_equal(corners, image):
            continue
        del image
        # the nearest point of each face's box to the axis, in the xy-plane
        gap = []
        for axis in range(2):
            x = corners[:, :, axis] - float(centre[axis])
            gap.append(np.maximum(np.maximum(row_min(x), -row_max(x)), 0.0))
        skipped.append(mine[np.hypot(gap[0], gap[1]) > clear])
    return np.sort(np.concatenate(skipped)) if skipped else np.zeros(0, dtype=np.int64)
