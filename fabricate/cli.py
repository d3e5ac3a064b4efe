"""The ``fabricate`` command line. Parses arguments, calls the pipeline, prints.

Exit codes: 0 built; 2 bad input (spec, profile, arguments); 3 the geometry
is not printable; 1 an internal error (a bug: the only case with a traceback).
"""

from __future__ import annotations

import sys
import traceback
from pathlib import Path
from typing import Optional

import typer

from . import __version__, pipeline, profiles, spec as spec_mod
from .errors import FabricateError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Turn 3D L-systems into closed, manifold solids a 3D printer can print.")


def _fail(exc: FabricateError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(exc.exit_code)


class _Progress:
    """One line per stage: live on a terminal, plain lines otherwise."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()

    def __call__(self, stage: str, state: str, seconds: float) -> None:
        if state == "start":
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
    iterations: Optional[int] = typer.Option(None, "--iterations", "-n",
                                             help="Override lsystem.iterations."),
) -> None:
    """Build SPEC into a verified STL and 3MF, with a JSON report, in OUT."""
    try:
        s = spec_mod.load(spec)
        if iterations is not None:
            s = s.with_iterations(iterations)
        prof = profiles.load(printer)
        typer.echo(f"fabricate {__version__}: building {s.name} "
                   f"(n = {s.lsystem.iterations}) for {prof.name}", err=True)
        built = pipeline.build(s, prof, out, progress=_Progress())
    except FabricateError as exc:
        _fail(exc)
    r = built.report
    bb = r["bbox_mm"]
    typer.echo(f"{r['segments']} segments → {r['triangles']} triangles, "
               f"{bb[0]:.1f} × {bb[1]:.1f} × {bb[2]:.1f} mm, {r['volume_mm3']:.1f} mm³, "
               f"{r['bodies']} body, watertight")
    for path in built.outputs:
        typer.echo(f"wrote {path}")


@app.command("profiles")
def list_profiles() -> None:
    """List the shipped printer profiles."""
    for name in profiles.known():
        p = profiles.load(name)
        x, y, z = p.build_volume
        typer.echo(f"{name:<22} {p.name:<26} {p.technology:<5} {x:g} × {y:g} × {z:g} mm")


def main() -> None:
    """Console entry point: turns unexpected exceptions into exit code 1 with a report request."""
    try:
        app()
    except SystemExit:
        raise
    except KeyboardInterrupt:
        typer.echo("interrupted; no partial files were left", err=True)
        sys.exit(130)
    except Exception:  # noqa: BLE001 - the one place that catches everything
        traceback.print_exc()
        typer.echo("fabricate hit an internal error (a bug). Please report it with the spec "
                   "and the traceback above.", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
