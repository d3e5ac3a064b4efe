"""scipy's KD-tree, ``cKDTree``, without the rest of ``scipy.spatial``.

Importing ``scipy.spatial`` runs its whole package: qhull, and with it scipy.linalg,
scipy.special, scipy.constants and the rotations, none of which fabricate uses. That was
0.1 s of every build, a fifth of its imports (scipy 1.17; see README, "Where the time
goes"). The tree's own extension module is loaded by itself from where scipy keeps it,
under its own name in ``sys.modules``, so a later ``import scipy.spatial`` (trimesh's, a
test's) finds that module and the same class. Where it is not found, or
``scipy.spatial`` is already imported, it is the public import.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

MODULE = "scipy.spatial._ckdtree"


def _alone() -> type | None:
    """cKDTree from its extension module loaded by itself, or None where it cannot be."""
    if "scipy.spatial" in sys.modules or MODULE in sys.modules:
        return None
    import scipy

    folder = Path(scipy.__file__).parent / "spatial"
    found = [folder / f"_ckdtree{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
    path = next((p for p in found if p.is_file()), None)
    if path is None:
        return None
    loader = importlib.machinery.ExtensionFileLoader(MODULE, str(path))
    spec = importlib.util.spec_from_file_location(MODULE, path, loader=loader)
    try:
        module = importlib.util.module_from_spec(spec)
        sys.modules[MODULE] = module
        loader.exec_module(module)
        return module.cKDTree
    except Exception:  # whatever went wrong, the public import decides
        sys.modules.pop(MODULE, None)
        return None


def _load() -> type:
    tree = _alone()
    if tree is None:
        from scipy.spatial import cKDTree as tree
    return tree


cKDTree = _load()
