"""The catalogue of bad inputs (docs/errors.md): exit code and the line that names the problem."""

from __future__ import annotations

import pytest
import trimesh
from typer.testing import CliRunner

from fabricate.cli import app

from conftest import MINIMAL

GOOD = MINIMAL


def case(spec_text, code, match, args=(), name="t.toml", raw=None):
    return pytest.param(spec_text, raw, name, list(args), code, match, id=match[:40])


CATALOGUE = [
    case('[lsystem]\naxiom = "F"\niterations = = 2\n', 2, r"not valid TOML: .*line 3, column"),
    case(GOOD + "[turtle]\nradus = 1\n", 2, r"turtle\.radus: unknown key \(did you mean 'radius'\?\)"),
    case(GOOD + '[turtle]\nstep = "long"\n', 2, r"turtle\.step: must be a number, not a string"),
    case("[lsystem]\niterations = 1\n", 2, r"lsystem\.axiom: missing; it is required"),
    case(GOOD.replace("iterations = 1", "iterations = -1"), 2, r"lsystem\.iterations: -1 is out of range"),
    case(GOOD.replace("iterations = 1", "iterations = 1000"), 2, r"lsystem\.iterations: 1000 is out of range"),
    case(GOOD + "[turtle]\nstep = nan\n", 2, r"turtle\.step: must be a finite number, not nan"),
    case(GOOD + "[turtle]\nradius = inf\n", 2, r"turtle\.radius: must be a finite number, not inf"),
    case(GOOD + "[turtle]\nstep = 0\n", 2, r"turtle\.step: must be greater than 0"),
    case(GOOD + "[turtle]\nradius = -2\n", 2, r"turtle\.radius: must be greater than 0"),
    case(GOOD + "[turtle]\nheading = [0, 0, 0]\n", 2, r"turtle\.heading: must not be the zero vector"),
    case(GOOD + "[turtle]\nup = [0, 1, 1]\n", 2, r"turtle\.up: must be perpendicular to turtle\.heading"),
    case(GOOD + "[symmetry]\ncopies = 0\n", 2, r"symmetry\.copies: 0 is out of range; use 1 to 360"),
    case(GOOD + "[symmetry]\ncopies = 1000000\n", 2, r"symmetry\.copies: 1000000 is out of range"),
    case(GOOD.replace('axiom = "F"', 'axiom = ""'), 2, r"lsystem\.axiom: is empty"),
    case(GOOD.replace('axiom = "F"', 'axiom = "F]F"'), 2, r"lsystem\.axiom: '\]' at position 2 closes no '\['"),
    case(GOOD.replace('"F -> F[+F]F"', '"F -> F[+F"'), 2, r"lsystem\.rules\[1\] 'F -> F\[\+F': '\[' at position 7 is never closed"),
    case(GOOD.replace('"F -> F[+F]F"', '"F => F"'), 2, r"lsystem\.rules\[1\] 'F => F': a rule is 'predecessor -> successor'"),
    case(GOOD.replace('"F -> F[+F]F"', '"F -> F(r9)"'), 2, r"lsystem\.rules\[1\] .*unknown name 'r9'"),
    case(GOOD, 2, r"--printer: unknown printer 'nosuch'; known printers: .*prusa-mk4", args=["--printer", "nosuch"]),
    case(GOOD, 2, r"profile bad\.toml: missing key", args=["--printer", "{tmp}/bad.toml"]),
    case(None, 2, r"no such spec file", name="missing.toml"),
    case(None, 2, r"not a text file", raw=b"\x00\x01\xff\xfe binary"),
    case(GOOD, 2, r"--out: .* is a file, not a folder", args=["--out", "{tmp}/afile"]),
    case(GOOD, 2, r"--out: cannot create folder", args=["--out", "/dev/null/x"]),
    case(GOOD.replace("iterations = 1", "iterations = 60"), 2,
         r"lsystem\.iterations: 60 iterations would draw .* segments, more than the limit of 2,000,000; use at most 13 iterations"),
    case(GOOD.replace("iterations = 1", "iterations = 11"), 2,
         r"lsystem\.iterations: the figure keeps 88,574 capsules after reduction, more than the limit of 60,000; use fewer iterations, or a coarser --tolerance"),
    case('[lsystem]\naxiom = "F"\niterations = 0\nangle = 30\nrules = ["F -> FF"]\n'
         "[turtle]\nstep = 20\nradius = 40\n", 2,
         r"turtle\.radius: strands 80 mm thick \(as printed\) need more than 256 sides to stay within the tolerance of 0\.005 mm; use --tolerance 0\.0061 or more, or thinner strands",
         args=["--tolerance", "0.005"]),
    case(GOOD, 2, r"--tolerance: 0\.3 mm is outside 0\.005 to 0\.225 mm \(half the minimum feature of Original Prusa MK4\); choose a tolerance in that range", args=["--tolerance", "0.3"]),
    case(GOOD.replace('"F -> F[+F]F"', '"F -> F[+F]F", "X -> XXXXXXXXXX"').replace('axiom = "F"', 'axiom = "FX"').replace("iterations = 1", "iterations = 8"), 2,
         r"lsystem\.iterations: 8 iterations would derive 100,016,401 modules, more than the limit of 20,000,000; use at most 7 iterations"),
    case('name = "../../x"\n' + GOOD, 2, r"name: '\.\./\.\./x' is not a plain file name"),
    case(GOOD + "[turtle]\nstep = 300\n", 3, r"the model is .* larger than the Original Prusa MK4 build volume 250 × 210 × 220 mm; .*at most .* mm fits"),
    case(GOOD.replace('axiom = "F"', 'axiom = "+"'), 2, r"lsystem: the derived string draws nothing"),
    case(GOOD, 2, r"--iterations: 'many' is not a whole number or 'auto'", args=["--iterations", "many"]),
    case(GOOD.replace('"F -> F[+F]F"', '"A(x) -> A(1/x)"').replace('axiom = "F"', 'axiom = "FA(0)"'), 2,
         r"lsystem\.rules\[1\] 'A\(x\) -> A\(1/x\)': math error rewriting module A\(0\) at iteration 1"),
    case(GOOD.replace('"F -> F[+F]F"', '"F -> F : 0.5", "F -> FF : 0.6"'), 2,
         r"the probabilities for 'F' sum to 1\.1, not 1"),
]


