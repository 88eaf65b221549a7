"""Exact decisions from the stored data: rational closed loops and the Hurwitz test.

The float enclosures of :mod:`retro_lmi.numerics` are the fast path; they leave a
block *undecided* when the sign of ``alpha(A) + margin`` (``alpha`` the spectral
abscissa) is below the resolution of double precision: a marginal, defective or badly
conditioned eigenvalue, or an ``I - Z M`` singular to working precision. But every
stored matrix entry is a binary float, i.e. an exact rational ``p / 2^k``, so the sign
is decidable. This module decides it (python-flint, arbitrary precision rationals):

Exact closed loop
    Every float of ``A_I, L_I, W_I, Z_I, M_II`` (and ``C_I, E_I``) is converted exactly
    (``fmpq(*x.as_integer_ratio())``). ``Phi = I - Z_I M_II`` is formed exactly; an
    exactly zero ``det Phi`` is ill-posed. Otherwise ``X = Phi^-1 W_I`` by the exact
    ``fmpq_mat.solve`` and ``A_cl(I) = A_I + L_I M_II X`` (``C_cl(I) = C_I + E_I M_II X``)
    with no rounding at all (:func:`closed_loop_exact`).
Exact stability against the margin
    ``alpha(A) < -m`` (``m >= 0`` the margin, taken as the exact rational of its float)
    iff every eigenvalue of ``A + m I`` has a negative real part, i.e. iff the
    characteristic polynomial ``p(s) = det(s I - A - m I)`` is *strictly Hurwitz*. It is
    computed exactly as the (integer, monic) characteristic polynomial of the integer
    matrix ``d (A + m I)``, ``d > 0`` the common denominator (``fmpz_mat.charpoly``):
    its roots are ``d`` times those of ``p``, so their real parts have the same signs.
    Write
    ``p(s) = a_0 s^n + a_1 s^(n-1) + ... + a_n`` with ``a_0 = 1 > 0`` and let the Hurwitz
    matrix be ``H_ij = a_(2j-i)`` (``a_k = 0`` outside ``0..n``), ``Delta_k`` its leading
    principal minors.

    **Theorem (Hurwitz 1895; Routh 1877).** A real polynomial with ``a_0 > 0`` has all
    its roots in the open left half plane iff ``Delta_1 > 0, ..., Delta_n > 0``
    (Gantmacher, *The Theory of Matrices* II, ch. XV, §6; the proof goes through the
    Cauchy index of ``(a_1 s^(n-1) - a_3 s^(n-3) + ...) / (a_0 s^n - a_2 s^(n-2) + ...)``
    on the imaginary axis and Sturm chains, equivalently the Hermite-Biehler theorem).

    *Why a zero minor means "not stable".* The theorem is an equivalence, so any
    ``Delta_k <= 0`` -- zero included -- proves that ``p`` is **not** strictly Hurwitz:
    some root has ``Re >= 0``, i.e. some eigenvalue of ``A`` has ``Re >= -m`` and the
    block is UNSTABLE in the sense of :func:`~retro_lmi.numerics.classify`
    (``lower >= -margin``: an eigenvalue exactly on the shifted axis counts as
    unstable). Zeros are exactly what marginal blocks produce: ``Delta_n = a_n
    Delta_(n-1)`` and ``a_n = (-1)^n prod lambda_i`` vanishes for a root at 0, and by
    Orlando's formula ``Delta_(n-1) = (-1)^(n(n-1)/2) a_0^(n-1) prod_(i<j) (lambda_i +
    lambda_j)`` vanishes for a pair ``+- i w`` on the imaginary axis. No other tolerance
    enters: the answer is the exact sign of exact rationals.

    *How the minors are computed.* Gaussian elimination of ``H`` without row exchanges
    has the pivots ``u_k = Delta_k / Delta_(k-1)`` (``Delta_0 = 1``: the standard LU
    identity, a leading minor is the product of the leading pivots). Because of the
    Hurwitz matrix's two-row shift structure, this elimination is Routh's scheme: rows
    ``R_0 = (a_0, a_2, ...)``, ``R_1 = (a_1, a_3, ...)``,
    ``R_(k+1)[j] = R_(k-1)[j+1] - (R_(k-1)[0] / R_k[0]) R_k[j+1]``, whose first column
    is ``R_k[0] = u_k`` (Gantmacher XV §6). So ``Delta_k = Delta_(k-1) R_k[0]``, in
    ``O(n^2)`` exact operations; the scheme stops at the first ``R_k[0] <= 0`` (then
    ``Delta_k <= 0`` while ``Delta_1..Delta_(k-1) > 0``: a zero pivot is never divided
    by, and the elimination up to it needed no row exchange). It runs fraction-free on
    integers (rows scaled to ``S_k = Delta_(k-1) R_k``, exact divisions by
    ``Delta_(k-2)``, see :func:`hurwitz_minors`): no gcd is ever computed.
    :func:`hurwitz_minors` returns the minors so computed; the tests compare them with
    the determinants of the leading blocks of the explicit Hurwitz matrix.
Budget
    The exact step costs 0.01-0.1 s for a dense block of 40 float states, seconds with
    dense algebraic loops (the exact solve lengthens the denominators; see
    ``benchmarks/bench_exact.py``), and grows like ``n^4.5``. :func:`exact_seconds`
    predicts the cost of a block from its size (constants
    :data:`~retro_lmi.numerics.EXACT_COST_S`,
    :data:`~retro_lmi.numerics.EXACT_COST_POWER` and
    :data:`~retro_lmi.numerics.EXACT_COST_LOOP_FACTOR`, measured); a block with more than
    :data:`~retro_lmi.numerics.EXACT_MAX_STATES` states, or predicted to take longer
    than :data:`~retro_lmi.numerics.EXACT_BLOCK_SECONDS`, is not attempted and stays
    undecided with the reason (:func:`skip_reason`).

The module is part of the numerical policy layer: it imports numpy, python-flint and the
project's ``numerics`` only (a :class:`~retro_lmi.system.Network` is read through its
``sparse`` matrices and ``signal_indices``; the name is imported for the annotations).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import flint
import numpy as np
from numpy.typing import NDArray

from .numerics import (
    EXACT_BLOCK_SECONDS,
    EXACT_CALL_SECONDS,
    EXACT_COST_LOOP_FACTOR,
    EXACT_COST_POWER,
    EXACT_COST_S,
    EXACT_DET_MAX,
    EXACT_MAX_STATES,
    STABLE,
    UNDECIDED,
    UNSTABLE,
    AbscissaBounds,
)

if TYPE_CHECKING:  # the annotations only: the model layer is above this one
    from .system import Network

__all__ = [
    "ExactClosedLoop",
    "closed_loop_exact",
    "decide_undecided",
    "exact_det_is_zero",
    "exact_schur_stability",
    "exact_seconds",
    "exact_stability",
    "fmpq_matrix",
    "hurwitz_minors",
    "is_strictly_hurwitz",
    "skip_reason",
    "to_float",
    "within_budget",
]

FloatArray = NDArray[np.float64]


def _q(x: float) -> flint.fmpq:
    """The exact rational of a float (finite)."""
    num, den = float(x).as_integer_ratio()
    return flint.fmpq(num, den)


def fmpq_matrix(a: Any) -> flint.fmpq_mat:
    """The exact rational matrix of a float matrix (every entry converted without
    rounding: a binary float is ``p / 2^k``).

    Examples
    --------
    >>> m = fmpq_matrix(np.array([[0.1, 2.0]]))
    >>> m[0, 0] == flint.fmpq(3602879701896397, 36028797018963968), m[0, 1]
    (True, 2)
    """
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 2:
        raise ValueError(f"fmpq_matrix: a matrix is needed, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("fmpq_matrix: NaN or infinite entries have no rational value")
    r, c = arr.shape
    return flint.fmpq_mat(r, c, [_q(x) for x in arr.ravel().tolist()])


def _eye(n: int, scale: flint.fmpq | int = 1) -> flint.fmpq_mat:
    m = flint.fmpq_mat(n, n)
    for i in range(n):
        m[i, i] = scale
    return m


def to_float(m: flint.fmpq_mat) -> FloatArray:
    """A float copy of a rational matrix (rounded; for display and plain eigenvalues)."""
    r, c = m.nrows(), m.ncols()
    return np.array([float(x) for x in m.entries()], dtype=float).reshape(r, c)


def exact_det_is_zero(Z: Any, M: Any) -> bool | None:
    """Whether ``det(I - Z M) == 0`` exactly, in rational arithmetic on the given floats
    (python-flint ``fmpq_mat.det``).

    Returns None when the matrix is larger than
    :data:`~retro_lmi.numerics.EXACT_DET_MAX` (not computed).

    Examples
    --------
    >>> exact_det_is_zero(np.eye(2) / 2, np.eye(2))
    False
    >>> exact_det_is_zero(np.ones((2, 2)) / 2, np.eye(2))   # I - Z M = [[.5, -.5], [-.5, .5]]
    True
    >>> exact_det_is_zero(np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 0.0]]))
    True
    """
    Z = np.asarray(Z, dtype=float)
    M = np.asarray(M, dtype=float)
    q = Z.shape[0]
    if q == 0:
        return False
    if q > EXACT_DET_MAX:
        return None
    phi = _eye(q) - fmpq_matrix(Z) * fmpq_matrix(M)
    return bool(phi.det() == 0)


@dataclass(frozen=True)
class ExactClosedLoop:
    """The exact closed loop of one sub-network.

    Attributes
    ----------
    well_posed : bool
        ``det(I - Z_I M_II) != 0`` exactly.
    A : flint.fmpq_mat or None
        ``A_cl(I)`` (None when ill-posed).
    C : flint.fmpq_mat or None
        ``C_cl(I)`` when asked for (None otherwise, or when ill-posed).
    """

    well_posed: bool
    A: flint.fmpq_mat | None
    C: flint.fmpq_mat | None = None


def closed_loop_exact(network: Network, subset: Sequence[int], *,
                      with_output: bool = False) -> ExactClosedLoop:
    """``A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^-1 W_I`` in exact rational arithmetic.

    Parameters
    ----------
    network : Network
    subset : sequence of int
        Positions of the members (any order; the stacking order of ``subset`` is used).
    with_output : bool
        Also ``C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^-1 W_I``.

    Returns
    -------
    ExactClosedLoop
        ``well_posed`` False (and no matrices) when ``I - Z_I M_II`` is exactly
        singular.

    Examples
    --------
    A loop with ``Z = 1`` and couplings 0.5 both ways (``I - Z M`` has determinant 3/4;
    the closed loop has the eigenvalues 0 and -4/3):

    >>> from retro_lmi.system import Network, Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    >>> cl = closed_loop_exact(net, [0, 1])
    >>> cl.well_posed, cl.A.tolist()
    (True, [[-2/3, 2/3], [2/3, -2/3]])
    """
    members = [int(k) for k in subset]
    st = network.sparse

    def part(name: str, rows: Any, cols: Any) -> Any:
        return np.asarray(st[name][rows][:, cols].toarray())

    ix = network.signal_indices(members, "n")
    iv = network.signal_indices(members, "p")
    iw = network.signal_indices(members, "q")
    iy = network.signal_indices(members, "l") if with_output else None
    A = fmpq_matrix(part("A", ix, ix))
    C = None if iy is None else fmpq_matrix(part("C", iy, ix))
    if iv.size == 0 or iw.size == 0:
        return ExactClosedLoop(True, A, C)
    Msub = part("M", iv, iw)
    if not np.any(Msub):
        return ExactClosedLoop(True, A, C)
    M = fmpq_matrix(Msub)
    W = fmpq_matrix(part("W", iw, ix))
    Zsub = part("Z", iw, iv)
    if np.any(Zsub):
        phi = _eye(iw.size) - fmpq_matrix(Zsub) * M
        if phi.det() == 0:
            return ExactClosedLoop(False, None, None)
        X = phi.solve(W)
    else:
        X = W
    MX = M * X
    Acl = A + fmpq_matrix(part("L", ix, iv)) * MX
    Ccl = None
    if C is not None and iy is not None:
        Ccl = C + fmpq_matrix(part("E", iy, iv)) * MX
    return ExactClosedLoop(True, Acl, Ccl)


def hurwitz_minors(coeffs: Sequence[Any]) -> list[flint.fmpq]:
    """Leading Hurwitz determinants ``Delta_1, Delta_2, ...`` of a real polynomial,
    up to and including the first that is ``<= 0`` (all ``n`` of them when every one is
    positive), by the fraction-free form of Routh's scheme (see the module notes).

    Parameters
    ----------
    coeffs : sequence of rationals (or ints, or fmpq)
        ``a_0, a_1, ..., a_n`` (descending powers), ``a_0 > 0``.

    Returns
    -------
    list of flint.fmpq

    Notes
    -----
    The coefficients are first made integers by a positive common denominator ``D``
    (roots unchanged; ``Delta_k`` scales by ``D^k > 0``, signs unchanged; the values
    returned are those of the given coefficients). With the Routh rows scaled to
    ``S_k = Delta_(k-1) R_k`` (``S_k[0] = Delta_k``, integers: the entries of ``H``
    after ``k - 1`` steps of Bareiss elimination are minors of ``H``), the scheme reads
    ``S_2[j] = a_1 a_(2j+2) - a_0 a_(2j+3)`` and, for ``k >= 2``,
    ``S_(k+1)[j] = (S_k[0] S_(k-1)[j+1] - S_(k-1)[0] S_k[j+1]) / Delta_(k-2)``, an exact
    integer division (no gcd is ever taken: this is what makes it fast).

    Examples
    --------
    ``(s + 1)(s + 2) = s^2 + 3 s + 2``: ``Delta_1 = 3``, ``Delta_2 = 3 * 2``;
    ``s^2 + 1`` (roots ``+- i``) stops at ``Delta_1 = 0``:

    >>> [int(d) for d in hurwitz_minors([1, 3, 2])], [int(d) for d in hurwitz_minors([1, 0, 1])]
    ([3, 6], [0])
    """
    a = [_rational(c) for c in coeffs]
    if len(a) < 1 or not a[0] > 0:
        raise ValueError("hurwitz_minors: the leading coefficient must be > 0")
    den = flint.fmpz(1)
    for c in a:
        den = den.lcm(c.q)
    out = _routh_minors([(c * den).p for c in a])
    return [flint.fmpq(x, den ** (k + 1)) for k, x in enumerate(out)]


def _rational(c: Any) -> flint.fmpq:
    """An exact fmpq of an int, fmpz, fmpq, ``fractions.Fraction`` or float."""
    if isinstance(c, flint.fmpq):
        return c
    if isinstance(c, float):
        return _q(c)
    if hasattr(c, "numerator") and hasattr(c, "denominator"):
        return flint.fmpq(int(c.numerator), int(c.denominator))
    return flint.fmpq(c)


def _routh_minors(a: list[flint.fmpz]) -> list[flint.fmpz]:
    """:func:`hurwitz_minors` of an integer polynomial (``a[0] > 0``)."""
    n = len(a) - 1
    out: list[flint.fmpz] = []
    zero = flint.fmpz(0)

    def at(row: list[flint.fmpz], j: int) -> flint.fmpz:
        return row[j] if j < len(row) else zero

    s_prev = a[0::2]             # S_0 = R_0 = (a_0, a_2, ...)
    s_cur = a[1::2]              # S_1 = R_1 = (a_1, a_3, ...)
    before = flint.fmpz(1)       # Delta_(k-2) (Delta_0 = 1)
    for k in range(1, n + 1):
        d = at(s_cur, 0)         # Delta_k
        out.append(d)
        if not d > 0 or k == n:
            break
        # S_(k+1) = (Delta_k S_(k-1)[1:] - S_(k-1)[0] S_k[1:]) / Delta_(k-2)
        nxt = [(d * at(s_prev, j + 1) - s_prev[0] * at(s_cur, j + 1)) // before
               for j in range(len(s_prev) - 1)]
        if k >= 2:
            before = s_prev[0]   # Delta_(k-1): the divisor of the next step
        s_prev, s_cur = s_cur, nxt
    return out


def is_strictly_hurwitz(coeffs: Sequence[Any]) -> bool:
    """Whether every root of the real polynomial ``a_0 s^n + ... + a_n`` (``a_0 > 0``)
    has a negative real part (every Hurwitz determinant positive).

    Examples
    --------
    >>> [is_strictly_hurwitz(p) for p in ([1, 3, 2], [1, 0, 1], [1, 1, 0])]
    [True, False, False]
    """
    minors = hurwitz_minors(coeffs)
    return len(minors) == len(coeffs) - 1 and all(d > 0 for d in minors)


def exact_stability(A: flint.fmpq_mat, margin: float = 0.0, *,
                    discrete: bool = False) -> int:
    """Exact verdict of a rational matrix against the margin: :data:`STABLE` when its
    spectral abscissa is ``< -margin``, :data:`UNSTABLE` otherwise (an eigenvalue with
    real part exactly ``-margin`` is unstable, as in :func:`~retro_lmi.numerics.classify`).

    Parameters
    ----------
    A : flint.fmpq_mat
        Square.
    margin : float
        ``>= 0``; its float is taken as the exact rational.
    discrete : bool
        Discrete time: :data:`STABLE` when the spectral radius is ``< 1 - margin``
        (:func:`exact_schur_stability`).

    Returns
    -------
    int
        ``STABLE`` (1) or ``UNSTABLE`` (-1).

    Examples
    --------
    A Jordan block at -1/1024 is stable; with margin 1/1024 it is not (eigenvalue on the
    shifted axis):

    >>> J = fmpq_matrix(np.array([[-2.0**-10, 1.0], [0.0, -2.0**-10]]))
    >>> exact_stability(J), exact_stability(J, 2.0**-10)
    (1, -1)
    """
    n = A.nrows()
    if n != A.ncols():
        raise ValueError("exact_stability: a square matrix is needed")
    if n == 0:
        return STABLE
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"exact_stability: margin == {margin!r}, must be finite and >= 0")
    if discrete:
        return exact_schur_stability(A, margin)
    shifted = A + _eye(n, _q(margin)) if margin else A
    # d (A + m I) with d > 0 the common denominator is an integer matrix with the
    # eigenvalues d (lambda + m): the same signs, and an integer monic charpoly
    num, _den = shifted.numer_denom()
    coeffs = list(reversed(num.charpoly().coeffs()))   # descending, a_0 = 1
    minors = _routh_minors(coeffs)
    return STABLE if len(minors) == n and all(d > 0 for d in minors) else UNSTABLE


def exact_schur_stability(A: flint.fmpq_mat, margin: float = 0.0) -> int:
    """Exact discrete-time verdict: :data:`STABLE` when every eigenvalue of ``A`` has
    modulus ``< r = 1 - margin`` (``r`` the exact rational of the float), else
    :data:`UNSTABLE` (an eigenvalue exactly on the circle ``|z| = r`` is unstable).

    The disk is mapped to the left half plane: with ``p(z) = det(z I - A)`` of degree
    ``n``, ``z = r (1 + s) / (1 - s)`` maps ``|z| < r`` onto ``Re s < 0`` (``|1 + s| <
    |1 - s|``), and

    ``q(s) = (1 - s)^n p(r (1 + s) / (1 - s)) = sum_k c_k r^k (1 + s)^k (1 - s)^(n-k)``

    (``p(z) = sum_k c_k z^k``) is a real polynomial whose roots are the images of the
    roots of ``p``. Its coefficient of ``s^n`` is ``(-1)^n p(-r)``: when it is zero,
    ``-r`` is an eigenvalue (on the circle: unstable); otherwise ``q`` has degree ``n``,
    its ``n`` roots are the images of the ``n`` eigenvalues, and ``A`` is stable iff
    ``q`` (sign normalised) is strictly Hurwitz, decided exactly by the Routh scheme of
    :func:`exact_stability`. No tolerance enters.

    Parameters
    ----------
    A : flint.fmpq_mat
    margin : float
        ``0 <= margin``; ``margin >= 1`` leaves no disk: unstable.

    Returns
    -------
    int

    Examples
    --------
    A Jordan block at 1023/1024 is stable; at modulus 1, or with margin 1/1024, not:

    >>> J = fmpq_matrix(np.array([[1 - 2.0**-10, 1.0], [0.0, 1 - 2.0**-10]]))
    >>> exact_schur_stability(J), exact_schur_stability(J, 2.0**-10)
    (1, -1)
    >>> exact_schur_stability(fmpq_matrix(np.array([[0.0, -1.0], [1.0, 0.0]])))
    -1
    """
    n = A.nrows()
    if n == 0:
        return STABLE
    r = flint.fmpq(1) - _q(margin)
    if r <= 0:
        return UNSTABLE
    c = A.charpoly().coeffs()   # ascending: p(z) = sum_k c[k] z^k
    one_plus = flint.fmpq_poly([1, 1])
    one_minus = flint.fmpq_poly([1, -1])
    q = flint.fmpq_poly([0])
    rk = flint.fmpq(1)
    for k in range(n + 1):
        q += c[k] * rk * one_plus**k * one_minus ** (n - k)
        rk *= r
    if q.degree() < n:
        return UNSTABLE   # -r is an eigenvalue: on the circle
    if q.coeffs()[n] < 0:
        q = -q
    ints = list(reversed(q.numer().coeffs()))   # descending integers, a_0 > 0
    minors = _routh_minors(ints)
    return STABLE if len(minors) == n and all(d > 0 for d in minors) else UNSTABLE


def exact_seconds(states: int, loops: bool = False) -> float:
    """Predicted seconds of the exact step on a block of ``states`` states (forming the
    rational closed loop, its characteristic polynomial and the Hurwitz determinants),
    from the cost model ``EXACT_COST_S * states ** EXACT_COST_POWER`` (times
    ``EXACT_COST_LOOP_FACTOR`` with algebraic loops) measured by
    ``benchmarks/bench_exact.py``.

    Examples
    --------
    >>> exact_seconds(8) < exact_seconds(40) < exact_seconds(40, loops=True)
    True
    """
    t = EXACT_COST_S * max(int(states), 1) ** EXACT_COST_POWER
    return float(t * (EXACT_COST_LOOP_FACTOR if loops else 1.0))


def skip_reason(states: int, seconds: float) -> str:
    """The reason given for a block the exact step does not attempt.

    Examples
    --------
    >>> skip_reason(120, 40.0)
    'exact step: block of 120 states would need about 40 s (limit 10 s)'
    >>> skip_reason(250, 5.0)
    'exact step: block of 250 states would need about 5 s (limit 200 states)'
    >>> skip_reason(8, 2.0).startswith("exact step: the blocks of 8 states left open")
    True
    """
    if states <= EXACT_MAX_STATES and seconds <= EXACT_BLOCK_SECONDS:
        return (f"exact step: the blocks of {states} states left open after "
                f"{EXACT_CALL_SECONDS:g} s in one batch would need about {seconds:.2g} s "
                f"more (limit {EXACT_CALL_SECONDS:g} s per batch)")
    limit = (f"{EXACT_MAX_STATES} states" if states > EXACT_MAX_STATES
             else f"{EXACT_BLOCK_SECONDS:g} s")
    return f"exact step: block of {states} states would need about {seconds:.2g} s " \
        f"(limit {limit})"


def within_budget(states: int, loops: bool = False) -> bool:
    """Whether a block of ``states`` states is attempted by the exact step
    (:data:`~retro_lmi.numerics.EXACT_MAX_STATES`,
    :data:`~retro_lmi.numerics.EXACT_BLOCK_SECONDS`)."""
    return states <= EXACT_MAX_STATES and \
        exact_seconds(states, loops) <= EXACT_BLOCK_SECONDS


def decide_undecided(bounds: AbscissaBounds, margin: float,
                     matrix_of: Callable[[int], flint.fmpq_mat | None], *,
                     eligible: NDArray[np.bool_] | None = None,
                     states: int | None = None, loops: bool = False,
                     discrete: bool = False) -> AbscissaBounds:
    """The exact step on the blocks the float enclosures left undecided.

    Parameters
    ----------
    bounds : AbscissaBounds
        The float enclosures of a stack of ``b`` blocks.
    margin : float
        Stable means abscissa ``< -margin``.
    matrix_of : callable
        ``matrix_of(r)``: the exact rational matrix of block ``r`` (None: it cannot be
        formed, e.g. an exactly singular ``I - Z M``; the block stays undecided).
    eligible : bool array (b,), optional
        Blocks that may be decided (default all; ill-posed blocks are not).
    states : int, optional
        Size of the blocks (all blocks of a stack share it); default: each matrix's
        size (then the budget is checked after forming it).
    loops : bool
        The blocks are formed through ``(I - Z_I M_II)^-1`` (the dearer cost model).
    discrete : bool
        Discrete-time blocks: the bounds are of ``rho - 1``
        (:func:`~retro_lmi.numerics.radius_bounds`) and the exact verdict is
        :func:`exact_schur_stability`.

    Returns
    -------
    AbscissaBounds
        A copy with ``exact`` (the exact verdict per block, ``UNDECIDED`` where none was
        made), ``exact_margin = margin`` and ``exact_skipped`` (``(states, seconds)`` of
        the largest block over budget) set; the enclosures of exactly decided blocks are
        tightened to ``upper = min(upper, -margin)`` (stable) or
        ``lower = max(lower, -margin)`` (unstable), and a missing computed value is
        replaced by the plain eigenvalues of the exact matrix rounded to floats.
        Unchanged (the same object) when no block is undecided.
    """
    code = bounds.classify(margin)
    todo = code == UNDECIDED
    if eligible is not None:
        todo &= np.asarray(eligible, dtype=bool)
    idx = np.nonzero(todo)[0]
    if idx.size == 0:
        return bounds
    nb = code.shape[0]
    fresh = bounds.exact is None or bounds.exact_margin != float(margin)
    # verdicts decided for another margin are not carried over (classify could misread
    # them against the new one); the enclosures they tightened stay valid
    exact = np.full(nb, UNDECIDED, dtype=np.int8) if fresh or bounds.exact is None \
        else bounds.exact.copy()
    value, lower, upper = bounds.value.copy(), bounds.lower.copy(), bounds.upper.copy()
    skipped = bounds.exact_skipped
    if states is not None and not within_budget(states, loops):
        skipped = _larger(skipped, (int(states), exact_seconds(states, loops)))
        return replace(bounds, exact=exact, exact_margin=float(margin),
                       exact_skipped=skipped)
    t0 = time.perf_counter()
    for pos, r in enumerate(idx.tolist()):
        if time.perf_counter() - t0 > EXACT_CALL_SECONDS:
            # the rest of this batch stays undecided: their predicted time in all
            left = idx.size - pos
            skipped = _larger(skipped, (int(states or 0), left * exact_seconds(
                int(states or 1), loops)))
            break
        m = matrix_of(r)
        if m is None:
            continue
        n = m.nrows()
        if states is None and not within_budget(n, loops):
            skipped = _larger(skipped, (n, exact_seconds(n, loops)))
            continue
        verdict = exact_stability(m, margin, discrete=discrete)
        exact[r] = verdict
        if verdict == STABLE:
            upper[r] = min(upper[r], -margin)
        else:
            lower[r] = max(lower[r], -margin)
        if not math.isfinite(value[r]) and n:
            eig = np.linalg.eigvals(to_float(m))
            value[r] = float(np.abs(eig).max() - 1.0 if discrete else eig.real.max())
    return replace(bounds, value=value, lower=lower, upper=upper, exact=exact,
                   exact_margin=float(margin), exact_skipped=skipped)


def _larger(a: tuple[int, float] | None, b: tuple[int, float]) -> tuple[int, float]:
    return b if a is None or b > a else a

