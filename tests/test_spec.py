import pytest

from fabricate import spec
from fabricate.errors import SpecError

from conftest import MINIMAL, write_spec


def test_minimal_defaults():
    s = spec.loads(MINIMAL, default_name="flower")
    assert s.name == "flower"
    assert s.lsystem.axiom == "F" and s.lsystem.iterations == 1
    assert s.turtle.heading == (0.0, 0.0, 1.0) and s.copies == 1
    assert s.formats == ("stl", "3mf")


def test_unknown_key_suggests_closest():
    with pytest.raises(SpecError, match=r"turtle\.radus: unknown key \(did you mean 'radius'\?\)"):
        spec.loads(MINIMAL + "[turtle]\nradus = 1\n")


def test_unknown_top_level_key_points_into_table():
    with pytest.raises(SpecError, match=r"iterations: unknown key \(did you mean 'lsystem.iterations'"):
        spec.loads("iterations = 3\n" + MINIMAL)


def test_unknown_table_suggests_closest():
    with pytest.raises(SpecError, match=r"symetry: unknown key \(did you mean 'symmetry'\?\)"):
        spec.loads(MINIMAL + "[symetry]\ncopies = 2\n")


@pytest.mark.parametrize("extra, match", [
    ('[turtle]\nstep = "long"\n', r"turtle\.step: must be a number, not a string"),
    ("[turtle]\nradius = true\n", r"turtle\.radius: must be a number, not a boolean"),
    ("[symmetry]\ncopies = 2.5\n", r"symmetry\.copies: must be an integer, not a number"),
    ("[turtle]\nheading = [0, 1]\n", r"turtle\.heading: must be a list of three numbers"),
    ("[output]\nformats = [\"obj\"]\n", r"output\.formats: unknown format 'obj'"),
])
def test_wrong_types_name_the_key(extra, match):
    with pytest.raises(SpecError, match=match):
        spec.loads(MINIMAL + extra)


@pytest.mark.parametrize("extra, match", [
    ("[turtle]\nstep = 0\n", r"turtle\.step: must be greater than 0"),
    ("[turtle]\nradius = -1\n", r"turtle\.radius: must be greater than 0"),
    ("[turtle]\nstep = nan\n", r"turtle\.step: must be a finite number"),
    ("[turtle]\nstep_scale = inf\n", r"turtle\.step_scale: must be a finite number"),
    ("[turtle]\nheading = [0, 0, 0]\n", r"turtle\.heading: must not be the zero vector"),
    ("[turtle]\nheading = [1, 0, 0]\nup = [1, 1, 0]\n", r"turtle\.up: must be perpendicular"),
    ("[symmetry]\ncopies = 0\n", r"symmetry\.copies: 0 is out of range"),
    ("[symmetry]\ncopies = 100000\n", r"symmetry\.copies: 100000 is out of range"),
])
def test_bad_values_name_the_key(extra, match):
    with pytest.raises(SpecError, match=match):
        spec.loads(MINIMAL + extra)


def test_negative_iterations():
    with pytest.raises(SpecError, match=r"lsystem\.iterations: -1 is out of range"):
        spec.loads(MINIMAL.replace("iterations = 1", "iterations = -1"))


def test_missing_required_key():
    with pytest.raises(SpecError, match=r"lsystem\.axiom: missing; it is required"):
        spec.loads("[lsystem]\niterations = 1\n")


def test_empty_axiom():
    with pytest.raises(SpecError, match=r"lsystem\.axiom: is empty"):
        spec.loads(MINIMAL.replace('axiom = "F"', 'axiom = " "'))


def test_unbalanced_axiom_names_position():
    with pytest.raises(SpecError, match=r"lsystem\.axiom: '\[' at position 2 is never closed"):
        spec.loads(MINIMAL.replace('axiom = "F"', 'axiom = "F[F"'))


def test_malformed_toml_gives_line_and_column():
    with pytest.raises(SpecError, match=r"not valid TOML: .*line 3, column"):
        spec.loads('[lsystem]\naxiom = "F"\niterations = = 2\n')


@pytest.mark.parametrize("name", ["../../x", "/etc/passwd", "a/b", ".hidden", "x..y"])
def test_unsafe_names_are_refused(name):
    with pytest.raises(SpecError, match=r"name: .* is not a plain file name"):
        spec.loads(f'name = "{name}"\n' + MINIMAL)


def test_default_name_is_sanitised(tmp_path):
    p = write_spec(tmp_path, MINIMAL, "my flower.toml")
    assert spec.load(p).name == "my_flower"


def test_missing_file(tmp_path):
    with pytest.raises(SpecError, match=r"no such spec file"):
        spec.load(tmp_path / "nope.toml")


def test_binary_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    with pytest.raises(SpecError, match=r"not a text file"):
        spec.load(p)


def test_with_iterations_overrides_and_validates():
    s = spec.loads(MINIMAL)
    assert s.with_iterations(3).lsystem.iterations == 3
    with pytest.raises(SpecError, match=r"--iterations: 99 is out of range"):
        s.with_iterations(99)
