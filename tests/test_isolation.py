"""Tests for :func:`retro_lmi.timedomain.isolation.isolate` and ``retro-lmi isolate``.

Independent checks:

* the matrix's diagonal equals the detection times of ``compare_designs`` and of
  ``retro-lmi simulate --json`` for the same runs (with ``far``: the median delay of
  ``delay_at_far`` plus the attack start);
* a closed form for a one-way coupled pair ``a -> b`` of scalar subsystems, derived
  here. With the zero observer (``H = 0``) the estimation error follows the plant driven
  by the attack; for a unit step on ``r_a`` at ``t = 1`` and ``tau = t - 1``::

      x_a' = -x_a + r_a,          e_a = 1 - exp(-tau)
      x_b' = -2 x_b + k x_a,      e_b = k (1 - exp(-tau))^2 / 2

  (check: ``e_b' + 2 e_b = k (1 - exp(-tau)) = k e_a``). Each test is normalised by
  its own subsystem's DC gain (``gamma_a = 1``, ``gamma_b = 1/2``), so the statistics
  are ``1 - exp(-tau)`` and ``k (1 - exp(-tau))^2`` against 0.95:

      tau_a = ln 20,              tau_b = -ln(1 - sqrt(0.95 / k))   (k > 0.95).

  For ``k = 1``: ``tau_b = 3.676 > tau_a = 2.996``: a alarms first (correct, margin
  0.680 s). For ``k = 2``: ``tau_b = 1.169 < tau_a``: the healthy b alarms first
  (wrong, margin -1.827 s) and, with auto-disconnect, b is cut. An attack on b:
  ``tau = ln 20 / 2``, and a never alarms (no path b -> a).
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from cli_helpers import assert_bad_input, invoke

import retro_lmi as rl
import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.compare import compare_designs
from retro_lmi.timedomain.isolation import Isolation, isolate

DT = 0.001


def _pair(k: float) -> Network:
    a = Subsystem("a", [[-1.0]], [[0.0]], [[1.0]], [[1.0]], B=[[1.0]])
    b = Subsystem("b", [[-2.0]], [[1.0]], [[0.0]], [[1.0]], B=[[1.0]])
    return Network([a, b], {("b", "a"): [[k]]}, name="one-way pair")


def _tau_b(k: float) -> float:
    return -math.log(1.0 - math.sqrt(0.95 / k))


@pytest.fixture(scope="module")
def path6(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("iso")
    system, gains = d / "p6.json", d / "g.json"
    rio.write_system(system, rio.load_example("path6"))
    rc, _, err = invoke("design", system, "-o", gains)
    assert rc == 0, err
    net = rio.read_system(system)
    return {"system": system, "gains": gains, "net": net, "H": rio.read_gains(gains, net)}


# ------------------------------------------------------------ the closed form
@pytest.mark.parametrize("k", [1.0, 2.0])
def test_one_way_pair_closed_form(k: float) -> None:
    iso = isolate(_pair(k), None, designs=["zero"], t_end=8.0, dt=DT)
    m = iso.matrix["zero"]
    tau_a, tau_b = math.log(20.0), _tau_b(k)
    assert m["a"]["a"] == pytest.approx(1.0 + tau_a, abs=DT)
    assert m["a"]["b"] == pytest.approx(1.0 + tau_b, abs=DT)
    assert m["b"]["b"] == pytest.approx(1.0 + math.log(20.0) / 2.0, abs=DT)
    assert m["b"]["a"] is None
    first_a = tau_a < tau_b
    assert iso.correct["zero"]["a"] is first_a
    assert iso.order["zero"]["a"] == (["a", "b"] if first_a else ["b", "a"])
    assert iso.margin["zero"]["a"] == pytest.approx(tau_b - tau_a, abs=2 * DT)
    assert iso.status["zero"]["a"] == ("correct" if first_a else "wrong")
    assert iso.correct["zero"]["b"] and iso.margin["zero"]["b"] is None
    assert iso.wrong_cuts == {"zero": {"a": [], "b": []}}


def test_auto_disconnect_cuts_a_healthy_subsystem() -> None:
    # k = 2: b alarms first (closed form) and is cut although healthy
    iso = isolate(_pair(2.0), None, designs=["zero"], t_end=8.0, dt=DT,
                  auto_disconnect=True)
    assert iso.wrong_cuts["zero"] == {"a": ["b"], "b": []}
    assert iso.matrix["zero"]["a"]["b"] == pytest.approx(1.0 + _tau_b(2.0), abs=DT)
    assert iso.any_wrong and not iso.all_correct


def test_auto_disconnect_cuts_no_healthy_subsystem() -> None:
    # k = 1: a alarms first and is cut; afterwards b's residual never crosses
    iso = isolate(_pair(1.0), None, designs=["zero"], t_end=8.0, dt=DT,
                  auto_disconnect=True)
    assert iso.wrong_cuts["zero"] == {"a": [], "b": []}
    assert iso.all_correct and not iso.any_wrong


# ------------------------------------------------------------ against compare / simulate
def test_diagonal_equals_compare_designs(path6: dict[str, Any]) -> None:
    net, H = path6["net"], path6["H"]
    kw: dict[str, Any] = {"designs": ("zero", "conventional", "retrofit"), "t_end": 6.0}
    iso = isolate(net, H, **kw)
    cmp = compare_designs(net, H, **kw)
    for row in cmp.rows:
        assert row.attacked is not None
        assert iso.matrix[row.design][row.attacked][row.attacked] == row.detection_time
        for sid, d in row.detections.items():   # every detector, not only the diagonal
            got = iso.matrix[row.design][row.attacked][sid]
            assert (got is None) if math.isnan(d.time) else got == d.time


def test_diagonal_equals_simulate_json(path6: dict[str, Any]) -> None:
    iso = isolate(path6["net"], path6["H"], designs=["retrofit", "zero"], t_end=6.0)
    for sid in ("s2", "s5"):
        rc, out, err = invoke("simulate", path6["system"], path6["gains"], "--design",
                              "retrofit,zero", "--attack", f"{sid}:r[0]:step:1@1",
                              "--t-end", "6", "--json")
        assert rc == 0, err
        rep = json.loads(out)["designs"]
        for d in ("retrofit", "zero"):
            # isolate steps its scenarios together (Simulator.run_batch), simulate runs
            # one: the same times to rounding
            got, want = iso.matrix[d][sid], rep[d]["detection_times"]
            assert got.keys() == want.keys()
            for k, v in want.items():
                assert (got[k] is None) if v is None else got[k] == pytest.approx(v, rel=1e-12)
            assert iso.matrix[d][sid][sid] == pytest.approx(1.0 + rep[d]["detection_delay"])


def test_far_diagonal_equals_compare_delay_at_far(path6: dict[str, Any]) -> None:
    net, H = path6["net"], path6["H"]
    kw: dict[str, Any] = {"designs": ["retrofit"], "attacks": ["s3:r[0]:step:1@1"],
                          "t_end": 4.0, "noise": {"y": 0.05}, "far": 20.0, "runs": 3,
                          "calibration_seconds": 200.0}
    iso = isolate(net, H, **kw)
    cmp = compare_designs(net, H, **kw)
    r = cmp.rows[0].delay_at_far["normalized"]
    assert iso.matrix["retrofit"]["s3"]["s3"] == pytest.approx(1.0 + r.median_delay,
                                                               abs=1e-9)
    e = iso.entry("retrofit", "s3")
    assert 0.0 <= e.correct_fraction <= 1.0
    assert iso.correct["retrofit"]["s3"] is (e.correct_fraction == 1.0)


# ------------------------------------------------------------ consistency, result object
def test_correct_margin_order_consistent_with_matrix(path6: dict[str, Any]) -> None:
    iso = isolate(path6["net"], path6["H"], designs=["zero", "retrofit"], t_end=6.0,
                  noise={"y": 0.02}, seed=3)
    for d, rows in iso.matrix.items():
        for a, times in rows.items():
            alarmed = {k: t for k, t in times.items() if t is not None}
            order = sorted(alarmed, key=lambda k: alarmed[k])
            assert iso.order[d][a] == order
            wrong = [t for k, t in alarmed.items() if k != a]
            assert iso.correct[d][a] is bool(a in alarmed and all(alarmed[a] < t
                                                                  for t in wrong))
            want = (min(wrong) - alarmed[a]) if wrong and a in alarmed else None
            assert iso.margin[d][a] == (None if want is None else pytest.approx(want))


def test_result_object(path6: dict[str, Any]) -> None:
    iso = isolate(path6["net"], path6["H"], designs=["zero"], t_end=6.0)
    assert isinstance(iso, Isolation) and rl.isolate is isolate and rl.Isolation is Isolation
    assert "isolate" in rl.__all__ and "Isolation" in rl.__all__
    assert repr(iso).startswith("Isolation(") and "<table>" in iso._repr_html_()
    d = json.loads(json.dumps(iso.to_dict(), allow_nan=False))
    assert {"matrix", "correct", "margin", "order", "wrong_cuts", "settings",
            "notes"} <= set(d)
    pytest.importorskip("pandas")
    frame = iso.to_frame()
    assert len(frame) == 6 * 6
    assert {"design", "attacked", "detector", "first_alarm", "rank"} <= set(frame.columns)


def test_refusals() -> None:
    net = _pair(1.0)
    with pytest.raises(InvalidOptionError, match="two scenarios attack a"):
        isolate(net, None, ["zero"], attacks=["a:r[0]:step:1@1", "a:r[0]:step:2@1"])
    with pytest.raises(InvalidOptionError, match="needs an attack"):
        isolate(net, None, ["zero"], attacks=[[]])
    with pytest.raises(InvalidOptionError, match="auto_disconnect"):
        isolate(net, None, ["zero"], noise={"y": 0.1}, far=1.0, auto_disconnect=True)


# ------------------------------------------------------------ the command
def test_cli_json_keys_and_exit_codes(path6: dict[str, Any], tmp_path: Any) -> None:
    rc, out, err = invoke("isolate", path6["system"], path6["gains"], "--t-end", "6",
                          "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert {"matrix", "correct", "margin", "order", "wrong_cuts", "settings",
            "notes"} <= set(rep)
    assert set(rep["matrix"]) == {"zero", "conventional", "retrofit"}
    iso = isolate(path6["net"], path6["H"], t_end=6.0)
    assert rep["matrix"] == iso.matrix and rep["correct"] == iso.correct
    # exit 1: the pair with k = 2 isolates wrongly and cuts the healthy b
    pair = tmp_path / "pair.json"
    rio.write_system(pair, _pair(2.0))
    rc, out, err = invoke("isolate", pair, "--design", "zero", "--auto-disconnect",
                          "--dt", "0.001", "--t-end", "8", "--json")
    assert rc == 1, err
    rep = json.loads(out)
    assert rep["wrong_cuts"]["zero"]["a"] == ["b"] and rep["correct"]["zero"]["a"] is False
    rc, out, _ = invoke("isolate", pair, "--design", "zero", "--t-end", "8")
    assert rc == 1 and "zero: first alarm" in out and "wrong" in out
    # exit 3: no alarm within the horizon (undecided)
    rc, out, _ = invoke("isolate", pair, "--design", "zero", "--t-end", "2")
    assert rc == 3 and "no alarm" in out


def test_cli_bad_input(path6: dict[str, Any]) -> None:
    assert "--runs" in assert_bad_input(*invoke("isolate", path6["system"], path6["gains"],
                                                "--runs", "3"))
    assert "--design" in assert_bad_input(*invoke("isolate", path6["system"],
                                                  path6["gains"], "--design", "bogus"))
    assert "GAINS.json" in assert_bad_input(*invoke("isolate", path6["system"]))
    assert "horizon" in assert_bad_input(*invoke("isolate", path6["system"], path6["gains"],
                                                 "--attack", "s3:r[0]:step:1@20"))
