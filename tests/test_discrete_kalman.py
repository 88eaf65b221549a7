"""``noise_cov`` on discrete-time networks: the steady-state discrete Kalman filter.

On a discrete network the ``retro-lmi/noise@1`` numbers are per-sample covariances
(``x[k+1] = A x[k] + G w[k]``, ``y[k] = C x[k] + v[k]``, ``Cov w = W``, ``Cov v = V``) and
the local gains those of the steady-state Kalman filter in predictor form,
``H_i = -A P C^T (C P C^T + V)^{-1}`` with ``P`` the stabilising DARE solution.

Independent references: ``control.dlqe`` (python-control), a plain fixed-point iteration
of the Riccati recursion, the Stein (discrete Lyapunov) equation of the closed error
loop with the given noises (``scipy.linalg.solve_discrete_lyapunov``), a Monte Carlo
run of the filter equations written out here, the optimality of the gain against
perturbed gains, the continuous-time limit (Kalman-Bucy gains of the intensities
``W T`` and ``V / T`` per sample), and the eq. 6 error spectrum on every sub-network
(realised explicitly, compared with ``spec A_cl(I) U spec(A_i + H_i C_i)`` with
``A_cl(I)`` assembled here from the raw matrices).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input, invoke
from model_helpers import acl_by_hand
from test_discrete import _enumerated, _random_discrete

import retro_lmi as rl
from retro_lmi.exceptions import (
    BadInputError,
    DimensionError,
    InvalidOptionError,
    NotDetectableError,
)
from retro_lmi.generators import radial_feeder
from retro_lmi.io import read_gains, write_system
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.observers.kalman import discrete_kalman_gain, kalman_gain, kalman_gains
from retro_lmi.observers.realize import error_matrix
from retro_lmi.system import Network, Subsystem, discretize

control = pytest.importorskip("control")


def rel(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(a - b) / max(float(np.linalg.norm(b)), 1e-300))


def random_case(rng: np.random.Generator, with_g: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A random pair (eigenvalues inside and outside the unit circle), random definite
    covariances, optionally a noise input ``G`` with fewer channels than states."""
    n = int(rng.integers(1, 6))
    l_ = int(rng.integers(1, 4))
    A = rng.standard_normal((n, n)) * float(rng.uniform(0.2, 1.3)) / np.sqrt(n) * 1.5
    C = rng.standard_normal((l_, n))
    g = int(rng.integers(1, n + 1)) if with_g else n
    F = rng.standard_normal((g, g))
    W = F @ F.T + float(rng.uniform(0.0, 1.0)) * np.eye(g)
    R = rng.standard_normal((l_, l_))
    V = R @ R.T + float(rng.uniform(0.05, 2.0)) * np.eye(l_)
    G = rng.standard_normal((n, g)) if with_g else None
    return A, C, (W + W.T) / 2, (V + V.T) / 2, G


def weff_of(n: int, W: np.ndarray, G: np.ndarray | None) -> np.ndarray:
    Gm = np.eye(n) if G is None else G
    M = Gm @ W @ Gm.T
    return (M + M.T) / 2   # control.dlqe checks the weight for exact symmetry


def fixed_point(A: np.ndarray, C: np.ndarray, Weff: np.ndarray, V: np.ndarray,
                iters: int = 200_000) -> np.ndarray:
    """The Riccati recursion ``P <- A P A^T - A P C^T (C P C^T + V)^-1 C P A^T + Q`` from
    ``P = Q`` until it stops moving (it converges to the stabilising solution for a
    detectable pair and ``Q > 0``)."""
    P = Weff.copy()
    for _ in range(iters):
        apc = A @ P @ C.T
        nxt = A @ P @ A.T - apc @ np.linalg.solve(C @ P @ C.T + V, apc.T) + Weff
        nxt = (nxt + nxt.T) / 2
        if np.linalg.norm(nxt - P) <= 1e-15 * np.linalg.norm(nxt):
            return nxt
        P = nxt
    raise AssertionError("the Riccati recursion did not converge")


# ================================================================ the local gain
MEASURED: dict[str, float] = {}


