import subprocess
import sys

import numpy as np


def _run(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_a_build_imports_the_tree_without_scipy_spatial_and_keeps_one_class():
    out = _run(
        "import sys\n"
        "import fabricate.cli, fabricate.pipeline\n"
        "from fabricate.kdtree import cKDTree\n"
        "print('scipy.spatial' in sys.modules, 'scipy.linalg' in sys.modules)\n"
        "import scipy.spatial\n"
        "print(scipy.spatial.cKDTree is cKDTree)\n")
    assert out.split() == ["False", "False", "True"]


def test_where_scipy_spatial_is_imported_first_it_is_the_public_class():
    out = _run(
        "import scipy.spatial\n"
        "from fabricate.kdtree import cKDTree\n"
        "print(cKDTree is scipy.spatial.cKDTree)\n")
    assert out == "True"


def test_the_tree_answers_as_a_brute_force_search_does():
    from fabricate.kdtree import cKDTree

    pts = np.random.default_rng(3).random((300, 3))
    pairs = cKDTree(pts).query_pairs(0.1, output_type="ndarray")
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    i, j = np.nonzero(np.triu(d <= 0.1, k=1))
    assert sorted(map(tuple, pairs.tolist())) == sorted(zip(i.tolist(), j.tolist()))


def test_where_scipy_keeps_the_module_elsewhere_it_is_the_public_import():
    out = _run(
        "import sys, importlib.machinery\n"
        "importlib.machinery.EXTENSION_SUFFIXES[:] = ['.not-there']\n"
        "from fabricate.kdtree import cKDTree\n"
        "print('scipy.spatial' in sys.modules, cKDTree.__module__)\n")
    assert out.split() == ["True", "scipy.spatial._ckdtree"]


def test_fabricate_imports_neither_f2py_nor_numpy_testing_and_leaves_numpy_as_it_was():
    out = _run(
        "import sys\n"
        "import fabricate.cli, fabricate.pipeline\n"
        "import numpy as np\n"
        "print('numpy.f2py' in sys.modules, 'numpy.testing' in sys.modules,\n"
        "      'f2py' in vars(np), 'testing' in vars(np))\n"
        "import scipy._lib.array_api_compat.numpy as xp\n"
        "np.testing.assert_equal(1, 1)\n"
        "print(xp.testing.assert_allclose is np.testing.assert_allclose,\n"
        "      np.testing is sys.modules['numpy.testing'], callable(xp.f2py.run_main))\n")
    assert out.split() == ["False"] * 4 + ["True"] * 3


def test_where_numpy_testing_came_first_scipy_has_the_module_itself():
    out = _run(
        "import numpy.testing\n"
        "import fabricate.kdtree\n"
        "import scipy._lib.array_api_compat.numpy as xp\n"
        "print(xp.testing is numpy.testing)\n")
    assert out == "True"
