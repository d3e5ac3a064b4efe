"""How glibc's allocator keeps and shares the memory a build frees.

glibc hands large blocks (above 128 KB, a threshold it raises as such blocks are
freed) straight back to the system, and gives back the top of its heap once more
than 128 KB of it is free: the large arrays a step frees are gone, and the next
step's arrays fault their pages in anew. ``keep_freed`` keeps them for reuse
while a build runs, and ``release`` hands them back once it is done (flower n = 5:
18 ms, 339 -> 161 MB resident). Flower n = 5 took 121-134k page faults and
0.47-0.58 s of system time when each stage handed every free page back (``release``
after every stage, before 339af22), 87-93k with glibc's own thresholds alone, 56-62k
(0.32-0.44 s) with freed memory kept: 0.14-0.16 s less wall time, for 10-30 MB more
at its peak (bench/ab.py, 5 rounds; n = 7, 3 rounds: 8.94 against 9.21 s, 800-813
against 652-706 MB; ABOP 1.24a n = 6: 4.38 against 4.62 s, the same peak). Both
settings are the process's, as glibc's allocator is.

glibc also gives each thread that allocates an arena of its own, up to eight per
core, and what one thread frees stays in its arena for it: the threads of a build
(checks, products, the pieces of a placed whole) each kept their own free memory
(flower n = 5: peaks of 315-356 MB, 290-311 MB with two arenas).

Where the C library is not glibc, none of this does anything.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_ARENA_MAX = -1, -3, -8
# the largest mmap threshold glibc takes on 64-bit systems (HEAP_MAX_SIZE / 2)
MMAP_THRESHOLD = 32 << 20


def release() -> None:
    """Return the heap's free pages to the system, wherever they lie in it."""
    trim = _glibc("malloc_trim", ctypes.c_size_t)
    if trim is not None:
        trim(0)


def keep_freed() -> None:
    """Keep what the build frees for its next arrays (see the module's docstring):
    blocks up to MMAP_THRESHOLD come from the heap, and the heap's free top is kept.
    Not glibc: nothing."""
    mallopt = _glibc("mallopt", ctypes.c_int, ctypes.c_int)
    if mallopt is not None:
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
        mallopt(_M_TRIM_THRESHOLD, 1 << 30)


def share_arenas(arenas: int = 2) -> None:
    """Let the threads allocate from ``arenas`` arenas at most (see the module's
    docstring); called before a build starts its threads, as glibc fixes its limit
    once it has more than eight arenas. Not glibc: nothing."""
    mallopt = _glibc("mallopt", ctypes.c_int, ctypes.c_int)
    if mallopt is not None:
        mallopt(_M_ARENA_MAX, arenas)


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
