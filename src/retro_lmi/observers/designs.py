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

Every design is verified in numpy before it is returned (eigenvalues of the error
dynamics on every sub-network its LMIs cover, and the LMI matrices at the numeric
solution).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from .. import subsets as _subsets
from ..exceptions import IllPosedError, InfeasibleError, SolverError, VerificationError
from ..io import gains_to_dict
from ..kernels import closed_loop_batches
from ..lmi import solve, sym
from ..system import Network
from .local import (
    DEFAULT_EPS,
    LocalGain,
    Region,
    check_detectable,
    lmi_gain,
    max_decay_gain,
    riccati_gain,
    riccati_gains_batch,
)

__all__ = [
    "DESIGNS",
    "Design",
    "conventional_design",
    "design",
    "naive_design",
    "retrofit_design",
    "zero_design",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FloatArray = NDArray[np.float64]
DESIGNS = ("zero", "conventional", "naive", "retrofit")
#: The naive design refuses networks with more subsystems than this (2^N - 1 LMIs).
NAIVE_MAX_SUBSYSTEMS = 12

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
    settings : dict
        The options used (decay, region, weights, ...).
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
                  notes=["no error feedback: the error dynamics are the plant's A_cl(I)"])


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
    raise ValueError(f"local method {method!r}: use riccati, lmi or max-decay")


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
        raise ValueError("give either region or decay, not both")
    if decay is not None:
        region = Region(decay=decay)
    if method == "riccati" and region is not None:
        raise ValueError("a region or decay needs method='lmi' (Riccati takes Q and R)")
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
        check_detectable(s.A, s.C, subsystem=s.id)
        groups.setdefault((s.n, s.l), []).append(k)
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
    bad = [k for k, g in loc.items() if not g.abscissa < 0]
    if bad:
        raise VerificationError(f"retrofit design: A_i + H_i C_i is not Hurwitz for "
                                f"{', '.join(bad)}")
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
               "sub-network = spec A_cl(I) U spec(A_i + H_i C_i)"],
    )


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


def _subset_data(network: Network, family: Sequence[tuple[int, ...]]) -> list[_SubsetData]:
    out = []
    for b in closed_loop_batches(network, family, with_output=True):
        if not np.all(b.well_posed):
            bad = b.rows[~b.well_posed][0]
            raise IllPosedError(f"sub-network {[network.ids[k] for k in bad]} is ill-posed "
                                "(I - Z_I M_II singular): no observer can be designed for it")
        assert b.C_cl is not None
        out.append(_SubsetData(b.rows, b.A_cl, b.C_cl))
    return out


def _block_lmis(
    network: Network,
    family: Sequence[tuple[int, ...]],
    *,
    decay: float | None,
    eps: float,
    max_gain: float | None,
    solver: str | None,
    context: str,
    tol: float = 1e-2,
) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """Solve ``P_I F_I + Y_I G_I + (.)^T + 2 alpha P_I <= -eps I`` for every ``I`` in
    ``family`` with shared block-diagonal ``P_i >= I`` and ``Y_i``; minimise
    ``max_i ||Y_i||``. With ``decay=None`` the largest ``alpha`` with
    ``||Y_i|| <= max_gain`` is found by bisection (the problem is compiled once, alpha
    is a parameter). Return the gains and timing/status info, verified."""
    t0 = time.perf_counter()
    if decay is None and max_gain is None:
        raise ValueError("maximising the decay rate needs a gain bound max_gain")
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
    def check(a: float) -> tuple[dict[str, FloatArray], float, float, float]:
        Pv = [sym(np.asarray(p.value, dtype=float)) for p in P]
        gains = {s.id: (np.linalg.solve(Pv[k], np.asarray(Y[k].value)) if s.l
                        else np.zeros((s.n, 0))) for k, s in enumerate(subs)}
        # numpy re-check: spectra and LMI matrices on every subset of the family
        worst_eig, worst_lmi = -math.inf, -math.inf
        for d in data:
            for r in range(d.rows.shape[0]):
                members = [int(x) for x in d.rows[r]]
                H = _blkdiag([gains[network.ids[k]] for k in members])
                Pb = _blkdiag([Pv[k] for k in members])
                err = d.A_cl[r] + H @ d.C_cl[r]
                worst_eig = max(worst_eig, float(np.linalg.eigvals(err).real.max()))
                S = Pb @ err
                worst_lmi = max(worst_lmi,
                                float(np.linalg.eigvalsh(S + S.T + 2 * a * Pb)[-1]))
        pmin = min(float(np.linalg.eigvalsh(p)[0]) for p in Pv)
        return gains, worst_eig, worst_lmi, pmin

    def attempt(a: float) -> tuple[Any, dict[str, FloatArray], float, float] | None:
        """Solve at decay ``a``; the answer counts only if the numpy re-check passes."""
        alpha.value = a
        try:
            info = solve(prob, context=context, solver=solver)
        except (InfeasibleError, SolverError):
            return None
        gains, we, wl, pm = check(a)
        if not (we < -a and wl < 0 and pm > 0):
            logger.info("%s: answer at decay %.4g failed the re-check", context, a)
            return None
        return info, gains, we, wl

    if decay is not None:
        alpha.value = decay
        info = solve(prob, context=context, solver=solver)
        n_solves = 1
        gains, worst_eig, worst_lmi, pmin = check(decay)
        if not (worst_eig < -decay and worst_lmi < 0 and pmin > 0):
            raise VerificationError(
                f"{context}: the solver's answer failed the numpy re-check (worst error "
                f"abscissa {worst_eig:.3g} vs required < {-decay:g}, LMI max eig "
                f"{worst_lmi:.3g}, min eig P {pmin:.3g})")
    else:
        worst = max(float(np.linalg.eigvals(d.A_cl[r]).real.max())
                    for d in data for r in range(d.rows.shape[0]))
        lo = -worst - 1.0
        best = attempt(lo)
        n_solves = 1
        if best is None:
            raise InfeasibleError(f"{context}: no verified solution even at decay rate "
                                  f"{lo:.3g}")
        hi = lo + 2.0
        while True:  # grow the bracket
            got = attempt(hi)
            n_solves += 1
            if got is None or hi > 1e6:
                break
            best, lo, hi = got, hi, hi + 2 * (hi - lo)
        while hi - lo > tol * max(1.0, abs(lo)):
            mid = (lo + hi) / 2
            got = attempt(mid)
            n_solves += 1
            if got is None:
                hi = mid
            else:
                best, lo = got, mid
        decay = lo
        info, gains, worst_eig, worst_lmi = best
    return gains, {"status": info.status, "solver": info.solver, "build": build,
                   "solve": info.seconds, "n_lmis": n_subset_lmis, "decay": decay,
                   "n_solves": n_solves, "worst_error_abscissa": worst_eig,
                   "lmi_margin": worst_lmi}


