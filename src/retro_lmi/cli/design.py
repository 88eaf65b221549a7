"""The ``retro-lmi design`` command: observer gains (:mod:`retro_lmi.observers.designs`),
verified before anything is written; its option parsers and checks."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from .. import io as rio
from ..exceptions import InvalidOptionError
from .common import (
    EXIT_NEGATIVE,
    ExampleOpt,
    JsonOpt,
    SystemArg,
    _bad_input,
    _check_output,
    _check_parallel,
    _errors,
    _fail,
    _first_line,
    _flag_words,
    _load_system,
    _one_of,
    _print_json,
)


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
    from ..observers.local import Region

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
    given = f"--region {text!r}" + ("" if decay is None else f" with --decay {decay:g}")
    try:
        region = Region(**parts)
    except InvalidOptionError as exc:
        _fail(f"{given}: {exc}")
    lo, hi = region.real_interval()
    if not lo < min(hi, 0.0):
        _fail(f"{given}: the region has no stable point (every z with {region.describe()} "
              "has Re z >= 0); move it into the left half-plane")
    return region


#: Which ``design`` options each method (and form / route) uses; any other given
#: option is an error naming both (nothing is ignored silently).
_DESIGN_OPTIONS = {
    "zero": set(),
    "retrofit": {"--decay", "--region", "--lqr-q", "--lqr-r", "--max-gain", "--max-decay",
                 "--jobs", "--backend", "--scheduler", "--noise-cov"},
    "conventional": {"--form", "--decay", "--max-gain", "--lqr-q", "--lqr-r"},
    "naive": {"--decay", "--max-gain", "--subsets", "--max-subsystems"},
}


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
    noise_cov: Annotated[Path | None, typer.Option("--noise-cov", help="Retrofit: local "
                                                   "Kalman gains from the process and "
                                                   "sensor noise in this JSON file "
                                                   "(retro-lmi/noise@1): intensities "
                                                   "(Kalman-Bucy) on a continuous-time "
                                                   "system, per-sample covariances (the "
                                                   "discrete Kalman filter) on a "
                                                   "discrete-time one.")] = None,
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
    from ..exceptions import NotDetectableError
    from ..observers.designs import (
        NAIVE_MAX_SUBSYSTEMS,
        NAIVE_SUBSETS,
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
        ("--backend", backend), ("--scheduler", scheduler), ("--noise-cov", noise_cov))
        if value is not None}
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
    family = _one_of("--subsets", "all" if subsets is None else subsets, NAIVE_SUBSETS)
    _check_parallel(1 if jobs is None else jobs, backend or "auto", scheduler)
    # combinations within a method
    if method == "retrofit":
        clash = sorted(given & {"--decay", "--region", "--lqr-q", "--lqr-r", "--max-gain",
                                "--max-decay"})
        if noise_cov is not None and clash:
            _fail(f"--noise-cov (Kalman gains from the covariances) excludes {clash[0]} "
                  "(it sets the Riccati weights Q = W, R = V itself)")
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
    cov = None
    if noise_cov is not None:
        from ..observers.kalman import read_noise_cov

        with _bad_input():
            cov = read_noise_cov(noise_cov)
    try:
        if method == "zero":
            d = zero_design(net)
        elif method == "retrofit":
            if cov is not None:
                d = retrofit_design(net, method="riccati", noise_cov=cov, **par)
            elif max_decay:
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
            d = naive_design(net, decay=decay, subsets=family,
                             max_subsystems=(NAIVE_MAX_SUBSYSTEMS if max_subsystems is None
                                             else max_subsystems), max_gain=max_gain)
    except NotDetectableError as exc:  # no observer can exist: a negative answer
        typer.echo(f"retro-lmi: error: {_flag_words(_first_line(exc))}", err=True)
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
        for note in d.notes:  # the library's parameter names as flags
            typer.echo(f"  note: {_flag_words(note)}")
        if d.local:
            worst = max(d.local.values(), key=lambda g: g.abscissa)
            what = "largest local rho - 1" if net.is_discrete else "slowest local error pole"
            typer.echo(f"  {what}: {worst.abscissa:.6g}")
        if output is not None:
            typer.echo(f"  gains written to {output}")
        else:
            typer.echo("  (no -o given: gains not written)")

