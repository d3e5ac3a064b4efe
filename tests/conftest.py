"""Shared fixtures and external-tool helpers (PrusaSlicer, lib3mf, trimesh)."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fabricate.mesh import Mesh

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted((ROOT / "samples").glob("*.toml"))


def write_spec(tmp_path: Path, text: str, name: str = "t.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


MINIMAL = """
[lsystem]
axiom = "F"
iterations = 1
angle = 30
rules = ["F -> F[+F]F"]
"""


def mesh_from(vertices, faces) -> Mesh:
    """A Mesh of ``vertices`` (v, 3) and ``faces`` (f, 3), no segment sources."""
    f = np.asarray(faces, dtype=np.int64)
    return Mesh(np.asarray(vertices, dtype=np.float64), f, np.full(len(f), -1, np.int64))


def paper_flower(n: int, step: float, radius: float, copies: int = 1,
                 up: tuple | None = (0, 0, 1), extra: str = "") -> str:
    """The source paper's system (F -> F[+F]F[-F]F, 30°, a third shorter per level) as a
    spec: drawn along +x turning about ``up`` (None: the turtle's default frame)."""
    frame = f"heading = [1, 0, 0]\nup = [{up[0]}, {up[1]}, {up[2]}]\n" if up else ""
    sym = f"[symmetry]\ncopies = {copies}\n" if copies > 1 else ""
    return (f'[lsystem]\naxiom = "F"\niterations = {n}\nangle = 30\n'
            f'rules = ["F -> F[+F]F[-F]F"]\n[turtle]\nstep = {step}\n'
            f"step_scale = 0.3333333333333333\nradius = {radius}\n{frame}{sym}{extra}")


def prusa_slicer() -> str:
    """Path of prusa-slicer; skips (or fails, with FABRICATE_REQUIRE_SLICER=1) if absent."""
    exe = shutil.which("prusa-slicer")
    if exe is None:
        if os.environ.get("FABRICATE_REQUIRE_SLICER") == "1":
            pytest.fail("prusa-slicer is not installed but FABRICATE_REQUIRE_SLICER=1")
        pytest.skip("prusa-slicer is not installed (apt-get install prusa-slicer); "
                    "set FABRICATE_REQUIRE_SLICER=1 to make this a failure")
    return exe


def slicer_info(path: Path) -> dict[str, str]:
    """``prusa-slicer --info`` as a dict (it exits 0 even for broken meshes: parse the text)."""
    out = subprocess.run([prusa_slicer(), "--info", str(path)], capture_output=True, text=True,
                         timeout=300)
    info = dict(re.findall(r"^(\w+)\s*=\s*(.*?)\s*$", out.stdout, flags=re.M))
    assert info, f"prusa-slicer --info printed nothing usable:\n{out.stdout}\n{out.stderr}"
    return info


def slice_to_gcode(path: Path, build_volume: tuple[float, float, float], tmp: Path,
                   extra: list[str] | None = None) -> Path:
    """Slice ``path`` on a bed of ``build_volume``; return the G-code path."""
    x, y, z = build_volume
    gcode = tmp / (path.stem + path.suffix.replace(".", "_") + ".gcode")
    out = subprocess.run(
        [prusa_slicer(), "--export-gcode", "--bed-shape", f"0x0,{x:g}x0,{x:g}x{y:g},0x{y:g}",
         "--max-print-height", f"{z:g}", "--nozzle-diameter", "0.4", "--layer-height", "0.2",
         *(extra or []), "-o", str(gcode), str(path)],
        capture_output=True, text=True, timeout=600)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-2000:]
    assert "could not fit" not in log.lower(), log[-2000:]
    assert gcode.is_file() and gcode.stat().st_size > 1000, log[-2000:]
    return gcode


def leafy(copies: int = 1, turn: float = 0.0) -> str:
    """A planar plant with leaves (ABOP-style, the leaves of three depths overlapping
    in its plane), standing in the plane through z turned ``turn``° from x-z."""
    c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
    return ('name = "leafy"\n[lsystem]\naxiom = "A"\niterations = 3\nangle = 72\n'
            'rules = ["A -> F[+A{-f++f++f}]F[-A{-f++f++f}]A"]\n[turtle]\nstep = 2.0\n'
            f"radius = 0.4\nheading = [{c!r}, {s!r}, 0]\nup = [{-s!r}, {c!r}, 0]\n"
            f'[symmetry]\ncopies = {copies}\n[print]\nbase = "plinth"\n')
