"""Start-up of a run (issue 14, item 5): the initial plant state ``x0`` and estimation
error ``e0`` (``e = x_hat - x``, observers at ``x0 + e0``) and the detector arming
time ``arm_after``, checked against independent computations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input, invoke
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.observers.realize import retrofit_error_blocks, stack_blocks
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack
from retro_lmi.timedomain.compare import compare_designs
from retro_lmi.timedomain.detect import NormalizedThreshold, detections, residual_slices
from retro_lmi.timedomain.isolation import isolate
from retro_lmi.timedomain.simulate import Simulator, initial_vector, simulate


def _e0(net: Network) -> np.ndarray:
    return np.linspace(-1.0, 1.5, net.dims["n"])


def test_zero_design_error_is_the_closed_loop_exponential() -> None:
    """``H = 0``: ``e' = A_cl e``, so ``e(t) = expm(A_cl t) e0`` whatever ``x0``."""
    net = radial_feeder(3)
    n = net.dims["n"]
    x0 = np.arange(1.0, n + 1.0)
    e0 = _e0(net)
    res = simulate(net, None, 3.0, design="zero", dt=0.01, x0=x0, e0=e0)
    assert_allclose(res.x[0], x0)
    assert_allclose(res.x_hat[0], x0 + e0)
    A = net.subnetwork().A_cl
    err = res.x_hat - res.x
    want = np.stack([sla.expm(A * t) @ e0 for t in res.t])
    assert_allclose(err, want, atol=1e-10, rtol=1e-8)
    sol = solve_ivp(lambda t, e: A @ e, (0.0, 3.0), e0, t_eval=res.t, rtol=1e-10,
                    atol=1e-12, method="DOP853")
    assert_allclose(err, sol.y.T, atol=1e-8)


def test_retrofit_error_follows_the_eq6_error_matrix() -> None:
    """Retrofit (eq. 6): ``(e, chi)`` evolves by the eq. 6 error matrix from
    ``(e0, 0)``; its spectrum is that of ``A_cl`` and of ``A + H C`` (the theorem)."""
    net = radial_feeder(3)
    gains = retrofit_design(net).gains
    e0 = _e0(net)
    n = net.dims["n"]
    res = simulate(net, gains, 4.0, design="retrofit", dt=0.01, x0=np.ones(n), e0=e0)
    sub = net.subnetwork()
    H = sla.block_diag(*[np.asarray(gains[s.id]) for s in net.subsystems])
    E = stack_blocks([list(b) for b in _pairs(retrofit_error_blocks(
        sub.A_cl, sub.C_cl, H, sub.A, sub.C))])
    z0 = np.concatenate([e0, np.zeros(n)])
    want = np.stack([(sla.expm(E * t) @ z0)[:n] for t in res.t])
    assert_allclose(res.x_hat - res.x, want, atol=1e-9, rtol=1e-7)
    assert res.chi is not None and np.all(res.chi[0] == 0)
    spec = np.linalg.eigvals(E)
    theorem = np.concatenate([np.linalg.eigvals(sub.A_cl),
                              np.linalg.eigvals(sub.A + H @ sub.C)])
    # the same multiset (eigenvalues of multiplicity > 1 are found to ~1e-8)
    dist = np.abs(spec[:, None] - theorem[None, :])
    assert np.max(np.min(dist, axis=1)) < 1e-6 and np.max(np.min(dist, axis=0)) < 1e-6
    # the decay: |e(t)| is eventually bounded by the slowest mode of that spectrum
    rate = float(np.max(theorem.real))
    norm = np.linalg.norm(res.x_hat - res.x, axis=1)
    k = res.t.size // 2
    slope = math.log(norm[-1] / norm[k]) / (res.t[-1] - res.t[k])
    assert slope <= rate + 0.05


def _pairs(blocks: tuple[np.ndarray, ...]) -> list[list[np.ndarray]]:
    e11, e12, e21, e22 = blocks
    return [[e11, e12], [e21, e22]]


