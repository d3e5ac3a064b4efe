"""The build pipeline: spec and printer in, verified files out.

Each stage is a pure function of the previous stage's output; this module only
sequences them, times them and writes the files once everything is verified.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, checks, export, finish, lsystem, reduce, report, solids, turtle, union
from .errors import FabricateError, GeometryError, SpecError
from .mesh import Mesh, from_manifold
from .profiles import Profile, Tolerances
from .segments import Segments, radial_copies
from .spec import Spec

# A build that would rewrite into more modules than this is refused before it starts.
MAX_MODULES = 20_000_000
# Re-rolling the capsules whose faces came out self-intersecting (see solids.py).
MAX_ATTEMPTS = 4
ROLL_SEED = 20261215

Progress = Callable[[str, str, float], None]  # (stage, "start" | "done", seconds)


@dataclass(frozen=True)
class Built:
    """What :func:`build` produced: the verified mesh, the report, the files written."""

    mesh: Mesh
    report: dict[str, Any]
    outputs: tuple[Path, ...]


class _Stages:
    def __init__(self, progress: Progress | None) -> None:
        self.seconds: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        if self.progress:
            self.progress(name, "start", 0.0)
        t0 = time.perf_counter()
        yield
        dt = time.perf_counter() - t0
        self.seconds[name] = self.seconds.get(name, 0.0) + dt
        if self.progress:
            self.progress(name, "done", dt)


def derive(spec: Spec, max_modules: int = MAX_MODULES) -> str:
    """The rewritten module string, refused early if it would exceed ``max_modules``."""
    ls = spec.lsystem
    predicted = sum(lsystem.predict_counts(ls.axiom, ls.rules, ls.iterations).values())
    if predicted > max_modules:
        safe = max((n for n in range(ls.iterations)
                    if sum(lsystem.predict_counts(ls.axiom, ls.rules, n).values()) <= max_modules),
                   default=0)
        raise SpecError(f"lsystem.iterations: {ls.iterations} iterations would derive "
                        f"{predicted:,} modules, more than the limit of {max_modules:,}; "
                        f"use at most {safe} iterations")
    return lsystem.rewrite(ls.axiom, ls.rules, ls.iterations)


def draw(spec: Spec) -> Segments:
    """All drawn segments, every symmetry section included (what the report counts)."""
    base = turtle.interpret(derive(spec), spec.turtle, spec.lsystem.angle, spec.lsystem.iterations)
    return radial_copies(base, spec.copies)


def build(spec: Spec, profile: Profile, out_dir: Path | None,
          progress: Progress | None = None) -> Built:
    """Run the whole pipeline; write the outputs into ``out_dir`` (None: write nothing)."""
    tol = Tolerances.from_profile(profile)
    stage = _Stages(progress)
    out_dir = _prepare_out_dir(out_dir) if out_dir is not None else None

    with stage("rewrite"):
        modules = derive(spec)
    with stage("turtle"):
        base = turtle.interpret(modules, spec.turtle, spec.lsystem.angle, spec.lsystem.iterations)
        del modules
    if len(base) == 0:
        raise SpecError("lsystem: the derived string draws nothing (it has no F or G); "
                        "add an F to the axiom or the rules")
    drawn = len(base) * spec.copies
    thin = base.radius < tol.min_radius
    with stage("reduce"):
        if thin.any():
            base = replace(base, radius=np.maximum(base.radius, tol.min_radius))
        reduced = reduce.merge_chains(base)
    lo, hi = radial_copies(reduced, spec.copies).bounds()
    finish.check_fits(hi - lo, tol.build_volume, profile.name)

    with stage("union"):
        solid, mesh, verification, attempts, simplified = _solidify_verified(
            reduced, spec.copies, tol)

    rep: dict[str, Any] = {
        "name": spec.name,
        "fabricate": __version__,
        "printer": profile.id,
        "iterations": spec.lsystem.iterations,
        "segments": drawn,
        "capsules": len(reduced) * spec.copies,
        "thickened": int(thin.sum()) * spec.copies,
        "triangles": verification.triangles,
        "volume_mm3": verification.volume_mm3,
        "bbox_mm": [float(x) for x in (mesh.bounds()[1] - mesh.bounds()[0])],
        "bodies": verification.bodies,
        "genus": verification.genus,
        "watertight": verification.watertight,
        "self_intersecting_faces": verification.self_intersecting_faces,
        "simplified": simplified,
        "union_attempts": attempts,
        "spec_sha256": hashlib.sha256(spec.source.encode("utf-8")).hexdigest(),
        "seconds": {},
    }
    outputs: list[Path] = []
    if out_dir is not None:
        with stage("export"):
            files: list[tuple[Path, bytes]] = []
            if "stl" in spec.formats:
                files.append((out_dir / f"{spec.name}.stl",
                              export.stl_bytes(mesh, f"fabricate {__version__} {spec.name}")))
            if "3mf" in spec.formats:
                files.append((out_dir / f"{spec.name}.3mf", export.threemf_bytes(
                    mesh, spec.name, {"Application": f"fabricate {__version__}",
                                      "spec_sha256": rep["spec_sha256"]})))
            for path, data in files:
                export.atomic_write(path, data)
                outputs.append(path)
    rep["seconds"] = {k: round(v, 4) for k, v in stage.seconds.items()}
    rep["seconds"]["total"] = round(sum(stage.seconds.values()), 4)
    if out_dir is not None:
        path = out_dir / f"{spec.name}.report.json"
        export.atomic_write(path, report.to_json(rep))
        outputs.append(path)
    return Built(mesh, rep, tuple(outputs))


def _solidify_verified(seg: Segments, copies: int, tol: Tolerances):
    """Union, simplify, place and verify; re-roll capsules that produced bad faces.

    Returns (manifold, mesh, verification, attempts, simplified).
    """
    rng = np.random.default_rng(ROLL_SEED)
    roll = rng.uniform(0.0, 2.0 * np.pi, len(seg))
    last: checks.Verification | None = None
    for attempt in range(1, MAX_ATTEMPTS + 1):
        parts = solids.capsules(seg, tol.chord_error, roll)
        id_to_source = {p.original_id(): i for i, p in enumerate(parts)}
        exact = union.solidify(parts, copies)
        exact = finish.place(exact, tol.build_volume)
        for simplified, candidate in ((True, finish.simplify(exact, tol.chord_error)),
                                      (False, exact)):
            mesh = from_manifold(candidate, id_to_source)
            v = checks.measure(mesh)
            if v.ok:
                return candidate, mesh, v, attempt, simplified
            last = v
        # Near-coplanar facets of overlapping capsules leave float-precision folds:
        # turn the capsules involved to other angles and union again.
        involved = np.unique(mesh.source[list(v.bad_faces)])
        involved = involved[involved >= 0]
        if v.problems() != [f"{v.self_intersecting_faces} self-intersecting faces"] or not len(involved):
            break
        roll = roll.copy()
        roll[involved] = rng.uniform(0.0, 2.0 * np.pi, len(involved))
    assert last is not None
    raise GeometryError("the union is not a clean solid: " + "; ".join(last.problems()))


def _prepare_out_dir(out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise FabricateError(f"--out: {out_dir} is a file, not a folder; give a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FabricateError(f"--out: cannot create folder {out_dir} ({exc.strerror})") from None
    probe = out_dir / ".fabricate-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise FabricateError(f"--out: cannot write into {out_dir} ({exc.strerror})") from None
    return out_dir
