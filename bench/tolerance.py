"""The paper's flower at n = 4..7 built to several tolerances: cost against printable detail.

Not part of the test suite. Run:

    python3 bench/tolerance.py [--max-n 7] [--tolerances 0.05,0.1,0.2]

Each build is a fresh `fabricate build --tolerance T` process (prusa-mk4, whose own
tolerance is 0.05 mm); wall time and peak memory (VmHWM) are that process's.
Writes a Markdown table to bench/results/tolerance.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import SPEC  # noqa: E402
from peak import run as peak_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--min-n", type=int, default=4)
    ap.add_argument("--max-n", type=int, default=7)
    ap.add_argument("--tolerances", default="0.05,0.1,0.2")
    args = ap.parse_args()
    lines = ["| tolerance mm | n | segments | capsules | absorbed | triangles | wall s | peak MB |",
             "|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "flower.toml"
        for tol in args.tolerances.split(","):
            for n in range(args.min_n, args.max_n + 1):
                spec.write_text(SPEC.format(n=n))
                out = tmp / f"o{tol}-{n}"
                r, wall, peak = peak_run(["-m", "fabricate.cli", "build", str(spec), "-p",
                                          "prusa-mk4", "-o", str(out), "--tolerance", tol])
                if r.returncode != 0:
                    lines.append(f"| {tol} | {n} | failed: {r.stderr.strip()[-100:]} |")
                    continue
                rep = json.loads((out / "flower.report.json").read_text())
                row = (f"| {tol} | {n} | {rep['segments']:,} | {rep['capsules']:,} "
                       f"| {rep['reduction']['absorbed']:,} | {rep['triangles']:,} "
                       f"| {wall:.1f} | {peak:.0f} |")
                lines.append(row)
                print(row, flush=True)
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "tolerance.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
