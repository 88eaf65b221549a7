"""``retro_lmi.report`` and ``retro-lmi report``: structure of the self-contained HTML,
embedded figures, Markdown output, atomic writes, agreement of the reported numbers
with independent checks, and the command's exit codes.

The HTML is parsed with the standard library's ``html.parser``; the Assumption 1
numbers are compared with a brute-force enumeration over all ``2^N - 1`` subsets run
here (``check_brute_force``), and the design rows with properties that must hold
(the retrofit spectrum theorem), not with numbers copied from the code under test.
"""

from __future__ import annotations

import base64
import math
import os
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke
from typer.testing import CliRunner

import retro_lmi.cli_report  # noqa: F401 - registers the report command
from retro_lmi.generators import radial_feeder
from retro_lmi.io import example_names, load_example, write_gains, write_system
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.report import (
    SECTION_IDS,
    Report,
    build_report,
    render_report,
    write_report,
)
from retro_lmi.resilience import check_brute_force

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()


# ---------------------------------------------------------------- HTML parsing
class Page(HTMLParser):
    """Tags with attributes, the text of elements with an id, sections and their h2."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "area", "wbr"}

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text_by_id: dict[str, str] = {}
        self.section_h2: dict[str, str] = {}
        self._open: list[tuple[str, str | None]] = []
        self._section: str | None = None
        self._in_h2 = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "section":
            self._section = a.get("id")
        if tag == "h2" and self._section is not None:
            self._in_h2 = True
            self.section_h2.setdefault(self._section, "")
        if tag not in self.VOID:
            self._open.append((tag, a.get("id")))
            if a.get("id"):
                self.text_by_id.setdefault(a["id"], "")

    def handle_endtag(self, tag: str) -> None:
        if tag == "h2":
            self._in_h2 = False
        if tag == "section":
            self._section = None
        while self._open:
            t, _ = self._open.pop()
            if t == tag:
                break

    def handle_data(self, data: str) -> None:
        for _, ident in self._open:
            if ident:
                self.text_by_id[ident] += data
        if self._in_h2 and self._section is not None:
            self.section_h2[self._section] += data

    def ids(self) -> list[str]:
        return [a["id"] for _, a in self.tags if a.get("id")]

    def value(self, ident: str) -> str:
        return " ".join(self.text_by_id[ident].split())


def _cases() -> list[str]:
    return [*example_names(), "cigre-lv"]


def _network(case: str) -> Any:
    if case == "cigre-lv":
        from retro_lmi.grids import cigre_lv_five

        return cigre_lv_five().network
    return load_example(case)


@pytest.fixture(scope="module")
def reports() -> dict[str, Report]:
    return {case: build_report(_network(case), command=f"test {case}") for case in _cases()}


@pytest.fixture(scope="module")
def html_files(reports, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("html")
    out = {}
    for case, rep in reports.items():
        (path,) = write_report(rep, d / f"{case}.html")
        out[case] = path
    return out


def _subset_text(members: Any) -> str:
    return "none" if not members else "{" + ", ".join(members) + "}"


# ------------------------------------------------------------------ structure
@pytest.mark.parametrize("case", _cases())
def test_html_is_self_contained_with_six_sections(case, html_files):
    text = html_files[case].read_text(encoding="utf-8")
    page = Page(text)
    ids = page.ids()
    for sid in SECTION_IDS:
        assert ids.count(sid) == 1, sid
        assert [t for t, a in page.tags if a.get("id") == sid] == ["section"]
        assert page.section_h2.get(sid, "").strip(), f"section {sid} has no <h2>"
    imgs = [a for t, a in page.tags if t == "img"]
    assert len(imgs) >= 3  # coupling graph, spectra, residuals
    for a in imgs:
        src = a.get("src") or ""
        assert src.startswith("data:image/png;base64,"), src[:40]
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png.startswith(PNG_SIGNATURE)
        assert a.get("alt")
    for tag, a in page.tags:
        for key in ("src", "href", "data", "action", "poster", "srcset"):
            v = (a.get(key) or "").strip().lower()
            assert not v.startswith(("http:", "https:", "//", "ftp:")), (tag, key, v)
            if tag != "img" and key == "src" and key in a:
                raise AssertionError(f"<{tag} src=...>: the report must not load resources")
        assert tag not in ("script", "link", "iframe", "object", "embed"), tag
    # no URL anywhere in an attribute value (e.g. url() in inline styles)
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*https?://""", text, re.I)
    assert "url(" not in text


