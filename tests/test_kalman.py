"""Local Kalman-Bucy gains (issue 14, item 3): ``design --method retrofit --noise-cov``.

Independent references: ``control.lqe`` (python-control) with the same covariances,
the stable invariant subspace of the filter Hamiltonian (ordered real Schur form, here),
the Lyapunov equation of the steady-state error covariance, and the eq. 6 error system's
spectrum on every sub-network (realised explicitly, compared with ``spec A_cl(I) U
spec(A_i + H_i C_i)`` built here from the definitions).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input, invoke
from model_helpers import acl_by_hand
from scipy.optimize import linear_sum_assignment

import retro_lmi as rl
from retro_lmi.exceptions import BadInputError, InvalidOptionError, NotDetectableError
from retro_lmi.io import example_path, read_gains
from retro_lmi.observers.kalman import kalman_gain, kalman_gains, resolve_noise_cov
from retro_lmi.observers.realize import observer
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import verify_gains

control = pytest.importorskip("control")

PATH6 = example_path("path6")


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def random_case(rng: np.random.Generator, with_g: bool = False):
    n = int(rng.integers(1, 6))
    l_ = int(rng.integers(1, 4))
    A = rng.standard_normal((n, n)) + float(rng.uniform(-1, 1)) * np.eye(n)
    C = rng.standard_normal((l_, n))
    g = int(rng.integers(1, n + 1)) if with_g else n
    F = rng.standard_normal((g, g))
    W = F @ F.T + float(rng.uniform(0.0, 1.0)) * np.eye(g)
    R = rng.standard_normal((l_, l_))
    V = R @ R.T + float(rng.uniform(0.05, 2.0)) * np.eye(l_)
    W, V = (W + W.T) / 2, (V + V.T) / 2
    G = rng.standard_normal((n, g)) if with_g else None
    return A, C, W, V, G


def hamiltonian_S(A, C, Weff, V):
    """Stabilising filter Riccati solution from the ordered real Schur form of the
    Hamiltonian ``[[A^T, -C^T V^-1 C], [-W, -A]]`` (no scipy.care)."""
    n = A.shape[0]
    Ham = np.block([[A.T, -C.T @ np.linalg.solve(V, C)], [-Weff, -A]])
    T, U, sdim = sla.schur(Ham, output="real", sort="lhp")
    assert sdim == n
    S = np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T
    return (S + S.T) / 2


MAX_REL: list[float] = []


@pytest.mark.parametrize("with_g", [False, True])
def test_against_control_lqe_on_random_detectable_subsystems(with_g):
    rng = np.random.default_rng(140 + with_g)
    worst = 0.0
    for _ in range(60):
        A, C, W, V, G = random_case(rng, with_g)
        g = kalman_gain(A, C, W=W, V=V, G=G, subsystem="s")
        Gm = np.eye(A.shape[0]) if G is None else G
        Weff = Gm @ W @ Gm.T
        Weff = (Weff + Weff.T) / 2  # control.lqe checks G W G^T for exact symmetry
        L, P, E = control.lqe(A, np.eye(A.shape[0]), C, Weff, V)
        L = np.asarray(L)
        # sign convention: K (y - y_hat) = H (y_hat - y), so H = -K
        worst = max(worst, rel(g.H, -L), rel(g.P, np.asarray(P)))
        assert np.max(np.linalg.eigvals(A + g.H @ C).real) < 0
        np.testing.assert_allclose(np.sort_complex(g.eigenvalues),
                                   np.sort_complex(np.asarray(E, dtype=complex)),
                                   rtol=1e-7, atol=1e-9)
        # and an independent Hamiltonian solve
        S = hamiltonian_S(A, C, Weff, V)
        assert rel(g.P, S) < 1e-7
    MAX_REL.append(worst)
    print(f"max relative difference to control.lqe (with G: {with_g}): {worst:.2e}")
    assert worst < 1e-8


def test_steady_state_covariance_solves_the_error_lyapunov_equation():
    """``S`` is the covariance of ``e' = (A - K C) e - w + K v``:
    ``(A - K C) S + S (A - K C)^T + W + K V K^T = 0``."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        A, C, W, V, _g = random_case(rng)
        g = kalman_gain(A, C, W=W, V=V)
        K = -g.H
        Acl = A - K @ C
        S = sla.solve_continuous_lyapunov(Acl, -(W + K @ V @ K.T))
        assert rel(g.P, S) < 1e-7
        np.testing.assert_allclose(K, S @ C.T @ np.linalg.inv(V), rtol=1e-7, atol=1e-10)