@pytest.mark.parametrize("spec_text, raw, name, args, code, match", CATALOGUE)
def test_catalogue(tmp_path, spec_text, raw, name, args, code, match):
    import re

    (tmp_path / "bad.toml").write_text('name = "bad"\n')
    (tmp_path / "afile").write_text("x")
    spec = tmp_path / name
    if raw is not None:
        spec.write_bytes(raw)
    elif spec_text is not None:
        spec.write_text(spec_text)
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--printer" not in args:
        args += ["--printer", "prusa-mk4"]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    result = CliRunner().invoke(app, ["build", str(spec), *args])
    assert result.exit_code == code, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, result.output
    assert re.search(match, lines[0]), lines[0]
    assert "Traceback" not in result.output
    out = tmp_path / "out"
    assert not out.exists() or not any(out.iterdir())  # nothing half-written


# `fabricate check` given a file it cannot read as a mesh
@pytest.mark.parametrize("content, message", [
    (None, "is a folder; give the path of an .stl or .3mf file"),
    (b"", "the file is empty"),
    (b"hello\n", "holds no triangles readable as STL (a binary STL cut short, or not an "
                 "STL file)"),
    (b"solid x\nendsolid x\n", "holds no triangles readable as STL"),
    ("cut", "holds no triangles readable as STL (a binary STL cut short")])
def test_check_of_a_file_that_is_no_mesh_is_one_line(tmp_path, content, message):
    path = tmp_path / "bad.stl"
    if content == "cut":  # a binary STL of 12 triangles cut off in its third
        whole = trimesh.exchange.stl.export_stl(trimesh.creation.box((2, 2, 2)))
        content = whole[:84 + 50 * 2 + 17]
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    r = CliRunner().invoke(app, ["check", str(path), "--printer", "prusa-mk4"])
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1
    assert lines[0].startswith(f"error: {path}: {message}")  # no trimesh 'Scene' in it


@pytest.mark.parametrize("command, message", [
    (["preview", "{mesh}", "--out", "{tmp}/x.jpg"],
     "--out: {tmp}/x.jpg does not end in .png; the preview is a PNG picture"),
    (["preview", "{mesh}", "--out", "/dev/null/x.png"], "--out: /dev/null is a file, not a folder"),
    (["preview", "{mesh}", "--out", "{tmp}/d.png"], "--out: {tmp}/d.png is a folder; give a file's name"),
    (["check", "{mesh}", "-p", "prusa-mk4", "--json", "/dev/null/r.json"],
     "--json: /dev/null is a file, not a folder"),
    (["check", "{mesh}", "-p", "prusa-mk4", "--json", "{tmp}"], "--json: {tmp} is a folder; give a file's name")])
def test_a_file_output_that_cannot_be_written_is_one_line(tmp_path, command, message):
    mesh = tmp_path / "cube.stl"
    mesh.write_bytes(trimesh.exchange.stl.export_stl(trimesh.creation.box((5, 5, 5))))
    (tmp_path / "d.png").mkdir()
    r = CliRunner().invoke(app, [a.format(mesh=mesh, tmp=tmp_path) for a in command])
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and lines == [f"error: {message.format(tmp=tmp_path)}"], r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cube.stl", "d.png"]  # none written
