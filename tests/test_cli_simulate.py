"""Tests for ``retro-lmi simulate`` through ``typer.testing.CliRunner``.

The JSON contract, the files written, closed-loop disconnection, the Monte Carlo
delays, and bad input (exit 2, one line on stderr, nothing written). The zero
observer's numbers are checked against the plant's DC gain and step response computed
here from the raw system file with numpy/scipy.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input as _assert_bad_input
from cli_helpers import invoke
from numpy.testing import assert_allclose
from typer.testing import CliRunner

import retro_lmi.io as rio

PNG = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()





def assert_bad_input(rc: int, stdout: str, stderr: str) -> str:
    return _assert_bad_input(rc, stdout, stderr, empty_stdout=True)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("cli_sim")
    system = d / "p6.json"
    rio.write_system(system, rio.load_example("path6"))
    gains = d / "g.json"
    rc, out, err = invoke("design", system, "-o", gains)
    assert rc == 0, err
    assert gains.is_file()
    return {"dir": d, "system": system, "gains": gains}


def _plant(system: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(A_cl, B_cl, C_cl) of the full network from the raw JSON (no retro_lmi code)."""
    doc = json.loads(system.read_text(encoding="utf-8"))
    subs = doc["subsystems"]
    ids = [s["id"] for s in subs]

    def get(s: dict, k: str, shape: tuple[int, int]) -> np.ndarray:
        return np.array(s[k], dtype=float).reshape(shape) if k in s else np.zeros(shape)

    n = [len(s["A"]) for s in subs]
    p = [np.array(s["L"], dtype=float).reshape(n[k], -1).shape[1] for k, s in enumerate(subs)]
    q = [len(s["W"]) for s in subs]
    l_ = [len(s["C"]) for s in subs]
    m = [np.array(s["B"], dtype=float).reshape(n[k], -1).shape[1] if "B" in s else 0
         for k, s in enumerate(subs)]
    bd = {key: sla.block_diag(*[get(s, key, shp) for s, shp in zip(subs, shapes, strict=True)])
          for key, shapes in (("A", list(zip(n, n, strict=True))),
                              ("L", list(zip(n, p, strict=True))),
                              ("W", list(zip(q, n, strict=True))),
                              ("C", list(zip(l_, n, strict=True))),
                              ("B", list(zip(n, m, strict=True))),
                              ("Z", list(zip(q, p, strict=True))),
                              ("E", list(zip(l_, p, strict=True))))}
    po, qo = np.cumsum([0] + p), np.cumsum([0] + q)
    M = np.zeros((po[-1], qo[-1]))
    for c in doc["couplings"]:
        i, j = ids.index(c["to"]), ids.index(c["from"])
        M[po[i]:po[i + 1], qo[j]:qo[j + 1]] = np.array(c["M"], dtype=float)
    G = np.linalg.solve(np.eye(qo[-1]) - bd["Z"] @ M, bd["W"])
    return bd["A"] + bd["L"] @ M @ G, bd["B"], bd["C"] + bd["E"] @ M @ G, ids


# ------------------------------------------------------------- the main contract
@pytest.fixture(scope="module")
def main_run(files: dict[str, Path]) -> dict[str, Any]:
    d = files["dir"]
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--design",
                          "retrofit,zero", "--attack", "s4:r[0]:step:1.0@1.0",
                          "--disconnect", "s3,s4,s5@5", "--t-end", "10", "-o",
                          d / "run.npz", "--plot", d / "run.png", "--json")
    assert rc == 0, err
    return json.loads(out)


