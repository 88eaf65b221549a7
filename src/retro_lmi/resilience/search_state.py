"""The resumable state of the search route: a fingerprinted JSON checkpoint.

The file holds the decided parts (strongly connected components of the coupling graph,
by their index in condensation order), the summary of the sets they evaluated, and the
branch-and-bound state of the part in progress (open nodes, finished nodes, the margin
and the set count so far). It is written atomically
(:func:`retro_lmi.io.write_json_atomic`) and refused when it belongs to another
network or other options (the fingerprint of :mod:`retro_lmi.resilience.runner`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..exceptions import FormatError
from .summary import _Summary

__all__ = ["SEARCH_CHECKPOINT_FORMAT", "SearchState"]

SEARCH_CHECKPOINT_FORMAT = "retro-lmi/search-checkpoint@1"


@dataclass
class SearchState:
    """What a resumed search needs: decided parts, their summary, the open node list."""

    fingerprint: str
    #: part index -> record (positions; see :func:`retro_lmi.resilience.search.check_search`)
    parts: dict[int, dict[str, Any]] = field(default_factory=dict)
    done: _Summary = field(default_factory=_Summary)
    #: branch-and-bound state of the part in progress, or None
    current: dict[str, Any] | None = None

    def to_json(self, complete: bool) -> dict[str, Any]:
        return {"format": SEARCH_CHECKPOINT_FORMAT, "kind": "search",
                "fingerprint": self.fingerprint, "complete": complete,
                "parts": {str(k): v for k, v in sorted(self.parts.items())},
                "summary": self.done.to_json(), "current": self.current}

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
                       _Summary.from_json(data["summary"]), data.get("current"))
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"checkpoint {p}: malformed ({exc}); remove it to start over"
                              ) from None
