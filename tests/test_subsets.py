"""Tests for :mod:`retro_lmi.subsets`."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import networkx as nx
import numpy as np
import pytest

from retro_lmi.subsets import (
    _adjacency_masks,
    _general_masks,
    _mask_to_tuple,
    all_subsets,
    chunked,
    count_strongly_connected_subsets,
    is_symmetric,
    strongly_connected_subsets,
    subset_masks_by_size,
    total_subsets,
)

# ---------------------------------------------------------------------------------------------
# Helpers: independent brute force and graph generators
# ---------------------------------------------------------------------------------------------


def brute_force(graph: nx.DiGraph) -> set[tuple[int, ...]]:
    """All nonempty subsets S with G[S] strongly connected, checked by networkx."""
    nodes = sorted(graph.nodes)
    out: set[tuple[int, ...]] = set()
    for k in range(1, len(nodes) + 1):
        for subset in itertools.combinations(nodes, k):
            if nx.is_strongly_connected(graph.subgraph(subset)):
                out.add(subset)
    return out


def digraph_from_matrix(adj: np.ndarray) -> nx.DiGraph:
    """DiGraph on 0..n-1 with an edge j -> i whenever adj[i, j] is true."""
    n = adj.shape[0]
    graph = nx.DiGraph()
    graph.add_nodes_from(range(n))
    rows, cols = np.nonzero(adj)
    graph.add_edges_from((int(j), int(i)) for i, j in zip(rows, cols, strict=True))
    return graph


def random_digraph(n: int, p: float, seed: int, self_loops: bool = False) -> nx.DiGraph:
    rng = np.random.default_rng(seed)
    adj = rng.random((n, n)) < p
    if not self_loops:
        np.fill_diagonal(adj, False)
    return digraph_from_matrix(adj)


def random_symmetric(n: int, p: float, seed: int) -> nx.DiGraph:
    rng = np.random.default_rng(seed)
    upper = np.triu(rng.random((n, n)) < p, k=1)
    return digraph_from_matrix(upper | upper.T)


def random_tree(n: int, seed: int) -> nx.DiGraph:
    if n == 1:
        graph = nx.DiGraph()
        graph.add_node(0)
        return graph
    if n == 2:
        return nx.path_graph(2).to_directed()
    rng = np.random.default_rng(seed)
    prufer = [int(x) for x in rng.integers(0, n, size=n - 2)]
    return nx.from_prufer_sequence(prufer).to_directed()


def symmetric_with_self_loops(n: int, seed: int) -> nx.DiGraph:
    graph = random_symmetric(n, 0.3, seed)
    rng = np.random.default_rng(seed + 1000)
    graph.add_edges_from((int(i), int(i)) for i in np.flatnonzero(rng.random(n) < 0.5))
    return graph


def disconnected(n: int, seed: int) -> nx.DiGraph:
    """Two random blocks with no edges between them, nodes shuffled."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    half = n // 2
    adj = np.zeros((n, n), dtype=bool)
    block = rng.random((n, n)) < 0.5
    for part in (perm[:half], perm[half:]):
        adj[np.ix_(part, part)] = block[np.ix_(part, part)]
    np.fill_diagonal(adj, False)
    return digraph_from_matrix(adj)


def empty_edges(n: int, seed: int) -> nx.DiGraph:
    graph = nx.DiGraph()
    graph.add_nodes_from(range(n))
    return graph


GraphFactory = Callable[[int, int], nx.DiGraph]

FAMILIES: dict[str, GraphFactory] = {
    "path": lambda n, s: nx.path_graph(n).to_directed(),
    "directed_path": lambda n, s: nx.path_graph(n, create_using=nx.DiGraph),
    "tree": random_tree,
    "star": lambda n, s: nx.star_graph(n - 1).to_directed(),
    "cycle": lambda n, s: nx.cycle_graph(n).to_directed(),
    "directed_cycle": lambda n, s: nx.cycle_graph(n, create_using=nx.DiGraph),
    "complete": lambda n, s: nx.complete_graph(n).to_directed(),
    "er_symmetric_0.5": lambda n, s: random_symmetric(n, 0.5, s),
    "er_symmetric_0.2": lambda n, s: random_symmetric(n, 0.2, s),
    "er_directed_0.5": lambda n, s: random_digraph(n, 0.5, s),
    "er_directed_0.35": lambda n, s: random_digraph(n, 0.35, s),
    "er_directed_0.2": lambda n, s: random_digraph(n, 0.2, s),
    "er_directed_0.1": lambda n, s: random_digraph(n, 0.1, s),
    "directed_self_loops": lambda n, s: random_digraph(n, 0.3, s, self_loops=True),
    "symmetric_self_loops": symmetric_with_self_loops,
    "disconnected": disconnected,
    "empty_edges": empty_edges,
}


