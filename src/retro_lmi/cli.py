"""The ``retro-lmi`` command line.

Exit status: 0 success (for ``check``: Assumption 1 holds), 1 a negative verdict,
2 bad input (a one-line error on stderr, no traceback).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer

from . import io as rio
from .exceptions import (
    DimensionError,
    FormatError,
    IllPosedError,
    NotDetectableError,
    SolverError,
    VerificationError,
)
from .system import Network

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Disconnection-aware attack detection: Assumption 1 checks and observer designs.",
)

EXIT_OK, EXIT_NEGATIVE, EXIT_BAD_INPUT = 0, 1, 2
BAD_INPUT = (FormatError, DimensionError, IllPosedError, NotDetectableError, ValueError,
             OSError)
#: Failures that are a negative answer rather than bad input (exit status 1).
FAILED = (SolverError, VerificationError)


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
    except FAILED as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        typer.echo(f"retro-lmi: error: {msg}", err=True)
        raise typer.Exit(EXIT_NEGATIVE) from None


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
def _progress(enabled: bool, description: str, total: int | None = None
              ) -> Iterator[Callable[[int], None] | None]:
    """A rich progress bar on stderr (count, rate, elapsed, ETA when the total is
    known); a no-op when disabled or when stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                  TextColumn("{task.completed:,.0f}"), TextColumn("{task.speed}/s"),
                  TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, transient=True) as prog:
        task = prog.add_task(description, total=total)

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
    jobs: Annotated[int, typer.Option(help="Worker processes (>= 1).")] = 1,
    margin: Annotated[float, typer.Option(help="Stable means spectral abscissa "
                                          "< -margin (>= 0).")] = 1e-9,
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
    """Check Assumption 1: every sub-network is well-posed and stable."""
    from .resilience import check_assumption1

    net = _load_system(system, example)
    if jobs < 1:
        _fail(f"--jobs {jobs}: must be >= 1")
    if not (margin >= 0 and math.isfinite(margin)):
        _fail(f"--margin {margin}: must be a finite number >= 0")
    if method not in ("auto", "exact", "brute", "certificate"):
        _fail(f"--method {method!r}: use auto, exact, brute or certificate")
    if backend not in ("auto", "serial", "processes", "dask"):
        _fail(f"--backend {backend!r}: use auto, serial, processes or dask")
    total = (2**net.N - 1) if method == "brute" and net.N <= 30 else None
    with _bad_input(), _progress(not quiet, "checking sub-networks", total) as prog:
        report = check_assumption1(net, method=method, jobs=jobs,  # type: ignore[arg-type]
                                   margin=margin, progress=prog, backend=backend,
                                   scheduler=scheduler, checkpoint=checkpoint,
                                   first_failure=first_failure)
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
    with _bad_input():
        return Region(**parts)


