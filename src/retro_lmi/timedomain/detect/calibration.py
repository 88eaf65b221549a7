"""Thresholds for a target false-alarm rate, by Monte Carlo on noise-only runs, and
the detection delay at such a threshold."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import InvalidOptionError
from ...options import check_scalar
from ..attacks import Attack
from ..simulate import Simulator
from .crossings import _upcrossing_counts, _upcrossings
from .detections import attack_onset, detections_of
from .detectors import Detector, TestKind, make_detector
from .gain import residual_slices

__all__ = ["DelayAtFalseAlarmRate", "FarCalibration", "MonteCarloRuns", "NoiseRun",
           "calibrate_far", "calibrate_threshold", "default_calibration_seconds",
           "FirstAlarmsAtFalseAlarmRate", "PerTestThreshold", "delay_at_false_alarm_rate",
           "error_decay_rate", "false_alarms_per_hour", "first_alarms_at_false_alarm_rate",
           "monte_carlo_runs", "noise_only_residuals", "noise_runs", "poisson_interval",
           "rate_interval", "stationary_noise_residuals"]

FloatArray = NDArray[np.float64]


#: By default the calibration holds this many false alarms at the target rate
#: (``calibration_seconds = MIN_EXPECTED_ALARMS * 3600 / target``, at least an hour).
MIN_EXPECTED_ALARMS = 20.0
#: Each stationary noise run drops a burn-in of this many time constants of the
#: slowest mode of the estimation error (its variance is then within ``exp(-20)`` of
#: the stationary one).
BURN_IN_TIME_CONSTANTS = 10.0
#: Most independent chains a noise run is split into (stepped together).
MAX_CHAINS = 20
#: The chains' burn-in is at most this fraction of a noise run (else fewer chains).
MAX_BURN_IN_FRACTION = 0.1
#: Confidence level of the false-alarm rate's interval.
CONFIDENCE = 0.95


def default_calibration_seconds(target_per_hour: float) -> float:
    """Seconds of noise that hold :data:`MIN_EXPECTED_ALARMS` false alarms at
    ``target_per_hour`` (at least an hour).

    Examples
    --------
    >>> default_calibration_seconds(1.0) / 3600
    20.0
    """
    return max(3600.0, MIN_EXPECTED_ALARMS * 3600.0 / float(target_per_hour))


def poisson_interval(count: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson mean from one observed ``count``.

    Examples
    --------
    >>> [round(x, 3) for x in poisson_interval(0)]
    [0.0, 3.689]
    """
    from scipy import stats

    a = 1.0 - confidence
    lo = 0.0 if count == 0 else float(stats.chi2.ppf(a / 2, 2 * count) / 2)
    return lo, float(stats.chi2.ppf(1 - a / 2, 2 * count + 2) / 2)