@pytest.mark.parametrize("case", _cases())
def test_every_design_has_a_row(case, reports, html_files):
    rep = reports[case]
    assert [d.name for d in rep.designs] == ["zero", "conventional", "naive", "retrofit"]
    page = Page(html_files[case].read_text(encoding="utf-8"))
    for d in rep.designs:
        assert "design-" + d.name in page.ids()
        assert d.status in ("ok", "failed", "skipped")
        if d.status != "ok":
            assert d.message


# ------------------------------------------------- numbers versus independent checks
@pytest.mark.parametrize("case", ["fragile3", "path6", "illposed3", "algebraic_ring3"])
def test_assumption1_section_matches_brute_force(case, html_files):
    net = load_example(case)
    brute = check_brute_force(net)
    page = Page(html_files[case].read_text(encoding="utf-8"))
    assert page.value("a1-verdict") == ("HOLDS" if brute.holds else "FAILS")
    assert page.value("a1-total") == f"{2 ** net.N - 1:,}" == f"{brute.subsets_checked:,}"
    checked = int(page.value("a1-checked").replace(",", ""))
    assert 1 <= checked <= brute.subsets_checked
    assert page.value("a1-well-posed") == ("yes" if brute.well_posed else "no")
    shown = float(page.value("a1-worst"))
    assert math.isclose(shown, brute.worst_abscissa, rel_tol=1e-9, abs_tol=1e-11)
    assert page.value("a1-worst-subset") == _subset_text(brute.worst_subset)
    smallest = page.value("a1-smallest")
    assert smallest == _subset_text(brute.smallest_unstable)
    if brute.n_ill_posed:
        listed = page.value("a1-ill-posed-list")
        brute_sets = {_subset_text(s) for s in brute.ill_posed_subsets}
        for item in re.findall(r"\{[^}]*\}", listed):
            assert item in brute_sets
        assert int(page.value("a1-ill-posed")) >= 1
    else:
        assert page.value("a1-ill-posed") == "0"
        assert "a1-ill-posed-list" not in page.ids()


@pytest.mark.parametrize("case", _cases())
def test_design_rows_obey_the_retrofit_theorem(case, reports):
    """zero: the plant's A_cl(I); retrofit: spec A_cl(I) U spec(A_i + H_i C_i), so its
    worst abscissa is max(worst plant abscissa, slowest local pole)."""
    rep = reports[case]
    plant = check_brute_force(_network(case))
    zero, retro = rep.design("zero"), rep.design("retrofit")
    assert zero.ok and retro.ok
    assert math.isclose(zero.worst_abscissa, plant.worst_abscissa, rel_tol=1e-9,
                        abs_tol=1e-12)
    H = retro.gains
    net = _network(case)
    local = max(float(np.linalg.eigvals(s.A + H[s.id] @ s.C).real.max())
                for s in net.subsystems)
    assert local < 0
    assert math.isclose(retro.local_abscissa, local, rel_tol=1e-9)
    assert math.isclose(retro.worst_abscissa, max(plant.worst_abscissa, local),
                        rel_tol=1e-7, abs_tol=1e-9)
    assert retro.n_unstable == zero.n_unstable == plant.n_unstable


def test_failed_design_is_a_row_with_its_message(reports, html_files):
    naive = reports["illposed3"].design("naive")
    assert naive.status == "failed" and "ill-posed" in naive.message
    page = Page(html_files["illposed3"].read_text(encoding="utf-8"))
    assert "IllPosedError" in page.value("designs-table")


