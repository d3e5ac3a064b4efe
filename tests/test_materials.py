"""Per-colour regions: disjoint, closed, and together the solid (plinth included)."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np

from fabricate import materials


def test_the_plinth_joins_the_first_colour_and_films_of_rounding_do_not():
    # two colours of boxes on a plinth; the solid is their union made another way,
    # with a film 1e-6 mm thick on one face (as two unions of the same parts differ)
    a = m3d.Manifold.cube((10, 10, 10)).translate((0, 0, 2))
    b = m3d.Manifold.cube((10, 10, 10)).translate((10, 0, 2))
    plinth = m3d.Manifold.cube((30, 20, 2)).translate((-5, -5, 0))
    film = m3d.Manifold.cube((10, 10, 1e-6)).translate((0, 0, 12))
    solid = m3d.Manifold.batch_boolean([plinth, b, a, film], m3d.OpType.Add)
    out, merged = materials.regions([a, b], np.array([0, 1]), "depth", 1, solid, [], 4)
    assert merged == 0 and [k for k, _ in out] == [0, 1]
    first, second = out[0][1], out[1][1]
    assert len(first.decompose()) == 1 and len(second.decompose()) == 1
    # the plinth is in the first colour, the film in none
    assert np.isclose(first.volume(), 1000 + 30 * 20 * 2, rtol=1e-9)
    assert np.isclose(second.volume(), 1000, rtol=1e-9)
    assert (first ^ second).volume() < 1e-9  # disjoint
