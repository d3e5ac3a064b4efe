"""Colour per recursion depth, per symmetry section, or by the ``'`` index."""

from __future__ import annotations

import re

import numpy as np

from .errors import SpecError
from .mesh import Mesh
from .segments import Polygons, Segments

COLOR_BY = ("depth", "section", "none")
# Greens, yellows, pinks and browns as in the paper's Figure 2, then more.
DEFAULT_PALETTE = ("#2e8b3d", "#e5c22b", "#e0709b", "#8b5a2b", "#4fa3d8", "#9b59b6",
                   "#e67e22", "#1abc9c", "#c0392b", "#7f8c8d")
_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_palette(values: object, key: str = "output.palette") -> tuple[tuple[int, int, int], ...]:
    """Hex colours ``"#rrggbb"`` -> RGB tuples."""
    if not isinstance(values, list) or not values:
        raise SpecError(f"{key}: must be a non-empty list of colours such as [\"#2e8b3d\"]")
    out = []
    for i, v in enumerate(values, start=1):
        m = _HEX.match(v) if isinstance(v, str) else None
        if not m:
            raise SpecError(f"{key}[{i}]: {v!r} is not a colour; write it as \"#rrggbb\"")
        h = m.group(1)
        out.append((int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)))
    return tuple(out)


def part_keys(seg: Segments, poly: Polygons, mode: str, plate_owner: np.ndarray) -> np.ndarray:
    """Colour key of every solid part: the capsules, then the plates (of polygons
    ``plate_owner``, the first of each plate's), before the sections.

    ``depth`` uses the bracket depth, or the ``'`` colour index when the figure sets one;
    ``section`` and ``none`` give 0 here (the section is read per triangle).
    """
    seg_keys, poly_keys = _keys(seg, poly, mode)
    return np.concatenate([seg_keys, poly_keys[plate_owner]]).astype(np.int64)


def polygon_keys(seg: Segments, poly: Polygons, mode: str) -> np.ndarray:
    """(p,) int64 colour key of every polygon, as :func:`part_keys` gives its plate's."""
    return _keys(seg, poly, mode)[1]


def _keys(seg: Segments, poly: Polygons, mode: str) -> tuple[np.ndarray, np.ndarray]:
    if mode != "depth":
        return np.zeros(len(seg), dtype=np.int64), np.zeros(len(poly), dtype=np.int64)
    uses_index = bool(np.any(seg.color != 0) or np.any(poly.color != 0))
    if uses_index:
        return seg.color.astype(np.int64), poly.color.astype(np.int64)
    return seg.depth.astype(np.int64), poly.depth.astype(np.int64)


def triangle_keys(mesh: Mesh, keys: np.ndarray, mode: str) -> np.ndarray:
    """(f,) colour key per triangle: its part's key, or its section."""
    if mode == "section":
        return mesh.section.copy()
    out = np.zeros(len(mesh.faces), dtype=np.int64)
    ok = (mesh.source >= 0) & (mesh.source < len(keys))
    out[ok] = keys[mesh.source[ok]]
    return out


def compact(keys: np.ndarray, limit: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Renumber keys 0..k-1 in increasing order; with ``limit``, merge the extra into the last.

    Returns (indices per triangle, the original key of each index, how many were merged).
    """
    keys = np.asarray(keys, dtype=np.int64)
    if len(keys) and 0 <= keys.min() and keys.max() <= len(keys):
        # keys are depths, colour indices or sections: counted, not sorted (2.3M
        # triangles: 0.26 s for np.unique, 0.01 s this way)
        present = np.bincount(keys) > 0
        uniq, idx = np.flatnonzero(present), (np.cumsum(present) - 1)[keys]
    else:
        uniq, idx = np.unique(keys, return_inverse=True)
    merged = 0
    if limit is not None and len(uniq) > limit:
        merged = len(uniq) - limit
        idx = np.minimum(idx, limit - 1)
        uniq = uniq[:limit]
    return idx.astype(np.int64), uniq, merged
