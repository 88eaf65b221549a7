"""Tests for :mod:`retro_lmi.timedomain.detect`: crossings, the three local tests, thresholds for a
false-alarm rate, closed-loop disconnection and the detection metrics.

References: hand-made series, closed forms of a first-order residual, plain Python
loops for rolling sums, CUSUM recursions and up-crossing counts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from retro_lmi.exceptions import BadInputError, InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack, parse_attack
from retro_lmi.timedomain.detect import (
    ALREADY_IN_ALARM,
    DETECTED,
    NO_ALARM,
    Cusum,
    NormalizedThreshold,
    WindowChi2,
    attack_onset,
    calibrate_threshold,
    delay_at_false_alarm_rate,
    detection_times,
    detections,
    false_alarms_per_hour,
    first_crossing,
    make_detector,
    noise_only_residuals,
    peak_deviation,
    residual_dc_gain,
    residual_slices,
)
from retro_lmi.timedomain.simulate import Simulator, disconnect, reconnect, simulate


def _upcrossings_loop(series: np.ndarray, thr: float) -> int:
    """Up-crossings of ``thr`` in a 1-D series; starting above counts as one."""
    count, above_before = 0, False
    for v in series:
        above = bool(v > thr)
        if above and not above_before:
            count += 1
        above_before = above
    return count


def _pooled_count(stat: np.ndarray, thr: float) -> int:
    s = stat if stat.ndim == 3 else stat[None]
    return sum(_upcrossings_loop(s[r, :, j], thr) for r in range(s.shape[0])
               for j in range(s.shape[2]))


# ------------------------------------------------------------------ first_crossing
@pytest.mark.parametrize("thr", [0.6, 1.0, 1.37, 2.0, 2.49])
def test_first_crossing_interpolates_a_linear_series(thr: float) -> None:
    t = np.linspace(0.0, 10.0, 41)
    s = 0.5 + 0.2 * t                  # crosses thr at (thr - 0.5) / 0.2
    assert_allclose(first_crossing(t, s, thr), (thr - 0.5) / 0.2, rtol=1e-12, atol=1e-12)


def test_first_crossing_nonuniform_grid_and_equality() -> None:
    t = np.array([0.0, 0.1, 0.5, 2.0, 2.25])
    s = 4.0 * t                        # linear in t: exact interpolation on any grid
    assert_allclose(first_crossing(t, s, 3.0), 0.75, rtol=1e-12, atol=1e-12)
    # s equal to the threshold at a sample is not "exceeding": the crossing is there
    assert_allclose(first_crossing(t, s, 2.0), 0.5, rtol=1e-12, atol=1e-12)


def test_first_crossing_after_never_and_at_start() -> None:
    t = np.arange(6.0)
    s = np.array([0.0, 2.0, 0.0, 0.0, 3.0, 3.0])
    assert_allclose(first_crossing(t, s, 1.0), 0.5, rtol=1e-12, atol=1e-12)
    assert_allclose(first_crossing(t, s, 1.0, after=1.5), 3.0 + 1.0 / 3.0, rtol=1e-12,
                    atol=1e-12)
    # above the threshold already at `after`: the answer is `after`
    assert first_crossing(t, s, 1.0, after=4.0) == 4.0
    assert first_crossing(t, s, 1.0, after=1.0) == 1.0
    assert math.isnan(first_crossing(t, s, 5.0))
    assert math.isnan(first_crossing(t, s, 1.0, after=6.0))
    assert first_crossing(t, s + 10.0, 1.0) == 0.0


# ------------------------------------------------------------ detection semantics
def _series(t: list[float], s: list[float]) -> tuple[object, NormalizedThreshold]:
    """A hand-made one-subsystem 'run' whose normalised statistic is ``s``."""
    from types import SimpleNamespace

    res = SimpleNamespace(t=np.asarray(t, dtype=float),
                          residual=np.asarray(s, dtype=float)[:, None])
    return res, NormalizedThreshold({"a": slice(0, 1)}, {"a": [1.0]}, threshold=1.0)


def test_detections_alarm_after_quiet_start_is_a_detection() -> None:
    res, det = _series([0, 1, 2, 3, 4, 5, 6], [0.0, 2.0, 0.0, 0.0, 0.5, 3.0, 3.0])
    d = detections(res, det, start=4.0)["a"]          # type: ignore[arg-type]
    # one false alarm before the start (up at 0.5 by interpolation), quiet at t = 3
    assert (d.false_alarms, d.in_alarm_at_start, d.note) == (1, False, DETECTED)
    assert_allclose(d.first_false_alarm, 0.5, rtol=0, atol=1e-15)
    assert_allclose(d.time, 4.0 + 0.5 / 2.5, rtol=0, atol=1e-15)


def test_detections_in_alarm_at_start_has_no_detection_time() -> None:
    # the old answer was first_crossing(..., after=4) = 4.0: "detection delay 0 s"
    res, det = _series([0, 1, 2, 3, 4, 5, 6], [0.0, 2.0, 0.0, 2.0, 2.0, 3.0, 0.0])
    d = detections(res, det, start=4.0)["a"]          # type: ignore[arg-type]
    assert d.in_alarm_at_start and d.note == ALREADY_IN_ALARM
    assert math.isnan(d.time)
    assert d.false_alarms == 2 and d.first_false_alarm == 0.5
    assert math.isnan(detection_times(res, det, after=4.0)["a"])  # type: ignore[arg-type]
    # in alarm at the start, quiet, then an alarm again: still no detection time
    res, det = _series([0, 1, 2, 3, 4, 5, 6], [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 3.0])
    d = detections(res, det, start=4.0)["a"]          # type: ignore[arg-type]
    assert d.in_alarm_at_start and math.isnan(d.time) and d.false_alarms == 1


def test_detections_onset_after_start_moves_the_start_sample_before_the_attack() -> None:
    # an up-crossing at the start sample that the attack cannot have caused (its onset
    # is the next sample) is a false alarm, and the test is in alarm at the attack start
    res, det = _series([0, 1, 2, 3, 4], [0.0, 0.0, 2.0, 3.0, 3.0])
    plain = detections(res, det, start=2.0)["a"]      # type: ignore[arg-type]
    assert plain.note == DETECTED and plain.false_alarms == 0 and plain.time == 2.0
    d = detections(res, det, start=2.0, onset={"a": 3.0})["a"]  # type: ignore[arg-type]
    assert d.in_alarm_at_start and math.isnan(d.time)
    assert d.false_alarms == 1
    assert_allclose(d.first_false_alarm, 1.5, rtol=0, atol=1e-15)
    # never an alarm
    res, det = _series([0, 1, 2], [0.0, 0.5, 0.9])
    d = detections(res, det, start=1.0)["a"]          # type: ignore[arg-type]
    assert d.note == NO_ALARM and math.isnan(d.time) and d.false_alarms == 0
    assert math.isnan(d.first_false_alarm)


def _scalar(a: float = 1.0, b: float = 2.0, c: float = 0.7) -> Network:
    return Network([Subsystem("s", [[-a]], [[0.0]], [[0.0]], [[c]], B=[[b]])])


@pytest.mark.parametrize("x0", [3.0, 6.0])
def test_detection_with_initial_error_closed_form(x0: float) -> None:
    """Zero observer, ``x_hat(0) = 0``: ``eps(t) = c x(t)``, with
    ``x(t) = x0 e^{-a t} + (b/a)(1 - e^{-a (t - t_a)})`` after a unit step at ``t_a``.
    The normalised statistic ``eps / gamma`` (``gamma = c b / a``) starts at
    ``x0 a / b`` above the threshold: a false alarm at 0. It drops below ``thr`` at
    ``ln(x0 a / (b thr)) / a``: before ``t_a`` (x0 = 3) the attack is detected at the
    root of ``(a x0 / b) e^{-a t} + 1 - e^{-a (t - t_a)} = thr``; after ``t_a``
    (x0 = 6) the test is already in alarm at the attack start."""
    from scipy.optimize import brentq

    a, b, c, t_a, thr, dt = 1.0, 2.0, 0.7, 2.0, 0.8, 1e-3
    net = _scalar(a, b, c)
    sim = Simulator(net, design="zero", dt=dt)
    att = Attack("s", "r", 0, "step", 1.0, start=t_a)
    res = sim.run(6.0, attacks=[att], x0=[x0])
    det = NormalizedThreshold(residual_slices(net), {"s": [c * b / a]}, threshold=thr)
    d = detections(res, det, start=t_a, onset=attack_onset(sim, res, att))["s"]
    t_quiet = math.log(x0 * a / (b * thr)) / a
    assert d.false_alarms == 1 and d.first_false_alarm == 0.0
    if t_quiet < t_a:
        def stat(t: float) -> float:
            return (a * x0 / b) * math.exp(-a * t) + 1 - math.exp(-a * (t - t_a)) - thr

        want = brentq(stat, t_a, 6.0, xtol=1e-14)
        assert d.note == DETECTED and not d.in_alarm_at_start
        assert abs(d.time - want) < dt ** 2 * 10      # linear interpolation error
    else:
        assert d.note == ALREADY_IN_ALARM and math.isnan(d.time)


def test_attack_onset_through_the_state_or_straight_into_the_residual() -> None:
    net = _scalar()
    sim = Simulator(net, design="zero", dt=0.1)
    for text, want in (("s:r[0]:step:1@1", 1.1), ("s:x[0]:step:1@1", 1.1),
                       ("s:y[0]:step:1@1", 1.0), ("s:y[0]:ramp:1@1", 1.1),
                       ("s:y[0]:pulse:1,0.5@0.95", 0.95), ("s:r[0]:step:1@0", 0.1)):
        att = parse_attack(text)
        res = sim.run(2.0, attacks=[att])
        onset = attack_onset(sim, res, att)
        assert onset == {"s": pytest.approx(want, abs=1e-12)}, text
        # the residual before the onset does not see the attack at all
        assert np.all(res.residual[res.t < onset["s"] - 1e-12] == 0.0), text
        assert res.residual[np.searchsorted(res.t, onset["s"] - 1e-12), 0] != 0.0, text


def test_noisy_run_in_alarm_before_the_attack_against_direct_count() -> None:
    """Noise and a low threshold: the detector alarms before the attack. The false
    alarms, the alarm state at the start and the detection time are recounted here
    from the statistic ``|eps| / gamma`` with plain loops."""
    net = _scalar(a=2.0, b=2.0, c=1.0)
    sim = Simulator(net, design="zero", dt=0.01)
    att = Attack("s", "r", 0, "step", 1.0, start=1.0)
    gamma = residual_dc_gain(sim, att)
    thr = 0.03
    det = NormalizedThreshold(residual_slices(net), gamma, threshold=thr)
    seen_in_alarm = seen_quiet = 0
    for seed in range(12):
        res = sim.run(3.0, attacks=[att], noise={"y": 0.03}, seed=seed)
        onset = attack_onset(sim, res, att)["s"]
        assert onset == pytest.approx(1.01, abs=1e-12)     # r attack: the next sample
        s = np.abs(res.residual[:, 0]) / float(np.linalg.norm(gamma["s"]))
        t = res.t
        count, first, above = 0, math.nan, False
        for k in range(t.size):
            if t[k] >= onset:
                break
            if s[k] > thr and not above:
                count += 1
                if count == 1:
                    first = t[k] if k == 0 else t[k - 1] + (thr - s[k - 1]) / (
                        s[k] - s[k - 1]) * (t[k] - t[k - 1])
            above = bool(s[k] > thr)
        d = detections(res, det, start=1.0, onset={"s": onset})["s"]
        assert d.false_alarms == count > 0, seed
        assert_allclose(d.first_false_alarm, first, rtol=0, atol=1e-12)
        assert d.in_alarm_at_start == above, seed
        if above:
            seen_in_alarm += 1
            assert math.isnan(d.time) and d.note == ALREADY_IN_ALARM
        else:
            seen_quiet += 1
            k = int(np.nonzero((s > thr) & (t >= onset))[0][0])
            want = t[k] if t[k - 1] < onset else t[k - 1] + (thr - s[k - 1]) / (
                s[k] - s[k - 1]) * (t[k] - t[k - 1])
            assert_allclose(d.time, want, rtol=0, atol=1e-12)
            assert d.time >= onset > 1.0          # never "delay 0" for an r attack
    assert seen_in_alarm and seen_quiet           # both cases were exercised


def test_healthy_subsystem_in_alarm_is_not_detected_at_the_attack_start() -> None:
    # two decoupled scalar subsystems with noise: b's test alarms on noise only; its
    # detection time is never the attack start (the old answer when in alarm)
    net = Network([Subsystem(s, [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])
                   for s in ("a", "b")])
    sim = Simulator(net, design="zero", dt=0.01)
    att = Attack("a", "r", 0, "step", 1.0, start=1.0)
    det = NormalizedThreshold(residual_slices(net), {"a": [1.0], "b": [1.0]},
                              threshold=0.02)
    found = 0
    for seed in range(6):
        res = sim.run(2.0, attacks=[att], noise={"y": 0.02}, seed=seed)
        d = detections(res, det, start=1.0, onset=attack_onset(sim, res, att))["b"]
        assert d.time != 1.0
        stat_b = np.abs(res.residual[:, 1]) / 1.0
        assert d.in_alarm_at_start == bool(stat_b[res.t < 1.01][-1] > 0.02)
        found += d.in_alarm_at_start
    assert found


def test_dc_gain_of_a_defective_cascade_is_not_refused() -> None:
    """A one-way cascade of four identical order-2 subsystems whose A has the
    defective eigenvalue -0.002: the whole joint matrix's computed eigenvalues reach
    about +0.008 (the old check refused), its strongly connected blocks are each A.
    The DC gain of s0 (no incoming coupling) is ``-C A^{-1} B``."""
    T = np.array([[1.0, 0.5], [0.3, 1.0]])
    A = T @ np.array([[-0.002, 1.0], [0.0, -0.002]]) @ np.linalg.inv(T)
    subs = [Subsystem(f"s{k}", A, [[0.2], [1.0]], [[1.0, 0.3]], [[1.0, 0.0]],
                      B=[[0.0], [1.0]]) for k in range(4)]
    net = Network(subs, {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(3)})
    sim = Simulator(net, design="zero")
    F = sim._topology(frozenset(net.ids)).F
    assert np.max(np.linalg.eigvals(F).real) > 0      # what the old check looked at
    gamma = residual_dc_gain(sim, Attack("s0", "r", 0, "step"))
    want = -(np.array([[1.0, 0.0]]) @ np.linalg.solve(A, np.array([[0.0], [1.0]])))
    assert_allclose(gamma["s0"], want[0], rtol=1e-6, atol=0)
    # a plainly unstable subsystem is still refused, with the retro_lmi class
    bad = Network([Subsystem("u", [[0.5]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    with pytest.raises(BadInputError, match=r"is not stable on this topology"):
        residual_dc_gain(Simulator(bad, design="zero"), Attack("u", "r", 0, "step"))


# ------------------------------------------------------ normalized test, closed form
def _first_order(a: float, b: float, c: float) -> Network:
    return Network([Subsystem("s", [[-a]], [[0.0]], [[0.0]], [[c]], B=[[b]])])


@pytest.mark.parametrize("a", [1.0, 3.0])
@pytest.mark.parametrize("thr", [0.5, 0.9, 0.95, 0.99])
def test_detection_time_normalized_closed_form(a: float, thr: float) -> None:
    b, c, t_a, amp = 2.0, 0.7, 0.5, 1.0
    net = _first_order(a, b, c)
    att = Attack("s", "r", 0, "step", amp, start=t_a)
    sim = Simulator(net, design="zero", dt=1e-3)
    gamma = residual_dc_gain(sim, att)
    assert_allclose(gamma["s"], [c * b / a], rtol=1e-12, atol=0)
    res = sim.run(t_a + math.log(1 / (1 - thr)) / a + 0.5, attacks=[att])
    # eps(t) = gamma (1 - exp(-a (t - t_a)))
    det = NormalizedThreshold(residual_slices(net), gamma, threshold=thr)
    want = t_a + math.log(1.0 / (1.0 - thr)) / a
    got = detection_times(res, det)["s"]
    assert abs(got - want) < 1e-3
    # a twice larger attack normalised by its amplitude (scale) crosses at the same time
    res2 = sim.run(res.t[-1], attacks=[Attack("s", "r", 0, "step", 2.0, start=t_a)])
    det2 = NormalizedThreshold(residual_slices(net), gamma, threshold=thr, scale=0.5)
    assert abs(detection_times(res2, det2)["s"] - want) < 1e-3


def test_normalized_statistic_and_online_agree_and_zero_gamma_is_blind() -> None:
    slices = {"a": slice(0, 2), "b": slice(2, 3)}
    det = NormalizedThreshold(slices, {"a": [3.0, 4.0], "b": [0.0]}, threshold=0.8, scale=2.0)
    g = np.random.default_rng(1)
    eps = g.standard_normal((50, 3))
    stat = det.statistic(eps, 0.01)
    assert_allclose(stat[:, 0], 2.0 * np.hypot(eps[:, 0], eps[:, 1]) / 5.0, rtol=1e-12,
                    atol=0)
    assert np.all(stat[:, 1] == 0.0)
    step = det.online(0.01)
    for k in range(50):
        assert step(0.01 * k, eps[k]) == (["a"] if stat[k, 0] > 0.8 else [])


# --------------------------------------------------------------- chi2 and CUSUM
def _chi2_reference(eps: np.ndarray, cov: dict, slices: dict, window: int) -> np.ndarray:
    K = eps.shape[0]
    out = np.zeros((K, len(slices)))
    for j, (sid, sl) in enumerate(slices.items()):
        e = eps[:, sl]
        S = np.atleast_2d(np.asarray(cov[sid], dtype=float))
        if S.shape == (1, 1) and e.shape[1] > 1:
            S = S[0, 0] * np.eye(e.shape[1])
        q = [float(e[k] @ np.linalg.solve(S, e[k])) for k in range(K)]
        for k in range(K):
            out[k, j] = sum(q[max(0, k - window + 1):k + 1])
    return out


@pytest.mark.parametrize("window", [1, 5, 20])
def test_window_chi2_equals_rolling_sum(window: int) -> None:
    g = np.random.default_rng(2)
    slices = {"a": slice(0, 2), "b": slice(2, 3), "c": slice(3, 5)}
    cov = {"a": [[2.0, 0.3], [0.3, 0.5]], "b": 0.25, "c": 0.5}
    eps = g.standard_normal((60, 5))
    det = WindowChi2(slices, cov, window=window, threshold=6.0)
    want = _chi2_reference(eps, cov, slices, window)
    assert_allclose(det.statistic(eps, 0.01), want, rtol=1e-10, atol=1e-12)
    # several runs at once: each run on its own
    runs = g.standard_normal((3, 40, 5))
    got = det.statistic(runs, 0.01)
    for r in range(3):
        assert_allclose(got[r], _chi2_reference(runs[r], cov, slices, window), rtol=1e-10,
                        atol=1e-12)
    step = det.online(0.01)
    for k in range(60):
        fired = step(0.01 * k, eps[k])
        assert fired == [sid for j, sid in enumerate(slices) if want[k, j] > 6.0]


def test_window_chi2_rejects_empty_window() -> None:
    with pytest.raises(InvalidOptionError, match=r"window == 0, must be >= 1"):
        WindowChi2({"a": slice(0, 1)}, {"a": 1.0}, window=0)


def test_cusum_equals_recursion() -> None:
    g = np.random.default_rng(3)
    slices = {"a": slice(0, 2), "b": slice(2, 3)}
    sigma = {"a": 0.5, "b": 2.0}
    eps = g.standard_normal((80, 3))
    eps[40:, 2] += 6.0                          # a shift on b
    det = Cusum(slices, sigma, drift=1.2, threshold=8.0)
    want = np.zeros((80, 2))
    for j, (sid, sl) in enumerate(slices.items()):
        gk = 0.0
        for k in range(80):
            gk = max(0.0, gk + math.sqrt(float(np.sum(eps[k, sl] ** 2))) / sigma[sid] - 1.2)
            want[k, j] = gk
    assert_allclose(det.statistic(eps, 0.01), want, rtol=1e-12, atol=1e-12)
    runs = np.stack([eps, eps[::-1]])
    got = det.statistic(runs, 0.01)
    assert_allclose(got[0], want, rtol=1e-12, atol=1e-12)
    assert_allclose(got[1], det.statistic(eps[::-1], 0.01), rtol=1e-12, atol=1e-12)
    step = det.online(0.01)
    for k in range(80):
        assert step(0.01 * k, eps[k]) == [sid for j, sid in enumerate(slices)
                                          if want[k, j] > 8.0]


# ---------------------------------------------- thresholds for a false-alarm rate
def test_false_alarms_per_hour_counts_upcrossings() -> None:
    g = np.random.default_rng(4)
    stat = np.abs(g.standard_normal((3, 2000, 2)))
    dt = 0.05
    hours = 3 * 2000 * dt / 3600
    for thr in (0.5, 1.5, 2.5, 3.5):
        want = _pooled_count(stat, thr) / (hours * 2)
        assert_allclose(false_alarms_per_hour(stat, dt, thr), want, rtol=1e-12, atol=0)
    # a 2-D (K, N) series is one run
    assert_allclose(false_alarms_per_hour(stat[0], dt, 1.0),
                    _pooled_count(stat[0], 1.0) / (2000 * dt / 3600 * 2), rtol=1e-12, atol=0)
    # starting above the threshold is a false alarm
    assert false_alarms_per_hour(np.full((1, 10, 1), 5.0), 360.0, 1.0) == 1.0


@pytest.mark.parametrize("target", [2.0, 10.0, 50.0])
def test_calibrate_threshold_is_smallest_meeting_the_target(target: float) -> None:
    g = np.random.default_rng(5)
    dt = 0.1
    stat = np.abs(g.standard_normal((2, 18000, 2)))   # two runs of half an hour, N = 2
    thr = calibrate_threshold(stat, dt, target)
    allowed = target * (2 * 18000 * dt / 3600) * 2
    assert _pooled_count(stat, thr) <= allowed
    assert false_alarms_per_hour(stat, dt, thr) <= target
    # the next smaller value in the data already gives too many up-crossings
    values = np.unique(stat)
    lower = values[np.searchsorted(values, thr) - 1]
    assert lower < thr
    assert _pooled_count(stat, float(lower)) > allowed


def test_calibrate_threshold_rejects_bad_target() -> None:
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(InvalidOptionError, match=r"target_per_hour == .*, must be > 0"):
            calibrate_threshold(np.ones((10, 1)), 0.1, bad)


# -------------------------------------------------------------------- closed loop
def _feeder_sim() -> tuple[Network, Simulator]:
    net = radial_feeder(3)
    return net, Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.01)


@pytest.mark.parametrize("restore", [None, 0.5])
def test_closed_loop_disconnects_the_alarmed_subsystem(restore: float | None,
                                                      tmp_path: Path) -> None:
    net, sim = _feeder_sim()
    att = Attack("s2", "r", 0, "step", 1.0, start=1.0)
    gamma = residual_dc_gain(sim, att)
    # only s2's test is armed (gamma 0: statistic 0 for the others)
    gam = {sid: (gamma[sid] if sid == "s2" else np.zeros(1)) for sid in net.ids}
    det = NormalizedThreshold(residual_slices(net), gam, threshold=0.9)
    open_loop = sim.run(6.0, attacks=[att])
    stat = det.statistic(open_loop.residual, sim.dt)[:, 1]
    k = int(np.nonzero(stat > 0.9)[0][0])            # first sample with an alarm
    t_alarm = float(open_loop.t[k])
    assert 1.0 < t_alarm < 5.0
    res = sim.run(6.0, attacks=[att], on_step=det.online(sim.dt), restore_after=restore)
    assert res.alarms == {"s2": t_alarm}
    want_topo = [(0.0, ("s1", "s2", "s3")), (t_alarm, ("s1", "s3"))]
    events = [disconnect(["s2"], t_alarm)]
    if restore is not None:
        want_topo.append((t_alarm + restore, ("s1", "s2", "s3")))
        events.append(reconnect(["s2"], t_alarm + restore))
    assert [c for _, c in res.topology] == [c for _, c in want_topo]
    assert_allclose([t for t, _ in res.topology], [t for t, _ in want_topo], rtol=0,
                    atol=1e-9)
    # identical to an open-loop run with the same events
    ref = sim.run(6.0, attacks=[att], events=events)
    assert_allclose(res.t, ref.t, rtol=0, atol=1e-12)
    for key in ("x", "x_hat", "residual", "y"):
        assert_allclose(getattr(res, key), getattr(ref, key), rtol=1e-12, atol=1e-12)
    # before the alarm, closed and open loop coincide
    before = res.t <= t_alarm
    assert_allclose(res.residual[before], open_loop.residual[before], rtol=1e-12, atol=1e-12)
    if restore is None:
        assert not np.allclose(res.x[-1], open_loop.x[-1])
    # the alarms are exported
    res.to_npz(tmp_path / "cl.npz")
    with np.load(tmp_path / "cl.npz") as data:
        assert data["alarm_ids"].tolist() == ["s2"]
        assert data["alarm_times"].tolist() == [t_alarm]


def test_closed_loop_without_alarm_changes_nothing() -> None:
    net, sim = _feeder_sim()
    att = Attack("s2", "r", 0, "step", 0.1, start=1.0)
    det = NormalizedThreshold(residual_slices(net), residual_dc_gain(sim, att), 0.95,
                              scale=1.0)
    res = sim.run(3.0, attacks=[att], on_step=det.online(sim.dt))
    assert res.alarms == {} and len(res.topology) == 1
    assert_allclose(res.x, sim.run(3.0, attacks=[att]).x, rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------ metrics
def test_peak_deviation_is_max_abs_difference() -> None:
    net = radial_feeder(3)
    nominal = simulate(net, None, 4.0, design="zero", reference=[0.2, 0.0, -0.1])
    attacked = simulate(net, None, 4.0, design="zero", reference=[0.2, 0.0, -0.1],
                        attacks=[Attack("s1", "r", 0, "step", 1.0, start=1.0)])
    got = peak_deviation(attacked, nominal, ["s2", "s3"])
    # one measurement per subsystem: column k is subsystem k
    want = {sid: float(max(abs(a - b) for a, b in zip(attacked.y[:, k], nominal.y[:, k],
                                                      strict=True)))
            for k, sid in enumerate(net.ids) if sid != "s1"}
    assert got.keys() == want.keys()
    for sid in want:
        assert_allclose(got[sid], want[sid], rtol=1e-15, atol=0)
    assert got["s2"] > got["s3"] > 0
    short = simulate(net, None, 2.0, design="zero")
    with pytest.raises(InvalidOptionError, match=r"needs two runs on the same time grid"):
        peak_deviation(attacked, short, ["s2"])


def test_noise_only_residuals_shape_and_warmup() -> None:
    _, sim = _feeder_sim()
    out = noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=3, seed=1, warmup=0.5)
    assert out.shape == (3, 51, 3)
    assert np.std(out) == pytest.approx(0.01, rel=0.3)
    again = noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=3, seed=1, warmup=0.5)
    assert_allclose(out, again, rtol=0, atol=0)
    with pytest.raises(InvalidOptionError, match=r"runs == 0, must be >= 1"):
        noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=0)


def test_make_detector_errors() -> None:
    _, sim = _feeder_sim()
    with pytest.raises(InvalidOptionError, match=r"the normalized test needs the attack"):
        make_detector("normalized", sim)
    with pytest.raises(InvalidOptionError, match=r"the chi2 test needs a noise-only residual"):
        make_detector("chi2", sim)
    with pytest.raises(InvalidOptionError, match=r"test 'glr': use normalized, chi2 or cusum"):
        make_detector("glr", sim, noise_residual=np.zeros((10, 3)))


def test_make_detector_noise_statistics() -> None:
    _, sim = _feeder_sim()
    g = np.random.default_rng(6)
    noise = g.standard_normal((2, 500, 3)) * np.array([0.1, 0.2, 0.3])
    chi2 = make_detector("chi2", sim, noise_residual=noise, threshold=3.0, window=7)
    assert isinstance(chi2, WindowChi2) and chi2.window == 7
    flat = noise.reshape(-1, 3)
    for k, sid in enumerate(("s1", "s2", "s3")):
        c = flat[:, k]
        assert_allclose(np.asarray(chi2.covariance[sid]).item(),
                        np.sum((c - c.mean()) ** 2) / (c.size - 1), rtol=1e-12, atol=0)
    cus = make_detector("cusum", sim, noise_residual=noise, threshold=4.0)
    assert isinstance(cus, Cusum)
    for k, sid in enumerate(("s1", "s2", "s3")):
        assert_allclose(cus.sigma[sid], math.sqrt(np.mean(flat[:, k] ** 2)), rtol=1e-12,
                        atol=0)


@pytest.mark.parametrize("test", ["normalized", "chi2", "cusum"])
def test_delay_at_false_alarm_rate(test: str) -> None:
    net = radial_feeder(2)
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.02)
    att = Attack("s1", "r", 0, "step", 5.0, start=1.0)
    noise = {"y": 0.01}
    out = delay_at_false_alarm_rate(sim, att, test=test, noise=noise, target_per_hour=60.0,
                                    t_end=4.0, calibration_seconds=300.0, runs=3, seed=2)
    assert out.test == test and out.design == "retrofit" and out.target_per_hour == 60.0
    cal = out.calibration
    assert cal is not None and cal.in_sample_per_hour <= 60.0
    assert out.achieved_per_hour == cal.out_of_sample_per_hour
    assert cal.ci95[0] <= cal.out_of_sample_per_hour <= cal.ci95[1]
    assert len(out.delays) == 3
    assert all(math.isfinite(d) and 0.0 <= d < 3.0 for d in out.delays)
    assert out.detected_fraction == 1.0
    assert_allclose(out.median_delay, float(np.median(out.delays)), rtol=1e-12, atol=0)
    if test == "normalized":
        # recount on the calibration and the validation run, each chain a run of its
        # own (the documented seeds), by hand
        g1 = float(np.linalg.norm(residual_dc_gain(sim, att)["s1"]))
        for which, rate in ((0, cal.in_sample_per_hour), (1, cal.out_of_sample_per_hour)):
            chains = _stationary_chains(sim, 300.0, noise, seed=2, which=which)
            stat = np.abs(chains[..., 0:1]) / g1
            hours = chains.shape[0] * chains.shape[1] * sim.dt / 3600
            assert_allclose(rate, _pooled_count(stat, out.threshold) / hours, rtol=1e-9,
                            atol=0)


def _stationary_chains(sim: Simulator, seconds: float, noise: dict[str, float], *,
                       seed: int, which: int) -> np.ndarray:
    """The calibration (``which=0``) or validation (1) run of the false-alarm
    calibration, as documented (seeds spawned from ``seed``; chains of ``burn + per``
    seconds, each a run with its own seed; the burn-in dropped), run by run."""
    from retro_lmi.timedomain.detect.calibration import (
        BURN_IN_TIME_CONSTANTS,
        MAX_BURN_IN_FRACTION,
        MAX_CHAINS,
        error_decay_rate,
    )

    burn = max(2 * sim.dt, math.ceil(BURN_IN_TIME_CONSTANTS / error_decay_rate(sim)
                                     / sim.dt) * sim.dt)
    chains = max(1, min(MAX_CHAINS, math.floor(MAX_BURN_IN_FRACTION * seconds / burn)))
    state = np.random.SeedSequence(seed).spawn(2)[which].generate_state(1)[0]
    seeds = np.random.default_rng(int(state)).integers(1 << 62, size=chains)
    out = []
    for sd in seeds:
        res = sim.run(burn + seconds / chains, noise=noise, seed=int(sd))
        out.append(res.residual[res.t >= burn - 1e-9])
    return np.stack(out)


def test_delay_at_false_alarm_rate_runs_in_alarm_have_no_delay() -> None:
    """A target rate so high that the calibrated test often alarms before the attack:
    those runs have delay nan (not 0) and are counted in ``in_alarm_at_start``; the
    rest have the delay of a direct recount on the same seeded runs."""
    net = _scalar(a=2.0, b=2.0, c=1.0)
    sim = Simulator(net, design="zero", dt=0.01)
    att = Attack("s", "r", 0, "step", 1.0, start=1.0)
    noise = {"y": 0.05}
    out = delay_at_false_alarm_rate(sim, att, test="normalized", noise=noise,
                                    target_per_hour=80000.0, t_end=2.0,
                                    calibration_seconds=200.0, runs=12, seed=4)
    gamma = float(np.linalg.norm(residual_dc_gain(sim, att)["s"]))
    rng = np.random.default_rng(4 + 1)            # the runs' seeds, as documented
    in_alarm, delays = 0, []
    for _ in range(12):
        res = sim.run(2.0, attacks=[att], noise=noise, seed=int(rng.integers(1 << 62)))
        s = np.abs(res.residual[:, 0]) / gamma
        pre = res.t < 1.01                          # onset of an r attack: next sample
        if s[pre][-1] > out.threshold:
            in_alarm += 1
            delays.append(math.nan)
            continue
        k = int(np.nonzero((s > out.threshold) & ~pre)[0][0])
        t0, t1, s0, s1 = res.t[k - 1], res.t[k], s[k - 1], s[k]
        t_det = t1 if t0 < 1.01 else t0 + (out.threshold - s0) / (s1 - s0) * (t1 - t0)
        delays.append(t_det - 1.0)
    assert out.in_alarm_at_start == in_alarm > 0
    assert_allclose(out.delays, delays, rtol=0, atol=1e-12)
    assert all(math.isnan(d) or d > 0 for d in out.delays)
    assert out.detected_fraction == pytest.approx((12 - in_alarm) / 12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"target_per_hour": -1.0}, r"target_per_hour == -1.0, must be a finite number > 0"),
    ({"t_end": 0.0}, r"t_end == 0.0, must be a finite number > 0"),
    ({"calibration_seconds": math.nan}, r"calibration_seconds == nan"),
    ({"runs": 0}, r"runs == 0, must be >= 1"),
    ({"t_end": 0.5}, r"start 1 is not before t_end == 0.5"),
])
def test_delay_at_false_alarm_rate_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    sim = Simulator(_scalar(), design="zero", dt=0.01)
    args = {"test": "normalized", "noise": {"y": 0.01}, "target_per_hour": 10.0,
            "t_end": 2.0, **kwargs}
    with pytest.raises(InvalidOptionError, match=match):
        delay_at_false_alarm_rate(sim, Attack("s", "r", 0, "step", 1.0, start=1.0), **args)
