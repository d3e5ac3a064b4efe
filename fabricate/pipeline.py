"""The build pipeline: spec and printer in, verified files out.

Each stage is a pure function of the previous stage's output; this module only
sequences them, times them and writes the files once everything is verified.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import (__version__, analysis, checks, colors, export, finish, heap, instances,
               lsystem, materials, preview, reduce, report, solids, symmetry, turtle, union)
from .errors import FabricateError, GeometryError, SpecError, TooLarge
from .mesh import (GRID, Mesh, Sources, built_behind, collapse_near, collapse_short,
                   flat_bed, from_manifold, from_pieces, to_manifold)
from .profiles import Profile, Tolerances
from .segments import Polygons, Segments, radial_copies, radial_polygons
from .spec import MAX_ITERATIONS, Spec

# A build that would rewrite into more modules than this is refused before it starts.
MAX_MODULES = 20_000_000
# ... and one that would draw more segments than this, before any solid is built
# (memory for the segment arrays and the reduction's candidate pairs) ...
MAX_SEGMENTS = 2_000_000
# ... and one left with more capsules than this once reduced (the union's cost).
MAX_CAPSULES = 60_000
# A shared plan that unions more capsules one by one than this is made again with runs
# merged within placements only (see _shared_plan).
LONE_CAPSULES = 4
# Re-rolling the capsules whose faces came out self-intersecting (see solids.py).
MAX_ATTEMPTS = 6
# ... of which the first ones may union shared sub-structures once each (instances.py).
SHARED_ATTEMPTS = 2
# Plates are grown again at most this many times (by solids.PLATE_GROWTH each) where
# they meet in defects that stay.
PLATE_REGROWTHS = 2
ROLL_SEED = 20261215
# Defects left by rounding are mended by merging vertices closer than these shares
# of the tolerance (mesh.collapse_near): radius 0 removes only fins (thin pockets
# rounded shut, seen as non-manifold edges), then 1 µm at 0.05 mm, fins again (a
# merge can close a pocket), 4 µm.
MEND_RADII = (0.0, 0.02, 0.0, 0.08)
# Polygons print as plates this many minimum features thick: a leaf tilted against
# the layers then still gets two perimeters.
PLATE_FEATURES = 2.0

# (stage, "start" | "done", seconds), or ("fit", "again", the scale of the next build
# relative to the one just thrown away)
Progress = Callable[[str, str, float], None]


@dataclass(frozen=True)
class Built:
    """What :func:`build` produced: the verified mesh, the report, the files written."""

    mesh: Mesh
    report: dict[str, Any]
    outputs: tuple[Path, ...]
    preview: bytes | None = None  # the PNG, when rendered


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


def derive(spec: Spec, max_modules: int = MAX_MODULES) -> tuple[lsystem.Modules, int]:
    """The rewritten module string and the iteration count it took.

    With ``iterations = "auto"`` rewriting stops before the shortest drawn
    segment would fall below ``turtle.min_step`` (or the module limit be passed).
    """
    ls = spec.lsystem
    if ls.iterations is not None:
        if ls.grammar.plain and isinstance(ls.axiom, str):
            _guard_segments(spec, ls.iterations)
        return lsystem.rewrite(ls.axiom, ls.grammar, ls.iterations, ls.seed, max_modules), \
            ls.iterations
    gen = lsystem.derivations(ls.axiom, ls.grammar, ls.seed, max_modules)
    mods, n = next(gen), 0
    if _shortest_step(mods, spec, 0) < spec.turtle.min_step:
        raise SpecError(f"turtle.min_step: {spec.turtle.min_step:g} mm is longer than the "
                        "axiom's own segments; lower it")
    while n < MAX_ITERATIONS:
        try:
            nxt = next(gen)
        except lsystem.GrowthLimit:
            break
        if _shortest_step(nxt, spec, n + 1) < spec.turtle.min_step:
            break
        mods, n = nxt, n + 1
    return mods, n


def _drawn(counts: dict[str, int], copies: int) -> int:
    return (counts.get("F", 0) + counts.get("G", 0)) * copies


def _guard_segments(spec: Spec, iterations: int) -> None:
    """Refuse a D0L system that would draw too many segments, before rewriting it."""
    ls = spec.lsystem
    drawn = _drawn(lsystem.predict_counts(ls.axiom, ls.grammar, iterations), spec.copies)
    if drawn > MAX_SEGMENTS:
        safe = max((n for n in range(iterations) if _drawn(
            lsystem.predict_counts(ls.axiom, ls.grammar, n), spec.copies) <= MAX_SEGMENTS),
            default=0)
        raise SpecError(f"lsystem.iterations: {iterations} iterations would draw {drawn:,} "
                        f"segments, more than the limit of {MAX_SEGMENTS:,}; use at most "
                        f"{safe} iterations")


def _shortest_step(mods: lsystem.Modules, spec: Spec, n: int) -> float:
    """Length of the shortest F/G the turtle would draw from ``mods`` at iteration ``n``."""
    bare = spec.turtle.step * spec.turtle.step_scale ** n
    if isinstance(mods, str):
        return bare if ("F" in mods or "G" in mods) else float("inf")
    lengths = [abs(a[0]) if a else bare for s, a in mods if s == "F" or s == "G"]
    return min(lengths, default=float("inf"))


# Builds tried with ``fit``: the first scaled by the drawn figure's box, each later one
# further by how far the finished model (its base, its orientation) still overshot.
FIT_ATTEMPTS = 3


def build(spec: Spec, profile: Profile, out_dir: Path | None,
          progress: Progress | None = None, fit: bool = False, orient: bool = False,
          multi_material: bool = False, preview_png: bool = True) -> Built:
    """Run the whole pipeline; write the outputs into ``out_dir`` (None: write nothing).

    ``fit`` scales a model that is too large for the build volume down to fit;
    ``orient`` lays it on the side with the least overhang; ``multi_material`` writes
    the 3MF as one closed volume per colour; ``preview_png`` renders ``<name>.png``
    (also the 3MF's thumbnail).
    """
    shrink = 1.0
    for attempt in range(FIT_ATTEMPTS):
        try:
            return _build(spec, profile, out_dir, progress, fit, orient, multi_material,
                          preview_png, shrink)
        except TooLarge as e:
            if not fit or attempt == FIT_ATTEMPTS - 1:
                raise
            # what the figure's box did not show: a plinth's disc wider than a thin
            # figure, an orientation that stood it up. The base does not scale with
            # the figure, so the overshoot is removed in one step or two.
            room = np.asarray(profile.build_volume, dtype=np.float64) - FIT_SPARE
            again = float(np.min(room / np.maximum(e.size, 1e-12)))
            shrink *= again
            if progress:  # the stages run again: say why
                progress("fit", "again", again)
    raise AssertionError("unreachable")


# What ``fit`` leaves free of the build volume on each axis (mm).
FIT_SPARE = 1.0


def _build(spec: Spec, profile: Profile, out_dir: Path | None, progress: Progress | None,
           fit: bool, orient: bool, multi_material: bool, preview_png: bool,
           shrink: float) -> Built:
    """:func:`build`, with the figure scaled ``shrink`` times further where ``fit``."""
    heap.share_arenas()  # before the build's threads allocate
    heap.keep_freed()
    tol = Tolerances.from_profile(profile)
    stage = _Stages(progress)
    out_dir = _prepare_out_dir(out_dir) if out_dir is not None else None
    if out_dir is not None:
        # before this build stages its own (the STL is written while it is checked)
        export.remove_stale_parts(out_dir, spec.name)

    with stage("rewrite"):
        modules, iterations = derive(spec)
    with stage("turtle"):
        base, poly = turtle.interpret(modules, spec.turtle, spec.lsystem.angle, iterations)
        del modules
    if len(base) * spec.copies > MAX_SEGMENTS:
        raise SpecError(f"lsystem.iterations: the figure draws {len(base) * spec.copies:,} "
                        f"segments, more than the limit of {MAX_SEGMENTS:,}; use fewer iterations")
    if len(base) == 0 and len(poly) == 0:
        raise SpecError("lsystem: the derived string draws nothing (it has no F or G); "
                        "add an F to the axiom or the rules")
    drawn = len(base) * spec.copies
    with stage("reduce"):
        scale = 1.0
        if spec.size > 0:
            scale = fit_scale(base, poly, spec.copies, spec.size, tol.min_radius)
            base, poly = base.scaled(scale), poly.scaled(scale)
        if fit:
            lo, hi = _bounds(replace(base, radius=np.maximum(base.radius, tol.min_radius)),
                             poly, spec.copies)
            room = np.asarray(tol.build_volume, dtype=np.float64)
            room[2] -= _plinth_rise(hi - lo, spec.base, orient, profile)
            ratio = float(np.min(room / np.maximum(hi - lo, 1e-12)))
            if ratio < 1.0:
                # scale down so the thickened model fits the bed with a millimetre to spare
                target = float(np.max(hi - lo)) * ratio - FIT_SPARE
                f = fit_scale(base, poly, spec.copies, target, tol.min_radius)
                base, poly, scale = base.scaled(f), poly.scaled(f), scale * f
            if shrink < 1.0:
                base, poly, scale = base.scaled(shrink), poly.scaled(shrink), scale * shrink
        thinnest_before = float(2.0 * base.radius.min()) if len(base) else None
        thin = base.radius < tol.min_radius
        if thin.any():
            base = replace(base, radius=np.maximum(base.radius, tol.min_radius))
        # colour regions are rebuilt from every capsule's solid (materials.regions)
        sharing = isinstance(spec.lsystem.axiom, str) and not multi_material
        # the plates (solids.plate_groups) and the placements of shared sub-structures
        # are read off the drawn segments on a thread of their own while those are
        # reduced (numpy and scipy let go of the GIL; flower n = 7: 0.13 s of fits that
        # ran after the reduction's 0.43 s; the bush: 0.15 s of plates, most of it
        # importing scipy's graphs)
        with ThreadPoolExecutor(1) as pool:
            ahead = pool.submit(_leaves_and_placements, spec, iterations, base, poly, sharing)
            plan_r = reduce.reduce(base, tol.chord_error)
            leaves, placed = ahead.result()
            shared = None
            if placed is not None:
                plan_r, shared = _shared_plan(base, tol, spec.copies, placed, plan_r)
            reduced = plan_r.segments
    # A figure drawn wholly on the axis the copies turn about is the same round solid in
    # every copy: turned, its polygons would only cut each other into slivers (120
    # copies of one stem took 12.4 s and left 42,434 triangles, 360 copies were stopped
    # after 300 s), so it is built once. The report still counts every copy's capsules.
    copies = 1 if not len(poly) and _on_axis_at_all(reduced).all() else spec.copies
    if len(reduced) * spec.copies > MAX_CAPSULES:
        raise SpecError(f"lsystem.iterations: the figure keeps {len(reduced) * spec.copies:,} "
                        f"capsules after reduction, more than the limit of {MAX_CAPSULES:,}; "
                        "use fewer iterations, or a coarser --tolerance")
    lo, hi = _bounds(reduced, poly, spec.copies)
    finish.check_fits(hi - lo, tol.build_volume, profile.name)
    check_faceting(reduced, tol.chord_error)

    plan = _Plan(islands=spec.islands, base=spec.base, orient=orient,
                 max_overhang=profile.max_overhang, near_bed=profile.nozzle_diameter,
                 cut=min(profile.layer_height, profile.min_feature / 2.0),
                 plinth_height=_plinth_height(profile), overlap=profile.min_feature,
                 printer=profile.name)
    # the colours, preview and 3MF are made on a thread of their own, from the whole
    # as soon as it is placed: while its checks run (see _Products)
    spec_hash = hashlib.sha256(spec.source.encode("utf-8")).hexdigest()
    products = _Products(spec, spec_hash, reduced, poly, preview_png,
                         out_dir if "3mf" in spec.formats else None,
                         out_dir if "stl" in spec.formats else None,
                         (profile.max_overhang, profile.nozzle_diameter))
    try:
        with stage("union"):
            mesh, verification, attempts, info = _solidify_verified(
                reduced, plan_r.facets, poly, copies, tol,
                plate_thickness(tol), plan, whole=multi_material,
                shared=shared, leaves=leaves,
                ahead=None if multi_material else products.start)
        low, high = mesh.bounds()
        size = high - low
        finish.check_fits(size, tol.build_volume, profile.name)
        with stage("color"):
            parts_3mf = None
            merged, margin = 0, None
            if multi_material:
                keys = colors.part_keys(reduced, poly, spec.color_by, info["plate_owner"])
                colours, merged = materials.groups(keys, spec.color_by, copies,
                                                   profile.filaments)
                parts_3mf, margin = _colour_parts(info["recipe"], keys, spec.color_by, colours,
                                                  copies, mesh, info["ops"], tol)
            made = products.of(mesh, info["plate_owner"], parts_3mf)
            tri_color, color_keys, palette = made.colours.result()
        with stage("analysis"):
            over, contact = made.underside.result()
        rep: dict[str, Any] = {
            "name": spec.name,
            "fabricate": __version__,
            "printer": profile.id,
            "tolerance_mm": profile.tolerance,
            "iterations": iterations,
            "segments": drawn,
            "polygons": len(poly) * spec.copies,
            "scale": scale,
            "capsules": len(reduced) * spec.copies,
            "reduction": {"merged": plan_r.merged * spec.copies,
                          "buried": plan_r.buried * spec.copies,
                          "absorbed": plan_r.absorbed * spec.copies,
                          "facet_share": plan_r.facet_share},
            "shared": info["shared"],
            "core_radius_mm": info.get("core_radius"),
            "thickened": int(thin.sum()) * spec.copies,
            "triangles": verification.triangles,
            "volume_mm3": verification.volume_mm3,
            **analysis.material(verification.volume_mm3, profile.density,
                                profile.filament_diameter),
            "bbox_mm": [float(x) for x in size],
            "thinnest_strand_mm": {
                "drawn": thinnest_before,
                "printed": float(2.0 * reduced.radius.min()) if len(reduced) else None},
            "base": info["base"],
            "base_contact_mm2": contact,
            "orientation_deg": list(info["orientation"]),
            "islands_dropped": info["dropped"],
            "islands_dropped_mm3": info["dropped_volume"],
            "overhang_mm2": over.area_mm2,
            "overhang_percent": over.percent,
            "supports_needed": over.supports_needed,
            "color_by": spec.color_by,
            "colors": len(color_keys),
            "palette": ["#%02x%02x%02x" % c for c in palette],
            "multi_material_parts": len(parts_3mf) if parts_3mf is not None else 0,
            "colors_merged": merged,
            "multi_material_margin_mm": margin,
            "bodies": verification.bodies,
            "genus": verification.genus,
            "watertight": verification.watertight,
            "self_intersecting_faces": verification.self_intersecting_faces,
            "union_attempts": attempts,
            "defects_mended": info["mended_faces"],
            "spec_sha256": spec_hash,
            "seconds": {},
        }
        outputs: list[Path] = []
        if out_dir is not None:
            with stage("export"):
                with export.Publication() as files:
                    for staged in _files(spec, out_dir, made.stl,
                                         made.png if preview_png else None, made.threemf):
                        files.adopt(staged)
                outputs += files.paths
        png = None
        if preview_png:
            with stage("preview"):  # drawn by now where the files were written
                png = made.png.result()
        rep["seconds"] = {k: round(v, 4) for k, v in stage.seconds.items()}
        rep["seconds"]["total"] = round(sum(stage.seconds.values()), 4)
        if out_dir is not None:
            path = out_dir / f"{spec.name}.report.json"
            export.atomic_write(path, report.to_json(rep))
            outputs.append(path)
        return Built(mesh, rep, tuple(outputs), png)
    finally:
        products.close()
        heap.release()  # what the build kept for reuse (see heap.keep_freed)


@dataclass(frozen=True)
class _Made:
    colours: Future  # (tri_color (f,) int64, colour keys (k,) int64, palette [(r, g, b)])
    png: Future  # bytes, or None without a preview
    threemf: Future  # export.Staged: the 3MF written under a temporary name; or None
    underside: Future  # (analysis.Overhang, bed contact mm²): see analysis.underside
    stl: Future  # export.Staged: the STL written under a temporary name; or None


class _Products:
    """The colours, preview, 3MF, underside analysis and STL of a mesh, made on
    threads of their own.

    Started with the whole as soon as it is placed and its topology counted clean
    (:meth:`start`), they are made while its crossing tests run: those leave part
    of two cores idle, and numpy and ISA-L let go of the GIL for most of their work
    (flower n = 6, when lib3mf wrote the 3MF: 0.7 s of preview and 2.7 s of 3MF,
    otherwise after the checks). :meth:`of` gives those of the mesh built, starting
    them again where mending or a re-roll changed the mesh; work for a mesh left
    behind stops at its next step. The preview is drawn on a second thread, beside
    the 3MF's model, whose thumbnail is shrunk from it as the package's last entry:
    made one after the other beside the checks, the 3MF was the last of the build's
    work, on one core (flower n = 7: 1.3 s; n = 5, the picture last: 0.2 s). The
    underside's analysis and the STL come first on the second thread
    (:meth:`_measure`). The STL and the 3MF are staged in the output folder on their
    threads, and removed at :meth:`close` unless the build published them (written at
    the end, the flower n = 7's 3MF took 0.085 s of it).
    """

    def __init__(self, spec: Spec, spec_hash: str, seg: Segments, poly: Polygons, png: bool,
                 threemf: Path | None, stl: Path | None,
                 underside: tuple[float, float]) -> None:
        self._pool, self._spec, self._hash = ThreadPoolExecutor(1), spec, spec_hash
        self._drawing = ThreadPoolExecutor(1)
        self._seg, self._poly, self._png = seg, poly, png
        # the folders the 3MF and the STL are written into (None: none);
        # (max overhang °, near bed mm)
        self._threemf_folder, self._stl_folder = threemf, stl
        self._underside = underside
        self._staged: list[export.Staged] = []  # removed at close unless published
        self._mesh: Mesh | None = None
        self._made: _Made | None = None

    def start(self, mesh: Mesh | None, plate_owner: np.ndarray,
              parts: list[tuple[int, Mesh]] | None = None) -> None:
        """Make the products of ``mesh`` (``plate_owner``: see solids.plates; ``parts``:
        the multi-material 3MF's, or None); None: stop making those started last."""
        self._mesh = mesh
        self._made = made = None if mesh is None else _Made(*(Future() for _ in range(5)))
        if mesh is not None:
            # the underside and STL first on the drawing thread: they need no colours,
            # and the STL written early is freed early (flower n = 7: peaks 788-885 ->
            # 721-797 MB, the time the same)
            self._drawing.submit(self._measure, mesh, made)
            self._pool.submit(self._make, mesh, plate_owner, parts, made)

    def of(self, mesh: Mesh, plate_owner: np.ndarray,
           parts: list[tuple[int, Mesh]] | None = None) -> _Made:
        """The products of ``mesh``: those made ahead if they are its, else started now."""
        if self._mesh is not mesh or self._made is None:
            self.start(mesh, plate_owner, parts)
        assert self._made is not None
        return self._made

    def close(self) -> None:
        """Make nothing more (the build is done or failed); wait for the threads."""
        self._mesh = self._made = None
        self._pool.shutdown(wait=True)
        self._drawing.shutdown(wait=True)
        for staged in self._staged:
            staged.discard()

    def _make(self, mesh: Mesh, plate_owner: np.ndarray,
              parts: list[tuple[int, Mesh]] | None, made: _Made) -> None:
        spec = self._spec
        mine = [made.colours, made.png, made.threemf]  # the futures set on this thread
        try:
            if self._mesh is not mesh:
                return
            keys = colors.part_keys(self._seg, self._poly, spec.color_by, plate_owner)
            tri_color, color_keys, _ = colors.compact(
                colors.triangle_keys(mesh, keys, spec.color_by))
            palette = [spec.palette[int(k) % len(spec.palette)] for k in color_keys]
            made.colours.set_result((tri_color, color_keys, palette))
            if self._mesh is not mesh:
                return
            rgb = np.asarray(palette, dtype=np.uint8)[tri_color]
            thumb: Callable[[], bytes] | None = None
            if self._png and self._threemf_folder is not None:
                # drawn beside the 3MF's model at every size: for smaller meshes the
                # two had been made one after the other, the picture last, alone on
                # a core at the build's end (flower n = 5: 2.456 -> 2.411 s and peaks
                # 326-361 -> 308-338 MB, 10 rounds; measured before the STL and the
                # underside went to the drawing thread, it gained nothing)
                mine.remove(made.png)
                shrunk: Future = Future()
                self._drawing.submit(self._draw, mesh, rgb, made.png, shrunk)
                thumb = shrunk.result
            else:
                made.png.set_result(preview.render(mesh, rgb) if self._png else None)
            if self._mesh is not mesh:
                return
            made.threemf.set_result(self._stage(self._threemf_folder, ".3mf", lambda: [
                _threemf(spec, mesh, tri_color, palette, parts, thumb, self._hash)]))
        except BaseException as e:  # raised where the build asks for the product
            for f in mine:
                if not f.done():
                    f.set_exception(e)

    def _measure(self, mesh: Mesh, made: _Made) -> None:
        """The underside's analysis and the STL, from one computation of the faces'
        areas and normals, the STL written a chunk of faces at a time under a
        temporary name in the output folder: made here, beside the checks, they had
        been the build's last work on one core (flower n = 7: 0.45 s, then 0.3 s of
        writing), and the whole STL in memory (113 MB) was the build's peak."""
        if self._mesh is not mesh:
            made.underside.cancel()
            made.stl.cancel()
            return
        try:
            shape = mesh.areas_normals()
            made.underside.set_result(analysis.underside(mesh, *self._underside, shape))
            made.stl.set_result(self._stage(self._stl_folder, ".stl", lambda: export.stl_chunks(
                mesh, f"fabricate {__version__} {self._spec.name}", shape[1])))
        except BaseException as e:
            for f in (made.underside, made.stl):
                if not f.done():
                    f.set_exception(e)

    def _stage(self, folder: Path | None, suffix: str,
               chunks: Callable[[], Iterable[bytes]]) -> export.Staged | None:
        """The output ``<name><suffix>`` of ``chunks()`` staged in ``folder`` (None:
        not made), to be removed at :meth:`close` unless the build publishes it."""
        if folder is None:
            return None
        staged = export.stage(folder / f"{self._spec.name}{suffix}", chunks())
        self._staged.append(staged)
        return staged

    def _draw(self, mesh: Mesh, rgb: np.ndarray, png: Future, shrunk: Future) -> None:
        """The preview's PNG and the 3MF's thumbnail, shrunk from the picture itself
        (not from its PNG)."""
        if self._mesh is not mesh:  # left behind: the 3MF waiting for it stops too
            shrunk.cancel()
            png.cancel()
            return
        try:
            pic = preview.picture(mesh, rgb)
            shrunk.set_result(preview.thumbnail(pic))
            png.set_result(preview.png(pic))
        except BaseException as e:
            for f in (shrunk, png):
                if not f.done():
                    f.set_exception(e)


def _files(spec: Spec, out_dir: Path, stl: Future, png: Future | None,
           threemf: Future) -> Iterator[export.Staged]:
    """Every output file staged under its temporary name: the STL and the 3MF already
    on their threads, the preview here, as soon as it is made."""
    if "stl" in spec.formats:
        yield stl.result()
    if "3mf" in spec.formats:
        yield threemf.result()
    drawn = png.result() if png is not None else None
    if drawn is not None:
        yield export.stage(out_dir / f"{spec.name}.png", [drawn])


def _threemf(spec: Spec, mesh: Mesh, tri_color: np.ndarray, palette: list[tuple[int, int, int]],
             parts: list[tuple[int, Mesh]] | None, thumb: Callable[[], bytes] | None,
             spec_hash: str) -> bytearray:
    """The 3MF's bytes: the mesh with its triangle colours, or one part per colour,
    with ``thumb()`` (PNG) as its thumbnail."""
    meta = {"Application": f"fabricate {__version__}", "spec_sha256": spec_hash}
    if parts is not None:
        # part colours are colour keys: the palette indexes them directly
        return export.threemf_parts_bytes([m for _, m in parts], [k for k, _ in parts],
                                          spec.palette, spec.name, meta, thumb)
    return export.threemf_bytes(mesh, spec.name, meta, tri_color, palette, thumb)


def _leaves_and_placements(spec: Spec, iterations: int, base: Segments, poly: Polygons,
                           sharing: bool
                           ) -> tuple[tuple[list[np.ndarray], np.ndarray],
                                      instances.Placements | None]:
    """Which polygons print as one plate (solids.plate_groups, by their colours), and
    where the derivation places its sub-structures (instances.placements; None where
    not ``sharing``), their polygons with them only where each prints as a plate of
    its own: the shared plan places one plate per polygon."""
    leaves = solids.plate_groups(poly, colors.polygon_keys(base, poly, spec.color_by))
    one_each = all(len(m) == 1 for m in leaves[0]) and not leaves[1].any()
    placed = instances.placements(spec.lsystem.axiom, spec.lsystem.grammar, iterations,
                                  base, poly if one_each else None) if sharing else None
    return leaves, placed


def _shared_plan(base: Segments, tol: Tolerances, copies: int,
                 placed: instances.Placements | None, plan_r: reduce.Reduced
                 ) -> tuple[reduce.Reduced, instances.Shared | None]:
    """The capsules to build (``plan_r``, ``base`` reduced, in pieces) and their shared
    plan (None where nothing repeats).

    First ``plan_r`` with its runs cut where they pass from one placement holding kept
    capsules into another (reduce.cut, instances.regions): the same solid, and the
    placements a trunk runs through can be copies (flower n = 5: 9 capsules unioned
    one by one -> 3); ``plan_r`` as it is where the cut would keep more than
    MAX_CAPSULES. Where that plan still unions more than LONE_CAPSULES one by one,
    ``base`` is reduced again with runs merged only within the deepest placements,
    each piece then absorbed on its own (a branch's piece inside the trunk goes), and
    that plan taken if it unions fewer one by one (ABOP 1.24c: 797 of 2,642 across,
    56 of 2,882 cut, 18 of 2,890 merged within). Not first: cut at every placement the
    flower at n = 7 keeps 15,625 capsules a section (over the limit) against 9,375 cut
    only where kept capsules are, and it costs a second reduction.
    """
    if placed is not None:
        cut = reduce.cut(base, plan_r, instances.regions(placed, plan_r.span))
        if len(cut.segments) * copies <= MAX_CAPSULES:
            plan_r = cut
    shared = instances.find(placed, plan_r.segments, plan_r.facets, plan_r.span)
    if shared is None or len(shared.build) <= LONE_CAPSULES:
        return plan_r, shared
    within = reduce.reduce(base, tol.chord_error, region=instances.regions(placed))
    again = instances.find(placed, within.segments, within.facets, within.span)
    if again is None or len(again.build) >= len(shared.build) \
            or len(within.segments) * copies > MAX_CAPSULES:
        return plan_r, shared
    return within, again


def _anchors(poly: Polygons, owner: np.ndarray) -> np.ndarray:
    """(q, 2, 3) float64 the centre and first corner of the polygon of each plate
    (``owner`` (q,) int64, solids.plates): where mesh.Sources finds a copied plate."""
    out = np.empty((len(owner), 2, 3))
    for k, i in enumerate(owner.tolist()):
        pts = poly.vertices[poly.offsets[i]:poly.offsets[i + 1]]
        out[k] = pts.mean(axis=0), pts[0]
    return out


def plate_thickness(tol: Tolerances) -> float:
    """How thick (mm) polygons print as plates: PLATE_FEATURES minimum features."""
    return PLATE_FEATURES * 2.0 * tol.min_radius


def check_faceting(seg: Segments, chord_error: float) -> None:
    """Raise SpecError where the thickest strand of ``seg`` (as printed) needs more
    than solids.MAX_SIDES sides to keep its facets within ``chord_error`` mm."""
    if not len(seg):
        return
    thickest = float(seg.radius.max())
    finest = solids.finest_tolerance(thickest)
    if finest > chord_error:
        need = math.ceil(finest * 1e4) / 1e4
        raise SpecError(f"turtle.radius: strands {2.0 * thickest:.4g} mm thick (as printed) "
                        f"need more than {solids.MAX_SIDES} sides to stay within the "
                        f"tolerance of {chord_error:g} mm; use --tolerance {need:g} or "
                        "more, or thinner strands")


def _plinth_height(profile: Profile) -> float:
    """How thick a plinth's disc is (mm)."""
    return max(2.0, 10 * profile.layer_height)


def _plinth_rise(size: np.ndarray, base: str, orient: bool, profile: Profile) -> float:
    """How much higher than the figure of ``size`` (3,) mm a plinth would make it
    where one may be chosen (finish.choose_base: never for a figure lying flat);
    0 where ``orient`` may stand it otherwise (the fit is tried again then)."""
    if orient or base not in ("auto", "plinth") or (
            base == "auto" and finish.lies_flat(size)):
        return 0.0
    return _plinth_height(profile) - profile.min_feature


def fit_scale(seg: Segments, poly: Polygons, copies: int, size: float,
              min_radius: float) -> float:
    """The factor that makes the largest dimension ``size`` once radii are thickened.

    Thickening to ``min_radius`` happens after scaling and adds to the bounds, so
    the extent is monotonic but not linear in the factor: bisect.
    """
    full = radial_copies(seg, copies) if len(seg) else seg
    pts = radial_polygons(poly, copies).vertices if len(poly) else np.zeros((0, 3))
    # per axis, only the farthest reach of each radius matters: the largest and
    # smallest coordinate among the end points of equal radius (a few radii, not
    # every segment, are scanned in the bisection below)
    radius = np.concatenate([full.radius, full.radius])
    order = np.argsort(radius, kind="stable")
    ends, radius = np.vstack([full.start, full.end])[order], radius[order]
    first = np.flatnonzero(np.r_[True, radius[1:] != radius[:-1]]) if len(radius) else []
    radii = radius[first]
    top = np.maximum.reduceat(ends, first) if len(first) else np.zeros((0, 3))
    bottom = np.minimum.reduceat(ends, first) if len(first) else np.zeros((0, 3))
    corners = np.vstack([pts.min(axis=0), pts.max(axis=0)]) if len(pts) else np.zeros((0, 3))

    def extent(f: float) -> float:  # f >= 0 keeps the smallest the smallest
        r = np.maximum(radii * f, min_radius)[:, None]
        lo = np.vstack([bottom * f - r, corners * f]).min(axis=0)
        hi = np.vstack([top * f + r, corners * f]).max(axis=0)
        return float(np.max(hi - lo))

    lo_f, hi_f = 0.0, 1.0
    while extent(hi_f) < size:
        hi_f *= 2.0
        if hi_f > 1e12:
            break
    if extent(0.0) >= size:
        raise GeometryError(f"print.size: {size:g} mm is smaller than the thickest strand "
                            f"allows ({2 * min_radius:g} mm); choose a larger size")
    for _ in range(100):
        mid = (lo_f + hi_f) / 2.0
        if extent(mid) < size:
            lo_f = mid
        else:
            hi_f = mid
    return (lo_f + hi_f) / 2.0


def _bounds(seg: Segments, poly: Polygons, copies: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (lo, hi) of the whole figure, every section included."""
    boxes = []
    if len(seg):
        boxes.append(radial_copies(seg, copies).bounds())
    if len(poly):
        boxes.append(radial_polygons(poly, copies).bounds())
    return (np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0))


@dataclass(frozen=True)
class _Plan:
    """How to finish the exact union (from the spec, the CLI and the profile)."""

    islands: str
    base: str
    orient: bool
    max_overhang: float
    near_bed: float
    cut: float
    plinth_height: float
    overlap: float
    printer: str  # its name, for the message of a model too large


def _finish(exact, plan: _Plan, build_volume,
            trimmed: float | None = None) -> tuple[Any, dict[str, Any]]:
    """Islands, orientation, base and placement of the exact union; ``trimmed``: the
    height at which its sections were already cut flat (see :func:`_section_trim`)."""
    solid, dropped, dropped_volume = finish.islands(exact, plan.islands)
    orientation = (0, 0)
    if trimmed is not None:
        base = "flat"
        solid, ops = finish.apply_base(solid, "none", plan.cut, plan.plinth_height,
                                       plan.overlap, build_volume)
        ops.insert(0, ("trim", trimmed))
    else:
        if plan.orient:
            solid, orientation = finish.orient(solid, plan.max_overhang, plan.near_bed,
                                               build_volume)
        base = finish.choose_base(solid, plan.base, plan.cut)
        solid, ops = finish.apply_base(solid, base, plan.cut, plan.plinth_height, plan.overlap,
                                       build_volume)
    if orientation != (0, 0):
        ops.insert(0, ("rotate", (float(orientation[0]), float(orientation[1]), 0.0)))
    info = {"base": base, "orientation": orientation, "dropped": dropped,
            "dropped_volume": dropped_volume}
    ops.append(("translate", finish.placement(solid, build_volume)))
    info["ops"] = ops  # to bring the parts where the model went (materials.regions)
    return solid.translate(ops[-1][1]), info


def _solidify_verified(seg: Segments, facets: np.ndarray, poly: Polygons, copies: int,
                       tol: Tolerances, thickness: float, plan: _Plan, whole: bool = False,
                       shared: instances.Shared | None = None,
                       ahead: Callable[[Mesh | None, np.ndarray], None] | None = None,
                       leaves: tuple[list[np.ndarray], np.ndarray] | None = None):
    """Union, finish (islands, orientation, base), place and verify; mend what
    rounding left (:func:`_mend`), re-roll the capsules of defects that stay.

    With symmetry the section is placed unchecked: the whole's check covers it,
    and the capsules behind a defect that does not mend are re-rolled in every copy.
    With ``shared`` the section is unioned from its shared sub-structures
    (:func:`union.shared`) for the first SHARED_ATTEMPTS attempts, re-rolled the
    same way (a capsule turns in every copy at once); the ones after union every
    capsule, as a re-roll cannot part two copies' coplanar facets.
    ``ahead`` is called with each placed whole while it is checked (None once it
    is known not to be the one built; see :func:`_mend`), and the plates' polygons
    (see :class:`_Products`). ``leaves``: which polygons print as one plate
    (solids.plate_groups; by default as one colour).
    ``whole``: the copies are unioned whole, never placed against their core
    (multi-material builds, unmeasured that way since their regions are cut from the
    mesh). Returns (mesh, verification, attempts, info).
    """
    rng = np.random.default_rng(ROLL_SEED)
    roll = rng.uniform(0.0, 2.0 * np.pi, len(seg))
    plate_grow = 0.0  # beyond solids.PLATE_GROWTH: grown again where plates meet defects
    plate_parts, plate_owner = solids.plates(poly, thickness, groups=leaves)
    plate_owner = np.asarray(plate_owner, dtype=np.int64)
    plate_keys = len(seg) + plate_owner  # the plan's items' names (instances.Item)
    # Products are made ahead only of symmetric wholes: theirs come out clean (the
    # flower n = 5..7 and the seed tree mend nothing; the flower n = 5 at 0.1 mm
    # mends 4 defects, and its products are made again). Without symmetry mending
    # was common (1.24a, 1.25, 2.8), and work made ahead in vain slowed the checks
    # it shared the cores with (1.24a n = 6 4.9 -> 5.3-5.5 s). Since the needles
    # are collapsed (mesh.collapse_short) 1.24a mends nothing, yet made ahead its
    # products still gained nothing (n = 6, 8 pairs against the same base: the
    # collapse alone 7.61 -> 7.27 s, with products ahead 6.65 -> 6.65 s in a calmer
    # stretch): beside the crossing tests both cores are busy already.
    on_whole = None if ahead is None or copies == 1 else (
        lambda mesh: ahead(mesh, plate_owner))
    # where the copies meet, for builds whose finish needs no whole solid (plates
    # are not capsules, orientation needs the whole)
    rho = union.core_radius(seg, copies) if not (len(poly) or whole or plan.orient) else 0.0
    # with symmetry each union collapses the slivers it makes (solids.capsules), not
    # the section once unioned: the flower (n = 3..7, radius 0.3-0.8 mm, 0.05-0.2 mm)
    # and the seed samples kept their volumes to the report's digits and came out
    # clean at once (n = 5 at 0.1 mm had 4 folds to mend), the section's collapse gone
    # (n = 7 -0.48 s, n = 5 -0.09 s). Not without: ABOP 1.24c, cut flat in its parts,
    # came out with 30 defects to mend instead of none.
    grid = GRID if copies > 1 else 0.0
    last: checks.Verification | None = None
    for attempt in range(1, MAX_ATTEMPTS + 1):
        built = np.arange(len(seg)) if shared is None else shared.build
        parts = solids.capsules(seg.select(built), tol.chord_error, roll[built], facets[built],
                                grid)
        id_to_source = {p.original_id(): int(i) for i, p in zip(built, parts)}
        for k, p in enumerate(plate_parts):
            id_to_source[p.original_id()] = len(seg) + k
        # copies named from their motions where sub-structures are shared
        sources = Sources(id_to_source) if shared is None else Sources(
            id_to_source, seg,
            _anchors(poly, plate_owner) if shared.plates and len(plate_owner) else None)
        # capsules on the axis the copies turn about are the same round capsule in
        # every copy: unioned once beside the turned copies, not turned with them
        # (six turned polygons of one trunk on the axis met face on face and folded in
        # every union attempt of a six-fold plant on the resin profile; unioned once it
        # came out clean at once in three of three rolls)
        once = _on_axis(seg, copies, shared)[built]
        exact, axis, cut = _section(parts, plate_parts, shared, copies, plan, plate_keys, once)
        # The section is not checked on its own before it is placed: since slivers
        # are collapsed (as the unions make them) it came out clean in every symmetric
        # build measured (the flower n = 3..5 at radius 0.4 and 0.8 mm and
        # tolerance 0.05, 0.1 and 0.2 mm, the seed tree n = 3..5: 24 of 24), and
        # its check cost a sixth of the whole's, in vain; the whole is checked and
        # mended as ever, and the capsules behind what does not mend are re-rolled.
        # The section's solid is handed on, not kept here: placed, it is freed before
        # the whole is checked (about 450 bytes a triangle; flower n = 7 160 MB). A
        # fallback or a re-roll makes it again.
        section = _Once(exact, lambda: _section(parts, plate_parts, shared, copies, plan,
                                                plate_keys, once)[0])
        del exact
        info, mesh, v = _whole(section, copies, plan, tol, sources, cut, rho, on_whole, axis)
        del axis
        if v.ok:
            # for materials.regions, which runs (multi-material) only unshared,
            # where these are every capsule
            info["recipe"] = solids.Recipe(seg.select(built), roll[built], facets[built],
                                           poly, thickness, grid, leaves, plate_grow)
            info["shared"] = None if shared is None else {
                "solids": len(shared.groups), "copies": shared.copies,
                "capsules_built": len(shared.build)}
            info["plate_owner"] = plate_owner
            return mesh, v, attempt, info
        last = v
        # Near-coplanar facets of overlapping capsules leave float-precision folds
        # and pinched edges: turn the capsules involved to other angles and union again.
        involved = np.unique(mesh.source[list(v.bad_faces)])
        # and where plates meet in them, where leaves meet each other or a strand
        # just so: grow every plate by PLATE_GROWTH more (of 120 random leafy plants,
        # 114 built at once and 119 so, the last one in two pieces)
        regrow = bool((involved >= len(seg)).any()) and plate_grow < (
            PLATE_REGROWTHS * solids.PLATE_GROWTH) and not v.boundary_edges
        involved = involved[(involved >= 0) & (involved < len(seg))]
        stuck = v.boundary_edges or not (len(involved) or regrow)  # nothing would help
        if shared is not None and (stuck or attempt >= SHARED_ATTEMPTS):
            shared = None
            continue
        if stuck:
            break
        if regrow:
            plate_grow += solids.PLATE_GROWTH
            plate_parts = solids.plates(poly, thickness, plate_grow, groups=leaves)[0]
        if shared is not None:  # a copy turns with the capsule it was built from
            involved = np.unique(built_behind(section(), sources)[involved])
        roll = roll.copy()
        roll[involved] = rng.uniform(0.0, 2.0 * np.pi, len(involved))
    assert last is not None
    raise GeometryError("the union is not a clean solid: " + "; ".join(last.problems()))


class _Once:
    """``value`` handed over once, then made again by ``make()``: whoever takes it
    holds the only reference."""

    def __init__(self, value: Any, make: Callable[[], Any]) -> None:
        self._value, self._make = [value], make

    def __call__(self) -> Any:
        return self._value.pop() if self._value else self._make()


def _section(parts: list, plate_parts: list, shared: instances.Shared | None, copies: int,
             plan: _Plan, plate_keys: np.ndarray | None = None, once: np.ndarray | None = None
             ) -> tuple[Any, Any, float | None]:
    """The union of one section (of ``parts`` and ``plate_parts``, or of the shared
    sub-structures; ``plate_keys`` (q,) int64 name the plates as the plan's items do,
    where it holds them), the union of the parts ``once`` ((p,) bool) marks, left out
    of it (:func:`_on_axis`; None where there are none), and the height both were cut
    flat at (:func:`_section_trim`), or None. With symmetry they are cut where the
    base will be, their slivers collapsed as their unions made them (solids.capsules'
    tolerance); without, only where sub-structures are shared (the whole is cut in
    _finish otherwise, and its slivers collapsed as it is meshed)."""
    cut = None
    alone = [p for p, o in zip(parts, once) if o] if once is not None else []
    if alone:
        parts = [p for p, o in zip(parts, once) if not o]
    axis = union.section(alone) if alone else None
    if shared is None:
        exact = union.section(parts + plate_parts)
    else:
        # without symmetry the whole, cut in its parts (union.shared). Not with it:
        # the flower's section so cut left 6 defects to mend (n = 5: 3.35 -> 4.23 s,
        # 5 rounds), and the runs of the cut faces, turned with the copies, would
        # name other sections than their own
        built = shared.build if once is None else shared.build[~once]
        table = dict(zip(built.tolist(), parts))
        extra = plate_parts
        if shared.plates:
            table.update(zip(plate_keys.tolist(), plate_parts))
            extra = []
        exact, cut = union.shared(shared, table, extra,
                                  (lambda box: _section_trim(box, plan)) if copies == 1 else None)
    if copies > 1:
        # a flat base is cut here, before the checks: the section checked is the
        # one placed, and one sliver collapse serves the union and the cut
        box = np.asarray(exact.bounding_box(), dtype=np.float64)
        if axis is not None:
            other = np.asarray(axis.bounding_box(), dtype=np.float64)
            box = np.r_[np.minimum(box[:3], other[:3]), np.maximum(box[3:], other[3:])]
        cut = _section_trim(box, plan)
        if cut is not None:
            exact = exact.trim_by_plane((0.0, 0.0, 1.0), cut)
            axis = axis.trim_by_plane((0.0, 0.0, 1.0), cut) if axis is not None else None
    return exact, axis, cut


# How far (mm) from the axis the copies turn about a capsule's end points may lie for
# it to lie on the axis.
AXIS_EPS = 1e-9


def _on_axis(seg: Segments, copies: int, shared: instances.Shared | None) -> np.ndarray:
    """(n,) bool: the kept capsules on the z axis the copies turn about, which every
    copy holds as the same round capsule (see _section): where there are copies, and
    of a shared plan only those its section holds as they are (not in a shared solid).
    Never all of a section: a figure wholly on the axis is built with one copy (_build)."""
    if copies < 2:
        return np.zeros(len(seg), dtype=bool)
    on = _on_axis_at_all(seg)
    if shared is not None:
        inner = {it.index for items in shared.groups for it in items if it.group < 0}
        alone = [it.index for it in shared.root
                 if it.group < 0 and it.index < len(seg) and it.index not in inner]
        held = np.zeros(len(seg), dtype=bool)
        held[alone] = True
        on &= held
    return on


def _on_axis_at_all(seg: Segments) -> np.ndarray:
    """(n,) bool: the segments both of whose ends lie on the z axis (within AXIS_EPS)."""
    return (np.abs(seg.start[:, :2]).max(axis=1, initial=0.0) <= AXIS_EPS) & (
        np.abs(seg.end[:, :2]).max(axis=1, initial=0.0) <= AXIS_EPS)


def _whole(section: Callable[[], Any], copies: int, plan: _Plan, tol: Tolerances,
           sources: Sources, cut: float | None = None,
           core_radius: float = 0.0, ahead: Callable[[Mesh | None], None] | None = None,
           axis: Any = None):
    """Rotate the ``section()`` into place, finish, and verify the mesh as written,
    mending what rounding left in place. ``cut``: the height the section was cut
    flat at (:func:`_section_trim`), or None. Returns (info, mesh, verification); the
    manifold is freed before the checks (manifold3d holds about 450 bytes per triangle).
    With ``core_radius`` (union.core_radius; 0 where the finish needs the whole solid)
    only the copies' core is unioned and the rest placed (:func:`_placed`), where the
    base is known without the whole. ``axis``: the capsules on the axis, unioned once
    beside the copies (see :func:`_section`), or None.
    """
    if core_radius > 0 and (cut is not None or plan.base == "none"):
        placed = _placed(section(), copies, core_radius, cut, tol, sources, ahead, axis)
        if placed is not None:
            return placed
    solid, info = _finish(union.around(section(), copies, axis), plan, tol.build_volume,
                          trimmed=cut)
    # before the checks: a model too large is built again smaller, or refused, and
    # its checks were in vain (a plant on its plinth, refitted: 17 s of them)
    box = np.asarray(solid.bounding_box(), dtype=np.float64)
    finish.check_fits(box[3:] - box[:3], tol.build_volume, plan.printer)
    # the needles rounding leaves go before the checks: measured, they were most of
    # what the builds without symmetry mended (see mesh.collapse_short)
    mesh = from_manifold(solid, sources, copies, finish.motion(info["ops"]),
                         collapse=copies == 1)
    if copies == 1 and cut is not None:  # the base was cut in parts (union.shared)
        mesh = flat_bed(mesh)
    mesh = collapse_short(mesh)
    del solid
    mesh, v, info["mended_faces"] = _mend(mesh, tol, ahead)
    return info, mesh, v


def _placed(one, copies: int, radius: float, cut: float | None, tol: Tolerances,
            sources: Sources, ahead: Callable[[Mesh | None], None] | None = None,
            axis: Any = None):
    """:func:`_whole` for copies that meet only within ``radius`` of the axis: their
    core unioned (with ``axis``, see :func:`_whole`), their outer parts placed against
    it (union.core, mesh.from_pieces), lifted onto the bed and centred as
    :func:`_finish` would. None unless the mesh verifies as one clean body: the
    whole's union then decides (islands, defects)."""
    core, outer, cut_id = union.core(one, copies, radius, axis)
    del one  # the caller keeps no other reference: freed before the checks
    moves: list[tuple] = [("trim", cut)] if cut is not None else []

    def place(lo: np.ndarray, hi: np.ndarray) -> tuple:
        x, y, z = finish.bed_shift(lo, hi, tol.build_volume)
        # the axis on a grid point, where copies a half or quarter turn apart come out
        # exact images of each other (symmetry.covered); it moves the model by half a
        # grid step at most
        moves.append(("translate", (round(x / GRID) * GRID, round(y / GRID) * GRID, z)))
        return moves[-1][1]

    mesh, piece = from_pieces(core, outer, union.turns(copies), cut_id, sources, place)
    del core, outer  # manifold3d holds about 450 bytes a triangle while they live
    centre = np.asarray(moves[-1][1][:2])
    clear = union.cut_radius(radius, copies) + union.MEET_MARGIN
    held = [piece]
    del piece

    def skip(placed: Mesh = mesh) -> checks.Skip:
        # called once, by the first measure, while the topology is counted (flower
        # n = 7: 0.2 s a core was idle for); the pieces are let go then
        return symmetry.covered(placed, held.pop(), copies, centre, clear)

    info: dict[str, Any] = {
        "base": "flat" if cut is not None else "none", "orientation": (0, 0), "dropped": 0,
        "dropped_volume": 0.0, "ops": moves,
        "core_radius": radius}
    mesh, v, info["mended_faces"] = _mend(mesh, tol, ahead, skip)
    return (info, mesh, v) if v.ok else None


def _colour_parts(recipe: solids.Recipe, keys: np.ndarray, mode: str,
                  colours: list[list[int]], copies: int, mesh: Mesh, ops: list[tuple],
                  tol: Tolerances) -> tuple[list[tuple[int, Mesh]], float | None]:
    """Each colour's region (materials.regions) as a mesh, mended as the whole is, and
    the margin step (mm) they took, trying materials.MARGIN_STEPS in turn; one colour
    is the verified whole ``mesh`` itself."""
    if len(colours) == 1:
        return [(colours[0][0], mesh)], None
    # cut from the verified mesh, not the exact union: what rounding left there
    # (mended in the mesh) would be left in the regions too
    whole = to_manifold(mesh)
    for share in materials.MARGIN_STEPS:
        step = share * tol.chord_error
        out = []
        for k, region in materials.regions(recipe, keys, mode, colours, copies, whole, ops,
                                           step):
            part, v, _ = _mend(from_manifold(region), tol)
            if not (v.sound and v.volume_mm3 > 0):
                failed = (f"the region of colour {k + 1} is not a closed volume: "
                          + "; ".join(v.problems()))
                break
            out.append((k, part))
        else:
            return out, step
    raise GeometryError(failed)


def _mend(mesh: Mesh, tol: Tolerances,
          ahead: Callable[[Mesh | None], None] | None = None,
          skip: checks.Skip | Callable[[], checks.Skip] | None = None
          ) -> tuple[Mesh, checks.Verification, int]:
    """Measure ``mesh`` and mend what rounding to the grid left (fins, pinches, folds)
    in place, far cheaper than another union: vertices merged within MEND_RADII,
    each step kept only if it leaves fewer defects and no opening. Returns the mesh,
    its verification and how many defects went. ``ahead`` is called with ``mesh``
    while it is measured, once its topology is counted and found clean, and with
    None as soon as it is known to need mending (a crossing found, or any defect
    once measured): it will not be the mesh returned; then with each mended mesh
    while it is measured, and None if it is not clean. ``skip``: faces the first
    measure need not test for crossings and their images, or a function giving
    them (checks.measure)."""
    seen = threading.Event()  # a crossing, perhaps before the topology is counted

    def counted(topo: checks.Topology) -> None:
        if ahead is not None and not len(topo.bad_faces) and not seen.is_set():
            ahead(mesh)

    def crossed() -> None:
        seen.set()
        if ahead is not None:
            ahead(None)

    v = checks.measure(mesh, then=counted, crossed=crossed, skip=skip)
    if ahead is not None and not v.clean:  # whatever came first, it is not this mesh
        ahead(None)
    mended = 0
    for share in MEND_RADII:
        if v.clean or v.boundary_edges or not v.bad_faces:
            break
        if share == 0.0 and not (v.non_manifold_edges or v.flipped_edges):
            continue
        m, suspect = collapse_near(mesh, np.asarray(v.bad_faces), share * tol.chord_error)
        if m is mesh:  # nothing that close
            continue
        if ahead is not None:  # most often the one built: made while it is measured
            ahead(m)
        mv = checks.measure(m, near=suspect)
        if ahead is not None and not mv.clean:
            ahead(None)
        if mv.boundary_edges or mv.defects >= v.defects:
            continue
        mended += v.defects - mv.defects
        mesh, v = m, mv
    return mesh, v, mended


def _section_trim(box: np.ndarray, plan: _Plan) -> float | None:
    """The height to cut a section with bounding box ``box`` ((6,) float64, lowest
    corner first) flat at before it is placed, or None.

    A flat base is a cut parallel to the bed, and the copies turn about the bed's
    normal: cutting each section is cutting the whole ((A ∪ B) ∩ H = (A ∩ H) ∪
    (B ∩ H)) at a sixth of the cost for six copies, and leaves less to union; so are
    the placed copies of shared sub-structures in a plant lying flat (union.shared).
    Only where the base is known to be flat without the whole: no orientation
    search, and ``auto`` only for a section lying flat by :func:`finish.choose_base`'s
    rule (the whole has the same height and is at least as wide).
    """
    if plan.orient or plan.base not in ("flat", "auto"):
        return None
    box = np.asarray(box, dtype=np.float64)
    size = box[3:] - box[:3]
    if plan.base == "auto" and not finish.lies_flat(size):
        return None
    return float(box[2] + plan.cut)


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