def rate_interval(counts: ArrayLike, hours: float,
                  confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Interval of a false-alarm rate (per hour) from the alarm counts of independent
    chains of ``hours`` in all.

    The total count is treated as Poisson (up-crossings of a high level by a
    stationary process are asymptotically a Poisson process), with the Garwood
    interval; when the chains' counts are over-dispersed (alarms in clusters, as a
    CUSUM or a window test can give), the interval is widened by the dispersion
    ``phi = var / mean > 1`` of the per-chain counts (quasi-Poisson: the Garwood
    interval of ``count / phi``, times ``phi``).

    Examples
    --------
    >>> lo, hi = rate_interval([1, 0, 2, 1], 4.0)
    >>> lo < 1.0 < hi
    True
    """
    c = np.asarray(counts, dtype=float).ravel()
    total = float(c.sum())
    phi = 1.0
    if c.size >= 5 and total > 0:
        phi = max(1.0, float(np.var(c, ddof=1) / np.mean(c)))
    lo, hi = poisson_interval(total / phi, confidence)
    return lo * phi / hours, hi * phi / hours


def error_decay_rate(sim: Simulator) -> float:
    """Decay rate (1/s) of the slowest mode of the estimation error of ``sim`` on the
    full network: ``-max Re lambda`` of the error (and compensator) dynamics (in discrete
    time ``-ln(rho) / dt``), the joint
    matrix in the coordinates ``[x; x_hat - x; chi]`` without its plant block (the
    residual of a noise-only run is a function of the error alone).

    Raises
    ------
    InvalidOptionError
        The error dynamics are not stable (no stationary noise-only residual).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> round(error_decay_rate(Simulator(radial_feeder(2), design="zero")), 6) > 0
    True
    """
    n = sim.n
    F = sim._topology(frozenset(sim.network.ids)).F
    T = np.eye(F.shape[0])
    T[n:2 * n, :n] = -np.eye(n)
    Ti = np.eye(F.shape[0])
    Ti[n:2 * n, :n] = np.eye(n)
    E = (T @ F @ Ti)[n:, n:]
    if E.size and sim.network.is_discrete:
        # x[k+1] = E x[k]: the slowest mode shrinks by rho per sample, rate -ln(rho)/dt
        rho = float(np.max(np.abs(np.linalg.eigvals(E))))
        rate = -math.log(rho) / sim.dt if rho > 0 else math.inf
    else:
        rate = -float(np.max(np.linalg.eigvals(E).real)) if E.size else math.inf
    if not rate > 0:
        raise InvalidOptionError(
            f"the {sim.design} observer's estimation error is not stable on the full "
            f"network (slowest mode Re = {-rate:.3g}): a noise-only residual has no "
            "stationary distribution to calibrate a false-alarm rate on")
    return rate


@dataclass
class NoiseRun:
    """Stationary noise-only residuals: independent chains, each with its burn-in.

    Attributes
    ----------
    residual : ndarray ``(chains, K, l)``
        Every sample, burn-in included (the tests' statistics start there); only the
        residual columns ``columns`` when those were asked for.
    burn_in_samples : int
        Leading samples of each chain that are not counted (the first kept one is
        sample ``burn_in_samples``).
    dt, seconds, burn_in : float
        Step; the kept seconds of all chains together; the burn-in per chain.
    seed : int
    """

    residual: FloatArray = field(repr=False)
    burn_in_samples: int
    dt: float
    seconds: float
    burn_in: float
    seed: int
    #: The columns of the stacked residual held (None: all).
    columns: slice | None = None

    @property
    def chains(self) -> int:
        """Independent chains."""
        return int(self.residual.shape[0])

    @property
    def stationary(self) -> FloatArray:
        """The residual without the burn-in, ``(chains, K - burn_in_samples, l)``."""
        return self.residual[:, self.burn_in_samples:]

    def statistic(self, det: Detector, columns: slice | None = None) -> FloatArray:
        """``det``'s statistic on every chain (from its first sample, so that windows
        and CUSUM sums are stationary too), without the burn-in; ``columns`` selects
        tests."""
        s = det.statistic(self.residual, self.dt)
        if columns is not None:
            s = s[..., columns]
        return s[:, self.burn_in_samples:]

    def alarms(self, statistic: FloatArray, threshold: float | FloatArray) -> FloatArray:
        """Up-crossings of ``threshold`` (one per test, or one for all) per chain and
        test, ``(chains, tests)``, in a statistic of this run (:meth:`statistic`)."""
        thr = np.broadcast_to(np.asarray(threshold, dtype=float), statistic.shape[-1:])
        return _upcrossing_counts(statistic > thr, axis=1).astype(float)


def stationary_noise_residuals(sim: Simulator, seconds: float, noise: Mapping[str, Any], *,
                               seed: int = 0, reference: Any = None,
                               chains: int | None = None,
                               columns: slice | None = None) -> NoiseRun:
    """Attack-free residuals with noise from the stationary distribution: ``seconds``
    in all, in independent chains stepped together
    (:meth:`~retro_lmi.timedomain.simulate.Simulator.run_batch` with one seed per chain).

    Each chain starts with the observer at the plant's state and runs a burn-in of
    :data:`BURN_IN_TIME_CONSTANTS` time constants of the slowest error mode
    (:func:`error_decay_rate`) before its samples count. Without ``chains``, as many
    chains (at most :data:`MAX_CHAINS`) as keep the burn-in below
    :data:`MAX_BURN_IN_FRACTION` of the run. ``columns``: keep only these columns of
    the stacked residual (one subsystem's, for its own test: the memory of a long run
    is then ``chains x K x l_i`` floats, not ``x l``).

    Raises
    ------
    InvalidOptionError
        ``seconds`` not finite and > 0, ``chains < 1``; unstable error dynamics.
    """
    seconds = check_scalar(seconds, "seconds", minimum=0.0)
    burn = BURN_IN_TIME_CONSTANTS / error_decay_rate(sim)
    burn = max(2 * sim.dt, math.ceil(burn / sim.dt) * sim.dt)
    if chains is None:
        chains = int(max(1, min(MAX_CHAINS, math.floor(MAX_BURN_IN_FRACTION * seconds
                                                         / burn))))
    if chains < 1:
        raise InvalidOptionError(f"chains == {chains}, must be >= 1")
    per = max(sim.dt, seconds / chains)
    rng = np.random.default_rng(seed)
    seeds = [int(x) for x in rng.integers(1 << 62, size=chains)]
    runs = sim.run_batch(burn + per, [[] for _ in range(chains)], signals="residual",
                         seeds=seeds, noise=noise, reference=reference)
    cols = slice(None) if columns is None else columns
    t = np.zeros(0)
    kept_res = []
    for r in runs:     # one chain at a time: only the kept columns are held
        t = r.t
        kept_res.append(np.array(r.residual[:, cols]))
        del r
    b = int(np.searchsorted(t, burn - 1e-9))
    R = np.stack(kept_res)
    del kept_res
    kept = (R.shape[1] - b) * chains * sim.dt
    return NoiseRun(R, b, sim.dt, float(kept), float(burn), int(seed), columns)


def noise_only_residuals(sim: Simulator, t_end: float, noise: Mapping[str, Any], *,
                         runs: int = 1, seed: int | None = 0,
                         reference: Any = None, warmup: float = 0.0) -> FloatArray:
    """Residual series ``(runs, K, l)`` of attack-free runs with noise (seeded).

    The observer starts at the plant's state, so the residual is noise only;
    ``warmup`` seconds at the start are dropped. (The false-alarm calibration uses
    :func:`stationary_noise_residuals`.)
    """
    if runs < 1:
        raise InvalidOptionError(f"runs == {runs}, must be >= 1")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        res = sim.run(t_end, noise=noise, seed=int(rng.integers(1 << 62)),
                      reference=reference)
        keep = res.t >= warmup
        out.append(res.residual[keep])
    return np.stack(out)


def calibrate_threshold(statistic: FloatArray, dt: float, target_per_hour: float) -> float:
    """Smallest threshold whose up-crossings per hour in ``statistic`` (noise-only
    series ``(runs, K, N)`` or ``(K, N)``, all subsystems pooled) do not exceed
    ``target_per_hour`` per subsystem.

    Examples
    --------
    >>> s = np.abs(np.random.default_rng(0).standard_normal((1, 36000, 1)))
    >>> thr = calibrate_threshold(s, 0.1, 10.0)   # 1 hour of samples
    >>> _upcrossings(s[..., 0], thr) <= 10
    True
    """
    if not target_per_hour > 0:
        raise InvalidOptionError(f"target_per_hour == {target_per_hour!r}, must be > 0")
    s = statistic if statistic.ndim == 3 else statistic[None]
    hours = s.shape[0] * s.shape[1] * dt / 3600.0
    per = s.shape[2]
    allowed = target_per_hour * hours * per
    flat = np.sort(s.ravel())
    top = flat[-min(flat.size, max(2000, int(50 * allowed) + 2000)):]
    cands = np.unique(np.concatenate([np.quantile(s, np.linspace(0.0, 1.0, 200)), top]))
    lo, hi = 0, cands.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        cnt = sum(_upcrossings(s[..., j], float(cands[mid])) for j in range(per))
        if cnt <= allowed:
            hi = mid
        else:
            lo = mid + 1
    return float(cands[lo])


def false_alarms_per_hour(statistic: FloatArray, dt: float, threshold: float) -> float:
    """Up-crossings of ``threshold`` per hour and subsystem in noise-only series."""
    s = statistic if statistic.ndim == 3 else statistic[None]
    hours = s.shape[0] * s.shape[1] * dt / 3600.0
    cnt = sum(_upcrossings(s[..., j], threshold) for j in range(s.shape[2]))
    return cnt / (hours * s.shape[2])


@dataclass
class FarCalibration:
    """A threshold calibrated for a false-alarm rate, and the rate measured out of
    sample.

    Attributes
    ----------
    threshold : float
        The smallest threshold whose up-crossings in the calibration run do not exceed
        the target (:func:`calibrate_threshold`).
    target_per_hour : float
    in_sample_per_hour : float
        The rate counted on the calibration run itself (at most the target, by
        construction: not an estimate of the true rate).
    out_of_sample_per_hour : float
        The rate counted at ``threshold`` on the validation run, an independent
        stationary noise run (other seeds): an unbiased estimate of the true rate.
    ci95 : (float, float)
        95 % interval of the true rate from the validation counts
        (:func:`rate_interval`).
    calibration_seconds, validation_seconds : float
        Kept seconds of noise of each run (burn-in excluded).
    expected_alarms : float
        False alarms the calibration holds at the target rate
        (``target * calibration hours``): below about 20 the threshold is coarse.
    out_of_sample_alarms : int
    chains : int
        Independent chains of each run.
    burn_in_seconds : float
        Burn-in dropped from each chain.
    """

    threshold: float
    target_per_hour: float
    in_sample_per_hour: float
    out_of_sample_per_hour: float
    ci95: tuple[float, float]
    calibration_seconds: float
    validation_seconds: float
    expected_alarms: float
    out_of_sample_alarms: int
    chains: int
    burn_in_seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe ``far_calibration`` entry of ``retro-lmi simulate --json``."""
        return {"threshold": self.threshold,
                "in_sample_per_hour": self.in_sample_per_hour,
                "out_of_sample_per_hour": self.out_of_sample_per_hour,
                "ci95": [self.ci95[0], self.ci95[1]],
                "calibration_seconds": self.calibration_seconds,
                "validation_seconds": self.validation_seconds,
                "expected_alarms": self.expected_alarms,
                "out_of_sample_alarms": self.out_of_sample_alarms,
                "chains": self.chains, "burn_in_seconds": self.burn_in_seconds}


