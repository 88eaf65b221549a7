"""The false-alarm calibration holds out of sample (issue 22, item 2).

Independent checks:

* the zero design's normalised test on the CIGRE feeder with measurement noise only:
  the residual of subsystem ``i`` is its white measurement noise, so the statistic
  ``|v_i| / gamma_i`` is i.i.d. and the rate of up-crossings of ``c`` has the closed
  form ``(3600 / dt) p (1 - p)``, ``p = 2 Q(c gamma_i / sigma)``;
* the chi-squared and CUSUM tests (windows and sums: no closed form) against a longer,
  independent stationary Monte Carlo;
* the pieces: one seed per chain in ``run_batch`` against ``run``, the burn-in's decay
  rate against the plant's spectrum, the interval's coverage against Poisson draws,
  stationarity of the kept samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

import retro_lmi as rl
from retro_lmi import io as rio
from retro_lmi.generators import radial_feeder
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.detect import (
    delay_at_false_alarm_rate,
    make_detector,
    monte_carlo_runs,
    rate_interval,
    residual_slices,
    stationary_noise_residuals,
)
from retro_lmi.timedomain.detect.calibration import (
    MIN_EXPECTED_ALARMS,
    default_calibration_seconds,
    error_decay_rate,
    poisson_interval,
)
from retro_lmi.timedomain.simulate import Simulator


@pytest.fixture(scope="module")
def cigre_zero() -> tuple[Simulator, object, str]:
    net = rl.cigre_lv_five().network
    sid = net.ids[3]
    return Simulator(net, design="zero", dt=0.05), parse_attack(f"{sid}:r[0]:step:1@1"), sid


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_normalised_rate_against_closed_form(cigre_zero, seed: int) -> None:  # type: ignore[no-untyped-def]
    """At 1 false alarm/h (20 expected in the default calibration), the closed-form
    rate at the calibrated threshold is within 40 % of the target, and the
    out-of-sample interval contains it."""
    sim, att, sid = cigre_zero
    sigma = 50.0
    out = delay_at_false_alarm_rate(sim, att, test="normalized", noise={"y": sigma},
                                    target_per_hour=1.0, t_end=2.0, runs=1, seed=seed)
    cal = out.calibration
    assert cal is not None
    assert cal.expected_alarms == pytest.approx(MIN_EXPECTED_ALARMS, rel=1e-3)
    assert cal.calibration_seconds == pytest.approx(20 * 3600.0, rel=1e-3)
    gamma = float(np.linalg.norm(make_detector("normalized", sim, attack=att).gamma[sid]))
    p = 2.0 * stats.norm.sf(out.threshold * gamma / sigma)
    true_rate = 3600.0 / sim.dt * p * (1.0 - p)
    assert 0.6 <= true_rate <= 1.4, true_rate
    lo, hi = cal.ci95
    assert lo <= true_rate <= hi, (true_rate, cal.ci95)
    assert cal.in_sample_per_hour <= 1.0


@pytest.fixture(scope="module")
def path6_retrofit() -> tuple[Simulator, object, dict[str, float]]:
    net = rio.load_example("path6")
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.05)
    return sim, parse_attack("s4:r[0]:step:1.0@1.0"), {"y": 0.01, "x": 0.01}


@pytest.fixture(scope="module")
def long_run(path6_retrofit):  # type: ignore[no-untyped-def]
    sim, att, noise = path6_retrofit
    own = residual_slices(sim.network)[att.subsystem]
    return stationary_noise_residuals(sim, 20 * 3600.0, noise, seed=424_242, columns=own)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("test", ["chi2", "cusum"])
def test_window_and_cusum_rates_against_a_longer_monte_carlo(path6_retrofit, long_run,  # type: ignore[no-untyped-def]
                                                             test: str, seed: int) -> None:
    """Retrofit design with process and measurement noise (a coloured residual): the
    rate at the calibrated threshold, counted on 20 independent hours (10 times the
    calibration), is within a factor 1.6 of the target, and the out-of-sample count
    agrees with it (conditional binomial test of two Poisson rates, p > 0.01)."""
    sim, att, noise = path6_retrofit
    target = 10.0
    mc = monte_carlo_runs(sim, att, noise=noise, t_end=2.0, target_per_hour=target, runs=1,
                          seed=seed)
    out = delay_at_false_alarm_rate(sim, att, test=test, noise=noise, target_per_hour=target,
                                    t_end=2.0, monte_carlo=mc)
    cal = out.calibration
    assert cal is not None
    det = mc.detector(test, sim)          # the test the calibration built, own columns
    stat = long_run.statistic(det)
    k_long = int(long_run.alarms(stat, out.threshold).sum())
    rate = k_long / (long_run.seconds / 3600.0)
    assert target / 1.6 <= rate <= target * 1.6, rate
    p = stats.binomtest(cal.out_of_sample_alarms, cal.out_of_sample_alarms + k_long,
                        cal.validation_seconds / (cal.validation_seconds
                                                  + long_run.seconds)).pvalue
    assert p > 0.01, (cal.out_of_sample_per_hour, rate)


def test_run_batch_seeds_equal_separate_runs() -> None:
    """One seed per scenario: each batched chain is the run with that seed."""
    net = radial_feeder(3)
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.05)
    noise = {"y": 0.02, "x": 0.01}
    seeds = [3, 99, 12345]
    got = list(sim.run_batch(4.0, [[], [], []], signals="residual", seeds=seeds,
                             noise=noise))
    for r, s in zip(got, seeds, strict=True):
        want = sim.run(4.0, noise=noise, seed=s)
        assert_allclose(r.residual, want.residual, rtol=1e-10, atol=1e-13)
    assert not np.allclose(got[0].residual, got[1].residual)
    with pytest.raises(rl.InvalidOptionError, match="2 seeds for 3 scenarios"):
        list(sim.run_batch(1.0, [[], [], []], seeds=[1, 2]))
    with pytest.raises(rl.InvalidOptionError, match="seed or seeds"):
        list(sim.run_batch(1.0, [[]], seeds=[1], seed=2))


def test_error_decay_rate_of_the_zero_design_is_the_plants() -> None:
    """With ``H = 0`` the estimation error obeys the plant's own dynamics."""
    net = radial_feeder(4)
    sim = Simulator(net, design="zero")
    A = sim._topology(frozenset(net.ids)).F[:sim.n, :sim.n]   # the plant block
    assert_allclose(error_decay_rate(sim), -np.max(np.linalg.eigvals(A).real), rtol=1e-9)
    # the retrofit design's error is faster than the plant (its gains act)
    fast = Simulator(net, retrofit_design(net).gains, design="retrofit")
    assert error_decay_rate(fast) > 0