def test_cigre_feeder_gains_against_lqe():
    feeder = pytest.importorskip("pandapower") and rl.cigre_lv_five()
    net = feeder.network
    cov = {"default": {"process": 0.5, "sensor": 0.01}}
    d = rl.design(net, "retrofit", noise_cov=cov)
    for s in net.subsystems:
        L, _, _ = control.lqe(s.A, np.eye(s.n), s.C, 0.5 * np.eye(s.n), 0.01 * np.eye(s.l))
        assert rel(d.gains[s.id], -np.asarray(L)) < 1e-8
    assert d.settings["method"] == "kalman"
    assert any("Kalman-Bucy" in n for n in d.notes)


def test_per_subsystem_covariances_override_the_default():
    net = rl.load_example("path6")
    s3 = net.subsystems[2]
    W3 = np.diag([2.0, 0.5])[: s3.n, : s3.n]
    cov = {"default": {"process": 1.0, "sensor": 0.1}, s3.id: {"process": W3.tolist()}}
    gs = kalman_gains(net, cov)
    L, _, _ = control.lqe(s3.A, np.eye(s3.n), s3.C, W3, 0.1 * np.eye(s3.l))
    assert rel(gs[s3.id].H, -np.asarray(L)) < 1e-8
    s1 = net.subsystems[0]
    L1, _, _ = control.lqe(s1.A, np.eye(s1.n), s1.C, np.eye(s1.n), 0.1 * np.eye(s1.l))
    assert rel(gs[s1.id].H, -np.asarray(L1)) < 1e-8


# ======================================================= the retrofit spectrum theorem
def small_network(seed: int) -> Network:
    """Three subsystems on a cycle plus a chord, random data, Z = 0, E = 0."""
    rng = np.random.default_rng(seed)
    subs = []
    for k in range(3):
        n = int(rng.integers(1, 4))
        subs.append(Subsystem(f"s{k + 1}", rng.standard_normal((n, n)) - 1.5 * np.eye(n),
                              rng.standard_normal((n, 1)), rng.standard_normal((1, n)),
                              rng.standard_normal((1, n))))
    coup = {(f"s{i + 1}", f"s{j + 1}"): 0.5 * rng.standard_normal((1, 1))
            for i, j in [(0, 1), (1, 2), (2, 0), (1, 0)]}
    return Network(subs, coup)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_retrofit_spectrum_theorem_with_kalman_gains(seed):
    net = small_network(seed)
    rng = np.random.default_rng(seed)
    cov = {s.id: {"process": (0.1 + rng.uniform()) * np.eye(s.n), "sensor": rng.uniform(0.01, 1)}
           for s in net.subsystems}
    d = rl.design(net, "retrofit", noise_cov=cov)
    gains = d.gains
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), k):
            want = np.concatenate([np.linalg.eigvals(acl_by_hand(net, sub))] + [
                np.linalg.eigvals(net.subsystems[i].A + gains[net.ids[i]] @ net.subsystems[i].C)
                for i in sub])
            got = np.linalg.eigvals(observer(net, gains, subset=list(sub)).error_A)
            assert got.shape == want.shape
            cost = np.abs(got[:, None] - want[None, :])
            r, c = linear_sum_assignment(cost)
            assert np.max(cost[r, c] / np.maximum(1, np.abs(want[c]))) < 1e-8
    rep = verify_gains(net, gains, designs=("retrofit",), method="brute")
    assert rep["retrofit"].theorem_max_error < 1e-10
    for s in net.subsystems:
        np.testing.assert_allclose(rep["retrofit"].local_abscissa[s.id],
                                   np.max(np.linalg.eigvals(s.A + gains[s.id] @ s.C).real),
                                   rtol=1e-9, atol=1e-12)


