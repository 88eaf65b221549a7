"""The result of an observer design, :class:`Design`, and the notes every design shares."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from ...results import ResultMixin
from ..gain import FloatArray, LocalGain
from ..local import LocalMethod

__all__ = ["DESIGNS", "Design", "DesignMethod", "LocalMethod"]

#: The four observer designs.
DesignMethod = Literal["zero", "conventional", "naive", "retrofit"]
#: The values of :data:`DesignMethod`.
DESIGNS: tuple[DesignMethod, ...] = get_args(DesignMethod)


@dataclass(repr=False)
class Design(ResultMixin):
    """An observer design and how it was obtained.

    A result object (:class:`~retro_lmi.results.ResultMixin`): a readable ``repr``,
    ``_repr_html_`` for notebooks, :meth:`to_dict` and ``to_frame()`` (one row per
    subsystem: gain shape and norm, and the local abscissa where known).

    Attributes
    ----------
    name : str
        ``zero``, ``conventional``, ``naive`` or ``retrofit``.
    gains : dict
        ``{id: H_i}`` (``n_i x l_i``), sign convention ``H_i (y_hat_i - y_i)``.
    status, solver : str
        Solver outcome (``"n/a"`` when no solver was needed).
    seconds, build_seconds, solve_seconds : float
        Wall time in all, building the problem(s), solving them.
    n_lmis : int
        Matrix inequalities the design needed (``2^N - 1`` subset LMIs for ``naive``,
        one per subsystem for the LMI route of ``retrofit``, 0 for Riccati / zero).
    n_riccati : int
        Riccati equations solved.
    subsets_covered : int
        Sub-networks whose eq. 2 error dynamics the LMIs guarantee directly.
    local : dict
        Per subsystem :class:`~retro_lmi.observers.local.LocalGain` (retrofit and
        ``conventional(method="local")``).
    notes : list of str
        What was done, including every fallback and retry.
    settings : dict
        The options used (decay, region, weights, ...).
    verification : dict
        How the design was verified before it was returned (``status``: ``stable``
        where it promised, or ``none`` for ``zero``; blocks checked, worst abscissa and
        its certified bound, what certified it).
    """

    name: str
    gains: dict[str, FloatArray]
    status: str = "n/a"
    solver: str = "n/a"
    seconds: float = 0.0
    build_seconds: float = 0.0
    solve_seconds: float = 0.0
    n_lmis: int = 0
    n_riccati: int = 0
    subsets_covered: int = 0
    local: dict[str, LocalGain] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    verification: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no matrices)."""
        out = {
            "design": self.name,
            "status": self.status,
            "solver": self.solver,
            "seconds": self.seconds,
            "build_seconds": self.build_seconds,
            "solve_seconds": self.solve_seconds,
            "n_lmis": self.n_lmis,
            "n_riccati": self.n_riccati,
            "subsets_covered": self.subsets_covered,
            "notes": list(self.notes),
            "settings": self.settings,
            "verification": self.verification,
        }
        if self.local:
            out["local_abscissa"] = {k: v.abscissa for k, v in self.local.items()}
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: :meth:`summary` plus ``gains`` (``{id: nested lists}``), as
        ``retro-lmi design --json`` prints it (without ``output``)."""
        out = self.summary()
        out["gains"] = {k: np.asarray(v, dtype=float).tolist() for k, v in self.gains.items()}
        return out

    def _summary(self) -> list[tuple[str, Any]]:
        return [("design", self.name), ("status", self.status), ("solver", self.solver),
                ("subsystems", len(self.gains)), ("seconds", self.seconds),
                ("n_lmis", self.n_lmis), ("n_riccati", self.n_riccati),
                ("subsets_covered", self.subsets_covered),
                ("verification", self.verification.get("status", "")),
                ("notes", len(self.notes))]

    def _rows(self) -> list[dict[str, Any]]:
        """One row per subsystem: ``subsystem``, ``n``, ``l``, ``gain_norm`` (spectral
        norm of ``H_i``), ``local_abscissa`` (NaN when the design has no local gains)."""
        rows = []
        for sid, h in self.gains.items():
            H = np.asarray(h, dtype=float)
            loc = self.local.get(sid)
            rows.append({
                "design": self.name,
                "subsystem": sid,
                "n": int(H.shape[0]),
                "l": int(H.shape[1]),
                "gain_norm": float(np.linalg.norm(H, 2)) if H.size else 0.0,
                "local_abscissa": float(loc.abscissa) if loc is not None else float("nan"),
            })
        return rows


def _id_list(ids: Sequence[str], limit: int = 5) -> str:
    shown = ", ".join(repr(i) for i in ids[:limit])
    return shown + (f" (+{len(ids) - limit} more)" if len(ids) > limit else "")


def _local_notes(loc: dict[str, LocalGain]) -> list[str]:
    """The local syntheses' notes (fallbacks, retries), each once with its subsystems."""
    who: dict[str, list[str]] = {}
    for sid, g in loc.items():
        for n in g.notes:
            who.setdefault(n, []).append(sid)
    out = [f"{_id_list(ids)}: {n}" for n, ids in who.items()]
    if len(out) > _MAX_LOCAL_NOTES:
        rest = len(out) - _MAX_LOCAL_NOTES
        out = out[:_MAX_LOCAL_NOTES] + [f"... {rest} more local notes (Design.local[id].notes)"]
    return out


_MAX_LOCAL_NOTES = 20


def _weight_repr(w: Any) -> Any:
    if w is None:
        return "identity"
    if np.ndim(w) == 0:
        return float(w)
    return np.asarray(w, dtype=float).tolist()
