"""Benchmark and test networks: radial feeders, random networks on any graph.

All randomness comes from a ``numpy.random.Generator`` (pass ``rng`` or ``seed``), so
every network here is reproducible. The bundled examples under
``retro_lmi/examples`` were written with these functions (see
:func:`bundled_example_networks`).
"""

from __future__ import annotations

from collections.abc import Iterable

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from .system import Network, Subsystem

__all__ = [
    "bundled_example_networks",
    "dense_network",
    "fragile_triangle",
    "hard_cluster",
    "ill_posed_triangle",
    "passive_network",
    "plant_clusters",
    "plant_unstable_pair",
    "radial_feeder",
    "random_network",
    "random_stable_matrix",
    "random_tree_network",
]

FloatArray = NDArray[np.float64]


def _rng(rng: np.random.Generator | None, seed: int | None) -> np.random.Generator:
    if rng is not None:
        return rng
    return np.random.default_rng(seed)


def random_stable_matrix(n: int, rng: np.random.Generator, *, low: float = 0.3,
                         high: float = 1.5) -> FloatArray:
    """A random ``n x n`` Hurwitz matrix with spectral abscissa in ``[-high, -low]``.

    Examples
    --------
    >>> a = random_stable_matrix(3, np.random.default_rng(0))
    >>> bool(np.linalg.eigvals(a).real.max() < 0)
    True
    """
    r = rng.standard_normal((n, n))
    shift = np.linalg.eigvals(r).real.max() + rng.uniform(low, high)
    return r - shift * np.eye(n)


def radial_feeder(
    N: int,
    *,
    order: int = 2,
    coupling: float = 0.3,
    name: str | None = None,
) -> Network:
    """A radial feeder (path graph) of ``N`` identical order-``order`` subsystems.

    Each subsystem has ``A_i`` with symmetric part ``-I`` (a damped rotation for
    ``order >= 2``), one interconnection input and output, one measurement and one
    reference. Neighbours are coupled with ``M_ij = coupling``. For
    ``|coupling| < 1/2`` the symmetric part of ``A_cl`` is negative definite, so
    Assumption 1 holds (and the Lyapunov certificate with ``P = I`` exists).

    Parameters
    ----------
    N : int
        Number of subsystems (>= 1).
    order : int
        States per subsystem (>= 1).
    coupling : float
        Coupling gain between neighbours.
    name : str, optional

    Returns
    -------
    Network

    Examples
    --------
    >>> net = radial_feeder(4)
    >>> net.N, net.dims["n"], net.graph.number_of_edges()
    (4, 8, 6)
    """
    if N < 1 or order < 1:
        raise ValueError(f"N == {N}, order == {order}: both must be >= 1")
    A = -np.eye(order)
    for k in range(order - 1):
        A[k, k + 1] = 0.5
        A[k + 1, k] = -0.5
    L = np.zeros((order, 1))
    L[0, 0] = 1.0
    W = np.zeros((1, order))
    W[0, -1] = 1.0
    C = np.zeros((1, order))
    C[0, 0] = 1.0
    B = np.zeros((order, 1))
    B[-1, 0] = 1.0
    subs = [Subsystem(f"s{k + 1}", A, L, W, C, B=B) for k in range(N)]
    cpl = {}
    for k in range(N - 1):
        cpl[(f"s{k + 1}", f"s{k + 2}")] = [[coupling]]
        cpl[(f"s{k + 2}", f"s{k + 1}")] = [[coupling]]
    return Network(tuple(subs), cpl, name=name or f"radial feeder N={N}")


