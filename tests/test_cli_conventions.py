"""The command line as users of click expect it (issue 22, item 5), through real
invocations: ``--version``; help without type tags or reST markup; usage errors in one
line with exit status 2; ``--debug`` anywhere; and the contradictions and inputs that
are bad input (exit 2, one line naming the thing): ``--arm-after`` past the horizon,
NaN or overflowing numbers in an input file, an empty D-region.
"""

from __future__ import annotations

import copy
import json
import math
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest
import typer
from cli_helpers import assert_bad_input, invoke

import retro_lmi.resilience as resilience
from retro_lmi import io as rio
from retro_lmi.cli import EXIT_INTERNAL, app
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.numerics import MAX_INPUT_MAGNITUDE
from retro_lmi.observers.regions import Region

#: The console script's code path (the watchdog in :func:`retro_lmi.cli.main`).
RETRO_LMI = [sys.executable, "-m", "retro_lmi"]
COMMANDS = sorted(name for name, cmd in typer.main.get_command(app).commands.items()
                  if not cmd.hidden)
#: Python type tags (typer's ``<bool>``, ``<list[str]>``) and reST markup.
TYPE_TAG = re.compile(r"<(bool|int|float|str|path|Path|list\[[^\]]*\])>")
REST = re.compile(r"``|:[a-z]+:`|`")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """path6 as given, with ``A[0][0]`` of s1 NaN and 1e300, and gains with 1e300."""
    d = tmp_path_factory.mktemp("conventions")
    doc = rio.system_to_dict(rio.load_example("path6"))
    out = {"path6": d / "path6.json"}
    out["path6"].write_text(json.dumps(doc), encoding="utf-8")
    for key, value in (("nan", float("nan")), ("huge", 1e300)):
        bad = copy.deepcopy(doc)
        bad["subsystems"][0]["A"][0][0] = value
        out[key] = d / f"{key}.json"
        out[key].write_text(json.dumps(bad), encoding="utf-8")
    net = rio.load_example("path6")
    gains = {s.id: [[0.0] * s.C.shape[0] for _ in range(s.n)] for s in net.subsystems}
    gains["s2"][0][0] = 1e300
    out["huge_gains"] = d / "huge_gains.json"
    out["huge_gains"].write_text(json.dumps({"format": "retro-lmi/gains@1",
                                             "gains": gains}), encoding="utf-8")
    return out


def _run(*args: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*RETRO_LMI, *map(str, args)], capture_output=True, text=True,
                          timeout=120, env=None)


# ------------------------------------------------------------------ --version
def test_version_prints_the_package_version():
    want = f"retro-lmi {metadata.version('retro_lmi')}\n"
    assert invoke("--version") == (0, want, "")
    proc = _run("--version")  # through the console script's watchdog
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, want, "")


# ------------------------------------------------------------------ --help
@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_is_plain(command):
    """Every --help: no type tags, no reST markup, no box drawing; click's usage line
    with metavars; defaults as [default: ...]."""
    words = [command] if command else []
    rc, out, err = invoke(*words, "--help")
    assert (rc, err) == (0, ""), (rc, err)
    assert out.startswith(f"Usage: retro-lmi {command}".rstrip() + " [OPTIONS]"), out
    assert not TYPE_TAG.search(out), TYPE_TAG.search(out)
    assert not REST.search(out), REST.search(out)
    assert not re.search("[\u2500-\u257f]", out), "box drawing in the help"
    assert "{" not in out.splitlines()[0], out.splitlines()[0]


def test_help_metavars_and_defaults():
    rc, out, _ = invoke("check", "--help")
    assert rc == 0
    assert out.splitlines()[0] == "Usage: retro-lmi check [OPTIONS] [SYSTEM]"
    assert re.search(r"^  --jobs INTEGER\s+Worker processes \(>= 1\)\.\s+\[default: 1\]$",
                     out, re.M), out
    assert re.search(r"^  --method TEXT\s", out, re.M)
    assert "[default: auto]" in out and "--method search: the certificate" in out
    assert re.search(r"^  --first-failure\s+Stop", out, re.M)  # a flag: no metavar
    rc, out, _ = invoke("simulate", "--help")
    assert out.splitlines()[0] == "Usage: retro-lmi simulate [OPTIONS] SYSTEM [GAINS]"
    assert re.search(r"^  SYSTEM\s+System file", out, re.M)
    assert re.search(r"^  --design TEXT\s", out, re.M) and "[default: 10.0]" in out
    rc, out, _ = invoke("--help")
    assert "--version" in out and "--debug" in out
    assert "eq. 6 (retrofit) on every sub-network" in " ".join(out.split())
    assert "'retro-lmi check' in exact arithmetic" in " ".join(out.split())


