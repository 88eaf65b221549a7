"""LMI building blocks over cvxpy, hand-built CLARABEL conic forms, and a solver wrapper
that never passes silently.

Conventions
-----------
* Every matrix inequality is written on an explicitly symmetric expression
  (``X + X.T``), so that cvxpy's PSD constraint (which covers the symmetric part
  only) means what it says.
* Strict inequalities ``X < 0`` are written ``X <= -eps I`` with a named margin
  ``eps``; homogeneous problems are normalised (``P >= I``) so that ``eps`` is not
  meaningless.
* :func:`solve` tries CLARABEL (chordal clique merging ``parent_child``, which avoids
  a known panic of the default ``clique_graph`` merge), then CLARABEL without chordal
  decomposition, then SCS. A Rust panic from clarabel (``pyo3_runtime.PanicException``,
  a ``BaseException``) is caught and the next attempt is made. An infeasible status
  raises :class:`~retro_lmi.exceptions.InfeasibleError`; an inaccurate status warns
  with :class:`~retro_lmi.exceptions.InaccurateSolutionWarning`. Callers re-verify
  every answer in numpy before returning it.
* Time limits: :func:`solve`, :func:`block_lyapunov_clarabel` and
  :meth:`retro_lmi.sdp.SparseSDP.solve` take ``time_limit`` (seconds, all attempts
  together), passed to CLARABEL's ``time_limit`` and SCS's ``time_limit_secs``. A solve
  stopped by it raises :class:`~retro_lmi.exceptions.SolverTimeLimit` (undecided
  because of the budget, never infeasible; no fallback is tried). CLARABEL checks its
  clock once per iteration and counts its setup, which it cannot interrupt: a solve
  can overrun its limit by one setup plus one iteration.
* Where cvxpy's compilation dominates (thousands of blocks), the problem is written
  straight in CLARABEL's conic form (:func:`block_lyapunov_clarabel`: PSD cones in the
  scaled upper-triangle ``svec`` layout, :func:`svec_index`, from sparse matrices).
  :func:`verified_max_eig` re-checks a large sparse answer rigorously.
* cvxpy and clarabel are imported inside the functions that use them.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import (
    InaccurateSolutionWarning,
    InfeasibleError,
    InvalidOptionError,
    SolverError,
    SolverTimeLimit,
)
from .numerics import (
    DENSE_CONE_MAX_STATES,
    DENSE_EIG_MAX_STATES,
    EIG_BACKWARD_FACTOR,
    EPS,
    SCS_EPS,
    lmi_holds,
    lmi_tolerance,
)
from .options import check_time_limit
from .sdp import SparseSDP

if TYPE_CHECKING:  # cvxpy is imported when a problem is solved (it is slow to import)
    import cvxpy as cp

__all__ = [
    "DEFAULT_SOLVER",
    "FALLBACK_SOLVER",
    "LMICheck",
    "SolveInfo",
    "block_diag_expr",
    "block_lyapunov_clarabel",
    "lmi_recheck",
    "max_eig_sym",
    "min_eig_sym",
    "scs_options",
    "solve",
    "svec_index",
    "time_limit_options",
    "sym",
    "verified_max_eig",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

DEFAULT_SOLVER = "CLARABEL"
FALLBACK_SOLVER = "SCS"

FloatArray = NDArray[np.float64]


def scs_options(max_iters: int = 200_000) -> dict[str, Any]:
    """SCS settings of every fallback: accuracy :data:`~retro_lmi.numerics.SCS_EPS`.

    Examples
    --------
    >>> scs_options(10)["max_iters"]
    10
    """
    return {"eps_abs": SCS_EPS, "eps_rel": SCS_EPS, "max_iters": max_iters}


def time_limit_options(solver: str, seconds: float | None) -> dict[str, Any]:
    """The solver option that limits a solve to ``seconds`` (none for ``None``).

    CLARABEL: ``time_limit``; SCS: ``time_limit_secs`` (both in seconds).

    Examples
    --------
    >>> time_limit_options("CLARABEL", 2.5), time_limit_options("SCS", 2.5)
    ({'time_limit': 2.5}, {'time_limit_secs': 2.5})
    >>> time_limit_options("SCS", None)
    {}
    """
    if seconds is None:
        return {}
    key = {"CLARABEL": "time_limit", "SCS": "time_limit_secs"}.get(solver.upper())
    if key is None:
        raise InvalidOptionError(f"no time limit option known for solver {solver!r}")
    return {key: max(float(seconds), 1e-3)}


_ATTEMPTS: dict[str, list[tuple[str, dict[str, Any]]]] = {
    "CLARABEL": [
        ("CLARABEL", {"chordal_decomposition_merge_method": "parent_child"}),
        ("CLARABEL", {"chordal_decomposition_enable": False}),
        ("SCS", scs_options()),
    ],
    "SCS": [
        ("SCS", scs_options()),
        ("CLARABEL", {"chordal_decomposition_merge_method": "parent_child"}),
    ],
}


@dataclass
class SolveInfo:
    """What a call to :func:`solve` did.

    Attributes
    ----------
    solver : str
        The solver whose answer was kept.
    status : str
        cvxpy status of that answer (``optimal`` or ``optimal_inaccurate``).
    seconds : float
        Wall time of all attempts.
    attempts : list of str
        One line per attempt (solver, options, outcome).
    """

    solver: str
    status: str
    seconds: float
    attempts: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class LMICheck:
    """The numpy re-check of one strict LMI ``S < -required I`` (:func:`lmi_recheck`).

    Attributes
    ----------
    holds : bool
    top : float
        Largest eigenvalue of the symmetric part of ``S``.
    threshold : float
        ``top`` had to be below ``-threshold``.
    """

    holds: bool
    top: float
    threshold: float


def lmi_recheck(S: Any, *, data_scale: float, formation_scale: float,
                required: float = 0.0) -> LMICheck:
    """Re-check a strict LMI ``S < -required I`` at a solver's numeric answer.

    ``S`` is formed in floating point from the answer (e.g. ``P A + Y C + (.)^T``), so
    it carries a rounding error of at most ``EIG_BACKWARD_FACTOR * d * EPS *
    formation_scale`` (``formation_scale``: the norms of the products, such as
    ``2 ||P|| ||A|| + 2 ||Y|| ||C||``). The LMI holds when
    ``max eig S < -(required + rounding)`` with the relative margin of
    :func:`retro_lmi.numerics.lmi_holds` on top (relative to ``data_scale``, the scale
    of the problem data ``A``, ``C``, ``alpha``: not of the unknowns, whose size the
    normalisation ``P >= I`` does not bound).

    Examples
    --------
    >>> lmi_recheck(-np.eye(2), data_scale=1.0, formation_scale=1.0).holds
    True
    >>> lmi_recheck(-1e-12 * np.eye(2), data_scale=1.0, formation_scale=1.0).holds
    False
    """
    S = np.asarray(S, dtype=float)
    d = max(S.shape[0], 1) if S.ndim == 2 else 1
    rounding = EIG_BACKWARD_FACTOR * d * EPS * float(formation_scale)
    ok, top = lmi_holds(S, scale=data_scale, required=required + rounding)
    return LMICheck(ok, top, required + rounding + lmi_tolerance(data_scale))


def sym(x: Any) -> Any:
    """Symmetric part ``(X + X^T) / 2`` of a cvxpy expression or array.

    Examples
    --------
    >>> sym(np.array([[0.0, 2.0], [0.0, 0.0]])).tolist()
    [[0.0, 1.0], [1.0, 0.0]]
    """
    return (x + x.T) / 2


def _is_panic(exc: BaseException) -> bool:
    return type(exc).__name__ == "PanicException"


def solve(
    problem: cp.Problem,  # noqa: F821
    *,
    context: str,
    solver: str | None = None,
    verbose: bool = False,
    time_limit: float | None = None,
) -> SolveInfo:
    """Solve a cvxpy problem with fallbacks; raise or warn on a bad status.

    Parameters
    ----------
    problem : cvxpy.Problem
    context : str
        Named in every error and warning, e.g. ``"retrofit design, subsystem 's3'"``.
    solver : {"CLARABEL", "SCS"}, optional
        First solver to try (default CLARABEL).
    verbose : bool
        Passed to the solver.
    time_limit : float, optional
        Seconds for all attempts together (cvxpy's compilation included): each attempt
        is given what is left (CLARABEL ``time_limit``, SCS ``time_limit_secs``).
        ``None`` (default): no limit.

    Returns
    -------
    SolveInfo

    Raises
    ------
    InfeasibleError
        The problem was reported infeasible (or unbounded).
    SolverTimeLimit
        The time limit ran out before an answer (an
        :class:`~retro_lmi.exceptions.UndecidedError`, not a ``SolverError``): no
        further fallback is tried, and an inaccurate infeasibility status reached at
        the limit is not taken as infeasible.
    SolverError
        Every attempt failed.

    Examples
    --------
    >>> import cvxpy as cp
    >>> x = cp.Variable()
    >>> info = solve(cp.Problem(cp.Minimize(x), [x >= 1]), context="example")
    >>> round(float(x.value), 6), info.status
    (1.0, 'optimal')
    """
    import cvxpy as cp

    first = (solver or DEFAULT_SOLVER).upper()
    if first not in _ATTEMPTS:
        raise InvalidOptionError(f"unknown solver {solver!r}; use CLARABEL or SCS")
    check_time_limit(time_limit)
    attempts: list[str] = []
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + float(time_limit)
    infeasible_seen: str | None = None
    largest = _largest_psd_cone(problem)
    for name, opts in _ATTEMPTS[first]:
        label = f"{name} {opts}" if opts else name
        if opts.get("chordal_decomposition_enable") is False and largest > DENSE_CONE_MAX_STATES:
            attempts.append(f"{label}: skipped (a PSD cone of {largest} states would be held "
                            f"dense; limit {DENSE_CONE_MAX_STATES})")
            continue
        left = None if deadline is None else deadline - time.perf_counter()
        if left is not None and left <= 0:
            assert time_limit is not None
            raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0, attempts)
        limit = {} if left is None or math.isinf(left) else time_limit_options(name, left)
        try:
            problem.solve(solver=name, verbose=verbose, warm_start=False, **opts, **limit)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # clarabel panics are BaseExceptions
            kind = "panic" if _is_panic(exc) else type(exc).__name__
            attempts.append(f"{label}: {kind}: {str(exc).splitlines()[0] if str(exc) else ''}")
            logger.info("%s: %s", context, attempts[-1])
            if deadline is not None and time.perf_counter() >= deadline:
                assert time_limit is not None
                raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0,
                                        attempts) from None
            continue
        status = str(problem.status)
        attempts.append(f"{label}: {status}")
        timed_out = deadline is not None and time.perf_counter() >= deadline
        if status == cp.OPTIMAL:
            return SolveInfo(name, status, time.perf_counter() - t0, attempts)
        if timed_out and status not in (cp.INFEASIBLE, cp.UNBOUNDED):
            # an inaccurate status reached at the limit (SCS) is where the solver was
            # stopped, not an answer: undecided
            assert time_limit is not None
            raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0, attempts)
        if status == cp.OPTIMAL_INACCURATE:
            warnings.warn(
                f"{context}: solver {name} returned an inaccurate solution "
                "(it was re-verified in numpy before use)",
                InaccurateSolutionWarning,
                stacklevel=2,
            )
            return SolveInfo(name, status, time.perf_counter() - t0, attempts)
        if status in (cp.INFEASIBLE, cp.UNBOUNDED):
            raise InfeasibleError(f"{context}: the LMI is {status} (solver {name})")
        if status in (cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED_INACCURATE):
            infeasible_seen = status  # try the next solver before concluding
    seconds = time.perf_counter() - t0
    if infeasible_seen is not None:
        raise InfeasibleError(
            f"{context}: the LMI is {infeasible_seen} with every solver tried "
            f"({'; '.join(attempts)})"
        )
    raise SolverError(
        f"{context}: every solver failed after {seconds:.2f} s ({'; '.join(attempts)}). "
        "Try another solver or rescale the problem."
    )


def _largest_psd_cone(problem: Any) -> int:
    """Size of the largest PSD constraint of a cvxpy problem (0 without one)."""
    from cvxpy.constraints import PSD

    return max((int(c.shape[0]) for c in problem.constraints if isinstance(c, PSD)),
               default=0)


def max_eig_sym(x: FloatArray) -> float:
    """Largest eigenvalue of the symmetric part of ``x`` (``-inf`` when empty).

    Examples
    --------
    >>> max_eig_sym(np.array([[-1.0, 4.0], [0.0, -1.0]]))
    1.0
    """
    if x.size == 0:
        return -np.inf
    return float(np.linalg.eigvalsh((x + x.T) / 2)[-1])


def min_eig_sym(x: FloatArray) -> float:
    """Smallest eigenvalue of the symmetric part of ``x`` (``inf`` when empty)."""
    if x.size == 0:
        return np.inf
    return float(np.linalg.eigvalsh((x + x.T) / 2)[0])


def block_diag_expr(items: Sequence[Any], shapes: Sequence[tuple[int, int]]) -> Any:
    """Block-diagonal cvxpy expression of ``items`` (``None``: a zero block).

    Parameters
    ----------
    items : sequence of cvxpy expression or None
        The diagonal blocks.
    shapes : sequence of (int, int)
        Shape of each block (used for the zero blocks off the diagonal).

    Returns
    -------
    cvxpy.Expression
        ``cvxpy.bmat`` of the blocks.

    Examples
    --------
    >>> import cvxpy as cp
    >>> block_diag_expr([cp.Constant(np.eye(1)), None], [(1, 1), (2, 2)]).shape
    (3, 3)
    """
    import cvxpy as cp

    rows = []
    for i, it in enumerate(items):
        row = []
        for j in range(len(items)):
            if i == j and it is not None:
                row.append(it)
            else:
                row.append(np.zeros((shapes[i][0], shapes[j][1])))
        rows.append(row)
    return cp.bmat(rows)


# --------------------------------------------------- hand-built CLARABEL conic forms
def svec_index(i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index of entry ``(i, j)``, ``i <= j``, in the column-major upper-triangle svec.

    Parameters
    ----------
    i, j : ndarray of int
        Row and column indices with ``i <= j``.

    Returns
    -------
    ndarray of int
        Positions in CLARABEL's ``PSDTriangleConeT`` vector.

    Examples
    --------
    >>> svec_index(np.array([0, 0, 1]), np.array([0, 1, 1])).tolist()
    [0, 1, 2]
    """
    return (j * (j + 1)) // 2 + i


def block_lyapunov_clarabel(acl: Any, sizes: Sequence[int], eps: float, *,
                            time_limit: float | None = None, discrete: bool = False
                            ) -> tuple[list[NDArray[np.float64]], str]:
    """Solve ``P_i >= I``, ``A^T P + P A <= -eps I``, min trace P, straight in CLARABEL
    (``discrete``: the Stein inequality ``A^T P A - P <= -eps I``).

    Bypasses cvxpy (whose compilation dominates for thousands of blocks): the PSD
    constraints are written in CLARABEL's scaled upper-triangle format from sparse
    matrices, so the large cone keeps the coupling graph's sparsity for the chordal
    decomposition. ``P = blkdiag(P_i)``. Built with :class:`retro_lmi.sdp.SparseSDP`
    (one Lyapunov cone, one normalisation cone per block, objective ``trace P``).

    Parameters
    ----------
    acl : array or sparse matrix
        The square matrix ``A``.
    sizes : sequence of int
        Sizes of the diagonal blocks ``P_i`` (summing to the size of ``acl``).
    eps : float
        Margin of the Lyapunov inequality.
    time_limit : float, optional
        Seconds for building and solving (CLARABEL's ``time_limit``); ``None``: no
        limit.
    discrete : bool
        The Stein cone ``P - A^T P A - eps I >= 0``, written as
        ``sum_k (E_k^T P_k E_k - A_k^T P_k A_k)`` over the block rows ``A_k`` of ``A``
        (``E_k`` the selector of block ``k``): the cone has the pattern of
        ``A^T A`` (two hops of the coupling graph) and no ``2n x 2n`` Schur complement.

    Returns
    -------
    blocks : list of ndarray
        The blocks ``P_i`` (not yet re-verified: the caller re-checks them in numpy).
    status : {"optimal", "optimal_inaccurate"}

    Raises
    ------
    SolverTimeLimit
        The time limit ran out (undecided, not infeasible; catch it before
        ``RuntimeError``, whose subclass it is).
    RuntimeError
        CLARABEL did not report a solution (:class:`~retro_lmi.exceptions.SolverError`,
        a ``RuntimeError``).

    Examples
    --------
    >>> P, status = block_lyapunov_clarabel(-np.eye(2), [1, 1], 1.0)
    >>> status, [round(float(p[0, 0]), 4) for p in P]
    ('optimal', [1.0, 1.0])
    >>> P, status = block_lyapunov_clarabel(0.5 * np.eye(2), [1, 1], 0.75, discrete=True)
    >>> [round(float(p[0, 0]), 4) for p in P]
    [1.0, 1.0]
    """
    import scipy.sparse as sp

    check_time_limit(time_limit)
    t0 = time.perf_counter()
    acl = sp.csr_matrix(acl, dtype=float)
    n = acl.shape[0]
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    if int(offs[-1]) != n or acl.shape[1] != n:
        raise InvalidOptionError(f"block sizes sum to {int(offs[-1])}, the matrix is "
                                 f"{acl.shape[0]} x {acl.shape[1]}")
    sdp = SparseSDP()
    blocks = [sdp.add_block(int(nk), trace_weight=1.0) for nk in sizes]
    if discrete:
        # P - A^T P A - eps I >= 0, block row by block row
        eye = sp.identity(n, format="csr")
        terms = []
        for k, t in enumerate(blocks):
            rows = slice(int(offs[k]), int(offs[k + 1]))
            terms += [(t, eye[rows], 0.5 * eye[rows]), (t, acl[rows], -0.5 * acl[rows])]
        sdp.add_cone(terms, -eps * eye)
    else:
        # -(A^T P + P A) - eps I >= 0
        sdp.add_block_row_cone(blocks, offs[:-1], -acl, -eps * sp.identity(n, format="csr"))
    for t in blocks:
        sdp.add_lower_bound(t, 1.0)
    context = (f"block-diagonal {'Stein' if discrete else 'Lyapunov'} LMI ({n} states, "
               f"{len(sizes)} blocks)")
    left = None if time_limit is None else time_limit - (time.perf_counter() - t0)
    try:
        if left is not None and left <= 0:
            raise SolverTimeLimit(context)
        res = sdp.solve(time_limit=left)
    except SolverTimeLimit:
        assert time_limit is not None
        raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0) from None
    return res.blocks, res.status


