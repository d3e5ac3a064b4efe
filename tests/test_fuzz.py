"""Random L-systems never end in anything but a verified solid or a FabricateError.

The normal run tries a few hundred small systems; `pytest -m fuzz` runs the long
version (FABRICATE_FUZZ_EXAMPLES, default 3000).
"""

from __future__ import annotations

import os

import pytest
import trimesh
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from fabricate import lsystem, pipeline, profiles, spec, union
from fabricate.errors import FabricateError

MK4 = profiles.load("prusa-mk4")
SYMBOLS = "FFFGf+-&^\\/|!XY'$%"


@st.composite
def module_string(draw, depth=0):
    parts = []
    for _ in range(draw(st.integers(0, 6))):
        if depth < 2 and draw(st.integers(0, 4)) == 0:
            parts.append("[" + draw(module_string(depth=depth + 1)) + "]")
        else:
            parts.append(draw(st.sampled_from(SYMBOLS)))
    return "".join(parts)


@st.composite
def spec_text(draw):
    axiom = draw(module_string()) or "F"
    rules = [f"{p} -> {draw(module_string())}"
             for p in draw(st.lists(st.sampled_from("FXY"), min_size=0, max_size=3, unique=True))]
    n = draw(st.integers(0, 3))
    angle = draw(st.floats(-180, 180, allow_nan=False))
    step = draw(st.floats(0.5, 20))
    radius = draw(st.floats(0.05, 3))
    copies = draw(st.integers(1, 4))
    # "none" lets symmetric figures of any shape place their copies around a core
    base = draw(st.sampled_from(["auto", "none"]))
    rules_toml = ", ".join(f'"{r}"' for r in (r.replace("\\", "\\\\") for r in rules))
    axiom_toml = axiom.replace("\\", "\\\\")
    return (f'[lsystem]\naxiom = "{axiom_toml}"\niterations = {n}\nangle = {angle!r}\n'
            f"rules = [{rules_toml}]\n[turtle]\nstep = {step!r}\nradius = {radius!r}\n"
            f'[symmetry]\ncopies = {copies}\n[print]\nbase = "{base}"\n')


def check_one(text: str) -> None:
    try:
        s = spec.loads(text)
        mods = lsystem.rewrite(s.lsystem.axiom, s.lsystem.grammar, s.lsystem.iterations)
        drawn = sum(1 for m in mods if (m if isinstance(m, str) else m[0]) in "FG")
        assume(drawn * s.copies <= 60)  # small figures: a few hundred builds in CI time
        built = pipeline.build(s, MK4, None)
    except FabricateError:
        return
    r = built.report
    assert r["watertight"] and r["bodies"] == 1 and r["self_intersecting_faces"] == 0
    assert r["volume_mm3"] > 0


SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@settings(max_examples=400, **SETTINGS)
@given(spec_text())
def test_random_systems_build_or_fail_cleanly(text):
    check_one(text)


@pytest.mark.fuzz
@settings(max_examples=int(os.environ.get("FABRICATE_FUZZ_EXAMPLES", "3000")),
          **{**SETTINGS, "derandomize": False})
@given(spec_text())
def test_random_systems_long_run(text):
    check_one(text)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(st.text(max_size=200))
def test_random_text_is_a_spec_or_a_spec_error(text):
    try:
        spec.loads(text)
    except FabricateError:
        pass


@st.composite
def flat_plant(draw):
    """A bracketed plant drawn in the xy-plane (turns about z only), lying flat."""
    def body(depth):
        out = ""
        for _ in range(draw(st.integers(1, 4))):
            if depth < 1 and draw(st.booleans()):
                out += "[" + draw(st.sampled_from("+-")) + body(depth + 1) + "]"
            else:
                out += draw(st.sampled_from("FFF+-"))
        return out
    rule = "F -> " + body(0)
    n = draw(st.integers(2, 4))
    angle = draw(st.sampled_from([20.0, 22.5, 25.7, 30.0, 45.0, 60.0]))
    return (f'[lsystem]\naxiom = "F"\niterations = {n}\nangle = {angle}\nrules = ["{rule}"]\n'
            "[turtle]\nstep = 1.0\nradius = 1.0\nheading = [0, 1, 0]\nup = [0, 0, 1]\n"
            "[print]\nsize = 60\n")


