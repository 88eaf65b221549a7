"""The ``retro-lmi`` command line.

Exit status: 0 success (for ``check``: Assumption 1 holds), 1 a negative verdict,
2 bad input (a one-line error on stderr, no traceback).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from . import io as rio
from .exceptions import DimensionError, FormatError, IllPosedError, NotDetectableError
from .system import Network

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Disconnection-aware attack detection: Assumption 1 checks and observer designs.",
)

EXIT_OK, EXIT_NEGATIVE, EXIT_BAD_INPUT = 0, 1, 2
BAD_INPUT = (FormatError, DimensionError, IllPosedError, NotDetectableError, ValueError,
             FileNotFoundError, PermissionError, IsADirectoryError)


def _fail(message: str) -> NoReturn:
    typer.echo(f"retro-lmi: error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


@contextmanager
def _bad_input() -> Iterator[None]:
    """Turn user-facing errors into one line on stderr and exit status 2."""
    try:
        yield
    except typer.Exit:
        raise
    except BAD_INPUT as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        _fail(msg)


def _load_system(system: Path | None, example: str | None) -> Network:
    if (system is None) == (example is None):
        _fail("give either SYSTEM.json or --example NAME "
              f"(bundled: {', '.join(rio.example_names())})")
    with _bad_input():
        if example is not None:
            return rio.load_example(example)
        assert system is not None
        return rio.read_system(system)
    raise AssertionError("unreachable")


@contextmanager
def _progress(enabled: bool, description: str) -> Iterator[Callable[[int], None] | None]:
    """A rich progress counter on stderr (rate and elapsed time); no-op when disabled."""
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    with Progress(SpinnerColumn(), TextColumn("{task.description}"),
                  TextColumn("{task.completed:,.0f} done"), TimeElapsedColumn(),
                  console=console, transient=True) as prog:
        task = prog.add_task(description, total=None)

        def advance(n: int) -> None:
            prog.advance(task, n)

        yield advance


def _print_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=1, allow_nan=False))


def _fmt_subset(s: list[str] | None) -> str:
    return "none" if not s else "{" + ", ".join(s) + "}"


SystemArg = Annotated[Path | None, typer.Argument(help="System file (retro-lmi/system@1 JSON).",
                                                   show_default=False)]
ExampleOpt = Annotated[str | None, typer.Option("--example", help="Use a bundled example "
                                                "system by name instead of a file.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress output.")]


@app.command()
def check(
    system: SystemArg = None,
    example: ExampleOpt = None,
    method: Annotated[str, typer.Option(help="auto | exact | brute | certificate")] = "auto",
    jobs: Annotated[int, typer.Option(min=1, help="Worker processes.")] = 1,
    margin: Annotated[float, typer.Option(min=0.0, help="Stable means spectral abscissa "
                                          "< -margin.")] = 1e-9,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Check Assumption 1: every sub-network is well-posed and stable."""
    from .resilience import check_assumption1

    net = _load_system(system, example)
    if method not in ("auto", "exact", "brute", "certificate"):
        _fail(f"--method {method!r}: use auto, exact, brute or certificate")
    with _bad_input(), _progress(not quiet and not json_out and sys.stderr.isatty(),
                                 "checking sub-networks") as prog:
        report = check_assumption1(net, method=method, jobs=jobs,  # type: ignore[arg-type]
                                   margin=margin, progress=prog)
    if json_out:
        d = report.to_dict()
        d["system"] = net.name
        d["N"] = net.N
        _print_json(d)
    else:
        verdict = "HOLDS" if report.holds else "FAILS"
        typer.echo(f"Assumption 1 {verdict} for {net.name or 'system'} (N = {net.N})")
        typer.echo(f"  method:            {report.method} ({report.seconds:.3g} s)")
        typer.echo(f"  sub-networks:      {report.subsets_checked:,} checked of "
                   f"{report.subsets_total:,}")
        kind = "upper bound" if report.worst_is_bound else "at " + _fmt_subset(
            report.worst_subset)
        typer.echo(f"  worst abscissa:    {report.worst_abscissa:.6g} ({kind})")
        typer.echo(f"  well-posed:        {'yes' if report.well_posed else 'no'}")
        if report.ill_posed_subsets:
            shown = ", ".join(_fmt_subset(s) for s in report.ill_posed_subsets[:5])
            more = report.n_ill_posed - min(5, len(report.ill_posed_subsets))
            typer.echo(f"  ill-posed:         {shown}" + (f" (+{more} more)" if more else ""))
        if report.smallest_unstable is not None:
            typer.echo(f"  smallest unstable: {_fmt_subset(report.smallest_unstable)} "
                       f"({report.n_unstable:,} unstable sub-networks checked)")
        for note in report.notes:
            typer.echo(f"  note: {note}")
    raise typer.Exit(EXIT_OK if report.holds else EXIT_NEGATIVE)


@app.command("examples")
def examples_cmd() -> None:
    """List the bundled example systems."""
    for name in rio.example_names():
        net = rio.load_example(name)
        typer.echo(f"{name:18s} N={net.N:<3d} {net.name}")


def main() -> None:
    """Entry point of the ``retro-lmi`` console script."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
