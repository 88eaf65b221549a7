"""ROC curves of a local test: detection probability within a horizon against false
alarms per hour, with Monte Carlo confidence intervals.

For one design (a :class:`~retro_lmi.timedomain.simulate.Simulator`), one attack and one test
(``normalized``, ``chi2``, ``cusum``), on the seeded runs of
:func:`~retro_lmi.timedomain.detect.calibration.monte_carlo_runs` (the very runs that
:func:`~retro_lmi.timedomain.detect.calibration.delay_at_false_alarm_rate` calibrates on), at each
threshold ``c``:

* **false alarms per hour**: up-crossings of ``c`` by the attacked subsystem's own
  statistic on the validation run (a stationary noise-only run independent of the
  calibration run the tests' noise statistics come from), per hour (as
  :func:`~retro_lmi.timedomain.detect.calibration.false_alarms_per_hour`), with the exact Poisson
  (Garwood) 95 % interval of the count, divided by the hours;
* **detection probability** ``P_D``: the fraction of the attacked runs whose
  statistic reaches ``c`` (``max >= c``) on the armed samples of
  ``[t_a, t_a + horizon]``, ``t_a`` the attack start, with the Wilson 95 % interval.
  Defined by a maximum, it is non-increasing in ``c`` by construction. A run already
  in alarm at the attack start (its statistic above ``c`` at the last sample before
  the attack's onset) has its statistic above ``c`` inside the window too, so it
  **counts as detected**: an ROC point is the probability that the test is in alarm
  some time in the window, whatever raised it. How many such runs there are is in
  :attr:`RocPoint.in_alarm_at_start`; at a threshold with a low false-alarm rate they
  are rare;
* **median delay**: the median of ``detection time - t_a`` over the runs with a
  detection time (the semantics of :func:`~retro_lmi.timedomain.detect.detections`: runs in alarm
  at the start have none) within the horizon; ``nan`` when there is none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...exceptions import InvalidOptionError
from ...options import check_scalar
from ..attacks import TIME_TOL, Attack
from ..simulate import Simulator, check_arm_after
from .calibration import (
    CONFIDENCE,
    MonteCarloRuns,
    false_alarms_per_hour,
    monte_carlo_runs,
    poisson_interval,
)
from .detections import _local_detection
from .detectors import TestKind

__all__ = ["RocCurve", "RocPoint", "poisson_interval", "roc_curve", "wilson_interval"]

FloatArray = NDArray[np.float64]
#: Points of the default threshold grid.
GRID_POINTS = 25


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``.

    Examples
    --------
    >>> [round(x, 3) for x in wilson_interval(5, 10)]
    [0.237, 0.763]
    """
    from scipy import stats

    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class RocPoint:
    """One threshold of an ROC curve (see the module docstring)."""

    threshold: float
    false_alarms: int
    false_alarms_per_hour: float
    far_ci: tuple[float, float]
    detected: int
    runs: int
    detection_probability: float
    pd_ci: tuple[float, float]
    median_delay: float
    in_alarm_at_start: int


