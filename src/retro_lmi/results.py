"""What every result object shares: a readable ``repr``, ``_repr_html_`` for notebooks and
``to_frame()`` (pandas, imported on use), all built from the object's ``to_dict()``.

A result class defines ``to_dict()`` (JSON-ready) and, where rows make sense,
``_rows()`` (a list of flat dicts, one per row); it inherits the rest from
:class:`ResultMixin`.
"""

from __future__ import annotations

import html
import math
from typing import Any

__all__ = ["ResultMixin", "finite_or_none"]

_MAX_ITEMS = 12


def finite_or_none(x: float | None) -> float | None:
    """``float(x)`` when finite, else None (JSON has no inf or NaN).

    Examples
    --------
    >>> finite_or_none(1), finite_or_none(float("nan")), finite_or_none(None)
    (1.0, None, None)
    """
    return float(x) if x is not None and math.isfinite(x) else None


def _short(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    if isinstance(value, list | tuple):
        head = ", ".join(_short(v) for v in value[:_MAX_ITEMS])
        return f"[{head}{', ...' if len(value) > _MAX_ITEMS else ''}]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_short(v)}" for k, v in list(value.items())[:6]) \
            + (", ..." if len(value) > 6 else "") + "}"
    if isinstance(value, int) and not isinstance(value, bool):
        from .subsets import count_for_text

        return count_for_text(value)
    return str(value)


class ResultMixin:
    """``__repr__``, ``_repr_html_`` and ``to_frame`` from ``to_dict`` (and ``_rows``)."""

    def to_dict(self) -> dict[str, Any]:  # pragma: no cover - every result defines it
        """A JSON-ready dict of the result."""
        raise NotImplementedError

    def _rows(self) -> list[dict[str, Any]]:
        """Rows for :meth:`to_frame` (default: one row of the scalar entries)."""
        d = self.to_dict()
        return [{k: v for k, v in d.items() if not isinstance(v, dict | list | tuple)}]

    def _summary(self) -> list[tuple[str, Any]]:
        return [(k, v) for k, v in self.to_dict().items()
                if not isinstance(v, dict) or len(v) <= 6][:16]

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={_short(v)}" for k, v in self._summary())
        return f"{type(self).__name__}({body})"

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><th style='text-align:left'>{html.escape(str(k))}</th>"
                       f"<td>{html.escape(_short(v))}</td></tr>"
                       for k, v in self._summary())
        return (f"<div><b>{html.escape(type(self).__name__)}</b>"
                f"<table>{rows}</table></div>")

    def to_frame(self) -> Any:
        """The result as a :class:`pandas.DataFrame` (one row per :meth:`_rows` item)."""
        import pandas as pd

        return pd.DataFrame(self._rows())
