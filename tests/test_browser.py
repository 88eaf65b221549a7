"""The HTML report in a real browser: headless Chromium renders it offline, with no
console errors, all sections in the DOM and every embedded figure decoded.

Three Chromium runs, started concurrently (each with its own profile directory):

1. ``--screenshot`` of the report: the PNG must exist and not be blank;
2. ``--dump-dom`` with console logging on stderr: the DOM must hold the six sections
   and the images, and stderr no console message from the page (the report has no
   scripts, so any console line is an error such as a blocked resource);
3. ``--dump-dom`` of a small harness page that loads the report in an iframe and
   writes each image's decoded size into its own DOM.

A negative control (a page with a script error) checks that the console check would
see an error. Skipped when ``/usr/bin/chromium`` is not installed.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from retro_lmi.io import load_example
from retro_lmi.reporting import SECTION_IDS, build_report, write_report

CHROMIUM = Path("/usr/bin/chromium")
TIMEOUT_S = 60
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
CONSOLE = re.compile(r"Uncaught|ERROR:CONSOLE|:CONSOLE\(|:CONSOLE:")

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(),
                                reason="chromium not installed: apt-get install chromium")

HARNESS = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>harness</title></head><body>
<iframe id="f" src="report.html" width="1280" height="2000"></iframe>
<pre id="out">pending</pre>
<script>
window.addEventListener("load", function () {
  var d = document.getElementById("f").contentDocument;
  var imgs = Array.prototype.slice.call(d.images);
  document.getElementById("out").textContent = "IMAGES=" + JSON.stringify(imgs.map(
    function (i) { return [i.complete, i.naturalWidth, i.naturalHeight]; })) + "=END";
});
</script></body></html>
"""

BAD_PAGE = """<!DOCTYPE html><html><body><p>negative control</p>
<script>undefinedFunction();</script></body></html>
"""


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


def _start(tmp: Path, name: str, *args: str) -> subprocess.Popen[str]:
    profile = tmp / f"profile-{name}"
    profile.mkdir()
    return subprocess.Popen(
        [str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp)


def _finish(proc: subprocess.Popen[str]) -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"chromium did not finish in {TIMEOUT_S} s: {err[-2000:]}")
    assert proc.returncode == 0, err[-2000:]
    return out, err


def _console_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if CONSOLE.search(line)]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("browser")
    rep = build_report(load_example("path6"), command="test_browser")
    (report,) = write_report(rep, tmp / "report.html")
    (tmp / "harness.html").write_text(HARNESS, encoding="utf-8")
    (tmp / "bad.html").write_text(BAD_PAGE, encoding="utf-8")
    shot = tmp / "shot.png"
    logging = ["--enable-logging=stderr", "--v=0"]
    procs = {
        "shot": _start(tmp, "shot", f"--screenshot={shot}", "--window-size=1280,2000",
                       report.as_uri()),
        "dom": _start(tmp, "dom", *logging, "--dump-dom", report.as_uri()),
        "harness": _start(tmp, "harness", *logging, "--allow-file-access-from-files",
                          "--dump-dom", (tmp / "harness.html").as_uri()),
        "bad": _start(tmp, "bad", *logging, "--dump-dom", (tmp / "bad.html").as_uri()),
    }
    results = {k: _finish(p) for k, p in procs.items()}
    yield {"report": rep, "path": report, "shot": shot, "results": results, "tmp": tmp}
    shutil.rmtree(tmp, ignore_errors=True)


def test_screenshot_is_not_blank(rendered):
    shot = rendered["shot"]
    assert shot.is_file() and shot.stat().st_size > 10_000
    assert _png_size(shot.read_bytes()) == (1280, 2000)
    from matplotlib.image import imread

    img = np.asarray(imread(shot), dtype=float)[..., :3]
    assert img.shape[:2] == (2000, 1280)
    assert float(img.var()) > 1e-3, "blank screenshot"
    # not a single colour: text and figures give many distinct grey levels
    assert np.unique(np.round(img.mean(axis=2) * 255)).size > 50
    # the page background is white and content covers a good part of it
    dark = np.mean(img.mean(axis=2) < 0.9)
    assert 0.01 < dark < 0.9


def test_dom_has_sections_and_images_and_no_console_errors(rendered):
    dom, err = rendered["results"]["dom"]
    for sid in SECTION_IDS:
        assert re.search(rf'<section id="{sid}">\s*<h2>', dom), sid
    n_figures = len(rendered["report"].figures)
    assert n_figures == 3
    assert len(re.findall(r"<img\b", dom)) == n_figures
    assert len(re.findall(r'<img[^>]+src="data:image/png;base64,', dom)) == n_figures
    assert _console_lines(err) == [], _console_lines(err)
    # the summary line and each design's status sentence are in the rendered DOM
    rep = rendered["report"]
    assert re.search(r'<span id="summary">\s*' + re.escape(rep.summary()), dom)
    for d in rep.designs:
        assert re.search(rf'id="status-{d.name}">{re.escape(d.status_text)}<', dom), d.name


