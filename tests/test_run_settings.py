"""RunSettings: one validated settings object for the time domain (issue 22, item 1).

* Keyword arguments and ``settings=`` are the same run: the comparisons, isolations and
  separation reports agree number for number.
* Every combination rule is in ``RunSettings.validate``: each raises a ``SettingError``
  whose library message names parameters (never flags), and whose CLI message names the
  flags of ``cli.common.SETTING_FLAGS`` (checked for every parameter any rule names).
* The object is frozen, validation is idempotent, unknown options are a TypeError.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke

import retro_lmi as rl
from retro_lmi.cli.common import SETTING_FLAGS
from retro_lmi.generators import radial_feeder
from retro_lmi.io import write_system
from retro_lmi.timedomain import RunSettings
from retro_lmi.timedomain.compare import compare_designs
from retro_lmi.timedomain.isolation import isolate
from retro_lmi.timedomain.separation import separation_report
from retro_lmi.timedomain.settings import SettingError, attack_scenarios
from retro_lmi.timedomain.simulate import disconnect

NET = radial_feeder(3)
STEP = "s2:r[0]:step:1@1"

# (settings, scenarios, task, parameters the message must name)
RULES = [
    (dict(t_end=0.0), None, "compare", ("t_end",)),
    (dict(t_end=math.nan), None, "compare", ("t_end",)),
    (dict(dt=-0.1), None, "compare", ("dt",)),
    (dict(dt=20.0), None, "compare", ("dt", "t_end")),
    (dict(dt=5e-8, t_end=1e-5), None, "compare", ("dt",)),
    (dict(threshold=0.0), None, "compare", ("threshold",)),
    (dict(far=-1.0, noise={"y": 0.1}), None, "compare", ("far",)),
    (dict(far=1.0), None, "compare", ("far", "noise")),
    (dict(far=1.0, noise={"y": 0.0}), None, "compare", ("far", "noise")),
    (dict(far=1.0, noise={"y": 0.1}, auto_disconnect=True), None, "compare",
     ("far", "auto_disconnect")),
    (dict(far=1.0, noise={"y": 0.1}, events=(disconnect("s3", 2.0),)), None, "compare",
     ("far", "events")),
    (dict(runs=5), None, "compare", ("runs", "far")),
    (dict(calibration_seconds=60.0), None, "compare", ("calibration_seconds", "far")),
    (dict(roc=True), None, "compare", ("roc", "far")),
    (dict(test="chi2"), None, "compare", ("test", "far")),
    (dict(test="chi2", far=1.0, noise={"y": 0.1}), None, "compare", ("test",)),
    (dict(far=1.0, noise={"y": 0.1}, runs=0), None, "compare", ("runs",)),
    (dict(far=1.0, noise={"y": 0.1}, calibration_seconds=0.0), None, "compare",
     ("calibration_seconds",)),
    (dict(far=1.0, noise={"y": 0.1}, roc_horizon=2.0), None, "compare",
     ("roc_horizon", "roc")),
    (dict(restore_after=1.0), None, "compare", ("restore_after", "auto_disconnect")),
    (dict(restore_after=-1.0, auto_disconnect=True), None, "compare", ("restore_after",)),
    (dict(seed=3), None, "compare", ("seed", "noise")),
    (dict(seed=-1, noise={"y": 0.1}), None, "compare", ("seed",)),
    (dict(arm_after=-1.0), None, "compare", ("arm_after",)),
    (dict(arm_after=10.0, t_end=10.0), None, "compare", ("arm_after", "t_end")),
    (dict(gamma="global"), None, "compare", ("gamma",)),
    (dict(after_cut="sometimes"), None, "compare", ("after_cut",)),
    (dict(noise={"z": 0.1}), None, "compare", ("noise",)),
    (dict(noise={"y": -0.1}), None, "compare", ("noise",)),
    (dict(x0=[1.0, 2.0]), None, "compare", ("x0",)),
    (dict(e0={"nope": [1.0]}), None, "compare", ("e0",)),
    (dict(auto_disconnect=True), [()], "compare", ("auto_disconnect", "attacks")),
    (dict(far=1.0, noise={"y": 0.1}), [()], "compare", ("far", "attacks")),
    (dict(threshold=0.5), [()], "compare", ("threshold", "attacks")),
    (dict(), [()], "isolate", ("attacks",)),
    (dict(), "twice", "isolate", ("attacks",)),
    (dict(far=1.0, noise={"y": 0.1}), "pair", "isolate", ("far", "attacks")),
    (dict(noise={"y": 0.1}), None, "separation", ("noise",)),
    (dict(auto_disconnect=True), None, "separation", ("auto_disconnect",)),
    (dict(after_cut="unchanged"), None, "separation", ("after_cut",)),
]


def _scenarios(spec):
    if spec == "twice":
        return attack_scenarios(NET, [STEP, "s2:r[0]:step:2@1"], 10.0)
    if spec == "pair":
        return attack_scenarios(NET, [[STEP, "s3:r[0]:step:1@1"]], 10.0)
    return spec


@pytest.mark.parametrize(("options", "scenarios", "task", "names"), RULES)
def test_every_rule_names_its_parameters(options, scenarios, task, names):
    with pytest.raises(SettingError) as info:
        RunSettings(**options).validate(NET, _scenarios(scenarios), task=task)
    err = info.value
    assert err.parameters[:len(names)] == names or set(names) <= set(err.parameters), (
        err.parameters, str(err))
    library = str(err)
    assert "--" not in library, library          # the library names parameters only
    for name in names:
        assert re.search(rf"\b{name}\b", library), library
    cli = err.named(SETTING_FLAGS)
    for name in names:
        assert SETTING_FLAGS[name] in cli, cli    # the CLI names the flags


def test_every_setting_has_a_flag():
    """Every field a rule can name is in the CLI's one table of flags."""
    fields = {f.name for f in dataclasses.fields(RunSettings)} - {"checked_for"}
    assert fields - set(SETTING_FLAGS) == set()
    assert {"attacks"} <= set(SETTING_FLAGS)


