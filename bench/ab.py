"""Interleaved timing of one build at several revisions of fabricate: the A/B of a change.

Not part of the test suite. Run:

    python3 bench/ab.py SPEC REV [REV ...] [--rounds 6] [--printer prusa-mk4] [-n N]

Each REV is a git revision, exported (``git archive``: fabricate/ and profiles/) into a
temporary folder and byte-compiled, or a folder that holds a fabricate/ package (a
working tree). Every round builds SPEC once at each revision, each a fresh
``fabricate build`` process with that revision first on PYTHONPATH, the order turned
round every other round, so the host's drift falls on all of them alike. Prints each
run's wall time and peak memory (VmHWM, read by bench/peak.py), then each
revision's mean, median and range, and each one's difference from the first
revision's, round by round (the drift of the host cancels out of it). On this
project's machine the same build's time drifts by a third within an hour: a
difference of a few per cent needs six rounds or more, and shows in the pairs
before it shows in the means.
"""

from __future__ import annotations

import argparse
import compileall
import io
import os
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peak import run as peak_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def tree(rev: str, into: Path) -> Path:
    """A folder holding fabricate/ (and profiles/) at ``rev``, byte-compiled."""
    if (Path(rev) / "fabricate").is_dir():
        path = Path(rev).resolve()
    else:
        path = into / re.sub(r"[^\w.-]", "_", rev)
        r = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "fabricate", "profiles"],
                           capture_output=True)
        if r.returncode:
            sys.exit(f"{rev}: neither a git revision nor a folder holding fabricate/ "
                     f"({r.stderr.decode().strip().splitlines()[-1]})")
        data = r.stdout
        with tarfile.open(fileobj=io.BytesIO(data)) as tar:
            tar.extractall(path, filter="data")
    compileall.compile_dir(str(path / "fabricate"), quiet=1)
    return path


def build(path: Path, spec: Path, args: argparse.Namespace, out: Path
          ) -> tuple[float, float | None, str]:
    """(wall seconds, peak MB or None, the error's last line or "") of one build."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = ["-m", "fabricate.cli", "build", str(spec), "-p", args.printer, "-o", str(out)]
    if args.iterations is not None:
        cmd += ["-n", str(args.iterations)]
    r, wall, peak = peak_run(cmd, env=dict(os.environ, PYTHONPATH=str(path)), cwd=out.parent)
    failed = r.stderr.strip().splitlines()[-1] if r.returncode and r.stderr.strip() else ""
    return wall, peak, failed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("revs", nargs="+", help="git revisions, or folders holding fabricate/")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--printer", "-p", default="prusa-mk4")
    ap.add_argument("--iterations", "-n", type=int, default=None)
    args = ap.parse_args()
    spec = args.spec.resolve()
    walls: dict[str, list[float]] = {rev: [] for rev in args.revs}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {rev: tree(rev, Path(tmp)) for rev in args.revs}
        for k in range(args.rounds):
            order = args.revs if k % 2 == 0 else args.revs[::-1]
            line = []
            for rev in order:
                wall, peak, failed = build(paths[rev], spec, args, Path(tmp) / "out")
                if failed:
                    sys.exit(f"{rev}: the build failed: {failed}")
                walls[rev].append(wall)
                line.append(f"{rev} {wall:.3f} s {peak or 0:.0f} MB")
            print(f"round {k + 1}: " + " | ".join(line), flush=True)
    for rev, w in walls.items():
        print(f"{rev}: mean {statistics.mean(w):.3f} s, median {statistics.median(w):.3f} s, "
              f"{min(w):.3f}-{max(w):.3f} s over {len(w)} runs")
    first = args.revs[0]
    for rev in args.revs[1:]:
        print(paired(first, rev, walls[first], walls[rev]))


def paired(a: str, b: str, wa: list[float], wb: list[float]) -> str:
    """``b`` against ``a`` round by round: the two ran one after the other in each
    round, so the host's drift, which moves both, cancels out of their difference."""
    diff = [y - x for x, y in zip(wa, wb)]
    faster = sum(d < 0 for d in diff)
    return (f"{b} - {a}, paired by round: median {statistics.median(diff):+.3f} s, mean "
            f"{statistics.mean(diff):+.3f} s ({statistics.median(diff) / statistics.median(wa):+.1%}"
            f" of {a}'s median), faster in {faster} of {len(diff)} rounds")


if __name__ == "__main__":
    main()
