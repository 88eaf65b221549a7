"""The ``retro-lmi`` command line.

Exit status, every command:

* 0 (:data:`EXIT_OK`) yes: Assumption 1 holds, the gains are verified, the file is written;
* 1 (:data:`EXIT_NEGATIVE`) no: Assumption 1 fails, a design is not stable where it
  promised, a solver found no answer that passes the re-check;
* 2 (:data:`EXIT_BAD_INPUT`) bad input: one line ``retro-lmi: error: ...`` naming the
  thing. Only retro_lmi's own exceptions (:mod:`retro_lmi.exceptions`) and file errors
  (``OSError``) are bad input;
* 3 (:data:`EXIT_UNDECIDED`) undecided: the arithmetic or the budget could not decide;
  the output says why and what to try;
* 4 (:data:`EXIT_INTERNAL`) internal error, a bug: one line naming the exception
  (``--debug`` prints the traceback). A plain ``ValueError``, ``LinAlgError``,
  ``IndexError`` and any other exception not raised on purpose is one;
* 130 / 143: interrupted (Ctrl-C / SIGTERM): one line saying what was saved and how to
  resume.

Every command runs inside :func:`~retro_lmi.cli_common._errors` (as a decorator or a
``with`` block), the one place that maps exceptions to these statuses; the shared
machinery is :mod:`retro_lmi.cli_common`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from . import io as rio
from .cli_common import (  # noqa: F401 - re-exported for scripts and tests
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_NEGATIVE,
    EXIT_OF_VERDICT,
    EXIT_OK,
    EXIT_UNDECIDED,
    ExampleOpt,
    JsonOpt,
    QuietOpt,
    SystemArg,
    Terminated,
    _bad_input,
    _check_brute_size,
    _check_output,
    _check_parallel,
    _errors,
    _fail,
    _first_line,
    _fmt_num,
    _fmt_subset,
    _human,
    _load_system,
    _positive,
    _print_json,
    _progress,
    _progress_columns,
    app,
)
from .numerics import DEFAULT_MARGIN, UNDECIDED_TEXT
from .system import Network


@app.command()
@_errors()
def check(
    system: SystemArg = None,
    example: ExampleOpt = None,
    method: Annotated[str, typer.Option(help="auto | exact | brute | certificate")] = "auto",
    jobs: Annotated[int, typer.Option(help="Worker processes (>= 1).")] = 1,
    margin: Annotated[float, typer.Option(help="Stable means spectral abscissa "
                                          "< -margin (>= 0).")] = DEFAULT_MARGIN,
    budget: Annotated[float, typer.Option(help="Time budget in seconds (> 0): an "
                                          "enumeration predicted or found to take longer "
                                          "stops with the answer undecided (exit 3).")
                      ] = 60.0,
    max_subsets: Annotated[int | None, typer.Option("--max-subsets", help="Enumerate at "
                                                    "most this many sub-networks (>= 1); "
                                                    "more needed: undecided.")] = None,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask "
                                         "(dask: a LocalCluster of --jobs workers).")
                       ] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler, "
                                                  "tcp://HOST:PORT.")] = None,
    checkpoint: Annotated[Path | None, typer.Option(help="Progress file: resume an "
                                                    "interrupted run from it.")] = None,
    first_failure: Annotated[bool, typer.Option("--first-failure", help="Stop at the "
                                                "first counterexample.")] = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Check Assumption 1: every sub-network is well-posed and stable.

    Exit status 0 holds, 1 fails, 3 undecided (with the reason and what to try).
    """
    from .resilience import check_assumption1

    if method not in ("auto", "exact", "brute", "certificate"):
        _fail(f"--method {method!r}: use auto, exact, brute or certificate")
    if not (math.isfinite(margin) and margin >= 0):
        _fail(f"--margin {margin}: must be a finite number >= 0")
    _positive(budget, "--budget")
    if max_subsets is not None and max_subsets < 1:
        _fail(f"--max-subsets {max_subsets}: must be >= 1")
    if max_subsets is not None and method != "auto":
        _fail(f"--max-subsets applies to --method auto only (it caps the enumeration auto "
              f"may choose), not to --method {method}; use --budget to bound the time")
    _check_parallel(jobs, backend, scheduler)
    if checkpoint is not None and method == "certificate":
        _fail("--checkpoint does not apply with --method certificate (a certificate is "
              "one solve, nothing to resume); drop --checkpoint or use --method exact")
    _check_output(checkpoint, "--checkpoint")
    net = _load_system(system, example)
    if method == "brute":
        from .resilience import check_brute_force

        _check_brute_size(net, check_brute_force, "max_subsystems")
    with _progress(not quiet, "checking sub-networks") as prog:
        report = check_assumption1(net, method=method, jobs=jobs,  # type: ignore[arg-type]
                                   margin=margin, progress=prog, backend=backend,
                                   scheduler=scheduler, checkpoint=checkpoint,
                                   first_failure=first_failure, budget=budget,
                                   max_subsets=max_subsets,
                                   on_total=None if prog is None else prog.set_total)
    verdict = report.verdict
    if json_out:
        d = report.to_dict()
        d["system"] = net.name
        d["N"] = net.N
        _print_json(d)
    else:
        typer.echo(f"Assumption 1 {verdict.upper()} for {net.name or 'system'} "
                   f"(N = {net.N})")
        if verdict == UNDECIDED_TEXT:
            typer.echo(f"  reason:            {report.reason or 'not given'}")
            if report.advice:
                typer.echo(f"  try:               {report.advice}")
            if report.undecided_subset:
                typer.echo(f"  undecided at:      {_fmt_subset(report.undecided_subset)}")
        typer.echo(f"  method:            {report.method} ({report.seconds:.3g} s)"
                   + (f", decided by {report.decided_by}" if report.decided_by else ""))
        typer.echo(f"  sub-networks:      {report.subsets_checked:,} checked of "
                   f"{report.subsets_total:,}")
        kind = "upper bound" if report.worst_is_bound else "at " + _fmt_subset(
            report.worst_subset)
        typer.echo(f"  worst abscissa:    {_fmt_num(report.worst_abscissa)} ({kind})")
        typer.echo(f"  well-posed:        {'yes' if report.well_posed else 'no'}")
        if report.ill_posed_subsets:
            shown = ", ".join(_fmt_subset(s) for s in report.ill_posed_subsets[:5])
            more = report.n_ill_posed - min(5, len(report.ill_posed_subsets))
            typer.echo(f"  ill-posed:         {shown}" + (f" (+{more} more)" if more else ""))
        if report.smallest_unstable is not None:
            typer.echo(f"  smallest unstable: {_fmt_subset(report.smallest_unstable)} "
                       f"({report.n_unstable:,} unstable sub-networks checked)")
        if report.n_undecided:
            typer.echo(f"  undecided:         {report.n_undecided:,} sub-networks")
        for note in report.notes:
            typer.echo(f"  note: {note}")
    raise typer.Exit(EXIT_OF_VERDICT[verdict])