def random_network(
    graph: nx.Graph | nx.DiGraph,
    *,
    order: int | Iterable[int] = 2,
    inputs: int = 1,
    outputs: int = 1,
    measurements: int = 1,
    references: int = 1,
    coupling: float = 0.5,
    algebraic: float = 0.0,
    feedthrough: float = 0.0,
    rng: np.random.Generator | None = None,
    seed: int | None = None,
    name: str = "random network",
) -> Network:
    """A random network on a coupling graph (an edge ``j -> i`` gives ``M_ij``).

    Parameters
    ----------
    graph : networkx Graph or DiGraph
        Nodes ``0..N-1``; an undirected graph couples both ways.
    order : int or iterable of int
        States per subsystem (one value for all, or one per node).
    inputs, outputs, measurements, references : int
        ``p_i``, ``q_i``, ``l_i``, ``m_i`` of every subsystem.
    coupling : float
        Scale of the coupling matrices ``M_ij`` (standard normal entries times this).
    algebraic : float
        Scale of ``Z_i`` (0: no algebraic loops).
    feedthrough : float
        Scale of ``E_i``.
    rng, seed
        Randomness.
    name : str

    Returns
    -------
    Network
        Every subsystem is stable on its own (``A_i`` Hurwitz); Assumption 1 may or
        may not hold.

    Examples
    --------
    >>> net = random_network(nx.path_graph(3), seed=1)
    >>> net.N, net.is_symmetric
    (3, True)
    """
    g = _rng(rng, seed)
    nodes = sorted(graph.nodes())
    if nodes != list(range(len(nodes))):
        raise ValueError("graph nodes must be 0..N-1")
    N = len(nodes)
    orders = [order] * N if isinstance(order, int) else list(order)
    if len(orders) != N:
        raise ValueError(f"order: expected {N} values, found {len(orders)}")
    subs = []
    for k in range(N):
        n = orders[k]
        subs.append(Subsystem(
            f"s{k + 1}",
            A=random_stable_matrix(n, g),
            L=g.standard_normal((n, inputs)),
            W=g.standard_normal((outputs, n)),
            C=g.standard_normal((measurements, n)),
            B=g.standard_normal((n, references)),
            Z=algebraic * g.standard_normal((outputs, inputs)),
            E=feedthrough * g.standard_normal((measurements, inputs)),
            m=references,
        ))
    edges = list(graph.edges())
    if not graph.is_directed():
        edges = edges + [(j, i) for i, j in edges]
    cpl = {}
    for j, i in edges:
        if i == j:
            continue
        cpl[(f"s{i + 1}", f"s{j + 1}")] = coupling * g.standard_normal((inputs, outputs))
    return Network(tuple(subs), cpl, name=name)


def fragile_triangle() -> Network:
    """Three scalar subsystems: the full network and every single one are stable,
    but ``{s1, s2}`` is not (Assumption 1 fails).

    ``A_cl(full) = [[-1, 2, 0], [2, -1, -3], [0, 3, -1]]`` has eigenvalues ``-1`` and
    ``-1 +/- i sqrt(5)``; ``A_cl({s1, s2}) = [[-1, 2], [2, -1]]`` has ``1`` and ``-3``.

    Examples
    --------
    >>> round(fragile_triangle().subnetwork(["s1", "s2"]).spectral_abscissa(), 12)
    1.0
    """
    subs = [Subsystem(f"s{k}", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]])
            for k in (1, 2, 3)]
    cpl = {("s1", "s2"): [[2.0]], ("s2", "s1"): [[2.0]],
           ("s2", "s3"): [[-3.0]], ("s3", "s2"): [[3.0]]}
    return Network(tuple(subs), cpl, name="fragile triangle")


def ill_posed_triangle() -> Network:
    """Three scalar subsystems with ``Z_i = 1``: ``{s1, s2}`` (and ``{s2, s3}``) are
    ill-posed (``I - Z M`` singular), the full network is well-posed.

    ``I - Z M`` of the full network is ``[[1, -1, 0], [-1, 1, -1], [0, -1, 1]]``
    (determinant -1); on ``{s1, s2}`` it is ``[[1, -1], [-1, 1]]`` (singular).

    Examples
    --------
    >>> ill_posed_triangle().subnetwork(["s1", "s2"]).is_well_posed()
    False
    """
    subs = [Subsystem(f"s{k}", [[-1.0]], [[0.1]], [[1.0]], [[1.0]], Z=[[1.0]])
            for k in (1, 2, 3)]
    cpl = {("s1", "s2"): [[1.0]], ("s2", "s1"): [[1.0]],
           ("s2", "s3"): [[1.0]], ("s3", "s2"): [[1.0]]}
    return Network(tuple(subs), cpl, name="ill-posed triangle")


def _algebraic_ring() -> Network:
    """A directed ring of three order-2 subsystems with ``Z, E != 0``; Assumption 1 holds."""
    g = np.random.default_rng(20201)
    net = random_network(nx.DiGraph([(0, 1), (1, 2), (2, 0)]), order=2, coupling=0.4,
                         algebraic=0.3, feedthrough=0.5, rng=g, name="algebraic ring")
    return net


