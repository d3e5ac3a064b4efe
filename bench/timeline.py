"""Where one build's time goes: its steps on each thread, and how busy the cores are.

Not part of the test suite. Run:

    python3 bench/timeline.py SPEC [-n N] [-p prusa-mk4] [--fit] [--wrap module.function ...]

Builds SPEC in this process (``pipeline.build``, the files written to a temporary
folder) with the functions named below timed at every call: the thread it ran on,
its start and end (seconds since the script started) and that thread's CPU time in
it (a step that waits for other threads, or for manifold3d's and TBB's own ones,
shows less CPU than wall time). Then the whole process's busy cores in every 0.1 s,
read from /proc by a sampler process: below 2 on this project's 2-core machine, a
core had nothing to do. The import of fabricate is timed first.

It times the fabricate that Python imports, named on the first line of the output:
to time another tree (a folder holding fabricate/, as bench/ab.py takes), put it
first on the path, ``PYTHONPATH=FOLDER python3 bench/timeline.py SPEC``.
"""

from __future__ import annotations

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

import fabricate  # noqa: E402
from fabricate import pipeline, profiles, spec as specs  # noqa: E402

IMPORTED = time.perf_counter() - T0

# module.function, timed at every call
STEPS = [
    "turtle.interpret", "reduce.reduce", "instances.find", "solids.capsules", "union.section",
    "union.shared", "union.around", "union.core", "pipeline._section_trim",
    "mesh.collapse_slivers", "mesh.from_pieces", "mesh.from_manifold", "mesh.flat_bed",
    "mesh.collapse_short", "finish.islands", "finish.apply_base", "pipeline._mend",
    "checks.measure", "checks.topology", "symmetry.covered", "checks._crossing_among",
    "checks.enclosed_volume", "mesh.collapse_near", "colors.triangle_keys", "pipeline._threemf",
    "preview.picture", "preview.thumbnail", "preview.png", "analysis.underside",
    "export.stage",
]

calls: list[tuple[str, str, float, float, float, str]] = []


def size_of(args: tuple) -> str:
    """A word on the first two arguments' sizes: a mesh's faces, an index array's length."""
    words = []
    for a in args[:2]:
        if hasattr(a, "faces"):
            words.append(f"{len(a.faces):,} faces")
        elif getattr(a, "ndim", None) == 1:
            words.append(f"{len(a):,} of them")
    return ", ".join(words)


def timed(name: str) -> None:
    """Time ``name`` (module.function) wherever fabricate's modules hold it."""
    module, _, function = name.rpartition(".")
    try:
        original = getattr(importlib.import_module(f"fabricate.{module}"), function)
    except (ImportError, AttributeError, ValueError):
        sys.exit(f"--wrap {name}: fabricate has no such module.function")

    @functools.wraps(original)
    def wrapper(*args, **kwargs):
        t, cpu = time.perf_counter(), time.thread_time()
        try:
            return original(*args, **kwargs)
        finally:
            calls.append((threading.current_thread().name, name, t - T0,
                          time.perf_counter() - T0, time.thread_time() - cpu, size_of(args)))

    # also where another module imported it by name (pipeline's from_pieces, ...)
    for mod in [m for n, m in sys.modules.items() if n.startswith("fabricate")]:
        for attr, value in list(vars(mod).items()):
            if value is original:
                setattr(mod, attr, wrapper)


# Run in a process of its own: a thread of the build's would wait for the GIL while
# manifold3d holds it, and miss its samples.
SAMPLER = """
import os, sys, time
pid, tick = int(sys.argv[1]), os.sysconf("SC_CLK_TCK")
while True:
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        break
    print(time.time(), (int(fields[11]) + int(fields[12])) / tick, flush=True)
    time.sleep(0.1)
"""


def busy(lines: str, epoch: float) -> str:
    """The sampler's output as "seconds since start:busy cores" per 0.1 s."""
    samples = [(float(t) - epoch, float(c)) for t, c in (ln.split() for ln in lines.splitlines())]
    return " ".join(f"{ta:.1f}:{(cb - ca) / (tb - ta):.1f}"
                    for (ta, ca), (tb, cb) in zip(samples, samples[1:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("--iterations", "-n", type=int, default=None)
    ap.add_argument("--printer", "-p", default="prusa-mk4")
    ap.add_argument("--fit", action="store_true", help="as `fabricate build --fit`")
    ap.add_argument("--wrap", nargs="*", default=[], help="more module.function to time")
    args = ap.parse_args()
    for name in STEPS + args.wrap:
        timed(name)
    spec = specs.load(args.spec)
    if args.iterations is not None:
        spec = spec.with_iterations(args.iterations)
    epoch = time.time() - (time.perf_counter() - T0)  # the wall clock at T0
    sampler = subprocess.Popen([sys.executable, "-c", SAMPLER, str(os.getpid())],
                               stdout=subprocess.PIPE, text=True)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter() - T0
        built = pipeline.build(spec, profiles.load(args.printer), Path(out), fit=args.fit)
        end = time.perf_counter() - T0
    sampler.terminate()
    lines = sampler.communicate()[0]
    print(f"fabricate from {Path(fabricate.__file__).parent.parent}")
    print(f"import {IMPORTED:.3f} s; build {start:.3f} -> {end:.3f} s "
          f"({built.report['triangles']:,} triangles)")
    print(f"{'thread':14s} {'start':>7s} {'end':>7s} {'wall':>6s} {'cpu':>6s}  step")
    for thread, name, a, b, cpu, what in sorted(calls, key=lambda c: c[2]):
        print(f"{thread[:14]:14s} {a:7.3f} {b:7.3f} {b - a:6.3f} {cpu:6.3f}  {name} {what}")
    print("busy cores per 0.1 s (seconds since start:cores):")
    print(busy(lines, epoch))


if __name__ == "__main__":
    main()
