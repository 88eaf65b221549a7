"""Noise with given covariances (issue 14 item 2): the forms of ``Simulator.run(noise=)``,
the samples, the continuous-time intensities, and ``--noise-cov`` on the CLI.

Every expected value is computed here independently: Wishart / chi-square bounds on
sample covariances, a frozen copy of the standard-deviation sampling that existed
before covariances (``numpy.random.default_rng`` directly), and the closed-form
stationary variance ``W / (2 |a|)`` of ``x' = a x + w``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.simulate import Simulator
from retro_lmi.timedomain.simulate.noise import is_noisy, noise_from_intensities, parse_noise

#: Two-sided probability of a false failure of each statistical check.
P_FAIL = 1e-6


def _net() -> Network:
    """Uncoupled: ``a`` with n = 3, l = 3 (C = I); ``b`` with n = 2, l = 1."""
    a = Subsystem("a", -np.eye(3), np.zeros((3, 1)), np.zeros((1, 3)), np.eye(3))
    b = Subsystem("b", [[-1.0, 1.0], [0.0, -2.0]], np.zeros((2, 1)), np.zeros((1, 2)),
                  [[1.0, 0.0]])
    return Network([a, b])


def _measured_noise(net: Network, noise: dict[str, Any], steps: int, seed: int = 0
                    ) -> np.ndarray:
    """``y`` of a run without inputs or process noise from x = 0: exactly the
    measurement noise samples (one row per step)."""
    res = Simulator(net, design="zero", dt=0.01).run((steps - 1) * 0.01, noise=noise,
                                                     seed=seed)
    assert_array_equal(res.x, 0.0)
    return res.y


def _wishart_bounds(S: np.ndarray, cov: np.ndarray, T: int) -> None:
    """Sample covariance (known zero mean) against ``cov``: entrywise within the normal
    bound of the Wishart variance ``(cov_ij^2 + cov_ii cov_jj) / T``, and the whitened
    sum of squares within the chi-square(T d) quantiles."""
    sd = np.sqrt((cov ** 2 + np.outer(np.diag(cov), np.diag(cov))) / T)
    z = stats.norm.isf(P_FAIL / 2)
    assert np.all(np.abs(S - cov) <= z * sd), (S, cov)


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20261217)


# -- samples with a covariance ---------------------------------------------------------
def test_sample_covariance_matches_a_full_covariance(rng: np.random.Generator) -> None:
    net = _net()
    B = rng.standard_normal((3, 3))
    cov = B @ B.T + 0.1 * np.eye(3)
    T = 20000
    Y = _measured_noise(net, {"y": {"a": cov.tolist()}}, T)
    assert_array_equal(Y[:, 3], 0.0)          # b is noiseless
    S = Y[:, :3].T @ Y[:, :3] / T
    _wishart_bounds(S, cov, T)
    # whitened with the Cholesky factor (not the eigh factor of the code): chi-square
    u = np.linalg.solve(np.linalg.cholesky(cov), Y[:, :3].T)
    ss = float(np.sum(u ** 2))
    assert stats.chi2.ppf(P_FAIL / 2, 3 * T) <= ss <= stats.chi2.isf(P_FAIL / 2, 3 * T)


def test_process_noise_covariance_of_the_drawn_samples(rng: np.random.Generator) -> None:
    net = _net()
    cov_b = np.array([[2.0, -0.6], [-0.6, 0.5]])
    model = parse_noise(net, {"x": {"b": cov_b, "a": [0.0, 0.3, 0.0]}})
    assert model.x.active.tolist() == [1, 3, 4]
    T = 20000
    X = model.x.draw(np.random.default_rng(5), T)
    full = np.zeros((3, 3))
    full[0, 0] = 0.09
    full[1:, 1:] = cov_b
    _wishart_bounds(X.T @ X / T, full, T)


def test_singular_psd_covariance_is_allowed(rng: np.random.Generator) -> None:
    net = _net()
    v = np.array([1.0, 2.0, 0.0])                 # rank 1, third channel silent
    T = 5000
    Y = _measured_noise(net, {"y": {"a": np.outer(v, v)}}, T)
    assert_array_equal(Y[:, 2], 0.0)
    assert_allclose(Y[:, 1], 2.0 * Y[:, 0], rtol=1e-12, atol=1e-12)
    ss = float(np.sum(Y[:, 0] ** 2))               # chi-square(T) for variance 1
    assert stats.chi2.ppf(P_FAIL / 2, T) <= ss <= stats.chi2.isf(P_FAIL / 2, T)
    # rank 2 without a silent channel: the samples stay in the range of the covariance
    B = rng.standard_normal((3, 2))
    null = np.linalg.svd(B.T)[2][-1]
    Y2 = _measured_noise(net, {"y": {"a": (B @ B.T).tolist()}}, T)
    assert np.max(np.abs(Y2[:, :3] @ null)) <= 1e-12 * np.max(np.abs(Y2))
    _wishart_bounds(Y2[:, :3].T @ Y2[:, :3] / T, B @ B.T, T)


@pytest.mark.parametrize(("noise", "match"), [
    ({"y": {"a": [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}}, "symmetric"),
    ({"x": {"b": [[1.0, 2.0], [2.0, 1.0]]}}, "positive semidefinite"),
    ({"x": {"b": [[-1.0, 0.0], [0.0, 1.0]]}}, "positive semidefinite"),
    ({"x": {"b": [[1.0, math.nan], [math.nan, 1.0]]}}, "finite"),
    ({"x": {"b": [0.1, 0.2, 0.3]}}, r"expected a number, 2 standard deviation\(s\) or a "
                                    r"2 x 2 covariance, found shape \(3,\)"),
    ({"y": {"b": [[1.0, 0.0], [0.0, 1.0]]}}, r"found shape \(2, 2\)"),
    ({"x": {"b": [0.1, -0.2]}}, "noise standard deviations must be finite and >= 0"),
    ({"y": {"a": "loud"}}, "expected a number, a vector"),
    ({"y": [0.1, 0.2]}, "expected a number or a mapping"),
    ({"x": {"zz": 1.0}}, "noise for unknown subsystem id 'zz'"),
])
def test_bad_noise_is_refused(noise: dict[str, Any], match: str) -> None:
    with pytest.raises(InvalidOptionError, match=match):
        Simulator(_net(), design="zero", dt=0.01).run(0.1, noise=noise)


# -- standard deviations: bit-identical to the sampling before covariances ------------------
def _frozen_draws(net: Network, noise: dict[str, Any], seed: int, T: int
                  ) -> list[np.ndarray | None]:
    """The sampling of simulator.py before covariances, copied: per signal a vector of
    standard deviations, one draw over its nonzero channels, y first."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray | None] = []
    for key, size in (("y", "l"), ("x", "n")):
        spec = noise.get(key)
        sig = np.zeros(net.dims[size])
        if isinstance(spec, dict):
            off = net.offsets[size]
            for sid, val in spec.items():
                k = net.index[sid]
                sig[off[k]:off[k + 1]] = val
        elif spec is not None:
            sig[:] = float(spec)
        on = np.nonzero(sig)[0]
        out.append(rng.standard_normal((T, on.size)) * sig[on] if on.size else None)
    return out