def bundled_example_networks() -> dict[str, Network]:
    """The networks written to ``retro_lmi/examples/*.json`` (name -> network).

    Examples
    --------
    >>> sorted(bundled_example_networks())
    ['algebraic_ring3', 'fragile3', 'illposed3', 'path6']
    """
    return {
        "path6": radial_feeder(6, name="path6: radial feeder of 6 order-2 subsystems"),
        "fragile3": fragile_triangle(),
        "illposed3": ill_posed_triangle(),
        "algebraic_ring3": _algebraic_ring(),
    }



# ------------------------------------------------------- networks with known truth (issue 13)
def _unit(sid: str, order: int, g: np.random.Generator) -> Subsystem:
    """A unit ``T (-d I + K) T^{-1}`` (``d`` in [1, 1.5], ``K`` skew) with ``L = T l``,
    ``W = w T^{-1}`` (``l``, ``w`` unit vectors): in the coordinates ``T^{-1} x`` its
    symmetric part is ``<= -I`` and its coupling ports have norm 1."""
    d = g.uniform(1.0, 1.5)
    r = g.standard_normal((order, order))
    a0 = -d * np.eye(order) + 0.75 * (r - r.T)
    q, _ = np.linalg.qr(g.standard_normal((order, order)))
    t = q * g.uniform(0.7, 1.4, order)
    ti = np.linalg.inv(t)
    ell = g.standard_normal((order, 1))
    w = g.standard_normal((1, order))
    return Subsystem(sid, t @ a0 @ ti, t @ (ell / np.linalg.norm(ell)),
                     (w / np.linalg.norm(w)) @ ti, g.standard_normal((1, order)),
                     B=g.standard_normal((order, 1)))


def _prufer_tree(N: int, g: np.random.Generator) -> list[tuple[int, int]]:
    if N < 2:
        return []
    t = nx.from_prufer_sequence([int(x) for x in g.integers(0, N, N - 2)])
    return [(int(i), int(j)) for i, j in t.edges()]


def random_tree_network(N: int, *, order: int = 2, coupling: float = 0.8,
                        seed: int | None = None, name: str | None = None) -> Network:
    """A random labelled tree (uniform, from a Pruefer sequence) of two-way coupled units.

    Unit ``i`` is ``A_i = T_i (-d_i I + K_i) T_i^{-1}`` (``d_i`` in [1, 1.5], ``K_i``
    skew), ``L_i = T_i l_i``, ``W_i = w_i T_i^{-1}`` with unit vectors ``l_i, w_i``; an
    edge ``{i, j}`` has ``M_ij = +-u coupling / sqrt(deg_i deg_j)``, ``u`` in [0.5, 1].
    In the coordinates ``T^{-1} x`` the coupling part ``E`` of ``A_cl`` has
    ``||E|| <= coupling * ||D^{-1/2} Adj D^{-1/2}|| = coupling``, so for
    ``coupling < 1`` (default 0.8) the symmetric part of every ``A_cl(I)`` is
    ``<= -(1 - coupling) I``: Assumption 1 holds, every sub-network has abscissa
    ``<= -(1 - coupling)``, and ``P = blkdiag(T_i^{-T} T_i^{-1})`` is a block-diagonal
    Lyapunov certificate.

    Parameters
    ----------
    N : int
        Number of subsystems (ids ``s1 .. sN``).
    order : int
        States per subsystem.
    coupling : float
        Coupling scale (``< 1``: certified as above).
    seed : int, optional
    name : str, optional

    Returns
    -------
    Network

    Examples
    --------
    >>> net = random_tree_network(6, seed=1)
    >>> net.N, net.graph.number_of_edges(), net.is_symmetric
    (6, 10, True)
    """
    if N < 1 or order < 1:
        raise ValueError(f"N == {N}, order == {order}: both must be >= 1")
    g = np.random.default_rng(seed)
    edges = _prufer_tree(N, g)
    subs = [_unit(f"s{k + 1}", order, g) for k in range(N)]
    deg = np.zeros(N)
    for i, j in edges:
        deg[i] += 1
        deg[j] += 1
    cpl = {}
    for i, j in edges:
        for a, b in ((i, j), (j, i)):
            u = g.choice([-1.0, 1.0]) * g.uniform(0.5, 1.0)
            cpl[(f"s{a + 1}", f"s{b + 1}")] = [[u * coupling / np.sqrt(deg[a] * deg[b])]]
    return Network(tuple(subs), cpl, name=name or f"random tree N={N}")