def test_residual_section_has_detection_times(reports, html_files):
    res = reports["path6"].residuals
    assert [r.subsystem for r in res["rows"]] == list(load_example("path6").ids)
    for row in res["rows"]:
        assert row.attack.startswith(f"{row.subsystem}:r[0]:step:1@")
        for d in ("zero", "retrofit"):
            assert row.delay[d] is not None and 0 < row.delay[d] < res["t_end"]
            assert row.gamma[d] > 0
    # without references the attack goes on the first measurement
    rows = reports["illposed3"].residuals["rows"]
    assert rows and all(":y[0]:" in r.attack for r in rows)
    page = Page(html_files["path6"].read_text(encoding="utf-8"))
    assert "no alarm" not in page.value("detection-table")


def test_large_network_skips_naive_and_caps_spectra():
    rep = build_report(radial_feeder(11, order=1))
    naive = rep.design("naive")
    assert naive.status == "skipped" and "2,047 LMIs" in naive.message
    assert rep.spectra["capped"] and rep.spectra["subsets_plotted"] == 2000
    assert any("capped" in n for n in rep.spectra["notes"])
    assert len(rep.residuals["rows"]) == 6
    html = render_report(rep)
    assert "2,047 LMIs" in html and "capped" in html


def test_given_gains_are_the_conventional_and_retrofit_gains():
    net = load_example("path6")
    H = retrofit_design(net, Q=2.0).gains
    rep = build_report(net, H, command="retro-lmi report path6.json gains.json")
    for name in ("conventional", "retrofit"):
        row = rep.design(name)
        assert "given" in row.label and row.seconds is None
        assert all(np.array_equal(row.gains[k], H[k]) for k in net.ids)
    assert rep.provenance["command"] == "retro-lmi report path6.json gains.json"


def test_provenance(reports):
    prov = reports["path6"].provenance
    assert prov["command"] == "test path6"
    assert build_report(load_example("fragile3")).provenance["command"] == "python API"
    for pkg in ("numpy", "scipy", "cvxpy", "networkx", "matplotlib"):
        assert prov["versions"][pkg]
    assert prov["retro_lmi"] and prov["python"] and prov["date"]


# ----------------------------------------------------------------- writing
def test_markdown_writes_md_and_pngs(reports, tmp_path):
    written = write_report(reports["path6"], tmp_path / "report.md", format="md")
    md = tmp_path / "report.md"
    assert written[0] == md and md.is_file()
    pngs = sorted((tmp_path / "report_files").glob("*.png"))
    assert len(pngs) == 3 and set(written[1:]) == set(pngs)
    for p in pngs:
        assert p.read_bytes().startswith(PNG_SIGNATURE)
    text = md.read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert sorted(links) == sorted(f"report_files/{p.name}" for p in pngs)
    for sid in SECTION_IDS:
        assert f'<a id="{sid}"></a>' in text
    assert "## 2. Assumption 1" in text and "data:image" not in text
    assert not list(tmp_path.rglob("*.tmp"))


def test_html_escapes_names(tmp_path):
    from retro_lmi.system import Network, Subsystem

    net = Network([Subsystem("<b>", [[-1.0]], [[0.0]], [[1.0]], [[1.0]])],
                  name='<script>alert("x")</script>')
    html = render_report(build_report(net))
    assert "<script>" not in html and "&lt;script&gt;" in html
    assert "<b>" not in html


def test_write_is_atomic(reports, tmp_path, monkeypatch):
    target = tmp_path / "r.html"
    target.write_text("previous report", encoding="utf-8")

    def boom(src: Any, dst: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_report(reports["fragile3"], target)
    assert target.read_text(encoding="utf-8") == "previous report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"]
    monkeypatch.undo()
    write_report(reports["fragile3"], target)
    assert target.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"]


def test_bad_format_and_bad_gains(reports, tmp_path):
    with pytest.raises(ValueError, match="format"):
        write_report(reports["fragile3"], tmp_path / "r.pdf", format="pdf")  # type: ignore
    net = load_example("path6")
    from retro_lmi.exceptions import FormatError

    with pytest.raises(FormatError, match="missing gains"):
        build_report(net, {"s1": np.zeros((2, 1))})
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------- CLI