@pytest.mark.parametrize("noise", [
    {"y": 0.05},
    {"x": 0.2},
    {"y": 0.05, "x": 0.001},
    {"y": {"b": 0.3}, "x": {"a": 0.1, "b": 0.0}},
    {"y": {"a": 0.0}, "x": {"b": 2.0}},
    {"y": 0.0, "x": 0.0},
])
def test_standard_deviations_draw_the_samples_of_before(noise: dict[str, Any]) -> None:
    net = _net()
    T = 257
    want = _frozen_draws(net, noise, 11, T)
    model = parse_noise(net, noise)
    rng = np.random.default_rng(11)
    got = [m.draw(rng, T) if m.active.size else None for m in (model.y, model.x)]
    for g, w in zip(got, want, strict=True):
        assert (g is None) == (w is None)
        if w is not None:
            assert_array_equal(g, w)
    if "x" not in noise and want[0] is not None:   # through the simulator: y is the noise
        assert_array_equal(_measured_noise(net, noise, T, seed=11)[:, model.y.active], want[0])


def test_vectors_and_diagonal_covariances_are_standard_deviations() -> None:
    """A vector of stds, and a covariance without correlations, sample exactly as the
    frozen per-channel scaling (with the stds sqrt(diag) for the covariance)."""
    net = _net()
    T = 100
    sig = np.array([0.1, 0.0, 0.3])
    for spec, stds in ((sig.tolist(), sig), (np.diag(sig ** 2), np.sqrt(sig ** 2))):
        want = _frozen_draws(net, {"x": {"a": stds}}, 3, T)[1]
        model = parse_noise(net, {"x": {"a": spec}})
        assert model.x.active.tolist() == [0, 2]
        assert_array_equal(model.x.draw(np.random.default_rng(3), T), want)


