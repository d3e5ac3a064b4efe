"""scipy's KD-tree, ``cKDTree``, without the rest of ``scipy.spatial``.

Importing ``scipy.spatial`` runs its whole package: qhull, and with it scipy.linalg,
scipy.special, scipy.constants and the rotations, none of which fabricate uses. That was
0.1 s of every build, a fifth of its imports (scipy 1.17; see README, "Where the time
goes"). The tree's own extension module is loaded by itself from where scipy keeps it,
under its own name in ``sys.modules``, so a later ``import scipy.spatial`` (trimesh's, a
test's) finds that module and the same class. Where it is not found, or
``scipy.spatial`` is already imported, it is the public import.

The tree's module imports scipy.sparse, whose array-API layer copies numpy's namespace
by asking numpy for every name it lists, and so would import numpy.f2py and
numpy.testing, which fabricate never uses: 0.1 s of every start (f2py 73 ms, testing
26). While scipy.sparse is imported, those two stand on numpy as modules that import
the real ones when first used (:class:`_Forward`); numpy is then left as it was.
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from . import extension

MODULE = "scipy.spatial._ckdtree"
FORWARDED = ("f2py", "testing")


class _Forward(types.ModuleType):
    """Stands for numpy's submodule of its name: what it lacks is looked up on the
    real module, imported then (by the import system, with its lock)."""

    def __getattr__(self, attr: str):
        return getattr(importlib.import_module(self.__name__), attr)


@contextmanager
def _forwarded(children: tuple[str, ...] = FORWARDED) -> Iterator[None]:
    """numpy's submodules ``children`` that are not imported yet stand on numpy as
    :class:`_Forward` modules while inside; numpy is left as it was after (an
    import of one inside replaces its stand-in, and is kept)."""
    import numpy

    placed = [c for c in children if f"numpy.{c}" not in sys.modules and c not in vars(numpy)]
    for child in placed:
        setattr(numpy, child, _Forward(f"numpy.{child}"))
    try:
        yield
    finally:
        for child in placed:
            if isinstance(vars(numpy).get(child), _Forward):
                delattr(numpy, child)


def _alone() -> type | None:
    """cKDTree from its extension module loaded by itself, or None where it cannot be."""
    if "scipy.spatial" in sys.modules or MODULE in sys.modules:
        return None
    import scipy

    module = extension.load(MODULE, Path(scipy.__file__).parent / "spatial")
    return None if module is None else module.cKDTree


def _load() -> type:
    with _forwarded():
        importlib.import_module("scipy.sparse")  # which the tree's module imports
    tree = _alone()
    if tree is None:
        from scipy.spatial import cKDTree as tree
    return tree


cKDTree = _load()
