"""The outcome of an Assumption 1 check: :class:`Assumption1Report` and its verdict.

:func:`_report_from` turns a merged summary into a report: fails on any ill-posed or
unstable sub-network found, undecided when one could not be decided or the run was
incomplete, holds otherwise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .. import subsets as _subsets
from ..numerics import FAILS, HOLDS, UNDECIDED_TEXT
from ..results import ResultMixin, finite_or_none
from ..system import Network
from .summary import Subset, SubsetSummary

__all__ = ["Assumption1Report"]


@dataclass(repr=False)
class Assumption1Report(ResultMixin):
    """Outcome of an Assumption 1 check.

    A result object (:class:`~retro_lmi.results.ResultMixin`): a readable ``repr``,
    ``_repr_html_`` for notebooks, :meth:`to_dict` and ``to_frame()`` (one row).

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
    decided_by : str or list of dict
        What decided: "exhaustive check", "brute force", "block-diagonal Lyapunov
        certificate", "dissipativity certificate", "witness" (an unstable or ill-posed
        sub-network found by the quick tests), or "" when undecided. For the search
        route (``method == "search"``) a list of records, one per decided part:
        ``{"subsystems", "by", "clusters", "margin", "sets"}``.
    certified_margin : float or None
        Every sub-network has spectral abscissa ``<= -certified_margin`` (when the
        answer holds and a bound is known: the certificate's decay bound, or the
        upper enclosure of the worst abscissa of an exact or brute-force check).
    lmis_solved : int or None
        Search route: the LMIs solved (part certificates, local hardness tests,
        bisection steps of the certified margin).
    components : int or None
        Strongly connected components of the coupling graph (search route).
    witness : dict or None
        Search route: ``{"subsystems", "abscissa", "minimal", "smallest_proved"}`` of
        an unstable or ill-posed sub-network (``minimal``: none of its proper
        sub-networks is; ``smallest_proved``: none with fewer members is).
    open_parts : list of dict
        Search route, undecided: ``{"subsystems", "clusters", "reason"}`` per part left
        open.
    best_candidate : dict or None
        Search route, undecided: ``{"subsystems", "abscissa"}`` of the set with the
        largest abscissa seen.
    evidence : list of dict or None
        The evidence of the deciding route for a certificate file (positions and
        arrays; not part of :meth:`to_dict`).
    certificate : str or None
        The certificate file written for this verdict (``certificate=`` of
        :func:`retro_lmi.check`, ``retro-lmi check --certificate``).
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
    decided_by: str | list[dict[str, Any]] = ""
    certified_margin: float | None = None
    lmis_solved: int | None = None
    components: int | None = None
    witness: dict[str, Any] | None = None
    open_parts: list[dict[str, Any]] = field(default_factory=list)
    best_candidate: dict[str, Any] | None = None
    #: The evidence that decided, for a certificate file
    #: (:func:`retro_lmi.evidence.build_certificate`): records in positions, with the
    #: Lyapunov or dissipativity blocks of a certificate route; not part of ``to_dict``.
    evidence: list[dict[str, Any]] | None = field(default=None, compare=False)
    certificate: str | None = None
    #: ``"continuous"`` or ``"discrete"``; in discrete time ``worst_abscissa`` and the
    #: margins are of ``rho - 1`` (stable: spectral radius ``< 1 - margin``).
    time_base: str = "continuous"
    #: The sampling period of a discrete-time network (s); None in continuous time.
    dt: float | None = None

    @property
    def decided_by_text(self) -> str:
        """``decided_by`` as one line (the records of the search route joined)."""
        if isinstance(self.decided_by, str):
            return self.decided_by
        return "; ".join(f"{r['by']} on {len(r['subsystems'])} subsystem(s)"
                         for r in self.decided_by)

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
            "time_base": self.time_base,
            "dt": self.dt,
            "reason": self.reason,
            "advice": self.advice,
            "n_undecided": self.n_undecided,
            "undecided_subset": self.undecided_subset,
            "decided_by": self.decided_by if isinstance(self.decided_by, str)
            else [dict(r) for r in self.decided_by],
            "well_posed": self.well_posed,
            "worst_abscissa": finite_or_none(self.worst_abscissa),
            "worst_subset": list(self.worst_subset),
            "smallest_unstable": self.smallest_unstable,
            "ill_posed_subsets": [list(s) for s in self.ill_posed_subsets],
            "n_ill_posed": self.n_ill_posed,
            "n_unstable": self.n_unstable,
            "subsets_checked": _subsets.count_for_json(self.subsets_checked),
            "subsets_total": _subsets.count_for_json(self.subsets_total),
            "method": self.method,
            "seconds": self.seconds,
            "worst_is_bound": self.worst_is_bound,
            "notes": list(self.notes),
            "certified_margin": None if self.certified_margin is None
            else finite_or_none(self.certified_margin),
            "lmis_solved": self.lmis_solved,
            "components": self.components,
            "witness": None if self.witness is None else dict(self.witness),
            "open_parts": [dict(p) for p in self.open_parts],
            "best_candidate": None if self.best_candidate is None
            else dict(self.best_candidate),
            "certificate": self.certificate,
        }


    def _summary(self) -> list[tuple[str, Any]]:
        return [("verdict", self.verdict), ("method", self.method),
                ("decided_by", self.decided_by_text),
                ("worst_abscissa", self.worst_abscissa), ("worst_subset", self.worst_subset),
                ("smallest_unstable", self.smallest_unstable),
                ("n_unstable", self.n_unstable), ("n_ill_posed", self.n_ill_posed),
                ("n_undecided", self.n_undecided),
                ("subsets_checked", self.subsets_checked),
                ("subsets_total", self.subsets_total), ("seconds", self.seconds)] + (
                    [("reason", self.reason)] if self.reason else [])

    def _rows(self) -> list[dict[str, Any]]:
        """One row: the verdict and the counts (the abscissa as a float, not None)."""
        return [{
            "verdict": self.verdict,
            "holds": self.holds,
            "well_posed": self.well_posed,
            "worst_abscissa": float(self.worst_abscissa),
            "worst_is_bound": self.worst_is_bound,
            "worst_subset": tuple(self.worst_subset),
            "smallest_unstable": None if self.smallest_unstable is None
            else tuple(self.smallest_unstable),
            "n_unstable": self.n_unstable,
            "n_ill_posed": self.n_ill_posed,
            "n_undecided": self.n_undecided,
            "subsets_checked": self.subsets_checked,
            "subsets_total": self.subsets_total,
            "method": self.method,
            "decided_by": self.decided_by_text,
            "seconds": self.seconds,
        }]


