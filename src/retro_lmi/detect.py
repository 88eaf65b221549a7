"""Decision tests on the local residuals, their thresholds, and detection metrics.

Tests (each local: subsystem ``i`` uses its own residual ``eps_i`` only):

* :class:`NormalizedThreshold` — the paper's rule: alarm when
  ``||eps_i(t)|| / ||gamma_i|| > threshold``, with ``gamma_i`` the DC gain from the
  attack to ``eps_i`` computed from the realisation (:func:`residual_dc_gain`);
* :class:`WindowChi2` — ``sum over the last `window` samples of
  eps_i^T Sigma_i^{-1} eps_i`` (``Sigma_i`` the noise-only residual covariance);
* :class:`Cusum` — ``g_k = max(0, g_{k-1} + |eps_i| / sigma_i - drift)``.

Thresholds for a target false-alarm rate are found by Monte Carlo on noise-only runs
(:func:`calibrate_threshold`): the threshold is the smallest one whose number of
up-crossings per hour in the calibration runs does not exceed the target. A false
alarm is an up-crossing of the threshold when no attack is present.

Detection times are interpolated linearly between the two samples around the
crossing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .attacks import Attack
from .simulate import SimulationResult, Simulator

__all__ = [
    "Cusum",
    "DelayAtFalseAlarmRate",
    "Detector",
    "NormalizedThreshold",
    "WindowChi2",
    "calibrate_threshold",
    "delay_at_false_alarm_rate",
    "detection_times",
    "false_alarms_per_hour",
    "first_crossing",
    "make_detector",
    "noise_only_residuals",
    "peak_deviation",
    "residual_dc_gain",
    "residual_slices",
]

FloatArray = NDArray[np.float64]


def residual_slices(network: Any) -> dict[str, slice]:
    """Columns of the stacked residual that belong to each subsystem."""
    off = network.offsets["l"]
    return {sid: slice(int(off[k]), int(off[k + 1])) for k, sid in enumerate(network.ids)}


def residual_dc_gain(sim: Simulator, attack: Attack,
                     connected: Iterable[str] | None = None) -> dict[str, FloatArray]:
    """DC gain from a unit attack (its channel and component) to every local residual.

    ``gamma = -C F^{-1} G + D`` of the joint plant + observer system (the realisation
    the simulator uses) on the given topology (default: all connected). The attack's
    waveform and amplitude do not enter: it is the gain per unit of the attacked
    component.

    Parameters
    ----------
    sim : Simulator
    attack : Attack
    connected : iterable of str, optional

    Returns
    -------
    dict
        ``{id: gamma_i}`` (vectors of length ``l_i``).

    Raises
    ------
    ValueError
        The joint system is not stable (no DC gain).

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.attacks import parse_attack
    >>> net = Network([Subsystem("a", [[-2.0]], [[0.0]], [[0.0]], [[1.0]], B=[[3.0]])])
    >>> sim = Simulator(net, design="zero")
    >>> residual_dc_gain(sim, parse_attack("a:r[0]:step:1@0"))["a"].tolist()
    [1.5]
    """
    net = sim.network
    conn = frozenset(net.ids if connected is None else connected)
    topo = sim._topology(conn)
    col = Simulator._attack_col(net, attack)
    m, n, q = sim.m, sim.n, sim.q
    base = {"r": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q}[attack.channel]
    j = base + col
    F = topo.F
    if F.size and np.max(np.linalg.eigvals(F).real) >= 0:
        raise ValueError("the joint plant + observer system is not stable on this "
                         "topology: the residual has no DC gain")
    g = topo.G[:, j]
    x_ss = -np.linalg.solve(F, g) if F.size else np.zeros(0)
    dc = topo.Cz["residual"] @ x_ss + topo.Du["residual"][:, j]
    return {sid: dc[sl].copy() for sid, sl in residual_slices(net).items()}


# ----------------------------------------------------------------------------- tests
class Detector(Protocol):
    """A local test: a statistic per subsystem and a threshold."""

    threshold: float
    slices: Mapping[str, slice]

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """Statistic series ``(K, N)`` from a residual series ``(K, l)``."""

    def online(self, dt: float) -> Any:
        """A callable ``(t, eps) -> ids whose alarm fires`` for closed-loop runs."""


def _norms(residual: FloatArray, slices: Mapping[str, slice]) -> FloatArray:
    return np.stack([np.linalg.norm(residual[..., sl], axis=-1) for sl in slices.values()],
                    axis=-1)


@dataclass
class NormalizedThreshold:
    """The paper's decision rule ``||eps_i|| / ||gamma_i|| > threshold``.

    Parameters
    ----------
    slices : mapping
        ``{id: slice}`` of the stacked residual (:func:`residual_slices`).
    gamma : mapping
        ``{id: gamma_i}``; an entry with ``||gamma_i|| = 0`` gives a statistic of 0
        (that residual cannot see the attack).
    threshold : float
    scale : float
        Multiplies the statistic (the paper's ``|a_bar|`` for ``|a| eps / gamma``).
    """

    slices: Mapping[str, slice]
    gamma: Mapping[str, ArrayLike]
    threshold: float = 0.95
    scale: float = 1.0

    def _den(self) -> FloatArray:
        return np.array([float(np.linalg.norm(np.asarray(self.gamma[k], dtype=float)))
                         for k in self.slices])

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """``scale * ||eps_i|| / ||gamma_i||`` per sample and subsystem."""
        den = self._den()
        with np.errstate(divide="ignore", invalid="ignore"):
            out = self.scale * _norms(residual, self.slices) / den
        return np.where(den > 0, out, 0.0)

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        den = self._den()

        def step(t: float, eps: FloatArray) -> list[str]:
            s = self.scale * _norms(eps, self.slices)
            return [ids[k] for k in range(len(ids)) if den[k] > 0
                    and s[k] / den[k] > self.threshold]

        return step


@dataclass
class WindowChi2:
    """Windowed chi-squared test ``sum_{last window} eps_i^T Sigma_i^{-1} eps_i``.

    Parameters
    ----------
    slices : mapping
    covariance : mapping
        ``{id: Sigma_i}`` (``l_i x l_i``; a number means ``sigma^2 I``): the noise-only
        residual covariance (see :func:`noise_only_residuals`).
    window : int
        Samples in the window.
    threshold : float
    """

    slices: Mapping[str, slice]
    covariance: Mapping[str, ArrayLike]
    window: int = 20
    threshold: float = 1.0

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window == {self.window}, must be >= 1")

    def _whiten(self, residual: FloatArray) -> FloatArray:
        cols = []
        for sid, sl in self.slices.items():
            e = residual[..., sl]
            S = np.atleast_2d(np.asarray(self.covariance[sid], dtype=float))
            if S.shape == (1, 1) and e.shape[-1] > 1:
                S = S[0, 0] * np.eye(e.shape[-1])
            Si = np.linalg.inv(S)
            cols.append(np.einsum("...i,ij,...j->...", e, Si, e))
        return np.stack(cols, axis=-1)

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """Windowed sum of the whitened squared residual."""
        q = self._whiten(residual)
        c = np.cumsum(q, axis=-2)
        out = c.copy()
        w = self.window
        out[..., w:, :] = c[..., w:, :] - c[..., :-w, :]
        return out

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        buf: list[FloatArray] = []

        def step(t: float, eps: FloatArray) -> list[str]:
            buf.append(self._whiten(eps[None, :])[0])
            if len(buf) > self.window:
                buf.pop(0)
            s = np.sum(buf, axis=0)
            return [ids[k] for k in range(len(ids)) if s[k] > self.threshold]

        return step


@dataclass
class Cusum:
    """One-sided CUSUM on ``|eps_i| / sigma_i``: ``g = max(0, g + s - drift)``.

    Parameters
    ----------
    slices : mapping
    sigma : mapping
        ``{id: sigma_i}`` noise-only residual standard deviation (of the norm's
        components).
    drift : float
        Subtracted per sample (``> E[s]`` under no attack keeps ``g`` near 0).
    threshold : float
    """

    slices: Mapping[str, slice]
    sigma: Mapping[str, float]
    drift: float = 1.5
    threshold: float = 10.0

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """CUSUM series per subsystem (restarting from 0 at the first sample)."""
        sig = np.array([float(self.sigma[k]) for k in self.slices])
        s = _norms(residual, self.slices) / sig
        g = np.zeros_like(s)
        acc = np.zeros(s.shape[:-2] + s.shape[-1:])
        for k in range(s.shape[-2]):
            acc = np.maximum(0.0, acc + s[..., k, :] - self.drift)
            g[..., k, :] = acc
        return g

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        sig = np.array([float(self.sigma[k]) for k in self.slices])
        acc = np.zeros(len(ids))

        def step(t: float, eps: FloatArray) -> list[str]:
            nonlocal acc
            acc = np.maximum(0.0, acc + _norms(eps, self.slices) / sig - self.drift)
            return [ids[k] for k in range(len(ids)) if acc[k] > self.threshold]

        return step


# -------------------------------------------------------------------- crossings
def first_crossing(t: FloatArray, s: FloatArray, threshold: float,
                   after: float = -math.inf) -> float:
    """First time ``s`` exceeds ``threshold`` at or after ``after``, interpolated
    linearly between samples; ``nan`` if never.

    Examples
    --------
    >>> first_crossing(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 1.5]), 1.0)
    1.5
    """
    idx = np.nonzero((s > threshold) & (t >= after))[0]
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if k == 0 or t[k - 1] < after or s[k - 1] > threshold:
        return float(t[k])
    s0, s1 = float(s[k - 1]), float(s[k])
    return float(t[k - 1] + (threshold - s0) / (s1 - s0) * (t[k] - t[k - 1]))


def detection_times(result: SimulationResult, detector: Detector, *,
                    after: float = 0.0) -> dict[str, float]:
    """First alarm time of each local test (``nan`` if none) at or after ``after``.

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.attacks import parse_attack
    >>> from retro_lmi.simulate import simulate
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    >>> a = parse_attack("a:r[0]:step:1@1")
    >>> res = simulate(net, None, 5.0, design="zero", attacks=[a], dt=0.001)
    >>> det = NormalizedThreshold(residual_slices(net), {"a": [1.0]}, threshold=0.5)
    >>> round(detection_times(res, det)["a"] - 1.0, 3)  # 1 - exp(-t) = 0.5
    0.693
    """
    dt = float(np.median(np.diff(result.t))) if result.t.size > 1 else 1.0
    stat = detector.statistic(result.residual, dt)
    ids = list(detector.slices)
    return {sid: first_crossing(result.t, stat[:, k], detector.threshold, after)
            for k, sid in enumerate(ids)}


def _upcrossings(s: FloatArray, thr: float) -> int:
    above = s > thr
    return int(np.count_nonzero(above[..., 1:] & ~above[..., :-1]) + np.count_nonzero(
        above[..., 0]))


# ---------------------------------------------------------------- Monte Carlo
def noise_only_residuals(sim: Simulator, t_end: float, noise: Mapping[str, Any], *,
                         runs: int = 1, seed: int | None = 0,
                         reference: Any = None, warmup: float = 0.0) -> FloatArray:
    """Residual series ``(runs, K, l)`` of attack-free runs with noise (seeded).

    The observer starts at the plant's state, so the residual is noise only;
    ``warmup`` seconds at the start are dropped.
    """
    if runs < 1:
        raise ValueError(f"runs == {runs}, must be >= 1")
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
        raise ValueError(f"target_per_hour == {target_per_hour!r}, must be > 0")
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


def peak_deviation(result: SimulationResult, nominal: SimulationResult,
                   healthy: Sequence[str]) -> dict[str, float]:
    """Largest ``|y_i - y_i^nominal|`` over time of each healthy subsystem.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.simulate import simulate
    >>> net = radial_feeder(2)
    >>> a = simulate(net, None, 1.0, design="zero")
    >>> peak_deviation(a, a, ["s1"])
    {'s1': 0.0}
    """
    if result.t.shape != nominal.t.shape or not np.allclose(result.t, nominal.t):
        raise ValueError("peak_deviation needs two runs on the same time grid")
    return {sid: float(np.max(np.abs(result.output_of(sid) - nominal.output_of(sid))))
            for sid in healthy}


@dataclass
class DelayAtFalseAlarmRate:
    """Detection delay of one test at a threshold calibrated for a false-alarm rate."""

    design: str
    test: str
    threshold: float
    target_per_hour: float
    achieved_per_hour: float
    delays: list[float] = field(default_factory=list)

    @property
    def median_delay(self) -> float:
        """Median delay over the Monte Carlo runs (``nan`` when none detected)."""
        d = [x for x in self.delays if math.isfinite(x)]
        return float(np.median(d)) if d else math.nan

    @property
    def detected_fraction(self) -> float:
        """Fraction of runs in which the attack was detected."""
        return (sum(1 for x in self.delays if math.isfinite(x)) / len(self.delays)
                if self.delays else 0.0)


def make_detector(test: str, sim: Simulator, *, attack: Attack | None = None,
                  noise_residual: FloatArray | None = None, threshold: float = 0.95,
                  window: int = 20, drift: float | None = None) -> Detector:
    """Build a test by name: ``normalized`` (needs ``attack`` for ``gamma``), ``chi2`` or
    ``cusum`` (need ``noise_residual``, a noise-only residual series, for the noise
    statistics).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.attacks import parse_attack
    >>> sim = Simulator(radial_feeder(2), design="zero")
    >>> make_detector("normalized", sim, attack=parse_attack("s1:r[0]:step:1@0")).threshold
    0.95
    """
    slices = residual_slices(sim.network)
    if test == "normalized":
        if attack is None:
            raise ValueError("the normalized test needs the attack (for gamma)")
        return NormalizedThreshold(slices, residual_dc_gain(sim, attack), threshold)
    if noise_residual is None:
        raise ValueError(f"the {test} test needs a noise-only residual series")
    flat = noise_residual.reshape(-1, noise_residual.shape[-1])
    if test == "chi2":
        cov = {sid: np.atleast_2d(np.cov(flat[:, sl], rowvar=False)) for sid, sl in
               slices.items()}
        return WindowChi2(slices, cov, window=window, threshold=threshold)
    if test == "cusum":
        sig = {sid: float(np.sqrt(np.mean(np.sum(flat[:, sl] ** 2, axis=1)))) for sid, sl in
               slices.items()}
        norms = _norms(flat, slices) / np.array(list(sig.values()))
        d = float(np.quantile(norms, 0.9)) if drift is None else drift
        return Cusum(slices, sig, drift=d, threshold=threshold)
    raise ValueError(f"test {test!r}: use normalized, chi2 or cusum")


def delay_at_false_alarm_rate(
    sim: Simulator,
    attack: Attack,
    *,
    test: str,
    noise: Mapping[str, Any],
    target_per_hour: float,
    t_end: float,
    calibration_seconds: float = 3600.0,
    runs: int = 10,
    seed: int = 0,
    reference: Any = None,
    window: int = 20,
) -> DelayAtFalseAlarmRate:
    """Detection delay of the attacked subsystem's test at a calibrated threshold.

    1. Noise-only runs of ``calibration_seconds`` in all give the statistic under no
       attack; the threshold is set with :func:`calibrate_threshold`.
    2. ``runs`` seeded runs with the attack and the same noise give the delays
       (``first alarm at the attacked subsystem - attack start``; ``nan`` if none).

    Returns
    -------
    DelayAtFalseAlarmRate
    """
    dt = sim.dt
    n_cal = max(1, int(math.ceil(calibration_seconds / max(t_end, 1e-9))))
    per_run = calibration_seconds / n_cal
    cal = noise_only_residuals(sim, per_run, noise, runs=n_cal, seed=seed,
                               reference=reference)
    det = make_detector(test, sim, attack=attack, noise_residual=cal, window=window)
    k0 = list(det.slices).index(attack.subsystem)
    stat = det.statistic(cal, dt)[..., k0:k0 + 1]   # the attacked subsystem's own test
    det.threshold = calibrate_threshold(stat, dt, target_per_hour)
    achieved = false_alarms_per_hour(stat, dt, det.threshold)
    rng = np.random.default_rng(seed + 1)
    delays = []
    for _ in range(runs):
        res = sim.run(t_end, attacks=[attack], noise=noise, seed=int(rng.integers(1 << 62)),
                      reference=reference)
        t_det = detection_times(res, det, after=attack.start)[attack.subsystem]
        delays.append(t_det - attack.start)
    return DelayAtFalseAlarmRate(sim.design, test, det.threshold, target_per_hour, achieved,
                                 delays)
