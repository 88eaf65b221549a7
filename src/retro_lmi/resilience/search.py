"""The certificate-guided search: Assumption 1 on networks too large to enumerate.

``Sigma_I`` is stable and well-posed iff every strongly connected component of
``G[I]`` is, and every strongly connected subset lies in one strongly connected
component ("part") of the full graph ``G``: each part is decided on its own, in
condensation order. Per part ``C``:

1. exact enumeration when ``C`` has few strongly connected subsets;
2. the compositional certificates when ``Z = 0`` on ``C``
   (:func:`~retro_lmi.resilience.bounds.compositional_bound`: aggregate, then
   compositional dissipativity; no SDP over ``C``), then the whole-``C`` certificate
   (block-diagonal Lyapunov when ``Z = 0`` on ``C``, else dissipativity);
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

With ``jobs``/``backend``/``scheduler`` the parts run as tasks on a process pool or a
Dask cluster (:func:`retro_lmi.parallel.open_pool`, the network sent once per worker),
and a branch and bound whose root splits runs its two subtrees as two more tasks. The
quick sets, the witness search and the report stay in the calling process, which
merges the tasks' results in part order (the first bad part in condensation order is
the one a serial run stops at), so the answer is the serial one.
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
    CERTIFICATE_SDP_FIRST_STATES,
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
    compositional_bound,
    dissipativity_bound,
    pattern_bound,
    refine_margin,
)
from .margin import enumeration_margin
from .report import Assumption1Report, records_time_base
from .search_report import search_report
from .search_state import SearchState
from .summary import Subset, SubsetSummary
from .witness import (
    Evaluator,
    SetGraph,
    Witness,
    _bad_sets,
    _quick_subsets,
    grow,
    minimal_witness,
)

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
        #: return ("split", ...) at the root split of a fresh branch and bound instead
        #: of descending (the parallel search runs the two subtrees as tasks)
        self.split_root = False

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
            return self._dissipativity(members, decay)
        if full or not clusters:
            return block_certificate(self.cl, members, full, decay=decay)
        return pattern_bound(self.network, members, clusters, decay=decay)

    def _dissipativity(self, members: Subset, decay: float) -> PartBound:
        """:func:`dissipativity_bound`, in continuous time only: the search's part
        certificates and their branch-and-bound evidence are continuous-time (on a
        discrete network its parts are enumerated)."""
        if self.network.is_discrete:
            return PartBound(False, math.nan, "dissipativity certificate",
                             "the search's part certificates are continuous-time")
        return dissipativity_bound(self.network, members, decay=decay, solver=self.solver)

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

    def tight(self, sets: list[Subset], part: SubsetSummary, up: float) -> float:
        """The margin an enumeration proves: enclosures tight to 1 % of the worst
        abscissa (:func:`retro_lmi.resilience.margin.enumeration_margin`), else ``-up``."""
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

        # in order of cost (numerics.CERTIFICATE_SDP_FIRST_STATES): the compositional
        # certificates (local work per subsystem, one sparse test) before the
        # whole-part SDP on a large part, after it on a small one
        states = int(sum(self.network.offsets["n"][k + 1] - self.network.offsets["n"][k]
                         for k in members))
        order = ["compositional", "whole"] if states > CERTIFICATE_SDP_FIRST_STATES \
            else ["whole", "compositional"]
        for route in order if stage is None else ():
            if route == "compositional" and zero_z:
                rc = self.compositional(members)
                if rc.holds:
                    return "holds", self.record(members, rc.by, -rc.bound, 0)
            elif route == "whole" and not skip_whole:
                r = solve([])(self.margin)
                self.notes.extend(r.notes)
                if r.holds:
                    m = refine_margin(solve([]), r, self.margin, hi, self.margin_steps,
                                      self.deadline)
                    return "holds", self.record(members, r.by, m, 0)
                self.notes.append(f"part of {len(members)} subsystems: {r.by} failed "
                                  f"({r.reason})")
            if self.late():
                break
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

    def compositional(self, members: Subset) -> PartBound:
        """The compositional certificates of ``members`` (``Z = 0`` there); their
        evidence is kept for the certificate file."""
        left = None if not math.isfinite(self.deadline) else \
            max(self.deadline - time.perf_counter(), 1e-3)
        rc = compositional_bound(self.network, members, decay=self.margin, budget=left)
        self.notes.extend(rc.notes)
        if rc.holds:
            assert rc.evidence is not None
            self.evidence[self.part_index] = rc.evidence
        else:
            self.notes.append(f"part of {len(members)} subsystems: compositional "
                              f"certificates failed ({rc.reason})")
        return rc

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

    def bad_of(self, part: SubsetSummary, sets: list[Subset]) -> Subset | None:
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
                 self._dissipativity(nb, self.margin))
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
            if self.split_root and root and tree is not None and not tree:
                # the root of a fresh tree (nothing visited yet): its two subtrees, in
                # the order the loop would visit them
                return "split", {"root": [list(F), list(S)], "k": k,
                                 "nodes": [[sorted((*F, k)), list(S)],
                                           [list(F), [x for x in S if x != k]]],
                                 "hard": sorted(hard), "clusters": [list(c) for c in clusters]}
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


# ------------------------------------------------------------------ parts as tasks
#: ``id(network) -> (network, closed loop)`` in a worker: the network arrives once per
#: worker (:func:`retro_lmi.parallel.open_pool`), its closed loop is formed once
_WORKER_LOOPS: dict[int, tuple[Network, ClosedLoop]] = {}

#: What a task of the parallel search returns (see :func:`_part_job`).
_Result = dict[str, Any]


def _worker_loop(network: Network) -> ClosedLoop:
    hit = _WORKER_LOOPS.get(id(network))
    if hit is None or hit[0] is not network:
        hit = (network, ClosedLoop(network))
        _WORKER_LOOPS.clear()
        _WORKER_LOOPS[id(network)] = hit
    return hit[1]


def _part_job(network: Network, opts: dict[str, Any], index: int, members: Subset,
              current: dict[str, Any] | None, skip_whole: bool,
              seed: tuple[dict[Subset, Any], dict[Subset, float]],
              deadline_wall: float | None, subtree: dict[str, Any] | None) -> _Result:
    """Part ``index`` of a parallel search (or, ``subtree`` given, one subtree of its
    branch and bound: a branch-and-bound state), run in a worker.

    ``seed`` holds the parent's evaluations of sets inside the part (the quick sets; a
    subtree gets those of its part's first stage), so the worker skips what the serial
    search would find in its cache: the summaries and margins are the serial ones.
    ``deadline_wall`` is a ``time.time()`` (the clocks of ``time.perf_counter`` differ
    between machines). The result: ``kind`` and ``what`` as from :meth:`_Search.part`
    (``kind == "split"``: ``what`` names the root's two subtrees), the part's
    ``summary``, ``notes``, ``lmis``, ``evidence``, the state to resume an ``open``
    part from (``current``), the evaluations of a bad, open or split part (``cache``,
    ``screens``; for the parent's witness search or the subtrees) and the number of sets
    evaluated (``checked``).
    """
    deadline = (math.inf if deadline_wall is None
                else time.perf_counter() + (deadline_wall - time.time()))
    counted: list[int] = []
    run = _Search(network, opts["margin"], opts["rtol"], deadline, opts["margin_steps"],
                  opts["solver"], opts["exact_subsets"], counted.append, opts["exact_step"])
    out: _Result = {"kind": "open", "what": ("budget", []), "summary": SubsetSummary(),
                    "notes": [], "lmis": 0, "evidence": None, "current": current,
                    "cache": {}, "screens": {}, "checked": 0}
    if subtree is None and run.late():
        return out   # not started: open, as a part the serial search reaches too late
    run.ev.cache.update(seed[0])
    run.ev.screens.update(seed[1])
    run.part_index = index
    zero_z = run.zero_z(members)
    if zero_z:
        run._cl = _worker_loop(network)
    run.ev.summary = (SubsetSummary() if current is None
                      else SubsetSummary.from_json(current["summary"]))
    if subtree is None:
        run.split_root = True
        kind, what = run.part(members, current, skip_whole)
    else:
        kind, what = run.bnb(members, zero_z, subtree)
    out.update(kind=kind, what=what, summary=run.ev.summary, notes=run.notes,
               lmis=run.lmis, evidence=run.evidence.get(index),
               current=run.state.current or current, checked=sum(counted))
    if kind in ("bad", "open", "split"):
        out.update(cache=run.ev.cache, screens=run.ev.screens)
    return out


def _join_split(run: _Search, members: Subset, first: _Result,
                subs: list[_Result | None]) -> _Result:
    """One part's result from its first stage and its two subtrees (in the order the
    serial branch and bound visits them; the second is None when the first was bad)."""
    info = first["what"]
    clusters = [tuple(c) for c in info["clusters"]]
    used = [first]
    out: _Result = {"kind": "holds", "what": None, "evidence": None, "current": None}
    for sub in subs:
        if sub is None:
            break
        used.append(sub)
        if sub["kind"] in ("bad", "undecided"):
            out.update(kind=sub["kind"], what=sub["what"])
            break
    summary = SubsetSummary()
    for r in used:
        summary.merge(r["summary"])
    cache: dict[Subset, Any] = {}
    screens: dict[Subset, float] = {}
    for r in used:
        cache.update(r["cache"])
        screens.update(r["screens"])
    out.update(summary=summary, notes=[n for r in used for n in r["notes"]],
               lmis=sum(int(r["lmis"]) for r in used), cache=cache, screens=screens)
    if out["kind"] != "holds":
        return out
    done = [s for s in subs if s is not None]
    margin, sets = math.inf, 0
    if any(s["kind"] == "open" for s in done):
        # a resumable branch-and-bound state: the open nodes of both subtrees (the first
        # subtree's on top, as the serial loop would pop them)
        stack: list[Any] = []
        memo: list[Any] = [info["root"]]
        for s in reversed(done):
            if s["kind"] == "open":
                cur = s["current"]
                stack += cur["stack"]
                memo += cur["memo"]
                m, n = cur["margin"], cur["sets"]
            else:
                m, n = s["what"]["margin"], s["what"]["sets"]
            margin, sets = min(margin, math.inf if m is None else float(m)), sets + int(n)
        out.update(kind="open", what=("budget", clusters), current={
            "stack": stack, "memo": sorted(memo),
            "margin": margin if math.isfinite(margin) else None, "sets": sets,
            "hard": list(info["hard"]), "clusters": [list(c) for c in clusters],
            "summary": summary.to_json(), "part": run.part_index})
        return out
    tree: dict[tuple[Subset, Subset], dict[str, Any]] | None = {
        (tuple(info["root"][0]), tuple(info["root"][1])): {"split": info["k"]}}
    for s in done:
        m = s["what"]["margin"]
        margin, sets = min(margin, math.inf if m is None else float(m)), \
            sets + int(s["what"]["sets"])
        if tree is not None and s["evidence"] is not None:
            tree.update(s["evidence"]["tree"])
        else:
            tree = None
    out["what"] = run.record(members, "branch and bound", margin, sets, clusters)
    if tree is not None:
        out["evidence"] = {"kind": "branch_and_bound", "decay": run.margin, "tree": tree}
    return out


def _search_parallel(run: _Search, comps: list[Subset], skip_whole: bool,
                     opts: dict[str, Any], deadline_wall: float | None,
                     progress: Callable[[int], None] | None, jobs: int, backend: str,
                     scheduler: str | None) -> tuple[Subset | None, list[dict[str, Any]]]:
    """The parts of ``comps`` not decided yet as tasks (see :func:`check_search`): the
    first bad set found (in the order of the parts) and the open parts.

    The outcome is the serial one: the bad part taken is the first in condensation order
    (every earlier part is waited for; later ones are cancelled and forgotten), and the
    records, summaries, notes, LMI counts and evidence of the parts the serial search
    would have run are merged in part order. The checkpoint is saved as each part
    finishes; every part left in progress goes to ``SearchState.partial``."""
    from collections import deque

    from ..parallel import open_pool

    state = run.state
    if state.current is not None:
        state.partial[int(state.current["part"])] = state.current
        state.current = None
    todo = [i for i in range(len(comps)) if i not in state.parts]
    where = {k: i for i, c in enumerate(comps) for k in c}
    seeds: dict[int, tuple[dict[Subset, Any], dict[Subset, float]]] = {
        i: ({}, {}) for i in todo}

    def inside(sset: Subset) -> int | None:
        i = where[sset[0]]
        return i if i in seeds and all(where[k] == i for k in sset) else None

    for sset, v in run.ev.cache.items():
        if (i := inside(sset)) is not None:
            seeds[i][0][sset] = v
    for sset, x in run.ev.screens.items():
        if (i := inside(sset)) is not None:
            seeds[i][1][sset] = x
    done0 = SubsetSummary().merge(state.done)
    results: dict[int, _Result] = {}
    decided_here: set[int] = set()
    first_bad = len(comps)
    splits: dict[int, dict[str, Any]] = {}
    tasks: dict[int, tuple[int, int | None]] = {}

    def not_run(i: int) -> _Result:
        return {"kind": "open", "what": ("budget", []), "summary": SubsetSummary(), "notes": [],
                "lmis": 0, "evidence": None, "current": state.in_progress(i), "cache": {},
                "screens": {}}

    def finish(i: int, res: _Result) -> None:
        nonlocal first_bad
        results[i] = res
        kind = res["kind"]
        if kind == "bad" and i < first_bad:
            first_bad = i
            for tok, (j, _sub) in list(tasks.items()):
                if j > i:
                    pool.cancel(tok)
                    del tasks[tok]
        elif kind in ("holds", "undecided"):
            state.parts[i] = (res["what"] if kind == "holds"
                              else run.record(comps[i], "undecided", None, 0))
            state.done.merge(res["summary"])
            state.partial.pop(i, None)
            decided_here.add(i)
            run.save(force=True)
        elif kind == "open" and res["current"] is not None:
            state.partial[i] = res["current"]

    queue = deque(todo)
    if run.late() or not todo:   # not even worth starting the workers
        while queue:
            i = queue.popleft()
            finish(i, not_run(i))
    else:
        with open_pool(run.network, jobs=jobs, backend=backend, scheduler=scheduler) as pool:
            limit = 2 * pool.slots

            def submit(i: int, sub: int | None, cur: dict[str, Any] | None,
                       subtree: dict[str, Any] | None,
                       seed: tuple[dict[Subset, Any], dict[Subset, float]]) -> int:
                tok = pool.submit(_part_job, (opts, i, comps[i], cur,
                                              skip_whole and len(comps[i]) == run.network.N,
                                              seed, deadline_wall, subtree))
                tasks[tok] = (i, sub)
                return tok

            while True:
                while queue and len(tasks) < limit:
                    i = queue.popleft()
                    if i > first_bad:
                        continue
                    if run.late():
                        finish(i, not_run(i))
                    else:
                        submit(i, None, state.in_progress(i), None, seeds[i])
                if not tasks or all(j > first_bad for j, _ in tasks.values()):
                    if not queue or queue[0] > first_bad:
                        break
                    continue
                for tok, res in pool.wait_any():
                    if tok not in tasks:
                        continue
                    i, sub = tasks.pop(tok)
                    if progress is not None and res.get("checked"):
                        progress(int(res["checked"]))
                    if i > first_bad:
                        continue
                    if sub is None and res["kind"] == "split":
                        info = res["what"]
                        sp = splits[i] = {"first": res, "subs": [None, None], "toks": []}
                        for b, node in enumerate(info["nodes"]):
                            st = {"stack": [node], "memo": [], "margin": None, "sets": 0,
                                  "hard": info["hard"], "clusters": info["clusters"]}
                            sp["toks"].append(submit(i, b, None, st,
                                                     (res["cache"], res["screens"])))
                        continue
                    if sub is None:
                        finish(i, res)
                        continue
                    sp = splits[i]
                    sp["subs"][sub] = res
                    a, b = sp["subs"]
                    if a is not None and a["kind"] in ("bad", "undecided"):
                        if b is None:   # the serial search stops at the first subtree
                            pool.cancel(sp["toks"][1])
                            tasks.pop(sp["toks"][1], None)
                        finish(i, _join_split(run, comps[i], sp["first"], [a, None]))
                    elif a is not None and b is not None:
                        finish(i, _join_split(run, comps[i], sp["first"], [a, b]))
    # the serial search stops at the first bad part: forget what was decided after it
    for i in decided_here:
        if i > first_bad:
            del state.parts[i]
    state.done = done0
    open_parts: list[dict[str, Any]] = []
    in_progress = SubsetSummary()
    for i in sorted(results):
        if i > first_bad:
            continue
        res = results[i]
        kind, what = res["kind"], res["what"]
        run.notes.extend(res["notes"])
        run.lmis += int(res["lmis"])
        if kind in ("bad", "open"):
            run.ev.cache.update(res["cache"])
            run.ev.screens.update(res["screens"])
        if kind == "open":
            in_progress.merge(res["summary"])
            open_parts.append({"subsystems": list(comps[i]),
                               "clusters": [list(c) for c in what[1]], "reason": what[0]})
            continue
        state.done.merge(res["summary"])
        if kind == "undecided":
            open_parts.append({"subsystems": list(comps[i]), "clusters": [], "reason": what})
        elif kind == "holds" and res["evidence"] is not None:
            run.evidence[i] = res["evidence"]
    for i in list(state.partial):
        if i in state.parts:
            del state.partial[i]
    run.ev.summary = in_progress
    bad = results[first_bad]["what"] if first_bad < len(comps) else None
    return bad, open_parts


@records_time_base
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
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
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
        Called with the number of sub-networks evaluated after each evaluation (in
        parallel: after each task, with the task's count).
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
    jobs : int
        Workers for the parts (strongly connected components, decided independently)
        and the two top subtrees of a part's branch and bound, run as tasks.
    backend : {"auto", "serial", "processes", "dask"}
        Where the tasks run (:func:`retro_lmi.parallel.resolve_backend`: ``auto`` is
        ``serial`` for ``jobs == 1``, ``dask`` with a ``scheduler``, else
        ``processes``). The network goes once to each worker; the quick sets, the
        witness search and the report stay in this process. The answer (verdict,
        records, witness, margin, evidence) is the serial one; with a budget, parts
        whose tasks had not started when it ended are open (reason ``budget``).
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler (``tcp://host:port``);
        without it the dask backend starts a ``LocalCluster`` of ``jobs`` workers and
        closes it at the end.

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
    from ..parallel import resolve_backend
    from .runner import _check_budget, _check_options, _fingerprint

    _check_options(margin, 1)
    _check_budget(budget)
    kind_of_run = resolve_backend(backend, jobs, scheduler)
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
    quick_summary, run.ev.summary = run.ev.summary, SubsetSummary()
    comps = _components(network)
    if on_total is not None:
        on_total(len(comps))
    witness: Witness | None = None
    open_parts: list[dict[str, Any]] = []
    bad = run.bad_of(qpart, quick)
    resumed = len(run.state.parts)
    if kind_of_run != "serial" and bad is None:
        opts = {"margin": margin, "rtol": rtol, "margin_steps": margin_steps,
                "solver": solver, "exact_subsets": exact_subsets, "exact_step": exact_step}
        wall = None if budget is None else time.time() + (deadline - time.perf_counter())
        bad, open_parts = _search_parallel(run, comps, skip_whole, opts, wall, progress,
                                           jobs, backend, scheduler)
        comps_serial: list[Subset] = []
    else:
        comps_serial = comps
    for i, C in enumerate(comps_serial):
        if bad is not None:
            break
        if i in run.state.parts:
            continue
        if run.late():
            open_parts.append({"subsystems": list(C), "clusters": [], "reason": "budget"})
            continue
        cur = run.state.in_progress(i)
        if run.state.current is not None and run.state.current.get("part") != i:
            # (a parallel run's checkpoint: several parts in progress)
            run.state.partial[int(run.state.current["part"])] = run.state.current
            run.state.current = None
        run.state.partial.pop(i, None)
        if cur is not None:
            run.ev.summary = SubsetSummary.from_json(cur["summary"])
        else:
            run.ev.summary = SubsetSummary()
        run.part_index = i
        kind, what = run.part(C, cur, skip_whole and len(C) == network.N)
        if kind == "open":
            open_parts.append({"subsystems": list(C), "clusters": [list(c) for c in what[1]],
                               "reason": what[0]})
            continue
        run.state.done.merge(run.ev.summary)
        run.ev.summary = SubsetSummary()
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
        rep.evidence = [ev if ev["kind"] in ("aggregate", "compositional") else
                        dict(ev, subsystems=list(run.state.parts[i]["subsystems"]))
                        for i, ev in sorted(run.evidence.items()) if i in run.state.parts]
    return rep
