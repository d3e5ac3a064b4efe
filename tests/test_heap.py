import ctypes
import subprocess
import sys

import numpy as np
import pytest

from fabricate import heap


GLIBC = sys.platform.startswith("linux") and heap._glibc("mallopt", ctypes.c_int,
                                                         ctypes.c_int) is not None


def in_fresh_process(setting: str | None, body: str) -> subprocess.CompletedProcess:
    """Run ``body`` in a fresh Python (its heap its own), numpy imported and
    ``heap.<setting>()`` called first where given."""
    code = ("import numpy as np\nfrom fabricate import heap\n"
            + (f"heap.{setting}()\n" if setting else "") + body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2 ** 20


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc_trim")
def test_release_hands_freed_heap_pages_back():
    # 64 KB blocks live in the heap (below glibc's mmap threshold); freeing every
    # other one leaves 128 MB of holes the heap keeps
    blocks = [np.ones(8192) for _ in range(4000)]
    del blocks[::2]
    before = rss_mb()
    heap.release()
    assert before - rss_mb() > 64
    assert all(b.sum() == 8192.0 for b in blocks)  # what is still held is untouched


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt")
@pytest.mark.parametrize("kept", [False, True])
def test_freed_arrays_are_reused_without_faulting_their_pages_in_again(kept):
    # a 16 MB array freed, then another of its size filled: glibc hands the first
    # back to the system (it was mapped on its own) and faults the second's pages in
    # anew (4096, or 512 where the kernel maps 2 MB pages), unless the freed memory
    # is kept; counted in a fresh process, whose heap is its own
    run = in_fresh_process("keep_freed" if kept else None, (
        "import resource\n"
        "a = np.ones(2 << 20)\n"
        "del a\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "b = np.ones(2 << 20)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n"))
    faults = int(run.stdout)
    assert faults < 50 if kept else faults > 400


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc_stats")
@pytest.mark.parametrize("shared", [False, True])
def test_threads_share_two_arenas(shared):
    # eight threads allocating at once (each holds its blocks until all have theirs,
    # so none hands its arena on by exiting): glibc gives them arenas of their own
    # unless limited; malloc_stats (glibc's own count, on stderr) names each arena
    run = in_fresh_process("share_arenas" if shared else None, (
        "import ctypes, ctypes.util, threading\n"
        "all_in = threading.Barrier(8)\n"
        "def work():\n"
        "    blocks = [np.ones(4096) for _ in range(200)]\n"
        "    all_in.wait()\n"
        "ts = [threading.Thread(target=work) for _ in range(8)]\n"
        "[t.start() for t in ts]\n"
        "[t.join() for t in ts]\n"
        "ctypes.CDLL(ctypes.util.find_library('c')).malloc_stats()\n"))
    arenas = run.stderr.count("Arena ")
    assert arenas <= 2 if shared else arenas > 2
