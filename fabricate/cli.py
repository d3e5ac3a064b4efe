"""The ``fabricate`` command line. Parses arguments, calls the pipeline, prints.

Exit codes: 0 built; 2 bad input (spec, profile, arguments); 3 the geometry
is not printable; 1 an internal error (a bug: the only case with a traceback).
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from . import __version__, export, lsystem, pipeline, preview, profiles, turtle, vet
from . import report as report_mod
from . import spec as spec_mod
from .errors import FabricateError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Turn 3D L-systems into closed, manifold solids a 3D printer can print.")


def _fail(exc: FabricateError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(exc.exit_code)


def _writable(path: Path, option: str) -> None:
    """Make the folder of the file ``option`` names, before the work that fills it, or
    fail with one line."""
    if path.is_dir():
        raise FabricateError(f"{option}: {path} is a folder; give a file's name")
    above = next(p for p in path.absolute().parents if p.exists())
    if not above.is_dir():
        raise FabricateError(f"{option}: {above} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FabricateError(f"{option}: cannot create folder {path.parent} "
                             f"({exc.strerror})") from None


def _write(path: Path, data: bytes, option: str) -> None:
    try:
        export.atomic_write(path, data)
    except OSError as exc:
        raise FabricateError(f"{option}: cannot write {path} ({exc.strerror})") from None


class _Progress:
    """One line per stage: live on a terminal, plain lines otherwise."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()

    def __call__(self, stage: str, state: str, seconds: float) -> None:
        if state == "again":
            sys.stderr.write(f"  the finished model overshot the build volume (its base or "
                             f"orientation): building again at {seconds:.3f}× that scale\n")
        elif state == "start":
            if self.tty:
                sys.stderr.write(f"  {stage:<8} …\r")
                sys.stderr.flush()
        else:
            sys.stderr.write(f"  {stage:<8} {seconds:7.2f} s\n")
            sys.stderr.flush()


@app.command()
def build(
    spec: Path = typer.Argument(..., help="The spec (.toml) to build."),
    printer: str = typer.Option(..., "--printer", "-p",
                                help="Printer profile name (see `fabricate profiles`) or path."),
    out: Path = typer.Option(Path("out"), "--out", "-o", help="Folder for the outputs."),
    iterations: Optional[str] = typer.Option(None, "--iterations", "-n",
                                             help="Override lsystem.iterations (a number or auto)."),
    fit: bool = typer.Option(False, "--fit", help="Scale the model down if it is too big for the bed."),
    orient: bool = typer.Option(False, "--orient",
                                help="Lay the model on the side with the least overhang."),
    multi_material: bool = typer.Option(
        False, "--multi-material",
        help="Write the 3MF as one closed volume per colour (one filament each)."),
    tolerance: Optional[float] = typer.Option(
        None, "--tolerance", "-t",
        help="Build to this deviation in mm instead of the printer's (coarser is faster)."),
) -> None:
    """Build SPEC into a verified STL and 3MF, a preview PNG and a JSON report, in OUT."""
    try:
        s = _with_iterations(spec_mod.load(spec), iterations)
        prof = profiles.load(printer)
        if tolerance is not None:
            prof = profiles.with_tolerance(prof, tolerance)
        n = "auto" if s.lsystem.iterations is None else s.lsystem.iterations
        typer.echo(f"fabricate {__version__}: building {s.name} (n = {n}) for {prof.name}",
                   err=True)
        built = pipeline.build(s, prof, out, progress=_Progress(), fit=fit, orient=orient,
                               multi_material=multi_material)
    except FabricateError as exc:
        _fail(exc)
    typer.echo(summary(built.report))
    for path in built.outputs:
        typer.echo(f"wrote {path}")


def summary(r: dict) -> str:
    """The report as a short table for the terminal."""
    bb = r["bbox_mm"]
    rows = [("size", f"{bb[0]:.1f} × {bb[1]:.1f} × {bb[2]:.1f} mm")]
    if "segments" in r:
        rows.append(("segments", f"{r['segments']:,} drawn, {r['capsules']:,} capsules, "
                                 f"{r['thickened']:,} thickened"))
    rows.append(("mesh", f"{r['triangles']:,} triangles, {r['bodies']} body, genus {r['genus']}, "
                         + ("watertight" if r["watertight"] else "NOT watertight")))
    mat = f"{r['volume_mm3']:.0f} mm³, {r['mass_g']:.1f} g"
    if "filament_m" in r:
        mat += f", {r['filament_m']:.2f} m of filament"
    rows.append(("material", mat))
    if r.get("thinnest_strand_mm") and r["thinnest_strand_mm"]["drawn"] is not None:
        t = r["thinnest_strand_mm"]
        rows.append(("thinnest", f"{t['drawn']:.2f} mm drawn, {t['printed']:.2f} mm printed"))
    if "base" in r:
        rows.append(("base", f"{r['base']}, {r['base_contact_mm2']:.0f} mm² on the bed"))
    elif "base_contact_mm2" in r:
        rows.append(("contact", f"{r['base_contact_mm2']:.0f} mm² flat on the bed"))
    if "thinnest_wall_mm" in r:
        t = r["thinnest_wall_mm"]
        rows.append(("walls", (f"thinnest {t:.2f} mm, " if t is not None else "")
                     + f"{r['thin_area_mm2']:.1f} mm² too thin"))
    rows.append(("overhang", f"{r['overhang_mm2']:.0f} mm² ({r['overhang_percent']:.1f} %), "
                             + ("supports needed" if r["supports_needed"] else "no supports needed")))
    if "seconds" in r:
        rows.append(("time", ", ".join(f"{k} {v:.2f} s" for k, v in r["seconds"].items())))
    return "\n".join(f"  {k:<9} {v}" for k, v in rows)