def calibrate_far(det: Detector, calibration: NoiseRun, validation: NoiseRun,
                  target_per_hour: float, *, columns: slice | None = None
                  ) -> list[FarCalibration]:
    """Thresholds of ``det``'s tests (``columns``: some of them) for
    ``target_per_hour`` false alarms per hour each, calibrated on ``calibration`` and
    measured on ``validation`` (two independent :class:`NoiseRun`).

    Returns
    -------
    list of FarCalibration
        One per test, in the order of the statistic's columns.
    """
    cal = calibration.statistic(det, columns)
    val = validation.statistic(det, columns)
    hours_c = calibration.seconds / 3600.0
    hours_v = validation.seconds / 3600.0
    thr = np.array([calibrate_threshold(cal[..., k:k + 1], calibration.dt, target_per_hour)
                    for k in range(cal.shape[-1])])
    ins = calibration.alarms(cal, thr).sum(axis=0) / hours_c
    counts = validation.alarms(val, thr)
    out = []
    for k in range(cal.shape[-1]):
        c = counts[:, k]
        out.append(FarCalibration(
            float(thr[k]), float(target_per_hour), float(ins[k]),
            float(c.sum() / hours_v), rate_interval(c, hours_v),
            calibration.seconds, validation.seconds, float(target_per_hour * hours_c),
            int(c.sum()), calibration.chains, calibration.burn_in))
    return out


