"""pymeshlab's core with the one plugin the checks use, not all 58 of its plugins.

``import pymeshlab`` loads every filter plugin it ships (58 shared libraries, from
ambient occlusion to Poisson reconstruction): 0.12 s of every build's start, half of
pymeshlab's import (pymeshlab 2025.7, this project's machine), for the one filter
fabricate applies, the self-intersection selection in ``libfilter_select``. Here the
core extension module is loaded by itself under its own name, ``pymeshlab.pmeshlab``,
with that one plugin. A later ``import pymeshlab`` (a user's, a test's) runs the
package as usual and finds this module; its call to load the default plugins then
loads every plugin file but the ones loaded here (loading one twice is an error that
left the package with 24 of its 281 filters), so it has every filter and the same
classes. Where the layout is not the one known here, or the package is already
imported, it is the public import.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

from . import extension

MODULE = "pymeshlab.pmeshlab"
# the plugin holding compute_selection_by_self_intersections_per_face
PLUGINS = ("libfilter_select.so",)


def _alone(plugins: tuple[str, ...] = PLUGINS) -> types.ModuleType | None:
    """The core module with ``plugins`` loaded, or None where it cannot be loaded so."""
    if "pymeshlab" in sys.modules or MODULE in sys.modules or sys.platform != "linux":
        return None
    found = importlib.util.find_spec("pymeshlab")
    if found is None or not found.submodule_search_locations:
        return None
    folder = Path(found.submodule_search_locations[0])
    folder_of_plugins = folder / "lib" / "plugins"
    if not all((folder_of_plugins / p).is_file() for p in plugins):
        return None
    module = extension.load(MODULE, folder)
    if module is None:
        return None
    try:
        for plugin in plugins:
            module.load_plugin(str(folder_of_plugins / plugin))
    except Exception:  # the package's own loading of every plugin, as it would have
        return None

    def load_default_plugins() -> None:
        """Every plugin the package ships but those loaded already."""
        for file in sorted(folder_of_plugins.iterdir()):
            if file.suffix == ".so" and file.name not in plugins:
                module.load_plugin(str(file))

    module.load_default_plugins = load_default_plugins
    return module


def _load() -> types.ModuleType:
    core = _alone()
    if core is None:
        import pymeshlab as core
    return core


core = _load()
Mesh = core.Mesh
MeshSet = core.MeshSet