def check_flat(text: str) -> None:
    """The plant cut in the parts of its union is the plant cut whole."""
    s = spec.loads(text)
    try:
        parts = pipeline.build(s, MK4, None, preview_png=False)
    except FabricateError:
        return
    keeps_z = union._keeps_z
    union._keeps_z = lambda t: False  # the union is then cut whole
    try:
        whole = pipeline.build(s, MK4, None, preview_png=False)
    finally:
        union._keeps_z = keeps_z
    a, b = parts.report, whole.report
    assert a["watertight"] and a["bodies"] == 1 and a["self_intersecting_faces"] == 0
    assert a["base"] == b["base"]
    # as another reader sees them
    read = [trimesh.Trimesh(x.mesh.vertices, x.mesh.faces, process=False) for x in (parts, whole)]
    assert read[0].is_watertight and read[0].is_winding_consistent and read[0].body_count == 1
    if a["union_attempts"] == b["union_attempts"] == 1:  # a re-roll turns capsules
        assert a["volume_mm3"] == pytest.approx(b["volume_mm3"], rel=1e-6)
        assert read[0].volume == pytest.approx(read[1].volume, rel=1e-6)


@settings(max_examples=6, **SETTINGS)
@given(text=flat_plant())
def test_flat_plants_cut_in_parts_are_the_plants_cut_whole(text):
    check_flat(text)


@pytest.mark.fuzz
@settings(max_examples=int(os.environ.get("FABRICATE_FUZZ_EXAMPLES", "3000")) // 30,
          **{**SETTINGS, "derandomize": False})
@given(text=flat_plant())
def test_flat_plants_long_run(text):
    check_flat(text)


LEAVES = ("{+f-f-f}", "{-f+f+f}", "{+f-ff-f}", "{.+f.-f.-f.}", "{&f^f^f}", "{+f-f-f-f}",
          "{-f++f++f}")


@st.composite
def leafy_plant(draw):
    """A plant with a leaf (a polygon, printed as a plate) on each branch, flat or
    pitched, at angles that often tile the plane, so that leaves meet exactly."""
    a, b = draw(st.sampled_from(LEAVES)), draw(st.sampled_from(LEAVES))
    body = draw(st.sampled_from([f"FF[+A{a}][-A{b}]FF", f"F[+A{a}]F[-A{b}]A",
                                 f"F[&A{a}]/[^A{b}]F", f"FF[+A{a}]F[-A]{b}"]))
    return (f'[lsystem]\naxiom = "A"\niterations = {draw(st.integers(2, 3))}\n'
            f"angle = {draw(st.sampled_from([22.5, 30, 36, 45, 60, 72, 90, 120]))}\n"
            f'rules = ["A -> {body}"]\n[turtle]\nstep = {draw(st.sampled_from([2, 4, 7]))}\n'
            f"radius = {draw(st.sampled_from([0.2, 0.5, 1.0]))}\n"
            "heading = [1, 0, 0]\nup = [0, 0, 1]\n")


@settings(max_examples=60, **SETTINGS)
@given(text=leafy_plant())
def test_leafy_plants_build_into_one_clean_solid(text):
    # a valid plant must build: no error is a clean outcome here (43 of 60 such
    # plants failed as "not a clean solid" before plates grew, solids.PLATE_GROWTH)
    built = pipeline.build(spec.loads(text), MK4, None, preview_png=False)
    r = built.report
    assert r["watertight"] and r["bodies"] == 1 and r["self_intersecting_faces"] == 0
    mesh = trimesh.Trimesh(built.mesh.vertices, built.mesh.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
