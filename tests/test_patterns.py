"""The pattern certificate (resilience/patterns.py) against independent computations:
the block-diagonal Lyapunov certificate and brute-force eigenvalues of every subset."""

from __future__ import annotations

import itertools
import warnings

import networkx as nx
import numpy as np
import pytest

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import random_network
from retro_lmi.resilience import lyapunov_certificate
from retro_lmi.resilience.patterns import MAX_CLUSTER, pattern_certificate
from retro_lmi.system import Network, Subsystem

pytest.importorskip("clarabel")


def _acl(net: Network) -> np.ndarray:
    st = net.stacked
    return st["A"] + st["L"] @ st["M"] @ st["W"]


def _worst(net: Network, members=None) -> float:
    """Largest spectral abscissa over every nonempty subset of ``members`` (numpy)."""
    A = _acl(net)
    members = list(range(net.N)) if members is None else list(members)
    worst = -np.inf
    for r in range(1, len(members) + 1):
        for sub in itertools.combinations(members, r):
            ix = net.signal_indices(sub, "n")
            worst = max(worst, float(np.linalg.eigvals(A[np.ix_(ix, ix)]).real.max()))
    return worst


def _renamed(net: Network, prefix: str) -> tuple[list[Subsystem], dict]:
    subs = [Subsystem(f"{prefix}{k}", s.A, s.L, s.W, s.C, B=s.B, U=s.U, D=s.D)
            for k, s in enumerate(net.subsystems)]
    idx = net.index
    cpl = {(f"{prefix}{idx[to]}", f"{prefix}{idx[frm]}"): M
           for (to, frm), M in net.couplings.items()}
    return subs, cpl


@pytest.fixture(scope="module")
def hard_cluster() -> Network:
    """Three strongly coupled order-2 subsystems (positions 0, 1, 2; every subset stable,
    no block-diagonal Lyapunov matrix; seed found by a numerical search) attached two-way
    and weakly (0.02) to a random tree of five (positions 3..7, coupling 0.05)."""
    cluster = random_network(nx.complete_graph(3), order=2, coupling=2.0, seed=29)
    tree = random_network(nx.random_labeled_tree(5, seed=3), order=2, coupling=0.05, seed=4)
    s1, c1 = _renamed(cluster, "h")
    s2, c2 = _renamed(tree, "t")
    rng = np.random.default_rng(5)
    link = {("h2", "t0"): 0.02 * rng.standard_normal((1, 1)),
            ("t0", "h2"): 0.02 * rng.standard_normal((1, 1))}
    return Network(s1 + s2, {**c1, **c2, **link}, name="hard cluster on a tree")


def _random_net(seed: int) -> Network:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 8))
    kind = seed % 3
    if kind == 0:
        g: nx.Graph | nx.DiGraph = nx.random_labeled_tree(n, seed=seed)
    elif kind == 1:
        g = nx.gnp_random_graph(n, 0.5, seed=seed, directed=True)
    else:
        g = nx.gnp_random_graph(n, 0.6, seed=seed)
    coupling = float(rng.choice([0.1, 0.3, 0.6, 1.0]))
    return random_network(g, order=int(rng.integers(1, 3)), coupling=coupling, seed=seed)


# ------------------------------------------------------------------ (b) K = 0
@pytest.mark.parametrize("seed", range(30))
def test_no_clusters_agrees_with_lyapunov_certificate(seed):
    net = _random_net(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = lyapunov_certificate(net)
        pc = pattern_certificate(net, range(net.N))
    assert pc.holds == ref.holds, (pc.reason, ref.reason)
    assert pc.n_cones == 1
    if pc.holds:
        assert pc.decay_bound == pytest.approx(ref.decay_bound, rel=1e-3, abs=1e-6)
        assert _worst(net) <= pc.decay_bound


def test_no_clusters_fails_on_unstable_pair():
    s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[2.0]]})   # abscissa +1
    pc = pattern_certificate(net, [0, 1])
    assert not pc.holds and pc.reason and np.isnan(pc.decay_bound)
    pc = pattern_certificate(net, [0, 1], [[0, 1]])                # the pair unstable itself
    assert not pc.holds


# --------------------------------------------------- (c) never a false "holds"
def _clusters(net: Network, rng: np.random.Generator) -> list[list[int]]:
    """One or two small connected clusters, chosen at random."""
    und = net.graph.to_undirected()
    out: list[list[int]] = []
    for _ in range(int(rng.integers(1, 3))):
        start = int(rng.integers(net.N))
        H = [start] + [int(k) for k in rng.permutation(list(und.neighbors(start)))][:2]
        H = [k for k in H if all(k not in c for c in out)]
        if H:
            out.append(sorted(set(H)))
    return out


@pytest.mark.parametrize("seed", range(60))
def test_holds_implies_every_subset_stable(seed):
    rng = np.random.default_rng(1000 + seed)
    net = _random_net(1000 + seed)
    members = list(range(net.N))
    if rng.random() < 0.3 and net.N > 3:
        members = sorted(int(k) for k in rng.choice(net.N, net.N - 1, replace=False))
    clusters = [[k for k in c if k in members] for c in _clusters(net, rng)]
    clusters = [c for c in clusters if c]
    radius = int(rng.integers(0, 2))
    decay = float(rng.choice([0.0, 0.0, 0.05]))
    try:
        pc = pattern_certificate(net, members, clusters, radius=radius, decay=decay)
    except InvalidOptionError:      # adjacent or overlapping near regions
        pc = pattern_certificate(net, members, clusters[:1], radius=radius, decay=decay)
    if pc.holds:
        assert pc.max_eig < 0 and pc.decay_bound <= -decay
        assert _worst(net, members) <= pc.decay_bound + 1e-12
    else:
        assert pc.reason and np.isnan(pc.decay_bound)