@app.command()
def design(
    system: SystemArg = None,
    example: ExampleOpt = None,
    method: Annotated[str, typer.Option(help="retrofit | naive | conventional | zero")
                      ] = "retrofit",
    decay: Annotated[float | None, typer.Option(help="Required decay rate: error "
                                                "eigenvalues with Re < -DECAY.")] = None,
    region: Annotated[str | None, typer.Option(help="LMI region, e.g. "
                                               "'decay=1,disk=-3:2.5,sector=45deg'.")] = None,
    lqr_q: Annotated[str | None, typer.Option("--lqr-q", help="Riccati state weight Q "
                                              "(number or JSON matrix).")] = None,
    lqr_r: Annotated[str | None, typer.Option("--lqr-r", help="Riccati output weight R "
                                              "(number or JSON matrix).")] = None,
    max_gain: Annotated[float | None, typer.Option(help="Bound on ||H_i|| (LMI designs)."
                                                   )] = None,
    max_decay: Annotated[bool, typer.Option("--max-decay", help="Retrofit: maximise each "
                                            "local decay rate with ||H_i|| <= max-gain.")
                         ] = False,
    form: Annotated[str, typer.Option(help="Conventional: structured (one full-network "
                                      "LMI) or local (local LQR gains in eq. 2).")
                    ] = "structured",
    subsets: Annotated[str, typer.Option(help="Naive: all | strongly_connected | full.")
                       ] = "all",
    max_subsystems: Annotated[int, typer.Option(help="Naive: refuse larger N.")] = 12,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the gains "
                                                "(retro-lmi/gains@1).")] = None,
    jobs: Annotated[int, typer.Option(help="Workers for the retrofit synthesis.")] = 1,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask")] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler "
                                                  "tcp://HOST:PORT.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Design observer gains (written as retro-lmi/gains@1 with -o)."""
    from .observers.designs import (
        conventional_design,
        naive_design,
        retrofit_design,
        zero_design,
    )

    net = _load_system(system, example)
    if decay is not None and not math.isfinite(decay):
        _fail(f"--decay {decay}: must be a finite number")
    if max_gain is not None and not (math.isfinite(max_gain) and max_gain >= 0):
        _fail(f"--max-gain {max_gain}: must be a finite number >= 0")
    if max_decay and (decay is not None or region is not None or lqr_q is not None
                      or lqr_r is not None):
        _fail("--max-decay maximises the decay rate: it excludes --decay, --region, "
              "--lqr-q and --lqr-r")
    if jobs < 1:
        _fail(f"--jobs {jobs}: must be >= 1")
    if backend not in ("auto", "serial", "processes", "dask"):
        _fail(f"--backend {backend!r}: use auto, serial, processes or dask")
    par: dict[str, Any] = {"jobs": jobs, "backend": backend, "scheduler": scheduler}
    Q = _parse_weight(lqr_q, "--lqr-q")
    R = _parse_weight(lqr_r, "--lqr-r")
    reg = _parse_region(region, decay)
    with _bad_input():
        if method == "zero":
            d = zero_design(net)
        elif method == "retrofit":
            if reg is not None and (Q is not None or R is not None):
                _fail("--lqr-q/--lqr-r (Riccati) and --decay/--region (LMI) exclude each other")
            if max_decay:
                d = retrofit_design(net, method="max-decay", max_gain=max_gain, **par)
            elif reg is not None:
                d = retrofit_design(net, method="lmi", region=reg, max_gain=max_gain, **par)
            else:
                d = retrofit_design(net, method="riccati", Q=Q, R=R, **par)
        elif method == "conventional":
            if form not in ("structured", "local"):
                _fail(f"--form {form!r}: use structured or local")
            d = conventional_design(net, method=form,  # type: ignore[arg-type]
                                    decay=decay, max_gain=max_gain, Q=Q, R=R)
        elif method == "naive":
            if subsets not in ("all", "strongly_connected", "full"):
                _fail(f"--subsets {subsets!r}: use all, strongly_connected or full")
            d = naive_design(net, decay=decay, subsets=subsets,  # type: ignore[arg-type]
                             max_subsystems=max_subsystems, max_gain=max_gain)
        else:
            _fail(f"--method {method!r}: use retrofit, naive, conventional or zero")
    if output is not None:
        with _bad_input():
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
        for note in d.notes:
            typer.echo(f"  note: {note}")
        if d.local:
            worst = max(d.local.values(), key=lambda g: g.abscissa)
            typer.echo(f"  slowest local error pole: {worst.abscissa:.6g}")
        if output is not None:
            typer.echo(f"  gains written to {output}")
        elif not json_out:
            typer.echo("  (no -o given: gains not written)")


