"""Tests for :func:`retro_lmi.timedomain.compare.compare_designs` and the per-subsystem columns of
:class:`retro_lmi.timedomain.simulate.SimulationResult`.

* against ``retro-lmi simulate --json`` for the same runs (the CLI run here);
* against a closed form for a first-order loop (one scalar subsystem; the zero
  observer and a gain ``H``), derived below;
* subsystem ids holding brackets (``bus[3]``), which column-name parsing broke.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from cli_helpers import invoke
from numpy.testing import assert_allclose

import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack
from retro_lmi.timedomain.compare import Comparison, compare_designs, default_attacks
from retro_lmi.timedomain.simulate import SimulationResult, disconnect, simulate


def _json(obj: Any) -> Any:
    return json.loads(json.dumps(obj, allow_nan=False))


def _same(a: Any, b: Any, rel: float = 1e-12) -> bool:
    """Equal JSON, numbers to ``rel`` (several scenarios are stepped together by
    Simulator.run_batch, one by run: the same numbers to rounding)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, rel) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=rel, abs_tol=1e-15)
    return bool(a == b)


# ------------------------------------------------------------ against the CLI
@pytest.fixture(scope="module")
def path6(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("cmp")
    system, gains = d / "p6.json", d / "g.json"
    net = rio.load_example("path6")
    rio.write_system(system, net)
    rc, _, err = invoke("design", system, "-o", gains)
    assert rc == 0, err
    return {"net": net, "system": system, "gains": gains, "H": rio.read_gains(gains, net)}


def test_compare_designs_equals_simulate_json(path6: dict[str, Any]) -> None:
    rc, out, err = invoke("simulate", path6["system"], path6["gains"], "--design",
                          "zero,conventional,retrofit", "--attack", "s4:r[0]:step:1@1",
                          "--disconnect", "s5@4", "--t-end", "6", "--json")
    assert rc == 0, err
    cli = json.loads(out)
    cmp = compare_designs(path6["net"], path6["H"], attacks=["s4:r[0]:step:1@1"],
                          t_end=6.0, events=[disconnect(["s5"], 4.0)])
    assert [r.design for r in cmp.rows] == ["zero", "conventional", "retrofit"]
    for row in cmp.rows:
        assert _json(row.to_dict()) == cli["designs"][row.design], row.design
    frame = cmp.to_frame()
    assert list(frame["attacked"]) == ["s4"] * 3
    for rec, row in zip(frame.to_dict("records"), cmp.rows, strict=True):
        entry = cli["designs"][row.design]
        assert rec["detection_delay"] == entry["detection_delay"]
        assert rec["detection_time"] == entry["detection_times"]["s4"]
        assert rec["gamma"] == float(np.linalg.norm(entry["gamma"]["s4"]))
        assert rec["peak_deviation_healthy"] == max(entry["peak_deviation_healthy"].values())
        assert rec["false_alarms"] == sum(v["count"] for v in entry["false_alarms"].values())
        assert rec["attack"] == "s4:r[0]:step:1@1"


def test_compare_designs_with_noise_equals_simulate_json(path6: dict[str, Any]) -> None:
    rc, out, err = invoke("simulate", path6["system"], path6["gains"], "--attack",
                          "s2:r[0]:step:1@1", "--t-end", "4", "--noise", "y=0.01",
                          "--seed", "3", "--far", "2", "--runs", "2", "--json", "-q")
    assert rc == 0, err
    cli = json.loads(out)["designs"]["retrofit"]
    seen: list[tuple[str, int, int]] = []
    cmp = compare_designs(path6["net"], path6["H"], designs=["retrofit"],
                          attacks=[[Attack("s2", "r", 0, "step", 1.0, start=1.0)]],
                          t_end=4.0, noise={"y": 0.01}, seed=3, far=2.0, runs=2,
                          progress=lambda *a: seen.append(a))
    row = cmp.row("retrofit", "s2")
    assert _json(row.to_dict()) == cli
    assert seen == [("retrofit", k, 3) for k in range(4)]
    rec = cmp.to_frame().iloc[0]
    assert rec["delay_at_far"] == cli["delay_at_far"]["normalized"]["median_delay"]
    assert rec["delay_at_far_cusum"] == cli["delay_at_far"]["cusum"]["median_delay"]


def test_calibration_seconds_reaches_the_calibration_and_the_cli(path6: dict[str, Any]
                                                               ) -> None:
    """``calibration_seconds`` is passed to the calibration (the same numbers as
    ``delay_at_false_alarm_rate`` with it, and as ``--calibration-seconds``), recorded
    in the settings, with a note when it holds fewer than 20 expected false alarms."""
    from retro_lmi.timedomain.detect import delay_at_false_alarm_rate
    from retro_lmi.timedomain.simulate import Simulator

    attack = Attack("s2", "r", 0, "step", 1.0, start=1.0)
    cmp = compare_designs(path6["net"], path6["H"], designs=["retrofit"], attacks=[attack],
                          t_end=4.0, noise={"y": 0.01}, seed=3, far=2.0, runs=2,
                          calibration_seconds=40.0)
    got = cmp.rows[0].delay_at_far["cusum"]
    sim = Simulator(path6["net"], path6["H"], design="retrofit", dt=0.01)
    want = delay_at_false_alarm_rate(sim, attack, test="cusum", noise={"y": 0.01},
                                     target_per_hour=2.0, t_end=4.0,
                                     calibration_seconds=40.0, runs=2, seed=3)
    assert got.threshold == want.threshold and got.delays == want.delays
    d = cmp.to_dict()
    assert d["calibration_seconds"] == 40.0 and cmp.calibration_seconds == 40.0
    assert len(cmp.notes) == 1 and "calibrated on 40 s of noise" in cmp.notes[0]
    assert d["notes"] == cmp.notes and "calibrated on 40 s of noise" in repr(cmp)
    rc, out, err = invoke("simulate", path6["system"], path6["gains"], "--design",
                          "retrofit", "--attack", "s2:r[0]:step:1@1", "--t-end", "4",
                          "--noise", "y=0.01", "--seed", "3", "--far", "2", "--runs", "2",
                          "--calibration-seconds", "40", "--json", "-q")
    assert rc == 0, err
    assert _json(cmp.rows[0].to_dict()) == json.loads(out)["designs"]["retrofit"]
    # 20 false alarms expected at 80/h in 900 s: no note
    long = compare_designs(path6["net"], path6["H"], designs=["zero"], attacks=[attack],
                           t_end=4.0, noise={"y": 0.01}, far=80.0, runs=1,
                           calibration_seconds=900.0)
    assert long.notes == [] and long.to_dict()["calibration_seconds"] == 900.0
    for bad in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(InvalidOptionError, match="calibration_seconds"):
            compare_designs(path6["net"], path6["H"], designs=["zero"], attacks=[attack],
                            calibration_seconds=bad)


def test_default_attacks_are_the_cli_runs_one_per_subsystem(path6: dict[str, Any]) -> None:
    net = path6["net"]
    assert [a.label for a in default_attacks(net)] == [f"s{k}:r[0]:step:1@1"
                                                       for k in range(1, 7)]
    cmp = compare_designs(net, path6["H"], designs=["zero", "retrofit"], t_end=3.0)
    assert [(r.design, r.attacked) for r in cmp.rows] == \
        [(d, f"s{k}") for d in ("zero", "retrofit") for k in range(1, 7)]
    for sid in ("s1", "s6"):
        rc, out, err = invoke("simulate", path6["system"], path6["gains"], "--design",
                              "zero,retrofit", "--attack", f"{sid}:r[0]:step:1@1",
                              "--t-end", "3", "--json")
        assert rc == 0, err
        for d, entry in json.loads(out)["designs"].items():
            assert _same(_json(cmp.row(d, sid).to_dict()), entry)


def test_comparison_repr_html_dict_plot(path6: dict[str, Any]) -> None:
    cmp = compare_designs(path6["net"], path6["H"], designs=["zero", "retrofit"],
                          attacks=["s3:r[0]:step:1@1", "s4:r[0]:step:1@1"], t_end=3.0,
                          keep_results=True)
    assert isinstance(cmp, Comparison)
    text = repr(cmp)
    assert text.splitlines()[1].split() == ["design", "attacked", "detection_delay", "gamma",
                                            "peak_deviation_healthy", "false_alarms"]
    assert len(text.splitlines()) == 2 + 4
    assert "<table>" in cmp._repr_html_() and "<td>s4</td>" in cmp._repr_html_()
    doc = _json(cmp.to_dict())
    assert [(r["design"], r["attacked"]) for r in doc["rows"]] == [
        ("zero", "s3"), ("zero", "s4"), ("retrofit", "s3"), ("retrofit", "s4")]
    assert len(cmp.plot().axes) == 2                 # residuals: one panel per design
    assert len(cmp.plot("delays").axes) == 1
    assert cmp.row("retrofit", "s4").result is not None
    with pytest.raises(InvalidOptionError, match="far needs noise"):
        compare_designs(path6["net"], path6["H"], far=1.0)


# ------------------------------------------------- closed form, first-order loop
A_, B_, C_, H_ = -1.0, 2.0, 1.5, -2.0
T0, AMP, DT, T_END = 1.0, 0.5, 0.001, 4.0


def _scalar(sid: str = "a") -> Network:
    return Network([Subsystem(sid, [[A_]], [[0.0]], [[0.0]], [[C_]], B=[[B_]])], name="loop")


def _closed_form(lam: float, t: np.ndarray) -> np.ndarray:
    """Residual of a step ``AMP`` at ``T0`` on the reference of ``x' = a x + b r``,
    ``y = c x``, observed by ``x_hat' = a x_hat + b r + H (c x_hat - y)`` (the retrofit
    observer of a single uncoupled subsystem is this one: ``chi`` does not reach
    ``y_hat``). The error ``e = x_hat - x`` obeys ``e' = lam e - b AMP`` from ``T0`` on
    with ``lam = a + H c`` and ``e(T0) = 0``, so ``e = (b AMP / lam)(1 - exp(lam (t -
    T0)))`` and the residual ``y - y_hat = -c e``."""
    tau = np.maximum(t - T0, 0.0)
    return -C_ * (B_ * AMP / lam) * (1.0 - np.exp(lam * tau))


@pytest.mark.parametrize(("design", "lam"), [("zero", A_), ("conventional", A_ + H_ * C_),
                                             ("retrofit", A_ + H_ * C_)])
def test_first_order_loop_closed_form(design: str, lam: float) -> None:
    thr = 0.9
    cmp = compare_designs(_scalar(), {"a": [[H_]]}, designs=[design],
                          attacks=[Attack("a", "r", 0, "step", AMP, start=T0)], t_end=T_END,
                          dt=DT, threshold=thr, keep_results=True)
    row = cmp.rows[0]
    gamma = C_ * B_ / -lam                                   # DC gain per unit attack
    assert_allclose(row.gamma["a"], [gamma], rtol=1e-12)
    res = row.result
    assert res is not None
    assert_allclose(res.residual_of("a")[:, 0], _closed_form(lam, res.t), rtol=0,
                    atol=1e-12)
    assert_allclose(row.residual_final["a"], [_closed_form(lam, np.array([T_END]))[0]],
                    rtol=1e-10)
    # the statistic AMP^-1 |eps| / gamma = 1 - exp(lam tau) crosses thr at
    # tau = ln(1 / (1 - thr)) / -lam (interpolated linearly between samples: the error
    # is below dt^2 |lam| / 8 / (1 - thr))
    tau = math.log(1.0 / (1.0 - thr)) / -lam
    assert abs(row.detection_delay - tau) < DT ** 2 * abs(lam) / (8 * (1 - thr)) + 1e-12
    assert row.detection_note == "detected" and row.false_alarms == 0
    assert row.peak_deviation_healthy == {}


# ------------------------------------------------------------- ids with brackets
def test_ids_with_brackets() -> None:
    subs = [Subsystem(f"bus[{k}]", [[-1.0 - k]], [[1.0]], [[1.0]], [[1.0], [2.0]],
                      B=[[1.0]]) for k in (3, 4)]
    net = Network(subs, {("bus[3]", "bus[4]"): [[0.1]], ("bus[4]", "bus[3]"): [[0.2]]})
    res = simulate(net, None, 2.0, design="zero", x0=[1.0, 2.0])
    assert_allclose(res.residual_of("bus[3]"), res.residual[:, 0:2], rtol=0, atol=0)
    assert_allclose(res.residual_of("bus[4]"), res.residual[:, 2:4], rtol=0, atol=0)
    assert_allclose(res.output_of("bus[4]"), res.y[:, 2:4], rtol=0, atol=0)
    assert res.columns("x_hat", "bus[4]") == slice(1, 2)
    # a result built by hand (no slices) finds them from the column names, unparsed
    fields = {k: getattr(res, k) for k in SimulationResult.__dataclass_fields__
              if k != "slices"}
    again = SimulationResult(**fields)
    assert again.slices == res.slices
    with pytest.raises(InvalidOptionError, match="unknown subsystem id 'bus'"):
        res.residual_of("bus")
    cmp = compare_designs(net, None, designs=["zero"], t_end=4.0)
    assert [r.attacked for r in cmp.rows] == ["bus[3]", "bus[4]"]
    for r in cmp.rows:
        assert len(r.residual_final["bus[3]"]) == 2 and len(r.residual_final["bus[4]"]) == 2
        assert math.isfinite(r.detection_delay)
        assert set(r.peak_deviation_healthy) == {"bus[3]", "bus[4]"} - {r.attacked}


def test_bad_options() -> None:
    net = _scalar()
    with pytest.raises(InvalidOptionError, match="threshold"):
        compare_designs(net, None, designs=["zero"], threshold=0.0)
    with pytest.raises(InvalidOptionError,
                       match="auto_disconnect needs attacks in every scenario"):
        compare_designs(net, None, designs=["zero"], attacks=[[]], auto_disconnect=True)
    with pytest.raises(InvalidOptionError, match="needs gains"):
        compare_designs(net, None, designs=["retrofit"])
    row = compare_designs(net, None, designs=["zero"], attacks=[[]], t_end=1.0).rows[0]
    assert row.to_dict()["detection_note"] == "no attack" and row.attacked is None
