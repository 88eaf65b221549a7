"""The ``naive`` design: eq. 2 gains from one LMI problem over the sub-networks.

The LMI is written for every sub-network ``I`` of a family (``2^N - 1`` of them, the
strongly connected ones, or the full network alone when ``Z = 0``) with the same
``P_i`` and ``Y_i``; the memory the problem needs is predicted and checked before it is
built (:func:`naive_memory_estimate`).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, Literal, get_args

import numpy as np

from ... import subsets as _subsets
from ...exceptions import InfeasibleError, InvalidOptionError
from ...system import Network
from ..local import DEFAULT_EPS
from .base import Design
from .block_lmi import DEFAULT_LMI_MAX_GAIN, _block_lmis, _check_design_options, _lmi_notes
from .subnetworks import (
    _check_detectable_network,
    _components,
    _error_bounds,
    _fmt_ids,
    _verify_error_stability,
)

__all__ = ["NAIVE_BYTES_PER_COEFFICIENT", "NAIVE_MAX_SUBSYSTEMS", "NAIVE_SUBSETS", "NaiveSubsets",
           "naive_design", "naive_memory_estimate"]

#: The sub-networks of the naive design's LMIs: all ``2^N - 1``, the strongly
#: connected ones, or the full network only.
NaiveSubsets = Literal["all", "strongly_connected", "full"]
#: The values of :data:`NaiveSubsets`.
NAIVE_SUBSETS: tuple[NaiveSubsets, ...] = get_args(NaiveSubsets)

#: The naive design refuses networks with more subsystems than this (2^N - 1 LMIs).
NAIVE_MAX_SUBSYSTEMS = 12
#: Memory model of the naive design (see :func:`naive_memory_estimate`): bytes per
#: coefficient of the subset LMIs (cvxpy's canonical form, its copies and the solver's
#: factorisation). Measured peak resident memory on radial feeders of order-2
#: subsystems, decay 0.1: 1224 bytes per coefficient at N = 6 (fixed costs dominate),
#: 766 at N = 9, 639 at N = 11 (1.21 GB); the marginal cost is about 600.
NAIVE_BYTES_PER_COEFFICIENT = 600.0


def _available_memory() -> float:
    """Bytes of memory available to this process (MemAvailable, or the free physical
    pages; ``inf`` when unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def naive_memory_estimate(network: Network, subsets: str = "all", *,
                          stop_above: float = math.inf) -> dict[str, Any]:
    """Predicted memory of the naive design's LMI problem, before anything is built.

    Each sub-network LMI of size ``n_I`` has ``n_I^2`` entries, each a linear form in
    the ``P_k``, ``Y_k`` of the rows and columns it sits in: about
    ``w = 2 max_k (n_k + l_k) + 1`` coefficients. The problem needs about
    ``NAIVE_BYTES_PER_COEFFICIENT`` bytes per coefficient (8 per float, times cvxpy's
    canonicalisation copies and the solver's KKT factorisation; measured on radial
    feeders of order-2 subsystems, N = 6..11: the estimate is 7 % below the measured
    peak at N = 11, 1.13 GB against 1.21 GB).

    Parameters
    ----------
    network : Network
    subsets : {"all", "strongly_connected", "full"}
    stop_above : float
        ``strongly_connected``: stop counting once the estimate exceeds this many
        bytes (the count is then a lower bound, ``complete`` False).

    Returns
    -------
    dict
        ``n_lmis``, ``entries`` (sum of ``n_I^2``), ``coefficients``, ``bytes``,
        ``largest`` (largest ``n_I``), ``complete``.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> e = naive_memory_estimate(radial_feeder(3))
    >>> e["n_lmis"], e["entries"], e["largest"]
    (7, 96, 6)
    """
    ns = [s.n for s in network.subsystems]
    w = 2 * max(s.n + s.l for s in network.subsystems) + 1
    N = network.N
    complete = True
    if subsets == "all":
        # sum over nonempty I of (sum_{i in I} n_i)^2 = 2^(N-2) ((sum n)^2 + sum n^2)
        n_lmis = _subsets.total_subsets(N)
        tot, sq = sum(ns), sum(n * n for n in ns)
        entries = (tot * tot + sq) * 2 ** N // 4 if N >= 2 else sq
        largest = tot
    elif subsets == "full":
        n_lmis, entries, largest = 1, sum(ns) ** 2, sum(ns)
    elif subsets == "strongly_connected":
        n_lmis = entries = largest = 0
        limit = stop_above / (NAIVE_BYTES_PER_COEFFICIENT * w)
        for sub in _subsets.strongly_connected_subsets(network.graph):
            size = sum(ns[k] for k in sub)
            n_lmis += 1
            entries += size * size
            largest = max(largest, size)
            if entries > limit:
                complete = False
                break
    else:
        raise InvalidOptionError(f"subsets == {subsets!r}, must be all, strongly_connected "
                                 "or full")
    coefficients = entries * w
    return {"n_lmis": n_lmis, "entries": entries, "coefficients": coefficients,
            "bytes": float(coefficients) * NAIVE_BYTES_PER_COEFFICIENT,
            "largest": largest, "complete": complete}


def _gb(x: float) -> str:
    return f"{x / 1e9:.3g} GB"


def naive_design(
    network: Network,
    *,
    decay: float | None = None,
    subsets: NaiveSubsets = "all",
    max_subsystems: int = NAIVE_MAX_SUBSYSTEMS,
    max_memory: float | None = None,
    eps: float = DEFAULT_EPS,
    max_gain: float | None = None,
    solver: str | None = None,
) -> Design:
    """Eq. 2 gains from one LMI problem over the sub-networks (the paper's naive way).

    The design promises a stable eq. 2 error on every sub-network of the family. It
    runs the PBH test on the full network and on every strongly connected block of the
    family first, and verifies the promise before it returns (module notes).

    Parameters
    ----------
    network : Network
    decay : float, optional
        Required decay rate (``>= 0``) on every covered sub-network; default: the
        largest one reachable with ``||Y_i|| <= max_gain`` (bisection; ``max_gain``
        default 10).
    subsets : {"all", "strongly_connected", "full"}
        ``all``: the literal ``2^N - 1`` LMIs. ``strongly_connected``: one LMI per
        strongly connected induced sub-network (enough for stability of every
        subset, by block triangularity). ``full``: the full network only, allowed when
        ``Z = 0`` (then every subset's error matrix is a principal submatrix of the
        full one, and the full LMI certifies them all).
    max_subsystems : int
        ``subsets="all"`` refuses ``N`` above this (``>= 1``).
    max_memory : float, optional
        Refuse when :func:`naive_memory_estimate` predicts more bytes than this
        (default: the memory available now).
    eps, max_gain, solver
        LMI options.

    Returns
    -------
    Design

    Raises
    ------
    InvalidOptionError
        ``N > max_subsystems`` (the message says how many LMIs it would take), the
        predicted memory exceeds ``max_memory`` (the message gives the estimate), or
        ``subsets="full"`` with algebraic loops (``Z != 0``).
    NotDetectableError
        A covered sub-network has an unstable mode no measurement sees.
    InfeasibleError
        No common block-diagonal ``P`` and gains exist.
    UnstableDesignError, UndecidedError
        The gains are not (provably) stable on a covered sub-network.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = naive_design(radial_feeder(3))
    >>> d.n_lmis, d.verification["status"]
    (7, 'stable')
    """
    t0 = time.perf_counter()
    _check_design_options(decay, eps, max_gain)
    if isinstance(max_subsystems, bool) or not isinstance(max_subsystems, int | np.integer) \
            or max_subsystems < 1:
        raise InvalidOptionError(f"max_subsystems == {max_subsystems!r}, must be an integer "
                                 ">= 1")
    if max_memory is not None and not max_memory > 0:
        raise InvalidOptionError(f"max_memory == {max_memory!r}, must be > 0")
    N = network.N
    notes: list[str] = []
    reducible = not network.has_algebraic_loops
    if subsets not in ("all", "strongly_connected", "full"):
        raise InvalidOptionError(f"subsets == {subsets!r}, must be all, strongly_connected "
                                 "or full")
    if reducible and subsets != "full":
        notes.append("Z = 0: the full-network LMI alone is sufficient "
                     "(principal-submatrix argument); subsets='full' gives the same "
                     "guarantee with 1 LMI")
    if subsets == "all" and N > max_subsystems:
        total = _subsets.total_subsets(N)
        raise InvalidOptionError(
            f"naive design over all sub-networks needs 2^{N} - 1 = {total:,} LMIs "
            f"(N = {N} > max_subsystems = {max_subsystems}); raise max_subsystems "
            "(max_subsystems=), use subsets='strongly_connected'"
            + (" or 'full'" if reducible else "") + ", or use the retrofit "
            "design")
    if subsets == "full" and not reducible:
        raise InvalidOptionError("subsets='full' is sufficient only when Z = 0; this network "
                                 "has algebraic loops")
    budget = _available_memory() if max_memory is None else float(max_memory)
    est = naive_memory_estimate(network, subsets, stop_above=budget)
    if est["bytes"] > budget:
        at_least = "" if est["complete"] else "at least "
        raise InvalidOptionError(
            f"naive design ({subsets}) would need {at_least}{est['n_lmis']:,} LMIs of size "
            f"up to {est['largest']} and about {at_least}{_gb(est['bytes'])} of memory "
            f"(estimate), more than the {_gb(budget)} "
            + ("available" if max_memory is None else "allowed (max_memory)")
            + "; use subsets='strongly_connected'" + (" or 'full'" if reducible else "")
            + ", or the retrofit design")
    if subsets == "all":
        family: list[tuple[int, ...]] = list(_subsets.all_subsets(N))
        blocks = list(_subsets.strongly_connected_subsets(network.graph))
    elif subsets == "strongly_connected":
        family = list(_subsets.strongly_connected_subsets(network.graph))
        blocks = family
    else:
        family = [tuple(range(N))]
        blocks = _components(network, family[0])
    blocks = sorted(blocks, key=lambda b: (len(b), b))
    what = f"naive design ({len(family):,} LMIs)"
    full = tuple(range(N))
    _check_detectable_network(network, [full] + [b for b in blocks if b != full], what=what)
    if decay is None and max_gain is None:
        max_gain = DEFAULT_LMI_MAX_GAIN
    start = float(np.max(_error_bounds(network, None, blocks).value))
    gains, info = _block_lmis(network, family, decay=decay, eps=eps, max_gain=max_gain,
                              solver=solver, context=what, start_abscissa=start)
    certified = info["decay"] >= 0
    if subsets == "full" and not certified:
        raise InfeasibleError(
            f"{what}: the best decay rate certified by the full-network LMI with "
            f"||Y_i|| <= {max_gain:g} is {info['decay']:.6g} < 0, which certifies no "
            "sub-network; raise max_gain or use subsets='all'")

    def where(blk: tuple[int, ...]) -> str:
        return f"on the sub-network {_fmt_ids(network, blk)}"

    ver = _verify_error_stability(network, gains, blocks, what=what, where=where,
                                  certified=certified)
    ver["lmi_decay"] = info["decay"]
    if subsets == "full":
        ver["promise"] = "every sub-network (principal submatrices of the full LMI)"
    else:
        ver["promise"] = (f"every sub-network ({len(blocks):,} strongly connected blocks "
                          "checked)")
    notes.append(f"decay rate {info['decay']:.6g} certified by the re-checked LMIs"
                 + ("" if certified else " (below 0: stability rests on the eigenvalue "
                                         "enclosure of every block)"))
    notes.append(f"worst error abscissa over the covered sub-networks "
                 f"{ver['worst_abscissa']:.6g} (proved <= {ver['worst_abscissa_bound']:.6g})")
    return Design("naive", gains, status=info["status"], solver=info["solver"],
                  seconds=time.perf_counter() - t0, build_seconds=info["build"],
                  solve_seconds=info["solve"], n_lmis=info["n_lmis"],
                  subsets_covered=len(family) if subsets != "full" else 1,
                  settings={"subsets": subsets, "decay": info["decay"], "eps": eps,
                            "max_gain": max_gain, "decay_maximised": decay is None,
                            "n_solves": info["n_solves"],
                            "memory_estimate_bytes": est["bytes"]},
                  notes=notes + _lmi_notes(info), verification=ver)
