"""The gains section: each design's gains H_i as numbers, one matrix per subsystem.

Entries are written with Python's ``repr`` of a float (the shortest text that reads
back as the same double), so the listed numbers equal those of the gains file. At most
:data:`~retro_lmi.reporting.options.GAINS_MAX_SUBSYSTEMS` subsystems per design and
:data:`~retro_lmi.reporting.options.GAINS_MAX_ENTRIES` entries per matrix are printed;
the section says what it left out and where the rest is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..system import Network
from .options import GAINS_MAX_ENTRIES, GAINS_MAX_SUBSYSTEMS
from .results import DesignRow
from .text import count_text

__all__ = ["gains_section", "matrix_entries"]


def matrix_entries(H: Any) -> list[list[str]]:
    """The entries of a matrix as text, row by row (``repr`` of each float: reads back
    as the same number).

    Examples
    --------
    >>> matrix_entries([[0.1, -2.0], [1e-20, 3.0]])
    [['0.1', '-2.0'], ['1e-20', '3.0']]
    """
    return [[repr(float(x)) for x in row] for row in np.asarray(H, dtype=float)]


def gains_section(network: Network, rows: Sequence[DesignRow], *,
                  gains_file: dict[str, Any] | None = None) -> dict[str, Any]:
    """The gains H_i of every design that has them.

    Parameters
    ----------
    network : Network
    rows : sequence of DesignRow
    gains_file : dict, optional
        The gains file's entry of the inputs section (``name``, ``sha256``) when the
        given gains were read from a file.

    Returns
    -------
    dict
        ``tables``: one per design with gains, ``{"designs", "title", "matrices",
        "omitted"}``, where ``matrices`` is a list of ``{"id", "shape", "entries"}``
        (``entries`` None when the matrix is larger than the cap) and ``omitted`` the
        sentence saying what was left out and where to find it ("" when nothing);
        ``zero_only`` the designs whose gains are all zero (not tabulated);
        given gains (rows with a ``source``) are listed once for all their designs;
        ``without`` ``{design: status}`` of designs without gains; ``complete``.
    """
    zero_only: list[str] = []
    without: dict[str, str] = {}
    given = [r.name for r in rows if r.gains is not None and r.source]
    ids = list(network.ids)
    shown_ids = ids[:GAINS_MAX_SUBSYSTEMS]
    out_tables = []
    complete = True
    for row in rows:
        if row.gains is None:
            without[row.name] = row.status_text
            continue
        if not any(np.any(np.asarray(g) != 0) for g in row.gains.values()):
            zero_only.append(row.name)
            continue
        if row.source and row.name != given[0]:
            continue  # the same given gains serve eq. 2 and eq. 6: listed once
        names = given if row.source else [row.name]
        matrices: list[dict[str, Any]] = []
        big: list[str] = []
        for sid in shown_ids:
            H = np.asarray(row.gains[sid], dtype=float)
            shape = f"{H.shape[0]} x {H.shape[1]}"
            if H.size > GAINS_MAX_ENTRIES:
                big.append(f"{sid} ({shape})")
                matrices.append({"id": sid, "shape": shape, "entries": None})
            else:
                matrices.append({"id": sid, "shape": shape, "entries": matrix_entries(H)})
        left = len(ids) - len(shown_ids)
        parts = []
        if left:
            parts.append(f"the gains of {count_text(left, 'more subsystem')} "
                         f"({ids[len(shown_ids)]} ... {ids[-1]}; a report lists at most "
                         f"{GAINS_MAX_SUBSYSTEMS} subsystems per design)")
        if big:
            parts.append(f"{', '.join(big)}: more than {GAINS_MAX_ENTRIES} entries, shape "
                         "only")
        omitted = ""
        if parts:
            complete = False
            if row.source and gains_file is not None:
                where = (f"every gain is in the gains file {gains_file['name']} "
                         f"(SHA-256 {gains_file['sha256']})")
            else:
                where = (f"all of them: Report.design({row.name!r}).gains in Python, or "
                         f"write them with retro-lmi design --method {row.name} -o "
                         "gains.json and report with that file, which is then hashed here")
            omitted = "; ".join(parts) + "; " + where
        title = (f"{' and '.join(names)}: {row.source}" if row.source else
                 f"{row.name}: {row.label}")
        out_tables.append({"designs": names, "title": title, "matrices": matrices,
                           "omitted": omitted})
    return {"tables": out_tables, "zero_only": zero_only, "without": without,
            "complete": complete, "max_subsystems": GAINS_MAX_SUBSYSTEMS,
            "max_entries": GAINS_MAX_ENTRIES}