def test_is_noisy() -> None:
    assert not is_noisy({})
    assert not is_noisy({"y": 0.0, "x": {"a": [[0.0, 0.0], [0.0, 0.0]]}})
    assert is_noisy({"x": {"a": [[0.0, 0.0], [0.0, 1e-9]]}})
    assert is_noisy({"y": {"b": [0.0, 0.2]}})


# -- continuous-time intensities -------------------------------------------------------
def test_noise_from_intensities_divides_by_dt_and_applies_g() -> None:
    net = _net()
    G = [[1.0], [0.0], [2.0]]
    got = noise_from_intensities(net, {"default": {"process": 0.5, "sensor": 0.2},
                                       "a": {"process": 3.0, "G": G}}, 0.1)
    assert_allclose(got["x"]["a"], 30.0 * np.outer([1, 0, 2], [1, 0, 2]), rtol=1e-14)
    assert_allclose(got["x"]["b"], 5.0 * np.eye(2), rtol=1e-14)
    assert_allclose(got["y"]["a"], 2.0 * np.eye(3), rtol=1e-14)
    assert_allclose(got["y"]["b"], [[2.0]], rtol=1e-14)
    json.dumps(got)   # plain lists
    with pytest.raises(InvalidOptionError, match="positive semidefinite"):
        noise_from_intensities(net, {"default": {"process": -1.0, "sensor": 0.1}}, 0.1)
    with pytest.raises(InvalidOptionError, match="dt"):
        noise_from_intensities(net, {"default": {"process": 1.0, "sensor": 0.1}}, 0.0)


@pytest.mark.parametrize("dt", [0.01, 0.04])
def test_stationary_variance_of_a_scalar_subsystem(dt: float) -> None:
    """x' = a x + w (intensity W): stationary variance W / (2 |a|), here over 20
    independent copies of the subsystem (no coupling, zero observer)."""
    a, W, copies, t_end, burn = -2.0, 4.0, 20, 400.0, 10.0
    net = Network([Subsystem(f"s{k}", [[a]], [[0.0]], [[0.0]], [[1.0]])
                   for k in range(copies)])
    noise = noise_from_intensities(net, {"default": {"process": W, "sensor": 0.0}}, dt)
    res = Simulator(net, design="zero", dt=dt).run(t_end, noise=noise, seed=2)
    x = res.x[res.t >= burn]
    var = float(np.mean(x ** 2))
    expected = W / (2 * abs(a))
    # a Gaussian AR(1) sample variance: Var ~ 2 s^4 (1 + phi^2) / ((1 - phi^2) N)
    phi = math.exp(a * dt)
    sd = math.sqrt(2 * expected ** 2 * (1 + phi ** 2) / ((1 - phi ** 2) * x.size))
    tol = stats.norm.isf(P_FAIL / 2) * sd + abs(a) * dt * expected   # + O(dt) allowance
    assert abs(var - expected) <= tol, (var, expected, tol)
    assert abs(float(np.mean(x))) <= stats.norm.isf(P_FAIL / 2) * math.sqrt(
        expected * (1 + phi) / ((1 - phi) * x.size))


