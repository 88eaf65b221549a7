"""Certificates on parts of a network, with a decay rate, for the search route.

Each function certifies a family of sub-networks of a set ``S`` (positions) with decay
``a``: every member of the family has spectral abscissa ``<= bound <= -a``.

* :func:`block_certificate` (``Z = 0`` on ``S``): ``P = blkdiag(P_F, P_j)`` with one
  full block on the states of ``F`` and one block per other subsystem,
  ``(A+aI)^T P + P (A+aI) <= -eps I`` on ``S``: certifies every ``I`` with
  ``F <= I <= S`` (``I`` is a union of diagonal blocks; principal submatrix). With ``F``
  empty it is the block-diagonal Lyapunov certificate of every subset of ``S``.
* :func:`pattern_bound`: the pattern certificate of
  :mod:`retro_lmi.resilience.patterns` (every subset of ``S``).
* :func:`dissipativity_bound` (algebraic loops allowed): the dissipativity certificate
  of ``Sigma_S`` with every ``A_i`` shifted by ``a I`` (every subset of ``S``; the shift
  moves every ``A_cl(I)`` by ``a I`` and leaves ``I - Z_I M_II`` alone).

Every solver answer is re-verified in numpy (the certificates do it themselves).
:func:`refine_margin` bisects on ``a`` for the certified margin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..numerics import EIG_BACKWARD_FACTOR, EPS
from ..system import Network, Subsystem

__all__ = ["PartBound", "block_certificate", "dissipativity_bound", "pattern_bound",
           "refine_margin"]


@dataclass
class PartBound:
    """Outcome of one certificate on a part: ``holds`` and the certified abscissa bound
    (``nan`` when it does not hold)."""

    holds: bool
    bound: float
    by: str
    reason: str = ""
    notes: list[str] = field(default_factory=list)


class ClosedLoop:
    """``A_cl = A + L M W`` of a network without algebraic loops (sparse), the state
    offsets, and the scale of the rounding made in forming it."""

    def __init__(self, network: Network) -> None:
        st = network.stacked
        self.acl = sp.csr_matrix(st["A"] + st["L"] @ st["M"] @ st["W"])
        self.off = network.offsets["n"]
        self.scale = float(np.linalg.norm(st["A"])) + float(np.linalg.norm(st["L"])) * float(
            np.linalg.norm(st["M"])) * float(np.linalg.norm(st["W"]))

    def states(self, members: Sequence[int]) -> np.ndarray:
        return np.concatenate([np.arange(self.off[k], self.off[k + 1]) for k in members])


def block_certificate(cl: ClosedLoop, members: Sequence[int], full: Sequence[int] = (),
                      *, decay: float = 0.0, eps: float = 1.0) -> PartBound:
    """Lyapunov certificate with one full block on ``full`` (see the module text);
    ``Z = 0`` on ``members`` is the caller's responsibility."""
    from .. import lmi
    from ..lmi import min_eig_sym, verified_max_eig

    fset = set(full)
    order = list(full) + [k for k in members if k not in fset]
    idx = cl.states(order)
    a = cl.acl[idx][:, idx] + decay * sp.identity(len(idx), format="csr")
    sizes = ([sum(int(cl.off[k + 1] - cl.off[k]) for k in full)] if full else []) + [
        int(cl.off[k + 1] - cl.off[k]) for k in order[len(full):]]
    by = "lyapunov certificate"
    try:
        blocks, status = lmi.block_lyapunov_clarabel(a, sizes, eps)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # noqa: BLE001 - includes clarabel panics
        return PartBound(False, math.nan, by, f"solver: {type(exc).__name__}: {exc}")
    P = sp.block_diag(blocks, format="csr")
    lmax = verified_max_eig(a.T @ P + P @ a)
    pmin = min(min_eig_sym(b) for b in blocks)
    pmax = max(float(np.linalg.eigvalsh(b)[-1]) for b in blocks)
    form = EIG_BACKWARD_FACTOR * len(idx) * EPS * (cl.scale + abs(decay))
    ok = bool(pmin > 0.5 and lmax + 2 * pmax * form < -0.5 * eps)
    if not ok:
        return PartBound(False, math.nan, by, f"numpy re-check failed (min eig P {pmin:.3g}, "
                         f"max eig {lmax:.3g}, {status})")
    return PartBound(True, -decay + (lmax + 2 * pmax * form) / (2 * pmax), by)


def pattern_bound(network: Network, members: Sequence[int],
                  clusters: Sequence[Sequence[int]] = (), *, decay: float = 0.0
                  ) -> PartBound:
    """The pattern certificate of :mod:`retro_lmi.resilience.patterns` on ``members``
    (looked up when called, so that a substitute set there is the one used)."""
    import importlib

    # looked up at call time (the module of the pattern certificate; a test may
    # substitute the function there)
    patterns = importlib.import_module(".patterns", __package__)
    cert = patterns.pattern_certificate(network, list(members), [list(c) for c in clusters],
                                        decay=decay)
    by = "pattern certificate" if clusters else "lyapunov certificate"
    if not cert.holds:
        return PartBound(False, math.nan, by, cert.reason or cert.status, list(cert.notes))
    return PartBound(True, min(float(cert.decay_bound), -decay), by, "", list(cert.notes))


def _shifted(network: Network, decay: float) -> Network:
    if decay == 0:
        return network
    subs = [Subsystem(s.id, s.A + decay * np.eye(s.n), s.L, s.W, s.C, B=s.B, Z=s.Z, U=s.U,
                      E=s.E, D=s.D) for s in network.subsystems]
    return Network(tuple(subs), network.couplings, name=network.name)


def dissipativity_bound(network: Network, members: Sequence[int], *, decay: float = 0.0,
                        solver: str | None = None) -> PartBound:
    """The dissipativity certificate of ``Sigma_S`` with ``A_i + decay I``: every
    subset of ``S`` is well-posed with abscissa ``< -decay``."""
    from .. import resilience as package

    sub = _shifted(network.restrict(list(members)), decay)
    cert = package.dissipativity_certificate(sub, solver=solver)
    by = "dissipativity certificate"
    if not cert.holds:
        return PartBound(False, math.nan, by, cert.reason, list(cert.notes))
    return PartBound(True, -decay, by, "", list(cert.notes))


def refine_margin(solve: Callable[[float], PartBound], start: PartBound, lo: float,
                  hi: float, steps: int, deadline: float) -> float:
    """Bisection on the decay in ``[lo, hi]`` (``start`` holds at ``lo``): the largest
    certified margin ``-bound`` found in ``steps`` solves (no solve is started that,
    as long as the previous one, would end past ``deadline``)."""
    best = -start.bound
    last = 0.0
    for _ in range(steps):
        # stop when the next solve, as long as the last one, would end past the deadline
        if not hi > lo or time.perf_counter() + last > deadline:
            break
        mid = 0.5 * (lo + hi)
        t0 = time.perf_counter()
        r = solve(mid)
        last = time.perf_counter() - t0
        if r.holds:
            lo, best = mid, max(best, -r.bound)
        else:
            hi = mid
    return best
