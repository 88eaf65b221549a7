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
* :func:`compositional_bound` (``Z = 0`` on ``S``): the aggregate (vector Lyapunov)
  certificate, else the compositional dissipativity certificate of
  :mod:`retro_lmi.resilience.compositional` (every subset of ``S``; local work per
  subsystem and one sparse test, no SDP over ``S``).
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
from typing import Any, TypeVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import lmi
from ..lmi import min_eig_sym, verified_max_eig
from ..numerics import CONTINUOUS_ONLY, EIG_BACKWARD_FACTOR, EPS
from ..system import Network
from .certificates import dissipativity_certificate, shifted_network
from .patterns import pattern_certificate

__all__ = ["PartBound", "bisect_decay", "block_certificate", "compositional_bound",
           "dissipativity_bound", "pattern_bound", "refine_margin"]

T = TypeVar("T")


@dataclass
class PartBound:
    """Outcome of one certificate on a part: ``holds`` and the certified abscissa bound
    (``nan`` when it does not hold); ``evidence``: the blocks a certificate file needs
    (the pattern certificate's, positions and arrays; never written to a checkpoint)."""

    holds: bool
    bound: float
    by: str
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    evidence: dict[str, Any] | None = field(default=None, repr=False, compare=False)


class ClosedLoop:
    """``A_cl = A + L M W`` of a network without algebraic loops (sparse), the state
    offsets, and the scale of the rounding made in forming it."""

    def __init__(self, network: Network) -> None:
        st = network.sparse
        self.acl = sp.csr_matrix(st["A"] + st["L"] @ (st["M"] @ st["W"]))
        self.off = network.offsets["n"]
        self.scale = spla.norm(st["A"]) + spla.norm(st["L"]) * spla.norm(st["M"]) * \
            spla.norm(st["W"])
        self.discrete = network.is_discrete

    def states(self, members: Sequence[int]) -> np.ndarray:
        return np.concatenate([np.arange(self.off[k], self.off[k + 1]) for k in members])


def block_certificate(cl: ClosedLoop, members: Sequence[int], full: Sequence[int] = (),
                      *, decay: float = 0.0, eps: float = 1.0) -> PartBound:
    """Lyapunov certificate with one full block on ``full`` (see the module text);
    ``Z = 0`` on ``members`` is the caller's responsibility."""
    fset = set(full)
    order = list(full) + [k for k in members if k not in fset]
    idx = cl.states(order)
    a = cl.acl[idx][:, idx] + decay * sp.identity(len(idx), format="csr")
    sizes = ([sum(int(cl.off[k + 1] - cl.off[k]) for k in full)] if full else []) + [
        int(cl.off[k + 1] - cl.off[k]) for k in order[len(full):]]
    by = "lyapunov certificate"
    if cl.discrete:
        return PartBound(False, math.nan, by, CONTINUOUS_ONLY)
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
    ev = {"kind": "lyapunov", "decay": float(decay), "members": tuple(members),
          "full": tuple(full), "order": tuple(order), "blocks": list(blocks)}
    return PartBound(True, -decay + (lmax + 2 * pmax * form) / (2 * pmax), by, evidence=ev)


def pattern_bound(network: Network, members: Sequence[int],
                  clusters: Sequence[Sequence[int]] = (), *, decay: float = 0.0
                  ) -> PartBound:
    """The pattern certificate of :mod:`retro_lmi.resilience.patterns` on ``members``."""
    by = "pattern certificate" if clusters else "lyapunov certificate"
    if network.is_discrete:
        return PartBound(False, math.nan, by, CONTINUOUS_ONLY)
    cert = pattern_certificate(network, list(members), [list(c) for c in clusters],
                               decay=decay)
    if not cert.holds:
        return PartBound(False, math.nan, by, cert.reason or cert.status, list(cert.notes))
    blocks = getattr(cert, "blocks", None)
    ev = None if blocks is None or not clusters else dict(
        blocks, kind="pattern", decay=float(decay), members=tuple(cert.members),
        clusters=[tuple(c) for c in cert.clusters])
    return PartBound(True, min(float(cert.decay_bound), -decay), by, "", list(cert.notes),
                     ev)


def _shifted(network: Network, decay: float) -> Network:
    return shifted_network(network, decay)


def dissipativity_bound(network: Network, members: Sequence[int], *, decay: float = 0.0,
                        solver: str | None = None) -> PartBound:
    """The dissipativity certificate of ``Sigma_S`` with ``A_i + decay I``: every
    subset of ``S`` is well-posed with abscissa ``< -decay`` (discrete time: ``A_i``,
    ``L_i`` divided by ``1 - decay``, spectral radius ``< 1 - decay``)."""
    by = "dissipativity certificate"
    sub = _shifted(network.restrict(list(members)), decay)
    cert = dissipativity_certificate(sub, solver=solver)
    if not cert.holds:
        return PartBound(False, math.nan, by, cert.reason, list(cert.notes))
    ev = {"kind": "discrete_dissipativity" if network.is_discrete else "dissipativity",
          "decay": float(decay), "members": tuple(members),
          **{key: list(getattr(cert, key)) for key in ("P", "Q", "S", "R")}}
    return PartBound(True, -decay, by, "", list(cert.notes), ev)


