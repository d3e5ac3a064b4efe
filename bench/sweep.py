"""Random 3D plants built one by one: what fails, and what is slow.

Not part of the test suite. Run:

    python3 bench/sweep.py [--seed 20261226] [--count 150] [-p prusa-mk4] [--cap 180]
                           [--keep DIR] [-- EXTRA BUILD OPTIONS]

Writes ``--count`` specs drawn from ``--seed`` (bracketed ABOP-like rules over
F, A, turns, pitches, rolls, ``!`` and ``'``; 2 to 5 iterations; 1 to 6 copies;
tropism in some; sizes 0 to 150 mm; every base) and builds each with
``fabricate build SPEC -p PRINTER --fit`` in a fresh process, at most ``--cap``
seconds each. Prints one line per plant (name, exit code or "timeout", seconds,
triangles, the last line the build wrote to stderr), then the counts of each
outcome. The specs and outputs go to a temporary folder, or ``--keep``.
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peak import run_group  # noqa: E402


def branch(rng: random.Random, depth: int) -> str:
    out = ""
    for _ in range(rng.randint(1, 4)):
        r = rng.random()
        if depth < 2 and r < 0.35:
            turn = rng.choice(["+", "-", "&", "^", "&+", "^-", "/&", "\\^", ""])
            out += "[" + turn + branch(rng, depth + 1) + "]"
        elif r < 0.6:
            out += rng.choice(["F", "F", "A", "FA"])
        elif r < 0.85:
            out += rng.choice(["+", "-", "&", "^", "/", "\\", "/(137.5)", "!", "$"])
        else:
            out += rng.choice(["F", "'", "!F"])
    return out


def plant(rng: random.Random) -> str:
    """One spec's TOML text."""
    rule = "A -> " + (branch(rng, 0) or "F")
    if "A" not in rule[4:]:
        rule += "A"
    rules = [rule]
    if rng.random() < 0.5:
        rules.append("F -> " + rng.choice(["FF", "F", "F[+F]", "F[&F]F", "F/F"]))
    n, angle = rng.randint(2, 5), rng.choice([18, 22.5, 25, 30, 35, 45, 60, 72, 90])
    copies = rng.choice([1, 1, 1, 2, 3, 4, 5, 6])
    size, base = rng.choice([0, 60, 100, 150]), rng.choice(["auto", "auto", "flat", "plinth",
                                                            "none"])
    lines = ["[lsystem]", 'axiom = "FA"', f"iterations = {n}", f"angle = {angle}",
             "rules = [" + ", ".join('"' + r.replace("\\", "\\\\") + '"' for r in rules) + "]",
             "[turtle]", f"step = {rng.choice([2, 5, 10, 20])}",
             f"step_scale = {rng.choice([1.0, 1.0, 0.8, 0.6, 0.5])}",
             f"radius = {rng.choice([0.3, 0.5, 1.0, 2.0])}",
             f"width_scale = {rng.choice([0.6, 0.7, 0.8, 1.0])}"]
    if rng.random() < 0.3:
        lines += [f"tropism = [0, 0, {rng.choice([-1, 1])}]",
                  f"elasticity = {rng.choice([0.05, 0.1, 0.2])}"]
    lines += ["[symmetry]", f"copies = {copies}", "[print]", f"size = {size}",
              f'base = "{base}"']
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=20261226)
    ap.add_argument("--count", type=int, default=150)
    ap.add_argument("--printer", "-p", default="prusa-mk4")
    ap.add_argument("--cap", type=float, default=180.0, help="seconds per build at most")
    ap.add_argument("--keep", type=Path, default=None, help="folder for specs and outputs")
    ap.add_argument("extra", nargs="*", help="more build options, after --")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        outcomes: collections.Counter = collections.Counter()
        for k in range(args.count):
            name = f"p{k:03d}"
            spec = root / f"{name}.toml"
            spec.write_text(plant(rng))
            out = root / name
            start = time.perf_counter()
            run = run_group([sys.executable, "-m", "fabricate.cli", "build", str(spec),
                             "-p", args.printer, "-o", str(out), "--fit", *args.extra],
                            args.cap)
            code, said = ("timeout", "") if run is None else (
                str(run.returncode), (run.stderr.strip().splitlines() or [""])[-1])
            seconds = time.perf_counter() - start
            triangles = ""
            if code == "0":
                triangles = json.loads((out / f"{name}.report.json").read_text())["triangles"]
            outcomes[code] += 1
            print(f"{name} {code} {seconds:.1f} {triangles} {said[:300] if code != '0' else ''}",
                  flush=True)
        print(" ".join(f"{code}: {n}" for code, n in sorted(outcomes.items())))


if __name__ == "__main__":
    main()
