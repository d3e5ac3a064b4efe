import pytest

from fabricate import profiles
from fabricate.errors import ProfileError

REQUIRED = {"prusa-mk4", "bambu-x1c", "ender3-v3"}


def test_shipped_profiles_load():
    assert REQUIRED <= set(profiles.known())
    for name in profiles.known():
        p = profiles.load(name)
        assert all(x > 0 for x in p.build_volume) and p.min_feature > 0 and p.tolerance > 0


def test_mk4_build_volume():
    assert profiles.load("prusa-mk4").build_volume == (250.0, 210.0, 220.0)


def test_unknown_printer_lists_known_ones():
    with pytest.raises(ProfileError, match=r"unknown printer 'prusa-mk5' \(did you mean 'prusa-mk4'\?\); known printers: .*bambu-x1c"):
        profiles.load("prusa-mk5")


def test_profile_by_path_and_malformed_profile(tmp_path):
    good = tmp_path / "mine.toml"
    good.write_text((profiles._profile_dir() / "prusa-mk4.toml").read_text())
    assert profiles.load(str(good)).id == "mine"
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ntechnology = "fdm"\nbuild_volume = [100, 100]\n'
                   'nozzle_diameter = 0.4\nlayer_height = 0.2\nmin_feature = 0.45\ntolerance = 0.02\n')
    with pytest.raises(ProfileError, match=r"profile bad.toml: build_volume must be three positive numbers"):
        profiles.load(str(bad))
    typo = tmp_path / "typo.toml"
    typo.write_text(good.read_text().replace("tolerance", "tolerence"))
    with pytest.raises(ProfileError, match=r"unknown key 'tolerence' \(did you mean 'tolerance'\?\)"):
        profiles.load(str(typo))