def _report_from(network: Network, s: SubsetSummary, method: str, seconds: float,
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
                  "high-precision eigenvalues); ask for a decay margin (margin=) to "
                  "test a stricter property; rescale the model")
        if s.exact_skipped is not None:
            from ..exact import skip_reason

            reason += "; " + skip_reason(*s.exact_skipped)
            advice = ("the exact step (rational arithmetic on the stored floats) would "
                      "decide it but is over its budget (EXACT_BLOCK_SECONDS, "
                      "EXACT_MAX_STATES in retro_lmi.numerics): " + advice)
    elif not complete or s.checked == 0:
        verdict = UNDECIDED_TEXT
        reason = incomplete_reason or "no sub-network was checked"
        advice = incomplete_advice
    else:
        verdict = HOLDS
    decided_by = {"exact": "exhaustive check of the strongly connected sub-networks",
                  "brute": "brute force over all sub-networks"}.get(method, method)
    certified = (_upper_enclosure(network, worst) if verdict == HOLDS and worst is not None
                 and method in ("exact", "brute") else None)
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
        certified_margin=None if certified is None else -certified,
    )


def _upper_enclosure(network: Network, subset: Subset) -> float | None:
    """Upper enclosure of the spectral abscissa of ``Sigma_I`` (the largest over the
    strongly connected components of ``G[I]``; None when not well-posed)."""
    import networkx as nx

    from ..kernels import closed_loop_batches

    comps = [tuple(sorted(int(x) for x in c)) for c in
             nx.strongly_connected_components(network.graph.subgraph(subset))]
    up = -math.inf
    for batch in closed_loop_batches(network, comps):
        if not bool(batch.well_posed.all()):
            return None
        up = max(up, float(batch.bounds().upper.max()))
    return up if math.isfinite(up) else None


def resume_advice(checkpoint: Any) -> str:
    """What to do when a run's budget ran out: resume from ``checkpoint`` with a larger
    budget, or (without one) rerun with a larger budget and a checkpoint file.

    Parameters
    ----------
    checkpoint : path or None

    Returns
    -------
    str
        In the library's words (``budget=``, ``checkpoint=``); the CLI says its flags.
    """
    if checkpoint is not None:
        return (f"rerun with checkpoint={str(checkpoint)!r} and a larger budget= to "
                "resume")
    return "rerun with a larger budget=, and checkpoint= FILE to make it resumable"


def with_time_base(report: Assumption1Report, network: Any) -> Assumption1Report:
    """``report`` with the time base of ``network`` recorded (``time_base``, ``dt``).

    Parameters
    ----------
    report : Assumption1Report
    network : Network

    Returns
    -------
    Assumption1Report
        The same object.
    """
    report.time_base = network.time_base
    report.dt = network.dt
    if network.dt is not None and not any("discrete time" in n for n in report.notes):
        report.notes.append(f"discrete time (dt = {network.dt:g} s): stable means spectral "
                            "radius < 1 - margin; worst_abscissa is rho - 1")
    return report


def records_time_base(check: Callable[..., Assumption1Report]
                      ) -> Callable[..., Assumption1Report]:
    """Decorate a check of Assumption 1 so that its report records the network's time
    base (:func:`with_time_base`); the network is read once, before the check.

    Parameters
    ----------
    check : callable
        ``check(network, **options) -> Assumption1Report``.

    Returns
    -------
    callable
        The same signature and docstring.
    """
    @functools.wraps(check)
    def checked(network: Any, *args: Any, **kwargs: Any) -> Assumption1Report:
        from ..io import as_network

        net = as_network(network)
        return with_time_base(check(net, *args, **kwargs), net)

    return checked