@pytest.mark.parametrize("with_g", [False, True])
def test_against_control_dlqe_on_random_detectable_pairs(with_g: bool) -> None:
    """``H = -L`` with ``L`` the gain of ``control.dlqe`` (its predictor gain: the
    estimator poles it returns are ``eig(A - L C)``), and ``P`` its Riccati solution."""
    rng = np.random.default_rng(230 + with_g)
    worst_h = worst_p = 0.0
    done = 0
    for _ in range(80):
        A, C, W, V, G = random_case(rng, with_g)
        try:
            g = discrete_kalman_gain(A, C, W=W, V=V, G=G, subsystem="s")
        except NotDetectableError:
            continue
        n = A.shape[0]
        L, P, E = control.dlqe(A, np.eye(n), C, weff_of(n, W, G), V)
        L, P = np.asarray(L), np.asarray(P)
        worst_h = max(worst_h, rel(g.H, -L))
        worst_p = max(worst_p, rel(g.P, P))
        # the convention: dlqe's poles are those of A - L C = A + H C, the error loop
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A + g.H @ C)),
                                   np.sort_complex(np.asarray(E, dtype=complex)),
                                   rtol=1e-8, atol=1e-10)
        assert np.max(np.abs(np.linalg.eigvals(A + g.H @ C))) < 1
        assert g.method == "kalman" and g.abscissa < 0
        assert abs(g.abscissa - (np.abs(np.linalg.eigvals(A + g.H @ C)).max() - 1)) < 1e-12
        done += 1
    assert done >= 60
    MEASURED[f"dlqe H (G={with_g})"] = worst_h
    MEASURED[f"dlqe P (G={with_g})"] = worst_p
    assert worst_h < 1e-10 and worst_p < 1e-10, (worst_h, worst_p)


def test_against_the_fixed_point_of_the_riccati_recursion() -> None:
    rng = np.random.default_rng(231)
    worst = 0.0
    for k in range(40):
        A, C, W, V, G = random_case(rng, with_g=k % 2 == 1)
        n = A.shape[0]
        Weff = weff_of(n, W, G) + 0.05 * np.eye(n)   # Q > 0: the recursion converges
        g = discrete_kalman_gain(A, C, W=Weff, V=V, subsystem="s")
        P = fixed_point(A, C, Weff, V)
        L = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
        worst = max(worst, rel(g.P, P), rel(g.H, -L))
    MEASURED["fixed point"] = worst
    assert worst < 1e-9, worst


def test_error_covariance_solves_the_stein_equation_of_the_error_loop() -> None:
    """``e[k+1] = (A + H C) e[k] - G w[k] - H v[k]``: the stationary covariance solves
    ``P = (A + H C) P (A + H C)^T + G W G^T + H V H^T``; it is the a-priori one
    (the a-posteriori ``(I - M C) P`` is smaller)."""
    rng = np.random.default_rng(232)
    worst = 0.0
    for k in range(40):
        A, C, W, V, G = random_case(rng, with_g=k % 2 == 0)
        try:
            g = discrete_kalman_gain(A, C, W=W, V=V, G=G)
        except NotDetectableError:
            continue
        n = A.shape[0]
        Acl = A + g.H @ C
        S = sla.solve_discrete_lyapunov(Acl, weff_of(n, W, G) + g.H @ V @ g.H.T)
        worst = max(worst, rel(g.P, S))
    MEASURED["Stein equation"] = worst
    assert worst < 1e-9, worst


def test_the_gain_minimises_the_error_covariance() -> None:
    """Among stabilising gains the Kalman gain gives the smallest stationary error
    covariance (in the order of positive semidefinite matrices)."""
    rng = np.random.default_rng(233)
    A = np.array([[1.05, 0.3], [-0.2, 0.8]])
    C = np.array([[1.0, 0.5]])
    W, V = np.array([[0.2, 0.05], [0.05, 0.1]]), np.array([[0.3]])
    g = discrete_kalman_gain(A, C, W=W, V=V)
    for _ in range(200):
        H = g.H + rng.standard_normal(g.H.shape) * 0.05
        Acl = A + H @ C
        if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1:
            continue
        S = sla.solve_discrete_lyapunov(Acl, W + H @ V @ H.T)
        assert np.linalg.eigvalsh(S - g.P)[0] > -1e-12