@dataclass
class DelayAtFalseAlarmRate:
    """Detection delay of one test at a threshold calibrated for a false-alarm rate."""

    design: str
    test: str
    threshold: float
    target_per_hour: float
    #: The false-alarm rate at ``threshold`` measured out of sample (the
    #: calibration's ``out_of_sample_per_hour``).
    achieved_per_hour: float
    delays: list[float] = field(default_factory=list)
    #: Runs whose test was already in alarm at the attack start (delay ``nan``).
    in_alarm_at_start: int = 0
    calibration: FarCalibration | None = None

    @property
    def median_delay(self) -> float:
        """Median delay over the runs with a detection (``nan`` when none detected)."""
        d = [x for x in self.delays if math.isfinite(x)]
        return float(np.median(d)) if d else math.nan

    @property
    def detected_fraction(self) -> float:
        """Fraction of runs in which the attack was detected (a run already in alarm
        at the attack start does not count as detected)."""
        return (sum(1 for x in self.delays if math.isfinite(x)) / len(self.delays)
                if self.delays else 0.0)


@dataclass
class MonteCarloRuns:
    """The seeded runs behind a test's calibration and its Monte Carlo detection, for
    one design and one attack (see :func:`monte_carlo_runs`); every test reads the
    same runs.

    Attributes
    ----------
    attack : Attack
    t_end, calibration_seconds : float
    seed : int
    calibration, validation : NoiseRun
        Two independent stationary noise-only runs
        (:func:`stationary_noise_residuals`) of the attacked subsystem's residual
        columns: the tests' noise statistics and thresholds come from ``calibration``,
        the out-of-sample false-alarm rate from ``validation``.
    t : ndarray ``(K,)``
        Times of the attacked runs.
    attacked : ndarray ``(runs, K, l)``
        Residuals of the attacked runs.
    onsets : list of dict
        :func:`attack_onset` of each attacked run.
    """

    attack: Attack
    t_end: float
    calibration_seconds: float
    seed: int
    calibration: NoiseRun = field(repr=False)
    validation: NoiseRun = field(repr=False)
    t: FloatArray = field(repr=False)
    attacked: FloatArray = field(repr=False)
    onsets: list[dict[str, float]] = field(default_factory=list, repr=False)

    @property
    def runs(self) -> int:
        """Attacked runs."""
        return int(self.attacked.shape[0])

    def column(self, det: Detector) -> slice:
        """The attacked subsystem's own test among ``det``'s columns."""
        k0 = list(det.slices).index(self.attack.subsystem)
        return slice(k0, k0 + 1)

    def detector(self, test: TestKind, sim: Simulator, *, window: int = 20) -> Detector:
        """The attacked subsystem's own test alone (``make_detector(..., only=...)``),
        its noise statistics from the calibration run's stationary samples."""
        return make_detector(test, sim, attack=self.attack,
                             noise_residual=self.calibration.stationary, window=window,
                             only=self.attack.subsystem)

    def calibrated(self, test: TestKind, sim: Simulator, *, window: int = 20
                   ) -> tuple[Detector, FloatArray]:
        """The attacked subsystem's own test (:meth:`detector`) and its noise-only
        statistic ``(chains, K_cal, 1)`` on the calibration run."""
        det = self.detector(test, sim, window=window)
        return det, self.calibration.statistic(det)

    def own_residual(self, residual: FloatArray) -> FloatArray:
        """The attacked subsystem's columns of a stacked residual series."""
        return residual[..., self.calibration.columns or slice(None)]

    def own_statistic(self, det: Detector, residual: FloatArray, dt: float) -> FloatArray:
        """The own test's statistic (``det`` from :meth:`detector`) of a stacked
        residual series, ``(..., K, 1)``."""
        return det.statistic(self.own_residual(residual), dt)


