"""The four observer designs: ``zero``, ``conventional``, ``naive`` and ``retrofit``.

Sign convention: the error feedback is ``H_i (y_hat_i - y_i)``. Error dynamics on a
sub-network ``Sigma_I`` (``e = x_hat - x``):

=============  ==========================================  ===============================
design         gains                                       error dynamics on ``Sigma_I``
=============  ==========================================  ===============================
zero           ``H_i = 0``                                 ``A_cl(I)``
conventional   eq. 2 gains chosen on the full network      ``A_cl(I) + H_I C_cl(I)``
naive          eq. 2 gains from one LMI over all subsets   ``A_cl(I) + H_I C_cl(I)``
retrofit       eq. 6 with local gains (``A_i + H_i C_i``)  ``spec A_cl(I) U spec(A_i + H_i C_i)``
=============  ==========================================  ===============================

``conventional`` has two forms (``method=``):

* ``"structured"`` (default): one LMI on the full network only, with block-diagonal
  ``P = blkdiag(P_i)`` and ``Y = blkdiag(Y_i)``, ``H_i = P_i^{-1} Y_i``:
  ``A_cl^T P + P A_cl + C_cl^T Y^T + Y C_cl + 2 alpha P < 0``. It guarantees the full
  network's eq. 2 observer and nothing else.
* ``"local"``: the local (retrofit) gains used in eq. 2, accepted only if they
  stabilise the full network's eq. 2 error dynamics (the paper's motivating example).

``naive`` writes that LMI for every sub-network ``I`` with the same ``P_i`` and
``Y_i`` (``2^N - 1`` LMIs, DESIGN.md §2). Since ``A_cl(I) + H_I C_cl(I)`` is block
triangular over the strongly connected components of ``G[I]`` (as ``A_cl(I)`` is),
``subsets="strongly_connected"`` covers every subset with fewer LMIs; and when
``Z = 0`` the subset error matrices are principal submatrices of the full one
(``A_cl(I)`` and ``C_cl(I) = C_I + E_I M_II W_I`` are principal blocks of the full
ones and ``H`` is block diagonal, so ``(H C_cl)_II = H_I C_cl(I)``), and the
full-network LMI with block-diagonal ``P`` alone suffices (``subsets="full"``).
DESIGN.md §2 states the reduction for ``Z = 0`` and ``E = 0``; ``E`` does not matter.

Every design is verified before it is returned, and a design that is not stable
where it promised raises instead of returning gains:

* ``conventional`` and ``naive`` first run the PBH test on the full network's
  ``(A_cl, C_cl)`` (and ``naive`` on every strongly connected sub-network it covers):
  an unstable mode that no measurement sees makes every observer fail
  (:class:`~retro_lmi.exceptions.NotDetectableError`, naming the subsystem and the
  mode);
* every LMI answer is re-checked at the numeric ``P_i``, ``Y_i`` with
  :func:`retro_lmi.lmi.lmi_recheck` (rounding radius plus the relative margin of
  :func:`retro_lmi.numerics.lmi_holds`): an ``optimal_inaccurate`` status counts only
  when that re-check passes;
* stability on the covered sub-networks is checked structurally: the error matrix of
  ``Sigma_I`` is block triangular over the strongly connected components of ``G[I]``,
  so each diagonal block ``A_cl(C) + H_C C_cl(C)`` is evaluated with
  :func:`retro_lmi.numerics.abscissa_bounds`. Stable means every block proved stable
  (margin 0; the promised decay rate is certified by the LMI). A block proved unstable
  raises :class:`~retro_lmi.exceptions.UnstableDesignError` (naming the sub-network
  and the mode), a block the arithmetic cannot decide
  :class:`~retro_lmi.exceptions.UndecidedError` — unless the re-checked Lyapunov LMI
  (decay ``>= 0``) certifies the block, which then decides;
* ``retrofit``'s local loops ``A_i + H_i C_i`` are proved Hurwitz the same way; its
  promise on every sub-network is the theorem above, under Assumption 1 (not checked
  by the design: run ``retro-lmi check``);
* ``zero`` promises nothing: its error dynamics are the plant's.

Every fallback and retry (solver switched, re-solve after a failed re-check, a
bisection step the solvers could not answer, a tenfold margin in the local LMIs) is
listed in :attr:`Design.notes`, and the verification in :attr:`Design.verification`.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cvxpy as cp
import networkx as nx
import numpy as np
from numpy.typing import NDArray

from .. import subsets as _subsets
from ..exceptions import (
    IllPosedError,
    InfeasibleError,
    InvalidOptionError,
    NotDetectableError,
    SolverError,
    UndecidedError,
    UnstableDesignError,
    VerificationError,
)
from ..io import gains_to_dict
from ..kernels import closed_loop_batches
from ..lmi import lmi_recheck, solve, sym
from ..numerics import (
    DECAY_BISECTION_RTOL,
    STABLE,
    UNDECIDED,
    UNSTABLE,
    abscissa_bounds,
)
from ..system import Network
from .local import (
    DEFAULT_EPS,
    LocalGain,
    Region,
    check_detectable,
    eigen_radius,
    format_mode,
    hurwitz_codes,
    lmi_gain,
    max_decay_gain,
    riccati_gain,
    riccati_gains_batch,
    unobservable_modes,
)

__all__ = [
    "DESIGNS",
    "Design",
    "conventional_design",
    "design",
    "naive_design",
    "naive_memory_estimate",
    "retrofit_design",
    "zero_design",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FloatArray = NDArray[np.float64]
DESIGNS = ("zero", "conventional", "naive", "retrofit")
#: The naive design refuses networks with more subsystems than this (2^N - 1 LMIs).
NAIVE_MAX_SUBSYSTEMS = 12
#: Memory model of the naive design (see :func:`naive_memory_estimate`): bytes per
#: coefficient of the subset LMIs (cvxpy's canonical form, its copies and the solver's
#: factorisation). Measured peak resident memory on radial feeders of order-2
#: subsystems, decay 0.1: 1224 bytes per coefficient at N = 6 (fixed costs dominate),
#: 766 at N = 9, 639 at N = 11 (1.21 GB); the marginal cost is about 600.
NAIVE_BYTES_PER_COEFFICIENT = 600.0
#: Subsystems carrying at least this share of an unseen mode's energy are named in the
#: detectability message (a reporting choice, not a tolerance).
MODE_SHARE = 0.05
#: Upper end of the bracket of the decay-rate bisection (a cap on the search, not a
#: tolerance).
MAX_DECAY_BRACKET = 1e6

LocalMethod = Literal["riccati", "lmi", "max-decay"]


@dataclass
class Design:
    """An observer design and how it was obtained.

    Attributes
    ----------
    name : str
        ``zero``, ``conventional``, ``naive`` or ``retrofit``.
    gains : dict
        ``{id: H_i}`` (``n_i x l_i``), sign convention ``H_i (y_hat_i - y_i)``.
    status, solver : str
        Solver outcome (``"n/a"`` when no solver was needed).
    seconds, build_seconds, solve_seconds : float
        Wall time in all, building the problem(s), solving them.
    n_lmis : int
        Matrix inequalities the design needed (``2^N - 1`` subset LMIs for ``naive``,
        one per subsystem for the LMI route of ``retrofit``, 0 for Riccati / zero).
    n_riccati : int
        Riccati equations solved.
    subsets_covered : int
        Sub-networks whose eq. 2 error dynamics the LMIs guarantee directly.
    local : dict
        Per subsystem :class:`~retro_lmi.observers.local.LocalGain` (retrofit and
        ``conventional(method="local")``).
    notes : list of str
        What was done, including every fallback and retry.
    settings : dict
        The options used (decay, region, weights, ...).
    verification : dict
        How the design was verified before it was returned (``status``: ``stable``
        where it promised, or ``none`` for ``zero``; blocks checked, worst abscissa and
        its certified bound, what certified it).
    """

    name: str
    gains: dict[str, FloatArray]
    status: str = "n/a"
    solver: str = "n/a"
    seconds: float = 0.0
    build_seconds: float = 0.0
    solve_seconds: float = 0.0
    n_lmis: int = 0
    n_riccati: int = 0
    subsets_covered: int = 0
    local: dict[str, LocalGain] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    verification: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no matrices)."""
        out = {
            "design": self.name,
            "status": self.status,
            "solver": self.solver,
            "seconds": self.seconds,
            "build_seconds": self.build_seconds,
            "solve_seconds": self.solve_seconds,
            "n_lmis": self.n_lmis,
            "n_riccati": self.n_riccati,
            "subsets_covered": self.subsets_covered,
            "notes": list(self.notes),
            "settings": self.settings,
            "verification": self.verification,
        }
        if self.local:
            out["local_abscissa"] = {k: v.abscissa for k, v in self.local.items()}
        return out

    def to_gains_dict(self) -> dict[str, Any]:
        """The ``retro-lmi/gains@1`` dict of this design (with its summary as ``meta``)."""
        return gains_to_dict(self.gains, design=self.name, meta=self.summary())


