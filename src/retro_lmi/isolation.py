"""Isolation analysis: for each design and each attacked subsystem, which local tests
alarm, in which order and when, and whether the first alarm is at the attacked
subsystem (the one to disconnect).

:func:`isolate` runs :func:`retro_lmi.compare.compare_designs` (so the runs, the
normalisation ``gamma_i`` of each local test and the threshold are exactly those of
``retro-lmi simulate``) and reads every local test's first alarm, not only the attacked
one's:

* **matrix** ``[design][attacked][detector]``: the first alarm of the detector (the
  local test of that subsystem) in seconds from the start of the run, in the semantics
  of :func:`retro_lmi.detect.detections` (the first up-crossing at or after the first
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

from .attacks import Attack
from .compare import _scenarios, compare_designs
from .detect import (
    FarCalibration,
    GammaMode,
    TestKind,
    attack_onset,
    calibrate_far,
    detections,
    make_detector,
    noise_runs,
)
from .detect.calibration import MIN_EXPECTED_ALARMS, default_calibration_seconds
from .exceptions import InvalidOptionError
from .io import NetworkLike, as_network
from .options import as_list, one_of
from .results import ResultMixin, finite_or_none
from .simulate import (
    DESIGN_NAMES,
    AfterCut,
    Event,
    Simulator,
    initial_vector,
    start_settings,
)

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
        ``{detector id: note}`` of :class:`~retro_lmi.detect.LocalDetection` (without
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
        :meth:`~retro_lmi.detect.FarCalibration.to_dict`)."""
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
    designs: Sequence[str] = ("zero", "conventional", "retrofit"),
    attacks: Iterable[Any] | None = None,
    t_end: float = 10.0,
    dt: float = 0.01,
    noise: Mapping[str, Any] | None = None,
    far: float | None = None,
    runs: int = 10,
    seed: int = 0,
    threshold: float = 0.95,
    auto_disconnect: bool = False,
    *,
    test: TestKind = "normalized",
    calibration_seconds: float | None = None,
    events: Sequence[Event] = (),
    x0: Any = None,
    e0: Any = None,
    arm_after: float = 0.0,
    gamma: GammaMode = "network",
    after_cut: AfterCut = "separate",
    progress: Callable[[int, int], None] | None = None,
) -> Isolation:
    """Which local test alarms first, and when, for each design and attacked subsystem.

    See the module docstring for what is measured.

    Parameters
    ----------
    network : Network, FeederModel or path
    gains : mapping or None
        As for :func:`~retro_lmi.compare.compare_designs`.
    designs : sequence of str
    attacks : iterable, optional
        Scenarios as for ``compare_designs`` (default: a unit step at 1 s on each
        subsystem's first reference channel); each needs an attack, and no two may
        measure the same subsystem (the matrix is keyed by the attacked subsystem).
    t_end, dt : float
    noise : mapping, optional
        ``{"y": sigma, "x": sigma}``.
    far : float, optional
        False alarms per hour: calibrate each detector's threshold for it (needs noise)
        and measure over ``runs`` Monte Carlo runs.
    runs, seed : int
    threshold : float
        Threshold of the normalised test (without ``far``).
    auto_disconnect : bool
        Disconnect a subsystem when its test fires (closed loop); ``wrong_cuts`` lists
        the healthy ones cut. Not with ``far``.
    test : {"normalized", "chi2", "cusum"}
        With ``far``: the test calibrated.
    calibration_seconds : float, optional
        With ``far``: seconds of stationary noise-only simulation for the calibration,
        and again for the out-of-sample rate (default: 20 false alarms expected at
        ``far``, at least an hour; :func:`retro_lmi.detect.noise_runs`).
    events : sequence of Event, optional
    x0, e0 : array_like or mapping, optional
        Initial plant state and estimation error ``e = x_hat - x`` of every run
        (stacked or ``{id: vector}``; default zeros), as for ``compare_designs``.
    arm_after : float
        Detector arming time (s, default 0): no first alarm before it, and in closed
        loop no cut before it (see :mod:`retro_lmi.compare`). With ``far``, the
        calibration runs start from zero and are not armed; the Monte Carlo runs start
        from ``x0``/``e0`` and are.
    gamma : {"network", "local"}
        The normalisation of each local test without ``far``
        (:func:`retro_lmi.compare.normalisation`; with ``far`` each threshold is
        calibrated, so the scale does not matter).
    after_cut : {"separate", "unchanged"}
        The detection unit after a cut (see :class:`~retro_lmi.simulate.Simulator`).
    progress : callable, optional
        ``progress(done, total)`` after each (design, scenario) run (the total is
        designs x scenarios; the Monte Carlo of ``far`` is not counted).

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
    scenarios = _scenarios(network, attacks, t_end)
    measured = [s[0].subsystem if s else None for s in scenarios]
    if None in measured:
        raise InvalidOptionError("isolate needs an attack in every scenario")
    dup = sorted({m for m in measured if measured.count(m) > 1 and m is not None})
    if dup:
        raise InvalidOptionError(f"two scenarios attack {', '.join(dup)}: the isolation "
                                 "matrix has one row per attacked subsystem")
    if far is not None and any(len(sc) > 1 for sc in scenarios):
        raise InvalidOptionError("far measures one attack per scenario (the Monte Carlo "
                                 "runs carry the scenario's attack alone): give "
                                 "single-attack scenarios")
    if far is not None and auto_disconnect:
        raise InvalidOptionError("far with auto_disconnect is not supported: the Monte "
                                 "Carlo runs are open loop; drop one of them")
    # compare_designs checks every option (and, with far, is not run: only the
    # calibration is shared, below)
    cmp = compare_designs(network, gains, designs, attacks=scenarios, t_end=t_end, dt=dt,
                          noise=noise, far=None, runs=runs, seed=seed, threshold=threshold,
                          events=events, auto_disconnect=auto_disconnect, x0=x0, e0=e0,
                          arm_after=arm_after, nominal=False, gamma=gamma,
                          after_cut=after_cut, on_scenario=_ticker(progress, designs,
                                                                   scenarios))
    if far is not None:
        if not (isinstance(far, int | float) and math.isfinite(far) and far > 0):
            raise InvalidOptionError(f"far == {far!r}, must be a finite number > 0")
        if not any(float(v) > 0 for v in _sigmas(noise or {})):
            raise InvalidOptionError("far needs noise with a standard deviation > 0")
    entries = []
    for row in cmp.rows:
        first = row.attack
        assert first is not None  # every scenario has an attack
        healthy = {a.subsystem for a in row.attacks}
        labels = tuple(a.label for a in row.attacks)
        if far is None:
            times = {k: d.time for k, d in row.detections.items()}
            ok, bad, tie = _outcome(times, first.subsystem)
            entries.append(IsolationEntry(
                row.design, first.subsystem, labels, times,
                {k: d.note for k, d in row.detections.items()},
                wrong_cuts=[k for k in row.alarms if k not in healthy],
                correct_fraction=float(ok), wrong_fraction=float(bad or tie), tied=tie,
                attacked_in_alarm_at_start=row.detections[first.subsystem].in_alarm_at_start))
        else:
            name = one_of("design", row.design, DESIGN_NAMES)
            sim = Simulator(network, _gains(gains, name), design=name, dt=dt,
                            after_cut=after_cut)
            entries.append(_monte_carlo(
                sim, first, labels, noise=dict(noise or {}), far=float(far), t_end=t_end,
                runs=runs, seed=seed, test=test,
                calibration_seconds=calibration_seconds,
                x0=initial_vector(network, x0, "x0"), e0=initial_vector(network, e0, "e0"),
                arm_after=float(arm_after)))
    cal_s = (float(calibration_seconds) if calibration_seconds is not None else
             default_calibration_seconds(far) if far is not None else None)
    settings = {"t_end": float(t_end), "dt": float(dt), "threshold": float(threshold),
                "noise": dict(noise or {}), "far": far, "runs": runs, "seed": seed,
                "test": test if far is not None else "normalized",
                "auto_disconnect": auto_disconnect,
                "calibration_seconds": cal_s,
                **start_settings(network, x0, e0, arm_after), "gamma": gamma,
                "after_cut": after_cut}
    notes = []
    if far is None:
        notes.append("each detector is normalised by the DC gain of an attack of the same "
                     "kind on its own subsystem (as retro-lmi simulate; "
                     + ("on the connected network)" if gamma == "network" else
                        "on the subsystem with its observer alone)"))
    else:
        assert cal_s is not None
        notes.append(f"with far: each detector's threshold is calibrated for {far:g} false "
                     f"alarms/h on its own noise-only statistic ({cal_s:g} s of stationary "
                     "noise, its rate measured out of sample on as much again); first "
                     "alarms are medians over the runs that alarm")
        if cal_s * far < MIN_EXPECTED_ALARMS * 3600.0:
            notes.append(f"the calibration holds {cal_s * far / 3600.0:.3g} expected false "
                         f"alarms (fewer than {MIN_EXPECTED_ALARMS:g}): the thresholds are "
                         "coarse; raise calibration_seconds")
    return Isolation(network.name, designs, entries, settings, notes)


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


def _sigmas(noise: Mapping[str, Any]) -> list[Any]:
    from .simulate.noise import noise_stds  # numbers, std vectors, covariance diagonals

    return noise_stds(noise)


def _gains(gains: Any, design: str) -> Any:
    from .compare import _gains_for

    return _gains_for(gains, design)


@dataclass
class _PerTestThreshold:
    """A detector whose test ``k`` has its own threshold ``thresholds[k]``: the
    statistic divided by it, against 1 (the same crossing times, interpolation
    included)."""

    base: Any
    thresholds: FloatArray
    slices: Mapping[str, slice]
    threshold: float = 1.0

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        return np.asarray(self.base.statistic(residual, dt)) / self.thresholds

    def online(self, dt: float) -> Any:  # pragma: no cover - not used in closed loop
        raise NotImplementedError


def _monte_carlo(sim: Simulator, attack: Attack, labels: tuple[str, ...], *,
                 noise: dict[str, Any], far: float, t_end: float, runs: int, seed: int,
                 test: TestKind, calibration_seconds: float | None, x0: Any = None,
                 e0: Any = None, arm_after: float = 0.0) -> IsolationEntry:
    """The entry with thresholds calibrated for ``far``: the calibration and validation
    runs of :func:`retro_lmi.detect.monte_carlo_runs` (same seeds), every test."""
    cal_run, val_run = noise_runs(sim, noise, target_per_hour=far,
                                  calibration_seconds=calibration_seconds, seed=seed)
    det = make_detector(test, sim, attack=attack, noise_residual=cal_run.stationary,
                        window=20)
    cals = calibrate_far(det, cal_run, val_run, far)
    thr = np.array([c.threshold for c in cals])
    per = _PerTestThreshold(det, thr, det.slices)
    rng = np.random.default_rng(seed + 1)
    ids = list(det.slices)
    found: dict[str, list[float]] = {k: [] for k in ids}
    n_correct, n_wrong, n_tie, in_alarm = 0, 0, 0, False
    for _ in range(runs):
        res = sim.run(t_end, attacks=[attack], noise=noise, seed=int(rng.integers(1 << 62)),
                      x0=x0, e0=e0)
        d = detections(res, per, start=attack.start, onset=attack_onset(sim, res, attack),
                       arm_after=arm_after)
        times = {k: d[k].time for k in ids}
        for k in ids:
            if math.isfinite(times[k]):
                found[k].append(times[k])
        in_alarm |= d[attack.subsystem].in_alarm_at_start
        ok, bad, tie = _outcome(times, attack.subsystem)
        n_correct, n_wrong, n_tie = n_correct + ok, n_wrong + bad, n_tie + tie
    med = {k: float(np.median(v)) if v else math.nan for k, v in found.items()}
    notes = {k: f"median of {len(found[k])}/{runs} runs; threshold {thr[i]:.4g}; "
                f"{cals[i].out_of_sample_per_hour:.3g} false alarms/h out of sample "
                f"[{cals[i].ci95[0]:.3g}, {cals[i].ci95[1]:.3g}]"
             for i, k in enumerate(ids)}
    return IsolationEntry(sim.design, attack.subsystem, labels, med, notes,
                          correct_fraction=n_correct / runs,
                          wrong_fraction=(n_wrong + n_tie) / runs,
                          tied=n_tie > 0 and n_wrong == 0,
                          attacked_in_alarm_at_start=in_alarm,
                          far_calibration=dict(zip(ids, cals, strict=True)))