def test_frozen_idempotent_and_unknown_options():
    s = RunSettings(t_end=4.0, noise={"y": 0.01}, far=2.0, runs=3, x0={"s1": [1.0, 0.0]})
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t_end = 5.0  # type: ignore[misc]
    v = s.validate(NET)
    w = v.validate(NET)
    assert v.to_dict(NET) == w.to_dict(NET) and v.checked_for == NET.name
    np.testing.assert_array_equal(v.x0, np.r_[1.0, 0.0, np.zeros(4)])
    # the defaults a run uses, from the not-given fields
    assert (v.n_runs, v.noise_seed, v.test_threshold, v.cut_mode) == (3, 0, 0.95, "separate")
    assert v.calibration_length == 20 * 3600 / 2.0
    with pytest.raises(TypeError, match="unknown run setting.*horizon"):
        RunSettings.build(horizon=3.0)
    with pytest.raises(TypeError, match="settings: give a RunSettings"):
        RunSettings.build({"t_end": 3.0})  # type: ignore[arg-type]
    assert RunSettings.build(s, t_end=6.0).t_end == 6.0 and s.t_end == 4.0


def _same(a, b):
    """Two result dicts equal number for number (nan equal to nan)."""
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True,
                                                                       default=str)


def test_keywords_and_settings_are_the_same_run():
    kw = dict(t_end=6.0, dt=0.02, noise={"y": 0.01}, seed=4, threshold=0.8,
              x0={"s1": [0.5, 0.0]}, arm_after=0.5, gamma="local")
    by_kw = compare_designs(NET, None, "zero", [STEP], **kw)
    by_settings = compare_designs(NET, None, "zero", [STEP], RunSettings(**kw))
    mixed = compare_designs(NET, None, "zero", [STEP], RunSettings(**kw), t_end=6.0)
    _same(by_kw.to_dict(), by_settings.to_dict())
    _same(by_kw.to_dict(), mixed.to_dict())
    # the settings change the run: another threshold, another detection time
    other = compare_designs(NET, None, "zero", [STEP], RunSettings(**{**kw, "threshold": 0.4}))
    assert other.rows[0].detection_delay < by_kw.rows[0].detection_delay


def test_isolate_and_separation_take_the_settings():
    s = RunSettings(t_end=6.0, dt=0.02)
    _same(isolate(NET, None, "zero", settings=s).to_dict(),
          isolate(NET, None, "zero", t_end=6.0, dt=0.02).to_dict())
    a = separation_report(NET, None, STEP, "zero", s)
    b = separation_report(NET, None, STEP, ["zero"], t_end=6.0, dt=0.02)
    _same(a.to_dict(), b.to_dict())
    with pytest.raises(SettingError, match="noise"):
        separation_report(NET, None, STEP, "zero", s, noise={"y": 0.1})


def test_rl_exports_the_settings():
    assert rl.RunSettings is RunSettings


@pytest.mark.parametrize(("flags", "words"), [
    (["--runs", "3"], "--runs applies to the Monte Carlo of --far; give --far or drop --runs"),
    (["--attack", STEP, "--noise", "y=0.1", "--far", "1", "--auto-disconnect"],
     "--far with --auto-disconnect is not supported"),
    (["--attack", STEP, "--arm-after", "12"], "--arm-after 12 is not before --t-end 10"),
    (["--attack", STEP, "--gamma", "global"], "--gamma 'global': use network or local"),
])
def test_cli_words_the_rules_with_flags(tmp_path, flags, words):
    path = tmp_path / "net.json"
    write_system(path, NET)
    line = assert_bad_input(*invoke("simulate", str(path), "--design", "zero", *flags))
    assert words in line, line
    assert not re.search(r"(?<!-)\b(auto_disconnect|arm_after|t_end)\b", line), line