# ------------------------------------------------------------------------------- zero
def zero_design(network: Network) -> Design:
    """``H_i = 0`` for every subsystem (no error feedback).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = zero_design(radial_feeder(3))
    >>> d.gains["s1"].tolist()
    [[0.0], [0.0]]
    """
    return Design("zero", {s.id: np.zeros((s.n, s.l)) for s in network.subsystems},
                  notes=["no error feedback: the error dynamics are the plant's A_cl(I)",
                         "the zero design promises nothing beyond the plant: its error is "
                         "stable on a sub-network exactly where the plant is (Assumption 1, "
                         "not checked here: run retro-lmi check)"],
                  verification={"status": "none", "promise": "none"})


# --------------------------------------------------------------------------- retrofit
def _local_one(args: tuple[str, FloatArray, FloatArray, str, dict[str, Any]]) -> LocalGain:
    sid, A, C, method, kw = args
    if method == "riccati":
        return riccati_gain(A, C, Q=kw.get("Q"), R=kw.get("R"), subsystem=sid)
    if method == "lmi":
        return lmi_gain(A, C, region=kw.get("region"), eps=kw.get("eps", DEFAULT_EPS),
                        max_gain=kw.get("max_gain"), solver=kw.get("solver"), subsystem=sid)
    if method == "max-decay":
        mg = kw.get("max_gain")
        return max_decay_gain(A, C, max_gain=100.0 if mg is None else mg,
                              eps=kw.get("eps", DEFAULT_EPS), solver=kw.get("solver"),
                              subsystem=sid)
    raise InvalidOptionError(f"local method {method!r}: use riccati, lmi or max-decay")


