"""The ``retro-lmi report`` command: one self-contained HTML (or Markdown) report.

Registered on :data:`retro_lmi.cli.common.app` by :mod:`retro_lmi.cli` (this module
imports only :mod:`retro_lmi.cli.common` and the library, never the other commands).

Exit status. The command's job is to write the report, so by default:

* 0 the report was written (whatever the verdicts in it: they are in the report and in
  the summary line, one status per design);
* 2 bad input (one line on stderr: a missing file, an unknown example, a ``-o`` suffix
  that is not ``.html``/``.htm``/``.md``/``.markdown`` or disagrees with ``--format``, a
  missing output folder, a budget that is not > 0);
* 4 internal error (a bug: one line, ``--debug`` for the traceback). A design whose
  synthesis raises an expected retro_lmi failure is a ``failed`` row, not an error.

``--certificate FILE`` writes the Assumption 1 certificate there and audits it; when
the certificate cannot be written (as ``retro-lmi check --certificate``: an enumeration
too large to list, or its enclosures out of time) the report is still written, says
why, and the command exits 2 with that reason on stderr.

With ``--strict`` the report is written and the status also says what it found:

* 1 Assumption 1 fails, or a design is unstable on a checked sub-network, has ill-posed
  sub-networks, or failed;
* 3 otherwise, Assumption 1 or a design is undecided;
* 0 otherwise (skipped designs, e.g. a naive design over its budget, do not count).
"""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from .. import io as rio
from ..system import Network
from .common import (
    EXIT_BAD_INPUT,
    EXIT_NEGATIVE,
    EXIT_OK,
    EXIT_UNDECIDED,
    ExampleOpt,
    _check_output,
    _errors,
    _fail,
    _load_system,
    _positive,
)

__all__ = ["report", "strict_exit_status"]

GRIDS = ("cigre-lv",)


def _command_line(system: Path | None, gains: Path | None, example: str | None,
                  grid: str | None, output: Path, fmt: str | None,
                  certificate: Path | None = None) -> str:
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
    if certificate is not None:
        parts += ["--certificate", str(certificate)]
    return shlex.join(parts)


def _grid_network(grid: str) -> Network:
    if grid not in GRIDS:
        _fail(f"--grid {grid!r}: use {', '.join(GRIDS)}")
    try:
        from ..grids import cigre_lv_five
    except ImportError:
        _fail("--grid needs pandapower (pip install 'retro_lmi[grids]')")
    return cigre_lv_five().network


def strict_exit_status(rep: object) -> int:
    """Exit status of ``report --strict`` for a built report (see the module docs).

    Parameters
    ----------
    rep : Report

    Returns
    -------
    int
        1 (a negative finding), 3 (undecided) or 0.
    """
    from ..reporting import Report

    assert isinstance(rep, Report)
    designs = rep.designs
    if rep.assumption1_verdict == "fails" or any(
            d.status in ("unstable", "failed") or d.n_ill_posed for d in designs):
        return EXIT_NEGATIVE
    if rep.assumption1_verdict == "undecided" or any(d.status == "undecided"
                                                     for d in designs):
        return EXIT_UNDECIDED
    return EXIT_OK


@_errors()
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
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Report file: "
                                                ".html (or .htm) or .md (or .markdown); "
                                                "its folder must exist.")] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="html (one self-contained "
                                            "file) | md (Markdown plus PNG files in "
                                            "<stem>_files/); must agree with the -o "
                                            "suffix (default: from it).")] = None,
    budget: Annotated[float, typer.Option("--budget", help="Seconds (> 0), each: the "
                                          "Assumption 1 check, the conventional design's "
                                          "LMI, the verification of each design; a step "
                                          "predicted to take longer is skipped, with the "
                                          "prediction.")] = 60.0,
    naive_budget: Annotated[float, typer.Option("--naive-budget", help="Seconds (> 0): "
                                                "the naive design (2^N - 1 LMIs) runs only "
                                                "when predicted to take at most this.")
                            ] = 30.0,
    figure_budget: Annotated[float, typer.Option("--figure-budget", help="Seconds (> 0), "
                                                 "each: the eigenvalue maps and the "
                                                 "residual simulations; what is predicted "
                                                 "to take longer is left out, with the "
                                                 "prediction.")] = 30.0,
    certificate: Annotated[Path | None, typer.Option("--certificate", help="Write the "
                                                     "Assumption 1 certificate "
                                                     "(retro-lmi/certificate@1) to FILE, "
                                                     "audit it and show its path, SHA-256 "
                                                     "and audit status; its folder must "
                                                     "exist.", show_default=False)] = None,
    margin: Annotated[float, typer.Option("--margin", help="Stable means spectral "
                                          "abscissa < -margin (>= 0): the Assumption 1 "
                                          "check, its certificate and every design's "
                                          "verification.")] = 0.0,
    strict: Annotated[bool, typer.Option("--strict", help="Exit 1 when Assumption 1 fails "
                                         "or a design is unstable, ill-posed or failed; 3 "
                                         "when one is undecided (the report is written "
                                         "either way).")] = False,
) -> None:
    """Write a report: inputs and their SHA-256, Assumption 1 (with --certificate: its
    audited certificate), the four designs and their gains, spectra, residuals,
    provenance.

    Exit status 0 when the report is written (with --strict: 1 when it finds an
    unstable or failed design, 3 an undecided one), 2 bad input, 4 a bug.
    """
    from ..reporting import ReportOptions, build_report, format_for_path, write_report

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
    _positive(budget, "--budget")
    _positive(naive_budget, "--naive-budget")
    _positive(figure_budget, "--figure-budget")
    if not (math.isfinite(margin) and margin >= 0):
        _fail(f"--margin {margin}: must be a finite number >= 0")
    _check_output(output, "-o")
    _check_output(certificate, "--certificate")
    if certificate is not None and certificate.resolve() == output.resolve():
        _fail(f"--certificate {certificate} is the report file (-o): give another file")
    out_format = format_for_path(output, fmt, path_name="-o", format_name="--format")
    options = ReportOptions(naive_budget_s=naive_budget, budget_s=budget,
                            figure_budget_s=figure_budget, certificate=certificate,
                            margin=margin)
    net = _grid_network(grid) if grid is not None else _load_system(system, example)
    command = _command_line(system, gains, example, grid, output, fmt, certificate)
    H = rio.read_gains(gains, net) if gains is not None else None
    # the files the report hashes (a bundled example is a file too; a grid is not)
    system_file = rio.example_path(example) if example is not None else system
    rep = build_report(net, H, command=command, options=options,
                       inputs={"system": system_file, "gains": gains})
    written = write_report(rep, output, format=out_format)
    typer.echo(f"report of {rep.network['name']} (N = {net.N}) written to {written[0]}"
               + (f" (+{len(written) - 1} figure files)" if len(written) > 1 else ""))
    typer.echo(f"  {rep.summary()}; {rep.seconds:.3g} s")
    c = rep.certificate
    if c is not None and c["written"]:
        typer.echo(f"  certificate {c['path']} (SHA-256 {c['sha256']}): audit "
                   f"{c['audit_status']}")
    elif c is not None:  # as retro-lmi check: the report stands, the file is refused
        typer.echo(f"retro-lmi: error: --certificate {c['path']}: not written: "
                   f"{c['error']}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    raise typer.Exit(strict_exit_status(rep) if strict else EXIT_OK)