@dataclass
class RocCurve:
    """ROC curve of one test for one design and attack (:func:`roc_curve`).

    Attributes
    ----------
    test, design, attacked : str
    horizon : float
        Detection window after the attack start (s).
    points : list of RocPoint
        One per threshold, thresholds increasing.
    runs : int
        Attacked Monte Carlo runs.
    calibration_seconds : float
        Seconds of noise-only simulation the false-alarm rates are counted on (the
        validation run of :func:`~retro_lmi.timedomain.detect.calibration.monte_carlo_runs`,
        independent of the runs the tests are calibrated on).
    hours : float
        The same in hours.
    noise_statistic, attacked_statistic, t : ndarray
        The attacked subsystem's own statistic on the noise-only runs ``(n_cal, K)``
        and on the attacked runs ``(runs, K)``, and the attacked runs' times: what
        :meth:`at` evaluates.
    """

    test: str
    design: str
    attacked: str
    horizon: float
    points: list[RocPoint]
    runs: int
    calibration_seconds: float
    hours: float
    attack_start: float
    arm_after: float = 0.0
    dt: float = field(default=0.01, repr=False)
    noise_statistic: FloatArray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    attacked_statistic: FloatArray = field(default_factory=lambda: np.zeros((0, 0)),
                                           repr=False)
    t: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    onsets: list[float] = field(default_factory=list, repr=False)

    @property
    def thresholds(self) -> list[float]:
        """The thresholds, increasing."""
        return [p.threshold for p in self.points]

    def at(self, threshold: float) -> RocPoint:
        """The ROC point at any threshold (from the kept statistics)."""
        return _point(self, float(threshold))

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe lists per threshold (``nan`` is ``None``)."""
        def f(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        pts = self.points
        return {"test": self.test, "design": self.design, "attacked": self.attacked,
                "horizon": self.horizon, "thresholds": self.thresholds,
                "false_alarms_per_hour": [p.false_alarms_per_hour for p in pts],
                "far_ci": [list(p.far_ci) for p in pts],
                "false_alarms": [p.false_alarms for p in pts],
                "detection_probability": [p.detection_probability for p in pts],
                "pd_ci": [list(p.pd_ci) for p in pts],
                "median_delay": [f(p.median_delay) for p in pts],
                "runs_in_alarm_at_start": [p.in_alarm_at_start for p in pts],
                "runs": self.runs, "calibration_seconds": self.calibration_seconds}


def _point(curve: RocCurve, c: float) -> RocPoint:
    """The ROC point of ``curve`` at threshold ``c`` (the module docstring's rules)."""
    rate = false_alarms_per_hour(curve.noise_statistic[..., None], curve.dt, c)
    count = int(round(rate * curve.hours))
    lo, hi = poisson_interval(count)
    t = curve.t
    armed = t >= curve.arm_after - TIME_TOL if curve.arm_after > 0 else np.ones(t.size, bool)
    t_a, h = curve.attack_start, curve.horizon
    window = armed & (t >= t_a - TIME_TOL) & (t <= t_a + h + TIME_TOL)
    s_all = curve.attacked_statistic
    detected = int(np.count_nonzero(np.max(s_all[:, window], axis=1) >= c)) if np.any(
        window) else 0
    delays, in_alarm = [], 0
    for s, onset in zip(s_all, curve.onsets, strict=True):
        d = _local_detection(t[armed], s[armed], c, onset, onset)
        in_alarm += d.in_alarm_at_start
        if math.isfinite(d.time) and d.time - t_a <= h + TIME_TOL:
            delays.append(d.time - t_a)
    n = curve.runs
    return RocPoint(c, count, rate, (lo / curve.hours, hi / curve.hours), detected, n,
                    detected / n, wilson_interval(detected, n),
                    float(np.median(delays)) if delays else math.nan, in_alarm)


def _default_grid(noise_stat: FloatArray, window_max: FloatArray) -> FloatArray:
    """About :data:`GRID_POINTS` thresholds: noise-only quantiles from the median to the
    largest sample (spaced in ``log(1 - q)``), then evenly to beyond the attacked
    runs' maxima."""
    flat = noise_stat.ravel()
    half = GRID_POINTS // 2
    q = 1.0 - np.logspace(np.log10(0.5), np.log10(1.0 / max(flat.size, 2)), half)
    top = float(np.max(flat))
    beyond = 1.05 * max(top, float(np.max(window_max, initial=top)))
    grid = np.concatenate([np.quantile(flat, q), np.linspace(top, beyond,
                                                             GRID_POINTS - half + 1)[1:]])
    return np.unique(grid)


def roc_curve(
    sim: Simulator,
    attack: Attack,
    *,
    test: TestKind,
    noise: Mapping[str, Any],
    horizon: float,
    t_end: float,
    thresholds: Sequence[float] | None = None,
    runs: int = 10,
    calibration_seconds: float | None = None,
    seed: int = 0,
    window: int = 20,
    x0: Any = None,
    e0: Any = None,
    arm_after: float = 0.0,
    reference: Any = None,
    monte_carlo: MonteCarloRuns | None = None,
) -> RocCurve:
    """ROC curve of the attacked subsystem's own test (see the module docstring).

    Parameters
    ----------
    sim : Simulator
        The design.
    attack : Attack
    test : {"normalized", "chi2", "cusum"}
    noise : mapping
        ``{"y": sigma, "x": sigma}`` as for :meth:`~retro_lmi.timedomain.simulate.Simulator.run`.
    horizon : float
        Detection window after the attack start (s, > 0; cut at ``t_end``).
    t_end : float
        Length of each attacked run (s).
    thresholds : sequence of float, optional
        Default: about 25 points, noise-only quantiles from the median up to its
        largest value, then evenly to 5 % beyond the attacked runs' maxima.
    runs, calibration_seconds, seed, window, x0, e0, arm_after, reference
        As for :func:`~retro_lmi.timedomain.detect.calibration.delay_at_false_alarm_rate` (the
        same runs, the same calibration semantics).
    monte_carlo : MonteCarloRuns, optional
        Runs already made by :func:`~retro_lmi.timedomain.detect.calibration.monte_carlo_runs`
        for this ``sim`` and ``attack`` (they replace ``noise``, ``t_end``, ``runs``,
        ``calibration_seconds``, ``seed``, ``reference``, ``x0``, ``e0``).

    Returns
    -------
    RocCurve

    Raises
    ------
    InvalidOptionError
        ``horizon`` not finite and > 0, thresholds not finite, and as
        :func:`~retro_lmi.timedomain.detect.calibration.monte_carlo_runs`.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> sim = Simulator(radial_feeder(2), design="zero", dt=0.05)
    >>> roc = roc_curve(sim, parse_attack("s1:r[0]:step:1@1"), test="normalized",
    ...                 noise={"y": 0.05}, horizon=4.0, t_end=5.0, runs=4,
    ...                 calibration_seconds=60.0, thresholds=[0.1, 0.5, 2.0])
    >>> roc.to_dict()["detection_probability"]
    [1.0, 1.0, 0.0]
    """
    check_scalar(horizon, "horizon", minimum=0.0, unit="s")
    arm = check_arm_after(arm_after)
    mc = monte_carlo if monte_carlo is not None else monte_carlo_runs(
        sim, attack, noise=noise, t_end=t_end, calibration_seconds=calibration_seconds,
        runs=runs, seed=seed, reference=reference, x0=x0, e0=e0)
    det, cal_stat = mc.calibrated(test, sim, window=window)
    # the false-alarm rates are counted out of sample, on the validation run
    noise_stat = mc.validation.statistic(det)
    dt = sim.dt
    attacked = mc.own_statistic(det, mc.attacked, dt)[..., 0]
    sid = mc.attack.subsystem
    curve = RocCurve(test, sim.design, sid, float(horizon), [], mc.runs,
                     mc.validation.seconds, mc.validation.seconds / 3600.0,
                     mc.attack.start, arm, dt, noise_stat[..., 0], attacked, mc.t,
                     [float(o[sid]) for o in mc.onsets])
    if thresholds is None:
        t = mc.t
        win = (t >= mc.attack.start - TIME_TOL) & (t <= mc.attack.start + horizon + TIME_TOL)
        grid = _default_grid(cal_stat, attacked[:, win].max(axis=1) if np.any(win)
                             else np.zeros(0))
    else:
        grid = np.unique(np.asarray(list(thresholds), dtype=float))
        if grid.size == 0 or not np.all(np.isfinite(grid)):
            raise InvalidOptionError("thresholds: give finite numbers")
    curve.points = [_point(curve, float(c)) for c in grid]
    return curve
