"""The ``retro-lmi simulate`` command: plant and observers under attacks and
disconnections (:func:`retro_lmi.timedomain.compare.compare_designs`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from ..system import Network
from .common import (
    AfterCutOpt,
    ArmAfterOpt,
    E0Opt,
    GammaOpt,
    JsonOpt,
    NoiseCovOpt,
    QuietOpt,
    X0Opt,
    _bad_input,
    _check_output,
    _designs_and_gains,
    _errors,
    _fail,
    _load_system,
    _parse_initial,
    _print_json,
    _progress,
    _read_noise,
)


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
    noise_cov: NoiseCovOpt = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the noise generator (needs "
                                             "--noise; default 0).", show_default=False)
                    ] = None,
    far: Annotated[float | None, typer.Option(help="With --noise and --attack: also "
                                              "report the detection delay of each test at "
                                              "this false-alarm rate per hour (Monte "
                                              "Carlo).")] = None,
    runs: Annotated[int | None, typer.Option(help="Monte Carlo runs for --far (default "
                                             "10).", show_default=False)] = None,
    calibration_seconds: Annotated[float | None, typer.Option(
        "--calibration-seconds", help="Seconds of stationary noise that calibrate each "
        "threshold for --far, and again that measure its false-alarm rate out of sample "
        "(default: 20 expected false alarms, 20 * 3600 / FAR, at least 3600).",
        show_default=False)] = None,
    roc: Annotated[bool, typer.Option("--roc", help="With --far: also the ROC curve "
                                      "(false alarms per hour against detection "
                                      "probability) of each test on the same Monte Carlo "
                                      "runs; in --json as 'roc', and with --plot a "
                                      "second figure NAME_roc.SUFFIX.")] = False,
    roc_horizon: Annotated[float | None, typer.Option(
        "--roc-horizon", help="With --roc: detection window after the attack start (s; "
        "default up to --t-end).", show_default=False)] = None,
    t_end: Annotated[float, typer.Option("--t-end", help="Horizon (s).")] = 10.0,
    dt: Annotated[float | None, typer.Option(
        help="Step (s; default 0.01). A discrete-time system steps at its sampling "
        "period (the system file's dt).", show_default=False)] = None,
    x0: X0Opt = None,
    e0: E0Opt = None,
    arm_after: ArmAfterOpt = 0.0,
    gamma: GammaOpt = "network",
    after_cut: AfterCutOpt = "separate",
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
    Every run starts from --x0 with the estimation error --e0; alarms before
    --arm-after are not counted at all.
    """
    from contextlib import ExitStack

    from ..plotting import save_figure
    from ..timedomain import RunSettings
    from ..timedomain.attacks import parse_attack, validate_attacks
    from ..timedomain.compare import compare_designs
    from ..timedomain.simulate import disconnect as ev_disconnect
    from ..timedomain.simulate import reconnect as ev_reconnect

    net = _load_system(system, None)
    designs, H = _designs_and_gains(net, design, gains, "retrofit")
    with _errors():
        attacks = [parse_attack(a) for a in (attack or [])]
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
    noise_d = _read_noise(noise, noise_cov, net, net.dt or (0.01 if dt is None else dt))
    # every value and combination rule is RunSettings.validate's (its errors name the
    # flags, cli.common.SETTING_FLAGS)
    with _errors():
        run = RunSettings.build(
            t_end=t_end, dt=dt, noise=noise_d or None, seed=seed, threshold=threshold,
            far=far, runs=runs, calibration_seconds=calibration_seconds, events=evs,
            auto_disconnect=auto_disconnect, restore_after=restore_after,
            x0=_parse_initial(x0, "--x0", net), e0=_parse_initial(e0, "--e0", net),
            arm_after=arm_after, gamma=gamma, after_cut=after_cut, roc=roc,
            roc_horizon=roc_horizon).validate(net)
        attacks = validate_attacks(net, attacks, run.t_end)
        run.check_scenarios([tuple(attacks)])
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
    plot_roc = (plot.with_name(f"{plot.stem}_roc{plot.suffix}") if plot is not None and roc
                else None)
    _check_output(plot_roc, "--plot")
    _check_memory(net, designs, attacks, run, held=(len(designs) if (outputs or plot)
                                                     else 1) + bool(attacks))

    report: dict[str, Any] = {"system": net.name, "t_end": run.t_end, "dt": run.step,
                              "time_base": net.time_base, "sample_period": net.dt,
                              "attacks": [a.label for a in attacks],
                              "after_cut": run.cut_mode, **run.start(net), "designs": {}}
    if noise_cov is not None:   # the per-sample covariances the intensities gave
        report.update(noise_cov=str(noise_cov), noise=noise_d)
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

        comparison = compare_designs(net, H, designs, attacks=[attacks], settings=run,
                                     keep_results=bool(outputs) or plot is not None,
                                     progress=tick)
    results = {row.design: row for row in comparison.rows}
    for row in comparison.rows:
        report["designs"][row.design] = row.to_dict()
    if plot is not None:
        fig = comparison.plot("residuals")
        with _bad_input():
            save_figure(fig, plot)
        report["plot"] = str(plot)
    if plot_roc is not None:
        with _bad_input():
            save_figure(comparison.plot_roc(), plot_roc)
        report["plot_roc"] = str(plot_roc)
    if outputs:
        for d, target in zip(results, outputs, strict=True):
            res_d = results[d].result
            assert res_d is not None  # kept: keep_results
            (res_d.to_npz if target.suffix == ".npz" else res_d.to_csv)(target)
            report["designs"][d]["output"] = str(target)
    if json_out:
        _print_json(report)
        return
    typer.echo(f"simulated {net.name or 'system'} for {run.t_end:g} s (dt {run.step:g}), "
               f"attacks: {', '.join(report['attacks']) or 'none'}")
    for d, entry in report["designs"].items():
        typer.echo(f"  {d:12s} " + _detection_line(entry, first, t_end))
        cals = entry.get("far_calibration", {})
        for test, r in entry.get("delay_at_far", {}).items():
            md = r["median_delay"]
            extra = (f", {r['runs_in_alarm_at_start']} run(s) already in alarm at attack "
                     "start" if r["runs_in_alarm_at_start"] else "")
            c = cals.get(test)
            rate = ("" if c is None else
                    f"; out of sample {c['out_of_sample_per_hour']:.3g}/h "
                    f"[{c['ci95'][0]:.3g}, {c['ci95'][1]:.3g}]")
            typer.echo(f"      {test:10s} at {far:g} false alarms/h: median delay "
                       f"{'none' if md is None else f'{md:.3g} s'} "
                       f"(detected {r['detected_fraction']:.0%}{extra}{rate})")
    if output is not None:
        typer.echo(f"  trajectories written to {', '.join(str(p) for p in outputs)}")
    if roc:
        typer.echo("  " + comparison.roc_table().replace("\n", "\n  "))
    if plot is not None:
        typer.echo(f"  figure written to {plot}")
    if plot_roc is not None:
        typer.echo(f"  ROC figure written to {plot_roc}")


