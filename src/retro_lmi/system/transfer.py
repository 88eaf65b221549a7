"""State-space matrices of what :meth:`Subsystem.from_statespace
<retro_lmi.system.Subsystem.from_statespace>` takes: a state-space model as it is, a
transfer function realised.

A python-control ``TransferFunction`` (duck-typed: ``num`` and ``den``, lists over
outputs and inputs of coefficient arrays, highest power first) is realised here rather
than with ``control.ss``, which converts a MIMO transfer function only with slycot
installed, and a subsystem's transfer function is MIMO as soon as it has both
interconnection and reference inputs (or outputs). Each nonzero entry gets its
controllable canonical form; the block-diagonal whole is then reduced to a minimal
realisation (the reachable part, then the observable part, both by orthogonal
Krylov bases with deflation at :data:`~retro_lmi.numerics.REALIZATION_RTOL`). So the
state count is the McMillan degree, the same with or without slycot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import numerics as _policy
from ..exceptions import BadInputError
from .matrices import FloatArray

__all__ = ["check_time_base", "statespace_matrices", "time_base_of"]


def check_time_base(dt: Any, owner: str) -> float | None:
    """A time base as python-control says it: ``None`` (unspecified), ``0.0``
    (continuous) or a sampling period ``T > 0`` (discrete).

    Parameters
    ----------
    dt : None, number
    owner : str
        Who has it, named in the error.

    Returns
    -------
    float or None

    Raises
    ------
    BadInputError
        ``True`` (discrete without a period), a bool, a negative or non-finite number.

    Examples
    --------
    >>> check_time_base(None, "s"), check_time_base(0, "s"), check_time_base(0.05, "s")
    (None, 0.0, 0.05)
    """
    import math

    if dt is None:
        return None
    if dt is True:
        raise BadInputError(f"{owner}: dt=True (discrete time without a sampling period): "
                            "give the sampling period in seconds")
    if isinstance(dt, bool) or not isinstance(dt, int | float | np.integer | np.floating):
        raise BadInputError(f"{owner}: dt must be None, 0 (continuous) or a sampling "
                            f"period > 0 (s); got {dt!r}")
    x = float(dt)
    if not (math.isfinite(x) and x >= 0):
        raise BadInputError(f"{owner}: dt = {dt!r}: must be 0 (continuous) or a finite "
                            "sampling period > 0 (s)")
    return x


def time_base_of(sys: Any, owner: str) -> float:
    """The time base of a python-control system (``sys.dt``; 0 when it has none).

    Parameters
    ----------
    sys : object
    owner : str

    Returns
    -------
    float
        0.0 (continuous) or the sampling period.
    """
    dt = getattr(sys, "dt", 0)
    out = check_time_base(0 if dt is None else dt, owner)
    assert out is not None
    return out


def statespace_matrices(sys: Any, owner: str, name: str = "sys"
                        ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(A, B, C, D)`` of a state-space model or transfer function (continuous or
    discrete: the matrices do not depend on the time base, :func:`time_base_of` reads
    it).

    Parameters
    ----------
    sys : control.StateSpace, control.TransferFunction or object with ``A, B, C, D``
        A transfer function is realised minimally (see the module docstring).
    owner : str
        Who asks (``"subsystem 's1'"``), named in error messages.
    name : str
        The parameter's name in error messages.

    Returns
    -------
    tuple of ndarray

    Raises
    ------
    BadInputError
        An improper transfer function entry.
    TypeError
        ``sys`` is neither a state-space model nor a transfer function.

    Examples
    --------
    >>> import control
    >>> A, B, C, D = statespace_matrices(control.tf([2.0], [1.0, 3.0]), "s")
    >>> A.shape, round(float((D - C @ np.linalg.solve(A, B))[0, 0]), 12)   # DC gain 2/3
    ((1, 1), 0.666666666667)
    """
    if all(hasattr(sys, k) for k in "ABCD"):
        A, B, C, D = (np.atleast_2d(np.asarray(getattr(sys, k), dtype=float))
                      for k in "ABCD")
        return A, B, C, D
    if hasattr(sys, "num") and hasattr(sys, "den"):
        return _realise(sys.num, sys.den, owner, name)
    raise TypeError(f"{owner}: {name} must be a control.StateSpace, a "
                    "control.TransferFunction or an object with A, B, C, D; got "
                    f"{type(sys).__name__}")