def test_images_decode_in_the_browser(rendered):
    dom, err = rendered["results"]["harness"]
    m = re.search(r"IMAGES=(.*?)=END", dom)
    assert m, dom[-2000:]
    decoded = json.loads(m.group(1))
    sizes = [_png_size(png) for png in rendered["report"].figures.values()]
    assert decoded == [[True, w, h] for w, h in sizes]
    assert _console_lines(err) == [], _console_lines(err)


def test_console_check_sees_script_errors(rendered):
    """Negative control: the same check flags an uncaught error on a bad page."""
    _, err = rendered["results"]["bad"]
    lines = _console_lines(err)
    assert any("Uncaught" in line and "undefinedFunction" in line for line in lines), err


# ------------------------------------------------- the sections one signs (issue 20)
#: The sections that make a report signable, and the ids each must hold in the DOM.
SIGNABLE = {
    "inputs": ["inputs-status", "inputs-table", "sha256-system", "sha256-gains",
               "system-sha256"],
    "assumption1": ["assumption1-status", "a1-verdict", "certificate-path"],
    "gains": ["gains-status", "gains-table-conventional", "gains-naive"],
    "provenance": ["provenance-status", "versions-table", "version-retro_lmi",
                   "version-python", "version-python-flint"],
}


def _sections_page(report_html: str) -> str:
    """The report's head and its signable sections only (as the report renders them)."""
    head = report_html[:report_html.index("<body>") + len("<body>")]
    parts = [re.search(rf'<section id="{sid}">.*?</section>', report_html, re.S)
             for sid in SIGNABLE]
    assert all(parts)
    return head + "\n".join(p.group(0) for p in parts if p) + "\n</body></html>\n"


@pytest.fixture(scope="module")
def signable(tmp_path_factory):
    from retro_lmi.io import write_gains, write_system
    from retro_lmi.observers.designs import retrofit_design
    from retro_lmi.reporting import ReportOptions

    tmp = tmp_path_factory.mktemp("signable")
    net = load_example("path6")
    system = write_system(tmp / "path6.json", net)
    gains = write_gains(tmp / "gains.json", retrofit_design(net, Q=2.0).gains)
    try:
        import retro_lmi.auditor  # noqa: F401
        cert = tmp / "cert.json"
    except ImportError:  # the lead's audit module is not there yet
        cert = None
    rep = build_report(net, retrofit_design(net, Q=2.0).gains, command="test_browser",
                       inputs={"system": system, "gains": gains},
                       options=ReportOptions(certificate=cert, figure_budget_s=5))
    (report,) = write_report(rep, tmp / "report.html")
    page = tmp / "sections.html"
    page.write_text(_sections_page(report.read_text(encoding="utf-8")), encoding="utf-8")
    shot = tmp / "sections.png"
    procs = {
        "shot": _start(tmp, "shot", f"--screenshot={shot}", "--window-size=1280,2400",
                       page.as_uri()),
        "dom": _start(tmp, "dom", "--enable-logging=stderr", "--v=0", "--dump-dom",
                      report.as_uri()),
    }
    results = {k: _finish(p) for k, p in procs.items()}
    yield {"report": rep, "shot": shot, "results": results, "certificate": cert}
    shutil.rmtree(tmp, ignore_errors=True)


def test_signable_sections_are_in_the_dom(signable):
    dom, err = signable["results"]["dom"]
    rep = signable["report"]
    for sid, ids in SIGNABLE.items():
        assert re.search(rf'<section id="{sid}">\s*<h2>', dom), sid
        for ident in ids:
            assert f'id="{ident}"' in dom, ident
        # one status per section, the one the report computed
        section = re.search(rf'<section id="{sid}">.*?</section>', dom, re.S)
        assert section and section.group(0).count('class="section-status') == 1, sid
    for f in rep.inputs["files"]:
        assert f'id="sha256-{f["role"]}">{f["sha256"]}<' in dom
    if signable["certificate"] is not None:
        assert f'id="certificate-sha256">{rep.certificate["sha256"]}<' in dom
        assert 'id="certificate-audit"' in dom
    assert _console_lines(err) == [], _console_lines(err)


def test_signable_sections_screenshot_is_not_blank(signable):
    shot = signable["shot"]
    assert shot.is_file() and shot.stat().st_size > 10_000
    assert _png_size(shot.read_bytes()) == (1280, 2400)
    from matplotlib.image import imread

    img = np.asarray(imread(shot), dtype=float)[..., :3]
    grey = img.mean(axis=2)
    assert float(img.var()) > 1e-3, "blank screenshot"
    assert np.unique(np.round(grey * 255)).size > 50
    # text in the upper part (the inputs and Assumption 1 tables), not one colour
    top = grey[:800]
    assert 0.01 < float(np.mean(top < 0.9)) < 0.9