def noise_runs(sim: Simulator, noise: Mapping[str, Any], *, target_per_hour: float,
               calibration_seconds: float | None = None, seed: int = 0,
               reference: Any = None, columns: slice | None = None
               ) -> tuple[NoiseRun, NoiseRun]:
    """The calibration and the validation run of a false-alarm calibration: two
    independent stationary noise runs (:func:`stationary_noise_residuals`) of
    ``calibration_seconds`` each (default :func:`default_calibration_seconds`), seeds
    spawned from ``seed``; ``columns``: the residual columns kept.

    Raises
    ------
    InvalidOptionError
        ``target_per_hour`` or ``calibration_seconds`` not finite and > 0.
    """
    check_scalar(target_per_hour, "target_per_hour", minimum=0.0)
    if calibration_seconds is not None:
        check_scalar(calibration_seconds, "calibration_seconds", minimum=0.0)
    seconds = (default_calibration_seconds(target_per_hour) if calibration_seconds is None
               else float(calibration_seconds))
    s_cal, s_val = np.random.SeedSequence(seed).spawn(2)
    cal = stationary_noise_residuals(sim, seconds, noise, reference=reference,
                                     seed=int(s_cal.generate_state(1)[0]), columns=columns)
    val = stationary_noise_residuals(sim, seconds, noise, reference=reference,
                                     seed=int(s_val.generate_state(1)[0]), columns=columns)
    return cal, val


