"""One closed volume per colour, for multi-material printers (Prusa MMU, Bambu AMS).

Each colour's region is computed with manifold3d booleans from the capsules of
that colour, so the regions are disjoint and together exactly the solid: region
k is (capsules of colour k, minus those of the colours before it) ∩ the solid;
whatever the capsules do not cover (a plinth) joins the first colour.
"""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d as m3d
import numpy as np

from . import finish


# What the solid holds beyond the colours' regions is kept where it is thicker than this
# on average (volume / area, mm): a plinth is millimetres, a film of rounding nanometres.
REST_FILM = 1e-3


def regions(parts: Sequence[m3d.Manifold], part_keys: np.ndarray, mode: str, copies: int,
            solid: m3d.Manifold, ops: list[tuple],
            limit: int) -> tuple[list[tuple[int, m3d.Manifold]], int]:
    """Split ``solid`` (the exact, unsimplified model) into per-colour regions; at most
    ``limit`` of them.

    ``parts`` are the section-0 capsules and plates (as unioned), ``part_keys`` their
    colour keys; ``ops`` the finishing operations that made ``solid`` from their union
    (finish.replay does the same to each colour, so shared surfaces coincide exactly).
    Returns [(key, region)] in key order and how many colours were merged into the
    last one to respect ``limit``.
    """
    def everywhere(m: m3d.Manifold, turn: float | None = None) -> m3d.Manifold:
        if turn is not None:
            m = m.rotate((0.0, 0.0, turn))
        elif copies > 1:
            m = m3d.Manifold.batch_boolean(
                [m.rotate((0.0, 0.0, 360.0 * k / copies)) for k in range(copies)], m3d.OpType.Add)
        return finish.replay(m, ops)

    covers: list[tuple[int, m3d.Manifold]] = []
    if mode == "section":
        whole = m3d.Manifold.batch_boolean(list(parts), m3d.OpType.Add)
        covers = [(k, everywhere(whole, 360.0 * k / copies)) for k in range(copies)]
    else:
        for key in np.unique(part_keys):
            members = [p for p, k in zip(parts, part_keys) if k == key]
            covers.append((int(key), everywhere(m3d.Manifold.batch_boolean(members, m3d.OpType.Add))))
    merged = 0
    if len(covers) > limit:
        merged = len(covers) - limit
        tail = m3d.Manifold.batch_boolean([c for _, c in covers[limit - 1:]], m3d.OpType.Add)
        covers = covers[:limit - 1] + [(covers[limit - 1][0], tail)]
    out: list[tuple[int, m3d.Manifold]] = []
    taken = m3d.Manifold()
    for key, cover in covers:
        out.append((key, cover - taken))
        taken = taken + cover
    # the plinth, if any, less the films where the solid's own union and the colours'
    # differ by rounding (thinner than REST_FILM: added to the first colour, the seed
    # tree's thousands of them left it with 29,594 non-manifold edges)
    rest = [p for p in (solid - taken).decompose()
            if p.volume() > REST_FILM * p.surface_area()]
    if rest:
        out[0] = (out[0][0], m3d.Manifold.batch_boolean([out[0][1]] + rest, m3d.OpType.Add))
    return [(k, r) for k, r in out if not r.is_empty()], merged
