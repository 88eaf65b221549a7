"""Names and ids in a report are shown as themselves: a subsystem id holding
``<script>`` lands in neither the HTML nor the Markdown as a tag, and a system name
with ``|`` and ``*`` neither splits a Markdown table cell nor turns into emphasis.

The Markdown is checked as text (no raw tag; every table row has its header's number of
cells, counted on unescaped pipes) and, where markdown-it-py is installed, as rendered by
a CommonMark parser with raw HTML enabled (no ``script`` element; the cells hold the
id and the name verbatim).
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from retro_lmi.reporting import Report, build_report, render_report, write_report
from retro_lmi.reporting.text import md_code_escape, md_escape
from retro_lmi.system import Network, Subsystem

pytest.importorskip("jinja2")

SID = "<script>alert(1)</script>"
NAME = "feeder | A * B *bold*"
CELL_SPLIT = re.compile(r"(?<!\\)\|")


@pytest.fixture(scope="module")
def report() -> Report:
    net = Network(
        [Subsystem(SID, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]]),
         Subsystem("b", [[-2.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]])],
        {(SID, "b"): [[0.3]], ("b", SID): [[0.3]]}, name=NAME)
    return build_report(net)


@pytest.fixture(scope="module")
def markdown(report: Report, tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("md") / "r.md"
    write_report(report, path)
    return Path(path).read_text(encoding="utf-8")


def _tables(text: str) -> list[list[str]]:
    """The Markdown tables: runs of lines that start with ``|``."""
    tables: list[list[str]] = []
    current: list[str] = []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    if current:
        tables.append(current)
    return tables


def _cells(line: str) -> list[str]:
    return [c.strip() for c in CELL_SPLIT.split(line.strip())[1:-1]]


def test_markdown_has_no_raw_tag(report: Report, markdown: str) -> None:
    assert report.residuals["rows"], "the id should be attacked (a residual row)"
    assert "<script" not in markdown and "</script" not in markdown
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in markdown
    assert r"feeder \| A \* B \*bold\*" in markdown


def test_html_has_no_raw_tag(report: Report) -> None:
    html = render_report(report)
    assert "<script" not in html and "</script" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "feeder | A * B *bold*" in html


def test_markdown_tables_keep_their_columns(markdown: str) -> None:
    tables = _tables(markdown)
    assert len(tables) >= 5
    for table in tables:
        width = len(_cells(table[0]))
        assert re.fullmatch(r"\|(-+\|)+", table[1]), table[1]
        for line in table:
            assert len(_cells(line)) == width, (table[0], line)
    rows = {_cells(line)[0]: _cells(line)[1:] for t in tables for line in t}
    assert rows["name"] == [r"feeder \| A \* B \*bold\*"]
    assert rows["subsystem ids"] == ["&lt;script&gt;alert(1)&lt;/script&gt;, b"]
    attacked = rows["&lt;script&gt;alert(1)&lt;/script&gt;"]
    assert attacked[0].startswith("`") and attacked[0].endswith("`")
    assert "alert(1)" in attacked[0]


class _Rendered(HTMLParser):
    """Tags and the text of each table row's cells."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[str] = []
        self.rows: list[list[str]] = []
        self._cell: list[str] | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def test_rendered_markdown_shows_the_names_verbatim(markdown: str) -> None:
    markdown_it = pytest.importorskip("markdown_it")
    html = markdown_it.MarkdownIt("commonmark", {"html": True}).enable("table").render(
        markdown)
    page = _Rendered(html)
    assert "script" not in page.tags and "em" not in page.tags
    rows = {r[0]: r[1:] for r in page.rows if r}
    assert rows["name"] == [NAME]
    assert rows["subsystem ids"] == [f"{SID}, b"]
    header = next(r for r in page.rows if r and r[0] == "attacked subsystem")
    assert len(rows[SID]) == len(header) - 1


@pytest.mark.parametrize("text,want", [
    ("plain text", "plain text"),
    ("retro_lmi x_1", "retro_lmi x_1"),  # intraword: no emphasis, left as is
    ("_a_ *b* `c` [d](e) #f", r"\_a\_ \*b\* \`c\` \[d\](e) \#f"),
    ("a & b < c > d", "a &amp; b &lt; c &gt; d"),
    ("x|y\nz", r"x\|y z"),
    ("back\\slash", r"back\\slash"),
])
def test_md_escape(text: str, want: str) -> None:
    assert md_escape(text) == want


def test_md_code_escape_leaves_plain_code_alone() -> None:
    assert md_code_escape("s1:r[0]:step:1@1") == "s1:r[0]:step:1@1"
    assert md_code_escape("a|`<b>") == r"a\|&#96;&lt;b&gt;"
