"""The routes that decide Assumption 1: exact, brute force, and ``auto``.

:func:`check_exact` enumerates the strongly connected induced sub-networks,
:func:`check_brute_force` all ``2^N - 1`` of them, and :func:`check_assumption1`
picks a route: for ``auto``, the quick decisive subsets first (singletons, two-way
pairs, the full network's strongly connected components), then the exact check when
its predicted cost is small, then the certificates of
:mod:`retro_lmi.resilience.certificates`, then the exact check within the budget.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any, Literal

import numpy as np

from .. import subsets as _subsets
from ..exceptions import InvalidOptionError
from ..io import NetworkLike, as_network
from ..numerics import (
    CERTIFICATE_SDP_FIRST_STATES,
    CERTIFIED_MARGIN_PASS_FACTOR,
    CERTIFIED_MARGIN_PASS_MAX_S,
    CERTIFIED_MARGIN_RTOL,
    CERTIFIED_MARGIN_STEPS,
    DEFAULT_MARGIN,
    WELL_POSED_RTOL,
)
from ..system import Network
from .bounds import bisect_decay, compositional_bound
from .certificates import dissipativity_certificate, lyapunov_certificate
from .margin import enumeration_margin
from .report import Assumption1Report, _report_from, records_time_base
from .runner import _check_budget, _check_options, _cost_chunks, _finish, _run_chunks
from .search import _components, check_search
from .summary import Subset, _summarise_masks, _summarise_subsets
from .witness import _quick_subsets

__all__ = [
    "AUTO_MAX_SUBSETS",
    "BRUTE_CHUNK",
    "EXACT_CHUNK",
    "METHODS",
    "Method",
    "check_assumption1",
    "check_brute_force",
    "check_exact",
]

#: Subsets per chunk in the exact check.
EXACT_CHUNK = 4096
#: Bitmasks per chunk in the brute-force check.
BRUTE_CHUNK = 1 << 16

Method = Literal["auto", "exact", "brute", "certificate", "search"]
#: The accepted values of ``method``.
METHODS: tuple[Method, ...] = ("auto", "exact", "brute", "certificate", "search")


@records_time_base
def check_exact(
    network: NetworkLike,
    *,
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    chunk: int = EXACT_CHUNK,
    progress: Callable[[int], None] | None = None,
    budget: float | None = None,
    exact_step: bool = True,
) -> Assumption1Report:
    """Exact Assumption 1 check over the strongly connected induced sub-networks.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    margin : float
        Stable means spectral abscissa ``< -margin``.
    rtol : float
        Well-posedness threshold (reciprocal condition number of ``I - Z_I M_II``).
    jobs : int
        Workers (1: in this process).
    backend : {"auto", "serial", "processes", "dask"}
        See :mod:`retro_lmi.parallel`.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    checkpoint : path, optional
        Progress file: finished chunks and the merged findings are saved there (at
        least every 2 s and on interruption); a rerun with the same file resumes.
    first_failure : bool
        Stop at the first chunk with an unstable or ill-posed sub-network (the counts
        are then partial and ``smallest_unstable`` is the smallest found so far).
    chunk : int
        Subsets per chunk.
    progress : callable, optional
        Called with the number of subsets finished after each chunk.
    budget : float, optional
        Seconds; the run stops after the chunk that exceeds it and the verdict is then
        "undecided" unless a failure was found (resume with ``checkpoint``).
    exact_step : bool
        Decide the blocks the float enclosures leave open in exact rational arithmetic
        (:mod:`retro_lmi.exact`); False: they stay undecided.

    Returns
    -------
    Assumption1Report
        Each strongly connected sub-network is one block; its abscissa is decided
        with the enclosure of :func:`retro_lmi.numerics.abscissa_bounds`, then the
        exact step.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "abc"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]],
    ...                   ("b", "c"): [[0.5]], ("c", "b"): [[0.5]]})
    >>> r = check_exact(net)
    >>> r.holds, r.subsets_checked, r.subsets_total
    (True, 6, 7)
    """
    network = as_network(network)
    _check_options(margin, jobs)
    if chunk < 1:
        raise InvalidOptionError(f"chunk == {chunk}, must be >= 1")
    _check_budget(budget)
    t0 = time.perf_counter()
    tasks = ((k, (c, margin, rtol, exact_step)) for k, c in enumerate(_cost_chunks(
        network, _subsets.strongly_connected_subsets(network.graph), chunk)))
    s, stop, resumed = _run_chunks(
        network, "exact", tasks, _summarise_subsets, margin=margin, rtol=rtol, chunk=chunk,
        jobs=jobs, backend=backend, scheduler=scheduler, checkpoint=checkpoint,
        first_failure=first_failure, progress=progress,
        deadline=None if budget is None else t0 + budget, exact_step=exact_step)
    rep = _finish(network, s, "exact", t0, stop, resumed, budget, checkpoint)
    _certify_margin(network, rep, margin, t0, budget)
    return rep



@records_time_base
def check_brute_force(
    network: NetworkLike,
    *,
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    chunk: int = BRUTE_CHUNK,
    max_subsystems: int = 30,
    progress: Callable[[int], None] | None = None,
    budget: float | None = None,
    exact_step: bool = True,
) -> Assumption1Report:
    """Assumption 1 by the literal enumeration of all ``2^N - 1`` sub-networks.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    margin, rtol, jobs, backend, scheduler, checkpoint, first_failure, progress, budget
        As for :func:`check_exact`.
    exact_step : bool
        As for :func:`check_exact`.
    chunk : int
        Bitmasks per chunk.

    Notes
    -----
    Every subset is split into the strongly connected components of its induced
    coupling graph (bitset reachability, independent of the enumerator the exact check
    uses); ``A_cl(I)`` is block triangular over them, so its abscissa is the largest
    of theirs, each evaluated as one block. Taking eigenvalues of the whole
    ``A_cl(I)`` instead is wrong for one-way cascades of non-normal blocks.
    max_subsystems : int
        Refuse networks larger than this (``2^N`` grows fast); default 30.

    Returns
    -------
    Assumption1Report

    Raises
    ------
    ValueError
        ``N > max_subsystems``.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[2.0]]})
    >>> r = check_brute_force(net)
    >>> r.holds, r.smallest_unstable, r.subsets_checked
    (False, ['a', 'b'], 3)
    """
    network = as_network(network)
    _check_options(margin, jobs)
    n = network.N
    if n > max_subsystems:
        raise InvalidOptionError(
            f"brute force over 2^{n} - 1 = {_subsets.count_for_text(_subsets.total_subsets(n))} "
            "subsets refused "
            f"(N = {n} > max_subsystems = {max_subsystems}); use the exact method"
        )
    if chunk < 1:
        raise InvalidOptionError(f"chunk == {chunk}, must be >= 1")
    t0 = time.perf_counter()
    _check_budget(budget)
    end = 1 << n
    tasks = ((k, (start, min(end, start + chunk), margin, rtol, exact_step))
             for k, start in enumerate(range(1, end, chunk)))
    s, stop, resumed = _run_chunks(
        network, "brute", tasks, _summarise_masks, margin=margin, rtol=rtol, chunk=chunk,
        jobs=jobs, backend=backend, scheduler=scheduler, checkpoint=checkpoint,
        first_failure=first_failure, progress=progress,
        deadline=None if budget is None else t0 + budget, exact_step=exact_step)
    rep = _finish(network, s, "brute", t0, stop, resumed, budget, checkpoint)
    _certify_margin(network, rep, margin, t0, budget)
    return rep


def _certify_margin(network: Network, rep: Assumption1Report, margin: float, t0: float,
                    budget: float | None) -> None:
    """The certified margin of a holding enumeration (in place): a second pass over the
    strongly connected sub-networks with enclosures tight enough to prove
    ``(1 - CERTIFIED_MARGIN_RTOL)`` of the worst abscissa
    (:func:`retro_lmi.resilience.margin.enumeration_margin`), when it fits the budget."""
    if not rep.holds:
        return
    elapsed = time.perf_counter() - t0
    deadline = math.inf if budget is None else t0 + budget
    predicted = CERTIFIED_MARGIN_PASS_FACTOR * elapsed
    proved = None
    fits = predicted <= CERTIFIED_MARGIN_PASS_MAX_S
    if fits and time.perf_counter() + predicted <= deadline:
        proved = enumeration_margin(
            network, _subsets.strongly_connected_subsets(network.graph),
            worst=rep.worst_abscissa, margin=margin, deadline=deadline)
    if proved is not None and proved >= margin:
        rep.certified_margin = proved
        return
    rep.certified_margin = margin if margin > 0 else None
    rep.notes.append(
        "certified margin: the second pass that encloses every sub-network tightly "
        + (f"was not run (predicted {predicted:.3g} s > {CERTIFIED_MARGIN_PASS_MAX_S:g} s; "
           "a certificate file, certificate=, gets it)" if not fits else
           "did not fit the time budget" if proved is None else "did not prove more")
        + (f"; every sub-network has abscissa < -{margin:g} (the margin asked for)"
           if margin > 0 else "; only stability (abscissa < 0) is proved") )


def _check_checkpoint(network: Network, checkpoint: Any, margin: float,
                      rtol: float | None) -> None:
    """Under ``auto`` a checkpoint is read only by the route that enumerates; refuse at
    once one that belongs to another system or options (FormatError, exit 2), whatever
    route decides."""
    import json
    from pathlib import Path

    from ..exceptions import FormatError
    from ..numerics import SEARCH_MARGIN_STEPS
    from .runner import CHECKPOINT_FORMAT, _fingerprint, read_checkpoint
    from .search_state import SEARCH_CHECKPOINT_FORMAT

    p = Path(checkpoint)
    if not p.exists():
        return
    try:
        fmt = json.loads(p.read_text(encoding="utf-8")).get("format")
    except (OSError, ValueError, AttributeError) as exc:
        raise FormatError(f"checkpoint {p}: unreadable ({exc}); remove it to start over"
                          ) from None
    if fmt == SEARCH_CHECKPOINT_FORMAT:
        read_checkpoint(p, fmt, _fingerprint(network, "search", margin, rtol,
                                             SEARCH_MARGIN_STEPS))
    else:
        read_checkpoint(p, CHECKPOINT_FORMAT,
                        _fingerprint(network, "exact", margin, rtol, EXACT_CHUNK))


def _probe(solve: Callable[[float], Any], notes: list[str], what: str
           ) -> Callable[[float], Any]:
    """``solve`` for the bisection of the certified margin: a probe near the edge of
    feasibility often comes back inaccurate; its warning is recorded in ``notes``
    (every answer is re-verified in numpy, and a probe that fails the re-check only ends
    the bisection there) instead of being raised once per probe."""
    import warnings

    def run(a: float) -> Any:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = solve(a)
        if caught:
            notes.append(f"certified margin: the {what} probe at decay {a:.6g} warned "
                         f"({caught[0].message}); its answer was re-verified in numpy")
        notes.extend(getattr(out, "notes", []))
        return out

    return run


def _top_decay(network: Network, margin: float) -> float:
    """No certificate proves a decay above ``-(largest abscissa of a subsystem alone)``:
    the upper end of the bisection for the certified margin."""
    from ..kernels import closed_loop_batches

    worst = -math.inf
    for batch in closed_loop_batches(network, [(k,) for k in range(network.N)]):
        vals = batch.bounds(margin).value
        if np.any(np.isfinite(vals)):
            worst = max(worst, float(np.nanmax(vals)))
    return max(-worst, margin) if math.isfinite(worst) else margin


def _work(network: Network, subsets: Iterable[Subset]) -> float:
    """Work units (states^3 summed) of evaluating the given subsets."""
    sizes = np.diff(network.offsets["n"])
    return float(sum(float(sizes[list(c)].sum()) ** 3 for c in subsets))


def _count_capped(network: Network, cap: int, deadline: float) -> tuple[int, float, bool]:
    """Strongly connected subsets counted up to ``cap`` (and until ``deadline``): the
    count, their work units, and whether the enumeration finished."""
    sizes = np.diff(network.offsets["n"]).astype(float)
    count, work = 0, 0.0
    for c in _subsets.strongly_connected_subsets(network.graph):
        count += 1
        work += float(sizes[list(c)].sum()) ** 3
        if count > cap or (count % 64 == 0 and time.perf_counter() > deadline):
            return count, work, False
    return count, work, True


#: ``auto`` enumerates at most this many strongly connected subsets unless
#: ``max_subsets`` says otherwise.
AUTO_MAX_SUBSETS = 2_000_000
#: Seconds per subset of fixed overhead in the exact check's cost model.
SECONDS_PER_SUBSET = 2e-5
#: Lower bound on the seconds per work unit (states^3) in the cost model.
SECONDS_PER_UNIT_FLOOR = 2e-9
#: ``auto`` runs the exact check before any certificate when it is predicted to take
#: less than this many seconds (it gives the worst sub-network, not only a bound).
AUTO_EXACT_FIRST_S = 5.0
#: Seconds ``auto`` spends counting the strongly connected subsets for that prediction
#: (the exact check enumerates them too, and evaluates each: a count that does not
#: finish in this time predicts more than a few seconds of exact check, and the
#: compositional certificates, linear in N, come first).
AUTO_COUNT_S = 1.0


def _compositional_route(network: Network, margin: float, deadline: float,
                         notes: list[str], t0: float, parallel: dict[str, Any] | None = None
                         ) -> Assumption1Report | None:
    """The compositional certificates per strongly connected component (part) of the
    coupling graph: every single subsystem by its enclosure, every larger part by
    :func:`~retro_lmi.resilience.bounds.compositional_bound` (the aggregate
    certificate, else the compositional dissipativity one). A report when every part is
    decided (every strongly connected sub-network lies in one part, so this decides
    Assumption 1); None (with notes) when a part is left open or a subsystem alone is
    not proved stable (the other routes then say which). ``parallel`` (``jobs``,
    ``backend``, ``scheduler``): the local SDPs of a part of more than two chunks run
    on that pool (:func:`retro_lmi.parallel.open_pool`)."""
    from contextlib import nullcontext

    from ..kernels import closed_loop_batches
    from ..numerics import COMPOSITIONAL_CHUNK, STABLE
    from ..parallel import open_pool, resolve_backend

    if network.N <= 2 or network.has_algebraic_loops:
        return None   # nothing to compose, or not applicable
    parts = _components(network)
    ids = network.ids
    singles = [c for c in parts if len(c) == 1]
    proved: list[float] = []
    records: list[dict[str, Any]] = []
    evidence: list[dict[str, Any]] = []
    for batch in closed_loop_batches(network, singles) if singles else ():
        bd = batch.bounds(margin)
        if not np.all(bd.classify(margin) == STABLE):
            return None
        proved.append(float(-np.max(bd.upper)))
    records.extend({"subsystems": [ids[one[0]]], "by": "exact", "clusters": [],
                    "margin": None, "sets": 1} for one in singles)
    counts: dict[str, int] = {}
    big = max((len(c) for c in parts), default=0) > 2 * COMPOSITIONAL_CHUNK
    par = parallel or {}
    use_pool = big and resolve_backend(par.get("backend", "auto"), par.get("jobs", 1),
                                       par.get("scheduler")) != "serial"
    # the tasks carry their chunks' data: the pool gets a one-subsystem stub, not a
    # copy of the network per worker
    with open_pool(network.restrict([0]), **par) if use_pool else nullcontext() as pool:
        if pool is not None:
            notes.append(f"compositional certificates: the local SDPs ran as tasks on "
                         f"{pool.kind if hasattr(pool, 'kind') else 'a pool'} "
                         f"({pool.slots} workers)")
        for c in (c for c in parts if len(c) > 1):
            left = deadline - time.perf_counter()
            if left <= 0:
                notes.append("compositional certificates: the budget ended before every "
                             "part was tried")
                return None
            r = compositional_bound(network, c, decay=margin,
                                    budget=left if math.isfinite(left) else None,
                                    pool=pool)
            notes.extend(r.notes)
            if not r.holds:
                notes.append(f"compositional certificates did not decide a part of "
                             f"{len(c)} subsystems ({r.reason})")
                return None
            assert r.evidence is not None
            proved.append(-r.bound)
            counts[r.by] = counts.get(r.by, 0) + 1
            evidence.append(r.evidence)
            records.append({"subsystems": [ids[k] for k in c], "by": r.by, "clusters": [],
                            "margin": -r.bound, "sets": 0})
    cm = min(proved) if proved else margin
    text = "".join(f", {v} part(s) by the {k}" for k, v in counts.items())
    rep = Assumption1Report(
        holds=True, well_posed=True, worst_abscissa=-cm, worst_subset=[],
        smallest_unstable=None, ill_posed_subsets=[], n_ill_posed=0, n_unstable=0,
        subsets_checked=len(singles), subsets_total=_subsets.total_subsets(network.N),
        method="certificate", seconds=time.perf_counter() - t0, worst_is_bound=True,
        notes=notes + [f"decided per strongly connected component ({len(parts)} parts: "
                       f"{len(singles)} single subsystem(s) by their enclosure{text}); "
                       "worst_abscissa is the certified upper bound"],
        decided_by=records, certified_margin=cm, components=len(parts))
    rep.evidence = evidence
    return rep


@records_time_base
def check_assumption1(
    network: NetworkLike,
    *,
    method: Method = "auto",
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    solver: str | None = None,
    progress: Callable[[int], None] | None = None,
    budget: float | None = 60.0,
    max_subsets: int | None = None,
    on_total: Callable[[int], None] | None = None,
    exact_step: bool = True,
    max_memory: float | None = None,
) -> Assumption1Report:
    """Decide Assumption 1 with the requested method; never runs past ``budget``.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    method : {"auto", "exact", "brute", "certificate", "search"}
        ``exact``: strongly connected sub-networks only (decides). ``brute``: all
        ``2^N - 1`` subsets. ``certificate``: the certificates in order of cost, then
        ``exact`` within the budget when none decides (the report's ``decided_by`` and
        ``notes`` say which route decided): on a network of more than
        :data:`~retro_lmi.numerics.CERTIFICATE_SDP_FIRST_STATES` states the
        compositional certificates first (per strongly connected component: the
        aggregate (vector Lyapunov, M-matrix) certificate, else the compositional
        dissipativity certificate, :mod:`retro_lmi.resilience.compositional`; no SDP
        over the network), then the block-diagonal Lyapunov LMI (when ``Z = 0``) and the
        dissipativity certificate, each skipped when its memory estimate exceeds
        ``max_memory`` and given the time left as its solver's time limit; on a
        smaller network the SDPs first (they prove the tighter margin).
        ``auto``: cheap decisive tests first (every singleton, every two-way
        coupled pair, the strongly connected components of the full network: an
        unstable or ill-posed one fails at once), then the exact check when its
        predicted cost is small, then the certificates, then the certificate-guided
        search (:func:`~retro_lmi.resilience.search.check_search`: strongly connected
        components, exact enumeration of the small ones, pattern certificates, branch
        and bound) within the budget. ``search``: that search directly.
    margin, rtol, jobs, backend, scheduler, checkpoint, first_failure, progress
        As for :func:`check_exact`.
    solver : str, optional
        Solver for the certificate.
    budget : float or None
        Seconds for the whole check (default 60; None: no limit).
    max_subsets : int, optional
        ``auto`` enumerates at most this many sub-networks (default
        :data:`AUTO_MAX_SUBSETS`).
    on_total : callable, optional
        Called once with the number of sub-networks the enumeration will evaluate,
        when it is known (for a progress bar with a total and an ETA).
    exact_step : bool
        Decide the blocks the float enclosures leave open in exact rational arithmetic
        (every enumerating route and the quick tests; see :func:`check_exact`).
    max_memory : float, optional
        Bytes a route may take: an SDP or a dense matrix predicted to take more is not
        built, and the next route runs (with a note). Default: half of the machine's
        memory (:func:`retro_lmi.memory.default_max_memory`).

    Returns
    -------
    Assumption1Report

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    >>> check_assumption1(net, method="certificate").method
    'certificate'
    >>> check_assumption1(net).verdict
    'holds'
    """
    network = as_network(network)
    if method not in METHODS:
        raise InvalidOptionError(f"method == {method!r}, must be auto, exact, brute, "
                                 "certificate or search")
    _check_options(margin, jobs)
    _check_budget(budget)
    if max_subsets is not None and not (isinstance(max_subsets, int) and max_subsets >= 1):
        raise InvalidOptionError(f"max_subsets == {max_subsets!r}, must be an integer >= 1")
    if checkpoint is not None and method == "certificate":
        raise InvalidOptionError("a checkpoint does not apply to method='certificate' "
                                 "(nothing is enumerated)")
    if max_memory is None:
        from ..memory import default_max_memory

        max_memory = default_max_memory()
    elif not (isinstance(max_memory, int | float) and max_memory > 0):
        raise InvalidOptionError(f"max_memory == {max_memory!r}, must be a number of "
                                 "bytes > 0")
    if solver is not None and method in ("exact", "brute"):
        raise InvalidOptionError(f"solver applies to the certificates (method auto, "
                                 f"certificate or search), not to method={method!r}")
    if max_subsets is not None and method != "auto":
        raise InvalidOptionError(f"max_subsets applies to method='auto' only (method == "
                                 f"{method!r})")
    if checkpoint is not None and method == "auto":
        _check_checkpoint(network, checkpoint, margin, rtol)
    t0 = time.perf_counter()
    deadline = math.inf if budget is None else t0 + budget
    kw: dict[str, Any] = dict(margin=margin, rtol=rtol, jobs=jobs, backend=backend,
                              scheduler=scheduler, checkpoint=checkpoint,
                              first_failure=first_failure, progress=progress,
                              exact_step=exact_step)

    def left() -> float | None:
        return None if budget is None else max(deadline - time.perf_counter(), 1e-3)

    if method == "exact":
        if on_total is not None and network.N <= 20:
            on_total(_subsets.count_strongly_connected_subsets(network.graph))
        return check_exact(network, budget=budget, **kw)
    if method == "search":
        return check_search(network, margin=margin, rtol=rtol, budget=budget,
                            checkpoint=checkpoint, progress=progress, on_total=on_total,
                            solver=solver, exact_step=exact_step, jobs=jobs,
                            backend=backend, scheduler=scheduler)
    if method == "brute":
        if on_total is not None and network.N <= 62:
            on_total(_subsets.total_subsets(network.N))
        return check_brute_force(network, budget=budget, **kw)
    notes: list[str] = []
    unit = SECONDS_PER_UNIT_FLOOR
    if method == "auto":
        quick = _quick_subsets(network)
        # singletons and two-way pairs first (cheap, and a bad one decides at once),
        # then the full network's strongly connected components whose dense enclosure
        # is predicted to take at most a quarter of the time left
        pairs = [c for c in quick if len(c) <= 2]
        tq = time.perf_counter()
        qs = _summarise_subsets(network, pairs, margin, rtol, exact_step)
        elapsed = time.perf_counter() - tq
        unit = max(unit, (elapsed - SECONDS_PER_SUBSET * len(pairs))
                   / max(_work(network, pairs), 1.0))
        if not (qs.n_unstable or qs.n_ill_posed):
            room = 0.25 * (left() or math.inf)
            big = [c for c in quick if len(c) > 2]
            from ..memory import DENSE_BYTES_FACTOR

            sizes = np.diff(network.offsets["n"]).astype(float)
            fit = [c for c in big if unit * _work(network, [c]) <= room
                   and 8.0 * DENSE_BYTES_FACTOR * float(sizes[list(c)].sum()) ** 2
                   <= max_memory]
            if len(fit) < len(big):
                notes.append(f"quick tests: {len(big) - len(fit)} strongly connected "
                             "component(s) of the full network too large for a dense "
                             "enclosure within the budget (or max_memory) were left to "
                             "the later routes")
            if fit:
                qs.merge(_summarise_subsets(network, fit, margin, rtol, exact_step))
        if qs.n_unstable or qs.n_ill_posed:
            rep = _report_from(network, qs, "auto", time.perf_counter() - t0)
            singles_done = True  # every singleton and pair was among the quick tests
            small = rep.smallest_unstable is not None and len(rep.smallest_unstable) <= 2
            rep.decided_by = ("witness: an unstable or ill-posed sub-network found by the "
                              "quick tests (singletons, two-way pairs, the full network's "
                              "strongly connected components)")
            rep.notes.append(
                "counts cover only the quick tests; " + (
                    "smallest_unstable is a smallest one (every singleton and pair was "
                    "checked)" if small and singles_done else
                    "smallest_unstable is the smallest found, not proved smallest (run "
                    "method='exact' for that)"))
            return rep
        # counted only as far as decides whether the exact check runs first (more
        # subsets than fit AUTO_EXACT_FIRST_S at the fixed cost per subset: it does not)
        cap = min(max_subsets if max_subsets is not None else AUTO_MAX_SUBSETS,
                  int(AUTO_EXACT_FIRST_S / SECONDS_PER_SUBSET) + 1)
        count_deadline = min(deadline, time.perf_counter() + AUTO_COUNT_S)
        count, work, finished = _count_capped(network, cap, count_deadline)
        predicted = SECONDS_PER_SUBSET * count + unit * work
        if finished and predicted <= min(AUTO_EXACT_FIRST_S, left() or math.inf):
            if on_total is not None:
                on_total(count)
            rep = check_exact(network, budget=left(), **kw)
            rep.method = "exact"
            rep.seconds = time.perf_counter() - t0
            return rep
        size_text = (f"{count:,} strongly connected sub-networks (predicted "
                     f"{predicted:.3g} s)" if finished else
                     f"more than {count - 1:,} strongly connected sub-networks (counting "
                     "stopped)")
    # in order of cost: on a small network the whole-network SDPs are cheap and give
    # the tighter certified margin; on a large one the compositional certificates
    # (linear in N) come first
    comp_first = network.dims["n"] > CERTIFICATE_SDP_FIRST_STATES
    parallel = {"jobs": jobs, "backend": backend, "scheduler": scheduler}
    if comp_first:
        comp = _compositional_route(network, margin, deadline, notes, t0, parallel)
        if comp is not None:
            return comp
    reasons = []
    top = _top_decay(network, margin)
    if not network.has_algebraic_loops:
        cert = lyapunov_certificate(network, solver=solver, decay=margin,
                                    time_limit=left(), max_memory=max_memory)
        notes.extend(cert.notes)
        if cert.status == "skipped_memory":
            notes.append(cert.reason)
        if cert.holds:
            proved, cert = bisect_decay(
                _probe(lambda a: lyapunov_certificate(network, solver=solver, decay=a,
                                                      time_limit=left()),
                       notes, "Lyapunov"),
                lambda c: -c.decay_bound, cert, margin, top,
                steps=CERTIFIED_MARGIN_STEPS, deadline=deadline, rtol=CERTIFIED_MARGIN_RTOL)
            # the decay the file states: 99.9 % of the slack the inequality leaves above
            # the decay it was solved at, so that the stated inequality holds strictly
            stated = cert.decay + (1.0 - 0.1 * CERTIFIED_MARGIN_RTOL) * max(
                proved - cert.decay, 0.0)
            rep = Assumption1Report(
                holds=True, well_posed=True, worst_abscissa=-stated,
                worst_subset=[], smallest_unstable=None, ill_posed_subsets=[],
                n_ill_posed=0, n_unstable=0, subsets_checked=0,
                subsets_total=_subsets.total_subsets(network.N), method="certificate",
                seconds=time.perf_counter() - t0, worst_is_bound=True,
                notes=notes + [(
                    f"decided by a block-diagonal Stein certificate ({cert.solver}, "
                    f"{cert.status}) of Ad^T P Ad - P < 0, Ad = A_cl / (1 - a), at "
                    f"a = {stated:.6g}; worst_abscissa is the certified rho - 1"
                    if network.is_discrete else
                    f"decided by a block-diagonal Lyapunov certificate "
                    f"({cert.solver}, {cert.status}) of (A_cl + a I)^T P + "
                    f"P (A_cl + a I) < 0 at decay a = {stated:.6g}"
                    "; worst_abscissa is the certified upper bound")],
                decided_by=("block-diagonal Stein certificate" if network.is_discrete
                            else "block-diagonal Lyapunov certificate"),
                certified_margin=stated)
            rep.evidence = [{"kind": "stein" if network.is_discrete else "lyapunov",
                             "decay": stated, "P": list(cert.P)}]
            return rep
        reasons.append(f"Lyapunov: {cert.reason}")
    dcert = dissipativity_certificate(network, solver=solver, decay=margin,
                                      time_limit=left(), max_memory=max_memory)
    notes.extend(dcert.notes)
    if dcert.status == "skipped_memory":
        notes.append(dcert.reason)
    if dcert.holds:
        dproved, dcert = bisect_decay(
            _probe(lambda a: dissipativity_certificate(network, solver=solver, decay=a,
                                                       time_limit=left()),
                   notes, "dissipativity"),
            lambda c: float(c.decay), dcert, margin, top,
            steps=CERTIFIED_MARGIN_STEPS, deadline=deadline, rtol=CERTIFIED_MARGIN_RTOL)
        rep = Assumption1Report(
            holds=True, well_posed=True, worst_abscissa=-dproved, worst_subset=[],
            smallest_unstable=None, ill_posed_subsets=[], n_ill_posed=0, n_unstable=0,
            subsets_checked=0, subsets_total=_subsets.total_subsets(network.N),
            method="certificate", seconds=time.perf_counter() - t0, worst_is_bound=True,
            notes=notes + [(
                f"decided by a discrete-time dissipativity certificate ({dcert.solver}, "
                f"{dcert.status}) with every A_i, L_i divided by 1 - a, a = {dproved:.6g}: "
                "every sub-network is well-posed with spectral radius < 1 - a "
                "(worst_abscissa is the certified rho - 1)" if network.is_discrete else
                f"decided by a dissipativity certificate ({dcert.solver}, "
                f"{dcert.status}) with every A_i shifted by a = {dproved:.6g}: "
                "every sub-network is well-posed with abscissa < -a "
                "(worst_abscissa is that bound)")],
            decided_by="dissipativity certificate", certified_margin=dproved)
        rep.evidence = [{"kind": "discrete_dissipativity" if network.is_discrete
                         else "dissipativity", "decay": dproved, "P": list(dcert.P),
                         "Q": list(dcert.Q), "S": list(dcert.S), "R": list(dcert.R)}]
        return rep
    reasons.append(f"dissipativity: {dcert.reason}")
    if not comp_first:
        comp = _compositional_route(network, margin, deadline, notes, t0, parallel)
        if comp is not None:
            return comp
    why = f"certificates did not decide ({'; '.join(reasons)})"
    if method == "auto":
        rep = check_search(network, margin=margin, rtol=rtol, budget=left(),
                           checkpoint=checkpoint, progress=progress, on_total=on_total,
                           solver=solver, skip_whole=True, exact_step=exact_step,
                           notes=notes + [f"{why}; the certificate-guided search ran "
                                          f"(the exact check needs {size_text})"],
                           jobs=jobs, backend=backend, scheduler=scheduler)
        rep.seconds = time.perf_counter() - t0
        return rep
    report = check_exact(network, budget=left(), **kw)
    report.notes[:0] = notes + [f"{why}; the exact check decided" if report.verdict != "undecided"
                                else why]
    report.seconds = time.perf_counter() - t0
    return report