# ------------------------------------------------------------------ usage errors
@pytest.mark.parametrize(("args", "says", "help_of"), [
    (["check", "--frob"], "no such option: --frob", "check"),
    (["frob"], "no such command 'frob'", ""),
    (["chek"], "did you mean 'check'", ""),
    (["--frob", "check"], "no such option: --frob", ""),
    (["simulate"], "missing argument 'SYSTEM'", "simulate"),
    (["audit", "{path6}"], "missing argument 'CERTIFICATE'", "audit"),
    (["check", "--jobs", "two", "{path6}"], "invalid value for '--jobs'", "check"),
    (["simulate", "{path6}", "--t-end", "soon"], "invalid value for '--t-end'", "simulate"),
    (["simulate", "{path6}", "--design", "zero", "--t-end"],
     "option '--t-end' requires an argument", "simulate"),
    (["check", "{path6}", "{path6}"], "unexpected extra argument", "check"),
    (["--debug"], "missing command", ""),
])
def test_usage_error_is_one_line(files, args, says, help_of):
    args = [a.format(path6=files["path6"]) for a in args]
    line = assert_bad_input(*invoke(*args), empty_stdout=True)
    assert says.lower() in line.lower(), line
    assert line.endswith(f"(see: retro-lmi {help_of} --help)".replace("  ", " ")), line


def test_bad_choice_is_one_line():
    line = assert_bad_input(*invoke("check", "--example", "path6", "--method", "fast"))
    assert line == ("retro-lmi: error: --method 'fast': use auto, exact, brute, "
                    "certificate or search")


def test_usage_error_through_the_console_script(files):
    proc = _run("check", files["path6"], "--frob")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        "retro-lmi: error: no such option: --frob (Possible options: --jobs) (see: "
        "retro-lmi check --help)"]


def test_no_arguments_shows_the_help():
    rc, out, err = invoke()
    assert rc == 2 and (out + err).startswith("Usage: retro-lmi [OPTIONS] COMMAND")


# ------------------------------------------------------------------ --debug anywhere
@pytest.mark.parametrize("where", [0, 1, 4])
def test_debug_anywhere(monkeypatch, where):
    def boom(*args: Any, **kwargs: Any) -> Any:
        raise IndexError("index 7 is out of bounds")

    monkeypatch.setattr(resilience, "check_assumption1", boom)
    args = ["check", "--example", "path6", "-q"]
    args.insert(where, "--debug")
    rc, _, err = invoke(*args)
    assert rc == EXIT_INTERNAL
    assert err.startswith("Traceback (most recent call last):"), err
    assert err.rstrip("\n").splitlines()[-1] == (
        "retro-lmi: internal error: IndexError: index 7 is out of bounds (a bug; please "
        "report it with the traceback above)")
    rc, _, err = invoke("check", "--example", "path6", "-q")
    assert rc == EXIT_INTERNAL and "Traceback" not in err and len(err.splitlines()) == 1


# ------------------------------------------------------------------ contradictions
@pytest.mark.parametrize("command", ["isolate", "simulate"])
@pytest.mark.parametrize("arm_after", ["100", "10"])
def test_arm_after_past_the_horizon_is_refused(files, command, arm_after):
    line = assert_bad_input(*invoke(command, files["path6"], "--design", "zero",
                                    "--t-end", "10", "--arm-after", arm_after, "-q"
                                    if command == "isolate" else "--json"),
                            empty_stdout=True)
    assert "--arm-after" in line and "--t-end" in line, line


