"""Discrete-time certificates of Assumption 1 beyond the Stein inequality: the aggregate
(vector Lyapunov, ``rho(G) < 1``) certificate, the dissipativity certificate (algebraic
loops allowed) and the compositional dissipativity certificate, with their evidence
re-checked by the independent audit.

Every verdict is compared with an independent numpy enumeration of the spectral radii
of the sub-networks (or, on large networks, of a random sample of connected ones and of
the proof's inequalities recomputed here)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from cli_helpers import invoke
from test_discrete import _enumerated, _random_discrete

import retro_lmi as rl
from retro_lmi.auditor import audit
from retro_lmi.evidence import build_certificate, system_sha256
from retro_lmi.generators import passive_network, random_tree_network
from retro_lmi.io import system_to_dict, write_system
from retro_lmi.resilience.bounds import compositional_bound
from retro_lmi.resilience.certificates import dissipativity_certificate, shifted_network
from retro_lmi.resilience.compositional import (
    aggregate_certificate,
    compositional_certificate,
    local_matrices,
)
from retro_lmi.resilience.routes import _compositional_route
from retro_lmi.system import Network, Subsystem


def _rho(net: Network, subset) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(net.subnetwork(list(subset)).A_cl))))


def _connected_subsets(net: Network, count: int, seed: int):
    """Random connected sets of subsystems (grown along the coupling graph)."""
    rng = np.random.default_rng(seed)
    nbrs: dict[int, set[int]] = {k: set() for k in range(net.N)}
    index = net.index
    for (to, frm) in net.couplings:
        i, j = index[to], index[frm]
        if i != j:
            nbrs[i].add(j)
            nbrs[j].add(i)
    for _ in range(count):
        size = int(rng.integers(1, 12))
        start = int(rng.integers(net.N))
        got, edge = {start}, set(nbrs[start])
        while len(got) < size and edge:
            k = int(rng.choice(sorted(edge)))
            got.add(k)
            edge |= nbrs[k]
            edge -= got
        yield sorted(got)


# ----------------------------------------------------------------- aggregate
@pytest.mark.parametrize("seed", range(8))
def test_aggregate_radius_bound_holds_on_every_subnetwork(seed):
    """Where it holds, 1 - beta bounds the spectral radius of every sub-network (all 2^8
    - 1 of them, by numpy); its local inequalities hold in numpy, recomputed here."""
    T = (0.02, 0.1, 0.3, 0.6)[seed % 4]
    net = rl.discretize(random_tree_network(8, seed=seed), T)
    c = aggregate_certificate(net)
    assert c.holds, c.reason
    worst = max(_rho(net, S) for r in range(1, 9) for S in itertools.combinations(range(8), r))
    assert worst <= 1.0 - c.beta + 1e-12
    Ahat = local_matrices(net, tuple(range(8)), 0.0)
    for t, P in enumerate(c.P):
        gap = c.mu[t] ** 2 * P - Ahat[t].T @ P @ Ahat[t]
        assert np.linalg.eigvalsh(gap)[0] >= -1e-12 * np.linalg.norm(P)
    subs = net.subsystems
    for i, j, g in c.gamma:
        K = subs[i].L @ net.couplings[(subs[i].id, subs[j].id)] @ subs[j].W
        gap = g * g * c.P[j] - K.T @ c.P[i] @ K
        assert np.linalg.eigvalsh(gap)[0] >= -1e-12 * np.linalg.norm(c.P[j])
    G = np.diag(c.mu)
    for i, j, g in c.gamma:
        G[i, j] = g
    # rho(G) < 1: the comparison system contracts, and d proves it
    assert max(abs(np.linalg.eigvals(G))) < 1.0
    assert np.all(G @ c.d <= (1.0 - c.beta) * c.d * (1 + 1e-12))


@pytest.mark.parametrize("seed", range(16))
def test_aggregate_never_proves_an_unstable_network(seed):
    net = _random_discrete(seed)
    holds, worst = _enumerated(net)
    c = aggregate_certificate(net)
    if c.holds:
        assert holds and worst <= -c.beta + 1e-12
    if not holds:
        assert not c.holds


def test_aggregate_contraction_margin_is_the_decay():
    """Two scalar units a = 0.5 coupled by 0.2 both ways: G = [[0.5, 0.2], [0.2, 0.5]],
    rho(G) = 0.7, so the aggregate certificate proves exactly rho <= 0.7 (the pair's
    spectral radius is 0.7 too: here the bound is tight)."""
    s = [Subsystem(k, [[0.5]], [[1.0]], [[1.0]], [[1.0]]) for k in "abc"]
    net = Network(s, {("a", "b"): [[0.2]], ("b", "a"): [[0.2]], ("b", "c"): [[0.2]],
                      ("c", "b"): [[0.2]]}, dt=0.1)
    c = aggregate_certificate(net, iterations=30)
    true = 0.5 + 0.2 * math.sqrt(2)   # the path of three: 0.5 + 0.2 * 2 cos(pi / 4)
    assert abs(_rho(net, [0, 1, 2]) - true) < 1e-12
    assert c.holds and abs((1 - c.beta) - true) < 1e-6
    assert aggregate_certificate(net, decay=1 - true - 1e-3).holds
    assert not aggregate_certificate(net, decay=1 - true + 1e-3).holds
    assert not aggregate_certificate(net, decay=1.0).holds


# ----------------------------------------------------------------- dissipativity
@pytest.mark.parametrize("seed", range(12))
def test_dissipativity_with_algebraic_loops_against_the_enumeration(seed):
    """Z != 0: the Stein certificate does not apply; the dissipativity certificate, where
    it holds at contraction margin a, means every sub-network has rho < 1 - a."""
    net = _random_discrete(seed, loops=True)
    holds, worst = _enumerated(net)
    c = dissipativity_certificate(net)
    if not holds:
        assert not c.holds
        return
    assert c.holds, c.reason   # these nets are certified (measured: every holding seed)
    # above the true margin no certificate can hold
    assert not dissipativity_certificate(net, decay=-worst + 1e-3).holds


def test_shifted_network_scales_every_subnetwork_in_discrete_time():
    net = _random_discrete(3, loops=True)
    a = 0.3
    sh = shifted_network(net, a)
    assert sh.dt == net.dt
    for S in ([0], [1, 2], [0, 2, 4], list(range(net.N))):
        assert np.allclose(sh.subnetwork(S).A_cl, net.subnetwork(S).A_cl / (1 - a),
                           atol=1e-13)


def test_dissipativity_route_writes_audited_evidence(tmp_path):
    net = _random_discrete(1, loops=True)
    holds, worst = _enumerated(net)
    assert holds
    path = tmp_path / "c.json"
    rep = rl.check(net, "certificate", certificate=path)
    assert rep.holds and rep.decided_by == "dissipativity certificate"
    assert 0 <= rep.certified_margin <= -worst + 1e-9
    sysd = system_to_dict(net)
    cert = json.loads(path.read_text())
    assert {p["evidence"]["kind"] for p in cert["parts"]} == {"discrete_dissipativity"}
    assert audit(sysd, cert).status == "valid"
    bad = json.loads(path.read_text())
    ev = bad["parts"][0]["evidence"]
    ev["decay"] = min(0.99, -worst + 0.05)   # claims more contraction than there is
    bad["certified_margin"] = None
    assert audit(sysd, bad).status == "invalid"
    wrong = json.loads(path.read_text())
    wrong["parts"][0]["evidence"]["kind"] = "dissipativity"   # continuous meaning
    assert audit(sysd, wrong).status == "invalid"


# ----------------------------------------------------------------- compositional
def test_compositional_certificate_on_a_sampled_passive_network():
    """Sampled lossless interconnection of passive units: the aggregate certificate
    fails (rho(G) >= 1), the discrete compositional one holds at a small period; where
    it holds, every sub-network's radius is < 1 - decay (numpy, all 255)."""
    net = rl.discretize(passive_network(8, seed=0), 0.01)
    assert not aggregate_certificate(net).holds
    c = compositional_certificate(net)
    assert c.holds, c.reason
    worst = max(_rho(net, S) for r in range(1, 9) for S in itertools.combinations(range(8), r))
    assert worst < 1.0 - c.decay
    r = compositional_bound(net, range(8))
    assert r.holds and r.evidence["kind"] == "discrete_compositional"
    rep = _compositional_route(net, 0.0, math.inf, [], 0.0)
    assert rep is not None and rep.holds
    sysd = system_to_dict(net)
    cert = build_certificate(net, rep, margin=0.0)
    assert audit(sysd, cert).status == "valid"
    cert["parts"][0]["evidence"]["tau"]["s1"] *= 100.0
    assert audit(sysd, cert).status == "invalid"


