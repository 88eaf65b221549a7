"""A report one can sign (issue 20, item 5): input hashes, versions, the gains as
numbers, the audited Assumption 1 certificate, one status per section, no unexplained
notes, and residual figures that show every design of the delay table.

Every number is checked against an independent source: the ``sha256sum`` binary, the
gains file parsed with :mod:`json`, :mod:`importlib.metadata`, the plant's eigenvalues
computed here with numpy, and the legends of the figure actually drawn.
"""

from __future__ import annotations

import json
import math
import platform
import re
import shutil
import subprocess
from html import unescape
from html.parser import HTMLParser
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import invoke

import retro_lmi.cli  # noqa: F401 - registers the report command
from retro_lmi.exceptions import BadInputError, InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.io import example_path, load_example, read_system, write_gains, write_system
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.reporting import SECTION_IDS, ReportOptions, build_report, render_report

pytest.importorskip("jinja2")

SHA256SUM = shutil.which("sha256sum")
#: The tools and dependencies the provenance section must list.
VERSIONED = ("retro_lmi", "python", "numpy", "scipy", "cvxpy", "clarabel", "control",
             "networkx", "python-flint", "pandapower", "matplotlib", "jinja2")
#: Notes an independent reviewer found unexplained or contradictory.
BAD_NOTES = ("not checked here", "run retro-lmi check",
             "ill-posed sub-networks (not checked)")


def sha256sum(path: Path) -> str:
    """The digest printed by the ``sha256sum`` binary."""
    if SHA256SUM is None:
        pytest.skip("sha256sum is not installed")
    out = subprocess.run([SHA256SUM, str(path)], check=True, capture_output=True, text=True)
    return out.stdout.split()[0]


