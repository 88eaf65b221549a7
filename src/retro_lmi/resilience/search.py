"""The certificate-guided search: Assumption 1 on networks too large to enumerate.

``Sigma_I`` is stable and well-posed iff every strongly connected component of
``G[I]`` is, and every strongly connected subset lies in one strongly connected
component ("part") of the full graph ``G``: each part is decided on its own, in
condensation order. Per part ``C``:

1. exact enumeration when ``C`` has few strongly connected subsets;
2. the whole-``C`` certificate (block-diagonal Lyapunov when ``Z = 0`` on ``C``, else
   dissipativity);
3. hard subsystems: a local certificate on each small neighbourhood; where one fails the
   neighbourhood is enumerated exactly (a witness if unstable) and its members are hard;
   the connected groups of hard subsystems become the clusters of the pattern
   certificate (:mod:`retro_lmi.resilience.patterns`);
4. branch and bound over nodes ``(F, S)`` = "every strongly connected ``I`` with
   ``F <= I <= S``": ``S`` shrinks to the strongly connected component of ``G[S]``
   containing ``F``; small nodes are enumerated, others bounded by a certificate (with
   one full Lyapunov block on ``F``), else split on a subsystem ``k``: ``(F+k, S)``
   and ``(F, S-k)``.

Any unstable or ill-posed set found becomes a minimal witness
(:mod:`retro_lmi.resilience.witness`). Certified parts get a margin by bisection on the
decay rate (:func:`retro_lmi.resilience.bounds.refine_margin`). The budget is checked
between certificates and enumerations; an interrupted run leaves a resumable
checkpoint (:mod:`retro_lmi.resilience.search_state`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import networkx as nx
import numpy as np

from ..exceptions import InvalidOptionError
from ..numerics import (
    DEFAULT_MARGIN,
    SEARCH_CHECKPOINT_SECONDS,
    SEARCH_EXACT_SUBSETS,
    SEARCH_GROW_ROUNDS,
    SEARCH_LOCAL_SIZE,
    SEARCH_MARGIN_STEPS,
    SEARCH_MAX_CLUSTER,
    SEARCH_NODE_FREE,
    SEARCH_SCREEN_STATES,
    WELL_POSED_RTOL,
)
from ..system import Network
from .bounds import (
    ClosedLoop,
    PartBound,
    bisect_decay,
    block_certificate,
    dissipativity_bound,
    pattern_bound,
    refine_margin,
)
from .report import Assumption1Report
from .search_report import search_report
from .search_state import SearchState
from .summary import Subset, _Summary
from .witness import Evaluator, SetGraph, Witness, _bad_sets, grow, minimal_witness

__all__ = ["check_search"]

Outcome = tuple[str, Any]


class _Search:
    """One run of the search (see the module text)."""

    def __init__(self, network: Network, margin: float, rtol: float | None,
                 deadline: float, margin_steps: int, solver: str | None,
                 exact_subsets: int, progress: Callable[[int], None] | None,
                 exact_step: bool = True) -> None:
        self.network, self.margin, self.deadline = network, margin, deadline
        self.margin_steps, self.solver, self.exact_subsets = margin_steps, solver, exact_subsets
        self.ev = Evaluator(network, margin, rtol, progress=progress, exact_step=exact_step)
        self.sg = SetGraph(network)
        self._cl: ClosedLoop | None = None
        self.notes: list[str] = []
        self.checkpoint: Any = None
        self.state = SearchState("")
        self.last_save = time.perf_counter()
        self.part_index = -1
        #: LMIs solved (certificates of parts, local hardness tests, cores, bisection)
        self.lmis = 0
        #: part index -> the evidence of its holding pattern certificate or its branch
        #: and bound tree (positions and arrays, for a certificate file; kept out of
        #: the checkpoint)
        self.evidence: dict[int, dict[str, Any]] = {}

    # ------------------------------------------------------------------ helpers
    @property
    def cl(self) -> ClosedLoop:
        if self._cl is None:
            self._cl = ClosedLoop(self.network)
        return self._cl

    def late(self) -> bool:
        return time.perf_counter() > self.deadline

    def zero_z(self, members: Subset) -> bool:
        return not any(np.any(self.network.subsystems[k].Z) for k in members)

    def certify(self, members: Subset, zero_z: bool, clusters: list[Subset],
                decay: float, full: Subset = ()) -> PartBound:
        """The certificate for every strongly connected ``I`` with
        ``full <= I <= members`` at ``decay``."""
        self.lmis += 1
        if not zero_z:
            return dissipativity_bound(self.network, members, decay=decay,
                                       solver=self.solver)
        if full or not clusters:
            return block_certificate(self.cl, members, full, decay=decay)
        return pattern_bound(self.network, members, clusters, decay=decay)

    def top_decay(self, members: Subset) -> float:
        """No decay above ``-(largest abscissa of a set evaluated in the part)``."""
        vals = [self.ev.value((k,))[0] for k in members] + [
            self.ev.screen(members) if self.ev.states(members) > SEARCH_SCREEN_STATES
            else self.ev.value(members)[0]]
        return -max(vals)

    def save(self, complete: bool = False, force: bool = False) -> None:
        if self.checkpoint is None:
            return
        if force or time.perf_counter() - self.last_save > SEARCH_CHECKPOINT_SECONDS:
            self.state.save(self.checkpoint, complete)
            self.last_save = time.perf_counter()

    def tight(self, sets: list[Subset], part: _Summary, up: float) -> float:
        """The margin an enumeration proves: enclosures tight to 1 % of the worst
        abscissa (:func:`retro_lmi.evidence.enumeration_margin`), else ``-up``."""
        from ..evidence import enumeration_margin

        cached = [self.ev.cache[c][0] for c in sets if c in self.ev.cache]
        worst = max([part.worst_value, *[v for v in cached if math.isfinite(v)]])
        # no deadline: the sets were just evaluated (at most SEARCH_EXACT_SUBSETS of
        # them, or one node's), and the second pass costs about as much; a margin that
        # depended on the time left would differ between a run and its resumption
        m = enumeration_margin(self.network, sets, worst=worst, margin=self.margin)
        return -up if m is None else max(m, -up)

    def record(self, members: Subset, by: str, margin: float | None, sets: int,
               clusters: list[Subset] | None = None) -> dict[str, Any]:
        return {"subsystems": list(members), "by": by,
                "clusters": [list(c) for c in clusters or []],
                "margin": None if margin is None or not math.isfinite(margin) else margin,
                "sets": int(sets)}

    # ------------------------------------------------------------------ the parts
    def part(self, members: Subset, current: dict[str, Any] | None,
             skip_whole: bool) -> Outcome:
        zero_z = self.zero_z(members)
        stage = None if current is None else current.get("stage", "bnb")
        if stage == "bnb":
            return self.bnb(members, zero_z, current or {})
        sets = self.sg.sc_subsets(members, self.exact_subsets, self.deadline)
        if sets is not None:
            part, up = self.ev.run(sets, keep=len(sets) <= 64)
            bad = self.bad_of(part, sets)
            if bad is not None:
                return "bad", bad
            if part.n_undecided:
                return "undecided", "the sign of an abscissa could not be decided"
            return "holds", self.record(members, "exact", self.tight(sets, part, up),
                                        len(sets))
        if self.late():
            return "open", ("budget", [])
        hi = self.top_decay(members)
        if self.ev.maybe_bad(members):
            return "bad", members

        def solve(clusters: list[Subset]) -> Callable[[float], PartBound]:
            return lambda a: self.certify(members, zero_z, clusters, a)

        if not skip_whole and stage is None:
            r = solve([])(self.margin)
            self.notes.extend(r.notes)
            if r.holds:
                m = refine_margin(solve([]), r, self.margin, hi, self.margin_steps,
                                  self.deadline)
                return "holds", self.record(members, r.by, m, 0)
            self.notes.append(f"part of {len(members)} subsystems: {r.by} failed "
                              f"({r.reason})")
        if self.late():
            self.state.current = {"part": self.part_index, "stage": "hardness",
                                  "summary": self.ev.summary.to_json()}
            return "open", ("budget", [])
        if stage in (None, "hardness"):
            hard, bad = self.hardness(members, zero_z)
            if bad is not None:
                return "bad", bad
            if self.late():
                self.state.current = {"part": self.part_index, "stage": "hardness",
                                      "summary": self.ev.summary.to_json()}
                return "open", ("budget", [])
        else:
            hard = tuple((current or {})["hard"])
        clusters = self.clusters(hard) if zero_z else []
        if self.late():
            self.state.current = {"part": self.part_index, "stage": "pattern",
                                  "hard": list(hard), "summary": self.ev.summary.to_json()}
            return "open", ("budget", clusters)
        for _round in range(SEARCH_GROW_ROUNDS + 1):
            if not clusters or self.late():
                break
            r = solve(clusters)(self.margin)
            self.notes.extend(r.notes)
            if r.holds:
                m, best = bisect_decay(solve(clusters), lambda b: -b.bound, r, self.margin,
                                       hi, steps=self.margin_steps, deadline=self.deadline)
                if best.evidence is not None:
                    self.evidence[self.part_index] = best.evidence
                return "holds", self.record(members, "pattern certificate", m, 0, clusters)
            self.notes.append(f"part of {len(members)} subsystems: pattern certificate "
                              f"with clusters of sizes {[len(c) for c in clusters]} failed "
                              f"({r.reason})")
            grown = self.grow_clusters(clusters, set(members))
            if grown == clusters:
                break
            clusters = grown
        return self.bnb(members, zero_z, {"stack": [[[], list(members)]], "memo": [],
                                          "margin": None, "sets": 0, "hard": list(hard),
                                          "clusters": [list(c) for c in clusters]})

    def strength(self, k: int, j: int) -> float:
        """Size of the coupling between subsystems ``k`` and ``j`` (both directions)."""
        ids, cpl = self.network.ids, self.network.couplings
        return sum(float(np.linalg.norm(cpl[key])) for key in
                   ((ids[k], ids[j]), (ids[j], ids[k])) if key in cpl)

    def grow_clusters(self, clusters: list[Subset], within: set[int]) -> list[Subset]:
        """Each cluster grown by its most strongly coupled neighbour (in ``within``, not
        in another cluster, while it has fewer than :data:`SEARCH_MAX_CLUSTER` members);
        clusters that become adjacent are merged (when the merged one is small enough)."""
        taken = set().union(*map(set, clusters))
        out = []
        for c in clusters:
            nb = sorted(set().union(*(self.sg.nbr[k] for k in c)) & within - taken)
            if nb and len(c) < SEARCH_MAX_CLUSTER:
                j = max(nb, key=lambda x: (sum(self.strength(k, x) for k in c), -x))
                taken.add(j)
                c = tuple(sorted((*c, j)))
            out.append(c)
        return self.clusters(tuple(sorted(set().union(*map(set, out)))))

    def bad_of(self, part: _Summary, sets: list[Subset]) -> Subset | None:
        """A bad set among evaluated ones (ill-posed or unstable), fewest members."""
        cands = list(part.ill_posed) + ([part.smallest_unstable[0]]
                                        if part.smallest_unstable else [])
        if not cands:
            return None
        return min(cands, key=lambda c: (len(c), c))

    def neighbourhood(self, k: int, within: set[int]) -> Subset:
        nb = sorted((self.sg.nbr[k] & within) - {k})
        if len(nb) >= SEARCH_LOCAL_SIZE:
            nb = sorted(nb, key=lambda j: (-self.strength(k, j), j))[:SEARCH_LOCAL_SIZE - 1]
        return tuple(sorted([k, *nb]))

    def hardness(self, members: Subset, zero_z: bool) -> tuple[Subset, Subset | None]:
        """Hard subsystems: members of small neighbourhoods whose local certificate
        fails (each is enumerated exactly: a bad set there is returned)."""
        within = set(members)
        hard: set[int] = set()
        covered: list[set[int]] = []
        for k in members:
            if self.late():
                break
            nb = self.neighbourhood(k, within)
            if len(nb) < 2 or any(set(nb) <= c for c in covered):
                continue
            self.lmis += 1
            r = (block_certificate(self.cl, nb, decay=self.margin) if zero_z else
                 dissipativity_bound(self.network, nb, decay=self.margin,
                                     solver=self.solver))
            if r.holds:
                covered.append(set(nb))
                continue
            sets = self.sg.sc_subsets(nb, 1 << SEARCH_LOCAL_SIZE) or []
            self.ev.run(sets)
            bad = _bad_sets(self.ev, sets)
            if bad:
                return tuple(sorted(hard)), bad[0]
            hard |= set(self.core(nb) if zero_z else nb)
        return tuple(sorted(hard)), None

    def core(self, nb: Subset) -> Subset:
        """A minimal part of the neighbourhood ``nb`` (whose block-diagonal certificate
        failed) that still has none: members are dropped one at a time while the
        certificate keeps failing and the rest stays connected. The hard subsystems are
        then the strongly coupled units themselves, not every neighbour of them (which
        would merge nearby clusters into one with ``2^8`` patterns)."""
        core = list(nb)
        for j in list(nb):
            if len(core) <= 2 or self.late():
                break
            trial = [x for x in core if x != j]
            if not nx.is_connected(self.sg.graph.subgraph(trial).to_undirected()):
                continue
            self.lmis += 1
            if not block_certificate(self.cl, tuple(trial), decay=self.margin).holds:
                core = trial
        return tuple(core)

    def clusters(self, hard: Subset) -> list[Subset]:
        """Connected groups of hard subsystems (adjacent ones merged), 2 to
        :data:`SEARCH_MAX_CLUSTER` members."""
        g = nx.Graph()
        g.add_nodes_from(hard)
        g.add_edges_from((a, b) for a in hard for b in self.sg.nbr[a] if b in g)
        out = [tuple(sorted(c)) for c in nx.connected_components(g)]
        big = [c for c in out if len(c) > SEARCH_MAX_CLUSTER]
        if big:
            self.notes.append(f"{len(big)} group(s) of hard subsystems larger than "
                              f"{SEARCH_MAX_CLUSTER} left to the branch and bound")
        return sorted(c for c in out if 2 <= len(c) <= SEARCH_MAX_CLUSTER)

    # ------------------------------------------------------------------ branch and bound
    def node_sets(self, F: Subset, S: Subset) -> list[Subset]:
        """Every strongly connected ``I`` with ``F <= I <= S`` (``S \\ F`` small)."""
        if not F:
            return self.sg.sc_subsets(S, 1 << (SEARCH_NODE_FREE + 1)) or []
        free = [k for k in S if k not in set(F)]
        out = []
        for mask in range(1 << len(free)):
            c = tuple(sorted(F + tuple(free[b] for b in range(len(free)) if mask >> b & 1)))
            if self.sg.is_sc(c):
                out.append(c)
        return out

    def bnb(self, members: Subset, zero_z: bool, st: dict[str, Any]) -> Outcome:
        stack = [(tuple(f), tuple(s)) for f, s in st["stack"]]
        memo = {(tuple(f), tuple(s)) for f, s in st["memo"]}
        margin = math.inf if st["margin"] is None else float(st["margin"])
        sets = int(st["sets"])
        hard = set(st["hard"])
        clusters = [tuple(c) for c in st["clusters"]]
        # the visited nodes (F, S) -> split or leaf evidence, for a certificate file;
        # not kept for a run resumed from a checkpoint (the tree would be partial)
        tree: dict[tuple[Subset, Subset], dict[str, Any]] | None = {} if not memo else None

        def snapshot() -> dict[str, Any]:
            return {"stack": [[list(f), list(s)] for f, s in stack],
                    "memo": sorted([list(f), list(s)] for f, s in memo),
                    "margin": margin if math.isfinite(margin) else None, "sets": sets,
                    "hard": sorted(hard), "clusters": [list(c) for c in clusters],
                    "summary": self.ev.summary.to_json()}

        while stack:
            if self.late():
                self.state.current = dict(snapshot(), part=self.part_index)
                return "open", ("budget", clusters)
            F, S = stack.pop()
            if (F, S) in memo:
                continue
            memo.add((F, S))
            comps = self.sg.sccs(S)
            if not F:
                if len(comps) > 1:
                    stack.extend(((), c) for c in reversed(comps) if len(c) > 1)
                    continue
            else:
                inside = [c for c in comps if F[0] in c]
                if not set(F) <= set(inside[0]):
                    continue  # F is split: no strongly connected I contains it
                S = inside[0]
            if self.ev.maybe_bad(S):
                return "bad", S
            free = [k for k in S if k not in set(F)]
            if len(free) <= SEARCH_NODE_FREE:
                found = self.node_sets(F, S)
                part, up = self.ev.run(found, keep=False)
                bad = self.bad_of(part, found)
                if bad is not None:
                    return "bad", bad
                if part.n_undecided:
                    return "undecided", "the sign of an abscissa could not be decided"
                margin, sets = min(margin, self.tight(found, part, up)), sets + len(found)
                if tree is not None:
                    tree[(F, S)] = {"sets": found}
                continue
            root = not F and S == members
            r = None if root else self.certify(
                S, zero_z, [c for c in clusters if set(c) <= set(S)], self.margin, F)
            if r is not None and r.holds:
                margin = min(margin, -r.bound)
                if tree is not None:
                    tree[(F, S)] = {"leaf": r.evidence}
                continue
            sf = set(F)

            def key(k: int, sf: set[int] = sf) -> tuple[bool, int, float, int]:
                return (k in hard, len(self.sg.nbr[k] & sf),
                        float(np.nan_to_num(self.ev.value((k,))[0], nan=math.inf)), -k)

            k = max(free, key=key)
            if tree is not None:
                tree[(F, S)] = {"split": k}
            stack.append((F, tuple(x for x in S if x != k)))
            stack.append((tuple(sorted((*F, k))), S))
            if self.checkpoint is not None:
                self.state.current = dict(snapshot(), part=self.part_index)
                self.save()
        self.state.current = None
        if tree is not None:
            self.evidence[self.part_index] = {"kind": "branch_and_bound",
                                              "decay": self.margin, "tree": tree}
        return "holds", self.record(members, "branch and bound", margin, sets, clusters)


def _components(network: Network) -> list[Subset]:
    """Strongly connected components of ``G`` in condensation (topological) order."""
    g = network.graph
    cond = nx.condensation(g)
    members = {c: tuple(sorted(int(x) for x in cond.nodes[c]["members"])) for c in cond}
    order = nx.lexicographical_topological_sort(cond, key=lambda c: members[c][0])
    return [members[c] for c in order]


def check_search(
    network: Network,
    *,
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    budget: float | None = 60.0,
    checkpoint: Any = None,
    progress: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
    margin_steps: int = SEARCH_MARGIN_STEPS,
    solver: str | None = None,
    exact_subsets: int = SEARCH_EXACT_SUBSETS,
    skip_whole: bool = False,
    notes: list[str] | None = None,
    exact_step: bool = True,
) -> Assumption1Report:
    """Decide Assumption 1 by the certificate-guided search (see the module text).

    Parameters
    ----------
    network : Network
    margin, rtol
        As for :func:`~retro_lmi.resilience.check_exact`.
    budget : float or None
        Seconds (checked between certificates and enumerations).
    checkpoint : path, optional
        Resumable state (``retro-lmi/search-checkpoint@1`` JSON, fingerprinted).
    progress : callable, optional
        Called with the number of sub-networks evaluated after each evaluation.
    on_total : callable, optional
        Called with the number of parts (strongly connected components of ``G``).
    margin_steps : int
        Bisection steps on the decay rate for the certified margin of a certified part.
    solver : str, optional
        Solver of the dissipativity certificate (parts with algebraic loops).
    exact_subsets : int
        A part with at most this many strongly connected subsets is enumerated.
    skip_whole : bool
        Skip the whole-part certificate when the part is the full network (the caller
        already tried it).
    notes : list of str, optional
        Notes to put first in the report.
    exact_step : bool
        Decide the sets the float enclosures leave open in exact rational arithmetic
        (:mod:`retro_lmi.exact`).

    Returns
    -------
    Assumption1Report
        ``decided_by`` is a list of records, one per decided part
        (``subsystems``, ``by``, ``clusters``, ``margin``, ``sets``);
        ``certified_margin``, ``components``, ``witness``, ``open_parts`` and
        ``best_candidate`` are filled (see :meth:`Assumption1Report.to_dict`).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[2.0]]})
    >>> r = check_search(net)
    >>> r.verdict, r.witness["subsystems"], r.witness["minimal"]
    ('fails', ['a', 'b'], True)
    """
    from .routes import _check_options, _quick_subsets
    from .runner import _check_budget, _fingerprint

    _check_options(margin, 1)
    _check_budget(budget)
    if not (isinstance(margin_steps, int) and margin_steps >= 0):
        raise InvalidOptionError(f"margin_steps == {margin_steps!r}, must be an integer >= 0")
    if not (isinstance(exact_subsets, int) and exact_subsets >= 1):
        raise InvalidOptionError(f"exact_subsets == {exact_subsets!r}, must be an integer "
                                 ">= 1")
    t0 = time.perf_counter()
    deadline = math.inf if budget is None else t0 + budget
    run = _Search(network, margin, rtol, deadline, margin_steps, solver, exact_subsets,
                  progress, exact_step)
    run.notes.extend(notes or [])
    fp = _fingerprint(network, "search", margin, rtol, margin_steps, exact_step)
    run.state = SearchState(fp)
    if checkpoint is not None:
        run.checkpoint = checkpoint
        run.state = SearchState.load(checkpoint, fp)
    quick = _quick_subsets(network)
    big = [c for c in quick if run.ev.states(c) > SEARCH_SCREEN_STATES]
    quick = [c for c in quick if run.ev.states(c) <= SEARCH_SCREEN_STATES]
    qpart, _ = run.ev.run(quick)
    if not (qpart.n_unstable or qpart.n_ill_posed):
        # the large quick sets (a whole strongly connected component) only when no small
        # one is bad already: their rigorous enclosure is the costly part
        more = [c for c in big if run.ev.maybe_bad(c)]
        qpart = qpart.merge(run.ev.run(more)[0]) if more else qpart
        quick += more
    quick_summary, run.ev.summary = run.ev.summary, _Summary()
    comps = _components(network)
    if on_total is not None:
        on_total(len(comps))
    witness: Witness | None = None
    open_parts: list[dict[str, Any]] = []
    bad = run.bad_of(qpart, quick)
    resumed = len(run.state.parts)
    for i, C in enumerate(comps):
        if bad is not None:
            break
        if i in run.state.parts:
            continue
        if run.late():
            open_parts.append({"subsystems": list(C), "clusters": [], "reason": "budget"})
            continue
        cur = run.state.current if (run.state.current or {}).get("part") == i else None
        if cur is not None:
            run.ev.summary = _Summary.from_json(cur["summary"])
        else:
            run.ev.summary = _Summary()
        run.part_index = i
        kind, what = run.part(C, cur, skip_whole and len(C) == network.N)
        if kind == "open":
            open_parts.append({"subsystems": list(C), "clusters": [list(c) for c in what[1]],
                               "reason": what[0]})
            continue
        run.state.done.merge(run.ev.summary)
        run.ev.summary = _Summary()
        if kind == "bad":
            bad = what
        elif kind == "undecided":
            open_parts.append({"subsystems": list(C), "clusters": [], "reason": what})
            run.state.parts[i] = run.record(C, "undecided", None, 0)
        else:
            run.state.parts[i] = what
        run.state.current = None
        run.save(force=True)
    if bad is not None:
        witness = minimal_witness(run.ev, run.sg, bad, deadline)
        run.notes.extend(witness.notes)
    candidate = None
    if witness is None and open_parts:
        worst = quick_summary.worst
        if worst is not None:
            within = set().union(*(set(p["subsystems"]) for p in open_parts))
            start = worst[0] if set(worst[0]) <= within else (min(within),)
            cand = grow(run.ev, run.sg, start, within, deadline)
            if run.ev.value(cand)[2]:
                witness = minimal_witness(run.ev, run.sg, cand, deadline)
            else:
                candidate = (cand, run.ev.value(cand)[0])
    total = quick_summary.merge(run.state.done).merge(run.ev.summary)
    run.save(complete=witness is not None or not open_parts, force=True)
    parts = [run.state.parts[i] for i in sorted(run.state.parts)
             if run.state.parts[i]["by"] != "undecided"]
    if resumed:
        run.notes.append(f"resumed from a checkpoint ({resumed} parts already decided)")
    rep = search_report(network, total, parts, open_parts, witness, candidate,
                        len(comps), run.notes, time.perf_counter() - t0, budget, checkpoint)
    rep.lmis_solved = run.lmis
    if rep.verdict == "holds" and run.evidence:
        rep.evidence = [dict(ev, subsystems=list(run.state.parts[i]["subsystems"]))
                        for i, ev in sorted(run.evidence.items()) if i in run.state.parts]
    return rep