def local_gains(
    network: Network,
    *,
    method: LocalMethod = "riccati",
    region: Region | None = None,
    decay: float | None = None,
    Q: Any = None,
    R: Any = None,
    max_gain: float | None = None,
    eps: float = DEFAULT_EPS,
    solver: str | None = None,
    jobs: int = 1,
    chunk_size: int = 2000,
    backend: str = "auto",
    scheduler: str | None = None,
) -> dict[str, LocalGain]:
    """Local gains for every subsystem, each from its own ``(A_i, C_i)`` only.

    Parameters
    ----------
    network : Network
    method : {"riccati", "lmi", "max-decay"}
        Riccati/LQR (weights ``Q``, ``R``), an LMI for a region (or ``decay``), or the
        maximal decay rate with ``||H_i|| <= max_gain`` (bisection).
    region, decay : optional
        LMI region (``decay`` is shorthand for ``Region(decay=decay)``).
    Q, R : optional
        LQR weights (scalars or matrices), default identities.
    max_gain, eps, solver
        LMI options.
    jobs : int
        Workers (chunks of ``chunk_size`` subsystems).
    chunk_size : int
    backend, scheduler
        Where the chunks run (see :mod:`retro_lmi.parallel`): ``processes`` or
        ``dask`` (a LocalCluster of ``jobs`` workers, or the scheduler given).

    Returns
    -------
    dict
        ``{id: LocalGain}``.
    """
    if region is not None and decay is not None:
        raise InvalidOptionError("give either region or decay, not both")
    if decay is not None:
        region = Region(decay=decay)
    if method == "riccati" and region is not None:
        raise InvalidOptionError("a region or decay needs method='lmi' (Riccati takes Q and "
                                 "R)")
    kw = {"Q": Q, "R": R, "region": region, "max_gain": max_gain, "eps": eps,
          "solver": solver}
    N = network.N
    if method == "riccati" and jobs <= 1 and scheduler is None:
        return _riccati_batched(network, Q, R)
    if (jobs <= 1 and scheduler is None) or N < 2 * chunk_size:
        if method == "riccati":
            return _riccati_batched(network, Q, R)
        return {s.id: _local_one((s.id, s.A, s.C, method, kw)) for s in network.subsystems}
    from ..parallel import map_chunks

    tasks = ((k, (start, min(N, start + chunk_size), method, kw))
             for k, start in enumerate(range(0, N, chunk_size)))
    parts = dict(map_chunks(network, _local_range, tasks, jobs=jobs, backend=backend,
                            scheduler=scheduler))
    out: dict[str, LocalGain] = {}
    for k in sorted(parts):
        out.update(parts[k])
    return {s.id: out[s.id] for s in network.subsystems}


def _local_range(network: Network, start: int, stop: int, method: str,
                 kw: dict[str, Any]) -> dict[str, LocalGain]:
    """Local gains of subsystems ``start:stop`` (a chunk for a worker)."""
    if method == "riccati":
        sub = Network(network.subsystems[start:stop])
        return _riccati_batched(sub, kw.get("Q"), kw.get("R"))
    return {s.id: _local_one((s.id, s.A, s.C, method, kw))
            for s in network.subsystems[start:stop]}


def _riccati_batched(network: Network, Q: Any, R: Any) -> dict[str, LocalGain]:
    """Riccati gains for all subsystems, batched by shape (detectability checked)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for k, s in enumerate(network.subsystems):
        groups.setdefault((s.n, s.l), []).append(k)
    # PBH only where A_i is not proved stable (one batched screen per shape), in order
    todo: list[int] = []
    for ks in groups.values():
        for start in range(0, len(ks), 4096):
            chunk = ks[start:start + 4096]
            codes = hurwitz_codes(np.stack([network.subsystems[k].A for k in chunk]))
            todo += [k for k, c in zip(chunk, codes, strict=True) if c != STABLE]
    for k in sorted(todo):
        s = network.subsystems[k]
        check_detectable(s.A, s.C, subsystem=s.id)
    out: dict[str, LocalGain] = {}
    for ks in groups.values():
        subs = [network.subsystems[k] for k in ks]
        for start in range(0, len(subs), 4096):
            part = subs[start:start + 4096]
            gains = riccati_gains_batch(np.stack([s.A for s in part]),
                                        np.stack([s.C for s in part]), Q=Q, R=R,
                                        subsystems=[s.id for s in part])
            out.update({s.id: g for s, g in zip(part, gains, strict=True)})
    return {s.id: out[s.id] for s in network.subsystems}


def retrofit_design(
    network: Network,
    *,
    method: LocalMethod = "riccati",
    region: Region | None = None,
    decay: float | None = None,
    Q: Any = None,
    R: Any = None,
    max_gain: float | None = None,
    eps: float = DEFAULT_EPS,
    solver: str | None = None,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
) -> Design:
    """The paper's retrofit design: local gains with ``A_i + H_i C_i`` Hurwitz.

    Each gain is designed from ``(A_i, C_i)`` alone (O(N) work); used in eq. 6 the
    observer's error spectrum on every ``Sigma_I`` is
    ``spec A_cl(I) U spec(A_i + H_i C_i)``, stable under Assumption 1.

    Parameters
    ----------
    network : Network
    method, region, decay, Q, R, max_gain, eps, solver, jobs, backend, scheduler
        See :func:`local_gains`.

    Returns
    -------
    Design

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = retrofit_design(radial_feeder(3))
    >>> all(g.abscissa < 0 for g in d.local.values())
    True
    """
    t0 = time.perf_counter()
    loc = local_gains(network, method=method, region=region, decay=decay, Q=Q, R=R,
                      max_gain=max_gain, eps=eps, solver=solver, jobs=jobs, backend=backend,
                      scheduler=scheduler)
    verification = _verify_local_loops(network, loc)
    statuses = {g.status for g in loc.values()}
    solvers = {g.solver for g in loc.values() if g.solver}
    n_lmis = len(loc) if method != "riccati" else 0
    settings: dict[str, Any] = {"method": method}
    if region is not None or decay is not None:
        settings["region"] = (region or Region(decay=decay)).to_dict()
    if method == "riccati":
        settings["Q"] = _weight_repr(Q)
        settings["R"] = _weight_repr(R)
    if max_gain is not None:
        settings["max_gain"] = max_gain
    return Design(
        "retrofit", {k: g.H for k, g in loc.items()},
        status="optimal_inaccurate" if "optimal_inaccurate" in statuses else "optimal",
        solver=", ".join(sorted(solvers)) or "n/a",
        seconds=time.perf_counter() - t0, solve_seconds=sum(g.seconds for g in loc.values()),
        n_lmis=n_lmis, n_riccati=len(loc) if method == "riccati" else 0,
        subsets_covered=_subsets.total_subsets(network.N), local=loc, settings=settings,
        notes=["local gains from (A_i, C_i) only; eq. 6 error spectrum on every "
               "sub-network = spec A_cl(I) U spec(A_i + H_i C_i)",
               "every A_i + H_i C_i proved Hurwitz; stability on every sub-network also "
               "needs Assumption 1 (not checked here: run retro-lmi check)"]
        + _local_notes(loc),
        verification=verification,
    )


def _verify_local_loops(network: Network, loc: dict[str, LocalGain]) -> dict[str, Any]:
    """Every ``A_i + H_i C_i`` proved Hurwitz (:func:`~retro_lmi.numerics.abscissa_bounds`,
    batched by order); raise UnstableDesignError / UndecidedError naming the subsystems."""
    groups: dict[int, list[int]] = {}
    for k, s in enumerate(network.subsystems):
        groups.setdefault(s.n, []).append(k)
    unstable: list[str] = []
    undecided: list[str] = []
    for ks in groups.values():
        subs = [network.subsystems[k] for k in ks]
        for start in range(0, len(subs), 4096):
            part = subs[start:start + 4096]
            stack = np.stack([s.A + np.asarray(loc[s.id].H) @ s.C for s in part])
            codes = hurwitz_codes(stack)
            unstable += [s.id for s, c in zip(part, codes, strict=True) if c == UNSTABLE]
            undecided += [s.id for s, c in zip(part, codes, strict=True) if c == UNDECIDED]
    if unstable:
        worst = max(unstable, key=lambda k: loc[k].abscissa)
        raise UnstableDesignError(
            f"retrofit design: A_i + H_i C_i is not Hurwitz for {_id_list(unstable)} "
            f"(subsystem {worst!r}: mode lambda = "
            f"{format_mode(_rightmost(loc[worst].eigenvalues))})")
    if undecided:
        raise UndecidedError(
            f"retrofit design: whether A_i + H_i C_i is Hurwitz cannot be decided for "
            f"{_id_list(undecided)} (abscissa {loc[undecided[0]].abscissa:.3g} within "
            "rounding of 0, or an ill-conditioned eigenvalue); ask for a decay rate "
            "(--decay) or rescale the model")
    slowest = max(loc.values(), key=lambda g: g.abscissa) if loc else None
    return {"status": "stable", "promise": "every local loop A_i + H_i C_i",
            "checked": len(loc),
            "worst_local_abscissa": slowest.abscissa if slowest else None,
            "certificate": "eigenvalue enclosure (numerics.abscissa_bounds)"}


def _rightmost(eigs: Any) -> complex:
    z = np.asarray(eigs, dtype=complex).ravel()
    return complex(z[int(np.argmax(z.real))]) if z.size else complex(math.nan)


def _id_list(ids: Sequence[str], limit: int = 5) -> str:
    shown = ", ".join(repr(i) for i in ids[:limit])
    return shown + (f" (+{len(ids) - limit} more)" if len(ids) > limit else "")


def _local_notes(loc: dict[str, LocalGain]) -> list[str]:
    """The local syntheses' notes (fallbacks, retries), each once with its subsystems."""
    who: dict[str, list[str]] = {}
    for sid, g in loc.items():
        for n in g.notes:
            who.setdefault(n, []).append(sid)
    out = [f"{_id_list(ids)}: {n}" for n, ids in who.items()]
    if len(out) > _MAX_LOCAL_NOTES:
        rest = len(out) - _MAX_LOCAL_NOTES
        out = out[:_MAX_LOCAL_NOTES] + [f"... {rest} more local notes (Design.local[id].notes)"]
    return out


