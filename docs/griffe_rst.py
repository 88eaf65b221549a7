"""Griffe extension of the documentation build: reStructuredText idioms in docstrings.

The package's docstrings are numpy style with a few reStructuredText habits that
Markdown does not know. Before mkdocstrings renders a docstring this extension turns

* roles such as ``:class:`~retro_lmi.system.Network``` or ``:func:`check_exact```
  into code spans (``Network``, ``check_exact``);
* a paragraph ending in ``::`` (a literal block follows) into one ending in ``:``;
* simple tables (columns under ``=====  =====`` rules) into Markdown tables.

It changes only what the documentation shows, never the source.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const|term):"
                   r"`(~?)([^`<]*?)(?:\s*<([^>]+)>)?`")
_RULE = re.compile(r"^( *)(=+)( +=+)+ *$")


def _role(m: re.Match[str]) -> str:
    tilde, text, target = m.group(1), m.group(2).strip(), m.group(3)
    if target and text:
        return f"`{text}`"
    name = target or text
    return f"`{name.rsplit('.', 1)[-1]}`" if tilde else f"`{name}`"


def _columns(rule: str) -> list[tuple[int, int]]:
    return [(m.start(), m.end()) for m in re.finditer(r"=+", rule)]


def _cells(line: str, cols: list[tuple[int, int]]) -> list[str]:
    out = []
    for k, (start, _) in enumerate(cols):
        stop = cols[k + 1][0] if k + 1 < len(cols) else len(line)
        out.append(line[start:stop].strip().replace("|", "\\|"))
    return out


def _tables(text: str) -> str:
    """Rewrite reStructuredText simple tables (rule, header, rule, rows, rule)."""
    lines = text.split("\n")
    out: list[str] = []
    k = 0
    while k < len(lines):
        m = _RULE.match(lines[k])
        if m and k + 2 < len(lines) and _RULE.match(lines[k + 2]):
            cols = _columns(lines[k])
            end = next((j for j in range(k + 3, len(lines)) if _RULE.match(lines[j])), None)
            if end is not None:
                indent = m.group(1)
                header = _cells(lines[k + 1], cols)
                out.append(indent + "| " + " | ".join(header) + " |")
                out.append(indent + "|" + "---|" * len(cols))
                for row in lines[k + 3:end]:
                    if row.strip():
                        out.append(indent + "| " + " | ".join(_cells(row, cols)) + " |")
                k = end + 1
                continue
        out.append(lines[k])
        k += 1
    return "\n".join(out)


def rst_to_markdown(text: str) -> str:
    """The docstring ``text`` with the idioms above rewritten."""
    text = _ROLE.sub(_role, text)
    text = re.sub(r"(\S)::$", r"\1:", text, flags=re.M)
    text = re.sub(r"^(\s*)::$", r"\1", text, flags=re.M)
    return _tables(text)


class RstToMarkdown(griffe.Extension):
    """Rewrite every docstring of the loaded objects (see the module docstring)."""

    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader,
                  **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = rst_to_markdown(obj.docstring.value)