def make_graph(family: str, n: int, seed: int) -> nx.DiGraph:
    graph = FAMILIES[family](n, seed)
    graph.add_nodes_from(range(n))
    assert set(graph.nodes) == set(range(n))
    return graph


# ---------------------------------------------------------------------------------------------
# Enumeration versus brute force
# ---------------------------------------------------------------------------------------------


DETERMINISTIC_FAMILIES = [
    "path",
    "directed_path",
    "star",
    "cycle",
    "directed_cycle",
    "complete",
    "empty_edges",
]
RANDOM_FAMILIES = sorted(set(FAMILIES) - set(DETERMINISTIC_FAMILIES))


def check_against_brute_force(graph: nx.DiGraph) -> None:
    result = list(strongly_connected_subsets(graph))
    assert len(result) == len(set(result)), "duplicates"
    assert all(list(s) == sorted(s) and len(set(s)) == len(s) for s in result)
    assert all(type(i) is int for s in result for i in s)
    assert set(result) == brute_force(graph)
    assert count_strongly_connected_subsets(graph) == len(result)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 11])
@pytest.mark.parametrize("family", DETERMINISTIC_FAMILIES)
def test_matches_brute_force_deterministic(family: str, n: int) -> None:
    check_against_brute_force(make_graph(family, n, 0))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 11])
@pytest.mark.parametrize("family", RANDOM_FAMILIES)
def test_matches_brute_force_random(family: str, n: int, seed: int) -> None:
    check_against_brute_force(make_graph(family, n, seed))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n", [1, 4, 7, 10])
@pytest.mark.parametrize("p", [0.2, 0.5, 0.8])
def test_general_algorithm_on_symmetric_graphs(p: float, n: int, seed: int) -> None:
    """The general branching must agree with ESU where both apply."""
    graph = random_symmetric(n, p, seed)
    assert is_symmetric(graph)
    succ, pred = _adjacency_masks(graph, n)
    general = [_mask_to_tuple(m) for m in _general_masks(succ, pred, n)]
    esu = list(strongly_connected_subsets(graph))
    assert len(general) == len(set(general))
    assert len(esu) == len(set(esu))
    assert set(general) == set(esu) == brute_force(graph)


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("p", [0.1, 0.2, 0.35])
def test_random_directed_n11(p: float, seed: int) -> None:
    check_against_brute_force(random_digraph(11, p, seed))


@pytest.mark.parametrize("family", ["er_directed_0.35", "er_symmetric_0.5", "tree", "cycle"])
def test_order_deterministic_and_grouped(family: str) -> None:
    graph = make_graph(family, 9, 7)
    first = list(strongly_connected_subsets(graph))
    second = list(strongly_connected_subsets(graph.copy()))
    assert first == second
    minima = [s[0] for s in first]
    assert minima == sorted(minima)
    # The first subset of each group is the singleton of its smallest node.
    for v in range(9):
        assert first[minima.index(v)] == (v,)


def test_undirected_graph_is_treated_as_symmetric() -> None:
    graph = nx.cycle_graph(6)
    assert is_symmetric(graph)
    assert set(strongly_connected_subsets(graph)) == set(
        strongly_connected_subsets(graph.to_directed())
    )
    assert count_strongly_connected_subsets(graph) == 6 * 5 + 1


def test_zero_nodes() -> None:
    graph = nx.DiGraph()
    assert list(strongly_connected_subsets(graph)) == []
    assert count_strongly_connected_subsets(graph) == 0


def test_numpy_integer_nodes_accepted() -> None:
    graph = nx.DiGraph()
    graph.add_edges_from([(np.int64(0), np.int64(1)), (np.int64(1), np.int64(0))])
    graph.add_node(np.int64(2))
    assert sorted(strongly_connected_subsets(graph)) == [(0,), (0, 1), (1,), (2,)]


