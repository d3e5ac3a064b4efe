import json
import subprocess
import sys

from conftest import MINIMAL, write_spec


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fabricate.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def test_bad_spec_is_one_line_exit_2_no_traceback(tmp_path):
    p = write_spec(tmp_path, MINIMAL + "[turtle]\nradus = 1\n")
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "out")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: turtle.radus: unknown key (did you mean 'radius'?); valid keys in [turtle] are "
        "['elasticity', 'heading', 'min_step', 'radius', 'step', 'step_scale', 'tropism', 'up', "
        "'width_scale']"]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_unknown_printer_exit_2(tmp_path):
    p = write_spec(tmp_path, MINIMAL)
    r = run("build", p, "--printer", "prusa-mk9", "--out", tmp_path / "out")
    assert r.returncode == 2 and "known printers:" in r.stderr and "prusa-mk4" in r.stderr
    assert "Traceback" not in r.stderr


def test_output_path_that_is_a_file(tmp_path):
    p = write_spec(tmp_path, MINIMAL)
    (tmp_path / "out").write_text("x")
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "out")
    assert r.returncode == 2 and "--out:" in r.stderr and "is a file" in r.stderr


def test_too_big_for_the_bed_exit_3(tmp_path):
    p = write_spec(tmp_path, MINIMAL + "[turtle]\nstep = 200\n")
    r = run("build", p, "--printer", "prusa-mini", "--out", tmp_path / "out")
    assert r.returncode == 3
    assert "larger than the Original Prusa MINI+ build volume 180 × 180 × 180 mm" in r.stderr


def test_nothing_drawn_exit_2(tmp_path):
    p = write_spec(tmp_path, MINIMAL.replace('axiom = "F"', 'axiom = "+f"').replace(
        '"F -> F[+F]F"', '"f -> ff"'))
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "out")
    assert r.returncode == 2 and "draws nothing" in r.stderr


def test_growth_guard_refuses_before_rewriting(tmp_path):
    p = write_spec(tmp_path, MINIMAL.replace("iterations = 1", "iterations = 40").replace(
        '"F -> F[+F]F"', '"X -> XX"').replace('axiom = "F"', 'axiom = "FX"'))
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "out")
    assert r.returncode == 2
    assert "lsystem.iterations: 40 iterations would derive" in r.stderr
    assert "use at most" in r.stderr


def test_build_writes_outputs_and_report(tmp_path):
    p = write_spec(tmp_path, 'name = "mini"\n' + MINIMAL)
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "o", "--iterations", "2")
    assert r.returncode == 0, r.stderr
    names = sorted(x.name for x in (tmp_path / "o").iterdir())
    assert names == ["mini.3mf", "mini.png", "mini.report.json", "mini.stl"]
    rep = json.loads((tmp_path / "o" / "mini.report.json").read_text())
    assert rep["segments"] == 9  # F -> F[+F]F twice: 3² segments
    assert rep["iterations"] == 2 and rep["watertight"] is True and rep["bodies"] == 1
    for key in ("triangles", "volume_mm3", "bbox_mm", "seconds"):
        assert key in rep
    assert set(rep["seconds"]) >= {"rewrite", "turtle", "union", "export"}


def test_profiles_command_lists_printers():
    r = run("profiles")
    assert r.returncode == 0
    assert "prusa-mk4" in r.stdout and "250 × 210 × 220 mm" in r.stdout


def test_expand_prints_string_counts_and_segments(tmp_path):
    p = write_spec(tmp_path, MINIMAL + "[symmetry]\ncopies = 2\n")
    r = run("expand", p, "--iterations", "2")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "F[+F]F[+F[+F]F]F[+F]F"
    assert "iterations: 2" in lines
    assert "modules: 21 (F 9, [ 4, + 4, ] 4)" in lines
    assert "segments: 18 (9 per section × 2)" in lines


def test_expand_long_string_is_shortened(tmp_path):
    p = write_spec(tmp_path, MINIMAL)
    r = run("expand", p, "--iterations", "8")
    assert r.returncode == 0
    first = r.stdout.splitlines()[0]
    assert " … " in first and len(first) < 2100
    assert "segments: 6,561" in r.stdout


def test_expression_injection_is_refused(tmp_path):
    p = write_spec(tmp_path, '[lsystem]\naxiom = "A(1)"\niterations = 1\n'
                   "rules = [\"A(x) -> A(__import__('os').system('true'))\"]\n")
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "o")
    assert r.returncode == 2 and "lsystem.rules[1]" in r.stderr and "Traceback" not in r.stderr


def test_tolerance_flag_builds_coarser_and_stays_within_it(tmp_path):
    import trimesh

    from conftest import paper_flower

    p = write_spec(tmp_path, 'name = "f"\n' + paper_flower(3, 30.0, 0.4))
    reps, meshes = {}, {}
    for tol in ("0.05", "0.2"):
        out = tmp_path / tol
        r = run("build", p, "--printer", "prusa-mk4", "--out", out, "--tolerance", tol)
        assert r.returncode == 0, r.stderr
        reps[tol] = json.loads((out / "f.report.json").read_text())
        meshes[tol] = trimesh.load(out / "f.stl")
        assert meshes[tol].is_watertight and meshes[tol].is_winding_consistent
    assert reps["0.2"]["tolerance_mm"] == 0.2 and reps["0.05"]["tolerance_mm"] == 0.05
    assert reps["0.2"]["triangles"] < reps["0.05"]["triangles"]
    # both lie between the round capsules shrunk by their tolerance and the round ones
    gap = abs(meshes["0.2"].volume - meshes["0.05"].volume)
    assert 0 < gap <= 0.2 * meshes["0.05"].area


def test_bad_tolerance_is_one_line_and_writes_nothing(tmp_path):
    p = write_spec(tmp_path, MINIMAL)
    r = run("build", p, "--printer", "prusa-mk4", "--out", tmp_path / "out", "--tolerance", "0.3")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: --tolerance: 0.3 mm is outside 0.005 to 0.225 mm (half the minimum feature of "
        "Original Prusa MK4); choose a tolerance in that range"]
    assert not (tmp_path / "out").exists()


def test_a_fit_built_again_says_why(tmp_path):
    # a stem fitted to the MINI by its figure, whose plinth then reached 30 mm past the
    # bed under its 200 mm arm: built again, and the second set of stage lines explained
    p = tmp_path / "arm.toml"
    p.write_text('name = "arm"\n[lsystem]\naxiom = "F-(90)F(200)"\niterations = 0\n'
                 'angle = 90\nrules = []\n[turtle]\nstep = 170\nradius = 1\n'
                 'heading = [0, 0, 1]\nup = [0, 1, 0]\n[print]\nbase = "plinth"\n')
    r = run("build", p, "--printer", "prusa-mini", "--fit", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    again = [line for line in r.stderr.splitlines() if "overshot" in line]
    assert len(again) == 1
    assert again[0].startswith("  the finished model overshot the build volume (its base or "
                               "orientation): building again at 0.")
    words = [line.split()[0] for line in r.stderr.splitlines()]
    assert words.count("rewrite") == 2 and words.count("union") == 1  # refused in the union
