"""fabricate against the ways people union capsules today (not part of the test suite).

    python3 bench/compare.py [--max-n 5] [--cap 300]

For the paper's system (F -> F[+F]F[-F]F, 30°, six sections, step_scale 1/3,
radius 0.4 mm, 150 mm across) at n = 1..max-n, each method builds the same
segment set in a fresh process, with a time cap:

  fabricate      the whole `fabricate build` command (verified STL, 3MF, PNG, report)
  manifold-raw   one batched manifold3d union of every capsule (12-sided, no reduction)
  trimesh        trimesh capsules unioned by trimesh.boolean.union (manifold engine)
  openscad       OpenSCAD (Debian package `openscad`, if installed): hull() of sphere pairs

Prints wall time, peak memory and output triangles, and the ratio to fabricate;
writes bench/results/compare.md and compare.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peak import run as peak_run  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SPEC = """name = "flower"
[lsystem]
axiom = "F"
iterations = {n}
angle = 30
rules = ["F -> F[+F]F[-F]F"]
[turtle]
step = 75
step_scale = 0.3333333333333333
radius = 0.4
heading = [1, 0, 0]
up = [0, 0, 1]
[symmetry]
copies = 6
"""

WORKER = r'''
import json, sys, numpy as np
sys.path.insert(0, {root!r})
from fabricate import spec, pipeline, turtle
from fabricate.segments import radial_copies
s = spec.load({spec!r})
mods, n = pipeline.derive(s)
seg, _ = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
seg = radial_copies(seg, s.copies)
method = {method!r}
if method == "manifold-raw":
    import manifold3d as m3d
    S = np.asarray(m3d.Manifold.sphere(1.0, 12).to_mesh().vert_properties)[:, :3].astype(float)
    caps = [m3d.Manifold.hull_points(np.vstack([S * r + a, S * r + b]))
            for a, b, r in zip(seg.start, seg.end, seg.radius)]
    out = m3d.Manifold.batch_boolean(caps, m3d.OpType.Add)
    tris = out.num_tri()
elif method == "trimesh":
    import trimesh
    caps = []
    for a, b, r in zip(seg.start, seg.end, seg.radius):
        d = b - a; L = float(np.linalg.norm(d))
        c = trimesh.creation.capsule(height=L, radius=r, count=[12, 12])
        c.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], d / L) if L > 0 else np.eye(4))
        c.apply_translation((a + b) / 2)
        caps.append(c)
    out = trimesh.boolean.union(caps, engine="manifold")
    tris = len(out.faces)
elif method == "openscad-scad":
    lines = ["union() {{"]
    for a, b, r in zip(seg.start, seg.end, seg.radius):
        lines.append("hull(){{translate([%r,%r,%r]) sphere(r=%r,$fn=12); translate([%r,%r,%r]) sphere(r=%r,$fn=12);}}"
                     % (*a, r, *b, r))
    lines.append("}}")
    open(sys.argv[2], "w").write("\n".join(lines))
    tris = 0
print("RESULT", json.dumps({{"segments": len(seg), "triangles": int(tris)}}))
'''


def run(args: list[str], cap: float) -> tuple[float | None, float | None, str]:
    r, wall, peak = peak_run(args, timeout=cap)
    if r is None:
        return None, None, "timeout"
    return wall, peak, r.stdout + r.stderr


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=5)
    ap.add_argument("--cap", type=float, default=300.0)
    args = ap.parse_args()
    openscad = shutil.which("openscad")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in range(1, args.max_n + 1):
            spec = tmp / f"flower{n}.toml"
            spec.write_text(SPEC.format(n=n))
            res: dict[str, dict] = {}
            wall, peak, out = run(["-m", "fabricate.cli",
                                   "build", str(spec), "-p", "prusa-mk4", "-o", str(tmp / "o")],
                                  args.cap)
            rep = tmp / "o" / "flower.report.json"
            tri = json.loads(rep.read_text())["triangles"] if wall and rep.exists() else None
            res["fabricate"] = {"wall": wall, "peak": peak, "triangles": tri, "note": "" if tri else out[-200:]}
            segments = None
            for method in ("manifold-raw", "trimesh"):
                w = tmp / f"w_{method}.py"
                w.write_text(WORKER.format(root=str(ROOT), spec=str(spec), method=method))
                wall, peak, out = run([str(w)], args.cap)
                m = re.search(r"RESULT (.*)", out or "")
                info = json.loads(m.group(1)) if m else {}
                segments = info.get("segments", segments)
                res[method] = {"wall": wall, "peak": peak, "triangles": info.get("triangles"),
                               "note": "timeout" if out == "timeout" else ""}
            if openscad:
                w = tmp / "w_scad.py"
                w.write_text(WORKER.format(root=str(ROOT), spec=str(spec), method="openscad-scad"))
                subprocess.run([sys.executable, str(w), str(tmp / "f.scad")], capture_output=True)
                t0 = time.perf_counter()
                try:
                    subprocess.run([openscad, "-o", str(tmp / "f.stl"), str(tmp / "f.scad")],
                                   capture_output=True, timeout=args.cap)
                    wall, out = time.perf_counter() - t0, ""
                except subprocess.TimeoutExpired:
                    wall, out = None, "timeout"
                res["openscad"] = {"wall": wall, "peak": None, "triangles": None,
                                   "note": "timeout" if out == "timeout" else ""}
            for method, r in res.items():
                row = {"n": n, "segments": segments, "method": method, **r}
                fab = res["fabricate"]["wall"]
                row["ratio"] = (r["wall"] / fab) if (r["wall"] and fab) else None
                rows.append(row)
                print(json.dumps(row), flush=True)
    out = ROOT / "bench" / "results"
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=["n", "segments", "method", "wall", "peak", "triangles", "ratio", "note"])
        wr.writeheader()
        wr.writerows(rows)
    lines = ["| n | segments | method | wall s | peak MB | triangles | × fabricate |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        wall = f"{r['wall']:.1f}" if r["wall"] else f"> {args.cap:.0f} (cap)"
        peak = f"{r['peak']:.0f}" if r["peak"] else "-"
        tri = f"{r['triangles']:,}" if r["triangles"] else "-"
        ratio = f"{r['ratio']:.2f}" if r["ratio"] else "-"
        lines.append(f"| {r['n']} | {r['segments']:,} | {r['method']} | {wall} | {peak} | {tri} | {ratio} |")
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    plot(rows, out / "compare.png")
    print("\n".join(lines))


def plot(rows: list[dict], path: Path) -> None:
    """Wall time against raw segment count, log-log, one line per method (Pillow only)."""
    import math

    from PIL import Image, ImageDraw

    w, h, m = 720, 480, 70
    pts = [(r["segments"], r["wall"]) for r in rows if r["wall"] and r["segments"]]
    if not pts:
        return
    xs = [math.log10(x) for x, _ in pts]
    ys = [math.log10(y) for _, y in pts]
    x0, x1 = math.floor(min(xs)), math.ceil(max(xs))
    y0, y1 = math.floor(min(ys)), math.ceil(max(ys))
    X = lambda v: m + (math.log10(v) - x0) / max(x1 - x0, 1) * (w - 2 * m)  # noqa: E731
    Y = lambda v: h - m - (math.log10(v) - y0) / max(y1 - y0, 1) * (h - 2 * m)  # noqa: E731
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    d.rectangle([m, m, w - m, h - m], outline="black")
    for e in range(x0, x1 + 1):
        d.text((X(10 ** e) - 10, h - m + 8), f"1e{e}", fill="black")
    for e in range(y0, y1 + 1):
        d.text((8, Y(10 ** e) - 6), f"{10 ** e:g} s", fill="black")
    d.text((w // 2 - 60, h - 25), "raw segments (log)", fill="black")
    d.text((m, 20), "wall time (log) - bench/compare.py", fill="black")
    colours = {"fabricate": (46, 139, 61), "manifold-raw": (79, 163, 216),
               "trimesh": (224, 112, 155), "openscad": (139, 90, 43)}
    for k, method in enumerate(dict.fromkeys(r["method"] for r in rows)):
        line = [(X(r["segments"]), Y(r["wall"])) for r in rows
                if r["method"] == method and r["wall"] and r["segments"]]
        c = colours.get(method, (0, 0, 0))
        if len(line) > 1:
            d.line(line, fill=c, width=3)
        for x, y in line:
            d.ellipse([x - 4, y - 4, x + 4, y + 4], fill=c)
        d.text((w - m - 120, m + 10 + 16 * k), method, fill=c)
    img.save(path)


if __name__ == "__main__":
    main()