# -- CLI -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("noise_cov")
    system = d / "p6.json"
    rio.write_system(system, rio.load_example("path6"))
    cov = d / "noise.json"
    cov.write_text(json.dumps({"format": "retro-lmi/noise@1",
                               "default": {"process": 0.002, "sensor": 1e-4},
                               "subsystems": {"s2": {"process": [[0.01, 0.004],
                                                                 [0.004, 0.002]]}}}),
                   encoding="utf-8")
    return {"dir": d, "system": system, "cov": cov}


def test_cli_simulate_noise_cov_runs_the_per_sample_covariances(files: dict[str, Path]
                                                                ) -> None:
    out = files["dir"] / "run.npz"
    dt = 0.02
    rc, stdout, err = invoke("simulate", files["system"], "--design", "zero", "--noise-cov",
                             files["cov"], "--dt", dt, "--t-end", 2, "--seed", 4, "-o", out,
                             "--json")
    assert rc == 0, err
    report = json.loads(stdout)
    assert_allclose(report["noise"]["x"]["s2"], np.array([[0.01, 0.004], [0.004, 0.002]]) / dt,
                    rtol=1e-14)
    assert_allclose(report["noise"]["y"]["s1"], [[1e-4 / dt]], rtol=1e-14)
    net = rio.read_system(files["system"])
    noise = {"x": {s.id: (np.eye(s.n) * 0.002 / dt) for s in net.subsystems},
             "y": {s.id: np.eye(s.l) * 1e-4 / dt for s in net.subsystems}}
    noise["x"]["s2"] = np.array([[0.01, 0.004], [0.004, 0.002]]) / dt
    ref = Simulator(net, design="zero", dt=dt).run(2.0, noise=noise, seed=4)
    with np.load(out) as data:
        assert_allclose(data["y"], ref.y, rtol=1e-12, atol=1e-14)
        assert_allclose(data["x"], ref.x, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("command", ["simulate", "isolate"])
def test_cli_noise_and_noise_cov_exclude_each_other(files: dict[str, Path], command: str
                                                    ) -> None:
    line = assert_bad_input(*invoke(command, files["system"], "--design", "zero",
                                    "--noise", "y=0.1", "--noise-cov", files["cov"]))
    assert "--noise and --noise-cov exclude each other" in line


def test_cli_isolate_noise_cov_records_the_noise(files: dict[str, Path]) -> None:
    rc, stdout, err = invoke("isolate", files["system"], "--design", "zero", "--noise-cov",
                             files["cov"], "--t-end", 2, "--attack", "s4:r[0]:step:1@1",
                             "--json")
    assert rc in (0, 1, 3), err
    settings = json.loads(stdout)["settings"]
    assert settings["noise_cov"] == str(files["cov"])
    assert_allclose(settings["noise"]["y"]["s3"], [[1e-4 / 0.01]], rtol=1e-14)


def test_cli_noise_cov_bad_file_is_bad_input(files: dict[str, Path]) -> None:
    bad = files["dir"] / "bad.json"
    bad.write_text(json.dumps({"format": "retro-lmi/noise@1",
                               "default": {"process": [[1.0, 2.0], [2.0, 1.0]],
                                           "sensor": 1.0}}), encoding="utf-8")
    line = assert_bad_input(*invoke("simulate", files["system"], "--design", "zero",
                                    "--noise-cov", bad))
    assert "positive semidefinite" in line
