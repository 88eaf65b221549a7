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

Detection semantics (:func:`detections`), for an attack starting at ``t_a``; the
*onset* of residual ``i`` is its first sample that the attack can influence
(:func:`attack_onset`: ``t_a`` itself when the attack reaches ``eps_i`` directly, as
a measurement attack does, else the next sample, since the states are continuous):

* an alarm is an up-crossing of the threshold by a test's statistic; alarms before
  the onset are **false alarms** (the attack cannot have caused them), counted per
  subsystem with the time of the first;
* a test whose statistic is above the threshold at the last sample before the onset
  is **already in alarm at the attack start**: it gets no detection time and the
  detection delay is undefined (``nan``; ``null`` in JSON), never 0;
* otherwise the **detection time** is the first alarm at or after the onset,
  interpolated linearly between the two samples around the crossing; ``nan`` when
  there is none ("no alarm"). The detection delay is the attacked subsystem's
  detection time minus ``t_a``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .attacks import TIME_TOL, Attack
from .exceptions import BadInputError, InvalidOptionError, UndecidedError
from .numerics import STABLE, UNSTABLE, abscissa_bounds, classify
from .simulate import SimulationResult, Simulator

__all__ = [
    "ALREADY_IN_ALARM",
    "DETECTED",
    "NO_ALARM",
    "Cusum",
    "DelayAtFalseAlarmRate",
    "Detector",
    "LocalDetection",
    "NormalizedThreshold",
    "WindowChi2",
    "attack_onset",
    "calibrate_threshold",
    "delay_at_false_alarm_rate",
    "detection_times",
    "detections",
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
    BadInputError
        The joint system is not stable (no DC gain), or its stability cannot be
        decided in floating point. Stability is evaluated block by block over the
        strongly connected blocks of the joint matrix (it is block triangular: plant,
        then observer, each over the condensation of its coupling graph), with the
        enclosures of :func:`retro_lmi.numerics.abscissa_bounds`, so that a non-normal
        cascade is not called unstable by eigenvalue errors of the whole matrix.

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
    j = _attack_input(sim, attack)
    F = topo.F
    if F.size:
        code, lower, upper = _joint_stability(F)
        if code != STABLE:
            what = ("is not stable" if code == UNSTABLE else
                    "cannot be shown stable in floating point")
            kind = BadInputError if code == UNSTABLE else UndecidedError
            raise kind(
                f"design {sim.design!r}: the joint plant + observer system {what} on this "
                f"topology (spectral abscissa in [{lower:.3g}, {upper:.3g}]): the residual "
                "has no DC gain to normalise the test (are the plant and the gains "
                "stable?)")
    g = topo.G[:, j]
    x_ss = -np.linalg.solve(F, g) if F.size else np.zeros(0)
    dc = topo.Cz["residual"] @ x_ss + topo.Du["residual"][:, j]
    return {sid: dc[sl].copy() for sid, sl in residual_slices(net).items()}


def _attack_input(sim: Simulator, attack: Attack) -> int:
    """Column of the attacked component in the simulator's joint input vector."""
    m, n, q = sim.m, sim.n, sim.q
    base = {"r": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q}[attack.channel]
    return base + Simulator._attack_col(sim.network, attack)


def _joint_stability(F: FloatArray) -> tuple[int, float, float]:
    """Verdict code and abscissa enclosure of ``F`` from its strongly connected blocks
    (the spectrum of a block triangular matrix is the union of its diagonal blocks')."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    nc, label = connected_components(csr_matrix(F != 0), directed=True, connection="strong")
    lower, upper = -math.inf, -math.inf
    for c in range(nc):
        idx = np.flatnonzero(label == c)
        b = abscissa_bounds(F[np.ix_(idx, idx)][None])
        lower, upper = max(lower, float(b.lower[0])), max(upper, float(b.upper[0]))
    code = int(classify(np.array([lower]), np.array([upper]))[0])
    return code, lower, upper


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
            raise InvalidOptionError(f"window == {self.window}, must be >= 1")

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

    A primitive: when ``s`` is already above the threshold at ``after``, the answer is
    the first sample at or after ``after``. That is *not* a detection time of an attack
    starting at ``after`` (the test was already in alarm); see :func:`detections`.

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


#: Why a test has no detection time although it alarms after the attack start.
ALREADY_IN_ALARM = "already in alarm at attack start"
#: A test that never alarms at or after the attack start.
NO_ALARM = "no alarm"
#: A test with a detection time.
DETECTED = "detected"


@dataclass(frozen=True)
class LocalDetection:
    """What one local test did in one run, relative to the attack start.

    Attributes
    ----------
    time : float
        Detection time: the first alarm (threshold up-crossing, interpolated between
        samples) at or after the attack start, provided the test was not already in
        alarm at the attack start; ``nan`` otherwise (see :attr:`note`).
    in_alarm_at_start : bool
        The test was in alarm at the attack start: its statistic exceeded the
        threshold at the last sample before the start (samples hold over a step). Its
        later alarms cannot be told from the one already raised: no detection time.
    false_alarms : int
        Alarms (up-crossings; a series that starts above the threshold counts one)
        before the attack start: with no attack present, each is a false alarm.
    first_false_alarm : float
        Time of the first of them (``nan`` when none).
    """

    time: float
    in_alarm_at_start: bool
    false_alarms: int
    first_false_alarm: float

    @property
    def note(self) -> str:
        """:data:`DETECTED`, :data:`ALREADY_IN_ALARM` or :data:`NO_ALARM`."""
        if self.in_alarm_at_start:
            return ALREADY_IN_ALARM
        return DETECTED if math.isfinite(self.time) else NO_ALARM


def _false_alarms(t: FloatArray, s: FloatArray, threshold: float,
                  before: float) -> tuple[int, float]:
    pre = t < before
    if not np.any(pre):
        return 0, math.nan
    return _upcrossings(s[pre], threshold), first_crossing(t[pre], s[pre], threshold)


def attack_onset(sim: Simulator, result: SimulationResult, attack: Attack) -> dict[str, float]:
    """Time of the first sample of each residual that can depend on the attack.

    Samples hold over a step and the states are continuous, so the residual sample at
    the attack start ``t_a`` sees the attack only through a direct feedthrough (a
    measurement attack, ``D`` or ``E`` terms): then the onset is ``t_a``; otherwise it
    is the next sample (the attack needs one step to move the state). The feedthrough
    is that of the topology connected at ``t_a`` in ``result``, times the attack's
    value at ``t_a`` (a ramp or a sine starts from 0).

    Parameters
    ----------
    sim : Simulator
        The simulator that produced ``result``.
    result : SimulationResult
    attack : Attack

    Returns
    -------
    dict
        ``{id: onset time}``; pass it to :func:`detections`.

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.attacks import parse_attack
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    >>> sim = Simulator(net, design="zero", dt=0.1)
    >>> on_r, on_y = parse_attack("a:r[0]:step:1@1"), parse_attack("a:y[0]:step:1@1")
    >>> attack_onset(sim, sim.run(2.0, attacks=[on_r]), on_r)   # through the state
    {'a': 1.1}
    >>> attack_onset(sim, sim.run(2.0, attacks=[on_y]), on_y)   # straight into y
    {'a': 1.0}
    """
    net = sim.network
    t = result.t
    connected = frozenset(net.ids)
    for t_change, conn in result.topology:
        if t_change <= attack.start + TIME_TOL:
            connected = frozenset(conn)
    topo = sim._topology(connected)
    j = _attack_input(sim, attack)
    value = float(attack.value(np.array([attack.start]))[0])
    direct = topo.Du["residual"][:, j] * value
    k = int(np.searchsorted(t, attack.start - TIME_TOL))      # the sample at the start
    nxt = float(t[k + 1]) if k + 1 < t.size else math.inf
    return {sid: float(t[k]) if np.any(direct[sl] != 0) else nxt
            for sid, sl in residual_slices(net).items()}


def detections(result: SimulationResult, detector: Detector, *, start: float,
               onset: Mapping[str, float] | None = None,
               false_alarms_before: float | None = None) -> dict[str, LocalDetection]:
    """Detection time, alarm state at the attack start and false alarms of each test.

    The semantics, for every subsystem's own test (attacked or not), with ``t_i`` the
    first sample of residual ``i`` that the attack can influence (``onset[i]``, see
    :func:`attack_onset`; default ``start``):

    * alarms before ``t_i`` are **false alarms** (the attack cannot have caused them);
      they are counted (up-crossings) with the time of the first;
    * a test whose statistic exceeds the threshold at the last sample before ``t_i``
      is **already in alarm at the attack start**: it has no detection time (``nan``),
      whatever it does later, and the detection delay is undefined, never 0;
    * otherwise the **detection time** is the first up-crossing at or after ``t_i``,
      interpolated between samples (``nan``: no alarm). For the attacked subsystem,
      ``time - start`` is the detection delay; for the others an alarm is the attack
      seen through the couplings (or a false alarm after the start).

    Parameters
    ----------
    result : SimulationResult
    detector : Detector
    start : float
        The attack start (s).
    onset : mapping, optional
        ``{id: t_i}`` (default ``start`` for every test).
    false_alarms_before : float, optional
        Count false alarms before this time instead of before ``t_i`` (the earliest
        start when another attack starts earlier).

    Returns
    -------
    dict
        ``{id: LocalDetection}``.

    Examples
    --------
    A noiseless scalar plant: the residual of the zero observer is
    ``1 - exp(-(t - 1))`` after a unit step at ``t = 1``; it crosses 0.5 at
    ``1 + ln 2``. With an initial error the test is in alarm before the attack:

    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.attacks import parse_attack
    >>> from retro_lmi.simulate import simulate
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    >>> a = parse_attack("a:r[0]:step:1@1")
    >>> det = NormalizedThreshold(residual_slices(net), {"a": [1.0]}, threshold=0.5)
    >>> res = simulate(net, None, 5.0, design="zero", attacks=[a], dt=0.001)
    >>> d = detections(res, det, start=1.0)["a"]
    >>> round(d.time - 1.0, 3), d.note, d.false_alarms
    (0.693, 'detected', 0)
    >>> res = simulate(net, None, 5.0, design="zero", attacks=[a], dt=0.001, x0=[2.0])
    >>> d = detections(res, det, start=1.0)["a"]
    >>> d.time, d.note, d.false_alarms, d.first_false_alarm
    (nan, 'already in alarm at attack start', 1, 0.0)
    """
    dt = float(np.median(np.diff(result.t))) if result.t.size > 1 else 1.0
    stat = detector.statistic(result.residual, dt)
    t = result.t
    thr = float(detector.threshold)
    out = {}
    for k, sid in enumerate(detector.slices):
        s = stat[:, k]
        t_i = start if onset is None else float(onset.get(sid, start))
        before = t_i if false_alarms_before is None else false_alarms_before
        count, first = _false_alarms(t, s, thr, before)
        pre = np.flatnonzero(t < t_i)
        in_alarm = bool(pre.size and s[pre[-1]] > thr)
        time = math.nan if in_alarm else first_crossing(t, s, thr, t_i)
        out[sid] = LocalDetection(time, in_alarm, count, first)
    return out


def detection_times(result: SimulationResult, detector: Detector, *,
                    after: float = 0.0) -> dict[str, float]:
    """Detection time of each local test for an attack starting at ``after``.

    The first alarm at or after ``after``, interpolated between samples; ``nan`` when
    the test never alarms then, and ``nan`` when it was already in alarm at ``after``
    (see :func:`detections`, which also says which, and counts the false alarms).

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
    return {sid: d.time for sid, d in detections(result, detector, start=after).items()}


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
        raise InvalidOptionError("peak_deviation needs two runs on the same time grid")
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
    #: Runs whose test was already in alarm at the attack start (delay ``nan``).
    in_alarm_at_start: int = 0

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
            raise InvalidOptionError("the normalized test needs the attack (for gamma)")
        return NormalizedThreshold(slices, residual_dc_gain(sim, attack), threshold)
    if noise_residual is None:
        raise InvalidOptionError(f"the {test} test needs a noise-only residual series")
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
    raise InvalidOptionError(f"test {test!r}: use normalized, chi2 or cusum")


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
       (detection time at the attacked subsystem minus the attack start, see
       :func:`detections`; ``nan`` when there is no alarm, and ``nan`` when the test
       was already in alarm at the attack start, counted in ``in_alarm_at_start``).

    Returns
    -------
    DelayAtFalseAlarmRate

    Raises
    ------
    InvalidOptionError
        ``target_per_hour``, ``t_end``, ``calibration_seconds`` not finite and > 0,
        ``runs < 1``, or an attack starting at or after ``t_end``.
    """
    for name, v in (("target_per_hour", target_per_hour), ("t_end", t_end),
                    ("calibration_seconds", calibration_seconds)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InvalidOptionError(f"{name} == {v!r}, must be a finite number > 0")
    if runs < 1:
        raise InvalidOptionError(f"runs == {runs}, must be >= 1")
    if not attack.start < t_end:
        raise InvalidOptionError(f"attack {attack.label}: start {attack.start:g} is not "
                                 f"before t_end == {t_end:g}")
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
    in_alarm = 0
    for _ in range(runs):
        res = sim.run(t_end, attacks=[attack], noise=noise, seed=int(rng.integers(1 << 62)),
                      reference=reference)
        d = detections(res, det, start=attack.start,
                       onset=attack_onset(sim, res, attack))[attack.subsystem]
        in_alarm += d.in_alarm_at_start
        delays.append(d.time - attack.start)
    return DelayAtFalseAlarmRate(sim.design, test, det.threshold, target_per_hour, achieved,
                                 delays, in_alarm)
