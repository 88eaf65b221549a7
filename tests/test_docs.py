"""The documentation: the MkDocs site builds with ``--strict`` and every code block runs.

Code blocks of ``docs/pages/**/*.md`` (fenced with three backticks or tildes, also when
indented), by language:

* ``python``: executed in one namespace per page, in order, with the working directory
  a fresh temporary directory (the page's directory);
* ``console`` / ``bash``: every line starting with ``$ `` is a shell command (a trailing
  ``\\`` continues it on the next line), run with bash (``pipefail``) in the page's
  directory, the virtual environment's ``bin`` first on ``PATH`` and ``MPLBACKEND=Agg``.
  A command must exit with status 0, or with ``N`` when it ends in ``# exit N``. The
  other lines of the block are the output shown to the reader: each must match, in
  order, a line of the command's output (stdout and stderr together; runs of
  whitespace compare equal, ``...`` matches any text);
* ``json``: parsed; ``retro-lmi/system@1`` and ``retro-lmi/gains@1`` documents are
  read with the package's own readers (gains against the page's last system) and
  ``retro-lmi/checkpoint@1`` documents are checked for their keys;
* ``text``: plain-text illustrations, not run, except after the output marker below
  (mathematics is written as ``$...$`` / ``$$...$$``, rendered by MathJax);

Any other language (or none) fails the test. Markers, on the line just before a fence:

* ``<!-- docs-test: skip -->``: the block is not run. Reserved for the README's set-up
  commands, which create a virtual environment and reinstall the package: such a block
  must contain ``pip install`` and be copied verbatim from README.md;
* ``<!-- docs-test: file NAME -->``: the block's text is also written to ``NAME`` in the
  page's directory, so that later blocks can use the file that the reader sees;
* ``<!-- docs-test: output -->`` before a ``text`` block: the block is what the
  preceding ``python`` block prints, matched like console output.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import re
import subprocess
import sys
import textwrap
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = DOCS / "pages"
CONFIG = DOCS / "mkdocs.yml"
README = ROOT / "README.md"
VENV_BIN = Path(sys.executable).parent
TIMEOUT = 120

RUN_LANGS = {"python", "console", "bash"}
CHECK_LANGS = {"json"}
TEXT_LANGS = {"text"}
SKIP_MARK = "<!-- docs-test: skip -->"
FILE_MARK = re.compile(r"<!--\s*docs-test:\s*file\s+(\S+)\s*-->")
OUTPUT_MARK = "<!-- docs-test: output -->"
EXIT_MARK = re.compile(r"#\s*exit\s+(\d+)\s*$")


@dataclass
class Block:
    """One fenced code block of a page."""

    number: int  # 1-based, in page order
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    skip: bool
    file: str | None
    output: bool = False


def parse_blocks(markdown: str) -> list[Block]:
    """The fenced code blocks of a Markdown text, with their markers."""
    lines = markdown.splitlines()
    blocks: list[Block] = []
    i = 0
    prev = ""  # the last non-blank line before the current one
    while i < len(lines):
        m = re.match(r"^(\s*)(`{3,}|~{3,})\s*([^\s`{]*)", lines[i])
        if not m:
            if lines[i].strip():
                prev = lines[i].strip()
            i += 1
            continue
        indent, fence, lang = len(m.group(1)), m.group(2), m.group(3).lower()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines) and not (lines[i].strip().startswith(fence[0] * len(fence))
                                      and lines[i].strip().strip(fence[0]) == ""):
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        if i >= len(lines):
            raise ValueError(f"line {start + 1}: code block is not closed")
        fm = FILE_MARK.fullmatch(prev)
        blocks.append(Block(len(blocks) + 1, start + 1, lang, "\n".join(body) + "\n",
                            prev == SKIP_MARK, fm.group(1) if fm else None,
                            prev == OUTPUT_MARK))
        prev = ""
        i += 1
    return blocks


def shell_commands(text: str) -> list[tuple[str, list[str]]]:
    """``(command, expected output lines)`` of a console/bash block."""
    out: list[tuple[str, list[str]]] = []
    lines = text.splitlines()
    k = 0
    while k < len(lines):
        line = lines[k]
        if line.startswith("$ "):
            cmd = line[2:]
            while cmd.endswith("\\") and k + 1 < len(lines):
                k += 1
                cmd = cmd + "\n" + lines[k]  # bash joins "\\<newline>" itself
            out.append((cmd, []))
        elif out:
            if line.strip():
                out[-1][1].append(line)
        elif line.strip():
            raise ValueError(f"text before the first '$ ' command: {line!r}")
        k += 1
    if not out:
        raise ValueError("no '$ ' command in a console/bash block")
    return out


def _squash(s: str) -> str:
    return " ".join(s.split())


def match_output(expected: list[str], actual: str) -> str | None:
    """None when every expected line matches, in order, a line of ``actual``; else a
    description of the first expected line that does not."""
    got = [_squash(x) for x in actual.splitlines()]
    pos = 0
    for want in expected:
        if not want.strip():
            continue
        pattern = ".*".join(re.escape(part) for part in _squash(want).split("..."))
        rx = re.compile(pattern)
        for j in range(pos, len(got)):
            if rx.fullmatch(got[j]):
                pos = j + 1
                break
        else:
            return f"expected output line not found (in order): {want!r}"
    return None


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    env["COLUMNS"] = "100"
    env.pop("NO_COLOR", None)
    return env


def _where(page: Path, block: Block) -> str:
    return f"{page.relative_to(ROOT)}, block {block.number} (line {block.line}, {block.lang})"


def run_shell(page: Path, block: Block, cwd: Path) -> None:
    for cmd, expected in shell_commands(block.text):
        m = EXIT_MARK.search(cmd.splitlines()[-1])
        want = int(m.group(1)) if m else 0
        try:
            proc = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=cwd,
                                  env=_env(), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{_where(page, block)}: `{cmd}` timed out after {TIMEOUT} s")
        if proc.returncode != want:
            pytest.fail(f"{_where(page, block)}: `{cmd}` exited with {proc.returncode}, "
                        f"expected {want}; output:\n{proc.stdout}")
        problem = match_output(expected, proc.stdout)
        if problem:
            pytest.fail(f"{_where(page, block)}: `{cmd}`: {problem}; output:\n{proc.stdout}")


def run_python(page: Path, block: Block, namespace: dict[str, object]) -> str:
    """Execute the block in ``namespace``; return what it printed."""
    code = compile(block.text, f"<{page.name} block {block.number}>", "exec")
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            exec(code, namespace)  # noqa: S102 - running the documentation is the test
    except Exception:  # noqa: BLE001 - reported with the page and block
        pytest.fail(f"{_where(page, block)} failed:\n{textwrap.indent(block.text, '    ')}\n"
                    f"output:\n{buf.getvalue()}\n{traceback.format_exc()}")
    return buf.getvalue()


def check_json(page: Path, block: Block, state: dict[str, object]) -> None:
    from retro_lmi import io as rio

    try:
        data = json.loads(block.text)
        fmt = data.get("format") if isinstance(data, dict) else None
        if fmt == rio.SYSTEM_FORMAT:
            state["system"] = rio.system_from_dict(data, source=_where(page, block))
        elif fmt == rio.GAINS_FORMAT:
            rio.gains_from_dict(data, state.get("system"),  # type: ignore[arg-type]
                                source=_where(page, block))
        elif fmt == "retro-lmi/checkpoint@1":
            keys = {"format", "kind", "fingerprint", "complete", "done", "summary"}
            assert set(data) == keys, f"checkpoint keys {sorted(data)}"
            summary = {"checked", "worst_value", "worst_candidates", "n_unstable",
                       "smallest_unstable", "n_ill_posed", "ill_posed"}
            assert set(data["summary"]) == summary, f"summary keys {sorted(data['summary'])}"
    except Exception as exc:  # noqa: BLE001 - reported with the page and block
        pytest.fail(f"{_where(page, block)}: invalid JSON example: {exc}")


def _page_ids() -> list[Path]:
    return sorted(PAGES.rglob("*.md"))


def test_pages_exist() -> None:
    names = {p.relative_to(PAGES).as_posix() for p in _page_ids()}
    for want in ("index.md", "getting-started.md", "tutorial.md", "howto-grid.md",
                 "formats.md", "cli.md", "theory.md"):
        assert want in names


@pytest.mark.parametrize("page", _page_ids(), ids=lambda p: p.relative_to(PAGES).as_posix())
def test_code_blocks(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    markdown = page.read_text(encoding="utf-8")
    if re.search(r"retro-lmi grid|retro_lmi\.grids|pandapower", markdown) and (
            importlib.util.find_spec("pandapower") is None):
        pytest.skip("the page uses retro_lmi.grids, which needs pandapower (extra 'grids')")
    blocks = parse_blocks(markdown)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", _env()["PATH"])
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict[str, object] = {"__name__": "__docs__"}
    state: dict[str, object] = {}
    readme = README.read_text(encoding="utf-8")
    printed: str | None = None  # output of the last python block
    for block in blocks:
        if block.skip:
            assert "pip install" in block.text and block.text.strip() in readme, (
                f"{_where(page, block)}: '{SKIP_MARK}' is reserved for the README's "
                "set-up commands (copied verbatim)")
            continue
        if block.file is not None:
            (tmp_path / block.file).write_text(block.text, encoding="utf-8")
        if block.output:
            assert block.lang == "text" and printed is not None, (
                f"{_where(page, block)}: '{OUTPUT_MARK}' must mark a text block after a "
                "python block")
            problem = match_output(block.text.splitlines(), printed)
            if problem:
                pytest.fail(f"{_where(page, block)}: {problem}; the python block printed:\n"
                            f"{printed}")
            continue
        if block.lang == "python":
            printed = run_python(page, block, namespace)
        elif block.lang in ("console", "bash"):
            run_shell(page, block, tmp_path)
        elif block.lang in CHECK_LANGS:
            check_json(page, block, state)
        elif block.lang not in TEXT_LANGS:
            pytest.fail(f"{_where(page, block)}: code blocks must be one of "
                        f"{sorted(RUN_LANGS | CHECK_LANGS | TEXT_LANGS)} "
                        f"(found {block.lang or 'no language'!r})")


def _cli_sections() -> dict[str, set[str]]:
    """``{command: flags}`` of the ``## `retro-lmi COMMAND` `` sections of cli.md."""
    text = (PAGES / "cli.md").read_text(encoding="utf-8")
    out: dict[str, set[str]] = {}
    for m in re.finditer(r"^## `retro-lmi (\w+)`\n(.*?)(?=^## |\Z)", text, re.M | re.S):
        rows = [ln for ln in m.group(2).splitlines() if ln.startswith("| `-")]
        out[m.group(1)] = {f for ln in rows for f in re.findall(r"`(-[-\w]+)", ln.split("|")[1])}
    return out