def test_compositional_certificate_refuses_an_unstable_sampled_network():
    net = rl.discretize(passive_network(8, seed=0, unstable=[2]), 0.01)
    assert not _enumerated(net)[0]
    assert not compositional_certificate(net).holds
    assert not aggregate_certificate(net).holds


# ----------------------------------------------------------------- large networks
def test_large_discrete_network_is_certified_compositionally_and_audited(tmp_path):
    """N = 600 (1200 states): the certificate route goes compositional; the aggregate
    evidence is audited exactly; random connected sub-networks obey the bound."""
    net = rl.discretize(random_tree_network(600, seed=4), 0.05)
    path = tmp_path / "c.json"
    rep = rl.check(net, "certificate", certificate=path)
    assert rep.holds and isinstance(rep.decided_by, list)
    assert {r["by"] for r in rep.decided_by} == {"aggregate certificate"}
    bound = 1.0 - rep.certified_margin
    for S in _connected_subsets(net, 60, seed=1):
        assert _rho(net, S) <= bound + 1e-12
    write_system(tmp_path / "s.json", net)
    rc, out, _ = invoke("audit", tmp_path / "s.json", path)
    assert rc == 0, out
    cert = json.loads(path.read_text())
    ev = cert["parts"][0]["evidence"]
    assert ev["kind"] == "discrete_aggregate"
    first = next(iter(ev["d"]))
    forged = json.loads(path.read_text())
    forged["parts"][0]["evidence"]["d"][first] *= 1e-3    # breaks the row test
    assert audit(system_to_dict(net), forged).status == "invalid"
    # the same evidence read with its continuous meaning, and on the continuous system
    cont = json.loads(path.read_text())
    cont["parts"][0]["evidence"]["kind"] = "aggregate"
    assert audit(system_to_dict(net), cont).status == "invalid"
    cnet = random_tree_network(600, seed=4)
    other = dict(json.loads(path.read_text()))
    other["system"] = {"sha256": system_sha256(cnet)}
    assert audit(system_to_dict(cnet), other).status == "invalid"


