"""Issue 13, "what must hold": the search (``check_assumption1(method="search")``)
against the truth.

(a) hundreds of seeded networks small enough to enumerate: the verdict equals
    ``check_exact``'s, a reported witness is really unstable (or ill-posed), and the
    certified margin never exceeds the true one (``-worst_abscissa``);
(b) a certified tree plus hard clusters that feed it one way: holds iff every cluster
    subset is stable (enumerated here, 7 per cluster);
(c) the same with an unstable pair planted in one cluster: fails, with that pair or
    another really unstable pair as the witness.
"""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest

from retro_lmi.generators import (
    dense_network,
    plant_clusters,
    plant_unstable_pair,
    random_network,
    random_tree_network,
)
from retro_lmi.resilience import check_assumption1, check_exact
from retro_lmi.system import Network

METHOD = "search"
#: Seconds per large case (each is expected to take a few).
LARGE_BUDGET = 30.0
TOL = 1e-9


def _witness(rep) -> list[str] | None:
    w = rep.to_dict().get("witness")
    if w:
        return list(w["subsystems"])
    return rep.smallest_unstable


def _really_bad(net: Network, ids: list[str]) -> bool:
    """Ill-posed, or numpy finds an eigenvalue with real part >= -margin (default 1e-9)."""
    sub = net.subnetwork(ids)
    if not sub.is_well_posed():
        return True
    return float(np.linalg.eigvals(sub.A_cl).real.max()) >= -1e-9 - 1e-9


def _agree(net: Network) -> None:
    exact = check_exact(net)
    rep = check_assumption1(net, method=METHOD, budget=60)
    assert rep.verdict == exact.verdict, (net.name, rep.verdict, exact.verdict, rep.notes)
    if exact.verdict == "fails":
        w = _witness(rep)
        assert w, (net.name, rep.to_dict())
        assert _really_bad(net, w), (net.name, w)
        assert len(w) >= len(exact.smallest_unstable or w)
        d = rep.to_dict().get("witness") or {}
        if d.get("smallest_proved"):
            assert len(w) == len(exact.smallest_unstable)
    else:
        margin = rep.to_dict().get("certified_margin")
        if margin is not None:
            assert margin <= -exact.worst_abscissa + TOL * max(1.0, abs(exact.worst_abscissa))


def _random_tree_graph(n: int, g: np.random.Generator) -> nx.Graph:
    if n < 3:
        return nx.path_graph(n)
    return nx.from_prufer_sequence([int(x) for x in g.integers(0, n, n - 2)])


_KINDS = ["tree", "gen-tree", "dense", "cycle", "algebraic"]


def _family(kind: str, k: int) -> Network:
    g = np.random.default_rng(1000 * _KINDS.index(kind) + k)
    n = int(g.integers(2, 9))
    if kind == "tree":
        return random_network(_random_tree_graph(n, g), order=2,
                              coupling=float(g.choice([0.3, 0.8, 1.5])), rng=g,
                              name=f"tree {k}")
    if kind == "gen-tree":
        return random_tree_network(n, coupling=float(g.choice([0.8, 2.0, 4.0])),
                                   seed=k, name=f"gen-tree {k}")
    if kind == "dense":
        if k % 2:
            return dense_network(n, order=int(g.integers(1, 3)),
                                 coupling=float(g.choice([0.8, 2.5, 5.0])),
                                 unstable_pair=bool(k % 4 == 1), seed=k)
        return random_network(nx.complete_graph(n), order=1,
                              coupling=float(g.choice([0.1, 0.3, 0.6])), rng=g,
                              name=f"dense {k}")
    if kind == "cycle":
        return random_network(nx.cycle_graph(n, create_using=nx.DiGraph), order=2,
                              coupling=float(g.choice([0.3, 1.0, 2.0])), rng=g,
                              name=f"cycle {k}")
    if kind == "algebraic":
        graph = [nx.cycle_graph(n, create_using=nx.DiGraph), _random_tree_graph(n, g),
                 nx.complete_graph(min(n, 5))][k % 3]
        return random_network(graph, order=2, coupling=0.5, algebraic=0.3, rng=g,
                              name=f"algebraic {k}")
    raise AssertionError(kind)


@pytest.mark.parametrize("kind,count", [("tree", 60), ("gen-tree", 30), ("dense", 50),
                                        ("cycle", 50), ("algebraic", 50)])
def test_search_agrees_with_exact_on_small_networks(kind, count):
    verdicts = set()
    for k in range(count):
        net = _family(kind, k)
        _agree(net)
        verdicts.add(check_exact(net).verdict)
    if kind != "gen-tree":
        assert verdicts == {"holds", "fails"}, kind  # both outcomes are exercised


def test_search_agrees_on_clustered_and_planted_small_networks():
    for seed in range(12):
        tree = random_tree_network(4 + seed % 3, seed=seed)
        net = plant_clusters(tree, 1 + seed % 2, one_way=bool(seed % 2), seed=seed)
        _agree(net)
        bad, _ = plant_unstable_pair(net if seed % 3 else tree)
        _agree(bad)


def _cluster_subsets_stable(net: Network) -> bool:
    """Enumerate the 7 subsets of every cluster c<m>_1..3 with numpy eigenvalues."""
    clusters: dict[str, list[str]] = {}
    for sid in net.ids:
        if sid.startswith("c") and "_" in sid:
            clusters.setdefault(sid.split("_")[0], []).append(sid)
    assert clusters
    for ids in clusters.values():
        for r in (1, 2, 3):
            for sub in itertools.combinations(ids, r):
                if not float(np.linalg.eigvals(net.subnetwork(sub).A_cl).real.max()) < 0:
                    return False
    return True


def _clustered(seed: int) -> Network:
    return plant_clusters(random_tree_network(51, seed=seed), 3, one_way=True, seed=seed)


@pytest.mark.parametrize("seed", [0, 1])
def test_large_tree_with_one_way_clusters_holds(seed):
    net = _clustered(seed)
    assert net.N == 60
    assert _cluster_subsets_stable(net)  # the truth: holds (block triangular)
    rep = check_assumption1(net, method=METHOD, budget=LARGE_BUDGET)
    assert rep.verdict == "holds", rep.notes
    margin = rep.to_dict().get("certified_margin")
    if margin is not None:  # every cluster has a subset at -0.2311
        assert margin <= 0.2311 + 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_large_tree_with_a_bad_cluster_fails_with_a_pair(seed):
    net = _clustered(seed)
    pair = (f"c{2 + seed}_1", f"c{2 + seed}_3")
    bad, pair = plant_unstable_pair(net, pair)
    assert not _cluster_subsets_stable(bad)  # the truth: fails
    rep = check_assumption1(bad, method=METHOD, budget=LARGE_BUDGET)
    assert rep.verdict == "fails"
    w = _witness(rep)
    assert w is not None and len(w) == 2 and _really_bad(bad, w)
    if set(w) != set(pair):  # another really unstable pair (checked above) is accepted
        assert float(np.linalg.eigvals(bad.subnetwork(w).A_cl).real.max()) > 0


def test_large_tree_with_a_deep_unstable_pair_fails():
    bad, pair = plant_unstable_pair(random_tree_network(60, seed=3))
    rep = check_assumption1(bad, method=METHOD, budget=LARGE_BUDGET)
    assert rep.verdict == "fails"
    w = _witness(rep)
    assert w is not None and sorted(w) == sorted(pair)  # the only unstable pair