def test_monte_carlo_of_the_filter_equations() -> None:
    """The plant ``x[k+1] = A x + G w``, ``y = C x + v`` and the predictor
    ``x_hat[k+1] = A x_hat + H (C x_hat - y)`` (the project's convention) run on 40000
    independent chains started in the stationary error distribution N(0, P): after 6
    steps the sample covariance of ``x_hat - x`` is within the Wishart bounds of P (and
    far from the a-posteriori covariance)."""
    rng = np.random.default_rng(234)
    A = np.array([[0.95, 0.4], [-0.3, 0.9]])
    C = np.array([[1.0, 0.0]])
    G = np.array([[0.0], [1.0]])
    W, V = np.array([[0.5]]), np.array([[0.2]])
    g = discrete_kalman_gain(A, C, W=W, V=V, G=G)
    P, H = g.P, g.H
    T = 40_000
    x = rng.standard_normal((T, 2)) * 3.0
    e0 = rng.standard_normal((T, 2)) @ np.linalg.cholesky(P).T
    xh = x + e0
    for _ in range(6):
        y = x @ C.T + rng.standard_normal((T, 1)) * np.sqrt(V[0, 0])
        xh = xh @ A.T + (xh @ C.T - y) @ H.T
        x = x @ A.T + (rng.standard_normal((T, 1)) * np.sqrt(W[0, 0])) @ G.T
    e = xh - x
    S = e.T @ e / T
    sd = np.sqrt((P ** 2 + np.outer(np.diag(P), np.diag(P))) / T)
    assert np.all(np.abs(S - P) <= 5.0 * sd), (S, P)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    post = (np.eye(2) - M @ C) @ P
    assert np.max(np.abs(S - post) / sd) > 20   # the test tells the two apart


def test_the_continuous_limit_is_the_kalman_bucy_gain() -> None:
    """Intensities ``W``, ``V`` sampled at a small period ``T``: per sample ``W T`` on the
    state and ``V / T`` on the (averaged) measurement. The discrete filter's
    ``P`` tends to the Kalman-Bucy ``S`` and ``-H / T`` to ``K``, with errors O(T)."""
    Ac = np.array([[0.0, 1.0], [-2.0, -0.5]])
    C = np.array([[1.0, 0.0]])
    W, V = np.diag([0.1, 1.0]), np.array([[0.05]])
    kb = kalman_gain(Ac, C, W=W, V=V)
    errs = []
    for T in (1e-2, 1e-3, 1e-4):
        d = discrete_kalman_gain(sla.expm(Ac * T), C, W=W * T, V=V / T)
        errs.append(max(rel(d.P, kb.P), rel(d.H / T, kb.H)))
    assert errs[-1] < 1e-3 and errs[0] / errs[-1] > 50, errs


# ================================================================ networks and designs
def noise_for(net: Network, seed: int) -> dict[str, dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, Any]] = {}
    for s in net.subsystems:
        F = rng.standard_normal((s.n, s.n))
        out[s.id] = {"process": (F @ F.T * 0.1 + 0.01 * np.eye(s.n)).tolist(),
                     "sensor": float(rng.uniform(0.01, 1.0))}
    return out


def test_network_gains_and_design_record_the_discrete_filter() -> None:
    net = discretize(rl.load_example("path6"), 0.05)
    cov = noise_for(net, 5)
    cov["default"] = {"process": 1.0, "sensor": 1.0}   # overridden by every entry
    d = rl.design(net, "retrofit", noise_cov=cov)
    for s in net.subsystems:
        L, P, _ = control.dlqe(s.A, np.eye(s.n), s.C, np.asarray(cov[s.id]["process"]),
                               cov[s.id]["sensor"] * np.eye(s.l))
        assert rel(d.gains[s.id], -np.asarray(L)) < 1e-10
        assert rel(d.local[s.id].P, P) < 1e-10          # the a-priori covariance
        assert d.local[s.id].method == "kalman"
    st = d.settings
    assert st["method"] == "kalman" and st["local_gains"] == "discrete-kalman"
    assert st["noise"] == "discrete Kalman filter, per-sample covariances"
    assert st["noise_cov"]["s1"]["sensor"] == cov["s1"]["sensor"]
    note = next(n for n in d.notes if "per-sample covariances" in n)
    assert "discrete Kalman filter" in note and "A_i P_i A_i^T" in note
    assert not any("Kalman-Bucy" in n for n in d.notes)
    assert d.verification["status"] == "stable"
    # kalman_gains picks the time base; the same numbers on the continuous network are
    # intensities (Kalman-Bucy gains), which differ
    gs = kalman_gains(net, cov)
    assert all(rel(gs[k].H, d.gains[k]) == 0 for k in net.ids)
    cont = rl.design(rl.load_example("path6"), "retrofit", noise_cov=cov)
    assert cont.settings["local_gains"] == "kalman-bucy" and "noise" not in cont.settings
    assert any("Kalman-Bucy" in n for n in cont.notes)
    assert rel(cont.gains["s1"], d.gains["s1"]) > 0.1