def _trimmed(coeffs: Any) -> FloatArray:
    c = np.atleast_1d(np.asarray(coeffs, dtype=float)).ravel()
    nonzero = np.flatnonzero(c)
    return c[nonzero[0]:] if nonzero.size else np.zeros(1)


def _canonical(num: FloatArray, den: FloatArray
               ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Controllable canonical form of the proper ``num / den`` (``den`` monic after
    scaling): ``A`` the companion matrix, ``B = e_1``, ``C`` the remainder."""
    den_m, num_m = den / den[0], num / den[0]
    n = den_m.size - 1
    padded = np.concatenate([np.zeros(n + 1 - num_m.size), num_m])
    d = float(padded[0])
    c = padded[1:] - d * den_m[1:]
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den_m[1:]
        A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return A, B, c.reshape(1, n), d


def _realise(num: Any, den: Any, owner: str, name: str
             ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A minimal realisation of the transfer function matrix ``num[i][j] / den[i][j]``."""
    n_out, n_in = len(num), (len(num[0]) if len(num) else 0)
    blocks = []
    D = np.zeros((n_out, n_in))
    for i in range(n_out):
        for j in range(n_in):
            nu, de = _trimmed(num[i][j]), _trimmed(den[i][j])
            if not np.all(np.isfinite(nu)) or not np.all(np.isfinite(de)):
                raise BadInputError(f"{owner}: {name}, entry ({i}, {j}): non-finite "
                                    "coefficient")
            if not np.any(de):
                raise BadInputError(f"{owner}: {name}, entry ({i}, {j}): zero denominator")
            if not np.any(nu):
                continue
            if nu.size > de.size:
                raise BadInputError(
                    f"{owner}: {name}, entry ({i}, {j}) is improper (numerator degree "
                    f"{nu.size - 1} > denominator degree {de.size - 1}): it has no "
                    "state-space realisation")
            a, b, c, D[i, j] = _canonical(nu, de)
            blocks.append((i, j, a, b, c))
    size = sum(a.shape[0] for _, _, a, _, _ in blocks)
    A, B, C = np.zeros((size, size)), np.zeros((size, n_in)), np.zeros((n_out, size))
    at = 0
    for i, j, a, b, c in blocks:
        k = a.shape[0]
        A[at:at + k, at:at + k], B[at:at + k, j:j + 1], C[i:i + 1, at:at + k] = a, b, c
        at += k
    # the reachable part, then (by duality) the observable part of it
    Q = _krylov_basis(A, B)
    A, B, C = Q.T @ A @ Q, Q.T @ B, C @ Q
    Q = _krylov_basis(A.T, C.T)
    return Q.T @ A @ Q, Q.T @ B, C @ Q, D


def _krylov_basis(A: FloatArray, B: FloatArray) -> FloatArray:
    """An orthonormal basis of the reachable subspace ``span [B, AB, A^2 B, ...]``: block
    Krylov steps, each orthogonalised twice against the basis so far and deflated by
    its singular values (kept above ``REALIZATION_RTOL * max(1, ||A||_2, ||B||_2)``)."""
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(A, 2)) if n else 0.0,
                float(np.linalg.norm(B, 2)) if B.size else 0.0)
    tol = _policy.REALIZATION_RTOL * scale
    basis = np.zeros((n, 0))
    block = B
    while basis.shape[1] < n and block.shape[1]:
        for _ in range(2):
            block = block - basis @ (basis.T @ block)
        u, sv, _ = np.linalg.svd(block, full_matrices=False)
        new = u[:, sv > tol]
        if not new.shape[1]:
            break
        basis = np.hstack([basis, new])
        block = A @ new
    return basis