def test_cli_reference_lists_every_flag() -> None:
    """cli.md documents exactly the commands and flags that ``retro-lmi --help`` and
    ``retro-lmi COMMAND --help`` show (read from the click command tree)."""
    typer = pytest.importorskip("typer")
    from retro_lmi.cli import app

    group = typer.main.get_command(app)
    commands = {name: cmd for name, cmd in group.commands.items()
                if not cmd.hidden}
    sections = _cli_sections()
    assert set(commands) == set(sections), (sorted(commands), sorted(sections))
    for name, cmd in commands.items():
        flags = {opt for p in cmd.params for opt in (*p.opts, *p.secondary_opts)
                 if opt.startswith("-")} - {"--help"}
        assert flags == sections[name], (name, sorted(flags ^ sections[name]))


def test_theory_page_writes_mathematics_as_math() -> None:
    """theory.md renders its mathematics (``$...$`` and ``$$...$$``, pymdownx.arithmatex
    with the bundled MathJax): its only ``text`` blocks are the printed outputs."""
    blocks = parse_blocks((PAGES / "theory.md").read_text(encoding="utf-8"))
    plain = [b.line for b in blocks if b.lang == "text" and not b.output]
    assert not plain, f"theory.md: plain-text mathematics at lines {plain}"
    text = (PAGES / "theory.md").read_text(encoding="utf-8")
    assert text.count("$$") >= 20 and "A_{\\mathrm{cl}}(I)" in text


def test_docs_build_strict(tmp_path: Path) -> None:
    for mod in ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python", "material"):
        if importlib.util.find_spec(mod) is None:
            pytest.skip(f"{mod} is not installed (pip install -e '.[docs]')")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(CONFIG),
         "-d", str(tmp_path / "site")],
        cwd=ROOT, env=_env() | {"NO_MKDOCS_2_WARNING": "1"}, capture_output=True,
        text=True, timeout=300)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{output}"
    assert "WARNING" not in output, output
    assert (tmp_path / "site" / "index.html").is_file()
