"""The network: N subsystems and their couplings ``v_i = sum_j M_ij w_j``."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import BadInputError, InvalidOptionError
from ..options import as_list
from .matrices import MATRIX_NAMES, FloatArray, _as_matrix, _check_shape
from .subnetwork import SubNetwork
from .subsystem import Subsystem

__all__ = ["Network"]


def _csr_from_blocks(blocks: list[tuple[int, int, FloatArray]], shape: tuple[int, int]
                     ) -> Any:
    """A CSR matrix with the nonzero entries of ``blocks`` (row offset, column offset,
    dense block) placed at their offsets (blocks do not overlap)."""
    import scipy.sparse as sp

    rs, cs, vs = [], [], []
    for r0, c0, b in blocks:
        if b.size == 0:
            continue
        i, j = np.nonzero(b)
        rs.append(i + int(r0))
        cs.append(j + int(c0))
        vs.append(b[i, j])
    if not rs:
        return sp.csr_matrix(shape, dtype=float)
    out = sp.csr_matrix((np.concatenate(vs), (np.concatenate(rs), np.concatenate(cs))),
                        shape=shape)
    out.sum_duplicates()
    return out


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


def _one_time_base(subs: tuple[Subsystem, ...], dt: float | None, name: str
                   ) -> tuple[tuple[Subsystem, ...], float | None]:
    """The subsystems, each with the network's time base, and the sampling period
    (None: continuous); mixed time bases are refused, naming the subsystems."""
    from .transfer import check_time_base

    own = check_time_base(dt, f"network {name!r}" if name else "network")
    said: dict[float, list[str]] = {}
    for s in subs:
        if s.dt is not None:
            said.setdefault(s.dt, []).append(s.id)
    if own is not None:
        said.setdefault(own, [])
    if len(said) > 1:
        def base(x: float) -> str:
            return "continuous" if x == 0 else f"dt = {x:g} s"
        parts = "; ".join(f"{base(x)}: {', '.join(ids) if ids else 'the network'}"
                          for x, ids in sorted(said.items()))
        raise BadInputError(f"mixed time bases ({parts}): a network has one time base; "
                            "discretize the continuous subsystems (retro_lmi.discretize) or "
                            "give them all the same dt")
    period = next(iter(said), 0.0) or None
    if period is not None:
        subs = tuple(s if s.dt == period else s.with_time_base(period) for s in subs)
    return subs, period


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
    dt : float, optional
        The time base (python-control's ``dt``): ``None`` (default) takes the
        subsystems' (continuous when none says), ``0`` continuous, ``T > 0`` discrete
        with sampling period ``T``: ``x[k+1] = A x[k] + L v[k] + B r[k]``, the output and
        interconnection equations unchanged. A network has one time base: subsystems
        that say another are refused (named); those that say none take the network's.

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
    #: Sampling period (s) of a discrete-time network; None: continuous time.
    dt: float | None

    def __getstate__(self) -> dict[str, Any]:
        """The fields only: the cached stacks, graph and closed-loop maps (and any cache
        :mod:`retro_lmi.kernels` keeps on the instance) are dropped, so that a used
        network pickles to the size of its matrices (it is sent to every worker); they
        are recomputed on use after unpickling."""
        return {"subsystems": self.subsystems, "couplings": self.couplings,
                "name": self.name, "dt": self.dt}

    def __init__(
        self,
        subsystems: Iterable[Subsystem],
        couplings: Mapping[tuple[str, str], ArrayLike]
        | Iterable[tuple[str, str, ArrayLike]] = (),
        name: str = "",
        dt: float | None = None,
    ) -> None:
        object.__setattr__(self, "name", str(name))
        subs = tuple(subsystems)
        if not subs:
            raise BadInputError("a network needs at least one subsystem")
        for s in subs:
            if not isinstance(s, Subsystem):
                raise TypeError(f"subsystems must be Subsystem objects, got {type(s).__name__}")
        subs, period = _one_time_base(subs, dt, self.name)
        object.__setattr__(self, "dt", period)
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
    def is_discrete(self) -> bool:
        """Discrete time (a sampling period :attr:`dt`)."""
        return self.dt is not None

    @property
    def time_base(self) -> str:
        """``"continuous"`` or ``"discrete"`` (the period is :attr:`dt`)."""
        return "discrete" if self.dt is not None else "continuous"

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
        """Block-diagonal stacks of the nine matrices and the full coupling ``M`` (dense).

        ``M`` is ``p_total x q_total`` with block ``(i, j)`` equal to ``M_ij``. Their
        memory grows with the square of the network's size: the library's own routes
        use :attr:`sparse` (the same matrices, compressed rows), which scales.
        """
        out = {k: np.asarray(v.toarray()) for k, v in self.sparse.items()}
        for v in out.values():
            v.setflags(write=False)
        return out

    @cached_property
    def sparse(self) -> dict[str, Any]:
        """The stacks of :attr:`stacked` as ``scipy.sparse.csr_matrix`` (built from the
        blocks in one vectorised pass; memory linear in the stored entries).

        Examples
        --------
        >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
        >>> net = Network(s, {("a", "b"): [[0.5]]})
        >>> net.sparse["M"].toarray().tolist()
        [[0.0, 0.5], [0.0, 0.0]]
        """
        import scipy.sparse as sp

        off = self.offsets
        rows_of = {"A": "n", "L": "n", "B": "n", "W": "q", "Z": "q", "U": "q",
                   "C": "l", "E": "l", "D": "l"}
        cols_of = {"A": "n", "L": "p", "B": "m", "W": "n", "Z": "p", "U": "m",
                   "C": "n", "E": "p", "D": "m"}
        out: dict[str, Any] = {}
        for k in MATRIX_NAMES:
            blocks = [(off[rows_of[k]][i], off[cols_of[k]][i], getattr(s, k))
                      for i, s in enumerate(self.subsystems)]
            out[k] = _csr_from_blocks(blocks, (self.dims[rows_of[k]],
                                               self.dims[cols_of[k]]))
        mb = [(off["p"][self.index[to]], off["q"][self.index[frm]], Mij)
              for (to, frm), Mij in self.couplings.items()]
        out["M"] = _csr_from_blocks(mb, (self.dims["p"], self.dims["q"]))
        for v in out.values():
            if not sp.issparse(v):  # pragma: no cover - _csr_from_blocks returns csr
                raise TypeError("internal: a sparse stack is not sparse")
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
    def positions(self, subset: str | int | Iterable[str | int]) -> tuple[int, ...]:
        """Sorted, de-duplicated positions of a subset given by ids or positions (one id
        or position is a subset of one).

        Raises
        ------
        ValueError
            An unknown id, an out-of-range position, or an empty subset.
        TypeError
            ``subset`` neither an id, a position nor an iterable of them.

        Examples
        --------
        >>> s = [Subsystem(k, [[-1.0]], [[0.0]], [[0.0]], [[1.0]]) for k in "abc"]
        >>> Network(s).positions(["c", "a"])
        (0, 2)
        """
        pos: set[int] = set()
        for item in as_list(subset, "subset", single=(str, int, np.integer)):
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

    def subnetwork(self, subset: str | int | Iterable[str | int] | None = None
                   ) -> SubNetwork:
        """The sub-network ``Sigma_I`` (all others disconnected: ``w_j = 0``).

        Parameters
        ----------
        subset : id, position or iterable of them, optional
            The members of ``I`` (one id or position: ``I`` of one); default: the full
            network.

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

    def to_statespace(self) -> Any:
        """The whole interconnected network as a :class:`control.StateSpace` from the
        references ``r`` to the measurements ``y``.

        The closed loop of eq. 1 with every coupling in place (``v = M w`` solved for,
        with the algebraic loops ``I - Z M``)::

            x' = A_cl x + B_cl r,    y = C_cl x + D_cl r

        with the stacked state ``x`` (the blocks of :class:`SubNetwork` over all
        subsystems; see :meth:`SubNetwork.to_statespace`, of which this is the full
        network's).

        Returns
        -------
        control.StateSpace
            Named after the network, with the signal names ``r[id][k]`` (inputs),
            ``y[id][k]`` (outputs) and ``x[id][k]`` (states), those the observers of
            :mod:`retro_lmi.observers.realize` read and write, so that
            ``control.interconnect`` joins the two by name. A network without
            references has one zero input, ``no_reference``.

        Raises
        ------
        IllPosedError
            ``I - Z M`` is singular (no closed loop).

        Examples
        --------
        >>> from retro_lmi.generators import radial_feeder
        >>> sys = radial_feeder(2).to_statespace()
        >>> sys.input_labels, sys.output_labels
        (['r[s1][0]', 'r[s2][0]'], ['y[s1][0]', 'y[s2][0]'])
        """
        sys = self.subnetwork().to_statespace()
        if self.name:
            sys.name = self.name
        return sys

    def restrict(self, subset: str | int | Iterable[str | int]) -> Network:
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
        return Network(tuple(subs), cpl, name=self.name, dt=self.dt)

    def describe(self) -> dict[str, Any]:
        """A short summary (sizes, edges, symmetry, feedthrough) for reports."""
        return {
            "name": self.name,
            "time_base": self.time_base,
            "dt": self.dt,
            "N": self.N,
            "states": self.dims["n"],
            "edges": self.graph.number_of_edges(),
            "symmetric": self.is_symmetric,
            "algebraic_loops": self.has_algebraic_loops,
            "feedthrough": self.has_feedthrough,
        }