def monte_carlo_runs(
    sim: Simulator,
    attack: Attack,
    *,
    noise: Mapping[str, Any],
    t_end: float,
    target_per_hour: float = 1.0,
    calibration_seconds: float | None = None,
    runs: int = 10,
    seed: int = 0,
    reference: Any = None,
    x0: Any = None,
    e0: Any = None,
    every_test: bool = False,
) -> MonteCarloRuns:
    """The seeded runs of :func:`delay_at_false_alarm_rate` (and
    :func:`~retro_lmi.timedomain.detect.roc.roc_curve`), made once so that several tests share
    them.

    1. The calibration and the validation run, :func:`noise_runs` (stationary,
       independent, ``calibration_seconds`` each; by default enough for
       :data:`MIN_EXPECTED_ALARMS` false alarms at ``target_per_hour``).
    2. ``runs`` runs with the attack and the same noise (seeds drawn from
       ``seed + 1``), starting from ``x0`` with the error ``e0``.

    The noise runs keep the attacked subsystem's residual columns (its own test is all
    the delay reads), or with ``every_test`` every column (each subsystem's test is
    calibrated: :func:`first_alarms_at_false_alarm_rate`).

    Returns
    -------
    MonteCarloRuns

    Raises
    ------
    InvalidOptionError
        ``t_end``, ``calibration_seconds``, ``target_per_hour`` not finite and > 0,
        ``runs < 1``, or an attack starting at or after ``t_end``.
    """
    check_scalar(t_end, "t_end", minimum=0.0)
    if runs < 1:
        raise InvalidOptionError(f"runs == {runs}, must be >= 1")
    if not attack.start < t_end:
        raise InvalidOptionError(f"attack {attack.label}: start {attack.start:g} is not "
                                 f"before t_end == {t_end:g}")
    own = None if every_test else residual_slices(sim.network)[attack.subsystem]
    cal, val = noise_runs(sim, noise, target_per_hour=target_per_hour,
                          calibration_seconds=calibration_seconds, seed=seed,
                          reference=reference, columns=own)
    rng = np.random.default_rng(seed + 1)
    residuals, onsets = [], []
    t = np.zeros(0)
    for _ in range(runs):
        res = sim.run(t_end, attacks=[attack], noise=noise, seed=int(rng.integers(1 << 62)),
                      reference=reference, x0=x0, e0=e0)
        onsets.append(attack_onset(sim, res, attack))
        residuals.append(res.residual)
        t = res.t
    return MonteCarloRuns(attack, float(t_end), cal.seconds, seed, cal, val, t,
                          np.stack(residuals), onsets)