_MAX_LOCAL_NOTES = 20


def _weight_repr(w: Any) -> Any:
    if w is None:
        return "identity"
    if np.ndim(w) == 0:
        return float(w)
    return np.asarray(w, dtype=float).tolist()


# -------------------------------------------------------------------- subset LMIs
@dataclass
class _SubsetData:
    rows: NDArray[np.int64]          # (b, k) members
    A_cl: FloatArray                 # (b, n_I, n_I)
    C_cl: FloatArray                 # (b, l_I, n_I)
    scale: FloatArray                # (b,) formation scale of A_cl (kernels)


def _subset_data(network: Network, family: Iterable[Sequence[int]]) -> list[_SubsetData]:
    out = []
    for b in closed_loop_batches(network, family, with_output=True):
        if not np.all(b.well_posed):
            bad = b.rows[~b.well_posed][0]
            raise IllPosedError(f"sub-network {[network.ids[k] for k in bad]} is ill-posed "
                                "(I - Z_I M_II singular): no observer can be designed for it")
        assert b.C_cl is not None
        sc = getattr(b, "scale", None)
        scale = np.linalg.norm(b.A_cl, axis=(1, 2)) if sc is None else np.asarray(sc)
        out.append(_SubsetData(b.rows, b.A_cl, b.C_cl, scale))
    return out


def _components(network: Network, members: Sequence[int]) -> list[tuple[int, ...]]:
    """Strongly connected components of ``G[members]`` (sorted tuples)."""
    g = network.graph.subgraph(members)
    return sorted(tuple(sorted(int(x) for x in c)) for c in nx.strongly_connected_components(g))


def _fmt_ids(network: Network, members: Sequence[int]) -> str:
    return "{" + ", ".join(network.ids[k] for k in members) + "}"


def _gain_stack(network: Network, gains: dict[str, FloatArray], rows: NDArray[np.int64]
                ) -> FloatArray:
    return np.stack([_blkdiag([np.asarray(gains[network.ids[int(k)]], dtype=float)
                               for k in row]) for row in rows])


@dataclass
class _BlockBounds:
    """Abscissa enclosures of the eq. 2 error matrix ``A_cl(C) + H_C C_cl(C)`` of each
    strongly connected block ``C``."""

    blocks: list[tuple[int, ...]]
    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    condition: FloatArray
    mode: list[complex]              # rightmost eigenvalue of each block

    @property
    def codes(self) -> NDArray[np.int8]:
        from ..numerics import classify

        return classify(self.lower, self.upper, 0.0)


