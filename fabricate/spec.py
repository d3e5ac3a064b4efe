"""Load and validate a spec (TOML, contract v1) into a frozen :class:`Spec`.

Validation happens once, here: every later stage can trust its input. Each
error names the key (``turtle.radius``), rule or position, and unknown keys
suggest the closest valid one.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .errors import SpecError, closest
from .expr import FUNCTIONS, constant
from .colors import COLOR_BY, DEFAULT_PALETTE, parse_palette
from .finish import BASES, ISLANDS
from .lsystem import Grammar, Modules, parse_axiom, parse_grammar

FORMATS = ("stl", "3mf")
MAX_COPIES = 360
# An output name becomes a file name next to the outputs: keep it a plain stem.
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


@dataclass(frozen=True)
class LSystem:
    axiom: Modules
    iterations: int | None  # None: "auto", iterate while segments stay >= turtle.min_step
    angle: float
    grammar: Grammar
    seed: int
    constants: dict[str, float]


@dataclass(frozen=True)
class Turtle:
    step: float
    step_scale: float
    radius: float
    width_scale: float
    heading: tuple[float, float, float]
    up: tuple[float, float, float]
    tropism: tuple[float, float, float]
    elasticity: float
    min_step: float


@dataclass(frozen=True)
class Spec:
    name: str
    lsystem: LSystem
    turtle: Turtle
    copies: int
    size: float  # largest dimension after scaling, mm; 0 keeps the drawn size
    base: str    # "none" | "flat" | "plinth" | "auto"
    islands: str  # "error" | "drop"
    formats: tuple[str, ...]
    color_by: str  # "depth" | "section" | "none"
    palette: tuple[tuple[int, int, int], ...]
    source: str  # the spec's text, for the report's hash

    def with_iterations(self, iterations: int | None) -> "Spec":
        """The same spec rewritten ``iterations`` times (None: auto), the CLI's ``--iterations``."""
        if iterations is not None:
            _check_iterations(iterations, "--iterations")
        elif self.turtle.min_step <= 0:
            raise SpecError("--iterations auto needs turtle.min_step > 0")
        return replace(self, lsystem=replace(self.lsystem, iterations=iterations))


# key -> default; a default of ... means required.
_SCHEMA: dict[str, dict[str, Any]] = {
    "": {"name": None},
    "lsystem": {"axiom": ..., "iterations": ..., "angle": 90.0, "seed": 0, "rules": [],
                "ignore": "", "define": {}},
    "turtle": {"step": 10.0, "step_scale": 1.0, "radius": 1.0, "width_scale": 0.7,
               "heading": [0.0, 0.0, 1.0], "up": [1.0, 0.0, 0.0],
               "tropism": [0.0, 0.0, -1.0], "elasticity": 0.0, "min_step": 0.0},
    "symmetry": {"copies": 1},
    "print": {"size": 0.0, "base": "auto", "islands": "error"},
    "output": {"formats": list(FORMATS), "color_by": "depth", "palette": None},
}
MAX_ITERATIONS = 64
DEFAULT_PALETTE_RGB = parse_palette(list(DEFAULT_PALETTE))


