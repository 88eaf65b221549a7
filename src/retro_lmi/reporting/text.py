"""How a report's values become text: numbers, subsets, durations, counts, error
messages, and the escaping of names and ids for Markdown.

The HTML template is autoescaped by jinja2. The Markdown template passes every name,
id and message through :func:`md_escape` (the ``md`` filter) and every code span's
text through :func:`md_code_escape`, so that a subsystem id or a system name is shown
as itself: it can neither inject HTML (``<script>``) nor break a table (``|``) nor
turn into emphasis, links or code.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from ..results import finite_or_none

__all__ = [
    "count_text",
    "error_text",
    "finite_or_none",
    "fmt_num",
    "fmt_seconds",
    "fmt_subset",
    "md_code_escape",
    "md_escape",
]


def count_text(k: int, noun: str) -> str:
    """``k`` and ``noun``, plural unless ``k == 1``.

    Examples
    --------
    >>> count_text(1, "sub-network"), count_text(1200, "sub-network")
    ('1 sub-network', '1,200 sub-networks')
    """
    from ..subsets import count_for_text

    return f"{count_for_text(k)} {noun}" + ("" if k == 1 else "s")


def error_text(exc: BaseException) -> str:
    """``<ExceptionClass>: <first line of its message>``.

    Examples
    --------
    >>> error_text(ValueError("bad\\nmore"))
    'ValueError: bad'
    """
    msg = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {msg[0]}" if msg else type(exc).__name__


def fmt_num(x: Any, digits: int = 6) -> str:
    """A number as the report shows it (``n/a`` for None or NaN, ``yes``/``no`` for
    booleans, thousands separators for integers, ``digits`` significant digits).

    Examples
    --------
    >>> fmt_num(None), fmt_num(True), fmt_num(12345), fmt_num(0.123456789)
    ('n/a', 'yes', '12,345', '0.123457')
    """
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        from ..subsets import count_for_text

        return count_for_text(int(x))
    xf = float(x)
    if math.isnan(xf):
        return "n/a"
    if math.isinf(xf):
        return "inf" if xf > 0 else "-inf"
    return f"{xf:.{digits}g}"


def fmt_subset(s: Any) -> str:
    """A sub-network as ``{a, b}`` (``none`` when empty).

    Examples
    --------
    >>> fmt_subset(["s1", "s2"]), fmt_subset([])
    ('{s1, s2}', 'none')
    """
    if not s:
        return "none"
    return "{" + ", ".join(str(x) for x in s) + "}"


def fmt_seconds(x: Any) -> str:
    """A duration as ``1.23 s`` (``n/a`` for None)."""
    if x is None:
        return "n/a"
    return f"{float(x):.3g} s"


#: Characters escaped with a backslash in Markdown text (CommonMark and Python-Markdown
#: both accept these escapes); ``_`` separately (see :func:`md_escape`).
_MD_BACKSLASH = frozenset("\\`*[]|#")
#: Characters written as HTML entities (a raw ``<`` could open an HTML tag, ``&`` an
#: entity), in Markdown text and in code spans.
_ENTITIES = {"<": "&lt;", ">": "&gt;", "&": "&amp;"}


def md_escape(x: Any) -> str:
    """``str(x)`` as literal Markdown text, safe inside a table cell.

    ``<``, ``>`` and ``&`` become HTML entities; ``\\``, backticks, ``*``, ``[``, ``]``,
    ``|`` and ``#`` are escaped with a backslash; ``_`` too, unless it is between two
    letters or digits (``retro_lmi``: such an underscore can neither open nor close
    emphasis in CommonMark, and stays readable); newlines become spaces.

    Parameters
    ----------
    x : object

    Returns
    -------
    str

    Examples
    --------
    >>> md_escape("<script>alert(1)</script>")
    '&lt;script&gt;alert(1)&lt;/script&gt;'
    >>> md_escape("a|b *c* [d] _e_ x_y")
    'a\\\\|b \\\\*c\\\\* \\\\[d\\\\] \\\\_e\\\\_ x_y'
    """
    s = str(x).replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    out: list[str] = []
    for k, ch in enumerate(s):
        if ch in _ENTITIES:
            out.append(_ENTITIES[ch])
        elif ch in _MD_BACKSLASH:
            out.append("\\" + ch)
        elif ch == "_" and not (0 < k < len(s) - 1 and s[k - 1].isalnum()
                                and s[k + 1].isalnum()):
            out.append("\\_")
        else:
            out.append(ch)
    return "".join(out)


_CODE_UNSAFE = re.compile(r"[<>&`|\r\n]")


def md_code_escape(x: Any) -> str:
    """``str(x)`` for the inside of a single-backtick code span in a table cell.

    Markdown shows a code span verbatim, so only what would end the span or the cell,
    or be read as HTML by a lax renderer, is changed: ``|`` becomes ``\\|`` (GitHub
    tables read it as a ``|``), ``<``, ``>``, ``&`` and backticks become entities
    (shown as written inside a code span) and newlines spaces. Text without these
    characters is unchanged.

    Examples
    --------
    >>> md_code_escape("s1:r[0]:step:1@1")
    's1:r[0]:step:1@1'
    >>> md_code_escape("<b>|x`")
    '&lt;b&gt;\\\\|x&#96;'
    """
    s = str(x)
    if not _CODE_UNSAFE.search(s):
        return s
    s = s.replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    return "".join(_ENTITIES.get(ch, "&#96;" if ch == "`" else
                                 "\\|" if ch == "|" else ch) for ch in s)