# ---------------------------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 5, 13, 40])
def test_path_closed_form(n: int) -> None:
    graph = nx.path_graph(n).to_directed()
    assert count_strongly_connected_subsets(graph) == n * (n + 1) // 2
    assert len(set(strongly_connected_subsets(graph))) == n * (n + 1) // 2


@pytest.mark.parametrize("leaves", [1, 2, 5, 12])
def test_star_closed_form(leaves: int) -> None:
    graph = nx.star_graph(leaves).to_directed()
    assert count_strongly_connected_subsets(graph) == 2**leaves + leaves


@pytest.mark.parametrize("n", [1, 2, 6, 14])
def test_complete_closed_form(n: int) -> None:
    graph = nx.complete_graph(n).to_directed()
    assert count_strongly_connected_subsets(graph) == 2**n - 1
    assert set(strongly_connected_subsets(graph)) == set(all_subsets(n))


@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_directed_cycle_closed_form(n: int) -> None:
    graph = nx.cycle_graph(n, create_using=nx.DiGraph)
    result = list(strongly_connected_subsets(graph))
    assert len(result) == n + 1
    assert set(result) == {(i,) for i in range(n)} | {tuple(range(n))}
    assert count_strongly_connected_subsets(graph) == n + 1


@pytest.mark.parametrize("n", [3, 4, 9, 25])
def test_undirected_cycle_closed_form(n: int) -> None:
    graph = nx.cycle_graph(n).to_directed()
    assert count_strongly_connected_subsets(graph) == n * (n - 1) + 1


def test_long_path_no_recursion_error() -> None:
    n = 1500
    graph = nx.path_graph(n).to_directed()
    total = 0
    for subset in strongly_connected_subsets(graph):
        total += 1
        if total % 99991 == 0:
            assert subset == tuple(range(subset[0], subset[-1] + 1))
    assert total == n * (n + 1) // 2
    assert count_strongly_connected_subsets(graph) == n * (n + 1) // 2


# ---------------------------------------------------------------------------------------------
# is_symmetric
# ---------------------------------------------------------------------------------------------


def test_is_symmetric() -> None:
    assert is_symmetric(nx.DiGraph())
    assert is_symmetric(nx.DiGraph([(0, 0)]))
    assert is_symmetric(nx.DiGraph([(0, 1), (1, 0), (1, 1)]))
    assert not is_symmetric(nx.DiGraph([(0, 1)]))
    assert not is_symmetric(nx.DiGraph([(0, 1), (1, 0), (1, 2)]))
    assert is_symmetric(nx.path_graph(4))
    assert not is_symmetric(nx.cycle_graph(3, create_using=nx.DiGraph))


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("nodes", "match"),
    [
        (["a", "b"], "non-integer node"),
        ([0.0, 1.0], "non-integer node"),
        ([False, True], "non-integer node"),
        ([0, 2], r"exactly the integers 0\.\.N-1"),
        ([1, 2, 3], r"exactly the integers 0\.\.N-1"),
        ([-1, 0], r"exactly the integers 0\.\.N-1"),
    ],
)
@pytest.mark.parametrize("func", [strongly_connected_subsets, count_strongly_connected_subsets])
def test_bad_nodes(func: Callable[[nx.DiGraph], object], nodes: list[object], match: str) -> None:
    graph = nx.DiGraph()
    graph.add_nodes_from(nodes)
    with pytest.raises(ValueError, match=match):
        func(graph)  # raised eagerly, without iterating


# ---------------------------------------------------------------------------------------------
# Brute-force helpers
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 2, 5, 9])
def test_all_subsets(n: int) -> None:
    result = list(all_subsets(n))
    assert len(result) == total_subsets(n) == 2**n - 1
    assert result == sorted(result, key=lambda s: (len(s), s))
    assert len(set(result)) == len(result)
    assert set(result) == {tuple(i for i in range(n) if mask >> i & 1) for mask in range(1, 2**n)}


def test_total_subsets() -> None:
    assert total_subsets(0) == 0
    assert total_subsets(1) == 1
    assert total_subsets(100) == 2**100 - 1
    with pytest.raises(ValueError, match="nonnegative"):
        total_subsets(-1)
    with pytest.raises(ValueError, match="nonnegative"):
        all_subsets(-1)


def expected_masks_by_size(n: int, start: int, stop: int) -> dict[int, list[tuple[int, ...]]]:
    out: dict[int, list[tuple[int, ...]]] = {}
    for mask in range(max(start, 1), min(stop, 2**n)):
        members = tuple(i for i in range(n) if mask >> i & 1)
        out.setdefault(len(members), []).append(members)
    return out


