"""What a report holds: :class:`Report`, its design rows (:class:`DesignRow`, with the
one status sentence :func:`design_status`) and residual rows (:class:`ResidualRow`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..resilience import Assumption1Report
from ..timedomain.simulate import DesignName
from .options import STATUS_KINDS, ReportOptions
from .text import count_text, finite_or_none

__all__ = ["DesignRow", "Report", "ResidualRow", "SectionStatus", "design_status"]

FloatArray = NDArray[np.float64]

#: What an ill-posed sub-network is, where a count of them is shown.
ILL_POSED_MEANING = "I - Z M singular: no error dynamics"


@dataclass(frozen=True)
class SectionStatus:
    """The one status of a report section, with its reason.

    Attributes
    ----------
    kind : str
        The Assumption 1 section: the verdict (``holds``, ``fails``, ``undecided``);
        every other section one of :data:`SECTION_STATUS_KINDS` (``complete``: all of it
        was computed; ``partial``: some was left out, the reason says what, why and how
        to get it; ``skipped``: none of it could be computed).
    reason : str

    Examples
    --------
    >>> SectionStatus("partial", "3 of 6 subsystems attacked").text
    'partial: 3 of 6 subsystems attacked'
    """

    kind: str
    reason: str

    @property
    def text(self) -> str:
        """``<kind>: <reason>``."""
        return f"{self.kind}: {self.reason}" if self.reason else self.kind

    def to_dict(self) -> dict[str, str]:
        """JSON-ready dict."""
        return {"kind": self.kind, "reason": self.reason}


@dataclass
class DesignRow:
    """One design in the comparison table.

    Attributes
    ----------
    name : str
        ``zero``, ``conventional``, ``naive`` or ``retrofit``.
    label : str
        How it was obtained (e.g. ``"structured LMI"``, ``"given gains, eq. 6"``).
    status : str
        One of :data:`STATUS_KINDS`: ``stable``, ``unstable``, ``undecided`` (from the
        verification), ``failed`` (the synthesis raised one of
        :data:`DESIGN_FAILURES`), ``skipped`` (not run: the reason is in ``message``).
        :attr:`status_text` is the sentence every output shows.
    message : str
        The reason (``failed``, ``skipped``), else empty.
    worst_abscissa, full_abscissa : float or None
        Spectral abscissa of the error dynamics: worst over all sub-networks, and of
        the full network.
    worst_subset : list of str
    n_unstable, n_undecided, n_ill_posed, subsets_checked : int or None
        Unstable, undecided and ill-posed sub-networks among those checked.
    n_lmis, n_riccati : int or None
    seconds : float or None
        Synthesis time (None for given gains).
    source : str
        Given gains: where they came from (``gains file g.json, SHA-256 ...`` or ``given
        by the caller as a mapping (no file)``); empty for designed gains.
    predicted_seconds : float or None
        Predicted synthesis time (naive design).
    local_abscissa : float or None
        Retrofit: slowest ``A_i + H_i C_i``.
    notes : list of str
    gains : dict or None
        ``{id: H_i}`` (not rendered).
    """

    name: DesignName
    label: str
    status: str = "skipped"
    message: str = "not evaluated"
    worst_abscissa: float | None = None
    worst_subset: list[str] = field(default_factory=list)
    full_abscissa: float | None = None
    n_unstable: int | None = None
    n_undecided: int | None = None
    n_ill_posed: int | None = None
    subsets_checked: int | None = None
    n_lmis: int | None = None
    n_riccati: int | None = None
    seconds: float | None = None
    predicted_seconds: float | None = None
    local_abscissa: float | None = None
    notes: list[str] = field(default_factory=list)
    gains: dict[str, FloatArray] | None = field(default=None, repr=False)
    source: str = ""

    @property
    def synthesis_text(self) -> str:
        """The synthesis-time cell: the time, where given gains came from, or why
        there is no time."""
        if self.seconds is not None:
            return f"{float(self.seconds):.3g} s"
        if self.source:
            return "none: " + self.source
        return "not run (see the status)"

    @property
    def status_text(self) -> str:
        """The status sentence (:func:`design_status`)."""
        return design_status(self)

    @property
    def n_evaluated(self) -> int | None:
        """Well-posed sub-networks whose error dynamics were evaluated."""
        if self.subsets_checked is None:
            return None
        return self.subsets_checked - (self.n_ill_posed or 0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (without the gains)."""
        return {"design": self.name, "label": self.label, "status": self.status,
                "status_text": self.status_text, "message": self.message,
                "worst_abscissa": finite_or_none(self.worst_abscissa),
                "worst_subset": list(self.worst_subset),
                "full_abscissa": finite_or_none(self.full_abscissa), "n_unstable": self.n_unstable,
                "n_undecided": self.n_undecided, "n_ill_posed": self.n_ill_posed,
                "subsets_checked": self.subsets_checked,
                "subsets_evaluated": self.n_evaluated, "n_lmis": self.n_lmis,
                "n_riccati": self.n_riccati, "seconds": self.seconds,
                "predicted_seconds": self.predicted_seconds,
                "local_abscissa": finite_or_none(self.local_abscissa), "notes": list(self.notes),
                "source": self.source}