@app.command()
def verify(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    gains: Annotated[Path, typer.Argument(help="Gains file (retro-lmi/gains@1).")],
    method: Annotated[str, typer.Option(help="auto | exact | brute")] = "auto",
    jobs: Annotated[int, typer.Option(help="Workers.")] = 1,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask")] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler "
                                                  "tcp://HOST:PORT.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Verify the same gains as zero, eq. 2 (conventional) and eq. 6 (retrofit) on
    every sub-network. Exit 0 when the retrofit observer is stable on all of them."""
    from .verify import verify_gains

    net = _load_system(system, None)
    if method not in ("auto", "exact", "brute"):
        _fail(f"--method {method!r}: use auto, exact or brute")
    with _bad_input():
        if jobs < 1:
            _fail(f"--jobs {jobs}: must be >= 1")
        H = rio.read_gains(gains, net)
        rep = verify_gains(net, H, method=method, jobs=jobs,  # type: ignore[arg-type]
                           backend=backend, scheduler=scheduler)
    ok = rep["retrofit"].stable_everywhere and (rep["retrofit"].theorem_max_error or 0) < 1e-6
    if json_out:
        _print_json(rep.to_dict())
    else:
        typer.echo(f"verification of {gains} on {net.name or 'system'} (N = {net.N}), "
                   f"method {rep.method}, {rep.seconds:.3g} s")
        for name, r in rep.results.items():
            typer.echo(f"  {name:12s} worst abscissa {r.worst_abscissa:+.6g} at "
                       f"{_fmt_subset(r.worst_subset)}; unstable {r.n_unstable:,} of "
                       f"{r.subsets_checked:,}; full network {r.full_abscissa:+.6g}")
        rr = rep["retrofit"]
        typer.echo(f"  retrofit theorem max error {rr.theorem_max_error:.2e}, retrofit "
                   f"condition max {rr.retrofit_condition_max:.2e}")
        for note in rep.notes:
            typer.echo(f"  note: {note}")
    raise typer.Exit(EXIT_OK if ok else EXIT_NEGATIVE)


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


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@app.command()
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
                                                  "Sigma_i when its local test fires.")
                               ] = False,
    threshold: Annotated[float, typer.Option(help="Threshold of the normalised residual "
                                             "test.")] = 0.95,
    restore_after: Annotated[float | None, typer.Option(help="With --auto-disconnect: "
                                                        "reconnect this many seconds after "
                                                        "the alarm.")] = None,
    noise: Annotated[str | None, typer.Option(help="Noise standard deviations, e.g. "
                                              "'y=0.01,x=0.001'.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the noise generator.")] = 0,
    far: Annotated[float | None, typer.Option(help="With --noise: also report the "
                                              "detection delay of each test at this "
                                              "false-alarm rate per hour (Monte Carlo).")
                   ] = None,
    runs: Annotated[int, typer.Option(help="Monte Carlo runs for --far.")] = 10,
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
    """Simulate plant and observer(s) under attacks and disconnections."""
    from .attacks import parse_attack, validate_attacks
    from .detect import (
        NormalizedThreshold,
        delay_at_false_alarm_rate,
        detection_times,
        peak_deviation,
        residual_dc_gain,
        residual_slices,
    )
    from .simulate import Simulator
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
        with _bad_input():
            H = rio.read_gains(gains, net)
    elif any(d != "zero" for d in designs):
        _fail("GAINS.json is needed unless --design zero")
    if not (math.isfinite(t_end) and t_end > 0):
        _fail(f"--t-end {t_end}: must be a finite number > 0")
    if not (math.isfinite(dt) and 0 < dt <= t_end):
        _fail(f"--dt {dt}: must be > 0 and <= --t-end")
    if not (math.isfinite(threshold) and threshold > 0):
        _fail(f"--threshold {threshold}: must be > 0")
    if runs < 1:
        _fail(f"--runs {runs}: must be >= 1")
    with _bad_input():
        attacks = validate_attacks(net, [parse_attack(a) for a in (attack or [])], t_end)
    events = []
    for text in disconnect or []:
        ids, t = _parse_timed_ids(text, "--disconnect", net)
        events.append((t, "d", ids))
    for text in reconnect or []:
        ids, t = _parse_timed_ids(text, "--reconnect", net)
        events.append((t, "r", ids))
    with _bad_input():
        evs = [ev_disconnect(ids, t) if k == "d" else ev_reconnect(ids, t)
               for t, k, ids in sorted(events, key=lambda e: e[0])]
    noise_d = _parse_noise(noise)
    if far is not None and not noise_d:
        _fail("--far needs --noise (false alarms need noise)")
    if auto_disconnect and not attacks:
        _fail("--auto-disconnect needs an --attack (its size normalises the test)")
    if output is not None and output.suffix not in (".npz", ".csv"):
        _fail(f"-o {output}: use a .npz or .csv file name")
    if plot is not None and plot.suffix not in (".png", ".pdf", ".svg"):
        _fail(f"--plot {plot}: use a .png, .pdf or .svg file name")

    results: dict[str, Any] = {}
    report: dict[str, Any] = {"system": net.name, "t_end": t_end, "dt": dt,
                              "attacks": [a.label for a in attacks], "designs": {}}
    slices = residual_slices(net)
    first = attacks[0] if attacks else None
    with _bad_input():
        for d in designs:
            sim = Simulator(net, H, design=d, dt=dt)
            gamma = {}
            if first is not None:
                gamma = residual_dc_gain(sim, first)
                # each local test is normalised by the DC gain of an attack of the same
                # kind on its own subsystem (what O_i can know at design time)
                own = {sid: residual_dc_gain(sim, _same_kind(first, sid, net))[sid]
                       if _same_kind(first, sid, net) is not None else gamma[sid]
                       for sid in net.ids}
            else:
                own = {}
            on_step = None
            if auto_disconnect and first is not None:
                scale = 1.0 / abs(first.amplitude) if first.amplitude else 1.0
                on_step = NormalizedThreshold(slices, own, threshold, scale).online(dt)
            res = sim.run(t_end, attacks=attacks, events=evs, noise=noise_d, seed=seed,
                          on_step=on_step, restore_after=restore_after)
            nominal = sim.run(t_end, events=evs, noise=noise_d, seed=seed)
            entry: dict[str, Any] = {"topology": [[t, list(c)] for t, c in res.topology],
                                     "alarms": res.alarms}
            if first is not None:
                scale = 1.0 / abs(first.amplitude) if first.amplitude else 1.0
                det = NormalizedThreshold(slices, own, threshold, scale)
                times = detection_times(res, det, after=first.start)
                entry["detection_times"] = {k: _json_float(v) for k, v in times.items()}
                entry["gamma"] = {k: v.tolist() for k, v in own.items()}
                t_att = times.get(first.subsystem, math.nan)
                entry["detection_delay"] = _json_float(t_att - first.start)
                healthy = [sid for sid in net.ids if sid not in {a.subsystem for a in attacks}]
                entry["peak_deviation_healthy"] = {
                    k: v for k, v in peak_deviation(res, nominal, healthy).items()}
                entry["residual_final"] = {sid: res.residual_of(sid)[-1].tolist()
                                           for sid in net.ids}
                if far is not None:
                    entry["delay_at_far"] = {}
                    with _progress(not quiet, f"Monte Carlo {d}", 3) as prog:
                        for test in ("normalized", "chi2", "cusum"):
                            r = delay_at_false_alarm_rate(
                                sim, first, test=test, noise=noise_d, target_per_hour=far,
                                t_end=t_end, runs=runs, seed=seed)
                            entry["delay_at_far"][test] = {
                                "threshold": r.threshold,
                                "false_alarms_per_hour": r.achieved_per_hour,
                                "median_delay": _json_float(r.median_delay),
                                "detected_fraction": r.detected_fraction}
                            if prog is not None:
                                prog(1)
            results[d] = (res, own)
            report["designs"][d] = entry
    with _bad_input():
        for target in (output, plot):
            if target is not None:
                target.parent.mkdir(parents=True, exist_ok=True)
    if plot is not None:
        _simulation_figure(results, report, plot, threshold, first)
        report["plot"] = str(plot)
    if output is not None:
        with _bad_input():
            for d, (res, _) in results.items():
                target = output if len(results) == 1 else output.with_name(
                    f"{output.stem}_{d}{output.suffix}")
                (res.to_npz if output.suffix == ".npz" else res.to_csv)(target)
                report["designs"][d]["output"] = str(target)
    if json_out:
        _print_json(report)
    else:
        typer.echo(f"simulated {net.name or 'system'} for {t_end:g} s (dt {dt:g}), "
                   f"attacks: {', '.join(report['attacks']) or 'none'}")
        for d, entry in report["designs"].items():
            line = f"  {d:12s}"
            if "detection_delay" in entry:
                dd = entry["detection_delay"]
                line += (f" detection delay at {first.subsystem if first else ''}: "
                         f"{'none' if dd is None else f'{dd:.3g} s'}")
                peak = max(entry["peak_deviation_healthy"].values(), default=0.0)
                line += f"; peak healthy deviation {peak:.3g}"
            if entry["alarms"]:
                line += "; alarms " + ", ".join(f"{k}@{v:.3g}" for k, v in
                                                entry["alarms"].items())
            typer.echo(line)
            for test, r in entry.get("delay_at_far", {}).items():
                md = r["median_delay"]
                typer.echo(f"      {test:10s} at {far:g} false alarms/h: median delay "
                           f"{'none' if md is None else f'{md:.3g} s'} "
                           f"(detected {r['detected_fraction']:.0%})")
        if output is not None:
            typer.echo(f"  trajectories written to {output}")
        if plot is not None:
            typer.echo(f"  figure written to {plot}")


def _simulation_figure(results: dict[str, Any], report: dict[str, Any], plot: Path,
                       threshold: float, first: Any) -> None:
    from matplotlib.figure import Figure

    from .plotting import plot_residuals, save_figure

    fig = Figure(figsize=(7.5, 3.2 * len(results)), layout="constrained")
    axes = fig.subplots(len(results), 1, squeeze=False)[:, 0]
    for ax, (d, (res, own)) in zip(axes, results.items(), strict=True):
        scale = 1.0 / abs(first.amplitude) if first is not None and first.amplitude else 1.0
        plot_residuals(res, gamma=own or None, scale=scale,
                       threshold=threshold if own else None,
                       detections={k: v for k, v in report["designs"][d].get(
                           "detection_times", {}).items() if v is not None},
                       ax=ax, title=f"{d} observer")
    with _bad_input():
        save_figure(fig, plot)


def _same_kind(a: Any, sid: str, net: Network) -> Any:
    """The attack ``a`` moved to subsystem ``sid`` (None if that channel is too small)."""
    from .attacks import Attack

    size = {"x": "n", "w": "q", "y": "l", "r": "m"}[a.channel]
    if a.index >= getattr(net[sid], size):
        return None
    return Attack(sid, a.channel, a.index, a.kind, a.amplitude, a.start, a.freq,
                  a.duration, a.times, a.values, a.hold_last)


@app.command()
def grid(
    source: Annotated[str, typer.Argument(help="'cigre-lv' (the paper's five-customer "
                                          "feeder) or a pandapower net saved as JSON.")],
    dg_buses: Annotated[str | None, typer.Option("--dg-buses", help="Comma-separated DG "
                                                 "bus names or indices (pandapower net).")
                        ] = None,
    root: Annotated[str | None, typer.Option(help="Substation bus (default: the "
                                             "ext_grid bus).")] = None,
    connections: Annotated[str | None, typer.Option(help="Comma-separated connection "
                                                    "buses, one per DG.")] = None,
    tau: Annotated[float, typer.Option(help="Inverter time constant (s).")] = 1.0,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write the system "
                                                "(retro-lmi/system@1).")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Build the paper's inverter network from a radial pandapower feeder."""
    try:
        import pandapower  # noqa: F401

        from .grids import cigre_lv_five, feeder_from_pandapower, validate_against_runpp
    except ImportError:
        _fail("the grid command needs pandapower (pip install pandapower)")

    def _key(x: str) -> str | int:
        return int(x) if x.strip().lstrip("-").isdigit() else x.strip()

    with _bad_input():
        if source == "cigre-lv":
            if dg_buses or connections or root:
                _fail("cigre-lv fixes its DG buses; --dg-buses/--root/--connections are for "
                      "pandapower nets")
            import pandapower.networks as pn

            pnet = pn.create_cigre_network_lv()
            model = cigre_lv_five(tau_s=tau)
        else:
            import pandapower as pp

            path = Path(source)
            if not path.is_file():
                _fail(f"{source}: no such file (give 'cigre-lv' or a pandapower JSON net)")
            if not dg_buses:
                _fail("--dg-buses is needed for a pandapower net")
            try:
                pnet = pp.from_json(str(path))
            except Exception as exc:  # noqa: BLE001 - pandapower raises many kinds
                _fail(f"{source}: not a pandapower JSON net ({type(exc).__name__}: {exc})")
            model = feeder_from_pandapower(
                pnet, [_key(b) for b in dg_buses.split(",")],
                root=_key(root) if root else None,
                connections=[_key(c) for c in connections.split(",")] if connections
                else None, tau_s=tau, name=path.stem)
        val = validate_against_runpp(model, pnet)
        cert = model.structural_certificate()
    if output is not None:
        with _bad_input():
            rio.write_system(output, model.network)
    summary = {
        "system": model.network.name, "N": model.network.N,
        "customers": [{"id": c.id, "bus": c.bus, "connection": c.connection,
                       "parent": c.parent, "tau_s": c.tau_s,
                       "kappa_var_per_v2": c.kappa_var_per_v2, "rating_var": c.rating_var,
                       "p_w": c.p_w, "qc_var": c.qc_var} for c in model.customers],
        "q_g_nominal_var": model.q_g_nominal.tolist(),
        "v_nominal_v": model.v_nominal.tolist(),
        "runpp_max_abs_diff_v": val["max_abs_diff_v"],
        "structural_certificate": cert, "notes": model.notes,
        "output": str(output) if output else None,
    }
    if json_out:
        _print_json(summary)
        return
    typer.echo(f"{model.network.name}: {model.network.N} customers with DG inverters")
    for c, v in zip(model.customers, model.v_nominal, strict=True):
        typer.echo(f"  {c.id}: {c.bus} at {c.connection} (upstream {c.parent or 'substation'})"
                   f", nominal voltage {v:.2f} V")
    typer.echo(f"  LinDistFlow vs pandapower runpp: largest difference "
               f"{val['max_abs_diff_v']:.3f} V")
    typer.echo(f"  structural certificate (radial feeder): "
               f"{'Assumption 1 holds' if cert['holds'] else 'does not apply'}")
    for note in model.notes:
        typer.echo(f"  note: {note}")
    if output is not None:
        typer.echo(f"  system written to {output}; check it with: retro-lmi check {output}")


@app.command("examples")
def examples_cmd() -> None:
    """List the bundled example systems."""
    for name in rio.example_names():
        net = rio.load_example(name)
        typer.echo(f"{name:18s} N={net.N:<3d} {net.name}")


def main() -> None:
    """Entry point of the ``retro-lmi`` console script.

    SIGTERM is turned into a normal exit, so that interrupted long runs still write
    their checkpoint.
    """
    import signal

    def _term(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _term)
    app()


from . import cli_report  # noqa: E402, F401 - registers the `report` command

if __name__ == "__main__":  # pragma: no cover
    # run the package's module (not this __main__ copy), so that every command is there
    from retro_lmi.cli import main as _main

    _main()
