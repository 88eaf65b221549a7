"""Design verification over sub-networks: what disconnection does to each observer.

For given gains ``H_i`` the same gains are evaluated three ways on every sub-network
``Sigma_I`` (the others disconnected):

* ``zero``: ``H_i = 0``; the error matrix is the plant's ``A_cl(I)``;
* ``conventional``: the gains in eq. 2; error matrix ``A_cl(I) + H_I C_cl(I)``;
* ``retrofit``: the gains in eq. 6; the explicit (untransformed) error system in
  ``(e, chi)``. In the coordinates ``(e - chi, chi)`` it is block triangular,
  ``[[A_cl(I), 0], [H_I C_cl(I), blkdiag(A_i + H_i C_i)]]``: this structure is checked
  on every sub-network (``theorem_max_error``: the largest norm of the block that must
  vanish and of the deviations of the diagonal blocks, relative to the norm of the
  error matrix), and the spectrum is then taken block by block, never by matching two
  eigenvalue lists. The retrofit condition ``G_{omega(mu,nu)} K_i = 0`` of every
  subsystem is checked by its Markov parameters.

On a discrete-time network (``network.is_discrete``) every "abscissa" here is the
growth ``rho - 1`` of the error matrix (its spectral radius minus 1), stable means
``rho < 1 - margin``, the enclosures are those of :func:`retro_lmi.numerics.radius_bounds`
and the exact step is the exact Schur test; the structure of the error matrices, and so
everything else, is the same in both time bases.

All three error matrices are block triangular over the strongly connected components
of ``G[I]`` (as ``A_cl(I)`` is), so every abscissa is the largest over the diagonal
blocks of the components, each with the enclosure of
:func:`retro_lmi.numerics.abscissa_bounds`; a sub-network is stable, unstable or
undecided by those enclosures. The ``exact`` method (strongly connected sub-networks)
covers all ``2^N - 1`` subsets; ``brute`` lists them all, splitting each into its
components with bitsets. What the enclosures leave undecided is decided exactly
(:mod:`retro_lmi.exact`, in rational arithmetic on the stored floats): ``A_cl(I)``,
``A_cl(I) + H_I C_cl(I)`` and each ``A_i + H_i C_i`` (the retrofit spectrum is the
union of those of ``A_cl(I)`` and the ``A_i + H_i C_i``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from . import subsets as _subsets
from .exceptions import InvalidOptionError
from .io import NetworkLike, as_gains, as_network, check_gains
from .kernels import (
    ComponentValues,
    adjacency_bitmasks,
    bounds_where,
    closed_loop_batches,
    combine_components,
    component_masks,
    exact_step_rows,
    rows_to_masks,
)
from .numerics import (
    BLOCK_ZERO_RTOL,
    DEFAULT_MARGIN,
    FAILS,
    UNDECIDED,
    UNDECIDED_TEXT,
    WELL_POSED_RTOL,
    AbscissaBounds,
    growth_bounds,
)
from .observers.realize import retrofit_condition_markov, retrofit_error_blocks, stack_blocks
from .options import as_list
from .parallel import map_chunks
from .resilience import SubsetSummary, summarise_mask_range, summarise_values
from .results import ResultMixin
from .system import Network, block_diag

__all__ = [
    "VERIFY_METHODS",
    "DesignVerification",
    "VerificationReport",
    "VerifyMethod",
    "verify_gains",
]

FloatArray = NDArray[np.float64]
#: ``auto`` enumerates all ``2^N - 1`` subsets up to this N, else the strongly
#: connected ones.
AUTO_BRUTE_UP_TO = 12


@dataclass(repr=False)
class DesignVerification(ResultMixin):
    """Verification of one observer structure over the sub-networks.

    Attributes
    ----------
    design : str
        ``zero``, ``conventional`` or ``retrofit``.
    worst_abscissa : float
        Largest spectral abscissa of the error dynamics over the sub-networks checked
        (discrete time: the largest spectral radius minus 1).
    worst_subset : list of str
        Fewest-member sub-network attaining it.
    n_unstable : int
        Sub-networks (of those checked) with provably unstable error dynamics.
    smallest_unstable : list of str or None
    subsets_checked : int
    full_abscissa : float
        The full network alone.
    local_abscissa : dict or None
        ``retrofit``: spectral abscissa of ``A_i + H_i C_i`` per id (discrete time:
        ``rho(A_i + H_i C_i) - 1``).
    theorem_max_error : float or None
        ``retrofit``: largest relative size of the block of the ``(e - chi, chi)`` form
        that must vanish, and of the deviations of its diagonal blocks from ``A_cl(I)``
        and ``blkdiag(A_i + H_i C_i)``, over the sub-networks checked.
    retrofit_condition_max : float or None
        ``retrofit``: largest relative Markov parameter of ``G_{omega(mu,nu)} K_i``.
    n_undecided : int
        Sub-networks whose stability the arithmetic could not decide.
    undecided_subset : list of str or None
        One of them.
    """

    design: str
    worst_abscissa: float
    worst_subset: list[str]
    n_unstable: int
    smallest_unstable: list[str] | None
    subsets_checked: int
    full_abscissa: float
    local_abscissa: dict[str, float] | None = None
    theorem_max_error: float | None = None
    retrofit_condition_max: float | None = None
    n_undecided: int = 0
    undecided_subset: list[str] | None = None

    @property
    def status(self) -> str:
        """``"stable"`` (on every checked sub-network), ``"unstable"`` (on
        :attr:`n_unstable` of them) or ``"undecided"`` (none unstable, some undecided)."""
        if self.n_unstable:
            return "unstable"
        if self.n_undecided or self.subsets_checked == 0:
            return "undecided"
        return "stable"

    @property
    def stable_everywhere(self) -> bool:
        """Every checked sub-network has provably stable error dynamics."""
        return self.status == "stable"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (keys of the ``retro-lmi verify --json`` contract)."""
        d: dict[str, Any] = {
            "status": self.status,
            "worst_abscissa": _num(self.worst_abscissa),
            "worst_subset": list(self.worst_subset),
            "n_unstable": self.n_unstable,
            "n_undecided": self.n_undecided,
            "undecided_subset": self.undecided_subset,
            "smallest_unstable": self.smallest_unstable,
            "subsets_checked": self.subsets_checked,
            "full_abscissa": _num(self.full_abscissa),
        }
        if self.local_abscissa is not None:
            d["local_abscissa"] = {k: _num(v) for k, v in self.local_abscissa.items()}
        if self.theorem_max_error is not None:
            d["theorem_max_error"] = _num(self.theorem_max_error)
        if self.retrofit_condition_max is not None:
            d["retrofit_condition_max"] = _num(self.retrofit_condition_max)
        return d

    def _summary(self) -> list[tuple[str, Any]]:
        return [("design", self.design)] + [(k, v) for k, v in self.to_dict().items()
                                            if k != "local_abscissa"]

    def _rows(self) -> list[dict[str, Any]]:
        """One row: the design, its status and numbers (floats; NaN where not given)."""
        return [{
            "design": self.design,
            "status": self.status,
            "worst_abscissa": float(self.worst_abscissa),
            "worst_subset": tuple(self.worst_subset),
            "n_unstable": self.n_unstable,
            "n_undecided": self.n_undecided,
            "smallest_unstable": None if self.smallest_unstable is None
            else tuple(self.smallest_unstable),
            "subsets_checked": self.subsets_checked,
            "full_abscissa": float(self.full_abscissa),
            "theorem_max_error": math.nan if self.theorem_max_error is None
            else float(self.theorem_max_error),
            "retrofit_condition_max": math.nan if self.retrofit_condition_max is None
            else float(self.retrofit_condition_max),
        }]


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(repr=False)
class VerificationReport(ResultMixin):
    """Verification of the same gains as ``zero``, ``conventional`` and ``retrofit``.

    A result object (:class:`~retro_lmi.results.ResultMixin`): a readable ``repr``,
    ``_repr_html_`` for notebooks, :meth:`to_dict` (the ``retro-lmi verify --json``
    object) and ``to_frame()`` (one row per design).

    Attributes
    ----------
    results : dict
        ``{design: DesignVerification}``.
    method : str
        ``exact`` (strongly connected sub-networks) or ``brute`` (all).
    subsets_total : int
        ``2^N - 1``.
    n_ill_posed : int
        Ill-posed sub-networks found (no observer can run on them).
    seconds : float
    notes : list of str
    ill_posed_subsets : list of list of str
        Ill-posed sub-networks (the strongly connected ones for ``exact``).
    complete : bool
        Every sub-network of the method was checked (False when the budget ran out).
    time_base : {"continuous", "discrete"}
    dt : float or None
        The sampling period of a discrete-time network (None: continuous).
    """

    results: dict[str, DesignVerification]
    method: str
    subsets_total: int
    n_ill_posed: int
    seconds: float
    notes: list[str] = field(default_factory=list)
    ill_posed_subsets: list[list[str]] = field(default_factory=list)
    complete: bool = True
    time_base: str = "continuous"
    dt: float | None = None

    def __getitem__(self, key: str) -> DesignVerification:
        return self.results[key]

    @property
    def verdict(self) -> str:
        """``"verified"``, ``"fails"`` or ``"undecided"`` for the retrofit design (or, when
        it was not verified, for every design asked for): fails when a sub-network is
        ill-posed, the error dynamics are unstable on one, or the eq. 6 structure check
        fails; undecided when a sub-network could not be decided or the budget ran out
        before every sub-network was checked."""
        designs = [self.results["retrofit"]] if "retrofit" in self.results else \
            list(self.results.values())
        if self.n_ill_posed or any(d.status == "unstable" for d in designs):
            return FAILS
        r = self.results.get("retrofit")
        if r is not None and not (r.theorem_max_error or 0.0) <= BLOCK_ZERO_RTOL:
            return FAILS
        if r is not None and not (r.retrofit_condition_max or 0.0) <= BLOCK_ZERO_RTOL:
            return FAILS
        if not self.complete or any(d.status == "undecided" for d in designs):
            return UNDECIDED_TEXT
        return "verified"

    @property
    def passed(self) -> bool:
        """The verdict is ``"verified"``."""
        return self.verdict == "verified"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: one object per design, plus ``verdict``, ``method``,
        ``subsets_total``, ``n_ill_posed``, ``ill_posed_subsets``, ``seconds``,
        ``notes``, ``time_base`` and ``dt`` (null: continuous)."""
        d: dict[str, Any] = {k: v.to_dict() for k, v in self.results.items()}
        d.update(verdict=self.verdict, complete=self.complete, method=self.method,
                 time_base=self.time_base, dt=self.dt,
                 subsets_total=_subsets.count_for_json(self.subsets_total),
                 n_ill_posed=self.n_ill_posed, ill_posed_subsets=self.ill_posed_subsets,
                 seconds=self.seconds, notes=self.notes)
        return d

    def _summary(self) -> list[tuple[str, Any]]:
        return [("verdict", self.verdict), ("method", self.method),
                ("complete", self.complete),
                ("status", {k: v.status for k, v in self.results.items()}),
                ("worst_abscissa", {k: v.worst_abscissa for k, v in self.results.items()}),
                ("n_unstable", {k: v.n_unstable for k, v in self.results.items()}),
                ("subsets_total", self.subsets_total), ("n_ill_posed", self.n_ill_posed),
                ("seconds", self.seconds)]

    def _rows(self) -> list[dict[str, Any]]:
        """One row per design (see :class:`DesignVerification`), in the order verified."""
        return [v._rows()[0] for v in self.results.values()]


DESIGNS = ("zero", "conventional", "retrofit")
#: How the sub-networks are enumerated: ``auto`` (``brute`` for ``N <= 12``, else
#: ``exact``), ``exact`` (the strongly connected ones) or ``brute`` (all ``2^N - 1``).
VerifyMethod = Literal["auto", "exact", "brute"]
#: The values of :data:`VerifyMethod`.
VERIFY_METHODS: tuple[VerifyMethod, ...] = get_args(VerifyMethod)


def verify_gains(
    network: NetworkLike,
    gains: Any,
    *,
    designs: str | Iterable[str] = DESIGNS,
    method: VerifyMethod = "auto",
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    max_brute: int = 22,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    budget: float | None = None,
    exact_step: bool = True,
) -> VerificationReport:
    """Spectral abscissa of each observer's error dynamics on every sub-network
    (discrete time: spectral radius minus 1).

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    gains : Design or mapping
        A :class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}`` (``n_i x l_i``;
        sign convention ``H_i (y_hat_i - y_i)``).
    designs : str or iterable of str
        Any of ``zero``, ``conventional``, ``retrofit`` (one string: that design).
    method : {"auto", "exact", "brute"}
        ``auto``: ``brute`` for ``N <= 12``, else ``exact``.
    margin : float
        Stable means abscissa ``< -margin`` (discrete time: spectral radius
        ``< 1 - margin``).
    rtol : float
        Well-posedness threshold (see :func:`~retro_lmi.kernels.closed_loop_batches`).
    max_brute : int
        ``brute`` refuses larger N.
    jobs, backend, scheduler
        Where the chunks run (see :mod:`retro_lmi.parallel`); results do not depend
        on it.
    budget : float, optional
        Seconds; the run stops after the chunk that exceeds it, and the report is then
        incomplete (``complete`` False, verdict "undecided" unless a failure was found).
    exact_step : bool
        Decide the blocks the float enclosures leave open in exact rational arithmetic
        (:mod:`retro_lmi.exact`); False: they stay undecided.

    Returns
    -------
    VerificationReport

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.observers.designs import retrofit_design
    >>> net = radial_feeder(4)
    >>> rep = verify_gains(net, retrofit_design(net).gains)
    >>> rep["retrofit"].status, rep["retrofit"].subsets_checked, rep.verdict
    ('stable', 15, 'verified')
    >>> bool(rep["retrofit"].theorem_max_error < 1e-12)
    True
    """
    t0 = time.perf_counter()
    network, gains = as_network(network), as_gains(gains)
    check_gains(network, gains)
    wanted = as_list(designs, "designs")
    for d in wanted:
        if d not in DESIGNS:
            raise InvalidOptionError(f"design {d!r}: verify zero, conventional or retrofit")
    if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 0):
        raise InvalidOptionError(f"margin == {margin!r}, must be a finite number >= 0")
    if method == "auto":
        method = "brute" if network.N <= AUTO_BRUTE_UP_TO else "exact"
    Hblob = {k: np.asarray(gains[k], dtype=float) for k in network.ids}
    if method == "brute":
        if network.N > max_brute:
            raise InvalidOptionError(
                f"brute-force verification over 2^{network.N} - 1 subsets refused "
                f"(N > max_brute = {max_brute}); use method='exact'")
        tasks: Iterable[Any] = (
            (k, (("masks", start, start + (1 << 16)), Hblob, wanted, margin, rtol,
                 exact_step))
            for k, start in enumerate(range(1, 1 << network.N, 1 << 16)))
    elif method == "exact":
        tasks = ((k, (("subsets", c), Hblob, wanted, margin, rtol, exact_step)) for k, c in
                 enumerate(_subsets.chunked(
                     _subsets.strongly_connected_subsets(network.graph), 4096)))
    else:
        raise InvalidOptionError(f"method == {method!r}, must be auto, exact or brute")

    if budget is not None and not (isinstance(budget, int | float) and budget > 0
                                   and math.isfinite(budget)):
        raise InvalidOptionError(f"budget == {budget!r}, must be a finite number of "
                                 "seconds > 0")
    summaries = {d: SubsetSummary() for d in wanted}
    theorem_err = 0.0
    left_out: list[bool] = []

    def within_budget(items: Iterable[Any]) -> Iterator[Any]:
        for item in items:
            if budget is not None and time.perf_counter() - t0 > budget:
                left_out.append(True)   # a chunk remained when the budget ran out
                return
            yield item

    for _, part in map_chunks(network, _verify_chunk, within_budget(tasks), jobs=jobs,
                              backend=backend, scheduler=scheduler):
        sums, err = part
        theorem_err = max(theorem_err, err)
        for d in wanted:
            summaries[d].merge(sums[d])
    complete = not left_out
    Hmats = _gain_blocks(network, Hblob)
    local = _local_bounds(network, Hmats, margin, exact_step)
    full = _full_network_values(network, Hmats, local, wanted, margin, rtol, exact_step)
    ids = network.ids

    def names(sub: tuple[int, ...] | None) -> list[str] | None:
        return None if sub is None else [ids[k] for k in sub]

    results = {}
    for d in wanted:
        s = summaries[d]
        res = DesignVerification(
            design=d, worst_abscissa=s.worst_value,
            worst_subset=names(s.worst_subset) or [],
            n_unstable=s.n_unstable,
            smallest_unstable=names(s.smallest_unstable[0]) if s.smallest_unstable else None,
            subsets_checked=s.checked,
            full_abscissa=full[d],
            n_undecided=s.n_undecided,
            undecided_subset=names(s.undecided[0]) if s.undecided else None,
        )
        if d == "retrofit":
            res.local_abscissa = {ids[k]: float(local.value[k]) for k in range(network.N)}
            res.theorem_max_error = theorem_err
            res.retrofit_condition_max = max(
                retrofit_condition_markov(s_.A, s_.W, Hmats[k])
                for k, s_ in enumerate(network.subsystems))
        results[d] = res
    first = summaries[wanted[0]] if wanted else SubsetSummary()
    notes = []
    if not complete:
        notes.append(f"the time budget of {budget:g} s ran out after {first.checked:,} "
                     "sub-networks: the verification is incomplete (rerun with a larger "
                     "budget=)")
    if first.n_ill_posed:
        notes.append(f"{first.n_ill_posed:,} ill-posed sub-networks: no observer can run "
                     "on them, so the verification fails")
    if network.is_discrete:
        notes.append(f"discrete time (dt = {network.dt:g} s): stable means spectral radius "
                     "< 1 - margin; worst_abscissa is rho - 1")
    return VerificationReport(results, method, _subsets.total_subsets(network.N),
                              first.n_ill_posed, time.perf_counter() - t0, notes,
                              [[ids[k] for k in sub] for sub in first.ill_posed], complete,
                              network.time_base, network.dt)


def _gain_blocks(network: Network, Hmats: Mapping[str, FloatArray]) -> list[FloatArray]:
    return [np.asarray(Hmats[k], dtype=float) for k in network.ids]


def _local_bounds(network: Network, H: Sequence[FloatArray], margin: float,
                  exact_step: bool = True) -> AbscissaBounds:
    """Abscissa enclosures of ``A_i + H_i C_i`` per subsystem (network order), then the
    exact step on those they leave open."""
    n = network.N
    value, lower, upper, cond = (np.empty(n) for _ in range(4))
    for k, s in enumerate(network.subsystems):
        m = s.A + H[k] @ s.C
        scale = float(np.linalg.norm(s.A)) + float(np.linalg.norm(H[k])) * float(
            np.linalg.norm(s.C))
        b = growth_bounds(m[None], np.array([scale]), margin=margin,
                          discrete=network.is_discrete)
        value[k], lower[k], upper[k], cond[k] = b.value[0], b.lower[0], b.upper[0], \
            b.condition[0]
    out = AbscissaBounds(value, lower, upper, cond)
    if not exact_step or not np.any(out.classify(margin) == UNDECIDED):
        return out
    from .exact import decide_undecided, fmpq_matrix

    subs = network.subsystems

    def local_exact(k: int) -> Any:
        return fmpq_matrix(subs[k].A) + fmpq_matrix(H[k]) * fmpq_matrix(subs[k].C)

    return decide_undecided(out, margin, local_exact, discrete=network.is_discrete)


def _frob(stack: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(np.sum(stack * stack, axis=(-2, -1))), dtype=float)


def _component_values(network: Network, comps: NDArray[np.int64] | Sequence[Any],
                      H: Sequence[FloatArray], local: AbscissaBounds,
                      wanted: Sequence[str], margin: float, rtol: float | None,
                      exact_step: bool = True
                      ) -> tuple[dict[str, ComponentValues], float]:
    """Per design, the verdict data of strongly connected sub-networks (given as sorted
    unique bitmasks, or as position tuples when ``N > 62``), and the largest relative
    error of the eq. 6 structure check. ``exact_step``: decide what the enclosures
    leave open in exact arithmetic (``A_cl(I)``, ``A_cl(I) + H_I C_cl(I)``; the local
    blocks come decided in ``local``)."""
    if isinstance(comps, np.ndarray):
        groups: Any = {}
        from .kernels import masks_to_rows

        for k, (rows, _) in masks_to_rows(comps, network.N).items():
            groups[k] = rows
        keys = comps
    else:
        groups = list(comps)
        keys = np.arange(len(groups), dtype=np.int64)
    u = keys.size
    out = {d: [np.full(u, np.nan), np.full(u, -np.inf), np.full(u, np.inf)] for d in wanted}
    codes = {d: np.full(u, UNDECIDED, dtype=np.int8) for d in wanted}
    local_code = local.classify(margin)
    ill = np.zeros(u, dtype=bool)
    err = 0.0
    Hfull = block_diag(list(H))
    st = network.stacked
    for b in closed_loop_batches(network, groups, rtol=rtol, with_output=True):
        if isinstance(comps, np.ndarray):
            sel = np.searchsorted(keys, rows_to_masks(b.rows))
        else:
            index = {tuple(int(x) for x in g): i for i, g in enumerate(groups)}
            sel = np.array([index[tuple(int(x) for x in r)] for r in b.rows], dtype=np.int64)
        ok = b.well_posed
        ill[sel] = ~ok
        assert b.C_cl is not None and b.x_index is not None and b.y_index is not None
        ix, iy = b.x_index, b.y_index
        plant = bounds_where(b.A_cl, ok, b.scale, margin, discrete=network.is_discrete)
        if exact_step:
            plant = exact_step_rows(network, b.rows, plant, ok, margin)
        plant_code = plant.classify(margin)
        if "zero" in wanted:
            for t, arr in enumerate((plant.value, plant.lower, plant.upper)):
                out["zero"][t][sel] = arr
            codes["zero"][sel] = plant_code
        if not np.any(ok):
            continue
        Hb = Hfull[ix[:, :, None], iy[:, None, :]]
        Acl = np.where(ok[:, None, None], b.A_cl, 0.0)
        Ccl = np.where(ok[:, None, None], b.C_cl, 0.0)
        HC = Hb @ Ccl
        if "conventional" in wanted:
            assert b.scale is not None
            sc = b.scale + _frob(Hb) * _frob(np.abs(Ccl))
            conv = bounds_where(Acl + HC, ok, sc, margin, discrete=network.is_discrete)
            if exact_step:
                conv = _conventional_exact(network, b.rows, Hb, conv, ok, margin)
            for t, arr in enumerate((conv.value, conv.lower, conv.upper)):
                out["conventional"][t][sel] = arr
            codes["conventional"][sel] = conv.classify(margin)
        if "retrofit" in wanted:
            Aloc = st["A"][ix[:, :, None], ix[:, None, :]]
            Cloc = st["C"][iy[:, :, None], ix[:, None, :]]
            err = max(err, _retrofit_structure_error(Acl[ok], Ccl[ok], Hb[ok], Aloc[ok],
                                                     Cloc[ok]))
            # spectrum = spec A_cl(I) U spec(A_i + H_i C_i), block by block
            member = np.zeros((b.rows.shape[0], network.N), dtype=bool)
            member[np.arange(b.rows.shape[0])[:, None], b.rows] = True
            vals = []
            for t, (pa, la) in enumerate(zip((plant.value, plant.lower, plant.upper),
                                             (local.value, local.lower, local.upper),
                                             strict=True)):
                loc = np.where(member, la[None, :], -np.inf).max(axis=1)
                v = np.maximum(pa, loc)
                v[~ok] = (np.nan, -np.inf, np.inf)[t]
                vals.append(v)
            for t in range(3):
                out["retrofit"][t][sel] = vals[t]
            # stable iff A_cl(I) and every member's A_i + H_i C_i are; unstable iff one
            # of them is (the codes order UNSTABLE < UNDECIDED < STABLE)
            loc_code = np.where(member, local_code[None, :], np.int8(1)).min(axis=1)
            rcode = np.minimum(plant_code, loc_code).astype(np.int8)
            rcode[~ok] = UNDECIDED
            codes["retrofit"][sel] = rcode
    res = {}
    for d in wanted:
        v, lo, up = out[d]
        res[d] = ComponentValues(keys, v, lo, up, codes[d], ill.copy())
    return res, err


def _conventional_exact(network: Network, rows: NDArray[np.int64], Hb: FloatArray,
                        conv: AbscissaBounds, ok: NDArray[np.bool_], margin: float
                        ) -> AbscissaBounds:
    """The exact step on the eq. 2 error matrices ``A_cl(I) + H_I C_cl(I)`` the
    enclosures leave open (every matrix formed in exact rationals)."""
    if rows.shape[0] == 0 or not np.any(conv.classify(margin)[ok] == UNDECIDED):
        return conv
    from .exact import closed_loop_exact, decide_undecided, fmpq_matrix

    def matrix_of(r: int) -> Any:
        cl = closed_loop_exact(network, [int(x) for x in rows[r]], with_output=True)
        if not cl.well_posed or cl.A is None or cl.C is None:
            return None
        return cl.A + fmpq_matrix(Hb[r]) * cl.C

    states = int(Hb.shape[1])
    return decide_undecided(conv, margin, matrix_of, eligible=ok, states=states,
                            loops=network.has_algebraic_loops,
                            discrete=network.is_discrete)


def _retrofit_structure_error(Acl: FloatArray, Ccl: FloatArray, H: FloatArray,
                              Aloc: FloatArray, Cloc: FloatArray) -> float:
    """Largest relative deviation of the eq. 6 error matrix from its block triangular
    form in the coordinates ``(e - chi, chi)``."""
    if Acl.shape[0] == 0:
        return 0.0
    E11, E12, E21, E22 = retrofit_error_blocks(Acl, Ccl, H, Aloc, Cloc)
    T11 = E11 - E21                      # (e - chi)' in terms of e - chi
    T12 = T11 + E12 - E22                # must vanish
    T22 = E21 + E22                      # chi' in terms of chi
    norm = _frob(stack_blocks([[E11, E12], [E21, E22]]))
    dev = np.maximum.reduce([_frob(T12), _frob(T11 - Acl), _frob(T22 - (Aloc + H @ Cloc))])
    return float(np.max(dev / np.maximum(norm, np.finfo(float).tiny)))


def _full_network_values(network: Network, H: Sequence[FloatArray], local: AbscissaBounds,
                         wanted: Sequence[str], margin: float, rtol: float | None,
                         exact_step: bool = True) -> dict[str, float]:
    """Abscissa of each design's error matrix on the full network (over the strongly
    connected components of the coupling graph; NaN when a component is ill-posed)."""
    comps = [tuple(sorted(int(x) for x in c))
             for c in nx.strongly_connected_components(network.graph)]
    vals, _ = _component_values(network, comps, H, local, wanted, margin, rtol, exact_step)
    out = {}
    for d in wanted:
        cv = vals[d]
        out[d] = math.nan if cv.ill_posed.any() or not np.all(np.isfinite(cv.value)) \
            else float(cv.value.max())
    return out


def _verify_chunk(network: Network, spec: tuple[Any, ...], Hmats: Mapping[str, FloatArray],
                  wanted: Sequence[str], margin: float, rtol: float | None,
                  exact_step: bool = True) -> tuple[dict[str, SubsetSummary], float]:
    """Summaries of one chunk (subsets or a bitmask range) for every design."""
    H = _gain_blocks(network, Hmats)
    local = _local_bounds(network, H, margin, exact_step)
    sums = {d: SubsetSummary() for d in wanted}
    if spec[0] == "masks":
        lo, hi = max(int(spec[1]), 1), min(int(spec[2]), 1 << network.N)
        if lo >= hi:
            return sums, 0.0
        masks = np.arange(lo, hi, dtype=np.int64)
        comp = component_masks(adjacency_bitmasks(network), masks)
        uniq = np.unique(comp[comp != 0])
        vals, err = _component_values(network, uniq, H, local, wanted, margin, rtol,
                                      exact_step)
        for d in wanted:
            sums[d] = summarise_mask_range(network, lo, hi, combine_components(comp, vals[d]))
        return sums, err
    chunk = [tuple(int(x) for x in c) for c in spec[1]]
    vals, err = _component_values(network, chunk, H, local, wanted, margin, rtol,
                                  exact_step)
    for size, idx in _by_size(chunk).items():
        rows = np.asarray([chunk[i] for i in idx], dtype=np.int64).reshape(len(idx), size)
        for d in wanted:
            cv = vals[d]
            sums[d].merge(summarise_values(rows, cv.value[idx], ~cv.ill_posed[idx],
                                           cv.code[idx], cv.lower[idx], cv.upper[idx]))
    return sums, err


def _by_size(subsets: Sequence[tuple[int, ...]]) -> dict[int, NDArray[np.int64]]:
    groups: dict[int, list[int]] = {}
    for i, c in enumerate(subsets):
        groups.setdefault(len(c), []).append(i)
    return {k: np.asarray(v, dtype=np.int64) for k, v in groups.items()}