def test_cli_report_example(tmp_path):
    out = tmp_path / "r.html"
    rc, stdout, stderr = invoke("report", "--example", "path6", "-o", out)
    assert rc == 0, (stdout, stderr)
    assert "written to" in stdout
    page = Page(out.read_text(encoding="utf-8"))
    assert set(SECTION_IDS) <= set(page.ids())
    assert page.value("command") == f"retro-lmi report --example path6 -o {out}"


def test_cli_report_file_gains_and_markdown(tmp_path):
    net = load_example("fragile3")
    write_system(tmp_path / "sys.json", net)
    write_gains(tmp_path / "gains.json", retrofit_design(net).gains)
    rc, stdout, stderr = invoke("report", tmp_path / "sys.json", tmp_path / "gains.json",
                                "-o", tmp_path / "out.md")
    assert rc == 0, (stdout, stderr)
    assert (tmp_path / "out.md").is_file()
    assert len(list((tmp_path / "out_files").glob("*.png"))) == 3
    text = (tmp_path / "out.md").read_text(encoding="utf-8")
    assert "given gains in eq. 6" in text
    # with --example, a single file argument is the gains file
    rc, stdout, stderr = invoke("report", "--example", "fragile3", tmp_path / "gains.json",
                                "-o", tmp_path / "g.html", "--format", "html")
    assert rc == 0, (stdout, stderr)
    assert "given gains in eq. 2" in (tmp_path / "g.html").read_text(encoding="utf-8")


def test_cli_report_grid(tmp_path):
    pytest.importorskip("pandapower")
    out = tmp_path / "g.html"
    rc, stdout, stderr = invoke("report", "--grid", "cigre-lv", "-o", out)
    assert rc == 0, (stdout, stderr)
    assert "CIGRE" in out.read_text(encoding="utf-8")


@pytest.mark.parametrize("args,match", [
    (["--example", "nope", "-o", "{tmp}/r.html"], r"unknown example 'nope'"),
    (["-o", "{tmp}/r.html"], r"give one of SYSTEM.json, --example NAME or --grid"),
    (["--example", "path6"], r"-o/--output is needed"),
    (["--example", "path6", "--grid", "cigre-lv", "-o", "{tmp}/r.html"], r"give one of"),
    (["--example", "path6", "-o", "{tmp}/r.pdf", "--format", "pdf"], r"--format 'pdf'"),
    (["--grid", "ieee13", "-o", "{tmp}/r.html"], r"--grid 'ieee13'"),
    (["{tmp}/missing.json", "-o", "{tmp}/r.html"], r"missing.json: no such file"),
    (["{tmp}/bad.json", "-o", "{tmp}/r.html"], r"not valid JSON"),
    (["--example", "path6", "{tmp}/short_gains.json", "-o", "{tmp}/r.html"],
     r"missing gains for subsystem"),
    (["--example", "path6", "{tmp}/bad.json", "-o", "{tmp}/r.html"], r"not valid JSON"),
    (["--example", "path6", "-o", "{tmp}"], r"is a directory"),
])
def test_cli_report_bad_input(args, match, tmp_path):
    (tmp_path / "bad.json").write_text("{not json", encoding="utf-8")
    (tmp_path / "short_gains.json").write_text(
        '{"format": "retro-lmi/gains@1", "gains": {"s1": [[1.0], [0.0]]}}', encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    line = assert_bad_input(*invoke("report", *[a.format(tmp=tmp_path) for a in args]))
    assert re.search(match, line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_cli_report_without_jinja2(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "jinja2", None)  # makes "import jinja2" fail
    line = assert_bad_input(*invoke("report", "--example", "fragile3", "-o",
                                    tmp_path / "r.html"))
    assert "jinja2" in line and "retro_lmi[report]" in line
    assert not list(tmp_path.iterdir())
