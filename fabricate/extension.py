"""One extension module of an installed package, loaded by itself.

A package's ``__init__`` may do far more than the one module fabricate needs (scipy's
spatial package, pymeshlab's 58 plugins): the module's shared library is then loaded
from the package's folder under its own full name, so a later import of the package
finds it in ``sys.modules`` and uses the same module.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import types
from pathlib import Path


def load(name: str, folder: Path) -> types.ModuleType | None:
    """The extension module ``name`` (dotted, e.g. ``scipy.spatial._ckdtree``) from its
    file in ``folder``, in ``sys.modules``; None where no such file is found or it did
    not load (the caller's public import decides then)."""
    stem = name.rpartition(".")[2]
    found = [folder / f"{stem}{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
    path = next((p for p in found if p.is_file()), None)
    if path is None:
        return None
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    try:
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        loader.exec_module(module)
        return module
    except Exception:  # whatever went wrong, the public import decides
        sys.modules.pop(name, None)
        return None