# ------------------------------------------------------------------ numbers in files
def test_entries_nan_and_overflowing_are_bad_input(files):
    line = assert_bad_input(*invoke("check", files["nan"], "-q"), empty_stdout=True)
    assert "subsystem 's1', key 'A': entry [0][0] = nan is not finite" in line, line
    line = assert_bad_input(*invoke("check", files["huge"], "-q"), empty_stdout=True)
    assert "subsystem 's1', key 'A': entry [0][0] = 1e+300 is too large" in line, line
    assert f"{MAX_INPUT_MAGNITUDE:.2g}" in line and "overflows float64" in line
    line = assert_bad_input(*invoke("verify", files["path6"], files["huge_gains"]),
                            empty_stdout=True)
    assert "subsystem 's2', key 'gains': entry [0][0] = 1e+300 is too large" in line


@pytest.mark.parametrize(("args", "says"), [
    (["--x0", '{"s1": [1e300, 0]}'], "--x0 's1': 1e+300 is too large"),
    (["--noise", "y=1e300"], "--noise item 'y=1e300': sigma is too large"),
])
def test_overflowing_start_or_noise_is_bad_input(files, args, says):
    line = assert_bad_input(*invoke("simulate", files["path6"], "--design", "zero",
                                    "--t-end", "2", "--attack", "s1:r[0]:step:1@1", *args),
                            empty_stdout=True)
    assert says in line, line


def test_largest_allowed_entry_squares_without_overflow():
    assert MAX_INPUT_MAGNITUDE * MAX_INPUT_MAGNITUDE < math.inf
    above = math.nextafter(MAX_INPUT_MAGNITUDE, math.inf)
    assert above * above == math.inf


def test_noise_file_with_an_overflowing_entry(tmp_path):
    noise = tmp_path / "noise.json"
    noise.write_text(json.dumps({"format": "retro-lmi/noise@1",
                                 "default": {"process": 1e300, "sensor": 1.0}}))
    line = assert_bad_input(*invoke("design", "--example", "path6", "--noise-cov", noise))
    assert "process noise covariance W" in line and "too large" in line, line


@pytest.fixture(scope="module")
def bad_grids(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    pp = pytest.importorskip("pandapower")
    pn = pytest.importorskip("pandapower.networks")
    d = tmp_path_factory.mktemp("bad_grids")
    out = {}
    for key, column, value in (("nan", "r_ohm_per_km", float("nan")),
                               ("huge", "x_ohm_per_km", 1e300)):
        net = pn.case33bw()
        net.line.loc[net.line.index[3], column] = value
        out[key] = d / f"{key}.json"
        pp.to_json(net, str(out[key]))
    return out


@pytest.mark.parametrize(("key", "says"), [
    ("nan", "line 3 (3 - 4): r_ohm_per_km = nan is not finite"),
    ("huge", "line 3 (3 - 4): x_ohm_per_km = 1e+300 is too large"),
])
def test_grid_with_a_bad_line_parameter(bad_grids, key, says):
    line = assert_bad_input(*invoke("grid", bad_grids[key], "--dg-buses", "17,32"),
                            empty_stdout=True)
    assert says in line and "net.line" in line, line


# ------------------------------------------------------------------ empty D-region
@pytest.mark.parametrize(("args", "says"), [
    (["--region", "decay=5,disk=-3:1"],
     "--region 'decay=5,disk=-3:1': the region is empty: no z satisfies Re z < -5 and "
     "|z - (-3)| < 1 (on the real axis: -4 < z < -5)"),
    (["--region", "disk=-3:1", "--decay", "5"],
     "--region 'disk=-3:1' with --decay 5: the region is empty"),
    (["--region", "disk=-3:1,sector=0.5,decay=4.5"], "the region is empty"),
    (["--region", "disk=2:1,sector=45deg"], "the region is empty"),
    (["--region", "disk=2:1"], "the region has no stable point"),
])
def test_empty_region_is_bad_input(args, says):
    line = assert_bad_input(*invoke("design", "--example", "path6", *args),
                            empty_stdout=True)
    assert says in line, line
    assert "infeasible" not in line


def test_region_emptiness_in_the_library():
    with pytest.raises(InvalidOptionError, match="the region is empty"):
        Region(decay=5.0, disk=(-3.0, 1.0))
    assert Region(decay=1.0, disk=(-3.0, 2.5)).real_interval() == (-5.5, -1.0)
    assert Region(disk=(-3.0, 1.0), sector=0.1).real_interval() == (-4.0, -2.0)
    assert Region(decay=-1.0).real_interval() == (float("-inf"), 1.0)