def load(path: str | Path) -> Spec:
    """Read and validate the spec at ``path``.

    Raises
    ------
    SpecError
        The file is missing, not TOML, or breaks the contract; the message names
        the key, rule or position and what to do.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a folder, not a spec file") from None
    except OSError as exc:
        raise SpecError(f"{path}: cannot read spec file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not a text file (byte {exc.start} is not UTF-8); "
                        "a spec is a TOML text file") from None
    if "\x00" in text:
        raise SpecError(f"{path}: not a text file (it holds NUL bytes); a spec is a TOML text file")
    return loads(text, default_name=path.stem)


def loads(text: str, default_name: str = "spec") -> Spec:
    """Validate spec ``text``; ``default_name`` is used when the spec has no ``name``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"spec is not valid TOML: {exc}") from None
    values = _read_tables(data)

    name = values[""]["name"]
    if name is None:
        name = re.sub(r"[^A-Za-z0-9._-]", "_", default_name).lstrip("._") or "spec"
    else:
        name = _string(name, "name")
        if not _SAFE_NAME.match(name) or ".." in name:
            raise SpecError(
                f"name: {name!r} is not a plain file name; use letters, digits, '.', '_' "
                "and '-' only (outputs are always written inside the output folder)")

    ls = values["lsystem"]
    constants = _defines(ls["define"])
    axiom_text = _string(ls["axiom"], "lsystem.axiom")
    if not axiom_text.strip():
        raise SpecError("lsystem.axiom: is empty; give the starting string, e.g. axiom = \"F\"")
    axiom = parse_axiom(axiom_text, constants)
    if ls["iterations"] == "auto":
        iterations = None
    else:
        iterations = _int(ls["iterations"], "lsystem.iterations")
        _check_iterations(iterations, "lsystem.iterations")
    rules_raw = ls["rules"]
    if not isinstance(rules_raw, list) or not all(isinstance(r, str) for r in rules_raw):
        raise SpecError("lsystem.rules: must be a list of strings such as \"F -> F[+F]F\"")
    ignore = _string(ls["ignore"], "lsystem.ignore")
    lsystem = LSystem(
        axiom=axiom,
        iterations=iterations,
        angle=_float(ls["angle"], "lsystem.angle"),
        grammar=parse_grammar(rules_raw, constants, "".join(ignore.split())),
        seed=_int(ls["seed"], "lsystem.seed"),
        constants=constants,
    )

    tu = values["turtle"]
    heading = _vector(tu["heading"], "turtle.heading")
    up = _vector(tu["up"], "turtle.up")
    h, u = _unit(heading), _unit(up)
    if abs(sum(a * b for a, b in zip(h, u))) > 1e-6:
        raise SpecError("turtle.up: must be perpendicular to turtle.heading "
                        f"(heading {list(heading)}, up {list(up)})")
    turtle = Turtle(
        step=_positive(tu["step"], "turtle.step"),
        step_scale=_positive(tu["step_scale"], "turtle.step_scale"),
        radius=_positive(tu["radius"], "turtle.radius"),
        width_scale=_positive(tu["width_scale"], "turtle.width_scale"),
        heading=h,
        up=u,
        tropism=_vector(tu["tropism"], "turtle.tropism", allow_zero=True),
        elasticity=_float(tu["elasticity"], "turtle.elasticity"),
        min_step=_nonnegative(tu["min_step"], "turtle.min_step"),
    )
    if iterations is None and turtle.min_step <= 0:
        raise SpecError('lsystem.iterations: "auto" needs turtle.min_step > 0 (iterate until '
                        "the shortest segment would fall below it)")

    copies = _int(values["symmetry"]["copies"], "symmetry.copies")
    if not 1 <= copies <= MAX_COPIES:
        raise SpecError(f"symmetry.copies: {copies} is out of range; use 1 to {MAX_COPIES}")

    formats = values["output"]["formats"]
    if (not isinstance(formats, list) or not formats
            or not all(isinstance(f, str) for f in formats)):
        raise SpecError(f"output.formats: must be a non-empty list out of {list(FORMATS)}")
    for f in formats:
        if f not in FORMATS:
            raise SpecError(f"output.formats: unknown format '{f}'{closest(f, FORMATS)}; "
                            f"valid formats are {list(FORMATS)}")
    size = _nonnegative(values["print"]["size"], "print.size")
    base = _choice(values["print"]["base"], "print.base", BASES)
    islands = _choice(values["print"]["islands"], "print.islands", ISLANDS)
    color_by = _choice(values["output"]["color_by"], "output.color_by", COLOR_BY)
    palette = (DEFAULT_PALETTE_RGB if values["output"]["palette"] is None
               else parse_palette(values["output"]["palette"]))
    return Spec(name, lsystem, turtle, copies, size, base, islands,
                tuple(dict.fromkeys(formats)), color_by, palette, text)


