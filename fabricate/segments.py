"""The turtle's output: drawn segments as a frozen structure of arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segments:
    """Drawn segments, one row each.

    Attributes
    ----------
    start, end : (n, 3) float64
        End points in millimetres.
    radius : (n,) float64
        Strand radius in millimetres, > 0.
    depth : (n,) int64
        Bracket nesting depth when the segment was drawn (0 = trunk).
    section : (n,) int64
        Which radial symmetry copy the segment belongs to (0 .. copies-1).
    color : (n,) int64
        Colour index set by ``'`` (0 until the first ``'``).
    """

    start: np.ndarray
    end: np.ndarray
    radius: np.ndarray
    depth: np.ndarray
    section: np.ndarray
    color: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.radius)
        if self.color is None:
            object.__setattr__(self, "color", np.zeros(n, dtype=np.int64))
        for name, shape, kind in (("start", (n, 3), np.float64), ("end", (n, 3), np.float64),
                                  ("radius", (n,), np.float64), ("depth", (n,), np.int64),
                                  ("section", (n,), np.int64), ("color", (n,), np.int64)):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != kind:
                raise ValueError(f"Segments.{name}: expected {kind.__name__} {shape}, "
                                 f"got {getattr(a, 'dtype', type(a))} {getattr(a, 'shape', '')}")
            a.flags.writeable = False
        if n and not (np.all(np.isfinite(self.start)) and np.all(np.isfinite(self.end))):
            raise ValueError("Segments: non-finite end points")
        if n and np.any(self.radius <= 0):
            raise ValueError("Segments: radius must be > 0")

    def __len__(self) -> int:
        return len(self.radius)

    def select(self, mask: np.ndarray) -> "Segments":
        """The rows where ``mask`` (n,) bool is true, or the rows ``mask`` (k,) int64 lists."""
        return Segments(self.start[mask], self.end[mask], self.radius[mask],
                        self.depth[mask], self.section[mask], self.color[mask])

    def scaled(self, factor: float) -> "Segments":
        """Every length (positions and radii) multiplied by ``factor``."""
        return Segments(self.start * factor, self.end * factor, self.radius * factor,
                        self.depth, self.section, self.color)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner, (3,) float64 each, of the capsules' bounding box."""
        r = self.radius[:, None]
        lo = np.minimum(self.start - r, self.end - r).min(axis=0)
        hi = np.maximum(self.start + r, self.end + r).max(axis=0)
        return lo, hi


def rotation_z(degrees: float) -> np.ndarray:
    """(3, 3) float64 rotation about +z by ``degrees`` (counter-clockwise seen from above)."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def radial_copies(seg: Segments, copies: int) -> Segments:
    """``copies`` copies of ``seg`` rotated about the z axis by multiples of 360°/copies.

    Copy ``k`` is rotated by ``k · 360/copies`` degrees and has section ``k``.
    """
    if copies == 1:
        return seg
    rots = [rotation_z(360.0 * k / copies) for k in range(copies)]
    n = len(seg)
    return Segments(
        start=np.concatenate([seg.start @ r.T for r in rots]),
        end=np.concatenate([seg.end @ r.T for r in rots]),
        radius=np.tile(seg.radius, copies),
        depth=np.tile(seg.depth, copies),
        section=np.repeat(np.arange(copies, dtype=np.int64), n),
        color=np.tile(seg.color, copies),
    )


@dataclass(frozen=True)
class Polygons:
    """Filled polygons (ABOP ``{ . }``), to be printed as plates.

    Attributes
    ----------
    vertices : (k, 3) float64
        All polygons' vertices, one polygon after the other.
    offsets : (p + 1,) int64
        Polygon ``i`` is ``vertices[offsets[i]:offsets[i + 1]]`` (at least 3 vertices).
    depth, section, color : (p,) int64
        As for :class:`Segments`.
    """

    vertices: np.ndarray
    offsets: np.ndarray
    depth: np.ndarray
    section: np.ndarray
    color: np.ndarray

    def __post_init__(self) -> None:
        p = len(self.offsets) - 1
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError("Polygons.vertices: expected (k, 3)")
        if p < 0 or any(a.shape != (p,) for a in (self.depth, self.section, self.color)):
            raise ValueError("Polygons: offsets and per-polygon arrays disagree")
        for a in (self.vertices, self.offsets, self.depth, self.section, self.color):
            a.flags.writeable = False

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def __iter__(self):
        for i in range(len(self)):
            yield self.vertices[self.offsets[i]:self.offsets[i + 1]]

    @classmethod
    def empty(cls) -> "Polygons":
        z = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 3)), np.zeros(1, dtype=np.int64), z, z.copy(), z.copy())

    def scaled(self, factor: float) -> "Polygons":
        return Polygons(self.vertices * factor, self.offsets, self.depth, self.section, self.color)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


def radial_polygons(poly: Polygons, copies: int) -> Polygons:
    """``copies`` rotated copies of ``poly``, as :func:`radial_copies` does for segments."""
    if copies == 1 or len(poly) == 0:
        return poly
    k, p = len(poly.vertices), len(poly)
    return Polygons(
        vertices=np.concatenate([poly.vertices @ rotation_z(360.0 * c / copies).T
                                 for c in range(copies)]),
        offsets=np.concatenate([poly.offsets[:-1] + c * k for c in range(copies)]
                               + [np.array([copies * k])]).astype(np.int64),
        depth=np.tile(poly.depth, copies),
        section=np.repeat(np.arange(copies, dtype=np.int64), p),
        color=np.tile(poly.color, copies),
    )