def _error_bounds(network: Network, gains: dict[str, FloatArray] | None,
                  blocks: Sequence[tuple[int, ...]]) -> _BlockBounds:
    """Enclosures of the abscissa of every block's error matrix (``gains=None``: the
    plant's ``A_cl(C)``)."""
    out_blocks: list[tuple[int, ...]] = []
    parts: list[Any] = []
    modes: list[complex] = []
    for d in _subset_data(network, blocks):
        if gains is None:
            err, scale = d.A_cl, d.scale
        else:
            H = _gain_stack(network, gains, d.rows)
            err = d.A_cl + H @ d.C_cl
            scale = d.scale + np.linalg.norm(H, axis=(1, 2)) * np.linalg.norm(d.C_cl,
                                                                              axis=(1, 2))
        b = abscissa_bounds(err, scale)
        parts.append(b)
        lam = np.linalg.eigvals(err)
        modes += [complex(z[int(np.argmax(z.real))]) for z in lam]
        out_blocks += [tuple(int(x) for x in r) for r in d.rows]
    if not parts:
        empty = np.zeros(0)
        return _BlockBounds([], empty, empty, empty, empty, [])
    value, lower, upper, cond = (np.concatenate([getattr(b, f) for b in parts])
                                 for f in ("value", "lower", "upper", "condition"))
    return _BlockBounds(out_blocks, value, lower, upper, cond, modes)


def _verify_error_stability(network: Network, gains: dict[str, FloatArray],
                            blocks: Sequence[tuple[int, ...]], *, what: str,
                            where: Callable[[tuple[int, ...]], str],
                            certified: bool) -> dict[str, Any]:
    """Stability of the eq. 2 error dynamics on every block (margin 0).

    ``certified``: a re-checked Lyapunov LMI with decay ``>= 0`` covers every block, so
    a block the eigenvalue enclosure cannot decide is stable by that certificate (and a
    block the enclosure proves unstable contradicts it: a bug, VerificationError).
    """
    bb = _error_bounds(network, gains, blocks)
    codes = bb.codes
    bad = np.nonzero(codes == UNSTABLE)[0]
    if bad.size:
        k = int(bad[np.argmax(bb.value[bad])])
        blk = bb.blocks[k]
        msg = (f"{what}: the eq. 2 error dynamics are unstable {where(blk)}: mode lambda = "
               f"{format_mode(bb.mode[k])} (abscissa >= {bb.lower[k]:.3g})")
        if certified:
            raise VerificationError(msg + ", although the re-checked LMI certifies it "
                                    "stable: the certificate and the eigenvalue enclosure "
                                    "disagree (please report this)")
        raise UnstableDesignError(msg + f"; {bad.size} of {len(bb.blocks)} strongly "
                                  "connected blocks unstable; nothing written")
    und = np.nonzero(codes == UNDECIDED)[0]
    if und.size and not certified:
        k = int(und[np.argmax(bb.upper[und])])
        blk = bb.blocks[k]
        raise UndecidedError(
            f"{what}: stability of the eq. 2 error dynamics {where(blk)} cannot be "
            f"decided: abscissa in [{bb.lower[k]:.3g}, {bb.upper[k]:.3g}] (eigenvalue "
            f"condition {bb.condition[k]:.3g}); ask for a decay rate (decay > 0) so that "
            "the LMI certifies it, or rescale the model")
    k = int(np.argmax(bb.value)) if len(bb.blocks) else -1
    return {
        "status": "stable",
        "blocks_checked": len(bb.blocks),
        "worst_abscissa": float(bb.value[k]) if k >= 0 else None,
        "worst_abscissa_bound": float(np.max(bb.upper)) if k >= 0 else None,
        "achieved_decay": -float(np.max(bb.upper)) if k >= 0 else None,
        "worst_block": [network.ids[i] for i in bb.blocks[k]] if k >= 0 else None,
        "undecided_by_eigenvalues": int(und.size),
        "certificate": ("Lyapunov LMI (re-checked) and eigenvalue enclosure" if certified
                        else "eigenvalue enclosure (numerics.abscissa_bounds)"),
    }


def _mode_carriers(network: Network, members: Sequence[int], vec: Any) -> list[str]:
    """The members carrying at least MODE_SHARE of a mode's energy, largest first."""
    v = np.abs(np.asarray(vec)) ** 2
    off = 0
    shares = []
    for k in members:
        n = network.subsystems[k].n
        shares.append((float(v[off:off + n].sum()), network.ids[k]))
        off += n
    total = sum(x for x, _ in shares) or 1.0
    return [sid for x, sid in sorted(shares, key=lambda t: -t[0]) if x >= MODE_SHARE * total]


def _check_detectable_network(network: Network, targets: Sequence[tuple[int, ...]], *,
                              what: str) -> None:
    """PBH test of ``(A_cl(T), C_cl(T))`` for every target sub-network ``T``.

    The candidate modes are the eigenvalues of the strongly connected diagonal blocks
    of ``A_cl(T)`` not proved stable (exact: ``A_cl(T)`` is block triangular over them,
    and a block's eigenvalues are far more accurate than those of the whole matrix).
    """
    for d in _subset_data(network, targets):
        for r in range(d.rows.shape[0]):
            members = [int(x) for x in d.rows[r]]
            A, C = d.A_cl[r], d.C_cl[r]
            pos = {k: i for i, k in enumerate(members)}
            starts = np.concatenate([[0], np.cumsum([network.subsystems[k].n
                                                     for k in members])]).astype(int)
            lams: list[complex] = []
            radius = 0.0
            for comp in _components(network, members):
                idx = np.concatenate([np.arange(starts[pos[k]], starts[pos[k] + 1])
                                      for k in comp]).astype(int)
                if idx.size == 0:
                    continue
                blk = A[np.ix_(idx, idx)]
                b = abscissa_bounds(blk[None])
                if b.classify()[0] == STABLE:
                    continue
                lams += list(np.linalg.eigvals(blk))
                radius = max(radius, eigen_radius(b))
            if not lams:
                continue
            modes = unobservable_modes(A, C, eigenvalues=lams, radius=radius)
            name = ("the full network" if len(members) == network.N
                    else f"the sub-network {_fmt_ids(network, members)}")
            for m in modes:
                if m.unstable:
                    who = _mode_carriers(network, members, m.vector)
                    subs = ("subsystem " if len(who) == 1 else "subsystems ") + \
                        ", ".join(repr(x) for x in who)
                    raise NotDetectableError(
                        f"{what}: {name} is not detectable: the mode lambda = "
                        f"{format_mode(m.eigenvalue)} of {subs} is not stable and no "
                        "measurement "
                        "sees it (PBH test on (A_cl, C_cl)), so no observer gain makes the "
                        "error dynamics stable; nothing written")
            if modes:
                m = modes[0]
                who = _mode_carriers(network, members, m.vector)
                raise UndecidedError(
                    f"{what}: detectability of {name} cannot be decided: the mode lambda = "
                    f"{format_mode(m.eigenvalue)} of {', '.join(repr(x) for x in who)} is "
                    "not seen by any measurement and its real part is 0 to within rounding; "
                    "damp or measure that mode")


