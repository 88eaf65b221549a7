"""The ``retro-lmi report`` command: one self-contained HTML (or Markdown) report.

Registered on :data:`retro_lmi.cli.app` when imported (``cli.py`` imports this module).
Exit status: 0 report written, 2 bad input (one line on stderr). Design failures do not
change the exit status: they are rows of the report.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from . import io as rio
from .cli import EXIT_OK, ExampleOpt, _bad_input, _fail, _load_system, app
from .system import Network

__all__ = ["report"]

GRIDS = ("cigre-lv",)


def _command_line(system: Path | None, gains: Path | None, example: str | None,
                  grid: str | None, output: Path, fmt: str | None) -> str:
    """The command as typed when run from a shell, else the equivalent command."""
    argv = sys.argv
    if "report" in argv[1:]:
        return shlex.join(["retro-lmi", *argv[argv.index("report", 1):]])
    parts = ["retro-lmi", "report"]
    parts += [str(p) for p in (system, gains) if p is not None]
    if example is not None:
        parts += ["--example", example]
    if grid is not None:
        parts += ["--grid", grid]
    parts += ["-o", str(output)]
    if fmt is not None:
        parts += ["--format", fmt]
    return shlex.join(parts)


def _grid_network(grid: str) -> Network:
    if grid not in GRIDS:
        _fail(f"--grid {grid!r}: use {', '.join(GRIDS)}")
    try:
        from .grids import cigre_lv_five
    except ImportError:
        _fail("--grid needs pandapower (pip install 'retro_lmi[grids]')")
    with _bad_input():
        return cigre_lv_five().network
    raise AssertionError("unreachable")


@app.command("report")
def report(
    system: Annotated[Path | None, typer.Argument(
        help="System file (retro-lmi/system@1). With --example or --grid, a single "
             "file argument is the gains file.", show_default=False)] = None,
    gains: Annotated[Path | None, typer.Argument(
        help="Gains file (retro-lmi/gains@1): used as the conventional (eq. 2) and "
             "retrofit (eq. 6) gains instead of designing them.", show_default=False)
                     ] = None,
    example: ExampleOpt = None,
    grid: Annotated[str | None, typer.Option("--grid", help="A bundled grid model "
                                             "instead of a file: cigre-lv.")] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Report file "
                                                "(.html, or .md with --format md).")
                      ] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="html (one self-contained "
                                            "file) | md (Markdown plus PNG files in "
                                            "<stem>_files/); default from the -o suffix.")
                   ] = None,
) -> None:
    """Write a report: Assumption 1, the four designs, spectra, residuals, provenance."""
    from .report import build_report, write_report

    try:
        import jinja2  # noqa: F401
    except ImportError:
        _fail("the report command needs jinja2 (pip install 'retro_lmi[report]')")
    if (example is not None or grid is not None) and system is not None and gains is None:
        system, gains = None, system
    sources = [x for x in (system, example, grid) if x is not None]
    if len(sources) != 1:
        _fail("give one of SYSTEM.json, --example NAME or --grid cigre-lv (bundled "
              f"examples: {', '.join(rio.example_names())})")
    if output is None:
        _fail("-o/--output is needed, e.g. -o report.html")
    fmt_given = fmt
    if fmt is None:
        fmt = "md" if output.suffix.lower() in (".md", ".markdown") else "html"
    if fmt not in ("html", "md"):
        _fail(f"--format {fmt!r}: use html or md")
    if output.exists() and output.is_dir():
        _fail(f"-o {output}: is a directory; give a file name")
    net = _grid_network(grid) if grid is not None else _load_system(system, example)
    command = _command_line(system, gains, example, grid, output, fmt_given)
    with _bad_input():
        H = rio.read_gains(gains, net) if gains is not None else None
        rep = build_report(net, H, command=command)
        written = write_report(rep, output, format=fmt)  # type: ignore[arg-type]
    a1 = "holds" if rep.assumption1.holds else "fails"
    failed = [d.name for d in rep.designs if d.status == "failed"]
    typer.echo(f"report of {rep.network['name']} (N = {net.N}) written to {written[0]}"
               + (f" (+{len(written) - 1} figure files)" if len(written) > 1 else ""))
    typer.echo(f"  Assumption 1 {a1}; designs: "
               + ", ".join(f"{d.name} {d.status}" for d in rep.designs)
               + f"; {rep.seconds:.3g} s")
    if failed:
        typer.echo(f"  note: {', '.join(failed)} failed; the report shows why")
    raise typer.Exit(EXIT_OK)
