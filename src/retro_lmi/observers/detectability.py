"""Detectability of a local pair ``(A_i, C_i)``: the PBH test and its messages.

A mode of ``A`` not proved stable must be seen by ``C``
(``rank [A - lambda I; C] = n``, relative tolerance
:data:`~retro_lmi.numerics.PBH_RTOL`), or no gain ``H`` makes ``A + H C`` Hurwitz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import NotDetectableError, UndecidedError
from ..numerics import PBH_RTOL, STABLE, growth_bounds
from .gain import _as_pair

__all__ = [
    "UnobservableMode",
    "check_detectable",
    "eigen_radius",
    "format_mode",
    "unobservable_modes",
]


@dataclass(frozen=True)
class UnobservableMode:
    """A mode of ``A`` that the measurements ``C`` do not see (PBH rank deficiency).

    Attributes
    ----------
    eigenvalue : complex
        The computed eigenvalue ``lambda``.
    sigma : float
        Smallest singular value of ``[A - lambda I; C]``.
    vector : ndarray (n,)
        The right singular vector of ``sigma`` (an eigenvector of ``A`` with ``C v ~ 0``).
    unstable : bool
        ``Re lambda`` is at least the eigenvalue error radius: the mode is certainly not
        asymptotically stable. Otherwise its real part is within rounding of 0 (or of a
        value the arithmetic cannot place), and stability is undecided.
    """

    eigenvalue: complex
    sigma: float
    vector: NDArray[np.complex128]
    unstable: bool


def unobservable_modes(A: ArrayLike, C: ArrayLike, *, eigenvalues: ArrayLike | None = None,
                       radius: float | None = None, discrete: bool = False
                       ) -> list[UnobservableMode]:
    """The modes of ``A`` that are not proved stable and not seen by ``C`` (PBH test).

    Parameters
    ----------
    A, C : array_like
        ``n x n`` and ``l x n``.
    eigenvalues : array_like, optional
        Candidate eigenvalues (default: those of ``A``). Pass the eigenvalues of the
        diagonal blocks of a block triangular ``A``: they are more accurate than those
        of the whole matrix.
    radius : float, optional
        Error radius of the candidate eigenvalues (default: from
        :func:`retro_lmi.numerics.abscissa_bounds` of ``A``). Eigenvalues with
        ``Re lambda < -radius`` are stable and are not tested.
    discrete : bool
        Discrete time: stable means ``|lambda| < 1`` (``|lambda| - 1 < -radius`` is not
        tested).

    Returns
    -------
    list of UnobservableMode
        One per candidate ``lambda`` (conjugate pairs once) with
        ``sigma_min [A - lambda I; C] <= PBH_RTOL * max(1, ||A||_2, ||C||_2)``.

    Examples
    --------
    >>> [m.eigenvalue for m in unobservable_modes([[1.0, 0.0], [0.0, -1.0]], [[0.0, 1.0]])]
    [(1+0j)]
    >>> unobservable_modes([[1.0]], [[2.0]])
    []
    """
    a = np.asarray(A, dtype=float)
    c = np.asarray(C, dtype=float).reshape(-1, a.shape[0])
    n = a.shape[0]
    if n == 0:
        return []
    if eigenvalues is None or radius is None:
        b = growth_bounds(a[None], discrete=discrete)
        if eigenvalues is None and b.classify()[0] == STABLE:
            return []
        if radius is None:
            radius = eigen_radius(b)
    lams = np.linalg.eigvals(a) if eigenvalues is None else \
        np.asarray(eigenvalues, dtype=complex).ravel()
    scale = max(1.0, float(np.linalg.norm(a, 2)), float(np.linalg.norm(c, 2)) if c.size else 0)
    out: list[UnobservableMode] = []
    seen: set[complex] = set()
    for lam in lams:
        # A is real: lambda and its conjugate have the same PBH rank
        growth = abs(lam) - 1.0 if discrete else lam.real
        if growth < -radius or lam.imag < 0 or complex(lam) in seen:
            continue
        seen.add(complex(lam))
        pbh = np.vstack([a - lam * np.eye(n), c.astype(complex)])
        _, sv, vh = np.linalg.svd(pbh)
        if sv[-1] <= PBH_RTOL * scale:
            out.append(UnobservableMode(complex(lam), float(sv[-1]), np.conj(vh[-1]),
                                        bool(growth >= radius)))
    return out


def format_mode(z: complex) -> str:
    """An eigenvalue for messages: ``1`` for a real one, ``-0.5 +- 2i`` for a pair.

    Examples
    --------
    >>> format_mode(1 + 0j), format_mode(complex(-0.5, -2.0))
    ('1', '-0.5 +- 2i')
    """
    z = complex(z)
    if z.imag == 0:
        return f"{z.real:.6g}"
    return f"{z.real:.6g} +- {abs(z.imag):.6g}i"


def eigen_radius(b: Any, k: int = 0) -> float:
    """A radius within which every computed eigenvalue of block ``k`` of the
    :class:`~retro_lmi.numerics.AbscissaBounds` ``b`` has a true one (``inf`` if none
    is known)."""
    value, lower, upper = float(b.value[k]), float(b.lower[k]), float(b.upper[k])
    if not math.isfinite(lower):
        return math.inf
    return max(value - lower, upper - value, 0.0)


def check_detectable(A: ArrayLike, C: ArrayLike, *, subsystem: str = "",
                     tol: float | None = None, discrete: bool = False) -> None:
    """Raise :class:`NotDetectableError` unless ``(A, C)`` is detectable.

    PBH test (:func:`unobservable_modes`): every eigenvalue ``lambda`` of ``A`` not
    proved stable must give ``rank [A - lambda I; C] = n`` (rank with the relative
    tolerance :data:`~retro_lmi.numerics.PBH_RTOL`).

    Parameters
    ----------
    A, C : array_like
    subsystem : str
        Named in errors.
    tol : float, optional
        Error radius of the eigenvalues (default: from
        :func:`~retro_lmi.numerics.abscissa_bounds`).
    discrete : bool
        Discrete time: a mode is stable when ``|lambda| < 1``.

    Raises
    ------
    NotDetectableError
        A mode with ``Re lambda >= tol`` is not seen by ``C``.
    UndecidedError
        A mode not seen by ``C`` has a real part within ``tol`` of 0: whether it is
        stable cannot be decided (an error decaying that slowly is no observer).

    Examples
    --------
    >>> check_detectable([[1.0, 0.0], [0.0, -1.0]], [[1.0, 0.0]])
    >>> check_detectable([[1.0, 0.0], [0.0, -1.0]], [[0.0, 1.0]], subsystem="s1")
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.NotDetectableError: subsystem 's1': (A, C) is not detectable: ...
    """
    a, c = _as_pair(A, C, subsystem)
    modes = unobservable_modes(a, c, radius=tol, discrete=discrete)
    who = f"subsystem {subsystem!r}: " if subsystem else ""
    stable = "Schur" if discrete else "Hurwitz"
    for m in modes:
        if m.unstable:
            raise NotDetectableError(
                f"{who}(A, C) is not detectable: the mode lambda = {format_mode(m.eigenvalue)} is "
                f"not stable and not seen by C, so no gain H makes A + H C {stable}")
    if modes:
        m = modes[0]
        edge = "its modulus is 1" if discrete else "its real part is 0"
        raise UndecidedError(
            f"{who}detectability undecided: the mode lambda = {format_mode(m.eigenvalue)} is not "
            f"seen by C and {edge} to within rounding, so no gain can move it "
            "and its stability cannot be decided; shift or damp that mode in the model, "
            "or measure it")
