"""One status per report section (:func:`section_statuses`): the Assumption 1 section
has the check's verdict, every other section ``complete``, ``partial`` or ``skipped``,
each with the one sentence saying why (and, when something was left out, how to get
it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..resilience import Assumption1Report
from ..subsets import count_for_text
from .results import DesignRow, SectionStatus
from .text import count_text, fmt_subset

__all__ = ["section_statuses"]

#: Verified statuses of a design row (the others are failed or skipped).
_VERIFIED = ("stable", "unstable", "undecided")


def _inputs_status(inputs: dict[str, Any]) -> SectionStatus:
    names = ", ".join(f"{f['role']} {f['name']}" for f in inputs["files"])
    missing = list(inputs["no_file"].values())
    if not missing:
        return SectionStatus("complete", f"every input is a file with its SHA-256 ({names}), "
                                         "and the system has its canonical SHA-256")
    done = f"hashed: {names}; " if names else ""
    return SectionStatus("partial", done + "; ".join(missing))


def _assumption1_status(a1: Assumption1Report, certificate: dict[str, Any] | None
                        ) -> SectionStatus:
    verdict = str(a1.verdict)
    if a1.reason:
        why = a1.reason + (f" What to try: {a1.advice}" if a1.advice else "")
    elif verdict == "fails":
        if a1.smallest_unstable:
            why = f"the sub-network {fmt_subset(a1.smallest_unstable)} is unstable"
        else:
            n = a1.n_ill_posed
            why = f"{count_text(n, 'sub-network')} {'is' if n == 1 else 'are'} ill-posed " \
                  "(I - Z M singular)"
        by = a1.decided_by_text
        why += f", found by {by}" if by else ""
    else:
        by = a1.decided_by_text or f"the {a1.method} check"
        why = (f"decided by {by}: {count_for_text(a1.subsets_checked)} of "
               f"{count_for_text(a1.subsets_total)} sub-networks evaluated")
    if certificate is not None and not certificate["written"]:
        why += f"; certificate {certificate['name']} not written: {certificate['error']}"
    elif certificate is not None:
        why += (f"; certificate {certificate['name']} audited: {certificate['audit_status']}"
                f" ({certificate['audit_reason'] or certificate['audit_meaning']})")
    return SectionStatus(verdict, why)


def _designs_status(rows: Sequence[DesignRow]) -> SectionStatus:
    verified = [r.name for r in rows if r.status in _VERIFIED]
    rest = [f"{r.name} {r.status}" for r in rows if r.status not in _VERIFIED]
    if not rest:
        return SectionStatus("complete", f"all {len(rows)} designs synthesised (or given) "
                                         "and verified over the sub-networks")
    kind = "partial" if verified else "skipped"
    where = "the reason is in its status row" if len(rest) == 1 else \
        "the reasons are in their status rows"
    return SectionStatus(kind, f"{len(verified)} of {len(rows)} designs verified; "
                               f"{', '.join(rest)} ({where})")


def _gains_status(gains: dict[str, Any]) -> SectionStatus:
    parts = [f"{name} has no gains ({why})" for name, why in gains["without"].items()]
    parts += [f"{' and '.join(t['designs'])}: not listed: {t['omitted']}"
              for t in gains["tables"] if t["omitted"]]
    if not gains["tables"] and not gains["zero_only"]:
        return SectionStatus("skipped", "no design has gains: " + "; ".join(parts))
    if parts:
        return SectionStatus("partial", "; ".join(parts))
    return SectionStatus("complete", "every gain H_i of every design with gains is listed")


def _spectra_status(spectra: dict[str, Any], rows: Sequence[DesignRow],
                    has_figure: bool) -> SectionStatus:
    limits = [n for n in spectra["notes"] if n.startswith(("capped", "time bound"))]
    missing = [f"{r.name} has no gains" for r in rows if r.gains is None]
    if not has_figure:
        why = "; ".join(limits + missing) or "no sub-network fits the time bound"
        return SectionStatus("skipped", "no eigenvalue map: " + why)
    if limits or missing:
        return SectionStatus("partial", "; ".join(limits + missing))
    return SectionStatus("complete", f"every design with gains over all "
                                     f"{spectra['subsets_plotted']:,} strongly connected "
                                     "sub-networks")


def _residuals_status(res: dict[str, Any]) -> SectionStatus:
    limits = list(res["limits"])
    if not res["rows"]:
        return SectionStatus("skipped", "no attack simulated: " + (
            "; ".join(limits) or "no design has gains"))
    left = res["left_out"]
    parts = limits + [f"{d} not drawn for the attacks on {', '.join(where)} (the reasons "
                      "are below the figure)" for d, where in left.items()]
    no_panel = [r.subsystem for r in res["rows"] if r.subsystem not in res["panels"]]
    if no_panel:
        parts.append(f"no figure panel for the attacks on {', '.join(no_panel)}: no design's "
                     "residual could be normalised (the reasons are in the delay table)")
    if parts:
        return SectionStatus("partial", "; ".join(parts))
    idle = len(res["notes"])  # subsystems with nothing to attack (named below)
    return SectionStatus("complete", f"{count_text(len(res['rows']), 'attack')} simulated, "
                                     "every design of the delay table drawn in every panel"
                         + (f"; {count_text(idle, 'subsystem')} without an input to attack "
                            "(named below)" if idle else ""))


def section_statuses(*, inputs: dict[str, Any], assumption1: Assumption1Report,
                     certificate: dict[str, Any] | None, rows: Sequence[DesignRow],
                     gains: dict[str, Any], spectra: dict[str, Any],
                     residuals: dict[str, Any], figures: dict[str, bytes],
                     network: dict[str, Any], roc: dict[str, Any] | None
                     ) -> dict[str, SectionStatus]:
    """The status of each section of a report, in section order.

    Parameters
    ----------
    inputs, gains, spectra, residuals, network, roc : dict
        The sections as computed by :func:`~retro_lmi.reporting.build_report`.
    assumption1 : Assumption1Report
    certificate : dict or None
    rows : sequence of DesignRow
    figures : dict
        The figures drawn (a section without its figure is ``skipped`` or ``partial``).

    Returns
    -------
    dict
        ``{section id: SectionStatus}``.
    """
    ids_note = (f"; the ids after the first {len(network['ids'])} are in the system file"
                if network["ids_more"] else "")
    out = {
        "inputs": _inputs_status(inputs),
        "network": SectionStatus("complete", f"sizes and coupling graph of all "
                                             f"{count_text(network['N'], 'subsystem')}"
                                 + ids_note),
        "assumption1": _assumption1_status(assumption1, certificate),
        "designs": _designs_status(rows),
        "gains": _gains_status(gains),
        "spectra": _spectra_status(spectra, rows, "spectra" in figures),
        "residuals": _residuals_status(residuals),
    }
    if roc is not None:
        out["roc"] = SectionStatus("complete", f"{len(roc['rows'])} rows from the given "
                                               "comparison")
    out["provenance"] = SectionStatus("complete", "command, date, platform and the versions "
                                                  "of retro_lmi, python and its dependencies")
    return out