def test_rate_interval_covers_poisson_means() -> None:
    """The Garwood interval covers the mean of Poisson counts at least 95 % of the
    time (it is conservative); over-dispersed chain counts widen it."""
    rng = np.random.default_rng(5)
    for lam in (2.0, 20.0, 80.0):
        draws = rng.poisson(lam, size=4000)
        ks, n = np.unique(draws, return_counts=True)
        inside = [poisson_interval(int(k))[0] <= lam <= poisson_interval(int(k))[1]
                  for k in ks]
        cover = float(np.sum(n[inside]) / draws.size)
        assert cover >= 0.95 - 3 * math.sqrt(0.05 * 0.95 / 4000), (lam, cover)
    even = rate_interval([2, 2, 2, 2, 2, 2, 2, 2, 2, 2], 10.0)
    clustered = rate_interval([0, 0, 0, 0, 10, 0, 0, 0, 10, 0], 10.0)
    assert clustered[0] < even[0] and clustered[1] > even[1]
    assert even == pytest.approx(tuple(x / 10.0 for x in poisson_interval(20)))


def test_kept_samples_are_stationary() -> None:
    """A slow plant with process noise and no error feedback: the residual's variance
    over the first tenth of the kept samples equals that over the last tenth (the
    burn-in removed the start from the zero error), within sampling error; without
    the burn-in the start is visibly low."""
    net = radial_feeder(2)
    sim = Simulator(net, design="zero", dt=0.05)
    run = stationary_noise_residuals(sim, 2000.0, {"x": 0.1}, seed=7, chains=20)
    kept = run.stationary[..., 0]
    k = kept.shape[1] // 10
    first, last = float(np.var(kept[:, :k])), float(np.var(kept[:, -k:]))
    assert abs(first / last - 1.0) < 0.25, (first, last)
    raw = run.residual[:, :max(2, run.burn_in_samples // 30), 0]
    assert float(np.var(raw)) < 0.5 * last


def test_own_columns_equal_the_full_residual() -> None:
    """Keeping one subsystem's residual columns gives the same samples as the full run,
    and the own test on them the same statistic as that test of the full detector."""
    net = radial_feeder(3)
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.05)
    noise = {"y": 0.02, "x": 0.01}
    own = residual_slices(net)["s2"]
    full = stationary_noise_residuals(sim, 200.0, noise, seed=3, chains=4)
    part = stationary_noise_residuals(sim, 200.0, noise, seed=3, chains=4, columns=own)
    assert_allclose(part.residual, full.residual[..., own], rtol=0, atol=0)
    for test in ("chi2", "cusum"):
        d_full = make_detector(test, sim, noise_residual=full.stationary)
        d_own = make_detector(test, sim, noise_residual=part.stationary, only="s2")
        k = list(d_full.slices).index("s2")
        assert_allclose(part.statistic(d_own)[..., 0], full.statistic(d_full)[..., k],
                        rtol=1e-12, atol=1e-14)
    with pytest.raises(rl.InvalidOptionError, match="only 'zz'"):
        make_detector("chi2", sim, noise_residual=full.stationary, only="zz")


def test_default_length_and_validation() -> None:
    assert default_calibration_seconds(1.0) == 20 * 3600.0
    assert default_calibration_seconds(100.0) == 3600.0
    net = radial_feeder(2)
    sim = Simulator(net, design="zero", dt=0.05)
    with pytest.raises(rl.InvalidOptionError, match="seconds == -1"):
        stationary_noise_residuals(sim, -1.0, {"y": 0.1})
    with pytest.raises(rl.InvalidOptionError, match="chains == 0"):
        stationary_noise_residuals(sim, 10.0, {"y": 0.1}, chains=0)


@pytest.mark.parametrize(("value", "ok"), [
    (1, True), (2.5, True), (np.float64(3.0), True), (0.0, False), (-1.0, False),
    (math.nan, False), (math.inf, False), (True, False), ("1", False), (None, False)])
def test_check_scalar_against_the_rule(value: object, ok: bool) -> None:
    """One validation rule for every number of the time domain: finite, a real number
    that is not a bool, above the bound; the message names the parameter."""
    from retro_lmi.options import check_scalar

    if ok:
        assert check_scalar(value, "t_end", minimum=0.0) == float(value)  # type: ignore[arg-type]
    else:
        with pytest.raises(rl.InvalidOptionError,
                           match=r"^t_end == .*, must be a finite number > 0 \(s\)$"):
            check_scalar(value, "t_end", minimum=0.0, unit="s")
    assert check_scalar(0.0, "arm", minimum=0.0, strict=False) == 0.0
    with pytest.raises(rl.InvalidOptionError, match="must be an integer >= 1"):
        check_scalar(1.5, "runs", minimum=1, strict=False, integer=True)
