"""The ``retro-lmi isolate`` command: which local test alarms first for an attack on
each subsystem (:func:`retro_lmi.timedomain.isolation.isolate`).

Exit status: 0 every first alarm is at the attacked subsystem (and, with
``--auto-disconnect``, no healthy subsystem is cut); 1 some isolation is wrong (a
healthy subsystem alarms first, or at the same time) or a healthy subsystem is cut; 2
bad input; 3 undecided (some attacked subsystem's test never alarms, or was already in
alarm at the attack start, and nothing alarmed wrongly); 4 internal error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .common import (
    EXIT_NEGATIVE,
    EXIT_UNDECIDED,
    AfterCutOpt,
    ArmAfterOpt,
    E0Opt,
    GammaOpt,
    JsonOpt,
    NoiseCovOpt,
    QuietOpt,
    X0Opt,
    _designs_and_gains,
    _errors,
    _load_system,
    _parse_initial,
    _print_json,
    _progress,
    _read_noise,
)


@_errors()
def isolate(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    gains: Annotated[Path | None, typer.Argument(help="Gains file (retro-lmi/gains@1); "
                                                 "not needed for --design zero.")] = None,
    design: Annotated[list[str] | None, typer.Option(help="retrofit | conventional | naive "
                                                     "| zero (repeat or comma-separate; "
                                                     "default zero,conventional,retrofit)."
                                                     )] = None,
    attack: Annotated[list[str] | None, typer.Option(help="ID:CHANNEL[INDEX]:KIND:PARAMS"
                                                     "@START, one scenario each "
                                                     "(repeatable; default a unit step at "
                                                     "1 s on each subsystem).")] = None,
    noise: Annotated[str | None, typer.Option(help="Noise standard deviations, e.g. "
                                              "'y=0.01,x=0.001'.")] = None,
    noise_cov: NoiseCovOpt = None,
    far: Annotated[float | None, typer.Option(help="With --noise: calibrate each test's "
                                              "threshold for this many false alarms per "
                                              "hour (Monte Carlo).")] = None,
    runs: Annotated[int | None, typer.Option(help="Monte Carlo runs for --far (default "
                                             "10).", show_default=False)] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the noise generator (needs "
                                             "--noise; default 0).", show_default=False)
                    ] = None,
    auto_disconnect: Annotated[bool, typer.Option("--auto-disconnect", help="Disconnect "
                                                  "Sigma_i when its local test fires; "
                                                  "report the healthy ones cut.")] = False,
    t_end: Annotated[float, typer.Option("--t-end", help="Horizon (s).")] = 10.0,
    dt: Annotated[float | None, typer.Option(
        help="Step (s; default 0.01). A discrete-time system steps at its sampling "
        "period (the system file's dt).", show_default=False)] = None,
    x0: X0Opt = None,
    e0: E0Opt = None,
    arm_after: ArmAfterOpt = 0.0,
    gamma: GammaOpt = "network",
    after_cut: AfterCutOpt = "separate",
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Which local test alarms first, and when, for an attack on each subsystem.

    The first alarm of every detector (each subsystem's local test, normalised as in
    simulate), their order, and whether the first is at the attacked subsystem. Exit 0:
    every first alarm correct; 1: some isolation wrong or a healthy subsystem cut; 3:
    undecided (no alarm at the attacked subsystem). Every run starts from --x0 with the
    estimation error --e0; no first alarm (nor cut) before --arm-after.
    """
    from ..timedomain import RunSettings
    from ..timedomain.attacks import parse_attack
    from ..timedomain.isolation import isolate as run_isolation
    from ..timedomain.settings import attack_scenarios

    net = _load_system(system, None)
    designs, H = _designs_and_gains(net, design, gains, "zero,conventional,retrofit")
    noise_d = _read_noise(noise, noise_cov, net, net.dt or (0.01 if dt is None else dt))
    # every value and combination rule is RunSettings.validate's (its errors name the
    # flags, cli.common.SETTING_FLAGS)
    with _errors():
        run = RunSettings.build(
            t_end=t_end, dt=dt, noise=noise_d or None, seed=seed, far=far, runs=runs,
            auto_disconnect=auto_disconnect, x0=_parse_initial(x0, "--x0", net),
            e0=_parse_initial(e0, "--e0", net), arm_after=arm_after, gamma=gamma,
            after_cut=after_cut).validate(net, task="isolate")
        scenarios = attack_scenarios(net, None if not attack else
                                     [[parse_attack(a)] for a in attack], run.t_end)
        run.check_scenarios(scenarios, "isolate")
    total = len(designs) * len(scenarios)
    with _errors(), _progress(not quiet, "isolation runs", total) as bar:
        result = run_isolation(net, H, designs, attacks=scenarios, settings=run,
                               progress=None if bar is None else lambda d, t: bar(1))
    report = result.to_dict()
    if noise_cov is not None:   # settings.noise holds the per-sample covariances
        report["settings"]["noise_cov"] = str(noise_cov)
    if json_out:
        _print_json(report)
    else:
        _print_text(report, list(net.ids))
    if result.any_wrong:
        raise typer.Exit(EXIT_NEGATIVE)
    if not result.all_correct:
        raise typer.Exit(EXIT_UNDECIDED)


def _print_text(report: dict[str, Any], ids: list[str]) -> None:
    """A table per design: a row per attacked subsystem, a column per detector."""
    s = report["settings"]
    typer.echo(f"isolation on {report['system'] or 'system'} ({s['t_end']:g} s, dt "
               f"{s['dt']:g}" + (f", {s['far']:g} false alarms/h" if s["far"] else
                                 f", threshold {s['threshold']:g}") + ")")
    for d, rows in report["matrix"].items():
        cols = ["attacked", *ids, "first", "margin", "status"]
        body = []
        for a, times in rows.items():
            order = report["order"][d][a]
            margin = report["margin"][d][a]
            status = report["status"][d][a]
            cut = report["wrong_cuts"][d][a]
            body.append([a, *("-" if times[k] is None else f"{times[k]:.4g}" for k in ids),
                         order[0] if order else "-",
                         "-" if margin is None else f"{margin:+.3g}",
                         status + (f", cut {','.join(cut)}" if cut else "")
                         + (f" ({report['correct_fraction'][d][a]:.0%} of runs correct)"
                            if s["far"] else "")])
        width = [max(len(c), *(len(r[k]) for r in body)) for k, c in enumerate(cols)]
        typer.echo(f"  {d}: first alarm (s) of each detector")
        for r in [cols, *body]:
            typer.echo(("    " + "  ".join(v.ljust(w) for v, w in zip(r, width, strict=True)))
                       .rstrip())
    for n in report["notes"]:
        typer.echo(f"  note: {n}")
