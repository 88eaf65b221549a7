"""Isolation analysis: for each design and each attacked subsystem, which local tests
alarm, in which order and when, and whether the first alarm is at the attacked
subsystem (the one to disconnect).

:func:`isolate` runs :func:`retro_lmi.timedomain.compare.compare_designs` (so the runs, the
normalisation ``gamma_i`` of each local test and the threshold are exactly those of
``retro-lmi simulate``) and reads every local test's first alarm, not only the attacked
one's:

* **matrix** ``[design][attacked][detector]``: the first alarm of the detector (the
  local test of that subsystem) in seconds from the start of the run, in the semantics
  of :func:`retro_lmi.timedomain.detect.detections` (the first up-crossing at or after the first
  sample the attack can move; none when it never alarms, or when it was already in
  alarm at the attack start). Its diagonal is the detection time of ``simulate``.
* **correct**: the first alarm is the attacked subsystem's, strictly before every other.
* **margin**: the first wrong alarm minus the attacked subsystem's alarm (negative: a
  wrong alarm came first; None: no wrong alarm, or no alarm at the attacked subsystem).
* **wrong_cuts** (``auto_disconnect``): the healthy subsystems whose test fired in the
  closed loop, so that they were disconnected.

With ``far`` (and noise), each detector's threshold is calibrated for ``far`` false
alarms per hour on its own noise-only statistic, exactly as ``compare_designs``
calibrates the attacked subsystem's (same calibration runs, same Monte Carlo runs); the
matrix holds the median first alarm over the ``runs`` Monte Carlo runs in which the
detector alarms, ``correct`` holds only when every run isolates correctly and
``correct_fraction`` says in how many it did. Its diagonal is ``simulate``'s
``delay_at_far`` median plus the attack start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..io import NetworkLike, as_gains, as_network
from ..options import as_list, one_of
from ..results import ResultMixin, finite_or_none
from .attacks import Attack
from .compare import compare_designs, gains_for, per_design_gains
from .comparison import ComparisonRow
from .detect import FarCalibration, first_alarms_at_false_alarm_rate, monte_carlo_runs
from .settings import RunSettings, attack_scenarios
from .simulate import DESIGN_NAMES, Simulator

__all__ = ["Isolation", "IsolationEntry", "isolate"]

FloatArray = NDArray[np.float64]

#: The statuses of an entry (``correct`` is the only one that is not a doubt or a miss).
STATUSES = ("correct", "wrong", "tie", "no alarm", "in alarm at attack start")


@dataclass
class IsolationEntry:
    """One design under one attack scenario.

    Attributes
    ----------
    design, attacked : str
    attack : tuple of str
        The scenario's attack labels (the first is measured).
    first_alarm : dict
        ``{detector id: time}`` (``nan``: none), in the network's order.
    notes : dict
        ``{detector id: note}`` of :class:`~retro_lmi.timedomain.detect.LocalDetection` (without
        ``far``; with ``far``: ``"median of k/runs runs"``).
    wrong_cuts : list of str
        Healthy subsystems disconnected by their own alarm (``auto_disconnect``).
    correct_fraction : float
        Fraction of the runs whose first alarm is at the attacked subsystem (one run
        without ``far``).
    wrong_fraction : float
        Fraction of the runs whose first alarm is at a healthy subsystem (or at the
        same time as the attacked one's).
    tied : bool
        Every such run is a tie (same time), none a plain wrong alarm.
    far_calibration : dict
        ``{detector id: FarCalibration}`` with ``far``: each test's threshold and its
        false-alarm rate in and out of sample.
    attacked_in_alarm_at_start : bool
        The attacked subsystem's test was already in alarm at the attack start (in
        some Monte Carlo run, with ``far``).
    """

    design: str
    attacked: str
    attack: tuple[str, ...]
    first_alarm: dict[str, float]
    notes: dict[str, str]
    wrong_cuts: list[str] = field(default_factory=list)
    correct_fraction: float = 0.0
    wrong_fraction: float = 0.0
    tied: bool = False
    attacked_in_alarm_at_start: bool = False
    far_calibration: dict[str, FarCalibration] = field(default_factory=dict)

    @property
    def order(self) -> list[str]:
        """The detectors that alarm, earliest first (ties in the network's order)."""
        ids = list(self.first_alarm)
        alarmed = [k for k in ids if math.isfinite(self.first_alarm[k])]
        return sorted(alarmed, key=lambda k: (self.first_alarm[k], ids.index(k)))

    @property
    def first_wrong(self) -> float:
        """The earliest alarm of a detector other than the attacked one (``nan``)."""
        return min((t for k, t in self.first_alarm.items()
                    if k != self.attacked and math.isfinite(t)), default=math.nan)

    @property
    def margin(self) -> float:
        """First wrong alarm minus the attacked subsystem's alarm (``nan``: no wrong
        alarm or no alarm at the attacked subsystem)."""
        return self.first_wrong - self.first_alarm[self.attacked]

    @property
    def correct(self) -> bool:
        """Every run's first alarm is the attacked subsystem's, strictly first."""
        return self.correct_fraction == 1.0

    @property
    def status(self) -> str:
        """One of :data:`STATUSES`: ``correct``; ``wrong`` (some run alarms first at a
        healthy subsystem); ``tie`` (at the same time); ``no alarm`` / ``in alarm at
        attack start`` (nothing to isolate from: undecided)."""
        if self.correct:
            return "correct"
        if self.wrong_fraction > 0:
            return "tie" if self.tied else "wrong"
        if self.attacked_in_alarm_at_start:
            return "in alarm at attack start"
        return "no alarm"


@dataclass(repr=False)
class Isolation(ResultMixin):
    """What :func:`isolate` found: one :class:`IsolationEntry` per (design, attacked
    subsystem).

    Attributes
    ----------
    system : str
    designs : tuple of str
    entries : list of IsolationEntry
    settings : dict
        ``t_end``, ``dt``, ``threshold``, ``noise``, ``far``, ``runs``, ``seed``,
        ``test``, ``auto_disconnect``, ``calibration_seconds``, ``after_cut``.
    notes : list of str
    """

    system: str
    designs: tuple[str, ...]
    entries: list[IsolationEntry]
    settings: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def entry(self, design: str, attacked: str) -> IsolationEntry:
        """The entry of ``design`` under the attack on ``attacked``."""
        for e in self.entries:
            if e.design == design and e.attacked == attacked:
                return e
        raise KeyError(f"no entry for design {design!r} attacked at {attacked!r}")

    def _by(self, value: Any) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {d: {} for d in self.designs}
        for e in self.entries:
            out[e.design][e.attacked] = value(e)
        return out

    @property
    def matrix(self) -> dict[str, dict[str, dict[str, float | None]]]:
        """design -> attacked -> detector -> first alarm (s) or None."""
        return self._by(lambda e: {k: finite_or_none(t) for k, t in e.first_alarm.items()})

    @property
    def correct(self) -> dict[str, dict[str, bool]]:
        """design -> attacked -> the first alarm is the attacked subsystem's."""
        return self._by(lambda e: e.correct)

    @property
    def margin(self) -> dict[str, dict[str, float | None]]:
        """design -> attacked -> first wrong alarm minus the correct one (s) or None."""
        return self._by(lambda e: finite_or_none(e.margin))

    @property
    def order(self) -> dict[str, dict[str, list[str]]]:
        """design -> attacked -> the detectors that alarm, earliest first."""
        return self._by(lambda e: e.order)

    @property
    def wrong_cuts(self) -> dict[str, dict[str, list[str]]]:
        """design -> attacked -> healthy subsystems cut (``auto_disconnect``)."""
        return self._by(lambda e: list(e.wrong_cuts))

    @property
    def status(self) -> dict[str, dict[str, str]]:
        """design -> attacked -> one of :data:`STATUSES`."""
        return self._by(lambda e: e.status)

    @property
    def all_correct(self) -> bool:
        """Every first alarm correct and no healthy subsystem cut."""
        return all(e.correct and not e.wrong_cuts for e in self.entries)

    @property
    def any_wrong(self) -> bool:
        """Some isolation wrong (or tied) or some healthy subsystem cut."""
        return any(e.status in ("wrong", "tie") or e.wrong_cuts for e in self.entries)

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``retro-lmi isolate --json``: ``matrix``, ``correct``,
        ``margin``, ``order``, ``wrong_cuts``, ``status``, ``correct_fraction``,
        ``attacks``, ``settings``, ``notes`` and ``system``; with ``far`` also
        ``far_calibration`` (design -> attacked -> detector ->
        :meth:`~retro_lmi.timedomain.detect.FarCalibration.to_dict`)."""
        return {"system": self.system, "designs": list(self.designs),
                "matrix": self.matrix, "correct": self.correct, "margin": self.margin,
                "order": self.order, "wrong_cuts": self.wrong_cuts, "status": self.status,
                "correct_fraction": self._by(lambda e: e.correct_fraction),
                "attacks": self._by(lambda e: list(e.attack)),
                **({"far_calibration": self._by(lambda e: {
                    k: c.to_dict() for k, c in e.far_calibration.items()})}
                   if any(e.far_calibration for e in self.entries) else {}),
                "settings": dict(self.settings), "notes": list(self.notes)}

    def _summary(self) -> list[tuple[str, Any]]:
        n_ok = sum(e.correct for e in self.entries)
        return [("system", self.system), ("designs", list(self.designs)),
                ("correct", f"{n_ok}/{len(self.entries)}"),
                ("wrong_cuts", sum(len(e.wrong_cuts) for e in self.entries))]

    def _rows(self) -> list[dict[str, Any]]:
        """One row per (design, attacked, detector)."""
        rows = []
        for e in self.entries:
            order = e.order
            for k, t in e.first_alarm.items():
                rows.append({"design": e.design, "attacked": e.attacked, "detector": k,
                             "first_alarm": t,
                             "rank": order.index(k) + 1 if k in order else None,
                             "is_attacked": k == e.attacked, "correct": e.correct,
                             "margin": e.margin, "cut": k in e.wrong_cuts,
                             "note": e.notes.get(k, "")})
        return rows


def isolate(
    network: NetworkLike,
    gains: Any,
    designs: str | Sequence[str] = ("zero", "conventional", "retrofit"),
    attacks: Iterable[Any] | None = None,
    settings: RunSettings | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> Isolation:
    """Which local test alarms first, and when, for each design and attacked subsystem.

    See the module docstring for what is measured.

    Parameters
    ----------
    network : Network, FeederModel or path
    gains : Design, mapping or None
        As for :func:`~retro_lmi.timedomain.compare.compare_designs`.
    designs : str or sequence of str
    attacks : iterable, optional
        Scenarios as for ``compare_designs`` (default: a unit step at 1 s on each
        subsystem's first reference channel); each needs an attack, and no two may
        measure the same subsystem (the matrix is keyed by the attacked subsystem).
    settings : RunSettings, optional
        As for ``compare_designs``; here ``far`` calibrates every detector's threshold
        (each on its own noise-only statistic) and ``test`` chooses the test calibrated
        (default normalized). ``threshold`` and ``gamma`` apply without ``far`` (with it
        each threshold is calibrated, so the scale does not matter). With ``far`` the
        calibration runs start from zero and are not armed; the Monte Carlo runs start
        from ``x0``/``e0`` and are.
    progress : callable, optional
        ``progress(done, total)`` after each (design, scenario) run (the total is
        designs x scenarios; the Monte Carlo of ``far`` counts one per scenario).
    **options
        Fields of :class:`~retro_lmi.timedomain.settings.RunSettings`, replacing those
        of ``settings``.

    Returns
    -------
    Isolation

    Raises
    ------
    InvalidOptionError
        A scenario without attack, two scenarios on one subsystem, ``far`` with
        ``auto_disconnect``, with ``events`` or with a scenario of several attacks,
        and everything ``compare_designs`` refuses.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> iso = isolate(radial_feeder(2), None, designs=["zero"], t_end=5.0)
    >>> iso.correct
    {'zero': {'s1': True, 's2': True}}
    """
    network = as_network(network)
    designs = tuple(as_list(designs, "designs"))
    run = RunSettings.build(settings, **options).validate(network, task="isolate")
    scenarios = attack_scenarios(network, attacks, run.t_end)
    run.check_scenarios(scenarios, "isolate")
    entries = []
    if run.far is None:
        cmp = compare_designs(network, gains, designs, attacks=scenarios, settings=run,
                              nominal=False,
                              on_scenario=_ticker(progress, designs, scenarios))
        for row in cmp.rows:
            entries.append(_entry(row))
    else:
        if gains is not None and per_design_gains(gains) is None:
            as_gains(gains)  # a TypeError naming gains
        done = 0
        for d in designs:
            name = one_of("design", d, DESIGN_NAMES)
            sim = Simulator(network, gains_for(gains, name), design=name, dt=run.step,
                            after_cut=run.cut_mode)
            for scenario in scenarios:
                entries.append(_monte_carlo(sim, scenario, run))
                done += 1
                if progress is not None:
                    progress(done, len(designs) * len(scenarios))
    cal_s = run.calibration_length if run.far is not None else None
    record = {"t_end": run.t_end, "dt": run.step, "time_base": network.time_base,
              "sample_period": network.dt, "threshold": run.test_threshold,
              "noise": run.noise_map, "far": run.far, "runs": run.n_runs,
              "seed": run.noise_seed,
              "test": run.far_test if run.far is not None else "normalized",
              "auto_disconnect": bool(run.auto_disconnect), "calibration_seconds": cal_s,
              **run.start(network), "after_cut": run.cut_mode}
    notes = []
    if run.far is None:
        notes.append("each detector is normalised by the DC gain of an attack of the same "
                     "kind on its own subsystem (as retro-lmi simulate; "
                     + ("on the connected network)" if run.gamma == "network" else
                        "on the subsystem with its observer alone)"))
    else:
        notes.append(f"with far: each detector's threshold is calibrated for {run.far:g} "
                     f"false alarms/h on its own noise-only statistic ({cal_s:g} s of "
                     "stationary noise, its rate measured out of sample on as much again); "
                     "first alarms are medians over the runs that alarm")
        note = run.calibration_note()
        if note is not None:
            notes.append(note)
    return Isolation(network.name, designs, entries, record, notes)


def _entry(row: ComparisonRow) -> IsolationEntry:
    """The entry of one noise-free run (a row of ``compare_designs``)."""
    first = row.attack
    assert first is not None  # every scenario has an attack
    healthy = {a.subsystem for a in row.attacks}
    times = {k: d.time for k, d in row.detections.items()}
    ok, bad, tie = _outcome(times, first.subsystem)
    return IsolationEntry(
        row.design, first.subsystem, tuple(a.label for a in row.attacks), times,
        {k: d.note for k, d in row.detections.items()},
        wrong_cuts=[k for k in row.alarms if k not in healthy],
        correct_fraction=float(ok), wrong_fraction=float(bad or tie), tied=tie,
        attacked_in_alarm_at_start=row.detections[first.subsystem].in_alarm_at_start)


def _ticker(progress: Callable[[int, int], None] | None, designs: Sequence[str],
            scenarios: Sequence[Any]) -> Callable[[str, int, int], None] | None:
    """``compare_designs``'s per-design scenario count as one running total."""
    if progress is None:
        return None
    total = len(designs) * len(scenarios)
    done = [0]

    def tick(design: str, k: int, n: int) -> None:
        done[0] += 1
        progress(done[0], total)

    return tick


def _outcome(times: Mapping[str, float], attacked: str) -> tuple[bool, bool, bool]:
    """(correct, wrong, tie) of one run's first alarms: the attacked test strictly
    first; a healthy one strictly first (or the attacked one never alarms); the
    attacked one and a healthy one at the same time."""
    own = times[attacked]
    wrong = min((t for k, t in times.items() if k != attacked and math.isfinite(t)),
                default=math.inf)
    if math.isfinite(own) and own < wrong:
        return True, False, False
    if not math.isfinite(wrong):
        return False, False, False
    return False, not own == wrong, own == wrong


def _monte_carlo(sim: Simulator, scenario: Sequence[Attack], run: RunSettings
                 ) -> IsolationEntry:
    """The entry with thresholds calibrated for ``run.far``
    (:func:`~retro_lmi.timedomain.detect.first_alarms_at_false_alarm_rate` on the runs of
    :func:`~retro_lmi.timedomain.detect.monte_carlo_runs`, every test calibrated)."""
    attack = scenario[0]
    assert run.far is not None
    mc = monte_carlo_runs(sim, attack, noise=run.noise_map, t_end=run.t_end,
                          target_per_hour=run.far,
                          calibration_seconds=run.calibration_length, runs=run.n_runs,
                          seed=run.noise_seed, x0=run.x0, e0=run.e0, every_test=True)
    fa = first_alarms_at_false_alarm_rate(sim, attack, test=run.far_test,
                                          target_per_hour=run.far, monte_carlo=mc,
                                          arm_after=run.arm_after)
    runs = fa.runs
    n_correct = n_wrong = n_tie = 0
    for j in range(runs):
        ok, bad, tie = _outcome({k: v[j] for k, v in fa.first_alarms.items()},
                                attack.subsystem)
        n_correct, n_wrong, n_tie = n_correct + ok, n_wrong + bad, n_tie + tie
    found = {k: [x for x in v if math.isfinite(x)] for k, v in fa.first_alarms.items()}
    med = {k: float(np.median(v)) if v else math.nan for k, v in found.items()}
    cals = fa.calibrations
    notes = {k: f"median of {len(found[k])}/{runs} runs; threshold {cals[k].threshold:.4g}; "
                f"{cals[k].out_of_sample_per_hour:.3g} false alarms/h out of sample "
                f"[{cals[k].ci95[0]:.3g}, {cals[k].ci95[1]:.3g}]"
             for k in found}
    return IsolationEntry(sim.design, attack.subsystem, tuple(a.label for a in scenario),
                          med, notes, correct_fraction=n_correct / runs,
                          wrong_fraction=(n_wrong + n_tie) / runs,
                          tied=n_tie > 0 and n_wrong == 0,
                          attacked_in_alarm_at_start=any(fa.in_alarm_at_start),
                          far_calibration=cals)
