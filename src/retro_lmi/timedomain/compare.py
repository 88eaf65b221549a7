"""Compare observer designs on the same attacks: detection delay, false alarms, the
peak deviation of the healthy subsystems and, with noise, the delay at a false-alarm
rate.

For each design and each attack scenario, :func:`compare_designs` does what
``retro-lmi simulate`` does (the command is a thin caller of it):

1. **Normalisation** (per subsystem, :func:`normalisation`). Each local test ``i``
   divides its residual by ``gamma_i``, the DC gain of an attack of the same kind
   (channel, component) on its own subsystem ``i``: on the connected network with the
   design's observer (``gamma="network"``, the default, as the paper describes it) or
   on ``Sigma_i`` with ``O_i`` alone (``gamma="local"``, what ``O_i`` can compute from
   its own model); where subsystem ``i`` has no such component, the DC gain of the
   scenario's attack is used. The
   statistic is ``|a| ||eps_i|| / ||gamma_i||`` against the threshold (default 0.95),
   ``a`` the attack's amplitude.
2. **The run** with the attacks (and the events and noise), and the detections of
   every local test (:func:`retro_lmi.timedomain.detect.detections`): alarms before the earliest
   attack start are false alarms; a test in alarm at the attack start has no
   detection time.
3. **The nominal run**: the same run with every attack of zero amplitude (the same
   time grid, so the same noise samples); the peak ``|y_i - y_i^nominal|`` of each
   subsystem not attacked is its deviation (:func:`retro_lmi.timedomain.detect.peak_deviation`).
4. With ``far`` (and noise), the Monte Carlo delay of the normalised, chi-squared
   and CUSUM tests at a threshold calibrated for ``far`` false alarms per hour
   (:func:`retro_lmi.timedomain.detect.delay_at_false_alarm_rate`, on the scenario's first
   attack), calibrated on a stationary noise run of ``calibration_seconds`` (default
   enough for 20 false alarms at ``far``), with the false-alarm rate at that threshold
   measured out of sample on an independent run of the same length. The three tests
   share one set of seeded runs (:func:`retro_lmi.timedomain.detect.monte_carlo_runs`).
5. With ``far`` and ``roc``, the ROC curve of each of these tests on the same runs
   (:func:`retro_lmi.timedomain.detect.roc.roc_curve`: false alarms per hour with a Poisson
   interval, detection probability within ``roc_horizon`` with a Wilson interval),
   in :attr:`ComparisonRow.roc`; :meth:`Comparison.roc_table` and
   :meth:`Comparison.plot_roc` show them.

A scenario is one attack or several at once; the first is measured and normalises.

**Start-up** (``x0``, ``e0``, ``arm_after``; defaults change nothing): every run
starts from ``x0`` with the error ``e0``, and alarms before ``arm_after`` are not
counted; :mod:`retro_lmi.timedomain.simulate.initial` says precisely what is counted.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidOptionError
from ..io import NetworkLike, as_gains, as_network
from ..options import as_list, one_of
from ..system import Network
from .attacks import ATTACK_START_S as ATTACK_START_S
from .attacks import Attack, channel_size
from .comparison import Comparison as Comparison
from .comparison import ComparisonRow as ComparisonRow
from .detect import (
    GAMMA_MODES,
    GammaMode,
    NormalizedThreshold,
    TestKind,
    attack_onset,
    delay_at_false_alarm_rate,
    detections,
    monte_carlo_runs,
    peak_deviation,
    residual_dc_gain,
    residual_slices,
    roc_curve,
)
from .settings import RunSettings, attack_scenarios
from .settings import default_attacks as default_attacks
from .simulate import (
    DESIGN_NAMES,
    SimulationResult,
    Simulator,
    armed,
)

__all__ = ["ATTACK_START_S", "FAR_TESTS", "Comparison", "ComparisonRow", "compare_designs",
           "default_attacks", "normalisation"]

FloatArray = NDArray[np.float64]
#: The tests whose delay at a false-alarm rate is measured (in this order).
FAR_TESTS: tuple[TestKind, ...] = ("normalized", "chi2", "cusum")
Gains = Mapping[str, ArrayLike]




def same_kind(attack: Attack, subsystem: str, network: Network) -> Attack | None:
    """``attack`` moved to ``subsystem`` (None when that channel is too small there)."""
    if attack.index >= getattr(network[subsystem], channel_size(attack.channel)):
        return None
    return dataclasses.replace(attack, subsystem=subsystem)


def normalisation(sim: Simulator, attack: Attack, gamma: GammaMode = "network"
                  ) -> dict[str, FloatArray]:
    """The normalisation ``gamma_i`` of each local test for a scenario measured on
    ``attack``: the DC gain to ``eps_i`` of an attack of the same kind (channel,
    component) on subsystem ``i`` itself.

    * ``"network"`` (default): on the joint plant + observer system of the whole
      connected network with the design's observer
      (:func:`~retro_lmi.timedomain.detect.residual_dc_gain`). The paper's gamma is "the DC gain
      of the transfer function from the attack to the residual" of the simulated
      network; this is that, per local test.
    * ``"local"``: on ``Sigma_i`` and its local observer ``O_i`` alone (an island,
      ``v_i = 0``): what ``O_i`` can compute from its own model at design time,
      without the network. It needs ``O_i`` stable on its own (for eq. 2,
      ``A_i + H_i C_i`` Hurwitz; always true for the retrofit and zero designs).

    Where subsystem ``i`` has no such component, ``gamma_i`` is the network DC gain of
    ``attack`` itself to ``eps_i`` (both modes).

    Parameters
    ----------
    sim : Simulator
    attack : Attack
    gamma : {"network", "local"}

    Returns
    -------
    dict
        ``{id: gamma_i}``.

    Raises
    ------
    BadInputError
        A joint system that is not stable (no DC gain).
    InvalidOptionError
        An unknown ``gamma``; ``"local"`` for an attack on ``w`` or with a zero DC
        gain (the test could never alarm).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> sim = Simulator(radial_feeder(2), None, design="zero")
    >>> a = Attack("s1", "r", 0, "step", 1.0, start=1.0)
    >>> net_g, loc_g = normalisation(sim, a)["s2"], normalisation(sim, a, "local")["s2"]
    >>> bool(abs(net_g[0] - loc_g[0]) > 1e-6)   # the coupling changes the DC gain
    True
    """
    gamma = one_of("gamma", gamma, GAMMA_MODES)
    if gamma == "local" and attack.channel == "w":
        raise InvalidOptionError(
            f"attack {attack.label}: gamma='local' is undefined for an attack on the "
            "interconnection output w (it reaches no residual of Sigma_i alone, whose DC "
            "gain is 0); use gamma='network'")
    net = sim.network
    # each subsystem's own gain depends only on the attacked component, not on where
    # the scenario's attack is: cached on the simulator per (channel, index, gamma)
    cache: dict[tuple[str, int, str], dict[str, FloatArray | None]] = \
        sim.__dict__.setdefault("_normalisations", {})
    key = (attack.channel, attack.index, gamma)
    if key not in cache:
        own: dict[str, FloatArray | None] = {}
        for sid in net.ids:
            moved = same_kind(attack, sid, net)
            if moved is None:
                own[sid] = None
            elif gamma == "network":
                own[sid] = residual_dc_gain(sim, moved)[sid]
            else:
                own[sid] = g = residual_dc_gain(_island(sim, sid), moved)[sid]
                if not np.any(g):
                    raise InvalidOptionError(
                        f"gamma='local': an attack on {moved.label} has DC gain 0 to "
                        f"the residual of {sid} alone (its test could never alarm); use "
                        "gamma='network'")
        cache[key] = own
    own = cache[key]
    whole = residual_dc_gain(sim, attack) if any(v is None for v in own.values()) else {}
    return {sid: (whole[sid] if v is None else v).copy() for sid, v in own.items()}


def _island(sim: Simulator, sid: str) -> Simulator:
    """A simulator of ``Sigma_sid`` and its observer alone (cached on ``sim``)."""
    cache: dict[str, Simulator] = sim.__dict__.setdefault("_islands", {})
    if sid not in cache:
        sub = sim.network[sid]
        cache[sid] = Simulator(Network([sub], {}, name=sid), {sid: sim.gains[sid]},
                               design=sim.design, dt=sim.dt)
    return cache[sid]


def zero_attack(attack: Attack) -> Attack:
    """``attack`` with a zero signal (same breakpoints and input column, so a run with
    it has the same time grid and the same noise samples as one with ``attack``)."""
    return dataclasses.replace(attack, amplitude=0.0,
                               values=tuple(0.0 for _ in attack.values))


def gains_for(gains: Any, design: str) -> Gains | None:
    """``gains`` as ``{id: H_i}`` for ``design`` (None for ``zero``, which has none):
    one Design or mapping ``{id: H_i}`` for every design, or per design a mapping
    ``{design: Design or {id: H_i}}`` or a sequence of Designs (keyed by their names)."""
    per = per_design_gains(gains)
    if per is None:
        own = None if gains is None else as_gains(gains)
        return None if design == "zero" else own
    if design == "zero":
        return None
    if per.get(design) is None:
        raise InvalidOptionError(f"design {design!r} needs gains: gains has none for it "
                                 f"(it has {', '.join(map(str, per)) or 'none'})")
    return as_gains(per[design], f"gains[{design!r}]")


def per_design_gains(gains: Any) -> Mapping[str, Any] | None:
    """``gains`` as ``{design: gains}`` when it is given per design, else None."""
    if isinstance(gains, Sequence) and not isinstance(gains, str) and gains and all(
            isinstance(getattr(g, "gains", None), Mapping) for g in gains):
        return {str(g.name): g for g in gains}
    if isinstance(gains, Mapping) and gains and all(
            isinstance(v, Mapping) or hasattr(v, "gains") for v in gains.values()):
        return gains
    return None


def compare_designs(
    network: NetworkLike,
    gains: Any,
    designs: str | Sequence[str] = ("zero", "conventional", "retrofit"),
    attacks: Attack | str | Iterable[Any] | None = None,
    settings: RunSettings | None = None,
    *,
    keep_results: bool = False,
    nominal: bool = True,
    progress: Callable[[str, int, int], None] | None = None,
    on_scenario: Callable[[str, int, int], None] | None = None,
    **options: Any,
) -> Comparison:
    """Simulate each design under each attack scenario and compare the detection.

    See the module docstring for what is measured; ``retro-lmi simulate`` gives the
    same numbers (its ``--json`` entry per design is :meth:`ComparisonRow.to_dict`).

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    gains : Design, mapping, sequence of Design or None
        A :class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}`` used by every
        design (``zero`` ignores it); per design ``{design: Design or {id: H_i}}``, or
        a sequence of Designs (each for the design of its name); None with only
        ``zero``.
    designs : str or sequence of str
        ``zero``, ``conventional``, ``naive``, ``eq2`` (eq. 2 with the gains) or
        ``retrofit`` (eq. 6); one string is one design.
    attacks : Attack, str or iterable, optional
        The scenarios (:func:`~retro_lmi.timedomain.settings.attack_scenarios`): each an
        :class:`~retro_lmi.timedomain.attacks.Attack`, its command-line string or a
        sequence of them (simultaneous; the first is measured; an empty one is a run
        without attack); one Attack or string is one scenario. Default:
        :func:`default_attacks`, one scenario per subsystem.
    settings : RunSettings, optional
        Horizon, step, noise, ``far`` and its calibration, Monte Carlo runs, seed,
        threshold, events, ``auto_disconnect``/``restore_after``, start-up (``x0``,
        ``e0``, ``arm_after``), ``gamma``, ``after_cut``, ``roc``/``roc_horizon``: see
        :class:`~retro_lmi.timedomain.settings.RunSettings`. Default: its defaults
        (10 s at 0.01 s, no noise).
    keep_results : bool
        Keep each run's trajectories in :attr:`ComparisonRow.result` (memory).
    nominal : bool
        Run the attack-free reference of step 3 (default); False skips it (half the
        runs) and leaves :attr:`ComparisonRow.peak_deviation_healthy` empty.
    progress : callable, optional
        ``progress(design, done, total)`` before and after each Monte Carlo test.
    on_scenario : callable, optional
        ``on_scenario(design, done, total)`` after each scenario of each design.
    **options
        Fields of :class:`~retro_lmi.timedomain.settings.RunSettings` (``t_end=5.0``,
        ``noise={"y": 0.01}``, ``far=1.0``, ...), replacing those of ``settings``.

    Returns
    -------
    Comparison

    Raises
    ------
    SettingError
        Settings that break a rule of :meth:`RunSettings.validate` (the message names
        the parameters).
    InvalidOptionError
        An unknown design or attack.
    BadInputError
        A joint plant + observer system that is not stable (no DC gain to normalise
        the test).
    TypeError
        ``network``, ``gains``, ``designs`` or ``attacks`` of a type none of the above,
        or an unknown option (the message names the parameter).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> cmp = compare_designs(radial_feeder(2), None, designs=["zero"], t_end=5.0)
    >>> [(r.design, r.attacked, round(r.detection_delay, 2)) for r in cmp.rows]
    [('zero', 's1', 3.34), ('zero', 's2', 3.34)]
    """
    network = as_network(network)
    designs = tuple(as_list(designs, "designs"))
    if gains is not None and per_design_gains(gains) is None:
        as_gains(gains)  # a TypeError naming gains now, not at the first design using it
    if not designs:
        raise InvalidOptionError("designs: give at least one design")
    names = [one_of("design", d, DESIGN_NAMES,   # a --design string, typed
                    message=f"design {d!r}: use {', '.join(DESIGN_NAMES)}") for d in designs]
    run = RunSettings.build(settings, **options).validate(network)
    scenarios = attack_scenarios(network, attacks, run.t_end)
    run.check_scenarios(scenarios)
    t_end, dt, noise_d = float(run.t_end), float(run.step), run.noise_map
    x_0, e_0 = run.x0, run.e0
    rows = []
    for name in names:
        sim = Simulator(network, gains_for(gains, name), design=name, dt=dt,
                        after_cut=run.cut_mode)
        common: dict[str, Any] = {"events": run.events, "noise": noise_d,
                                  "seed": run.noise_seed, "x0": x_0, "e0": e_0}
        # open loop, several scenarios: stepped together (Simulator.run_batch), and the
        # attack-free reference runs shared by the scenarios of one time grid
        # (only the residuals when nothing else is read: no reference run, no result kept)
        signals: Literal["all", "residual"] = ("residual" if not (nominal or keep_results)
                                               else "all")
        batched = (iter(sim.run_batch(t_end, scenarios, signals=signals, **common))
                   if not run.auto_disconnect and len(scenarios) > 1 else None)
        shared = _SharedReference(sim, t_end, common) if batched is not None else None
        for k, scenario in enumerate(scenarios, 1):
            rows.append(_compare_one(
                sim, list(scenario), run, keep=keep_results, progress=progress,
                nominal=nominal, result=next(batched) if batched is not None else None,
                shared=shared))
            if on_scenario is not None:
                on_scenario(name, k, len(scenarios))
    note = run.calibration_note()
    return Comparison(network.name, t_end, dt, run.test_threshold, designs,
                      rows, noise_d, run.far, run.n_runs, run.noise_seed,
                      run.calibration_length, [] if note is None else [note],
                      run.start(network), after_cut=run.cut_mode, roc=run.roc,
                      roc_horizon=None if run.roc_horizon is None else float(run.roc_horizon),
                      time_base=network.time_base, sample_period=network.dt)


class _SharedReference:
    """The attack-free reference run of a scenario (its attacks with zero amplitude),
    shared by the scenarios with the same breakpoints (the same time grid, so the same
    noise samples): the last one is kept."""

    def __init__(self, sim: Simulator, t_end: float, common: dict[str, Any]) -> None:
        self.sim, self.t_end, self.common = sim, t_end, common
        self.key: tuple[float, ...] | None = None
        self.result: SimulationResult | None = None

    def get(self, attacks: Sequence[Attack]) -> SimulationResult:
        key = tuple(sorted(b for a in attacks for b in a.breakpoints()))
        if self.result is None or key != self.key:
            self.result = None   # free the old one first
            self.result = self.sim.run(self.t_end, attacks=[zero_attack(a) for a in attacks],
                                       **self.common)
            self.key = key
        return self.result


def _compare_one(sim: Simulator, attacks: list[Attack], run: RunSettings, *, keep: bool,
                 progress: Callable[[str, int, int], None] | None, nominal: bool = True,
                 result: SimulationResult | None = None,
                 shared: _SharedReference | None = None) -> ComparisonRow:
    """One design (``sim``) under one scenario with the validated settings ``run``: the
    steps of the module docstring (``result``: its run, already made; ``shared``: the
    attack-free reference runs of the scenarios' time grids)."""
    t_end, events, noise, seed = run.t_end, run.events, run.noise_map, run.noise_seed
    threshold, arm_after, far = run.test_threshold, run.arm_after, run.far
    roc_horizon = ((math.inf if run.roc_horizon is None else float(run.roc_horizon))
                   if run.roc else None)
    net = sim.network
    slices = residual_slices(net)
    first = attacks[0] if attacks else None
    # alarms before the earliest attack start are false alarms
    quiet_until = min((a.start for a in attacks), default=0.0)
    own = normalisation(sim, first, run.gamma) if first is not None else {}
    scale = 1.0 / abs(first.amplitude) if first is not None and first.amplitude else 1.0
    x0, e0 = run.x0, run.e0
    on_step = None
    if run.auto_disconnect and first is not None:
        on_step = armed(NormalizedThreshold(slices, own, threshold, scale).online(sim.dt),
                         arm_after)
    res = result if result is not None else sim.run(
        t_end, attacks=attacks, events=events, noise=noise, seed=seed, on_step=on_step,
        restore_after=run.restore_after, x0=x0, e0=e0)
    row = ComparisonRow(sim.design, tuple(attacks), list(res.topology), res.alarms,
                        result=res if keep else None)
    if first is None:
        return row
    det = NormalizedThreshold(slices, own, threshold, scale)
    row.gamma = own
    row.detections = detections(
        res, det, start=first.start, onset=attack_onset(sim, res, first),
        false_alarms_before=quiet_until if quiet_until < first.start else None,
        arm_after=arm_after)
    if nominal:
        # the attack-free reference run has the same time grid (and so the same noise
        # samples): the attacks with zero amplitude
        ref = shared.get(attacks) if shared is not None else sim.run(
            t_end, attacks=[zero_attack(a) for a in attacks], events=events, noise=noise,
            seed=seed, x0=x0, e0=e0)
        healthy = [sid for sid in net.ids if sid not in {a.subsystem for a in attacks}]
        row.peak_deviation_healthy = dict(peak_deviation(res, ref, healthy))
        del ref
    row.residual_final = {sid: res.residual_of(sid)[-1].tolist() for sid in net.ids}
    if far is None:
        return row
    if progress is not None:
        progress(sim.design, 0, len(FAR_TESTS))
    # one set of seeded runs for every test (each test alone would make the same ones)
    mc = monte_carlo_runs(sim, first, noise=noise, t_end=t_end, target_per_hour=far,
                          calibration_seconds=run.calibration_length, runs=run.n_runs,
                          seed=seed,
                          x0=x0, e0=e0)
    for k, test in enumerate(FAR_TESTS, 1):
        row.delay_at_far[test] = delay_at_false_alarm_rate(
            sim, first, test=test, noise=noise, target_per_hour=far, t_end=t_end,
            arm_after=arm_after, monte_carlo=mc)
        if roc_horizon is not None:
            row.roc[test] = roc_curve(
                sim, first, test=test, noise=noise, t_end=t_end, arm_after=arm_after,
                horizon=min(roc_horizon, t_end - first.start), monte_carlo=mc)
        if progress is not None:
            progress(sim.design, k, len(FAR_TESTS))
    return row