@pytest.mark.parametrize("T", [0.01, 0.1, 0.5])
def test_discrete_retrofit_spectrum_theorem_with_kalman_gains(T: float) -> None:
    """spec(eq. 6 error matrix on Sigma_S) = spec A_cl(S) U spec(A_i + H_i C_i) on every
    sub-network of the sampled CIGRE feeder, with discrete Kalman gains."""
    net = discretize(rl.cigre_lv_five().network, T)
    d = rl.design(net, "retrofit", noise_cov=noise_for(net, int(T * 100)))
    H = d.gains
    for r in range(1, net.N + 1):
        for S in itertools.combinations(range(net.N), r):
            ids = [net.ids[k] for k in S]
            got = np.sort_complex(np.linalg.eigvals(error_matrix(net, H, ids,
                                                                 kind="retrofit")))
            parts = [np.linalg.eigvals(acl_by_hand(net, S))]
            parts += [np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C) for k in ids]
            want = np.sort_complex(np.concatenate(parts))
            np.testing.assert_allclose(got, want, atol=1e-8 * max(1.0, np.abs(want).max()))
    v = rl.verify(net, d)
    assert v.passed and v.results["retrofit"].theorem_max_error < 1e-10


@pytest.mark.parametrize("seed", range(6))
def test_random_discrete_networks_with_kalman_gains(seed: int) -> None:
    """Random discrete networks (algebraic loops on some): the theorem on every
    sub-network, and the verdict of verify = Assumption 1 by enumeration (the local
    loops are Schur)."""
    net = _random_discrete(seed, N=4, loops=seed % 2 == 0)
    d = rl.design(net, "retrofit", noise_cov=noise_for(net, seed))
    H = d.gains
    worst = -np.inf
    for r in range(1, net.N + 1):
        for S in itertools.combinations(range(net.N), r):
            ids = [net.ids[k] for k in S]
            got = np.linalg.eigvals(error_matrix(net, H, ids, kind="retrofit"))
            want = np.concatenate([np.linalg.eigvals(acl_by_hand(net, S))] + [
                np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C) for k in ids])
            np.testing.assert_allclose(np.sort(np.abs(got)), np.sort(np.abs(want)),
                                       atol=1e-8)
            worst = max(worst, float(np.abs(want).max()) - 1)
    holds, _ = _enumerated(net)
    v = rl.verify(net, d)
    assert v.passed == holds == (worst < 0)
    assert abs(v.results["retrofit"].worst_abscissa - worst) < 1e-9


# ================================================================ errors
DISC = np.array([[1.0, 0.1], [0.0, 1.0]])


@pytest.mark.parametrize("W, V, G, match", [
    (np.eye(3), 1.0, None, r"subsystem 's1', process noise covariance W: expected shape \(2, 2\)"),
    (1.0, np.eye(2), None, r"subsystem 's1', sensor noise covariance V: expected shape \(1, 1\)"),
    (1.0, 0.0, None, "sensor noise covariance V: the sensor covariance must be positive def"),
    (1.0, -1.0, None, "positive definite"),
    (-np.eye(2), 1.0, None, "process noise covariance W: a covariance must be positive semidef"),
    ([[1.0, 2.0], [0.0, 1.0]], 1.0, None, "must be symmetric"),
    ([[1.0, float("nan")], [0.0, 1.0]], 1.0, None, "finite"),
    (1.0, 1.0, np.ones((3, 1)), r"process noise input G: expected shape \(2, g\)"),
    (np.eye(2), 1.0, np.ones((2, 1)), r"process noise covariance W: expected shape \(1, 1\)"),
])
def test_bad_covariances_name_the_subsystem_and_the_matrix(W: Any, V: Any, G: Any,
                                                           match: str) -> None:
    with pytest.raises(BadInputError, match=match):
        discrete_kalman_gain(DISC, [[1.0, 0.0]], W=W, V=V, G=G, subsystem="s1")


