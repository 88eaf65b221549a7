"""The block-diagonal eq. 2 LMIs of the ``conventional`` and ``naive`` designs.

``P_I F_I + Y_I G_I + (.)^T + 2 alpha P_I <= -eps I`` for every sub-network ``I`` of a
family, with shared ``P_i >= I`` and ``Y_i``; at a given decay rate or the largest one
by bisection. Every answer kept passed the numpy re-check
(:func:`retro_lmi.lmi.lmi_recheck`). cvxpy is imported when a problem is built.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...exceptions import InfeasibleError, InvalidOptionError, SolverError, VerificationError
from ...lmi import lmi_recheck, solve, sym
from ...numerics import DECAY_BISECTION_RTOL
from ...system import Network
from ..gain import FloatArray
from .subnetworks import _blkdiag, _fmt_ids, _subset_data

__all__ = ["DEFAULT_LMI_MAX_GAIN", "MAX_DECAY_BRACKET"]

#: Upper end of the bracket of the decay-rate bisection (a cap on the search, not a
#: tolerance).
MAX_DECAY_BRACKET = 1e6
#: Gain bound used when an LMI design maximises the decay rate (``decay=None``).
DEFAULT_LMI_MAX_GAIN = 10.0


def _block_lmis(
    network: Network,
    family: Sequence[tuple[int, ...]],
    *,
    decay: float | None,
    eps: float,
    max_gain: float | None,
    solver: str | None,
    context: str,
    tol: float = DECAY_BISECTION_RTOL,
    start_abscissa: float | None = None,
) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """Solve ``P_I F_I + Y_I G_I + (.)^T + 2 alpha P_I <= -eps I`` for every ``I`` in
    ``family`` with shared block-diagonal ``P_i >= I`` and ``Y_i``; minimise
    ``max_i ||Y_i||``. With ``decay=None`` the largest ``alpha`` with
    ``||Y_i|| <= max_gain`` is found by bisection (the problem is compiled once, alpha
    is a parameter). Return the gains and timing/status info; every answer kept passed
    the numpy re-check of its LMIs (:func:`retro_lmi.lmi.lmi_recheck`).

    A solver error or a failed re-check is never taken for infeasibility: the step is
    re-solved with the other solver first, and a step neither solver answers is
    recorded (``info["undecided_steps"]``) and taken as an upper end of the bracket
    that is not proved infeasible. Every fallback is in ``info["notes"]``.
    """
    t0 = time.perf_counter()
    if decay is None and max_gain is None:
        raise InvalidOptionError("maximising the decay rate needs a gain bound max_gain")
    import cvxpy as cp  # here, not at import time: cvxpy is slow to import

    alpha = cp.Parameter(name="alpha")
    data = _subset_data(network, family)
    subs = network.subsystems
    P = [cp.Variable((s.n, s.n), symmetric=True) for s in subs]
    Y = [cp.Variable((s.n, s.l)) for s in subs]
    t = cp.Variable(nonneg=True)
    cons: list[Any] = [P[k] >> np.eye(s.n) for k, s in enumerate(subs)]
    for k, s in enumerate(subs):
        if s.l:
            cons.append(cp.bmat([[t * np.eye(s.n), Y[k]], [Y[k].T, t * np.eye(s.l)]]) >> 0)
    if max_gain is not None:
        cons.append(t <= max_gain)
    n_off = network.offsets["n"]
    l_off = network.offsets["l"]
    n_subset_lmis = 0
    for d in data:
        for r in range(d.rows.shape[0]):
            members = [int(x) for x in d.rows[r]]
            F, G = d.A_cl[r], d.C_cl[r]
            blocks_x, blocks_p = [], []
            xi = yi = 0
            for k in members:
                nk = int(n_off[k + 1] - n_off[k])
                lk = int(l_off[k + 1] - l_off[k])
                row = P[k] @ F[xi:xi + nk, :]
                if lk:
                    row = row + Y[k] @ G[yi:yi + lk, :]
                blocks_x.append(row)
                blocks_p.append((k, nk))
                xi += nk
                yi += lk
            X = cp.vstack(blocks_x) if len(blocks_x) > 1 else blocks_x[0]
            Pd = cp.bmat([[P[k] if a == b else np.zeros((na, nb)) for b, (kb, nb) in
                           enumerate(blocks_p)] for a, (k, na) in enumerate(blocks_p)]) \
                if len(blocks_p) > 1 else P[blocks_p[0][0]]
            if network.is_discrete:
                # Stein form: rho(F + H G) < 1 - alpha with X = P (F + H G), Y = P H:
                # [[(1 - alpha) P, X^T], [X, (1 - alpha) P]] > 0 (Schur complement)
                m = F.shape[0]
                S = cp.bmat([[(1 - alpha) * Pd, X.T], [X, (1 - alpha) * Pd]])
                cons.append(0.5 * (S + S.T) >> eps * np.eye(2 * m))
            else:
                S = X + X.T + 2 * alpha * Pd
                cons.append(S << -eps * np.eye(F.shape[0]))
            n_subset_lmis += 1
    prob = cp.Problem(cp.Minimize(t), cons)
    build = time.perf_counter() - t0
    notes: list[str] = []
    undecided: list[float] = []
    n_solves = 0

    def check(a: float) -> tuple[dict[str, FloatArray] | None, float, str]:
        """The numpy re-check at decay ``a``: (gains, worst LMI eigenvalue, "") or
        (None, worst, why)."""
        if any(p.value is None for p in P) or any(y.value is None for y, s in
                                                  zip(Y, subs, strict=True) if s.l):
            return None, math.nan, "no values"
        Pv = [sym(np.asarray(p.value, dtype=float)) for p in P]
        Yv = [np.asarray(y.value, dtype=float) if s.l else np.zeros((s.n, 0))
              for y, s in zip(Y, subs, strict=True)]
        if not all(np.all(np.isfinite(m)) for m in Pv + Yv):
            return None, math.nan, "non-finite values"
        for k, p in enumerate(Pv):
            pos = lmi_recheck(-p, data_scale=1.0, formation_scale=float(np.linalg.norm(p, 2)))
            if not pos.holds:
                return None, math.nan, (f"P of {subs[k].id!r} not positive definite "
                                        f"(min eig {-pos.top:.3g})")
        gains = {s.id: (np.linalg.solve(Pv[k], Yv[k]) if s.l else np.zeros((s.n, 0)))
                 for k, s in enumerate(subs)}
        worst, why = -math.inf, ""
        for d in data:
            for r in range(d.rows.shape[0]):
                members = [int(x) for x in d.rows[r]]
                F, G = d.A_cl[r], d.C_cl[r]
                Pb = _blkdiag([Pv[k] for k in members])
                Yb = _blkdiag([Yv[k] for k in members])
                X = Pb @ F + Yb @ G
                if network.is_discrete:   # the Stein form, negated: must be < 0
                    S = -np.block([[(1 - a) * Pb, X.T], [X, (1 - a) * Pb]])
                else:
                    S = X + X.T + 2 * a * Pb
                fn, gn = float(np.linalg.norm(F, 2)), float(np.linalg.norm(G, 2)) if G.size \
                    else 0.0
                pn = float(np.linalg.norm(Pb, 2))
                yn = float(np.linalg.norm(Yb, 2)) if Yb.size else 0.0
                chk = lmi_recheck(S, data_scale=max(fn, gn, abs(a)),
                                  formation_scale=2 * (pn * (fn + abs(a)) + yn * gn))
                if chk.top > worst:
                    worst = chk.top
                if not chk.holds and not why:
                    why = (f"LMI of {_fmt_ids(network, members)}: max eig {chk.top:.3g}, "
                           f"must be < {-chk.threshold:.3g}")
        return (None if why else gains), worst, why

    def attempt(a: float) -> tuple[str, Any]:
        """Solve at decay ``a``: ("ok", (info, gains, worst)), ("infeasible", exc) or
        ("error", text); fallbacks go to ``notes``."""
        nonlocal n_solves
        alpha.value = a
        tried: list[str] = []
        for which in (solver, "other"):
            if which == "other":
                first = (solver or "CLARABEL").upper()
                which = "SCS" if first != "SCS" else "CLARABEL"
            n_solves += 1
            try:
                info = solve(prob, context=context, solver=which)
            except InfeasibleError as exc:
                if tried:
                    notes.append(f"decay {a:.6g}: {'; '.join(tried)}; {which}: infeasible")
                return "infeasible", exc
            except SolverError as exc:
                tried.append(f"{which or 'default solver'}: {str(exc).splitlines()[0]}")
                continue
            if len(info.attempts) > 1:
                notes.append(f"decay {a:.6g}: solver fallbacks: " + "; ".join(info.attempts))
            gains, worst, why = check(a)
            if gains is not None:
                if info.status != "optimal":
                    notes.append(f"decay {a:.6g}: {info.solver} status {info.status}; "
                                 "accepted after the numpy re-check")
                if tried:
                    notes.append(f"decay {a:.6g}: {'; '.join(tried)}; re-solved with "
                                 f"{info.solver}, which passed the numpy re-check")
                return "ok", (info, gains, worst)
            tried.append(f"the {info.solver} answer failed the numpy re-check ({why})")
        return "error", "; ".join(tried)

    if decay is not None:
        kind, got = attempt(decay)
        if kind == "infeasible":
            raise got
        if kind == "error":
            raise VerificationError(f"{context}: no answer passed the numpy re-check at "
                                    f"decay {decay:g} ({got})")
        info, gains, worst_lmi = got
    else:
        worst0 = 0.0 if start_abscissa is None else start_abscissa
        lo = -worst0 - 1.0
        kind, best = attempt(lo)
        if kind != "ok":
            notes.append(f"no verified answer at decay {lo:.6g} ({kind}); lowered the "
                         "bracket")
            lo = lo - 10.0 * max(1.0, abs(lo))
            kind, best = attempt(lo)
            if kind != "ok":
                raise InfeasibleError(f"{context}: no verified solution even at decay rate "
                                      f"{lo:.3g} with ||Y_i|| <= {max_gain:g}")
        hi = lo + 2.0
        while True:  # grow the bracket
            kind, got = attempt(hi)
            if kind == "error":
                undecided.append(hi)
                notes.append(f"bisection: decay {hi:.6g} undecided ({got}); taken as the "
                             "upper end of the bracket, not proved infeasible")
            if kind != "ok":
                break
            if hi > MAX_DECAY_BRACKET:
                notes.append(f"bisection: decay {hi:.6g} still feasible; stopped at the cap "
                             f"{MAX_DECAY_BRACKET:g}")
                best, lo = got, hi
                break
            best, lo, hi = got, hi, hi + 2 * (hi - lo)
        while hi - lo > tol * max(1.0, abs(lo)) and hi <= MAX_DECAY_BRACKET:
            mid = (lo + hi) / 2
            kind, got = attempt(mid)
            if kind == "ok":
                best, lo = got, mid
                continue
            if kind == "error":
                undecided.append(mid)
                notes.append(f"bisection: decay {mid:.6g} undecided ({got}); taken as the "
                             "upper end of the bracket, not proved infeasible")
            hi = mid
        decay = lo
        info, gains, worst_lmi = best
        if undecided:
            notes.append(f"{len(undecided)} bisection step(s) undecided: the decay rate "
                         f"{lo:.6g} is certified, but a larger one may exist")
    return gains, {"status": info.status, "solver": info.solver, "build": build,
                   "solve": info.seconds, "n_lmis": n_subset_lmis, "decay": decay,
                   "n_solves": n_solves, "lmi_margin": worst_lmi, "notes": notes,
                   "undecided_steps": undecided}


def _check_design_options(decay: float | None, eps: float, max_gain: float | None) -> None:
    if decay is not None and not (math.isfinite(decay) and decay >= 0):
        raise InvalidOptionError(f"decay == {decay!r}, must be a finite number >= 0 (a "
                                 "negative decay rate would promise no stability)")
    if not (math.isfinite(eps) and eps > 0):
        raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
    if max_gain is not None and not (math.isfinite(max_gain) and max_gain >= 0):
        raise InvalidOptionError(f"max_gain == {max_gain!r}, must be a finite number >= 0")


def _lmi_notes(info: dict[str, Any]) -> list[str]:
    out = list(info["notes"])
    if info["status"] != "optimal":
        out.append(f"solver status {info['status']}: the answer passed the numpy re-check "
                   "of every LMI with its margin")
    return out
