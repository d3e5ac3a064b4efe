"""Freed memory handed back to the system between the steps of a build.

glibc's allocator keeps in its heap what numpy and manifold3d free, for reuse, and
hands back only the top of it: after a step that made and freed large arrays the
process stays as large as at that step's peak, and the next step's arrays are
added on top of what the heap kept (flower n = 5: the whole build's peak 470-500
MB, of which over 100 MB were kept free pages). ``malloc_trim`` returns the free
pages wherever they lie in the heap. Where the C library has no ``malloc_trim``
(not glibc) this does nothing.

glibc also gives each thread that allocates an arena of its own, up to eight per
core, and what one thread frees stays in its arena for it: the threads of a build
(checks, products, the pieces of a placed whole) each kept their own free memory
(flower n = 5: peaks of 315-356 MB, 290-311 MB with two arenas).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


def release() -> None:
    """Return the heap's free pages to the system (a few milliseconds)."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


# glibc's mallopt parameter for the number of arenas (malloc.h)
_M_ARENA_MAX = -8


def share_arenas(arenas: int = 2) -> None:
    """Let the threads allocate from ``arenas`` arenas at most (see the module's
    docstring); called before a build starts its threads, as glibc fixes its limit
    once it has more than eight arenas. Not glibc: nothing."""
    mallopt = _glibc("mallopt", ctypes.c_int, ctypes.c_int)
    if mallopt is not None:
        mallopt(_M_ARENA_MAX, arenas)


def _malloc_trim():
    return _glibc("malloc_trim", ctypes.c_size_t)


@functools.lru_cache(maxsize=None)
def _glibc(name: str, *argtypes):
    """The C library's function ``name``, taking ``argtypes`` and returning an int,
    looked up once; None where the library has none (not glibc)."""
    try:
        function = getattr(ctypes.CDLL(ctypes.util.find_library("c")), name)
    except (OSError, AttributeError, TypeError):
        return None
    function.argtypes = list(argtypes)
    function.restype = ctypes.c_int
    return function
