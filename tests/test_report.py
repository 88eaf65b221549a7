"""``retro_lmi.reporting`` and ``retro-lmi report``: structure of the self-contained HTML,
embedded figures, Markdown output, atomic writes, agreement of the reported numbers
with independent checks, and the command's exit codes.

The HTML is parsed with the standard library's ``html.parser``; the Assumption 1
numbers are compared with a brute-force enumeration over all ``2^N - 1`` subsets run
here (``check_brute_force``), and the design rows with properties that must hold
(the retrofit spectrum theorem), not with numbers copied from the code under test.
"""

from __future__ import annotations

import base64
import itertools
import json
import math
import os
import re
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke
from typer.testing import CliRunner

import retro_lmi.cli  # noqa: F401 - registers the report command
from retro_lmi.generators import radial_feeder
from retro_lmi.io import example_names, load_example, write_gains, write_system
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.reporting import (
    CONVENTIONAL_SECONDS_PER_NNZ2,
    EIG_SECONDS_PER_CUBE,
    NAIVE_SECONDS_PER_ENTRY,
    NAIVE_SECONDS_PER_LMI,
    SECONDS_PER_SUBSET,
    SECTION_IDS,
    STATUS_KINDS,
    Report,
    ReportOptions,
    build_report,
    predict_naive_seconds,
    render_report,
    write_report,
)
from retro_lmi.reporting.cost import VERIFY_FACTOR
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


# ------------------------------------------------- independent enumeration
@dataclass
class Expected:
    """What an independent enumeration of all ``2^N - 1`` sub-networks says."""

    status: str
    text: str
    n_unstable: int
    n_ill_posed: int
    n_well_posed: int
    worst: float
    unstable: list[tuple[str, ...]]


