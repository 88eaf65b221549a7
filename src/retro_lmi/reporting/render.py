"""Rendering a report with the package's jinja2 templates (``templates/report.html.j2``,
``templates/report.md.j2``): :func:`render_report`.

The HTML is autoescaped by jinja2 and embeds its figures as base64 ``data:`` URIs. The
Markdown escapes every name, id and message (the ``md`` filter,
:func:`~retro_lmi.reporting.text.md_escape`) and the text of its code spans (the attack
labels and the command line, :func:`~retro_lmi.reporting.text.md_code_escape`).
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from dataclasses import replace
from importlib import resources
from typing import Any

from ..exceptions import InvalidOptionError
from .options import SECTION_IDS, THRESHOLD, Format
from .results import ILL_POSED_MEANING, Report
from .text import fmt_num, fmt_seconds, fmt_subset, md_code_escape, md_escape

__all__ = ["render_report"]


class _CodeSpanText(str):
    """Text the Markdown template puts inside a code span (the command line): the
    ``md`` filter escapes it for a code span instead of as Markdown text."""

    __slots__ = ()


def _md_filter(x: Any) -> str:
    return md_code_escape(x) if isinstance(x, _CodeSpanText) else md_escape(x)


def _environment(fmt: Format) -> Any:
    try:
        import jinja2
    except ImportError:
        raise ImportError("reports need jinja2 (pip install 'retro_lmi[report]')") from None

    def load(name: str) -> str:
        return (resources.files("retro_lmi") / "templates" / name).read_text(encoding="utf-8")

    env = jinja2.Environment(loader=jinja2.FunctionLoader(load), autoescape=fmt == "html",
                             undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True)
    env.filters.update(num=fmt_num, subset=fmt_subset, seconds=fmt_seconds, md=_md_filter)
    return env


def _context(report: Report, images: Mapping[str, str], fmt: Format) -> dict[str, Any]:
    a1 = report.assumption1
    res, prov = report.residuals, report.provenance
    inputs, cert = report.inputs, report.certificate
    if fmt == "md":  # the template shows these in code spans
        res = dict(res)
        res["rows"] = [replace(r, attack=md_code_escape(r.attack)) for r in res["rows"]]
        prov = dict(prov)
        prov["command"] = _CodeSpanText(prov["command"])
        inputs = dict(inputs)
        inputs["files"] = [{**f, "path": _CodeSpanText(f["path"])} for f in inputs["files"]]
        if cert is not None:
            cert = {**cert, "path": _CodeSpanText(cert["path"])}
    return {"r": report, "a1": a1, "a1_verdict": report.assumption1_verdict,
            "net": report.network, "designs": report.designs,
            "ver": report.verification, "spectra": report.spectra,
            "res": res, "prov": prov, "images": images, "roc": report.roc,
            "inputs": inputs, "cert": cert, "gains": report.gains,
            "statuses": report.statuses, "ill_posed_meaning": ILL_POSED_MEANING,
            "threshold": THRESHOLD, "section_ids": SECTION_IDS,
            "ill_posed_shown": a1.ill_posed_subsets[:20],
            "ill_posed_more": max(0, a1.n_ill_posed - min(20, len(a1.ill_posed_subsets)))}


def render_report(report: Report, format: Format = "html", *,
                  images: Mapping[str, str] | None = None) -> str:
    """The report as text.

    Parameters
    ----------
    report : Report
    format : {"html", "md"}
        ``html``: one page, figures as data URIs; ``md``: Markdown, figures at
        ``images[name]``.
    images : mapping, optional
        ``{figure name: relative path}``; needed for ``md``
        (:func:`~retro_lmi.reporting.write.write_report` writes the figures there).

    Returns
    -------
    str

    Raises
    ------
    InvalidOptionError
        An unknown format, or ``md`` without ``images``.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> from retro_lmi.reporting import build_report
    >>> html = render_report(build_report(load_example("fragile3")))
    >>> '<section id="assumption1">' in html
    True
    """
    if format not in ("html", "md"):
        raise InvalidOptionError(f"format == {format!r}, must be 'html' or 'md'")
    if images is None:
        if format == "md":
            raise InvalidOptionError("the md format needs the image paths (use write_report)")
        images = {k: "data:image/png;base64," + base64.b64encode(v).decode("ascii")
                  for k, v in report.figures.items()}
    template = _environment(format).get_template(f"report.{format}.j2")
    return str(template.render(**_context(report, images, format)))