def delay_at_false_alarm_rate(
    sim: Simulator,
    attack: Attack,
    *,
    test: TestKind,
    noise: Mapping[str, Any],
    target_per_hour: float,
    t_end: float,
    calibration_seconds: float | None = None,
    runs: int = 10,
    seed: int = 0,
    reference: Any = None,
    window: int = 20,
    x0: Any = None,
    e0: Any = None,
    arm_after: float = 0.0,
    monte_carlo: MonteCarloRuns | None = None,
) -> DelayAtFalseAlarmRate:
    """Detection delay of the attacked subsystem's test at a calibrated threshold.

    1. A stationary noise-only run of ``calibration_seconds`` (default: enough for
       :data:`MIN_EXPECTED_ALARMS` false alarms at the target) gives the statistic
       under no attack; the threshold is set with :func:`calibrate_threshold`, and the
       false-alarm rate at it is measured on an independent validation run of the
       same length (:func:`calibrate_far`).
    2. ``runs`` seeded runs with the attack and the same noise give the delays
       (detection time at the attacked subsystem minus the attack start, see
       :func:`detections`; ``nan`` when there is no alarm, and ``nan`` when the test
       was already in alarm at the attack start, counted in ``in_alarm_at_start``).
       These runs start from ``x0`` with the error ``e0`` (observers at ``x0 + e0``;
       default zeros) and their alarms before ``arm_after`` are not counted (see
       :func:`detections`). The calibration runs of step 1 start from zero (the
       stationary noise-only statistic, no start-up transient): arming does not
       apply to them.

    The runs of both steps are :func:`monte_carlo_runs`; pass ``monte_carlo`` (made
    by it for the same ``sim`` and ``attack``) to reuse them across tests (its
    settings then replace ``noise``, ``t_end``, ``calibration_seconds``, ``runs``,
    ``seed``, ``reference``, ``x0`` and ``e0``).

    Returns
    -------
    DelayAtFalseAlarmRate

    Raises
    ------
    InvalidOptionError
        ``target_per_hour``, ``t_end``, ``calibration_seconds`` not finite and > 0,
        ``runs < 1``, or an attack starting at or after ``t_end``.
    """
    check_scalar(target_per_hour, "target_per_hour", minimum=0.0)
    mc = monte_carlo if monte_carlo is not None else monte_carlo_runs(
        sim, attack, noise=noise, t_end=t_end, target_per_hour=target_per_hour,
        calibration_seconds=calibration_seconds, runs=runs, seed=seed,
        reference=reference, x0=x0, e0=e0)
    det = mc.detector(test, sim, window=window)
    cal = calibrate_far(det, mc.calibration, mc.validation, target_per_hour)[0]
    det.threshold = cal.threshold
    delays = []
    in_alarm = 0
    for residual, onset in zip(mc.attacked, mc.onsets, strict=True):
        d = detections_of(mc.t, mc.own_residual(residual), det, start=mc.attack.start,
                          onset=onset, arm_after=arm_after,
                          sampled=sim.network.is_discrete)[mc.attack.subsystem]
        in_alarm += d.in_alarm_at_start
        delays.append(d.time - mc.attack.start)
    return DelayAtFalseAlarmRate(sim.design, test, det.threshold, target_per_hour,
                                 cal.out_of_sample_per_hour, delays, in_alarm, cal)