def test_x0_and_e0_per_subsystem_and_validation() -> None:
    net = radial_feeder(2)
    assert_allclose(initial_vector(net, {"s2": [1.0, 2.0]}, "e0"), [0, 0, 1, 2])
    sim = Simulator(net, design="zero", dt=0.1)
    res = sim.run(1.0, x0={"s1": [1.0, 0.0]}, e0={"s2": [0.5, 0.5]})
    assert_allclose(res.x_hat[0], [1.0, 0.0, 0.5, 0.5])
    with pytest.raises(InvalidOptionError, match=r"e0 of 's2': expected 2 value"):
        sim.run(1.0, e0={"s2": [1.0]})
    with pytest.raises(InvalidOptionError, match=r"x0 of 's1': values must be finite"):
        sim.run(1.0, x0={"s1": [math.nan, 0.0]})
    with pytest.raises(InvalidOptionError, match=r"unknown subsystem id 'zz'"):
        sim.run(1.0, x0={"zz": [1.0, 0.0]})
    with pytest.raises(InvalidOptionError, match=r"not both"):
        sim.run(1.0, e0=np.zeros(4), x_hat0=np.zeros(4))
    with pytest.raises(InvalidOptionError, match=r"e0 of 's2'"):
        compare_designs(net, None, ["zero"], t_end=2.0, e0={"s2": [1.0, 2.0, 3.0]})
    with pytest.raises(InvalidOptionError, match=r"arm_after"):
        compare_designs(net, None, ["zero"], t_end=2.0, arm_after=-1.0)


def _scalar(a: float = 1.0, b: float = 2.0, c: float = 0.7) -> Network:
    return Network([Subsystem("s", [[-a]], [[0.0]], [[0.0]], [[c]], B=[[b]])])


def test_startup_transient_is_a_false_alarm_unless_disarmed() -> None:
    """Scalar, zero observer: ``eps = -c e0 e^{-a t}`` before a unit step at ``t_a``;
    with ``gamma = c b / a`` the statistic ``|e0| a / b e^{-a t}`` is above the threshold
    until ``ln(|e0| a / (b thr)) / a``: a false alarm at 0 with ``arm_after = 0``,
    none when armed after it; the detection is unchanged by the arming."""
    a, b, c, thr, t_a = 1.0, 2.0, 0.7, 0.8, 3.0
    net = _scalar(a, b, c)
    att = Attack("s", "r", 0, "step", 1.0, start=t_a)
    e0 = 4.0
    t_quiet = math.log(e0 * a / (b * thr)) / a
    assert t_quiet < 1.0
    kw = dict(attacks=[[att]], t_end=8.0, dt=0.001, threshold=thr)
    off = compare_designs(net, None, ["zero"], e0=[e0], **kw).rows[0]
    assert off.false_alarms == 1
    assert off.detections["s"].first_false_alarm == 0.0
    on = compare_designs(net, None, ["zero"], e0=[e0], arm_after=1.0, **kw).rows[0]
    assert on.false_alarms == 0 and math.isnan(on.detections["s"].first_false_alarm)
    assert on.detection_time == off.detection_time
    assert math.isfinite(on.detection_time)
    # the same in detections() directly, and arming later than the attack start
    sim = Simulator(net, design="zero", dt=0.001)
    res = sim.run(8.0, attacks=[att], e0=[e0])
    det = NormalizedThreshold(residual_slices(net), {"s": [c * b / a]}, threshold=thr)
    late = detections(res, det, start=t_a, arm_after=6.0)["s"]
    assert late.false_alarms == 0 and not late.in_alarm_at_start
    assert late.time == pytest.approx(6.0, abs=1e-9)  # in alarm when armed
    iso = isolate(net, None, ["zero"], attacks=[[att]], t_end=8.0, dt=0.001,
                  threshold=thr, e0=[e0], arm_after=1.0)
    assert iso.matrix["zero"]["s"]["s"] == pytest.approx(on.detection_time)


