"""Tests for :mod:`retro_lmi.detect`: crossings, the three local tests, thresholds for a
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

from retro_lmi.attacks import Attack
from retro_lmi.detect import (
    Cusum,
    NormalizedThreshold,
    WindowChi2,
    calibrate_threshold,
    delay_at_false_alarm_rate,
    detection_times,
    false_alarms_per_hour,
    first_crossing,
    make_detector,
    noise_only_residuals,
    peak_deviation,
    residual_dc_gain,
    residual_slices,
)
from retro_lmi.generators import radial_feeder
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.simulate import Simulator, disconnect, reconnect, simulate
from retro_lmi.system import Network, Subsystem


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
    with pytest.raises(ValueError, match=r"window == 0, must be >= 1"):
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
        with pytest.raises(ValueError, match=r"target_per_hour == .*, must be > 0"):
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
    with pytest.raises(ValueError, match=r"needs two runs on the same time grid"):
        peak_deviation(attacked, short, ["s2"])


def test_noise_only_residuals_shape_and_warmup() -> None:
    _, sim = _feeder_sim()
    out = noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=3, seed=1, warmup=0.5)
    assert out.shape == (3, 51, 3)
    assert np.std(out) == pytest.approx(0.01, rel=0.3)
    again = noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=3, seed=1, warmup=0.5)
    assert_allclose(out, again, rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"runs == 0, must be >= 1"):
        noise_only_residuals(sim, 1.0, {"y": 0.01}, runs=0)


def test_make_detector_errors() -> None:
    _, sim = _feeder_sim()
    with pytest.raises(ValueError, match=r"the normalized test needs the attack"):
        make_detector("normalized", sim)
    with pytest.raises(ValueError, match=r"the chi2 test needs a noise-only residual"):
        make_detector("chi2", sim)
    with pytest.raises(ValueError, match=r"test 'glr': use normalized, chi2 or cusum"):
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
    assert out.achieved_per_hour <= 60.0
    assert len(out.delays) == 3
    assert all(math.isfinite(d) and 0.0 <= d < 3.0 for d in out.delays)
    assert out.detected_fraction == 1.0
    assert_allclose(out.median_delay, float(np.median(out.delays)), rtol=1e-12, atol=0)
    if test == "normalized":
        # recount on the calibration runs (75 noise-only runs of 4 s) by hand
        cal = noise_only_residuals(sim, 4.0, noise, runs=75, seed=2)
        g1 = float(np.linalg.norm(residual_dc_gain(sim, att)["s1"]))
        stat = np.abs(cal[..., 0:1]) / g1
        hours = 75 * cal.shape[1] * sim.dt / 3600
        rate = _pooled_count(stat, out.threshold) / hours
        assert_allclose(out.achieved_per_hour, rate, rtol=1e-12, atol=0)
        assert rate <= 60.0