@dataclass
class PerTestThreshold:
    """A detector whose test ``k`` has its own threshold ``thresholds[k]``: the
    statistic divided by it, against 1 (the same crossing times, interpolation
    included).

    Attributes
    ----------
    base : Detector
    thresholds : ndarray ``(N,)``
    slices : mapping
        The base detector's residual slices.
    threshold : float
        1 (the scaled statistics' common threshold).
    """

    base: Any
    thresholds: FloatArray
    slices: Mapping[str, slice]
    threshold: float = 1.0

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """The base statistic ``(K, N)`` divided by each test's threshold."""
        return np.asarray(self.base.statistic(residual, dt)) / self.thresholds

    def online(self, dt: float) -> Any:  # pragma: no cover - not used in closed loop
        """Not available: calibrated thresholds are for open-loop Monte Carlo runs."""
        raise NotImplementedError("per-test thresholds are calibrated for open-loop runs")


@dataclass
class FirstAlarmsAtFalseAlarmRate:
    """Every subsystem's test at a threshold calibrated for a false-alarm rate, over the
    Monte Carlo runs of one attack (:func:`first_alarms_at_false_alarm_rate`).

    Attributes
    ----------
    design, test : str
    attack : Attack
    first_alarms : dict
        ``{id: [time of each run]}`` (``nan``: no alarm, or in alarm at the attack
        start), the semantics of :func:`~retro_lmi.timedomain.detect.detections`.
    in_alarm_at_start : list of bool
        Per run: the attacked subsystem's test was in alarm at the attack start.
    calibrations : dict
        ``{id: FarCalibration}`` of each test.
    """

    design: str
    test: str
    attack: Attack
    first_alarms: dict[str, list[float]]
    in_alarm_at_start: list[bool]
    calibrations: dict[str, FarCalibration]

    @property
    def runs(self) -> int:
        """Monte Carlo runs."""
        return len(self.in_alarm_at_start)


def first_alarms_at_false_alarm_rate(sim: Simulator, attack: Attack, *, test: TestKind,
                                     target_per_hour: float, monte_carlo: MonteCarloRuns,
                                     window: int = 20, arm_after: float = 0.0
                                     ) -> FirstAlarmsAtFalseAlarmRate:
    """The first alarm of every subsystem's test, each at a threshold calibrated for
    ``target_per_hour`` on its own noise-only statistic, over the Monte Carlo runs.

    The calibration is that of :func:`delay_at_false_alarm_rate` (same runs, same
    rule), done for every test at once: ``monte_carlo`` must come from
    :func:`monte_carlo_runs` with ``every_test=True`` for the same ``sim`` and
    ``attack``.

    Parameters
    ----------
    sim : Simulator
    attack : Attack
    test : {"normalized", "chi2", "cusum"}
    target_per_hour : float
    monte_carlo : MonteCarloRuns
    window : int
        Window of the chi-squared test (samples).
    arm_after : float
        Alarms before this time (s) are not counted.

    Returns
    -------
    FirstAlarmsAtFalseAlarmRate

    Raises
    ------
    InvalidOptionError
        ``monte_carlo`` made without ``every_test``.
    """
    check_scalar(target_per_hour, "target_per_hour", minimum=0.0)
    mc = monte_carlo
    if mc.calibration.columns is not None:
        raise InvalidOptionError("monte_carlo: make it with every_test=True (each "
                                 "subsystem's test is calibrated)")
    det = make_detector(test, sim, attack=attack, noise_residual=mc.calibration.stationary,
                        window=window)
    cals = calibrate_far(det, mc.calibration, mc.validation, target_per_hour)
    per = PerTestThreshold(det, np.array([c.threshold for c in cals]), det.slices)
    ids = list(det.slices)
    first: dict[str, list[float]] = {k: [] for k in ids}
    in_alarm = []
    for residual, onset in zip(mc.attacked, mc.onsets, strict=True):
        d = detections_of(mc.t, residual, per, start=attack.start, onset=onset,
                          arm_after=arm_after, sampled=sim.network.is_discrete)
        for k in ids:
            first[k].append(d[k].time)
        in_alarm.append(d[attack.subsystem].in_alarm_at_start)
    return FirstAlarmsAtFalseAlarmRate(sim.design, test, attack, first, in_alarm,
                                       dict(zip(ids, cals, strict=True)))
