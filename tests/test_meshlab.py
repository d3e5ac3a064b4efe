import subprocess
import sys

import numpy as np


def _run(code: str) -> tuple[str, str]:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip(), r.stderr.strip()


def test_a_build_loads_one_plugin_and_a_later_import_has_every_filter_silently():
    fresh, _ = _run("import pymeshlab\n"
                    "print(pymeshlab.plugin_number(), sorted(pymeshlab.filter_list()))\n")
    out, err = _run(
        "import sys\n"
        "import fabricate.cli, fabricate.pipeline\n"
        "from fabricate import meshlab\n"
        "print('pymeshlab' in sys.modules, meshlab.core.plugin_number())\n"
        "import pymeshlab\n"
        "print(pymeshlab.plugin_number(), sorted(pymeshlab.filter_list()))\n"
        "print(pymeshlab.MeshSet is meshlab.MeshSet)\n")
    first, later, same = out.split("\n")
    assert first == "False 1"
    assert later == fresh  # and no warning of a plugin loaded twice
    assert same == "True"
    assert err == ""


def test_where_pymeshlab_is_imported_first_it_is_the_package():
    out, _ = _run("import pymeshlab\n"
                  "from fabricate import meshlab\n"
                  "print(meshlab.core is pymeshlab, meshlab.core.plugin_number() > 1)\n")
    assert out == "True True"


def test_where_the_core_is_not_where_it_is_looked_for_it_is_the_package():
    out, _ = _run("import sys, importlib.machinery\n"
                  "importlib.machinery.EXTENSION_SUFFIXES[:] = ['.not-there']\n"
                  "from fabricate import meshlab\n"
                  "print(meshlab.core.__name__, 'pymeshlab' in sys.modules)\n")
    assert out == "pymeshlab True"


def test_the_one_plugin_finds_two_triangles_that_cross_and_not_two_apart():
    from fabricate import meshlab

    v = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0],  # flat
                  [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 0.5, 0],  # through it
                  [5, 5, 5], [6, 5, 5], [5, 6, 5]], dtype=np.float64)  # far off
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]], dtype=np.int32)
    ms = meshlab.MeshSet()
    ms.add_mesh(meshlab.Mesh(vertex_matrix=v, face_matrix=f))
    ms.apply_filter("compute_selection_by_self_intersections_per_face")
    assert ms.current_mesh().face_selection_array().tolist() == [True, True, False]
