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
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    mallopt(_M_ARENA_MAX, arenas)


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        trim = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError, TypeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim
