"""Sets for the search route: strongly connected pieces, exact evaluation, witnesses.

:class:`SetGraph` answers the graph questions of the search (strongly connected
components of an induced subgraph, the strongly connected subsets of a set, those up
to a size); :class:`Evaluator` evaluates sets exactly (the enclosures of
:func:`retro_lmi.numerics.abscissa_bounds`, then the exact step of
:mod:`retro_lmi.exact` on what they leave open) and merges them into a summary. The
witness functions turn any unstable or ill-posed set into a minimal one: shrink
greedily (remove a member, keep a bad strongly connected component of the rest), then
enumerate its strongly connected subsets: a smallest bad one among them has no bad
proper sub-network (a bad proper subset would have a bad, smaller, strongly connected
component). It is a smallest one of the whole network when every strongly connected
subset of the smaller sizes was evaluated too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from .. import subsets as _subsets
from ..kernels import closed_loop_batches
from ..numerics import (
    SEARCH_GROW_STEPS,
    SEARCH_SCREEN_SLACK,
    SEARCH_SCREEN_STATES,
    SEARCH_SMALLEST_CAP,
    SEARCH_WITNESS_SIZE,
    UNSTABLE,
)
from ..system import Network
from .summary import Subset, SubsetSummary, summarise_values

__all__ = ["Evaluator", "SetGraph", "Witness", "grow", "minimal_witness"]


class SetGraph:
    """Adjacency of the coupling graph as python sets (positions ``0..N-1``)."""

    def __init__(self, network: Network) -> None:
        g = network.graph
        n = network.N
        self.succ: list[set[int]] = [set() for _ in range(n)]
        self.pred: list[set[int]] = [set() for _ in range(n)]
        for j, i in g.edges():
            if i != j:
                self.succ[j].add(i)
                self.pred[i].add(j)
        self.nbr = [self.succ[k] | self.pred[k] for k in range(n)]
        self.graph = g

    def sccs(self, members: Iterable[int]) -> list[Subset]:
        """Strongly connected components of ``G[members]`` (sorted tuples, sorted)."""
        sub = self.graph.subgraph(list(members))
        return sorted((tuple(sorted(int(x) for x in c))
                       for c in nx.strongly_connected_components(sub)),
                      key=lambda c: (len(c), c))

    def is_sc(self, members: Sequence[int]) -> bool:
        """Whether ``G[members]`` is strongly connected."""
        ms = set(members)
        if not ms:
            return False
        start = next(iter(ms))
        for adj in (self.succ, self.pred):
            seen, stack = {start}, [start]
            while stack:
                for u in adj[stack.pop()] & ms:
                    if u not in seen:
                        seen.add(u)
                        stack.append(u)
            if len(seen) != len(ms):
                return False
        return True

    def sc_subsets(self, members: Sequence[int], cap: int,
                   deadline: float = math.inf) -> list[Subset] | None:
        """Every strongly connected subset of ``G[members]``; None beyond ``cap`` (or
        past ``deadline``)."""
        ms = sorted(members)
        sub = nx.relabel_nodes(self.graph.subgraph(ms), {v: k for k, v in enumerate(ms)})
        out: list[Subset] = []
        for c in _subsets.strongly_connected_subsets(sub):
            out.append(tuple(ms[k] for k in c))
            if len(out) > cap or (len(out) % 1024 == 0 and time.perf_counter() > deadline):
                return None
        return out

    def sc_subsets_upto(self, kmax: int, cap: int,
                        deadline: float = math.inf) -> list[Subset] | None:
        """Every strongly connected subset with at most ``kmax`` members (connected
        subsets by ESU, Wernicke 2006, then the directed test); None beyond ``cap``."""
        out: list[Subset] = []
        seen = 0
        for v in range(len(self.nbr)):
            stack: list[tuple[tuple[int, ...], list[int], frozenset[int]]] = [
                ((v,), sorted(u for u in self.nbr[v] if u > v),
                 frozenset(self.nbr[v] | {v}))]
            while stack:
                sub, ext, closed = stack.pop()
                seen += 1
                if seen > cap or (seen % 4096 == 0 and time.perf_counter() > deadline):
                    return None
                if len(sub) == 1 or self.is_sc(sub):
                    out.append(tuple(sorted(sub)))
                if len(sub) >= kmax:
                    continue
                rest = list(ext)
                while rest:
                    w = rest.pop()
                    new = rest + sorted(u for u in self.nbr[w] if u > v and u not in closed)
                    stack.append((sub + (w,), new, closed | self.nbr[w]))
        return out


@dataclass
class Evaluator:
    """Exact evaluation of strongly connected sets of one network (abscissa
    enclosures), with a cache of the small evaluations and a running summary."""

    network: Network
    margin: float
    rtol: float | None
    summary: SubsetSummary = field(default_factory=SubsetSummary)
    #: subset -> (value, upper enclosure, bad); bad: unstable or ill-posed
    cache: dict[Subset, tuple[float, float, bool]] = field(default_factory=dict)
    #: called with the number of sets evaluated after each evaluation
    progress: Callable[[int], None] | None = None
    #: subset -> plain largest real eigenvalue part (:meth:`screen`)
    screens: dict[Subset, float] = field(default_factory=dict)
    #: decide what the float enclosures leave open in exact arithmetic
    #: (:meth:`~retro_lmi.kernels.ClosedLoopBatch.bounds`)
    exact_step: bool = True

    def run(self, subsets: Sequence[Subset], *, keep: bool = True,
            count: bool = True) -> tuple[SubsetSummary, float]:
        """Evaluate ``subsets`` (each strongly connected; cached ones are skipped):
        their summary and the largest upper enclosure among the well-posed ones."""
        todo = [s for s in dict.fromkeys(subsets) if s not in self.cache]
        part = SubsetSummary()
        upper = max((self.cache[s][1] for s in subsets if s in self.cache),
                    default=-math.inf)
        for batch in closed_loop_batches(self.network, todo, rtol=self.rtol):
            bd = batch.bounds(self.margin, exact_step=self.exact_step)
            code = bd.classify(self.margin)
            part.merge(summarise_values(batch.rows, bd.value, batch.well_posed, code,
                                        bd.lower, bd.upper, bd.exact_skipped))
            wp = batch.well_posed
            if np.any(wp):
                upper = max(upper, float(np.max(bd.upper[wp])))
            if keep:
                for r, v, u, ok, c in zip(batch.rows, bd.value, bd.upper, wp, code,
                                          strict=True):
                    self.cache[tuple(int(x) for x in r)] = (
                        float(v) if ok else math.nan, float(u) if ok else math.inf,
                        bool((not ok) or c == UNSTABLE))
        if count:
            self.summary.merge(part)
        if self.progress is not None and part.checked:
            self.progress(part.checked)
        return part, upper

    def value(self, s: Subset) -> tuple[float, float, bool]:
        """``(value, upper, bad)`` of one strongly connected set."""
        if s not in self.cache:
            self.run([s])
        return self.cache[s]

    def states(self, s: Subset) -> int:
        """Number of states of the set ``s``."""
        off = self.network.offsets["n"]
        return int(sum(int(off[k + 1] - off[k]) for k in s))

    def screen(self, s: Subset) -> float:
        """The plain largest real part of the eigenvalues of ``A_cl(s)`` (no enclosure;
        ``inf`` when ill-posed): a screen for large sets, whose rigorous enclosure costs
        an eigenvector matrix and its inverse. Only a value above
        ``-SEARCH_SCREEN_SLACK`` (relative) sends the set to :meth:`value`."""
        if s in self.cache:
            return self.cache[s][0] if self.cache[s][1] < math.inf else math.inf
        if s not in self.screens:
            batch = next(iter(closed_loop_batches(self.network, [s], rtol=self.rtol)))
            self.screens[s] = (float(np.linalg.eigvals(batch.A_cl[0]).real.max())
                               if bool(batch.well_posed[0]) else math.inf)
        return self.screens[s]

    def maybe_bad(self, s: Subset) -> bool:
        """Whether ``s`` is bad (unstable or ill-posed), evaluated rigorously only when
        it is small or its screen is near or above zero (large sets far inside the
        stable region are left to the certificates and the enumeration that cover
        them)."""
        if s in self.cache or self.states(s) <= SEARCH_SCREEN_STATES:
            return self.value(s)[2]
        v = self.screen(s)
        scale = float(abs(self.network.sparse["A"]).sum(axis=0).max()) or 1.0
        if v < -SEARCH_SCREEN_SLACK * scale:
            return False
        return self.value(s)[2]


def _bad_sets(ev: Evaluator, sets: Iterable[Subset]) -> list[Subset]:
    """The bad sets among evaluated ones, fewest members first (then the largest
    abscissa, then lexicographic)."""
    bad = [c for c in sets if ev.cache[c][2]]
    return sorted(bad, key=lambda c: (len(c), -np.nan_to_num(ev.cache[c][0], nan=math.inf),
                                      c))


def shrink(ev: Evaluator, sg: SetGraph, bad: Subset, deadline: float) -> Subset:
    """Greedy shrinking of a bad set: while removing a member leaves a bad strongly
    connected component, continue with the smallest such component."""
    cur = bad
    while len(cur) > 1 and time.perf_counter() < deadline:
        cands: list[Subset] = []
        for m in cur:
            cands.extend(sg.sccs(x for x in cur if x != m))
        cands = sorted(set(cands), key=lambda c: (len(c), c))
        ev.run(cands)
        worse = [c for c in cands if ev.cache[c][2]]
        if not worse:
            break
        cur = worse[0]
    return cur


@dataclass
class Witness:
    """A bad (unstable or ill-posed) sub-network found by the search."""

    subset: Subset
    abscissa: float
    minimal: bool
    smallest_proved: bool
    notes: list[str] = field(default_factory=list)


def minimal_witness(ev: Evaluator, sg: SetGraph, bad: Subset, deadline: float
                    ) -> Witness:
    """Shrink ``bad``, enumerate the strongly connected subsets of the result (a
    smallest bad one is minimal), then try to prove it a smallest one of the network
    (every strongly connected subset of the smaller sizes evaluated)."""
    cur = shrink(ev, sg, bad, deadline)
    minimal = len(cur) <= 2
    notes: list[str] = []
    if not minimal and len(cur) <= SEARCH_WITNESS_SIZE:
        inner = sg.sc_subsets(cur, SEARCH_SMALLEST_CAP, deadline)
        if inner is not None:
            ev.run(inner)
            cur = (_bad_sets(ev, inner) or [cur])[0]
            minimal = True
    # sizes 1 and 2 are always evaluated (singletons, two-way pairs)
    proved = len(cur) <= 3
    if not proved and minimal:
        smaller = sg.sc_subsets_upto(len(cur) - 1, SEARCH_SMALLEST_CAP, deadline)
        if smaller is not None:
            ev.run(smaller)
            found = _bad_sets(ev, smaller)
            if found:  # a smaller bad set: the smallest of them is minimal and smallest
                cur = found[0]
            proved = True
        else:
            notes.append(f"smallest unstable not proved: more than {SEARCH_SMALLEST_CAP:,} "
                         f"strongly connected sub-networks have fewer than {len(cur)} members")
    if not minimal:
        notes.append(f"witness not proved minimal: its {len(cur)} members are too many to "
                     "enumerate its sub-networks")
    value = ev.value(cur)[0]
    return Witness(cur, value, minimal, proved, notes)


def grow(ev: Evaluator, sg: SetGraph, start: Subset, within: set[int],
         deadline: float, steps: int = SEARCH_GROW_STEPS) -> Subset:
    """Greedy growth of a near-unstable set inside ``within``: add the neighbour that
    keeps the set strongly connected and gives the largest abscissa, while it rises;
    returns the last set (a bad one as soon as one is met)."""
    cur = start
    val = ev.value(cur)[0]
    for _ in range(steps):
        if time.perf_counter() > deadline or ev.value(cur)[2]:
            break
        members = set(cur)
        cands = sorted({tuple(sorted(members | {k})) for m in cur for k in sg.nbr[m]
                        if k in within and k not in members})
        cands = [c for c in cands if sg.is_sc(c)]
        if not cands:
            break
        ev.run(cands)
        best = max(cands, key=lambda c: (ev.cache[c][2], np.nan_to_num(ev.cache[c][0],
                                                                        nan=math.inf)))
        bv = ev.cache[best][0]
        if not ev.cache[best][2] and not bv > val:
            break
        cur, val = best, bv
    return cur


def _quick_subsets(network: Network) -> list[Subset]:
    """The cheap decisive candidates: every singleton, every two-way coupled pair, and
    the strongly connected components of the full network (smallest first)."""
    g = network.graph
    cands: set[Subset] = {(k,) for k in range(network.N)}
    for j, i in g.edges():
        if i != j and g.has_edge(i, j):
            cands.add(tuple(sorted((i, j))))
    for comp in nx.strongly_connected_components(g):
        cands.add(tuple(sorted(int(x) for x in comp)))
    return sorted(cands, key=lambda c: (len(c), c))
