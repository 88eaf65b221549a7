"""Batched numerics over many sub-networks: gather, well-posedness, spectral abscissa.

The exact Assumption 1 check, the brute-force check and the design verification all
evaluate the same quantities on thousands of small matrices. This module builds them
as stacked arrays (one ``(batch, d, d)`` array per shape) straight from the network's
block-diagonal stacks by fancy indexing, so that no Python work is done per subset
except grouping.

A *subset* is a sorted tuple of subsystem positions ``0..N-1``; a *row batch* is an
``int64`` array of shape ``(b, k)`` of such subsets of equal size ``k``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import InvalidOptionError
from .numerics import (
    EPS,
    STABLE,
    UNDECIDED,
    WELL_POSED_RTOL,
    AbscissaBounds,
    growth_bounds,
    singular_rtol,
    structurally_invertible,
)
from .system import Network

__all__ = [
    "ClosedLoopBatch",
    "ComponentValues",
    "closed_loop_batches",
    "component_masks",
    "evaluate_components",
    "gather_blocks",
    "group_by_size",
    "masks_to_rows",
    "rows_to_masks",
    "SubsetValues",
    "adjacency_bitmasks",
    "bounds_where",
    "combine_components",
    "exact_step_rows",
    "spectral_abscissa",
    "spectral_abscissa_batch",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Upper bound on the number of float64 entries of one gathered stack.
MAX_STACK_ENTRIES = 2**24


def spectral_abscissa(a: FloatArray) -> float:
    """Largest real part of the eigenvalues of a square matrix.

    Examples
    --------
    >>> spectral_abscissa(np.array([[-1.0, 5.0], [0.0, -2.0]]))
    -1.0
    """
    if a.size == 0:
        return -np.inf
    return float(np.max(np.linalg.eigvals(a).real))


def spectral_abscissa_batch(stack: FloatArray) -> FloatArray:
    """Spectral abscissa of each matrix of a ``(b, d, d)`` stack.

    Examples
    --------
    >>> spectral_abscissa_batch(np.stack([np.diag([-1.0, 2.0]), -np.eye(2)])).tolist()
    [2.0, -1.0]
    """
    if stack.shape[0] == 0:
        return np.zeros(0)
    if stack.shape[-1] == 0:
        return np.full(stack.shape[0], -np.inf)
    return np.asarray(np.linalg.eigvals(stack).real.max(axis=-1), dtype=float)


def group_by_size(subsets: Iterable[Sequence[int]]) -> dict[int, IntArray]:
    """Group subsets by their number of members.

    Returns
    -------
    dict
        ``{k: int64 array (count, k)}``, rows in the order met.

    Examples
    --------
    >>> {k: v.tolist() for k, v in group_by_size([(0,), (0, 2), (1,)]).items()}
    {1: [[0], [1]], 2: [[0, 2]]}
    """
    groups: dict[int, list[Sequence[int]]] = {}
    for s in subsets:
        groups.setdefault(len(s), []).append(s)
    return {k: np.asarray(v, dtype=np.int64).reshape(len(v), k) for k, v in groups.items()}


def _gather(network: Network, rows: IntArray, signal: str) -> IntArray:
    """Stacked-signal indices of each row (``(b, total)``); rows must share the total."""
    off = network.offsets[signal]
    sizes = np.diff(off)
    b = rows.shape[0]
    if sizes.size and np.all(sizes == sizes[0]):
        s = int(sizes[0])
        idx = (off[rows][:, :, None] + np.arange(s)[None, None, :]).reshape(b, -1)
        return idx.astype(np.int64)
    # concatenated ranges, without any (b, N) intermediate
    sz = sizes[rows].ravel()
    starts = off[rows].ravel()
    total = int(sz.sum())
    first = np.cumsum(sz) - sz
    idx = np.arange(total, dtype=np.int64) - np.repeat(first, sz) + np.repeat(starts, sz)
    per = total // b if b else 0
    return idx.reshape(b, per).astype(np.int64)


def gather_blocks(matrix: Any, rix: IntArray, cix: IntArray) -> FloatArray:
    """``matrix[rix[r]][:, cix[r]]`` for every row ``r``, as a dense ``(b, r, c)`` stack,
    from a sparse (CSR) or dense matrix; memory linear in the stored entries touched.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> m = sp.csr_matrix(np.arange(9.0).reshape(3, 3))
    >>> gather_blocks(m, np.array([[0, 2], [1, 2]]), np.array([[0, 2], [0, 1]])).tolist()
    [[[0.0, 2.0], [6.0, 8.0]], [[3.0, 4.0], [6.0, 7.0]]]
    """
    import scipy.sparse as sp

    b, r = rix.shape
    c = cix.shape[1]
    if not sp.issparse(matrix):
        return np.asarray(matrix[rix[:, :, None], cix[:, None, :]], dtype=float)
    out = np.zeros((b, r, c))
    if b == 0 or r == 0 or c == 0:
        return out
    ncols = matrix.shape[1]
    sub = matrix.tocsr()[rix.ravel()].tocoo()
    if sub.nnz == 0:
        return out
    batch = sub.row // r
    keys = (np.arange(b, dtype=np.int64)[:, None] * ncols + cix).ravel()
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    want = batch.astype(np.int64) * ncols + sub.col
    pos = np.minimum(np.searchsorted(sorted_keys, want), sorted_keys.size - 1)
    hit = sorted_keys[pos] == want
    out[batch[hit], sub.row[hit] % r, order[pos[hit]] % c] = sub.data[hit]
    return out


def _split_by_totals(network: Network, rows: IntArray) -> Iterator[IntArray]:
    """Split a row batch so that every part has equal signal totals and bounded size."""
    tot = np.stack([np.diff(network.offsets[s])[rows].sum(axis=1) for s in "npql"], axis=1)
    keys, inverse = np.unique(tot, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    for g in range(keys.shape[0]):
        part = rows[inverse == g]
        d = int(max(keys[g][0], keys[g][2], 1))
        per = max(1, MAX_STACK_ENTRIES // (4 * d * d))
        for start in range(0, part.shape[0], per):
            yield part[start : start + per]


@dataclass(frozen=True)
class ClosedLoopBatch:
    """Closed-loop matrices of a batch of equally sized sub-networks.

    Attributes
    ----------
    rows : ndarray (b, k)
        The subsets (positions).
    rcond : ndarray (b,)
        Reciprocal condition number of ``I - Z_I M_II`` (1.0 without algebraic loops or
        when invertible by structure).
    well_posed : ndarray of bool (b,)
        ``I - Z_I M_II`` is invertible (see :mod:`retro_lmi.numerics`: by structure, by
        its singular values, or by its exact determinant).
    A_cl : ndarray (b, n_I, n_I)
        ``A_cl(I)``; rows that are ill-posed hold NaN.
    C_cl : ndarray (b, l_I, n_I) or None
        ``C_cl(I)`` when asked for (``with_output=True``).
    x_index, y_index : ndarray (b, n_I), (b, l_I) or None
        Indices of the members' states and measurements in the network's stacks.
    scale : ndarray (b,) or None
        Scale of the data ``A_cl(I)`` was formed from (``|| |A| + |L| |M Phi^-1 W| ||_F``,
        times ``1 / rcond`` with algebraic loops that no structure settles): the error
        radius of :func:`~retro_lmi.numerics.abscissa_bounds` is relative to it.
    network : Network or None
        The network the rows belong to (for the exact step of :meth:`bounds`).
    """

    rows: IntArray
    rcond: FloatArray
    well_posed: NDArray[np.bool_]
    A_cl: FloatArray
    C_cl: FloatArray | None = None
    x_index: IntArray | None = None
    y_index: IntArray | None = None
    scale: FloatArray | None = None
    network: Network | None = field(default=None, repr=False, compare=False)

    def bounds(self, margin: float = 0.0, exact_step: bool = True) -> AbscissaBounds:
        """Abscissa enclosures of ``A_cl`` for the well-posed rows (ill-posed rows:
        value NaN, interval ``(-inf, inf)``).

        Parameters
        ----------
        margin : float
            Stable means abscissa ``< -margin``.
        exact_step : bool
            Decide the well-posed rows the enclosures leave undecided (those whose
            ``A_cl`` could not be formed in floats included) in exact rational
            arithmetic (:func:`exact_step_rows`); needs :attr:`network`.

        Returns
        -------
        AbscissaBounds
        """
        discrete = self.network is not None and self.network.is_discrete
        bd = bounds_where(self.A_cl, self.well_posed, self.scale, margin, discrete=discrete)
        if not exact_step or self.network is None:
            return bd
        return exact_step_rows(self.network, self.rows, bd, self.well_posed, margin)


def exact_step_rows(network: Network, rows: IntArray, bounds: AbscissaBounds,
                    ok: NDArray[np.bool_], margin: float) -> AbscissaBounds:
    """The exact step (:func:`retro_lmi.exact.decide_undecided`) on the rows ``ok`` of
    a batch of strongly connected subsets that the float enclosures leave undecided:
    ``A_cl(I)`` formed in exact rationals from the stored floats, then the Hurwitz
    test of its characteristic polynomial shifted by the margin.

    Parameters
    ----------
    network : Network
    rows : int64 array (b, k)
        The subsets (positions).
    bounds : AbscissaBounds
        Their float enclosures.
    ok : bool array (b,)
        Well-posed rows (the others are left as they are).
    margin : float

    Returns
    -------
    AbscissaBounds
        With the exact verdicts (see :class:`~retro_lmi.numerics.AbscissaBounds`).
    """
    if rows.shape[0] == 0 or not np.any(bounds.classify(margin)[ok] == UNDECIDED):
        return bounds
    # python-flint is loaded only when a block needs it
    from .exact import closed_loop_exact, decide_undecided

    states = int(np.diff(network.offsets["n"])[rows[0]].sum())

    def matrix_of(r: int) -> Any:
        cl = closed_loop_exact(network, [int(x) for x in rows[r]])
        return cl.A if cl.well_posed else None

    return decide_undecided(bounds, margin, matrix_of, eligible=ok, states=states,
                            loops=network.has_algebraic_loops,
                            discrete=network.is_discrete)


def bounds_where(stack: FloatArray, ok: NDArray[np.bool_], scale: FloatArray | None,
                 margin: float, *, discrete: bool = False) -> AbscissaBounds:
    """:func:`~retro_lmi.numerics.growth_bounds` on the rows ``ok`` of a stack (the
    spectral abscissa, or ``rho - 1`` in discrete time); the other rows get value NaN
    and the interval ``(-inf, inf)``."""
    nb = stack.shape[0]
    value = np.full(nb, np.nan)
    lower = np.full(nb, -np.inf)
    upper = np.full(nb, np.inf)
    cond = np.full(nb, np.inf)
    if np.any(ok):
        b = growth_bounds(stack[ok], None if scale is None else scale[ok], margin=margin,
                          discrete=discrete)
        value[ok], lower[ok], upper[ok], cond[ok] = b.value, b.lower, b.upper, b.condition
        if scale is not None:
            # no information where the matrix could not be formed accurately
            value[ok & ~np.isfinite(scale)] = np.nan
    return AbscissaBounds(value, lower, upper, cond)


def _frob_rows(stack: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(np.sum(stack * stack, axis=(-2, -1))), dtype=float)


def _closed_loop_part(network: Network, rows: IntArray, rtol: float | None,
                      with_output: bool = False) -> ClosedLoopBatch:
    st = network.sparse
    ix = _gather(network, rows, "n")
    iy = _gather(network, rows, "l") if with_output else None
    b = ix.shape[0]
    if not network.has_algebraic_loops:
        full_a, full_c, full_abs = _full_closed_loop(network)
        acl = gather_blocks(full_a, ix, ix)
        ccl = gather_blocks(full_c, iy, ix) if iy is not None else None
        scale = _frob_rows(gather_blocks(full_abs, ix, ix))
        return ClosedLoopBatch(rows, np.ones(b), np.ones(b, dtype=bool), acl, ccl, ix, iy,
                               scale, network)
    iv = _gather(network, rows, "p")
    iw = _gather(network, rows, "q")
    A = gather_blocks(st["A"], ix, ix)
    C = gather_blocks(st["C"], iy, ix) if iy is not None else None
    q = iw.shape[1]
    if q == 0 or iv.shape[1] == 0:
        return ClosedLoopBatch(rows, np.ones(b), np.ones(b, dtype=bool), A, C, ix, iy,
                               _frob_rows(A), network)
    L = gather_blocks(st["L"], ix, iv)
    W = gather_blocks(st["W"], iw, ix)
    Z = gather_blocks(st["Z"], iw, iv)
    M = gather_blocks(st["M"], iv, iw)
    phi = np.eye(q)[None, :, :] - Z @ M
    rcond = np.ones(b)
    ok = np.ones(b, dtype=bool)
    amplify = np.ones(b)
    if not _structurally_well_posed(network):
        sv = np.linalg.svd(phi, compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            rcond = np.where(sv[:, 0] > 0, sv[:, -1] / sv[:, 0], 0.0)
        thr = max(singular_rtol(q), WELL_POSED_RTOL if rtol is None else rtol)
        amplify = np.where(rcond > 0, 1.0 / np.maximum(rcond, EPS * EPS), np.inf)
        for r in np.nonzero(~(rcond > thr))[0]:
            if structurally_invertible(Z[r] != 0, M[r] != 0):
                rcond[r], amplify[r] = 1.0, 1.0
                continue
            if rcond[r] > singular_rtol(q):
                continue  # provably invertible by its singular values
            from .exact import exact_det_is_zero

            zero = exact_det_is_zero(Z[r], M[r])
            # exactly singular: ill-posed. A nonzero determinant (or one too large to
            # compute) of a matrix singular to working precision: invertible or not
            # known, and A_cl cannot be formed accurately: an unbounded error scale
            # makes the abscissa interval (-inf, inf), so the float verdict is
            # undecided (the exact step of ClosedLoopBatch.bounds decides it). A
            # determinant too large to compute (None) is not a proof of ill-posedness:
            # such a row stays "well-posed unknown" with an undecided abscissa
            ok[r] = zero is not True
            amplify[r] = np.inf
    acl = np.full_like(A, np.nan)
    ccl = None if C is None else np.full_like(C, np.nan)
    scale = np.full(b, np.inf)
    # rows that are invertible but singular to working precision cannot be formed:
    # placeholders with an infinite error scale (interval (-inf, inf): undecided)
    vague = ok & ~np.isfinite(amplify)
    acl[vague] = 0.0
    if ccl is not None:
        ccl[vague] = 0.0
    form = ok & np.isfinite(amplify)
    if np.any(form):
        x = M[form] @ _solve_rows(phi[form], W[form])
        acl[form] = A[form] + L[form] @ x
        absx = _frob_rows(np.abs(A[form]) + np.abs(L[form]) @ np.abs(x))
        scale[form] = absx * np.maximum(amplify[form], 1.0)
        if ccl is not None and C is not None and iy is not None:
            E = gather_blocks(st["E"], iy[form], iv[form])
            ccl[form] = C[form] + E @ x
    return ClosedLoopBatch(rows, rcond, ok, acl, ccl, ix, iy, scale, network)


def _solve_rows(phi: FloatArray, rhs: FloatArray) -> FloatArray:
    """Batched ``phi^-1 rhs``; a row whose LU breaks down gets least squares."""
    try:
        return np.asarray(np.linalg.solve(phi, rhs))
    except np.linalg.LinAlgError:
        return np.stack([np.linalg.lstsq(p, r, rcond=None)[0] for p, r in zip(phi, rhs,
                                                                            strict=True)])


_STRUCT_CACHE_ATTR = "_retro_lmi_structurally_well_posed"


def _structurally_well_posed(network: Network) -> bool:
    """Whether ``I - Z M`` of the full network is invertible by structure (then so is
    every ``I - Z_I M_II``: the channel graph of a sub-network is a subgraph)."""
    cached = network.__dict__.get(_STRUCT_CACHE_ATTR)
    if cached is None:
        st = network.sparse
        cached = structurally_invertible(st["Z"] != 0, st["M"] != 0)
        network.__dict__[_STRUCT_CACHE_ATTR] = cached
    return bool(cached)


_FULL_CACHE_ATTR = "_retro_lmi_full_closed_loop"


def _full_closed_loop(network: Network) -> tuple[Any, Any, Any]:
    """``A + L M W`` and ``C + E M W`` of the full network (principal blocks give
    ``A_cl(I)``, ``C_cl(I)`` when ``Z = 0``), and ``|A| + |L| |M| |W|`` (the scale of
    the rounding made in forming them), all sparse (CSR)."""
    cached = network.__dict__.get(_FULL_CACHE_ATTR)
    if cached is None:
        st = network.sparse
        mw = (st["M"] @ st["W"]).tocsr()
        absa = abs(st["A"]) + abs(st["L"]) @ (abs(st["M"]) @ abs(st["W"]))
        cached = ((st["A"] + st["L"] @ mw).tocsr(), (st["C"] + st["E"] @ mw).tocsr(),
                  absa.tocsr())
        network.__dict__[_FULL_CACHE_ATTR] = cached
    return cached[0], cached[1], cached[2]


def closed_loop_batches(
    network: Network,
    subsets: Iterable[Sequence[int]] | dict[int, IntArray],
    *,
    rtol: float | None = None,
    with_output: bool = False,
) -> Iterator[ClosedLoopBatch]:
    """Closed-loop matrices ``A_cl(I)`` of many sub-networks, batched by shape.

    Parameters
    ----------
    network : Network
    subsets : iterable of sorted position tuples, or ``{k: (b, k) array}``
    rtol : float, optional
        Threshold on the reciprocal condition number of ``I - Z_I M_II`` below which
        the exact determinant decides (default: the size-relative rule of
        :func:`~retro_lmi.numerics.singular_rtol`).
    with_output : bool
        Also compute ``C_cl(I)`` (and the measurement indices).

    Yields
    ------
    ClosedLoopBatch
        One per group of equally shaped sub-networks (in bounded-memory parts).

    Notes
    -----
    Without algebraic loops (every ``Z_i = 0``) ``A_cl(I)`` is the principal block
    submatrix of ``A + L M W`` and is gathered directly. Otherwise
    ``I - Z_I M_II`` is formed, its singular values give the well-posedness test,
    and ``A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I`` is solved in one batched
    call for the well-posed rows. When the channel graph of ``Z M`` has no cycle,
    ``I - Z_I M_II`` is invertible by structure and no singular value is computed.
    The rows should be strongly connected subsets (components): ``A_cl`` of any other
    subset is block triangular over its components, and its abscissa is the largest
    of theirs (:func:`evaluate_components`).

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[2.0]]})
    >>> [b.A_cl.shape for b in closed_loop_batches(net, [(0,), (1,), (0, 1)])]
    [(2, 1, 1), (1, 2, 2)]
    """
    groups = subsets if isinstance(subsets, dict) else group_by_size(subsets)
    for k in sorted(groups):
        rows = np.asarray(groups[k], dtype=np.int64).reshape(-1, k)
        if rows.shape[0] == 0:
            continue
        for part in _split_by_totals(network, rows):
            yield _closed_loop_part(network, part, rtol, with_output)


# ------------------------------------------------------------ structural evaluation
def adjacency_bitmasks(network: Network) -> IntArray:
    """Successor bitmasks of the coupling graph (bit ``u`` of entry ``v``: edge
    ``v -> u``; self-loops dropped), for networks of at most 62 subsystems."""
    n = network.N
    if n > 62:
        raise InvalidOptionError(f"bitmask evaluation needs N <= 62, got {n}")
    succ = np.zeros(n, dtype=np.int64)
    for j, i in network.graph.edges():
        if i != j:
            succ[j] |= np.int64(1) << np.int64(i)
    return succ


def rows_to_masks(rows: IntArray) -> IntArray:
    """Bitmask of each row of positions (``(b, k) -> (b,)``)."""
    return np.bitwise_or.reduce(np.int64(1) << rows.astype(np.int64), axis=1) \
        if rows.shape[1] else np.zeros(rows.shape[0], dtype=np.int64)


def masks_to_rows(masks: IntArray, n: int) -> dict[int, tuple[IntArray, IntArray]]:
    """Group bitmasks by popcount: ``{k: (rows (count, k), positions in masks)}``.

    Examples
    --------
    >>> {k: (r.tolist(), i.tolist()) for k, (r, i) in masks_to_rows(np.array([5, 2]), 3).items()}
    {1: ([[1]], [1]), 2: ([[0, 2]], [0])}
    """
    masks = np.asarray(masks, dtype=np.int64)
    bits = ((masks[:, None] >> np.arange(n, dtype=np.int64)[None, :]) & 1).astype(bool)
    counts = bits.sum(axis=1)
    out: dict[int, tuple[IntArray, IntArray]] = {}
    for k in np.unique(counts):
        if k == 0:
            continue
        sel = np.nonzero(counts == k)[0]
        r, c = np.nonzero(bits[sel])
        out[int(k)] = (c.reshape(sel.size, int(k)).astype(np.int64), sel.astype(np.int64))
    return out


def component_masks(succ: IntArray, masks: IntArray) -> IntArray:
    """Strongly connected component of every member of every subset.

    Parameters
    ----------
    succ : int64 array (N,)
        Successor bitmasks (:func:`adjacency_bitmasks`).
    masks : int64 array (b,)
        Subsets as bitmasks.

    Returns
    -------
    int64 array (b, N)
        Entry ``(r, v)``: the bitmask of the strongly connected component of ``G[I_r]``
        containing ``v`` (0 when ``v`` is not in ``I_r``). Reachability within ``I_r`` is
        found by path doubling on bitsets, vectorised over the subsets.

    Examples
    --------
    A directed cycle 0 -> 1 -> 2 -> 0 and the subsets {0, 1, 2} and {0, 1}:

    >>> succ = np.array([0b010, 0b100, 0b001])
    >>> component_masks(succ, np.array([0b111, 0b011])).tolist()
    [[7, 7, 7], [1, 2, 0]]
    """
    n = succ.shape[0]
    masks = np.asarray(masks, dtype=np.int64)
    pos = np.arange(n, dtype=np.int64)
    member = ((masks[:, None] >> pos[None, :]) & 1).astype(bool)
    pred = np.zeros(n, dtype=np.int64)
    for v in range(n):
        for u in range(n):
            if (int(succ[v]) >> u) & 1:
                pred[u] |= np.int64(1) << np.int64(v)
    if np.array_equal(pred, succ):
        return _components_undirected(succ, masks, member)
    bit = np.int64(1) << pos
    reach = np.where(member, bit[None, :] | (succ[None, :] & masks[:, None]), 0)
    while True:
        new = reach.copy()
        for u in range(n):
            has = ((reach >> u) & 1).astype(bool)
            new |= np.where(has, reach[:, u:u + 1], 0)
        if np.array_equal(new, reach):
            break
        reach = new
    comp = np.zeros_like(reach)
    for u in range(n):
        fwd = (reach >> u) & 1                           # u reachable from v
        back = (reach[:, u:u + 1] >> pos[None, :]) & 1   # v reachable from u
        comp |= (fwd & back) << np.int64(u)
    return comp


def _components_undirected(adj: IntArray, masks: IntArray, member: NDArray[np.bool_]
                           ) -> IntArray:
    """:func:`component_masks` for symmetric coupling (strongly connected = connected):
    minimum-label propagation along the edges with pointer jumping."""
    n = adj.shape[0]
    b = masks.shape[0]
    if all(int(adj[v]) == ((1 << n) - 1) & ~(1 << v) for v in range(n)):
        # complete graph: every subset is connected
        return np.where(member, masks[:, None], 0)
    edges = [(v, u) for v in range(n) for u in range(n) if (int(adj[v]) >> u) & 1]
    # work on (n, b) arrays: every update touches one contiguous row per subsystem
    mem = np.ascontiguousarray(member.T)
    big = np.int8(n)                       # n <= 62: labels fit in int8
    label = np.where(mem, np.arange(n, dtype=np.int8)[:, None], big)
    cols = np.arange(b)[None, :]
    ext = np.full((n + 1, b), big, dtype=np.int8)
    while True:
        new = label.copy()
        for u, v in edges:
            np.minimum(new[v], np.where(mem[u] & mem[v], label[u], big), out=new[v])
        ext[:n] = new
        new = np.where(mem, ext[new, cols], big)   # pointer jumping
        if np.array_equal(new, label):
            break
        label = new
    by_root = np.zeros((n + 1, b), dtype=np.int64)
    every = np.arange(b)
    bit = np.int64(1) << np.arange(n, dtype=np.int64)
    for v in range(n):   # one entry per column for each v: no repeated index
        by_root[label[v], every] |= np.where(mem[v], bit[v], 0)
    return np.ascontiguousarray(np.where(mem, by_root[label, cols], 0).T)


@dataclass(frozen=True)
class ComponentValues:
    """Verdict data of strongly connected sub-networks (one entry per component).

    Attributes
    ----------
    masks : int64 array (u,)
        The components as bitmasks (sorted, unique).
    value, lower, upper : ndarray (u,)
        Computed abscissa and its enclosure (NaN / infinite where ill-posed).
    code : int8 array (u,)
        :data:`~retro_lmi.numerics.STABLE`, ``UNDECIDED`` or ``UNSTABLE`` (the float
        enclosures, then the exact step).
    ill_posed : bool array (u,)
    exact_skipped : (int, float) or None
        ``(states, predicted seconds)`` of the largest component the exact step did not
        attempt (over its budget).
    """

    masks: IntArray
    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    code: NDArray[np.int8]
    ill_posed: NDArray[np.bool_]
    exact_skipped: tuple[int, float] | None = None

    def lookup(self, comp: IntArray) -> IntArray:
        """Index of each component mask of ``comp`` (any shape) in :attr:`masks`."""
        return np.searchsorted(self.masks, comp)


def evaluate_components(network: Network, masks: IntArray, *, margin: float = 0.0,
                        rtol: float | None = None, exact_step: bool = True
                        ) -> ComponentValues:
    """Abscissa enclosures of ``A_cl(C)`` for strongly connected subsets ``C``.

    Parameters
    ----------
    network : Network
    masks : int64 array
        Bitmasks of strongly connected subsets (duplicates allowed; 0 ignored).
    margin, rtol
        See :func:`~retro_lmi.numerics.classify` and :func:`closed_loop_batches`.
    exact_step : bool
        Decide what the float enclosures leave open exactly (see
        :meth:`ClosedLoopBatch.bounds`).

    Returns
    -------
    ComponentValues
    """
    uniq = np.unique(np.asarray(masks, dtype=np.int64))
    uniq = uniq[uniq != 0]
    u = uniq.size
    value = np.full(u, np.nan)
    lower = np.full(u, -np.inf)
    upper = np.full(u, np.inf)
    ill = np.zeros(u, dtype=bool)
    code = np.full(u, UNDECIDED, dtype=np.int8)
    skipped: tuple[int, float] | None = None
    for k, (rows, _) in masks_to_rows(uniq, network.N).items():
        # batches may be regrouped by signal totals: locate their rows by mask
        for batch in closed_loop_batches(network, {k: rows}, rtol=rtol):
            sel = np.searchsorted(uniq, rows_to_masks(batch.rows))
            bd = batch.bounds(margin, exact_step=exact_step)
            value[sel], lower[sel], upper[sel] = bd.value, bd.lower, bd.upper
            code[sel] = bd.classify(margin)
            ill[sel] = ~batch.well_posed
            if bd.exact_skipped is not None and (skipped is None or bd.exact_skipped
                                                 > skipped):
                skipped = bd.exact_skipped
    return ComponentValues(uniq, value, lower, upper, code, ill, skipped)


def classify_codes(lower: FloatArray, upper: FloatArray, margin: float) -> NDArray[np.int8]:
    """:func:`~retro_lmi.numerics.classify` (kept here for the batch code paths)."""
    from .numerics import classify

    return classify(lower, upper, margin)


@dataclass(frozen=True)
class SubsetValues:
    """Per-subset verdict data combined from the subsets' components."""

    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    code: NDArray[np.int8]
    ill_posed: NDArray[np.bool_]


def combine_components(comp: IntArray, cv: ComponentValues) -> SubsetValues:
    """Verdict data of each subset from those of its components: abscissa and bounds
    are the largest over the components (block triangular matrix), the code the worst,
    ill-posed when any component is.

    Parameters
    ----------
    comp : int64 array (b, N)
        :func:`component_masks` of the subsets.
    cv : ComponentValues
        Values of (at least) every component occurring in ``comp``.
    """
    present = comp != 0
    idx = cv.lookup(np.where(present, comp, cv.masks[0] if cv.masks.size else 0))
    idx = np.clip(idx, 0, max(cv.masks.size - 1, 0))

    def agg(arr: FloatArray, fill: float) -> FloatArray:
        vals = np.where(present, arr[idx], fill)
        return np.asarray(vals.max(axis=1), dtype=float)

    ill = np.any(present & cv.ill_posed[idx], axis=1)
    value = agg(np.nan_to_num(cv.value, nan=-np.inf), -np.inf)
    lower = agg(cv.lower, -np.inf)
    upper = agg(cv.upper, -np.inf)
    code = np.where(present, cv.code[idx], STABLE).min(axis=1).astype(np.int8)
    code[ill] = UNDECIDED
    return SubsetValues(value, lower, upper, code, ill)
