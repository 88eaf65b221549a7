"""The pattern certificate: block-diagonal Lyapunov plus full blocks on hard clusters.

On a set ``S`` of subsystems without algebraic loops, ``A(I)`` (the closed loop of
``Sigma_I``) is the principal submatrix of ``A = A_cl(S)``. Let ``H_1..H_K`` be disjoint
small "hard clusters" in ``S``, ``N_m = H_m`` (radius 0) or ``H_m`` plus its neighbours
in ``S`` (radius 1), pairwise disjoint and not adjacent; ``F = S - U N_m`` (the far part)
and ``d_m`` the far subsystems adjacent to ``N_m``. For each pattern ``H'`` of ``H_m``
(all ``2^|H_m|`` subsets) the region is ``R_m(H') = (N_m - H_m) u H'``. Unknowns:
``P_f >= I`` (``f`` in ``F``, shared), per pattern ``P_j >= I`` (``j`` in ``N_m - H_m``)
and one full block ``P_H' >= I`` on the states of ``H'``, and one interface matrix
``D_m`` per cluster on the states of ``d_m``. With ``X(P) = (A + aI)^T P + P (A + aI)``::

    base:        X_FF(P_F) + sum_m E_dm^T D_m E_dm          <= -eps I
    pattern:     [[X_RR(P_R), P_R A_Rd + A_dR^T P_d], [., -D_m]]  <= -eps I

Why it certifies every subset ``I`` of ``S``: with ``H'_m = I n H_m`` and
``S' = F u U_m R_m(H'_m)``, ``X(S')`` for ``P(S') = blkdiag(P_F, P^{m,H'_m})`` is the sum
of the base and one pattern matrix per cluster, each padded with zeros (``N_m`` touches
``F`` only through ``d_m`` and no other ``N_m'``), hence ``<= -eps I``. ``I`` is a union of
diagonal blocks of ``P(S')``, so ``(A(I) + aI)^T P_I + P_I (A(I) + aI) <= -eps I``: every
eigenvalue of ``A(I)`` has real part ``<= -a - eps / (2 max eig P)``. The empty pattern
makes ``D_m >= eps I``, so no separate ``D_m >= 0`` is needed. Without clusters this is
the block-diagonal Lyapunov certificate.

Every cone is re-checked in numpy from the blocks (independently of the solver's
vectorisation) with room for the rounding made in forming ``A``; "holds" needs half
the requested margins. Bad input raises :class:`~retro_lmi.exceptions.InvalidOptionError`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InfeasibleError, InvalidOptionError
from ..lmi import min_eig_sym, verified_max_eig
from ..numerics import (
    CERTIFICATE_MARGIN_FRACTION,
    CONTINUOUS_ONLY,
    DENSE_CONE_MAX_STATES,
    EIG_BACKWARD_FACTOR,
    EPS,
    SEARCH_MAX_CLUSTER,
)
from ..system import Network

__all__ = ["MAX_CLUSTER", "PatternCertificate", "pattern_certificate"]

#: Largest hard cluster: a cluster of ``h`` subsystems adds ``2^h`` cones.
MAX_CLUSTER = SEARCH_MAX_CLUSTER

FloatArray = NDArray[np.float64]


@dataclass
class PatternCertificate:
    """Outcome of :func:`pattern_certificate`.

    Attributes
    ----------
    holds : bool
        Verified: every nonempty subset of ``members`` is stable with abscissa
        ``<= decay_bound``.
    members : tuple of int
        ``S`` (positions in the network).
    clusters : tuple of tuple of int
        The hard clusters ``H_m``.
    decay : float
        The decay rate ``a`` the LMIs were solved for.
    decay_bound : float
        Certified bound on the spectral abscissa of every subset (``<= -decay``; NaN
        when the certificate does not hold).
    max_eig : float
        Worst numpy-rechecked largest eigenvalue over the cones (``< 0`` when it holds).
    n_cones : int
        Lyapunov cones (the base and one per pattern; the ``P >= I`` cones not counted).
    status, solver : str
    seconds : float
    reason : str
        Why it does not hold, when it does not.
    notes : list of str
        Solver fallbacks and inaccurate answers.
    blocks : dict or None
        When it holds, the re-checked blocks (positions), for a certificate file:
        ``near`` (the ``N_m``), ``far`` (``F``), ``inter`` (the ``d_m``), ``radius``,
        ``P_far`` ``{f: P_f}``, ``D`` (per cluster ``D_m``, None when ``d_m`` is empty)
        and ``patterns``: ``(m, H', {j: P_j}, P_H')`` per pattern with a cone
        (``P_H'`` None for the empty pattern).
    """

    holds: bool
    members: tuple[int, ...]
    clusters: tuple[tuple[int, ...], ...]
    decay: float
    decay_bound: float
    max_eig: float
    n_cones: int
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    blocks: dict[str, Any] | None = field(default=None, repr=False, compare=False)


def _positions(network: Network, items: Any, what: str) -> tuple[int, ...]:
    """Validated positions (ints in range, no repeats), in the given order."""
    try:
        seq = list(items)
    except TypeError:
        raise InvalidOptionError(f"{what} must be a sequence of positions, got {items!r}"
                                 ) from None
    out = []
    for k in seq:
        if isinstance(k, bool) or not isinstance(k, int | np.integer):
            raise InvalidOptionError(f"{what}: a position must be an int, got {k!r}")
        if not 0 <= int(k) < network.N:
            raise InvalidOptionError(f"{what}: position {k} out of range 0..{network.N - 1}")
        out.append(int(k))
    if len(set(out)) != len(out):
        raise InvalidOptionError(f"{what}: repeated position in {out}")
    if not out:
        raise InvalidOptionError(f"{what} must not be empty")
    return tuple(out)


def _layout(network: Network, S: tuple[int, ...], clusters: list[tuple[int, ...]],
            radius: int) -> tuple[list[tuple[int, ...]], list[int], list[list[int]]]:
    """Near regions ``N_m``, far part ``F`` and interfaces ``d_m`` (all sorted)."""
    inS = set(S)
    g = network.graph
    nbrs = {k: (set(g.predecessors(k)) | set(g.successors(k))) & inS - {k} for k in S}
    near: list[tuple[int, ...]] = []
    for H in clusters:
        region = set(H)
        if radius == 1:
            for k in H:
                region |= nbrs[k]
        near.append(tuple(sorted(region)))
    for (m1, r1), (m2, r2) in combinations(enumerate(near), 2):
        if set(r1) & set(r2):
            raise InvalidOptionError(
                f"the near regions of clusters {m1} and {m2} overlap "
                f"({sorted(set(r1) & set(r2))}); merge the clusters")
        if any(nbrs[k] & set(r2) for k in r1):
            raise InvalidOptionError(
                f"the near regions of clusters {m1} and {m2} are adjacent; merge the clusters")
    allnear = set().union(*near) if near else set()
    far = [k for k in S if k not in allnear]
    inter = [sorted(f for f in far if nbrs[f] & set(r)) for r in near]
    return near, far, inter


def _closed_loop(network: Network, S: tuple[int, ...]) -> tuple[Any, float]:
    """Sparse ``A_cl(S)`` (``Z = 0``) and the formation scale
    ``||A|| + ||L|| ||M|| ||W||`` (Frobenius)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    subs = [network.subsystems[k] for k in S]
    A = sp.block_diag([s.A for s in subs], format="csr")
    L = sp.block_diag([s.L for s in subs], format="csr")
    W = sp.block_diag([s.W for s in subs], format="csr")
    op = np.concatenate([[0], np.cumsum([s.p for s in subs])]).astype(int)
    oq = np.concatenate([[0], np.cumsum([s.q for s in subs])]).astype(int)
    loc = {network.ids[k]: i for i, k in enumerate(S)}
    rows, cols, vals = [], [], []
    for (to, frm), Mij in network.couplings.items():
        if to in loc and frm in loc:
            r, c = np.nonzero(Mij)
            rows.append(op[loc[to]] + r)
            cols.append(oq[loc[frm]] + c)
            vals.append(Mij[r, c])
    M = sp.csr_matrix((np.concatenate(vals) if vals else np.zeros(0),
                       (np.concatenate(rows) if rows else np.zeros(0, dtype=int),
                        np.concatenate(cols) if cols else np.zeros(0, dtype=int))),
                      shape=(int(op[-1]), int(oq[-1])))
    acl = (A + L @ M @ W).tocsr()

    def fro(X: Any) -> float:
        return float(spla.norm(X)) if X.nnz else 0.0

    return acl, fro(A) + fro(L) * fro(M) * fro(W)


def pattern_certificate(network: Network, members: Sequence[int],
                        clusters: Sequence[Sequence[int]] = (), *, decay: float = 0.0,
                        eps: float = 1.0, radius: int = 0) -> PatternCertificate:
    """Certify every subset of ``members`` at once, with full Lyapunov blocks on clusters.

    See the module docstring for the LMIs and the proof. One CLARABEL problem (chordal
    decomposition) holds the base cone and ``sum_m 2^|H_m|`` pattern cones; the answer
    is re-checked cone by cone in numpy before it is reported as holding.

    Parameters
    ----------
    network : Network
    members : sequence of int
        ``S``: positions (0..N-1) in ``network``; every ``Z_k = 0`` there.
    clusters : sequence of sequence of int
        Disjoint hard clusters inside ``members``, each of at most :data:`MAX_CLUSTER`
        subsystems; their near regions must be disjoint and not adjacent.
    decay : float
        ``a >= 0``: the LMIs are written for ``A + a I``.
    eps : float
        Margin of every cone (``> 0``; ``P >= I`` normalises).
    radius : {0, 1}
        Near region ``N_m``: the cluster, or the cluster and its neighbours in ``S``.

    Returns
    -------
    PatternCertificate
        ``holds`` is False (with a ``reason``) when the LMIs are infeasible, the solver
        fails or the numpy re-check fails; never a false ``holds``.

    Raises
    ------
    InvalidOptionError
        Bad positions, clusters not inside ``members``, overlapping clusters or near
        regions, adjacent near regions, a cluster larger than :data:`MAX_CLUSTER`,
        algebraic loops among the members, ``decay < 0``, ``eps <= 0``, ``radius``
        not 0 or 1.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "abc"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]],
    ...                   ("b", "c"): [[0.5]], ("c", "b"): [[0.5]]})
    >>> cert = pattern_certificate(net, [0, 1, 2], [[0, 1]])
    >>> cert.holds, cert.n_cones, cert.decay_bound < 0
    (True, 5, True)
    """
    import scipy.sparse as sp

    from ..sdp import SparseSDP

    t0 = time.perf_counter()
    S = tuple(sorted(_positions(network, members, "members")))
    if isinstance(radius, bool) or radius not in (0, 1):
        raise InvalidOptionError(f"radius == {radius!r}, must be 0 or 1")
    if not (isinstance(decay, int | float) and math.isfinite(decay) and decay >= 0):
        raise InvalidOptionError(f"decay == {decay!r}, must be a finite number >= 0")
    if not (isinstance(eps, int | float) and math.isfinite(eps) and eps > 0):
        raise InvalidOptionError(f"eps == {eps!r}, must be a finite number > 0")
    a, eps = float(decay), float(eps)
    cl: list[tuple[int, ...]] = []
    seen: set[int] = set()
    for m, H in enumerate(clusters):
        Hs = tuple(sorted(_positions(network, H, f"cluster {m}")))
        if len(Hs) > MAX_CLUSTER:
            raise InvalidOptionError(f"cluster {m} has {len(Hs)} subsystems, at most "
                                     f"MAX_CLUSTER = {MAX_CLUSTER}")
        if not set(Hs) <= set(S):
            raise InvalidOptionError(f"cluster {m} ({sorted(set(Hs) - set(S))}) is not "
                                     "inside the members")
        if set(Hs) & seen:
            raise InvalidOptionError(f"cluster {m} overlaps another cluster "
                                     f"({sorted(set(Hs) & seen)})")
        seen |= set(Hs)
        cl.append(Hs)
    if network.is_discrete:
        raise InvalidOptionError("the pattern certificate is a " + CONTINUOUS_ONLY)
    loops = [network.ids[k] for k in S if np.any(network.subsystems[k].Z)]
    if loops:
        raise InvalidOptionError(
            f"algebraic loops among the members (Z != 0 at {', '.join(loops[:5])}): "
            "A_cl(I) is not a principal submatrix; use the dissipativity certificate")
    near, far, inter = _layout(network, S, cl, radius)

    acl, scale = _closed_loop(network, S)
    n = acl.shape[0]
    loc = {k: i for i, k in enumerate(S)}
    off = np.concatenate([[0], np.cumsum([network.subsystems[k].n for k in S])]).astype(int)

    def states(ks: Sequence[int]) -> NDArray[np.int64]:
        if not ks:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(off[loc[k]], off[loc[k] + 1]) for k in ks])

    def sizes(ks: Sequence[int]) -> list[int]:
        return [int(off[loc[k] + 1] - off[loc[k]]) for k in ks]

    def sel(rows: int, start: int, d: int) -> Any:
        """Selector ``[0 I 0]`` of ``rows`` coordinates from ``start`` in ``d``."""
        return sp.csr_matrix((np.ones(rows), (np.arange(rows), start + np.arange(rows))),
                             shape=(rows, d))

    shifted = (acl + a * sp.identity(n, format="csr")).tocsr()
    sdp = SparseSDP()
    pblocks: list[int] = []               # every P block (re-checked >= I)
    Pf = {f: sdp.add_block(nf, trace_weight=1.0) for f, nf in zip(far, sizes(far), strict=True)}
    pblocks += list(Pf.values())
    Dm = [sdp.add_block(int(sum(sizes(d))), trace_weight=0.0) if d else -1 for d in inter]
    # cone records for the numpy re-check: (kind, region R, full block?, m)
    records: list[tuple[str, tuple[int, ...], tuple[int, ...], int, dict[int, int]]] = []
    if far:
        fs = states(far)
        Aff = shifted[fs][:, fs]
        dF = fs.size
        terms = []
        for m, d in enumerate(inter):
            if d:
                # -E^T D E with E the states of d_m inside F's coordinates
                fl = np.searchsorted(fs, states(d))
                E = sp.csr_matrix((np.ones(fl.size), (np.arange(fl.size), fl)),
                                  shape=(fl.size, dF))
                terms.append((Dm[m], E, -0.5 * E))
        starts = [int(np.searchsorted(fs, off[loc[f]])) for f in far]
        sdp.add_block_row_cone([Pf[f] for f in far], starts, -Aff,
                               -eps * sp.identity(dF, format="csr"), terms=terms)
        records.append(("base", tuple(far), (), -1, {}))
    for m, (H, Nm, d) in enumerate(zip(cl, near, inter, strict=True)):
        ring = [k for k in Nm if k not in H]
        for h in range(len(H) + 1):
            for Hp in combinations(H, h):
                R = ring + list(Hp)
                U = R + d
                if not U:
                    continue
                us = states(U)
                dU = us.size
                nR = int(sum(sizes(R)))
                Aun = shifted[us][:, us].tolil()
                Aun[nR:, nR:] = 0.0                # the d-d block belongs to the base
                blk: dict[int, int] = {}
                bl, st = [], []
                rs = sizes(ring)
                for j, s0, nj in zip(ring, np.cumsum([0] + rs)[:-1], rs, strict=True):
                    blk[j] = sdp.add_block(nj, trace_weight=1.0)
                    bl.append(blk[j])
                    st.append(int(s0))
                if Hp:
                    t = sdp.add_block(int(sum(sizes(Hp))), trace_weight=1.0)
                    blk[-1] = t
                    bl.append(t)
                    st.append(int(sum(sizes(ring))))
                pblocks += list(blk.values())
                s0 = nR
                for f, nf in zip(d, sizes(d), strict=True):
                    bl.append(Pf[f])
                    st.append(s0)
                    s0 += nf
                terms = []
                if d:
                    E = sel(dU - nR, nR, dU)
                    terms.append((Dm[m], E, 0.5 * E))
                sdp.add_block_row_cone(bl, st, -Aun.tocsr(),
                                       -eps * sp.identity(dU, format="csr"), terms=terms)
                records.append(("pattern", tuple(R), tuple(Hp), m, blk))
    for t in pblocks:
        sdp.add_lower_bound(t, 1.0)
    n_cones = len(records)

    def failed(status: str, solver: str, reason: str, notes: list[str]
               ) -> PatternCertificate:
        return PatternCertificate(False, S, tuple(cl), a, math.nan, math.nan, n_cones,
                                  status, solver, time.perf_counter() - t0, reason, notes)

    notes: list[str] = []
    res = None
    # without the chordal decomposition CLARABEL holds every cone's svec x svec block
    # dense (a 400-state cone: 45 GB, an abort that no except clause catches): the retry
    # without it is made only for small cones
    retry = max(sdp.cone_sizes) <= DENSE_CONE_MAX_STATES
    for chordal in (True, False) if retry else (True,):
        try:
            res = sdp.solve(chordal=chordal)
            break
        except InfeasibleError as exc:
            return failed("infeasible", "CLARABEL (direct)",
                          f"no pattern certificate with these clusters ({exc})", notes)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # noqa: BLE001 - includes clarabel panics
            msg = str(exc).splitlines()[0] if str(exc) else ""
            notes.append(f"pattern certificate: CLARABEL "
                         f"{'with' if chordal else 'without'} chordal decomposition failed "
                         f"({type(exc).__name__}: {msg})"
                         + ("; retried without it" if chordal and retry else
                            "" if not chordal else
                            "; not retried without it (a cone of "
                            f"{max(sdp.cone_sizes)} states would be held dense)"))
    if res is None:
        return failed("failed", "CLARABEL (direct)", "the solver failed: " + notes[-1], notes)
    if res.status == "optimal_inaccurate":
        notes.append(f"pattern certificate: {res.solver} returned an inaccurate solution; "
                     "accepted only after the numpy re-check with margin")

    # ---- numpy re-check of every cone, from the blocks
    V = res.blocks
    pmin = min(min_eig_sym(V[t]) for t in pblocks)
    pmax = max(float(np.linalg.eigvalsh(V[t])[-1]) for t in pblocks)
    worst = -math.inf
    for kind, region, Hp, m, blk in records:
        if kind == "base":
            fs = states(far)
            P = sp.block_diag([V[Pf[f]] for f in far], format="csr")
            Aff = shifted[fs][:, fs]
            X = Aff.T @ P + P @ Aff
            for mm, d in enumerate(inter):
                if d:
                    ix = np.searchsorted(fs, states(d))
                    E = sp.csr_matrix((np.ones(ix.size), (np.arange(ix.size), ix)),
                                      shape=(ix.size, fs.size))
                    X = X + E.T @ sp.csr_matrix(V[Dm[mm]]) @ E
            worst = max(worst, verified_max_eig(X))
            continue
        d = inter[m]
        ring = [k for k in region if k not in Hp]
        parts = [V[blk[j]] for j in ring] + ([V[blk[-1]]] if Hp else []) \
            + [V[Pf[f]] for f in d]
        us = states(list(region) + d)
        Au = shifted[us][:, us].toarray()
        nR = int(sum(sizes(region)))
        Au[nR:, nR:] = 0.0
        PU = _blkdiag(parts)
        X = Au.T @ PU + PU @ Au
        if d:
            X[nR:, nR:] -= V[Dm[m]]
        worst = max(worst, verified_max_eig(X))
    form = EIG_BACKWARD_FACTOR * n * EPS * (scale + a * math.sqrt(n))
    top = worst + 2 * pmax * form
    frac = CERTIFICATE_MARGIN_FRACTION
    ok = bool(pmin > frac and top < -frac * eps)
    if not ok:
        return PatternCertificate(
            False, S, tuple(cl), a, math.nan, worst, n_cones, res.status, res.solver,
            time.perf_counter() - t0,
            f"solver answer failed the numpy re-check (min eig P = {pmin:.3g}, worst cone "
            f"max eig = {worst:.3g}, needed < {-frac * eps:.3g})", notes)
    kept: dict[str, Any] = {
        "near": near, "far": far, "inter": inter, "radius": radius,
        "P_far": {f: V[Pf[f]] for f in far},
        "D": [V[Dm[m]] if d else None for m, d in enumerate(inter)],
        "patterns": [(m, Hp, {j: V[t] for j, t in blk.items() if j != -1},
                      V[blk[-1]] if Hp else None)
                     for kind, _region, Hp, m, blk in records if kind == "pattern"]}
    return PatternCertificate(True, S, tuple(cl), a, -a + top / (2 * pmax), worst, n_cones,
                              res.status, res.solver, time.perf_counter() - t0, "", notes,
                              kept)


def _blkdiag(parts: list[FloatArray]) -> FloatArray:
    """Dense block diagonal matrix of square blocks."""
    nt = sum(p.shape[0] for p in parts)
    out = np.zeros((nt, nt))
    o = 0
    for p in parts:
        k = p.shape[0]
        out[o:o + k, o:o + k] = p
        o += k
    return out
