"""The issue-13 generators (networks whose truth is known) keep their promises.

Everything is checked independently of the generators' own reasoning: numpy
eigenvalues of principal submatrices over every subset (where small), the exact check,
the Lyapunov certificate, and a dual (Farkas) witness for "no block-diagonal
certificate".
"""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest

from retro_lmi.generators import (
    dense_network,
    hard_cluster,
    plant_clusters,
    plant_unstable_pair,
    random_tree_network,
)
from retro_lmi.resilience import check_exact, lyapunov_certificate
from retro_lmi.system import Network


def _acl(net: Network) -> np.ndarray:
    st = net.stacked
    return st["A"] + st["L"] @ st["M"] @ st["W"]


def _subset_abscissas(net: Network) -> dict[tuple[int, ...], float]:
    """Brute force: numpy eigenvalues of A_cl(I) (a principal submatrix, Z = 0)."""
    acl, off = _acl(net), net.offsets["n"]
    out = {}
    for r in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), r):
            idx = np.concatenate([np.arange(off[k], off[k + 1]) for k in sub])
            out[sub] = float(np.linalg.eigvals(acl[np.ix_(idx, idx)]).real.max())
    return out


def _farkas_margin(net: Network) -> float:
    """max t: Y >= 0, tr Y = 1, every diagonal block of A Y + Y A^T >= t I (re-checked).

    t > 0 proves that no P = blkdiag(P_i) > 0 has A^T P + P A < 0.
    """
    import cvxpy as cp

    acl, off = _acl(net), net.offsets["n"]
    n = acl.shape[0]
    Y = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    G = acl @ Y + Y @ acl.T
    blocks = [slice(off[k], off[k + 1]) for k in range(net.N)]
    cons = [Y >> 0, cp.trace(Y) == 1]
    cons += [G[b, b] >> t * np.eye(b.stop - b.start) for b in blocks]
    cp.Problem(cp.Maximize(t), cons).solve(solver="CLARABEL")
    # numpy re-check on the PSD projection of the solver's Y
    w, V = np.linalg.eigh((Y.value + Y.value.T) / 2)
    y = (V * np.clip(w, 0, None)) @ V.T
    y /= np.trace(y)
    g = acl @ y + y @ acl.T
    return min(float(np.linalg.eigvalsh(g[b, b])[0]) for b in blocks)


@pytest.mark.parametrize("order,seed,dual_t", [(2, None, 0.055), (2, 3, 1e-3), (1, None, 0.026),
                                               (1, 7, 1e-3), (3, 11, None)])
def test_hard_cluster_all_subsets_stable_but_no_block_certificate(order, seed, dual_t):
    net = hard_cluster(order=order, seed=seed)
    assert net.N == 3 and not net.has_algebraic_loops
    assert nx.is_strongly_connected(net.graph)
    ab = _subset_abscissas(net)
    assert len(ab) == 7
    worst = max(ab.values())
    expected = -0.2329 if order == 1 else -0.2311
    assert worst == pytest.approx(expected, abs=1e-4)
    assert all(a < -0.2 for a in ab.values())
    r = check_exact(net)
    assert r.verdict == "holds" and r.worst_abscissa == pytest.approx(worst, abs=1e-9)
    cert = lyapunov_certificate(net)
    assert not cert.holds
    if dual_t is not None:  # the similarity T_i of a seed lowers t but keeps it > 0
        assert _farkas_margin(net) > dual_t


def test_hard_cluster_padding_is_decoupled():
    """order > 2 adds decoupled states: the base states' block is the order-2 cluster."""
    base, big = _acl(hard_cluster()), _acl(hard_cluster(order=4))
    keep = np.concatenate([[4 * k, 4 * k + 1] for k in range(3)])
    pad = np.setdiff1d(np.arange(12), keep)
    assert np.array_equal(big[np.ix_(keep, keep)], base)
    assert not big[np.ix_(keep, pad)].any() and not big[np.ix_(pad, keep)].any()
    assert np.array_equal(big[np.ix_(pad, pad)], -np.eye(6))


@pytest.mark.parametrize("N,seed", [(1, 0), (2, 0), (9, 1), (10, 2), (11, 3)])
def test_random_tree_is_a_certified_tree(N, seed):
    net = random_tree_network(N, seed=seed)
    und = net.graph.to_undirected()
    assert net.N == N and net.is_symmetric
    assert und.number_of_edges() == N - 1 and nx.is_connected(und)
    ab = _subset_abscissas(net)
    assert max(ab.values()) <= -(1 - 0.8)
    assert lyapunov_certificate(net).holds
    r = check_exact(net)
    assert r.verdict == "holds" and r.worst_abscissa == pytest.approx(max(ab.values()), abs=1e-9)
    assert random_tree_network(N, seed=seed).couplings.keys() == net.couplings.keys()