@app.command()
def expand(
    spec: Path = typer.Argument(..., help="The spec (.toml) to rewrite."),
    iterations: Optional[str] = typer.Option(None, "--iterations", "-n",
                                             help="Override lsystem.iterations (a number or auto)."),
    max_modules: int = typer.Option(pipeline.MAX_MODULES, "--max-modules",
                                    help="Refuse to derive more modules than this."),
    full: bool = typer.Option(False, "--full", help="Print the whole string, however long."),
) -> None:
    """Print the derived string (its ends and module counts when long) and the segment count."""
    try:
        s = _with_iterations(spec_mod.load(spec), iterations)
        mods, n = pipeline.derive(s, max_modules)
        seg, poly = turtle.interpret(mods, s.turtle, s.lsystem.angle, n)
    except FabricateError as exc:
        _fail(exc)
    text = lsystem.to_text(mods)
    if full or len(text) <= 2000:
        typer.echo(text)
    else:
        typer.echo(f"{text[:1000]} … {text[-1000:]}")
    counts = Counter(m if isinstance(m, str) else m[0] for m in mods)
    typer.echo(f"iterations: {n}")
    typer.echo(f"modules: {len(mods):,} ("
               + ", ".join(f"{k} {v:,}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
               + ")")
    typer.echo(f"segments: {len(seg) * s.copies:,}"
               + (f" ({len(seg):,} per section × {s.copies})" if s.copies > 1 else "")
               + (f", polygons: {len(poly) * s.copies:,}" if len(poly) else ""))


def _with_iterations(s: spec_mod.Spec, iterations: Optional[str]) -> spec_mod.Spec:
    if iterations is None:
        return s
    if iterations == "auto":
        return s.with_iterations(None)
    try:
        return s.with_iterations(int(iterations))
    except ValueError:
        raise FabricateError(f"--iterations: '{iterations}' is not a whole number or 'auto'") from None


@app.command("preview")
def preview_cmd(
    source: Path = typer.Argument(..., help="A spec (.toml) or a mesh (.stl, .3mf)."),
    printer: str = typer.Option("prusa-mk4", "--printer", "-p",
                                help="Printer profile for building a spec."),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="PNG to write (default: next to a mesh, or out/NAME.png)."),
    iterations: Optional[str] = typer.Option(None, "--iterations", "-n"),
) -> None:
    """Render just the preview picture of a spec or of an existing mesh."""
    try:
        if out is not None and out.suffix.lower() != ".png":
            raise FabricateError(f"--out: {out} does not end in .png; the preview is a PNG "
                                 "picture")
        if source.suffix.lower() in (".stl", ".3mf"):
            target = out or source.with_suffix(".png")
            _writable(target, "--out")
            mesh = vet.load_mesh(source)
            rgb = np.tile(np.array([[46, 139, 61]], dtype=np.uint8), (len(mesh.faces), 1))
            png = preview.render(mesh, rgb)
        else:
            s = _with_iterations(spec_mod.load(source), iterations)
            prof = profiles.load(printer)
            target = out or Path("out") / f"{s.name}.png"
            _writable(target, "--out")
            png = pipeline.build(s, prof, None, preview_png=True).preview
        _write(target, png, "--out")
    except FabricateError as exc:
        _fail(exc)
    typer.echo(f"wrote {target}")


@app.command("check")
def check_mesh(
    mesh: Path = typer.Argument(..., help="An STL or 3MF file from any tool."),
    printer: str = typer.Option(..., "--printer", "-p", help="Printer profile name or path."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the report here."),
) -> None:
    """Check an existing mesh: closed, manifold, one body, fits, thin walls, overhangs.

    Exits 0 when it will print, 3 when it will not (the reasons are listed).
    """
    try:
        prof = profiles.load(printer)
        if json_out is not None:
            _writable(json_out, "--json")
        report, problems = vet.check(vet.load_mesh(mesh), prof)
        if json_out is not None:
            _write(json_out, report_mod.to_json(report), "--json")
    except FabricateError as exc:
        _fail(exc)
    typer.echo(f"{mesh} for {prof.name}:")
    typer.echo(summary(report))
    for p in problems:
        typer.echo(f"  problem   {p}")
    if problems:
        typer.echo("not printable as it is", err=True)
        raise typer.Exit(3)
    typer.echo("printable")


@app.command("profiles")
def list_profiles() -> None:
    """List the shipped printer profiles."""
    for name in profiles.known():
        p = profiles.load(name)
        x, y, z = p.build_volume
        typer.echo(f"{name:<22} {p.name:<26} {p.technology:<5} {x:g} × {y:g} × {z:g} mm")


def _terminate(signum: int, frame: object) -> None:
    # SIGTERM unwinds like Ctrl-C, so the writers remove their temporary files.
    raise KeyboardInterrupt


def main() -> None:
    """Console entry point: turns unexpected exceptions into exit code 1 with a report request."""
    signal.signal(signal.SIGTERM, _terminate)
    try:
        app()
    except SystemExit as done:
        _exit(done.code)
    except KeyboardInterrupt:
        typer.echo("interrupted; no partial files were left", err=True)
        sys.exit(130)
    except Exception:  # noqa: BLE001 - the one place that catches everything
        traceback.print_exc()
        typer.echo("fabricate hit an internal error (a bug). Please report it with the spec "
                   "and the traceback above.", err=True)
        sys.exit(1)


def _exit(code: object) -> None:
    """Exit as ``sys.exit(code)`` would, without the interpreter's teardown: every file
    is written and closed by now, and unloading numpy, scipy and pymeshlab took 0.1 s
    of every run."""
    if isinstance(code, str):
        print(code, file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code if isinstance(code, int) else 0 if code is None else 1)


if __name__ == "__main__":
    main()
