"""ROC curves (retro_lmi.timedomain.detect.roc): false alarms per hour with a Poisson interval,
detection probability within a horizon, against independent computations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke
from scipy.stats import norm

import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.reporting import build_report, render_report
from retro_lmi.reporting.roc import roc_section
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.compare import FAR_TESTS, compare_designs
from retro_lmi.timedomain.detect import (
    calibrate_threshold,
    delay_at_false_alarm_rate,
    make_detector,
    monte_carlo_runs,
    noise_only_residuals,
    residual_dc_gain,
    roc_curve,
)
from retro_lmi.timedomain.detect.roc import poisson_interval, wilson_interval
from retro_lmi.timedomain.simulate import Simulator

NOISE = {"y": 0.05}
DT = 0.05
ATTACK = "s1:r[0]:step:0.5@1"


def _upcrossings_by_loop(s: np.ndarray, c: float) -> int:
    """Up-crossings of ``c`` counted sample by sample (a run starting above counts
    one), summed over the runs (rows)."""
    n = 0
    for row in np.atleast_2d(s):
        prev = False
        for v in row:
            above = v > c
            n += above and not prev
            prev = above
    return n


@pytest.fixture(scope="module")
def feeder() -> tuple[Simulator, object]:
    return Simulator(radial_feeder(2), design="zero", dt=DT), parse_attack(ATTACK)


@pytest.fixture(scope="module")
def runs(feeder: tuple[Simulator, object]):  # type: ignore[no-untyped-def]
    sim, attack = feeder
    return monte_carlo_runs(sim, attack, noise=NOISE, t_end=60.0,
                            calibration_seconds=1800.0, runs=12, seed=3)


@pytest.mark.parametrize("test", FAR_TESTS)
def test_far_at_calibrated_threshold_on_fresh_runs_within_interval(feeder, runs, test):
    """(a) The threshold calibrated for 100 false alarms/h on 1,800 s of noise (about
    50 up-crossings) gives, on 1,800 s of fresh noise-only runs (other seeds), a rate
    inside the 95 % Poisson interval of the ROC's count (counted out of sample, on the
    validation run), and vice versa."""
    sim, attack = feeder
    det, stat = runs.calibrated(test, sim)
    thr = calibrate_threshold(stat, DT, 100.0)
    roc = roc_curve(sim, attack, test=test, noise=NOISE, horizon=5.0, t_end=60.0,
                    thresholds=[thr], monte_carlo=runs)
    point = roc.points[0]
    # out of sample: 50 expected, Poisson sd 7, plus the threshold's own error
    assert 25 <= point.false_alarms <= 80
    fresh = noise_only_residuals(sim, 60.0, NOISE, runs=30, seed=987_654)
    k0 = list(det.slices).index(attack.subsystem)
    n_fresh = _upcrossings_by_loop(det.statistic(fresh, DT)[..., k0], thr)
    hours = 30 * fresh.shape[1] * DT / 3600.0
    assert n_fresh >= 10
    lo, hi = point.far_ci
    assert lo <= n_fresh / hours <= hi, (n_fresh / hours, point.far_ci)
    flo, fhi = poisson_interval(n_fresh)
    assert flo / hours <= point.false_alarms_per_hour <= fhi / hours


def test_detection_probability_monotone_and_brute_force(feeder, runs):
    """(b) P_D is non-increasing over the default grid and equals a recomputation
    from statistics of independently re-run simulations (the documented seeds)."""
    sim, attack = feeder
    horizon = 2.0
    roc = roc_curve(sim, attack, test="normalized", noise=NOISE, horizon=horizon,
                    t_end=60.0, monte_carlo=runs)
    pd = np.array([p.detection_probability for p in roc.points])
    assert len(roc.points) >= 20
    assert np.all(np.diff(pd) <= 0)
    assert pd[0] == 1.0 and pd[-1] == 0.0       # the grid spans the whole curve
    assert 0.0 < pd[len(pd) // 2: -1].max()     # ... with points in between
    det = make_detector("normalized", sim, attack=attack)
    rng = np.random.default_rng(3 + 1)
    maxima = []
    for _ in range(12):
        res = sim.run(60.0, attacks=[attack], noise=NOISE, seed=int(rng.integers(1 << 62)))
        s = det.statistic(res.residual, DT)[:, 0]
        maxima.append(max(v for t, v in zip(res.t, s, strict=True)
                          if 1.0 - 1e-9 <= t <= 1.0 + horizon + 1e-9))
    for p in roc.points:
        k = sum(m >= p.threshold for m in maxima)
        assert p.detected == k and p.detection_probability == k / 12
        assert p.pd_ci == wilson_interval(k, 12)
        assert p.pd_ci[0] <= p.detection_probability <= p.pd_ci[1]
    # the median delay: a detection time within the horizon, rising with the threshold
    delays = [p.median_delay for p in roc.points if math.isfinite(p.median_delay)]
    assert delays and all(0 <= d <= horizon for d in delays)


def test_upcrossing_rate_of_white_noise_closed_form() -> None:
    """(c) Scalar plant, zero observer, no plant noise: the residual is the sensor
    noise v, the normalised statistic |v| / |gamma| with |gamma| = 1, and up-crossings
    of c per hour are 3600/dt * P(|v| < c) P(|v| > c)."""
    net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    dt, sigma = 0.1, 0.5
    sim = Simulator(net, design="zero", dt=dt)
    attack = parse_attack("a:r[0]:step:1@1")
    assert np.linalg.norm(residual_dc_gain(sim, attack)["a"]) == pytest.approx(1.0)
    cs = sigma * np.array([0.5, 1.0, 2.0])
    roc = roc_curve(sim, attack, test="normalized", noise={"y": sigma}, horizon=2.0,
                    t_end=100.0, thresholds=cs, runs=2, calibration_seconds=3600.0)
    assert roc.hours == pytest.approx(3601 / 3600, rel=1e-3)   # 36 runs of 1,001 samples
    for p, c in zip(roc.points, cs, strict=True):
        above = 2.0 * norm.sf(c / sigma)
        rate = 3600.0 / dt * (1.0 - above) * above
        assert p.far_ci[0] <= rate <= p.far_ci[1], (c, rate, p)
        assert p.false_alarms > 1000


def test_compare_designs_roc_shares_runs_and_keeps_defaults(feeder) -> None:
    net = radial_feeder(2)
    kw = dict(designs=["zero"], attacks=[ATTACK], t_end=6.0, dt=DT, noise=NOISE, far=200.0,
              runs=4, calibration_seconds=300.0)
    plain = compare_designs(net, None, **kw)
    cmp = compare_designs(net, None, roc=True, roc_horizon=3.0, **kw)
    row, ref = cmp.rows[0], plain.rows[0]
    assert set(row.roc) == set(FAR_TESTS)
    sim, attack = feeder
    for test in FAR_TESTS:
        # the delay at the FAR is the same with and without roc, and the same as the
        # test's own Monte Carlo (its own runs, not shared with the other tests)
        alone = delay_at_false_alarm_rate(sim, attack, test=test, noise=NOISE,
                                          target_per_hour=200.0, t_end=6.0, runs=4,
                                          calibration_seconds=300.0)
        for r in (row, ref):
            assert r.delay_at_far[test].threshold == alone.threshold
            assert r.delay_at_far[test].delays == alone.delays
            assert r.delay_at_far[test].achieved_per_hour == alone.achieved_per_hour
        assert row.roc[test].horizon == 3.0
        # the table's point is the ROC at the calibrated threshold
        p = row.roc[test].at(alone.threshold)
        assert p.false_alarms_per_hour == pytest.approx(alone.achieved_per_hour)
    assert "roc" not in ref.to_dict() and "roc" not in plain.to_dict()
    entry = row.to_dict()["roc"]["chi2"]
    for key in ("test", "design", "attacked", "horizon", "thresholds",
                "false_alarms_per_hour", "far_ci", "detection_probability", "pd_ci",
                "median_delay", "runs", "calibration_seconds"):
        assert key in entry
    json.dumps(cmp.to_dict(), allow_nan=False)
    table = cmp.roc_table()
    assert "Pd (95% CI)" in table and "cusum" in table and "ROC" in repr(cmp)
    assert "ROC" not in repr(plain)
    assert len(cmp.plot_roc().axes) == len(FAR_TESTS)
    rep = build_report(net, comparison=cmp)
    assert rep.roc is not None and len(rep.roc["rows"]) == len(FAR_TESTS)
    assert "roc" in rep.figures and "roc" in rep.to_dict()
    assert '<section id="roc">' in render_report(rep)
    assert roc_section(plain) == (None, None) and roc_section(None) == (None, None)
    rep.roc = None
    rep.figures.pop("roc")
    assert '<section id="roc">' not in render_report(rep) and "roc" not in rep.to_dict()
    with pytest.raises(InvalidOptionError, match="roc applies to the Monte Carlo of far"):
        compare_designs(net, None, designs=["zero"], t_end=3.0, roc=True)
    with pytest.raises(InvalidOptionError, match="roc_horizon applies to roc"):
        compare_designs(net, None, roc_horizon=1.0, **kw)


@pytest.fixture(scope="module")
def system_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("roc") / "feeder.json"
    rio.write_system(path, radial_feeder(2))
    return path


def test_cli_roc_json_and_figure(system_file: Path, tmp_path: Path) -> None:
    """(d) --roc puts ``roc`` into each --json entry; --plot also writes NAME_roc."""
    rc, out, err = invoke("simulate", system_file, "--design", "zero", "--attack", ATTACK,
                          "--t-end", "6", "--dt", str(DT), "--noise", "y=0.05", "--far",
                          "200", "--runs", "3", "--calibration-seconds", "300", "--roc",
                          "--roc-horizon", "2", "--plot", tmp_path / "f.png", "--json")
    assert rc == 0, err
    data = json.loads(out)
    roc = data["designs"]["zero"]["roc"]
    assert set(roc) == set(FAR_TESTS)
    assert roc["normalized"]["horizon"] == 2.0 and roc["cusum"]["runs"] == 3
    assert len(roc["chi2"]["thresholds"]) == len(roc["chi2"]["pd_ci"])
    assert data["plot_roc"] == str(tmp_path / "f_roc.png")
    assert (tmp_path / "f_roc.png").is_file() and (tmp_path / "f.png").is_file()


@pytest.mark.parametrize(("extra", "message"), [
    (["--roc"], "--roc applies to the Monte Carlo of --far"),
    (["--far", "10", "--roc-horizon", "2"], "--roc-horizon applies to --roc"),
    (["--far", "10", "--roc", "--roc-horizon", "0"], "--roc-horizon 0.0: must be"),
])
def test_cli_roc_bad_input(system_file: Path, extra: list[str], message: str) -> None:
    line = assert_bad_input(*invoke("simulate", system_file, "--design", "zero",
                                    "--attack", ATTACK, "--noise", "y=0.05", *extra))
    assert message in line
