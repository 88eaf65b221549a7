"""Local observer gains: ``H_i`` with ``A_i + H_i C_i`` in a region of the plane.

Sign convention (DESIGN.md §2): the error feedback is ``H_i (y_hat_i - y_i)``, so a
stabilising gain makes ``A_i + H_i C_i`` Hurwitz.

Two routes:

* **Riccati / LQR** (the paper's choice): the dual LQR problem
  ``A X + X A^T - X C^T R^{-1} C X + Q = 0`` (``scipy.linalg.solve_continuous_are`` on
  ``(A^T, C^T)``) gives ``H = -X C^T R^{-1}``.
* **LMI** (Chilali & Gahinet D-regions): with ``Y = P H``,
  ``P (A + H C) = P A + Y C`` is linear in ``(P, Y)``. For a region
  ``{z : L_r + M_r z + M_r^T conj(z) < 0}`` the eigenvalues of ``A + H C`` lie in the
  region iff some ``P > 0`` gives ``L_r (x) P + M_r (x) (PA + YC) + M_r^T (x) (PA + YC)^T < 0``.
  We normalise ``P >= I``, write ``< 0`` as ``<= -eps I`` and minimise a bound ``t``
  on ``||Y||_2`` (so ``||H||_2 <= t``): the fixed-region LMI is otherwise unbounded.
  The problem is compiled once per shape with cvxpy parameters (DPP) and re-solved for
  every subsystem of that shape.

Every answer is re-verified in numpy before it is returned: the LMI matrices at the
numeric ``P``, ``Y`` through :func:`retro_lmi.numerics.lmi_holds` (with its relative
margin; an ``optimal_inaccurate`` status is accepted only when that re-check passes),
the eigenvalues of ``A + H C`` against the region, and stability of ``A + H C`` by
:func:`retro_lmi.numerics.abscissa_bounds`. Every fallback and retry (the direct
CLARABEL route replaced by cvxpy, a re-solve without equilibration, SCS, a tenfold
margin, a bisection step the solver could not answer) is recorded in
:attr:`LocalGain.notes`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..exceptions import (
    BadInputError,
    DimensionError,
    InfeasibleError,
    InvalidOptionError,
    NotDetectableError,
    SolverError,
    UndecidedError,
    VerificationError,
)
from ..lmi import lmi_recheck, scs_options, solve
from ..numerics import (
    LMI_EPS,
    LOCAL_DECAY_BISECTION_RTOL,
    PBH_RTOL,
    PSD_RTOL,
    RICCATI_RTOL,
    STABLE,
    UNSTABLE,
    abscissa_bounds,
    singular_rtol,
)

__all__ = [
    "LocalGain",
    "LocalLMISynthesizer",
    "Region",
    "UnobservableMode",
    "check_detectable",
    "eigen_radius",
    "format_mode",
    "hurwitz_codes",
    "lmi_gain",
    "max_decay_gain",
    "riccati_gain",
    "riccati_gains_batch",
    "unobservable_modes",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FloatArray = NDArray[np.float64]

#: Default margin of the strict LMIs (``X < 0`` is written ``X <= -eps I``; with the
#: normalisation ``P >= I``): :data:`retro_lmi.numerics.LMI_EPS`.
DEFAULT_EPS = LMI_EPS
#: Default bound on ``||Y||_2`` (hence on ``||H||_2``) of the maximal-decay LMI.
DEFAULT_MAX_GAIN = 100.0


# ----------------------------------------------------------------------------- regions
@dataclass(frozen=True)
class Region:
    """A Chilali–Gahinet LMI region: the intersection of the parts that are given.

    Parameters
    ----------
    decay : float, optional
        Half-plane ``Re z < -decay`` (``decay`` may be 0 or negative).
    disk : (center, radius), optional
        Disk ``|z - center| < radius`` with a real center.
    sector : float, optional
        Conic sector ``|Im z| < -Re z tan(sector)`` around the negative real axis,
        half-angle ``sector`` in radians, ``0 < sector <= pi/2``.

    Examples
    --------
    >>> r = Region(decay=1.0, sector=np.pi / 4)
    >>> r.contains(np.array([-2 + 1j])), r.contains(np.array([-2 + 3j]))
    (True, False)
    """

    decay: float | None = None
    disk: tuple[float, float] | None = None
    sector: float | None = None

    def __post_init__(self) -> None:
        if self.decay is None and self.disk is None and self.sector is None:
            object.__setattr__(self, "decay", 0.0)
        if self.decay is not None and not math.isfinite(self.decay):
            raise InvalidOptionError(f"decay == {self.decay!r}, must be finite")
        if self.disk is not None:
            c, r = self.disk
            if not (math.isfinite(c) and math.isfinite(r) and r > 0):
                raise InvalidOptionError(f"disk == {self.disk!r}: need a finite center and "
                                         "radius > 0")
        if self.sector is not None and not 0 < self.sector <= math.pi / 2:
            raise InvalidOptionError(f"sector == {self.sector!r}, must be in (0, pi/2] "
                                     "radians")

    @property
    def key(self) -> tuple[bool, bool, bool]:
        """Which parts are present (the compiled-problem shape)."""
        return (self.decay is not None, self.disk is not None, self.sector is not None)

    def violation(self, eigs: ArrayLike) -> float:
        """Largest violation of the region's inequalities over ``eigs`` (``< 0``: inside).

        Examples
        --------
        >>> Region(decay=1.0).violation([-3.0, -2.0])
        -1.0
        """
        z = np.asarray(eigs, dtype=complex).ravel()
        if z.size == 0:
            return -math.inf
        parts = []
        if self.decay is not None:
            parts.append(z.real + self.decay)
        if self.disk is not None:
            c, r = self.disk
            parts.append(np.abs(z - c) - r)
        if self.sector is not None:
            t = self.sector
            parts.append(np.sin(t) * z.real + np.cos(t) * np.abs(z.imag))
        return float(np.max(np.stack(parts)))

    def contains(self, eigs: ArrayLike, tol: float = 0.0) -> bool:
        """Whether all ``eigs`` lie in the region (violation ``< -tol``)."""
        return self.violation(eigs) < -tol

    def describe(self) -> str:
        """A short text for reports, e.g. ``'Re z < -1 and |z + 5| < 4'``."""
        parts = []
        if self.decay is not None:
            parts.append(f"Re z < {-self.decay:g}")
        if self.disk is not None:
            parts.append(f"|z - ({self.disk[0]:g})| < {self.disk[1]:g}")
        if self.sector is not None:
            parts.append(f"|Im z| < -Re z tan({self.sector:g})")
        return " and ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"decay": self.decay, "disk": list(self.disk) if self.disk else None,
                "sector": self.sector}


def _region_blocks(X: Any, P: Any, n: int, alpha: Any, q: Any, r: Any, s: Any, c: Any,
                   key: tuple[bool, bool, bool], bmat: Any) -> list[Any]:
    """The region LMI matrices (each must be ``< 0``) for ``X = P (A + H C)``.

    Works for cvxpy expressions (``bmat = cp.bmat``) and numpy arrays
    (``bmat = np.block``); ``q`` is minus the disk center.
    """
    XT = X.T
    out = []
    if key[0]:
        out.append(X + XT + 2 * alpha * P)
    if key[1]:
        out.append(bmat([[-r * P, q * P + X], [q * P + XT, -r * P]]))
    if key[2]:
        out.append(bmat([[s * (X + XT), c * (X - XT)], [c * (XT - X), s * (X + XT)]]))
    return out


# ------------------------------------------------------------------------------ result
@dataclass
class LocalGain:
    """A local gain ``H_i`` and how it was found.

    Attributes
    ----------
    H : ndarray (n_i, l_i)
    eigenvalues : ndarray
        Of ``A_i + H_i C_i``.
    abscissa : float
        Spectral abscissa of ``A_i + H_i C_i`` (``< 0``).
    method : str
        ``riccati``, ``lmi`` or ``zero``.
    status, solver : str
    seconds : float
    P : ndarray or None
        The Lyapunov matrix (LMI route) or the Riccati solution.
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
                       radius: float | None = None) -> list[UnobservableMode]:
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
        b = abscissa_bounds(a[None])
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
        if lam.real < -radius or lam.imag < 0 or complex(lam) in seen:
            continue
        seen.add(complex(lam))
        pbh = np.vstack([a - lam * np.eye(n), c.astype(complex)])
        _, sv, vh = np.linalg.svd(pbh)
        if sv[-1] <= PBH_RTOL * scale:
            out.append(UnobservableMode(complex(lam), float(sv[-1]), np.conj(vh[-1]),
                                        bool(lam.real >= radius)))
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
                     tol: float | None = None) -> None:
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
    modes = unobservable_modes(a, c, radius=tol)
    who = f"subsystem {subsystem!r}: " if subsystem else ""
    for m in modes:
        if m.unstable:
            raise NotDetectableError(
                f"{who}(A, C) is not detectable: the mode lambda = {format_mode(m.eigenvalue)} is "
                "not stable and not seen by C, so no gain H makes A + H C Hurwitz")
    if modes:
        m = modes[0]
        raise UndecidedError(
            f"{who}detectability undecided: the mode lambda = {format_mode(m.eigenvalue)} is not "
            "seen by C and its real part is 0 to within rounding, so no gain can move it "
            "and its stability cannot be decided; shift or damp that mode in the model, "
            "or measure it")


