"""Which of the libraries' long steps let another Python thread run: the GIL beside them.

Not part of the test suite. Run:

    python3 bench/gil.py

A thread counts in a pure-Python loop for the whole run. Each step is timed on the
main thread, and the counts the other thread made during it are printed as millions a
second, beside those it made during a ``time.sleep`` (the GIL free). A step that holds
the GIL leaves the counter near 0; one that lets go of it, near the sleep's rate (less
where the step's own threads take both cores). The count is read at the step's start
and end, not after the step, as a thread that only runs once the step is over would
look as fast as a free one.
"""

from __future__ import annotations

import threading
import time

import manifold3d as m3d
import numpy as np

COUNT = [0]
STOP = threading.Event()


def _counter() -> None:
    while not STOP.is_set():
        COUNT[0] += 1


def rate(step) -> tuple[float, float]:
    """(millions of counts a second beside ``step()``, its seconds)."""
    c, t = COUNT[0], time.perf_counter()
    step()
    seconds = time.perf_counter() - t
    return (COUNT[0] - c) / seconds / 1e6, seconds


def main() -> None:
    rng = np.random.default_rng(1)
    spheres = [m3d.Manifold.sphere(0.4, 12).translate(tuple(rng.random(3) * 6))
               for _ in range(1500)]
    union = m3d.Manifold.batch_boolean(spheres, m3d.OpType.Add)
    trimmed: list[m3d.Manifold] = []  # made once the union is evaluated (it evaluates it)
    numbers = rng.random(20_000_000)
    thread = threading.Thread(target=_counter)
    thread.start()
    steps = [
        ("time.sleep (the GIL free)", lambda: time.sleep(0.5)),
        ("manifold3d: a union's evaluation (1,500 spheres)", lambda: union.bounding_box()),
        ("manifold3d: a trim", lambda: trimmed.append(
            union.trim_by_plane((0.0, 0.0, 1.0), 3.0).as_original())),
        ("manifold3d: simplify", lambda: trimmed[0].simplify(1e-5)),
        ("manifold3d: to_mesh64", lambda: union.to_mesh64()),
        ("numpy: sort of 20M floats", lambda: np.sort(numbers)),
    ]
    try:
        for name, step in steps:
            r, seconds = rate(step)
            print(f"{name:50s} {seconds:6.3f} s, the other thread at {r:5.2f} M counts/s")
    finally:
        STOP.set()
        thread.join()


if __name__ == "__main__":
    main()