def _parse_weight(text: str | None, name: str) -> Any:
    """An LQR weight from the command line: a number (times I) or a JSON matrix."""
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        _fail(f"{name} {text!r}: give a number or a JSON matrix such as [[1, 0], [0, 2]]")
    if isinstance(value, bool) or not isinstance(value, int | float | list):
        _fail(f"{name} {text!r}: give a number or a JSON matrix")
    if isinstance(value, int | float) and not math.isfinite(value):
        _fail(f"{name} {text!r}: must be finite")
    return value


def _parse_region(text: str | None, decay: float | None) -> Any:
    """``--region decay=1,disk=-3:2.5,sector=0.6`` (sector in radians, or ``45deg``)."""
    from .observers.local import Region

    if text is None:
        return None if decay is None else Region(decay=decay)
    parts: dict[str, Any] = {}
    for item in text.split(","):
        key, sep, val = item.strip().partition("=")
        if not sep:
            _fail(f"--region item {item!r}: expected key=value with key decay, disk or sector")
        try:
            if key == "decay":
                parts["decay"] = float(val)
            elif key == "disk":
                c, _, r = val.partition(":")
                parts["disk"] = (float(c), float(r))
            elif key == "sector":
                parts["sector"] = (math.radians(float(val[:-3])) if val.endswith("deg")
                                   else float(val))
            else:
                _fail(f"--region key {key!r}: use decay, disk (center:radius) or sector")
        except ValueError:
            _fail(f"--region item {item!r}: not a number")
    if decay is not None:
        if "decay" in parts:
            _fail("give the decay rate either in --decay or in --region, not both")
        parts["decay"] = decay
    if "decay" in parts and not (math.isfinite(parts["decay"]) and parts["decay"] >= 0):
        _fail(f"--region decay={parts['decay']:g}: must be a finite number >= 0 (a negative "
              "decay rate would promise no stability)")
    with _bad_input():
        return Region(**parts)


#: Which ``design`` options each method (and form / route) uses; any other given
#: option is an error naming both (nothing is ignored silently).
_DESIGN_OPTIONS = {
    "zero": set(),
    "retrofit": {"--decay", "--region", "--lqr-q", "--lqr-r", "--max-gain", "--max-decay",
                 "--jobs", "--backend", "--scheduler"},
    "conventional": {"--form", "--decay", "--max-gain", "--lqr-q", "--lqr-r"},
    "naive": {"--decay", "--max-gain", "--subsets", "--max-subsystems"},
}