# ================================================================ errors and options
def test_undetectable_and_unstabilisable_pairs_are_refused():
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(NotDetectableError, match="not detectable"):
        kalman_gain(A, [[0.0, 1.0]], W=1.0, V=1.0, subsystem="s1")
    # an integrator with no process noise: S = 0, K = 0, no stabilising solution
    with pytest.raises(InvalidOptionError, match="not stabilisable.*lambda = 0"):
        kalman_gain([[0.0]], [[1.0]], W=0.0, V=1.0, subsystem="s1")
    # an unstable mode without process noise is still stabilised: 2 S - S^2 = 0, S = 2
    g = kalman_gain([[1.0]], [[1.0]], W=0.0, V=1.0)
    np.testing.assert_allclose(g.P, [[2.0]], rtol=1e-10)
    np.testing.assert_allclose(g.H, [[-2.0]], rtol=1e-10)
    assert any("receives no process noise" in n for n in g.notes)


@pytest.mark.parametrize("W, V, match", [
    (np.eye(3), 1.0, r"subsystem 's1', process noise covariance W: expected shape \(2, 2\)"),
    (1.0, np.eye(2), r"subsystem 's1', sensor noise covariance V: expected shape \(1, 1\)"),
    (1.0, 0.0, "sensor noise covariance V: the sensor covariance must be positive definite"),
    (-np.eye(2), 1.0, "process noise covariance W: a covariance must be positive semidef"),
    ([[1.0, 2.0], [0.0, 1.0]], 1.0, "must be symmetric"),
    ([[1.0, float("nan")], [0.0, 1.0]], 1.0, "finite"),
])
def test_bad_covariances_name_the_subsystem_and_the_matrix(W, V, match):
    with pytest.raises(BadInputError, match=match):
        kalman_gain([[0.0, 1.0], [-1.0, -1.0]], [[1.0, 0.0]], W=W, V=V, subsystem="s1")


def test_resolve_refuses_unknown_ids_and_missing_matrices():
    net = rl.load_example("path6")
    with pytest.raises(InvalidOptionError, match="'s99' is not a subsystem"):
        resolve_noise_cov(net, {"s99": {"process": 1, "sensor": 1}})
    with pytest.raises(InvalidOptionError, match="subsystem 's1', sensor noise.*missing"):
        resolve_noise_cov(net, {"default": {"process": 1}})
    with pytest.raises(InvalidOptionError, match="unknown key 'Q'"):
        resolve_noise_cov(net, {"default": {"process": 1, "sensor": 1, "Q": 1}})
    with pytest.raises(InvalidOptionError, match="excludes"):
        rl.design(net, "retrofit", noise_cov={"default": {"process": 1, "sensor": 1}}, Q=2.0)


def test_default_design_is_unchanged_without_noise_cov():
    net = rl.load_example("path6")
    a = rl.design(net)
    b = rl.design(net, noise_cov={"default": {"process": 1.0, "sensor": 1.0}})
    # Q = W = I and R = V = I: the same Riccati equation, the same gains
    for k in a.gains:
        assert rel(b.gains[k], a.gains[k]) < 1e-8
    assert a.settings["method"] == "riccati" and "noise_cov" not in a.settings
    assert b.settings["noise_cov"] == {"default": {"process": 1.0, "sensor": 1.0}}


# ======================================================================== the CLI
def write(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj), encoding="utf-8")
    return path