def _finish(a: FloatArray, c: FloatArray, H: FloatArray, method: str, subsystem: str,
            t0: float, **kw: Any) -> LocalGain:
    eig = np.linalg.eigvals(a + H @ c) if c.size else np.linalg.eigvals(a)
    absc = float(np.max(eig.real))
    return LocalGain(H=H, eigenvalues=np.asarray(eig, dtype=complex), abscissa=absc, method=method,
                     seconds=time.perf_counter() - t0,
                     gain_norm=float(np.linalg.norm(H, 2)) if H.size else 0.0, **kw)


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


def hurwitz_codes(stack: ArrayLike) -> NDArray[np.int8]:
    """Verdict codes (:data:`~retro_lmi.numerics.STABLE`, ``UNDECIDED``, ``UNSTABLE``)
    of each matrix of a ``(b, d, d)`` stack, by :func:`~retro_lmi.numerics.abscissa_bounds`.

    Examples
    --------
    >>> hurwitz_codes(np.array([[[-1.0]], [[1.0]]])).tolist()
    [1, -1]
    """
    st = np.asarray(stack, dtype=float)
    if st.shape[0] == 0:
        return np.zeros(0, dtype=np.int8)
    return abscissa_bounds(st).classify()


def _require_hurwitz(m: FloatArray, who: str, what: str) -> None:
    """Raise unless ``m`` is proved Hurwitz: VerificationError when it is proved not to
    be, UndecidedError when the arithmetic cannot tell."""
    b = abscissa_bounds(m[None])
    code = int(b.classify()[0])
    if code == STABLE:
        return
    if code == UNSTABLE:
        raise VerificationError(f"{who}: {what} leaves A + H C with spectral abscissa "
                                f"{float(b.value[0]):.6g} >= 0")
    raise UndecidedError(f"{who}: {what}: whether A + H C is Hurwitz cannot be decided "
                         f"(abscissa in [{float(b.lower[0]):.3g}, {float(b.upper[0]):.3g}], "
                         f"eigenvalue condition {float(b.condition[0]):.3g}); rescale the "
                         "model or ask for a decay rate (--decay)")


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


