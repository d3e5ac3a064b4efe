"""Union of all capsules into one solid: one batched manifold3d boolean per stage.

With radial symmetry only the first section is unioned; its N rotated copies
are then unioned in a second batched call. That is exactly symmetric (a
polygonal capsule is not rotation-invariant, so separately built sections
would differ) and costs one section's union plus the seams.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import manifold3d as m3d

from .errors import GeometryError
from .instances import Item, Shared


def solidify(parts: Sequence[m3d.Manifold], copies: int = 1) -> m3d.Manifold:
    """Union ``parts`` (one section), then its ``copies`` rotations about +z by 360°/copies.

    Raises
    ------
    GeometryError
        manifold3d reports a status other than NoError, or the union is empty.
    """
    return around(section(parts), copies)


def section(parts: Sequence[m3d.Manifold]) -> m3d.Manifold:
    """One batched union of the parts of one section (see :func:`solidify`)."""
    for i, p in enumerate(parts):
        if p.status() != m3d.Error.NoError:
            raise GeometryError(f"capsule {i} is invalid: manifold3d status {p.status().name}")
    return m3d.Manifold.batch_boolean(list(parts), m3d.OpType.Add)


def shared(plan: Shared, parts: Mapping[int, m3d.Manifold],
           extra: Sequence[m3d.Manifold] = ()) -> m3d.Manifold:
    """One section from ``plan`` (:func:`instances.find`): each shared solid unioned
    once, then placed as rigid copies; ``parts`` maps kept capsules to their solids
    (every one in ``plan.build``), ``extra`` joins the section's own union."""
    for i, p in parts.items():
        if p.status() != m3d.Error.NoError:
            raise GeometryError(f"capsule {i} is invalid: manifold3d status {p.status().name}")
    done: list[m3d.Manifold] = []

    def solid(item: Item) -> m3d.Manifold:
        if item.group < 0:
            return parts[item.index]
        g = done[item.group]
        return g if item.transform is None else g.transform(item.transform)

    for items in plan.groups:
        done.append(_batch([solid(it) for it in items]))
    return _batch([solid(it) for it in plan.root] + list(extra))


def _batch(parts: list[m3d.Manifold]) -> m3d.Manifold:
    return parts[0] if len(parts) == 1 else m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)


def around(one: m3d.Manifold, copies: int) -> m3d.Manifold:
    """Union ``one`` section with its rotations about +z (see :func:`solidify`)."""
    whole = one
    if copies > 1:
        whole = m3d.Manifold.batch_boolean(
            [one.rotate((0.0, 0.0, 360.0 * k / copies)) for k in range(copies)], m3d.OpType.Add)
    if whole.status() != m3d.Error.NoError:
        raise GeometryError(f"the union failed: manifold3d status {whole.status().name}")
    if whole.is_empty():
        raise GeometryError("the union is empty: the figure draws nothing solid")
    return drop_slivers(whole)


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
