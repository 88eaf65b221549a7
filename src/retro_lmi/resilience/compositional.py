"""Compositional certificates of Assumption 1: local work per subsystem, one sparse test.

Both certificates here need no SDP over the whole network, so they scale to networks of
10^5 subsystems: their local parts are small computations per subsystem (batched by
shape), their global part a sparse test over the coupling graph. Both apply to networks
without algebraic loops (every ``Z_i = 0``), where ``A_cl(I)`` is the principal block
submatrix of ``A_cl`` and no well-posedness question arises. ``a`` is the decay rate
proved (at least the user's margin) and ``K_ij = L_i M_ij W_j`` for ``i != j``. The
aggregate certificate writes ``Ahat_i = A_i + L_i M_ii W_i`` (a self-coupling belongs to
the subsystem; no shift: ``a`` enters its row test); the dissipativity certificate
writes ``Ahat_i = A_i + a I`` (the self-coupling enters ``H`` through ``M_ii``).

Aggregate (vector Lyapunov) certificate, :func:`aggregate_certificate`
    Local blocks ``P_i > 0`` with bounds ``mu_i``, ``gamma_ij``::

        Ahat_i^T P_i + P_i Ahat_i <= 2 mu_i P_i,    K_ij^T P_i K_ij <= gamma_ij^2 P_j,

    and a vector ``d > 0`` with ``(G d)_i + a d_i < 0`` for every ``i``, where ``G`` is
    the comparison matrix (``G_ii = mu_i``, ``G_ij = gamma_ij >= 0``; Siljak's connective
    stability). *Every sub-network then has spectral abscissa < -a.* Proof: for a subset
    ``I``, ``x' = A_cl(I) x`` reads ``x_i' = Ahat_i x_i + sum_{j in I, j != i} K_ij x_j``.
    Let ``r_i = (x_i^T P_i x_i)^(1/2)``; its Dini derivative is
    ``D+ r_i <= mu_i r_i + sum_j gamma_ij r_j`` (Cauchy-Schwarz in the ``P_i`` inner
    product: ``|x_i^T P_i K_ij x_j| <= r_i (x_j^T K_ij^T P_i K_ij x_j)^(1/2) <= r_i
    gamma_ij r_j``). Let ``V = max_{i in I} r_i / d_i``. At an index attaining the
    maximum, ``r_j <= V d_j`` and ``gamma_ij >= 0`` give
    ``D+ V <= ((G_II d_I)_i / d_i) V``, and ``(G_II d_I)_i <= (G d)_i`` because the terms
    of the subsystems outside ``I`` are ``gamma_ij d_j >= 0``. So
    ``D+ V <= -(a + c) V`` with ``c = min_i (-(G d)_i / d_i) - a > 0``: ``V`` (a norm of
    ``x``) decays like ``e^(-(a + c) t)`` for every ``x(0)``, and every eigenvalue of
    ``A_cl(I)`` has real part ``<= -(a + c) < -a``. Such a ``d``
    exists iff ``-G`` is a nonsingular M-matrix; it is found by a sparse LU solve of
    ``-G d = 1`` and a few inverse iterations towards the Perron vector (the largest
    ``beta = min_i -(G d)_i / d_i``: every decay ``a < beta`` is proved).
    The blocks ``P_i`` are chosen per subsystem among the identity, the
    modal basis (``P = Re(V^-H V^-1)``, ``V`` the eigenvectors of ``Ahat_i``, which makes
    ``mu_i`` the abscissa of ``Ahat_i`` for diagonalisable blocks) and the Lyapunov
    solution of ``Ahat_i^T P + P Ahat_i = -I``, by the local figure
    ``mu_i + |P_i^(1/2) L_i| |W_i P_i^(-1/2)| (row_i col_i)^(1/2)`` (``row_i``, ``col_i``:
    the sums of the coupling norms into and out of ``i``).
Aggregate certificate in discrete time (``x[k+1] = A_cl x[k]``)
    The same blocks with ``mu_i`` a norm bound and a contraction margin ``a``
    (``0 <= a < 1``)::

        Ahat_i^T P_i Ahat_i <= mu_i^2 P_i,    K_ij^T P_i K_ij <= gamma_ij^2 P_j,

    and ``d > 0`` with ``mu_i d_i + sum_j gamma_ij d_j < (1 - a) d_i`` (``I - G`` a
    nonsingular M-matrix, ``G >= 0``: ``rho(G) < 1``). *Every sub-network then has
    spectral radius < 1 - a.* Proof: ``x_i[k+1] = Ahat_i x_i[k] + sum_{j in I, j != i}
    K_ij x_j[k]`` and the triangle inequality in the ``P_i`` norm give
    ``r_i[k+1] <= mu_i r_i[k] + sum_j gamma_ij r_j[k]``; with ``V = max_{i in I} r_i / d_i``
    and ``r_j <= V d_j``, ``V[k+1] <= max_i ((G_II d_I)_i / d_i) V[k] <= (1 - beta) V[k]``
    (the rows of ``I`` only lose the nonnegative terms of the subsystems outside it),
    ``beta = min_i ((I - G) d)_i / d_i > a``: ``V`` (a norm of ``x``) contracts by
    ``1 - beta`` per step, so ``rho(A_cl(I)) <= 1 - beta < 1 - a``. ``d`` comes from a
    sparse LU solve of ``(I - G) d = 1`` and inverse iterations as above; the candidate
    blocks are the identity, the modal basis (``mu_i`` the spectral radius of a
    diagonalisable ``Ahat_i``) and the Stein solution of ``Ahat_i^T X Ahat_i - X = -I``
    (then ``mu_i^2 <= 1 - 1 / lambda_max(X)``). In both time bases ``beta`` is the decay
    proved: the abscissa bound ``-beta``, or the radius bound ``1 - beta``.
Compositional dissipativity certificate, :func:`compositional_certificate`
    Storage ``P_i > 0``, supply rates
    ``s_i(v, w) = v^T Q_i v + 2 v^T S_i w + w^T R_i w`` with ``Q_i >= 0`` and
    ``tau_i > 0`` with the local inequality (``w_i = W_i x_i``)::

        [[Ahat_i^T P_i + P_i Ahat_i, P_i L_i], [L_i^T P_i, 0]] - F_i^T Pi_i F_i <= -tau_i I,

    ``F_i = [[0, I], [W_i, 0]]`` (``Ahat_i`` without the self-coupling here: it is part of
    ``v_i``), and the global condition that ``H = M^T Q M + M^T S + S^T M + R`` (block
    diagonal ``Q``, ``S``, ``R`` over the subsystems, ``q x q``) has ``h_rr <= 0`` and
    ``-h_rr >= sum_{s != r} |h_rs|`` in every row (weak diagonal dominance). *Every
    sub-network then has abscissa < -a.* Proof: Gershgorin's discs of the symmetric
    ``H`` lie in ``Re z <= 0``, so ``H <= 0``. For ``I`` a subset and ``w_j = 0`` outside
    it, ``sum_{i in I} s_i = w_I^T H_I w_I`` with ``H_I`` formed from ``M_II``, and
    ``H[I, I] - H_I = sum_{k not in I} M_kI^T Q_k M_kI >= 0``, so ``H_I <= H[I, I] <= 0``
    (a principal submatrix of a negative semidefinite matrix). With
    ``V = sum_{i in I} x_i^T P_i x_i`` for the system shifted by ``a``:
    ``V' <= sum_i (s_i - tau_i |x_i|^2) <= -sum_i tau_i |x_i|^2 <= -c V``,
    ``c = min_i tau_i / lambda_max(P_i)``: the shifted sub-network is exponentially
    stable, hence ``A_cl(I)`` has abscissa ``< -a``. The supply rates are found in two
    steps: per subsystem, small SDPs (batched, solved in CLARABEL) give a passivity-type
    supply (``Q = sigma I``, ``S = I``, ``R = -rho I``: the output-feedback passivity index
    ``rho``, for square ports) and a gain-type supply (``Q = g I``, ``S = 0``, ``R = -I``:
    ``g`` minimised subject to the local rate ``tau >= r tr(P)``, ``r`` a tenth of the
    unit's margin, so ``g^(1/2)`` is close to the L2 gain); then one sparse linear
    program (HiGHS) chooses nonnegative weights ``lambda_i^pass``, ``lambda_i^gain``
    (the local inequalities are linear in ``(P_i, Pi_i, tau_i)``, so weighted sums of
    local certificates are local certificates) that make ``H`` diagonally dominant with
    the largest slack. The result is re-checked in numpy before it is reported; its
    limit is what is certified, not the LP's claim.
Compositional dissipativity certificate in discrete time
    The storage's change per step replaces its derivative: the network is scaled by
    ``1 / (1 - a)`` (``Ahat_i = A_i / (1 - a)``, ``L_i / (1 - a)``; ``rho < 1`` there is
    ``rho(A_cl(I)) < 1 - a``) and the local inequality reads
    ``[Ahat_i L_i]^T P_i [Ahat_i L_i] - diag(P_i, 0) - F_i^T Pi_i F_i + tau_i diag(I, 0)
    <= 0``; ``H`` and its diagonal dominance are unchanged. The proof above goes through
    with ``V[k+1] - V[k] <= sum_i (s_i - tau_i |x_i|^2) <= -c V[k]``: ``V`` contracts by
    ``1 - c`` per step. The local SDPs take it through the Schur complement
    (:func:`_build_local`). A strictly proper sampled unit is never passive in discrete
    time (the supply must pay for ``L^T P L``), so the passivity-type supplies work at
    short periods only; the gain-type ones are the small-gain argument.

Every answer is re-verified in numpy with the margins of :mod:`retro_lmi.numerics`, and
the evidence they write (kinds ``aggregate`` and ``compositional`` of
docs/pages/certificates.md) is re-checked exactly by :mod:`retro_lmi.auditor`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InvalidOptionError
from ..numerics import (
    COMPOSITIONAL_CHUNK,
    COMPOSITIONAL_SLACK_RTOL,
    EIG_BACKWARD_FACTOR,
    EPS,
    lmi_tolerance,
)
from ..system import Network

__all__ = [
    "AggregateCertificate",
    "CompositionalCertificate",
    "aggregate_certificate",
    "compositional_certificate",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class AggregateCertificate:
    """Outcome of :func:`aggregate_certificate`.

    Attributes
    ----------
    holds : bool
        Verified: every sub-network of ``members`` has abscissa ``< -decay`` (discrete
        time: spectral radius ``< 1 - decay``).
    applicable : bool
        No algebraic loops among the members.
    members : tuple of int
        Positions of the subsystems the certificate covers.
    decay : float
        The decay rate proved (at least the one asked for when ``holds``; in discrete
        time the contraction margin).
    P : list of ndarray
        ``P_i`` per member (empty unless ``holds``).
    mu : ndarray
        ``mu_i`` per member (discrete time: the norm bounds).
    gamma : list of (int, int, float)
        ``(i, j, gamma_ij)`` per coupling ``j -> i`` inside ``members`` (positions).
    d : ndarray
        The positive vector with ``(G d)_i + decay d_i < 0`` (discrete time:
        ``(G d)_i < (1 - decay) d_i``).
    beta : float
        ``min_i -(G d)_i / d_i`` with ``G`` at decay 0: the bound ``-beta`` on every
        sub-network's abscissa (discrete time ``min_i ((I - G) d)_i / d_i``: the bound
        ``1 - beta`` on every spectral radius).
    seconds : float
    reason : str
        Why it does not hold, when it does not.
    notes : list of str
    """

    holds: bool
    applicable: bool
    members: tuple[int, ...]
    decay: float
    P: list[FloatArray] = field(default_factory=list)
    mu: FloatArray = field(default_factory=lambda: np.zeros(0))
    gamma: list[tuple[int, int, float]] = field(default_factory=list)
    d: FloatArray = field(default_factory=lambda: np.zeros(0))
    beta: float = math.nan
    seconds: float = 0.0
    reason: str = ""
    notes: list[str] = field(default_factory=list)


@dataclass
class CompositionalCertificate:
    """Outcome of :func:`compositional_certificate`.

    Attributes
    ----------
    holds : bool
        Verified: every sub-network of ``members`` has abscissa ``< -decay``.
    applicable : bool
        No algebraic loops among the members.
    members : tuple of int
    decay : float
        The decay rate proved.
    P, Q, S, R : list of ndarray
        Storage and supply rate per member (empty unless ``holds``).
    tau : ndarray
        The local margins ``tau_i > 0``.
    slack : float
        Smallest row slack ``-h_rr - sum |h_rs|`` of ``H`` (``>= 0``).
    weights : dict
        Number of members whose supply uses the passivity-type and the gain-type rate.
    seconds : float
    reason : str
    notes : list of str
    """

    holds: bool
    applicable: bool
    members: tuple[int, ...]
    decay: float
    P: list[FloatArray] = field(default_factory=list)
    Q: list[FloatArray] = field(default_factory=list)
    S: list[FloatArray] = field(default_factory=list)
    R: list[FloatArray] = field(default_factory=list)
    tau: FloatArray = field(default_factory=lambda: np.zeros(0))
    slack: float = math.nan
    weights: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    reason: str = ""
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ shared pieces
def _members(network: Network, members: Sequence[int] | None) -> tuple[int, ...]:
    if members is None:
        return tuple(range(network.N))
    out = tuple(sorted({int(k) for k in members}))
    if not out or out[0] < 0 or out[-1] >= network.N:
        raise InvalidOptionError(f"members must be positions 0..{network.N - 1}")
    return out


def _check_decay(decay: float) -> None:
    if not (isinstance(decay, int | float) and math.isfinite(decay) and decay >= 0):
        raise InvalidOptionError(f"decay == {decay!r}, must be a finite number >= 0")


def _has_loops(network: Network, members: tuple[int, ...]) -> bool:
    return any(bool(np.any(network.subsystems[k].Z)) for k in members)


def _couplings(network: Network, members: tuple[int, ...]
               ) -> tuple[dict[int, FloatArray], list[tuple[int, int, FloatArray]]]:
    """Self-couplings ``{i: M_ii}`` and the couplings ``(i, j, M_ij)``, ``i != j``, inside
    ``members`` (positions; zero blocks left out)."""
    inside = set(members)
    index = network.index
    selfc: dict[int, FloatArray] = {}
    cross: list[tuple[int, int, FloatArray]] = []
    for (to, frm), Mij in network.couplings.items():
        i, j = index[to], index[frm]
        if i not in inside or j not in inside or not np.any(Mij):
            continue
        if i == j:
            selfc[i] = Mij
        else:
            cross.append((i, j, Mij))
    return selfc, cross


def local_matrices(network: Network, members: tuple[int, ...], decay: float,
                   with_self: bool = True) -> list[FloatArray]:
    """``Ahat_i = A_i (+ L_i M_ii W_i) + decay I`` per member (see the module text); in
    discrete time ``(A_i (+ L_i M_ii W_i)) / (1 - decay)``.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> net = Network([Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])],
    ...               {("a", "a"): [[0.5]]})
    >>> local_matrices(net, (0,), 0.25)[0].tolist()
    [[-0.25]]
    """
    selfc, _ = _couplings(network, members) if with_self else ({}, [])
    out = []
    for k in members:
        s = network.subsystems[k]
        a = s.A + s.L @ selfc[k] @ s.W if k in selfc else s.A
        out.append(a / (1.0 - decay) if network.is_discrete else a + decay * np.eye(s.n))
    return out


def _is_discrete(s: Any) -> bool:
    """Whether a subsystem (or a :class:`_Scaled` unit) is discrete-time."""
    return bool(getattr(s, "dt", None))


@dataclass(frozen=True)
class _Scaled:
    """The parts of a discrete-time subsystem the compositional certificate reads, with
    ``L`` divided by ``1 - decay`` (``A`` is divided in :func:`local_matrices`): the
    network scaled so that ``rho < 1`` there is ``rho < 1 - decay`` here. Cheaper than
    building :class:`~retro_lmi.system.Subsystem` objects (10^5 of them)."""

    id: str
    L: FloatArray
    W: FloatArray
    dt: float

    @property
    def n(self) -> int:
        return int(self.L.shape[0])

    @property
    def p(self) -> int:
        return int(self.L.shape[1])

    @property
    def q(self) -> int:
        return int(self.W.shape[0])


def _by_order(mats: Sequence[FloatArray]) -> dict[int, IntArray]:
    groups: dict[int, list[int]] = {}
    for k, m in enumerate(mats):
        groups.setdefault(m.shape[0], []).append(k)
    return {n: np.asarray(v, dtype=np.int64) for n, v in groups.items()}


def _sym(x: FloatArray) -> FloatArray:
    return np.asarray((x + np.swapaxes(x, -1, -2)) / 2)


# ----------------------------------------------------------- aggregate certificate
def _candidates(A: FloatArray, discrete: bool = False) -> list[FloatArray]:
    """Candidate ``P`` stacks for a ``(b, n, n)`` stack: identity, modal, Lyapunov (in
    discrete time the Stein solution of ``A^T X A - X = -I``)."""
    b, n, _ = A.shape
    eye = np.broadcast_to(np.eye(n), (b, n, n)).copy()
    out = [eye]
    lam, V = np.linalg.eig(A)
    with np.errstate(all="ignore"):
        try:
            Vi = np.linalg.inv(V)
            modal = np.real(np.conj(np.swapaxes(Vi, -1, -2)) @ Vi)
            modal = _sym(modal)
            ok = np.all(np.isfinite(modal), axis=(1, 2))
            ev = np.linalg.eigvalsh(np.where(ok[:, None, None], modal, eye))
            ok &= ev[:, 0] > 1e-10 * np.maximum(ev[:, -1], 1e-300)
            modal[~ok] = eye[~ok]
            out.append(modal)
        except np.linalg.LinAlgError:
            pass
    if n <= 8:
        # A^T X + X A = -I (discrete: A^T X A - X = -I) as one linear system per block,
        # row-major vec: vec(B X C) = (B kron C^T) vec(X)
        At = np.swapaxes(A, -1, -2)
        if discrete:
            K = np.einsum("bij,bkl->bikjl", At, At).reshape(b, n * n, n * n) - \
                np.eye(n * n)
        else:
            K = np.einsum("ij,bkl->bikjl", np.eye(n), At).reshape(b, n * n, n * n) + \
                np.einsum("bij,kl->bikjl", At, np.eye(n)).reshape(b, n * n, n * n)
        try:
            X = np.linalg.solve(K, -np.broadcast_to(np.eye(n).reshape(-1), (b, n * n))[..., None])
            X = _sym(X.reshape(b, n, n))
            evx = np.linalg.eigvalsh(X)
            good = np.all(np.isfinite(X), axis=(1, 2)) & (evx[:, 0] > 0)
            X[~good] = eye[~good]
            out.append(X / np.maximum(evx[:, -1], 1e-300)[:, None, None])
        except np.linalg.LinAlgError:
            pass
    return out


def _chol_parts(P: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Upper factors ``R`` (``P = R^T R``) and their inverses, or None."""
    try:
        Lc = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return None
    R = np.swapaxes(Lc, -1, -2)
    return R, np.linalg.inv(R)


