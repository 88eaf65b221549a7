"""The interconnected-system model: subsystems, couplings and sub-networks.

N linear subsystems (eq. 1 of Sasahara et al., attack inputs aside)::

    x_i' = A_i x_i + L_i v_i + B_i r_i        (state,  n_i)
    w_i  = W_i x_i + Z_i v_i + U_i r_i        (interconnection output, q_i)
    y_i  = C_i x_i + E_i v_i + D_i r_i        (measurement, l_i)
    v_i  = sum_j M_ij w_j                     (interconnection input, p_i)

For a nonempty subset ``I`` the sub-network ``Sigma_I`` keeps the subsystems in ``I`` and
sets ``w_j = 0`` for ``j`` outside ``I``. With the stacked blocks over ``I``::

    w_I     = (I - Z_I M_II)^{-1} (W_I x_I + U_I r_I)
    A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I
    C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^{-1} W_I

:class:`Subsystem` and :class:`Network` are frozen and validated at construction;
:meth:`Network.subnetwork` returns a :class:`SubNetwork` holding ``Sigma_I``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import numerics as _policy
from .exceptions import (
    BadInputError,
    DimensionError,
    FormatError,
    IllPosedError,
    InvalidOptionError,
)

__all__ = [
    "WELL_POSED_RTOL",
    "Network",
    "SubNetwork",
    "Subsystem",
    "block_diag",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Below this reciprocal condition number of ``I - Z_I M_II`` the exact determinant
#: decides well-posedness (see :mod:`retro_lmi.numerics`).
WELL_POSED_RTOL = _policy.WELL_POSED_RTOL

FloatArray = NDArray[np.float64]

_REQUIRED = ("A", "L", "W", "C")
_OPTIONAL = ("B", "Z", "U", "E", "D")
MATRIX_NAMES = _REQUIRED + _OPTIONAL


def _as_matrix(value: ArrayLike, owner: str, name: str) -> FloatArray:
    """Convert ``value`` to a finite 2-D float array or raise a clear error."""
    try:
        raw = np.asarray(value) if not isinstance(value, np.ndarray) else value
    except (TypeError, ValueError) as exc:
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers in a "
                         f"rectangular matrix ({exc})") from None
    if raw.dtype.kind in "USb" or (raw.dtype.kind == "O" and any(
            isinstance(x, str | bool) for x in raw.ravel())):
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers (found "
                         f"{raw.dtype.kind == 'b' and 'booleans' or 'text'})")
    try:
        arr = np.array(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(
            f"{owner}, matrix {name}: expected a 2-D matrix, found an array with "
            f"{arr.ndim} dimension(s) and shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise FormatError(f"{owner}, matrix {name}: entries must be finite (found NaN or inf)")
    arr.setflags(write=False)
    return arr


def _check_shape(arr: FloatArray, owner: str, name: str, expected: tuple[int, int]) -> None:
    if arr.shape != expected:
        raise DimensionError(
            f"{owner}, matrix {name}: expected shape {expected}, found {arr.shape}"
        )


def block_diag(blocks: Sequence[FloatArray], rows: int | None = None) -> FloatArray:
    """Block-diagonal matrix of possibly empty (``k x 0`` or ``0 x k``) blocks.

    Parameters
    ----------
    blocks : sequence of 2-D arrays
        The diagonal blocks, in order.
    rows : int, optional
        Unused; kept for symmetry with :func:`scipy.linalg.block_diag`.

    Returns
    -------
    ndarray
        Matrix of shape ``(sum of rows, sum of columns)``.

    Examples
    --------
    >>> block_diag([np.eye(1), np.zeros((2, 0)), 2 * np.eye(1)]).shape
    (4, 2)
    """
    r = sum(b.shape[0] for b in blocks)
    c = sum(b.shape[1] for b in blocks)
    out = np.zeros((r, c))
    i = j = 0
    for b in blocks:
        out[i : i + b.shape[0], j : j + b.shape[1]] = b
        i += b.shape[0]
        j += b.shape[1]
    return out


@dataclass(frozen=True, eq=False, init=False)
class Subsystem:
    """One subsystem ``Sigma_i`` of eq. 1.

    Parameters
    ----------
    id : str
        Unique, non-empty name of the subsystem.
    A, L, W, C : array_like
        ``A`` is ``n x n``, ``L`` is ``n x p``, ``W`` is ``q x n``, ``C`` is ``l x n``.
        ``p`` (interconnection inputs), ``q`` (interconnection outputs) and ``l``
        (measurements) are read from ``L``, ``W`` and ``C``; any of them may be 0.
    B, Z, U, E, D : array_like, optional
        ``B`` ``n x m``, ``Z`` ``q x p``, ``U`` ``q x m``, ``E`` ``l x p``, ``D`` ``l x m``.
        Absent blocks are zeros. ``m`` (references) is read from the first of ``B``,
        ``U``, ``D`` that is given, or from ``m``.
    m : int, optional
        Number of reference inputs when none of ``B``, ``U``, ``D`` is given
        (default 0).

    Raises
    ------
    DimensionError
        A matrix has the wrong shape; the message names the subsystem, the matrix,
        the expected and the found shape.
    ValueError
        Non-numeric or non-finite entries, or an empty id.

    Examples
    --------
    >>> s = Subsystem("s1", A=[[-1.0]], L=[[1.0]], W=[[1.0]], C=[[1.0]])
    >>> s.n, s.p, s.q, s.l, s.m
    (1, 1, 1, 1, 0)
    """

    id: str
    A: FloatArray
    L: FloatArray
    W: FloatArray
    C: FloatArray
    B: FloatArray
    Z: FloatArray
    U: FloatArray
    E: FloatArray
    D: FloatArray
    m: int

    def __init__(
        self,
        id: str,  # noqa: A002 - the paper's and the file format's name
        A: ArrayLike,
        L: ArrayLike,
        W: ArrayLike,
        C: ArrayLike,
        *,
        B: ArrayLike | None = None,
        Z: ArrayLike | None = None,
        U: ArrayLike | None = None,
        E: ArrayLike | None = None,
        D: ArrayLike | None = None,
        m: int | None = None,
    ) -> None:
        if not isinstance(id, str) or not id:
            raise BadInputError(f"subsystem id must be a non-empty string, got {id!r}")
        object.__setattr__(self, "id", id)
        raw: dict[str, Any] = {"A": A, "L": L, "W": W, "C": C, "B": B, "Z": Z, "U": U,
                               "E": E, "D": D}
        owner = f"subsystem {id!r}"
        mats = {k: _as_matrix(raw[k], owner, k) for k in _REQUIRED}
        A = mats["A"]
        if A.shape[0] != A.shape[1]:
            raise DimensionError(f"{owner}, matrix A: expected a square matrix, found {A.shape}")
        n = A.shape[0]
        if n == 0:
            raise DimensionError(f"{owner}, matrix A: a subsystem needs at least one state")
        _check_shape(mats["L"], owner, "L", (n, mats["L"].shape[1]))
        _check_shape(mats["W"], owner, "W", (mats["W"].shape[0], n))
        _check_shape(mats["C"], owner, "C", (mats["C"].shape[0], n))
        p = mats["L"].shape[1]
        q = mats["W"].shape[0]
        l_ = mats["C"].shape[0]
        given = {k: _as_matrix(raw[k], owner, k) for k in _OPTIONAL if raw[k] is not None}
        for k in ("B", "U", "D"):
            if k in given:
                m_k = given[k].shape[1]
                if m is None:
                    m = m_k
                elif m != m_k:
                    raise DimensionError(
                        f"{owner}, matrix {k}: expected {m} columns (reference inputs), "
                        f"found {m_k}"
                    )
        m = 0 if m is None else int(m)
        if m < 0:
            raise BadInputError(f"{owner}: m must be >= 0, got {m}")
        expected = {"B": (n, m), "Z": (q, p), "U": (q, m), "E": (l_, p), "D": (l_, m)}
        for k in _OPTIONAL:
            if k in given:
                _check_shape(given[k], owner, k, expected[k])
                mats[k] = given[k]
            else:
                z = np.zeros(expected[k])
                z.setflags(write=False)
                mats[k] = z
        for k, v in mats.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "m", m)

    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def p(self) -> int:
        """Number of interconnection inputs ``v_i``."""
        return int(self.L.shape[1])

    @property
    def q(self) -> int:
        """Number of interconnection outputs ``w_i``."""
        return int(self.W.shape[0])

    @property
    def l(self) -> int:  # noqa: E743 - the paper's name
        """Number of measurements ``y_i``."""
        return int(self.C.shape[0])

    @property
    def has_feedthrough(self) -> bool:
        """Whether ``Z_i`` or ``E_i`` is nonzero (algebraic paths through ``v_i``)."""
        return bool(np.any(self.Z) or np.any(self.E))

    def matrices(self) -> dict[str, FloatArray]:
        """All nine matrices by name (optional ones filled with zeros).

        Returns
        -------
        dict
            ``{"A": ..., "L": ..., ..., "D": ...}``.

        Examples
        --------
        >>> Subsystem("a", [[-1.0]], [[0.0]], [[1.0]], [[1.0]]).matrices()["Z"].shape
        (1, 1)
        """
        return {k: getattr(self, k) for k in MATRIX_NAMES}

    @classmethod
    def from_statespace(cls, id: str, sys: Any, n_v: int, n_w: int) -> Subsystem:  # noqa: A002
        """A subsystem from a python-control (or any ``A, B, C, D``) state-space model.

        The first ``n_v`` inputs of ``sys`` are the interconnection inputs ``v`` and the
        rest the references ``r``; the first ``n_w`` outputs are the interconnection
        outputs ``w`` and the rest the measurements ``y``. So ``B = [L B]``,
        ``C = [W; C]`` and ``D = [[Z, U], [E, D]]``.

        Parameters
        ----------
        id : str
        sys : control.StateSpace or object with ``A``, ``B``, ``C``, ``D``
            Continuous time.
        n_v, n_w : int
            Numbers of interconnection inputs and outputs.

        Returns
        -------
        Subsystem

        Raises
        ------
        BadInputError
            A discrete-time system, or ``n_v``/``n_w`` outside the input/output counts.

        Examples
        --------
        >>> import control
        >>> g = control.ss([[-1.0]], [[1.0, 2.0]], [[1.0], [3.0]], [[0.0, 0.0], [0.0, 0.5]])
        >>> s = Subsystem.from_statespace("s", g, n_v=1, n_w=1)
        >>> s.p, s.m, s.q, s.l, float(s.D[0, 0])
        (1, 1, 1, 1, 0.5)
        """
        dt = getattr(sys, "dt", 0)
        if dt not in (0, None) and dt is not False:
            raise BadInputError(f"subsystem {id!r}: a continuous-time system is needed "
                                f"(dt = {dt})")
        A, B, C, D = (np.atleast_2d(np.asarray(getattr(sys, k), dtype=float))
                      for k in "ABCD")
        n_in, n_out = B.shape[1], C.shape[0]
        if not (0 <= int(n_v) <= n_in and 0 <= int(n_w) <= n_out):
            raise BadInputError(f"subsystem {id!r}: n_v = {n_v} and n_w = {n_w} must lie in "
                                f"0..{n_in} (inputs) and 0..{n_out} (outputs)")
        v, w = int(n_v), int(n_w)
        return cls(id, A, B[:, :v], C[:w, :], C[w:, :], B=B[:, v:], Z=D[:w, :v],
                   U=D[:w, v:], E=D[w:, :v], D=D[w:, v:], m=n_in - v)

    def to_statespace(self) -> Any:
        """The open subsystem as a :class:`control.StateSpace` from ``(v, r)`` to ``(w, y)``.

        The inverse of :meth:`from_statespace` (``n_v = p``, ``n_w = q``).

        Returns
        -------
        control.StateSpace
        """
        import control

        B = np.hstack([self.L, self.B])
        C = np.vstack([self.W, self.C])
        D = np.block([[self.Z, self.U], [self.E, self.D]])
        if B.shape[1] == 0:
            B, D = np.zeros((self.n, 1)), np.zeros((C.shape[0], 1))
        if C.shape[0] == 0:
            C, D = np.zeros((1, self.n)), np.zeros((1, B.shape[1]))
        return control.ss(self.A, B, C, D, name=self.id)


def _normalise_couplings(
    couplings: Mapping[tuple[str, str], ArrayLike] | Iterable[tuple[str, str, ArrayLike]],
) -> dict[tuple[str, str], ArrayLike]:
    if isinstance(couplings, Mapping):
        items = [(k[0], k[1], v) for k, v in couplings.items()]
    else:
        items = [tuple(c) for c in couplings]  # type: ignore[misc]
    out: dict[tuple[str, str], ArrayLike] = {}
    for item in items:
        if len(item) != 3:
            raise BadInputError(f"a coupling must be (to, from, M), got {item!r}")
        to, frm, M = item
        if (to, frm) in out:
            raise BadInputError(f"coupling to {to!r} from {frm!r} is given twice")
        out[(to, frm)] = M
    return out


@dataclass(frozen=True, eq=False, init=False)
class Network:
    """N subsystems and their couplings ``v_i = sum_j M_ij w_j``.

    Parameters
    ----------
    subsystems : sequence of Subsystem
        With unique ids; their order fixes the stacking of the network's signals.
    couplings : mapping or iterable
        ``{(to, from): M}`` or an iterable of ``(to, from, M)``; ``M`` is
        ``p_to x q_from``. An all-zero ``M`` is kept but adds no graph edge.
    name : str, optional
        A label used in reports.

    Raises
    ------
    ValueError
        Duplicate ids, couplings naming unknown subsystems, couplings given twice,
        non-finite entries.
    DimensionError
        A coupling matrix of the wrong shape.

    Examples
    --------
    >>> s1 = Subsystem("s1", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> s2 = Subsystem("s2", [[-2.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> net = Network([s1, s2], {("s1", "s2"): [[0.5]], ("s2", "s1"): [[0.5]]})
    >>> net.N, sorted(net.graph.edges())
    (2, [(0, 1), (1, 0)])
    """

    subsystems: tuple[Subsystem, ...]
    couplings: Mapping[tuple[str, str], FloatArray]
    name: str

    def __init__(
        self,
        subsystems: Iterable[Subsystem],
        couplings: Mapping[tuple[str, str], ArrayLike]
        | Iterable[tuple[str, str, ArrayLike]] = (),
        name: str = "",
    ) -> None:
        object.__setattr__(self, "name", str(name))
        subs = tuple(subsystems)
        if not subs:
            raise BadInputError("a network needs at least one subsystem")
        for s in subs:
            if not isinstance(s, Subsystem):
                raise TypeError(f"subsystems must be Subsystem objects, got {type(s).__name__}")
        ids = [s.id for s in subs]
        seen: set[str] = set()
        for i in ids:
            if i in seen:
                raise BadInputError(f"duplicate subsystem id {i!r}")
            seen.add(i)
        by_id = {s.id: s for s in subs}
        raw = _normalise_couplings(couplings)
        cpl: dict[tuple[str, str], FloatArray] = {}
        for (to, frm), M in raw.items():
            for role, sid in (("to", to), ("from", frm)):
                if sid not in by_id:
                    raise BadInputError(
                        f"coupling to {to!r} from {frm!r}: unknown subsystem id {sid!r} "
                        f"({role}); known ids: {', '.join(ids)}"
                    )
            owner = f"coupling to {to!r} from {frm!r}"
            arr = _as_matrix(M, owner, "M")
            _check_shape(arr, owner, "M", (by_id[to].p, by_id[frm].q))
            cpl[(to, frm)] = arr
        object.__setattr__(self, "subsystems", subs)
        object.__setattr__(self, "couplings", cpl)

    # ------------------------------------------------------------------ basics
    @property
    def N(self) -> int:
        """Number of subsystems."""
        return len(self.subsystems)

    @cached_property
    def ids(self) -> tuple[str, ...]:
        """Subsystem ids in stacking order."""
        return tuple(s.id for s in self.subsystems)

    @cached_property
    def index(self) -> dict[str, int]:
        """Position of each id in the stacking order."""
        return {s: k for k, s in enumerate(self.ids)}

    def __getitem__(self, key: str | int) -> Subsystem:
        if isinstance(key, str):
            return self.subsystems[self.index[key]]
        return self.subsystems[key]

    def __len__(self) -> int:
        return self.N

    def __repr__(self) -> str:
        return (f"Network(name={self.name!r}, N={self.N}, couplings={len(self.couplings)}, "
                f"states={self.dims['n']})")

    @cached_property
    def graph(self) -> nx.DiGraph:
        """Coupling graph on nodes ``0..N-1`` (attribute ``id``), edge ``j -> i``
        wherever ``M_ij`` is present and nonzero."""
        g = nx.DiGraph()
        for k, sid in enumerate(self.ids):
            g.add_node(k, id=sid)
        for (to, frm), M in self.couplings.items():
            if np.any(M):
                g.add_edge(self.index[frm], self.index[to])
        return g

    @cached_property
    def is_symmetric(self) -> bool:
        """Whether every coupling edge has its reverse (undirected coupling graph)."""
        g = self.graph
        return all(g.has_edge(j, i) for i, j in g.edges() if i != j)

    @cached_property
    def has_feedthrough(self) -> bool:
        """Whether any ``Z_i`` or ``E_i`` is nonzero."""
        return any(s.has_feedthrough for s in self.subsystems)

    @cached_property
    def has_algebraic_loops(self) -> bool:
        """Whether any ``Z_i`` is nonzero (then ``I - Z M`` must be inverted)."""
        return any(bool(np.any(s.Z)) for s in self.subsystems)

    @cached_property
    def offsets(self) -> dict[str, NDArray[np.int64]]:
        """Start offsets (length N+1) of each signal of each subsystem in the stacks.

        Keys ``n`` (states), ``p`` (v), ``q`` (w), ``l`` (y), ``m`` (r).
        """
        out = {}
        for key in ("n", "p", "q", "l", "m"):
            sizes = [getattr(s, key) for s in self.subsystems]
            out[key] = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        return out

    @cached_property
    def dims(self) -> dict[str, int]:
        """Total sizes of the stacked signals (keys ``n``, ``p``, ``q``, ``l``, ``m``)."""
        return {k: int(v[-1]) for k, v in self.offsets.items()}

    # ------------------------------------------------------------ full stacks
    @cached_property
    def stacked(self) -> dict[str, FloatArray]:
        """Block-diagonal stacks of the nine matrices and the full coupling ``M``.

        ``M`` is ``p_total x q_total`` with block ``(i, j)`` equal to ``M_ij``.
        """
        out = {k: block_diag([getattr(s, k) for s in self.subsystems]) for k in MATRIX_NAMES}
        off = self.offsets
        M = np.zeros((self.dims["p"], self.dims["q"]))
        for (to, frm), Mij in self.couplings.items():
            i, j = self.index[to], self.index[frm]
            M[off["p"][i] : off["p"][i + 1], off["q"][j] : off["q"][j + 1]] = Mij
        out["M"] = M
        for v in out.values():
            v.setflags(write=False)
        return out

    def signal_indices(self, members: Iterable[int], signal: str) -> NDArray[np.int64]:
        """Indices into a stacked signal (``"n"``, ``"p"``, ``"q"``, ``"l"``, ``"m"``)
        of the subsystems at positions ``members``.

        Parameters
        ----------
        members : iterable of int
            Positions of subsystems (0-based, stacking order).
        signal : str
            One of ``"n"``, ``"p"``, ``"q"``, ``"l"``, ``"m"``.

        Returns
        -------
        ndarray of int
            Concatenated ranges, in the order of ``members``.

        Examples
        --------
        >>> s = Subsystem("a", np.eye(2), np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 2)))
        >>> Network([s, Subsystem("b", np.eye(2), np.zeros((2, 1)), np.zeros((1, 2)),
        ...          np.zeros((1, 2)))]).signal_indices([1], "n").tolist()
        [2, 3]
        """
        off = self.offsets[signal]
        parts = [np.arange(off[k], off[k + 1]) for k in members]
        if not parts:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate(parts).astype(np.int64)

    # ------------------------------------------------------------- subsets
    def positions(self, subset: Iterable[str | int]) -> tuple[int, ...]:
        """Sorted, de-duplicated positions of a subset given by ids or positions.

        Raises
        ------
        ValueError
            An unknown id, an out-of-range position, or an empty subset.

        Examples
        --------
        >>> s = [Subsystem(k, [[-1.0]], [[0.0]], [[0.0]], [[1.0]]) for k in "abc"]
        >>> Network(s).positions(["c", "a"])
        (0, 2)
        """
        pos: set[int] = set()
        for item in subset:
            if isinstance(item, str):
                if item not in self.index:
                    raise InvalidOptionError(
                        f"unknown subsystem id {item!r}; known ids: {', '.join(self.ids)}"
                    )
                pos.add(self.index[item])
            elif isinstance(item, int | np.integer):
                k = int(item)
                if not 0 <= k < self.N:
                    raise InvalidOptionError(
                        f"subsystem position {k} out of range 0..{self.N - 1}")
                pos.add(k)
            else:
                raise InvalidOptionError(
                    f"a subset member must be an id or a position, got {item!r}")
        if not pos:
            raise InvalidOptionError("a sub-network needs at least one subsystem")
        return tuple(sorted(pos))

    def subnetwork(self, subset: Iterable[str | int] | None = None) -> SubNetwork:
        """The sub-network ``Sigma_I`` (all others disconnected: ``w_j = 0``).

        Parameters
        ----------
        subset : iterable of id or position, optional
            The members of ``I``; default: the full network.

        Returns
        -------
        SubNetwork

        Examples
        --------
        >>> s1 = Subsystem("s1", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
        >>> s2 = Subsystem("s2", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
        >>> net = Network([s1, s2], {("s1", "s2"): [[2.0]], ("s2", "s1"): [[2.0]]})
        >>> round(net.subnetwork(["s1", "s2"]).spectral_abscissa(), 12)
        1.0
        >>> float(net.subnetwork(["s1"]).spectral_abscissa())
        -1.0
        """
        members = tuple(range(self.N)) if subset is None else self.positions(subset)
        return SubNetwork(self, members)

    def restrict(self, subset: Iterable[str | int]) -> Network:
        """``Sigma_I`` as a :class:`Network` of its own (couplings inside ``I`` only).

        Examples
        --------
        >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
        >>> Network(s, {("a", "b"): [[1.0]]}).restrict(["a"]).couplings
        {}
        """
        members = self.positions(subset)
        keep = {self.ids[k] for k in members}
        subs = [self.subsystems[k] for k in members]
        cpl = {k: v for k, v in self.couplings.items() if k[0] in keep and k[1] in keep}
        return Network(tuple(subs), cpl, name=self.name)

    def describe(self) -> dict[str, Any]:
        """A short summary (sizes, edges, symmetry, feedthrough) for reports."""
        return {
            "name": self.name,
            "N": self.N,
            "states": self.dims["n"],
            "edges": self.graph.number_of_edges(),
            "symmetric": self.is_symmetric,
            "algebraic_loops": self.has_algebraic_loops,
            "feedthrough": self.has_feedthrough,
        }


@dataclass(frozen=True, eq=False)
class SubNetwork:
    """The sub-network ``Sigma_I`` of a :class:`Network`.

    Build it with :meth:`Network.subnetwork`. Stacked blocks over ``I`` are available
    as attributes ``A``, ``L``, ``W``, ``Z``, ``C``, ``E``, ``B``, ``U``, ``D`` and
    ``M`` (``M_II``).
    """

    network: Network
    members: tuple[int, ...]

    @property
    def ids(self) -> tuple[str, ...]:
        """Ids of the members, in stacking order."""
        return tuple(self.network.ids[k] for k in self.members)

    @cached_property
    def _idx(self) -> dict[str, NDArray[np.int64]]:
        return {k: self.network.signal_indices(self.members, k) for k in "npqlm"}

    def _block(self, name: str, rows: str, cols: str) -> FloatArray:
        full = self.network.stacked[name]
        return full[np.ix_(self._idx[rows], self._idx[cols])]

    @cached_property
    def A(self) -> FloatArray:  # noqa: N802
        """Stacked ``A_I``."""
        return self._block("A", "n", "n")

    @cached_property
    def L(self) -> FloatArray:  # noqa: N802
        """Stacked ``L_I``."""
        return self._block("L", "n", "p")

    @cached_property
    def W(self) -> FloatArray:  # noqa: N802
        """Stacked ``W_I``."""
        return self._block("W", "q", "n")

    @cached_property
    def Z(self) -> FloatArray:  # noqa: N802
        """Stacked ``Z_I``."""
        return self._block("Z", "q", "p")

    @cached_property
    def C(self) -> FloatArray:  # noqa: N802
        """Stacked ``C_I``."""
        return self._block("C", "l", "n")

    @cached_property
    def E(self) -> FloatArray:  # noqa: N802
        """Stacked ``E_I``."""
        return self._block("E", "l", "p")

    @cached_property
    def B(self) -> FloatArray:  # noqa: N802
        """Stacked ``B_I``."""
        return self._block("B", "n", "m")

    @cached_property
    def U(self) -> FloatArray:  # noqa: N802
        """Stacked ``U_I``."""
        return self._block("U", "q", "m")

    @cached_property
    def D(self) -> FloatArray:  # noqa: N802
        """Stacked ``D_I``."""
        return self._block("D", "l", "m")

    @cached_property
    def M(self) -> FloatArray:  # noqa: N802
        """``M_II``: couplings among the members (``p_I x q_I``)."""
        return self._block("M", "p", "q")

    @cached_property
    def phi(self) -> FloatArray:
        """``I - Z_I M_II``."""
        return np.eye(self.Z.shape[0]) - self.Z @ self.M

    def well_posedness_rcond(self) -> float:
        """Reciprocal 2-norm condition number of ``I - Z_I M_II`` (1.0 when empty)."""
        if self.phi.size == 0:
            return 1.0
        s = np.linalg.svd(self.phi, compute_uv=False)
        return float(s[-1] / s[0]) if s[0] > 0 else 0.0

    def is_well_posed(self, rtol: float | None = WELL_POSED_RTOL) -> bool:
        """Whether ``I - Z_I M_II`` is invertible.

        By structure first (an acyclic channel graph of ``Z_I M_II`` makes it unit
        triangular after a permutation), then by its singular values
        (``sigma_min / sigma_max > rtol``), and below that threshold by its exact
        determinant in rational arithmetic (:mod:`retro_lmi.numerics`).

        Parameters
        ----------
        rtol : float, optional
            Threshold on ``sigma_min / sigma_max`` (default: the size-relative
            :func:`~retro_lmi.numerics.singular_rtol`).
        """
        if self.phi.size == 0:
            return True
        if _policy.structurally_invertible(self.Z != 0, self.M != 0):
            return True
        thr = max(_policy.singular_rtol(self.phi.shape[0]),
                  _policy.WELL_POSED_RTOL if rtol is None else rtol)
        rc = self.well_posedness_rcond()
        if rc > thr or rc > _policy.singular_rtol(self.phi.shape[0]):
            return True
        return _policy.exact_det_is_zero(self.Z, self.M) is False

    def _solve_phi(self, rhs: FloatArray) -> FloatArray:
        if not self.is_well_posed():
            raise IllPosedError(
                f"sub-network {list(self.ids)} is ill-posed: I - Z_I M_II is singular "
                f"(rcond = {self.well_posedness_rcond():.3g}; exact determinant 0 or not "
                "computable)"
            )
        if rhs.shape[0] == 0:
            return rhs.copy()
        return np.asarray(np.linalg.solve(self.phi, rhs), dtype=float)

    @cached_property
    def w_map(self) -> tuple[FloatArray, FloatArray]:
        """``(Gx, Gr)`` with ``w_I = Gx x_I + Gr r_I``: ``Gx = Phi^{-1} W_I``,
        ``Gr = Phi^{-1} U_I``."""
        return self._solve_phi(self.W), self._solve_phi(self.U)

    @cached_property
    def A_cl(self) -> FloatArray:  # noqa: N802
        """``A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I``."""
        return self.A + self.L @ self.M @ self.w_map[0]

    @cached_property
    def B_cl(self) -> FloatArray:  # noqa: N802
        """``B_I + L_I M_II (I - Z_I M_II)^{-1} U_I`` (reference input)."""
        return self.B + self.L @ self.M @ self.w_map[1]

    @cached_property
    def C_cl(self) -> FloatArray:  # noqa: N802
        """``C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^{-1} W_I``."""
        return self.C + self.E @ self.M @ self.w_map[0]

    @cached_property
    def D_cl(self) -> FloatArray:  # noqa: N802
        """``D_I + E_I M_II (I - Z_I M_II)^{-1} U_I`` (reference feedthrough)."""
        return self.D + self.E @ self.M @ self.w_map[1]

    def blocks(self) -> list[tuple[int, ...]]:
        """The strongly connected components of the coupling graph restricted to the
        members (network positions), in a topological order of the condensation:
        ``A_cl(I)`` is block triangular over them."""
        g = self.network.graph.subgraph(self.members)
        cond = nx.condensation(g)
        return [tuple(sorted(int(x) for x in cond.nodes[c]["members"]))
                for c in nx.topological_sort(cond)]

    def abscissa_bounds(self, margin: float = 0.0) -> _policy.AbscissaBounds:
        """Spectral abscissa of ``A_cl(I)`` with an enclosure, evaluated block by block
        over :meth:`blocks` (the largest over the diagonal blocks), see
        :func:`retro_lmi.numerics.abscissa_bounds`."""
        vals, los, ups, conds = [], [], [], []
        for blk in self.blocks():
            sub = self.network.subnetwork(blk)
            b = _policy.abscissa_bounds(sub.A_cl[None], margin=margin)
            vals.append(b.value[0])
            los.append(b.lower[0])
            ups.append(b.upper[0])
            conds.append(b.condition[0])
        return _policy.AbscissaBounds(np.array([max(vals)]), np.array([max(los)]),
                                      np.array([max(ups)]), np.array([max(conds)]))

    def spectral_abscissa(self) -> float:
        """Largest real part of the eigenvalues of ``A_cl(I)``, taken over the diagonal
        blocks of its strongly connected components (exact block triangular structure;
        eigenvalues of a whole non-normal cascade can be far off)."""
        return float(self.abscissa_bounds().value[0])

    def is_stable(self, margin: float = 0.0) -> bool:
        """Whether ``A_cl(I)`` is provably Hurwitz with abscissa ``< -margin`` (False
        when the arithmetic cannot decide; see :meth:`abscissa_bounds`)."""
        return bool(self.abscissa_bounds(margin).classify(margin)[0] == _policy.STABLE)

    def to_statespace(self) -> Any:
        """``Sigma_I`` as a :class:`control.StateSpace` from ``r_I`` to ``y_I``.

        The state is ``x_I``. Raises :class:`IllPosedError` when ill-posed.

        Returns
        -------
        control.StateSpace
            ``(A_cl, B_cl, C_cl, D_cl)``; a system with no reference inputs gets
            one zero input column so that python-control accepts it.

        Examples
        --------
        >>> s = Subsystem("a", [[-2.0]], [[0.0]], [[0.0]], [[1.0]], B=[[2.0]])
        >>> sys = Network([s]).subnetwork().to_statespace()
        >>> float(sys.dcgain())
        1.0
        """
        import control

        B, D = self.B_cl, self.D_cl
        if B.shape[1] == 0:
            B = np.zeros((B.shape[0], 1))
            D = np.zeros((D.shape[0], 1))
        sysname = "Sigma_{" + ",".join(self.ids) + "}"
        return control.ss(self.A_cl, B, self.C_cl, D, name=sysname)