# ------------------------------------------------------------------------ LMI route
class LocalLMISynthesizer:
    """A compiled (DPP) local LMI problem for one shape ``(n, l)`` and region kind.

    Build it once and call :meth:`solve` for every subsystem of that shape; cvxpy then
    skips canonicalisation, which dominates the cost of small problems.

    Parameters
    ----------
    n, l : int
        State and measurement dimensions.
    region : Region
        The region's kind (which parts are present) fixes the compiled problem; the
        numbers are parameters and may change between calls (see :meth:`solve`).
    eps : float
        Margin of the strict inequalities.
    max_gain : float or None
        If given, the constraint ``||Y||_2 <= max_gain`` is added (used for the
        maximal decay rate); the objective always minimises the bound ``t``.
    solver : str, optional

    Examples
    --------
    >>> syn = LocalLMISynthesizer(2, 1, Region(decay=1.0))
    >>> g = syn.solve([[0.0, 1.0], [-1.0, 0.0]], [[1.0, 0.0]])
    >>> bool(g.abscissa < -1.0)
    True
    """

    def __init__(self, n: int, l: int, region: Region, *,  # noqa: E741
                 eps: float = DEFAULT_EPS, max_gain: float | None = None,
                 solver: str | None = None) -> None:
        if n < 1 or l < 1:
            raise ValueError(f"need n >= 1 and l >= 1, got n={n}, l={l}")
        if not eps > 0:
            raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
        self.n, self.l, self.region, self.eps, self.solver = n, l, region, eps, solver
        self.max_gain = max_gain
        self.pA = cp.Parameter((n, n), name="A")
        self.pC = cp.Parameter((l, n), name="C")
        self.alpha = cp.Parameter(name="alpha")
        self.q = cp.Parameter(name="q")
        self.r = cp.Parameter(nonneg=True, name="r")
        # the sector multiplies P A: its numbers are constants of the compiled problem
        # (a parameter there would break DPP)
        theta = region.sector if region.sector is not None else math.pi / 2
        self.s = math.sin(theta)
        self.c = max(0.0, math.cos(theta))
        self.P = cp.Variable((n, n), symmetric=True, name="P")
        self.Y = cp.Variable((n, l), name="Y")
        self.t = cp.Variable(nonneg=True, name="t")
        X = self.P @ self.pA + self.Y @ self.pC
        cons = [self.P >> np.eye(n)]
        for blk in _region_blocks(X, self.P, n, self.alpha, self.q, self.r, self.s, self.c,
                                  region.key, cp.bmat):
            d = blk.shape[0]
            cons.append((blk + blk.T) / 2 << -eps * np.eye(d))
        cons.append(cp.bmat([[self.t * np.eye(n), self.Y], [self.Y.T, self.t * np.eye(l)]])
                    >> 0)
        if max_gain is not None:
            cons.append(self.t <= max_gain)
        self.problem = cp.Problem(cp.Minimize(self.t), cons)
        self.n_lmis = len(cons) - (1 if max_gain is not None else 0)

    def _set(self, a: FloatArray, c: FloatArray, region: Region) -> None:
        if region.key != self.region.key:
            raise ValueError("region kind differs from the compiled one")
        self.pA.value = a
        self.pC.value = c
        self.alpha.value = region.decay if region.decay is not None else 0.0
        center, radius = region.disk if region.disk is not None else (0.0, 1.0)
        self.q.value = -center
        self.r.value = radius
        if region.sector != self.region.sector:
            raise ValueError("the sector angle is compiled into the problem; build a new "
                             "LocalLMISynthesizer for another angle")

    def solve(self, A: ArrayLike, C: ArrayLike, *, region: Region | None = None,
              subsystem: str = "", check: bool = True) -> LocalGain:
        """Solve for one subsystem and verify the answer.

        Parameters
        ----------
        A, C : array_like
        region : Region, optional
            Same kind as the compiled one (numbers may differ); default the compiled one.
        subsystem : str
            Named in errors.
        check : bool
            Run the detectability test first.

        Returns
        -------
        LocalGain

        Raises
        ------
        InfeasibleError
            No gain with ``||H|| <= max_gain`` puts the spectrum in the region.
        VerificationError
            The solver's answer failed the numpy re-check.
        """
        t0 = time.perf_counter()
        a, c = _as_pair(A, C, subsystem)
        if a.shape != (self.n, self.n) or c.shape != (self.l, self.n):
            raise DimensionError(f"subsystem {subsystem!r}: compiled for n={self.n}, "
                                 f"l={self.l}, got A {a.shape}, C {c.shape}")
        if check:
            check_detectable(a, c, subsystem=subsystem)
        reg = region or self.region
        self._set(a, c, reg)
        who = f"local LMI design, subsystem {subsystem!r}" if subsystem else "local LMI design"
        notes: list[str] = []
        if reg.key == (True, False, False) and self.solver in (None, "CLARABEL"):
            direct = _decay_lmi_direct(a, c, float(reg.decay or 0.0), self.eps,
                                       self.max_gain)
            if direct is None:
                notes.append("the direct CLARABEL route gave no solved answer; solved "
                             "through cvxpy")
            else:
                P, Y, status = direct
                out, why = self._check_values(a, c, reg, subsystem, t0, P, Y, status,
                                              "CLARABEL (direct)")
                if out is not None:
                    if status != "optimal":
                        out.notes.append(f"direct CLARABEL status {status}; accepted after "
                                         "the numpy re-check")
                    return out
                notes.append(f"the direct CLARABEL answer failed the numpy re-check ({why}); "
                             "solved through cvxpy")
        info = solve(self.problem, context=who, solver=self.solver)
        if len(info.attempts) > 1:
            notes.append("solver fallbacks: " + "; ".join(info.attempts))
        out, why = self._verified(a, c, reg, subsystem, t0, info.status, info.solver)
        if out is not None:
            if info.status != "optimal":
                notes.append(f"{info.solver} status {info.status}; accepted after the numpy "
                             "re-check")
            out.notes[:0] = notes
            return out
        notes.append(f"the {info.solver} answer failed the numpy re-check ({why})")
        # re-solve without CLARABEL's equilibration, then with SCS
        for name, opts in (("CLARABEL", {"equilibrate_enable": False}),
                           ("SCS", scs_options(100_000))):
            try:
                self.problem.solve(solver=name, warm_start=False, **opts)
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 - solver errors and clarabel panics
                notes.append(f"re-solve with {name} {opts}: {type(exc).__name__}")
                continue
            status = str(self.problem.status)
            if status not in ("optimal", "optimal_inaccurate"):
                notes.append(f"re-solve with {name} {opts}: status {status}")
                continue
            out, why = self._verified(a, c, reg, subsystem, t0, status, name)
            if out is not None:
                out.notes[:0] = notes + [f"re-solved with {name} {opts} (status {status}); "
                                         "that answer passed the numpy re-check"]
                return out
            notes.append(f"re-solve with {name} {opts}: failed the numpy re-check ({why})")
        raise VerificationError(f"{who}: the solver's answer failed the numpy re-check "
                                f"({why}), also after re-solving ({'; '.join(notes)})")

    def _verified(self, a: FloatArray, c: FloatArray, reg: Region, subsystem: str,
                  t0: float, status: str, solver: str) -> tuple[LocalGain | None, str]:
        """The numpy re-check of the current solution: (gain, "") or (None, why)."""
        if self.P.value is None or self.Y.value is None:
            return None, "no values"
        P = (self.P.value + self.P.value.T) / 2
        Y = np.asarray(self.Y.value)
        return self._check_values(a, c, reg, subsystem, t0, P, Y, status, solver)

    def _check_values(self, a: FloatArray, c: FloatArray, reg: Region, subsystem: str,
                      t0: float, P: FloatArray, Y: FloatArray, status: str,
                      solver: str) -> tuple[LocalGain | None, str]:
        """The numpy re-check of ``(P, Y)`` (:func:`~retro_lmi.numerics.lmi_holds` on
        ``-P`` and on every region matrix, then the eigenvalues against the region):
        (gain, "") or (None, why)."""
        P = (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T) / 2
        Y = np.asarray(Y, dtype=float)
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Y))):
            return None, "non-finite values"
        pn = float(np.linalg.norm(P, 2))
        pos = lmi_recheck(-P, data_scale=1.0, formation_scale=pn)
        if not pos.holds:
            return None, f"P not positive definite (min eig {-pos.top:.3g})"
        H = np.asarray(np.linalg.solve(P, Y), dtype=float)
        Xn = P @ a + Y @ c
        alpha, q, r = (float(self.alpha.value), float(self.q.value),  # type: ignore[arg-type]
                       float(self.r.value))  # type: ignore[arg-type]
        blocks = _region_blocks(Xn, P, self.n, alpha, q, r, self.s, self.c, reg.key,
                                np.block)
        an, cn = float(np.linalg.norm(a, 2)), float(np.linalg.norm(c, 2))
        data = max(an, cn, abs(alpha), abs(q), r)
        formed = 2 * (pn * (an + abs(alpha) + abs(q) + r) + float(np.linalg.norm(Y, 2)) * cn)
        checks = [lmi_recheck(b, data_scale=data, formation_scale=formed) for b in blocks]
        worst = max(checks, key=lambda k: k.top + k.threshold)
        out = _finish(a, c, H, "lmi", subsystem, t0, P=P, status=status, solver=solver,
                      lmi_margin=worst.top)
        viol = reg.violation(out.eigenvalues)
        if all(k.holds for k in checks) and viol < 0:
            return out, ""
        return None, (f"LMI max eig {worst.top:.3g} (must be < {-worst.threshold:.2g}), "
                      f"region violation {viol:.3g}")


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


