"""Enumeration of strongly connected node subsets of a coupling graph.

A networked system has ``N`` subsystems indexed ``0..N-1``.  Its coupling graph is a
:class:`networkx.DiGraph` on exactly these nodes, with an edge ``j -> i`` when subsystem ``i``
receives a signal from subsystem ``j``.  Self-loops are allowed and ignored for connectivity.

The main entry point, :func:`strongly_connected_subsets`, enumerates every nonempty subset
``I`` of nodes whose induced subgraph ``G[I]`` is strongly connected (a single node always
counts), each exactly once, with polynomial delay:

* for symmetric graphs (every edge has its reverse) strong connectivity of ``G[I]`` equals
  connectivity of the underlying undirected graph, and an ESU-style enumeration of connected
  induced subgraphs (Wernicke 2006) without size limit is used;
* for general digraphs a "required/allowed" branching is used, in which every live branch of
  the search tree contains at least one output.

Both algorithms work on Python ``int`` bitsets and use explicit stacks (no recursion), so
graphs with thousands of nodes (for instance long paths) are fine.

The module also offers brute-force helpers for exhaustive checks over all subsets:
:func:`all_subsets`, :func:`total_subsets`, the vectorised :func:`subset_masks_by_size` and the
generic :func:`chunked`.
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Iterable, Iterator
from typing import TypeVar

import networkx as nx
import numpy as np
import numpy.typing as npt

from .exceptions import InvalidOptionError

__all__ = [
    "all_subsets",
    "chunked",
    "count_strongly_connected_subsets",
    "is_symmetric",
    "popcount",
    "strongly_connected_subsets",
    "subset_masks_by_size",
    "total_subsets",
]

T = TypeVar("T")

#: Largest ``n`` accepted by :func:`subset_masks_by_size` (masks must fit in ``int64``).
_MAX_MASK_BITS = 62


# ---------------------------------------------------------------------------------------------
# Input handling
# ---------------------------------------------------------------------------------------------


def _num_nodes(graph: nx.DiGraph) -> int:
    """Return ``N`` after checking that the nodes of `graph` are exactly ``0..N-1``.

    Raises
    ------
    ValueError
        If a node is not an integer (``bool`` is rejected too) or the node set is not
        ``{0, ..., N-1}``.
    """
    nodes = list(graph.nodes)
    for node in nodes:
        if isinstance(node, bool) or not isinstance(node, numbers.Integral):
            raise InvalidOptionError(
                f"graph nodes must be the integers 0..N-1; got non-integer node {node!r}"
            )
    n = len(nodes)
    node_set = {int(node) for node in nodes}
    expected = set(range(n))
    if node_set != expected:
        missing = sorted(expected - node_set)
        unexpected = sorted(node_set - expected)
        raise InvalidOptionError(
            f"graph nodes must be exactly the integers 0..N-1 with N={n}; "
            f"missing {missing[:10]}, unexpected {unexpected[:10]}"
        )
    return n


def _adjacency_masks(graph: nx.DiGraph, n: int) -> tuple[list[int], list[int]]:
    """Return out- and in-neighbour bitmasks (self-loops removed) of a validated graph.

    An undirected :class:`networkx.Graph` is treated as the symmetric digraph with both
    orientations of every edge.
    """
    succ = [0] * n
    pred = [0] * n
    directed = bool(graph.is_directed())
    for u, v in graph.edges():
        j, i = int(u), int(v)
        if i == j:
            continue
        succ[j] |= 1 << i
        pred[i] |= 1 << j
        if not directed:
            succ[i] |= 1 << j
            pred[j] |= 1 << i
    return succ, pred


def _mask_to_tuple(mask: int) -> tuple[int, ...]:
    """Return the sorted member indices of a nonnegative bitmask."""
    if mask.bit_length() <= 64:
        out: list[int] = []
        while mask:
            low = mask & -mask
            out.append(low.bit_length() - 1)
            mask ^= low
        return tuple(out)
    bits = bin(mask)[:1:-1]  # least significant bit first
    result: list[int] = []
    pos = bits.find("1")
    while pos >= 0:
        result.append(pos)
        pos = bits.find("1", pos + 1)
    return tuple(result)


def is_symmetric(graph: nx.DiGraph) -> bool:
    """Return whether every non-self-loop edge of `graph` has its reverse.

    Parameters
    ----------
    graph : networkx.DiGraph
        Coupling graph.  An undirected :class:`networkx.Graph` is symmetric by definition.

    Returns
    -------
    bool
        ``True`` if for every edge ``u -> v`` with ``u != v`` the edge ``v -> u`` exists.

    Examples
    --------
    >>> import networkx as nx
    >>> is_symmetric(nx.path_graph(3).to_directed())
    True
    >>> is_symmetric(nx.DiGraph([(0, 1)]))
    False
    >>> is_symmetric(nx.DiGraph([(0, 0)]))
    True
    """
    if not graph.is_directed():
        return True
    return all(u == v or graph.has_edge(v, u) for u, v in graph.edges())


# ---------------------------------------------------------------------------------------------
# Enumeration algorithms
# ---------------------------------------------------------------------------------------------


def _esu_members(adj: list[int], n: int) -> Iterator[tuple[list[int], bool]]:
    """ESU enumeration of connected induced subgraphs of a symmetric graph.

    Yields ``(members, is_sorted)`` at every node of the search tree, where ``members`` is
    the *same* mutable list of nodes (in insertion order) each time, so consumers must copy
    it before resuming, and ``is_sorted`` tells whether it is currently increasing.  Roots
    ``v`` are taken in increasing order; from root ``v`` only nodes ``> v`` are added.  Each
    search-tree node keeps the remaining extension set and the closed neighbourhood
    ``N[V_sub]``; a child adds the lowest node ``w`` of the extension set, whose new extension
    set is the remaining one plus the exclusive neighbours of ``w`` (neighbours of ``w``
    outside ``N[V_sub]``) that are ``> v``.
    """
    full = (1 << n) - 1
    for v in range(n):
        greater = full & ~((1 << (v + 1)) - 1)
        members = [v]
        yield members, True
        ext_stack = [adj[v] & greater]
        closed_stack = [adj[v] | (1 << v)]
        sorted_stack = [True]
        while ext_stack:
            ext = ext_stack[-1]
            if not ext:
                ext_stack.pop()
                closed_stack.pop()
                sorted_stack.pop()
                members.pop()
                continue
            low = ext & -ext
            ext ^= low
            ext_stack[-1] = ext
            w = low.bit_length() - 1
            is_sorted = sorted_stack[-1] and w > members[-1]
            members.append(w)
            yield members, is_sorted
            closed = closed_stack[-1]
            adj_w = adj[w]
            ext_stack.append(ext | (adj_w & greater & ~closed))
            closed_stack.append(closed | adj_w)
            sorted_stack.append(is_sorted)


def _reach(start: int, allowed: int, adj: list[int]) -> int:
    """Return the nodes of `allowed` reachable from the bitmask `start` along `adj`."""
    seen = start
    frontier = start
    while frontier:
        nxt = 0
        while frontier:
            low = frontier & -frontier
            nxt |= adj[low.bit_length() - 1]
            frontier ^= low
        frontier = nxt & allowed & ~seen
        seen |= frontier
    return seen


def _general_masks(succ: list[int], pred: list[int], n: int) -> Iterator[int]:
    """Required/allowed branching enumeration of strongly connected induced subgraphs.

    Yields bitmasks.  For each root ``v`` (increasing), the search starts from
    ``required = {v}``, ``allowed = {v, ..., N-1}``.  At each search node ``allowed`` is
    replaced by the SCC ``X`` of ``G[allowed]`` containing ``v`` (forward and backward
    reachability intersected); the branch is dead if ``required`` is not inside ``X``.  If
    ``required == X`` then ``X`` is yielded; otherwise a node ``u`` of ``X \\ required``
    (the lowest one adjacent to ``required``) is chosen and the search branches on "u
    excluded" (explored first) and "u included".  The "included" branch always has the output
    ``X``, so every dead branch has a live sibling and the delay is polynomial.
    """
    full = (1 << n) - 1
    both = [s | p for s, p in zip(succ, pred, strict=True)]
    for v in range(n):
        vbit = 1 << v
        # frame: (required, allowed, neighbourhood of required, allowed already an SCC?)
        stack: list[tuple[int, int, int, bool]] = [(vbit, full & ~(vbit - 1), both[v], False)]
        while stack:
            req, allowed, nbr, is_scc = stack.pop()
            if is_scc:
                comp = allowed
            else:
                comp = _reach(vbit, allowed, succ) & _reach(vbit, allowed, pred)
                if req & ~comp:
                    continue
            if req == comp:
                yield comp
                continue
            cand = comp & ~req
            pick = cand & nbr or cand
            low = pick & -pick
            u = low.bit_length() - 1
            # Included branch: comp stays strongly connected and contains req | u.
            stack.append((req | low, comp, nbr | both[u], True))
            # Excluded branch, popped (explored) first.
            stack.append((req, comp ^ low, nbr, False))


def strongly_connected_subsets(graph: nx.DiGraph) -> Iterator[tuple[int, ...]]:
    """Enumerate the nonempty node subsets inducing a strongly connected subgraph.

    Parameters
    ----------
    graph : networkx.DiGraph
        Coupling graph on the nodes ``0..N-1`` (edge ``j -> i``: ``i`` receives from ``j``).
        Self-loops are ignored.  An undirected :class:`networkx.Graph` is treated as
        symmetric.

    Returns
    -------
    Iterator[tuple[int, ...]]
        Every subset ``I`` with ``G[I]`` strongly connected, as a sorted tuple, exactly once.
        Single nodes are always included.

    Raises
    ------
    ValueError
        If the nodes are not exactly the integers ``0..N-1`` (raised immediately, before
        iteration starts).

    Notes
    -----
    The enumeration has polynomial delay.  If :func:`is_symmetric` holds, connected induced
    subgraphs are listed with an ESU-style algorithm (Wernicke 2006); otherwise a
    required/allowed branching with SCC pruning is used.  Both use bitsets and explicit
    stacks, so no recursion limit applies.

    The order is deterministic for a given graph: subsets are grouped by their smallest node
    ``v`` in increasing order, and the first subset of each group is ``(v,)``.  Within a
    group the order is the depth-first order of the respective search tree (symmetric case:
    the lowest extension node is added first; general case: the "exclude" branch is explored
    before the "include" branch).  The order within a group therefore differs between the
    two algorithms, and is not lexicographic.

    Examples
    --------
    >>> import networkx as nx
    >>> list(strongly_connected_subsets(nx.path_graph(3).to_directed()))
    [(0,), (0, 1), (0, 1, 2), (1,), (1, 2), (2,)]
    >>> sorted(strongly_connected_subsets(nx.DiGraph([(0, 1), (1, 2), (2, 0)])))
    [(0,), (0, 1, 2), (1,), (2,)]
    """
    n = _num_nodes(graph)
    succ, pred = _adjacency_masks(graph, n)
    if succ == pred:  # symmetric (self-loops already removed)
        return _esu_tuples(succ, n)
    return (_mask_to_tuple(mask) for mask in _general_masks(succ, pred, n))


def _esu_tuples(adj: list[int], n: int) -> Iterator[tuple[int, ...]]:
    """Sorted-tuple view of :func:`_esu_members`."""
    for members, is_sorted in _esu_members(adj, n):
        yield tuple(members) if is_sorted else tuple(sorted(members))


def count_strongly_connected_subsets(graph: nx.DiGraph) -> int:
    """Count the nonempty node subsets inducing a strongly connected subgraph.

    Uses the same enumeration as :func:`strongly_connected_subsets` without building tuples.

    Parameters
    ----------
    graph : networkx.DiGraph
        Coupling graph on the nodes ``0..N-1``; see :func:`strongly_connected_subsets`.

    Returns
    -------
    int
        Number of subsets ``I`` (``I`` nonempty) with ``G[I]`` strongly connected.

    Raises
    ------
    ValueError
        If the nodes are not exactly the integers ``0..N-1``.

    Examples
    --------
    >>> import networkx as nx
    >>> count_strongly_connected_subsets(nx.path_graph(4).to_directed())
    10
    >>> count_strongly_connected_subsets(nx.cycle_graph(4, create_using=nx.DiGraph))
    5
    """
    n = _num_nodes(graph)
    succ, pred = _adjacency_masks(graph, n)
    if succ == pred:
        return sum(1 for _ in _esu_members(succ, n))
    return sum(1 for _ in _general_masks(succ, pred, n))


# ---------------------------------------------------------------------------------------------
# Brute-force helpers
# ---------------------------------------------------------------------------------------------


def _check_n(n: int) -> None:
    if n < 0:
        raise InvalidOptionError(f"n must be nonnegative, got {n}")


#: Counts with more bits than this are written as ``2^N - 1`` (or ``~2^B``): Python
#: refuses to print integers of more than 4,300 digits, and nobody reads them.
COUNT_BITS_MAX = 12_000


def count_for_json(count: int) -> int | str:
    """``count`` for JSON: the integer itself, or the string ``"2^N - 1"`` (``"~2^B"``)
    when it has more than :data:`COUNT_BITS_MAX` bits.

    Examples
    --------
    >>> count_for_json(1023)
    1023
    >>> count_for_json(total_subsets(100_000))
    '2^100000 - 1'
    """
    count = int(count)
    bits = count.bit_length()
    if bits <= COUNT_BITS_MAX:
        return count
    return f"2^{bits} - 1" if (count + 1) == 1 << bits else f"~2^{bits}"


def count_for_text(count: int) -> str:
    """``count`` for people: ``1,023``, or ``2^N - 1`` (``~2^B``) beyond 10^15.

    Examples
    --------
    >>> count_for_text(1023), count_for_text(total_subsets(60))
    ('1,023', '2^60 - 1')
    """
    count = int(count)
    if count < 10**15:
        return f"{count:,}"
    bits = count.bit_length()
    return f"2^{bits} - 1" if (count + 1) == 1 << bits else f"~2^{bits}"


def total_subsets(n: int) -> int:
    """Return the number ``2**n - 1`` of nonempty subsets of ``n`` elements.

    Parameters
    ----------
    n : int
        Number of elements, ``n >= 0``.

    Returns
    -------
    int
        ``2**n - 1`` as an exact Python integer.

    Raises
    ------
    ValueError
        If ``n < 0``.

    Examples
    --------
    >>> total_subsets(3)
    7
    >>> total_subsets(0)
    0
    """
    _check_n(n)
    return (1 << n) - 1


def all_subsets(n: int) -> Iterator[tuple[int, ...]]:
    """Yield all ``2**n - 1`` nonempty subsets of ``range(n)`` by brute force.

    Parameters
    ----------
    n : int
        Number of elements, ``n >= 0``.

    Yields
    ------
    tuple[int, ...]
        Sorted subsets, by increasing size and lexicographically within a size.

    Raises
    ------
    ValueError
        If ``n < 0``.

    Examples
    --------
    >>> list(all_subsets(3))
    [(0,), (1,), (2,), (0, 1), (0, 2), (1, 2), (0, 1, 2)]
    """
    _check_n(n)
    return _all_subsets(n)


def _all_subsets(n: int) -> Iterator[tuple[int, ...]]:
    for k in range(1, n + 1):
        yield from itertools.combinations(range(n), k)


def popcount(masks: npt.NDArray[np.int64], n: int) -> npt.NDArray[np.int64]:
    """Number of set bits of each of the ``n``-bit masks.

    Examples
    --------
    >>> popcount(np.array([0, 5, 7]), 3).tolist()
    [0, 2, 3]
    """
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(masks).astype(np.int64)
    counts = np.zeros(masks.shape, dtype=np.int64)  # pragma: no cover - numpy < 2
    for bit in range(n):  # pragma: no cover - numpy < 2
        counts += (masks >> bit) & 1
    return counts  # pragma: no cover - numpy < 2


def subset_masks_by_size(n: int, start: int, stop: int) -> dict[int, npt.NDArray[np.int64]]:
    """Group the bitmasks in ``[start, stop)`` by popcount, with their member indices.

    Bit ``i`` of a mask stands for element ``i``.  Splitting ``[0, 2**n)`` into consecutive
    ranges gives a chunked brute force over all nonempty subsets.

    Parameters
    ----------
    n : int
        Number of elements, ``0 <= n <= 62`` (masks are ``int64``).
    start, stop : int
        Half-open mask range; clipped to ``[1, 2**n)`` (the empty set is never returned).

    Returns
    -------
    dict[int, numpy.ndarray]
        For every size ``k`` occurring in the range (increasing keys), an ``int64`` array of
        shape ``(count_k, k)`` whose rows are the sorted member indices of the masks of
        popcount ``k``, in increasing mask order.  Empty if the clipped range is empty.

    Raises
    ------
    ValueError
        If `n` is outside ``[0, 62]``.

    Examples
    --------
    >>> groups = subset_masks_by_size(3, 0, 8)
    >>> sorted(groups)
    [1, 2, 3]
    >>> groups[2].tolist()
    [[0, 1], [0, 2], [1, 2]]
    >>> subset_masks_by_size(3, 5, 7)[2].tolist()
    [[0, 2], [1, 2]]
    """
    _check_n(n)
    if n > _MAX_MASK_BITS:
        raise InvalidOptionError(f"n must be at most {_MAX_MASK_BITS} for int64 masks, got {n}")
    lo = max(int(start), 1)
    hi = min(int(stop), 1 << n)
    if lo >= hi:
        return {}
    masks = np.arange(lo, hi, dtype=np.int64)
    counts = popcount(masks, n)
    result: dict[int, npt.NDArray[np.int64]] = {}
    for k in range(1, n + 1):
        sel = masks[counts == k]
        m = sel.shape[0]
        if m == 0:
            continue
        members = np.empty((m, k), dtype=np.int64)
        rows = np.arange(m)
        col = np.zeros(m, dtype=np.int64)
        for bit in range(n):
            has = ((sel >> bit) & 1).astype(bool)
            members[rows[has], col[has]] = bit
            col += has
        result[k] = members
    return result


def chunked(iterable: Iterable[T], size: int) -> Iterator[list[T]]:
    """Split `iterable` into consecutive lists of at most `size` items.

    Parameters
    ----------
    iterable : Iterable
        Items to split; consumed lazily.
    size : int
        Maximum chunk length, ``size >= 1``.

    Yields
    ------
    list
        Consecutive chunks; only the last one may be shorter than `size`.

    Raises
    ------
    ValueError
        If ``size < 1`` (raised immediately).

    Examples
    --------
    >>> list(chunked(range(5), 2))
    [[0, 1], [2, 3], [4]]
    """
    if size < 1:
        raise InvalidOptionError(f"chunk size must be at least 1, got {size}")
    return _chunked(iter(iterable), size)


def _chunked(iterator: Iterator[T], size: int) -> Iterator[list[T]]:
    while chunk := list(itertools.islice(iterator, size)):
        yield chunk
