"""Shared helpers for the CLI tests: in-process invocation and the exit-status contract
(DESIGN.md section 6: 0 yes, 1 no, 2 bad input, 3 undecided, 4 internal error)."""

from __future__ import annotations

import re
from typing import Any

from typer.testing import CliRunner

from retro_lmi.cli import app

runner = CliRunner()

#: The one line of an internal error (exit status 4) without ``--debug``.
INTERNAL_LINE = re.compile(r"^retro-lmi: internal error: (?P<type>\w+)(: (?P<msg>.*))? "
                           r"\(a bug; rerun with --debug for the traceback\)$")


def invoke(*args: Any) -> tuple[int, str, str]:
    """Run ``retro-lmi ARGS`` in-process: (exit status, stdout, stderr); an escaping
    exception is reported as status 99 with a traceback marker."""
    res = runner.invoke(app, [str(a) for a in args])
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        return 99, res.stdout, f"Traceback (in-process): {res.exception!r}"
    return res.exit_code, res.stdout, res.stderr


def _one_line(stderr: str) -> str:
    lines = stderr.rstrip("\n").split("\n")
    assert len(lines) == 1, stderr
    return lines[0]


def assert_bad_input(rc: int, stdout: str, stderr: str, *, empty_stdout: bool = False) -> str:
    """Exit status 2, one ``retro-lmi: error:`` line on stderr, no traceback."""
    assert rc == 2, (rc, stdout, stderr)
    assert "Traceback" not in stderr and "Traceback" not in stdout
    line = _one_line(stderr)
    assert line.startswith("retro-lmi: error: "), stderr
    if empty_stdout:
        assert stdout == ""
    return line


def assert_internal_error(rc: int, stdout: str, stderr: str) -> re.Match[str]:
    """Exit status 4, one ``retro-lmi: internal error: TYPE: MESSAGE (a bug; ...)`` line
    on stderr, no traceback; returns the match (groups ``type`` and ``msg``)."""
    assert rc == 4, (rc, stdout, stderr)
    assert "Traceback" not in stderr and "Traceback" not in stdout
    m = INTERNAL_LINE.match(_one_line(stderr))
    assert m is not None, stderr
    return m
