"""The one numerical policy of retro_lmi: tolerances, margins, conditioning, verdicts.

Every tolerance the package uses lives here, and every other module imports it
(python-control keeps its defaults in one registry, cvxpy its tolerances in
``settings.py``; this is retro_lmi's). The rules:

Three answers
    A sign is *decided* only when the arithmetic decides it. Every spectral abscissa
    comes with an interval ``[lower, upper]`` that contains the exact abscissa of the
    exact matrix (up to the rounding made in computing the bound itself). A block is
    **stable** when ``upper < -margin``, **unstable** when ``lower >= -margin``, and
    **undecided** otherwise. ``margin`` is the user's decay requirement (absolute,
    default 0: "stable" is "Hurwitz").
Error radius of a block
    A computed matrix ``A_hat`` differs from the exact one by the formation error
    (``A_cl(I)`` is a product and a solve), and the QR algorithm returns the exact
    eigenvalues of ``A_hat + E`` with ``||E|| <= c d eps ||A||``. Both are covered by
    ``err = EIG_BACKWARD_FACTOR * d * EPS * scale`` with ``scale`` the norm of the block
    (or the larger formation scale the caller passes: ``||A|| + ||L|| ||M|| ||Phi^-1 W||``).
Bounds on the abscissa
    *Numerical abscissa* (cheap, rigorous): ``alpha(A) <= lambda_max((A + A^T) / 2)``.
    *Henrici* (blocks up to :data:`HENRICI_MAX_DIM`, eigenvalues only): every
    eigenvalue of the exact matrix is within ``max(theta, theta^(1/d))`` of a computed
    one, ``theta = err sum_{k<d} dep^k``, ``dep`` the departure from normality.
    *Schur form* (every larger block, and the small ones Henrici leaves open; no
    eigenvector): LAPACK ``dgees`` without Schur vectors gives the real Schur form
    ``T`` at the cost of the eigenvalues. The QR algorithm is backward stable, so the
    exact matrix is ``Q (T + F) Q^T`` with ``Q`` orthogonal and ``||F|| <= err``. On a
    line ``Re z = u``, ``sigma_min(zI - T) >= 1 / ||K^-1||_2`` for the comparison matrix
    ``K`` of ``T`` (the distances of the diagonal blocks from the line, minus the norms
    of the blocks above them: an M-matrix, whose inverse is bounded from two triangular
    solves and their residuals). When ``err ||K^-1||_2 < 1`` no eigenvalue crosses the
    line between ``T`` and the exact matrix: the number right of it is read off the
    diagonal of ``T``. None: ``alpha(A) < u`` (stable for ``u <= -margin``); some:
    ``alpha(A) > u`` (unstable for ``u >= -margin``). The lines are placed between the
    computed abscissa and ``-margin``, the tightest that passes gives the bound
    (:func:`_schur_count` gives the proof, rounding included). This tier decides the
    blocks of random networks with a few matrix-vector products on top of the
    eigenvalues (``benchmarks/bench_enclosure.py``).
    *Bauer-Fike* (rigorous, a posteriori; where the Schur form cannot decide): with the
    computed eigen decomposition ``V diag(lambda) V^-1`` and its residual
    ``F = A - V diag(lambda) V^-1``, every eigenvalue of ``A`` lies within
    ``rho = kappa_F(V) (||F||_F + err)`` of a computed one, and every connected component
    of those discs holds at least one true eigenvalue. Hence
    ``alpha(A) <= max Re lambda + rho`` and ``alpha(A) >= min_{j in C} Re lambda_j - rho``
    for the component ``C`` of the rightmost computed eigenvalue. Defective and nearly
    defective blocks get a large ``kappa(V)``, hence a wide interval: an honest
    "undecided" rather than a wrong sign. Per-eigenvalue condition numbers
    ``||y_i|| ||x_i|| / |y_i^* x_i|`` are reported as the conditioning estimate.
    Where a lower bound is finite, ``max(value - lower, upper - value)`` is an error
    radius of the computed eigenvalues (Henrici's or Bauer-Fike's).
Discrete time
    A discrete-time block (``x[k+1] = A x[k]``) is stable when its spectral radius is
    ``< 1 - margin``: the margin is a contraction requirement (each step shrinks the
    slowest mode by at least the factor ``1 - margin``). Its enclosure is of
    ``rho(A) - 1`` (:func:`radius_bounds`: Henrici's inclusion discs around the computed
    eigenvalues and the spectral norm as screens, then the Schur form on circles
    ``|z| = r`` instead of lines: the same comparison matrix, with the distances of the
    diagonal blocks from the circle, bounded on the whole circle; Bauer-Fike last), so
    that the verdict rule above, and every margin, read the same in both time bases; the
    exact step decides what the enclosures leave open
    (:func:`retro_lmi.exact.exact_stability` with ``discrete=True``).
Well-posedness
    ``I - Z_I M_II`` is invertible *by structure* when the channel graph of the pattern
    of ``Z_I M_II`` is acyclic (the matrix is unit triangular after a permutation: its
    determinant is 1, whatever the values). Otherwise its singular values decide:
    ``sigma_min > SINGULAR_FACTOR * q * EPS * sigma_max`` proves it invertible; below
    that, or below :data:`WELL_POSED_RTOL` whichever is larger, the determinant is
    computed exactly in rational arithmetic from the given floats (python-flint, up to
    :data:`EXACT_DET_MAX` channels): zero is ill-posed, nonzero is well-posed, and the
    conditioning ``1 / rcond`` widens the abscissa interval of the block.
Exact step
    The stored floats are exact rationals, so a block the enclosures leave undecided is
    decided by :mod:`retro_lmi.exact` (rational closed loop, characteristic polynomial,
    Hurwitz determinants) within the budget :data:`EXACT_MAX_STATES`,
    :data:`EXACT_BLOCK_SECONDS` and the cost model :data:`EXACT_COST_S`,
    :data:`EXACT_COST_POWER`; its verdicts ride in :attr:`AbscissaBounds.exact`, which
    :meth:`AbscissaBounds.classify` honours.
LMI re-checks
    A solver answer is accepted only when its inequalities hold in numpy with a margin
    relative to the scale of the matrices (:func:`lmi_holds`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CERTIFICATE_MARGIN_FRACTION",
    "CONTINUOUS_ONLY",
    "DECAY_BISECTION_RTOL",
    "DEFAULT_MARGIN",
    "EIG_BACKWARD_FACTOR",
    "EPS",
    "EXACT_BLOCK_SECONDS",
    "EXACT_CALL_SECONDS",
    "EXACT_COST_LOOP_FACTOR",
    "EXACT_COST_POWER",
    "EXACT_COST_S",
    "EXACT_DET_MAX",
    "EXACT_MAX_STATES",
    "HENRICI_MAX_DIM",
    "FAILS",
    "HOLDS",
    "LMI_EPS",
    "LMI_RTOL",
    "LOCAL_DECAY_BISECTION_RTOL",
    "MAX_INPUT_MAGNITUDE",
    "PBH_RTOL",
    "PSD_RTOL",
    "REALIZATION_RTOL",
    "RICCATI_RTOL",
    "SCS_EPS",
    "SINGULAR_FACTOR",
    "STABLE",
    "UNDECIDED",
    "UNDECIDED_TEXT",
    "UNSTABLE",
    "VERDICTS",
    "WELL_POSED_RTOL",
    "AbscissaBounds",
    "abscissa_bounds",
    "classify",
    "growth_bounds",
    "radius_bounds",
    "input_magnitude_problem",
    "lmi_holds",
    "lmi_tolerance",
    "singular_rtol",
    "structurally_invertible",
]

FloatArray = NDArray[np.float64]

#: Machine epsilon of float64.
EPS = float(np.finfo(float).eps)
#: Largest magnitude of a number read from an input (a system, gains or noise file, a
#: grid's parameters): an absolute overflow guard, relative to nothing. Every product
#: and norm of two entries must stay finite in float64, so ``x * x`` may not overflow:
#: ``|x| <= sqrt(float64 max)`` (about 1.34e154). A larger entry is bad input.
MAX_INPUT_MAGNITUDE = math.sqrt(float(np.finfo(float).max))
#: Backward error of the eigenvalue and formation steps: ``||E|| <= factor d EPS scale``.
EIG_BACKWARD_FACTOR = 10.0
#: Why a continuous-time certificate (a Lyapunov or dissipativity inequality in
#: ``A^T P + P A``) does not apply to a discrete-time network.
CONTINUOUS_ONLY = ("continuous-time certificate (A^T P + P A < 0): not for a discrete-time "
                   "network; the exact check and the block-diagonal Stein certificate "
                   "decide it")
#: Default decay requirement: stable means abscissa ``< -margin`` (absolute).
DEFAULT_MARGIN = 0.0
#: ``I - Z_I M_II`` counts as numerically singular when
#: ``sigma_min <= SINGULAR_FACTOR * q * EPS * sigma_max`` (then the exact determinant decides).
SINGULAR_FACTOR = 10.0
#: Below this ``sigma_min / sigma_max`` of ``I - Z_I M_II`` (and no structure settling
#: it), invertibility is decided by the exact determinant instead of the singular values.
WELL_POSED_RTOL = 1e-10
#: Henrici's eigenvalue bound (eigenvalues only, no eigenvectors) is tried first on
#: blocks up to this size; its ``theta^(1/d)`` term makes it weak for larger ones.
HENRICI_MAX_DIM = 8
#: Exact rational determinants (python-flint ``fmpq_mat.det``) are computed up to this
#: many channels (was 40 with Fractions). Measured on dense random ``I - Z M``: 0.01 s
#: for 40 channels, 0.2 s for 100, 0.7 s for 200, 5 s for 400.
EXACT_DET_MAX = 200
# --- exact step (issue 20): :mod:`retro_lmi.exact` decides the blocks the float
# enclosures leave open, in rational arithmetic on the stored floats
#: Largest block (states) the exact step attempts, whatever the cost model predicts.
EXACT_MAX_STATES = 200
#: Largest predicted time (seconds) of the exact step on one block.
EXACT_BLOCK_SECONDS = 10.0
#: Cost model of the exact step: ``EXACT_COST_S * states ** EXACT_COST_POWER`` seconds,
#: times :data:`EXACT_COST_LOOP_FACTOR` when ``I - Z_I M_II`` must be solved. Measured
#: by ``benchmarks/bench_exact.py`` on near-marginal dense float blocks (the slowest
#: family: every Hurwitz determinant is computed) on a busy 2-core machine: 0.08 s at
#: 40 states, 1.4 s at 80, 8.6 s at 120 (a fit ``~ n^4.3``; the model rounds up).
EXACT_COST_S = 5e-9
EXACT_COST_POWER = 4.5
#: With algebraic loops the exact solve makes the denominators long: near-marginal
#: blocks with dense loops (``q = n`` channels, the worst case) took 0.17 s at 16
#: states, 1.3 s at 24, 4.5 s at 32, 15 s at 40: 130-190 times the plain cost.
EXACT_COST_LOOP_FACTOR = 200.0
#: One call of the exact step (one batch of equally sized blocks) stops attempting blocks
#: after this many seconds; the rest stay undecided with the reason (so that the exact
#: step cannot run far past the route's budget, which is checked between batches).
EXACT_CALL_SECONDS = 30.0
# --- end exact step
#: LMI re-checks: a strict inequality ``S < 0`` holds when ``max eig S <= -LMI_RTOL * scale``.
LMI_RTOL = 1e-9
#: Detectability (PBH): ``[A - lambda I; C]`` counts as rank deficient when its smallest
#: singular value is ``<= PBH_RTOL * max(1, ||A||_2, ||C||_2)`` (a gain seeing that mode
#: would need a norm of order ``1 / PBH_RTOL``).
PBH_RTOL = 1e-9
#: Minimal realisation of a transfer function (:mod:`retro_lmi.system.transfer`): a
#: Krylov direction is new when its singular value exceeds
#: ``REALIZATION_RTOL * max(1, ||A||_2, ||B||_2)`` (the same scale as :data:`PBH_RTOL`).
REALIZATION_RTOL = 1e-9
#: Strictness margin written into the observer LMIs (``X < 0`` as ``X <= -LMI_EPS I``,
#: with ``P >= I``). Measured on 300 random order-2 subsystems: with 1e-6, 7 % of the
#: CLARABEL answers failed the numpy re-check; with 1e-3, none did.
LMI_EPS = 1e-3
#: SCS accuracy (``eps_abs = eps_rel``) of the solver fallbacks.
SCS_EPS = 1e-9
#: The decay-rate bisections of the network LMI designs stop when the bracket is shorter
#: than ``DECAY_BISECTION_RTOL * max(1, |alpha|)``.
DECAY_BISECTION_RTOL = 1e-2
#: The same for the local maximal-decay bisection (one small LMI per step).
LOCAL_DECAY_BISECTION_RTOL = 1e-3
#: Batched Riccati answers: relative residual of the Riccati equation and relative
#: imaginary part of the solution accepted without the scipy re-solve.
RICCATI_RTOL = 1e-8
#: A symmetric matrix (an LQR weight, a Riccati solution) counts as positive
#: semidefinite when ``lambda_min >= -PSD_RTOL * max(1, ||X||)``.
PSD_RTOL = 1e-10

#: A block of a structured matrix counts as zero when its norm is below this times the
#: norm of the matrix (the eq. 6 structure check, the retrofit condition).
BLOCK_ZERO_RTOL = 1e-10

# --- pattern certificate (issue 13)
#: A Lyapunov-type certificate (the pattern certificate) holds when its numpy re-check
#: keeps this fraction of the requested margins: ``P >= frac I`` for the normalisation
#: ``P >= I`` and ``max eig < -frac eps`` for cones written ``<= -eps I`` (as
#: :func:`~retro_lmi.resilience.lyapunov_certificate` does with its literal 0.5).
CERTIFICATE_MARGIN_FRACTION = 0.5

#: Per-block verdict codes.
STABLE, UNDECIDED, UNSTABLE = 1, 0, -1
#: The three answers of every check.
HOLDS, FAILS, UNDECIDED_TEXT = "holds", "fails", "undecided"
VERDICTS = (HOLDS, FAILS, UNDECIDED_TEXT)

#: Largest PSD cone (states) that is ever solved without CLARABEL's chordal
#: decomposition: without it CLARABEL holds the cone's svec x svec block dense
#: (d = 120: 7,260^2 doubles, 0.4 GB; d = 400: 45 GB, an allocation failure that aborts
#: the process). A fallback without the decomposition is skipped above this size.
DENSE_CONE_MAX_STATES = 120
#: Symmetric matrices up to this size get their largest eigenvalue from a dense
#: ``eigvalsh`` (2,000 states: ~1 s); larger ones from ARPACK and a Cholesky check
#: (ARPACK needed 800,000 iterations, 140 s, on a tree of 1,000 order-2 subsystems whose
#: Lyapunov matrix has clustered eigenvalues).
DENSE_EIG_MAX_STATES = 3000

# --- search (issue 13): caps and thresholds of the certificate-guided search
#: A strongly connected component with at most this many strongly connected subsets is
#: decided by exact enumeration (no certificate).
SEARCH_EXACT_SUBSETS = 4096
#: Local hardness test: neighbourhoods of at most this many subsystems (a larger
#: closed neighbourhood keeps the subsystem and its strongest neighbours).
SEARCH_LOCAL_SIZE = 6
#: Largest hard cluster handed to the pattern certificate (2^size patterns each).
SEARCH_MAX_CLUSTER = 8
#: Rounds in which the search grows each cluster by its most strongly coupled neighbour
#: when the pattern certificate with the minimal hard cores fails.
SEARCH_GROW_ROUNDS = 3
#: A branch-and-bound node (F, S) is enumerated exactly when ``|S \ F|`` is at most this.
SEARCH_NODE_FREE = 10
#: A witness is minimised by enumerating its strongly connected subsets when it has at
#: most this many members.
SEARCH_WITNESS_SIZE = 18
#: "Smallest unstable proved": at most this many strongly connected subsets of the
#: smaller sizes are enumerated over the whole network.
SEARCH_SMALLEST_CAP = 200_000
#: Steps of greedy growth of a near-unstable set (best candidate / witness hunt).
SEARCH_GROW_STEPS = 8
#: Default bisection steps on the decay rate for the certified margin.
SEARCH_MARGIN_STEPS = 6
#: Sets with more states than this are screened by their plain eigenvalues before the
#: rigorous enclosure (eigenvectors and their inverse: ~250 s for 2,000 states on a busy
#: 2-core machine); only a screen above ``-SEARCH_SCREEN_SLACK * ||A||_1`` is enclosed.
#: The screen never decides "stable": such a set is covered by a certificate or by
#: the enumeration of the node that contains it.
SEARCH_SCREEN_STATES = 400
SEARCH_SCREEN_SLACK = 1e-6
#: Seconds between two checkpoint writes of the search.
SEARCH_CHECKPOINT_SECONDS = 2.0
# --- end search


def input_magnitude_problem(x: float) -> str | None:
    """Why the input number ``x`` cannot be computed with (None when it can): not
    finite, or larger in magnitude than :data:`MAX_INPUT_MAGNITUDE`.

    >>> input_magnitude_problem(1e300)
    'is too large (|x| > 1.3e+154: its square overflows float64)'
    >>> input_magnitude_problem(float("nan")), input_magnitude_problem(-2.5)
    ('is not finite (as a float)', None)
    """
    if not math.isfinite(x):
        return "is not finite (as a float)"
    if abs(x) > MAX_INPUT_MAGNITUDE:
        return (f"is too large (|x| > {MAX_INPUT_MAGNITUDE:.2g}: its square overflows "
                "float64)")
    return None


def singular_rtol(q: int) -> float:
    """Threshold on ``sigma_min / sigma_max`` below which a ``q x q`` matrix is
    numerically singular (then :func:`retro_lmi.exact.exact_det_is_zero` decides).

    Examples
    --------
    >>> singular_rtol(2) < 1e-14
    True
    """
    return SINGULAR_FACTOR * max(q, 1) * EPS


def lmi_tolerance(scale: float) -> float:
    """Margin by which a strict LMI must hold in the numpy re-check, for matrices of
    norm ``scale``.

    Examples
    --------
    >>> lmi_tolerance(1e3) == LMI_RTOL * 1e3
    True
    """
    return LMI_RTOL * max(float(scale), 1.0)


def lmi_holds(S: Any, *, scale: float | None = None, required: float = 0.0
              ) -> tuple[bool, float]:
    """Re-check of a strict LMI ``S < -required I`` in numpy.

    Parameters
    ----------
    S : array (symmetric part is taken)
    scale : float, optional
        Scale of the data the LMI was built from (default ``||S||_F``).
    required : float
        Requested margin (``>= 0``).

    Returns
    -------
    (bool, float)
        Whether ``max eig(sym S) < -required - lmi_tolerance(scale)``, and that largest
        eigenvalue.

    Examples
    --------
    >>> lmi_holds(-np.eye(2))
    (True, -1.0)
    >>> lmi_holds(np.diag([-1.0, 0.0]))[0]
    False
    """
    S = np.asarray(S, dtype=float)
    if S.size == 0:
        return True, -math.inf
    sy = (S + S.T) / 2
    top = float(np.linalg.eigvalsh(sy)[-1])
    sc = float(np.linalg.norm(sy)) if scale is None else float(scale)
    return bool(top < -required - lmi_tolerance(sc)), top


def structurally_invertible(z_pattern: NDArray[np.bool_], m_pattern: NDArray[np.bool_]
                            ) -> bool:
    """Whether ``I - Z M`` is invertible by structure alone.

    The pattern of ``Z M`` (boolean product, so no value can cancel) defines a graph on
    the interconnection channels; when it has no cycle (self-loops included), ``Z M`` is
    nilpotent and ``I - Z M`` is unit triangular after a permutation, with determinant 1.

    Examples
    --------
    >>> z = np.array([[False, True], [False, False]])
    >>> structurally_invertible(z, np.eye(2, dtype=bool))
    True
    >>> structurally_invertible(np.ones((1, 1), bool), np.ones((1, 1), bool))
    False
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    zm = sp.csr_matrix(sp.csr_matrix(z_pattern, dtype=np.int64)
                       @ sp.csr_matrix(m_pattern, dtype=np.int64))
    q = zm.shape[0]
    if q == 0:
        return True
    # nilpotent pattern <=> the channel graph has no cycle: no self-loop and every
    # strongly connected component a single channel
    if np.any(zm.diagonal() != 0):
        return False
    n_comp, _ = connected_components(zm, directed=True, connection="strong")
    return bool(n_comp == q)


