"""The result of a local design, :class:`LocalGain`, and the checks every route shares.

Sign convention (docs/pages/theory.md): the error feedback is ``H_i (y_hat_i - y_i)``, so a
stabilising gain makes ``A_i + H_i C_i`` Hurwitz; it is proved Hurwitz by
:func:`retro_lmi.numerics.abscissa_bounds`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import BadInputError, DimensionError, UndecidedError, VerificationError
from ..numerics import STABLE, UNSTABLE, growth_bounds

__all__ = ["FloatArray", "LocalGain", "hurwitz_codes"]

FloatArray = NDArray[np.float64]


@dataclass
class LocalGain:
    """A local gain ``H_i`` and how it was found.

    Attributes
    ----------
    H : ndarray (n_i, l_i)
    eigenvalues : ndarray
        Of ``A_i + H_i C_i``.
    abscissa : float
        Growth of ``A_i + H_i C_i`` (``< 0``): its spectral abscissa, or in discrete
        time its spectral radius minus 1.
    method : str
        ``riccati``, ``kalman`` (Kalman-Bucy, or in discrete time the steady-state
        discrete Kalman filter: :mod:`~retro_lmi.observers.kalman`), ``lmi`` or ``zero``.
    status, solver : str
    seconds : float
    P : ndarray or None
        The Lyapunov matrix (LMI route) or the Riccati solution (``kalman``: the local
        filter's steady-state error covariance, in discrete time the a-priori one).
    gain_norm : float
        ``||H_i||_2``.
    lmi_margin : float
        Largest eigenvalue of the region LMI matrices at the numeric solution (LMI
        route; ``< 0``), NaN otherwise.
    """

    H: FloatArray
    eigenvalues: NDArray[np.complex128]
    abscissa: float
    method: str
    status: str = "optimal"
    solver: str = ""
    seconds: float = 0.0
    P: FloatArray | None = None
    gain_norm: float = 0.0
    lmi_margin: float = math.nan
    notes: list[str] = field(default_factory=list)


def _as_pair(A: ArrayLike, C: ArrayLike, subsystem: str) -> tuple[FloatArray, FloatArray]:
    a = np.asarray(A, dtype=float)
    c = np.asarray(C, dtype=float)
    who = f"subsystem {subsystem!r}" if subsystem else "local design"
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise DimensionError(f"{who}, matrix A: expected a nonempty square matrix, "
                             f"found {a.shape}")
    if c.ndim != 2 or c.shape[1] != a.shape[0]:
        raise DimensionError(f"{who}, matrix C: expected shape (l, {a.shape[0]}), "
                             f"found {c.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(c))):
        raise BadInputError(f"{who}: A and C must be finite")
    return a, c

def _finish(a: FloatArray, c: FloatArray, H: FloatArray, method: str, subsystem: str,
            t0: float, discrete: bool = False, **kw: Any) -> LocalGain:
    eig = np.linalg.eigvals(a + H @ c) if c.size else np.linalg.eigvals(a)
    absc = float(np.max(np.abs(eig)) - 1.0 if discrete else np.max(eig.real))
    return LocalGain(H=H, eigenvalues=np.asarray(eig, dtype=complex), abscissa=absc, method=method,
                     seconds=time.perf_counter() - t0,
                     gain_norm=float(np.linalg.norm(H, 2)) if H.size else 0.0, **kw)


def hurwitz_codes(stack: ArrayLike, discrete: bool = False) -> NDArray[np.int8]:
    """Verdict codes (:data:`~retro_lmi.numerics.STABLE`, ``UNDECIDED``, ``UNSTABLE``)
    of each matrix of a ``(b, d, d)`` stack, by :func:`~retro_lmi.numerics.abscissa_bounds`
    (``discrete``: Schur stability, :func:`~retro_lmi.numerics.radius_bounds`).

    Examples
    --------
    >>> hurwitz_codes(np.array([[[-1.0]], [[1.0]]])).tolist()
    [1, -1]
    """
    st = np.asarray(stack, dtype=float)
    if st.shape[0] == 0:
        return np.zeros(0, dtype=np.int8)
    return growth_bounds(st, discrete=discrete).classify()


def _require_hurwitz(m: FloatArray, who: str, what: str, discrete: bool = False) -> None:
    """Raise unless ``m`` is proved Hurwitz (``discrete``: Schur, spectral radius
    ``< 1``): VerificationError when it is proved not to be, UndecidedError when the
    arithmetic cannot tell."""
    b = growth_bounds(m[None], discrete=discrete)
    code = int(b.classify()[0])
    if code == STABLE:
        return
    if code == UNSTABLE and discrete:
        raise VerificationError(f"{who}: {what} leaves A + H C with spectral radius "
                                f"{1.0 + float(b.value[0]):.6g} >= 1")
    if code == UNSTABLE:
        raise VerificationError(f"{who}: {what} leaves A + H C with spectral abscissa "
                                f"{float(b.value[0]):.6g} >= 0")
    raise UndecidedError(f"{who}: {what}: whether A + H C is Hurwitz cannot be decided "
                         f"(abscissa in [{float(b.lower[0]):.3g}, {float(b.upper[0]):.3g}], "
                         f"eigenvalue condition {float(b.condition[0]):.3g}); rescale the "
                         "model or ask for a decay rate (decay=)")
