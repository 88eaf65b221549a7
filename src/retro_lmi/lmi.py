"""LMI building blocks over cvxpy, and a solver wrapper that never passes silently.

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
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import InaccurateSolutionWarning, InfeasibleError, InvalidOptionError, SolverError
from .numerics import EIG_BACKWARD_FACTOR, EPS, SCS_EPS, lmi_holds, lmi_tolerance

if TYPE_CHECKING:  # cvxpy is imported when a problem is solved (it is slow to import)
    import cvxpy as cp

__all__ = [
    "DEFAULT_SOLVER",
    "FALLBACK_SOLVER",
    "LMICheck",
    "SolveInfo",
    "lmi_recheck",
    "scs_options",
    "solve",
    "sym",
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

    Returns
    -------
    SolveInfo

    Raises
    ------
    InfeasibleError
        The problem was reported infeasible (or unbounded).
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
    attempts: list[str] = []
    t0 = time.perf_counter()
    infeasible_seen: str | None = None
    for name, opts in _ATTEMPTS[first]:
        label = f"{name} {opts}" if opts else name
        try:
            problem.solve(solver=name, verbose=verbose, warm_start=False, **opts)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # clarabel panics are BaseExceptions
            kind = "panic" if _is_panic(exc) else type(exc).__name__
            attempts.append(f"{label}: {kind}: {str(exc).splitlines()[0] if str(exc) else ''}")
            logger.info("%s: %s", context, attempts[-1])
            continue
        status = str(problem.status)
        attempts.append(f"{label}: {status}")
        if status == cp.OPTIMAL:
            return SolveInfo(name, status, time.perf_counter() - t0, attempts)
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