def _blkdiag(mats: list[np.ndarray]) -> np.ndarray:
    rows = sum(m.shape[0] for m in mats)
    cols = sum(m.shape[1] for m in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for m in mats:
        out[r:r + m.shape[0], c:c + m.shape[1]] = m
        r, c = r + m.shape[0], c + m.shape[1]
    return out


def independent_status(net: Any, gains: Any, kind: str) -> Expected:
    """Status of an observer from the model equations, sub-network by sub-network.

    For every subset ``I``: ``Phi = I - Z_I M_II`` (ill-posed when numerically
    singular), ``A_cl = A_I + L_I M_II Phi^-1 W_I``, ``C_cl = C_I + E_I M_II Phi^-1 W_I``;
    eq. 2 error matrix ``A_cl + H_I C_cl`` (``H = 0``: the plant), eq. 6 spectrum
    ``spec A_cl U spec(A_i + H_i C_i)`` (the paper's theorem). Eigenvalues are taken on
    the diagonal blocks of the strongly connected components of the coupling graph on
    ``I`` (small blocks, no non-normal whole matrix). Asserts that no abscissa is near 0
    and no ``Phi`` near singular, so that the expected answer is unambiguous.
    """
    import networkx as nx

    subs = net.subsystems
    index = {s.id: k for k, s in enumerate(subs)}
    n_un = n_ill = n_ok = 0
    worst = -math.inf
    unstable = []
    for size in range(1, net.N + 1):
        for members in itertools.combinations(range(net.N), size):
            ss = [subs[k] for k in members]
            pos = {k: r for r, k in enumerate(members)}
            p_off = np.cumsum([0] + [s.p for s in ss])
            q_off = np.cumsum([0] + [s.q for s in ss])
            M = np.zeros((p_off[-1], q_off[-1]))
            for (to, frm), Mij in net.couplings.items():
                i, j = index[to], index[frm]
                if i in pos and j in pos:
                    a, b = pos[i], pos[j]
                    M[p_off[a]:p_off[a + 1], q_off[b]:q_off[b + 1]] = Mij
            A, L, W, C, Z, E = (_blkdiag([getattr(s, x) for s in ss])
                                for x in ("A", "L", "W", "C", "Z", "E"))
            Phi = np.eye(Z.shape[0]) - Z @ M
            if Phi.size:
                cond = np.linalg.cond(Phi)
                assert not 1e6 < cond < 1e12, (members, cond)
                if cond >= 1e12:
                    n_ill += 1
                    continue
            X = np.linalg.solve(Phi, W) if Phi.size else np.zeros((0, A.shape[0]))
            Acl, Ccl = A + L @ M @ X, C + E @ M @ X
            H = _blkdiag([np.asarray(gains[s.id], dtype=float) for s in ss]) \
                if gains is not None else np.zeros((A.shape[0], C.shape[0]))
            err = Acl + H @ Ccl if kind == "eq2" else Acl
            n_off = np.cumsum([0] + [s.n for s in ss])
            g = net.graph.subgraph(members)
            alpha = -math.inf
            for comp in nx.strongly_connected_components(g):
                idx = np.concatenate([np.arange(n_off[pos[k]], n_off[pos[k] + 1])
                                      for k in sorted(comp)])
                if idx.size:
                    alpha = max(alpha, float(np.linalg.eigvals(
                        err[np.ix_(idx, idx)]).real.max()))
            if kind == "retrofit":
                for s in ss:
                    loc = s.A + np.asarray(gains[s.id]) @ s.C
                    alpha = max(alpha, float(np.linalg.eigvals(loc).real.max()))
            assert abs(alpha) > 1e-6, (members, alpha)
            n_ok += 1
            worst = max(worst, alpha)
            if alpha > 0:
                n_un += 1
                unstable.append(tuple(subs[k].id for k in members))
    if n_un:
        status, text = "unstable", f"unstable on {n_un:,} of {n_ok:,} sub-networks"
    else:
        status, text = "stable", f"stable on all {n_ok:,} checked sub-networks"
    if n_ill:
        text += (f"; {n_ill:,} ill-posed sub-network{'s' if n_ill > 1 else ''} "
                 "(I - Z M singular: no error dynamics)")
    return Expected(status, text, n_un, n_ill, n_ok, worst, unstable)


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
    """One status per design, the right one: the status sentence of every verified row
    is the one an independent enumeration of the sub-networks gives, and the table, the
    summary line and the JSON show the same sentence."""
    rep = reports[case]
    net = _network(case)
    assert [d.name for d in rep.designs] == ["zero", "conventional", "naive", "retrofit"]
    page = Page(html_files[case].read_text(encoding="utf-8"))
    as_json = json.loads(json.dumps(rep.to_dict()))
    for k, d in enumerate(rep.designs):
        assert "design-" + d.name in page.ids()
        assert d.status in STATUS_KINDS
        if d.status in ("failed", "skipped"):
            assert d.message and d.status_text == f"{d.status}: {d.message}"
        else:
            kind = "retrofit" if d.name == "retrofit" else "eq2"
            want = independent_status(net, d.gains, kind)
            assert d.status == want.status, (d.name, want)
            assert d.status_text == want.text, (d.name, want)
            assert d.n_unstable == want.n_unstable
            assert d.n_ill_posed == want.n_ill_posed
        assert page.value(f"status-{d.name}") == d.status_text
        assert f"{d.name}: {d.status_text}" in page.value("summary")
        assert as_json["designs"][k]["status_text"] == d.status_text
        assert as_json["designs"][k]["status"] == d.status
    assert as_json["summary"] == rep.summary() == page.value("summary")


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
    assert zero.status == retro.status == ("stable" if plant.n_unstable == 0 else "unstable")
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
    assert naive.status_text.startswith("failed: IllPosedError: ")
    page = Page(html_files["illposed3"].read_text(encoding="utf-8"))
    assert page.value("status-naive") == naive.status_text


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


def test_fragile3_unstable_designs_are_not_ok(tmp_path):
    """Finding 5: ``report --example fragile3`` said "ok" for the zero and retrofit
    observers, which are unstable on one sub-network ({s1, s2}: A_cl has the eigenvalue
    +1). Table, summary line and JSON now say so, with the count an independent
    enumeration finds."""
    net = load_example("fragile3")
    out = tmp_path / "r.html"
    rc, stdout, stderr = invoke("report", "--example", "fragile3", "-o", out)
    assert rc == 0, (stdout, stderr)
    rep = build_report(net)
    page = Page(out.read_text(encoding="utf-8"))
    as_json = json.loads(json.dumps(rep.to_dict()))
    for name in ("zero", "retrofit", "conventional", "naive"):
        row = rep.design(name)
        want = independent_status(net, row.gains, "retrofit" if name == "retrofit" else "eq2")
        if name in ("zero", "retrofit"):
            assert want.unstable == [("s1", "s2")] and want.n_well_posed == 7
            assert want.text == "unstable on 1 of 7 sub-networks"
            assert row.worst_subset == ["s1", "s2"]
            assert math.isclose(row.worst_abscissa, want.worst, rel_tol=1e-9)
        else:
            assert want.text == "stable on all 7 checked sub-networks"
        assert row.status == want.status and row.status_text == want.text
        assert page.value(f"status-{name}") == want.text
        assert f"{name}: {want.text}" in stdout
        assert f"{name}: {want.text}" in page.value("summary")
        (js,) = [d for d in as_json["designs"] if d["design"] == name]
        assert js["status"] == want.status and js["status_text"] == want.text
        assert js["n_unstable"] == want.n_unstable
    assert " ok" not in stdout and "ok;" not in stdout
    assert "Assumption 1 fails" in stdout


def test_ill_posed_sub_networks_are_named_in_the_status(reports, html_files):
    """illposed3: two sub-networks have a singular I - Z M; no design is "stable" without
    saying so."""
    net = load_example("illposed3")
    rep = reports["illposed3"]
    for name in ("zero", "conventional", "retrofit"):
        row = rep.design(name)
        want = independent_status(net, row.gains, "retrofit" if name == "retrofit" else "eq2")
        assert want.n_ill_posed == 2 and row.n_ill_posed == 2
        assert row.status_text == want.text
        assert row.status_text.endswith(
            "; 2 ill-posed sub-networks (I - Z M singular: no error dynamics)")
    assert len(rep.verification["ill_posed_subsets"]) == 2


def _raise(exc: BaseException) -> Any:
    def f(*args: Any, **kwargs: Any) -> Any:
        raise exc
    return f


@pytest.mark.parametrize("target", [
    "retro_lmi.observers.designs.conventional_design",
    "retro_lmi.observers.designs.retrofit_design",
    "retro_lmi.verification.verify_gains",
    "retro_lmi.reporting.spectra.error_eigs",
    "retro_lmi.timedomain.detect.residual_dc_gain",
])
def test_a_bug_propagates_instead_of_becoming_a_row(target, monkeypatch):
    """Finding 9: six ``except Exception`` turned any bug (here an IndexError) into a
    "failed" row or a note. Now it propagates."""
    monkeypatch.setattr(target, _raise(IndexError("index 3 is out of bounds")))
    with pytest.raises(IndexError, match="out of bounds"):
        build_report(load_example("fragile3"))


def test_a_bug_is_exit_4_and_writes_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr("retro_lmi.observers.designs.conventional_design",
                        _raise(np.linalg.LinAlgError("Singular matrix")))
    rc, stdout, stderr = invoke("report", "--example", "fragile3", "-o", tmp_path / "r.html")
    assert rc == 4, (stdout, stderr)
    assert "internal error: LinAlgError: Singular matrix" in stderr
    assert not list(tmp_path.iterdir())


def test_an_infeasible_design_is_a_failed_row(monkeypatch, tmp_path):
    from retro_lmi.exceptions import InfeasibleError

    monkeypatch.setattr("retro_lmi.observers.designs.conventional_design",
                        _raise(InfeasibleError("structured LMI infeasible (CLARABEL)")))
    rep = build_report(load_example("path6"))
    conv = rep.design("conventional")
    assert conv.status == "failed" and conv.gains is None
    assert conv.status_text == "failed: InfeasibleError: structured LMI infeasible (CLARABEL)"
    assert f"conventional: {conv.status_text}" in rep.summary()
    assert "conventional" not in rep.residuals["designs"]
    assert any(n.startswith("conventional: no gains (failed: ") for n in rep.spectra["notes"])
    html = render_report(rep)
    assert conv.status_text in Page(html).value("status-conventional")
    # the report is written (exit 0); --strict says a design failed (exit 1)
    rc, stdout, stderr = invoke("report", "--example", "path6", "-o", tmp_path / "a.html")
    assert rc == 0 and "conventional: failed: InfeasibleError" in stdout, (stdout, stderr)
    rc, stdout, stderr = invoke("report", "--example", "path6", "-o", tmp_path / "b.html",
                                "--strict")
    assert rc == 1 and (tmp_path / "b.html").is_file(), (stdout, stderr)


def test_naive_skipped_with_its_predicted_time(monkeypatch):
    """The naive design runs only where its predicted time fits the budget."""
    net = load_example("path6")
    monkeypatch.setattr("retro_lmi.observers.designs.naive_design",
                        _raise(AssertionError("naive design run despite the budget")))
    # the prediction, from an enumeration of the 63 LMIs and their sizes
    squares = sum(sum(net.subsystems[k].n for k in sub) ** 2
                  for r in range(1, 7) for sub in itertools.combinations(range(6), r))
    predicted = NAIVE_SECONDS_PER_LMI * 63 + NAIVE_SECONDS_PER_ENTRY * squares
    assert math.isclose(predict_naive_seconds(net), predicted, rel_tol=1e-12)
    rep = build_report(net, options=ReportOptions(naive_budget_s=0.01))
    naive = rep.design("naive")
    assert naive.status == "skipped" and naive.gains is None
    assert naive.status_text == (f"skipped: 2^N - 1 = 63 LMIs: predicted {predicted:.3g} s "
                                 "> budget 0.01 s (raise --naive-budget "
                                 "(ReportOptions.naive_budget_s) to run it)")
    assert naive.predicted_seconds == predicted
    assert rep.to_dict()["designs"][2]["status_text"] == naive.status_text


def test_large_network_skips_naive_and_caps_spectra():
    """N = 12: the naive design's 4,095 LMIs are predicted over 30 s; a complete graph
    has 2,047 strongly connected sub-networks, more than the spectra plot."""
    import networkx as nx

    from retro_lmi.generators import random_network

    rep = build_report(radial_feeder(12, order=1), options=ReportOptions(figure_budget_s=5))
    naive = rep.design("naive")
    assert naive.status == "skipped" and "4,095 LMIs: predicted 64.5 s > budget 30 s" \
        in naive.message
    net = random_network(nx.complete_graph(11), order=1, coupling=0.05, seed=3)
    rep = build_report(net, options=ReportOptions(naive_budget_s=1))
    assert rep.spectra["capped"] and rep.spectra["subsets_plotted"] == 2000
    assert rep.spectra["subsets_family"] == 2 ** 11 - 1
    assert any("capped" in n for n in rep.spectra["notes"])
    assert len(rep.residuals["rows"]) == 6
    html = render_report(rep)
    assert "2,047 LMIs" in html and "capped" in html


def test_time_bounds_skip_with_the_prediction(monkeypatch):
    """Tiny budgets: the verification, the spectra and the residuals are skipped with the
    predicted time instead of run."""
    net = load_example("path6")
    monkeypatch.setattr("retro_lmi.verification.verify_gains",
                        _raise(AssertionError("verification run despite the budget")))
    rep = build_report(net, options=ReportOptions(budget_s=1e-4, figure_budget_s=3e-4,
                                                  naive_budget_s=1e-4))
    for row in rep.designs:
        assert row.status == "skipped"
    # the conventional LMI: nonzeros of the closed-loop pattern, from the couplings
    nnz = sum(s.n ** 2 for s in net.subsystems) + sum(
        net[to].n * net[frm].n for (to, frm), M in net.couplings.items() if np.any(M))
    assert nnz == 6 * 4 + 10 * 4
    assert rep.design("conventional").message == (
        f"one LMI of 12 states: predicted {CONVENTIONAL_SECONDS_PER_NNZ2 * nnz ** 2:.3g} s "
        "> budget 0.0001 s (raise --budget (ReportOptions.budget_s) to run it)")
    zero = rep.design("zero")
    cubes = sum(float(sum(net.subsystems[k].n for k in sub)) ** 3
                for r in range(1, 7) for sub in itertools.combinations(range(6), r))
    assert zero.message.startswith("verification over 63 sub-networks: predicted ")
    predicted = SECONDS_PER_SUBSET * 63 + EIG_SECONDS_PER_CUBE * VERIFY_FACTOR["zero"] * cubes
    assert f"{predicted:.3g} s > budget 0.0001 s" in zero.message
    assert rep.residuals["rows"] == []
    assert any(n.startswith("time bound: attacks on 0 of 6 subsystems; one attack on every "
                            "design: predicted ") for n in rep.residuals["limits"])
    # spectra: the smallest sub-networks, as many as fit 0.3 ms (5 panels x 5e-5 s each)
    assert 0 < rep.spectra["subsets_plotted"] <= 3 < rep.spectra["subsets_family"]
    assert any(n.startswith("time bound") for n in rep.spectra["notes"])
    assert "time bound" in render_report(rep)


def test_unstable_plant_has_no_dc_gain_rows():
    """An unstable full plant: every design's residual row says there is no DC gain
    (decided before simulating), and the statuses agree with the enumeration."""
    from retro_lmi.system import Network, Subsystem

    net = Network([Subsystem("a", [[1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]]),
                   Subsystem("b", [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])],
                  name="unstable plant")
    rep = build_report(net)
    for row in rep.designs:
        want = independent_status(net, row.gains,
                                  "retrofit" if row.name == "retrofit" else "eq2")
        assert row.status_text == want.text
    assert rep.design("zero").status_text == "unstable on 2 of 3 sub-networks"
    assert rep.design("conventional").status_text == "stable on all 3 checked sub-networks"
    assert [r.subsystem for r in rep.residuals["rows"]] == ["a", "b"]
    for r in rep.residuals["rows"]:
        assert set(r.errors) == set(rep.residuals["designs"])
        assert all(e == "no DC gain: the full network's plant is unstable (abscissa 1)"
                   for e in r.errors.values())
    render_report(rep)


def test_no_dc_gain_answer_is_a_residual_error(monkeypatch):
    """residual_dc_gain's own "no DC gain" answer (a BadInputError) is shown in the
    row; the report is still built."""
    from retro_lmi.exceptions import BadInputError

    monkeypatch.setattr("retro_lmi.timedomain.detect.residual_dc_gain", _raise(BadInputError(
        "design 'zero': the joint plant + observer system cannot be shown stable")))
    rep = build_report(load_example("fragile3"))
    for r in rep.residuals["rows"]:
        assert r.errors and all(e.startswith("BadInputError: design 'zero'")
                                for e in r.errors.values())
        assert all(v is None for v in r.delay.values())


@pytest.mark.parametrize("field", ["naive_budget_s", "budget_s", "figure_budget_s"])
@pytest.mark.parametrize("value", [0, -1.0, math.nan, math.inf, True, "30"])
def test_report_options_are_validated(field, value):
    from retro_lmi.exceptions import InvalidOptionError

    with pytest.raises(InvalidOptionError, match=field):
        ReportOptions(**{field: value})


def test_strict_exit_status():
    from dataclasses import replace

    from retro_lmi.cli.report import strict_exit_status

    net = load_example("path6")
    rep = build_report(net, options=ReportOptions(naive_budget_s=1e-3))
    assert [d.status for d in rep.designs] == ["stable", "stable", "skipped", "stable"]
    assert strict_exit_status(rep) == 0  # a skipped design does not count
    rows = [replace(d) for d in rep.designs]
    rows[1].status, rows[1].n_undecided = "undecided", 2
    assert rows[1].status_text == "undecided on 2 sub-networks"
    assert strict_exit_status(replace(rep, designs=rows)) == 3
    rows[3].status, rows[3].n_unstable = "unstable", 1
    assert strict_exit_status(replace(rep, designs=rows)) == 1
    rows = [replace(d) for d in rep.designs]
    rows[0].n_ill_posed = 1
    assert strict_exit_status(replace(rep, designs=rows)) == 1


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
    assert "## 3. Assumption 1" in text and "data:image" not in text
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


@pytest.mark.parametrize("name,fmt,match", [
    ("r.pdf", None, r"suffix '\.pdf'"),
    ("r.md", "html", r"is a Markdown file name but format is html"),
    ("r.html", "md", r"is an HTML file name but format is md"),
    ("r", "html", r"no suffix"),
])
def test_suffix_and_format_must_agree(name, fmt, match, reports, tmp_path):
    from retro_lmi.exceptions import InvalidOptionError

    with pytest.raises(InvalidOptionError, match=match):
        write_report(reports["fragile3"], tmp_path / name, format=fmt)
    assert not list(tmp_path.iterdir())


def test_suffixes_give_the_format(reports, tmp_path):
    for name, head in (("a.htm", "<!DOCTYPE html>"), ("b.HTML", "<!DOCTYPE html>"),
                       ("c.markdown", "# retro_lmi report"), ("d.md", "# retro_lmi report")):
        write_report(reports["fragile3"], tmp_path / name)
        assert (tmp_path / name).read_text(encoding="utf-8").startswith(head), name


def test_write_errors_name_the_users_path(reports, tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match=r"folder .*nope does not exist"):
        write_report(reports["fragile3"], tmp_path / "nope" / "r.html")
    assert not (tmp_path / "nope").exists()  # no silent mkdir

    def full(*args: Any, **kwargs: Any) -> Any:
        raise OSError(28, "No space left on device", str(tmp_path / ".r.html.x1y2.tmp"))

    monkeypatch.setattr("tempfile.mkstemp", full)
    with pytest.raises(OSError) as info:
        write_report(reports["fragile3"], tmp_path / "r.html")
    # the one writer of the package (retro_lmi.io.write_atomic): same class and errno,
    # a message naming the user's path
    assert str(info.value) == f"cannot write {tmp_path / 'r.html'}: No space left on device"
    assert info.value.errno == 28
    assert ".tmp" not in str(info.value)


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
    (["--example", "path6", "-o", "{tmp}"], r"-o: cannot write .*: it is a folder"),
    # finding 8: -o r.pdf wrote HTML, -o x.md --format html wrote HTML into x.md
    (["--example", "path6", "-o", "{tmp}/r.pdf"],
     r"-o .*r\.pdf: suffix '\.pdf'; a report is \.html"),
    (["--example", "path6", "-o", "{tmp}/report"], r"-o .*report: no suffix"),
    (["--example", "path6", "-o", "{tmp}/x.md", "--format", "html"],
     r"-o .*x\.md is a Markdown file name but --format is html: give a \.html file or "
     r"--format md"),
    (["--example", "path6", "-o", "{tmp}/x.html", "--format", "md"],
     r"-o .*x\.html is an HTML file name but --format is md"),
    (["--example", "path6", "-o", "{tmp}/r.pdf", "--format", "html"], r"suffix '\.pdf'"),
    (["--example", "path6", "-o", "{tmp}/missing/r.html"], r"folder .*missing does not exist"),
    (["--example", "path6", "-o", "{tmp}/r.html", "--naive-budget", "0"],
     r"--naive-budget 0.0: must be a finite number > 0"),
    (["--example", "path6", "-o", "{tmp}/r.html", "--budget", "nan"], r"--budget nan"),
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
