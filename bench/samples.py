"""Build every sample at its documented iteration count; time it and check the result.

Not part of the test suite (the suite builds them at reduced counts). Run:

    python3 bench/samples.py [--slice] [--only NAME ...]

Each build is a fresh `fabricate build` process; wall time and peak memory
(VmHWM) are that process's; "capsules built" counts the capsules unioned as
solids of their own, the others being placed as copies of shared sub-structures
(instances.py). The STL is then checked by trimesh and, where installed,
PrusaSlicer (`--info`, and slicing with --slice). Writes a Markdown table to
bench/results/samples.md.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peak import run as peak_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def run_build(spec: Path, out: Path, printer: str) -> tuple[int, float, float, str]:
    """Returns (exit code, wall seconds, peak MB, stderr tail)."""
    r, wall, peak = peak_run(["-m", "fabricate.cli", "build", str(spec), "--printer", printer,
                              "--out", str(out)])
    err = r.stderr.strip()
    return (r.returncode, wall, peak if peak is not None else float("nan"),
            err.splitlines()[-1] if err else "")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--printer", default="prusa-mk4")
    ap.add_argument("--slice", action="store_true", help="also slice each STL with PrusaSlicer")
    ap.add_argument("--only", nargs="*", default=None)
    args = ap.parse_args()
    slicer = shutil.which("prusa-slicer")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in sorted((ROOT / "samples").glob("*.toml")):
            if args.only and spec.stem not in args.only:
                continue
            out = Path(tmp) / spec.stem
            code, wall, mb, tail = run_build(spec, out, args.printer)
            row = {"sample": spec.stem, "exit": code, "seconds": wall, "peak_mb": mb}
            if code == 0:
                rep = json.loads(next(out.glob("*.report.json")).read_text())
                stl = next(out.glob("*.stl"))
                tm = trimesh.load(stl)
                row.update(n=rep["iterations"], segments=rep["segments"],
                           capsules=rep["capsules"], triangles=rep["triangles"],
                           attempts=rep["union_attempts"], mended=rep["defects_mended"],
                           built=(rep["shared"] or {}).get("capsules_built", rep["capsules"]),
                           trimesh_ok=bool(tm.is_watertight and tm.is_winding_consistent
                                           and len(tm.split(only_watertight=False)) == 1))
                if slicer:
                    info = subprocess.run([slicer, "--info", str(stl)], capture_output=True,
                                          text=True).stdout
                    m = re.search(r"manifold = (\w+)", info)
                    row["slicer_manifold"] = m.group(1) if m else "?"
                    if args.slice:
                        g = subprocess.run([slicer, "--export-gcode", "-o",
                                            str(out / "x.gcode"), str(stl)],
                                           capture_output=True, text=True)
                        row["sliced"] = g.returncode == 0 and (out / "x.gcode").is_file()
            else:
                row["error"] = tail
            rows.append(row)
            print(json.dumps(row), flush=True)
    lines = ["| sample | n | segments | capsules | capsules built | triangles | union attempts "
             "| defects mended | wall s | peak MB | trimesh closed, 1 body | PrusaSlicer manifold |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["exit"] == 0:
            lines.append(f"| {r['sample']} | {r['n']} | {r['segments']:,} | {r['capsules']:,} | "
                         f"{r['built']:,} | {r['triangles']:,} | {r['attempts']} | {r['mended']} | "
                         f"{r['seconds']:.1f} | {r['peak_mb']:.0f} | "
                         f"{'yes' if r['trimesh_ok'] else 'NO'} | {r.get('slicer_manifold', '-')} |")
        else:
            lines.append(f"| {r['sample']} | | | | | | | | {r['seconds']:.1f} | {r['peak_mb']:.0f} | "
                         f"exit {r['exit']}: {r['error']} | |")
    (ROOT / "bench" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "bench" / "results" / "samples.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