def test_cli_check_certificate_and_audit_on_a_discrete_network(tmp_path):
    net = _random_discrete(2, loops=True)
    write_system(tmp_path / "s.json", net)
    rc, out, err = invoke("check", tmp_path / "s.json", "--method", "certificate",
                          "--certificate", tmp_path / "c.json", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["time_base"] == "discrete" and doc["verdict"] == "holds"
    rc, out, _ = invoke("audit", tmp_path / "s.json", tmp_path / "c.json")
    assert rc == 0, out


def test_stein_certificate_direct_and_through_cvxpy_and_its_memory_guard():
    """The direct CLARABEL Stein SDP and the cvxpy form (SCS) both prove the radius bound
    the enumeration confirms; a memory limit below the estimate skips the solve."""
    from retro_lmi.resilience.certificates import stein_certificate, stein_sdp_bytes

    net = rl.discretize(random_tree_network(9, seed=2), 0.05)
    worst = max(_rho(net, S) for r in range(1, 10) for S in itertools.combinations(range(9), r))
    for solver in (None, "SCS"):
        c = stein_certificate(net, solver=solver)
        assert c.holds, (solver, c.reason)
        assert worst - 1.0 <= c.decay_bound < 0
    need = stein_sdp_bytes(net)
    skipped = stein_certificate(net, max_memory=0.5 * need)
    assert not skipped.holds and skipped.status == "skipped_memory"
    assert "max_memory" in skipped.reason


# ----------------------------------------------------------------- audit: ties
def test_audit_decides_radius_ties_on_the_circle_exactly():
    """rho(A) <= 1 - c with eigenvalues exactly on the circle: permutation matrices
    (roots of unity), a Pythagorean rotation (3/5 +- 4/5 i), Jordan-free +-r; a Jordan
    block on the circle has rho = 1 too (<= holds, < does not); against numpy where
    the gap is clear."""
    from flint import fmpq, fmpq_mat

    from retro_lmi.auditor import _radius_at_most, _schur

    def q(rows):
        return fmpq_mat([[fmpq(*x) if isinstance(x, tuple) else fmpq(x) for x in r]
                         for r in rows])

    cyc = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    rot = [[(3, 5), (-4, 5)], [(4, 5), (3, 5)]]
    half = [[(1, 2), 0], [0, (-1, 2)]]
    jordan = [[1, 1], [0, 1]]
    for rows, c in ((cyc, 0), (rot, 0), (half, (1, 2)), (jordan, 0)):
        cc = fmpq(*c) if isinstance(c, tuple) else fmpq(c)
        assert _radius_at_most(q(rows), cc) is True
        assert not _schur(q(rows), cc)
    # just outside: rho = 1 + 1/10^6 (a scaled rotation), and a real root 2 with 1/2
    big = [[(3, 5), (-4, 5)], [(4, 5), (3, 5)]]
    assert _radius_at_most(q(big) * fmpq(1000001, 1000000), fmpq(0)) is False
    assert _radius_at_most(q([[2, 0], [0, (1, 2)]]), fmpq(0)) is False
    # a palindromic factor with roots off the circle (2 and 1/2: z^2 - 5/2 z + 1)
    assert _radius_at_most(q([[(5, 2), -1], [1, 0]]), fmpq(0)) is False
    rng = np.random.default_rng(0)
    for _ in range(60):
        n = int(rng.integers(1, 6))
        A = rng.integers(-3, 4, (n, n)) / 4.0
        rho = max(abs(np.linalg.eigvals(A)))
        for c in (0.0, 0.25, -0.5):
            r = 1 - c
            if r <= 0 or abs(rho - r) < 1e-6:
                continue
            got = _radius_at_most(q([[(int(x * 4), 4) for x in row] for row in A]),
                                  fmpq(int(c * 4), 4))
            assert got is bool(rho < r), (A, c, rho)