_CACHE: dict[tuple[Any, ...], LocalLMISynthesizer] = {}


def _synthesizer(n: int, l: int, region: Region, eps: float,  # noqa: E741
                 max_gain: float | None, solver: str | None) -> LocalLMISynthesizer:
    key = (n, l, region.key, region.sector, eps, max_gain, solver)
    syn = _CACHE.get(key)
    if syn is None:
        if len(_CACHE) > 64:
            _CACHE.clear()
        syn = LocalLMISynthesizer(n, l, region, eps=eps, max_gain=max_gain, solver=solver)
        _CACHE[key] = syn
    return syn


def lmi_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    region: Region | None = None,
    decay: float | None = None,
    eps: float = DEFAULT_EPS,
    max_gain: float | None = None,
    solver: str | None = None,
    subsystem: str = "",
) -> LocalGain:
    """Minimum-gain ``H`` with the spectrum of ``A + H C`` in a region (LMI route).

    Parameters
    ----------
    A, C : array_like
    region : Region, optional
        Default ``Region(decay=decay)``; ``decay`` default 0 (plain stability).
    decay : float, optional
        Shorthand for a half-plane region ``Re z < -decay``.
    eps : float
        Strictness margin.
    max_gain : float, optional
        Refuse gains with ``||Y||_2`` (hence ``||H||_2``) above this bound.
    solver : str, optional
    subsystem : str
        Named in errors.

    Returns
    -------
    LocalGain

    Examples
    --------
    >>> g = lmi_gain([[1.0]], [[1.0]], decay=2.0)
    >>> bool(g.abscissa < -2.0)
    True
    """
    if region is not None and decay is not None:
        raise InvalidOptionError("give either region or decay, not both")
    reg = region or Region(decay=0.0 if decay is None else decay)
    a, c = _as_pair(A, C, subsystem)
    if c.shape[0] == 0:
        t0 = time.perf_counter()
        check_detectable(a, c, subsystem=subsystem)
        out = _finish(a, c, np.zeros((a.shape[0], 0)), "lmi", subsystem, t0)
        if reg.violation(out.eigenvalues) >= 0:
            raise InfeasibleError(f"subsystem {subsystem!r}: no measurements and the "
                                  f"spectrum of A is not in {reg.describe()}")
        return out
    check_detectable(a, c, subsystem=subsystem)
    # retry ladder: a tenfold margin, then the other solver; the numpy re-check decides.
    # Only an infeasible answer to the requested margin is an answer: a tenfold margin
    # that is infeasible proves nothing about the requested one.
    other = "SCS" if (solver or "CLARABEL").upper() != "SCS" else "CLARABEL"
    ladder = [(eps, solver), (10 * eps, solver), (eps, other)]
    notes: list[str] = []
    last: Exception | None = None
    for k, (e, sv) in enumerate(ladder):
        syn = _synthesizer(a.shape[0], c.shape[0], reg, e, max_gain, sv)
        try:
            out = syn.solve(a, c, region=reg, subsystem=subsystem, check=False)
        except InfeasibleError as exc:
            if e == eps:
                raise
            last = exc
            notes.append(f"retry {k} (eps {e:g}, solver {sv or 'default'}): infeasible with "
                         "the stricter margin (no answer for the requested one)")
        except (VerificationError, SolverError) as exc:
            last = exc
            notes.append(f"retry {k} (eps {e:g}, solver {sv or 'default'}): "
                         f"{type(exc).__name__}" if k else
                         f"first solve (eps {e:g}, solver {sv or 'default'}): "
                         f"{type(exc).__name__}")
            logger.info("retrying local LMI: %s", exc)
        else:
            if k:
                notes.append(f"retry {k} (eps {e:g}, solver {sv or 'default'}) gave the "
                             "verified answer")
            out.notes[:0] = notes
            return out
    assert last is not None
    who = f"local LMI design, subsystem {subsystem!r}" if subsystem else "local LMI design"
    if isinstance(last, InfeasibleError):
        raise VerificationError(f"{who}: no verified answer ({'; '.join(notes)})") from last
    raise type(last)(f"{last} [retries: {'; '.join(notes)}]") from last


