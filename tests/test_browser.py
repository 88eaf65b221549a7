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
from retro_lmi.report import SECTION_IDS, build_report, write_report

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