@dataclass(frozen=True)
class AbscissaBounds:
    """Spectral abscissas of a stack of matrices with rigorous enclosures.

    Attributes
    ----------
    value : ndarray (b,)
        Computed abscissa ``max Re lambda`` (``-inf`` for empty matrices).
    lower, upper : ndarray (b,)
        ``lower <= alpha(A) <= upper`` for the exact matrix (see the module notes);
        ``lower`` is ``-inf`` where the cheap screen already proved ``upper`` small.
    condition : ndarray (b,)
        Conditioning estimate: the largest eigenvalue condition number of the block (1
        where the screen decided; ``inf`` for a numerically singular eigenvector basis).
    exact : int8 array (b,) or None
        Verdicts of the exact step (:mod:`retro_lmi.exact`) against ``exact_margin``:
        ``STABLE`` (abscissa ``< -exact_margin``), ``UNSTABLE`` (``>= -exact_margin``) or
        ``UNDECIDED`` (not decided exactly). None: the exact step did not run.
    exact_margin : float or None
        The margin the exact verdicts were decided for.
    exact_skipped : (int, float) or None
        ``(states, predicted seconds)`` of the largest block the exact step did not
        attempt because it was over its budget (see :func:`retro_lmi.exact.skip_reason`).
    """

    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    condition: FloatArray
    exact: NDArray[np.int8] | None = None
    exact_margin: float | None = None
    exact_skipped: tuple[int, float] | None = None

    def classify(self, margin: float = DEFAULT_MARGIN) -> NDArray[np.int8]:
        """Per-block verdict: :data:`STABLE`, :data:`UNSTABLE` or :data:`UNDECIDED`.

        The enclosures decide first; exact verdicts then decide what they leave open:
        stable at ``exact_margin`` is stable at every ``margin <= exact_margin``,
        unstable at ``exact_margin`` is unstable at every ``margin >= exact_margin``.
        """
        out = classify(self.lower, self.upper, margin)
        if self.exact is not None and self.exact_margin is not None:
            open_ = out == UNDECIDED
            if margin <= self.exact_margin:
                out[open_ & (self.exact == STABLE)] = STABLE
            if margin >= self.exact_margin:
                out[open_ & (self.exact == UNSTABLE)] = UNSTABLE
        return out


