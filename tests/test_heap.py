import sys

import numpy as np
import pytest

from fabricate import heap


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2 ** 20


@pytest.mark.skipif(not sys.platform.startswith("linux") or heap._malloc_trim() is None,
                    reason="glibc's malloc_trim")
def test_release_hands_freed_heap_pages_back():
    # 64 KB blocks live in the heap (below glibc's mmap threshold); freeing every
    # other one leaves 128 MB of holes the heap keeps
    blocks = [np.ones(8192) for _ in range(4000)]
    del blocks[::2]
    before = rss_mb()
    heap.release()
    assert before - rss_mb() > 64
    assert all(b.sum() == 8192.0 for b in blocks)  # what is still held is untouched