def _choice(v: Any, key: str, choices: tuple[str, ...]) -> str:
    s = _string(v, key)
    if s not in choices:
        raise SpecError(f"{key}: '{s}' is not one of {list(choices)}{closest(s, choices)}")
    return s


def _defines(table: Any) -> dict[str, float]:
    """``[lsystem.define]``: numbers, or expressions over the constants defined before them."""
    if not isinstance(table, dict):
        raise SpecError("lsystem.define: must be a table of name = number")
    out: dict[str, float] = {}
    for key, v in table.items():
        where = f"lsystem.define.{key}"
        if not key.isidentifier() or key in FUNCTIONS or key in ("and", "or", "not"):
            raise SpecError(f"{where}: '{key}' cannot be a constant name (use letters, digits "
                            "and _, not a function name)")
        if isinstance(v, str):
            out[key] = constant(v, out, where)
        else:
            out[key] = _float(v, where)
    return out


def _check_iterations(n: int, key: str) -> None:
    if not 0 <= n <= MAX_ITERATIONS:
        raise SpecError(f"{key}: {n} is out of range; use 0 to {MAX_ITERATIONS}")


def _read_tables(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Split the TOML document into known tables, rejecting unknown keys."""
    tables = [t for t in _SCHEMA if t]
    top_keys = list(_SCHEMA[""]) + tables
    out: dict[str, dict[str, Any]] = {t: {} for t in _SCHEMA}
    for key, value in data.items():
        if key in _SCHEMA[""]:
            out[""][key] = value
        elif key in tables:
            if not isinstance(value, dict):
                raise SpecError(f"{key}: must be a table ([{key}])")
            for sub, v in value.items():
                if sub not in _SCHEMA[key]:
                    raise SpecError(f"{key}.{sub}: unknown key{closest(sub, _SCHEMA[key])}; "
                                    f"valid keys in [{key}] are {sorted(_SCHEMA[key])}")
                out[key][sub] = v
        else:
            nested = [f"{t}.{k}" for t in tables for k in _SCHEMA[t] if k == key]
            hint = f" (did you mean '{nested[0]}'?)" if nested else closest(key, top_keys)
            raise SpecError(f"{key}: unknown key{hint}; valid top-level keys are {top_keys}")
    for table, keys in _SCHEMA.items():
        for key, default in keys.items():
            if key not in out[table]:
                full = f"{table}.{key}" if table else key
                if default is ...:
                    raise SpecError(f"{full}: missing; it is required")
                out[table][key] = default
    return out


def _string(v: Any, key: str) -> str:
    if not isinstance(v, str):
        raise SpecError(f"{key}: must be a string, not {_kind(v)}")
    return v


def _int(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SpecError(f"{key}: must be an integer, not {_kind(v)}")
    return v


def _float(v: Any, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(f"{key}: must be a number, not {_kind(v)}")
    if not math.isfinite(v):
        raise SpecError(f"{key}: must be a finite number, not {v}")
    return float(v)


def _positive(v: Any, key: str) -> float:
    x = _float(v, key)
    if x <= 0:
        raise SpecError(f"{key}: must be greater than 0, not {v}")
    return x


def _nonnegative(v: Any, key: str) -> float:
    x = _float(v, key)
    if x < 0:
        raise SpecError(f"{key}: must be 0 or more, not {v}")
    return x


def _vector(v: Any, key: str, allow_zero: bool = False) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise SpecError(f"{key}: must be a list of three numbers, such as [0, 0, 1]")
    x, y, z = (_float(c, key) for c in v)
    if not allow_zero and x * x + y * y + z * z < 1e-18:
        raise SpecError(f"{key}: must not be the zero vector")
    return (x, y, z)


def _unit(v: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(sum(c * c for c in v))
    return (v[0] / n, v[1] / n, v[2] / n)


def _kind(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(v), type(v).__name__)