def test_undetectable_unit_circle_and_unstable_unreached_modes() -> None:
    with pytest.raises(NotDetectableError, match="not detectable.*Schur"):
        discrete_kalman_gain([[1.5, 0.0], [0.0, 0.5]], [[0.0, 1.0]], W=1.0, V=1.0,
                             subsystem="s1")
    # |lambda| = 1 with no process noise: the DARE has no stabilising solution
    for A in ([[1.0]], [[-1.0]], [[0.0, -1.0], [1.0, 0.0]]):
        with pytest.raises(InvalidOptionError, match="not stabilisable.*on the unit circle"):
            discrete_kalman_gain(A, np.ones((1, len(A))), W=0.0, V=1.0, subsystem="s1")
    # |lambda| = 2 with no process noise is still stabilised: P = 4P - 4P^2/(P + 1), P = 3
    g = discrete_kalman_gain([[2.0]], [[1.0]], W=0.0, V=1.0)
    np.testing.assert_allclose(g.P, [[3.0]], rtol=1e-10)
    np.testing.assert_allclose(g.H, [[-1.5]], rtol=1e-10)
    assert any("receives no process noise" in n and "discrete" in n for n in g.notes)
    # nothing measured: a Schur A, P from the Stein equation P = A P A^T + W
    g = discrete_kalman_gain([[0.5]], np.zeros((0, 1)), W=2.0, V=np.zeros((0, 0)))
    np.testing.assert_allclose(g.P, [[2.0 / 0.75]], rtol=1e-12)
    assert g.H.shape == (1, 0)


def test_noise_cov_excludes_the_other_routes_on_a_discrete_network() -> None:
    net = discretize(radial_feeder(3), 0.05)
    cov = {"default": {"process": 0.1, "sensor": 0.1}}
    for extra in ({"Q": 2.0}, {"R": 2.0}, {"decay": 0.1}, {"method": "lmi"},
                  {"method": "max-decay"}):
        with pytest.raises(InvalidOptionError, match="discrete Kalman.*excludes"):
            retrofit_design(net, noise_cov=cov, **extra)
    with pytest.raises(InvalidOptionError, match="'s9' is not a subsystem"):
        rl.design(net, "retrofit", noise_cov={"s9": {"process": 1, "sensor": 1}})
    with pytest.raises(InvalidOptionError, match="subsystem 's1', sensor noise.*missing"):
        rl.design(net, "retrofit", noise_cov={"default": {"process": 1}})
    with pytest.raises(DimensionError, match="'s2', sensor noise covariance V"):
        rl.design(net, "retrofit", noise_cov={"default": {"process": 1, "sensor": 1},
                                              "s2": {"sensor": np.eye(2)}})