def _check_memory(net: Network, designs: list[str], attacks: list[Any], run: Any,
                  held: int) -> None:
    """Exit 2 before anything of the run's length is allocated when the runs held at
    once would not fit: ``held`` runs (each design's result when it is written or
    plotted, else one; the attack-free reference run), with ``--far`` one Monte Carlo
    run, the calibration and validation residuals (``--calibration-seconds`` of samples
    each, plus the burn-in, the attacked subsystem's columns and its statistic) and the
    Monte Carlo runs' residuals."""
    from ..timedomain.detect.calibration import MAX_BURN_IN_FRACTION, MAX_CHAINS
    from ..timedomain.simulate import (
        MAX_TRAJECTORY_BYTES,
        TrajectorySize,
        trajectory_size,
    )

    t_end, dt = run.t_end, run.step
    size = max((trajectory_size(net, t_end, dt, design=d, attacks=attacks,
                                noise=run.noise_map, events=run.events) for d in designs),
               key=lambda s: s.nbytes)
    held += run.far is not None
    need = held * size.nbytes
    what = f"{held} run(s) x {size.steps:,} steps x {size.width} values"
    if run.far is not None:
        cal = math.ceil(run.calibration_length / dt) + MAX_CHAINS
        l_own = max(s.l for s in net.subsystems)
        need += int(2 * cal * (1 + MAX_BURN_IN_FRACTION) * (l_own + 4) * 8)
        what += f" and {cal:,} calibration samples for --far"
        need += run.n_runs * size.steps * net.dims["l"] * 8
    if need > MAX_TRAJECTORY_BYTES:
        _fail(f"--dt {dt:g} with --t-end {t_end:g}: {what} would need "
              f"~{TrajectorySize.gib(need)} for the trajectory (steps x states; limit "
              f"{TrajectorySize.gib(MAX_TRAJECTORY_BYTES)}); increase --dt or shorten "
              "--t-end")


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