def test_simulate_json_contract(main_run: dict[str, Any]) -> None:
    ids = [f"s{k}" for k in range(1, 7)]
    assert main_run["t_end"] == 10.0 and main_run["dt"] == 0.01
    assert main_run["attacks"] == ["s4:r[0]:step:1@1"]
    assert set(main_run["designs"]) == {"retrofit", "zero"}
    for name, e in main_run["designs"].items():
        assert set(e["detection_times"]) == set(ids), name
        t4 = e["detection_times"]["s4"]
        assert isinstance(t4, float) and 1.0 < t4 < 10.0
        assert_allclose(e["detection_delay"], t4 - 1.0, rtol=1e-12, atol=1e-12)
        assert set(e["peak_deviation_healthy"]) == set(ids) - {"s4"}
        assert all(v >= 0 for v in e["peak_deviation_healthy"].values())
        assert set(e["gamma"]) == set(ids)
        assert all(len(v) == 1 and v[0] > 0 for v in e["gamma"].values())
        assert e["topology"] == [[0.0, ids], [5.0, ["s1", "s2", "s6"]]]
        assert e["alarms"] == {}


def test_simulate_zero_design_against_plant_closed_form(files: dict[str, Path],
                                                        main_run: dict[str, Any]) -> None:
    A, B, C, ids = _plant(files["system"])
    dc = C @ np.linalg.solve(-A, B)        # r -> y of the plant (D = 0)
    e = main_run["designs"]["zero"]
    # the zero observer's residual is the plant's response: gamma_i = plant DC gain r_i -> y_i
    for k, sid in enumerate(ids):
        assert_allclose(e["gamma"][sid], [dc[k, k]], rtol=1e-9, atol=0)
    # detection time of s4: first crossing of |y_4(t)| / gamma_4 = 0.95 (before t = 5)
    k4 = ids.index("s4")
    t = np.round(np.arange(0, 500) * 0.01, 12)          # up to the disconnection at 5
    x_ss = np.linalg.solve(-A, B[:, k4])
    step = sla.expm(A * 0.01)
    s, decay = [], np.eye(A.shape[0])                   # decay = expm(A (t - 1))
    for tt in t:
        if tt < 1.0 - 1e-12:
            s.append(0.0)
            continue
        s.append(abs(float(C[k4] @ (x_ss - decay @ x_ss))) / dc[k4, k4])
        decay = step @ decay
    s = np.array(s)
    j = int(np.nonzero(s > 0.95)[0][0])
    want = t[j - 1] + (0.95 - s[j - 1]) / (s[j] - s[j - 1]) * (t[j] - t[j - 1])
    assert_allclose(e["detection_times"]["s4"], want, rtol=0, atol=1e-9)
    assert_allclose(e["detection_delay"], want - 1.0, rtol=0, atol=1e-9)


def test_simulate_writes_npz_per_design_and_png(files: dict[str, Path],
                                                main_run: dict[str, Any]) -> None:
    d = files["dir"]
    for name in ("retrofit", "zero"):
        path = d / f"run_{name}.npz"
        assert main_run["designs"][name]["output"] == str(path)
        with np.load(path) as data:
            assert data["t"][0] == 0.0 and data["t"][-1] == 10.0
            assert data["residual"].shape == (data["t"].size, 6)
            assert data["x"].shape == (data["t"].size, 12)
            assert ("chi" in data.files) == (name == "retrofit")
            assert data["topology_connected"].tolist() == ["s1,s2,s3,s4,s5,s6", "s1,s2,s6"]
            assert_allclose(data["topology_times"], [0.0, 5.0], rtol=0, atol=0)
            # residual at the end as reported
            assert_allclose(data["residual"][-1, 3],
                            main_run["designs"][name]["residual_final"]["s4"][0], rtol=1e-12,
                            atol=0)
    assert not (d / "run.npz").exists()
    assert main_run["plot"] == str(d / "run.png")
    assert (d / "run.png").read_bytes()[:8] == PNG