def _block_lmis(
    network: Network,
    family: Sequence[tuple[int, ...]],
    *,
    decay: float | None,
    eps: float,
    max_gain: float | None,
    solver: str | None,
    context: str,
    tol: float = DECAY_BISECTION_RTOL,
    start_abscissa: float | None = None,
) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """Solve ``P_I F_I + Y_I G_I + (.)^T + 2 alpha P_I <= -eps I`` for every ``I`` in
    ``family`` with shared block-diagonal ``P_i >= I`` and ``Y_i``; minimise
    ``max_i ||Y_i||``. With ``decay=None`` the largest ``alpha`` with
    ``||Y_i|| <= max_gain`` is found by bisection (the problem is compiled once, alpha
    is a parameter). Return the gains and timing/status info; every answer kept passed
    the numpy re-check of its LMIs (:func:`retro_lmi.lmi.lmi_recheck`).

    A solver error or a failed re-check is never taken for infeasibility: the step is
    re-solved with the other solver first, and a step neither solver answers is
    recorded (``info["undecided_steps"]``) and taken as an upper end of the bracket
    that is not proved infeasible. Every fallback is in ``info["notes"]``.
    """
    t0 = time.perf_counter()
    if decay is None and max_gain is None:
        raise InvalidOptionError("maximising the decay rate needs a gain bound max_gain")
    alpha = cp.Parameter(name="alpha")
    data = _subset_data(network, family)
    subs = network.subsystems
    P = [cp.Variable((s.n, s.n), symmetric=True) for s in subs]
    Y = [cp.Variable((s.n, s.l)) for s in subs]
    t = cp.Variable(nonneg=True)
    cons: list[Any] = [P[k] >> np.eye(s.n) for k, s in enumerate(subs)]
    for k, s in enumerate(subs):
        if s.l:
            cons.append(cp.bmat([[t * np.eye(s.n), Y[k]], [Y[k].T, t * np.eye(s.l)]]) >> 0)
    if max_gain is not None:
        cons.append(t <= max_gain)
    n_off = network.offsets["n"]
    l_off = network.offsets["l"]
    n_subset_lmis = 0
    for d in data:
        for r in range(d.rows.shape[0]):
            members = [int(x) for x in d.rows[r]]
            F, G = d.A_cl[r], d.C_cl[r]
            blocks_x, blocks_p = [], []
            xi = yi = 0
            for k in members:
                nk = int(n_off[k + 1] - n_off[k])
                lk = int(l_off[k + 1] - l_off[k])
                row = P[k] @ F[xi:xi + nk, :]
                if lk:
                    row = row + Y[k] @ G[yi:yi + lk, :]
                blocks_x.append(row)
                blocks_p.append((k, nk))
                xi += nk
                yi += lk
            X = cp.vstack(blocks_x) if len(blocks_x) > 1 else blocks_x[0]
            Pd = cp.bmat([[P[k] if a == b else np.zeros((na, nb)) for b, (kb, nb) in
                           enumerate(blocks_p)] for a, (k, na) in enumerate(blocks_p)]) \
                if len(blocks_p) > 1 else P[blocks_p[0][0]]
            S = X + X.T + 2 * alpha * Pd
            cons.append(S << -eps * np.eye(F.shape[0]))
            n_subset_lmis += 1
    prob = cp.Problem(cp.Minimize(t), cons)
    build = time.perf_counter() - t0
    notes: list[str] = []
    undecided: list[float] = []
    n_solves = 0

    def check(a: float) -> tuple[dict[str, FloatArray] | None, float, str]:
        """The numpy re-check at decay ``a``: (gains, worst LMI eigenvalue, "") or
        (None, worst, why)."""
        if any(p.value is None for p in P) or any(y.value is None for y, s in
                                                  zip(Y, subs, strict=True) if s.l):
            return None, math.nan, "no values"
        Pv = [sym(np.asarray(p.value, dtype=float)) for p in P]
        Yv = [np.asarray(y.value, dtype=float) if s.l else np.zeros((s.n, 0))
              for y, s in zip(Y, subs, strict=True)]
        if not all(np.all(np.isfinite(m)) for m in Pv + Yv):
            return None, math.nan, "non-finite values"
        for k, p in enumerate(Pv):
            pos = lmi_recheck(-p, data_scale=1.0, formation_scale=float(np.linalg.norm(p, 2)))
            if not pos.holds:
                return None, math.nan, (f"P of {subs[k].id!r} not positive definite "
                                        f"(min eig {-pos.top:.3g})")
        gains = {s.id: (np.linalg.solve(Pv[k], Yv[k]) if s.l else np.zeros((s.n, 0)))
                 for k, s in enumerate(subs)}
        worst, why = -math.inf, ""
        for d in data:
            for r in range(d.rows.shape[0]):
                members = [int(x) for x in d.rows[r]]
                F, G = d.A_cl[r], d.C_cl[r]
                Pb = _blkdiag([Pv[k] for k in members])
                Yb = _blkdiag([Yv[k] for k in members])
                X = Pb @ F + Yb @ G
                S = X + X.T + 2 * a * Pb
                fn, gn = float(np.linalg.norm(F, 2)), float(np.linalg.norm(G, 2)) if G.size \
                    else 0.0
                pn = float(np.linalg.norm(Pb, 2))
                yn = float(np.linalg.norm(Yb, 2)) if Yb.size else 0.0
                chk = lmi_recheck(S, data_scale=max(fn, gn, abs(a)),
                                  formation_scale=2 * (pn * (fn + abs(a)) + yn * gn))
                if chk.top > worst:
                    worst = chk.top
                if not chk.holds and not why:
                    why = (f"LMI of {_fmt_ids(network, members)}: max eig {chk.top:.3g}, "
                           f"must be < {-chk.threshold:.3g}")
        return (None if why else gains), worst, why

    def attempt(a: float) -> tuple[str, Any]:
        """Solve at decay ``a``: ("ok", (info, gains, worst)), ("infeasible", exc) or
        ("error", text); fallbacks go to ``notes``."""
        nonlocal n_solves
        alpha.value = a
        tried: list[str] = []
        for which in (solver, "other"):
            if which == "other":
                first = (solver or "CLARABEL").upper()
                which = "SCS" if first != "SCS" else "CLARABEL"
            n_solves += 1
            try:
                info = solve(prob, context=context, solver=which)
            except InfeasibleError as exc:
                if tried:
                    notes.append(f"decay {a:.6g}: {'; '.join(tried)}; {which}: infeasible")
                return "infeasible", exc
            except SolverError as exc:
                tried.append(f"{which or 'default solver'}: {str(exc).splitlines()[0]}")
                continue
            if len(info.attempts) > 1:
                notes.append(f"decay {a:.6g}: solver fallbacks: " + "; ".join(info.attempts))
            gains, worst, why = check(a)
            if gains is not None:
                if info.status != "optimal":
                    notes.append(f"decay {a:.6g}: {info.solver} status {info.status}; "
                                 "accepted after the numpy re-check")
                if tried:
                    notes.append(f"decay {a:.6g}: {'; '.join(tried)}; re-solved with "
                                 f"{info.solver}, which passed the numpy re-check")
                return "ok", (info, gains, worst)
            tried.append(f"the {info.solver} answer failed the numpy re-check ({why})")
        return "error", "; ".join(tried)

    if decay is not None:
        kind, got = attempt(decay)
        if kind == "infeasible":
            raise got
        if kind == "error":
            raise VerificationError(f"{context}: no answer passed the numpy re-check at "
                                    f"decay {decay:g} ({got})")
        info, gains, worst_lmi = got
    else:
        worst0 = 0.0 if start_abscissa is None else start_abscissa
        lo = -worst0 - 1.0
        kind, best = attempt(lo)
        if kind != "ok":
            notes.append(f"no verified answer at decay {lo:.6g} ({kind}); lowered the "
                         "bracket")
            lo = lo - 10.0 * max(1.0, abs(lo))
            kind, best = attempt(lo)
            if kind != "ok":
                raise InfeasibleError(f"{context}: no verified solution even at decay rate "
                                      f"{lo:.3g} with ||Y_i|| <= {max_gain:g}")
        hi = lo + 2.0
        while True:  # grow the bracket
            kind, got = attempt(hi)
            if kind == "error":
                undecided.append(hi)
                notes.append(f"bisection: decay {hi:.6g} undecided ({got}); taken as the "
                             "upper end of the bracket, not proved infeasible")
            if kind != "ok":
                break
            if hi > MAX_DECAY_BRACKET:
                notes.append(f"bisection: decay {hi:.6g} still feasible; stopped at the cap "
                             f"{MAX_DECAY_BRACKET:g}")
                best, lo = got, hi
                break
            best, lo, hi = got, hi, hi + 2 * (hi - lo)
        while hi - lo > tol * max(1.0, abs(lo)) and hi <= MAX_DECAY_BRACKET:
            mid = (lo + hi) / 2
            kind, got = attempt(mid)
            if kind == "ok":
                best, lo = got, mid
                continue
            if kind == "error":
                undecided.append(mid)
                notes.append(f"bisection: decay {mid:.6g} undecided ({got}); taken as the "
                             "upper end of the bracket, not proved infeasible")
            hi = mid
        decay = lo
        info, gains, worst_lmi = best
        if undecided:
            notes.append(f"{len(undecided)} bisection step(s) undecided: the decay rate "
                         f"{lo:.6g} is certified, but a larger one may exist")
    return gains, {"status": info.status, "solver": info.solver, "build": build,
                   "solve": info.seconds, "n_lmis": n_subset_lmis, "decay": decay,
                   "n_solves": n_solves, "lmi_margin": worst_lmi, "notes": notes,
                   "undecided_steps": undecided}