def classify(lower: Any, upper: Any, margin: float = DEFAULT_MARGIN) -> NDArray[np.int8]:
    """Verdict codes from abscissa enclosures: stable when ``upper < -margin``,
    unstable when ``lower >= -margin``, undecided otherwise (and for NaN).

    Examples
    --------
    >>> classify(np.array([-2.0, 0.5, -1e-3]), np.array([-1.0, 1.0, 1e-3])).tolist()
    [1, -1, 0]
    """
    lo = np.asarray(lower, dtype=float)
    up = np.asarray(upper, dtype=float)
    out = np.zeros(lo.shape, dtype=np.int8)
    out[up < -margin] = STABLE
    out[lo >= -margin] = UNSTABLE
    return out


def _frob(stack: NDArray[Any]) -> FloatArray:
    """Frobenius norms of a stack (``inf`` where the entries overflow when squared)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(np.sqrt(np.sum(np.abs(stack) ** 2, axis=(-2, -1))), dtype=float)


#: Tier counts of :func:`abscissa_bounds` and of :func:`radius_bounds` (its tiers prefixed
#: ``radius_``) (a benchmark sets a ``Counter`` here; None: not counted).
_TIER_COUNTS: Any = None


def _count(tier: str, n: int) -> None:
    """Add ``n`` blocks decided by ``tier`` to :data:`_TIER_COUNTS` (when counting)."""
    if _TIER_COUNTS is not None and n:
        _TIER_COUNTS[tier] += int(n)


def _prepared(stack: FloatArray, scale: FloatArray | None, who: str
              ) -> AbscissaBounds | tuple[FloatArray, int, int, FloatArray, FloatArray,
                                          FloatArray]:
    """The stack as floats, its sizes, norms, data scales and error radii; for an empty
    stack (or empty matrices) the bounds themselves (``-inf``: nothing to be unstable)."""
    stack = np.asarray(stack, dtype=float)
    nb = stack.shape[0]
    d = stack.shape[-1] if stack.ndim == 3 else 0
    if nb == 0 or d == 0:
        empty = np.full(nb, -np.inf)
        return AbscissaBounds(empty, empty.copy(), empty.copy(), np.ones(nb))
    if not np.all(np.isfinite(stack)):
        raise ValueError(f"{who}: the matrices hold NaN or infinite entries")
    norm = _frob(stack)
    sc = norm if scale is None else np.maximum(norm, np.asarray(scale, dtype=float))
    return stack, nb, d, norm, sc, EIG_BACKWARD_FACTOR * d * EPS * sc


def abscissa_bounds(stack: FloatArray, scale: FloatArray | None = None, *,
                    margin: float = DEFAULT_MARGIN) -> AbscissaBounds:
    """Spectral abscissa of each matrix of a ``(b, d, d)`` stack, with an enclosure.

    Parameters
    ----------
    stack : ndarray (b, d, d)
    scale : ndarray (b,), optional
        Scale of the data the matrices were formed from (default: their Frobenius
        norms); the error radius is ``EIG_BACKWARD_FACTOR * d * EPS * scale``.
    margin : float
        The verdicts to decide (stable: abscissa ``< -margin``): the Schur tier tests
        lines between the computed abscissa and ``-margin``, and only the blocks it
        leaves open take the eigenvector step (Bauer-Fike).

    Returns
    -------
    AbscissaBounds

    Examples
    --------
    A defective block (a Jordan block at -0.002) and a non-normal stable one:

    >>> jordan = np.array([[-0.002, 1.0], [0.0, -0.002]])
    >>> b = abscissa_bounds(np.stack([jordan, -np.eye(2)]))
    >>> b.classify().tolist()
    [1, 1]
    >>> bool(b.lower[0] <= -0.002 <= b.upper[0])
    True
    """
    prep = _prepared(stack, scale, "abscissa_bounds")
    if isinstance(prep, AbscissaBounds):
        return prep
    stack, nb, d, norm, sc, err = prep
    lam = np.empty((nb, d), dtype=complex)
    value = np.full(nb, np.nan)
    upper = np.full(nb, np.inf)
    lower = np.full(nb, -np.inf)
    rad = np.full(nb, np.inf)
    cond = np.ones(nb)
    decided = np.zeros(nb, dtype=bool)
    if d <= HENRICI_MAX_DIM:
        # small blocks: eigenvalues with Henrici's bound from the departure from
        # normality decide most; the numerical abscissa helps the rest
        lam[:] = np.linalg.eigvals(stack)
        value[:] = lam.real.max(axis=-1)
        rad[:] = _henrici(lam, norm, sc, err, d)
        upper[:] = value + rad
        decided = (upper < -margin) | (value - rad >= -margin)
        _count("henrici", int(decided.sum()))
        rest = np.nonzero(~decided)[0]
        if rest.size:
            upper[rest] = np.minimum(upper[rest], _numerical_abscissa(stack[rest], err[rest]))
            decided[rest] = upper[rest] < -margin
            _count("numerical", int(decided[rest].sum()))
    # the Schur form without Schur vectors (the cost of the eigenvalues) and the
    # comparison matrix of its triangular factor: no eigenvector
    rest = np.nonzero(~decided)[0]
    if rest.size:
        T, lam_s, formed = _schur_forms(stack[rest])
        if d > HENRICI_MAX_DIM:
            lam[rest] = lam_s
            value[rest] = np.where(formed, lam_s.real.max(axis=-1), np.nan)
        code, bound = _schur_tier(T, formed, value[rest], err[rest], margin)
        stable, unstable = rest[code == STABLE], rest[code == UNSTABLE]
        upper[stable] = bound[code == STABLE]
        decided[stable] = True
        if unstable.size:
            # upper - value stays a radius for every computed eigenvalue (Henrici)
            rad[unstable] = _henrici(lam[unstable], norm[unstable], sc[unstable],
                                     err[unstable], d)
            upper[unstable] = value[unstable] + rad[unstable]
            lower[unstable] = bound[code == UNSTABLE]
            decided[unstable] = True
        _count("schur", int(stable.size + unstable.size))
    todo = np.nonzero(~decided)[0]
    # last tier: Bauer-Fike with the computed eigenvectors, where still undecided
    if todo.size:
        upper[todo] = np.minimum(upper[todo], _numerical_abscissa(stack[todo], err[todo]))
        lam3, rbest, c3 = _bauer_fike(stack[todo], norm[todo], sc[todo], err[todo], d)
        lam[todo] = lam3
        value[todo] = lam3.real.max(axis=-1)
        upper[todo] = np.minimum(upper[todo], value[todo] + rbest)
        rad[todo] = rbest
        cond[todo] = c3
    # lower bounds where they can matter (not proved stable)
    for t in np.nonzero((upper >= -margin) & ~np.isfinite(lower))[0]:
        lower[t] = _component_lower(lam[t], float(rad[t]))
    if _TIER_COUNTS is not None and todo.size:
        code3 = classify(lower[todo], upper[todo], margin)
        _count("bauer_fike", int(np.sum(code3 != UNDECIDED)))
        _count("undecided", int(np.sum(code3 == UNDECIDED)))
    return AbscissaBounds(value, lower, upper, cond)


def growth_bounds(stack: FloatArray, scale: FloatArray | None = None, *,
                  margin: float = DEFAULT_MARGIN, discrete: bool = False) -> AbscissaBounds:
    """The growth of each matrix of a stack, with an enclosure, in its time base.

    Continuous time: the spectral abscissa (:func:`abscissa_bounds`). Discrete time:
    ``rho(A) - 1`` (:func:`radius_bounds`). Either way a block is stable when
    ``upper < -margin`` (:func:`classify`): in discrete time the margin is a contraction
    requirement, ``rho(A) < 1 - margin``.

    Parameters
    ----------
    stack : ndarray (b, d, d)
    scale : ndarray (b,), optional
    margin : float
    discrete : bool

    Returns
    -------
    AbscissaBounds
    """
    if discrete:
        return radius_bounds(stack, scale, margin=margin)
    return abscissa_bounds(stack, scale, margin=margin)


def radius_bounds(stack: FloatArray, scale: FloatArray | None = None, *,
                  margin: float = DEFAULT_MARGIN) -> AbscissaBounds:
    """``rho(A) - 1`` of each matrix of a ``(b, d, d)`` stack, with an enclosure: the
    discrete-time counterpart of :func:`abscissa_bounds` (stable: ``rho(A) < 1 - margin``,
    i.e. ``upper < -margin``).

    Tiers, each on the blocks the previous ones leave undecided (the error radius
    ``err`` as in :func:`abscissa_bounds`):

    1. Up to :data:`HENRICI_MAX_DIM` states, the computed eigenvalues and Henrici's
       inclusion radius ``r``: ``rho <= max |lambda_hat| + r``, and the component of
       overlapping discs around the computed eigenvalue of largest modulus holds a true
       eigenvalue, so ``rho >= min_{j in C} |lambda_hat_j| - r``. Then (every size) the
       spectral norm, ``rho <= ||A||_2 + 2 err`` (a screen without eigenvectors, skipped
       where the largest column or row norm already reaches ``1 - margin``).
    2. The real Schur form without Schur vectors (every larger block): circles ``|z| =
       r`` between the computed spectral radius and ``1 - margin``, decided by the
       comparison matrix of the quasi-triangular factor (:func:`_schur_count` with
       :func:`_circle_diagonal`). A circle with no eigenvalue of ``T`` outside proves
       ``rho < r`` (the smallest such ``r`` is the upper bound), one with some proves
       ``rho > r`` (the largest such ``r`` is the lower bound). Where such circles run
       through a crowd of eigenvalues and the computed radius is beyond ``1 - margin``,
       a small circle around the computed eigenvalue ``c`` of largest modulus that
       proves an eigenvalue inside gives ``rho > |c| - r`` (:func:`_schur_isolated`).
    3. Bauer-Fike's inclusion radius from the computed eigenvectors, bounds as in 1.

    The shift by 1 is rounded outward (exact for ``1/2 <= rho <= 2``).

    Parameters
    ----------
    stack : ndarray (b, d, d)
    scale : ndarray (b,), optional
        As for :func:`abscissa_bounds`.
    margin : float
        The verdicts to decide: the Schur tier tests circles between the computed
        spectral radius and ``1 - margin``, and only the blocks the cheaper tiers leave
        open take the eigenvector step.

    Returns
    -------
    AbscissaBounds
        ``value``, ``lower``, ``upper`` are of ``rho - 1`` (``-inf`` for empty matrices).

    Examples
    --------
    A Jordan block at 0.999 (defective, inside the unit disk) and a rotation by 1 rad
    scaled to modulus 1.001:

    >>> jordan = np.array([[0.999, 1.0], [0.0, 0.999]])
    >>> c, s = 1.001 * np.cos(1.0), 1.001 * np.sin(1.0)
    >>> b = radius_bounds(np.stack([jordan, np.array([[c, -s], [s, c]])]))
    >>> b.classify().tolist()
    [1, -1]
    >>> bool(b.lower[1] <= 0.001 <= b.upper[1])
    True

    A 12-state block with its spectral radius 0.99 behind a large non-normal part is
    decided by the Schur tier (no eigenvector):

    >>> rng = np.random.default_rng(0)
    >>> T = np.triu(rng.standard_normal((12, 12)), 1)
    >>> T += np.diag(np.linspace(-0.99, 0.99, 12))
    >>> b = radius_bounds(T[None])
    >>> b.classify().tolist(), bool(-0.01 <= b.upper[0] < 0.0)
    ([1], True)
    """
    prep = _prepared(stack, scale, "radius_bounds")
    if isinstance(prep, AbscissaBounds):
        return prep
    stack, nb, d, norm, sc, err = prep
    lam = np.zeros((nb, d), dtype=complex)
    mod = np.full(nb, np.nan)
    rad = np.full(nb, np.inf)
    upper = np.full(nb, np.inf)
    lower = np.full(nb, -np.inf)
    cond = np.ones(nb)
    decided = np.zeros(nb, dtype=bool)
    level = 1.0 - margin
    if d <= HENRICI_MAX_DIM:
        lam[:] = np.linalg.eigvals(stack)
        mod[:] = np.abs(lam).max(axis=-1)
        rad[:] = _henrici(lam, norm, sc, err, d)
        upper[:] = mod + rad
        rows = np.nonzero(upper - 1.0 >= -margin)[0]
        lower[rows] = _component_lower_moduli(lam[rows], rad[rows])
        decided = classify(_minus_one(lower, -np.inf), _minus_one(upper, np.inf),
                           margin) != UNDECIDED
        _count("radius_henrici", int(decided.sum()))
        rest = np.nonzero(~decided)[0]
        if rest.size:
            upper[rest] = np.minimum(upper[rest], _spectral_norm_screen(stack[rest], err[rest],
                                                                       level))
            decided[rest] = _minus_one(upper[rest], np.inf) < -margin
            _count("radius_norm", int(decided[rest].sum()))
    else:
        # the spectral norm screen (batched, no eigenvector) where it may decide; the
        # eigenvalues of what it decides, the Schur forms of the rest
        upper[:] = _spectral_norm_screen(stack, err, level)
        decided = _minus_one(upper, np.inf) < -margin
        _count("radius_norm", int(decided.sum()))
        done = np.nonzero(decided)[0]
        if done.size:
            lam[done] = np.linalg.eigvals(stack[done])
            mod[done] = np.abs(lam[done]).max(axis=-1)
    # the real Schur form without Schur vectors (the cost of the eigenvalues) and the
    # comparison matrix of its triangular factor on circles: no eigenvector
    rest = np.nonzero(~decided)[0]
    if rest.size and level > 0:
        T, lam_s, formed = _schur_forms(stack[rest])
        if d > HENRICI_MAX_DIM:
            lam[rest] = lam_s
            mod[rest] = np.where(formed, np.abs(lam_s).max(axis=-1), np.nan)
        code, bound = _schur_tier(T, formed, mod[rest], err[rest], margin, circles=True)
        stable, unstable = rest[code == STABLE], rest[code == UNSTABLE]
        upper[stable] = np.minimum(upper[stable], bound[code == STABLE])
        lower[unstable] = np.maximum(lower[unstable], bound[code == UNSTABLE])
        # computed radius beyond 1 - margin but undecided (the circles run through a
        # crowd of eigenvalues near the unit circle): a small circle around the top one
        left = np.nonzero((code == UNDECIDED) & formed & (mod[rest] >= level))[0]
        if left.size:
            won, lo_iso = _schur_isolated(T[left], formed[left], lam_s[left],
                                          err[rest[left]], margin)
            iso = rest[left[won]]
            lower[iso] = np.maximum(lower[iso], lo_iso[won])
            unstable = np.concatenate([unstable, iso[_minus_one(lower[iso], -np.inf)
                                                     >= -margin]])
        if unstable.size:
            # an upper bound without eigenvectors: Henrici's radius, the Frobenius norm
            rad[unstable] = np.minimum(rad[unstable], _henrici(
                lam[unstable], norm[unstable], sc[unstable], err[unstable], d))
            upper[unstable] = np.minimum(np.minimum(
                upper[unstable], mod[unstable] + rad[unstable]),
                norm[unstable] * (1.0 + (d * d + 4) * EPS) + 2 * err[unstable])
        decided[stable] = True
        decided[unstable] = True
        _count("radius_schur", int(stable.size + unstable.size))
    todo = np.nonzero(~decided)[0]
    # last tier: Bauer-Fike with the computed eigenvectors, where still undecided
    if todo.size:
        lam3, rbest, c3 = _bauer_fike(stack[todo], norm[todo], sc[todo], err[todo], d)
        lam[todo] = lam3
        mod[todo] = np.abs(lam3).max(axis=-1)
        upper[todo] = np.minimum(upper[todo], mod[todo] + rbest)
        rad[todo] = np.minimum(rad[todo], rbest)
        cond[todo] = c3
        lower[todo] = np.maximum(lower[todo], _component_lower_moduli(lam3, rbest))
        if _TIER_COUNTS is not None:
            code3 = classify(_minus_one(lower[todo], -np.inf),
                             _minus_one(upper[todo], np.inf), margin)
            _count("radius_bauer_fike", int(np.sum(code3 != UNDECIDED)))
            _count("radius_undecided", int(np.sum(code3 == UNDECIDED)))
    return AbscissaBounds(mod - 1.0, _minus_one(lower, -np.inf), _minus_one(upper, np.inf),
                          cond)


def _spectral_norm_screen(stack: FloatArray, err: FloatArray, level: float) -> FloatArray:
    """Rigorous upper bound ``||A||_2 + 2 err`` on the spectral radius where it may be
    below ``level``; ``inf`` where it cannot be (the largest column or row norm, a lower
    bound of ``||A||_2``, is not below ``level``: no singular values computed) or where
    the norm overflows."""
    out = np.full(stack.shape[0], np.inf)
    with np.errstate(over="ignore", invalid="ignore"):
        sq = stack * stack
        floor = np.sqrt(np.maximum(sq.sum(axis=-2).max(axis=-1), sq.sum(axis=-1).max(axis=-1)))
        may = np.nonzero(~(floor * (1.0 - 4 * stack.shape[-1] * EPS) >= level))[0]
        if may.size:
            out[may] = np.linalg.norm(stack[may], 2, axis=(-2, -1)) + 2 * err[may]
    return np.where(np.isfinite(out), out, np.inf)


def _minus_one(x: FloatArray, toward: float) -> FloatArray:
    """``x - 1`` rounded toward ``toward`` (``-inf`` for a lower bound, ``inf`` for an
    upper one): exact for ``1/2 <= x <= 2`` (Sterbenz), one ulp outward elsewhere (the
    subtraction is correctly rounded)."""
    y = x - 1.0
    exact = (x >= 0.5) & (x <= 2.0)
    return np.where(exact | ~np.isfinite(y), y, np.nextafter(y, toward))


def _component(lam: NDArray[np.complex128], rho: float, start: int) -> NDArray[np.bool_]:
    """The connected component of discs of radius ``rho`` around ``lam`` that holds
    ``lam[start]`` (two discs touch when their centres are within ``2 rho``)."""
    member = np.zeros(lam.size, dtype=bool)
    member[start] = True
    frontier = [start]
    while frontier:
        k = frontier.pop()
        near = (np.abs(lam - lam[k]) <= 2 * rho) & ~member
        idx = np.nonzero(near)[0]
        member[idx] = True
        frontier.extend(int(i) for i in idx)
    return member


def _component_lower_modulus(lam: NDArray[np.complex128], rho: float) -> float:
    """Lower bound on the spectral radius: the component of overlapping discs (radius
    ``rho``) around the computed eigenvalue of largest modulus holds a true eigenvalue."""
    if not math.isfinite(rho):
        return -math.inf
    start = int(np.argmax(np.abs(lam)))
    member = _component(lam, rho, start)
    return float(np.abs(lam[member]).min() - rho)


def _component_lower_moduli(lam: NDArray[np.complex128], rho: FloatArray) -> FloatArray:
    """:func:`_component_lower_modulus` of each row of ``lam`` (radii ``rho``), the
    components found for all rows at once up to :data:`_SOLVE_MAX_DIM` eigenvalues (the
    same discs, the same floats: the same bounds)."""
    nb, d = lam.shape
    out = np.full(nb, -np.inf)
    idx = np.nonzero(np.isfinite(rho))[0]
    if d > _SOLVE_MAX_DIM:
        for k in idx.tolist():
            out[k] = _component_lower_modulus(lam[k], float(rho[k]))
        return out
    if not idx.size:
        return out
    L, r = lam[idx], rho[idx]
    near = np.abs(L[:, :, None] - L[:, None, :]) <= 2 * r[:, None, None]
    mod = np.abs(L)
    member = np.zeros(L.shape, dtype=bool)
    member[np.arange(idx.size), np.argmax(mod, axis=-1)] = True
    for _ in range(d):
        grown = member | np.any(near & member[:, None, :], axis=-1)
        if np.array_equal(grown, member):
            break
        member = grown
    out[idx] = np.where(member, mod, np.inf).min(axis=-1) - r
    return out


def _no_select(re: float, im: float) -> int:  # pragma: no cover - LAPACK never calls it
    return 0


def _schur_forms(stack: FloatArray) -> tuple[FloatArray, NDArray[np.complex128],
                                             NDArray[np.bool_]]:
    """Real Schur forms ``T`` (upper quasi-triangular, standardised 2 x 2 blocks) and
    eigenvalues of each matrix: LAPACK ``dgees`` without Schur vectors (the cost of the
    eigenvalues alone). ``formed`` is False where the QR algorithm did not converge."""
    from scipy.linalg import lapack

    nb, d = stack.shape[0], stack.shape[-1]
    T = np.zeros_like(stack)
    lam = np.zeros((nb, d), dtype=complex)
    formed = np.ones(nb, dtype=bool)
    for k in range(nb):
        t, _, wr, wi, _, _, info = lapack.dgees(_no_select, stack[k], compute_v=0)
        if info != 0:
            formed[k] = False
            continue
        T[k] = t
        lam[k].real, lam[k].imag = wr, wi
    return T, lam, formed


#: Fractions of the gap between the computed abscissa and ``-margin`` at which the
#: Schur tier places its test lines, from the computed abscissa (the tightest line that
#: passes gives the bound; the last is the most decisive).
_SCHUR_FRACTIONS = (2.0**-20, 2.0**-6, 1.0 - 2.0**-10)
#: Stand-in diagonal of the comparison matrix at the second index of a 2 x 2 block.
_BIG = 1e300


def _schur_tier(T: FloatArray, formed: NDArray[np.bool_], value: FloatArray,
                err: FloatArray, margin: float, *, circles: bool = False
                ) -> tuple[NDArray[np.int8], FloatArray]:
    """Decide blocks from their real Schur forms (:func:`_schur_count`): a block whose
    computed abscissa is left of ``-margin`` is tested against lines ``Re z = u``
    between it and ``-margin`` (proved: ``alpha < u``, the smallest such ``u`` is the
    upper bound); one right of it against lines between ``-margin`` and it (proved:
    ``alpha > u``, the largest such ``u`` is the lower bound). Returns the verdict codes
    and those bounds.

    With ``circles``, ``value`` is the computed spectral radius and the test curves are
    circles ``|z| = r`` placed the same way between it and ``1 - margin`` (proved
    stable: ``rho < r``, the smallest such ``r`` is the upper bound of ``rho``; proved
    unstable: ``rho > r``, the largest such ``r`` the lower bound); nothing is decided
    when ``1 - margin <= 0`` (the radii must be positive)."""
    nb = T.shape[0]
    code = np.zeros(nb, dtype=np.int8)
    bound = np.full(nb, np.nan)
    ok = formed & np.isfinite(value) & np.isfinite(err)
    m = (1.0 if circles else 0.0) - float(margin)
    if not np.any(ok) or (circles and not m > 0):
        return code, bound
    frac = np.asarray(_SCHUR_FRACTIONS)
    with np.errstate(over="ignore", invalid="ignore"):
        left = value < m
        gap = np.abs(m - value)
        # left: u = value + f gap (below -margin); right: u = value - f gap (>= -margin)
        u = np.where(left[:, None], value[:, None] + frac[None, :] * gap[:, None],
                     value[:, None] - frac[None, :] * gap[:, None])
        u = np.where(left[:, None], np.minimum(u, np.nextafter(m, -np.inf)),
                     np.maximum(u, m))
        u = np.where(np.isfinite(u), u, m)
    idx = np.nonzero(ok)[0]
    res = _schur_count(T[idx], err[idx], u[idx], circles=circles)
    # the first line that passes is the tightest
    want = np.where(left[idx, None], STABLE, UNSTABLE).astype(np.int8)
    hit = res == want
    won = hit.any(axis=1)
    first = hit.argmax(axis=1)
    k = idx[won]
    code[k] = want[won, 0]
    bound[k] = u[k, first[won]]
    return code, bound


#: Fractions of ``min(|c| - (1 - margin), distance to the nearest other eigenvalue)`` at
#: which :func:`_schur_isolated` places its test circles around the computed eigenvalue
#: ``c`` of largest modulus (the tightest first, the most decisive last).
_ISOLATE_FRACTIONS = (2.0**-10, 2.0**-4, 2.0**-1)


def _schur_isolated(T: FloatArray, formed: NDArray[np.bool_], lam: NDArray[np.complex128],
                    err: FloatArray, margin: float) -> tuple[NDArray[np.bool_], FloatArray]:
    """Prove ``rho(A) > 1 - margin`` from the real Schur form when the circles ``|z| = r``
    of :func:`_schur_tier` pass too close to other eigenvalues: a small circle
    ``|z - c| = r`` around the computed eigenvalue ``c`` of largest modulus
    (:func:`_schur_proved` with a centre), with ``|c| - r > 1 - margin``. When it is
    proved and ``T`` has an eigenvalue inside, so has ``A``: ``rho(A) > |c| - r``.
    Returns where it is proved and that lower bound of ``rho`` (rounded down)."""
    nb, d = lam.shape
    won = np.zeros(nb, dtype=bool)
    bound = np.full(nb, np.nan)
    level = 1.0 - float(margin)
    if nb == 0 or not level > 0:
        return won, bound
    ar = np.arange(nb)
    with np.errstate(over="ignore", invalid="ignore"):
        top = np.argmax(np.abs(lam), axis=-1)
        c = lam[ar, top]
        dist = np.abs(lam - c[:, None])
        dist[ar, top] = np.inf
        # the upper one of a pair (the same distances: the spectrum is closed under
        # conjugation)
        c = c.real + 1j * np.abs(c.imag)
        gap = np.abs(c) - level
        base = np.minimum(gap, dist.min(axis=-1))
        ok = formed & np.isfinite(base) & (base > 0) & np.isfinite(err)
    idx = np.nonzero(ok)[0]
    if not idx.size:
        return won, bound
    r = base[idx, None] * np.asarray(_ISOLATE_FRACTIONS)[None, :]
    proved, outside = _schur_proved(T[idx], err[idx], r, circles=True, center=c[idx])
    hit = proved & (outside < d)
    got = hit.any(axis=1)
    first = hit.argmax(axis=1)
    k = idx[got]
    won[k] = True
    # |c| - r rounded down: |c| (hypot) within EPS of its computed value
    bound[k] = (np.abs(c[k]) * (1.0 - 4 * EPS) - r[got, first[got]]) * (1.0 - EPS)
    return won, bound


def _schur_count(T: FloatArray, err: FloatArray, u: FloatArray, *, circles: bool = False
                 ) -> NDArray[np.int8]:
    """Whether ``A = Q (T + F) Q^T`` (``Q`` orthogonal, ``||F||_2 <= err``) has no
    eigenvalue with ``Re z >= u`` (:data:`STABLE`) or one with ``Re z > u``
    (:data:`UNSTABLE`), for each line ``u[:, j]``; :data:`UNDECIDED` where the bound
    cannot tell. With ``circles``: no eigenvalue with ``|z| >= u`` or one with
    ``|z| > u``, for each circle ``|z| = u[:, j]`` (``u > 0``); the diagonal bounds
    ``s_k`` and the counts are then those of :func:`_circle_diagonal`, the rest of the
    proof below is unchanged (``N`` does not depend on ``z``, and the ``s_k`` hold on
    the whole circle).

    Proof. Let ``T`` have the diagonal blocks ``T_kk`` (1 x 1, or 2 x 2 with a complex
    pair) and ``z`` be on the line. ``||(zI - T)^-1||_2 <= ||K^-1||_2`` for the block
    comparison matrix ``K = diag(s_k) - [n_kl]`` with ``s_k <= sigma_min(zI - T_kk)``
    and ``n_kl >= ||T_kl||_2`` (``k < l``): block back substitution bounds the norm of
    every block of the inverse by the entry of ``K^-1 >= 0`` (an upper triangular
    M-matrix) and ``||X||_2 <= ||[||X_kl||_2]||_2``. For a 1 x 1 block,
    ``|z - t| >= |u - t|``. For ``[[a, b], [c, e]]`` with ``bc < 0``, ``m = (a + e)/2``,
    ``delta = |a - e|/2``, ``g = |u - m|``, ``omega = sqrt(-bc)``,
    ``beta = max(|b|, |c|)``, ``rho = sqrt(g^2 + omega^2)``: with ``w = z - m`` and
    ``S = [[0, b], [c, 0]]`` (``S^2 = -omega^2 I``), ``(wI - S)^-1 =
    (wI + S) / (w^2 + omega^2)``, ``|w^2 + omega^2| = |w - i omega| |w + i omega| >= g
    max(|w|, rho)`` and ``||wI + S|| <= |w| + beta``, so ``sigma_min >= g rho / (rho +
    beta)``; ``S`` is similar to the skew-symmetric matrix of the same ``omega`` by a
    diagonal matrix of condition ``beta / omega``, so ``sigma_min >= g omega / beta``;
    ``s_k = g max(omega / beta, rho / (rho + beta)) - delta``. Norms are bounded by
    sums of absolute values. For positive ``x``, ``y`` with ``K x >= c_x 1``,
    ``K^T y >= c_y 1`` (``c > 0``): ``K^-1 1 <= x / c_x`` and ``K^-T 1 <= y / c_y``,
    hence ``||K^-1||_2 <= sqrt(||K^-1||_1 ||K^-1||_inf) <= sqrt(max x max y / (c_x
    c_y))``. When ``err ||K^-1||_2 < 1``, no ``T + tF`` (``0 <= t <= 1``) has an
    eigenvalue on the line (there ``sigma_min(zI - T) > err``), so by continuity ``A``
    has as many eigenvalues right of it as ``T`` (counted on its diagonal blocks): none
    means ``alpha(A) < u``, some means ``alpha(A) > u``.

    Rounding: ``x`` and ``y`` are any positive vectors (a back substitution); the
    residuals ``K x`` are bounded below from the computed products (sums of
    nonnegative terms, relative error ``<= gamma_d``, allowed for by ``(1 + 2 (d + 2)
    EPS)``) and the computed differences; ``s_k`` are rounded down, ``n_kl`` up, and
    the final product is inflated by ``1 + 64 EPS`` for the few scalar operations.
    ``T`` must be quasi-triangular with separated 2 x 2 blocks with ``bc < 0``;
    otherwise the block is undecided.
    """
    proved, count = _schur_proved(T, err, u, circles=circles)
    out = np.zeros(proved.shape, dtype=np.int8)
    out[proved & (count == 0)] = STABLE
    out[proved & (count > 0)] = UNSTABLE
    return out


def _schur_proved(T: FloatArray, err: FloatArray, u: FloatArray, *, circles: bool = False,
                  center: NDArray[np.complex128] | None = None
                  ) -> tuple[NDArray[np.bool_], NDArray[np.int_]]:
    """The comparison step of :func:`_schur_count` (the proof is there): whether no
    eigenvalue of ``Q (T + tF) Q^T`` (``0 <= t <= 1``) lies on the curve ``j`` of each
    matrix, and the number of eigenvalues of ``T`` right of it (lines ``Re z = u``) or
    outside it (``circles``: ``|z - center| = u``, ``center`` default 0, see
    :func:`_circle_diagonal`); when proved, ``A`` has as many there as ``T``."""
    nb, d = T.shape[0], T.shape[-1]
    nu = u.shape[1]
    if nb == 0:
        return np.zeros((0, nu), dtype=bool), np.zeros((0, nu), dtype=int)
    ar = np.arange(d)
    sub = T[:, ar[1:], ar[:-1]] if d > 1 else np.zeros((nb, 0))
    pair = np.zeros((nb, d), dtype=bool)
    pair[:, :-1] = sub != 0
    bad = np.any(np.tril(T, -2) != 0, axis=(1, 2)) | np.any(pair[:, :-1] & pair[:, 1:],
                                                            axis=1)
    second = np.zeros((nb, d), dtype=bool)
    second[:, 1:] = pair[:, :-1]
    single = ~pair & ~second
    # the diagonal blocks [[a, b], [c, e]] at their first index (1 x 1: a)
    a = T[:, ar, ar]
    e = np.zeros_like(a)
    b = np.zeros_like(a)
    c = np.zeros_like(a)
    if d > 1:
        e[:, :-1] = a[:, 1:]
        b[:, :-1] = T[:, ar[:-1], ar[1:]]
        c[:, :-1] = sub
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        bad |= np.any(pair & ~(b * c < 0), axis=1)
        # diagonal of K and eigenvalue counts, per curve
        if circles:
            s, count = _circle_diagonal(u, a, e, b, c, single, pair, center)
        else:
            s, count = _line_diagonal(u, a, e, b, c, single, pair)
        s = np.where(second[:, None, :], _BIG, s)
        valid = np.all(s > 0, axis=-1) & ~bad[:, None]
        s = np.where(valid[:, :, None], s, 1.0)
        # off-diagonal block norms (sums of absolute values), at the first indices
        N = np.abs(np.triu(T, 1))
        N[:, ar[:-1], ar[1:]] *= ~pair[:, :-1]
        N[:, :-1, :] += pair[:, :-1, None] * N[:, 1:, :]
        N[:, :, :-1] += pair[:, None, :-1] * N[:, :, 1:]
        lead = ~second
        N *= lead[:, :, None] & lead[:, None, :]
        NT = np.ascontiguousarray(np.swapaxes(N, -1, -2))
        sT = np.ascontiguousarray(np.swapaxes(s, -1, -2))
        if d <= _SOLVE_MAX_DIM:
            proved = valid & _batch_solved(sT, N, NT, err)
        elif 20.0 * d <= nb * 3 * (20.0 + d * d / 1000.0):
            proved = valid & _substituted(sT, N, NT, err)
        else:
            proved = valid & _solved(sT, N, NT, err, valid)
    return np.asarray(proved, dtype=bool), count


def _line_diagonal(u: FloatArray, a: FloatArray, e: FloatArray, b: FloatArray,
                   c: FloatArray, single: NDArray[np.bool_], pair: NDArray[np.bool_]
                   ) -> tuple[FloatArray, NDArray[np.int_]]:
    """Lower bounds ``s_k`` of ``sigma_min(zI - T_kk)`` on the lines ``Re z = u[:, j]``
    (shape ``(b, lines, d)``, at the first index of each diagonal block ``[[a, b], [c,
    e]]``; 1 x 1 blocks ``a``) and the number of eigenvalues of ``T`` right of each line
    (shape ``(b, lines)``); the proof is in :func:`_schur_count`."""
    uu = u[:, :, None]
    s = np.abs(uu - a[:, None, :]) * (1.0 - EPS)
    count = np.sum(single[:, None, :] & (a[:, None, :] > uu), axis=-1)
    # 2 x 2 blocks (at their first index)
    if np.any(pair):
        mid = (a + e) / 2
        delta = np.abs(a - e) / 2 * (1.0 + EPS)
        ab, ac = np.abs(b), np.abs(c)
        om = np.sqrt(ab * ac)
        beta = np.maximum(ab, ac)
        g = np.abs(uu - mid[:, None, :]) * (1.0 - EPS) - EPS * np.abs(mid[:, None, :])
        rho = np.hypot(g, om[:, None, :])
        h = g * np.maximum((om / beta)[:, None, :], rho / (rho + beta[:, None, :]))
        h = h * (1.0 - 16 * EPS) - delta[:, None, :]
        s = np.where(pair[:, None, :], h, s)
        count = count + 2 * np.sum(pair[:, None, :] & (mid[:, None, :] > uu), axis=-1)
    return s, count


#: Smallest positive normal float64: below it products lose their relative accuracy.
_TINY = float(np.finfo(float).tiny)


def _circle_diagonal(r: FloatArray, a: FloatArray, e: FloatArray, b: FloatArray,
                     c: FloatArray, single: NDArray[np.bool_], pair: NDArray[np.bool_],
                     center: NDArray[np.complex128] | None = None
                     ) -> tuple[FloatArray, NDArray[np.int_]]:
    """Lower bounds ``s_k`` of ``sigma_min(zI - T_kk)`` valid on the whole circle
    ``|z - center| = r[:, j]`` (``r > 0``; ``center``: one per matrix, default 0, taken
    with ``Im >= 0``, which changes nothing as ``T`` is real; shape ``(b, circles,
    d)``, at the first index of each diagonal block) and the number of eigenvalues of
    ``T`` outside each circle (shape ``(b, circles)``): the circle counterpart of
    :func:`_line_diagonal` for :func:`_schur_count`.

    Proof. Let ``|z - c| = r`` and write ``dist(lambda) = |lambda - c|``. A 1 x 1
    block ``t``: ``|z - t| >= |r - dist(t)|``; it is outside when ``dist(t) > r``. A
    2 x 2 block ``[[a, b], [c, e]]`` with ``bc < 0``: with ``m = (a + e)/2`` and
    ``delta = |a - e|/2`` it is ``S + D``, ``S = [[m, b], [c, m]]``, ``||D||_2 =
    delta``, so ``sigma_min(zI - T_kk) >= sigma_min(zI - S) - delta`` (Weyl). ``S`` has
    the eigenvalues ``lambda_+- = m +- i omega``, ``omega = sqrt(-bc)`` (for ``c = 0``
    both of modulus ``mu = sqrt(m^2 + omega^2)``), and ``|z - lambda_+-| >= g = min_+-
    |r - dist(lambda_+-)|`` (``|r - mu|`` for ``c = 0``). Let ``beta = max(|b|,
    |c|)``. (i) ``S = m I + [[0, b], [c, 0]]`` is similar, by a diagonal matrix of
    condition ``beta / omega``, to the normal matrix ``m I + omega J`` (``J``
    skew-symmetric), so ``sigma_min(zI - S) >= g omega / beta``. (ii) For a 2 x 2
    matrix ``sigma_min(X) = |det X| / sigma_max(X)``; ``|det(zI - S)| = |z - lambda_+|
    |z - lambda_-|`` where both factors are ``>= g`` and their sum is ``>= |lambda_+ -
    lambda_-| = 2 omega``, so the product is ``>= g max(g, 2 omega - g)``;
    ``sigma_max(zI - S) <= |z - m| + beta <= r + |c - m| + beta <= r + |m| + |Re c| +
    |Im c| + beta``. Hence ``s_k = g max(omega / beta, max(g, 2 omega - g) / (r + |m| +
    |Re c| + |Im c| + beta)) - delta`` (increasing in ``g``, so any lower bound of ``g``
    may stand in for it), uniformly on the circle. When ``s_k > 0``,
    ``sigma_min(zI - S - tD) > 0`` on the circle for ``0 <= t <= 1``: ``T_kk`` has as
    many eigenvalues outside it as ``S`` (those with ``dist(lambda_+-) > r``).

    Rounding (``u = EPS / 2`` per operation; ``hypot`` within one ulp). ``c = 0``:
    ``dist(t) = |t|`` is exact and ``|r - |t||`` is rounded once, hence the factor
    ``1 - EPS``; ``m_hat = fl((a + e)/2)`` is within ``u |m|`` of ``m``, ``omega_hat =
    fl(sqrt(fl(|b| |c|)))`` within ``1.5 u omega`` of ``omega`` (``|b| |c| >=`` the
    smallest normal float, else the block is refused), ``mu_hat = fl(hypot(m_hat,
    omega_hat))`` within ``(EPS + 1.5 u) mu <= 4 EPS mu_hat`` of ``mu``. Any ``c``:
    ``fl(hypot(fl(t - Re c), Im c))`` is within ``u |t - Re c| + EPS dist <= 3 EPS
    dist_hat`` of ``dist(t)``, and ``fl(hypot(fl(m_hat - Re c), fl(omega_hat -+ Im
    c)))`` within ``u |m| + 1.5 u omega + sqrt(2) u dist + EPS dist_hat <= 4 EPS (|m_hat|
    + omega_hat + dist_hat)`` of ``dist(lambda_+-)``. With ``E`` such a bound, ``g >= |r
    - dist_hat| - E`` and ``fl(fl(|r - dist_hat|) (1 - 2 EPS)) - E`` (``E`` a product by
    a power of two and a few terms of order ``EPS``, computed with ample slack) is below
    it, its final rounding included; then also ``dist_hat > r`` exactly when ``dist >
    r`` (``g > 0``). The rest is a handful of operations on nonnegative quantities
    (``omega_hat``, ``2 omega_hat - g``, the sum in the denominator rounded down,
    quotients and products: at most about ``10 u`` above the exact expression in all):
    the factor ``1 - 16 EPS`` covers them, and also the subtraction of ``delta``
    (rounded up by ``(1 + EPS)``) and its rounding, both relative to a result below
    ``h`` (when ``s_k > 0``).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        rr = r[:, :, None]
        if center is None:
            cr = ci = np.zeros((a.shape[0], 1))
            t = np.abs(a)[:, None, :]
            s = np.abs(rr - t) * (1.0 - EPS)
        else:
            cr, ci = center.real[:, None], np.abs(center.imag)[:, None]
            t = np.hypot(a - cr, ci)[:, None, :]
            s = np.abs(rr - t) * (1.0 - 2 * EPS) - 3 * EPS * t
        count = np.sum(single[:, None, :] & (t > rr), axis=-1)
        # 2 x 2 blocks (at their first index)
        if np.any(pair):
            mid = (a + e) / 2
            delta = (np.abs(a - e) / 2 * (1.0 + EPS))[:, None, :]
            ab, ac = np.abs(b), np.abs(c)
            prod = ab * ac
            om = np.sqrt(prod)
            beta = np.maximum(ab, ac)
            if center is None:
                dp = dm = np.hypot(mid, om)[:, None, :]
                gp = gm = np.abs(rr - dp) * (1.0 - 2 * EPS) - 4 * EPS * dp
            else:
                dr = mid - cr
                dp = np.hypot(dr, om - ci)[:, None, :]
                dm = np.hypot(dr, om + ci)[:, None, :]
                slack = (4 * EPS * (np.abs(mid) + om))[:, None, :]
                gp = np.abs(rr - dp) * (1.0 - 2 * EPS) - (4 * EPS * dp + slack)
                gm = np.abs(rr - dm) * (1.0 - 2 * EPS) - (4 * EPS * dm + slack)
            g = np.minimum(gp, gm)
            om2 = 2 * om[:, None, :]
            den = (rr + (np.abs(mid) + (np.abs(cr) + ci))[:, None, :]) + beta[:, None, :]
            h = g * np.maximum((om / beta)[:, None, :], np.maximum(g, om2 - g) / den)
            h = h * (1.0 - 16 * EPS) - delta
            h = np.where((prod >= _TINY)[:, None, :], h, -1.0)
            s = np.where(pair[:, None, :], h, s)
            count = count + np.sum(pair[:, None, :] & (dp > rr), axis=-1) \
                + np.sum(pair[:, None, :] & (dm > rr), axis=-1)
    return s, count


