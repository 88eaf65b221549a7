"""Shared helpers for the CLI tests: in-process invocation and the bad-input contract."""

from __future__ import annotations

from typing import Any

from typer.testing import CliRunner

from retro_lmi.cli import app

runner = CliRunner()


def invoke(*args: Any) -> tuple[int, str, str]:
    """Run ``retro-lmi ARGS`` in-process: (exit status, stdout, stderr); an escaping
    exception is reported as status 99 with a traceback marker."""
    res = runner.invoke(app, [str(a) for a in args])
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        return 99, res.stdout, f"Traceback (in-process): {res.exception!r}"
    return res.exit_code, res.stdout, res.stderr


def assert_bad_input(rc: int, stdout: str, stderr: str, *, empty_stdout: bool = False) -> str:
    """Exit status 2, one ``retro-lmi: error:`` line on stderr, no traceback."""
    assert rc == 2, (rc, stdout, stderr)
    assert "Traceback" not in stderr and "Traceback" not in stdout
    lines = stderr.rstrip("\n").split("\n")
    assert len(lines) == 1, stderr
    assert lines[0].startswith("retro-lmi: error: "), stderr
    if empty_stdout:
        assert stdout == ""
    return lines[0]
