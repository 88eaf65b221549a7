"""The half-plane local LMI written straight in CLARABEL's conic form.

About 4x faster than the compiled cvxpy problem of
:class:`~retro_lmi.observers.local_lmi.LocalLMISynthesizer` for small subsystems, which
matters for 100,000 of them; its answer is re-verified by the caller.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .gain import FloatArray

__all__: list[str] = []


def _svec_basis(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column of each entry of CLARABEL's svec (upper triangle, by columns)."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    return np.array(rows), np.array(cols)


def _svec(M: FloatArray) -> FloatArray:
    """CLARABEL's scaled svec of a symmetric matrix (off-diagonals times sqrt 2)."""
    r, c = _svec_basis(M.shape[0])
    return np.where(r == c, 1.0, math.sqrt(2.0)) * M[r, c]


def _decay_lmi_direct(a: FloatArray, c: FloatArray, alpha: float, eps: float,
                      max_gain: float | None) -> tuple[FloatArray, FloatArray, str] | None:
    """The half-plane local LMI ``P >= I``, ``PA + YC + (.)^T + 2 alpha P <= -eps I``,
    ``||Y|| <= t``, min t, written straight in CLARABEL's conic form.

    About 4x faster than the compiled cvxpy problem for small subsystems, which matters
    for 100,000 of them. Returns ``(P, Y, status)`` or None (the caller then uses the
    cvxpy route); the answer is re-verified by the caller.
    """
    import clarabel
    import scipy.sparse as sp

    n, l_ = a.shape[0], c.shape[0]
    pr, pc = _svec_basis(n)
    nP, nY = pr.size, n * l_
    nv = nP + nY + 1
    cols_S, cols_P, cols_G = [], [], []
    for k in range(nP):
        B = np.zeros((n, n))
        B[pr[k], pc[k]] = B[pc[k], pr[k]] = 1.0
        S = B @ a + a.T @ B + 2 * alpha * B
        cols_S.append(_svec(S))
        cols_P.append(-_svec(B))
        cols_G.append(np.zeros((n + l_) * (n + l_ + 1) // 2))
    for k in range(nY):
        E = np.zeros((n, l_))
        E[k // l_, k % l_] = 1.0
        S = E @ c + c.T @ E.T
        cols_S.append(_svec(S))
        cols_P.append(np.zeros(nP))
        G = np.zeros((n + l_, n + l_))
        G[:n, n:] = E
        G[n:, :n] = E.T
        cols_G.append(-_svec(G))
    cols_S.append(np.zeros(nP))
    cols_P.append(np.zeros(nP))
    cols_G.append(-_svec(np.eye(n + l_)))
    A_rows = [np.column_stack(cols_P), np.column_stack(cols_S), np.column_stack(cols_G)]
    b_rows = [-_svec(np.eye(n)), -eps * _svec(np.eye(n)),
              np.zeros((n + l_) * (n + l_ + 1) // 2)]
    cones: list[Any] = [clarabel.PSDTriangleConeT(n), clarabel.PSDTriangleConeT(n),
                        clarabel.PSDTriangleConeT(n + l_)]
    if max_gain is not None:
        row = np.zeros((1, nv))
        row[0, -1] = 1.0
        A_rows.append(row)
        b_rows.append(np.array([max_gain]))
        cones.append(clarabel.NonnegativeConeT(1))
    A = sp.csc_matrix(np.vstack(A_rows))
    b = np.concatenate(b_rows)
    q = np.zeros(nv)
    q[-1] = 1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, A, b, cones,
                                     settings).solve()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException:  # noqa: BLE001 - solver errors and clarabel panics
        return None
    status = str(sol.status)
    if not status.endswith("Solved"):
        return None
    x = np.asarray(sol.x)
    P = np.zeros((n, n))
    P[pr, pc] = x[:nP]
    P[pc, pr] = x[:nP]
    Y = x[nP:nP + nY].reshape(n, l_)
    return P, Y, "optimal" if "Almost" not in status else "optimal_inaccurate"