class Dom(HTMLParser):
    """Text by id, elements by class per section, and the gains matrices."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "area", "wbr"}

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.text_by_id: dict[str, str] = {}
        self.status_by_section: dict[str, list[str]] = {}
        self.matrices: dict[str, dict[str, list[list[float]]]] = {}
        self._open: list[tuple[str, str | None]] = []
        self._section: str | None = None
        self._status_depth: int | None = None
        self._table: str | None = None
        self._matrix: str | None = None
        self._cell: list[str] | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        classes = (a.get("class") or "").split()
        if tag == "section":
            self._section = a.get("id")
            self.status_by_section.setdefault(self._section or "", [])
        if "section-status" in classes and self._section is not None:
            self.status_by_section[self._section].append("")
            self._status_depth = len(self._open)
        if tag == "table" and "gains" in classes:
            self._table = (a.get("data-designs") or "").split()[0]
            self.matrices.setdefault(self._table, {})
        if tag == "table" and "matrix" in classes and self._table is not None:
            self._matrix = a.get("data-subsystem")
            assert self._matrix is not None
            self.matrices[self._table][self._matrix] = []
        if tag == "tr" and self._matrix is not None:
            self.matrices[self._table][self._matrix].append([])  # type: ignore[index]
        if tag == "td" and self._matrix is not None:
            self._cell = []
        if tag not in self.VOID:
            self._open.append((tag, a.get("id")))
            if a.get("id"):
                self.text_by_id.setdefault(a["id"], "")

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None:
            row = self.matrices[self._table][self._matrix][-1]  # type: ignore[index]
            row.append(float("".join(self._cell)))
            self._cell = None
        if tag == "table" and self._matrix is not None:
            self._matrix = None
        elif tag == "table":
            self._table = None
        if tag == "section":
            self._section = None
        while self._open:
            t, _ = self._open.pop()
            if t == tag:
                break
        if self._status_depth is not None and len(self._open) <= self._status_depth:
            self._status_depth = None

    def handle_data(self, data: str) -> None:
        for _, ident in self._open:
            if ident:
                self.text_by_id[ident] += data
        if self._status_depth is not None and self._section is not None:
            self.status_by_section[self._section][-1] += data
        if self._cell is not None:
            self._cell.append(data)

    def value(self, ident: str) -> str:
        return " ".join(self.text_by_id[ident].split())


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """path6 as a system file and Riccati gains (Q = 2) as a gains file."""
    d = tmp_path_factory.mktemp("signable")
    net = load_example("path6")
    system = write_system(d / "path6.json", net)
    gains = write_gains(d / "gains.json", retrofit_design(net, Q=2.0).gains)
    return {"dir": d, "system": Path(system), "gains": Path(gains)}


@pytest.fixture(scope="module")
def cli_reports(files) -> dict[str, Path]:
    """``retro-lmi report SYSTEM GAINS`` in both formats, and with the example only."""
    d = files["dir"]
    out = {}
    for name, args in {"html": [files["system"], files["gains"], "-o", d / "r.html"],
                       "md": [files["system"], files["gains"], "-o", d / "r.md"],
                       "example": ["--example", "path6", "-o", d / "e.html"]}.items():
        rc, stdout, stderr = invoke("report", *args)
        assert rc == 0, (stdout, stderr)
        out[name] = Path(args[-1])
    return out


# ------------------------------------------------------------------ hashes
def test_input_hashes_equal_sha256sum(files, cli_reports):
    dom = Dom(cli_reports["html"].read_text(encoding="utf-8"))
    assert dom.value("sha256-system") == sha256sum(files["system"])
    assert dom.value("sha256-gains") == sha256sum(files["gains"])
    md = cli_reports["md"].read_text(encoding="utf-8")
    for key in ("system", "gains"):
        assert f"`{sha256sum(files[key])}`" in md
    # a bundled example is hashed as the file it is read from
    dom = Dom(cli_reports["example"].read_text(encoding="utf-8"))
    assert dom.value("sha256-system") == sha256sum(example_path("path6"))
    assert "sha256-gains" not in dom.text_by_id


def test_canonical_hash_ignores_the_file_layout(files, tmp_path):
    """The same system written with another layout: another file hash, the same
    canonical hash (the one certificates name)."""
    data = json.loads(files["system"].read_text(encoding="utf-8"))
    other = tmp_path / "spaced.json"
    other.write_text(json.dumps(data, indent=7, sort_keys=True), encoding="utf-8")
    assert sha256sum(other) != sha256sum(files["system"])
    a = build_report(read_system(files["system"]), inputs={"system": files["system"]},
                     options=ReportOptions(naive_budget_s=1e-3, figure_budget_s=1e-3))
    b = build_report(read_system(other), inputs={"system": other},
                     options=ReportOptions(naive_budget_s=1e-3, figure_budget_s=1e-3))
    assert a.inputs["files"][0]["sha256"] == sha256sum(files["system"])
    assert b.inputs["files"][0]["sha256"] == sha256sum(other)
    assert a.inputs["system_sha256"] == b.inputs["system_sha256"]
    assert re.fullmatch(r"[0-9a-f]{64}", a.inputs["system_sha256"])
    dom = Dom(render_report(a))
    assert dom.value("system-sha256") == a.inputs["system_sha256"]


def test_objects_without_files_say_so():
    net = load_example("path6")
    rep = build_report(net, retrofit_design(net).gains,
                       options=ReportOptions(naive_budget_s=1e-3, figure_budget_s=1e-3))
    st = rep.statuses["inputs"]
    assert st.kind == "partial"
    assert "the system was not read from a file" in st.reason
    assert "gains were given as a Python mapping" in st.reason
    assert rep.design("retrofit").synthesis_text == \
        "none: given by the caller as a mapping (no file)"


# ------------------------------------------------------------------ gains
def test_listed_gains_equal_the_gains_file(files, cli_reports):
    stored = json.loads(files["gains"].read_text(encoding="utf-8"))["gains"]
    dom = Dom(cli_reports["html"].read_text(encoding="utf-8"))
    # the given gains are listed once, for both designs that use them
    assert dom.matrices["conventional"] == stored
    assert dom.text_by_id["gains-table-conventional"] is not None
    md = cli_reports["md"].read_text(encoding="utf-8")
    rows = re.findall(r"^\| (s\d) \| (\d) x (\d) \| `(\[\[.*\]\])` \|$", md, re.M)
    given = {sid: json.loads(m) for sid, _, _, m in rows[:len(stored)]}
    assert given == stored
    for sid, n, l_, _ in rows[:len(stored)]:
        assert np.shape(stored[sid]) == (int(n), int(l_))


def test_designed_gains_are_listed_with_their_numbers():
    net = load_example("fragile3")
    rep = build_report(net)
    dom = Dom(render_report(rep))
    for name in ("conventional", "naive", "retrofit"):
        row = rep.design(name)
        if row.gains is None:
            continue
        listed = dom.matrices[name]
        for sid in net.ids:
            assert listed[sid] == np.asarray(row.gains[sid]).tolist()
    assert "zero" not in dom.matrices and "zero" in dom.value("gains-zero")


def test_large_network_caps_the_gains_and_says_where_they_are(tmp_path):
    net = radial_feeder(14, order=1)
    gains = retrofit_design(net).gains
    path = write_gains(tmp_path / "g.json", gains)
    rep = build_report(net, gains, inputs={"gains": path},
                       options=ReportOptions(naive_budget_s=1e-3, figure_budget_s=0.5))
    (table,) = rep.gains["tables"]
    assert table["designs"] == ["conventional", "retrofit"]
    assert [m["id"] for m in table["matrices"]] == list(net.ids[:12])
    assert "2 more subsystems" in table["omitted"]
    assert f"gains file g.json (SHA-256 {sha256sum(Path(path))})" in table["omitted"]
    assert rep.statuses["gains"].kind == "partial"
    dom = Dom(render_report(rep))
    stored = json.loads(Path(path).read_text(encoding="utf-8"))["gains"]
    assert dom.matrices["conventional"] == {k: stored[k] for k in net.ids[:12]}


# ---------------------------------------------------------------- versions
def test_versions_equal_importlib_metadata(cli_reports):
    dom = Dom(cli_reports["html"].read_text(encoding="utf-8"))
    expected = {"python": "{}.{}.{}".format(*__import__("sys").version_info[:3])}
    for name in VERSIONED:
        if name != "python":
            try:
                expected[name] = metadata.version(name)
            except metadata.PackageNotFoundError:
                expected[name] = "not installed"
    for name, v in expected.items():
        assert dom.value(f"version-{name}") == v, name
    assert expected["python"] == platform.python_version()
    md = cli_reports["md"].read_text(encoding="utf-8")
    for name, v in expected.items():
        assert re.search(rf"^\| {re.escape(name)} \| {re.escape(v)} \|$", md, re.M), name


# ----------------------------------------------------- statuses and notes
def _cases() -> dict[str, Any]:
    net = load_example("path6")
    return {
        "path6": (net, None),
        "path6-given": (net, retrofit_design(net, Q=2.0).gains),
        "illposed3": (load_example("illposed3"), None),
        "fragile3": (load_example("fragile3"), None),
    }


@pytest.fixture(scope="module")
def case_reports():
    return {k: build_report(net, g) for k, (net, g) in _cases().items()}


@pytest.mark.parametrize("case", list(_cases()))
def test_one_status_per_section_and_no_bad_notes(case, case_reports, tmp_path):
    rep = case_reports[case]
    html = render_report(rep)
    dom = Dom(html)
    assert list(rep.statuses) == list(SECTION_IDS)
    for sid in SECTION_IDS:
        statuses = dom.status_by_section[sid]
        assert len(statuses) == 1, (sid, statuses)
        text = " ".join(statuses[0].split())
        assert text.startswith("Status:") and len(text) > len("Status: complete — ") + 10
        assert rep.statuses[sid].reason in text
    assert rep.statuses["assumption1"].kind == rep.assumption1_verdict
    assert dom.value("a1-verdict") == rep.assumption1_verdict.upper()
    md_path = tmp_path / "r.md"
    from retro_lmi.reporting import write_report

    write_report(rep, md_path)
    md = md_path.read_text(encoding="utf-8")
    chunks = re.split(r'<a id="([a-z0-9]+)"></a>', md)
    sections = dict(zip(chunks[1::2], chunks[2::2], strict=True))
    for sid in SECTION_IDS:
        assert len(re.findall(r"^\*\*Status", sections[sid], re.M)) == 1, sid
    for text in (html, md):
        for bad in BAD_NOTES:
            assert bad not in text, (case, bad)
        assert "synthesis time | given" not in text and ">given<" not in text


def test_given_gains_synthesis_cell_names_the_file_and_its_hash(files, cli_reports):
    dom = Dom(cli_reports["html"].read_text(encoding="utf-8"))
    digest = sha256sum(files["gains"])
    for name in ("conventional", "retrofit"):
        assert dom.value(f"synthesis-{name}") == \
            f"none: read from the gains file gains.json (SHA-256 {digest})"


def _plant_abscissa(net: Any) -> float:
    """The full plant's spectral abscissa, from the model equations (Z = 0 here:
    A_cl = A + L M W)."""
    idx = {s.id: k for k, s in enumerate(net.subsystems)}
    n = np.cumsum([0] + [s.n for s in net.subsystems])
    A = np.zeros((n[-1], n[-1]))
    for k, s in enumerate(net.subsystems):
        assert not np.any(s.Z)
        A[n[k]:n[k + 1], n[k]:n[k + 1]] = s.A
    for (to, frm), M in net.couplings.items():
        i, j = idx[to], idx[frm]
        A[n[i]:n[i + 1], n[j]:n[j + 1]] += net[to].L @ M @ net[frm].W
    return float(np.linalg.eigvals(A).real.max())


def test_horizon_is_explained(case_reports):
    rep = case_reports["path6"]
    alpha = _plant_abscissa(load_example("path6"))
    want = 1.0 + min(max(6.0 / -alpha, 5.0), 40.0)
    assert math.isclose(rep.residuals["t_end"], want, rel_tol=1e-9)
    dom = Dom(render_report(rep))
    assert dom.value("residuals-horizon") == f"{want:.4g} s"
    reason = dom.value("horizon-reason")
    assert "6 time constants of the plant's slowest full-network mode" in reason
    assert f"{-alpha:.4g}" in reason and f"{6.0 / -alpha:.4g} s" in reason


# ------------------------------------------------------------ residual figure
def _legend_spy(monkeypatch) -> list[Any]:
    import retro_lmi.plotting as plotting

    figures: list[Any] = []
    original = plotting.plot_attack_residuals

    def spy(*args: Any, **kwargs: Any) -> Any:
        fig = original(*args, **kwargs)
        figures.append(fig)
        return fig

    monkeypatch.setattr(plotting, "plot_attack_residuals", spy)
    return figures


def _legends(fig: Any) -> list[tuple[str, set[str]]]:
    out = []
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        names = {t.get_text().removesuffix(" observer") for t in legend.get_texts()}
        out.append((ax.get_title().removeprefix("attack "),
                    {n for n in names if not n.startswith("threshold")}))
    return out


def test_residual_figure_shows_every_design_of_the_delay_table(monkeypatch):
    figures = _legend_spy(monkeypatch)
    rep = build_report(load_example("path6"))
    (fig,) = figures
    table = set(rep.residuals["designs"])
    assert table == {"zero", "conventional", "naive", "retrofit"}
    legends = _legends(fig)
    assert [t for t, _ in legends] == [r.attack for r in rep.residuals["rows"]]
    for _, names in legends:
        assert names == table
    assert rep.residuals["figure_reasons"] == [] and rep.residuals["left_out"] == {}


def test_residual_figure_says_why_a_design_is_left_out(monkeypatch):
    """A design whose residual cannot be normalised is not drawn, and the report says
    so, per attack, with the reason."""
    import retro_lmi.timedomain.detect as detect

    original = detect.residual_dc_gain

    def no_naive(sim: Any, attack: Any, *args: Any, **kwargs: Any) -> Any:
        if sim.design == "naive":
            raise BadInputError("design 'naive': no DC gain (test)")
        return original(sim, attack, *args, **kwargs)

    monkeypatch.setattr(detect, "residual_dc_gain", no_naive)
    figures = _legend_spy(monkeypatch)
    rep = build_report(load_example("fragile3"))
    (fig,) = figures
    table = set(rep.residuals["designs"])
    assert "naive" in table
    html = unescape(render_report(rep))
    for title, names in _legends(fig):
        assert names == table - {"naive"}
        sid = title.split(":")[0]
        assert (f"naive not drawn for the attack on {sid}: BadInputError: design 'naive': "
                "no DC gain (test)") in html
    assert rep.statuses["residuals"].kind == "partial"
    assert "naive not drawn" in rep.statuses["residuals"].reason


# ------------------------------------------------------------- certificate
def _audit() -> Any:
    try:
        from retro_lmi.auditor import audit
    except ImportError as exc:
        pytest.skip(f"retro_lmi.auditor is not importable yet (the lead's issue-20 work): {exc}")
    return audit


def test_certificate_is_written_hashed_and_audited(files, tmp_path):
    audit = _audit()
    cert = tmp_path / "cert.json"
    out = tmp_path / "r.html"
    rc, stdout, stderr = invoke("report", files["system"], "-o", out, "--certificate", cert)
    assert rc == 0, (stdout, stderr)
    data = json.loads(cert.read_text(encoding="utf-8"))
    assert data["format"] == "retro-lmi/certificate@1"
    result = audit(str(files["system"]), str(cert))
    dom = Dom(out.read_text(encoding="utf-8"))
    assert dom.value("certificate-path") == str(cert)
    assert dom.value("certificate-sha256") == sha256sum(cert)
    assert dom.value("certificate-audit").startswith(
        f"{result.status} (exit code {result.exit_code})")
    assert result.status == "valid" and result.exit_code == 0
    assert f"audited: {result.status}" in dom.value("assumption1-status")
    assert f"certificate {cert}" in stdout and "audit valid" in stdout


def test_certificate_option_is_validated(files, tmp_path):
    with pytest.raises(InvalidOptionError, match="certificate"):
        ReportOptions(certificate=3)  # type: ignore[arg-type]
    with pytest.raises(InvalidOptionError, match="certificate"):
        ReportOptions(certificate="")
    rc, stdout, stderr = invoke("report", files["system"], "-o", tmp_path / "r.html",
                                "--certificate", tmp_path / "missing" / "c.json")
    assert rc == 2 and "--certificate" in stderr, (stdout, stderr)
    assert not (tmp_path / "r.html").exists()


def test_without_certificate_the_section_says_how_to_get_one(cli_reports):
    dom = Dom(cli_reports["html"].read_text(encoding="utf-8"))
    text = dom.value("certificate-path")
    assert text.startswith("none written: no certificate file was asked for")
    assert "--certificate FILE" in text


def test_certificate_not_written_is_said_and_exits_2(files, tmp_path, monkeypatch):
    """As ``retro-lmi check --certificate``: a certificate that cannot be written is
    named (report and stderr), the verdict stands, exit 2."""
    _audit()
    import retro_lmi.evidence as evidence

    why = "the certificate would list more than 2,000,000 enumerated sub-networks (test)"
    monkeypatch.setattr(evidence, "write_certificate", _raise_invalid(why))
    cert, out = tmp_path / "c.json", tmp_path / "r.html"
    rc, stdout, stderr = invoke("report", files["system"], "-o", out, "--certificate", cert)
    assert rc == 2, (stdout, stderr)
    assert f"--certificate {cert}: not written: {why}" in stderr
    assert out.is_file() and not cert.exists()
    dom = Dom(out.read_text(encoding="utf-8"))
    assert dom.value("certificate-path") == f"not written to {cert} (see the status above)"
    status = dom.value("assumption1-status")
    assert "HOLDS" in status and f"certificate c.json not written: {why}" in status


def _raise_invalid(message: str) -> Any:
    def f(*args: Any, **kwargs: Any) -> Any:
        raise InvalidOptionError(message)
    return f


def test_no_figure_panel_is_explained():
    """An unstable plant: no residual can be normalised, so there is no figure; the
    section is partial and says why for each attack."""
    from retro_lmi.system import Network, Subsystem

    net = Network([Subsystem("a", [[1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]]),
                   Subsystem("b", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])],
                  name="unstable plant")
    rep = build_report(net)
    assert "residuals" not in rep.figures and rep.residuals["rows"]
    st = rep.statuses["residuals"]
    assert st.kind == "partial" and "no figure panel for the attacks on a, b" in st.reason
    html = unescape(render_report(rep))
    for sid in ("a", "b"):
        assert f"Not in the figure: no panel for the attack on {sid}" in html
    assert "fixed 10 s" in rep.residuals["horizon_reason"]
