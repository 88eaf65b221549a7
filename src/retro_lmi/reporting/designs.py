"""The design section: synthesise the zero, conventional, naive and retrofit observers
(or take the given gains) within their budgets and verify each over the sub-networks.

A synthesis failure listed in :data:`~retro_lmi.reporting.options.DESIGN_FAILURES` is a
``failed`` row; any other exception is a bug and propagates.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .. import subsets as _subsets
from ..numerics import BLOCK_ZERO_RTOL
from ..system import Network
from .cost import (
    BUDGET_KNOB,
    NAIVE_KNOB,
    VERIFY_FACTOR,
    FamilyCost,
    family_cost,
    over_budget,
    predict_conventional_seconds,
    predict_naive_seconds,
)
from .options import BRUTE_UP_TO, DESIGN_FAILURES, STATUS_KINDS, ReportOptions
from .results import DesignRow
from .text import count_text, error_text, fmt_subset

if TYPE_CHECKING:  # pragma: no cover - the annotation only
    from ..verification import VerifyMethod

__all__ = ["designs_section"]


def _row_from_verification(row: DesignRow, ver: Any, key: str) -> None:
    r = ver[key]
    row.worst_abscissa = r.worst_abscissa
    row.worst_subset = list(r.worst_subset)
    row.full_abscissa = r.full_abscissa
    row.n_unstable = r.n_unstable
    row.n_undecided = r.n_undecided
    row.n_ill_posed = ver.n_ill_posed
    row.subsets_checked = r.subsets_checked
    if row.n_evaluated is not None and row.n_evaluated <= 0:
        row.status = "skipped"
        row.message = (f"no well-posed sub-network to evaluate "
                       f"({count_text(ver.n_ill_posed, 'ill-posed sub-network')})")
    else:
        row.status, row.message = r.status, ""
    if key == "retrofit" and r.local_abscissa:
        row.local_abscissa = max(r.local_abscissa.values())
        if r.theorem_max_error is not None:
            row.notes.append(f"retrofit spectrum theorem: largest relative mismatch "
                             f"{r.theorem_max_error:.1e}")
        for what, err in (("the (e - chi, chi) form", r.theorem_max_error),
                          ("the retrofit condition G K_i = 0", r.retrofit_condition_max)):
            if err is not None and not err <= BLOCK_ZERO_RTOL:
                row.notes.append(f"CHECK FAILS: {what} deviates by {err:.1e} > "
                                 f"{BLOCK_ZERO_RTOL:.0e} (relative); retro-lmi verify "
                                 "fails on these gains")
    if r.n_undecided and r.undecided_subset:
        row.notes.append(f"undecided on {count_text(r.n_undecided, 'sub-network')}, e.g. "
                         + fmt_subset(r.undecided_subset))
    if r.n_unstable and r.smallest_unstable:
        row.notes.append("smallest unstable sub-network " + fmt_subset(r.smallest_unstable))


def _verify_row(network: Network, row: DesignRow, key: str, method: VerifyMethod,
                cost: FamilyCost, budget: float, margin: float = 0.0) -> Any:
    """Verify ``row.gains`` as ``key`` (zero / conventional (eq. 2) / retrofit), or mark
    the row skipped when the predicted time exceeds ``budget``."""
    from ..verification import verify_gains

    assert row.gains is not None
    predicted = cost.seconds(VERIFY_FACTOR[key])
    if not cost.complete or predicted > budget:
        row.status = "skipped"
        row.message = over_budget(f"verification over {cost.count:,}"
                                   + ("" if cost.complete else "+") + " sub-networks",
                                   predicted, budget, cost.complete, knob=BUDGET_KNOB)
        return None
    ver = verify_gains(network, row.gains, designs=(key,), method=method, margin=margin)
    _row_from_verification(row, ver, key)
    return ver


#: A design's own note for callers that have not checked Assumption 1 (the report has):
#: "(Assumption 1, not checked here: ...)" and "needs Assumption 1 (not checked here: ...)".
_NOT_CHECKED_HERE = re.compile(r"(Assumption 1(, | \())?not checked here: run retro-lmi check")


def _in_report(note: str, assumption1: str | None) -> str:
    """A design's note as the report shows it: where the design says Assumption 1 is
    "not checked here", the report names its own verdict."""
    if assumption1 is None:
        return note
    see = "see this report's Assumption 1 section"

    def verdict(m: re.Match[str]) -> str:
        if m.group(2) == ", ":
            return f"Assumption 1 {assumption1}: {see}"
        if m.group(2) == " (":
            return f"Assumption 1 (which {assumption1}: {see}"
        return f"{assumption1} by this report's Assumption 1 check ({see})"

    return _NOT_CHECKED_HERE.sub(verdict, note)


def _synthesise(row: DesignRow, make: Callable[[], Any], assumption1: str | None = None
                ) -> None:
    """Run a design; an expected failure (:data:`DESIGN_FAILURES`) becomes the row's
    ``failed: <reason>``, anything else propagates."""
    t0 = time.perf_counter()
    try:
        d = make()
    except DESIGN_FAILURES as exc:
        row.status, row.message = "failed", error_text(exc)
        row.seconds = time.perf_counter() - t0
        return
    row.gains = d.gains
    row.seconds = d.seconds
    row.n_lmis, row.n_riccati = d.n_lmis, d.n_riccati
    row.notes.extend(_in_report(n, assumption1) for n in d.notes)


def designs_section(network: Network, gains: Mapping[str, ArrayLike] | None,
                    options: ReportOptions, *, assumption1: str | None = None,
                    gains_source: str = "") -> tuple[list[DesignRow], dict[str, Any]]:
    """The four design rows, synthesised and verified within ``options``' budgets.

    Parameters
    ----------
    network : Network
    gains : mapping, optional
        ``{id: H_i}``: used as the conventional (eq. 2) and retrofit (eq. 6) gains
        instead of designing them.
    options : ReportOptions
    assumption1 : str, optional
        The report's Assumption 1 verdict: the designs' notes that say it is "not
        checked here" name it instead.
    gains_source : str
        Where the given gains came from (``gains file g.json, SHA-256 ...``); default:
        given by the caller.

    Returns
    -------
    rows : list of DesignRow
        zero, conventional, naive, retrofit.
    info : dict
        How they were verified (``method``, ``subsets_total``, ``subsets_in_family``,
        ``family``, ``ill_posed_subsets``, ``notes``).
    """
    from ..observers.designs import (
        conventional_design,
        naive_design,
        retrofit_design,
        zero_design,
    )

    N = network.N
    rows: list[DesignRow] = []
    given = None if gains is None else {k: np.asarray(v, dtype=float) for k, v in gains.items()}
    source = gains_source or "given by the caller as a mapping (no file)"

    zero = DesignRow("zero", "H_i = 0 (no error feedback)")
    _synthesise(zero, lambda: zero_design(network), assumption1)
    rows.append(zero)

    if given is None:
        conv = DesignRow("conventional", "structured LMI on the full network, eq. 2",
                         predicted_seconds=predict_conventional_seconds(network))
        assert conv.predicted_seconds is not None
        if conv.predicted_seconds <= options.budget_s:
            _synthesise(conv, lambda: conventional_design(network, method="structured"),
                        assumption1)
        else:
            conv.message = over_budget(f"one LMI of {network.dims['n']:,} states",
                                        conv.predicted_seconds, options.budget_s,
                                        knob=BUDGET_KNOB)
    else:
        conv = DesignRow("conventional", "given gains in eq. 2", gains=given, n_lmis=0,
                         n_riccati=0, source=source)
    rows.append(conv)

    total = _subsets.total_subsets(N)
    naive = DesignRow("naive", "one LMI per sub-network, eq. 2", n_lmis=total)
    naive.predicted_seconds = predict_naive_seconds(network)
    if naive.predicted_seconds <= options.naive_budget_s:
        _synthesise(naive, lambda: naive_design(network, subsets="all", max_subsystems=N),
                    assumption1)
    else:
        count = f"{total:,}" if total < 10 ** 9 else f"{float(total):.3g}"
        naive.message = over_budget(f"2^N - 1 = {count} LMIs", naive.predicted_seconds,
                                     options.naive_budget_s, knob=NAIVE_KNOB)
    rows.append(naive)

    if given is None:
        retro = DesignRow("retrofit", "local Riccati gains (Q = R = 1), eq. 6")
        _synthesise(retro, lambda: retrofit_design(network, method="riccati", Q=1.0, R=1.0),
                    assumption1)
    else:
        retro = DesignRow("retrofit", "given gains in eq. 6", gains=given, n_lmis=0,
                          n_riccati=0, source=source)
    rows.append(retro)

    method: VerifyMethod = "brute" if N <= BRUTE_UP_TO else "exact"
    cost = family_cost(network, method, options.budget_s)
    notes: list[str] = []
    ill_posed: list[list[str]] = []
    for row in rows:
        if row.gains is None:
            continue
        key = {"zero": "zero", "conventional": "conventional", "naive": "conventional",
               "retrofit": "retrofit"}[row.name]
        ver = _verify_row(network, row, key, method, cost, options.budget_s, options.margin)
        if ver is not None:
            notes = list(ver.notes)
            ill_posed = [list(s) for s in ver.ill_posed_subsets]
    for row in rows:
        if row.status not in STATUS_KINDS:  # pragma: no cover - a bug of this module
            raise AssertionError(f"design {row.name}: status {row.status!r}")
    info = {
        "method": method,
        "subsets_total": _subsets.count_for_json(total),
        "subsets_in_family": cost.count if cost.complete else None,
        "family": ("all sub-networks" if method == "brute" else
                   "strongly connected sub-networks (worst abscissa is over all subsets; "
                   "unstable counts are among those checked)"),
        "ill_posed_subsets": ill_posed,
        "notes": notes,
    }
    return rows, info