def _blkdiag(blocks: Sequence[FloatArray]) -> FloatArray:
    from ..system import block_diag

    return block_diag(list(blocks))


#: Gain bound used when an LMI design maximises the decay rate (``decay=None``).
DEFAULT_LMI_MAX_GAIN = 10.0


def _check_design_options(decay: float | None, eps: float) -> None:
    if decay is not None and not math.isfinite(decay):
        raise ValueError(f"decay == {decay!r}, must be finite")
    if not eps > 0:
        raise ValueError(f"eps == {eps!r}, must be > 0")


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

    Parameters
    ----------
    network : Network
    method : {"structured", "local"}
        ``structured``: one block-diagonal LMI on the full network (decay ``decay``).
        ``local``: local gains (``local_method``, ``Q``, ``R``) accepted when they
        stabilise the full network's eq. 2 error dynamics.
    decay : float, optional
        Required decay rate (``structured``); default: the largest one reachable with
        ``||Y_i|| <= max_gain`` (bisection; ``max_gain`` default 10).
    eps, max_gain, solver
        LMI options (``structured``).
    local_method, Q, R
        Local synthesis options (``local``).

    Returns
    -------
    Design

    Raises
    ------
    InfeasibleError
        No structured gains exist, or the local gains do not stabilise the full
        network's eq. 2 observer.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = conventional_design(radial_feeder(3))
    >>> d.n_lmis, d.subsets_covered
    (1, 1)
    """
    t0 = time.perf_counter()
    _check_design_options(decay, eps)
    full = tuple(range(network.N))
    if method == "local":
        loc = local_gains(network, method=local_method, Q=Q, R=R)
        gains = {k: g.H for k, g in loc.items()}
        (d,) = _subset_data(network, [full])
        H = _blkdiag([gains[i] for i in network.ids])
        absc = float(np.linalg.eigvals(d.A_cl[0] + H @ d.C_cl[0]).real.max())
        if not absc < 0:
            raise InfeasibleError(
                f"conventional design (local gains): the full network's eq. 2 error "
                f"dynamics have spectral abscissa {absc:.3g} >= 0; use method='structured'")
        return Design("conventional", gains, seconds=time.perf_counter() - t0,
                      n_riccati=network.N if local_method == "riccati" else 0,
                      n_lmis=0 if local_method == "riccati" else network.N,
                      subsets_covered=1, local=loc,
                      settings={"method": "local", "local_method": local_method,
                                "Q": _weight_repr(Q), "R": _weight_repr(R)},
                      notes=[f"local gains in eq. 2; full-network error abscissa {absc:.6g}"])
    if method != "structured":
        raise ValueError(f"method == {method!r}, must be 'structured' or 'local'")
    if decay is None and max_gain is None:
        max_gain = DEFAULT_LMI_MAX_GAIN
    gains, info = _block_lmis(network, [full], decay=decay, eps=eps, max_gain=max_gain,
                              solver=solver, context="conventional design (full network)")
    return Design("conventional", gains, status=info["status"], solver=info["solver"],
                  seconds=time.perf_counter() - t0, build_seconds=info["build"],
                  solve_seconds=info["solve"], n_lmis=info["n_lmis"], subsets_covered=1,
                  settings={"method": "structured", "decay": info["decay"], "eps": eps,
                            "max_gain": max_gain, "decay_maximised": decay is None},
                  notes=[f"one block-diagonal LMI on the full network; full-network error "
                         f"abscissa {info['worst_error_abscissa']:.6g}"])


# ----------------------------------------------------------------------------- naive
def naive_design(
    network: Network,
    *,
    decay: float | None = None,
    subsets: Literal["all", "strongly_connected", "full"] = "all",
    max_subsystems: int = NAIVE_MAX_SUBSYSTEMS,
    eps: float = DEFAULT_EPS,
    max_gain: float | None = None,
    solver: str | None = None,
) -> Design:
    """Eq. 2 gains from one LMI problem over the sub-networks (the paper's naive way).

    Parameters
    ----------
    network : Network
    decay : float, optional
        Required decay rate on every covered sub-network; default: the largest one
        reachable with ``||Y_i|| <= max_gain`` (bisection; ``max_gain`` default 10).
    subsets : {"all", "strongly_connected", "full"}
        ``all``: the literal ``2^N - 1`` LMIs. ``strongly_connected``: one LMI per
        strongly connected induced sub-network (enough for stability of every
        subset, by block triangularity). ``full``: the full network only, allowed when
        ``Z = 0`` (then every subset's error matrix is a principal submatrix of the
        full one).
    max_subsystems : int
        ``subsets="all"`` refuses ``N`` above this.
    eps, max_gain, solver
        LMI options.

    Returns
    -------
    Design

    Raises
    ------
    ValueError
        ``N > max_subsystems`` (the message says how many LMIs it would take), or
        ``subsets="full"`` with algebraic loops (``Z != 0``).
    InfeasibleError
        No common block-diagonal ``P`` and gains exist.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = naive_design(radial_feeder(3))
    >>> d.n_lmis
    7
    """
    t0 = time.perf_counter()
    _check_design_options(decay, eps)
    N = network.N
    notes: list[str] = []
    reducible = not network.has_algebraic_loops
    if reducible:
        notes.append("Z = 0: the full-network LMI alone is sufficient "
                     "(principal-submatrix argument); subsets='full' gives the same "
                     "guarantee with 1 LMI")
    if subsets == "all":
        total = _subsets.total_subsets(N)
        if N > max_subsystems:
            raise ValueError(
                f"naive design over all sub-networks needs 2^{N} - 1 = {total:,} LMIs "
                f"(N = {N} > max_subsystems = {max_subsystems}); raise max_subsystems, use "
                "subsets='strongly_connected'" + (" or 'full'" if reducible else "")
                + ", or use the retrofit design")
        family: list[tuple[int, ...]] = list(_subsets.all_subsets(N))
    elif subsets == "strongly_connected":
        family = list(_subsets.strongly_connected_subsets(network.graph))
    elif subsets == "full":
        if not reducible:
            raise ValueError("subsets='full' is sufficient only when Z = 0; this network "
                             "has algebraic loops")
        family = [tuple(range(N))]
    else:
        raise ValueError(f"subsets == {subsets!r}, must be all, strongly_connected or full")
    if decay is None and max_gain is None:
        max_gain = DEFAULT_LMI_MAX_GAIN
    gains, info = _block_lmis(network, family, decay=decay, eps=eps, max_gain=max_gain,
                              solver=solver, context=f"naive design ({len(family)} LMIs)")
    return Design("naive", gains, status=info["status"], solver=info["solver"],
                  seconds=time.perf_counter() - t0, build_seconds=info["build"],
                  solve_seconds=info["solve"], n_lmis=info["n_lmis"],
                  subsets_covered=len(family) if subsets != "full" else 1,
                  settings={"subsets": subsets, "decay": info["decay"], "eps": eps,
                            "max_gain": max_gain, "decay_maximised": decay is None,
                            "n_solves": info["n_solves"]},
                  notes=notes + [f"worst error abscissa over the covered sub-networks "
                                 f"{info['worst_error_abscissa']:.6g}"])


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
        raise ValueError(f"design {name!r}: use {', '.join(DESIGNS)}")
    try:
        return funcs[name](network, **options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            raise ValueError(f"design {name!r}: {exc}") from None
        raise

