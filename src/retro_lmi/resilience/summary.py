"""The order-independent summary of a set of checked sub-networks.

A :class:`SubsetSummary` counts the subsets checked, the unstable, ill-posed and undecided
ones, and keeps the worst, a smallest unstable and an undecided example. Summaries
merge with associative and commutative rules, so chunks may be evaluated in any order
and on any worker. :func:`summarise_values` and :func:`summarise_mask_range` are also
used by :mod:`retro_lmi.verification`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import subsets as _subsets
from ..kernels import (
    ClosedLoopBatch,
    SubsetValues,
    adjacency_bitmasks,
    closed_loop_batches,
    combine_components,
    component_masks,
    evaluate_components,
)
from ..numerics import UNDECIDED, UNSTABLE
from ..system import Network

__all__ = ["MAX_LISTED", "WORST_DECIMALS", "Subset", "summarise_mask_range",
           "summarise_values"]

#: At most this many ill-posed subsets are listed in a report (all are counted).
MAX_LISTED = 1000

Subset = tuple[int, ...]

#: The worst subset is chosen on abscissas rounded to this many decimals (then fewest
#: members, then lexicographically first), so that the choice is a function of each
#: subset's own value and does not depend on chunking or on the order of the workers.
WORST_DECIMALS = 9


def _worse(a: tuple[Subset, float], b: tuple[Subset, float] | None) -> bool:
    """Whether candidate ``a`` beats ``b`` for the worst subset."""
    if b is None:
        return True
    ra, rb = round(a[1], WORST_DECIMALS), round(b[1], WORST_DECIMALS)
    if ra != rb:
        return ra > rb
    return (len(a[0]), a[0]) < (len(b[0]), b[0])


@dataclass
class SubsetSummary:
    """Order-independent summary of a set of checked subsets (mergeable).

    Every field merges with an associative and commutative rule, so any chunking and
    any order of the chunks gives the same summary. The Assumption 1 routes and
    :mod:`retro_lmi.verification` (one per design) build their reports from it.

    Attributes
    ----------
    checked : int
        Subsets checked.
    worst_value : float
        The largest computed abscissa (``-inf`` before any).
    worst : (subset, float) or None
        A subset attaining it.
    n_unstable, n_ill_posed, n_undecided : int
        How many subsets were unstable, ill-posed, undecided.
    smallest_unstable : (subset, float) or None
        An unstable subset with the fewest members, with its abscissa.
    ill_posed : list of subset
        The first :data:`MAX_LISTED` ill-posed subsets (fewest members first).
    undecided : (subset, float, float) or None
        An undecided subset with its abscissa enclosure.
    exact_skipped : (int, float) or None
        The largest block the exact step did not attempt.

    Examples
    --------
    >>> a = SubsetSummary(checked=2, worst_value=-1.0, worst=((0,), -1.0))
    >>> b = SubsetSummary(checked=1, worst_value=-0.5, worst=((1,), -0.5))
    >>> s = a.merge(b)
    >>> s.checked, s.worst
    (3, ((1,), -0.5))
    """

    checked: int = 0
    worst_value: float = -math.inf
    worst: tuple[Subset, float] | None = None
    n_unstable: int = 0
    smallest_unstable: tuple[Subset, float] | None = None
    n_ill_posed: int = 0
    ill_posed: list[Subset] = field(default_factory=list)
    n_undecided: int = 0
    #: an undecided subset (fewest members, then the largest upper bound) with its
    #: abscissa enclosure ``(subset, lower, upper)``
    undecided: tuple[Subset, float, float] | None = None
    #: ``(states, predicted seconds)`` of the largest block the exact step did not
    #: attempt (over its budget, :func:`retro_lmi.exact.skip_reason`)
    exact_skipped: tuple[int, float] | None = None

    def merge(self, other: SubsetSummary) -> SubsetSummary:
        """Merge ``other`` into this summary (in place) and return it.

        Parameters
        ----------
        other : SubsetSummary

        Returns
        -------
        SubsetSummary
            ``self``.
        """
        self.checked += other.checked
        self.worst_value = max(self.worst_value, other.worst_value)
        if other.worst is not None and _worse(other.worst, self.worst):
            self.worst = other.worst
        self.n_unstable += other.n_unstable
        for cand in (other.smallest_unstable,):
            if cand is not None and (
                self.smallest_unstable is None or _unstable_key(cand) < _unstable_key(
                    self.smallest_unstable)
            ):
                self.smallest_unstable = cand
        self.n_ill_posed += other.n_ill_posed
        self.ill_posed = sorted(set(self.ill_posed) | set(other.ill_posed),
                                key=lambda s: (len(s), s))[:MAX_LISTED]
        self.n_undecided += other.n_undecided
        if other.undecided is not None and (
                self.undecided is None or _undecided_key(other.undecided)
                < _undecided_key(self.undecided)):
            self.undecided = other.undecided
        if other.exact_skipped is not None and (self.exact_skipped is None or tuple(
                other.exact_skipped) > tuple(self.exact_skipped)):
            self.exact_skipped = other.exact_skipped
        return self

    def to_json(self) -> dict[str, Any]:
        """JSON-ready state (for checkpoints)."""
        return {
            "checked": self.checked,
            "worst_value": self.worst_value if math.isfinite(self.worst_value) else None,
            "worst": None if self.worst is None else [list(self.worst[0]), self.worst[1]],
            "n_unstable": self.n_unstable,
            "smallest_unstable": None if self.smallest_unstable is None else
            [list(self.smallest_unstable[0]), self.smallest_unstable[1]],
            "n_ill_posed": self.n_ill_posed,
            "ill_posed": [list(x) for x in self.ill_posed],
            "n_undecided": self.n_undecided,
            "undecided": None if self.undecided is None else
            [list(self.undecided[0]), _json_num(self.undecided[1]),
             _json_num(self.undecided[2])],
            "exact_skipped": None if self.exact_skipped is None else
            [int(self.exact_skipped[0]), float(self.exact_skipped[1])],
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> SubsetSummary:
        """Inverse of :meth:`to_json`."""
        su = d.get("smallest_unstable")
        w = d.get("worst")
        ud = d.get("undecided")
        sk = d.get("exact_skipped")
        return cls(
            checked=int(d["checked"]),
            worst_value=-math.inf if d["worst_value"] is None else float(d["worst_value"]),
            worst=None if w is None else (tuple(int(x) for x in w[0]), float(w[1])),
            n_unstable=int(d["n_unstable"]),
            smallest_unstable=None if su is None else (tuple(int(x) for x in su[0]),
                                                       float(su[1])),
            n_ill_posed=int(d["n_ill_posed"]),
            ill_posed=[tuple(int(x) for x in c) for c in d["ill_posed"]],
            n_undecided=int(d["n_undecided"]),
            undecided=None if ud is None else (tuple(int(x) for x in ud[0]),
                                               _from_json_num(ud[1]),
                                               _from_json_num(ud[2])),
            exact_skipped=None if sk is None else (int(sk[0]), float(sk[1])),
        )

    @property
    def worst_subset(self) -> Subset | None:
        return None if self.worst is None else self.worst[0]


def _unstable_key(c: tuple[Subset, float]) -> tuple[int, float, Subset]:
    return (len(c[0]), -c[1], c[0])


def _undecided_key(c: tuple[Subset, float, float]) -> tuple[int, float, Subset]:
    return (len(c[0]), -c[2], c[0])


def _json_num(x: float) -> float | str:
    return float(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf")


def _from_json_num(x: float | str) -> float:
    return float(x)


def summarise_values(rows: NDArray[np.int64], alpha: NDArray[np.float64],
                     well_posed: NDArray[np.bool_], code: NDArray[np.int8],
                     lower: NDArray[np.float64] | None = None,
                     upper: NDArray[np.float64] | None = None,
                     exact_skipped: tuple[int, float] | None = None) -> SubsetSummary:
    """Summary of one batch of equally sized subsets with abscissas ``alpha`` and
    verdict codes ``code`` (:mod:`retro_lmi.numerics`); entries of ill-posed rows are
    ignored. ``lower``/``upper`` are the abscissa enclosures (for the undecided
    example); ``exact_skipped`` is the largest block the exact step did not attempt
    (kept when some row is undecided)."""
    out = SubsetSummary(checked=int(rows.shape[0]))
    bad = np.nonzero(~well_posed)[0]
    if bad.size:
        out.n_ill_posed = int(bad.size)
        out.ill_posed = [tuple(int(x) for x in rows[i]) for i in bad[:MAX_LISTED]]
    if not np.any(well_posed):
        return out
    rows = rows[well_posed]
    alpha = alpha[well_posed]
    code = np.asarray(code)[well_posed]
    known = np.isfinite(alpha)
    lo = np.full(alpha.shape, -np.inf) if lower is None else np.asarray(lower)[well_posed]
    up = np.full(alpha.shape, np.inf) if upper is None else np.asarray(upper)[well_posed]
    und = np.nonzero(code == UNDECIDED)[0]
    out.n_undecided = int(und.size)
    if und.size:
        out.exact_skipped = exact_skipped
        best_u = min(und, key=lambda i: (-up[i], tuple(rows[i])))
        out.undecided = (tuple(int(x) for x in rows[best_u]), float(lo[best_u]),
                         float(up[best_u]))
    if not np.any(known):
        return out
    alpha = np.where(known, alpha, -np.inf)
    out.worst_value = float(alpha.max())
    rounded = np.round(alpha, WORST_DECIMALS)
    tied = np.nonzero(rounded == rounded.max())[0]
    # rows of a batch have equal size: the lexicographically first of the ties
    first = tied[np.lexsort(rows[tied].T[::-1])[0]]
    out.worst = (tuple(int(x) for x in rows[first]), float(alpha[first]))
    unstable = np.nonzero(code == UNSTABLE)[0]
    out.n_unstable = int(unstable.size)
    if unstable.size:
        # all rows of a batch have the same size: pick the largest abscissa, then lexicographic
        best = min(unstable, key=lambda i: (-alpha[i], tuple(rows[i])))
        out.smallest_unstable = (tuple(int(x) for x in rows[best]), float(alpha[best]))
    return out


def _summarise(batch: ClosedLoopBatch, margin: float, exact_step: bool = True
               ) -> SubsetSummary:
    """Summary of a batch whose rows are strongly connected (each is one block)."""
    bd = batch.bounds(margin, exact_step=exact_step)
    return summarise_values(batch.rows, bd.value, batch.well_posed, bd.classify(margin),
                            bd.lower, bd.upper, bd.exact_skipped)


def _summarise_subsets(network: Network, subsets: Sequence[Subset], margin: float,
                       rtol: float | None, exact_step: bool = True) -> SubsetSummary:
    """Summary of strongly connected subsets (the exact route); ``exact_step``: decide
    what the float enclosures leave open in exact arithmetic."""
    total = SubsetSummary()
    for batch in closed_loop_batches(network, subsets, rtol=rtol):
        total.merge(_summarise(batch, margin, exact_step))
    return total


def _summarise_masks(network: Network, start: int, stop: int, margin: float,
                     rtol: float | None, exact_step: bool = True) -> SubsetSummary:
    """Summary of every subset with a bitmask in ``[start, stop)`` (brute force): each
    subset is split into the strongly connected components of its induced coupling
    graph (bitset reachability), the distinct components are evaluated once, and a
    subset's abscissa is the largest over its components (block triangular ``A_cl``)."""
    lo, hi = max(int(start), 1), min(int(stop), 1 << network.N)
    total = SubsetSummary()
    if lo >= hi:
        return total
    masks = np.arange(lo, hi, dtype=np.int64)
    comp = component_masks(adjacency_bitmasks(network), masks)
    cv = evaluate_components(network, comp[comp != 0], margin=margin, rtol=rtol,
                             exact_step=exact_step)
    out = summarise_mask_range(network, lo, hi, combine_components(comp, cv))
    if out.n_undecided:
        out.exact_skipped = cv.exact_skipped
    return out


def summarise_mask_range(network: Network, lo: int, hi: int, sv: SubsetValues
                         ) -> SubsetSummary:
    """Summary of the subsets with bitmasks ``lo..hi-1`` from their combined values."""
    total = SubsetSummary()
    masks = np.arange(lo, hi, dtype=np.int64)
    counts = _subsets.popcount(masks, network.N)
    for k, rows in _subsets.subset_masks_by_size(network.N, lo, hi).items():
        sel = counts == k
        total.merge(summarise_values(rows, sv.value[sel], ~sv.ill_posed[sel], sv.code[sel],
                                     sv.lower[sel], sv.upper[sel]))
    return total

