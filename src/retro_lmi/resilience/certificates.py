"""Certificates of Assumption 1 that decide every sub-network without enumeration.

Block-diagonal Lyapunov certificate (no algebraic loops)
    With every ``Z_i = 0``, ``A_cl(I)`` is the principal block submatrix of ``A_cl``
    of the full network. A block-diagonal ``P = blkdiag(P_i) > 0`` with
    ``A_cl^T P + P A_cl < 0`` certifies every subset at once, because
    ``(A_cl^T P + P A_cl)_II = A_cl(I)^T P_I + P_I A_cl(I)`` for block-diagonal ``P``
    and a principal submatrix of a negative definite matrix is negative definite.
Dissipativity certificate (algebraic loops allowed)
    Local storage functions and supply rates with one coupling inequality; see
    :func:`dissipativity_certificate` for the proof.

A certificate that fails proves nothing; then the exact check decides. Every solver
answer is re-verified in numpy before a certificate is reported as holding. The LMI
building blocks and the hand-built CLARABEL form are in :mod:`retro_lmi.lmi`; cvxpy is
imported only inside the functions that solve.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InvalidOptionError
from ..io import NetworkLike, as_network
from ..lmi import (
    block_diag_expr,
    block_lyapunov_clarabel,
    max_eig_sym,
    min_eig_sym,
    solve,
    sym,
    verified_max_eig,
)
from ..numerics import EIG_BACKWARD_FACTOR, EPS
from ..system import Network, block_diag

__all__ = [
    "DissipativityCertificate",
    "LyapunovCertificate",
    "dissipativity_certificate",
    "dissipativity_sdp_bytes",
    "lyapunov_certificate",
    "stein_certificate",
    "lyapunov_sdp_bytes",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def _block_edges(network: Network) -> set[tuple[int, int]]:
    """Pairs of subsystems coupled either way (``M_ij != 0``, ``i != j``)."""
    return {(min(i, j), max(i, j)) for j, i in network.graph.edges if i != j}


def lyapunov_sdp_bytes(network: Network, *, limit: float = math.inf) -> float:
    """Estimated peak memory (bytes) of the block-diagonal Lyapunov SDP of
    :func:`lyapunov_certificate` (:func:`retro_lmi.memory.chordal_sdp_bytes` of the
    pattern of ``A_cl^T P + P A_cl``: the coupling graph, one node per subsystem);
    ``inf`` once past ``limit``.

    Examples
    --------
    >>> from retro_lmi.generators import passive_network
    >>> small = lyapunov_sdp_bytes(passive_network(10, topology="path", seed=0))
    >>> 0 < small < lyapunov_sdp_bytes(passive_network(10, topology="random", seed=0))
    True
    """
    from ..memory import chordal_sdp_bytes

    return chordal_sdp_bytes([s.n for s in network.subsystems], _block_edges(network),
                             limit=limit)


def stein_sdp_bytes(network: Network, *, limit: float = math.inf) -> float:
    """Estimated peak memory (bytes) of the Stein SDP of :func:`stein_certificate`: the
    constraint ``[[P - eps I, (P Ad)^T], [P Ad, P]] >= 0`` has ``2 N`` block nodes (the
    states and their images), node ``N + k`` coupled to node ``j`` when
    ``(A_cl)_kj != 0`` (:func:`retro_lmi.memory.chordal_sdp_bytes`); ``inf`` once past
    ``limit``.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> net = radial_feeder(10)
    >>> lyapunov_sdp_bytes(net) < stein_sdp_bytes(net) < 1e9
    True
    """
    from ..memory import chordal_sdp_bytes

    N = network.N
    sizes = [s.n for s in network.subsystems]
    edges = {(k, N + k) for k in range(N)}
    edges.update((j, N + i) for i, j in _block_edges(network))
    edges.update((i, N + j) for i, j in _block_edges(network))
    return chordal_sdp_bytes(sizes + sizes, edges, limit=limit)


def dissipativity_sdp_bytes(network: Network, *, limit: float = math.inf) -> float:
    """Estimated peak memory (bytes) of :func:`dissipativity_certificate`: its dense
    stacked matrices (:attr:`Network.stacked`) and cvxpy's copies, the local cones, and
    the coupling cone ``[M; I]^T Pi [M; I]`` (``q x q``; channels ``j, k`` are coupled
    through ``M^T Q M`` when both feed one subsystem, and through ``M^T S`` when one
    feeds the other); ``inf`` once past ``limit``.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> 0 < dissipativity_sdp_bytes(radial_feeder(3)) < 1e8
    True
    """
    from ..memory import DENSE_BYTES_FACTOR, SDP_BYTES_FACTOR, chordal_sdp_bytes

    d = network.dims
    dense = 8.0 * DENSE_BYTES_FACTOR * float(
        d["n"] * (d["n"] + d["p"]) + d["q"] * (d["n"] + 2 * d["p"] + d["q"]))
    local = SDP_BYTES_FACTOR * 8.0 * sum(((s.n + s.p) * (s.n + s.p + 1) / 2) ** 2
                                         for s in network.subsystems)
    if dense + local > limit:
        return math.inf
    g = network.graph
    edges = set(_block_edges(network))
    for i in g.nodes:
        feed = sorted(g.predecessors(i))
        edges.update((a, b) for t, a in enumerate(feed) for b in feed[t + 1:])
    coup = chordal_sdp_bytes([s.q for s in network.subsystems], edges,
                             limit=limit - dense - local)
    return dense + local + coup


def _too_big(what: str, need: float, max_memory: float) -> str:
    from ..memory import format_bytes

    return (f"{what} skipped: it would take about "
            f"{'more than ' if not math.isfinite(need) else ''}"
            f"{format_bytes(need if math.isfinite(need) else max_memory)} of memory, more "
            f"than max_memory = {format_bytes(max_memory)} (raise max_memory= to try it)")


@dataclass
class LyapunovCertificate:
    """Block-diagonal Lyapunov certificate of Assumption 1 (``Z = 0`` only).

    Attributes
    ----------
    holds : bool
        A verified certificate was found: Assumption 1 holds.
    applicable : bool
        The network has no algebraic loops (every ``Z_i = 0``).
    P : list of ndarray
        The blocks ``P_i`` (empty when no certificate was found).
    lyapunov_max_eig : float
        Largest eigenvalue of ``A_cl^T P + P A_cl`` (numpy re-check; ``< 0``).
    p_min_eig, p_max_eig : float
        Extreme eigenvalues of ``P``.
    decay_bound : float
        ``lyapunov_max_eig / (2 p_max_eig) - decay``: an upper bound on the spectral
        abscissa of every sub-network.
    status, solver : str
        Solver outcome.
    seconds : float
    reason : str
        Why the certificate does not decide, when it does not.
    decay : float
        The decay rate ``a`` the inequality was solved for.
    """

    holds: bool
    applicable: bool
    P: list[NDArray[np.float64]]
    lyapunov_max_eig: float
    p_min_eig: float
    p_max_eig: float
    decay_bound: float
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    decay: float = 0.0


#: Why the block-diagonal certificates do not apply to a network with algebraic loops.
_LOOPS = ("algebraic loops (Z != 0): A_cl(I) is not a principal submatrix of A_cl; use "
          "the exact check")


def _not_held(status: str, reason: str, t0: float, *, applicable: bool = True,
              solver: str = "", notes: list[str] | None = None, decay: float = 0.0
              ) -> LyapunovCertificate:
    """A Lyapunov or Stein certificate that does not hold (nothing verified)."""
    return LyapunovCertificate(False, applicable, [], math.nan, math.nan, math.nan, math.nan,
                               status, solver, time.perf_counter() - t0, reason,
                               [] if notes is None else notes, decay)


def _check_eps_decay(eps: float, decay: float) -> None:
    """``eps > 0`` and ``decay`` finite and ``>= 0`` (else InvalidOptionError)."""
    if not eps > 0:
        raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
    if not (math.isfinite(decay) and decay >= 0):
        raise InvalidOptionError(f"decay == {decay!r}, must be a finite number >= 0")


def lyapunov_certificate(
    network: NetworkLike,
    *,
    solver: str | None = None,
    eps: float = 1.0,
    decay: float = 0.0,
    time_limit: float | None = None,
    max_memory: float | None = None,
) -> LyapunovCertificate:
    """Search for ``P = blkdiag(P_i)`` with ``P >= I`` and
    ``(A_cl + decay I)^T P + P (A_cl + decay I) <= -eps I``.

    With ``decay = margin`` a certificate proves that every sub-network has spectral
    abscissa ``< -margin``: ``A_cl(I) + decay I`` is the principal block submatrix of
    ``A_cl + decay I``, so the argument below applies to the shifted matrices.

    The problem is homogeneous in ``P``, so the normalisation loses nothing: a
    certificate exists iff this LMI is feasible. The answer is re-verified with
    ``numpy.linalg.eigvalsh`` (``P > 0`` and ``A_cl^T P + P A_cl < 0`` with at least
    half the requested margins) before it is reported as holding.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    solver : {"CLARABEL", "SCS"}, optional
    eps : float
        Margin of the Lyapunov inequality (``> 0``).
    decay : float
        Decay rate the certificate must prove (``>= 0``; the user's ``margin``).
    time_limit : float, optional
        Seconds for the solve (CLARABEL's ``time_limit``); when it runs out the
        certificate does not hold, with status ``"time_limit"``.
    max_memory : float, optional
        Bytes: when :func:`lyapunov_sdp_bytes` predicts more, nothing is built and the
        certificate does not hold, with status ``"skipped_memory"``.

    Returns
    -------
    LyapunovCertificate
        ``holds`` is False (with a ``reason``) when not applicable, infeasible,
        failed, skipped or not verified; never a false ``holds``.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    >>> lyapunov_certificate(net).holds
    True
    """
    import cvxpy as cp
    import scipy.sparse as sp

    from ..exceptions import InfeasibleError, SolverError

    network = as_network(network)
    t0 = time.perf_counter()
    _check_eps_decay(eps, decay)
    if network.has_algebraic_loops:
        return _not_held("not_applicable", _LOOPS, t0, applicable=False)
    if network.is_discrete:
        return stein_certificate(network, solver=solver, eps=eps, decay=decay,
                                 time_limit=time_limit, max_memory=max_memory)
    import scipy.sparse.linalg as spla

    from ..exceptions import SolverTimeLimit

    if max_memory is not None:
        need = lyapunov_sdp_bytes(network, limit=max_memory)
        if need > max_memory:
            return _not_held("skipped_memory", _too_big("the block-diagonal Lyapunov SDP",
                                                        need, max_memory), t0)
    deadline = math.inf if time_limit is None else t0 + time_limit

    def left() -> float | None:
        return None if time_limit is None else max(deadline - time.perf_counter(), 1e-3)

    def timed_out(exc: BaseException) -> LyapunovCertificate:
        return _not_held("time_limit",
                         f"the block-diagonal Lyapunov SDP ran out of time: {exc}", t0,
                         notes=notes)

    st = network.sparse
    Acl = (st["A"] + st["L"] @ (st["M"] @ st["W"])).tocsr()
    if decay:
        Acl = (Acl + decay * sp.identity(Acl.shape[0], format="csr")).tocsr()
    sizes = [s.n for s in network.subsystems]
    Pv: list[NDArray[np.float64]] | None = None
    status, used = "", ""
    notes: list[str] = []
    if solver is None or solver.upper() == "CLARABEL":
        try:
            Pv, status = block_lyapunov_clarabel(Acl, sizes, eps, time_limit=left())
            used = "CLARABEL (direct)"
            if status == "optimal_inaccurate":
                from ..exceptions import InaccurateSolutionWarning

                warnings.warn("Lyapunov certificate: CLARABEL returned an inaccurate "
                              "solution (re-verified in numpy)", InaccurateSolutionWarning,
                              stacklevel=2)
        except (KeyboardInterrupt, SystemExit):
            raise
        except SolverTimeLimit as exc:
            return timed_out(exc)
        except InfeasibleError as exc:
            # CLARABEL's certificate of infeasibility: no block-diagonal P exists (a
            # re-solve through cvxpy would only repeat it)
            return _not_held("infeasible", f"no block-diagonal Lyapunov certificate: {exc}",
                             t0, solver="CLARABEL (direct)", notes=notes)
        except BaseException as exc:  # noqa: BLE001 - includes clarabel panics
            logger.info("direct CLARABEL Lyapunov LMI failed (%s); trying cvxpy", exc)
            notes.append(f"Lyapunov certificate: the direct CLARABEL solve failed "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                         "); re-solved through cvxpy")
            Pv = None
    if Pv is None:
        blocks = [cp.Variable((n, n), symmetric=True) for n in sizes]
        # P A_cl block row by block row (P is block diagonal): the expression has the
        # sparsity of the coupling graph, which CLARABEL's chordal decomposition exploits
        off_n = network.offsets["n"]
        rows = [blocks[k] @ Acl[off_n[k]:off_n[k + 1], :] for k in range(network.N)]
        PA = cp.vstack(rows) if network.N > 1 else rows[0]
        lyap = PA + PA.T
        ntot = Acl.shape[0]
        cons = [b >> np.eye(b.shape[0]) for b in blocks]
        cons.append(lyap << -eps * np.eye(ntot))
        prob = cp.Problem(cp.Minimize(sum(cp.trace(b) for b in blocks)), cons)
        try:
            info = solve(prob, context="Lyapunov certificate of Assumption 1",
                         solver=solver, time_limit=left())
        except SolverTimeLimit as exc:
            return timed_out(exc)
        except SolverError as exc:
            return _not_held("infeasible_or_failed",
                             f"no block-diagonal Lyapunov certificate: {exc}", t0,
                             notes=notes)
        if len(info.attempts) > 1:
            notes.append("Lyapunov certificate: solver attempts: " + "; ".join(info.attempts))
        Pv = [np.asarray(sym(np.asarray(b.value, dtype=float))) for b in blocks]
        status, used = info.status, info.solver
    if status == "optimal_inaccurate":
        notes.append(f"Lyapunov certificate: {used} returned an inaccurate solution; it was "
                     "accepted only after the numpy re-check with margin")
    Pfull = sp.block_diag(Pv, format="csr")
    lmax = verified_max_eig(Acl.T @ Pfull + Pfull @ Acl)
    pmin = min(min_eig_sym(b) for b in Pv)
    pmax = max(float(np.linalg.eigvalsh(b)[-1]) for b in Pv)
    # the exact A_cl differs from the computed one by the rounding made in forming it
    form = EIG_BACKWARD_FACTOR * Acl.shape[0] * EPS * (
        float(spla.norm(st["A"])) + float(spla.norm(st["L"]))
        * float(spla.norm(st["M"])) * float(spla.norm(st["W"])) + decay)
    ok = bool(pmin > 0.5 and lmax + 2 * pmax * form < -0.5 * eps)
    reason = "" if ok else (
        f"solver answer failed the numpy re-check (min eig P = {pmin:.3g}, "
        f"max eig of A^T P + P A = {lmax:.3g})")
    return LyapunovCertificate(ok, True, Pv if ok else [], lmax, pmin, pmax,
                               (lmax + 2 * pmax * form) / (2 * pmax) - decay, status, used,
                               time.perf_counter() - t0, reason, notes, decay)



def stein_certificate(network: NetworkLike, *, solver: str | None = None,
                      eps: float = 1.0, decay: float = 0.0,
                      time_limit: float | None = None,
                      max_memory: float | None = None) -> LyapunovCertificate:
    """The discrete-time block-diagonal certificate: ``P = blkdiag(P_i) >= I`` with
    ``Ad^T P Ad - P <= -eps I``, ``Ad = A_cl / (1 - decay)`` (the Stein inequality).

    **Why it proves every sub-network stable.** For a sub-network ``S`` without
    algebraic loops, ``A_cl(S)`` is the principal block submatrix of ``A_cl`` on ``S``.
    With ``P`` block diagonal, ``(Ad^T P Ad)_SS = sum_k (Ad)_kS^T P_k (Ad)_kS`` over
    *every* block row ``k``, which is ``Ad(S)^T P_S Ad(S)`` plus the terms of the rows
    outside ``S``, each positive semidefinite. So
    ``Ad(S)^T P_S Ad(S) - P_S <= (Ad^T P Ad - P)_SS <= -eps I``: the Stein inequality
    holds on ``S`` with ``P_S > 0``, hence ``rho(A_cl(S)) < 1 - decay``. (The
    continuous argument takes principal submatrices of ``A^T P + P A``; here the
    discarded rows only help.) From ``Ad^T P Ad <= (1 - eps / ||P||) P`` the certified
    radius is ``rho(A_cl(S)) <= (1 - decay) sqrt(1 - eps' / ||P||)`` with ``eps'`` the
    margin re-checked in numpy.

    Parameters
    ----------
    network : Network, FeederModel or path
        Discrete time, without algebraic loops.
    solver : {"CLARABEL", "SCS"}, optional
    eps : float
        Margin of the inequality (``> 0``).
    decay : float
        The contraction margin to prove (``0 <= decay < 1``: ``rho < 1 - decay``).
    time_limit : float, optional
        Seconds for the solve.
    max_memory : float, optional
        Bytes: when :func:`stein_sdp_bytes` predicts more, nothing is built and the
        certificate does not hold, with status ``"skipped_memory"``.

    Returns
    -------
    LyapunovCertificate
        ``max_eig`` is that of ``Ad^T P Ad - P``; ``decay_bound`` is the certified
        ``rho - 1`` (the growth of :func:`~retro_lmi.numerics.radius_bounds`).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-0.9]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.05]], ("b", "a"): [[0.05]]}, dt=0.1)
    >>> c = stein_certificate(net)
    >>> c.holds, c.decay_bound < 0
    (True, True)
    """
    import cvxpy as cp
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from ..exceptions import InfeasibleError, SolverError, SolverTimeLimit

    network = as_network(network)
    t0 = time.perf_counter()
    _check_eps_decay(eps, decay)
    if decay >= 1:
        return _not_held("infeasible",
                         f"decay == {decay:g}: no matrix has rho < 1 - decay <= 0", t0,
                         decay=decay)
    if not network.is_discrete:
        raise InvalidOptionError("the Stein certificate is for a discrete-time network; "
                                 "use lyapunov_certificate")
    if network.has_algebraic_loops:
        return _not_held("not_applicable", _LOOPS, t0, applicable=False, decay=decay)
    if max_memory is not None:
        need = stein_sdp_bytes(network, limit=max_memory)
        if need > max_memory:
            return _not_held("skipped_memory", _too_big("the block-diagonal Stein SDP",
                                                        need, max_memory), t0, decay=decay)
    st = network.sparse
    Acl = (st["A"] + st["L"] @ (st["M"] @ st["W"])).tocsr() / (1.0 - decay)
    sizes = [s.n for s in network.subsystems]
    off_n = network.offsets["n"]
    ntot = Acl.shape[0]
    notes: list[str] = []
    status, used = "", ""
    Pv: list[NDArray[np.float64]] | None = None

    def failed(kind: str, exc: BaseException) -> LyapunovCertificate:
        why = (f"the block-diagonal Stein SDP ran out of time: {exc}" if kind == "time_limit"
               else f"no block-diagonal Stein certificate: {exc}")
        return _not_held(kind, why, t0, notes=notes, decay=decay)

    if solver is None or solver.upper() == "CLARABEL":
        # straight in CLARABEL with the sparsity of A_cl^T A_cl (cvxpy's compilation of
        # N blocks is slow and, written as a 2n x 2n Schur complement, dense)
        try:
            Pv, status = block_lyapunov_clarabel(Acl, sizes, eps, time_limit=time_limit,
                                                 discrete=True)
            used = "CLARABEL (direct)"
        except (KeyboardInterrupt, SystemExit):
            raise
        except SolverTimeLimit as exc:
            return failed("time_limit", exc)
        except InfeasibleError as exc:
            return failed("infeasible", exc)
        except BaseException as exc:  # noqa: BLE001 - includes clarabel panics
            notes.append(f"Stein certificate: the direct CLARABEL solve failed "
                         f"({type(exc).__name__}); re-solved through cvxpy")
    if Pv is None:
        blocks = [cp.Variable((n, n), symmetric=True) for n in sizes]
        eye = sp.identity(ntot, format="csr")
        form: Any = 0
        for k, b in enumerate(blocks):
            rows = slice(int(off_n[k]), int(off_n[k + 1]))
            E, Ak = eye[rows], Acl[rows]
            form = form + E.T @ b @ E - Ak.T @ b @ Ak
        stein = form - eps * np.eye(ntot)
        cons = [b >> np.eye(b.shape[0]) for b in blocks] + [0.5 * (stein + stein.T) >> 0]
        prob = cp.Problem(cp.Minimize(sum(cp.trace(b) for b in blocks)), cons)
        try:
            info = solve(prob, context="Stein certificate of Assumption 1 (discrete time)",
                         solver=solver, time_limit=time_limit)
        except SolverTimeLimit as exc:
            return failed("time_limit", exc)
        except SolverError as exc:
            return failed("infeasible_or_failed", exc)
        if len(info.attempts) > 1:
            notes.append("Stein certificate: solver attempts: " + "; ".join(info.attempts))
        Pv = [np.asarray(sym(np.asarray(b.value, dtype=float))) for b in blocks]
        status, used = info.status, info.solver
    Pd = sp.block_diag(Pv, format="csr")
    lmax = verified_max_eig((Acl.T @ Pd @ Acl - Pd).tocsr())
    pmin = min(min_eig_sym(b) for b in Pv)
    pmax = max(float(np.linalg.eigvalsh(b)[-1]) for b in Pv)
    # rounding in forming A_cl (relative to its data) moves Ad^T P Ad by at most
    # 2 ||P|| ||Ad|| delta + ||P|| delta^2
    delta = EIG_BACKWARD_FACTOR * ntot * EPS * (
        float(spla.norm(st["A"])) + float(spla.norm(st["L"])) * float(spla.norm(st["M"]))
        * float(spla.norm(st["W"]))) / (1.0 - decay)
    form = pmax * (2 * float(spla.norm(Acl)) * delta + delta**2)   # ||Ad||_2 <= ||Ad||_F
    ok = bool(pmin > 0.5 and lmax + form < -0.5 * eps)
    reason = "" if ok else (
        f"solver answer failed the numpy re-check (min eig P = {pmin:.3g}, "
        f"max eig of Ad^T P Ad - P = {lmax:.3g})")
    contraction = math.sqrt(max(0.0, 1.0 + (lmax + form) / pmax)) if ok else math.nan
    return LyapunovCertificate(ok, True, Pv if ok else [], lmax, pmin, pmax,
                               (1.0 - decay) * contraction - 1.0, status, used,
                               time.perf_counter() - t0, reason, notes, decay)


def shifted_network(network: Network, decay: float) -> Network:
    """The network with every ``A_i`` replaced by ``A_i + decay I`` (its sub-networks'
    closed loops are ``A_cl(I) + decay I``); in discrete time the network with every
    ``A_i`` and ``L_i`` divided by ``1 - decay`` (closed loops ``A_cl(I) / (1 - decay)``:
    ``rho < 1`` there is ``rho(A_cl(I)) < 1 - decay``; ``W``, ``Z`` and so
    well-posedness unchanged).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> net = Network([Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])])
    >>> float(shifted_network(net, 0.5).subsystems[0].A[0, 0])
    -0.5
    >>> float(shifted_network(Network(net.subsystems, dt=0.1), 0.5).subsystems[0].A[0, 0])
    -2.0
    """
    if decay == 0:
        return network
    from ..system import Subsystem

    if network.is_discrete:
        if not decay < 1:
            raise InvalidOptionError(f"decay == {decay:g}: a contraction margin is < 1")
        f = 1.0 / (1.0 - decay)
        subs = [Subsystem(s.id, f * s.A, f * s.L, s.W, s.C, B=s.B, Z=s.Z, U=s.U, E=s.E,
                          D=s.D, dt=network.dt) for s in network.subsystems]
    else:
        subs = [Subsystem(s.id, s.A + decay * np.eye(s.n), s.L, s.W, s.C, B=s.B, Z=s.Z,
                          U=s.U, E=s.E, D=s.D, dt=network.dt) for s in network.subsystems]
    return Network(tuple(subs), network.couplings, name=network.name, dt=network.dt)


def storage_form(s: Any, P: Any, discrete: bool = False) -> Any:
    """The storage's change along ``(x, v)`` as a quadratic form: continuous time
    ``[[A^T P + P A, P L], [L^T P, 0]]`` (the derivative of ``x^T P x``), discrete time
    ``[A L]^T P [A L] - diag(P, 0)`` (``V(x[k+1]) - V(x[k])``). ``P`` may be a numpy
    array or a cvxpy expression (both forms are products with constant matrices).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = Subsystem("a", [[0.5]], [[1.0]], [[1.0]], [[1.0]])
    >>> storage_form(s, np.eye(1), discrete=True).tolist()
    [[-0.75, 0.5], [0.5, 1.0]]
    """
    AL = np.hstack([s.A, s.L])
    E = np.eye(s.n, s.n + s.p)
    if discrete:
        return AL.T @ P @ AL - E.T @ P @ E
    return E.T @ P @ AL + AL.T @ P @ E


@dataclass
class DissipativityCertificate:
    """Dissipativity certificate of Assumption 1 (algebraic loops allowed).

    Attributes
    ----------
    holds : bool
        Verified: every sub-network is well-posed and stable.
    P, Q, S, R : list of ndarray
        Storage ``x_i^T P_i x_i`` and supply rates
        ``[v; w]^T [[Q_i, S_i], [S_i^T, R_i]] [v; w]`` (empty when not found).
    local_max_eig, coupling_max_eig, q_min_eig : float
        Numpy re-check of the local LMIs (``< 0``), of the coupling LMI (``< 0``) and of
        the v-v blocks (``>= 0`` up to a margin the coupling absorbs).
    status, solver, reason : str
    seconds : float
    decay : float
        The decay rate ``a`` (every ``A_i`` shifted by ``a I``) it was solved for.
    """

    holds: bool
    P: list[NDArray[np.float64]]
    Q: list[NDArray[np.float64]]
    S: list[NDArray[np.float64]]
    R: list[NDArray[np.float64]]
    local_max_eig: float
    coupling_max_eig: float
    q_min_eig: float
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    decay: float = 0.0


def dissipativity_certificate(network: Network, *, solver: str | None = None,
                              eps: float = 1e-3, decay: float = 0.0,
                              time_limit: float | None = None,
                              max_memory: float | None = None
                              ) -> DissipativityCertificate:
    """Local storage functions and supply rates with one coupling inequality.

    With ``decay > 0`` every ``A_i`` is replaced by ``A_i + decay I``: a certificate then
    proves every sub-network well-posed with spectral abscissa ``< -decay`` (the
    shifted network's ``A_cl(I)`` is ``A_cl(I) + decay I``).

    **Discrete time** (``network.is_discrete``): the storage's derivative becomes its
    change per step, ``V_i(x[k+1]) - V_i(x[k])``, so the local inequality reads
    ``[A_i L_i]^T P_i [A_i L_i] - diag(P_i, 0) - F_i^T Pi_i F_i <= -eps I``
    (:func:`storage_form`); the coupling inequality is unchanged. The proof below
    carries over word for word with ``V_I[k+1] - V_I[k] < sum s_i <= 0`` (a strictly
    decreasing quadratic Lyapunov function: ``rho(A_cl(I)) < 1``), and well-posedness
    needs only ``V_i(L_i v) >= 0`` at ``x = 0``. ``decay`` is then the contraction margin:
    ``A_i`` and ``L_i`` are divided by ``1 - decay`` (:func:`shifted_network`), which
    divides every ``A_cl(I)`` by it, so a certificate proves ``rho < 1 - decay``.

    Find ``P_i >= I`` and supply rates ``s_i(v, w) = [v; w]^T Pi_i [v; w]`` with
    ``Pi_i = [[Q_i, S_i], [S_i^T, R_i]]``, ``Q_i >= 0`` (the v-v block), such that

    * locally, ``x^T (A_i^T P_i + P_i A_i) x + 2 x^T P_i L_i v - s_i(v, W_i x + Z_i v)
      <= -eps |(x, v)|^2`` (strict dissipativity of ``Sigma_i``), and
    * on the full network, ``[M; I]^T Pi [M; I] <= -eps I`` with ``Pi`` the
      block-diagonal arrangement of the ``Pi_i`` (the supplies sum to a negative
      number whenever ``v = M w``).

    **Every sub-network then satisfies Assumption 1.** Proof: for ``Sigma_I`` the
    disconnected subsystems have ``w_j = 0``; take ``w`` equal to ``w_I`` on ``I`` and 0
    elsewhere. The full coupling inequality gives
    ``sum_{i in I} s_i(v_i, w_i) + sum_{j not in I} v_j^T Q_j v_j <= -eps |w_I|^2``
    with ``v = M w``, and ``v_i = (M_II w_I)_i`` for ``i`` in ``I``. Since ``Q_j >= 0``,
    ``sum_{i in I} s_i <= -eps |w_I|^2``: the coupling inequality holds on ``Sigma_I``.
    Stability: ``V_I = sum_{i in I} x_i^T P_i x_i`` has
    ``dV_I/dt < sum_{i in I} s_i <= 0`` for ``x_I != 0``. Well-posedness: if
    ``(I - Z_I M_II) w_I = 0`` with ``w_I != 0``, then ``v_I = M_II w_I != 0`` and
    ``w_I = Z_I v_I``; the local LMIs at ``x = 0`` give ``sum s_i(v_i, Z_i v_i) > 0``,
    contradicting the coupling inequality. (A slightly negative ``Q_j``, within the
    solver's accuracy, is absorbed by the margin: the re-check requires
    ``-min eig(Q) ||M||^2 < eps``.)

    The answer is re-verified with numpy eigenvalues before ``holds`` is reported.

    Parameters
    ----------
    network : Network
    solver : {"CLARABEL", "SCS"}, optional
    eps : float
        Margin of the strict inequalities (``P_i >= I`` fixes the scale).
    decay : float
        Decay rate the certificate must prove (``>= 0``).
    time_limit : float, optional
        Seconds for the solve; when it runs out the certificate does not hold, with
        status ``"time_limit"``.
    max_memory : float, optional
        Bytes: when :func:`dissipativity_sdp_bytes` predicts more, nothing is built and
        the certificate does not hold, with status ``"skipped_memory"``.

    Returns
    -------
    DissipativityCertificate

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> dissipativity_certificate(radial_feeder(3)).holds
    True
    """
    import cvxpy as cp

    from ..exceptions import SolverError, SolverTimeLimit

    t0 = time.perf_counter()
    _check_eps_decay(eps, decay)
    discrete = network.is_discrete
    if discrete and decay >= 1:
        return DissipativityCertificate(False, [], [], [], [], math.nan, math.nan, math.nan,
                                        "infeasible", "", time.perf_counter() - t0,
                                        f"decay == {decay:g}: no matrix has rho < 1 - "
                                        "decay <= 0", [], decay)
    if max_memory is not None:
        need = dissipativity_sdp_bytes(network, limit=max_memory)
        if need > max_memory:
            return DissipativityCertificate(False, [], [], [], [], math.nan, math.nan,
                                            math.nan, "skipped_memory", "",
                                            time.perf_counter() - t0,
                                            _too_big("the dissipativity SDP", need,
                                                     max_memory))
    if decay:
        network = shifted_network(network, decay)
    subs = network.subsystems
    P: list[Any] = [cp.Variable((s.n, s.n), symmetric=True) for s in subs]
    Q: list[Any] = [cp.Variable((s.p, s.p), symmetric=True) if s.p else None for s in subs]
    S: list[Any] = [cp.Variable((s.p, s.q)) if s.p and s.q else None for s in subs]
    R: list[Any] = [cp.Variable((s.q, s.q), symmetric=True) if s.q else None for s in subs]
    cons: list[Any] = []

    def pi_block(k: int) -> Any:
        s = subs[k]
        rows = []
        if s.p:
            rows.append([Q[k]] + ([S[k]] if s.q else []))
        if s.q:
            rows.append(([S[k].T] if s.p else []) + [R[k]])
        return cp.bmat(rows)

    for k, s in enumerate(subs):
        cons.append(P[k] >> np.eye(s.n))
        if s.p:
            cons.append(Q[k] >> 0)
        F = np.block([[np.zeros((s.p, s.n)), np.eye(s.p)], [s.W, s.Z]])
        top = storage_form(s, P[k], discrete)
        if s.p or s.q:
            top = top - F.T @ pi_block(k) @ F
        d = s.n + s.p
        cons.append((top + top.T) / 2 << -eps * np.eye(d))
    st = network.stacked
    M = st["M"]
    pt, qt = network.dims["p"], network.dims["q"]
    if qt:
        Rb = block_diag_expr(R, [(s.q, s.q) for s in subs])
        coup = Rb
        if pt:
            Qb = block_diag_expr(Q, [(s.p, s.p) for s in subs])
            Sb = block_diag_expr(S, [(s.p, s.q) for s in subs])
            coup = coup + M.T @ Qb @ M + M.T @ Sb + Sb.T @ M
        cons.append((coup + coup.T) / 2 << -eps * np.eye(qt))
    try:
        with warnings.catch_warnings():
            # cvxpy's advice on the coupling constraint (one affine expression per block
            # pair): the problem is built once, the advice is noise on the CLI
            warnings.filterwarnings("ignore", message=".*too many subexpressions.*")
            prob = cp.Problem(cp.Minimize(0), cons)
            info = solve(prob, context="dissipativity certificate of Assumption 1",
                         solver=solver, time_limit=None if time_limit is None else
                         max(time_limit - (time.perf_counter() - t0), 1e-3))
    except SolverTimeLimit as exc:
        return DissipativityCertificate(False, [], [], [], [], math.nan, math.nan, math.nan,
                                        "time_limit", "", time.perf_counter() - t0,
                                        f"the dissipativity SDP ran out of time: {exc}")
    except SolverError as exc:
        return DissipativityCertificate(False, [], [], [], [], math.nan, math.nan, math.nan,
                                        "infeasible_or_failed", "",
                                        time.perf_counter() - t0,
                                        f"no dissipativity certificate: {exc}")

    notes = []
    if len(info.attempts) > 1:
        notes.append("dissipativity certificate: solver attempts: " + "; ".join(info.attempts))
    if info.status == "optimal_inaccurate":
        notes.append(f"dissipativity certificate: {info.solver} returned an inaccurate "
                     "solution; it was accepted only after the numpy re-check")

    def val(v: Any, shape: tuple[int, int]) -> NDArray[np.float64]:
        return np.zeros(shape) if v is None else np.asarray(v.value, dtype=float)

    Pv = [sym(val(P[k], (s.n, s.n))) for k, s in enumerate(subs)]
    Qv = [sym(val(Q[k], (s.p, s.p))) for k, s in enumerate(subs)]
    Sv = [val(S[k], (s.p, s.q)) for k, s in enumerate(subs)]
    Rv = [sym(val(R[k], (s.q, s.q))) for k, s in enumerate(subs)]
    local = -math.inf
    for k, s in enumerate(subs):
        F = np.block([[np.zeros((s.p, s.n)), np.eye(s.p)], [s.W, s.Z]])
        Pi = np.block([[Qv[k], Sv[k]], [Sv[k].T, Rv[k]]])
        local = max(local, max_eig_sym(storage_form(s, Pv[k], discrete) - F.T @ Pi @ F))
    Qb_v, Sb_v, Rb_v = block_diag(Qv), block_diag(Sv), block_diag(Rv)
    coupling = max_eig_sym(Rb_v + M.T @ Qb_v @ M + M.T @ Sb_v + Sb_v.T @ M) if qt else \
        -math.inf
    qmin = min((min_eig_sym(q) for q in Qv if q.size), default=math.inf)
    pmin = min(min_eig_sym(p_) for p_ in Pv)
    mnorm2 = float(np.linalg.norm(M, 2)) ** 2 if M.size else 0.0
    # strict inequalities verified with at least half the margin they were solved for
    q_ok = qmin >= 0 or (-qmin) * mnorm2 < -coupling - 0.5 * eps
    ok = bool(local < -0.5 * eps and coupling < -0.5 * eps and pmin > 0.5 and q_ok)
    reason = "" if ok else (
        f"solver answer failed the numpy re-check (local max eig {local:.3g}, coupling max "
        f"eig {coupling:.3g}, min eig Q {qmin:.3g}, min eig P {pmin:.3g})")
    return DissipativityCertificate(ok, Pv if ok else [], Qv if ok else [],
                                    Sv if ok else [], Rv if ok else [], local, coupling,
                                    qmin, info.status, info.solver,
                                    time.perf_counter() - t0, reason, notes, decay)