def test_simulate_single_design_csv_and_text_output(files: dict[str, Path],
                                                    tmp_path: Path) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s2:y[0]:pulse:0.5,1@0.5", "--t-end", "2", "-o", tmp_path / "r.csv")
    assert rc == 0, err
    assert "retrofit" in out and "trajectories written to" in out
    header = (tmp_path / "r.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[:3] == ["t", "y[s1][0]", "y[s2][0]"]
    assert len(header) == 1 + 3 * 6 + 2 * 12
    data = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    assert data.shape == (201, len(header))


def test_simulate_auto_disconnect(files: dict[str, Path]) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1.0@1.0", "--t-end", "6", "--auto-disconnect",
                          "--threshold", "0.95", "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["retrofit"]
    assert "s4" in e["alarms"]
    t_alarm = e["alarms"]["s4"]
    assert 1.0 < t_alarm < 6.0
    assert len(e["topology"]) >= 2
    t_change, connected = e["topology"][1]
    assert_allclose(t_change, t_alarm, rtol=0, atol=1e-12)
    assert "s4" not in connected
    # the alarm is the first sample where the normalised residual exceeds 0.95
    assert e["detection_times"]["s4"] <= t_alarm < e["detection_times"]["s4"] + 0.01 + 1e-12


def test_simulate_auto_disconnect_with_restore(files: dict[str, Path]) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1.0@1.0", "--t-end", "6", "--auto-disconnect",
                          "--restore-after", "1", "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["retrofit"]
    t_alarm = e["alarms"]["s4"]
    times = [t for t, _ in e["topology"]]
    assert_allclose(times[1:3], [t_alarm, t_alarm + 1.0], rtol=0, atol=1e-9)
    assert "s4" in e["topology"][2][1]


def test_simulate_delay_at_far(files: dict[str, Path]) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1.0@1.0", "--t-end", "5", "--dt", "0.05",
                          "--noise", "y=0.01", "--far", "10", "--runs", "2", "--json", "-q")
    assert rc == 0, err
    entry = json.loads(out)["designs"]["retrofit"]
    far, cals = entry["delay_at_far"], entry["far_calibration"]
    assert set(far) == set(cals) == {"normalized", "chi2", "cusum"}
    for test, r in far.items():
        assert set(r) == {"threshold", "false_alarms_per_hour", "median_delay",
                          "detected_fraction", "runs_in_alarm_at_start"}, test
        c = cals[test]
        assert {"threshold", "in_sample_per_hour", "out_of_sample_per_hour", "ci95",
                "calibration_seconds", "validation_seconds", "expected_alarms"} <= set(c)
        assert 0 <= r["runs_in_alarm_at_start"] <= 2
        # default: 20 expected false alarms at 10/h, so 7200 s, each run
        assert c["calibration_seconds"] == pytest.approx(7200.0, rel=1e-3)
        assert c["validation_seconds"] == pytest.approx(7200.0, rel=1e-3)
        assert c["expected_alarms"] == pytest.approx(20.0, rel=1e-3)
        assert c["in_sample_per_hour"] <= 10.0 and c["threshold"] == r["threshold"]
        assert r["false_alarms_per_hour"] == c["out_of_sample_per_hour"]
        lo, hi = c["ci95"]
        assert 0.0 <= lo <= c["out_of_sample_per_hour"] <= hi
        assert r["threshold"] > 0
        assert r["median_delay"] is None or r["median_delay"] >= 0
        assert 0.0 <= r["detected_fraction"] <= 1.0


def test_simulate_zero_design_needs_no_gains(files: dict[str, Path]) -> None:
    rc, out, err = invoke("simulate", files["system"], "--design", "zero", "--t-end", "1",
                          "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["zero"]
    assert "detection_times" not in e and e["alarms"] == {}
    assert e["detection_delay"] is None and e["detection_note"] == "no attack"


def test_simulate_without_attack_says_so(files: dict[str, Path]) -> None:
    # the design's line used to be empty
    rc, out, err = invoke("simulate", files["system"], "--design", "zero", "--t-end", "1")
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].endswith("attacks: none")
    assert re.fullmatch(r"  zero +no attack; no alarm \(.*\)", lines[1]), lines