# ================================================================ the CLI
def write(path: Path, obj: Any) -> Path:
    path.write_text(json.dumps(obj), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def sampled(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("dkalman")
    net = discretize(rl.load_example("path6"), 0.05)
    system = write_system(d / "p6d.json", net)
    doc = {"format": "retro-lmi/noise@1", "default": {"process": 0.01, "sensor": 0.1},
           "subsystems": {"s2": {"process": [[0.02, 0.005], [0.005, 0.01]],
                                 "sensor": [[0.5]]},
                          "s3": {"process": [[0.3]], "G": [[1.0], [0.5]]}}}
    return {"dir": d, "net": net, "system": system, "doc": doc,
            "cov": write(d / "noise.json", doc)}


def test_cli_design_noise_cov_on_a_discrete_system(sampled: dict[str, Any]) -> None:
    out = sampled["dir"] / "gains.json"
    rc, stdout, stderr = invoke("design", sampled["system"], "--noise-cov", sampled["cov"],
                                "-o", out, "--json")
    assert rc == 0, stderr
    res = json.loads(stdout)
    assert res["settings"]["local_gains"] == "discrete-kalman"
    assert res["settings"]["noise"] == "discrete Kalman filter, per-sample covariances"
    assert not any("Kalman-Bucy" in n for n in res["notes"])
    gains = read_gains(out)
    for s in sampled["net"].subsystems:
        W = np.eye(s.n) * 0.01
        V = np.eye(s.l) * 0.1
        if s.id == "s2":
            W, V = np.array([[0.02, 0.005], [0.005, 0.01]]), np.array([[0.5]])
        if s.id == "s3":
            G = np.array([[1.0], [0.5]])
            W = G @ np.array([[0.3]]) @ G.T
        L, _, _ = control.dlqe(s.A, np.eye(s.n), s.C, W, V)
        assert rel(gains[s.id], -np.asarray(L)) < 1e-10, s.id
    rc, stdout, _ = invoke("verify", sampled["system"], out)
    assert rc == 0 and "VERIFIED" in stdout


@pytest.mark.parametrize("doc, words", [
    ({"default": {"process": 0.01, "sensor": 0.0}}, ["'s1'", "sensor noise covariance V",
                                                      "positive definite"]),
    ({"default": {"process": 0.01, "sensor": [[1.0, 0.0], [0.0, 1.0]]}},
     ["'s1'", "sensor noise covariance V", "(1, 1)"]),
    ({"default": {"process": [[1.0]], "sensor": 0.1}},
     ["'s1'", "process noise covariance W", "(2, 2)"]),
    ({"default": {"process": [[1.0, 0.5], [0.4, 1.0]], "sensor": 0.1}}, ["symmetric"]),
    ({"default": {"process": 0.01, "sensor": 0.1, "G": [[1.0]]}}, ["process noise input G"]),
    ({"subsystems": {"s9": {"process": 1, "sensor": 1}}}, ["'s9'"]),
])
def test_cli_bad_noise_files_on_a_discrete_system_exit_2(sampled: dict[str, Any],
                                                         doc: dict[str, Any],
                                                         words: list[str]) -> None:
    f = write(sampled["dir"] / "bad.json", {"format": "retro-lmi/noise@1", **doc})
    out = sampled["dir"] / "never.json"
    line = assert_bad_input(*invoke("design", sampled["system"], "--noise-cov", f,
                                    "-o", out))
    for w in words:
        assert w in line, line
    assert not out.exists()


def test_cli_clashes_undetectable_and_unit_circle(sampled: dict[str, Any],
                                                  tmp_path: Path) -> None:
    for flag, value in (("--lqr-q", "2"), ("--lqr-r", "2"), ("--decay", "0.1")):
        line = assert_bad_input(*invoke("design", sampled["system"], "--noise-cov",
                                        sampled["cov"], flag, value))
        assert "--noise-cov" in line and flag in line
    # an unseen mode with |lambda| > 1: no observer exists, exit 1 with one line
    und = Network([Subsystem("a", [[1.2, 0.0], [0.0, 0.5]], [[1.0], [0.0]], [[1.0, 0.0]],
                             [[0.0, 1.0]])], dt=0.1)
    sysf = write_system(tmp_path / "und.json", und)
    cov = write(tmp_path / "n.json", {"format": "retro-lmi/noise@1",
                                      "default": {"process": 1.0, "sensor": 1.0}})
    rc, stdout, stderr = invoke("design", sysf, "--noise-cov", cov)
    assert rc == 1 and "not detectable" in stderr and "Traceback" not in stderr
    # a mode on the unit circle that no process noise reaches: bad input, exit 2
    circ = Network([Subsystem("a", [[1.0]], [[1.0]], [[1.0]], [[1.0]])], dt=0.1)
    sysf = write_system(tmp_path / "circ.json", circ)
    cov = write(tmp_path / "z.json", {"format": "retro-lmi/noise@1",
                                      "default": {"process": 0.0, "sensor": 1.0}})
    assert "unit circle" in assert_bad_input(*invoke("design", sysf, "--noise-cov", cov))


def test_cli_simulate_uses_the_per_sample_covariances(sampled: dict[str, Any]) -> None:
    """On a discrete system the file's numbers are per-sample covariances for the run too
    (as for the design): nothing is divided by the period."""
    rc, stdout, stderr = invoke("simulate", sampled["system"], "--design", "zero",
                                "--noise-cov", sampled["cov"], "--t-end", 1, "--json")
    assert rc == 0, stderr
    noise = json.loads(stdout)["noise"]
    np.testing.assert_allclose(noise["x"]["s2"], [[0.02, 0.005], [0.005, 0.01]], rtol=1e-15)
    np.testing.assert_allclose(noise["y"]["s1"], [[0.1]], rtol=1e-15)
    G = np.array([[1.0], [0.5]])
    np.testing.assert_allclose(noise["x"]["s3"], G @ [[0.3]] @ G.T, rtol=1e-15)

