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
    "fragile_triangle",
    "ill_posed_triangle",
    "radial_feeder",
    "random_network",
    "random_stable_matrix",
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
