"""The resumable state of the search route: a fingerprinted JSON checkpoint.

The file holds the decided parts (strongly connected components of the coupling graph,
by their index in condensation order), the summary of the sets they evaluated, and the
branch-and-bound state of the part in progress (open nodes, finished nodes, the margin
and the set count so far; a parallel search, which can leave several parts in
progress, keeps them under ``partial``, written only when not empty). It is written
atomically (:func:`retro_lmi.io.write_json_atomic`) and refused when it belongs to
another network or other options (the fingerprint of
:mod:`retro_lmi.resilience.runner`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..exceptions import FormatError
from .summary import SubsetSummary

__all__ = ["SEARCH_CHECKPOINT_FORMAT", "SearchState"]

SEARCH_CHECKPOINT_FORMAT = "retro-lmi/search-checkpoint@1"


@dataclass
class SearchState:
    """What a resumed search needs: decided parts, their summary, the open node list."""

    fingerprint: str
    #: part index -> record (positions; see :func:`retro_lmi.resilience.search.check_search`)
    parts: dict[int, dict[str, Any]] = field(default_factory=dict)
    done: SubsetSummary = field(default_factory=SubsetSummary)
    #: branch-and-bound state of the part in progress, or None
    current: dict[str, Any] | None = None
    #: part index -> state of a part left in progress besides :attr:`current` (a
    #: parallel search interrupts several parts at once; same form as ``current``);
    #: written only when not empty, so serial checkpoints keep their form
    partial: dict[int, dict[str, Any]] = field(default_factory=dict)

    def in_progress(self, index: int) -> dict[str, Any] | None:
        """The saved state of part ``index`` in progress, or None.

        Parameters
        ----------
        index : int

        Returns
        -------
        dict or None
        """
        if (self.current or {}).get("part") == index:
            return self.current
        return self.partial.get(index)

    def to_json(self, complete: bool) -> dict[str, Any]:
        out = {"format": SEARCH_CHECKPOINT_FORMAT, "kind": "search",
               "fingerprint": self.fingerprint, "complete": complete,
               "parts": {str(k): v for k, v in sorted(self.parts.items())},
               "summary": self.done.to_json(), "current": self.current}
        if self.partial:
            out["partial"] = {str(k): v for k, v in sorted(self.partial.items())}
        return out

    def save(self, path: Any, complete: bool = False) -> None:
        from ..io import write_json_atomic

        write_json_atomic(path, self.to_json(complete))

    @classmethod
    def load(cls, path: Any, fingerprint: str) -> SearchState:
        """The state saved in ``path`` (a fresh one when the file does not exist)."""
        from .runner import read_checkpoint

        data = read_checkpoint(path, SEARCH_CHECKPOINT_FORMAT, fingerprint)
        if data is None:
            return cls(fingerprint)
        p = path
        try:
            return cls(fingerprint, {int(k): v for k, v in data["parts"].items()},
                       SubsetSummary.from_json(data["summary"]), data.get("current"),
                       {int(k): v for k, v in (data.get("partial") or {}).items()})
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"checkpoint {p}: malformed ({exc}); remove it to start over"
                              ) from None
