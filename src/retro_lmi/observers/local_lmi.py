"""Local gains from LMIs (Chilali & Gahinet D-regions), re-verified in numpy.

With ``Y = P H``, ``P (A + H C) = P A + Y C`` is linear in ``(P, Y)``. For a region
``{z : L_r + M_r z + M_r^T conj(z) < 0}`` (:class:`~retro_lmi.observers.regions.Region`)
the eigenvalues of ``A + H C`` lie in the region iff some ``P > 0`` gives
``L_r (x) P + M_r (x) (PA + YC) + M_r^T (x) (PA + YC)^T < 0``. We normalise ``P >= I``,
write ``< 0`` as ``<= -eps I`` and minimise a bound ``t`` on ``||Y||_2`` (so
``||H||_2 <= t``): the fixed-region LMI is otherwise unbounded. The problem is compiled
once per shape with cvxpy parameters (DPP) and re-solved for every subsystem of that
shape; the half-plane problem is first tried in CLARABEL's conic form directly
(:mod:`retro_lmi.observers.local_conic`). cvxpy is imported when a problem is built.

Every answer is re-verified in numpy before it is returned: the LMI matrices at the
numeric ``P``, ``Y`` through :func:`retro_lmi.numerics.lmi_holds` (with its relative
margin; an ``optimal_inaccurate`` status is accepted only when that re-check passes),
the eigenvalues of ``A + H C`` against the region, and stability of ``A + H C`` by
:func:`retro_lmi.numerics.abscissa_bounds`. Every fallback and retry (the direct
CLARABEL route replaced by cvxpy, a re-solve without equilibration, SCS, a tenfold
margin, a bisection step the solver could not answer) is recorded in
:attr:`~retro_lmi.observers.gain.LocalGain.notes`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import (
    DimensionError,
    InfeasibleError,
    InvalidOptionError,
    SolverError,
    VerificationError,
)
from ..lmi import lmi_recheck, scs_options, solve
from ..numerics import LMI_EPS, LOCAL_DECAY_BISECTION_RTOL
from .detectability import check_detectable
from .gain import FloatArray, LocalGain, _as_pair, _finish, _require_hurwitz
from .local_conic import _decay_lmi_direct
from .regions import Region, _region_blocks

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_MAX_GAIN",
    "LocalLMISynthesizer",
    "lmi_gain",
    "max_decay_gain",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Default margin of the strict LMIs (``X < 0`` is written ``X <= -eps I``; with the
#: normalisation ``P >= I``): :data:`retro_lmi.numerics.LMI_EPS`.
DEFAULT_EPS = LMI_EPS
#: Default bound on ``||Y||_2`` (hence on ``||H||_2``) of the maximal-decay LMI.
DEFAULT_MAX_GAIN = 100.0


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
        import cvxpy as cp  # here, not at import time: cvxpy is slow to import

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
        # solve() sets the parameters, then solves: one caller at a time
        self._lock = threading.RLock()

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
        with self._lock:
            return self._solve(A, C, region=region, subsystem=subsystem, check=check)

    def _solve(self, A: ArrayLike, C: ArrayLike, *, region: Region | None,
               subsystem: str, check: bool) -> LocalGain:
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


#: Compiled problems by shape and options (at most 65; cleared when full). Guarded by
#: :data:`_CACHE_LOCK`; each synthesizer serialises its own :meth:`~LocalLMISynthesizer.solve`.
_CACHE: dict[tuple[Any, ...], LocalLMISynthesizer] = {}
_CACHE_LOCK = threading.Lock()


def _synthesizer(n: int, l: int, region: Region, eps: float,  # noqa: E741
                 max_gain: float | None, solver: str | None) -> LocalLMISynthesizer:
    key = (n, l, region.key, region.sector, eps, max_gain, solver)
    with _CACHE_LOCK:
        syn = _CACHE.get(key)
        if syn is None:
            if len(_CACHE) > 64:
                _CACHE.clear()
            syn = LocalLMISynthesizer(n, l, region, eps=eps, max_gain=max_gain,
                                      solver=solver)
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
    discrete: bool = False,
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
    discrete : bool
        ``(A, C)`` are discrete-time: detectability is for ``|lambda| >= 1`` and the
        region must be a disk inside the unit disk (Schur stability), e.g.
        ``Region(disk=(0.0, 0.9))``.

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
    if discrete:
        inside = (reg.disk is not None and reg.decay is None and reg.sector is None
                  and abs(reg.disk[0]) + reg.disk[1] <= 1.0)
        if not inside:
            raise InvalidOptionError(f"region {reg.describe()}: a discrete-time gain needs "
                                     "a disk inside the unit disk (|center| + radius <= 1)")
    a, c = _as_pair(A, C, subsystem)
    if c.shape[0] == 0:
        t0 = time.perf_counter()
        check_detectable(a, c, subsystem=subsystem, discrete=discrete)
        out = _finish(a, c, np.zeros((a.shape[0], 0)), "lmi", subsystem, t0,
                      discrete=discrete)
        if reg.violation(out.eigenvalues) >= 0:
            raise InfeasibleError(f"subsystem {subsystem!r}: no measurements and the "
                                  f"spectrum of A is not in {reg.describe()}")
        return out
    check_detectable(a, c, subsystem=subsystem, discrete=discrete)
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
            if discrete:   # the growth in discrete time, proved Schur
                out.abscissa = float(np.max(np.abs(out.eigenvalues))) - 1.0
                _require_hurwitz(a + out.H @ c, f"subsystem {subsystem!r}", "the LMI gain",
                                 discrete=True)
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