def design_status(row: DesignRow) -> str:
    """The one sentence stating a design's status.

    The table, the summary line and the JSON (``status_text``) all show this sentence;
    the templates only render it.

    Parameters
    ----------
    row : DesignRow

    Returns
    -------
    str
        ``stable on all N checked sub-networks``, ``unstable on k of N sub-networks``,
        ``undecided on k sub-networks``, ``failed: <reason>`` or
        ``skipped: <reason>``; ill-posed sub-networks (``n_ill_posed``) are named after
        the first three (``; 2 ill-posed sub-networks (I - Z M singular: no error
        dynamics)``).

    Raises
    ------
    ValueError
        ``row.status`` is not one of :data:`STATUS_KINDS`, or a verified status lacks
        its counts (a bug of the caller).

    Examples
    --------
    >>> design_status(DesignRow("zero", "H = 0", status="unstable", message="",
    ...                         n_unstable=1, n_undecided=0, n_ill_posed=0,
    ...                         subsets_checked=7))
    'unstable on 1 of 7 sub-networks'
    >>> design_status(DesignRow("naive", "", status="skipped", message="too big"))
    'skipped: too big'
    """
    kind = row.status
    if kind in ("failed", "skipped"):
        return f"{kind}: {row.message}" if row.message else kind
    if kind not in STATUS_KINDS:
        raise ValueError(f"design {row.name!r}: status {kind!r} is not one of "
                         f"{', '.join(STATUS_KINDS)}")
    evaluated = row.n_evaluated
    if evaluated is None or row.n_unstable is None:
        raise ValueError(f"design {row.name!r}: status {kind!r} without verification counts")
    if kind == "stable":
        text = ("stable on the 1 checked sub-network" if evaluated == 1 else
                f"stable on all {evaluated:,} checked sub-networks")
    elif kind == "unstable":
        text = f"unstable on {row.n_unstable:,} of {count_text(evaluated, 'sub-network')}"
    else:
        text = f"undecided on {count_text(row.n_undecided or 0, 'sub-network')}"
    if row.n_ill_posed:
        text += (f"; {count_text(row.n_ill_posed, 'ill-posed sub-network')} "
                 f"({ILL_POSED_MEANING})")
    return text


@dataclass
class ResidualRow:
    """Detection of a unit step attack on one subsystem, per design.

    Attributes
    ----------
    subsystem : str
    attack : str
        The attack in command-line form (``s1:r[0]:step:1@1``).
    delay : dict
        ``{design: detection delay (s) or None (no alarm)}``.
    gamma : dict
        ``{design: ||gamma_i||}``, the DC gain from the attack to the residual.
    errors : dict
        ``{design: message}`` where the simulation could not be normalised.
    """

    subsystem: str
    attack: str
    delay: dict[str, float | None] = field(default_factory=dict)
    gamma: dict[str, float | None] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"subsystem": self.subsystem, "attack": self.attack, "delay": self.delay,
                "gamma": self.gamma, "errors": self.errors}