def test_many_random_clusters_hold_sometimes():
    """The search above is not vacuous: clusters often certify where K = 0 fails."""
    wins = 0
    for seed in range(40):
        net = random_network(nx.complete_graph(3), order=2, coupling=1.5, seed=seed)
        if lyapunov_certificate(net).holds or _worst(net) >= 0:
            continue
        pc = pattern_certificate(net, [0, 1, 2], [[0, 1, 2]])
        if pc.holds:
            wins += 1
            assert _worst(net) <= pc.decay_bound
    assert wins >= 2


# --------------------------------------- (d) a cluster that only patterns decide
def test_hard_cluster_properties(hard_cluster):
    net = hard_cluster
    assert net.N == 8 and not net.has_algebraic_loops
    # every subset of the cluster (and of the whole network) is stable ...
    assert _worst(net, [0, 1, 2]) < -0.3
    assert _worst(net) < -0.3
    # ... yet no block-diagonal Lyapunov matrix exists, on the cluster or the network
    assert not lyapunov_certificate(net.restrict([0, 1, 2])).holds
    assert not lyapunov_certificate(net).holds
    assert not pattern_certificate(net, range(8)).holds


@pytest.mark.parametrize("radius", [0, 1])
def test_pattern_certificate_decides_hard_cluster(hard_cluster, radius):
    net = hard_cluster
    pc = pattern_certificate(net, range(8), [[0, 1, 2]], radius=radius)
    assert pc.holds, pc.reason
    assert pc.n_cones == 1 + 2 ** 3
    assert pc.members == tuple(range(8)) and pc.clusters == ((0, 1, 2),)
    assert _worst(net) <= pc.decay_bound < 0
    assert pc.status in ("optimal", "optimal_inaccurate") and pc.seconds > 0


def test_pattern_certificate_on_part_of_the_network(hard_cluster):
    pc = pattern_certificate(hard_cluster, [0, 1, 2, 3, 4], [[0, 1, 2]])
    assert pc.holds
    assert _worst(hard_cluster, [0, 1, 2, 3, 4]) <= pc.decay_bound


# ------------------------------------------------------------------ (e) decay
def _bisect(net, members, clusters, hi, steps=6):
    lo, best = 0.0, None
    for _ in range(steps):
        mid = (lo + hi) / 2
        pc = pattern_certificate(net, members, clusters, decay=mid)
        if pc.holds:
            lo, best = mid, pc
        else:
            hi = mid
    return lo, best


def test_decay_bisection_never_above_true_margin(hard_cluster):
    net = hard_cluster
    margin = -_worst(net)
    a, pc = _bisect(net, range(8), [[0, 1, 2]], hi=2 * margin)
    assert pc is not None and 0 < a <= margin
    assert _worst(net) <= pc.decay_bound <= -a


@pytest.mark.parametrize("seed", range(12))
def test_decay_on_random_networks(seed):
    net = random_network(nx.random_labeled_tree(5, seed=seed), order=2, coupling=0.3,
                         seed=seed)
    worst = _worst(net)
    if worst >= 0:
        return
    for a in (0.25 * -worst, 0.75 * -worst, 1.5 * -worst):
        pc = pattern_certificate(net, range(net.N), [[0]], decay=a, radius=1)
        if pc.holds:
            assert worst <= pc.decay_bound <= -a
    a, pc = _bisect(net, range(net.N), [], hi=2 * -worst)
    assert a <= -worst
    if pc is not None:
        assert worst <= pc.decay_bound


# ------------------------------------------------------------------ (f) bad input
def test_bad_input_raises(hard_cluster):
    net = hard_cluster
    bad = [
        dict(members=[]),
        dict(members=[0, 8]),
        dict(members=[0, 0, 1]),
        dict(members=[0, 1.0]),
        dict(members=[0, 1], clusters=[[2]]),            # not inside the members
        dict(members=range(8), clusters=[[0, 1], [1, 2]]),  # overlapping
        dict(members=range(8), clusters=[[0], [1]]),        # adjacent (radius 0)
        dict(members=range(8), clusters=[[0], [3]], radius=1),  # near regions meet at 2
        dict(members=range(8), clusters=[[]]),
        dict(members=range(8), decay=-0.1),
        dict(members=range(8), decay=float("nan")),
        dict(members=range(8), eps=0.0),
        dict(members=range(8), radius=2),
        dict(members=range(8), radius=True),
    ]
    for kw in bad:
        members = kw.pop("members")
        clusters = kw.pop("clusters", ())
        with pytest.raises(InvalidOptionError):
            pattern_certificate(net, members, clusters, **kw)
    big = random_network(nx.path_graph(MAX_CLUSTER + 1), order=1, coupling=0.1, seed=1)
    with pytest.raises(InvalidOptionError, match="MAX_CLUSTER"):
        pattern_certificate(big, range(big.N), [range(big.N)])
    loops = random_network(nx.path_graph(3), order=1, coupling=0.1, algebraic=0.3, seed=1)
    assert loops.has_algebraic_loops
    with pytest.raises(InvalidOptionError, match="algebraic"):
        pattern_certificate(loops, range(3))