def test_cli_noise_cov_good_file(tmp_path):
    doc = {"format": "retro-lmi/noise@1", "default": {"process": 1.0, "sensor": 0.1},
           "subsystems": {"s2": {"process": [[2.0, 0.0], [0.0, 1.0]], "sensor": [[0.5]]}}}
    f = write(tmp_path / "noise.json", doc)
    out = tmp_path / "gains.json"
    rc, stdout, stderr = invoke("design", PATH6, "--method", "retrofit", "--noise-cov", f,
                                "-o", out, "--json")
    assert rc == 0, stderr
    res = json.loads(stdout)
    assert res["settings"]["method"] == "kalman"
    assert any("Kalman-Bucy" in n for n in res["notes"])
    gains = read_gains(out)
    raw = json.loads(PATH6.read_text(encoding="utf-8"))
    for s in raw["subsystems"]:
        A, C = np.array(s["A"], dtype=float), np.array(s["C"], dtype=float)
        n, l_ = A.shape[0], C.shape[0]
        W = np.diag([2.0, 1.0]) if s["id"] == "s2" else np.eye(n)
        V = 0.5 * np.eye(l_) if s["id"] == "s2" else 0.1 * np.eye(l_)
        L, _, _ = control.lqe(A, np.eye(n), C, W, V)
        assert rel(np.asarray(gains[s["id"]]), -np.asarray(L)) < 1e-8


@pytest.mark.parametrize("doc, words", [
    ({"format": "retro-lmi/noise@1", "default": {"process": 1.0, "sensor": [[1.0, 0], [0, 1]]}},
     ["'s1'", "sensor noise covariance V", "(1, 1)"]),
    ({"format": "retro-lmi/noise@1", "subsystems": {"s4": {"process": [[1.0]], "sensor": 1}},
      "default": {"process": 1.0, "sensor": 1.0}}, ["'s4'", "process noise covariance W"]),
    ({"format": "retro-lmi/noise@1", "default": {"process": 1.0}}, ["'s1'", "sensor", "missing"]),
    ({"format": "retro-lmi/noise@1", "default": {"process": 1.0, "sensor": -1.0}},
     ["'s1'", "positive definite"]),
    ({"format": "retro-lmi/noise@9"}, ["retro-lmi/noise@1"]),
    ({"format": "retro-lmi/noise@1", "subsystems": {"nope": {"process": 1, "sensor": 1}}},
     ["'nope'"]),
])
def test_cli_noise_cov_bad_files_exit_2(tmp_path, doc, words):
    f = write(tmp_path / "noise.json", doc)
    rc, stdout, stderr = invoke("design", PATH6, "--noise-cov", f, "-o", tmp_path / "g.json")
    line = assert_bad_input(rc, stdout, stderr)
    for w in words:
        assert w in line, line
    assert not (tmp_path / "g.json").exists()


def test_cli_noise_cov_not_json_missing_and_clashes(tmp_path):
    f = tmp_path / "noise.json"
    f.write_text("{not json", encoding="utf-8")
    assert_bad_input(*invoke("design", PATH6, "--noise-cov", f))
    assert_bad_input(*invoke("design", PATH6, "--noise-cov", tmp_path / "missing.json"))
    good = write(tmp_path / "ok.json", {"format": "retro-lmi/noise@1",
                                        "default": {"process": 1, "sensor": 1}})
    line = assert_bad_input(*invoke("design", PATH6, "--noise-cov", good, "--lqr-q", "2"))
    assert "--noise-cov" in line and "--lqr-q" in line
    line = assert_bad_input(*invoke("design", PATH6, "--noise-cov", good, "--decay", "1"))
    assert "--decay" in line
    line = assert_bad_input(*invoke("design", PATH6, "--method", "naive", "--noise-cov", good))
    assert "--noise-cov" in line


def test_the_documented_noise_file_designs_path6():
    """The JSON example of docs/pages/cli.md is a valid covariance file for path6."""
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "pages" / "cli.md").read_text(
        encoding="utf-8")
    block = next(b for b in re.findall(r"```json\n(.*?)```", text, re.S)
                 if "retro-lmi/noise@1" in b)
    d = rl.design(rl.load_example("path6"), noise_cov=json.loads(block))
    assert d.settings["method"] == "kalman" and len(d.gains) == 6