def check_masks(n: int, start: int, stop: int) -> None:
    result = subset_masks_by_size(n, start, stop)
    expected = expected_masks_by_size(n, start, stop)
    assert sorted(result) == sorted(expected)
    assert list(result) == sorted(result)
    for k, arr in result.items():
        assert arr.dtype == np.int64
        assert arr.shape == (len(expected[k]), k)
        assert [tuple(row) for row in arr.tolist()] == expected[k]


@pytest.mark.parametrize(
    ("start", "stop"),
    [(0, 10**9), (-5, 7), (1, 2), (0, 1), (3, 3), (5, 4), (17, 300), (255, 257), (2000, 4096)],
)
@pytest.mark.parametrize("n", [0, 1, 3, 8, 12])
def test_subset_masks_by_size_ranges(n: int, start: int, stop: int) -> None:
    check_masks(n, start, stop)


@pytest.mark.parametrize("chunk", [1, 7, 64, 1000, 5000])
@pytest.mark.parametrize("n", [1, 4, 10, 12])
def test_subset_masks_chunks_cover_everything_once(n: int, chunk: int) -> None:
    seen: list[tuple[int, ...]] = []
    for start in range(0, 2**n, chunk):
        if n <= 10:
            check_masks(n, start, start + chunk)
        for arr in subset_masks_by_size(n, start, start + chunk).values():
            seen.extend(tuple(row) for row in arr.tolist())
    assert len(seen) == total_subsets(n)
    assert set(seen) == set(all_subsets(n))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_subset_masks_n30(seed: int) -> None:
    n = 30
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, 2**n - 500))
    check_masks(n, start, start + 500)
    check_masks(n, 2**n - 300, 2**n + 10)
    top = subset_masks_by_size(n, 2**n - 1, 2**n)
    assert list(top) == [30]
    assert top[30].tolist() == [list(range(30))]


def test_subset_masks_bad_n() -> None:
    with pytest.raises(ValueError, match="nonnegative"):
        subset_masks_by_size(-1, 0, 1)
    with pytest.raises(ValueError, match="at most 62"):
        subset_masks_by_size(63, 0, 1)


@pytest.mark.parametrize("size", [1, 2, 3, 10])
@pytest.mark.parametrize("length", [0, 1, 5, 9, 10])
def test_chunked(length: int, size: int) -> None:
    chunks = list(chunked(iter(range(length)), size))
    assert [x for c in chunks for x in c] == list(range(length))
    assert all(len(c) == size for c in chunks[:-1])
    assert all(1 <= len(c) <= size for c in chunks)
    assert len(chunks) == -(-length // size)


@pytest.mark.parametrize("size", [0, -3])
def test_chunked_bad_size(size: int) -> None:
    with pytest.raises(ValueError, match="at least 1"):
        chunked([1, 2], size)


def test_huge_counts_are_written_not_refused() -> None:
    """2^N - 1 for N = 10^5 has 30,103 digits: Python refuses to print it, so reports
    write ``2^N - 1`` (JSON, repr, text) instead of failing at the end of a long run."""
    import dataclasses
    import json

    from retro_lmi.generators import radial_feeder
    from retro_lmi.resilience import check_assumption1
    from retro_lmi.subsets import COUNT_BITS_MAX, count_for_json, count_for_text

    n = 100_000
    total = (1 << n) - 1
    assert count_for_json(total) == "2^100000 - 1"
    assert count_for_text(total) == "2^100000 - 1"
    assert count_for_json((1 << COUNT_BITS_MAX) - 1) == (1 << COUNT_BITS_MAX) - 1
    assert count_for_json(1 << (COUNT_BITS_MAX + 5)) == f"~2^{COUNT_BITS_MAX + 6}"
    assert count_for_text(10**15 - 1) == f"{10**15 - 1:,}"
    assert count_for_text(1023) == "1,023"
    r = check_assumption1(radial_feeder(3))
    big = dataclasses.replace(r, subsets_total=total)
    d = json.loads(json.dumps(big.to_dict()))
    assert d["subsets_total"] == "2^100000 - 1" and d["subsets_checked"] == r.subsets_checked
    assert "subsets_total=2^100000 - 1" in repr(big)
    assert json.loads(json.dumps(r.to_dict()))["subsets_total"] == 7