def dense_network(N: int, *, order: int = 1, coupling: float = 0.8, unstable_pair: bool = False,
                  seed: int | None = None, name: str | None = None) -> Network:
    """A complete coupling graph of ``N`` units (scalar by default).

    Units as in :func:`random_tree_network`; ``M_ij = coupling * u_ij / (N - 1)`` with
    ``u_ij`` uniform in [-1, 1], so ``||E|| <= coupling`` and for ``coupling < 1``
    Assumption 1 holds (every abscissa ``<= -(1 - coupling)``, block-diagonal Lyapunov
    certificate). With ``unstable_pair`` one pair is made unstable by
    :func:`plant_unstable_pair` (its ids are in the name); then Assumption 1 fails and
    every smallest unstable sub-network has two members.

    Parameters
    ----------
    N : int
    order : int
    coupling : float
    unstable_pair : bool
    seed : int, optional
    name : str, optional

    Returns
    -------
    Network

    Examples
    --------
    >>> net = dense_network(5, seed=0)
    >>> net.graph.number_of_edges()
    20
    """
    if N < 1 or order < 1:
        raise ValueError(f"N == {N}, order == {order}: both must be >= 1")
    g = np.random.default_rng(seed)
    subs = [_unit(f"s{k + 1}", order, g) for k in range(N)]
    cpl = {(f"s{i + 1}", f"s{j + 1}"): [[coupling * g.uniform(-1.0, 1.0) / (N - 1)]]
           for i in range(N) for j in range(N) if i != j}
    net = Network(tuple(subs), cpl, name=name or f"complete graph N={N}")
    if unstable_pair:
        net, pair = plant_unstable_pair(net, rng=g)
        net = Network(net.subsystems, net.couplings,
                      name=f"{net.name} (unstable pair {pair[0]}, {pair[1]})")
    return net


# One hard cluster: found by a seeded random search (numpy seed 169, coupling scale 3,
# rounded to 3 decimals); A_i = [[-a, w], [-w, -a]], L_i, W_i as listed, M_ij scalars.
_HARD2_A = [(0.898, 1.341), (0.599, 1.891), (0.692, 1.628)]
_HARD2_L = [(-0.198, 0.334), (1.081, 0.625), (0.034, 0.315)]
_HARD2_W = [(0.497, -0.651), (0.462, -0.545), (-0.684, 0.823)]
_HARD2_M = [[0.0, -5.346, 3.794], [1.362, 0.0, 3.897], [2.658, -5.306, 0.0]]
# Scalar version (seed 73, coupling scale 2): A_i = a_i, L_i = W_i = 1.
_HARD1_A = [-0.82, -0.381, -0.425]
_HARD1_M = [[0.0, 3.614, -1.52], [-3.591, 0.0, 0.433], [0.691, -2.191, 0.0]]


