"""Degenerate geometry, interrupted builds, determinism, bounded memory, no network."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import pytest

from fabricate import pipeline, profiles, spec

from conftest import MINIMAL, ROOT, write_spec

MK4 = profiles.load("prusa-mk4")


def build_text(text):
    return pipeline.build(spec.loads(text), MK4, None)


FLAT = "[turtle]\nstep = 10\nradius = 1\nheading = [1, 0, 0]\nup = [0, 0, 1]\n"


@pytest.mark.parametrize("axiom, what", [
    ("F(0)F", "a zero-length segment"),
    ("F[F]F", "a duplicate coincident segment"),
    ("F[+(90)F][-(90)F][+(180)F]", "segments meeting at exactly shared endpoints"),
    ("[f(-5)F][+(90)f(-5)F]", "segments crossing exactly through each other"),
    ("FFFFFFFFFF", "a collinear chain"),
    ("F(200)[+(90)F(0.5)]", "an extremely long thin segment"),
    ("F(0)F(0)[F(0)]", "a figure that collapses to a point"),
])
def test_degenerate_geometry_builds_one_clean_body(axiom, what):
    b = build_text(f'[lsystem]\naxiom = "{axiom}"\niterations = 0\nangle = 90\n' + FLAT)
    assert b.report["bodies"] == 1 and b.report["watertight"], what
    assert b.report["self_intersecting_faces"] == 0, what


def test_same_spec_gives_byte_identical_files(tmp_path):
    p = write_spec(tmp_path, 'name = "same"\n' + MINIMAL.replace("iterations = 1", "iterations = 3")
                   + "[symmetry]\ncopies = 3\n")
    s = spec.load(p)
    a = pipeline.build(s, MK4, tmp_path / "a")
    b = pipeline.build(s, MK4, tmp_path / "b")
    for x, y in zip(a.outputs[:2], b.outputs[:2]):
        assert x.read_bytes() == y.read_bytes(), x.name


def test_failure_inside_the_writer_keeps_earlier_outputs(tmp_path, monkeypatch):
    p = write_spec(tmp_path, 'name = "w"\n' + MINIMAL)
    s = spec.load(p)
    first = pipeline.build(s, MK4, tmp_path / "o")
    before = {q.name: q.read_bytes() for q in first.outputs}
    from fabricate import export

    def broken(*args, **kwargs):
        raise RuntimeError("writer exploded")

    staged = []
    real_stage = export.stage

    def stage(path, chunks):
        staged.append(real_stage(path, chunks))
        return staged[-1]

    monkeypatch.setattr(export, "threemf_bytes", broken)
    monkeypatch.setattr(export, "stage", stage)
    with pytest.raises(RuntimeError):
        pipeline.build(s.with_iterations(2), MK4, tmp_path / "o")
    after = {q.name: q.read_bytes() for q in (tmp_path / "o").iterdir()}
    assert after == before  # all earlier files, unchanged; no partial new ones
    # the STL had been written under its temporary name while the 3MF was made
    assert [x.path.name for x in staged] == ["w.stl"]


def test_failure_writing_the_last_output_removes_those_staged_on_their_threads(tmp_path,
                                                                               monkeypatch):
    p = write_spec(tmp_path, 'name = "w"\n' + MINIMAL)
    s = spec.load(p)
    first = pipeline.build(s, MK4, tmp_path / "o")
    before = {q.name: q.read_bytes() for q in first.outputs}
    from fabricate import export

    staged = []
    real_stage = export.stage

    def stage(path, chunks):
        if path.suffix == ".png":
            raise OSError("disk full")
        staged.append(real_stage(path, chunks))
        return staged[-1]

    monkeypatch.setattr(export, "stage", stage)
    with pytest.raises(OSError):
        pipeline.build(s.with_iterations(2), MK4, tmp_path / "o")
    after = {q.name: q.read_bytes() for q in (tmp_path / "o").iterdir()}
    assert after == before  # the STL and 3MF staged on their threads are gone too
    assert sorted(x.path.name for x in staged) == ["w.3mf", "w.stl"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_killed_build_leaves_no_partial_files(tmp_path, sig):
    out = tmp_path / "o"
    p = write_spec(tmp_path, 'name = "k"\n' + MINIMAL)
    subprocess.run([sys.executable, "-m", "fabricate.cli", "build", str(p), "-p", "prusa-mk4",
                    "-o", str(out)], check=True, capture_output=True, timeout=300)
    before = {q.name: q.read_bytes() for q in out.iterdir()}
    # A slower build, interrupted while it works.
    proc = subprocess.Popen([sys.executable, "-m", "fabricate.cli", "build", str(p), "-p",
                             "prusa-mk4", "-o", str(out), "-n", "8"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(2.5)
    proc.send_signal(sig)
    proc.wait(timeout=120)
    assert proc.returncode != 0
    after = {q.name: q.read_bytes() for q in out.iterdir()}
    assert after == before


def test_stale_temporary_files_are_cleaned(tmp_path):
    p = write_spec(tmp_path, 'name = "s"\n' + MINIMAL)
    (tmp_path / "o").mkdir()
    stale = tmp_path / "o" / ".s.stl.abc123.part"
    stale.write_bytes(b"half")
    pipeline.build(spec.load(p), MK4, tmp_path / "o")
    assert not stale.exists()


# Runs the CLI as the only child of a small Python process and reports its peak memory
# (ru_maxrss; what a child inherits from its parent before exec, a few MB here, counts
# too, which is why the build is not run from the large test process itself).
PEAK = """
import resource, subprocess, sys
r = subprocess.run([sys.executable, "-m", "fabricate.cli"] + sys.argv[1:])
print("PEAK_KB", resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(r.returncode)
"""


@pytest.mark.parametrize("text", [
    MINIMAL.replace("iterations = 1", "iterations = 40"),  # segment budget
    MINIMAL.replace("iterations = 1", "iterations = 40").replace('"F -> F[+F]F"', '"X -> XX"')
    .replace('axiom = "F"', 'axiom = "FX"'),  # module growth guard
])
def test_refused_build_stays_small(tmp_path, text):
    p = write_spec(tmp_path, text)
    r = subprocess.run([sys.executable, "-c", PEAK, "build", str(p), "-p", "prusa-mk4",
                        "-o", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    peak_mb = int(r.stdout.split("PEAK_KB")[1]) / 1024
    assert peak_mb < 200, f"{peak_mb:.0f} MB"


def test_loading_a_spec_never_touches_the_network(monkeypatch, tmp_path):
    def no_network(*a, **k):
        raise AssertionError("network access")

    monkeypatch.setattr(socket, "socket", no_network)
    monkeypatch.setattr(socket, "create_connection", no_network)
    for sample in sorted((ROOT / "samples").glob("*.toml")):
        spec.load(sample)
