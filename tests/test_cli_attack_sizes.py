"""``retro-lmi simulate`` / ``isolate`` with an attack whose numbers cannot be computed
with: not finite, or larger in magnitude than
:data:`retro_lmi.numerics.MAX_INPUT_MAGNITUDE` (a 1e300 step was simulated and printed
a peak deviation of 2e299). Exit 2, one line naming the attack and the parameter, no
traceback, nothing on stdout; also in a separate process."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import assert_bad_input, invoke

import retro_lmi.io as rio
from retro_lmi.generators import radial_feeder

TOO_LARGE = r"is too large \(\|x\| > 1\.3e\+154: its square overflows float64\)$"
NOT_FINITE = r"is not finite \(as a float\)$"


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("attack_sizes") / "f3.json"
    rio.write_system(path, radial_feeder(3))
    return path


CASES = [
    ("s1:r[0]:step:1e300@1", r"attack s1:r\[0\]:step:1e\+300@1: amplitude = 1e\+300 "
     + TOO_LARGE),
    ("s1:r[0]:step:nan@1", r"attack s1:r\[0\]:step:nan@1: amplitude = nan " + NOT_FINITE),
    ("s1:r[0]:step:inf@1", r"attack s1:r\[0\]:step:inf@1: amplitude = inf " + NOT_FINITE),
    ("s1:r[0]:step:-inf@1", r"amplitude = -inf " + NOT_FINITE),
    ("s1:r[0]:ramp:1e300@1", r"attack s1:r\[0\]:ramp:1e\+300@1: amplitude \(the ramp's "
     r"slope per second\) = 1e\+300 " + TOO_LARGE),
    ("s1:r[0]:ramp:nan@1", r"amplitude \(the ramp's slope per second\) = nan " + NOT_FINITE),
    # the slope is below the limit, its value by the horizon (10 s) is not
    ("s1:r[0]:ramp:1e154@1", r"attack s1:r\[0\]:ramp:1e\+154@1: amplitude \(the ramp's "
     r"slope per second\) = 1e\+154 reaches 9e\+154 by t_end = 10, which " + TOO_LARGE),
    ("s1:r[0]:sin:1e300,1@1", r"attack s1:r\[0\]:sin:1e\+300,1@1: amplitude = 1e\+300 "
     + TOO_LARGE),
    ("s1:r[0]:sin:1,1e300@1", r"attack s1:r\[0\]:sin:1,1e\+300@1: freq \(rad/s\) = 1e\+300 "
     + TOO_LARGE),
    ("s1:r[0]:sin:1,nan@1", r"freq \(rad/s\) = nan " + NOT_FINITE),
    ("s1:r[0]:sin:inf,1@1", r"amplitude = inf " + NOT_FINITE),
    ("s1:r[0]:pulse:1e300,0.5@1", r"attack s1:r\[0\]:pulse:1e\+300,0\.5@1: amplitude = "
     r"1e\+300 " + TOO_LARGE),
    ("s1:r[0]:pulse:1,1e300@1", r"attack s1:r\[0\]:pulse:1,1e\+300@1: duration = 1e\+300 "
     + TOO_LARGE),
    ("s1:r[0]:pulse:1,inf@1", r"duration = inf " + NOT_FINITE),
    ("s1:r[0]:step:1@nan", r"attack s1:r\[0\]:step:1@nan: start = nan " + NOT_FINITE),
]


@pytest.mark.parametrize(("attack", "match"), CASES)
def test_simulate_refuses_attack_numbers(system: Path, attack: str, match: str) -> None:
    line = assert_bad_input(*invoke("simulate", system, "--design", "zero", "--attack",
                                    attack), empty_stdout=True)
    assert re.search(r"^retro-lmi: error: .*" + match, line), line


@pytest.mark.parametrize(("attack", "match"), [CASES[0], CASES[8]])
def test_isolate_refuses_attack_numbers(system: Path, attack: str, match: str) -> None:
    line = assert_bad_input(*invoke("isolate", system, "--design", "zero", "--attack",
                                    attack), empty_stdout=True)
    assert re.search(match, line), line


def test_limit_itself_is_accepted(system: Path) -> None:
    """1e154 (below the limit, 1.34e154) as a step is simulated (exit 0)."""
    rc, out, err = invoke("simulate", system, "--design", "zero", "--attack",
                          "s1:r[0]:step:1e154@1")
    assert rc == 0, err


def test_separate_process_one_line(system: Path) -> None:
    """The installed entry point: exit 2, one line, no traceback, no numpy warning."""
    res = subprocess.run([sys.executable, "-m", "retro_lmi", "simulate", str(system),
                          "--design", "zero", "--attack", "s1:r[0]:step:1e300@1"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert res.stdout == ""
    lines = res.stderr.rstrip("\n").split("\n")
    assert len(lines) == 1, res.stderr
    assert re.match(r"^retro-lmi: error: attack s1:r\[0\]:step:1e\+300@1: amplitude = "
                    r"1e\+300 " + TOO_LARGE, lines[0]), lines[0]
