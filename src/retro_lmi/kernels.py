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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .system import WELL_POSED_RTOL, Network

__all__ = [
    "ClosedLoopBatch",
    "closed_loop_batches",
    "group_by_size",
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
    member = np.zeros((b, network.N), dtype=bool)
    member[np.arange(b)[:, None], rows] = True
    expanded = np.repeat(member, sizes, axis=1)
    r, c = np.nonzero(expanded)
    total = int(sizes[rows[0]].sum()) if b else 0
    return c.reshape(b, total).astype(np.int64)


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
        Reciprocal condition number of ``I - Z_I M_II`` (1.0 without algebraic loops).
    well_posed : ndarray of bool (b,)
        ``rcond > rtol``.
    A_cl : ndarray (b, n_I, n_I)
        ``A_cl(I)``; rows that are ill-posed hold NaN.
    C_cl : ndarray (b, l_I, n_I) or None
        ``C_cl(I)`` when asked for (``with_output=True``).
    x_index, y_index : ndarray (b, n_I), (b, l_I) or None
        Indices of the members' states and measurements in the network's stacks.
    """

    rows: IntArray
    rcond: FloatArray
    well_posed: NDArray[np.bool_]
    A_cl: FloatArray
    C_cl: FloatArray | None = None
    x_index: IntArray | None = None
    y_index: IntArray | None = None


def _closed_loop_part(network: Network, rows: IntArray, rtol: float,
                      with_output: bool = False) -> ClosedLoopBatch:
    st = network.stacked
    ix = _gather(network, rows, "n")
    iy = _gather(network, rows, "l") if with_output else None
    b = ix.shape[0]
    if not network.has_algebraic_loops:
        full_a, full_c = _full_closed_loop(network)
        acl = full_a[ix[:, :, None], ix[:, None, :]]
        ccl = full_c[iy[:, :, None], ix[:, None, :]] if iy is not None else None
        return ClosedLoopBatch(rows, np.ones(b), np.ones(b, dtype=bool), acl, ccl, ix, iy)
    iv = _gather(network, rows, "p")
    iw = _gather(network, rows, "q")
    A = st["A"][ix[:, :, None], ix[:, None, :]]
    C = st["C"][iy[:, :, None], ix[:, None, :]] if iy is not None else None
    q = iw.shape[1]
    if q == 0 or iv.shape[1] == 0:
        return ClosedLoopBatch(rows, np.ones(b), np.ones(b, dtype=bool), A, C, ix, iy)
    L = st["L"][ix[:, :, None], iv[:, None, :]]
    W = st["W"][iw[:, :, None], ix[:, None, :]]
    Z = st["Z"][iw[:, :, None], iv[:, None, :]]
    M = st["M"][iv[:, :, None], iw[:, None, :]]
    phi = np.eye(q)[None, :, :] - Z @ M
    sv = np.linalg.svd(phi, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        rcond = np.where(sv[:, 0] > 0, sv[:, -1] / sv[:, 0], 0.0)
    ok = rcond > rtol
    acl = np.full_like(A, np.nan)
    ccl = None if C is None else np.full_like(C, np.nan)
    if np.any(ok):
        x = M[ok] @ np.linalg.solve(phi[ok], W[ok])
        acl[ok] = A[ok] + L[ok] @ x
        if ccl is not None and C is not None and iy is not None:
            E = st["E"][iy[ok][:, :, None], iv[ok][:, None, :]]
            ccl[ok] = C[ok] + E @ x
    return ClosedLoopBatch(rows, rcond, ok, acl, ccl, ix, iy)


_FULL_CACHE_ATTR = "_retro_lmi_full_closed_loop"


def _full_closed_loop(network: Network) -> tuple[FloatArray, FloatArray]:
    """``A + L M W`` and ``C + E M W`` of the full network (principal blocks give
    ``A_cl(I)``, ``C_cl(I)`` when ``Z = 0``)."""
    cached = network.__dict__.get(_FULL_CACHE_ATTR)
    if cached is None:
        st = network.stacked
        mw = st["M"] @ st["W"]
        cached = (st["A"] + st["L"] @ mw, st["C"] + st["E"] @ mw)
        network.__dict__[_FULL_CACHE_ATTR] = cached
    return cached[0], cached[1]


def closed_loop_batches(
    network: Network,
    subsets: Iterable[Sequence[int]] | dict[int, IntArray],
    *,
    rtol: float = WELL_POSED_RTOL,
    with_output: bool = False,
) -> Iterator[ClosedLoopBatch]:
    """Closed-loop matrices ``A_cl(I)`` of many sub-networks, batched by shape.

    Parameters
    ----------
    network : Network
    subsets : iterable of sorted position tuples, or ``{k: (b, k) array}``
    rtol : float
        Well-posedness threshold on the reciprocal condition number.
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
    call for the well-posed rows.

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