#: Up to this size the comparison systems are solved by batched LU (numpy), above it by
#: substitution loops or LAPACK's triangular solver.
_SOLVE_MAX_DIM = 32


def _batch_solved(sT: FloatArray, N: FloatArray, NT: FloatArray, err: FloatArray
                  ) -> NDArray[np.bool_]:
    """:func:`_comparison_passes` with ``x``, ``y`` from numpy's batched solver (small
    blocks)."""
    nb, d, nu = sT.shape
    ar = np.arange(d)
    K = np.repeat(-N[:, None], nu, axis=1)
    K[:, :, ar, ar] = np.swapaxes(sT, -1, -2)
    one = np.ones((nb, nu, d, 1))
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x = np.linalg.solve(K, one)[..., 0]
            y = np.linalg.solve(np.swapaxes(K, -1, -2), one)[..., 0]
    except np.linalg.LinAlgError:
        return _substituted(sT, N, NT, err)
    return _comparison_passes(sT, N, NT, np.swapaxes(x, -1, -2), np.swapaxes(y, -1, -2),
                              err)


def _substituted(sT: FloatArray, N: FloatArray, NT: FloatArray, err: FloatArray
                 ) -> NDArray[np.bool_]:
    """:func:`_comparison_passes` with ``x``, ``y`` from a back and forward substitution
    vectorised over the batch and the lines (cheap for small blocks)."""
    nb, d, nu = sT.shape
    x = np.empty((nb, d, nu))
    y = np.empty((nb, d, nu))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for i in range(d - 1, -1, -1):
            x[:, i] = (1.0 + np.einsum("bj,bju->bu", N[:, i, i + 1:], x[:, i + 1:])) \
                / sT[:, i]
        for j in range(d):
            y[:, j] = (1.0 + np.einsum("bi,biu->bu", NT[:, j, :j], y[:, :j])) / sT[:, j]
    return _comparison_passes(sT, N, NT, x, y, err)