def verified_max_eig(S: Any) -> float:
    """An upper bound on the largest eigenvalue of the symmetric matrix ``S``.

    Up to :data:`~retro_lmi.numerics.DENSE_EIG_MAX_STATES` states: ``eigvalsh``. Larger
    ones: an ARPACK estimate ``lam`` of the
    largest eigenvalue, then a Cholesky factorisation of ``(lam + delta) I - S`` (which
    succeeds only if every eigenvalue is below ``lam + delta``) makes the bound rigorous
    up to rounding; ``delta = 1e-6 (1 + |lam|)``.

    Parameters
    ----------
    S : array or sparse matrix
        Symmetric (its symmetric part is used).

    Returns
    -------
    float
        The bound; ``+inf`` when the factorisation fails twice.

    Examples
    --------
    >>> verified_max_eig(np.diag([-2.0, -1.0]))
    -1.0
    """
    import scipy.linalg as sla
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n = S.shape[0]
    if n <= DENSE_EIG_MAX_STATES:
        dense = S.toarray() if sp.issparse(S) else np.asarray(S)
        return max_eig_sym(dense)
    S = sp.csr_matrix((S + S.T) / 2)
    try:
        lam = float(spla.eigsh(S, k=1, which="LA", return_eigenvectors=False,
                               tol=1e-10, maxiter=20 * n)[0])
    except (spla.ArpackNoConvergence, ValueError):
        return max_eig_sym(S.toarray())
    dense = S.toarray()
    for delta in (1e-6 * (1 + abs(lam)), 1e-3 * (1 + abs(lam))):
        try:
            sla.cholesky((lam + delta) * np.eye(n) - dense, lower=True, check_finite=False)
            return lam + delta
        except np.linalg.LinAlgError:
            continue
    return math.inf