def test_arming_in_closed_loop_cuts_nothing_before_it() -> None:
    net = _scalar()
    att = Attack("s", "r", 0, "step", 1.0, start=3.0)
    kw = dict(attacks=[[att]], t_end=6.0, dt=0.01, threshold=0.8, auto_disconnect=True)
    early = compare_designs(net, None, ["zero"], e0=[4.0], **kw).rows[0]
    assert early.alarms["s"] == pytest.approx(0.01)
    armed = compare_designs(net, None, ["zero"], e0=[4.0], arm_after=1.0, **kw).rows[0]
    assert armed.alarms["s"] > 3.0


def test_defaults_leave_every_number_unchanged() -> None:
    net = radial_feeder(3)
    gains = retrofit_design(net).gains
    kw = dict(designs=["zero", "retrofit"], t_end=4.0, dt=0.02)
    base = compare_designs(net, gains, **kw).to_dict()
    n = net.dims["n"]
    same = compare_designs(net, gains, x0=np.zeros(n), e0={}, arm_after=0.0, **kw).to_dict()
    assert json.dumps(base, sort_keys=True) == json.dumps(same, sort_keys=True)


# -- the CLI -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("startup") / "feeder.json"
    rio.write_system(path, radial_feeder(2))
    return path


@pytest.mark.parametrize("cmd", ["simulate", "isolate"])
def test_cli_x0_e0_arm_after(cmd: str, system: Path, tmp_path: Path) -> None:
    common = [cmd, system, "--design", "zero", "--t-end", "5", "--dt", "0.01", "--json"]
    if cmd == "simulate":
        common += ["--attack", "s1:r[0]:step:1@2"]
    rc0, out0, err0 = invoke(*common)
    assert rc0 in (0, 3), err0
    e0 = tmp_path / "e0.json"
    e0.write_text(json.dumps({"s1": [3.0, -3.0]}))
    rc1, out1, err1 = invoke(*common, "--x0", '{"s2": [0.1, 0.2]}', "--e0", e0)
    assert rc1 in (0, 1, 3), err1
    rc2, out2, err2 = invoke(*common, "--x0", '{"s2": [0.1, 0.2]}', "--e0", e0,
                             "--arm-after", "1.5")
    assert rc2 in (0, 1, 3), err2
    assert json.loads(out1) != json.loads(out0)
    rc3, out3, _ = invoke(*common, "--x0", "{}", "--e0", '{"s1": [0, 0]}',
                          "--arm-after", "0")
    assert out3 == out0 and rc3 == rc0
    if cmd == "simulate":
        fa1 = json.loads(out1)["designs"]["zero"]["false_alarms"]["s1"]["count"]
        fa2 = json.loads(out2)["designs"]["zero"]["false_alarms"]["s1"]["count"]
        assert fa1 >= 1 and fa2 == 0


@pytest.mark.parametrize("cmd", ["simulate", "isolate"])
@pytest.mark.parametrize(("args", "match"), [
    (["--x0", '{"zz": [1, 2]}'], "--x0: unknown subsystem id 'zz'"),
    (["--e0", '{"s1": [1]}'], "--e0 of 's1': expected 2 value"),
    (["--e0", '{"s1": [1, NaN]}'], "--e0 of 's1': values must be finite"),
    (["--e0", '{"s1": ["a", 1]}'], "--e0 's1': expected a list of numbers"),
    (["--x0", '{"s1": [1, 2]'], "--x0: not valid JSON"),
    (["--x0", "[1, 2, 3, 4]"], "neither inline JSON"),
    (["--x0", "no_such_file.json"], "neither inline JSON"),
    (["--arm-after", "-1"], "--arm-after -1.0: must be a finite number >= 0"),
])
def test_cli_bad_start_up(cmd: str, args: list[str], match: str, system: Path) -> None:
    extra = ["--attack", "s1:r[0]:step:1@2"] if cmd == "simulate" else []
    rc, out, err = invoke(cmd, system, "--design", "zero", "--t-end", "3", *extra, *args)
    line = assert_bad_input(rc, out, err)
    assert match in line, line
