"""Assumption 1: the exact check against brute force and a per-subset numpy oracle."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest

from retro_lmi.generators import (
    fragile_triangle,
    ill_posed_triangle,
    radial_feeder,
    random_network,
)
from retro_lmi.resilience import (
    check_assumption1,
    check_brute_force,
    check_exact,
    lyapunov_certificate,
)
from retro_lmi.system import Network, Subsystem


def oracle(net: Network, margin: float = 1e-9) -> dict:
    """Literal 2^N - 1 loop, each A_cl(I) solved on its own with numpy."""
    st = net.stacked
    worst, values, unstable, ill = -np.inf, [], [], []
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), k):
            ix = net.signal_indices(sub, "n")
            iv = net.signal_indices(sub, "p")
            iw = net.signal_indices(sub, "q")
            A = st["A"][np.ix_(ix, ix)]
            L = st["L"][np.ix_(ix, iv)]
            W = st["W"][np.ix_(iw, ix)]
            Z = st["Z"][np.ix_(iw, iv)]
            M = st["M"][np.ix_(iv, iw)]
            phi = np.eye(len(iw)) - Z @ M
            if len(iw) and np.linalg.cond(phi) > 1e10:
                ill.append(sub)
                continue
            acl = A + L @ M @ (np.linalg.solve(phi, W) if len(iw) else W)
            a = np.linalg.eigvals(acl).real.max()
            values.append((sub, a))
            worst = max(worst, a)
            if a >= -margin:
                unstable.append((sub, a))
    # documented rule: largest abscissa rounded to 9 decimals, fewest members, first
    top = max((round(a, 9) for _, a in values), default=None)
    worst_sets = [sb for sb, a in values if round(a, 9) == top]
    smallest = None
    if unstable:
        kmin = min(len(s) for s, _ in unstable)
        smallest = [s for s, _ in unstable if len(s) == kmin]
    return {"worst": worst, "worst_sets": worst_sets, "unstable": unstable,
            "smallest": smallest, "ill": ill}


def _names(net: Network, sub) -> list[str]:
    return [net.ids[k] for k in sub]


def _graphs(rng: np.random.Generator, n: int) -> list[nx.Graph | nx.DiGraph]:
    seed = int(rng.integers(1 << 30))
    return [
        nx.path_graph(n),
        nx.star_graph(n - 1),
        nx.cycle_graph(n),
        nx.DiGraph([(k, (k + 1) % n) for k in range(n)]),
        nx.gnp_random_graph(n, 0.5, seed=seed),
        nx.gnp_random_graph(n, 0.35, seed=seed, directed=True),
        nx.complete_graph(n),
        nx.random_labeled_tree(n, seed=seed) if n > 1 else nx.empty_graph(1),
    ]


def _pool(count: int, seed: int, **kw) -> list[Network]:
    rng = np.random.default_rng(seed)
    nets = []
    while len(nets) < count:
        n = int(rng.integers(2, 7))
        for g in _graphs(rng, n):
            if len(nets) >= count:
                break
            coupling = float(rng.choice([0.2, 0.6, 1.2]))
            order = [int(x) for x in rng.integers(1, 3, size=n)]
            nets.append(random_network(g, order=order, coupling=coupling, rng=rng, **kw))
    return nets


def _assert_agree(net: Network) -> dict:
    ex = check_exact(net)
    bf = check_brute_force(net)
    ref = oracle(net)
    for r in (ex, bf):
        assert r.holds == (not ref["unstable"] and not ref["ill"])
        assert r.well_posed == (not ref["ill"])
        if r.method == "brute":
            assert r.n_ill_posed == len(ref["ill"])
        else:  # the exact check lists the strongly connected ill-posed subsets
            g = net.graph
            assert r.n_ill_posed == sum(1 for s in ref["ill"]
                                        if nx.is_strongly_connected(g.subgraph(s)))
        if np.isfinite(ref["worst"]):
            np.testing.assert_allclose(r.worst_abscissa, ref["worst"], rtol=1e-8, atol=1e-10)
            assert r.worst_subset == _names(net, min(ref["worst_sets"],
                                                      key=lambda s: (len(s), s)))
        if ref["smallest"] is None:
            assert r.smallest_unstable is None
        else:
            assert r.smallest_unstable in [_names(net, s) for s in ref["smallest"]]
    assert bf.n_ill_posed == len(ref["ill"])
    assert bf.n_unstable == len(ref["unstable"])
    assert bf.subsets_checked == 2**net.N - 1
    assert ex.subsets_checked <= bf.subsets_checked
    # every ill-posed subset found by brute force contains an ill-posed strongly
    # connected set listed by the exact check
    exact_ill = [set(s) for s in ex.ill_posed_subsets]
    for s in bf.ill_posed_subsets:
        assert any(e <= set(s) for e in exact_ill)
    assert ex.smallest_unstable == bf.smallest_unstable
    return ref


@pytest.mark.parametrize("seed", range(5))
def test_exact_agrees_with_brute_force_random(seed):
    nets = _pool(40, seed)
    outcomes = [_assert_agree(n) for n in nets]
    # the pool is not trivial: both verdicts occur
    holds = [not o["unstable"] for o in outcomes]
    assert any(holds) and not all(holds)


@pytest.mark.parametrize("seed", range(3))
def test_exact_agrees_with_brute_force_algebraic_loops(seed):
    nets = _pool(40, 100 + seed, algebraic=0.6, feedthrough=0.8)
    for n in nets:
        assert n.has_algebraic_loops
        _assert_agree(n)


def test_pool_contains_fragile_networks():
    """Full network and every single subsystem stable, some larger subset not."""
    found = 0
    for seed in range(10):
        for net in _pool(40, 200 + seed):  # 400 random networks
            ref = oracle(net)
            full = net.subnetwork().spectral_abscissa()
            singles = max(net.subnetwork([k]).spectral_abscissa() for k in range(net.N))
            if full < 0 and singles < 0 and ref["unstable"]:
                found += 1
                r = check_exact(net)
                assert not r.holds
                assert 1 < len(r.smallest_unstable) < net.N
    assert found >= 3


def _partially_ill_posed(rng: np.random.Generator, n: int) -> Network:
    """A path of scalar subsystems where one adjacent pair has det(I - Z M) = 0 exactly
    (powers of two, so that the product is exact in floating point)."""
    z = rng.choice([0.5, 1.0, 2.0], size=n)
    subs = [Subsystem(f"s{k + 1}", [[-1.0 - rng.uniform()]], [[rng.normal()]], [[1.0]],
                      [[1.0]], Z=[[z[k]]]) for k in range(n)]
    cpl = {}
    for k in range(n - 1):
        a = rng.uniform(0.2, 0.6)
        cpl[(f"s{k + 1}", f"s{k + 2}")] = [[a]]
        cpl[(f"s{k + 2}", f"s{k + 1}")] = [[rng.uniform(0.2, 0.6)]]
    j = int(rng.integers(0, n - 1))
    m = float(rng.choice([0.25, 0.5]))
    cpl[(f"s{j + 1}", f"s{j + 2}")] = [[m]]
    cpl[(f"s{j + 2}", f"s{j + 1}")] = [[1.0 / (z[j] * m * z[j + 1])]]
    return Network(tuple(subs), cpl)


@pytest.mark.parametrize("seed", range(20))
def test_ill_posed_only_on_some_subsets(seed):
    rng = np.random.default_rng(seed)
    net = _partially_ill_posed(rng, int(rng.integers(3, 7)))
    ref = _assert_agree(net)
    assert ref["ill"]
    assert len(ref["ill"]) < 2**net.N - 1
    r = check_exact(net)
    assert not r.well_posed and not r.holds


def test_named_examples():
    r = check_exact(fragile_triangle())
    assert not r.holds and r.smallest_unstable == ["s1", "s2"]
    np.testing.assert_allclose(r.worst_abscissa, 1.0, rtol=1e-12, atol=1e-12)
    r = check_exact(ill_posed_triangle())
    assert r.ill_posed_subsets == [["s1", "s2"], ["s2", "s3"]]
    assert check_exact(radial_feeder(8)).holds


def test_radial_feeder_counts_closed_form():
    net = radial_feeder(30)
    r = check_exact(net)
    assert r.subsets_checked == 30 * 31 // 2
    assert r.subsets_total == 2**30 - 1
    assert r.holds


@pytest.mark.parametrize("seed", range(4))
def test_certificate_never_claims_false(seed):
    claims = 0
    for net in _pool(30, 300 + seed):
        cert = lyapunov_certificate(net)
        if cert.holds:
            claims += 1
            assert check_brute_force(net).holds
            # the bound covers every sub-network
            bound = cert.decay_bound
            assert check_exact(net).worst_abscissa <= bound + 1e-9
            # independent re-check of the certificate itself
            P = np.zeros((net.dims["n"],) * 2)
            off = net.offsets["n"]
            for k, b in enumerate(cert.P):
                P[off[k]:off[k + 1], off[k]:off[k + 1]] = b
            acl = net.subnetwork().A_cl
            assert np.linalg.eigvalsh(acl.T @ P + P @ acl).max() < 0
            assert np.linalg.eigvalsh(P).min() > 0
    assert claims > 0


def test_lyapunov_not_applicable_with_algebraic_loops():
    net = random_network(nx.path_graph(3), algebraic=0.5, seed=1)
    cert = lyapunov_certificate(net)
    assert not cert.applicable and not cert.holds
    r = check_assumption1(net, method="certificate")
    # the dissipativity certificate covers algebraic loops and decides this network
    assert r.method == "certificate" and r.decided_by == "dissipativity certificate"
    assert r.verdict == "holds" and "dissipativity" in r.notes[0]
    assert check_brute_force(net).verdict == "holds"


def test_certificate_fails_falls_back_to_exact():
    r = check_assumption1(fragile_triangle(), method="certificate")
    assert r.method == "exact" and not r.holds


def test_jobs_parallel_identical():
    net = radial_feeder(25)
    a = check_exact(net, jobs=1)
    b = check_exact(net, jobs=2)
    assert (a.holds, a.worst_subset, a.worst_abscissa, a.subsets_checked) == \
        (b.holds, b.worst_subset, b.worst_abscissa, b.subsets_checked)
    net = random_network(nx.complete_graph(10), order=1, coupling=0.3, seed=3)
    a = check_brute_force(net, jobs=1)
    b = check_brute_force(net, jobs=2)
    assert (a.holds, a.worst_subset, a.smallest_unstable, a.n_unstable) == \
        (b.holds, b.worst_subset, b.smallest_unstable, b.n_unstable)


def test_bad_options():
    net = radial_feeder(3)
    with pytest.raises(ValueError, match="method"):
        check_assumption1(net, method="nope")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="jobs"):
        check_exact(net, jobs=0)
    with pytest.raises(ValueError, match="margin"):
        check_exact(net, margin=-1.0)
    with pytest.raises(ValueError, match="max_subsystems"):
        check_brute_force(radial_feeder(31))


def test_marginal_eigenvalue_not_certified():
    s = Subsystem("a", [[0.0]], [[0.0]], [[0.0]], [[1.0]])
    r = check_exact(Network([s]))
    assert not r.holds and r.smallest_unstable == ["a"]
