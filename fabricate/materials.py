"""One closed volume per colour, for multi-material printers (Prusa MMU, Bambu AMS).

Each colour holds the solid's part within its territory: the parts of that colour,
each grown by the colour's margin (the first colour's the widest), less the
territories of the colours before it. The first colour holds the rest (a plinth).
So the regions are disjoint and together exactly the solid.

The margins are why the regions come out closed. Cut with the parts themselves (as
before), a child and its parent of another colour met in two equal balls about their
joint, and a region's surface ran along another's and along the solid's: the
booleans left slivers that folded when rounded to the grid (7 of the 13 samples
failed, with 2 to 32 non-manifold edges). A grown part's surface lies outside its
part, and where two colours meet at a joint their balls are nested, not equal: by
more than a facet's depth (the chord error), as two polygonal balls turned unlike
each other are nested only then. So every surface that bounds a region inside the
solid cuts the others.
"""

from __future__ import annotations

import manifold3d as m3d
import numpy as np

from . import finish
from .solids import Recipe

# The step between colours' margins, in chord errors (the deepest a facet lies inside
# its round capsule), tried in turn while a region does not come out closed (pipeline).
# Measured with bambu-x1c (0.05 mm) on the 13 samples: at 1.2 every region of 12 came out
# closed, the bush's first colour with a non-manifold edge (closed at 1.5 and 2.0); at
# 0.4 two samples failed, at 0.04 four (steps below a facet's depth nest nothing).
MARGIN_STEPS = (1.2, 2.0)


def groups(part_keys: np.ndarray, mode: str, copies: int,
           limit: int) -> tuple[list[list[int]], int]:
    """The colours' keys in key order, at most ``limit`` groups of them (those past
    the limit go with the last one allowed), and how many were so merged.
    ``part_keys``: the parts' colour keys (mode ``section``: each copy its own)."""
    keys = list(range(copies)) if mode == "section" else \
        [int(k) for k in np.unique(part_keys)]
    merged = max(0, len(keys) - limit)
    if not merged:
        return [[k] for k in keys], 0
    return [[k] for k in keys[:limit - 1]] + [keys[limit - 1:]], merged


def regions(recipe: Recipe, part_keys: np.ndarray, mode: str, colours: list[list[int]],
            copies: int, solid: m3d.Manifold, ops: list[tuple],
            step: float) -> list[tuple[int, m3d.Manifold]]:
    """Split ``solid`` into a region for each of two or more ``colours`` (:func:`groups`).

    ``recipe`` makes the section's parts (capsules and plates, as unioned),
    ``part_keys`` their colour keys; ``ops`` the finishing operations that made
    ``solid`` from their union, whose motion (finish.motion) brings the territories
    where the solid went. The i-th of k colours grows by ``step`` (k - i) mm.
    Returns [(key, region)] in key order, each named after its group's first key.
    """
    moved = np.column_stack(finish.motion(ops))  # (3, 4): R, then t

    def add(ms: list[m3d.Manifold]) -> m3d.Manifold:
        return m3d.Manifold.batch_boolean(ms, m3d.OpType.Add)

    def turned(m: m3d.Manifold, sections: list[int]) -> m3d.Manifold:
        return add([m.rotate((0.0, 0.0, 360.0 * s / copies)) for s in sections])

    def territory(i: int, group: list[int]) -> m3d.Manifold:
        grow = step * (len(colours) - i)
        if mode == "section":
            made = turned(add(recipe.parts(grow)), group)
        else:
            which = np.flatnonzero(np.isin(part_keys, group))
            made = turned(add(recipe.parts(grow, which)), list(range(copies)))
        return made.transform(moved)

    first = territory(0, colours[0])
    taken, later = first, None
    out: list[tuple[int, m3d.Manifold]] = []
    for i, group in enumerate(colours[1:], start=1):
        mine = territory(i, group)
        out.append((group[0], solid ^ (mine - taken)))
        taken = taken + mine
        later = mine if later is None else later + mine
    # the later territories less the first, not all of them less the first: the first
    # is part of that union's surface, and cut from it left faces that cross (a flat
    # plant on a plinth: 72; its first colour came out not closed)
    out.insert(0, (colours[0][0], solid - (later - first)))
    return [(k, r) for k, r in out if not r.is_empty()]
