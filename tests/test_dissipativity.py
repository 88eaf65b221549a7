"""The dissipativity certificate: never a false 'holds', and its matrices re-checked."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from retro_lmi.generators import fragile_triangle, random_network
from retro_lmi.resilience import check_assumption1, check_brute_force, dissipativity_certificate
from retro_lmi.system import block_diag


def _recheck(net, cert) -> None:
    """Independent numpy check of the dissipation and coupling inequalities."""
    for k, s in enumerate(net.subsystems):
        P, Q, S, R = cert.P[k], cert.Q[k], cert.S[k], cert.R[k]
        # random (x, v): xdot' P x + x' P xdot - s(v, w) < 0
        rng = np.random.default_rng(k)
        for _ in range(50):
            x = rng.standard_normal(s.n)
            v = rng.standard_normal(s.p)
            w = s.W @ x + s.Z @ v
            dV = 2 * x @ P @ (s.A @ x + s.L @ v)
            supply = v @ Q @ v + 2 * v @ S @ w + w @ R @ w
            assert dV - supply < 0
        assert np.linalg.eigvalsh(P).min() > 0
    M = net.stacked["M"]
    Qb, Sb, Rb = block_diag(cert.Q), block_diag(cert.S), block_diag(cert.R)
    G = M.T @ Qb @ M + M.T @ Sb + Sb.T @ M + Rb
    assert np.linalg.eigvalsh((G + G.T) / 2).max() < 0


@pytest.mark.parametrize("seed", range(3))
def test_never_a_false_holds(seed):
    rng = np.random.default_rng(seed)
    claims = 0
    for k in range(25):
        n = int(rng.integers(2, 6))
        g = [nx.path_graph(n), nx.cycle_graph(n), nx.complete_graph(n),
             nx.DiGraph([(i, (i + 1) % n) for i in range(n)])][k % 4]
        net = random_network(g, order=int(rng.integers(1, 3)),
                             coupling=float(rng.choice([0.1, 0.4, 1.0])),
                             algebraic=float(rng.choice([0.0, 0.5])), feedthrough=0.5, rng=rng)
        cert = dissipativity_certificate(net)
        if cert.holds:
            claims += 1
            assert check_brute_force(net).holds
            _recheck(net, cert)
    assert claims > 0


def test_no_claim_on_a_fragile_network():
    assert not dissipativity_certificate(fragile_triangle()).holds
    r = check_assumption1(fragile_triangle(), method="certificate")
    assert r.method == "exact" and not r.holds


def test_grid_with_algebraic_loops():
    pytest.importorskip("pandapower")
    from retro_lmi.grids import cigre_lv_five

    net = cigre_lv_five().network
    assert net.has_algebraic_loops
    cert = dissipativity_certificate(net)
    assert cert.holds
    _recheck(net, cert)
    r = check_assumption1(net, method="certificate")
    assert r.method == "certificate" and r.holds
