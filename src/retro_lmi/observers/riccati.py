"""Local gains from the dual LQR (Riccati) problem, the paper's choice.

``A X + X A^T - X C^T R^{-1} C X + Q = 0`` (``scipy.linalg.solve_continuous_are`` on
``(A^T, C^T)``, or one batched Hamiltonian eigen-decomposition for a stack of equally
shaped pairs) gives ``H = -X C^T R^{-1}``; ``A + H C`` is proved Hurwitz by
:func:`retro_lmi.numerics.abscissa_bounds` before a gain is returned.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from ..exceptions import DimensionError, InvalidOptionError, VerificationError
from ..numerics import PSD_RTOL, RICCATI_RTOL, STABLE, singular_rtol
from .detectability import check_detectable
from .gain import FloatArray, LocalGain, _as_pair, _finish, _require_hurwitz, hurwitz_codes

__all__ = ["dare_gain", "riccati_gain", "riccati_gains_batch"]


def _weight(w: ArrayLike | float | None, size: int, name: str, who: str) -> FloatArray:
    """An LQR weight: None -> I, a scalar s -> s I, else a ``size x size`` matrix."""
    if w is None:
        return np.eye(size)
    if np.ndim(w) == 0:
        return float(w) * np.eye(size)  # type: ignore[arg-type]
    m = np.asarray(w, dtype=float)
    if m.shape != (size, size):
        raise DimensionError(f"{who}: LQR weight {name}: expected shape {(size, size)}, "
                             f"found {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InvalidOptionError(f"{who}: LQR weight {name} must be finite")
    return (m + m.T) / 2


def _check_weights(q: FloatArray, r: FloatArray, who: str) -> None:
    """``Q`` positive semidefinite and ``R`` positive definite (relative to their norms)."""
    qmin = float(np.linalg.eigvalsh(q)[0])
    rmin = float(np.linalg.eigvalsh(r)[0])
    if qmin < -PSD_RTOL * max(1.0, float(np.linalg.norm(q, 2))) or not rmin > 0:
        raise InvalidOptionError(f"{who}: Q must be positive semidefinite and R positive "
                                 f"definite (smallest eigenvalues {qmin:.3g}, {rmin:.3g})")


def riccati_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    Q: ArrayLike | float | None = None,
    R: ArrayLike | float | None = None,
    subsystem: str = "",
) -> LocalGain:
    """Observer gain from the dual LQR (Riccati) problem.

    Solves ``A X + X A^T - X C^T R^{-1} C X + Q = 0`` and returns
    ``H = -X C^T R^{-1}``, so that ``A + H C`` is Hurwitz.

    Parameters
    ----------
    A, C : array_like
        ``n x n`` and ``l x n``.
    Q : array_like or float, optional
        ``n x n`` positive semidefinite weight (a scalar means ``Q I``); default ``I``.
    R : array_like or float, optional
        ``l x l`` positive definite weight (a scalar means ``R I``); default ``I``.
    subsystem : str
        Named in errors.

    Returns
    -------
    LocalGain

    Raises
    ------
    NotDetectableError
        ``(A, C)`` is not detectable.
    VerificationError
        The Riccati solution does not stabilise ``A + H C`` (e.g. ``Q`` too small to
        see an unstable mode).

    Examples
    --------
    >>> g = riccati_gain([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0]])
    >>> bool(g.abscissa < 0)
    True
    """
    t0 = time.perf_counter()
    a, c = _as_pair(A, C, subsystem)
    n, l_ = a.shape[0], c.shape[0]
    who = f"subsystem {subsystem!r}" if subsystem else "local design"
    check_detectable(a, c, subsystem=subsystem)
    if l_ == 0:
        return _finish(a, c, np.zeros((n, 0)), "riccati", subsystem, t0)
    q = _weight(Q, n, "Q", who)
    r = _weight(R, l_, "R", who)
    _check_weights(q, r, who)
    try:
        X = sla.solve_continuous_are(a.T, c.T, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise VerificationError(f"{who}: the observer Riccati equation has no stabilising "
                                f"solution ({exc})") from None
    H = -X @ c.T @ np.linalg.inv(r)
    out = _finish(a, c, H, "riccati", subsystem, t0, P=X, solver="scipy.solve_continuous_are")
    _require_hurwitz(a + H @ c, who, "the Riccati gain")
    return out


def dare_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    Q: ArrayLike | float | None = None,
    R: ArrayLike | float | None = None,
    subsystem: str = "",
) -> LocalGain:
    """Discrete-time observer gain from the discrete Riccati equation (DARE).

    ``X = A X A^T - A X C^T (C X C^T + R)^{-1} C X A^T + Q``
    (``scipy.linalg.solve_discrete_are`` on ``(A^T, C^T)``), and the predictor gain
    ``L = A X C^T (C X C^T + R)^{-1}`` of ``x_hat[k+1] = A x_hat[k] + L (y[k] - y_hat[k])``,
    the gain of ``control.dlqe(A, I, C, Q, R)``. In this package's sign convention
    ``H = -L``, so that ``A + H C = A - L C`` has spectral radius ``< 1`` (proved by
    :func:`~retro_lmi.numerics.radius_bounds` before the gain is returned).

    Parameters
    ----------
    A, C : array_like
        ``n x n`` and ``l x n`` (the discrete-time matrices).
    Q, R : array_like or float, optional
        Weights (process and measurement noise covariances): as for
        :func:`riccati_gain`; default identities.
    subsystem : str
        Named in errors.

    Returns
    -------
    LocalGain
        ``abscissa`` is ``rho(A + H C) - 1``; ``P`` the DARE solution ``X``.

    Raises
    ------
    NotDetectableError
        A mode with ``|lambda| >= 1`` not seen by ``C``.
    VerificationError
        The DARE has no stabilising solution, or its gain does not stabilise.

    Examples
    --------
    >>> g = dare_gain([[1.0, 0.1], [0.0, 1.0]], [[1.0, 0.0]])
    >>> bool(g.abscissa < 0), g.method
    (True, 'riccati')
    """
    t0 = time.perf_counter()
    a, c = _as_pair(A, C, subsystem)
    n, l_ = a.shape[0], c.shape[0]
    who = f"subsystem {subsystem!r}" if subsystem else "local design"
    check_detectable(a, c, subsystem=subsystem, discrete=True)
    if l_ == 0:
        return _finish(a, c, np.zeros((n, 0)), "riccati", subsystem, t0, discrete=True)
    q = _weight(Q, n, "Q", who)
    r = _weight(R, l_, "R", who)
    _check_weights(q, r, who)
    try:
        X = sla.solve_discrete_are(a.T, c.T, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise VerificationError(f"{who}: the discrete observer Riccati equation has no "
                                f"stabilising solution ({exc})") from None
    H = -np.linalg.solve((c @ X @ c.T + r).T, (a @ X @ c.T).T).T
    out = _finish(a, c, H, "riccati", subsystem, t0, discrete=True, P=X,
                  solver="scipy.solve_discrete_are")
    _require_hurwitz(a + H @ c, who, "the DARE gain", discrete=True)
    return out


def riccati_gains_batch(
    A: FloatArray,
    C: FloatArray,
    *,
    Q: ArrayLike | float | None = None,
    R: ArrayLike | float | None = None,
    subsystems: list[str] | None = None,
) -> list[LocalGain]:
    """:func:`riccati_gain` for a stack of equally shaped pairs, vectorised.

    The stabilising solution of ``A X + X A^T - X C^T R^{-1} C X + Q = 0`` is
    ``X = U_2 U_1^{-1}`` where ``[U_1; U_2]`` spans the stable invariant subspace of
    the Hamiltonian ``[[A^T, -C^T R^{-1} C], [-Q, -A]]``; all eigen-decompositions
    are one batched numpy call. Each answer is verified (relative ARE residual
    ``< RICCATI_RTOL``, ``X`` symmetric positive semidefinite, ``A + H C`` Hurwitz); a pair
    that fails is re-solved with :func:`riccati_gain` (scipy), so the result is the
    same as calling :func:`riccati_gain` one by one.

    Parameters
    ----------
    A : ndarray (b, n, n)
    C : ndarray (b, l, n)
    Q, R : optional
        Weights shared by all pairs (as in :func:`riccati_gain`).
    subsystems : list of str, optional
        Names for error messages.

    Returns
    -------
    list of LocalGain

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> gs = riccati_gains_batch(rng.standard_normal((5, 2, 2)), rng.standard_normal((5, 1, 2)))
    >>> all(g.abscissa < 0 for g in gs)
    True
    """
    t0 = time.perf_counter()
    a = np.asarray(A, dtype=float)
    c = np.asarray(C, dtype=float)
    b, n, _ = a.shape
    l_ = c.shape[1]
    names = subsystems or [""] * b
    if b == 0:
        return []
    if l_ == 0:
        return [riccati_gain(a[k], c[k], Q=Q, R=R, subsystem=names[k]) for k in range(b)]
    q = _weight(Q, n, "Q", "batched Riccati")
    r = _weight(R, l_, "R", "batched Riccati")
    _check_weights(q, r, "batched Riccati")
    rinv = np.linalg.inv(r)
    at = np.swapaxes(a, 1, 2)
    ct = np.swapaxes(c, 1, 2)
    S = ct @ rinv @ c
    Ham = np.concatenate([np.concatenate([at, -S], axis=2),
                          np.concatenate([np.broadcast_to(-q, (b, n, n)), -a], axis=2)],
                         axis=1)
    ok = np.zeros(b, dtype=bool)
    X = np.zeros((b, n, n))
    with np.errstate(all="ignore"):
        w, V = np.linalg.eig(Ham)
        order = np.argsort(w.real, axis=1)[:, :n]
        stable_ok = np.take_along_axis(w.real, order, axis=1).max(axis=1) < 0
        U = np.take_along_axis(V, order[:, None, :], axis=2)
        U1, U2 = U[:, :n, :], U[:, n:, :]
        sv1 = np.linalg.svd(U1, compute_uv=False)
        cond_ok = sv1[:, -1] > singular_rtol(n) * sv1[:, 0]
        idx = np.nonzero(stable_ok & cond_ok)[0]
        if idx.size:
            Xc = np.swapaxes(np.linalg.solve(np.swapaxes(U1[idx], 1, 2),
                                             np.swapaxes(U2[idx], 1, 2)), 1, 2)
            Xr = Xc.real
            Xr = (Xr + np.swapaxes(Xr, 1, 2)) / 2
            ai, si = a[idx], S[idx]
            res = ai @ Xr + Xr @ np.swapaxes(ai, 1, 2) - Xr @ si @ Xr + q
            scale = (np.linalg.norm(ai, axis=(1, 2)) * np.linalg.norm(Xr, axis=(1, 2))
                     + np.linalg.norm(q) + 1.0)
            big = 1 + np.abs(Xr).max(axis=(1, 2))
            good = (np.linalg.norm(res, axis=(1, 2)) < RICCATI_RTOL * scale) & \
                (np.abs(Xc.imag).max(axis=(1, 2)) < RICCATI_RTOL * big)
            psd = np.linalg.eigvalsh(Xr)[:, 0] > -PSD_RTOL * big
            good &= psd
            X[idx[good]] = Xr[good]
            ok[idx[good]] = True
    H = -X @ ct @ rinv
    closed = a + H @ c
    eig = np.linalg.eigvals(closed)
    codes = np.zeros(b, dtype=np.int8)
    if np.any(ok):
        codes[ok] = hurwitz_codes(closed[ok])
    ok &= codes == STABLE
    per = (time.perf_counter() - t0) / b
    out: list[LocalGain] = []
    for k in range(b):
        if not ok[k]:
            g = riccati_gain(a[k], c[k], Q=Q, R=R, subsystem=names[k])
            g.notes.append("the batched Hamiltonian answer was not verified (residual, "
                           "symmetry or stability); re-solved with scipy")
            out.append(g)
            continue
        out.append(LocalGain(H=H[k], eigenvalues=eig[k].astype(complex),
                             abscissa=float(eig[k].real.max()), method="riccati",
                             solver="numpy Hamiltonian (batched)", seconds=per, P=X[k],
                             gain_norm=float(np.linalg.norm(H[k], 2))))
    return out