def hard_cluster(*, order: int = 2, prefix: str = "h", seed: int | None = None) -> Network:
    """Three strongly coupled units: every sub-network stable, no block-diagonal certificate.

    Every one of the 7 subsets is stable (order 2: worst abscissa -0.2311 on the full
    cluster, the pairs -0.2352, -0.5939, -0.2430, the units -0.898, -0.599, -0.692;
    order 1: worst -0.2329), yet no ``P = blkdiag(P_i) > 0`` has
    ``A_cl^T P + P A_cl < 0``. The base data were found by a seeded random search
    (numpy seeds 169 and 73) and verified as follows: the abscissas by
    ``numpy.linalg.eigvals`` of the 7 principal block submatrices; the non-existence
    by a dual (Farkas) witness ``Y >= 0``, ``tr Y = 1``, whose diagonal blocks of
    ``A_cl Y + Y A_cl^T`` are all ``>= t I`` with ``t = 0.0556`` (order 2; 0.0262 for
    order 1; CLARABEL, re-checked with ``eigvalsh``): then
    ``tr((A^T P + P A) Y) = sum_i tr(P_i (A Y + Y A^T)_ii) > 0`` for every such ``P``.
    :func:`~retro_lmi.resilience.lyapunov_certificate` fails on it.

    ``seed`` applies a random state similarity ``T_i`` (singular values in [0.5, 2])
    to each unit; ``order > 2`` adds ``order - 2`` decoupled stable states to each unit
    before it. Neither changes a spectrum, a transfer function or the existence of a
    block-diagonal certificate (``P_i -> T_i^T P_i T_i``; the principal block of a
    certificate on the original states would certify the base), so the abscissas above
    hold for every seed and order >= 2 (a seed's witness is ``T Y T^T``: ``t`` changes
    but stays ``> 0``; tests/test_generators_search.py re-checks all of this).

    Parameters
    ----------
    order : int
        States per unit (1 or more).
    prefix : str
        Ids are ``prefix + "1"`` .. ``prefix + "3"``.
    seed : int, optional
        None: the base data unchanged.

    Returns
    -------
    Network

    Examples
    --------
    >>> net = hard_cluster()
    >>> net.ids, round(net.subnetwork().spectral_abscissa(), 4)
    (('h1', 'h2', 'h3'), -0.2311)
    """
    if order < 1:
        raise ValueError(f"order == {order}, must be >= 1")
    g = None if seed is None else np.random.default_rng(seed)
    subs = []
    for k in range(3):
        if order == 1:
            a, ell, w = np.array([[_HARD1_A[k]]]), np.ones((1, 1)), np.ones((1, 1))
        else:
            x, y = _HARD2_A[k]
            a = np.zeros((order, order))
            a[:2, :2] = [[-x, y], [-y, -x]]
            for e in range(2, order):
                a[e, e] = -1.0
            ell = np.zeros((order, 1))
            ell[:2, 0] = _HARD2_L[k]
            w = np.zeros((1, order))
            w[0, :2] = _HARD2_W[k]
        c, b = np.ones((1, order)), np.ones((order, 1))
        if g is not None:
            q, _ = np.linalg.qr(g.standard_normal((order, order)))
            t = q * np.exp(g.uniform(np.log(0.5), np.log(2.0), order))
            ti = np.linalg.inv(t)
            a, ell, w, c, b = t @ a @ ti, t @ ell, w @ ti, c @ ti, t @ b
        subs.append(Subsystem(f"{prefix}{k + 1}", a, ell, w, c, B=b))
    mm = _HARD1_M if order == 1 else _HARD2_M
    cpl = {(f"{prefix}{i + 1}", f"{prefix}{j + 1}"): [[mm[i][j]]]
           for i in range(3) for j in range(3) if i != j}
    return Network(tuple(subs), cpl, name=f"hard cluster {prefix}")


def plant_clusters(tree: Network, k: int, *, one_way: bool = True, gain: float | None = None,
                   order: int = 2, seed: int | None = None) -> Network:
    """Attach ``k`` hard clusters (:func:`hard_cluster`, ids ``c<m>_1 .. c<m>_3``) to ``tree``.

    Cluster ``m`` is linked through one random unit to a distinct random subsystem
    ``t`` of ``tree`` (first input/output channel). ``one_way``: only ``t`` hears
    the cluster (``M_tu = gain``, default 0.5), so every sub-network's matrix is block
    triangular and Assumption 1 holds iff it holds on ``tree`` and on each cluster (it
    does on the clusters). Two-way (``M_tu = M_ut = gain``, default 0.1): for a
    :func:`random_tree_network` with coupling ``c < 1`` the loop through the links has
    gain ``<= gain^2 * H / (1 - c)``, ``H`` the largest H-infinity norm of a cluster
    unit's transfer within a cluster subset (about 2.07 for order 2), so Assumption 1
    holds when this is ``< 1`` (small gain; 0.104 by default).

    Parameters
    ----------
    tree : Network
        Needs at least ``k`` subsystems.
    k : int
        Number of clusters.
    one_way : bool
    gain : float, optional
    order : int
        Order of the cluster units.
    seed : int, optional

    Returns
    -------
    Network
        ``tree``'s subsystems first, then the clusters'.

    Examples
    --------
    >>> net = plant_clusters(random_tree_network(10, seed=0), 2, seed=0)
    >>> net.N, net.ids[-1]
    (16, 'c2_3')
    """
    if not 0 <= k <= tree.N:
        raise ValueError(f"k == {k}: must be in 0 .. {tree.N}")
    g = np.random.default_rng(seed)
    gain = (0.5 if one_way else 0.1) if gain is None else gain
    subs = list(tree.subsystems)
    cpl: dict[tuple[str, str], FloatArray] = dict(tree.couplings)
    hosts = g.choice(tree.N, size=k, replace=False)
    for m in range(k):
        h = hard_cluster(order=order, prefix=f"c{m + 1}_", seed=int(g.integers(2**31)))
        subs.extend(h.subsystems)
        cpl.update(h.couplings)
        t, u = tree.subsystems[int(hosts[m])], h.subsystems[int(g.integers(3))]
        cpl[(t.id, u.id)] = _channel(cpl.get((t.id, u.id)), t.p, u.q, gain)
        if not one_way:
            cpl[(u.id, t.id)] = _channel(cpl.get((u.id, t.id)), u.p, t.q, gain)
    kind = "one way" if one_way else "two-way"
    return Network(tuple(subs), cpl, name=f"{tree.name} + {k} hard clusters ({kind})")