@app.command()
@_errors()
def design(
    system: SystemArg = None,
    example: ExampleOpt = None,
    method: Annotated[str, typer.Option(help="retrofit | naive | conventional | zero")
                      ] = "retrofit",
    decay: Annotated[float | None, typer.Option(help="Required decay rate (>= 0; 0 means "
                                                "stable): error eigenvalues with "
                                                "Re < -DECAY. LMI routes: retrofit, "
                                                "conventional --form structured, naive.")
                     ] = None,
    region: Annotated[str | None, typer.Option(help="Retrofit LMI region, e.g. "
                                               "'decay=1,disk=-3:2.5,sector=45deg'.")] = None,
    lqr_q: Annotated[str | None, typer.Option("--lqr-q", help="Riccati state weight Q "
                                              "(number or JSON matrix): retrofit, or "
                                              "conventional --form local.")] = None,
    lqr_r: Annotated[str | None, typer.Option("--lqr-r", help="Riccati output weight R "
                                              "(number or JSON matrix): retrofit, or "
                                              "conventional --form local.")] = None,
    max_gain: Annotated[float | None, typer.Option(help="Bound on ||Y_i|| = ||P_i H_i|| "
                                                   "(> 0) of the LMI routes.")] = None,
    max_decay: Annotated[bool, typer.Option("--max-decay", help="Retrofit: maximise each "
                                            "local decay rate with ||H_i|| <= max-gain.")
                         ] = False,
    form: Annotated[str | None, typer.Option(help="Conventional: structured (one "
                                             "full-network LMI; default) or local (local "
                                             "LQR gains in eq. 2).")] = None,
    subsets: Annotated[str | None, typer.Option(help="Naive: all (default) | "
                                                "strongly_connected | full.")] = None,
    max_subsystems: Annotated[int | None, typer.Option(help="Naive --subsets all: refuse "
                                                       "N above this (>= 1; default 12).")
                              ] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the gains "
                                                "(retro-lmi/gains@1).")] = None,
    jobs: Annotated[int | None, typer.Option(help="Retrofit: workers for the local "
                                             "synthesis (default 1).")] = None,
    backend: Annotated[str | None, typer.Option(help="Retrofit: auto (default) | serial | "
                                                "processes | dask")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Retrofit: existing Dask scheduler "
                                                  "tcp://HOST:PORT.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Design observer gains (written as retro-lmi/gains@1 with -o).

    Every design is verified before anything is written: exit status 1 (nothing
    written) when it is not stable where it promised or no observer can exist (an
    unstable mode no measurement sees), 3 when the arithmetic cannot decide. Options
    that do not apply to the method are refused (exit 2), never ignored.
    """
    from .exceptions import NotDetectableError
    from .observers.designs import (
        NAIVE_MAX_SUBSYSTEMS,
        conventional_design,
        naive_design,
        retrofit_design,
        zero_design,
    )

    if method not in _DESIGN_OPTIONS:
        _fail(f"--method {method!r}: use retrofit, naive, conventional or zero")
    given = {flag for flag, value in (
        ("--decay", decay), ("--region", region), ("--lqr-q", lqr_q), ("--lqr-r", lqr_r),
        ("--max-gain", max_gain), ("--max-decay", max_decay or None), ("--form", form),
        ("--subsets", subsets), ("--max-subsystems", max_subsystems), ("--jobs", jobs),
        ("--backend", backend), ("--scheduler", scheduler)) if value is not None}
    where = f"--method {method}" + (f" --subsets {subsets}" if method == "naive" and subsets
                                    else "")
    for flag in sorted(given - _DESIGN_OPTIONS[method]):
        users = sorted(m for m, opts in _DESIGN_OPTIONS.items() if flag in opts)
        _fail(f"{flag} does not apply with {where} (it is an option of --method "
              f"{' / '.join(users)})")
    # values, with the flag's name
    if decay is not None and not (math.isfinite(decay) and decay >= 0):
        _fail(f"--decay {decay}: must be a finite number >= 0 (0: stable; a negative "
              "decay rate would promise no stability)")
    if max_gain is not None and not (math.isfinite(max_gain) and max_gain > 0):
        _fail(f"--max-gain {max_gain}: must be a finite number > 0")
    if max_subsystems is not None and max_subsystems < 1:
        _fail(f"--max-subsystems {max_subsystems}: must be >= 1")
    if form is not None and form not in ("structured", "local"):
        _fail(f"--form {form!r}: use structured or local")
    if subsets is not None and subsets not in ("all", "strongly_connected", "full"):
        _fail(f"--subsets {subsets!r}: use all, strongly_connected or full")
    _check_parallel(1 if jobs is None else jobs, backend or "auto", scheduler)
    # combinations within a method
    if method == "retrofit":
        if max_decay and given & {"--decay", "--region", "--lqr-q", "--lqr-r"}:
            _fail("--max-decay maximises the decay rate: it excludes --decay, --region, "
                  "--lqr-q and --lqr-r")
        lmi_route = max_decay or decay is not None or region is not None
        if lmi_route and given & {"--lqr-q", "--lqr-r"}:
            _fail("--lqr-q/--lqr-r (Riccati) and --decay/--region (LMI) exclude each other")
        if max_gain is not None and not lmi_route:
            _fail("--max-gain applies to the LMI routes of --method retrofit (--decay, "
                  "--region or --max-decay), not to the Riccati route (--lqr-q/--lqr-r)")
    if method == "conventional":
        if form == "local" and given & {"--decay", "--max-gain"}:
            bad = sorted(given & {"--decay", "--max-gain"})[0]
            _fail(f"{bad} does not apply with --method conventional --form local (local "
                  "Riccati gains take --lqr-q/--lqr-r)")
        if form != "local" and given & {"--lqr-q", "--lqr-r"}:
            bad = sorted(given & {"--lqr-q", "--lqr-r"})[0]
            _fail(f"{bad} does not apply with --method conventional --form "
                  f"{form or 'structured'} (the full-network LMI takes --decay/--max-gain; "
                  "use --form local for Riccati gains)")
    if method == "naive" and max_subsystems is not None and (subsets or "all") != "all":
        _fail(f"--max-subsystems does not apply with --method naive --subsets {subsets} "
              "(it bounds --subsets all)")
    _check_output(output, "-o")
    net = _load_system(system, example)
    par: dict[str, Any] = {"jobs": 1 if jobs is None else jobs,
                           "backend": backend or "auto", "scheduler": scheduler}
    Q = _parse_weight(lqr_q, "--lqr-q")
    R = _parse_weight(lqr_r, "--lqr-r")
    reg = _parse_region(region, decay) if method == "retrofit" else None
    try:
        if method == "zero":
            d = zero_design(net)
        elif method == "retrofit":
            if max_decay:
                d = retrofit_design(net, method="max-decay", max_gain=max_gain, **par)
            elif reg is not None:
                d = retrofit_design(net, method="lmi", region=reg, max_gain=max_gain, **par)
            else:
                d = retrofit_design(net, method="riccati", Q=Q, R=R, **par)
        elif method == "conventional":
            if form == "local":
                d = conventional_design(net, method="local", Q=Q, R=R)
            else:
                d = conventional_design(net, method="structured", decay=decay,
                                        max_gain=max_gain)
        else:
            d = naive_design(net, decay=decay, subsets=subsets or "all",  # type: ignore[arg-type]
                             max_subsystems=(NAIVE_MAX_SUBSYSTEMS if max_subsystems is None
                                             else max_subsystems), max_gain=max_gain)
    except NotDetectableError as exc:  # no observer can exist: a negative answer
        typer.echo(f"retro-lmi: error: {_first_line(exc)}", err=True)
        raise typer.Exit(EXIT_NEGATIVE) from None
    # UnstableDesignError (exit 1) and UndecidedError (exit 3): _errors; nothing written
    if output is not None:
        rio.write_gains(output, d.gains, design=d.name, meta=d.summary())
    if json_out:
        out = d.summary()
        out["gains"] = {k: v.tolist() for k, v in d.gains.items()}
        if output is not None:
            out["output"] = str(output)
        _print_json(out)
    else:
        typer.echo(f"{d.name} design for {net.name or 'system'} (N = {net.N}): {d.status}, "
                   f"{d.seconds:.3g} s, {d.n_lmis} LMIs, {d.n_riccati} Riccati equations")
        ver = d.verification
        if ver.get("status") == "stable":
            typer.echo(f"  verified: stable on {ver.get('promise')} "
                       f"({ver.get('certificate')})")
        elif ver.get("status") == "none":
            typer.echo("  verified: nothing to verify (the zero design promises nothing)")
        for note in d.notes:
            typer.echo(f"  note: {note}")
        if d.local:
            worst = max(d.local.values(), key=lambda g: g.abscissa)
            typer.echo(f"  slowest local error pole: {worst.abscissa:.6g}")
        if output is not None:
            typer.echo(f"  gains written to {output}")
        else:
            typer.echo("  (no -o given: gains not written)")


@app.command()
@_errors()
def verify(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    gains: Annotated[Path, typer.Argument(help="Gains file (retro-lmi/gains@1).")],
    method: Annotated[str, typer.Option(help="auto | exact | brute")] = "auto",
    jobs: Annotated[int, typer.Option(help="Workers.")] = 1,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask")] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler "
                                                  "tcp://HOST:PORT.")] = None,
    budget: Annotated[float, typer.Option(help="Seconds (> 0); past it the verification "
                                          "stops, incomplete (exit 3).")] = 60.0,
    json_out: JsonOpt = False,
) -> None:
    """Verify the same gains as zero, eq. 2 (conventional) and eq. 6 (retrofit) on
    every sub-network.

    Exit status 0 when the retrofit observer is verified (every sub-network well-posed,
    the retrofit error stable on all of them), 1 when a sub-network is ill-posed or the
    retrofit error is unstable somewhere, 3 when undecided.
    """
    from .verify import verify_gains

    if method not in ("auto", "exact", "brute"):
        _fail(f"--method {method!r}: use auto, exact or brute")
    _check_parallel(jobs, backend, scheduler)
    if not (budget > 0 and math.isfinite(budget)):
        _fail(f"--budget {budget}: must be a finite number of seconds > 0")
    net = _load_system(system, None)
    if method == "brute":
        _check_brute_size(net, verify_gains, "max_brute")
    H = rio.read_gains(gains, net)
    rep = verify_gains(net, H, method=method, jobs=jobs,  # type: ignore[arg-type]
                       backend=backend, scheduler=scheduler, budget=budget)
    verdict = rep.verdict
    ill = rep.ill_posed_subsets
    if json_out:
        _print_json(rep.to_dict())
    else:
        typer.echo(f"verification of {gains} on {net.name or 'system'} (N = {net.N}), "
                   f"method {rep.method}, {rep.seconds:.3g} s: {verdict.upper()}")
        if rep.n_ill_posed:
            if ill:
                shown = ", ".join(_fmt_subset(s) for s in ill[:5])
                more = rep.n_ill_posed - min(5, len(ill))
                shown += f" (+{more} more)" if more else ""
            else:
                shown = f"{rep.n_ill_posed:,} (not listed)"
            typer.echo(f"  ill-posed sub-networks: {shown}: I - Z M is singular there, "
                       "so no observer is defined on them (Assumption 1 fails)")
        for name, r in rep.results.items():
            typer.echo(f"  {name:12s} {r.status}: worst abscissa "
                       f"{_fmt_num(r.worst_abscissa, '+.6g')} at {_fmt_subset(r.worst_subset)}; "
                       f"unstable {r.n_unstable:,} of {r.subsets_checked:,}; full network "
                       f"{_fmt_num(r.full_abscissa, '+.6g')}")
        rr = rep["retrofit"]
        typer.echo(f"  retrofit theorem max error {_fmt_num(rr.theorem_max_error, '.2e')}, "
                   f"retrofit condition max {_fmt_num(rr.retrofit_condition_max, '.2e')}")
        for note in rep.notes:
            typer.echo(f"  note: {note}")
    raise typer.Exit(EXIT_OF_VERDICT[verdict])


def _parse_timed_ids(text: str, flag: str, net: Network) -> tuple[list[str], float]:
    ids_part, sep, t_part = text.rpartition("@")
    if not sep or not ids_part:
        _fail(f"{flag} {text!r}: expected IDS@TIME, e.g. s3,s4,s5@5")
    try:
        t = float(t_part)
    except ValueError:
        _fail(f"{flag} {text!r}: time {t_part!r} is not a number")
    ids = [x.strip() for x in ids_part.split(",") if x.strip()]
    for sid in ids:
        if sid not in net.index:
            _fail(f"{flag} {text!r}: unknown subsystem id {sid!r}; known ids: "
                  f"{', '.join(net.ids)}")
    return ids, t


def _parse_noise(text: str | None) -> dict[str, float]:
    if not text:
        return {}
    out: dict[str, float] = {}
    for item in text.split(","):
        key, sep, val = item.strip().partition("=")
        if not sep or key not in ("y", "x"):
            _fail(f"--noise item {item!r}: expected y=SIGMA and/or x=SIGMA")
        try:
            out[key] = float(val)
        except ValueError:
            _fail(f"--noise item {item!r}: {val!r} is not a number")
        if not (math.isfinite(out[key]) and out[key] >= 0):
            _fail(f"--noise item {item!r}: sigma must be a finite number >= 0")
    return out


@app.command()
@_errors()
def simulate(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    gains: Annotated[Path | None, typer.Argument(help="Gains file (retro-lmi/gains@1); "
                                                 "not needed for --design zero.")] = None,
    design: Annotated[list[str] | None, typer.Option(help="retrofit | conventional | naive "
                                                     "| zero (repeat or comma-separate to "
                                                     "compare).")] = None,
    attack: Annotated[list[str] | None, typer.Option(help="ID:CHANNEL[INDEX]:KIND:PARAMS"
                                                     "@START, e.g. s4:r[0]:step:1.0@1.0 "
                                                     "(repeatable).")] = None,
    disconnect: Annotated[list[str] | None, typer.Option(help="IDS@TIME, e.g. s3,s4@5 "
                                                         "(repeatable).")] = None,
    reconnect: Annotated[list[str] | None, typer.Option(help="IDS@TIME (repeatable).")
                         ] = None,
    auto_disconnect: Annotated[bool, typer.Option("--auto-disconnect", help="Disconnect "
                                                  "Sigma_i when its local test fires "
                                                  "(needs --attack).")] = False,
    threshold: Annotated[float | None, typer.Option(help="Threshold of the normalised "
                                                    "residual test (needs --attack; "
                                                    "default 0.95).", show_default=False)
                         ] = None,
    restore_after: Annotated[float | None, typer.Option(help="With --auto-disconnect: "
                                                        "reconnect this many seconds after "
                                                        "the alarm.")] = None,
    noise: Annotated[str | None, typer.Option(help="Noise standard deviations, e.g. "
                                              "'y=0.01,x=0.001'.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the noise generator (needs "
                                             "--noise; default 0).", show_default=False)
                    ] = None,
    far: Annotated[float | None, typer.Option(help="With --noise and --attack: also "
                                              "report the detection delay of each test at "
                                              "this false-alarm rate per hour (Monte "
                                              "Carlo).")] = None,
    runs: Annotated[int | None, typer.Option(help="Monte Carlo runs for --far (default "
                                             "10).", show_default=False)] = None,
    t_end: Annotated[float, typer.Option("--t-end", help="Horizon (s).")] = 10.0,
    dt: Annotated[float, typer.Option(help="Step (s).")] = 0.01,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the "
                                                "trajectories (.npz or .csv; one file per "
                                                "design when several).")] = None,
    plot: Annotated[Path | None, typer.Option(help="Write a figure (.png, .pdf, .svg).")
                    ] = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Simulate plant and observer(s) under attacks and disconnections.

    Detection: alarms before the attack starts are false alarms (counted per subsystem);
    a test already in alarm at the attack start has no detection delay (null), never 0.
    """
    from contextlib import ExitStack

    from .attacks import parse_attack, validate_attacks
    from .compare import compare_designs
    from .plotting import save_figure
    from .simulate import (
        MAX_TRAJECTORY_BYTES,
        MIN_DT,
        TrajectorySize,
        trajectory_size,
    )
    from .simulate import disconnect as ev_disconnect
    from .simulate import reconnect as ev_reconnect

    net = _load_system(system, None)
    designs = [d.strip() for item in (design or ["retrofit"]) for d in item.split(",")
               if d.strip()]
    for d in designs:
        if d not in ("retrofit", "conventional", "naive", "zero", "eq2"):
            _fail(f"--design {d!r}: use retrofit, conventional, naive or zero")
    H = None
    if gains is not None:
        with _errors():
            H = rio.read_gains(gains, net)
    elif any(d != "zero" for d in designs):
        _fail("GAINS.json is needed unless --design zero")
    # values, with the flag's name
    if not (math.isfinite(t_end) and t_end > 0):
        _fail(f"--t-end {t_end}: must be a finite number > 0")
    if not (math.isfinite(dt) and 0 < dt <= t_end):
        _fail(f"--dt {dt}: must be > 0 and <= --t-end")
    if threshold is not None and not (math.isfinite(threshold) and threshold > 0):
        _fail(f"--threshold {threshold}: must be > 0")
    if restore_after is not None and not (math.isfinite(restore_after) and restore_after > 0):
        _fail(f"--restore-after {restore_after}: must be a finite number > 0")
    if far is not None and not (math.isfinite(far) and far > 0):
        _fail(f"--far {far}: must be a finite number > 0 (false alarms per hour)")
    if runs is not None and runs < 1:
        _fail(f"--runs {runs}: must be >= 1")
    if seed is not None and seed < 0:
        _fail(f"--seed {seed}: must be an integer >= 0")
    with _errors():
        attacks = validate_attacks(net, [parse_attack(a) for a in (attack or [])], t_end)
    events = []
    for text in disconnect or []:
        ids, t = _parse_timed_ids(text, "--disconnect", net)
        events.append((t, "d", ids))
    for text in reconnect or []:
        ids, t = _parse_timed_ids(text, "--reconnect", net)
        events.append((t, "r", ids))
    with _errors():
        evs = [ev_disconnect(ids, t) if k == "d" else ev_reconnect(ids, t)
               for t, k, ids in sorted(events, key=lambda e: e[0])]
    noise_d = _parse_noise(noise)
    # combinations: an option that does not apply is an error, never ignored
    if far is not None and not any(noise_d.values()):
        _fail("--far needs --noise with a standard deviation > 0 (false alarms need "
              "noise)")
    if far is not None and not attacks:
        _fail("--far needs an --attack (the delay is measured from its start)")
    if runs is not None and far is None:
        _fail("--runs applies to the Monte Carlo of --far; give --far or drop --runs")
    if seed is not None and noise is None:
        _fail("--seed seeds the noise generator; give --noise or drop --seed")
    if auto_disconnect and not attacks:
        _fail("--auto-disconnect needs an --attack (its size normalises the test)")
    if restore_after is not None and not auto_disconnect:
        _fail("--restore-after applies to --auto-disconnect (reconnect after the alarm); "
              "give --auto-disconnect or drop --restore-after")
    if threshold is not None and not attacks:
        _fail("--threshold applies to the detection test, which needs an --attack (its "
              "DC gain normalises the test)")
    if output is not None and output.suffix not in (".npz", ".csv"):
        _fail(f"-o {output}: use a .npz or .csv file name")
    if plot is not None and plot.suffix not in (".png", ".pdf", ".svg"):
        _fail(f"--plot {plot}: use a .png, .pdf or .svg file name")
    outputs = ([output] if len(designs) == 1 else
               [output.with_name(f"{output.stem}_{d}{output.suffix}") for d in designs]
               ) if output is not None else []
    for target in outputs:
        _check_output(target, "-o")
    _check_output(plot, "--plot")
    thr = 0.95 if threshold is None else threshold
    n_runs = 10 if runs is None else runs
    seed_v = 0 if seed is None else seed
    # memory, before anything of the run's length is allocated: the runs held at once
    # (each design's result when it is written or plotted, else one; the attack-free
    # reference run; one Monte Carlo run) and, with --far, the calibration residuals
    # (one hour of samples) with their statistic
    size = max((trajectory_size(net, t_end, dt, design=d, attacks=attacks, noise=noise_d,
                                events=evs) for d in designs), key=lambda s: s.nbytes)
    held = ((len(designs) if (outputs or plot is not None) else 1) + bool(attacks)
            + (far is not None))
    need = held * size.nbytes
    what = f"{held} run(s) x {size.steps:,} steps x {size.width} values"
    if far is not None:
        cal = math.ceil(3600.0 / dt) + math.ceil(3600.0 / t_end) + 1
        need += cal * (net.dims["l"] + net.N + 3) * 8
        what += f" and {cal:,} calibration samples for --far"
    if need > MAX_TRAJECTORY_BYTES:
        _fail(f"--dt {dt:g} with --t-end {t_end:g}: {what} would need "
              f"~{TrajectorySize.gib(need)} for the trajectory (steps x states; limit "
              f"{TrajectorySize.gib(MAX_TRAJECTORY_BYTES)}); increase --dt or shorten "
              "--t-end")
    if dt < MIN_DT:
        _fail(f"--dt {dt:g}: must be >= {MIN_DT:g} s (event and attack times are matched "
              "to 1e-9 s)")

    report: dict[str, Any] = {"system": net.name, "t_end": t_end, "dt": dt,
                              "attacks": [a.label for a in attacks], "designs": {}}
    first = attacks[0] if attacks else None
    with ExitStack() as bars:
        shown: dict[str, Any] = {}

        def tick(d: str, done: int, total: int) -> None:
            if done == 0:
                bars.close()
                shown[d] = bars.enter_context(_progress(not quiet, f"Monte Carlo {d}", total))
            elif shown.get(d) is not None:
                shown[d](1)
            if done == total:
                bars.close()

        comparison = compare_designs(
            net, H, designs, attacks=[attacks], t_end=t_end, dt=dt, noise=noise_d, far=far,
            runs=n_runs, seed=seed_v, threshold=thr, events=evs,
            auto_disconnect=auto_disconnect, restore_after=restore_after,
            keep_results=bool(outputs) or plot is not None, progress=tick)
    results = {row.design: row for row in comparison.rows}
    for row in comparison.rows:
        report["designs"][row.design] = row.to_dict()
    if plot is not None:
        fig = comparison.plot("residuals")
        with _bad_input():
            save_figure(fig, plot)
        report["plot"] = str(plot)
    if outputs:
        for d, target in zip(results, outputs, strict=True):
            res_d = results[d].result
            assert res_d is not None  # kept: keep_results
            (res_d.to_npz if target.suffix == ".npz" else res_d.to_csv)(target)
            report["designs"][d]["output"] = str(target)
    if json_out:
        _print_json(report)
        return
    typer.echo(f"simulated {net.name or 'system'} for {t_end:g} s (dt {dt:g}), "
               f"attacks: {', '.join(report['attacks']) or 'none'}")
    for d, entry in report["designs"].items():
        typer.echo(f"  {d:12s} " + _detection_line(entry, first, t_end))
        for test, r in entry.get("delay_at_far", {}).items():
            md = r["median_delay"]
            extra = (f", {r['runs_in_alarm_at_start']} run(s) already in alarm at attack "
                     "start" if r["runs_in_alarm_at_start"] else "")
            typer.echo(f"      {test:10s} at {far:g} false alarms/h: median delay "
                       f"{'none' if md is None else f'{md:.3g} s'} "
                       f"(detected {r['detected_fraction']:.0%}{extra})")
    if output is not None:
        typer.echo(f"  trajectories written to {', '.join(str(p) for p in outputs)}")
    if plot is not None:
        typer.echo(f"  figure written to {plot}")


def _detection_line(entry: dict[str, Any], first: Any, t_end: float) -> str:
    """One design's detection summary: delay (or why there is none), peak healthy
    deviation, false alarms before the attack, closed-loop alarms."""
    if first is None:
        line = "no attack; no alarm (the normalised test needs an attack for its scale)"
    else:
        dd, note = entry["detection_delay"], entry["detection_note"]
        what = (f"{dd:.3g} s" if dd is not None else
                f"none ({note})" if note != "no alarm" else f"none (no alarm by {t_end:g} s)")
        line = f"detection delay at {first.subsystem}: {what}"
        peak = max(entry["peak_deviation_healthy"].values(), default=0.0)
        line += f"; peak healthy deviation {peak:.3g}"
        fa = {k: v for k, v in entry["false_alarms"].items() if v["count"]}
        line += "; false alarms before the attack: " + (", ".join(
            f"{k} x{v['count']} (first at {v['first_time']:.3g} s)" for k, v in fa.items())
            or "none")
    if entry["alarms"]:
        line += "; alarms " + ", ".join(f"{k}@{v:.3g}" for k, v in entry["alarms"].items())
    return line


def _pandapower_net(path: Path) -> Any:
    """A pandapower net read from the user's JSON file (one line and exit 2 if not)."""
    import pandapower as pp
    import pandas as pd

    try:
        pnet = pp.from_json(str(path))
    except Exception as exc:  # noqa: BLE001 - pandapower's reader fails in many ways
        # (AttributeError, KeyError, UserWarning raised as an error, ...) on a file that
        # is no pandapower net; no retro_lmi code runs inside this call
        _fail(f"{path}: not a pandapower JSON net ({type(exc).__name__}: "
              f"{_first_line(exc)})")
    needed = {"bus": ("name", "vn_kv"),
              "line": ("from_bus", "to_bus", "r_ohm_per_km", "x_ohm_per_km", "length_km"),
              "load": ("bus", "p_mw", "q_mvar"), "ext_grid": ("bus",)}
    for table, columns in needed.items():
        frame = pnet.get(table) if hasattr(pnet, "get") else None
        if not isinstance(frame, pd.DataFrame):
            _fail(f"{path}: not a pandapower JSON net (no {table!r} table)")
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            _fail(f"{path}: not a pandapower JSON net (table {table!r} lacks "
                  f"{', '.join(missing)})")
    return pnet


@app.command()
@_errors()
def grid(
    source: Annotated[str, typer.Argument(help="'cigre-lv' (the paper's five-customer "
                                          "feeder) or a pandapower net saved as JSON.")],
    dg_buses: Annotated[str | None, typer.Option("--dg-buses", help="Comma-separated DG "
                                                 "bus names or indices (pandapower net).")
                        ] = None,
    dg_params: Annotated[Path | None, typer.Option(
        "--dg-params", help="CSV or JSON, one row per DG: bus, and optionally id, tau_s, "
        "kappa_var_per_v2 or rating_var, p_w, v_ref_v (per phase, SI).")] = None,
    dg_from_sgen: Annotated[bool, typer.Option(
        "--dg-from-sgen", help="Put the DGs at the in-service sgen buses.")] = False,
    root: Annotated[str | None, typer.Option(help="Hold this bus at a fixed voltage "
                                             "(default: model the path from the "
                                             "ext_grid, transformers included).")] = None,
    connections: Annotated[str | None, typer.Option(help="Comma-separated connection "
                                                    "buses, one per DG.")] = None,
    tau: Annotated[float, typer.Option(help="Inverter time constant (s).")] = 1.0,
    model: Annotated[str, typer.Option(help="ac (AC power flow linearised at the "
                                       "operating point) or lindistflow (the paper's).")
                     ] = "ac",
    asymmetric: Annotated[str, typer.Option(help="Asymmetric loads: refuse, or average "
                                            "(a balanced load with the sum of the "
                                            "phases).")] = "refuse",
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the system "
                                                "(retro-lmi/system@1).")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Build the paper's inverter network from a pandapower net as saved, and validate it
    against pandapower's AC power flow."""
    try:
        import pandapower  # noqa: F401

        from .grids import cigre_lv_five, feeder_from_pandapower, validate_against_runpp
        from .grids.params import read_dg_params
    except ImportError:
        _fail("the grid command needs pandapower (pip install pandapower)")

    def _keys(text: str) -> list[str | int]:
        return [int(x) if x.strip().lstrip("-").isdigit() else x.strip()
                for x in text.split(",")]

    _positive(tau, "--tau")
    _check_output(output, "-o")
    if model not in ("ac", "lindistflow"):
        _fail(f"--model {model!r}: give ac or lindistflow")
    if asymmetric not in ("refuse", "average"):
        _fail(f"--asymmetric {asymmetric!r}: give refuse or average")
    if source == "cigre-lv":
        if dg_buses or connections or root or dg_params or dg_from_sgen:
            _fail("cigre-lv fixes its DG buses; --dg-buses/--dg-params/--dg-from-sgen/"
                  "--root/--connections are for pandapower nets")
        if model != "ac":
            _fail("cigre-lv is the paper's LinDistFlow model; --model is for pandapower "
                  "nets")
        import pandapower.networks as pn

        pnet = pn.create_cigre_network_lv()
        fm = cigre_lv_five(tau_s=tau)
    else:
        path = Path(source)
        if not path.is_file():
            _fail(f"{source}: no such file (give 'cigre-lv' or a pandapower JSON net)")
        given = sum(bool(x) for x in (dg_buses, dg_params, dg_from_sgen))
        if given == 0:
            _fail("give the DG buses: --dg-buses, --dg-params or --dg-from-sgen")
        if given > 1:
            _fail("give the DG buses once: --dg-buses, --dg-params or --dg-from-sgen")
        dgs = _keys(dg_buses) if dg_buses else None
        rows = read_dg_params(dg_params) if dg_params is not None else None
        n_dg = len(dgs) if dgs is not None else len(rows) if rows is not None else None
        conns = _keys(connections) if connections else None
        if conns is not None and n_dg is not None and len(conns) != n_dg:
            _fail(f"--connections {connections!r}: give one connection bus per DG bus "
                  f"({n_dg} DGs), found {len(conns)}")
        pnet = _pandapower_net(path)
        if root is None and len(pnet.ext_grid) == 0:
            _fail(f"{source}: the net has no ext_grid; give the substation bus with --root")
        fm = feeder_from_pandapower(
            pnet, dgs, root=_keys(root)[0] if root else None, connections=conns,
            tau_s=tau, name=path.stem, model=model, dg_from_sgen=dg_from_sgen,
            asymmetric=asymmetric, dg_params=rows)
    try:
        val = validate_against_runpp(fm, pnet)
    except pandapower.LoadflowNotConverged as exc:
        _fail(f"{source}: pandapower's power flow of the net did not converge "
              f"({_first_line(exc) or 'LoadflowNotConverged'}); the model cannot be checked")
    cert = fm.structural_certificate()
    if output is not None:
        rio.write_system(output, fm.network)
    summary = _grid_summary(fm, val, cert, output)
    if json_out:
        _print_json(summary)
        return
    _print_grid(fm, val, cert, output)


def _grid_summary(fm: Any, val: dict[str, Any], cert: dict[str, Any],
                  output: Path | None) -> dict[str, Any]:
    """The ``grid --json`` object (keys read by scripts: see the docs' CLI page)."""
    return {
        "system": fm.network.name, "N": fm.network.N, "model": fm.meta.get("model"),
        "root": fm.meta.get("root"), "root_held": fm.meta.get("root_held"),
        "customers": [{"id": c.id, "bus": c.bus, "connection": c.connection,
                       "parent": c.parent, "tau_s": c.tau_s,
                       "kappa_var_per_v2": c.kappa_var_per_v2, "rating_var": c.rating_var,
                       "p_w": c.p_w, "qc_var": c.qc_var,
                       "p_dg_w": fm.meta.get("p_dg_w", {}).get(c.id, 0.0),
                       "ports": fm.meta.get("ports", {}).get(c.id, [c.connection]),
                       "v_ref_v": c.v_ref_v} for c in fm.customers],
        "q_g_nominal_var": fm.q_g_nominal.tolist(),
        "v_nominal_v": fm.v_nominal.tolist(),
        "units": "per phase: V (phase), W, var; sensitivities V^2/var",
        "runpp_max_abs_diff_v": val["max_abs_diff_v"],
        "validation": {"per_dg": val["per_dg"],
                       "sensitivity_rel_error_fro": val["sensitivity_rel_error_fro"],
                       "max_abs_diff_v": val["max_abs_diff_v"],
                       "sensitivity_model": val["sensitivity_model"],
                       "sensitivity_runpp": val["sensitivity_runpp"],
                       "reference": val["reference"]},
        "warnings": list(fm.warnings),
        "structural_certificate": cert, "notes": fm.notes,
        "output": str(output) if output else None,
    }


def _print_grid(fm: Any, val: dict[str, Any], cert: dict[str, Any],
                output: Path | None) -> None:
    typer.echo(f"{fm.network.name}: {fm.network.N} customers with DG inverters "
               f"({fm.meta.get('model')} model)")
    for c, v, q in zip(fm.customers, fm.v_nominal, fm.q_g_nominal, strict=True):
        ports = fm.meta.get("ports", {}).get(c.id, [])
        more = f", children at {', '.join(ports)}" if len(ports) > 1 else ""
        typer.echo(f"  {c.id}: {c.bus} at {c.connection} (upstream {c.parent or 'supply'}"
                   f"{more}), nominal voltage {v:.2f} V, q_g {q:.1f} var (rating "
                   f"{c.rating_var:.1f})")
    typer.echo("  against pandapower runpp on the net as saved "
               "(d(v^2)/dq_g relative error per DG; voltage level):")
    for row in val["per_dg"]:
        typer.echo(f"    {row['id']}: {100 * row['sensitivity_rel_error']:.3g} %, "
                   f"{row['v_diff_v']:+.3f} V")
    typer.echo(f"    total (Frobenius): {100 * val['sensitivity_rel_error_fro']:.3g} %; "
               f"largest voltage difference {val['max_abs_diff_v']:.3f} V")
    if cert["holds"]:
        typer.echo("  structural certificate (radial LinDistFlow feeder): Assumption 1 holds")
    else:
        failed = [k for k, ok in cert["conditions"].items() if not ok]
        why = ("the argument needs the LinDistFlow model" if failed == ["LinDistFlow model"]
               else "fails: " + ", ".join(failed))
        typer.echo(f"  structural certificate: does not apply ({why}); "
                   "decide Assumption 1 with: retro-lmi check SYSTEM.json")
    for w in fm.warnings:
        typer.echo(f"  warning: {w}")
    for note in fm.notes:
        typer.echo(f"  note: {note}")
    if output is not None:
        typer.echo(f"  system written to {output}; check it with: retro-lmi check {output}")


@app.command("examples")
@_errors()
def examples_cmd() -> None:
    """List the bundled example systems."""
    for name in rio.example_names():
        net = rio.load_example(name)
        typer.echo(f"{name:18s} N={net.N:<3d} {net.name}")


def main() -> None:
    """Entry point of the ``retro-lmi`` console script.

    SIGTERM is turned into :class:`Terminated` (a ``SystemExit`` with status
    ``128 + SIGTERM``), so that interrupted long runs still write their checkpoint and
    end with one line saying how to resume (see :func:`_errors`).
    """
    import signal

    def _term(signum: int, frame: Any) -> None:
        raise Terminated(128 + signum)

    signal.signal(signal.SIGTERM, _term)
    app()


from . import cli_report  # noqa: E402, F401 - registers the `report` command

if __name__ == "__main__":  # pragma: no cover
    # run the package's module (not this __main__ copy), so that every command is there
    from retro_lmi.cli import main as _main

    _main()