def _solved(sT: FloatArray, N: FloatArray, NT: FloatArray, err: FloatArray,
            valid: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """:func:`_comparison_passes` with ``x``, ``y`` from LAPACK's triangular solver, one
    matrix and one line at a time (cheap for large blocks): the most decisive line
    first (when it fails, the block is undecided), then the others from the tightest
    until one passes."""
    from scipy.linalg import lapack

    nb, d, nu = sT.shape
    out = np.zeros((nb, nu), dtype=bool)
    one = np.ones((d, 1))
    ar = np.arange(d)
    for k in range(nb):
        for j in [nu - 1, *range(nu - 1)]:
            if not valid[k, j]:
                if j == nu - 1:
                    break
                continue
            K = np.array(-N[k], order="F")
            K[ar, ar] = sT[k, :, j]
            x, i1 = lapack.dtrtrs(K, one)
            y, i2 = lapack.dtrtrs(K, one, trans=1)
            won = i1 == 0 and i2 == 0 and bool(_comparison_passes(
                sT[k, :, j:j + 1], N[k], NT[k], x, y, err[k:k + 1])[0])
            out[k, j] = won
            if (j == nu - 1) != won:
                break
    return out


def _comparison_passes(sT: FloatArray, N: FloatArray, NT: FloatArray, x: FloatArray,
                       y: FloatArray, err: FloatArray) -> NDArray[np.bool_]:
    """``err ||K^-1||_2 < 1`` proved for ``K = diag(s) - N`` (one per column of ``sT``,
    shape ``(..., d, lines)``) from positive ``x``, ``y`` (see :func:`_schur_count`)."""
    d = sT.shape[-2]
    # the sums in the block norms (<= 4 terms) and in the products N x (d terms)
    grow = (1.0 + 4 * EPS) * (1.0 + 2 * (d + 2) * EPS)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        rx = (sT * x) * (1.0 - EPS) - (N @ x) * grow
        ry = (sT * y) * (1.0 - EPS) - (NT @ y) * grow
        cx = rx.min(axis=-2) * (1.0 - EPS)
        cy = ry.min(axis=-2) * (1.0 - EPS)
        kinv = np.sqrt(x.max(axis=-2) / cx * (y.max(axis=-2) / cy))
        pos = (x.min(axis=-2) > 0) & (y.min(axis=-2) > 0)
        return np.asarray(pos & (cx > 0) & (cy > 0)
                          & (kinv * err[..., None] * (1.0 + 64 * EPS) < 1.0))


def _numerical_abscissa(stack: FloatArray, err: FloatArray) -> FloatArray:
    """Rigorous upper bound ``lambda_max((A + A^T)/2) + 2 err`` on the abscissa."""
    sym = (stack + np.swapaxes(stack, -1, -2)) / 2
    return np.asarray(np.linalg.eigvalsh(sym)[:, -1] + 2 * err, dtype=float)


def _bauer_fike(A: FloatArray, norm: FloatArray, sc: FloatArray, err: FloatArray, d: int
                ) -> tuple[NDArray[np.complex128], FloatArray, FloatArray]:
    """Eigenvalues, a rigorous inclusion radius (the smaller of Bauer-Fike's and
    Henrici's) and the largest eigenvalue condition number of each matrix."""
    lam, V = np.linalg.eig(A)
    with np.errstate(over="ignore", invalid="ignore"):
        Vinv = _batched_inverse(V)
        kappa = _frob(V) * _frob(Vinv)
        F = A - (V * lam[:, None, :]) @ Vinv
        # the residual itself is computed with rounding of size eps kappa |lambda|
        fl = EIG_BACKWARD_FACTOR * d * EPS * kappa * np.abs(lam).max(axis=-1)
        rho = kappa * (_frob(F) + err + fl)
        rho[~np.isfinite(rho)] = np.inf
        ci = np.linalg.norm(Vinv, axis=-1) * np.linalg.norm(V, axis=-2)
        cond = np.where(np.isfinite(kappa), ci.max(axis=-1), np.inf)
    return lam, np.minimum(rho, _henrici(lam, norm, sc, err, d)), cond


def _henrici(lam: NDArray[np.complex128], norm: FloatArray, sc: FloatArray, err: FloatArray,
             d: int) -> FloatArray:
    """Henrici radius from computed eigenvalues: the departure from normality
    ``sqrt(||A||_F^2 - sum |lambda|^2)`` is over-estimated by the rounding of both
    terms."""
    with np.errstate(over="ignore", invalid="ignore"):
        dep2 = np.maximum(norm**2 - np.sum(np.abs(lam) ** 2, axis=-1), 0.0) \
            + EIG_BACKWARD_FACTOR * d * EPS * sc**2
        return _henrici_radius(err, np.sqrt(dep2), d)


def _henrici_radius(err: FloatArray, dep: FloatArray, d: int) -> FloatArray:
    """Henrici: every eigenvalue of ``A + E`` is within ``max(theta, theta^(1/d))`` of
    one of ``A``, ``theta = ||E|| sum_{k<d} dep^k`` (``dep``: departure from normality,
    the Frobenius norm of the strictly upper part of a Schur form)."""
    with np.errstate(over="ignore", invalid="ignore"):
        geo = np.where(np.isclose(dep, 1.0), float(d),
                       (dep**d - 1.0) / np.where(dep == 1.0, 1.0, dep - 1.0))
        theta = err * np.where(dep == 0, 1.0, geo)
        out = np.maximum(theta, theta ** (1.0 / d))
    return np.where(np.isfinite(out), out, np.inf)


def _batched_inverse(V: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``V^-1`` per matrix (``inf`` entries for an exactly singular ``V``)."""
    try:
        return np.asarray(np.linalg.inv(V))
    except np.linalg.LinAlgError:
        out = np.empty_like(V)
        for k in range(V.shape[0]):
            try:
                out[k] = np.linalg.inv(V[k])
            except np.linalg.LinAlgError:
                out[k] = np.inf
        return out


def _component_lower(lam: NDArray[np.complex128], rho: float) -> float:
    """Lower bound on the abscissa: the component of overlapping discs (radius ``rho``)
    around the rightmost computed eigenvalue holds a true eigenvalue."""
    if not math.isfinite(rho):
        return -math.inf
    start = int(np.argmax(lam.real))
    member = _component(lam, rho, start)
    return float(lam.real[member].min() - rho)


# --- certified margins (issue 20)
#: The certified margin of a certificate is bisected on the decay rate until it is within
#: this fraction of the largest decay the bracket allows (minus the largest abscissa of a
#: single subsystem or of the set), or the budget ends.
CERTIFIED_MARGIN_RTOL = 1e-2
#: At most this many bisection steps for a certified margin.
CERTIFIED_MARGIN_STEPS = 10
#: The tight second pass of an enumeration
#: (:func:`retro_lmi.resilience.margin.enumeration_margin`) costs about this many times
#: the first pass (measured: 2.5 on ``radial_feeder(100)``,
#: 18 s then 27 s: the tight enclosures need eigenvectors where the first pass settled
#: for a Cholesky factorisation) ...
CERTIFIED_MARGIN_PASS_FACTOR = 3.0
#: ... and the exact and brute routes run it only when so predicted to take at most this
#: many seconds (and to fit the budget); else the certified margin is the margin asked for
#: (or left out), with a note. A certificate file always gets the tight pass.
CERTIFIED_MARGIN_PASS_MAX_S = 10.0


# --- compositional certificates (issue 21)
#: Networks (and search parts) of at most this many states try the whole-network SDP
#: certificates (block-diagonal Lyapunov, dissipativity) before the compositional ones:
#: there the SDPs take well under a second and prove the tighter margin; larger ones
#: try the compositional certificates first (local work per subsystem, one sparse test).
CERTIFICATE_SDP_FIRST_STATES = 100
#: Subsystems per batched CLARABEL problem of the compositional certificate's local SDPs.
COMPOSITIONAL_CHUNK = 512
#: The weak diagonal dominance of the coupling form ``H`` is accepted in the numpy
#: re-check when every row's slack exceeds the rounding bound plus this fraction of the
#: row's diagonal entry.
COMPOSITIONAL_SLACK_RTOL = 1e-9