def _channel(old: FloatArray | None, p: int, q: int, value: float) -> FloatArray:
    m = np.zeros((p, q)) if old is None else np.array(old, dtype=float)
    m[0, 0] = value
    return m


def _peel_rank(network: Network) -> list[int]:
    """The round in which repeated leaf removal takes each position (highest: the centre)."""
    und = network.graph.to_undirected()
    und.remove_edges_from(nx.selfloop_edges(und))
    rank = [0] * network.N
    rnd = 0
    while und.number_of_nodes():
        leaves = [v for v in und if und.degree(v) <= 1] or list(und)
        for v in leaves:
            rank[v] = rnd
        und.remove_nodes_from(leaves)
        rnd += 1
    return rank


def plant_unstable_pair(network: Network, pair: tuple[str, str] | None = None, *,
                        strength: float = 2.0, rng: np.random.Generator | None = None,
                        seed: int | None = None) -> tuple[Network, tuple[str, str]]:
    """Make the pair ``{i, j}`` unstable, keeping every subsystem's own matrices.

    The couplings between ``i`` and ``j`` are replaced by
    ``M_ij = g e1 e1^T``, ``M_ji = sigma g e1 e1^T`` with
    ``sigma = sign(G_i(0) G_j(0))``, ``g = strength / sqrt(|G_i(0) G_j(0)|)``,
    ``G_i(s) = W_i (sI - A_i)^{-1} L_i`` (first channel). The pair's characteristic
    function ``1 - sigma g^2 G_i(s) G_j(s)`` is ``1 - strength^2 < 0`` at ``s = 0`` and
    tends to 1 as ``s -> +inf``: a real positive eigenvalue (``strength > 1``). Every
    singleton is unchanged (stable if it was) and so is every subset without both.

    Parameters
    ----------
    network : Network
    pair : (id, id), optional
        Default: "deep inside": the subsystem taken last by repeated leaf removal (a
        tree's centre) and its neighbour taken last (a random pair on a graph whose
        peeling is one round, e.g. a complete graph).
    strength : float
        ``> 1``.
    rng, seed
        Randomness for the default pair of a complete graph.

    Returns
    -------
    (Network, (id, id))

    Examples
    --------
    >>> net, pair = plant_unstable_pair(random_tree_network(7, seed=2))
    >>> bool(net.subnetwork(pair).spectral_abscissa() > 0)
    True
    """
    if not strength > 1:
        raise ValueError(f"strength == {strength}, must be > 1")
    if pair is None:
        rank = _peel_rank(network)
        if max(rank) == 0:
            a, b = (int(x) for x in _rng(rng, seed).choice(network.N, size=2, replace=False))
        else:
            a = max(range(network.N), key=lambda v: (rank[v], -v))
            und = network.graph.to_undirected()
            nbs = [v for v in und.neighbors(a) if v != a]
            if not nbs:
                raise ValueError(f"subsystem {network.ids[a]!r} has no neighbour")
            b = max(nbs, key=lambda v: (rank[v], -v))
        pair = (network.ids[a], network.ids[b])
    i, j = network[pair[0]], network[pair[1]]
    gi = float((i.W @ np.linalg.solve(-i.A, i.L))[0, 0])
    gj = float((j.W @ np.linalg.solve(-j.A, j.L))[0, 0])
    if abs(gi * gj) < 1e-12:
        raise ValueError(f"pair {pair}: G_i(0) G_j(0) == {gi * gj:.3g}, cannot destabilise")
    gain = strength / np.sqrt(abs(gi * gj))
    cpl = dict(network.couplings)
    cpl[(i.id, j.id)] = _channel(np.zeros((i.p, j.q)), i.p, j.q, gain)
    cpl[(j.id, i.id)] = _channel(np.zeros((j.p, i.q)), j.p, i.q, float(np.sign(gi * gj)) * gain)
    return Network(network.subsystems, cpl, name=network.name), (pair[0], pair[1])


