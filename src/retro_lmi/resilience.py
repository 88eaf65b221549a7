"""Assumption 1 (resilience to disconnection): exact check, brute force, certificate.

Assumption 1 asks that every sub-network ``Sigma_I`` (``I`` nonempty, the others
disconnected) is well-posed and internally stable.

Exact check
    Order the strongly connected components of the induced coupling graph ``G[I]``
    topologically: ``I - Z_I M_II`` and ``A_cl(I)`` are then block triangular and their
    diagonal blocks are those of the components. So ``Sigma_I`` is well-posed and
    stable iff each strongly connected component of ``G[I]`` is, and it suffices to
    check the strongly connected induced subgraphs (connected ones for symmetric
    coupling): ``N(N+1)/2`` of them on a radial feeder instead of ``2^N - 1``. The
    worst spectral abscissa over all subsets is attained on one of them, and so is
    every smallest unstable subset (a smallest unstable subset cannot have a smaller
    unstable component, so it is strongly connected).
Brute force
    The literal enumeration of all ``2^N - 1`` subsets, in chunks of bitmasks.
Certificate
    Without algebraic loops (every ``Z_i = 0``), ``A_cl(I)`` is the principal block
    submatrix of ``A_cl`` of the full network. A block-diagonal ``P = blkdiag(P_i) > 0``
    with ``A_cl^T P + P A_cl < 0`` certifies every subset at once, because
    ``(A_cl^T P + P A_cl)_II = A_cl(I)^T P_I + P_I A_cl(I)`` for block-diagonal ``P``
    and a principal submatrix of a negative definite matrix is negative definite. A
    certificate that fails proves nothing; then the exact check decides.

Numerical conventions
    ``Sigma_I`` counts as stable when its spectral abscissa is ``< -margin``
    (default ``margin = 1e-9``: a marginal eigenvalue is not certified stable), and as
    well-posed when the reciprocal condition number of ``I - Z_I M_II`` exceeds
    :data:`~retro_lmi.system.WELL_POSED_RTOL`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from . import subsets as _subsets
from .exceptions import FormatError, InvalidOptionError
from .kernels import (
    ClosedLoopBatch,
    SubsetValues,
    adjacency_bitmasks,
    closed_loop_batches,
    combine_components,
    component_masks,
    evaluate_components,
)
from .lmi import max_eig_sym, min_eig_sym, solve, sym
from .numerics import (
    DEFAULT_MARGIN,
    EIG_BACKWARD_FACTOR,
    EPS,
    FAILS,
    HOLDS,
    UNDECIDED,
    UNDECIDED_TEXT,
    UNSTABLE,
    WELL_POSED_RTOL,
)
from .system import Network

__all__ = [
    "DEFAULT_MARGIN",
    "Assumption1Report",
    "DissipativityCertificate",
    "LyapunovCertificate",
    "check_assumption1",
    "check_brute_force",
    "check_exact",
    "dissipativity_certificate",
    "lyapunov_certificate",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: At most this many ill-posed subsets are listed in a report (all are counted).
MAX_LISTED = 1000
#: Subsets per chunk in the exact check.
EXACT_CHUNK = 4096
#: Bitmasks per chunk in the brute-force check.
BRUTE_CHUNK = 1 << 16

Subset = tuple[int, ...]
Method = Literal["auto", "exact", "brute", "certificate"]


# --------------------------------------------------------------------------- summaries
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
class _Summary:
    """Order-independent summary of a set of checked subsets (mergeable).

    Every field merges with an associative and commutative rule, so any chunking and
    any order of the chunks gives the same summary.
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

    def merge(self, other: _Summary) -> _Summary:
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
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> _Summary:
        """Inverse of :meth:`to_json`."""
        su = d.get("smallest_unstable")
        w = d.get("worst")
        ud = d.get("undecided")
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
                     upper: NDArray[np.float64] | None = None) -> _Summary:
    """Summary of one batch of equally sized subsets with abscissas ``alpha`` and
    verdict codes ``code`` (:mod:`retro_lmi.numerics`); entries of ill-posed rows are
    ignored. ``lower``/``upper`` are the abscissa enclosures (for the undecided
    example)."""
    out = _Summary(checked=int(rows.shape[0]))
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


def _summarise(batch: ClosedLoopBatch, margin: float) -> _Summary:
    """Summary of a batch whose rows are strongly connected (each is one block)."""
    bd = batch.bounds(margin)
    return summarise_values(batch.rows, bd.value, batch.well_posed, bd.classify(margin),
                            bd.lower, bd.upper)


def _summarise_subsets(network: Network, subsets: Sequence[Subset], margin: float,
                       rtol: float | None) -> _Summary:
    """Summary of strongly connected subsets (the exact route)."""
    total = _Summary()
    for batch in closed_loop_batches(network, subsets, rtol=rtol):
        total.merge(_summarise(batch, margin))
    return total


def _summarise_masks(network: Network, start: int, stop: int, margin: float,
                     rtol: float | None) -> _Summary:
    """Summary of every subset with a bitmask in ``[start, stop)`` (brute force): each
    subset is split into the strongly connected components of its induced coupling
    graph (bitset reachability), the distinct components are evaluated once, and a
    subset's abscissa is the largest over its components (block triangular ``A_cl``)."""
    lo, hi = max(int(start), 1), min(int(stop), 1 << network.N)
    total = _Summary()
    if lo >= hi:
        return total
    masks = np.arange(lo, hi, dtype=np.int64)
    comp = component_masks(adjacency_bitmasks(network), masks)
    cv = evaluate_components(network, comp[comp != 0], margin=margin, rtol=rtol)
    return summarise_mask_range(network, lo, hi, combine_components(comp, cv))


def summarise_mask_range(network: Network, lo: int, hi: int, sv: SubsetValues
                         ) -> _Summary:
    """Summary of the subsets with bitmasks ``lo..hi-1`` from their combined values."""
    total = _Summary()
    masks = np.arange(lo, hi, dtype=np.int64)
    counts = _subsets.popcount(masks, network.N)
    for k, rows in _subsets.subset_masks_by_size(network.N, lo, hi).items():
        sel = counts == k
        total.merge(summarise_values(rows, sv.value[sel], ~sv.ill_posed[sel], sv.code[sel],
                                     sv.lower[sel], sv.upper[sel]))
    return total


# ---------------------------------------------------------------- chunked execution
CHECKPOINT_FORMAT = "retro-lmi/checkpoint@1"


