"""Work spread over two threads: numpy's and scipy's large steps (sorts, KD-tree
queries) let go of the GIL, so two of them run on two cores."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any


def two_at_a_time(work: Callable[[Any], Any], items: Sequence) -> list:
    """[work(item) for item in items], two at a time where there are several."""
    if len(items) < 2:
        return [work(item) for item in items]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(work, items))
