"""What each local test did in a run relative to an attack start: detection time,
alarm state at the start, false alarms (see :mod:`retro_lmi.timedomain.detect` for the semantics);
and the peak deviation of the healthy outputs."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...exceptions import InvalidOptionError
from ..attacks import TIME_TOL, Attack
from ..simulate import SimulationResult, Simulator, check_arm_after
from .crossings import _false_alarms, first_crossing
from .detectors import Detector
from .gain import _attack_input, residual_slices

__all__ = ["ALREADY_IN_ALARM", "DETECTED", "NO_ALARM", "LocalDetection", "attack_onset",
           "detection_times", "detections", "peak_deviation"]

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
        threshold at the last sample before the start (the statistic is sampled at the
        grid points, and the attack start is one of them). Its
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


def attack_onset(sim: Simulator, result: SimulationResult, attack: Attack) -> dict[str, float]:
    """Time of the first sample of each residual that can depend on the attack.

    The attack start ``t_a`` is a grid point and the states are continuous (the
    simulator integrates every attack waveform exactly over the step, ramps and sines
    included), so the residual sample at ``t_a`` sees the attack only through a direct
    feedthrough (a measurement attack, ``D`` or ``E`` terms): then the onset is
    ``t_a``; otherwise it is the next sample (the attack moves the state only after
    ``t_a``). The feedthrough is that of the topology connected at ``t_a`` in
    ``result``, times the attack's value at ``t_a`` (a ramp or a sine starts from 0:
    its onset is the next sample even on a measurement channel).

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
    >>> from retro_lmi.timedomain.attacks import parse_attack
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
               false_alarms_before: float | None = None,
               arm_after: float = 0.0) -> dict[str, LocalDetection]:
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

    **Arming** (``arm_after``, default 0): the detector is off on ``[0, arm_after)``;
    samples before ``arm_after`` raise no alarm and count as nothing (neither false
    alarm nor detection), as if the statistic were below the threshold there. A
    statistic above the threshold at the first armed sample is an alarm at that
    sample (a false alarm before ``t_i``, the detection time at or after it). A test
    not armed at ``t_i`` is never "already in alarm at the attack start". With
    ``arm_after = 0`` nothing changes.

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
    arm_after : float
        Arming time (s, >= 0): alarms before it are not counted.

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
    >>> from retro_lmi.timedomain.detect import NormalizedThreshold
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> from retro_lmi.timedomain.simulate import simulate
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
    return detections_of(result.t, result.residual, detector, start=start, onset=onset,
                         false_alarms_before=false_alarms_before, arm_after=arm_after,
                         sampled=getattr(result, "sample_period", None) is not None)


def detections_of(t_all: NDArray[np.float64], residual: NDArray[np.float64],
                   detector: Detector, *, start: float,
                   onset: Mapping[str, float] | None = None,
                   false_alarms_before: float | None = None,
                   arm_after: float = 0.0, sampled: bool = False
                   ) -> dict[str, LocalDetection]:
    """:func:`detections` of a residual series ``(K, l)`` on the times ``t_all`` (the
    same semantics and parameters; for runs kept as arrays, not as results;
    ``sampled``: a discrete-time run, detection times at samples)."""
    arm = check_arm_after(arm_after)
    dt = float(np.median(np.diff(t_all))) if t_all.size > 1 else 1.0
    stat = detector.statistic(residual, dt)
    armed = t_all >= arm - TIME_TOL if arm > 0 else np.ones(t_all.size, dtype=bool)
    t = t_all[armed]
    thr = float(detector.threshold)
    out = {}
    for k, sid in enumerate(detector.slices):
        t_i = start if onset is None else float(onset.get(sid, start))
        before = t_i if false_alarms_before is None else false_alarms_before
        out[sid] = _local_detection(t, stat[armed, k], thr, t_i, before, sampled)
    return out


def _local_detection(t: NDArray[np.float64], s: NDArray[np.float64], thr: float,
                     t_i: float, before: float, sampled: bool = False) -> LocalDetection:
    """One test's :class:`LocalDetection` from its armed statistic ``s`` on ``t``, the
    onset ``t_i`` and the end of the false-alarm count ``before``."""
    count, first = _false_alarms(t, s, thr, before)
    pre = np.flatnonzero(t < t_i)
    in_alarm = bool(pre.size and s[pre[-1]] > thr)
    time = math.nan if in_alarm else first_crossing(t, s, thr, t_i, sampled=sampled)
    return LocalDetection(time, in_alarm, count, first)


def detection_times(result: SimulationResult, detector: Detector, *,
                    after: float = 0.0) -> dict[str, float]:
    """Detection time of each local test for an attack starting at ``after``.

    The first alarm at or after ``after``, interpolated between samples; ``nan`` when
    the test never alarms then, and ``nan`` when it was already in alarm at ``after``
    (see :func:`detections`, which also says which, and counts the false alarms).

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.timedomain.detect import NormalizedThreshold
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> from retro_lmi.timedomain.simulate import simulate
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    >>> a = parse_attack("a:r[0]:step:1@1")
    >>> res = simulate(net, None, 5.0, design="zero", attacks=[a], dt=0.001)
    >>> det = NormalizedThreshold(residual_slices(net), {"a": [1.0]}, threshold=0.5)
    >>> round(detection_times(res, det)["a"] - 1.0, 3)  # 1 - exp(-t) = 0.5
    0.693
    """
    return {sid: d.time for sid, d in detections(result, detector, start=after).items()}


def peak_deviation(result: SimulationResult, nominal: SimulationResult,
                   healthy: Sequence[str]) -> dict[str, float]:
    """Largest ``|y_i - y_i^nominal|`` over time of each healthy subsystem.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.simulate import simulate
    >>> net = radial_feeder(2)
    >>> a = simulate(net, None, 1.0, design="zero")
    >>> peak_deviation(a, a, ["s1"])
    {'s1': 0.0}
    """
    if result.t.shape != nominal.t.shape or not np.allclose(result.t, nominal.t):
        raise InvalidOptionError("peak_deviation needs two runs on the same time grid")
    return {sid: float(np.max(np.abs(result.output_of(sid) - nominal.output_of(sid))))
            for sid in healthy}