def _fingerprint(network: Network, kind: str, margin: float, rtol: float | None,
                 chunk: int) -> str:
    import hashlib
    import json

    from .io import system_to_dict

    blob = json.dumps({"system": system_to_dict(network), "kind": kind, "margin": margin,
                       "rtol": rtol, "chunk": chunk}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _load_checkpoint(path: Any, fingerprint: str) -> tuple[set[int], _Summary]:
    import json
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        return set(), _Summary()
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FormatError(f"checkpoint {p}: unreadable ({exc}); remove it to start over"
                         ) from None
    if data.get("format") != CHECKPOINT_FORMAT:
        raise FormatError(f"checkpoint {p}: not a {CHECKPOINT_FORMAT} file")
    if data.get("fingerprint") != fingerprint:
        raise FormatError(f"checkpoint {p} belongs to another system, method or options; "
                         "remove it or give another --checkpoint file")
    summary = data.get("summary")
    missing = {"checked", "worst_value", "worst", "n_unstable", "smallest_unstable",
               "n_ill_posed", "ill_posed", "n_undecided", "undecided"} - set(summary or {})
    if missing:
        raise FormatError(f"checkpoint {p}: its summary lacks {', '.join(sorted(missing))} "
                         "(written by another version of retro_lmi); remove it to start over")
    return {int(x) for x in data["done"]}, _Summary.from_json(data["summary"])


def _save_checkpoint(path: Any, fingerprint: str, kind: str, done: set[int],
                     summary: _Summary, complete: bool) -> None:
    from .io import write_json_atomic

    write_json_atomic(path, {"format": CHECKPOINT_FORMAT, "kind": kind,
                             "fingerprint": fingerprint, "complete": complete,
                             "done": sorted(done), "summary": summary.to_json()})


def _run_chunks(
    network: Network,
    kind: str,
    tasks: Iterable[tuple[int, tuple[Any, ...]]],
    func: Callable[..., _Summary],
    *,
    margin: float,
    rtol: float | None,
    chunk: int,
    jobs: int,
    backend: str,
    scheduler: str | None,
    checkpoint: Any,
    first_failure: bool,
    progress: Callable[[int], None] | None,
    deadline: float | None = None,
) -> tuple[_Summary, str, int]:
    """Run the chunk tasks, merging summaries; checkpoint and stop early on request.

    ``deadline`` (a ``time.perf_counter()`` value) stops the run after the chunk that
    passes it. Returns the merged summary, why the run stopped early (``""``,
    ``"first_failure"`` or ``"budget"``), and how many chunks were taken from the
    checkpoint.
    """
    from .parallel import map_chunks

    fp = _fingerprint(network, kind, margin, rtol, chunk)
    done: set[int] = set()
    total = _Summary()
    if checkpoint is not None:
        done, total = _load_checkpoint(checkpoint, fp)
    resumed = len(done)
    if progress is not None and total.checked:
        progress(total.checked)
    stop = "first_failure" if first_failure and (total.n_unstable > 0 or
                                                 total.n_ill_posed > 0) else ""
    todo = ((tid, args) for tid, args in tasks if tid not in done)
    last = time.perf_counter()
    complete = False
    try:
        if not stop:
            for tid, part in map_chunks(network, func, todo, jobs=jobs, backend=backend,
                                        scheduler=scheduler):
                total.merge(part)
                done.add(int(tid))
                if progress is not None:
                    progress(part.checked)
                if checkpoint is not None and time.perf_counter() - last > 2.0:
                    _save_checkpoint(checkpoint, fp, kind, done, total, False)
                    last = time.perf_counter()
                if first_failure and (part.n_unstable or part.n_ill_posed):
                    stop = "first_failure"
                    break
                if deadline is not None and time.perf_counter() > deadline:
                    stop = "budget"
                    break
        complete = not stop
    finally:
        if checkpoint is not None:
            _save_checkpoint(checkpoint, fp, kind, done, total, complete)
    return total, stop, resumed


# ------------------------------------------------------------------------- reports
@dataclass
class Assumption1Report:
    """Outcome of an Assumption 1 check.

    Attributes
    ----------
    holds : bool
        Every sub-network is well-posed and stable.
    well_posed : bool
        Every sub-network is well-posed.
    worst_abscissa : float
        Largest spectral abscissa over the well-posed sub-networks checked (for the
        certificate route: a certified upper bound, see ``worst_is_bound``).
    worst_subset : list of str
        The sub-network attaining ``worst_abscissa``: largest abscissa rounded to
        ``WORST_DECIMALS`` decimals, then fewest members, then lexicographically first
        (empty when a certificate decided: no subset is identified).
    smallest_unstable : list of str or None
        An unstable sub-network with the fewest members (ties: the largest abscissa,
        then lexicographic), or None.
    ill_posed_subsets : list of list of str
        Ill-posed sub-networks found (at most :data:`MAX_LISTED`; all are counted in
        ``n_ill_posed``). The exact method lists the strongly connected ones: every
        ill-posed subset has one of them as a strongly connected component.
    n_ill_posed, n_unstable : int
        Counts over the subsets checked.
    subsets_checked, subsets_total : int
        Sub-networks evaluated versus ``2^N - 1``.
    method : str
        ``exact``, ``brute``, ``certificate`` (the route that decided) or ``auto``
        (``auto`` decided by its quick tests, or ran out of budget: the counts then
        cover only the quick tests).
    seconds : float
        Wall time.
    worst_is_bound : bool
        ``worst_abscissa`` is an upper bound, not attained.
    notes : list of str
        Human-readable remarks (e.g. why the certificate did not decide).
    verdict : {"holds", "fails", "undecided"}
        The answer. ``holds`` is True exactly when the verdict is "holds".
    reason : str
        Why the answer is "undecided" (empty otherwise).
    advice : str
        What to try next when undecided.
    n_undecided : int
        Sub-networks whose abscissa sign the arithmetic could not decide.
    undecided_subset : list of str or None
        One of them (fewest members, then the largest upper bound).
    decided_by : str
        What decided: "exhaustive check", "brute force", "block-diagonal Lyapunov
        certificate", "dissipativity certificate", "witness" (an unstable or ill-posed
        sub-network found by the quick tests), or "" when undecided.
    """

    holds: bool
    well_posed: bool
    worst_abscissa: float
    worst_subset: list[str]
    smallest_unstable: list[str] | None
    ill_posed_subsets: list[list[str]]
    n_ill_posed: int
    n_unstable: int
    subsets_checked: int
    subsets_total: int
    method: str
    seconds: float
    worst_is_bound: bool = False
    notes: list[str] = field(default_factory=list)
    verdict: str = ""
    reason: str = ""
    advice: str = ""
    n_undecided: int = 0
    undecided_subset: list[str] | None = None
    decided_by: str = ""

    def __post_init__(self) -> None:
        if not self.verdict:
            self.verdict = HOLDS if self.holds else FAILS
        if self.holds != (self.verdict == HOLDS):
            raise AssertionError(f"holds={self.holds} contradicts verdict {self.verdict!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the keys of the ``retro-lmi check --json`` contract."""
        return {
            "assumption1": self.holds,
            "verdict": self.verdict,
            "reason": self.reason,
            "advice": self.advice,
            "n_undecided": self.n_undecided,
            "undecided_subset": self.undecided_subset,
            "decided_by": self.decided_by,
            "well_posed": self.well_posed,
            "worst_abscissa": _finite_or_none(self.worst_abscissa),
            "worst_subset": list(self.worst_subset),
            "smallest_unstable": self.smallest_unstable,
            "ill_posed_subsets": [list(s) for s in self.ill_posed_subsets],
            "n_ill_posed": self.n_ill_posed,
            "n_unstable": self.n_unstable,
            "subsets_checked": self.subsets_checked,
            "subsets_total": self.subsets_total,
            "method": self.method,
            "seconds": self.seconds,
            "worst_is_bound": self.worst_is_bound,
            "notes": list(self.notes),
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _report_from(network: Network, s: _Summary, method: str, seconds: float,
                 notes: list[str] | None = None, *, complete: bool = True,
                 incomplete_reason: str = "", incomplete_advice: str = "") -> Assumption1Report:
    """The report of a summary: fails on any ill-posed or unstable sub-network found;
    undecided when a sub-network could not be decided or the run was incomplete
    (``complete=False``, with the reason); holds otherwise."""
    ids = network.ids

    def names(sub: Subset) -> list[str]:
        return [ids[k] for k in sub]

    worst = s.worst_subset
    reason = advice = ""
    if s.n_ill_posed or s.n_unstable:
        verdict = FAILS
    elif s.n_undecided:
        verdict = UNDECIDED_TEXT
        assert s.undecided is not None
        sub, lo, up = s.undecided
        reason = (f"{s.n_undecided:,} sub-network(s) could not be decided: the spectral "
                  f"abscissa of {{{', '.join(names(sub))}}} lies in [{lo:.3g}, {up:.3g}], "
                  "so double-precision arithmetic cannot tell its sign (a marginal, "
                  "defective or badly conditioned eigenvalue, or a nearly singular "
                  "I - Z M)")
        advice = ("check that sub-network by hand (retro-lmi check on it alone, or "
                  "high-precision eigenvalues); ask for a decay margin (--margin) to "
                  "test a stricter property; rescale the model")
    elif not complete or s.checked == 0:
        verdict = UNDECIDED_TEXT
        reason = incomplete_reason or "no sub-network was checked"
        advice = incomplete_advice
    else:
        verdict = HOLDS
    decided_by = {"exact": "exhaustive check of the strongly connected sub-networks",
                  "brute": "brute force over all sub-networks"}.get(method, method)
    return Assumption1Report(
        holds=verdict == HOLDS,
        well_posed=s.n_ill_posed == 0,
        worst_abscissa=s.worst_value,
        worst_subset=names(worst) if worst is not None else [],
        smallest_unstable=names(s.smallest_unstable[0]) if s.smallest_unstable else None,
        ill_posed_subsets=[names(x) for x in s.ill_posed],
        n_ill_posed=s.n_ill_posed,
        n_unstable=s.n_unstable,
        subsets_checked=s.checked,
        subsets_total=_subsets.total_subsets(network.N),
        method=method,
        seconds=seconds,
        notes=list(notes or []),
        verdict=verdict,
        reason=reason,
        advice=advice,
        n_undecided=s.n_undecided,
        undecided_subset=names(s.undecided[0]) if s.undecided else None,
        decided_by="" if verdict == UNDECIDED_TEXT else decided_by,
    )


# ------------------------------------------------------------------------- checks
def _check_options(margin: float, jobs: int) -> None:
    if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 0):
        raise InvalidOptionError(f"margin == {margin!r}, must be a finite number >= 0")
    if not isinstance(jobs, int) or jobs < 1:
        raise InvalidOptionError(f"jobs == {jobs!r}, must be an integer >= 1")


def check_exact(
    network: Network,
    *,
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    chunk: int = EXACT_CHUNK,
    progress: Callable[[int], None] | None = None,
    budget: float | None = None,
) -> Assumption1Report:
    """Exact Assumption 1 check over the strongly connected induced sub-networks.

    Parameters
    ----------
    network : Network
    margin : float
        Stable means spectral abscissa ``< -margin``.
    rtol : float
        Well-posedness threshold (reciprocal condition number of ``I - Z_I M_II``).
    jobs : int
        Workers (1: in this process).
    backend : {"auto", "serial", "processes", "dask"}
        See :mod:`retro_lmi.parallel`.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    checkpoint : path, optional
        Progress file: finished chunks and the merged findings are saved there (at
        least every 2 s and on interruption); a rerun with the same file resumes.
    first_failure : bool
        Stop at the first chunk with an unstable or ill-posed sub-network (the counts
        are then partial and ``smallest_unstable`` is the smallest found so far).
    chunk : int
        Subsets per chunk.
    progress : callable, optional
        Called with the number of subsets finished after each chunk.
    budget : float, optional
        Seconds; the run stops after the chunk that exceeds it and the verdict is then
        "undecided" unless a failure was found (resume with ``checkpoint``).

    Returns
    -------
    Assumption1Report
        Each strongly connected sub-network is one block; its abscissa is decided
        with the enclosure of :func:`retro_lmi.numerics.abscissa_bounds`.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "abc"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]],
    ...                   ("b", "c"): [[0.5]], ("c", "b"): [[0.5]]})
    >>> r = check_exact(net)
    >>> r.holds, r.subsets_checked, r.subsets_total
    (True, 6, 7)
    """
    _check_options(margin, jobs)
    if chunk < 1:
        raise InvalidOptionError(f"chunk == {chunk}, must be >= 1")
    _check_budget(budget)
    t0 = time.perf_counter()
    tasks = ((k, (c, margin, rtol)) for k, c in enumerate(_cost_chunks(
        network, _subsets.strongly_connected_subsets(network.graph), chunk)))
    s, stop, resumed = _run_chunks(
        network, "exact", tasks, _summarise_subsets, margin=margin, rtol=rtol, chunk=chunk,
        jobs=jobs, backend=backend, scheduler=scheduler, checkpoint=checkpoint,
        first_failure=first_failure, progress=progress,
        deadline=None if budget is None else t0 + budget)
    return _finish(network, s, "exact", t0, stop, resumed, budget, checkpoint)


#: Largest work per exact-check chunk, in units of (states of a sub-network)^3.
CHUNK_COST = 2e8


def _cost_chunks(network: Network, subsets: Iterable[Subset], max_count: int
                 ) -> Iterator[list[Subset]]:
    """Chunks of at most ``max_count`` subsets and about :data:`CHUNK_COST` work
    (an eigenvalue problem of size d costs ~d^3), so that parallel workers get
    balanced shares even when the largest sub-networks come first."""
    sizes = np.diff(network.offsets["n"])
    uniform = bool(np.all(sizes == sizes[0]))
    chunk: list[Subset] = []
    cost = 0.0
    for sub in subsets:
        d = len(sub) * int(sizes[0]) if uniform else int(sizes[list(sub)].sum())
        chunk.append(sub)
        cost += float(d) ** 3
        if len(chunk) >= max_count or cost >= CHUNK_COST:
            yield chunk
            chunk, cost = [], 0.0
    if chunk:
        yield chunk


def _run_notes(stop: str, resumed: int) -> list[str]:
    notes = []
    if stop == "first_failure":
        notes.append("stopped at the first failure (--first-failure): counts are partial "
                     "and smallest_unstable is the smallest found so far")
    if stop == "budget":
        notes.append("stopped when the time budget ran out: counts are partial")
    if resumed:
        notes.append(f"resumed from a checkpoint ({resumed} chunks already done)")
    return notes


def _check_budget(budget: float | None) -> None:
    if budget is not None and not (isinstance(budget, int | float) and budget > 0
                                   and math.isfinite(budget)):
        raise InvalidOptionError(f"budget == {budget!r}, must be a finite number of "
                                 "seconds > 0")


def _finish(network: Network, s: _Summary, method: str, t0: float, stop: str,
            resumed: int, budget: float | None, checkpoint: Any) -> Assumption1Report:
    """Report of a chunked run (complete, stopped at a failure, or out of budget)."""
    again = (f"rerun with --checkpoint {checkpoint} and a larger --budget to resume"
             if checkpoint is not None else
             "rerun with a larger --budget, and --checkpoint FILE to make it resumable")
    return _report_from(
        network, s, method, time.perf_counter() - t0, _run_notes(stop, resumed),
        complete=stop != "budget",
        incomplete_reason=(f"the time budget of {budget:g} s ran out after "
                           f"{s.checked:,} sub-networks, none unstable or ill-posed so far"
                           if stop == "budget" and budget is not None else ""),
        incomplete_advice=again + "; --method certificate may decide without enumeration")


def check_brute_force(
    network: Network,
    *,
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    chunk: int = BRUTE_CHUNK,
    max_subsystems: int = 30,
    progress: Callable[[int], None] | None = None,
    budget: float | None = None,
) -> Assumption1Report:
    """Assumption 1 by the literal enumeration of all ``2^N - 1`` sub-networks.

    Parameters
    ----------
    network : Network
    margin, rtol, jobs, backend, scheduler, checkpoint, first_failure, progress, budget
        As for :func:`check_exact`.
    chunk : int
        Bitmasks per chunk.

    Notes
    -----
    Every subset is split into the strongly connected components of its induced
    coupling graph (bitset reachability, independent of the enumerator the exact check
    uses); ``A_cl(I)`` is block triangular over them, so its abscissa is the largest
    of theirs, each evaluated as one block. Taking eigenvalues of the whole
    ``A_cl(I)`` instead is wrong for one-way cascades of non-normal blocks.
    max_subsystems : int
        Refuse networks larger than this (``2^N`` grows fast); default 30.

    Returns
    -------
    Assumption1Report

    Raises
    ------
    ValueError
        ``N > max_subsystems``.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[2.0]], ("b", "a"): [[2.0]]})
    >>> r = check_brute_force(net)
    >>> r.holds, r.smallest_unstable, r.subsets_checked
    (False, ['a', 'b'], 3)
    """
    _check_options(margin, jobs)
    n = network.N
    if n > max_subsystems:
        raise InvalidOptionError(
            f"brute force over 2^{n} - 1 = {_subsets.total_subsets(n):,} subsets refused "
            f"(N = {n} > max_subsystems = {max_subsystems}); use the exact method"
        )
    if chunk < 1:
        raise InvalidOptionError(f"chunk == {chunk}, must be >= 1")
    t0 = time.perf_counter()
    _check_budget(budget)
    end = 1 << n
    tasks = ((k, (start, min(end, start + chunk), margin, rtol))
             for k, start in enumerate(range(1, end, chunk)))
    s, stop, resumed = _run_chunks(
        network, "brute", tasks, _summarise_masks, margin=margin, rtol=rtol, chunk=chunk,
        jobs=jobs, backend=backend, scheduler=scheduler, checkpoint=checkpoint,
        first_failure=first_failure, progress=progress,
        deadline=None if budget is None else t0 + budget)
    return _finish(network, s, "brute", t0, stop, resumed, budget, checkpoint)


# --------------------------------------------------------------------- certificate
@dataclass
class LyapunovCertificate:
    """Block-diagonal Lyapunov certificate of Assumption 1 (``Z = 0`` only).

    Attributes
    ----------
    holds : bool
        A verified certificate was found: Assumption 1 holds.
    applicable : bool
        The network has no algebraic loops (every ``Z_i = 0``).
    P : list of ndarray
        The blocks ``P_i`` (empty when no certificate was found).
    lyapunov_max_eig : float
        Largest eigenvalue of ``A_cl^T P + P A_cl`` (numpy re-check; ``< 0``).
    p_min_eig, p_max_eig : float
        Extreme eigenvalues of ``P``.
    decay_bound : float
        ``lyapunov_max_eig / (2 p_max_eig)``: an upper bound on the spectral abscissa
        of every sub-network.
    status, solver : str
        Solver outcome.
    seconds : float
    reason : str
        Why the certificate does not decide, when it does not.
    """

    holds: bool
    applicable: bool
    P: list[NDArray[np.float64]]
    lyapunov_max_eig: float
    p_min_eig: float
    p_max_eig: float
    decay_bound: float
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)


def lyapunov_certificate(
    network: Network,
    *,
    solver: str | None = None,
    eps: float = 1.0,
) -> LyapunovCertificate:
    """Search for ``P = blkdiag(P_i)`` with ``P >= I`` and ``A_cl^T P + P A_cl <= -eps I``.

    The problem is homogeneous in ``P``, so the normalisation loses nothing: a
    certificate exists iff this LMI is feasible. The answer is re-verified with
    ``numpy.linalg.eigvalsh`` (``P > 0`` and ``A_cl^T P + P A_cl < 0`` with at least
    half the requested margins) before it is reported as holding.

    Parameters
    ----------
    network : Network
    solver : {"CLARABEL", "SCS"}, optional
    eps : float
        Margin of the Lyapunov inequality (``> 0``).

    Returns
    -------
    LyapunovCertificate
        ``holds`` is False (with a ``reason``) when not applicable, infeasible,
        failed or not verified; never a false ``holds``.

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    >>> lyapunov_certificate(net).holds
    True
    """
    import cvxpy as cp
    import scipy.sparse as sp

    from .exceptions import SolverError

    t0 = time.perf_counter()
    if not eps > 0:
        raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
    if network.has_algebraic_loops:
        return LyapunovCertificate(False, False, [], math.nan, math.nan, math.nan, math.nan,
                                   "not_applicable", "", time.perf_counter() - t0,
                                   "algebraic loops (Z != 0): A_cl(I) is not a principal "
                                   "submatrix of A_cl; use the exact check")
    st = network.stacked
    acl = st["A"] + st["L"] @ st["M"] @ st["W"]
    Acl = sp.csr_matrix(acl)
    sizes = [s.n for s in network.subsystems]
    Pv: list[NDArray[np.float64]] | None = None
    status, used = "", ""
    notes: list[str] = []
    if solver is None or solver.upper() == "CLARABEL":
        try:
            Pv, status = _lyapunov_clarabel(Acl, sizes, eps)
            used = "CLARABEL (direct)"
            if status == "optimal_inaccurate":
                import warnings

                from .exceptions import InaccurateSolutionWarning

                warnings.warn("Lyapunov certificate: CLARABEL returned an inaccurate "
                              "solution (re-verified in numpy)", InaccurateSolutionWarning,
                              stacklevel=2)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # noqa: BLE001 - includes clarabel panics
            logger.info("direct CLARABEL Lyapunov LMI failed (%s); trying cvxpy", exc)
            notes.append(f"Lyapunov certificate: the direct CLARABEL solve failed "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                         "); re-solved through cvxpy")
            Pv = None
    if Pv is None:
        blocks = [cp.Variable((n, n), symmetric=True) for n in sizes]
        # P A_cl block row by block row (P is block diagonal): the expression has the
        # sparsity of the coupling graph, which CLARABEL's chordal decomposition exploits
        off_n = network.offsets["n"]
        rows = [blocks[k] @ Acl[off_n[k]:off_n[k + 1], :] for k in range(network.N)]
        PA = cp.vstack(rows) if network.N > 1 else rows[0]
        lyap = PA + PA.T
        ntot = acl.shape[0]
        cons = [b >> np.eye(b.shape[0]) for b in blocks]
        cons.append(lyap << -eps * np.eye(ntot))
        prob = cp.Problem(cp.Minimize(sum(cp.trace(b) for b in blocks)), cons)
        try:
            info = solve(prob, context="Lyapunov certificate of Assumption 1",
                         solver=solver)
        except SolverError as exc:
            return LyapunovCertificate(False, True, [], math.nan, math.nan, math.nan,
                                       math.nan, "infeasible_or_failed", "",
                                       time.perf_counter() - t0,
                                       f"no block-diagonal Lyapunov certificate: {exc}",
                                       notes)
        if len(info.attempts) > 1:
            notes.append("Lyapunov certificate: solver attempts: " + "; ".join(info.attempts))
        Pv = [np.asarray(sym(np.asarray(b.value, dtype=float))) for b in blocks]
        status, used = info.status, info.solver
    if status == "optimal_inaccurate":
        notes.append(f"Lyapunov certificate: {used} returned an inaccurate solution; it was "
                     "accepted only after the numpy re-check with margin")
    Pfull = sp.block_diag(Pv, format="csr")
    lmax = _verified_max_eig(Acl.T @ Pfull + Pfull @ Acl)
    pmin = min(min_eig_sym(b) for b in Pv)
    pmax = max(float(np.linalg.eigvalsh(b)[-1]) for b in Pv)
    # the exact A_cl differs from the computed one by the rounding made in forming it
    form = EIG_BACKWARD_FACTOR * acl.shape[0] * EPS * (
        float(np.linalg.norm(st["A"])) + float(np.linalg.norm(st["L"]))
        * float(np.linalg.norm(st["M"])) * float(np.linalg.norm(st["W"])))
    ok = bool(pmin > 0.5 and lmax + 2 * pmax * form < -0.5 * eps)
    reason = "" if ok else (
        f"solver answer failed the numpy re-check (min eig P = {pmin:.3g}, "
        f"max eig of A^T P + P A = {lmax:.3g})")
    return LyapunovCertificate(ok, True, Pv if ok else [], lmax, pmin, pmax,
                               (lmax + 2 * pmax * form) / (2 * pmax), status, used,
                               time.perf_counter() - t0, reason, notes)


def _svec_index(i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index of entry ``(i, j)``, ``i <= j``, in the column-major upper-triangle svec."""
    return (j * (j + 1)) // 2 + i


def _lyapunov_clarabel(acl: Any, sizes: Sequence[int], eps: float
                       ) -> tuple[list[NDArray[np.float64]], str]:
    """Solve ``P_i >= I``, ``A^T P + P A <= -eps I``, min trace P, straight in CLARABEL.

    Bypasses cvxpy (whose compilation dominates for thousands of blocks): the PSD
    constraints are written in CLARABEL's scaled upper-triangle format from sparse
    matrices, so the large cone keeps the coupling graph's sparsity for the chordal
    decomposition. Returns the blocks ``P_i`` and the solver status.
    """
    import clarabel
    import scipy.sparse as sp

    acl = sp.csr_matrix(acl)
    n = acl.shape[0]
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    var_rows, var_cols = [], []          # (a, b) of each variable, global indices
    for k, nk in enumerate(sizes):
        o = int(offs[k])
        for b in range(nk):
            for a in range(b + 1):
                var_rows.append(o + a)
                var_cols.append(o + b)
    nv = len(var_rows)
    r2 = math.sqrt(2.0)
    # big cone: s = svec(-(A^T P + P A) - eps I) = b - A x with A x = svec(S(x))
    rows, cols, vals = [], [], []
    acl_csc = acl.tocsc()
    for v in range(nv):
        a, b = var_rows[v], var_cols[v]
        # B = E_ab + E_ba (or E_aa); S_v = B Acl + Acl^T B
        parts = [(a, acl.getrow(b))] if a == b else [(a, acl.getrow(b)), (b, acl.getrow(a))]
        Sv = None
        for r, row in parts:
            m = sp.csr_matrix((row.data, (np.full(row.nnz, r), row.indices)), shape=(n, n))
            Sv = m if Sv is None else Sv + m
        assert Sv is not None
        Sv = (Sv + Sv.T).tocoo()
        keep = Sv.row <= Sv.col
        i, j, x = Sv.row[keep], Sv.col[keep], Sv.data[keep]
        x = np.where(i == j, x, r2 * x)
        rows.append(_svec_index(i, j))
        cols.append(np.full(i.size, v))
        vals.append(x)
    del acl_csc
    big = n * (n + 1) // 2
    A_big = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(big, nv))
    b_big = np.zeros(big)
    diag = _svec_index(np.arange(n), np.arange(n))
    b_big[diag] = -eps
    # small cones: s = svec(P_i - I) = b - A x with A = -svec map, b = -svec(I)
    As, bs, cones = [A_big], [b_big], [clarabel.PSDTriangleConeT(n)]
    v0 = 0
    for k, nk in enumerate(sizes):
        dim = nk * (nk + 1) // 2
        Ak = sp.lil_matrix((dim, nv))
        bk = np.zeros(dim)
        for t in range(dim):
            a, b = var_rows[v0 + t] - int(offs[k]), var_cols[v0 + t] - int(offs[k])
            idx = _svec_index(np.array([a]), np.array([b]))[0]
            Ak[idx, v0 + t] = -1.0 if a == b else -r2
            if a == b:
                bk[idx] = -1.0
        As.append(Ak.tocsc())
        bs.append(bk)
        cones.append(clarabel.PSDTriangleConeT(nk))
        v0 += dim
    A = sp.vstack(As, format="csc")
    bvec = np.concatenate(bs)
    q = np.array([1.0 if var_rows[v] == var_cols[v] else 0.0 for v in range(nv)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.chordal_decomposition_merge_method = "parent_child"
    solver = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, A, bvec, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    if "Solved" not in status:
        raise RuntimeError(f"CLARABEL status {status}")
    x = np.asarray(sol.x)
    blocks = []
    v0 = 0
    for k, nk in enumerate(sizes):
        Pk = np.zeros((nk, nk))
        for t in range(nk * (nk + 1) // 2):
            a, b = var_rows[v0 + t] - int(offs[k]), var_cols[v0 + t] - int(offs[k])
            Pk[a, b] = Pk[b, a] = x[v0 + t]
        blocks.append(Pk)
        v0 += nk * (nk + 1) // 2
    return blocks, "optimal" if status.endswith("Solved") and "Almost" not in status \
        else "optimal_inaccurate"


def _verified_max_eig(S: Any) -> float:
    """An upper bound on the largest eigenvalue of the symmetric matrix ``S``.

    Small matrices: ``eigvalsh``. Large sparse ones: an ARPACK estimate ``lam`` of the
    largest eigenvalue, then a Cholesky factorisation of ``(lam + delta) I - S`` (which
    succeeds only if every eigenvalue is below ``lam + delta``) makes the bound rigorous
    up to rounding; ``delta = 1e-6 (1 + |lam|)``. Returns ``+inf`` when the
    factorisation fails twice.
    """
    import scipy.linalg as sla
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n = S.shape[0]
    if n <= 600:
        dense = S.toarray() if sp.issparse(S) else np.asarray(S)
        return max_eig_sym(dense)
    S = sp.csr_matrix((S + S.T) / 2)
    try:
        lam = float(spla.eigsh(S, k=1, which="LA", return_eigenvectors=False,
                               tol=1e-10, maxiter=20 * n)[0])
    except (spla.ArpackNoConvergence, ValueError):
        return max_eig_sym(S.toarray())
    dense = S.toarray()
    for delta in (1e-6 * (1 + abs(lam)), 1e-3 * (1 + abs(lam))):
        try:
            sla.cholesky((lam + delta) * np.eye(n) - dense, lower=True, check_finite=False)
            return lam + delta
        except np.linalg.LinAlgError:
            continue
    return math.inf


@dataclass
class DissipativityCertificate:
    """Dissipativity certificate of Assumption 1 (algebraic loops allowed).

    Attributes
    ----------
    holds : bool
        Verified: every sub-network is well-posed and stable.
    P, Q, S, R : list of ndarray
        Storage ``x_i^T P_i x_i`` and supply rates
        ``[v; w]^T [[Q_i, S_i], [S_i^T, R_i]] [v; w]`` (empty when not found).
    local_max_eig, coupling_max_eig, q_min_eig : float
        Numpy re-check of the local LMIs (``< 0``), of the coupling LMI (``< 0``) and of
        the v-v blocks (``>= 0`` up to a margin the coupling absorbs).
    status, solver, reason : str
    seconds : float
    """

    holds: bool
    P: list[NDArray[np.float64]]
    Q: list[NDArray[np.float64]]
    S: list[NDArray[np.float64]]
    R: list[NDArray[np.float64]]
    local_max_eig: float
    coupling_max_eig: float
    q_min_eig: float
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)


def dissipativity_certificate(network: Network, *, solver: str | None = None,
                              eps: float = 1e-3) -> DissipativityCertificate:
    """Local storage functions and supply rates with one coupling inequality.

    Find ``P_i >= I`` and supply rates ``s_i(v, w) = [v; w]^T Pi_i [v; w]`` with
    ``Pi_i = [[Q_i, S_i], [S_i^T, R_i]]``, ``Q_i >= 0`` (the v-v block), such that

    * locally, ``x^T (A_i^T P_i + P_i A_i) x + 2 x^T P_i L_i v - s_i(v, W_i x + Z_i v)
      <= -eps |(x, v)|^2`` (strict dissipativity of ``Sigma_i``), and
    * on the full network, ``[M; I]^T Pi [M; I] <= -eps I`` with ``Pi`` the
      block-diagonal arrangement of the ``Pi_i`` (the supplies sum to a negative
      number whenever ``v = M w``).

    **Every sub-network then satisfies Assumption 1.** Proof: for ``Sigma_I`` the
    disconnected subsystems have ``w_j = 0``; take ``w`` equal to ``w_I`` on ``I`` and 0
    elsewhere. The full coupling inequality gives
    ``sum_{i in I} s_i(v_i, w_i) + sum_{j not in I} v_j^T Q_j v_j <= -eps |w_I|^2``
    with ``v = M w``, and ``v_i = (M_II w_I)_i`` for ``i`` in ``I``. Since ``Q_j >= 0``,
    ``sum_{i in I} s_i <= -eps |w_I|^2``: the coupling inequality holds on ``Sigma_I``.
    Stability: ``V_I = sum_{i in I} x_i^T P_i x_i`` has
    ``dV_I/dt < sum_{i in I} s_i <= 0`` for ``x_I != 0``. Well-posedness: if
    ``(I - Z_I M_II) w_I = 0`` with ``w_I != 0``, then ``v_I = M_II w_I != 0`` and
    ``w_I = Z_I v_I``; the local LMIs at ``x = 0`` give ``sum s_i(v_i, Z_i v_i) > 0``,
    contradicting the coupling inequality. (A slightly negative ``Q_j``, within the
    solver's accuracy, is absorbed by the margin: the re-check requires
    ``-min eig(Q) ||M||^2 < eps``.)

    The answer is re-verified with numpy eigenvalues before ``holds`` is reported.

    Parameters
    ----------
    network : Network
    solver : {"CLARABEL", "SCS"}, optional
    eps : float
        Margin of the strict inequalities (``P_i >= I`` fixes the scale).

    Returns
    -------
    DissipativityCertificate

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> dissipativity_certificate(radial_feeder(3)).holds
    True
    """
    import cvxpy as cp

    from .exceptions import SolverError

    t0 = time.perf_counter()
    if not eps > 0:
        raise InvalidOptionError(f"eps == {eps!r}, must be > 0")
    subs = network.subsystems
    P: list[Any] = [cp.Variable((s.n, s.n), symmetric=True) for s in subs]
    Q: list[Any] = [cp.Variable((s.p, s.p), symmetric=True) if s.p else None for s in subs]
    S: list[Any] = [cp.Variable((s.p, s.q)) if s.p and s.q else None for s in subs]
    R: list[Any] = [cp.Variable((s.q, s.q), symmetric=True) if s.q else None for s in subs]
    cons: list[Any] = []

    def pi_block(k: int) -> Any:
        s = subs[k]
        rows = []
        if s.p:
            rows.append([Q[k]] + ([S[k]] if s.q else []))
        if s.q:
            rows.append(([S[k].T] if s.p else []) + [R[k]])
        return cp.bmat(rows)

    for k, s in enumerate(subs):
        cons.append(P[k] >> np.eye(s.n))
        if s.p:
            cons.append(Q[k] >> 0)
        F = np.block([[np.zeros((s.p, s.n)), np.eye(s.p)], [s.W, s.Z]])
        top = cp.bmat([[s.A.T @ P[k] + P[k] @ s.A, P[k] @ s.L],
                       [s.L.T @ P[k], np.zeros((s.p, s.p))]]) if s.p else \
            s.A.T @ P[k] + P[k] @ s.A
        if s.p or s.q:
            top = top - F.T @ pi_block(k) @ F
        d = s.n + s.p
        cons.append((top + top.T) / 2 << -eps * np.eye(d))
    st = network.stacked
    M = st["M"]
    pt, qt = network.dims["p"], network.dims["q"]
    if qt:
        def blk(items: list[Any], shapes: list[tuple[int, int]]) -> Any:
            rows = []
            for i, it in enumerate(items):
                row = []
                for j in range(len(items)):
                    if i == j and it is not None:
                        row.append(it)
                    else:
                        row.append(np.zeros((shapes[i][0], shapes[j][1])))
                rows.append(row)
            return cp.bmat(rows)

        Rb = blk(R, [(s.q, s.q) for s in subs])
        coup = Rb
        if pt:
            Qb = blk(Q, [(s.p, s.p) for s in subs])
            Sb = blk(S, [(s.p, s.q) for s in subs])
            coup = coup + M.T @ Qb @ M + M.T @ Sb + Sb.T @ M
        cons.append((coup + coup.T) / 2 << -eps * np.eye(qt))
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        info = solve(prob, context="dissipativity certificate of Assumption 1",
                     solver=solver)
    except SolverError as exc:
        return DissipativityCertificate(False, [], [], [], [], math.nan, math.nan, math.nan,
                                        "infeasible_or_failed", "",
                                        time.perf_counter() - t0,
                                        f"no dissipativity certificate: {exc}")

    notes = []
    if len(info.attempts) > 1:
        notes.append("dissipativity certificate: solver attempts: " + "; ".join(info.attempts))
    if info.status == "optimal_inaccurate":
        notes.append(f"dissipativity certificate: {info.solver} returned an inaccurate "
                     "solution; it was accepted only after the numpy re-check")

    def val(v: Any, shape: tuple[int, int]) -> NDArray[np.float64]:
        return np.zeros(shape) if v is None else np.asarray(v.value, dtype=float)

    Pv = [sym(val(P[k], (s.n, s.n))) for k, s in enumerate(subs)]
    Qv = [sym(val(Q[k], (s.p, s.p))) for k, s in enumerate(subs)]
    Sv = [val(S[k], (s.p, s.q)) for k, s in enumerate(subs)]
    Rv = [sym(val(R[k], (s.q, s.q))) for k, s in enumerate(subs)]
    local = -math.inf
    for k, s in enumerate(subs):
        F = np.block([[np.zeros((s.p, s.n)), np.eye(s.p)], [s.W, s.Z]])
        Pi = np.block([[Qv[k], Sv[k]], [Sv[k].T, Rv[k]]])
        top = np.block([[s.A.T @ Pv[k] + Pv[k] @ s.A, Pv[k] @ s.L],
                        [s.L.T @ Pv[k], np.zeros((s.p, s.p))]])
        local = max(local, max_eig_sym(top - F.T @ Pi @ F))
    from .system import block_diag

    Qb_v, Sb_v, Rb_v = block_diag(Qv), block_diag(Sv), block_diag(Rv)
    coupling = max_eig_sym(Rb_v + M.T @ Qb_v @ M + M.T @ Sb_v + Sb_v.T @ M) if qt else \
        -math.inf
    qmin = min((min_eig_sym(q) for q in Qv if q.size), default=math.inf)
    pmin = min(min_eig_sym(p_) for p_ in Pv)
    mnorm2 = float(np.linalg.norm(M, 2)) ** 2 if M.size else 0.0
    # strict inequalities verified with at least half the margin they were solved for
    q_ok = qmin >= 0 or (-qmin) * mnorm2 < -coupling - 0.5 * eps
    ok = bool(local < -0.5 * eps and coupling < -0.5 * eps and pmin > 0.5 and q_ok)
    reason = "" if ok else (
        f"solver answer failed the numpy re-check (local max eig {local:.3g}, coupling max "
        f"eig {coupling:.3g}, min eig Q {qmin:.3g}, min eig P {pmin:.3g})")
    return DissipativityCertificate(ok, Pv if ok else [], Qv if ok else [],
                                    Sv if ok else [], Rv if ok else [], local, coupling,
                                    qmin, info.status, info.solver,
                                    time.perf_counter() - t0, reason, notes)


def _quick_subsets(network: Network) -> list[Subset]:
    """The cheap decisive candidates: every singleton, every two-way coupled pair, and
    the strongly connected components of the full network (smallest first)."""
    import networkx as nx

    g = network.graph
    cands: set[Subset] = {(k,) for k in range(network.N)}
    for j, i in g.edges():
        if i != j and g.has_edge(i, j):
            cands.add(tuple(sorted((i, j))))
    for comp in nx.strongly_connected_components(g):
        cands.add(tuple(sorted(int(x) for x in comp)))
    return sorted(cands, key=lambda c: (len(c), c))


def _work(network: Network, subsets: Iterable[Subset]) -> float:
    """Work units (states^3 summed) of evaluating the given subsets."""
    sizes = np.diff(network.offsets["n"])
    return float(sum(float(sizes[list(c)].sum()) ** 3 for c in subsets))


def _count_capped(network: Network, cap: int, deadline: float) -> tuple[int, float, bool]:
    """Strongly connected subsets counted up to ``cap`` (and until ``deadline``): the
    count, their work units, and whether the enumeration finished."""
    sizes = np.diff(network.offsets["n"]).astype(float)
    count, work = 0, 0.0
    for c in _subsets.strongly_connected_subsets(network.graph):
        count += 1
        work += float(sizes[list(c)].sum()) ** 3
        if count > cap or (count % 4096 == 0 and time.perf_counter() > deadline):
            return count, work, False
    return count, work, True


#: ``auto`` enumerates at most this many strongly connected subsets unless
#: ``max_subsets`` says otherwise.
AUTO_MAX_SUBSETS = 2_000_000
#: Seconds per subset of fixed overhead in the exact check's cost model.
SECONDS_PER_SUBSET = 2e-5
#: Lower bound on the seconds per work unit (states^3) in the cost model.
SECONDS_PER_UNIT_FLOOR = 2e-9
#: ``auto`` runs the exact check before any certificate when it is predicted to take
#: less than this many seconds (it gives the worst sub-network, not only a bound).
AUTO_EXACT_FIRST_S = 5.0


def check_assumption1(
    network: Network,
    *,
    method: Method = "auto",
    margin: float = DEFAULT_MARGIN,
    rtol: float | None = WELL_POSED_RTOL,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    checkpoint: Any = None,
    first_failure: bool = False,
    solver: str | None = None,
    progress: Callable[[int], None] | None = None,
    budget: float | None = 60.0,
    max_subsets: int | None = None,
    on_total: Callable[[int], None] | None = None,
) -> Assumption1Report:
    """Decide Assumption 1 with the requested method; never runs past ``budget``.

    Parameters
    ----------
    network : Network
    method : {"auto", "exact", "brute", "certificate"}
        ``exact``: strongly connected sub-networks only (decides). ``brute``: all
        ``2^N - 1`` subsets. ``certificate``: the block-diagonal Lyapunov LMI (when
        ``Z = 0``), then the dissipativity certificate, then ``exact`` within the budget
        when neither decides (the report's ``decided_by`` and ``notes`` say which route
        decided). ``auto``: cheap decisive tests first (every singleton, every two-way
        coupled pair, the strongly connected components of the full network: an
        unstable or ill-posed one fails at once), then the exact check when its
        predicted cost is small, then the certificates, then the exact check when its
        predicted cost (subsets x measured cost per subset) fits the budget and
        ``max_subsets``; otherwise "undecided" with the partial result.
    margin, rtol, jobs, backend, scheduler, checkpoint, first_failure, progress
        As for :func:`check_exact`.
    solver : str, optional
        Solver for the certificate.
    budget : float or None
        Seconds for the whole check (default 60; None: no limit).
    max_subsets : int, optional
        ``auto`` enumerates at most this many sub-networks (default
        :data:`AUTO_MAX_SUBSETS`).
    on_total : callable, optional
        Called once with the number of sub-networks the enumeration will evaluate,
        when it is known (for a progress bar with a total and an ETA).

    Returns
    -------
    Assumption1Report

    Examples
    --------
    >>> from retro_lmi.system import Subsystem
    >>> s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    >>> net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    >>> check_assumption1(net, method="certificate").method
    'certificate'
    >>> check_assumption1(net).verdict
    'holds'
    """
    if method not in ("auto", "exact", "brute", "certificate"):
        raise InvalidOptionError(f"method == {method!r}, must be auto, exact, brute or "
                                 "certificate")
    _check_options(margin, jobs)
    _check_budget(budget)
    if max_subsets is not None and not (isinstance(max_subsets, int) and max_subsets >= 1):
        raise InvalidOptionError(f"max_subsets == {max_subsets!r}, must be an integer >= 1")
    if checkpoint is not None and method == "certificate":
        raise InvalidOptionError("a checkpoint does not apply to method='certificate' "
                                 "(nothing is enumerated)")
    t0 = time.perf_counter()
    deadline = math.inf if budget is None else t0 + budget
    kw: dict[str, Any] = dict(margin=margin, rtol=rtol, jobs=jobs, backend=backend,
                              scheduler=scheduler, checkpoint=checkpoint,
                              first_failure=first_failure, progress=progress)

    def left() -> float | None:
        return None if budget is None else max(deadline - time.perf_counter(), 1e-3)

    if method == "exact":
        if on_total is not None and network.N <= 20:
            on_total(_subsets.count_strongly_connected_subsets(network.graph))
        return check_exact(network, budget=budget, **kw)
    if method == "brute":
        if on_total is not None and network.N <= 62:
            on_total(_subsets.total_subsets(network.N))
        return check_brute_force(network, budget=budget, **kw)
    notes: list[str] = []
    unit = SECONDS_PER_UNIT_FLOOR
    if method == "auto":
        quick = _quick_subsets(network)
        tq = time.perf_counter()
        qs = _summarise_subsets(network, quick, margin, rtol)
        elapsed = time.perf_counter() - tq
        unit = max(unit, (elapsed - SECONDS_PER_SUBSET * len(quick))
                   / max(_work(network, quick), 1.0))
        if qs.n_unstable or qs.n_ill_posed:
            rep = _report_from(network, qs, "auto", time.perf_counter() - t0)
            singles_done = True  # every singleton and pair was among the quick tests
            small = rep.smallest_unstable is not None and len(rep.smallest_unstable) <= 2
            rep.decided_by = ("witness: an unstable or ill-posed sub-network found by the "
                              "quick tests (singletons, two-way pairs, the full network's "
                              "strongly connected components)")
            rep.notes.append(
                "counts cover only the quick tests; " + (
                    "smallest_unstable is a smallest one (every singleton and pair was "
                    "checked)" if small and singles_done else
                    "smallest_unstable is the smallest found, not proved smallest (run "
                    "--method exact for that)"))
            return rep
        cap = max_subsets if max_subsets is not None else AUTO_MAX_SUBSETS
        count_deadline = min(deadline, time.perf_counter() + max(0.1 * (left() or 60), 1.0))
        count, work, finished = _count_capped(network, cap, count_deadline)
        predicted = SECONDS_PER_SUBSET * count + unit * work
        if finished and predicted <= min(AUTO_EXACT_FIRST_S, left() or math.inf):
            if on_total is not None:
                on_total(count)
            rep = check_exact(network, budget=left(), **kw)
            rep.method = "exact"
            rep.seconds = time.perf_counter() - t0
            return rep
        size_text = (f"{count:,} strongly connected sub-networks (predicted "
                     f"{predicted:.3g} s)" if finished else
                     f"more than {count - 1:,} strongly connected sub-networks (counting "
                     "stopped)")
    reasons = []
    if not network.has_algebraic_loops:
        cert = lyapunov_certificate(network, solver=solver)
        notes.extend(cert.notes)
        if cert.holds:
            return Assumption1Report(
                holds=True, well_posed=True, worst_abscissa=cert.decay_bound,
                worst_subset=[], smallest_unstable=None, ill_posed_subsets=[],
                n_ill_posed=0, n_unstable=0, subsets_checked=0,
                subsets_total=_subsets.total_subsets(network.N), method="certificate",
                seconds=time.perf_counter() - t0, worst_is_bound=True,
                notes=notes + [f"decided by a block-diagonal Lyapunov certificate "
                               f"({cert.solver}, {cert.status}); worst_abscissa is the "
                               "certified upper bound max eig(A^T P + P A) / (2 max eig P)"],
                decided_by="block-diagonal Lyapunov certificate",
            )
        reasons.append(f"Lyapunov: {cert.reason}")
    dcert = dissipativity_certificate(network, solver=solver)
    notes.extend(dcert.notes)
    if dcert.holds:
        return Assumption1Report(
            holds=True, well_posed=True, worst_abscissa=0.0, worst_subset=[],
            smallest_unstable=None, ill_posed_subsets=[], n_ill_posed=0, n_unstable=0,
            subsets_checked=0, subsets_total=_subsets.total_subsets(network.N),
            method="certificate", seconds=time.perf_counter() - t0, worst_is_bound=True,
            notes=notes + [f"decided by a dissipativity certificate ({dcert.solver}, "
                           f"{dcert.status}); it proves stability and well-posedness of "
                           "every sub-network but gives no decay rate (worst_abscissa 0 "
                           "is only the stability bound)"],
            decided_by="dissipativity certificate")
    reasons.append(f"dissipativity: {dcert.reason}")
    why = f"certificates did not decide ({'; '.join(reasons)})"
    if method == "auto":
        fits = finished and predicted <= (left() or math.inf)
        if not fits:
            rep = _report_from(network, qs, "auto", time.perf_counter() - t0, notes,
                               complete=False,
                               incomplete_reason=(
                                   f"{why}, and the exact check needs {size_text}, more "
                                   f"than the budget of {budget} s or --max-subsets {cap:,} "
                                   "allows"),
                               incomplete_advice=(
                                   "give a larger --budget (and --max-subsets), with "
                                   "--checkpoint FILE to make the run resumable; or "
                                   "--method exact to enumerate regardless"))
            rep.notes.append("counts cover only the quick tests (singletons, two-way pairs, "
                             "the full network's strongly connected components): none "
                             "was unstable or ill-posed")
            return rep
        if on_total is not None:
            on_total(count)
    report = check_exact(network, budget=left(), **kw)
    report.notes[:0] = notes + [f"{why}; the exact check decided" if report.verdict != "undecided"
                                else why]
    report.seconds = time.perf_counter() - t0
    return report