def passive_network(N: int, *, order: int = 2, topology: str = "tree", degree: float = 3.0,
                    strictness: float = 0.2, unstable: Iterable[int] = (),
                    seed: int | None = None, name: str | None = None) -> Network:
    """Strictly passive units coupled through a skew-symmetric (lossless) interconnection.

    Unit ``i`` is ``A_i = -(strictness + u_i) I + K_i`` (``u_i`` uniform in [0, 1],
    ``K_i`` skew), ``W_i = L_i^T`` (one port, ``|L_i| = 1``); an edge ``{i, j}`` has
    ``M_ij = g_ij``, ``M_ji = -g_ij`` with ``g_ij`` uniform in [-1, 1]. Then
    ``L M W + (L M W)^T = L (M + M^T) L^T = 0``, so the symmetric part of every
    ``A_cl(I)`` is that of ``blkdiag(A_i)``, ``<= -strictness I``: Assumption 1 holds
    with ``P = I`` as a block-diagonal Lyapunov certificate, and each unit is strictly
    passive with storage ``|x_i|^2 / 2`` (``P_i = I``, ``P_i L_i = W_i^T``). The
    coupling gains are not small: the certificate is the lossless structure, not a
    small-gain argument.

    Parameters
    ----------
    N : int
        Number of units (ids ``s1 .. sN``).
    order : int
        States per unit.
    topology : {"tree", "path", "grid", "random"}
        A uniform random labelled tree, a path, a square lattice (meshed), or a random
        graph with mean degree ``degree``.
    degree : float
        Mean degree of ``"random"``.
    strictness : float
        The passivity margin (``> 0``).
    unstable : iterable of int
        Positions whose ``A_i`` is replaced by ``+0.5 I + K_i`` (unstable on its own),
        so Assumption 1 fails at these singletons.
    seed : int, optional
    name : str, optional

    Returns
    -------
    Network

    Examples
    --------
    >>> net = passive_network(5, topology="path", seed=0)
    >>> net.N, net.graph.number_of_edges()
    (5, 8)
    """
    if N < 1 or order < 1:
        raise ValueError(f"N == {N}, order == {order}: both must be >= 1")
    if not strictness > 0:
        raise ValueError(f"strictness == {strictness!r}, must be > 0")
    g = np.random.default_rng(seed)
    if topology == "tree":
        edges = _prufer_tree(N, g)
    elif topology == "path":
        edges = [(k, k + 1) for k in range(N - 1)]
    elif topology == "grid":
        side = int(np.ceil(np.sqrt(N)))
        edges = [(k, k + 1) for k in range(N - 1) if (k + 1) % side]
        edges += [(k, k + side) for k in range(N - side)]
    elif topology == "random":
        gr = nx.fast_gnp_random_graph(N, min(1.0, degree / max(N - 1, 1)),
                                      seed=int(g.integers(2**31)))
        edges = [(int(i), int(j)) for i, j in gr.edges()]
    else:
        raise ValueError(f"topology == {topology!r}; use tree, path, grid or random")
    bad = set(int(k) for k in unstable)
    subs = []
    for k in range(N):
        r = g.standard_normal((order, order))
        shift = 0.5 if k in bad else -(strictness + g.uniform(0.0, 1.0))
        a = shift * np.eye(order) + (r - r.T)
        ell = g.standard_normal((order, 1))
        ell /= np.linalg.norm(ell)
        subs.append(Subsystem(f"s{k + 1}", a, ell, ell.T, g.standard_normal((1, order)),
                              B=g.standard_normal((order, 1))))
    cpl = {}
    for i, j in edges:
        u = g.uniform(-1.0, 1.0)
        cpl[(f"s{i + 1}", f"s{j + 1}")] = [[u]]
        cpl[(f"s{j + 1}", f"s{i + 1}")] = [[-u]]
    return Network(tuple(subs), cpl, name=name or f"passive {topology} N={N}")
