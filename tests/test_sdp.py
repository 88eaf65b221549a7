"""The sparse SDP builder (retro_lmi.sdp) against cvxpy + CLARABEL, and the direct
Lyapunov form built on it."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp

from retro_lmi.exceptions import InfeasibleError, InvalidOptionError
from retro_lmi.generators import random_network
from retro_lmi.lmi import block_lyapunov_clarabel
from retro_lmi.sdp import SparseSDP

cp = pytest.importorskip("cvxpy")


def _random_problem(seed: int):
    """Blocks V_t >= I, one or two random cones made strictly feasible at V = 2 I,
    objective sum trace(W_t V_t) with W_t positive definite (so bounded)."""
    rng = np.random.default_rng(seed)
    T = int(rng.integers(1, 4))
    sizes = [int(rng.integers(1, 4)) for _ in range(T)]
    weights = []
    for b in sizes:
        G = rng.standard_normal((b, b))
        weights.append(G @ G.T + 0.5 * np.eye(b))
    cones = []
    for _ in range(int(rng.integers(1, 3))):
        d = int(rng.integers(1, 6))
        terms = []
        for t, b in enumerate(sizes):
            if rng.random() < 0.3 and terms:
                continue
            L = sp.random(b, d, density=0.6, random_state=rng) \
                + sp.csr_matrix((np.ones(1), ([0], [int(rng.integers(d))])), shape=(b, d))
            R = sp.random(b, d, density=0.6, random_state=rng, data_rvs=rng.standard_normal)
            terms.append((t, sp.csr_matrix(L), sp.csr_matrix(R)))
        S2 = sum(2 * (L.T @ R + R.T @ L).toarray() for _, L, R in terms)
        C = -S2 + np.eye(d) + 0.1 * rng.standard_normal((d, d))
        cones.append((terms, (C + C.T) / 2))
    return sizes, weights, cones


def _solve_builder(sizes, weights, cones):
    sdp = SparseSDP()
    ts = [sdp.add_block(b, weight=W) for b, W in zip(sizes, weights, strict=True)]
    for terms, C in cones:
        sdp.add_cone([(ts[t], L, R) for t, L, R in terms], sp.csr_matrix(C))
    for t in ts:
        sdp.add_lower_bound(t, 1.0)
    return sdp.solve()


def _solve_cvxpy(sizes, weights, cones):
    V = [cp.Variable((b, b), symmetric=True) for b in sizes]
    cons = [v >> np.eye(v.shape[0]) for v in V]
    for terms, C in cones:
        expr = C
        for t, L, R in terms:
            Ld, Rd = L.toarray(), R.toarray()
            expr = expr + Ld.T @ V[t] @ Rd + Rd.T @ V[t] @ Ld
        cons.append((expr + expr.T) / 2 >> 0)
    obj = sum(cp.trace(W @ v) for W, v in zip(weights, V, strict=True))
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="CLARABEL")
    return prob


@pytest.mark.parametrize("seed", range(40))
def test_builder_agrees_with_cvxpy(seed):
    sizes, weights, cones = _random_problem(seed)
    prob = _solve_cvxpy(sizes, weights, cones)
    assert prob.status == "optimal"
    res = _solve_builder(sizes, weights, cones)
    assert res.status in ("optimal", "optimal_inaccurate")
    assert res.objective == pytest.approx(prob.value, rel=1e-6, abs=1e-6)
    # the answer satisfies every cone (numpy, independent of the vectorisation)
    for terms, C in cones:
        S = C + sum((L.T @ sp.csr_matrix(res.blocks[t]) @ R
                     + R.T @ sp.csr_matrix(res.blocks[t]) @ L).toarray() for t, L, R in terms)
        assert np.linalg.eigvalsh((S + S.T) / 2)[0] > -1e-6
    for V in res.blocks:
        assert np.allclose(V, V.T)
        assert np.linalg.eigvalsh(V)[0] > 1 - 1e-6


@pytest.mark.parametrize("seed", range(10))
def test_block_row_cone_agrees_with_cvxpy(seed):
    """(A + a I)^T P + P (A + a I) <= -eps I, P block diagonal, min trace P."""
    rng = np.random.default_rng(100 + seed)
    sizes = [int(rng.integers(1, 4)) for _ in range(int(rng.integers(2, 5)))]
    n = sum(sizes)
    A = -2.0 * np.eye(n) + 0.4 * rng.standard_normal((n, n)) * (rng.random((n, n)) < 0.5)
    a, eps = 0.1, 0.5
    offs = np.concatenate([[0], np.cumsum(sizes)])
    sdp = SparseSDP()
    ts = [sdp.add_block(b, trace_weight=1.0) for b in sizes]
    sdp.add_block_row_cone(ts, offs[:-1], -sp.csr_matrix(A + a * np.eye(n)),
                           -eps * np.eye(n))
    for t in ts:
        sdp.add_lower_bound(t)
    res = sdp.solve()
    P = [cp.Variable((b, b), symmetric=True) for b in sizes]
    Pf = cp.bmat([[P[i] if i == j else np.zeros((sizes[i], sizes[j]))
                   for j in range(len(sizes))] for i in range(len(sizes))])
    As = A + a * np.eye(n)
    X = As.T @ Pf + Pf @ As
    prob = cp.Problem(cp.Minimize(sum(cp.trace(p) for p in P)),
                      [p >> np.eye(p.shape[0]) for p in P] + [(X + X.T) / 2 << -eps * np.eye(n)])
    prob.solve(solver="CLARABEL")
    if prob.status != "optimal":
        with pytest.raises(InfeasibleError):
            sdp.solve()
        return
    assert res.objective == pytest.approx(prob.value, rel=1e-6)


def test_block_row_cone_with_extra_terms_and_uncovered_coordinates():
    # 2 x 2 cone: P on coordinate 0 only, plus a free 1 x 1 block on coordinate 1
    sdp = SparseSDP()
    p = sdp.add_block(1, trace_weight=1.0)
    q = sdp.add_block(1, trace_weight=1.0)
    e1 = sp.csr_matrix(np.array([[0.0, 1.0]]))
    sdp.add_block_row_cone([p], [0], [[1.0, 0.0], [0.0, 5.0]], -np.eye(2),
                           terms=[(q, e1, 0.5 * e1)])
    res = sdp.solve()
    # 2 p - 1 >= 0 and q - 1 >= 0 (the 5 on the uncovered coordinate is not used)
    assert res.blocks[0][0, 0] == pytest.approx(0.5, abs=1e-6)
    assert res.blocks[1][0, 0] == pytest.approx(1.0, abs=1e-6)


def _lyapunov_cvxpy(acl, sizes, eps):
    P = [cp.Variable((b, b), symmetric=True) for b in sizes]
    k = len(sizes)
    Pf = cp.bmat([[P[i] if i == j else np.zeros((sizes[i], sizes[j])) for j in range(k)]
                  for i in range(k)])
    X = acl.T @ Pf + Pf @ acl
    prob = cp.Problem(cp.Minimize(sum(cp.trace(p) for p in P)),
                      [p >> np.eye(p.shape[0]) for p in P]
                      + [(X + X.T) / 2 << -eps * np.eye(acl.shape[0])])
    prob.solve(solver="CLARABEL")
    return prob, [p.value for p in P]


@pytest.mark.parametrize("seed", range(4))
def test_block_lyapunov_clarabel_agrees_with_cvxpy(seed):
    net = random_network(nx.random_labeled_tree(8, seed=seed), order=2, coupling=0.1,
                         seed=seed)
    st = net.stacked
    acl = st["A"] + st["L"] @ st["M"] @ st["W"]
    sizes = [s.n for s in net.subsystems]
    blocks, status = block_lyapunov_clarabel(sp.csr_matrix(acl), sizes, 1.0)
    prob, ref = _lyapunov_cvxpy(acl, sizes, 1.0)
    assert status == "optimal" and prob.status == "optimal"
    assert sum(np.trace(b) for b in blocks) == pytest.approx(prob.value, rel=1e-6)
    for b, r in zip(blocks, ref, strict=True):
        assert np.allclose(b, r, atol=1e-4)


def test_block_lyapunov_clarabel_infeasible_raises():
    with pytest.raises(RuntimeError, match="CLARABEL status"):
        block_lyapunov_clarabel(np.eye(2), [1, 1], 1.0)


def test_infeasible_and_bad_input():
    sdp = SparseSDP()
    t = sdp.add_block(1)
    sdp.add_cone([(t, [[1.0]], [[-0.5]])], [[-1.0]])      # -v - 1 >= 0
    sdp.add_lower_bound(t, 0.0)                           # v >= 0
    with pytest.raises(InfeasibleError):
        sdp.solve()
    with pytest.raises(InvalidOptionError):
        sdp.add_block(0)
    with pytest.raises(InvalidOptionError):
        sdp.add_cone([(5, [[1.0]], [[1.0]])])
    with pytest.raises(InvalidOptionError):
        sdp.add_cone([(t, [[1.0, 0.0]], [[1.0]])])
    with pytest.raises(InvalidOptionError):
        sdp.add_cone([(t, [[1.0]], [[1.0]])], np.eye(2))
    with pytest.raises(InvalidOptionError):
        sdp.add_cone([])
    with pytest.raises(InvalidOptionError):
        sdp.add_block_row_cone([t], [1], np.eye(1))
    with pytest.raises(InvalidOptionError):
        SparseSDP().solve()
