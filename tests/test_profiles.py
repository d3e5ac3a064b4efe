import shutil
import subprocess

import pytest

from fabricate import profiles
from fabricate.errors import ProfileError

REQUIRED = {"prusa-mk4", "bambu-x1c", "ender3-v3"}


def test_shipped_profiles_load():
    assert REQUIRED <= set(profiles.known())
    for name in profiles.known():
        p = profiles.load(name)
        assert all(x > 0 for x in p.build_volume) and p.min_feature > 0 and p.tolerance > 0


@pytest.mark.skipif(shutil.which("fabricate") is None, reason="fabricate is not installed")
def test_installed_command_finds_the_profiles(tmp_path):
    # The README's first command: `pip install .` then `fabricate ...` from anywhere.
    # An installed (not editable) package keeps the profiles as package data, which
    # importlib.resources hands out as a MultiplexedPath, not a path.
    r = subprocess.run(["fabricate", "profiles"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert REQUIRED <= {line.split()[0] for line in r.stdout.splitlines()}


def test_makers_build_volumes():
    expect = {"prusa-mk4": (250, 210, 220), "prusa-mini": (180, 180, 180),
              "bambu-x1c": (256, 256, 256), "bambu-a1-mini": (180, 180, 180),
              "ender3-v3": (220, 220, 250), "elegoo-saturn4-ultra": (218.88, 122.88, 220)}
    for name, bv in expect.items():
        assert profiles.load(name).build_volume == tuple(float(x) for x in bv)
    assert profiles.load("elegoo-saturn4-ultra").technology == "resin"
    assert profiles.load("elegoo-saturn4-ultra").filament_diameter is None


def test_fdm_profile_needs_filament_diameter(tmp_path):
    p = tmp_path / "nofil.toml"
    p.write_text("\n".join(ln for ln in (profiles._profile_dir() / "prusa-mk4.toml").read_text()
                           .splitlines() if not ln.startswith("filament_diameter")))
    with pytest.raises(ProfileError, match=r"missing key 'filament_diameter' \(required for fdm\)"):
        profiles.load(str(p))


def test_unknown_printer_lists_known_ones():
    with pytest.raises(ProfileError, match=r"unknown printer 'prusa-mk5' \(did you mean 'prusa-mk4'\?\); known printers: .*bambu-x1c"):
        profiles.load("prusa-mk5")


def test_profile_by_path_and_malformed_profile(tmp_path):
    good = tmp_path / "mine.toml"
    good.write_text((profiles._profile_dir() / "prusa-mk4.toml").read_text())
    assert profiles.load(str(good)).id == "mine"
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("build_volume = [250, 210, 220]", "build_volume = [100, 100]"))
    with pytest.raises(ProfileError, match=r"profile bad.toml: build_volume must be three positive numbers"):
        profiles.load(str(bad))
    typo = tmp_path / "typo.toml"
    typo.write_text(good.read_text().replace("tolerance", "tolerence"))
    with pytest.raises(ProfileError, match=r"unknown key 'tolerence' \(did you mean 'tolerance'\?\)"):
        profiles.load(str(typo))


def test_tolerance_must_be_finer_than_the_thinnest_strand(tmp_path):
    mk4 = profiles.load("prusa-mk4")
    assert profiles.with_tolerance(mk4, 0.2).tolerance == 0.2
    assert profiles.with_tolerance(mk4, 0.2).min_feature == mk4.min_feature
    for bad in (0.0, -0.1, 0.226, float("nan"), 0.004):
        with pytest.raises(ProfileError, match=r"^--tolerance: .* mm is outside 0.005 to 0.225 mm "
                                               r"\(half the minimum feature of Original Prusa MK4\)"):
            profiles.with_tolerance(mk4, bad)
    coarse = tmp_path / "coarse.toml"
    coarse.write_text((profiles._profile_dir() / "prusa-mk4.toml").read_text()
                      .replace("tolerance = 0.05", "tolerance = 0.5"))
    with pytest.raises(ProfileError, match=r"^profile coarse.toml: tolerance: 0.5 mm is outside"):
        profiles.load(str(coarse))


def test_an_fdm_layer_higher_than_its_nozzle_is_refused(tmp_path):
    # 50 mm layers once gave a 671 mm tall plant (its plinth, its flat cut) refused for
    # its size, not for the profile
    tall = tmp_path / "tall.toml"
    tall.write_text((profiles._profile_dir() / "prusa-mk4.toml").read_text()
                    .replace("layer_height = 0.2 ", "layer_height = 50 "))
    with pytest.raises(ProfileError, match=r"^profile tall.toml: layer_height 50 mm is more than "
                                           r"nozzle_diameter 0.4 mm; a nozzle lays layers at "
                                           r"most as high as it is wide"):
        profiles.load(str(tall))