# ------------------------------------------------------------------- bad input
BAD = [
    (["--attack", "s4:r0:step:1@1"], r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    (["--attack", "s4:r[0]:step:1,2@1"], r"step takes 1 parameter"),
    (["--attack", "s9:r[0]:step:1@1"], r"unknown subsystem id 's9'"),
    (["--attack", "s4:r[1]:step:1@1"], r"index 1 is out of range"),
    (["--attack", "s4:r[0]:step:1@12"], r"outside the horizon \[0, 10\)"),
    (["--attack", "s4:r[0]:step:1@-1"], r"start time -1.0 < 0"),
    (["--disconnect", "s9@5"], r"--disconnect 's9@5': unknown subsystem id 's9'"),
    (["--disconnect", "s3,s4"], r"--disconnect 's3,s4': expected IDS@TIME"),
    (["--disconnect", "s3@soon"], r"time 'soon' is not a number"),
    (["--disconnect", "s3@-1"], r"negative time"),
    (["--disconnect", "s3@10"], r"outside the horizon"),
    (["--disconnect", "s3@2", "--disconnect", "s3@4"], r"overlapping events: 's3'"),
    (["--reconnect", "s3@2"], r"overlapping events: 's3' is reconnected"),
    (["--reconnect", "s9@2"], r"--reconnect 's9@2': unknown subsystem id 's9'"),
    (["--t-end", "0"], r"--t-end 0.0: must be a finite number > 0"),
    (["--t-end", "nan"], r"--t-end nan: must be a finite number > 0"),
    (["--dt", "0"], r"--dt 0.0: must be a finite number > 0"),
    (["--dt", "20"], r"--dt 20: must be > 0 and <= --t-end"),
    (["--threshold", "0"], r"--threshold 0.0: must be a finite number > 0"),
    (["--runs", "0"], r"--runs 0: must be an integer >= 1"),
    (["--far", "10"], r"--far needs --noise"),
    (["--noise", "z=1"], r"--noise item 'z=1'"),
    (["--noise", "y=-1"], r"sigma must be a finite number >= 0"),
    (["--auto-disconnect"], r"--auto-disconnect needs --attack in every scenario"),
    # options that do not apply: exit 2 naming both options (they were ignored)
    (["--attack", "s4:r[0]:step:1@1", "--restore-after", "1"],
     r"--restore-after applies to --auto-disconnect.*give --auto-disconnect or drop "
     r"--restore-after"),
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0.01", "--runs", "3"],
     r"--runs applies to the Monte Carlo of --far; give --far or drop --runs"),
    (["--seed", "3"], r"--seed seeds the noise generator; give --noise or drop --seed"),
    (["--threshold", "0.5"], r"--threshold applies to the detection test, which needs "
                             r"--attack"),
    (["--noise", "y=0.01", "--far", "10"], r"--far needs --attack in every scenario"),
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0.01", "--calibration-seconds", "60"],
     r"--calibration-seconds applies to the Monte Carlo of --far; give --far or drop "
     r"--calibration-seconds"),
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0.01", "--far", "10",
      "--calibration-seconds", "0"], r"--calibration-seconds 0.0: must be a finite number > 0"),
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0", "--far", "10"],
     r"--far needs --noise with a standard deviation > 0"),
    # values, checked at the boundary with the flag's name (not target_per_hour == -1.0)
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0.01", "--far", "-1"],
     r"^retro-lmi: error: --far -1.0: must be a finite number > 0"),
    (["--attack", "s4:r[0]:step:1@1", "--noise", "y=0.01", "--far", "nan"],
     r"--far nan: must be a finite number > 0"),
    (["--attack", "s4:r[0]:step:1@1", "--auto-disconnect", "--restore-after", "-1"],
     r"^retro-lmi: error: --restore-after -1.0: must be a finite number > 0"),
    (["--noise", "y=0.01", "--seed", "-1"], r"--seed -1: must be an integer >= 0"),
    (["--dt", "5e-8", "--t-end", "1e-5"], r"--dt 5e-08: must be >= 1e-07 s"),
    # resource guard: refused with the estimate before allocating (was an OOM kill)
    (["--dt", "1e-6", "--t-end", "1e4"], r"^retro-lmi: error: --dt 1e-06 with --t-end 10000: "
                                         r".* would need "
                       r"~[\d,]+ GiB for the trajectory \(steps x states; limit 2 GiB\); "
                       r"increase --dt or shorten --t-end$"),
    # a missing folder is an error (it was created silently)
    (["-o", "typo/out.npz"], r"-o: cannot write typo/out.npz: folder typo does not exist"),
    (["--plot", "typo/f.png"], r"--plot: cannot write typo/f.png: folder typo does not "
                               r"exist"),
    (["-o", "out.txt"], r"-o out.txt: use a .npz or .csv file name"),
    (["--plot", "fig.jpg"], r"--plot fig.jpg: use a .png, .pdf or .svg file name"),
    (["--design", "kalman"], r"--design 'kalman': use retrofit"),
]