@dataclass
class Report:
    """Everything a report shows, computed (see :func:`build_report`).

    Attributes
    ----------
    title : str
    network : dict
        ``name``, ``N``, ``states``, ``edges``, ``symmetric``, ``algebraic_loops``, ...
    assumption1 : Assumption1Report
    designs : list of DesignRow
        In the order zero, conventional, naive, retrofit.
    verification : dict
        How the designs were verified (``method``, ``subsets_total``, ``notes``).
    spectra : dict
        ``subsets_plotted``, ``subsets_family``, ``capped``, ``notes``.
    residuals : dict
        ``rows`` (list of :class:`ResidualRow`), ``designs``, ``t_end``, ``notes``.
    provenance : dict
        ``command``, ``date``, ``retro_lmi``, ``python``, ``platform``, ``versions``
        (``{name: version or "not installed"}``, starting with ``retro_lmi`` and
        ``python``).
    options : ReportOptions
    figures : dict
        ``{name: PNG bytes}`` (``network``, ``spectra``, ``residuals``, ``roc``).
    seconds : float
    roc : dict or None
        The ROC section (:func:`~retro_lmi.reporting.roc.roc_section`; None: no ROC
        curves were given).
    inputs : dict
        The input files with their SHA-256 and the system's canonical SHA-256
        (:func:`~retro_lmi.reporting.inputs.inputs_section`).
    gains : dict
        Each design's gains H_i (:func:`~retro_lmi.reporting.gains.gains_section`).
    certificate : dict or None
        The Assumption 1 certificate written and audited
        (:func:`~retro_lmi.reporting.assumption1.assumption1_section`), None when
        :attr:`ReportOptions.certificate` was not set.
    statuses : dict
        ``{section id: SectionStatus}``, one per section.
    """

    title: str
    network: dict[str, Any]
    assumption1: Assumption1Report
    designs: list[DesignRow]
    verification: dict[str, Any]
    spectra: dict[str, Any]
    residuals: dict[str, Any]
    provenance: dict[str, Any]
    options: ReportOptions = field(default_factory=ReportOptions)
    figures: dict[str, bytes] = field(default_factory=dict, repr=False)
    seconds: float = 0.0
    roc: dict[str, Any] | None = None
    inputs: dict[str, Any] = field(default_factory=dict)
    gains: dict[str, Any] = field(default_factory=dict)
    certificate: dict[str, Any] | None = None
    statuses: dict[str, SectionStatus] = field(default_factory=dict)

    def design(self, name: str) -> DesignRow:
        """The row of one design."""
        for row in self.designs:
            if row.name == name:
                return row
        raise KeyError(name)

    @property
    def assumption1_verdict(self) -> str:
        """``holds``, ``fails`` or ``undecided``."""
        return str(self.assumption1.verdict)

    def summary(self) -> str:
        """One line: Assumption 1's verdict and each design's status sentence.

        Examples
        --------
        >>> from retro_lmi.io import load_example
        >>> from retro_lmi.reporting import build_report
        >>> build_report(load_example("fragile3")).summary().split(";")[0]
        'Assumption 1 fails'
        """
        return f"Assumption 1 {self.assumption1_verdict}; " + "; ".join(
            f"{d.name}: {d.status_text}" for d in self.designs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of every section (figures omitted)."""
        res = dict(self.residuals)
        res["rows"] = [r.to_dict() for r in self.residuals["rows"]]
        return {"title": self.title, "summary": self.summary(), "network": self.network,
                "assumption1": self.assumption1.to_dict(),
                "designs": [d.to_dict() for d in self.designs],
                "verification": self.verification, "spectra": self.spectra,
                "residuals": res, "provenance": self.provenance,
                "options": {"naive_budget_s": self.options.naive_budget_s,
                            "budget_s": self.options.budget_s,
                            "figure_budget_s": self.options.figure_budget_s,
                            "margin": self.options.margin,
                            "certificate": (None if self.options.certificate is None else
                                            os.fspath(self.options.certificate))},
                "inputs": self.inputs, "gains": self.gains, "certificate": self.certificate,
                "statuses": {k: v.to_dict() for k, v in self.statuses.items()},
                "seconds": self.seconds, **({"roc": self.roc} if self.roc else {})}
