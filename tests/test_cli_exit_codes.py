"""The exit-status contract of every command (DESIGN.md section 6), through the CLI.

0 yes, 1 no, 2 bad input (one line naming the thing), 3 undecided (reason and what to
try), 4 internal error (one line naming the bug; ``--debug`` prints the traceback),
130 / 143 interrupted (one line: what was saved, the command to resume).

Only retro_lmi's own exceptions and ``OSError`` are bad input: a ``ValueError``,
``LinAlgError`` or ``IndexError`` escaping the library is a bug and must not be shown
as "bad input" (exit 2). Options that do not apply, and out-of-range values, are
rejected at the CLI boundary with the flag's name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from cli_helpers import assert_bad_input, assert_internal_error, invoke

import retro_lmi.resilience as resilience
import retro_lmi.verification as verify_mod
from retro_lmi import io as rio
from retro_lmi.cli import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_NEGATIVE,
    EXIT_OK,
    EXIT_UNDECIDED,
    Terminated,
    _human,
    _progress_columns,
)
from retro_lmi.exceptions import FormatError, InvalidOptionError
from retro_lmi.generators import radial_feeder


def test_exit_status_constants():
    assert (EXIT_OK, EXIT_NEGATIVE, EXIT_BAD_INPUT, EXIT_UNDECIDED, EXIT_INTERNAL) == (
        0, 1, 2, 3, 4)


# ------------------------------------------------------------------ files and fakes
def _scalar(sid: str, z: float = 0.0) -> dict[str, Any]:
    return {"id": sid, "A": [[-1.0]], "L": [[1.0]], "W": [[1.0]], "C": [[1.0]],
            "Z": [[z]]}


@pytest.fixture
def illposed_pair(tmp_path: Path) -> tuple[Path, Path]:
    """Two scalar subsystems with Z = 1 coupled both ways by M = 1: the pair has
    I - Z M = [[1, -1], [-1, 1]] (singular, by hand), each singleton is well-posed and
    stable (A = -1). Gains H = -1 make every local error stable (A + H C = -2)."""
    doc = {"format": "retro-lmi/system@1", "name": "ill-posed pair",
           "subsystems": [_scalar("a", 1.0), _scalar("b", 1.0)],
           "couplings": [{"to": "a", "from": "b", "M": [[1.0]]},
                         {"to": "b", "from": "a", "M": [[1.0]]}]}
    system = tmp_path / "pair.json"
    system.write_text(json.dumps(doc), encoding="utf-8")
    phi = np.eye(2) - np.diag([1.0, 1.0]) @ np.array([[0.0, 1.0], [1.0, 0.0]])
    assert abs(np.linalg.det(phi)) == 0.0  # the reference: singular exactly
    gains = tmp_path / "gains.json"
    rio.write_gains(gains, {"a": np.array([[-1.0]]), "b": np.array([[-1.0]])})
    return system, gains


@pytest.fixture
def path6_gains(tmp_path: Path) -> tuple[Path, Path]:
    """path6 with gains that stabilise every local error (A_i + H_i C_i, checked here)."""
    net = rio.load_example("path6")
    gains = {}
    for s in net.subsystems:
        H = -np.linalg.pinv(s.C) * 3.0
        assert np.max(np.linalg.eigvals(s.A + H @ s.C).real) < 0
        gains[s.id] = H
    system = tmp_path / "path6.json"
    rio.write_system(system, net)
    gfile = tmp_path / "g.json"
    rio.write_gains(gfile, gains)
    return system, gfile


class _FakeReport:
    """What check_assumption1 returns, with the contract's fields."""

    def __init__(self, verdict: str, **extra: Any) -> None:
        self.verdict = verdict
        self.holds = verdict == "holds"
        self.reason = extra.pop("reason", "")
        self.advice = extra.pop("advice", "")
        self.n_undecided = extra.pop("n_undecided", 0)
        self.undecided_subset = extra.pop("undecided_subset", None)
        self.decided_by = ""
        self.well_posed = True
        self.worst_abscissa = float("nan")
        self.worst_subset: list[str] = []
        self.smallest_unstable = None
        self.ill_posed_subsets: list[list[str]] = []
        self.n_ill_posed = self.n_unstable = 0
        self.subsets_checked, self.subsets_total = 5, 63
        self.method, self.seconds, self.worst_is_bound = "exact", 0.5, False
        self.notes: list[str] = []
        # the search route's fields (None / empty for the other routes)
        self.certified_margin = self.components = self.witness = None
        self.best_candidate = self.lmis_solved = None
        self.open_parts: list[dict[str, Any]] = []
        self.certificate = self.evidence = None

    def to_dict(self) -> dict[str, Any]:
        return {"assumption1": self.holds, "verdict": self.verdict, "reason": self.reason,
                "advice": self.advice, "n_undecided": self.n_undecided}


