"""A small sparse SDP builder solved straight in CLARABEL (no cvxpy compilation).

The problems are linear matrix inequalities in symmetric block variables ``V_t``
(size ``b_t``)::

    minimise    sum_t trace(W_t V_t)
    subject to  sum_t (L_t^T V_t R_t + R_t^T V_t L_t) + C  >=  0     (one cone each)

with sparse ``L_t, R_t`` (``b_t x d``) and a constant symmetric ``C`` (``d x d``). A
Lyapunov inequality ``A^T P + P A <= -eps I`` with ``P = blkdiag(P_k)`` is one cone with
the terms ``L_k = E_k``, ``R_k = -E_k A`` (``E_k`` selects the states of block ``k``)
and ``C = -eps I``; a normalisation ``V >= c I`` is ``L = I``, ``R = I / 2``, ``C = -c I``
(:meth:`SparseSDP.add_lower_bound`).

Vectorisation
    The unknowns are the upper triangles of the ``V_t``, column by column (the layout of
    :func:`~retro_lmi.lmi.svec_index`). ``vec(L^T V R) = (R^T kron L^T) vec(V)``
    (column-major ``vec``) is formed with :func:`scipy.sparse.kron`; its rows and columns
    are then folded onto the scaled upper-triangle vectors in index arithmetic: entry
    ``(i, j)`` of ``M = L^T V R`` adds to ``svec(M + M^T)`` at ``(min(i, j), max(i, j))``
    with weight 2 on the diagonal and ``sqrt(2)`` off it, and ``V_ac = V_ca`` is the
    unknown ``(min(a, c), max(a, c))``. No python loop runs over matrix entries.
CLARABEL form
    Each cone is a ``PSDTriangleConeT`` on ``s = svec(C) + G x = b - A x`` (``A = -G``);
    the sparsity of ``G`` is the cone's sparsity pattern, so CLARABEL's chordal
    decomposition (merge method ``parent_child``, which avoids a known panic of the
    default ``clique_graph`` merge) sees the coupling graph.

The answer is the solver's: callers re-verify every inequality in numpy before they
report anything as certified. clarabel and scipy are imported inside the functions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import InfeasibleError, InvalidOptionError, SolverError, SolverTimeLimit
from .options import check_time_limit

__all__ = ["SDPResult", "SparseSDP"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_R2 = math.sqrt(2.0)


def _coo(X: Any) -> tuple[tuple[IntArray, IntArray, FloatArray], tuple[int, int]]:
    """Nonzero entries (rows, columns, values) and shape of a dense or sparse matrix."""
    import scipy.sparse as sp

    if sp.issparse(X):
        C = X.tocoo()
        return ((C.row.astype(np.int64), C.col.astype(np.int64),
                 np.asarray(C.data, dtype=float)), (int(C.shape[0]), int(C.shape[1])))
    D = np.asarray(X, dtype=float)
    if D.ndim != 2:
        raise InvalidOptionError(f"a matrix is needed, got shape {D.shape}")
    r, c = np.nonzero(D)
    return (r.astype(np.int64), c.astype(np.int64), D[r, c]), (int(D.shape[0]), int(D.shape[1]))


def _tri(i: IntArray, j: IntArray) -> IntArray:
    """Index of ``(min(i, j), max(i, j))`` in the column-major upper triangle."""
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    return (hi * (hi + 1)) // 2 + lo


@dataclass
class SDPResult:
    """The solver's answer to a :class:`SparseSDP`.

    Attributes
    ----------
    blocks : list of ndarray
        The symmetric block values ``V_t`` (not re-verified).
    status : {"optimal", "optimal_inaccurate"}
        CLARABEL's ``Solved`` / ``AlmostSolved``.
    objective : float
        ``sum_t trace(W_t V_t)`` at the answer.
    seconds : float
        Wall time of the solve (assembly included).
    iterations : int
    solver : str
    notes : list of str
    """

    blocks: list[FloatArray]
    status: str
    objective: float
    seconds: float
    iterations: int
    solver: str = "CLARABEL (direct)"
    notes: list[str] = field(default_factory=list)


class SparseSDP:
    """Builder of a sparse block SDP (see the module docstring), solved in CLARABEL.

    Examples
    --------
    Minimise ``trace P`` subject to ``P >= I`` and ``A^T P + P A <= -I`` for
    ``A = -I`` (answer ``P = I``):

    >>> import scipy.sparse as sp
    >>> sdp = SparseSDP()
    >>> t = sdp.add_block(2, trace_weight=1.0)
    >>> A = -sp.identity(2, format="csr")
    >>> _ = sdp.add_cone([(t, sp.identity(2), -A)], -sp.identity(2))
    >>> _ = sdp.add_lower_bound(t, 1.0)
    >>> res = sdp.solve()
    >>> res.status, np.round(res.blocks[0], 4).tolist()
    ('optimal', [[1.0, 0.0], [0.0, 1.0]])
    """

    def __init__(self) -> None:
        self._sizes: list[int] = []
        self._offsets: list[int] = []
        self._nv = 0
        self._q: list[tuple[IntArray, FloatArray]] = []
        # per cone: (size, rows, cols, vals of G, rows, vals of svec(C))
        self._cones: list[tuple[int, IntArray, IntArray, FloatArray, IntArray, FloatArray]] = []

    # ------------------------------------------------------------------ building
    @property
    def n_cones(self) -> int:
        """Number of PSD cones."""
        return len(self._cones)

    @property
    def cone_sizes(self) -> list[int]:
        """Size ``d`` of every PSD cone (``d x d`` matrices), in the order added."""
        return [int(c[0]) for c in self._cones]

    @property
    def n_variables(self) -> int:
        """Number of scalar unknowns (``sum_t b_t (b_t + 1) / 2``)."""
        return self._nv

    def add_block(self, size: int, *, trace_weight: float = 0.0,
                  weight: Any = None) -> int:
        """Add a symmetric block variable; returns its index ``t``.

        Parameters
        ----------
        size : int
            ``b_t >= 1``.
        trace_weight : float
            Adds ``trace_weight * trace(V_t)`` to the objective.
        weight : array, optional
            Adds ``trace(W V_t)`` (symmetric part of ``W``) to the objective.

        Examples
        --------
        >>> s = SparseSDP(); s.add_block(3), s.n_variables
        (0, 6)
        """
        b = int(size)
        if b < 1:
            raise InvalidOptionError(f"a block variable needs size >= 1, got {size!r}")
        t = len(self._sizes)
        self._sizes.append(b)
        self._offsets.append(self._nv)
        self._nv += b * (b + 1) // 2
        a = np.arange(b, dtype=np.int64)
        if trace_weight:
            self._q.append((self._offsets[t] + _tri(a, a), np.full(b, float(trace_weight))))
        if weight is not None:
            W = np.asarray(weight, dtype=float)
            if W.shape != (b, b):
                raise InvalidOptionError(f"weight of shape {W.shape}, block is {b} x {b}")
            W = (W + W.T) / 2
            jj, ii = np.triu_indices(b)[1], np.triu_indices(b)[0]
            vals = np.where(ii == jj, 1.0, 2.0) * W[ii, jj]
            self._q.append((self._offsets[t] + _tri(ii.astype(np.int64), jj.astype(np.int64)),
                            vals))
        return t

    def add_cone(self, terms: Sequence[tuple[int, Any, Any]], const: Any = None, *,
                 size: int | None = None) -> int:
        """Add ``sum (L^T V_t R + R^T V_t L) + C >= 0``; returns the cone's index.

        Parameters
        ----------
        terms : sequence of (int, matrix, matrix)
            ``(t, L, R)`` with ``L``, ``R`` of shape ``b_t x d`` (dense or sparse).
        const : matrix, optional
            ``C`` (``d x d``; its symmetric part is used). Default zero.
        size : int, optional
            ``d``, needed only when there are no terms and no ``const``.

        Examples
        --------
        >>> import scipy.sparse as sp
        >>> s = SparseSDP(); t = s.add_block(1)
        >>> s.add_cone([(t, sp.eye(1), 0.5 * sp.eye(1))], -sp.eye(1))
        0
        """
        d = size
        mats = []
        for t, L, R in terms:
            if not 0 <= int(t) < len(self._sizes):
                raise InvalidOptionError(f"unknown block variable {t!r}")
            b = self._sizes[int(t)]
            (la, li, lv), lshape = _coo(L)
            (rc, rj, rv), rshape = _coo(R)
            if lshape[0] != b or rshape != lshape:
                raise InvalidOptionError(
                    f"term on block {t}: L {lshape} and R {rshape} must both be {b} x d")
            d = lshape[1] if d is None else d
            if lshape[1] != d:
                raise InvalidOptionError(f"term on block {t}: {lshape[1]} columns, cone "
                                         f"size {d}")
            mats.append((int(t), la, li, lv, rc, rj, rv))
        crow, cval, d = self._const(const, d)
        rows, cols, vals = [], [], []
        for t, la, li, lv, rc, rj, rv in mats:
            # (R^T kron L^T) vec(V): entry L_ai R_cj of M = L^T V R at (i, j) multiplies V_ac
            nl, nr = la.size, rc.size
            a, i, x = np.repeat(la, nr), np.repeat(li, nr), np.repeat(lv, nr)
            c, j, y = np.tile(rc, nl), np.tile(rj, nl), np.tile(rv, nl)
            rows.append(_tri(i, j))
            cols.append(self._offsets[t] + _tri(a, c))
            vals.append(np.where(i == j, 2.0, _R2) * x * y)
        return self._push(d, rows, cols, vals, crow, cval)

    def add_block_row_cone(self, blocks: Sequence[int], starts: Sequence[int] | IntArray,
                           R: Any,
                           const: Any = None, *,
                           terms: Sequence[tuple[int, Any, Any]] = ()) -> int:
        """Add ``P R + R^T P + C >= 0`` with ``P`` block diagonal; returns the cone's index.

        ``P`` (``d x d``) holds the block variable ``blocks[k]`` on the diagonal at
        coordinates ``starts[k] .. starts[k] + b - 1`` and zeros elsewhere: the terms
        ``L_k = E_k``, ``R_k = E_k R`` of :meth:`add_cone`, formed for all blocks at once
        (the Lyapunov cone of thousands of blocks). ``R = -(A + a I)``,
        ``C = -eps I`` is ``(A + a I)^T P + P (A + a I) <= -eps I``.

        Parameters
        ----------
        blocks : sequence of int
            Block variables (disjoint coordinate ranges).
        starts : sequence of int
            First cone coordinate of each block.
        R : matrix
            ``d x d``, dense or sparse.
        const : matrix, optional
            ``C`` (``d x d``).
        terms : sequence of (int, matrix, matrix), optional
            Further terms ``L^T V_t R + R^T V_t L`` as in :meth:`add_cone`.

        Examples
        --------
        >>> s = SparseSDP(); t = s.add_block(1, trace_weight=1.0)
        >>> _ = s.add_block_row_cone([t], [0], [[1.0]], [[-1.0]])   # 2 p - 1 >= 0
        >>> round(float(s.solve().blocks[0][0, 0]), 6)
        0.5
        """
        (rr, rj, rv), shape = _coo(R)
        d = shape[0]
        if shape != (d, d):
            raise InvalidOptionError(f"R of shape {shape} must be square")
        if len(blocks) != len(starts):
            raise InvalidOptionError("one start per block")
        owner = np.full(d, -1, dtype=np.int64)
        bsz = np.array([self._sizes[int(t)] for t in blocks], dtype=np.int64)
        st = np.asarray(starts, dtype=np.int64).reshape(-1)
        if bsz.size:
            if st.min() < 0 or int((st + bsz).max()) > d:
                raise InvalidOptionError(f"a block lies outside the cone's {d} coordinates")
            cover = np.repeat(np.arange(bsz.size), bsz)
            pos = np.concatenate([np.arange(s0, s0 + b) for s0, b in zip(st, bsz, strict=True)])
            if np.unique(pos).size != pos.size:
                raise InvalidOptionError("the blocks of a block row cone overlap")
            owner[pos] = cover
        crow, cval, _ = self._const(const, d)
        k = owner[rr]
        keep = k >= 0
        rr, rj, rv, k = rr[keep], rj[keep], rv[keep], k[keep]
        cnt = bsz[k]
        c = rr - st[k]                                   # local row of R_k = E_k R
        tot = int(cnt.sum())
        first = np.repeat(np.cumsum(cnt) - cnt, cnt)
        a = np.arange(tot, dtype=np.int64) - first       # local row of V_k
        kk, cc, j, y = np.repeat(k, cnt), np.repeat(c, cnt), np.repeat(rj, cnt), np.repeat(rv, cnt)
        i = st[kk] + a
        voff = np.array([self._offsets[int(t)] for t in blocks], dtype=np.int64)
        rows = [_tri(i, j)]
        cols = [voff[kk] + _tri(a, cc)] if tot else [np.zeros(0, dtype=np.int64)]
        vals = [np.where(i == j, 2.0, _R2) * y]
        if terms:
            extra = self._cones[self.add_cone(terms, size=d)]
            self._cones.pop()
            rows.append(extra[1])
            cols.append(extra[2])
            vals.append(extra[3])
        return self._push(d, rows, cols, vals, crow, cval)

    def add_lower_bound(self, block: int, value: float = 1.0) -> int:
        """Add ``V_t >= value I`` (``value = 0``: positive semidefinite).

        Examples
        --------
        >>> s = SparseSDP(); t = s.add_block(2); s.add_lower_bound(t, 1.0)
        0
        """
        b = self._sizes[int(block)]
        ii, jj = (x.astype(np.int64) for x in np.triu_indices(b))
        loc = _tri(ii, jj)                               # svec(V) = x_t: identity, scaled
        a = np.arange(b, dtype=np.int64)
        return self._push(b, [loc], [self._offsets[int(block)] + loc],
                          [np.where(ii == jj, 1.0, _R2)], _tri(a, a),
                          np.full(b, -float(value)))

    def _const(self, const: Any, d: int | None) -> tuple[IntArray, FloatArray, int]:
        """svec of the symmetric part of ``C`` as (rows, values) and the cone size."""
        if const is None:
            if d is None or d < 1:
                raise InvalidOptionError("a cone needs a size d >= 1")
            return np.zeros(0, dtype=np.int64), np.zeros(0), int(d)
        (ci, cj, cv), shape = _coo(const)
        d = shape[0] if d is None else d
        if shape != (d, d) or d < 1:
            raise InvalidOptionError(f"constant of shape {shape}, cone size {d}")
        # (C_ij + C_ji) / 2, scaled by sqrt 2 off the diagonal
        return _tri(ci, cj), np.where(ci == cj, 1.0, _R2 / 2) * cv, int(d)

    def _push(self, d: int, rows: list[IntArray], cols: list[IntArray],
              vals: list[FloatArray], crow: IntArray, cval: FloatArray) -> int:
        self._cones.append((
            int(d),
            np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
            np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64),
            np.concatenate(vals) if vals else np.zeros(0),
            crow, cval))
        return len(self._cones) - 1

    # ------------------------------------------------------------------- solving
    def _assemble(self) -> tuple[Any, FloatArray, FloatArray, list[int]]:
        import scipy.sparse as sp

        rows, cols, vals, bs, dims = [], [], [], [], []
        off = 0
        for d, r, c, v, crow, cval in self._cones:
            m = d * (d + 1) // 2
            rows.append(r + off)
            cols.append(c)
            vals.append(-v)                              # A = -G: s = b - A x
            b = np.zeros(m)
            np.add.at(b, crow, cval)
            bs.append(b)
            dims.append(d)
            off += m
        A = sp.csc_matrix((np.concatenate(vals) if vals else np.zeros(0),
                           (np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64),
                            np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64))),
                          shape=(off, self._nv))
        A.sum_duplicates()
        A.eliminate_zeros()
        q = np.zeros(self._nv)
        for idx, w in self._q:
            np.add.at(q, idx, w)
        return A, np.concatenate(bs) if bs else np.zeros(0), q, dims

    def standard_form(self) -> tuple[Any, FloatArray, FloatArray, list[int]]:
        """CLARABEL's data ``(A, b, q, cone sizes)``: minimise ``q^T x`` subject to
        ``b - A x`` in the product of the PSD triangle cones (for callers that batch
        many copies of one problem into one solve).

        Examples
        --------
        >>> import scipy.sparse as sp
        >>> s = SparseSDP(); t = s.add_block(1, trace_weight=1.0)
        >>> _ = s.add_lower_bound(t, 2.0)
        >>> A, b, q, dims = s.standard_form()
        >>> A.toarray().tolist(), b.tolist(), q.tolist(), dims
        ([[-1.0]], [-2.0], [1.0], [1])
        """
        return self._assemble()

    def blocks_of(self, x: Any) -> list[FloatArray]:
        """The block variables ``V_t`` of a solution vector ``x`` (in the layout of
        :meth:`standard_form`); with a ``(B, n)`` array ``x`` of ``B`` solution vectors
        (copies of one problem solved together), ``(B, size, size)`` stacks.

        Examples
        --------
        >>> s = SparseSDP(); t = s.add_block(2)
        >>> s.blocks_of(np.array([1.0, 2.0, 3.0]))[0].tolist()
        [[1.0, 2.0], [2.0, 3.0]]
        >>> s.blocks_of(np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]]))[0][1].tolist()
        [[0.0, 0.0], [0.0, 1.0]]
        """
        x = np.asarray(x, dtype=float)
        blocks = []
        for t, bsz in enumerate(self._sizes):
            ii, jj = np.triu_indices(bsz)
            vals = x[..., self._offsets[t] + _tri(ii.astype(np.int64), jj.astype(np.int64))]
            V = np.zeros(x.shape[:-1] + (bsz, bsz))
            V[..., ii, jj] = vals
            V[..., jj, ii] = vals
            blocks.append(V)
        return blocks

    def solve(self, *, chordal: bool = True, merge_method: str = "parent_child",
              time_limit: float | None = None) -> SDPResult:
        """Solve in CLARABEL.

        Parameters
        ----------
        chordal : bool
            Chordal decomposition (default) or none.
        merge_method : {"parent_child", "none", "clique_graph"}
            CLARABEL's clique merging (``clique_graph``, its default, can panic).
        time_limit : float, optional
            Seconds for assembly and solve (CLARABEL's ``time_limit``, which counts its
            setup and is checked once per iteration: the setup and one iteration can
            overrun it). ``None`` (default): no limit.

        Returns
        -------
        SDPResult

        Raises
        ------
        SolverTimeLimit
            The time limit ran out first (CLARABEL status ``MaxTime``): undecided, not
            infeasible (an :class:`~retro_lmi.exceptions.UndecidedError`; catch it
            before ``RuntimeError``).
        InfeasibleError
            CLARABEL reports the problem (primal or dual) infeasible.
        SolverError
            Any other status without a solution (a ``RuntimeError``).

        Examples
        --------
        >>> s = SparseSDP(); t = s.add_block(1, trace_weight=1.0)
        >>> _ = s.add_lower_bound(t, 2.0)
        >>> round(float(s.solve(time_limit=60.0).blocks[0][0, 0]), 6)
        2.0
        """
        import clarabel
        import scipy.sparse as sp

        check_time_limit(time_limit)
        t0 = time.perf_counter()
        if not self._cones or not self._nv:
            raise InvalidOptionError("an SDP needs at least one block and one cone")
        context = f"sparse SDP ({self._nv} unknowns, {len(self._cones)} cones)"
        A, b, q, dims = self._assemble()
        cones = [clarabel.PSDTriangleConeT(d) for d in dims]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        if chordal:
            settings.chordal_decomposition_merge_method = merge_method
        else:
            settings.chordal_decomposition_enable = False
        if time_limit is not None and math.isfinite(time_limit):
            left = time_limit - (time.perf_counter() - t0)
            if left <= 0:
                raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0)
            settings.time_limit = left
        solver = clarabel.DefaultSolver(sp.csc_matrix((self._nv, self._nv)), q, A, b,
                                        cones, settings)
        sol = solver.solve()
        status = str(sol.status)
        if time_limit is not None and "MaxTime" in status:
            raise SolverTimeLimit.stopped(context, time_limit, time.perf_counter() - t0)
        if "Solved" not in status:
            cls = InfeasibleError if "Infeasible" in status else SolverError
            raise cls(f"CLARABEL status {status}")
        x = np.asarray(sol.x, dtype=float)
        blocks = []
        for t, bsz in enumerate(self._sizes):
            ii, jj = np.triu_indices(bsz)
            V = np.zeros((bsz, bsz))
            vals = x[self._offsets[t] + _tri(ii.astype(np.int64), jj.astype(np.int64))]
            V[ii, jj] = vals
            V[jj, ii] = vals
            blocks.append(V)
        ok = status.endswith("Solved") and "Almost" not in status
        name = "CLARABEL (direct)" if chordal else "CLARABEL (direct, no chordal decomposition)"
        return SDPResult(blocks, "optimal" if ok else "optimal_inaccurate", float(q @ x),
                         time.perf_counter() - t0, int(sol.iterations), name)