def test_random_tree_large_is_certified_and_seeded():
    a, b = random_tree_network(200, seed=5), random_tree_network(200, seed=5)
    assert all(np.array_equal(a.couplings[k], b.couplings[k]) for k in a.couplings)
    assert nx.is_tree(a.graph.to_undirected())
    assert lyapunov_certificate(a).holds


@pytest.mark.parametrize("one_way", [True, False])
def test_plant_clusters_structure_and_truth(one_way):
    tree = random_tree_network(6, seed=4)
    net = plant_clusters(tree, 1, one_way=one_way, seed=2)
    assert net.N == 9 and net.ids[:6] == tree.ids and net.ids[6:] == ("c1_1", "c1_2", "c1_3")
    sccs = sorted(sorted(c) for c in nx.strongly_connected_components(net.graph))
    assert len(sccs) == (2 if one_way else 1)
    ab = _subset_abscissas(net)
    assert max(ab.values()) < -0.2
    assert check_exact(net).verdict == "holds"
    assert not lyapunov_certificate(net).holds  # the cluster's principal block has none


def test_plant_clusters_two_way_small_gain_bound():
    """The docstring's H-infinity constant of the cluster units (frequency grid)."""
    h = hard_cluster()
    worst = 0.0
    for u in range(3):
        for r in (1, 2, 3):
            for sub in itertools.combinations(range(3), r):
                if u not in sub:
                    continue
                s = h.subnetwork([h.ids[k] for k in sub])
                p = sub.index(u)
                A, L, W = s.A_cl, s.L[:, [p]], s.W[[p], :]
                for w in np.linspace(0.0, 10.0, 2001):
                    g = W @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, L)
                    worst = max(worst, abs(g[0, 0]))
    assert 2.0 < worst < 2.1
    assert 0.1**2 * worst / (1 - 0.8) < 0.11


def test_plant_clusters_larger_one_way_truth_by_blocks():
    tree = random_tree_network(30, seed=9)
    net = plant_clusters(tree, 3, one_way=True, seed=9)
    assert net.N == 39
    comps = [c for c in nx.strongly_connected_components(net.graph)]
    assert sorted(len(c) for c in comps) == [3, 3, 3, 30]
    cond = nx.condensation(net.graph)
    assert cond.number_of_edges() == 3  # each cluster feeds the tree, nothing comes back


def test_plant_unstable_pair_in_tree():
    tree = random_tree_network(12, seed=6)
    net, pair = plant_unstable_pair(tree)
    i, j = (net.index[p] for p in pair)
    und = tree.graph.to_undirected()
    assert und.has_edge(i, j)
    ecc = nx.eccentricity(und)
    assert ecc[i] == min(ecc.values())  # deep inside: the centre of the tree
    ab = _subset_abscissas(net)
    assert all(ab[(k,)] < 0 for k in range(net.N))
    unstable_pairs = [s for s, a in ab.items() if len(s) == 2 and a >= 0]
    assert unstable_pairs == [tuple(sorted((i, j)))]
    r = check_exact(net)
    assert r.verdict == "fails" and sorted(r.smallest_unstable) == sorted(pair)


def test_plant_unstable_pair_in_a_cluster():
    net = plant_clusters(random_tree_network(5, seed=1), 1, one_way=True, seed=3)
    bad, pair = plant_unstable_pair(net, ("c1_1", "c1_2"))
    assert pair == ("c1_1", "c1_2")
    assert bad.subnetwork(pair).spectral_abscissa() > 0
    for k in range(bad.N):
        assert bad.subnetwork([k]).spectral_abscissa() < 0
    r = check_exact(bad)
    assert r.verdict == "fails" and len(r.smallest_unstable) == 2
    with pytest.raises(ValueError):
        plant_unstable_pair(net, ("c1_1", "c1_2"), strength=0.5)


@pytest.mark.parametrize("order", [1, 2])
def test_dense_network_holds_or_fails_with_a_pair(order):
    net = dense_network(9, order=order, seed=order)
    assert net.graph.number_of_edges() == 9 * 8
    ab = _subset_abscissas(net)
    assert max(ab.values()) <= -(1 - 0.8)
    assert check_exact(net).verdict == "holds"
    bad = dense_network(9, order=order, seed=order, unstable_pair=True)
    ab = _subset_abscissas(bad)
    pairs = [s for s, a in ab.items() if len(s) == 2 and a >= 0]
    assert len(pairs) == 1 and all(ab[(k,)] < 0 for k in range(9))
    ids = {bad.ids[k] for k in pairs[0]}
    assert all(x in bad.name for x in ids)
    r = check_exact(bad)
    assert r.verdict == "fails" and set(r.smallest_unstable) == ids
