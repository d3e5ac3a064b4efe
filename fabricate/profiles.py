"""Printer profiles (``profiles/*.toml``) and the tolerances derived from them."""

from __future__ import annotations

import importlib.util
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .errors import ProfileError, closest

TECHNOLOGIES = ("fdm", "resin")


@dataclass(frozen=True)
class Profile:
    """A printer, as read from its TOML file. Lengths in millimetres."""

    id: str                  # file stem, e.g. "prusa-mk4"
    name: str                # maker's name, e.g. "Original Prusa MK4"
    technology: str          # "fdm" | "resin"
    build_volume: tuple[float, float, float]
    nozzle_diameter: float
    layer_height: float
    min_feature: float       # thinnest strand a slicer keeps (about one extrusion width)
    tolerance: float         # max deviation of the printed surface (chord error, absorbed detail)
    max_overhang: float      # degrees from vertical a downward surface may lean unsupported
    density: float           # material, g/cm³
    filaments: int           # materials the printer can print at once (MMU, AMS)
    filament_diameter: float | None  # mm (FDM); None for resin


@dataclass(frozen=True)
class Tolerances:
    """What the geometry stages need from a profile, passed explicitly."""

    min_radius: float
    chord_error: float
    build_volume: tuple[float, float, float]

    @classmethod
    def from_profile(cls, p: Profile) -> "Tolerances":
        return cls(min_radius=p.min_feature / 2.0, chord_error=p.tolerance,
                   build_volume=p.build_volume)


_KEYS = {"name": str, "technology": str, "build_volume": list, "nozzle_diameter": float,
         "layer_height": float, "min_feature": float, "tolerance": float,
         "max_overhang": float, "density": float, "filaments": int,
         "filament_diameter": float}
_OPTIONAL = {"filament_diameter"}  # required for fdm only
# Ordinary strands keep to it (solids.MAX_SIDES sides keep facets within a tolerance t
# up to a radius of about 6,600 t, 33 mm at this one; thicker ones are refused).
MIN_TOLERANCE = 0.005


def _profile_dir() -> Path:
    """Installed profiles (package data) or, from a source checkout, ``profiles/``."""
    # fabricate._profiles is a namespace package (TOML files only): importlib.resources
    # gives a MultiplexedPath for it, whose str() is no path, so ask the import system
    # where it lives instead.
    found = importlib.util.find_spec("fabricate._profiles")
    for place in (found.submodule_search_locations or []) if found else []:
        d = Path(place)
        if any(d.glob("*.toml")):
            return d
    return Path(__file__).resolve().parent.parent / "profiles"


def known() -> list[str]:
    """Names of the shipped profiles, sorted."""
    return sorted(p.stem for p in _profile_dir().glob("*.toml"))


def load(name_or_path: str) -> Profile:
    """Load a shipped profile by name (``prusa-mk4``) or any profile file by path."""
    path = Path(name_or_path)
    if not (name_or_path.endswith(".toml") or path.is_file()):
        path = _profile_dir() / f"{name_or_path}.toml"
        if not path.is_file():
            names = known()
            raise ProfileError(f"--printer: unknown printer '{name_or_path}'"
                               f"{closest(name_or_path, names)}; known printers: "
                               f"{', '.join(names)} (or give a path to a profile .toml)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError(f"--printer: no such profile file {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"profile {path}: cannot read it ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"profile {path}: not valid TOML: {exc}") from None
    return _validate(data, path)


def _validate(data: dict[str, Any], path: Path) -> Profile:
    where = f"profile {path.name}"
    for key in data:
        if key not in _KEYS:
            raise ProfileError(f"{where}: unknown key '{key}'{closest(key, _KEYS)}; "
                               f"valid keys are {sorted(_KEYS)}")
    for key in _KEYS:
        if key not in data and key not in _OPTIONAL:
            raise ProfileError(f"{where}: missing key '{key}'")

    def number(key: str) -> float:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ProfileError(f"{where}: {key} must be a positive number, not {v!r}")
        return float(v)

    for key in ("name", "technology"):
        if not isinstance(data[key], str):
            raise ProfileError(f"{where}: {key} must be a string")
    if data["technology"] not in TECHNOLOGIES:
        raise ProfileError(f"{where}: technology '{data['technology']}' is not one of "
                           f"{list(TECHNOLOGIES)}")
    bv = data["build_volume"]
    if (not isinstance(bv, list) or len(bv) != 3
            or not all(not isinstance(x, bool) and isinstance(x, (int, float))
                       and math.isfinite(x) and x > 0 for x in bv)):
        raise ProfileError(f"{where}: build_volume must be three positive numbers [x, y, z] in mm")
    if not 0 < number("max_overhang") < 90:
        raise ProfileError(f"{where}: max_overhang must be an angle between 0 and 90 degrees")
    filaments = data["filaments"]
    if isinstance(filaments, bool) or not isinstance(filaments, int) or filaments < 1:
        raise ProfileError(f"{where}: filaments must be a whole number of at least 1")
    if data["technology"] == "fdm" and "filament_diameter" not in data:
        raise ProfileError(f"{where}: missing key 'filament_diameter' (required for fdm)")
    profile = Profile(
        id=path.stem, name=data["name"], technology=data["technology"],
        build_volume=(float(bv[0]), float(bv[1]), float(bv[2])),
        nozzle_diameter=number("nozzle_diameter"), layer_height=number("layer_height"),
        min_feature=number("min_feature"), tolerance=number("tolerance"),
        max_overhang=number("max_overhang"), density=number("density"), filaments=filaments,
        filament_diameter=number("filament_diameter") if "filament_diameter" in data else None,
    )
    if profile.technology == "fdm" and profile.layer_height > profile.nozzle_diameter:
        raise ProfileError(f"{where}: layer_height {profile.layer_height:g} mm is more than "
                           f"nozzle_diameter {profile.nozzle_diameter:g} mm; a nozzle lays "
                           "layers at most as high as it is wide (about 0.75 of it)")
    _check_tolerance(profile, profile.tolerance, f"{where}: tolerance")
    return profile


def with_tolerance(profile: Profile, tolerance: float) -> Profile:
    """``profile`` building to ``tolerance`` mm instead of its own (``--tolerance``).

    A coarser tolerance facets more coarsely and leaves out more of the detail
    smaller than it (reduce.reduce), so it builds faster; a finer one is closer.
    """
    _check_tolerance(profile, tolerance, "--tolerance")
    return replace(profile, tolerance=float(tolerance))


def _check_tolerance(profile: Profile, tolerance: float, where: str) -> None:
    # coarser than the thinnest strand's radius, the facets would cut through it
    limit = profile.min_feature / 2.0
    if not (math.isfinite(tolerance) and MIN_TOLERANCE <= tolerance <= limit):
        raise ProfileError(f"{where}: {tolerance:g} mm is outside {MIN_TOLERANCE:g} to {limit:g} mm "
                           f"(half the minimum feature of {profile.name}); choose a tolerance "
                           "in that range")
