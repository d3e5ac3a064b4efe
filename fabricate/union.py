"""Union of all capsules into one solid: one batched manifold3d boolean per stage.

With radial symmetry only the first section is unioned; its N rotated copies
are then unioned in a second batched call. That is exactly symmetric (a
polygonal capsule is not rotation-invariant, so separately built sections
would differ) and costs one section's union plus the seams.
"""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d as m3d

from .errors import GeometryError


def solidify(parts: Sequence[m3d.Manifold], copies: int = 1) -> m3d.Manifold:
    """Union ``parts`` (one section), then its ``copies`` rotations about +z by 360°/copies.

    Raises
    ------
    GeometryError
        manifold3d reports a status other than NoError, or the union is empty.
    """
    for i, p in enumerate(parts):
        if p.status() != m3d.Error.NoError:
            raise GeometryError(f"capsule {i} is invalid: manifold3d status {p.status().name}")
    section = m3d.Manifold.batch_boolean(list(parts), m3d.OpType.Add)
    if copies > 1:
        section = m3d.Manifold.batch_boolean(
            [section.rotate((0.0, 0.0, 360.0 * k / copies)) for k in range(copies)],
            m3d.OpType.Add)
    if section.status() != m3d.Error.NoError:
        raise GeometryError(f"the union failed: manifold3d status {section.status().name}")
    if section.is_empty():
        raise GeometryError("the union is empty: the figure draws nothing solid")
    return drop_slivers(section)


# Components this small relative to the whole are numerical residue, not material.
SLIVER_VOLUME = 1e-9


def drop_slivers(solid: m3d.Manifold) -> m3d.Manifold:
    """Remove zero-volume components (left where coincident faces of parts met)."""
    parts = solid.decompose()
    if len(parts) <= 1:
        return solid
    total = sum(abs(p.volume()) for p in parts)
    keep = [p for p in parts if p.volume() > SLIVER_VOLUME * total]
    if len(keep) == len(parts):
        return solid
    return m3d.Manifold.batch_boolean(keep, m3d.OpType.Add)