def _norm2(X: FloatArray) -> FloatArray:
    """Spectral norms of a ``(b, r, c)`` stack (zeros for empty matrices)."""
    if X.shape[-1] == 0 or X.shape[-2] == 0:
        return np.zeros(X.shape[0])
    return np.asarray(np.linalg.norm(X, 2, axis=(-2, -1)), dtype=float)


def _mu(A: FloatArray, R: FloatArray, Ri: FloatArray, discrete: bool = False
        ) -> FloatArray:
    """``lambda_max(sym(R A R^-1))``: the log-norm of ``A`` in the ``P`` norm; in discrete
    time ``||R A R^-1||_2``, the norm of ``A`` induced by the ``P`` norm."""
    if discrete:
        return _norm2(R @ A @ Ri)
    return np.asarray(np.linalg.eigvalsh(_sym(R @ A @ Ri))[:, -1], dtype=float)


def aggregate_certificate(network: Network, members: Sequence[int] | None = None, *,
                          decay: float = 0.0, iterations: int = 8
                          ) -> AggregateCertificate:
    """The aggregate (vector Lyapunov, M-matrix) certificate of every sub-network of
    ``members`` (default: the whole network); see the module text for the proof.

    Parameters
    ----------
    network : Network
    members : sequence of int, optional
        Positions (a strongly connected component, typically).
    decay : float
        The decay rate to prove (the user's margin, ``>= 0``; on a discrete-time
        network the contraction margin, ``rho < 1 - decay``).
    iterations : int
        Inverse iterations towards the Perron vector of ``-G`` (``I - G`` in discrete
        time; a larger ``beta``).

    Returns
    -------
    AggregateCertificate
        ``holds`` only after the numpy re-check of every local inequality and of
        ``(G d)_i + decay d_i < 0`` (discrete time ``(G d)_i < (1 - decay) d_i``) with the
        rounding of its evaluation.

    Examples
    --------
    >>> from retro_lmi.generators import random_tree_network
    >>> c = aggregate_certificate(random_tree_network(50, seed=0))
    >>> c.holds, c.beta > 0.1
    (True, True)
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    t0 = time.perf_counter()
    _check_decay(decay)
    mem = _members(network, members)
    discrete = network.is_discrete
    if _has_loops(network, mem):
        return AggregateCertificate(False, False, mem, decay, seconds=time.perf_counter() - t0,
                                    reason="algebraic loops (Z != 0)")
    if discrete and decay >= 1:
        return AggregateCertificate(False, True, mem, decay, seconds=time.perf_counter() - t0,
                                    reason=f"decay == {decay:g}: no matrix has rho < 1 - "
                                           "decay <= 0")
    subs = [network.subsystems[k] for k in mem]
    pos = {k: t for t, k in enumerate(mem)}
    selfc, cross = _couplings(network, mem)
    Ahat = local_matrices(network, mem, 0.0)
    m = len(mem)
    # coupling norms into and out of each member (for the local figure)
    rown = np.zeros(m)
    coln = np.zeros(m)
    for i, j, Mij in cross:
        nm = float(np.linalg.norm(Mij, 2))
        rown[pos[i]] += nm
        coln[pos[j]] += nm
    P: list[FloatArray] = [np.zeros((0, 0))] * m
    Rf: list[FloatArray] = [np.zeros((0, 0))] * m
    Rfi: list[FloatArray] = [np.zeros((0, 0))] * m
    mu = np.zeros(m)
    groups: dict[tuple[int, int, int], list[int]] = {}
    for t, sb in enumerate(subs):
        groups.setdefault((sb.n, sb.p, sb.q), []).append(t)
    for (n, p, q), tl in groups.items():
        idx = np.asarray(tl, dtype=np.int64)
        if n == 0:
            for t in idx:
                P[t] = Rf[t] = Rfi[t] = np.zeros((0, 0))
                mu[t] = 0.0 if discrete else -math.inf
            continue
        A = np.stack([Ahat[t] for t in idx])
        Ls = np.stack([subs[t].L for t in idx]).reshape(idx.size, n, p)
        Ws = np.stack([subs[t].W for t in idx]).reshape(idx.size, q, n)
        spread = np.sqrt(rown[idx] * coln[idx])
        best = np.full(idx.size, math.inf)
        pick = np.full(idx.size, -1)
        cands: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
        for cand in _candidates(A, discrete):
            parts = _chol_parts(cand)
            if parts is None:
                continue
            R, Ri = parts
            mu_c = _mu(A, R, Ri, discrete)
            lw = np.zeros(idx.size)
            if p and q:
                lw = _norm2(R @ Ls) * _norm2(Ws @ Ri)
            fig = mu_c + lw * spread
            better = fig < best
            best[better] = fig[better]
            pick[better] = len(cands)
            cands.append((cand, R, Ri, mu_c))
        if np.any(pick < 0):
            return AggregateCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason="no positive definite local block")
        for r, t in enumerate(idx):
            cand, R, Ri, mu_c = cands[pick[r]]
            P[t], Rf[t], Rfi[t], mu[t] = cand[r], R[r], Ri[r], mu_c[r]
    # rigorous-ish upper bounds: inflate, then re-check in numpy below
    scale = np.array([float(np.linalg.norm(a)) + 1.0 for a in Ahat])
    mu_b = mu + 1e-9 * (np.abs(mu) + scale)
    notes: list[str] = []
    # the local inequalities, re-checked in numpy (batched by order)
    for n, idx in _by_order(Ahat).items():
        if n == 0:
            continue
        A = np.stack([Ahat[t] for t in idx])
        Pt = np.stack([P[t] for t in idx])
        At = np.swapaxes(A, -1, -2)
        S = (At @ Pt @ A - (mu_b[idx] ** 2)[:, None, None] * Pt) if discrete else \
            At @ Pt + Pt @ A - 2 * mu_b[idx][:, None, None] * Pt
        top = np.linalg.eigvalsh(_sym(S))[:, -1]
        if np.any(top >= 0):
            bad = subs[int(idx[int(np.argmax(top))])].id
            return AggregateCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"local bound mu of {bad!r} failed its "
                                               "numpy re-check")
    # coupling gains in the local norms, batched by shapes, and their re-check
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for e, (i, j, _) in enumerate(cross):
        si, sj = subs[pos[i]], subs[pos[j]]
        by_shape.setdefault((si.n, si.p, sj.q, sj.n), []).append(e)
    gvals = np.zeros(len(cross))
    for (ni, pi, qj, nj), es in by_shape.items():
        ti = np.array([pos[cross[e][0]] for e in es])
        tj = np.array([pos[cross[e][1]] for e in es])
        if ni == 0 or nj == 0:
            continue
        Li = np.stack([subs[t].L for t in ti]).reshape(len(es), ni, pi)
        Wj = np.stack([subs[t].W for t in tj]).reshape(len(es), qj, nj)
        Ms = np.stack([cross[e][2] for e in es]).reshape(len(es), pi, qj)
        K = Li @ Ms @ Wj
        g = _norm2(np.stack([Rf[t] for t in ti]) @ K @ np.stack([Rfi[t] for t in tj]))
        g = g * (1 + 1e-9) + 1e-12 * (scale[ti] + scale[tj])
        Pi_, Pj_ = np.stack([P[t] for t in ti]), np.stack([P[t] for t in tj])
        S = (g * g)[:, None, None] * Pj_ - np.swapaxes(K, -1, -2) @ Pi_ @ K
        low = np.linalg.eigvalsh(_sym(S))[:, 0]
        if np.any(low < 0):
            e = es[int(np.argmin(low))]
            return AggregateCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"coupling bound {subs[pos[cross[e][0]]].id!r}"
                                               f" <- {subs[pos[cross[e][1]]].id!r} failed "
                                               "its numpy re-check")
        gvals[es] = g
    gam = [(pos[i], pos[j], float(gvals[e])) for e, (i, j, _) in enumerate(cross)]
    finite = np.isfinite(mu_b)
    mu_g = np.where(finite, mu_b, -1.0)   # a member without states contributes nothing
    rows = np.array([g[0] for g in gam], dtype=np.int64)
    cols = np.array([g[1] for g in gam], dtype=np.int64)
    vals = np.array([g[2] for g in gam], dtype=float)
    # the M-matrix T of the row test (T d)_i > decay d_i: -G in continuous time,
    # I - G in discrete time (G >= 0 there: mu_i is a norm)
    Tm = sp.csr_matrix((np.concatenate([(1.0 - mu_g) if discrete else -mu_g, -vals]),
                       (np.concatenate([np.arange(m), rows]),
                        np.concatenate([np.arange(m), cols]))), shape=(m, m))
    absT = abs(Tm)
    deg = np.diff(Tm.indptr).astype(float)
    with np.errstate(all="ignore"):
        try:
            # minimum degree on the pattern of T^T + T (symmetric for lossless or
            # two-way couplings): 5-6 times less fill and time than the default COLAMD
            # on random graphs of degree 3 (N = 10^4: 3.9 -> 0.7 s); d is re-checked
            # below whatever the ordering
            lu = spla.splu(Tm.tocsc(), permc_spec="MMD_AT_PLUS_A")
            d = lu.solve(np.ones(m))
        except RuntimeError as exc:
            return AggregateCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"the comparison matrix is singular ({exc})")

        def beta_of(v: FloatArray) -> float:
            if not (np.all(np.isfinite(v)) and np.all(v > 0)):
                return -math.inf
            td = Tm @ v
            err = EIG_BACKWARD_FACTOR * (deg + 2) * EPS * (absT @ v)
            return float(np.min((td - err) / v))

        best_d, best_b = d, beta_of(d)
        v = d
        for _ in range(max(int(iterations), 0)):
            if not best_b > -math.inf:
                break
            v = lu.solve(v / np.max(v))
            bv = beta_of(v)
            if bv > best_b:
                best_d, best_b = v, bv
    if not best_b > decay:
        mm = "I - G" if discrete else "-G"
        why = (f"{mm} is not a nonsingular M-matrix: the comparison system is not stable"
               if not best_b > 0 else f"it proves decay {best_b:.6g} < {decay:g}")
        return AggregateCertificate(False, True, mem, decay, mu=mu_b, d=best_d, beta=best_b,
                                    seconds=time.perf_counter() - t0,
                                    reason=f"aggregate certificate: {why}")
    d = best_d / np.max(best_d)
    return AggregateCertificate(True, True, mem, best_b, P, mu_b, gam, d, best_b,
                                time.perf_counter() - t0, "", notes)


# ------------------------------------------------- compositional dissipativity
_PASS, _GAIN = 0, 1
_GAIN_RATE = 0.1   # the gain shape's local rate, as a fraction of the unit's margin


Supply = tuple[FloatArray, float, float, float]


def _chunk_supplies(subs: Sequence[Any], Ahat: Sequence[FloatArray], kappa: FloatArray,
                    chunk: Sequence[int], shape: int) -> tuple[dict[int, Supply], int, int]:
    """The verified supplies of one shape for the positions ``chunk``: one batched
    solve, the misses again as a smaller batch, the few still missing one by one (the
    batched problem's stopping rule is global, so a miss is often its accuracy, not the
    subsystem's). Returns the supplies, the number solved alone and how many of those
    passed."""
    got = _solve_local(subs, Ahat, kappa, chunk, shape)
    miss = [k for k in chunk if k not in got
            and (shape == _GAIN or (subs[k].p == subs[k].q and subs[k].p))]
    if miss:
        got.update(_solve_local(subs, Ahat, kappa, miss, shape))
        miss = [k for k in miss if k not in got]
    alone = miss if len(miss) <= max(2, len(chunk) // 10) else []
    passed = 0
    for k in alone:
        one = _solve_local(subs, Ahat, kappa, [k], shape)
        got.update(one)
        passed += len(one)
    return got, len(alone), passed


def _supplies_task(_network: Network, subs: Sequence[Any], Ahat: Sequence[FloatArray],
                   kappa: FloatArray, shape: int) -> dict[int, Supply]:
    """:func:`_chunk_supplies` as a task of a :class:`retro_lmi.parallel.TaskPool`: the
    task carries its chunk's subsystems and local matrices (a few kB each), so the pool
    needs no copy of the network; the result is keyed by the index into the chunk."""
    got, _, _ = _chunk_supplies(subs, Ahat, kappa, range(len(subs)), shape)
    return got


def _local_supplies(subs: Sequence[Any], Ahat: Sequence[FloatArray], kappa: FloatArray,
                    deadline: float, notes: list[str], shapes: Sequence[int] = (0, 1),
                    out: list[list[Supply | None]] | None = None,
                    pool: Any = None) -> list[list[Supply | None]]:
    """Per subsystem, per shape (passivity, gain): ``(P, q, r, tau)`` of the supply
    ``Q = q I``, ``S = I`` (passivity) or ``0`` (gain), ``R = -r I``, with its verified
    local margin ``tau``, or None.

    Small SDPs, batched by chunks of :data:`~retro_lmi.numerics.COMPOSITIONAL_CHUNK`
    into one CLARABEL problem each (they are separable, so the joint optimum is every
    local optimum; :func:`_chunk_supplies`). With a ``pool``
    (:class:`retro_lmi.parallel.TaskPool`; its network is not used) the chunks run as
    its tasks, each verified where it ran and the results merged by position: the same
    answer as in this process."""
    if out is None:
        out = [[None, None] for _ in subs]
    todo = [k for k, s in enumerate(subs) if s.n > 0]
    chunks = [todo[i:i + COMPOSITIONAL_CHUNK] for i in range(0, len(todo),
                                                             COMPOSITIONAL_CHUNK)]
    alone = passed = 0
    left = {(c, shape) for c in range(len(chunks)) for shape in shapes}
    if pool is not None and getattr(pool, "slots", 1) > 1 and len(chunks) > 1:
        tokens: dict[int, tuple[int, int]] = {}
        try:
            for shape in shapes:
                for c, chunk in enumerate(chunks):
                    tok = pool.submit(_supplies_task, ([subs[k] for k in chunk],
                                                       [Ahat[k] for k in chunk],
                                                       kappa[chunk], shape))
                    tokens[tok] = (c, shape)
            while pool.pending:
                if time.perf_counter() > deadline:
                    notes.append("compositional certificate: the budget ended during "
                                 "the local SDPs")
                    for tok in list(tokens):
                        pool.cancel(tok)
                    return out
                for tok, got in pool.wait_any():
                    c, shape = tokens.pop(tok)
                    left.discard((c, shape))
                    for t, sup in got.items():
                        out[chunks[c][t]][shape] = sup
            return out
        except (OSError, TimeoutError) as exc:   # the cluster, not the mathematics
            for tok in list(tokens):
                try:
                    pool.cancel(tok)
                except Exception:  # noqa: BLE001 - a dead cluster cannot cancel
                    pass
            total = len(chunks) * len(shapes)
            notes.append(f"compositional certificate: the task pool failed "
                         f"({type(exc).__name__}: {exc}) after {total - len(left)} of "
                         f"{total} chunks; the other {len(left)} ran in this process")
    for c, chunk in enumerate(chunks):
        if time.perf_counter() > deadline:
            notes.append("compositional certificate: the budget ended during the local "
                         "SDPs")
            return out
        for shape in shapes:
            if (c, shape) not in left:
                continue
            got, a, ps = _chunk_supplies(subs, Ahat, kappa, chunk, shape)
            alone, passed = alone + a, passed + ps
            for k, sup in got.items():
                out[k][shape] = sup
    if alone:
        notes.append(f"compositional certificate: {alone} local SDP answer(s) of the "
                     f"batched solves failed the numpy re-check and were solved alone "
                     f"({passed} then passed)")
    return out


def _build_local(sdp: Any, n: int, p: int, q: int, shape: int, data: FloatArray,
                 discrete: bool = False) -> tuple[int, int, int, int]:
    """Add one subsystem's local SDP of one shape to ``sdp``; ``data`` holds
    ``vec(Ahat), vec(L), vec(W), vec(W^T W), scale, kappa, rate`` (row-major). Every
    coefficient is affine in ``data`` (what :func:`_solve_batched` relies on).

    The gain shape minimises ``g`` subject to ``tau >= rate * tr(P)``: a fixed local
    rate (``V' <= -rate V`` up to the factor ``n``) instead of a linear trade of ``g``
    against ``tau``, which is bang-bang (``tau`` at its cap with ``g`` many times the
    squared L2 gain, or ``tau`` at its floor, too small for the numpy re-check) and is
    not invariant to the scale of the storage.

    ``discrete``: the local inequality
    ``[Ah L]^T P [Ah L] - diag(P, 0) - F^T Pi F + tau diag(I, 0) <= 0`` is quadratic in
    the data; by the Schur complement (``P > 0``) it is the cone
    ``[[diag(P, 0) + F^T Pi F - tau diag(I, 0), [Ah L]^T P], [P [Ah L], P]] >= 0`` of
    size ``n + p + n``, affine in the data again: the ``(n + p)`` terms are those of
    continuous time, padded with ``n`` zero columns."""
    o = 0

    def take(r: int, c: int) -> FloatArray:
        nonlocal o
        out = np.asarray(data[o:o + r * c], dtype=float).reshape(r, c)
        o += r * c
        return out

    Ah, L, W, WW = take(n, n), take(n, p), take(q, n), take(n, n)
    sc, kappa, rate = float(data[o]), float(data[o + 1]), float(data[o + 2])
    d = n + p
    # passivity shape: a small weight on tr(P) keeps the storage bounded where the
    # constraints leave it free (P L = W^T fixes P on range(L) only; an unbounded P
    # blows up the scale of the numpy re-check, whose tolerance is relative to it)
    tP = sdp.add_block(n, trace_weight=1e-4 if shape == _PASS else 0.0)
    tQ = sdp.add_block(1, trace_weight=10.0 * (kappa + 1.0) if shape == _PASS else 1.0)
    tT = sdp.add_block(1, trace_weight=-1e-6 if shape == _GAIN else 0.0)
    eye_d = np.eye(d)
    terms: list[tuple[int, Any, Any]] = [] if discrete else \
        [(tP, eye_d[:n], -np.hstack([Ah, L]))]
    terms += [(tQ, eye_d[r:r + 1], 0.5 * eye_d[r:r + 1]) for r in range(n, d)]
    terms += [(tT, eye_d[r:r + 1], -0.5 * eye_d[r:r + 1]) for r in range(n)]
    const = np.zeros((d, d))
    if shape == _PASS:
        # maximise z <= min(rho, tau): the output-strictness the coupling test uses
        # and the state-strictness the stability proof uses, balanced (a linear
        # objective in rho and tau alone would drive one of them to zero)
        tR = sdp.add_block(1, trace_weight=-1e-3)
        tZ = sdp.add_block(1, trace_weight=-1.0)
        sdp.add_cone([(tR, np.eye(1), 0.5 * np.eye(1)), (tZ, np.eye(1), -0.5 * np.eye(1))])
        sdp.add_cone([(tT, np.eye(1), 0.5 * np.eye(1)), (tZ, np.eye(1), -0.5 * np.eye(1))])
        pad = np.hstack([WW, np.zeros((n, p))])
        terms += [(tR, eye_d[r:r + 1], -0.5 * pad[r:r + 1]) for r in range(n)]
        const[:n, n:] = W.T
        const[n:, :n] = W
        sdp.add_cone([(tR, np.eye(1), -0.5 * np.eye(1))], 1e4 * sc * np.eye(1))
    else:
        tR = -1
        const[:n, :n] = -WW
        # tau - rate tr(P) >= 0 (rate: a fixed fraction of the unit's stability margin)
        sdp.add_cone([(tT, np.eye(1), 0.5 * np.eye(1))]
                     + [(tP, np.eye(n)[:, r:r + 1],
                         -0.5 * rate * np.eye(n)[:, r:r + 1]) for r in range(n)])
    if discrete:
        big = np.eye(d + n)
        terms = [(t, np.hstack([Lm, np.zeros((Lm.shape[0], n))]),
                  np.hstack([Rm, np.zeros((Rm.shape[0], n))])) for t, Lm, Rm in terms]
        terms += [(tP, big[:n], 0.5 * big[:n]), (tP, big[d:], 0.5 * big[d:]),
                  (tP, big[d:], np.hstack([Ah, L, np.zeros((n, n))]))]
        const = np.block([[const, np.zeros((d, n))], [np.zeros((n, d + n))]])
    sdp.add_cone(terms, const)
    sdp.add_lower_bound(tP, 0.0)
    sdp.add_lower_bound(tQ, 1e-6 * sc)   # the v-v block strictly negative
    sdp.add_lower_bound(tT, 1e-7 * sc)
    sdp.add_cone([(tT, np.eye(1), -0.5 * np.eye(1))], sc * np.eye(1))
    return tP, tQ, tR, tT


def _local_data(s: Any, Ah: FloatArray, kappa: float) -> FloatArray:
    sc = float(np.linalg.norm(Ah)) + float(np.linalg.norm(s.L)) * float(
        np.linalg.norm(s.W)) + 1.0
    # the gain shape's local rate: a tenth of the unit's margin -abscissa(Ahat) (the
    # squared L2 gain of the unit shifted by about rate / 2 is what it then costs)
    if not Ah.size:
        margin = 0.0
    elif _is_discrete(s):   # the fraction of V a step removes: about 1 - rho^2
        margin = 1.0 - float(np.max(np.abs(np.linalg.eigvals(Ah)))) ** 2
    else:
        margin = -float(np.max(np.linalg.eigvals(Ah).real))
    rate = _GAIN_RATE * max(margin, 0.0)
    return np.concatenate([Ah.ravel(), s.L.ravel(), s.W.ravel(), (s.W.T @ s.W).ravel(),
                           [sc, kappa, rate]])


def _solve_batched(n: int, p: int, q: int, shape: int, data: FloatArray,
                   discrete: bool = False) -> list[list[FloatArray]] | None:
    """The local SDPs of ``B`` subsystems of equal sizes and one shape in one CLARABEL
    solve, assembled without a python loop over the subsystems: the problem's data are
    affine in ``data`` (``B x k``), so one template built at ``0`` and at each unit
    vector gives every coefficient. Returns the block variables per subsystem, or None
    when the solve fails."""
    import clarabel
    import scipy.sparse as sp

    from ..sdp import SparseSDP

    B, k = data.shape

    def form(theta: FloatArray) -> tuple[Any, FloatArray, FloatArray, list[int], Any]:
        sdp = SparseSDP()
        _build_local(sdp, n, p, q, shape, theta, discrete)
        A, b, qv, dims = sdp.standard_form()
        return A.tocoo(), b, qv, dims, sdp

    A0, b0, q0, dims, tmpl = form(np.zeros(k))
    units = [form(np.eye(k)[e]) for e in range(k)]
    m_rows, nv = A0.shape
    keys = [A0.row.astype(np.int64) * nv + A0.col] + \
        [u[0].row.astype(np.int64) * nv + u[0].col for u in units]
    union = np.unique(np.concatenate(keys))

    def on_union(A: Any) -> FloatArray:
        out = np.zeros(union.size)
        out[np.searchsorted(union, A.row.astype(np.int64) * nv + A.col)] = A.data
        return out

    V0 = on_union(A0)
    Ve = np.stack([on_union(u[0]) - V0 for u in units])
    be = np.stack([u[1] - b0 for u in units])
    qe = np.stack([u[2] - q0 for u in units])
    vals = V0[None, :] + data @ Ve
    bb = (b0[None, :] + data @ be).ravel()
    qq = (q0[None, :] + data @ qe).ravel()
    r0, c0 = union // nv, union % nv
    rows = (r0[None, :] + m_rows * np.arange(B)[:, None]).ravel()
    cols = (c0[None, :] + nv * np.arange(B)[:, None]).ravel()
    A = sp.csc_matrix((vals.ravel(), (rows, cols)), shape=(B * m_rows, B * nv))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.chordal_decomposition_enable = False
    cones = [clarabel.PSDTriangleConeT(d) for d in dims] * B
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((B * nv, B * nv)), qq, A, bb, cones,
                                     settings).solve()
    except BaseException as exc:  # noqa: BLE001 - clarabel panics are BaseException
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        return None
    if "Solved" not in str(sol.status):
        return None
    x = np.asarray(sol.x, dtype=float).reshape(B, nv)
    stacks = tmpl.blocks_of(x)
    return [[st[b] for st in stacks] for b in range(B)]


def _solve_local(subs: Sequence[Any], Ahat: Sequence[FloatArray], kappa: FloatArray,
                 chunk: Sequence[int], shape: int) -> dict[int, Supply]:
    """The local SDPs of one shape for the subsystems ``chunk`` (batched by sizes); only
    the answers that pass the numpy re-check are returned."""
    groups: dict[tuple[int, int, int], list[int]] = {}
    for k in chunk:
        s = subs[k]
        if shape == _PASS and (s.p != s.q or s.p == 0):
            continue
        groups.setdefault((s.n, s.p, s.q), []).append(k)
    got: dict[int, Supply] = {}
    for (n, p, q), ks in groups.items():
        data = np.stack([_local_data(subs[k], Ahat[k], float(kappa[k])) for k in ks])
        blocks = _solve_batched(n, p, q, shape, data, _is_discrete(subs[ks[0]]))
        if blocks is None:
            continue
        cand = []
        for k, bl in zip(ks, blocks, strict=True):
            qv = max(float(bl[1][0, 0]), 0.0)
            rv = float(bl[3][0, 0]) if shape == _PASS else 1.0
            tv = 0.5 * float(bl[2][0, 0])   # half the solver's margin, then verified
            cand.append((k, _sym(bl[0]), qv, rv, tv,
                         *_supply_matrices(subs[k], shape, qv, rv)))
        ok = local_holds_many([subs[c[0]] for c in cand], [Ahat[c[0]] for c in cand],
                              [c[1] for c in cand], [c[5] for c in cand],
                              [c[6] for c in cand], [c[7] for c in cand],
                              [c[4] for c in cand])
        for c, good in zip(cand, ok, strict=True):
            if good:
                got[c[0]] = (c[1], c[2], c[3], c[4])   # verified; else not used
    return got


def _supply_matrices(s: Any, shape: int, qv: float, rv: float
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
    Q = qv * np.eye(s.p)
    S = np.eye(s.p, s.q) if shape == _PASS else np.zeros((s.p, s.q))
    R = -rv * np.eye(s.q)
    return Q, S, R


def local_matrix(s: Any, Ahat: FloatArray, P: FloatArray, Q: FloatArray, S: FloatArray,
                 R: FloatArray) -> FloatArray:
    """``N = [[A^T P + P A, P L], [L^T P, 0]] - F^T Pi F`` (``Z = 0``): the local
    inequality of the compositional certificate is ``N + tau diag(I_n, 0) <= 0``; in
    discrete time the first term is ``[A L]^T P [A L] - diag(P, 0)``."""
    n, p = s.n, s.p
    AL = np.hstack([Ahat, s.L])
    E = np.eye(n, n + p)
    top = AL.T @ P @ AL - E.T @ P @ E if _is_discrete(s) else E.T @ P @ AL + AL.T @ P @ E
    F = np.block([[np.zeros((p, n)), np.eye(p)], [s.W, np.zeros((s.q, p))]])
    Pi = np.block([[Q, S], [S.T, R]])
    return _sym(top - F.T @ Pi @ F)


def local_holds(s: Any, Ahat: FloatArray, P: FloatArray, Q: FloatArray, S: FloatArray,
                R: FloatArray, tau: float) -> bool:
    """The numpy re-check of ``N + tau diag(I_n, 0) < 0`` and ``P > 0``, with the margin
    :func:`~retro_lmi.numerics.lmi_tolerance` of the data's scale (``tau > 0``)."""
    if not tau > 0 or s.n == 0:
        return s.n == 0
    N = local_matrix(s, Ahat, P, Q, S, R)
    N[np.arange(s.n), np.arange(s.n)] += tau
    sc = float(np.linalg.norm(N)) + float(np.linalg.norm(P)) * (
        float(np.linalg.norm(Ahat)) + 1.0) + 1.0
    return bool(float(np.linalg.eigvalsh(N)[-1]) < -lmi_tolerance(sc)
                and float(np.linalg.eigvalsh(P)[0]) > lmi_tolerance(float(np.linalg.norm(P))))


def local_holds_many(subs: Sequence[Any], Ahat: Sequence[FloatArray],
                     P: Sequence[FloatArray], Q: Sequence[FloatArray],
                     S: Sequence[FloatArray], R: Sequence[FloatArray],
                     tau: Sequence[float] | FloatArray) -> NDArray[np.bool_]:
    """:func:`local_holds` for every subsystem of ``subs`` (batched by shapes: the same
    matrices and the same tolerance, one stacked ``eigvalsh`` per shape).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> args = ([s], [s.A], [np.eye(1)], [np.zeros((1, 1))], [np.eye(1)], [0.5 * np.eye(1)])
    >>> bool(local_holds_many(*args, [0.1])[0]) == local_holds(s, *[a[0] for a in args[1:]], 0.1)
    True
    """
    from ..numerics import LMI_RTOL

    out = np.zeros(len(subs), dtype=bool)
    groups: dict[tuple[int, int, int], list[int]] = {}
    for t, sb in enumerate(subs):
        if sb.n == 0:
            out[t] = True
        elif tau[t] > 0:
            groups.setdefault((sb.n, sb.p, sb.q), []).append(t)
    for (n, p, q), tl in groups.items():
        b = len(tl)
        A = np.stack([Ahat[t] for t in tl])
        Pt = _sym(np.stack([P[t] for t in tl]))
        L = np.stack([subs[t].L for t in tl]).reshape(b, n, p)
        W = np.stack([subs[t].W for t in tl]).reshape(b, q, n)
        Qt = np.stack([Q[t] for t in tl]).reshape(b, p, p)
        St = np.stack([S[t] for t in tl]).reshape(b, p, q)
        Rt = np.stack([R[t] for t in tl]).reshape(b, q, q)
        AL = np.concatenate([A, L], axis=-1)
        top = np.zeros((b, n + p, n + p))
        if _is_discrete(subs[tl[0]]):
            top = np.swapaxes(AL, -1, -2) @ Pt @ AL
            top[:, :n, :n] -= Pt
        else:
            top[:, :n, :] = Pt @ AL
            top = top + np.swapaxes(top, -1, -2)
        F = np.zeros((b, p + q, n + p))
        F[:, :p, n:] = np.eye(p)
        F[:, p:, :n] = W
        Pi = np.zeros((b, p + q, p + q))
        Pi[:, :p, :p], Pi[:, :p, p:], Pi[:, p:, :p], Pi[:, p:, p:] = \
            Qt, St, np.swapaxes(St, -1, -2), Rt
        N = _sym(top - np.swapaxes(F, -1, -2) @ Pi @ F)
        N[:, np.arange(n), np.arange(n)] += np.asarray([tau[t] for t in tl])[:, None]
        fro = np.linalg.norm(N, axis=(-2, -1))
        pn = np.linalg.norm(Pt, axis=(-2, -1))
        sc = fro + pn * (np.linalg.norm(A, axis=(-2, -1)) + 1.0) + 1.0
        tol = LMI_RTOL * np.maximum(sc, 1.0)
        ptol = LMI_RTOL * np.maximum(pn, 1.0)
        ok = (np.linalg.eigvalsh(N)[:, -1] < -tol) & (np.linalg.eigvalsh(Pt)[:, 0] > ptol)
        out[tl] = ok
    return out


def coupling_form(network: Network, members: tuple[int, ...], Q: Sequence[FloatArray],
                  S: Sequence[FloatArray], R: Sequence[FloatArray]) -> Any:
    """``H = M^T Q M + M^T S + S^T M + R`` over the members' channels (sparse CSR).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[-2.0]]})
    >>> one = [np.eye(1), np.eye(1)]
    >>> coupling_form(net, (0, 1), [0 * x for x in one], one, [-x for x in one]).toarray()
    array([[-1.,  0.],
           [ 0., -1.]])
    """
    import scipy.sparse as sp

    pv = network.signal_indices(members, "p")
    qw = network.signal_indices(members, "q")
    Mf = network.sparse["M"][pv][:, qw]
    Qb = sp.block_diag(Q, format="csr") if pv.size else sp.csr_matrix((0, 0))
    Sb = sp.block_diag(S, format="csr") if pv.size else sp.csr_matrix((0, qw.size))
    Rb = sp.block_diag(R, format="csr")
    H = Mf.T @ Qb @ Mf + Mf.T @ Sb + Sb.T @ Mf + Rb
    return sp.csr_matrix(H)


def dominance_slack(H: Any) -> tuple[FloatArray, FloatArray]:
    """Row slacks ``-h_rr - sum_{s != r} |h_rs|`` of a sparse symmetric ``H`` and a bound
    on the rounding made in computing them."""
    import scipy.sparse as sp

    H = sp.csr_matrix(H)
    diag = H.diagonal()
    absH = abs(H)
    off = np.asarray(absH.sum(axis=1)).ravel() - np.abs(diag)
    deg = np.diff(H.indptr).astype(float)
    err = EIG_BACKWARD_FACTOR * (deg + 2) * EPS * np.asarray(absH.sum(axis=1)).ravel()
    return -diag - off, err


def _lp_weights(subs: Sequence[Any], sup: Sequence[Sequence[Any]], Mf: Any,
                poff: IntArray, qoff: IntArray, deadline: float) -> FloatArray | str:
    """Nonnegative weights of the local supplies that make ``H`` weakly diagonally
    dominant with the largest slack (a sparse LP in HiGHS), or the reason there are none.
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog

    m = len(subs)
    # H(lambda) = sum_t sum_shape lambda_{t,shape} H_{t,shape}: assemble the coefficient
    # of every variable in every entry of H (upper triangle), then the LP
    nvar = 2 * m
    entries: dict[tuple[int, int], dict[int, float]] = {}

    def add(r: int, c: int, var: int, val: float) -> None:
        if val == 0.0:
            return
        key = (r, c) if r <= c else (c, r)
        e = entries.setdefault(key, {})
        e[var] = e.get(var, 0.0) + val

    Mc = Mf.tocsr()
    for t in range(m):
        for shape in (_PASS, _GAIN):
            got = sup[t][shape]
            if got is None:
                continue
            _, qv, rv, _ = got
            var = 2 * t + shape
            # Q-part: qv * sum over the member's v-rows k of M_k^T M_k
            for k in range(poff[t], poff[t + 1]):
                lo, hi = Mc.indptr[k], Mc.indptr[k + 1]
                cols, vals = Mc.indices[lo:hi], Mc.data[lo:hi]
                for a in range(cols.size):
                    for b in range(a, cols.size):
                        add(int(cols[a]), int(cols[b]), var, qv * vals[a] * vals[b])
            # S-part (passivity shape, S = I): M^T S + S^T M over the member's rows
            if shape == _PASS:
                for r_, k in enumerate(range(poff[t], poff[t + 1])):
                    lo, hi = Mc.indptr[k], Mc.indptr[k + 1]
                    wr = int(qoff[t] + r_)   # S = I couples v-row k with w-channel wr
                    for c_, v in zip(Mc.indices[lo:hi], Mc.data[lo:hi], strict=True):
                        c_ = int(c_)
                        add(wr, c_, var, float(v) * (2.0 if wr == c_ else 1.0))
            # R-part
            for r_ in range(int(qoff[t]), int(qoff[t + 1])):
                add(r_, r_, var, -rv)
    qtot = int(qoff[-1])
    diag_keys = [(r, r) for r in range(qtot)]
    off_keys = [k for k in entries if k[0] != k[1]]
    ne = len(off_keys)
    # variables: lambda (nvar), t_e (ne), s (1); minimise -s + 1e-6 sum lambda
    nx = nvar + ne + 1
    rows_i: list[int] = []
    cols_i: list[int] = []
    vals_i: list[float] = []
    b_ub: list[float] = []
    r_ = 0
    # |h_e(lambda)| <= t_e
    for e, key in enumerate(off_keys):
        for sign in (1.0, -1.0):
            for var, v in entries[key].items():
                rows_i.append(r_)
                cols_i.append(var)
                vals_i.append(sign * v)
            rows_i.append(r_)
            cols_i.append(nvar + e)
            vals_i.append(-1.0)
            b_ub.append(0.0)
            r_ += 1
    # row r: h_rr + sum_e t_e + s <= 0
    touching: dict[int, list[int]] = {}
    for e, (a, b) in enumerate(off_keys):
        touching.setdefault(a, []).append(e)
        touching.setdefault(b, []).append(e)
    for rr in range(qtot):
        for var, v in entries.get((rr, rr), {}).items():
            rows_i.append(r_)
            cols_i.append(var)
            vals_i.append(v)
        for e in touching.get(rr, []):
            rows_i.append(r_)
            cols_i.append(nvar + e)
            vals_i.append(1.0)
        rows_i.append(r_)
        cols_i.append(nx - 1)
        vals_i.append(1.0)
        b_ub.append(0.0)
        r_ += 1
    # lambda_pass + lambda_gain >= 1 for every member with a state
    for t in range(m):
        if subs[t].n == 0:
            continue
        avail = [2 * t + sh for sh in (_PASS, _GAIN) if sup[t][sh] is not None]
        if not avail:
            return f"no local supply rate for {subs[t].id!r}"
        for var in avail:
            rows_i.append(r_)
            cols_i.append(var)
            vals_i.append(-1.0)
        b_ub.append(-1.0)
        r_ += 1
    del diag_keys
    A_ub = sp.csr_matrix((vals_i, (rows_i, cols_i)), shape=(r_, nx))
    cost = np.zeros(nx)
    cost[:nvar] = 1e-6
    cost[-1] = -1.0
    bounds: list[tuple[float | None, float | None]] = [
        (0.0, 1e6 if sup[v // 2][v % 2] is not None else 0.0) for v in range(nvar)]
    bounds += [(0.0, None)] * ne + [(None, 1.0)]
    left = deadline - time.perf_counter()
    if left <= 0:
        return "the budget ended before the linear program"
    opts: dict[str, Any] = {"presolve": True}
    if math.isfinite(left):
        opts["time_limit"] = float(left)
    lp = linprog(cost, A_ub=A_ub, b_ub=np.asarray(b_ub), bounds=bounds, method="highs",
                 options=opts)
    if lp.status != 0 or lp.x is None or not lp.x[-1] > 0:
        return str(lp.message) if lp.status != 0 else \
            "no weights make H diagonally dominant"
    return np.asarray(np.maximum(lp.x[:nvar], 0.0), dtype=float)


def _combine(subs: Sequence[Any], sup: Sequence[Sequence[Any]], lam: FloatArray
             ) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray],
                        list[FloatArray], dict[str, int]]:
    """``P_i``, ``Q_i``, ``S_i``, ``R_i`` of the weighted sums of the local supplies."""
    Pl, Ql, Sl, Rl = [], [], [], []
    used = {"passivity": 0, "gain": 0}
    for t, s in enumerate(subs):
        P = np.zeros((s.n, s.n))
        Q = np.zeros((s.p, s.p))
        S = np.zeros((s.p, s.q))
        R = np.zeros((s.q, s.q))
        for shape, name in ((_PASS, "passivity"), (_GAIN, "gain")):
            got = sup[t][shape]
            w = float(lam[2 * t + shape])
            if got is None or w <= 0:
                continue
            used[name] += 1
            Ps, qv, rv, _ = got
            Qs, Ss, Rs = _supply_matrices(s, shape, qv, rv)
            P = P + w * Ps
            Q = Q + w * Qs
            S = S + w * Ss
            R = R + w * Rs
        Pl.append(_sym(P))
        Ql.append(_sym(Q))
        Sl.append(S)
        Rl.append(_sym(R))
    return Pl, Ql, Sl, Rl, used


def _units(network: Network, mem: tuple[int, ...], decay: float) -> list[Any]:
    """The members as the local problems read them: the subsystems, or in discrete time
    :class:`_Scaled` units with ``L_i / (1 - decay)``."""
    if not network.is_discrete:
        return [network.subsystems[k] for k in mem]
    f = 1.0 / (1.0 - decay)
    dt = float(network.dt or 0.0)
    return [_Scaled(s.id, s.L * f, s.W, dt) for s in (network.subsystems[k] for k in mem)]


def _weights_ok(network: Network, mem: tuple[int, ...], subs: Sequence[Any],
                sup: Sequence[Sequence[Any]], lam: FloatArray) -> bool:
    """Whether these weights make ``H`` weakly diagonally dominant (float test; the
    certificate is re-checked in full afterwards)."""
    _, Ql, Sl, Rl, _ = _combine(subs, sup, lam)
    slack, err = dominance_slack(coupling_form(network, mem, Ql, Sl, Rl))
    return bool(np.all(slack - err > 0))


def compositional_certificate(network: Network, members: Sequence[int] | None = None, *,
                              decay: float = 0.0, budget: float | None = None,
                              pool: Any = None) -> CompositionalCertificate:
    """The compositional dissipativity certificate of every sub-network of ``members``
    (default: the whole network); see the module text for the proof.

    Parameters
    ----------
    network : Network
    members : sequence of int, optional
    decay : float
        The decay rate to prove (``>= 0``).
    budget : float, optional
        Seconds for the local SDPs and the linear program.
    pool : retro_lmi.parallel.TaskPool, optional
        Run the chunks of local SDPs as tasks of this pool (a process pool or a Dask
        cluster, :func:`retro_lmi.parallel.open_pool`; the tasks carry their data, the
        pool's network is not used); the answer is the one of this process.

    Returns
    -------
    CompositionalCertificate
        ``holds`` only after the numpy re-check of every local inequality (margin
        ``tau_i`` above the tolerance of the data's scale) and of the weak diagonal
        dominance of ``H`` with the rounding of its evaluation.

    Examples
    --------
    >>> from retro_lmi.generators import passive_network
    >>> c = compositional_certificate(passive_network(20, seed=0))
    >>> c.holds, c.weights["passivity"] > 0
    (True, True)
    """
    import scipy.sparse as sp

    t0 = time.perf_counter()
    _check_decay(decay)
    deadline = math.inf if budget is None else t0 + budget
    mem = _members(network, members)
    discrete = network.is_discrete
    if _has_loops(network, mem):
        return CompositionalCertificate(False, False, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason="algebraic loops (Z != 0)")
    if discrete and decay >= 1:
        return CompositionalCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"decay == {decay:g}: no matrix has rho < 1 "
                                               "- decay <= 0")
    subs = _units(network, mem, decay)
    m = len(mem)
    notes: list[str] = []
    Ahat = local_matrices(network, mem, decay, with_self=False)
    pv = network.signal_indices(mem, "p")
    qw = network.signal_indices(mem, "q")
    Mf = sp.csr_matrix(network.sparse["M"][pv][:, qw])
    # weight of the Q-multiplier in each member's objective: the squared coupling norm
    # its v-channels spread over the rows of H
    poff = np.concatenate([[0], np.cumsum([s.p for s in subs])]).astype(np.int64)
    qoff = np.concatenate([[0], np.cumsum([s.q for s in subs])]).astype(np.int64)
    rowsq = np.asarray(abs(Mf).sum(axis=1)).ravel() ** 2 if Mf.shape[1] else np.zeros(pv.size)
    kappa = np.array([float(rowsq[poff[t]:poff[t + 1]].sum()) for t in range(m)])
    lam: FloatArray | None = None
    # cheap weightings first (every passivity-type supply, every gain-type one, both):
    # the lossless and the small-gain networks need no linear program, and the
    # gain-type SDPs are solved only when the passivity-type ones do not decide
    sup = _local_supplies(subs, Ahat, kappa, deadline, notes, (_PASS,), pool=pool)
    for pick in ((_PASS,), (_GAIN,), (_PASS, _GAIN)):
        if pick == (_GAIN,):
            sup = _local_supplies(subs, Ahat, kappa, deadline, notes, (_GAIN,), sup,
                                  pool=pool)
        trial = np.zeros(2 * m)
        for t in range(m):
            shapes = [sh for sh in pick if sup[t][sh] is not None] or \
                [sh for sh in (_PASS, _GAIN) if sup[t][sh] is not None]
            for sh in shapes:
                trial[2 * t + sh] = 1.0
        if _weights_ok(network, mem, subs, sup, trial):
            lam = trial
            break
    if lam is None:
        got = _lp_weights(subs, sup, Mf, poff, qoff, deadline)
        if isinstance(got, str):
            return CompositionalCertificate(False, True, mem, decay,
                                            seconds=time.perf_counter() - t0,
                                            reason=f"compositional certificate: {got}",
                                            notes=notes)
        lam = got
        notes.append("compositional certificate: the supply weights came from the linear "
                     "program")
    Pl, Ql, Sl, Rl, used = _combine(subs, sup, lam)
    # the weighted local margins (the local inequalities are linear in P, Pi, tau),
    # re-checked in numpy for the sums
    tau = np.zeros(m)
    for t in range(m):
        for sh in (_PASS, _GAIN):
            one = sup[t][sh]
            if one is not None:
                tau[t] += float(lam[2 * t + sh]) * one[3]
    held = local_holds_many(subs, Ahat, Pl, Ql, Sl, Rl, tau)
    if not np.all(held):
        s = subs[int(np.argmin(held))]
        return CompositionalCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"the local inequality of {s.id!r} failed "
                                               "its numpy re-check", notes=notes)
    H = coupling_form(network, mem, Ql, Sl, Rl)
    slack, err = dominance_slack(H)
    ok = slack - err >= COMPOSITIONAL_SLACK_RTOL * np.abs(H.diagonal())
    if not np.all(ok):
        bad = int(np.argmin(slack - err))
        return CompositionalCertificate(False, True, mem, decay,
                                        seconds=time.perf_counter() - t0,
                                        reason=f"compositional certificate: H is not "
                                               f"diagonally dominant in row {bad} "
                                               f"(slack {slack[bad]:.3g}) in the numpy "
                                               "re-check", notes=notes)
    # the extra decay the strict local margins give: V' <= -sum tau_i |x_i|^2 <= -c V,
    # c = min tau_i / lambda_max(P_i), so |x| decays like e^(-c t / 2). Stated as a decay
    # a' = decay + c / 4 with the local margins tau_i - 2 (a' - decay) lambda_max(P_i)
    # (the shift adds 2 (a' - decay) P_i to the x-block), re-checked
    pmax = np.zeros(m)
    for n, idx in _by_order(Pl).items():
        if n:
            pmax[idx] = np.linalg.eigvalsh(np.stack([Pl[t] for t in idx]))[:, -1]
    has = pmax > 0
    c = float(np.min(tau[has] / pmax[has])) if np.any(has) else 0.0
    proved, tau2 = decay, tau
    if c > 0 and discrete:
        # V[k+1] <= (1 - c) V[k]: |x| contracts by sqrt(1 - c) per step, so no margin
        # above a_max = 1 - (1 - decay) sqrt(1 - c) follows from these blocks. Dividing
        # by 1 - a2 instead of 1 - decay multiplies [Ahat L] by f > 1 (it changes the
        # whole local matrix, not only its x-block): the margins a2 between decay and
        # a_max are tried from the largest down, each re-checked with tau / 2
        a_max = 1.0 - (1.0 - decay) * math.sqrt(max(1.0 - c, 0.0))
        t2 = np.where(has, 0.5 * tau, 0.0)
        for k in range(1, 11):
            a2 = decay + (a_max - decay) * 2.0 ** -k
            if a2 > decay and np.all(local_holds_many(
                    _units(network, mem, a2),
                    local_matrices(network, mem, a2, with_self=False), Pl, Ql, Sl, Rl, t2)):
                proved, tau2 = a2, t2
                break
    elif c > 0:
        a2 = decay + 0.25 * c
        t2 = np.where(has, tau - 2 * (a2 - decay) * pmax, 0.0)
        A2 = local_matrices(network, mem, a2, with_self=False)
        if np.all(local_holds_many(subs, A2, Pl, Ql, Sl, Rl, t2)):
            proved, tau2 = a2, t2
    return CompositionalCertificate(True, True, mem, proved, Pl, Ql, Sl, Rl, tau2,
                                    float(np.min(slack)) if slack.size else math.inf, used,
                                    time.perf_counter() - t0, "", notes)