# ---------------------------------------------------------------- 0, 1, 3: verdicts
def test_check_undecided_when_the_budget_runs_out():
    """A radial feeder of 21 subsystems has 2^21 - 1 sub-networks (brute force: tens of
    seconds): with a budget of 0.3 s the answer is undecided, exit 3, with the reason and
    what to try; JSON says "undecided" beside assumption1 = false."""
    net = radial_feeder(21)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rio, "load_example", lambda name: net)
        rc, out, err = invoke("check", "--example", "feeder21", "--method", "brute",
                              "--budget", "0.3", "-q")
        assert rc == EXIT_UNDECIDED, (out, err)
        lines = out.splitlines()
        assert lines[0].startswith("Assumption 1 UNDECIDED for ")
        assert lines[1].startswith("  reason: ") and "budget" in lines[1]
        assert lines[2].startswith("  try: ")
        rc, out, err = invoke("check", "--example", "feeder21", "--method", "brute",
                              "--budget", "0.3", "-q", "--json")
        assert rc == EXIT_UNDECIDED, err
        d = json.loads(out)
        assert d["verdict"] == "undecided" and d["assumption1"] is False
        assert d["reason"] and d["subsets_checked"] < 2**21 - 1


def test_check_undecided_text_and_exit_three(monkeypatch):
    rep = _FakeReport("undecided", reason="3 sub-networks could not be decided",
                      advice="try --margin 1e-6", n_undecided=3,
                      undecided_subset=["s2", "s3"])
    monkeypatch.setattr(resilience, "check_assumption1", lambda *a, **k: rep)
    rc, out, err = invoke("check", "--example", "path6", "-q")
    assert rc == 3, err
    lines = out.splitlines()
    assert lines[0] == ("Assumption 1 UNDECIDED for path6: radial feeder of 6 order-2 "
                        "subsystems (N = 6)")
    assert lines[1] == "  reason:            3 sub-networks could not be decided"
    assert lines[2] == "  try:               try --margin 1e-6"
    assert lines[3] == "  undecided at:      {s2, s3}"
    assert "  worst abscissa:    n/a (at none)" in lines
    assert "  undecided:         3 sub-networks" in lines
    rc, out, _ = invoke("check", "--example", "path6", "-q", "--json")
    assert rc == 3 and json.loads(out)["verdict"] == "undecided"


def test_check_passes_budget_max_subsets_and_the_zero_margin(monkeypatch):
    seen: dict[str, Any] = {}

    def spy(net: Any, **kw: Any) -> _FakeReport:
        seen.update(kw)
        return _FakeReport("holds")

    monkeypatch.setattr(resilience, "check_assumption1", spy)
    assert invoke("check", "--example", "path6", "-q")[0] == 0
    assert seen["margin"] == 0.0 and seen["budget"] == 60.0
    assert seen.get("max_subsets") is None
    assert invoke("check", "--example", "path6", "-q", "--budget", "2.5",
                  "--max-subsets", "7")[0] == 0
    assert seen["budget"] == 2.5 and seen["max_subsets"] == 7


