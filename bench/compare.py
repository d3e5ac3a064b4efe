"""fabricate against the ways people union capsules today (not part of the test suite).

    python3 bench/compare.py [--max-n 6] [--cap 120]

Figures: the paper's system (F -> F[+F]F[-F]F, 30°, six sections, step_scale 1/3,
radius 0.4 mm, 150 mm across) at n = 1..max-n; the paper's 3D tree
(samples/seed-tree, n = 5); two ABOP plants without symmetry (samples/abop-1.25-bush,
n = 7, 3D; samples/abop-1.24a, n = 6). Each method builds the same segments (scaled to
the spec's print size and thickened to prusa-mk4's minimum feature, as the build does)
in a fresh process, with a time cap; a method that hit the cap is not run on larger
figures of the same series. Every method builds the bush's leaves as the build's plates:

  fabricate      the whole `fabricate build` command (verified STL, 3MF, PNG, report)
  manifold-raw   one batched manifold3d union of every capsule (12-sided, no reduction)
  trimesh        trimesh capsules unioned by trimesh.boolean.union (manifold engine)
  openscad       OpenSCAD (Debian package `openscad`): union() of hull() of sphere pairs
  pythonscad     PythonSCAD (PyPI `pythonscad`): the same construction from Python

Prints wall time, peak memory and output triangles, and the ratio to fabricate;
writes bench/results/compare.md, compare.csv and compare.png (time against raw
segments, log-log). With ``--keep``, the rows of figures left out by ``--figures``
are kept from the last run's compare.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peak import run as peak_run, run_group  # noqa: E402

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
from fabricate import spec, pipeline, profiles, solids, turtle
from fabricate.segments import radial_copies, radial_polygons
from dataclasses import replace
tol = profiles.Tolerances.from_profile(profiles.load("prusa-mk4"))
s = spec.load({spec!r}).with_iterations({n})
mods, n = pipeline.derive(s)
seg, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
if s.size > 0:  # scaled to print.size as the build scales it, then thickened alike
    f = pipeline.fit_scale(seg, poly, s.copies, s.size, tol.min_radius)
    seg, poly = seg.scaled(f), poly.scaled(f)
seg = radial_copies(seg, s.copies)
seg = replace(seg, radius=np.maximum(seg.radius, tol.min_radius))
# the leaves as the build's plates: (k, 3) corners, (t, 3) triangles counter-clockwise
# from outside
plates = [(np.asarray(m.vert_properties, dtype=float)[:, :3], np.asarray(m.tri_verts))
          for m in (p.to_mesh() for p in solids.plates(radial_polygons(poly, s.copies),
                                                     pipeline.plate_thickness(tol))[0])]
method = {method!r}
if method == "manifold-raw":
    import manifold3d as m3d
    S = np.asarray(m3d.Manifold.sphere(1.0, 12).to_mesh().vert_properties)[:, :3].astype(float)
    caps = [m3d.Manifold.hull_points(np.vstack([S * r + a, S * r + b]))
            for a, b, r in zip(seg.start, seg.end, seg.radius)]
    caps += [m3d.Manifold(m3d.Mesh(vert_properties=v.astype(np.float32),
                                   tri_verts=f.astype(np.uint32))) for v, f in plates]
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
    caps += [trimesh.Trimesh(v, f, process=False) for v, f in plates]
    out = trimesh.boolean.union(caps, engine="manifold")
    tris = len(out.faces)
elif method == "pythonscad":
    import openscad as ps
    caps = [ps.hull(ps.sphere(float(r), fn=12).translate([float(x) for x in a]),
                    ps.sphere(float(r), fn=12).translate([float(x) for x in b]))
            for a, b, r in zip(seg.start, seg.end, seg.radius)]
    # OpenSCAD's faces run clockwise seen from outside
    caps += [ps.polyhedron(v.tolist(), f[:, ::-1].tolist()) for v, f in plates]
    ps.export(ps.union(caps), sys.argv[1])
    import trimesh
    tris = len(trimesh.load(sys.argv[1]).faces)
elif method == "openscad-scad":
    lines = ["union() {{"]
    for a, b, r in zip(seg.start, seg.end, seg.radius):
        lines.append("hull(){{translate([%.9g,%.9g,%.9g]) sphere(r=%.9g,$fn=12); "
                     "translate([%.9g,%.9g,%.9g]) sphere(r=%.9g,$fn=12);}}"
                     % tuple(float(x) for x in (*a, r, *b, r)))
    for v, f in plates:
        lines.append("polyhedron(points=%s, faces=%s);" % (v.tolist(), f[:, ::-1].tolist()))
    lines.append("}}")
    open(sys.argv[1], "w").write("\n".join(lines))
    tris = 0
print("RESULT", json.dumps({{"segments": len(seg), "triangles": int(tris)}}))
'''


FIGURES = [("flower", None, n) for n in range(1, 8)] + [
    ("seed-tree", "samples/seed-tree.toml", 5),
    ("abop-1.25-bush", "samples/abop-1.25-bush.toml", 7),
    ("abop-1.24a", "samples/abop-1.24a.toml", 6)]
METHODS = ("fabricate", "manifold-raw", "trimesh", "openscad", "pythonscad")


def run(args: list[str], cap: float) -> tuple[float | None, float | None, str]:
    r, wall, peak = peak_run(args, timeout=cap)
    if r is None:
        return None, None, "timeout"
    return wall, peak, r.stdout + r.stderr


def one(method: str, spec: Path, n: int, tmp: Path, cap: float) -> dict:
    """Wall, peak, triangles and segments of one method on one figure."""
    if method == "fabricate":
        out_dir = tmp / "o"
        shutil.rmtree(out_dir, ignore_errors=True)
        wall, peak, out = run(["-m", "fabricate.cli", "build", str(spec), "-p", "prusa-mk4",
                               "-n", str(n), "-o", str(out_dir)], cap)
        reps = list(out_dir.glob("*.report.json"))
        rep = json.loads(reps[0].read_text()) if wall and reps else None
        return {"wall": wall if rep else None, "peak": peak,
                "triangles": rep["triangles"] if rep else None,
                "segments": rep["segments"] if rep else None,
                "note": "" if rep else ("timeout" if out == "timeout" else out.strip()[-120:])}
    worker = tmp / f"w_{method}.py"
    kind = "openscad-scad" if method == "openscad" else method
    worker.write_text(WORKER.format(root=str(ROOT), spec=str(spec), n=n, method=kind))
    target = tmp / ("f.scad" if method == "openscad" else "f.stl")
    wall, peak, out = run([str(worker), str(target)], cap)
    m = re.search(r"RESULT (.*)", out or "")
    info = json.loads(m.group(1)) if m else {}
    if method != "openscad" or not m:
        return {"wall": wall if m else None, "peak": peak, "triangles": info.get("triangles"),
                "segments": info.get("segments"), "note": "timeout" if out == "timeout" else ""}
    # OpenSCAD itself, under GNU time for its own peak memory
    t0 = time.perf_counter()
    r = run_group(["/usr/bin/time", "-f", "PEAK_KB %M", shutil.which("openscad"),
                   "-o", str(tmp / "f.stl"), str(target)], cap)
    if r is None:
        return {"wall": None, "peak": None, "triangles": None, "segments": info["segments"],
                "note": "timeout"}
    wall = time.perf_counter() - t0
    pk = re.search(r"PEAK_KB (\d+)", r.stderr)
    import trimesh
    ok = r.returncode == 0 and (tmp / "f.stl").exists()
    return {"wall": wall if ok else None, "peak": int(pk.group(1)) / 1024 if pk else None,
            "triangles": len(trimesh.load(tmp / "f.stl").faces) if ok else None,
            "segments": info["segments"], "note": "" if ok else r.stderr.strip()[-120:]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=6, help="largest flower iteration count")
    ap.add_argument("--cap", type=float, default=120.0, help="seconds per run")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--figures", default="flower,seed-tree,abop-1.25-bush,abop-1.24a")
    ap.add_argument("--keep", action="store_true",
                    help="keep the last run's rows of the figures not run now")
    args = ap.parse_args()
    out = ROOT / "bench" / "results"
    kept = kept_rows(out / "compare.csv", args.figures.split(",")) if args.keep else []
    methods = [m for m in args.methods.split(",")
               if m != "openscad" or shutil.which("openscad")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        capped: set[tuple[str, str]] = set()
        for name, path, n in FIGURES:
            if (path is None and n > args.max_n) or name not in args.figures.split(","):
                continue
            spec = tmp / "flower.toml" if path is None else ROOT / path
            if path is None:
                spec.write_text(SPEC.format(n=n))
            res = {}
            for method in methods:
                if (name, method) in capped:
                    res[method] = {"wall": None, "peak": None, "triangles": None,
                                   "segments": None, "note": "skipped: capped on a smaller n"}
                    continue
                # fabricate runs to the end (it is what the others are measured against)
                res[method] = one(method, spec, n, tmp,
                                  args.cap * 4 if method == "fabricate" else args.cap)
                if res[method]["note"] == "timeout":
                    capped.add((name, method))
            segments = next((r["segments"] for r in res.values() if r["segments"]), None)
            fab = res.get("fabricate", {}).get("wall")
            for method, r in res.items():
                row = {"figure": name, "n": n, **r, "segments": segments, "method": method,
                       "ratio": (r["wall"] / fab) if (r["wall"] and fab) else None}
                rows.append(row)
                print(json.dumps(row), flush=True)
    order = [name for name, _, _ in FIGURES]
    rows = sorted(kept + rows, key=lambda r: (order.index(r["figure"]), r["n"]))
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=["figure", "n", "segments", "method", "wall", "peak",
                                            "triangles", "ratio", "note"])
        wr.writeheader()
        wr.writerows(rows)
    lines = ["| figure | n | segments | method | wall s | peak MB | triangles | × fabricate |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["wall"]:
            wall = f"{r['wall']:.1f}"
        elif r["note"] == "timeout":
            wall = f"> {args.cap:.0f} (cap)"
        elif r["note"].startswith("skipped"):
            wall = f"> {args.cap:.0f} (capped before)"
        else:
            wall = "failed"
        peak = f"{r['peak']:.0f}" if r["peak"] and r["wall"] else "-"
        tri = f"{r['triangles']:,}" if r["triangles"] else "-"
        ratio = f"{r['ratio']:.1f}" if r["ratio"] else "-"
        seg = f"{r['segments']:,}" if r["segments"] else "-"
        lines.append(f"| {r['figure']} | {r['n']} | {seg} | {r['method']} | {wall} | {peak} "
                     f"| {tri} | {ratio} |")
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    plot([r for r in rows if r["figure"] == "flower"], out / "compare.png")
    print("\n".join(lines))


def kept_rows(path: Path, figures: list[str]) -> list[dict]:
    """The rows of ``path`` (a compare.csv) of figures not in ``figures``, typed as run."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["figure"] not in figures]
    number = {"n": int, "segments": int, "triangles": int, "wall": float, "peak": float,
              "ratio": float}
    # a number left empty was None when written (a capped or skipped run)
    return [{k: v if k not in number else number[k](v) if v else None for k, v in r.items()}
            for r in rows]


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
    d.text((m, 20), "paper's flower: wall time (log) - bench/compare.py", fill="black")
    colours = {"fabricate": (46, 139, 61), "manifold-raw": (79, 163, 216),
               "trimesh": (224, 112, 155), "openscad": (139, 90, 43),
               "pythonscad": (120, 60, 160)}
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