def max_decay_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    max_gain: float = DEFAULT_MAX_GAIN,
    tol: float = LOCAL_DECAY_BISECTION_RTOL,
    eps: float = DEFAULT_EPS,
    solver: str | None = None,
    subsystem: str = "",
) -> LocalGain:
    """The largest decay rate ``alpha`` (``Re z < -alpha``) certified by the LMI with
    ``P >= I`` and ``||Y||_2 = ||P H||_2 <= max_gain``, by bisection; returns its gain.

    The constraint implies ``||H||_2 <= max_gain`` but is conservative: a gain with
    ``||H||_2 <= max_gain`` and a faster decay may exist (bounding ``||H||`` itself is
    not convex in ``(P, Y)``).

    Parameters
    ----------
    A, C : array_like
    max_gain : float
        Gain bound (the decay rate is unbounded without one when ``(A, C)`` is
        observable).
    tol : float
        Bisection stops when the bracket is shorter than ``tol * max(1, |alpha|)``.
    eps, solver, subsystem
        As for :func:`lmi_gain`.

    Returns
    -------
    LocalGain
        With ``notes`` giving the decay rate certified by the LMI.

    Examples
    --------
    >>> g = max_decay_gain([[0.0]], [[1.0]], max_gain=10.0)
    >>> bool(-10.1 < g.abscissa < -9.9)
    True
    """
    a, c = _as_pair(A, C, subsystem)
    if not (math.isfinite(max_gain) and max_gain >= 0):
        raise InvalidOptionError(f"max_gain == {max_gain!r}, must be a finite number >= 0")
    if not (math.isfinite(tol) and tol > 0):
        raise InvalidOptionError(f"tol == {tol!r}, must be a finite number > 0")
    check_detectable(a, c, subsystem=subsystem)
    if c.shape[0] == 0:
        t0 = time.perf_counter()
        out = _finish(a, c, np.zeros((a.shape[0], 0)), "lmi", subsystem, t0)
        out.notes.append(f"no measurements: the decay rate is that of A "
                         f"({-out.abscissa:.6g})")
        return out
    syn = _synthesizer(a.shape[0], c.shape[0], Region(decay=0.0), eps, max_gain, solver)
    notes: list[str] = []
    undecided: list[float] = []

    def step(alpha: float) -> LocalGain | None:
        """A verified gain at decay ``alpha``, or None (infeasible, or undecided: then
        recorded). A solver error is never counted as infeasibility: the step is
        retried with :func:`lmi_gain`'s ladder first."""
        try:
            return syn.solve(a, c, region=Region(decay=alpha), subsystem=subsystem,
                             check=False)
        except InfeasibleError:
            return None
        except (VerificationError, SolverError) as exc:
            first = type(exc).__name__
        try:
            g = lmi_gain(a, c, decay=alpha, eps=eps, max_gain=max_gain, solver=solver,
                         subsystem=subsystem)
        except InfeasibleError:
            notes.append(f"bisection step at decay {alpha:.6g}: {first}, then infeasible "
                         "in the retry ladder")
            return None
        except (VerificationError, SolverError) as exc:
            notes.append(f"bisection step at decay {alpha:.6g} undecided ({first}, then "
                         f"{type(exc).__name__} in the retry ladder); taken as the upper "
                         "end of the bracket, which is then not proved infeasible")
            undecided.append(alpha)
            return None
        notes.append(f"bisection step at decay {alpha:.6g}: {first}; the retry ladder gave "
                     "a verified answer")
        return g

    # bracket: lo feasible, hi infeasible; the decay can never exceed
    # -min Re eig(A) + max_gain ||C|| (a crude but valid upper bound)
    lo = -float(np.max(np.linalg.eigvals(a).real)) - 1.0
    hi = float(np.max(-np.linalg.eigvals(a).real)) + max_gain * float(np.linalg.norm(c, 2)) + 1
    best = step(lo)
    if best is None:
        lo = lo - 10.0 * max(1.0, abs(lo))
        notes.append(f"no verified answer at the first bracket end; lowered it to {lo:.6g}")
        best = step(lo)
        if best is None:
            who = f"subsystem {subsystem!r}" if subsystem else "local design"
            raise VerificationError(f"{who}: maximal decay: no verified answer even at decay "
                                    f"{lo:.6g} ({'; '.join(notes)})")
    while hi - lo > tol * max(1.0, abs(lo)):
        mid = (lo + hi) / 2
        got = step(mid)
        if got is None:
            hi = mid
        else:
            best, lo = got, mid
    best.notes.extend(notes)
    best.notes.append(f"maximal decay rate {lo:.6g} certified with ||P H|| <= {max_gain:g}, "
                      f"P >= I (bisection tolerance {tol:g})")
    if undecided:
        best.notes.append(f"{len(undecided)} bisection step(s) undecided (lowest at decay "
                          f"{min(undecided):.6g}): the decay {lo:.6g} is verified, but a "
                          "faster one may exist")
    return best