def _rows(x: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(x, dtype=float)]


def compositional_bound(network: Network, members: Sequence[int], *, decay: float = 0.0,
                        budget: float | None = None, pool: Any = None) -> PartBound:
    """The compositional certificates of every subset of ``members`` (``Z = 0`` there):
    the aggregate (M-matrix) certificate, else the compositional dissipativity one
    (its local SDPs on ``pool``, a :class:`retro_lmi.parallel.TaskPool`, when given).

    Returns
    -------
    PartBound
        ``by`` names the certificate that decided (or the last one tried); ``bound`` is
        minus the decay proved; ``evidence`` the record of docs/pages/certificates.md
        (kind ``aggregate`` or ``compositional``, subsystems and blocks by id).

    Examples
    --------
    >>> from retro_lmi.generators import passive_network, random_tree_network
    >>> r = compositional_bound(random_tree_network(20, seed=0), range(20))
    >>> r.holds, r.by, r.bound < 0
    (True, 'aggregate certificate', True)
    >>> compositional_bound(passive_network(20, seed=0), range(20)).by
    'compositional dissipativity certificate'
    """
    from .compositional import aggregate_certificate, compositional_certificate

    t0 = time.perf_counter()
    c = [int(k) for k in members]
    ids = network.ids
    names = [ids[k] for k in c]
    ag = aggregate_certificate(network, c, decay=decay)
    notes = list(ag.notes)
    if ag.holds:
        # state a decay just below the one proved, so that the row test holds strictly
        a = decay + (ag.beta - decay) * (1.0 - 1e-3)
        pos = {k: t for t, k in enumerate(c)}
        ev = {"kind": "discrete_aggregate" if network.is_discrete else "aggregate",
              "subsystems": names, "decay": a,
              "P": {ids[k]: _rows(ag.P[pos[k]]) for k in c},
              "mu": {ids[k]: float(ag.mu[pos[k]]) for k in c},
              "gamma": [[ids[c[i]], ids[c[j]], float(g)] for i, j, g in ag.gamma],
              "d": {ids[k]: float(ag.d[pos[k]]) for k in c}}
        return PartBound(True, -a, "aggregate certificate", "", notes, ev)
    left = None if budget is None else max(budget - (time.perf_counter() - t0), 1e-3)
    cc = compositional_certificate(network, c, decay=decay, budget=left, pool=pool)
    notes.extend(cc.notes)
    by = "compositional dissipativity certificate"
    if not cc.holds:
        return PartBound(False, math.nan, by, f"{ag.reason}; {cc.reason}", notes)
    ev = {"kind": "discrete_compositional" if network.is_discrete else "compositional",
          "subsystems": names, "decay": float(cc.decay),
          **{key: {ids[k]: _rows(getattr(cc, key)[t]) for t, k in enumerate(c)}
             for key in ("P", "Q", "S", "R")},
          "tau": {ids[k]: float(cc.tau[t]) for t, k in enumerate(c)}}
    return PartBound(True, -float(cc.decay), by, "", notes, ev)


def refine_margin(solve: Callable[[float], PartBound], start: PartBound, lo: float,
                  hi: float, steps: int, deadline: float) -> float:
    """Bisection on the decay in ``[lo, hi]`` (``start`` holds at ``lo``): the largest
    certified margin ``-bound`` found in ``steps`` solves (no solve is started that,
    as long as the previous one, would end past ``deadline``)."""
    best, _ = bisect_decay(solve, lambda r: -r.bound, start, lo, hi, steps=steps,
                           deadline=deadline)
    return best


def bisect_decay(solve: Callable[[float], T], proved: Callable[[T], float], start: T,
                 lo: float, hi: float, *, steps: int, deadline: float,
                 rtol: float = 0.0) -> tuple[float, T]:
    """Bisection on the decay rate of a certificate.

    Parameters
    ----------
    solve : callable
        ``solve(a)``: the certificate at decay ``a`` (an object with ``holds``).
    proved : callable
        The decay a holding certificate proves (``>= a``).
    start : object
        A holding certificate at decay ``lo``.
    lo, hi : float
        The bracket (``hi``: no certificate can prove more, e.g. minus the largest
        abscissa of a sub-network).
    steps : int
        At most this many solves.
    deadline : float
        ``time.perf_counter()`` value: no solve is started that, as long as the previous
        one, would end past it.
    rtol : float
        Stop when ``hi - best < rtol * |hi|`` (the margin is then within ``rtol`` of the
        largest the family of certificates can prove in the bracket).

    Returns
    -------
    (float, object)
        The largest decay proved and the certificate that proves it.
    """
    best, best_cert = proved(start), start
    last = 0.0
    for _ in range(steps):
        if not hi > lo or time.perf_counter() + last > deadline:
            break
        if rtol and hi - best <= rtol * abs(hi):
            break
        mid = 0.5 * (lo + hi)
        t0 = time.perf_counter()
        r = solve(mid)
        last = time.perf_counter() - t0
        if getattr(r, "holds", False):
            lo = mid
            if proved(r) > best:
                best, best_cert = proved(r), r
        else:
            hi = mid
    return best, best_cert
