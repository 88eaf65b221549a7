"""The report of the search route: :func:`search_report` turns the decided parts, the
open parts, the witness and the merged summary into an :class:`Assumption1Report`."""

from __future__ import annotations

import math
from typing import Any

from ..numerics import HOLDS, UNDECIDED_TEXT
from ..system import Network
from .report import Assumption1Report, _report_from, resume_advice
from .summary import Subset, SubsetSummary
from .witness import Witness

__all__ = ["search_report"]


def search_report(network: Network, total: SubsetSummary, parts: list[dict[str, Any]],
                  open_parts: list[dict[str, Any]], witness: Witness | None,
                  candidate: tuple[Subset, float] | None, components: int,
                  notes: list[str], seconds: float, budget: float | None,
                  checkpoint: Any) -> Assumption1Report:
    """The report of one search (records in positions; the report names ids)."""
    ids = network.ids

    def names(sub: Any) -> list[str]:
        return [ids[int(k)] for k in sub]

    n_open = sum(len(p["subsystems"]) for p in open_parts)
    again = resume_advice(checkpoint)
    reason = (f"{len(open_parts)} part(s) of the network ({n_open} subsystems) left open: "
              + "; ".join(sorted({str(p['reason']) for p in open_parts}))
              + (f" (budget {budget:g} s)" if budget is not None else ""))
    rep = _report_from(network, total, "search", seconds, notes,
                       complete=witness is not None or not open_parts,
                       incomplete_reason=reason, incomplete_advice=again)
    records = [dict(r, subsystems=names(r["subsystems"]),
                    clusters=[names(c) for c in r["clusters"]]) for r in parts]
    if witness is not None:
        wv = witness.abscissa
        rep.witness = {"subsystems": names(witness.subset),
                       "abscissa": wv if math.isfinite(wv) else None,
                       "minimal": witness.minimal, "smallest_proved": witness.smallest_proved}
        records.append({"subsystems": names(witness.subset), "by": "witness",
                        "clusters": [], "margin": None, "sets": 1})
        if math.isfinite(wv):
            rep.smallest_unstable = names(witness.subset)
    rep.decided_by = records if rep.verdict != UNDECIDED_TEXT or records else ""
    rep.components = components
    rep.open_parts = [{"subsystems": names(p["subsystems"]),
                       "clusters": [names(c) for c in p["clusters"]],
                       "reason": p["reason"]} for p in open_parts]
    if rep.verdict == HOLDS:
        margins = [float(p["margin"]) for p in parts if p["margin"] is not None]
        rep.certified_margin = min(margins) if len(margins) == len(parts) and margins \
            else None
        bounds = [-float(p["margin"]) for p in parts
                  if p["by"] != "exact" and p["margin"] is not None]
        if bounds and max(bounds) > total.worst_value:
            rep.worst_abscissa, rep.worst_is_bound, rep.worst_subset = max(bounds), True, []
    if rep.verdict == UNDECIDED_TEXT:
        best = candidate if candidate is not None else total.worst
        if best is not None:
            rep.best_candidate = {"subsystems": names(best[0]),
                                  "abscissa": best[1] if math.isfinite(best[1]) else None}
    return rep