def _blkdiag(blocks: Sequence[FloatArray]) -> FloatArray:
    from ..system import block_diag

    return block_diag(list(blocks))


#: Gain bound used when an LMI design maximises the decay rate (``decay=None``).
DEFAULT_LMI_MAX_GAIN = 10.0


def _check_design_options(decay: float | None, eps: float, max_gain: float | None) -> None:
    if decay is not None and not (math.isfinite(decay) and decay >= 0):
        raise InvalidOptionError(f"decay == {decay!r}, must be a finite number >= 0 (a "
                                 "negative decay rate would promise no stability)")
    if not (math.isfinite(eps) and eps > 0):
        raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
    if max_gain is not None and not (math.isfinite(max_gain) and max_gain >= 0):
        raise InvalidOptionError(f"max_gain == {max_gain!r}, must be a finite number >= 0")


def _lmi_notes(info: dict[str, Any]) -> list[str]:
    out = list(info["notes"])
    if info["status"] != "optimal":
        out.append(f"solver status {info['status']}: the answer passed the numpy re-check "
                   "of every LMI with its margin")
    return out


# ---------------------------------------------------------------------- conventional
def conventional_design(
    network: Network,
    *,
    method: Literal["structured", "local"] = "structured",
    decay: float | None = None,
    eps: float = DEFAULT_EPS,
    max_gain: float | None = None,
    solver: str | None = None,
    local_method: LocalMethod = "riccati",
    Q: Any = None,
    R: Any = None,
) -> Design:
    """Eq. 2 gains chosen on the full network only (may break under disconnection).

    The design promises a stable eq. 2 error on the full network and nothing else. It
    runs the PBH test on the full network first, and verifies the promise before it
    returns (module notes).

    Parameters
    ----------
    network : Network
    method : {"structured", "local"}
        ``structured``: one block-diagonal LMI on the full network (decay ``decay``).
        ``local``: local gains (``local_method``, ``Q``, ``R``) accepted when they
        stabilise the full network's eq. 2 error dynamics.
    decay : float, optional
        Required decay rate (``structured``, ``>= 0``); default: the largest one
        reachable with ``||Y_i|| <= max_gain`` (bisection; ``max_gain`` default 10).
    eps, max_gain, solver
        LMI options (``structured``).
    local_method, Q, R
        Local synthesis options (``local``).

    Returns
    -------
    Design

    Raises
    ------
    NotDetectableError
        The full network has an unstable mode that no measurement sees.
    InfeasibleError
        No structured gains exist.
    UnstableDesignError
        The gains found do not make the full network's error dynamics stable (the
        local gains, or a maximised decay rate below 0).
    UndecidedError
        The arithmetic cannot decide whether they do.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = conventional_design(radial_feeder(3))
    >>> d.n_lmis, d.subsets_covered, d.verification["status"]
    (1, 1, 'stable')
    """
    t0 = time.perf_counter()
    _check_design_options(decay, eps, max_gain)
    if method not in ("structured", "local"):
        raise InvalidOptionError(f"method == {method!r}, must be 'structured' or 'local'")
    full = tuple(range(network.N))
    blocks = _components(network, full)
    what = f"conventional design ({method})"

    def where(blk: tuple[int, ...]) -> str:
        part = "" if len(blk) == network.N else \
            f" (mode of its strongly connected part {_fmt_ids(network, blk)})"
        return "on the full network" + part

    _check_detectable_network(network, [full], what=what)
    if method == "local":
        loc = local_gains(network, method=local_method, Q=Q, R=R)
        gains = {k: g.H for k, g in loc.items()}
        ver = _verify_error_stability(network, gains, blocks, what=what, where=where,
                                      certified=False)
        ver["promise"] = "the full network"
        return Design("conventional", gains, seconds=time.perf_counter() - t0,
                      n_riccati=network.N if local_method == "riccati" else 0,
                      n_lmis=0 if local_method == "riccati" else network.N,
                      subsets_covered=1, local=loc,
                      settings={"method": "local", "local_method": local_method,
                                "Q": _weight_repr(Q), "R": _weight_repr(R)},
                      notes=[f"local gains in eq. 2; full-network error abscissa "
                             f"{ver['worst_abscissa']:.6g} (proved <= "
                             f"{ver['worst_abscissa_bound']:.6g})"] + _local_notes(loc),
                      verification=ver)
    if decay is None and max_gain is None:
        max_gain = DEFAULT_LMI_MAX_GAIN
    start = float(np.max(_error_bounds(network, None, blocks).value))
    gains, info = _block_lmis(network, [full], decay=decay, eps=eps, max_gain=max_gain,
                              solver=solver, context="conventional design (full network)",
                              start_abscissa=start)
    certified = info["decay"] >= 0
    ver = _verify_error_stability(network, gains, blocks, what=what, where=where,
                                  certified=certified)
    ver["lmi_decay"] = info["decay"]
    ver["promise"] = "the full network"
    notes = [f"one block-diagonal LMI on the full network; decay rate {info['decay']:.6g} "
             "certified by the re-checked LMI" + ("" if certified else
                                                  " (below 0: stability rests on the "
                                                  "eigenvalue enclosure)"),
             f"full-network error abscissa {ver['worst_abscissa']:.6g} (proved <= "
             f"{ver['worst_abscissa_bound']:.6g})"]
    return Design("conventional", gains, status=info["status"], solver=info["solver"],
                  seconds=time.perf_counter() - t0, build_seconds=info["build"],
                  solve_seconds=info["solve"], n_lmis=info["n_lmis"], subsets_covered=1,
                  settings={"method": "structured", "decay": info["decay"], "eps": eps,
                            "max_gain": max_gain, "decay_maximised": decay is None,
                            "n_solves": info["n_solves"]},
                  notes=notes + _lmi_notes(info), verification=ver)


# ----------------------------------------------------------------------------- naive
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
    subsets: Literal["all", "strongly_connected", "full"] = "all",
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
            "(--max-subsystems), use subsets='strongly_connected'"
            + (" or 'full'" if reducible else "") + " (--subsets), or use the retrofit "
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
            + " (--subsets), or the retrofit design")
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


# --------------------------------------------------------------------------- dispatch
def design(network: Network, name: str, /, **options: Any) -> Design:
    """Run one of the four designs by name (``zero``, ``conventional``, ``naive``,
    ``retrofit``) with its keyword options.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> design(radial_feeder(2), "zero").name
    'zero'
    """
    funcs: dict[str, Callable[..., Design]] = {
        "zero": zero_design, "conventional": conventional_design,
        "naive": naive_design, "retrofit": retrofit_design,
    }
    if name not in funcs:
        raise InvalidOptionError(f"design {name!r}: use {', '.join(DESIGNS)}")
    try:
        return funcs[name](network, **options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            raise InvalidOptionError(f"design {name!r}: {exc}") from None
        raise