@pytest.mark.parametrize(("extra", "match"), BAD)
def test_simulate_bad_input(files: dict[str, Path], tmp_path: Path, monkeypatch:
                            pytest.MonkeyPatch, extra: list[str], match: str) -> None:
    monkeypatch.chdir(tmp_path)
    line = assert_bad_input(*invoke("simulate", files["system"], files["gains"], *extra))
    assert re.search(match, line), line
    assert list(tmp_path.iterdir()) == []   # nothing written


def test_simulate_missing_gains_for_retrofit(files: dict[str, Path]) -> None:
    line = assert_bad_input(*invoke("simulate", files["system"], "--design", "retrofit"))
    assert "GAINS.json is needed unless --design zero" in line
    line = assert_bad_input(*invoke("simulate", files["system"], "--design", "zero,retrofit"))
    assert "GAINS.json is needed" in line


def test_simulate_bad_gains_and_system_files(files: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "g.json"
    bad.write_text(json.dumps({"format": "retro-lmi/gains@1", "gains": {"s1": [[1.0]]}}),
                   encoding="utf-8")
    line = assert_bad_input(*invoke("simulate", files["system"], bad))
    assert "missing gains" in line or "expected shape" in line
    assert_bad_input(*invoke("simulate", tmp_path / "nope.json", files["gains"]))


def test_bad_attack_creates_no_output_file(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out.npz"
    assert_bad_input(*invoke("simulate", files["system"], files["gains"], "--attack",
                             "s4:r[0]:stp:1@1", "-o", out, "--plot", tmp_path / "f.png"))
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_attack_keeps_an_existing_output_file(files: dict[str, Path],
                                                  tmp_path: Path) -> None:
    out = tmp_path / "out.npz"
    out.write_bytes(b"previous run")
    assert_bad_input(*invoke("simulate", files["system"], files["gains"], "--attack",
                             "s9:r[0]:step:1@1", "-o", out))
    assert out.read_bytes() == b"previous run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]


def test_successful_run_replaces_an_existing_output_file(files: dict[str, Path],
                                                         tmp_path: Path) -> None:
    out = tmp_path / "out.npz"
    out.write_bytes(b"previous run")
    rc, _, err = invoke("simulate", files["system"], files["gains"], "--t-end", "1", "-o", out)
    assert rc == 0, err
    with np.load(out) as data:
        assert data["t"][-1] == 1.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]


def test_output_under_a_file_is_bad_input(files: dict[str, Path], tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    assert_bad_input(*invoke("simulate", files["system"], files["gains"], "--t-end", "1",
                             "-o", tmp_path / "afile" / "out.npz"))


def test_failing_plot_is_bad_input_and_writes_nothing(files: dict[str, Path],
                                                      tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--t-end", "1",
                          "-o", tmp_path / "out.npz", "--plot", tmp_path / "afile" / "f.png")
    assert_bad_input(rc, out, err)
    assert not (tmp_path / "out.npz").exists()


def test_json_has_no_nan(files: dict[str, Path]) -> None:
    # an attack too small to be detected: detection times are null, not NaN
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1.0@9.9", "--t-end", "10", "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["retrofit"]
    assert e["detection_times"]["s4"] is None and e["detection_delay"] is None
    assert "NaN" not in out and not any(
        isinstance(v, float) and math.isnan(v) for v in e["peak_deviation_healthy"].values())


# ------------------------------------------------------------ detection semantics
def _normalised(res_npz: Path, gamma: dict[str, list[float]]) -> tuple[np.ndarray, ...]:
    """Time and ``|eps_i| / ||gamma_i||`` per subsystem from the written trajectories."""
    with np.load(res_npz) as data:
        t, eps = data["t"], data["residual"]
    ids = [f"s{k}" for k in range(1, 7)]
    stat = np.stack([np.abs(eps[:, k]) / np.linalg.norm(gamma[sid])
                     for k, sid in enumerate(ids)], axis=1)
    return t, stat


def _count_before(t: np.ndarray, s: np.ndarray, thr: float, before: float
                  ) -> tuple[int, float | None, bool]:
    """Up-crossings before ``before``, the first (interpolated), in alarm at the end."""
    count, first, above = 0, None, False
    for k in range(t.size):
        if t[k] >= before:
            break
        now = bool(s[k] > thr)
        if now and not above:
            count += 1
            if first is None:
                first = float(t[k]) if k == 0 else float(
                    t[k - 1] + (thr - s[k - 1]) / (s[k] - s[k - 1]) * (t[k] - t[k - 1]))
        above = now
    return count, first, above


def test_simulate_noisy_run_already_in_alarm_has_no_delay(files: dict[str, Path],
                                                          tmp_path: Path) -> None:
    """Noise and a low threshold: every test alarms on noise before the attack at 1 s.
    The old output was "detection delay at s4: 0 s" and detection times equal to the
    attack start for the healthy subsystems. Recounted here from the trajectories."""
    args = ["simulate", files["system"], files["gains"], "--attack", "s4:r[0]:step:1@1",
            "--noise", "y=0.05", "--threshold", "0.3", "--t-end", "3"]
    rc, out, err = invoke(*args, "-o", tmp_path / "run.npz", "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["retrofit"]
    t, stat = _normalised(tmp_path / "run.npz", e["gamma"])
    onset = 1.01     # an r attack (D = 0) reaches the residuals one sample after 1 s
    in_alarm = {}
    for k, sid in enumerate(f"s{j}" for j in range(1, 7)):
        count, first, above = _count_before(t, stat[:, k], 0.3, onset)
        assert e["false_alarms"][sid]["count"] == count > 0, sid
        assert_allclose(e["false_alarms"][sid]["first_time"], first, rtol=0, atol=1e-12)
        in_alarm[sid] = above
        if above:
            assert e["detection_times"][sid] is None, sid
            assert e["detection_notes"][sid] == "already in alarm at attack start"
        else:
            j = int(np.nonzero((stat[:, k] > 0.3) & (t >= onset))[0][0])
            assert_allclose(e["detection_times"][sid], t[j] if t[j - 1] < onset else
                            t[j - 1] + (0.3 - stat[j - 1, k]) / (stat[j, k] - stat[j - 1, k])
                            * (t[j] - t[j - 1]), rtol=0, atol=1e-12)
            assert e["detection_notes"][sid] == "detected"
        assert e["detection_times"][sid] != 1.0, sid
    assert in_alarm["s4"]                      # the case of the issue
    assert e["detection_delay"] is None
    assert e["detection_note"] == "already in alarm at attack start"
    rc, text, err = invoke(*args)
    assert rc == 0, err
    line = text.splitlines()[1]
    assert "detection delay at s4: none (already in alarm at attack start)" in line
    assert " 0 s" not in line
    assert f"s4 x{e['false_alarms']['s4']['count']} (first at " in line


def test_simulate_quiet_run_reports_no_false_alarm_and_a_delay(files: dict[str, Path]
                                                               ) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1@1", "--t-end", "10", "--json")
    assert rc == 0, err
    e = json.loads(out)["designs"]["retrofit"]
    assert e["false_alarms"] == {f"s{k}": {"count": 0, "first_time": None}
                                 for k in range(1, 7)}
    assert e["detection_note"] == "detected" and e["detection_delay"] > 0
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--attack",
                          "s4:r[0]:step:1.0@9.9", "--t-end", "10")
    assert rc == 0, err
    assert ("detection delay at s4: none (no alarm by 10 s); peak healthy deviation"
            in out.splitlines()[1])
    assert "false alarms before the attack: none" in out


@pytest.mark.parametrize("noise", [[], ["--noise", "y=0.01"]])
def test_simulate_attack_between_grid_points(files: dict[str, Path], tmp_path: Path,
                                             noise: list[str]) -> None:
    """An attack at 1.005 s (dt 0.01) adds a grid point: the attack-free reference run
    used to lack it, and the command died with "peak_deviation needs two runs on the
    same time grid" (exit 2). The healthy peak deviation is the plant's own step
    response, closed form here; with noise it is the same (the reference run has the
    same noise samples, and the system is linear)."""
    rc, out, err = invoke("simulate", files["system"], "--design", "zero", "--attack",
                          "s4:r[0]:step:1@1.005", "--t-end", "3", "-o", tmp_path / "r.npz",
                          "--json", *noise)
    assert rc == 0, err
    e = json.loads(out)["designs"]["zero"]
    A, B, C, ids = _plant(files["system"])
    with np.load(tmp_path / "r.npz") as data:
        t = data["t"]
    assert np.any(np.isclose(t, 1.005, rtol=0, atol=1e-12))
    x_ss = np.linalg.solve(-A, B[:, ids.index("s4")])
    y = np.array([C @ (x_ss - sla.expm(A * (tt - 1.005)) @ x_ss) if tt >= 1.005 - 1e-12
                  else np.zeros(len(ids)) for tt in t])
    for k, sid in enumerate(ids):
        if sid != "s4":
            assert_allclose(e["peak_deviation_healthy"][sid], np.max(np.abs(y[:, k])),
                            rtol=1e-9, atol=1e-12)


def test_simulate_memory_estimate_covers_steps_times_states(files: dict[str, Path]
                                                            ) -> None:
    line = assert_bad_input(*invoke("simulate", files["system"], files["gains"],
                                    "--attack", "s4:r[0]:step:1@1", "--dt", "1e-6",
                                    "--t-end", "1e4"))
    gib = float(re.search(r"would need ~([\d,.]+) GiB", line)[1].replace(",", ""))
    steps, states = 1e4 / 1e-6, 12 + 24       # plant + retrofit observer (x_hat, chi)
    # two runs are held at once: the attacked one and its attack-free reference
    assert gib >= 2 * steps * states * 8 / 2**30
    assert "2 run(s) x 10,000,000,00" in line


def test_simulate_names_the_files_it_writes(files: dict[str, Path], tmp_path: Path) -> None:
    rc, out, err = invoke("simulate", files["system"], files["gains"], "--design",
                          "retrofit,zero", "--t-end", "1", "-o", tmp_path / "run.csv")
    assert rc == 0, err
    names = [tmp_path / "run_retrofit.csv", tmp_path / "run_zero.csv"]
    assert f"  trajectories written to {names[0]}, {names[1]}" in out.splitlines()
    assert sorted(tmp_path.iterdir()) == names


def test_far_with_cuts_is_refused(tmp_path: Path) -> None:
    """--far measures open-loop Monte Carlo runs on the connected network: with
    --auto-disconnect or --disconnect it would ignore them, so it is refused (exit 2,
    one line)."""
    system = tmp_path / "p2.json"
    rio.write_system(system, rio.load_example("path6"))
    base = ("simulate", system, "--design", "zero", "--attack", "s2:r[0]:step:1@1",
            "--noise", "y=0.01", "--far", "2", "--t-end", "3")
    for extra in (("--auto-disconnect",), ("--disconnect", "s1@1.5")):
        rc, _, err = invoke(*base, *extra)
        assert rc == 2 and "--far with" in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