def test_verify_verified(path6_gains):
    rc, out, err = invoke("verify", *path6_gains, "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["verdict"] == "verified"
    assert d["retrofit"]["status"] == "stable" and d["retrofit"]["n_unstable"] == 0


def test_verify_fails_on_an_ill_posed_sub_network(illposed_pair):
    """verify used to print "1 ill-posed sub-networks skipped" and exit 0."""
    rc, out, err = invoke("verify", *illposed_pair)
    assert rc == EXIT_NEGATIVE, (out, err)
    assert "FAILS" in out.splitlines()[0]
    ill = [ln for ln in out.splitlines() if ln.startswith("  ill-posed sub-networks: ")]
    assert len(ill) == 1 and "{a, b}" in ill[0], out
    rc, out, err = invoke("verify", *illposed_pair, "--json")
    assert rc == EXIT_NEGATIVE, err
    d = json.loads(out)
    assert d["verdict"] == "fails" and d["n_ill_posed"] == 1
    assert d["ill_posed_subsets"] == [["a", "b"]]


def test_verify_undecided_exits_three(monkeypatch, path6_gains):
    monkeypatch.setattr(verify_mod.VerificationReport, "verdict",
                        property(lambda self: "undecided"), raising=False)
    rc, out, err = invoke("verify", *path6_gains)
    assert rc == EXIT_UNDECIDED, (out, err)
    assert out.splitlines()[0].endswith(": UNDECIDED")
    rc, out, err = invoke("verify", *path6_gains, "--json")
    assert rc == EXIT_UNDECIDED and json.loads(out)["verdict"] == "undecided"


# ------------------------------------------------------------------ 4: internal errors
@pytest.mark.parametrize("exc", [np.linalg.LinAlgError("Singular matrix"),
                                 IndexError("index 7 is out of bounds for axis 0"),
                                 ValueError("operands could not be broadcast together"),
                                 TypeError("unsupported operand")])
def test_bug_in_check_is_exit_four_and_one_line(monkeypatch, exc):
    """A ValueError (LinAlgError, broadcasting) used to be reported as bad input (2)."""
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise exc

    monkeypatch.setattr(resilience, "check_assumption1", boom)
    m = assert_internal_error(*invoke("check", "--example", "path6", "-q"))
    assert m["type"] == type(exc).__name__ and m["msg"] == str(exc)


def test_bug_deep_in_the_numerics_is_exit_four(monkeypatch):
    """Every eigenvalue routine of numpy fails: the check cannot run, and says it is a
    bug rather than blaming the user's input."""
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    for name in ("eig", "eigvals"):
        monkeypatch.setattr(np.linalg, name, boom)
    m = assert_internal_error(*invoke("check", "--example", "fragile3", "--method",
                                      "brute", "-q"))
    assert m["type"] == "LinAlgError"


def test_debug_prints_the_traceback(monkeypatch):
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise IndexError("index 7 is out of bounds")

    monkeypatch.setattr(resilience, "check_assumption1", boom)
    rc, out, err = invoke("--debug", "check", "--example", "path6", "-q")
    assert rc == EXIT_INTERNAL
    assert err.startswith("Traceback (most recent call last):")
    assert "in boom" in err and "IndexError: index 7 is out of bounds" in err
    assert err.rstrip("\n").splitlines()[-1] == (
        "retro-lmi: internal error: IndexError: index 7 is out of bounds (a bug; please "
        "report it with the traceback above)")


def test_bug_in_verify_and_in_grid_is_exit_four(monkeypatch, path6_gains):
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise ValueError("shapes (3,2) and (3,2) not aligned")

    monkeypatch.setattr(verify_mod, "verify_gains", boom)
    assert_internal_error(*invoke("verify", *path6_gains))
    pytest.importorskip("pandapower")
    import retro_lmi.grids as grids

    monkeypatch.setattr(grids, "cigre_lv_five", boom)
    assert_internal_error(*invoke("grid", "cigre-lv"))


@pytest.mark.parametrize(("exc", "code"), [
    (ValueError("t_end == -1.0, must be > 0"), 4),
    (InvalidOptionError("max_subsets == 0, must be an integer >= 1"), 2),
    (FormatError("checkpoint ck.json: not a retro-lmi/checkpoint@1 file"), 2),
    (PermissionError(13, "Permission denied"), 2),
])
def test_only_retro_lmi_classes_and_oserror_are_bad_input(monkeypatch, exc, code):
    """The same message is bad input (2) when raised as one of retro_lmi's classes or an
    OSError, and a bug (4) when it escapes as a bare ValueError."""
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise exc

    monkeypatch.setattr(resilience, "check_assumption1", boom)
    res = invoke("check", "--example", "path6", "-q")
    if code == 2:
        assert str(exc) in assert_bad_input(*res)
    else:
        assert assert_internal_error(*res)["msg"] == str(exc)


# ------------------------------------------------------------ 2: values and combos
@pytest.mark.parametrize(("args", "needle"), [
    (["--budget", "0"], "--budget 0.0: must be a finite number > 0"),
    (["--budget", "-1"], "--budget -1.0: must be"),
    (["--budget", "nan"], "--budget nan: must be"),
    (["--max-subsets", "-5"], "--max-subsets -5: must be >= 1"),
    (["--max-subsets", "0"], "--max-subsets 0: must be >= 1"),
])
def test_check_values_name_the_flag(args, needle):
    line = assert_bad_input(*invoke("check", "--example", "path6", *args), empty_stdout=True)
    assert needle in line


@pytest.mark.parametrize(("command", "args", "flags"), [
    ("check", ["--method", "certificate", "--checkpoint", "{tmp}/ck.json"],
     ("--checkpoint", "--method certificate")),
    ("check", ["--backend", "processes", "--scheduler", "tcp://127.0.0.1:1"],
     ("--scheduler", "--backend processes")),
    ("check", ["--backend", "serial", "--jobs", "3"], ("--jobs 3", "--backend serial")),
    ("verify", ["--backend", "processes", "--scheduler", "tcp://127.0.0.1:1"],
     ("--scheduler", "--backend processes")),
    ("verify", ["--backend", "serial", "--jobs", "3"], ("--jobs 3", "--backend serial")),
])
def test_inapplicable_combinations_name_both_options(tmp_path, path6_gains, command, args,
                                                    flags):
    head = ["verify", *path6_gains] if command == "verify" else ["check", "--example",
                                                                  "path6"]
    args = [a.format(tmp=tmp_path) for a in args]
    line = assert_bad_input(*invoke(*head, *args), empty_stdout=True)
    for flag in flags:
        assert flag in line, line
    assert not (tmp_path / "ck.json").exists()


def test_checkpoint_in_a_missing_folder_is_refused_before_any_work(tmp_path):
    ck = tmp_path / "typo" / "ck.json"
    line = assert_bad_input(*invoke("check", "--example", "path6", "--checkpoint", ck),
                            empty_stdout=True)
    assert line == (f"retro-lmi: error: --checkpoint: cannot write {ck}: folder "
                    f"{ck.parent} does not exist")
    assert not ck.parent.exists()


# ------------------------------------------------------------------- writing files
pp = pytest.importorskip("pandapower")


def test_missing_output_folder_is_an_error(tmp_path):
    """``grid -o typo/sys.json`` used to create ``typo/`` and succeed."""
    out = tmp_path / "typo" / "sys.json"
    line = assert_bad_input(*invoke("grid", "cigre-lv", "-o", out), empty_stdout=True)
    assert line == (f"retro-lmi: error: -o: cannot write {out}: folder {out.parent} "
                    "does not exist")
    assert os.listdir(tmp_path) == []


def test_write_error_names_the_users_path_not_the_temporary_file(tmp_path, monkeypatch):
    out = tmp_path / "sys.json"

    def denied(src: Any, dst: Any) -> None:
        raise PermissionError(13, "Permission denied", str(src))

    monkeypatch.setattr(rio.os, "replace", denied)
    line = assert_bad_input(*invoke("grid", "cigre-lv", "-o", out), empty_stdout=True)
    assert line == f"retro-lmi: error: cannot write {out}: Permission denied"
    assert ".tmp" not in line
    assert os.listdir(tmp_path) == []


def test_output_that_is_a_folder(tmp_path):
    line = assert_bad_input(*invoke("grid", "cigre-lv", "-o", tmp_path), empty_stdout=True)
    assert f"cannot write {tmp_path}: it is a folder" in line


def test_grid_values_and_nets_are_checked_with_the_flags_name(tmp_path):
    line = assert_bad_input(*invoke("grid", "cigre-lv", "--tau", "0"))
    assert "--tau 0.0: must be a finite number > 0" in line
    import pandapower.networks as pn

    net = pn.case33bw()
    net.ext_grid = net.ext_grid.iloc[0:0]
    noext = tmp_path / "noext.json"
    pp.to_json(net, str(noext))
    line = assert_bad_input(*invoke("grid", noext, "--dg-buses", "6,12"))
    assert "no ext_grid" in line and "--root" in line and "root=" not in line
    line = assert_bad_input(*invoke("grid", noext, "--dg-buses", "6,12", "--root", "0",
                                    "--connections", "6"))
    assert "--connections" in line and "one connection bus per DG bus" in line
    # a file pandapower reads as a net that lacks the tables the model needs
    weird = tmp_path / "weird.json"
    weird.write_text(json.dumps({"_module": "pandapower.auxiliary",
                                 "_class": "pandapowerNet", "_object": {"bus": 3}}),
                     encoding="utf-8")
    line = assert_bad_input(*invoke("grid", weird, "--dg-buses", "6"))
    assert "not a pandapower JSON net" in line


# ---------------------------------------------------------------- interrupted runs
def test_interrupted_check_says_what_was_saved_and_how_to_resume(tmp_path, monkeypatch):
    ck = tmp_path / "ck.json"

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        kwargs["checkpoint"].write_text("{}", encoding="utf-8")  # saved by `finally`
        raise KeyboardInterrupt

    monkeypatch.setattr(resilience, "check_assumption1", interrupted)
    rc, out, err = invoke("check", "--example", "path6", "--method", "exact",
                          "--checkpoint", ck, "-q")
    assert rc == 130 and out == ""
    assert err == (f"retro-lmi: interrupted; progress saved in {ck}; resume with: "
                   f"retro-lmi check --example path6 --method exact --checkpoint {ck} "
                   "--quiet\n")


def test_interrupted_without_checkpoint_and_sigterm(monkeypatch):
    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise Terminated(128 + signal.SIGTERM)

    monkeypatch.setattr(resilience, "check_assumption1", interrupted)
    rc, out, err = invoke("check", "--example", "path6")
    assert rc == 143
    assert err == ("retro-lmi: interrupted; nothing was saved; rerun with --checkpoint "
                   "FILE to make it resumable: retro-lmi check --example path6\n")


def test_sigterm_of_a_real_run_prints_one_line(tmp_path):
    """``retro-lmi check --method brute --checkpoint`` killed with SIGTERM once its
    checkpoint exists: status 143, one line on stderr naming the checkpoint and the
    command that resumes, and the checkpoint is a valid checkpoint file."""
    system = tmp_path / "feeder20.json"
    rio.write_system(system, radial_feeder(20))
    ck = tmp_path / "ck.json"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen([sys.executable, "-m", "retro_lmi", "check", str(system),
                             "--method", "brute", "--budget", "600", "--checkpoint",
                             str(ck), "-q"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    try:
        deadline = time.monotonic() + 120
        while not ck.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert out == ""
    assert err == (f"retro-lmi: interrupted; progress saved in {ck}; resume with: "
                   f"retro-lmi check {system} --method brute --budget 600.0 "
                   f"--checkpoint {ck} --quiet\n")
    assert json.loads(ck.read_text(encoding="utf-8"))["format"] == "retro-lmi/checkpoint@1"


# ------------------------------------------------------------------- progress bars
def test_rates_are_rounded():
    assert [_human(v) for v in (0.25, 7, 42.7, 999.7, 1234.5678, 98765, 2.5e6)] == [
        "0.25", "7.0", "43", "1.0k", "1.2k", "99k", "2.5M"]


def test_progress_bar_shows_total_rate_and_eta():
    import io as _io

    from rich.console import Console
    from rich.progress import Progress

    buf = _io.StringIO()
    console = Console(file=buf, force_terminal=True, width=160, color_system=None)
    with Progress(*_progress_columns(), console=console, auto_refresh=False) as prog:
        task = prog.add_task("checking", total=5000)
        prog.advance(task, 1234)
        # the rate rich estimates, pinned for the test
        prog.tasks[0]._progress.clear()
        from rich.progress import ProgressSample

        now = prog.get_time()
        prog.tasks[0]._progress.extend([ProgressSample(now - 1.0, 0.0),
                                        ProgressSample(now, 1234.5678)])
        prog.refresh()
    text = buf.getvalue()
    assert "1,234/5,000" in text
    assert "1.2k/s" in text and "1234.5" not in text
    assert "ETA" in text


def test_parallel_option_errors_are_retro_lmi_classes():
    """``resolve_backend`` rejects the user's options with InvalidOptionError (exit 2
    wherever a command reaches it), no longer a bare ValueError (exit 4)."""
    from retro_lmi.parallel import resolve_backend

    for args in (("bogus", 1, None), ("serial", 0, None), ("processes", 2, "tcp://h:1")):
        with pytest.raises(InvalidOptionError):
            resolve_backend(*args)


def test_check_progress_bar_gets_the_total_from_the_library(monkeypatch):
    """The check's bar had no total (so no ETA) except for brute force; the library
    announces the number of sub-networks it will evaluate through ``on_total``."""
    import retro_lmi.cli.common as cli

    class TTY:
        def isatty(self) -> bool:
            return True

    seen: dict[str, Any] = {}

    def spy(net: Any, **kw: Any) -> _FakeReport:
        kw["on_total"](100)
        kw["progress"](40)
        task = kw["progress"]._progress.tasks[0]
        seen.update(total=task.total, completed=task.completed)
        return _FakeReport("holds")

    monkeypatch.setattr(resilience, "check_assumption1", spy)
    monkeypatch.setattr(cli, "sys", SimpleNamespace(stderr=TTY()))  # cli's isatty test
    rc, _, err = invoke("check", "--example", "path6")
    assert rc == 0, err
    assert seen == {"total": 100, "completed": 40}


def test_max_subsets_applies_to_auto_only():
    line = assert_bad_input(*invoke("check", "--example", "path6", "--method", "exact",
                                    "--max-subsets", "5"), empty_stdout=True)
    assert "--max-subsets" in line and "--method exact" in line


def test_brute_force_size_limits_name_the_flag(tmp_path):
    """The refusal used to name library keywords ("max_subsystems = 30", "max_brute",
    "method='exact'")."""
    big = radial_feeder(31)
    system = tmp_path / "f31.json"
    rio.write_system(system, big)
    line = assert_bad_input(*invoke("check", system, "--method", "brute"), empty_stdout=True)
    assert line == ("retro-lmi: error: --method brute: 2,147,483,647 sub-networks for "
                    "N = 31 (refused above N = 30); use --method exact or --method auto")
    gains = tmp_path / "g.json"
    rio.write_gains(gains, {s.id: np.zeros((s.n, s.l)) for s in big.subsystems})
    line = assert_bad_input(*invoke("verify", system, gains, "--method", "brute"),
                            empty_stdout=True)
    assert "--method brute: 2,147,483,647 sub-networks for N = 31 (refused above N = 22)" \
        in line
    assert "max_" not in line and "method=" not in line


def test_undecided_error_anywhere_is_exit_three(monkeypatch):
    """An UndecidedError raised deep in a command (e.g. a residual DC gain whose
    stability the arithmetic cannot decide) is exit 3 with one line, not bad input."""
    from retro_lmi.exceptions import UndecidedError

    def undecided(*args: Any, **kwargs: Any) -> Any:
        raise UndecidedError("the abscissa lies in [-1e-17, 1e-15]; give a --margin")

    monkeypatch.setattr(resilience, "check_assumption1", undecided)
    rc, out, err = invoke("check", "--example", "path6", "-q")
    assert rc == 3
    assert err.strip().splitlines() == [
        "retro-lmi: undecided: the abscissa lies in [-1e-17, 1e-15]; give a --margin"]


def test_marginal_oscillator_check_exits_one_exactly_three_without_the_exact_step(tmp_path):
    """A harmonic oscillator (eigenvalues exactly +-i, abscissa exactly 0): the float
    enclosure cannot tell the sign, the exact step can (s^2 + 1 has Hurwitz determinant
    Delta_1 = a_1 = 0, so it is not strictly Hurwitz: unstable, exit 1); with the exact step
    switched off the answer is undecided (exit 3) with the reason and the advice."""
    import json

    from retro_lmi.io import write_system
    from retro_lmi.system import Network, Subsystem

    net = Network([Subsystem("o", [[0.0, 1.0], [-1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.0]],
                             [[1.0, 0.0]])], {})
    path = write_system(tmp_path / "osc.json", net)
    rc, out, err = invoke("check", str(path), "-q", "--json")
    assert rc == 1, (out, err)
    d = json.loads(out)
    assert d["verdict"] == "fails" and d["smallest_unstable"] == ["o"]
    rc, out, err = invoke("check", str(path), "-q", "--json", "--no-exact-step")
    assert rc == 3
    d = json.loads(out)
    assert d["verdict"] == "undecided" and d["assumption1"] is False
    assert d["undecided_subset"] == ["o"] and d["reason"] and d["advice"]
