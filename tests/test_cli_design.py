"""``retro-lmi design`` and ``retro-lmi verify``: outputs, the ``--json`` contract and
bad input.

Gains written by the CLI are checked against properties recomputed here (eigenvalues
of the local loops and of the eq. 2 / eq. 6 error systems, assembled from the raw
system JSON with numpy, not with retro_lmi), never against values copied from the
code under test.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input, invoke
from typer.testing import CliRunner

from retro_lmi.generators import radial_feeder
from retro_lmi.io import example_path, read_gains, write_gains, write_system

runner = CliRunner()
PATH6 = example_path("path6")






# ============================================================ raw-JSON reference
def raw_doc() -> dict[str, Any]:
    return json.loads(PATH6.read_text(encoding="utf-8"))


class Raw:
    """Stacked matrices of a sub-network straight from a system document."""

    def __init__(self, doc: dict[str, Any]):
        self.doc = doc
        self.subs = doc["subsystems"]
        self.ids = [s["id"] for s in self.subs]

    def mat(self, s, key, shape):
        return np.array(s[key], dtype=float).reshape(shape) if key in s else np.zeros(shape)

    def local(self, sid):
        s = self.subs[self.ids.index(sid)]
        A = np.array(s["A"], dtype=float)
        C = np.array(s["C"], dtype=float).reshape(-1, A.shape[0])
        return A, C

    def blocks(self, members):
        subs = [self.subs[k] for k in members]
        ids = [s["id"] for s in subs]
        ns = [len(s["A"]) for s in subs]
        ps = [np.array(s["L"], dtype=float).reshape(n, -1).shape[1]
              for s, n in zip(subs, ns, strict=True)]
        qs = [len(s["W"]) for s in subs]
        ls = [len(s["C"]) for s in subs]
        o = {k: np.concatenate([[0], np.cumsum(v)]).astype(int)
             for k, v in zip("npql", (ns, ps, qs, ls), strict=True)}
        out = {k: np.zeros((o[r][-1], o[c][-1])) for k, r, c in
               [("A", "n", "n"), ("L", "n", "p"), ("W", "q", "n"), ("Z", "q", "p"),
                ("C", "l", "n"), ("E", "l", "p"), ("M", "p", "q")]}
        shapes = {"A": ("n", "n"), "L": ("n", "p"), "W": ("q", "n"), "Z": ("q", "p"),
                  "C": ("l", "n"), "E": ("l", "p")}
        sizes = {"n": ns, "p": ps, "q": qs, "l": ls}
        for k, s in enumerate(subs):
            for key, (r, c) in shapes.items():
                out[key][o[r][k]:o[r][k + 1], o[c][k]:o[c][k + 1]] = self.mat(
                    s, key, (sizes[r][k], sizes[c][k]))
        for cp in self.doc.get("couplings", []):
            if cp["to"] in ids and cp["from"] in ids:
                i, j = ids.index(cp["to"]), ids.index(cp["from"])
                out["M"][o["p"][i]:o["p"][i + 1], o["q"][j]:o["q"][j + 1]] = cp["M"]
        return out, ids

    def errors(self, members, gains):
        b, ids = self.blocks(members)
        n = b["A"].shape[0]
        H = sla.block_diag(*[np.asarray(gains[i], dtype=float) for i in ids])
        phi = np.eye(b["Z"].shape[0]) - b["Z"] @ b["M"]
        G = np.linalg.solve(phi, b["W"])
        Acl = b["A"] + b["L"] @ b["M"] @ G
        Ccl = b["C"] + b["E"] @ b["M"] @ G
        Se = np.hstack([np.eye(n), np.zeros((n, n))])
        Sc = np.hstack([np.zeros((n, n)), np.eye(n)])
        om = np.linalg.solve(phi, b["W"] @ (Se - Sc))
        mu = H @ (b["C"] @ Se + b["E"] @ b["M"] @ om)
        E6 = np.vstack([b["A"] @ Se + b["L"] @ b["M"] @ om + mu, b["A"] @ Sc + mu])
        return Acl, Acl + H @ Ccl, E6


RAW = Raw(raw_doc())
N6 = len(RAW.ids)
SUBSETS = [s for k in range(1, N6 + 1) for s in itertools.combinations(range(N6), k)]


def absc(m) -> float:
    return float(np.max(np.linalg.eigvals(m).real))


def design(tmp_path: Path, *args: str) -> dict[str, np.ndarray]:
    out = tmp_path / "g.json"
    rc, so, se = invoke("design", "--example", "path6", *args, "-o", str(out))
    assert rc == 0, (args, so, se)
    assert "Traceback" not in se
    return read_gains(out)


def own_riccati(A, C, q, r):
    X = sla.solve_continuous_are(A.T, C.T, q * np.eye(A.shape[0]), r * np.eye(C.shape[0]))
    return -X @ C.T / r


# ===================================================================== design
def test_design_retrofit_writes_gains_file(tmp_path):
    out = tmp_path / "g.json"
    rc, so, se = invoke("design", "--example", "path6", "--method", "retrofit", "-o", str(out))
    assert rc == 0, se
    assert "gains written" in so
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["format"] == "retro-lmi/gains@1"
    assert doc.get("design") == "retrofit"
    from retro_lmi.io import read_system

    gains = read_gains(out, read_system(PATH6))  # checked against the network
    assert sorted(gains) == sorted(RAW.ids)
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        assert gains[sid].shape == (A.shape[0], C.shape[0])
        assert absc(A + gains[sid] @ C) < 0
        # the unique stabilising Riccati solution with Q = I, R = I
        np.testing.assert_allclose(gains[sid], own_riccati(A, C, 1.0, 1.0), rtol=1e-8,
                                   atol=1e-10)


def test_design_json_output(tmp_path):
    rc, so, se = invoke("design", "--example", "path6", "--json")
    assert rc == 0, se
    d = json.loads(so)
    assert d["design"] == "retrofit"
    assert sorted(d["gains"]) == sorted(RAW.ids)
    for sid, H in d["gains"].items():
        A, C = RAW.local(sid)
        assert absc(A + np.array(H) @ C) < 0


def test_design_naive_decay(tmp_path):
    g = design(tmp_path, "--method", "naive", "--decay", "0.5")
    worst = max(absc(RAW.errors(sub, g)[1]) for sub in SUBSETS)
    assert worst < -0.5


def test_design_conventional(tmp_path):
    g = design(tmp_path, "--method", "conventional")
    assert absc(RAW.errors(tuple(range(N6)), g)[1]) < 0


def test_design_zero(tmp_path):
    g = design(tmp_path, "--method", "zero")
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        assert g[sid].shape == (A.shape[0], C.shape[0]) and not np.any(g[sid])


def test_design_decay_lmi_route(tmp_path):
    g = design(tmp_path, "--decay", "1.0")
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        assert absc(A + g[sid] @ C) < -1.0


def test_design_region(tmp_path):
    g = design(tmp_path, "--region", "decay=0.5,disk=-3:2.9,sector=60deg")
    t = math.tan(math.radians(60))
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        z = np.linalg.eigvals(A + g[sid] @ C)
        assert np.all(z.real < -0.5)
        assert np.all(np.abs(z + 3.0) < 2.9)
        assert np.all(np.abs(z.imag) < -z.real * t)


def test_design_region_that_moves_poles(tmp_path):
    # path6's open-loop poles -1 +- 0.5i are outside this disk: a real gain is needed
    g = design(tmp_path, "--region", "disk=-4:1.5,sector=0.3")
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        z = np.linalg.eigvals(A + g[sid] @ C)
        assert np.all(np.abs(z + 4.0) < 1.5)
        assert np.all(np.abs(z.imag) < -z.real * math.tan(0.3))


def test_design_lqr_weights(tmp_path):
    g = design(tmp_path, "--lqr-q", "10", "--lqr-r", "0.1")
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        assert absc(A + g[sid] @ C) < 0
        np.testing.assert_allclose(g[sid], own_riccati(A, C, 10.0, 0.1), rtol=1e-8,
                                   atol=1e-10)
    g2 = design(tmp_path, "--lqr-q", "[[10, 0], [0, 10]]", "--lqr-r", "[[0.1]]")
    for sid in RAW.ids:
        np.testing.assert_allclose(g2[sid], g[sid], rtol=1e-10, atol=1e-12)


def test_design_max_decay(tmp_path):
    g = design(tmp_path, "--max-decay", "--max-gain", "5")
    for sid in RAW.ids:
        A, C = RAW.local(sid)
        assert np.linalg.norm(g[sid], 2) <= 5.0 * (1 + 1e-6)
        a = absc(A + g[sid] @ C)
        assert a < absc(A) - 0.1  # faster than without feedback
        # no gain of norm <= 5 does better than the brute-force optimum
        best = min(absc(A + np.array([[r * math.cos(t)], [r * math.sin(t)]]) @ C)
                   for r in np.linspace(0, 5, 51) for t in np.linspace(0, 2 * math.pi, 181))
        assert a >= best - 1e-6


# ===================================================================== verify
@pytest.fixture(scope="module")
def path6_retrofit(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("g") / "retrofit.json"
    rc, so, se = invoke("design", "--example", "path6", "-o", str(out))
    assert rc == 0, se
    return out


def own_verify(gains):
    vals = {"zero": {}, "conventional": {}, "retrofit": {}}
    for sub in SUBSETS:
        Acl, E2, E6 = RAW.errors(sub, gains)
        vals["zero"][sub] = absc(Acl)
        vals["conventional"][sub] = absc(E2)
        vals["retrofit"][sub] = absc(E6)
    out = {}
    for d, v in vals.items():
        w = max(v.values())
        tol = 1e-9 * max(1.0, abs(w))
        sub = min((s for s, x in v.items() if x >= w - tol), key=lambda s: (len(s), s))
        out[d] = {"worst": w, "subset": [RAW.ids[k] for k in sub],
                  "n_unstable": sum(x >= -1e-9 for x in v.values()),
                  "full": v[tuple(range(N6))]}
    return out


def test_verify_json_contract_and_values(path6_retrofit):
    rc, so, se = invoke("verify", str(PATH6), str(path6_retrofit), "--json")
    assert rc == 0, se
    d = json.loads(so)
    gains = read_gains(path6_retrofit)
    ref = own_verify(gains)
    for k in ("zero", "conventional", "retrofit"):
        r = d[k]
        assert {"worst_abscissa", "worst_subset", "n_unstable", "subsets_checked"} <= set(r)
        assert isinstance(r["worst_abscissa"], float)
        assert isinstance(r["n_unstable"], int) and isinstance(r["subsets_checked"], int)
        assert r["subsets_checked"] == 2**N6 - 1
        np.testing.assert_allclose(r["worst_abscissa"], ref[k]["worst"], rtol=1e-8)
        assert r["worst_subset"] == ref[k]["subset"], k
        assert r["n_unstable"] == ref[k]["n_unstable"] == 0
    np.testing.assert_allclose(d["conventional"]["full_abscissa"], ref["conventional"]["full"],
                               rtol=1e-8)
    loc = d["retrofit"]["local_abscissa"]
    assert isinstance(loc, dict) and sorted(loc) == sorted(RAW.ids)
    for sid, v in loc.items():
        A, C = RAW.local(sid)
        np.testing.assert_allclose(v, absc(A + gains[sid] @ C), rtol=1e-10)
    assert 0 <= d["retrofit"]["theorem_max_error"] < 1e-8
    # retrofit: the theorem's value, max(plant worst, slowest local pole)
    np.testing.assert_allclose(d["retrofit"]["worst_abscissa"],
                               max(ref["zero"]["worst"], max(loc.values())), rtol=1e-8)


def test_verify_exit_1_when_retrofit_unstable(tmp_path):
    g = tmp_path / "bad.json"
    write_gains(g, {sid: np.array([[3.0], [0.0]]) for sid in RAW.ids})  # A + H C unstable
    rc, so, se = invoke("verify", str(PATH6), str(g), "--json")
    assert rc == 1, se
    d = json.loads(so)
    assert d["retrofit"]["n_unstable"] == 2**N6 - 1


def test_verify_subprocess(path6_retrofit):
    proc = subprocess.run([sys.executable, "-m", "retro_lmi.cli", "verify", str(PATH6),
                           str(path6_retrofit), "--json", "--method", "exact"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    ref = own_verify(read_gains(path6_retrofit))
    for k in ("zero", "conventional", "retrofit"):
        np.testing.assert_allclose(d[k]["worst_abscissa"], ref[k]["worst"], rtol=1e-8)
        assert d[k]["subsets_checked"] == N6 * (N6 + 1) // 2  # connected sub-paths
    assert d["method"] == "exact"


# ================================================================== bad input
@pytest.mark.parametrize("args,match", [
    (["--method", "bogus"], r"--method 'bogus'"),
    (["--region", "decay=0.5,foo"], r"--region item 'foo'"),
    (["--region", "disk=-3:x"], r"not a number"),
    (["--region", "disk=-3"], r"not a number"),
    (["--region", "bogus=1"], r"--region key 'bogus'"),
    (["--region", "sector=100deg"], r"sector"),
    (["--region", "disk=-3:-1"], r"radius > 0"),
    (["--region", "decay=1", "--decay", "1"], r"either in --decay or in --region"),
    (["--lqr-q", "abc"], r"--lqr-q 'abc'"),
    (["--lqr-q", "true"], r"--lqr-q 'true'"),
    (["--lqr-r", "{}"], r"--lqr-r"),
    (["--lqr-q", "[1, 2]"], r"expected shape \(2, 2\)"),
    (["--lqr-q", "-1"], r"positive semidefinite"),
    (["--lqr-q", "10", "--decay", "1"], r"exclude each other"),
    (["--method", "conventional", "--form", "bogus"], r"--form 'bogus'"),
    (["--method", "naive", "--subsets", "bogus"], r"--subsets 'bogus'"),
])
def test_design_bad_input(args, match):
    line = assert_bad_input(*invoke("design", "--example", "path6", *args))
    assert re.search(match, line), line


def test_design_bad_input_no_system():
    line = assert_bad_input(*invoke("design", "--method", "retrofit"))
    assert "--example" in line


def test_naive_refuses_large_network(tmp_path):
    sysfile = tmp_path / "feeder13.json"
    write_system(sysfile, radial_feeder(13))
    line = assert_bad_input(*invoke("design", str(sysfile), "--method", "naive",
                                    "--decay", "0.1"))
    assert "8,191" in line and "max_subsystems" in line


def _gains_file(tmp_path, gains) -> Path:
    p = tmp_path / "gains.json"
    p.write_text(json.dumps({"format": "retro-lmi/gains@1",
                             "gains": {k: np.asarray(v).tolist() for k, v in gains.items()}}),
                 encoding="utf-8")
    return p


def test_verify_bad_gains(tmp_path, path6_retrofit):
    good = read_gains(path6_retrofit)
    wrong = dict(good)
    wrong["s3"] = np.zeros((1, 2))
    line = assert_bad_input(*invoke("verify", str(PATH6), str(_gains_file(tmp_path, wrong))))
    assert "'s3'" in line and "(2, 1)" in line
    missing = {k: v for k, v in good.items() if k != "s4"}
    line = assert_bad_input(*invoke("verify", str(PATH6), str(_gains_file(tmp_path, missing))))
    assert "missing" in line and "s4" in line
    extra = dict(good)
    extra["s99"] = np.zeros((2, 1))
    line = assert_bad_input(*invoke("verify", str(PATH6), str(_gains_file(tmp_path, extra))))
    assert "s99" in line
    line = assert_bad_input(*invoke("verify", str(PATH6), str(tmp_path / "nope.json")))
    line = assert_bad_input(*invoke("verify", str(PATH6), str(path6_retrofit), "--method",
                                    "fast"))
    assert "--method 'fast'" in line


# ============================================================ known CLI bugs
def test_design_decay_nan_is_bad_input():
    assert_bad_input(*invoke("design", "--example", "path6", "--decay", "nan"))


@pytest.mark.parametrize("args,code", [(["--method", "naive", "--decay", "50"], 1),
                                       (["--max-decay", "--max-gain", "-1"], 2)])
def test_design_infeasible_is_reported_without_traceback(args, code):
    rc, so, se = invoke("design", "--example", "path6", *args)
    assert rc == code, (rc, se)
    assert "Traceback" not in se and "Traceback" not in so
    lines = se.rstrip("\n").split("\n")
    assert lines[-1].startswith("retro-lmi: error: ")


def test_design_max_decay_zero_gain_bound(tmp_path):
    # --max-gain must be > 0 (a zero bound is the zero design): refused, naming the flag
    out = tmp_path / "g.json"
    line = assert_bad_input(*invoke("design", "--example", "path6", "--max-decay",
                                    "--max-gain", "0", "-o", str(out)))
    assert "--max-gain 0" in line and not out.exists()


@pytest.mark.parametrize("extra", [["--lqr-q", "3"], ["--decay", "1"]])
def test_design_max_decay_conflicting_options(extra):
    assert_bad_input(*invoke("design", "--example", "path6", "--max-decay", *extra))


# ======================================= issue 10: verified before written, exit codes
def _system_file(tmp_path: Path, net, name: str = "sys.json") -> Path:
    p = tmp_path / name
    write_system(p, net)
    return p


def _unseen(tmp_path: Path) -> Path:
    from retro_lmi.system import Network, Subsystem

    return _system_file(tmp_path, Network([Subsystem("s1", [[1.0]], [[0.0]], [[0.0]],
                                                     [[0.0]])], name="unseen"))


@pytest.mark.parametrize("args", [["--method", "conventional"], ["--method", "naive"],
                                  ["--method", "conventional", "--decay", "0.5"],
                                  ["--method", "naive", "--subsets", "full"],
                                  ["--method", "retrofit"]])
def test_design_unstable_unobservable_exits_1_nothing_written(tmp_path, args):
    # the issue's repro: A = +1, C = 0; by hand no H changes e' = e (PBH rank 0 at 1)
    out = tmp_path / "g.json"
    rc, so, se = invoke("design", str(_unseen(tmp_path)), *args, "-o", str(out))
    assert rc == 1, (rc, so, se)
    assert "Traceback" not in se and "optimal" not in so
    line = se.strip().splitlines()[-1]
    assert line.startswith("retro-lmi: error: ")
    assert "'s1'" in line and re.search(r"lambda = 1\b", line), line
    assert not out.exists()


def test_design_zero_on_unstable_network_says_it_promises_nothing(tmp_path):
    rc, so, se = invoke("design", str(_unseen(tmp_path)), "--method", "zero", "--json")
    assert rc == 0, se
    d = json.loads(so)
    assert d["verification"]["status"] == "none"
    assert any("promises nothing" in n for n in d["notes"])


def test_design_undecided_exits_3(tmp_path):
    # +-i not seen by C: Re lambda is 0 only to within rounding: undecided, not a verdict
    from retro_lmi.system import Network, Subsystem

    net = Network([Subsystem("osc", [[0.0, 1.0], [-1.0, 0.0]], [[0.0], [0.0]],
                             [[0.0, 0.0]], [[0.0, 0.0]])])
    sysfile = _system_file(tmp_path, net)
    out = tmp_path / "g.json"
    for method in ("conventional", "naive", "retrofit"):
        rc, so, se = invoke("design", str(sysfile), "--method", method, "-o", str(out))
        assert rc == 3, (method, rc, so, se)
        assert se.startswith("retro-lmi: undecided: ") and "'osc'" in se
        assert "Traceback" not in se and not out.exists()


def test_design_json_reports_verification(tmp_path):
    rc, so, se = invoke("design", "--example", "path6", "--method", "naive", "--decay",
                        "0.5", "--json")
    assert rc == 0, se
    d = json.loads(so)
    ver = d["verification"]
    assert ver["status"] == "stable" and ver["lmi_decay"] == 0.5
    # independent: the worst eq. 2 error abscissa over all 63 sub-networks, from the raw JSON
    own = max(absc(RAW.errors(sub, {k: np.array(v) for k, v in d["gains"].items()})[1])
              for sub in SUBSETS)
    np.testing.assert_allclose(ver["worst_abscissa"], own, rtol=1e-8)
    assert own < -0.5
    assert ver["blocks_checked"] == N6 * (N6 + 1) // 2  # connected sub-paths


@pytest.mark.parametrize("args,flags", [
    (["--method", "naive", "--subsets", "full", "--region", "disk=-3:1"],
     ["--region", "--method naive --subsets full"]),
    (["--method", "naive", "--region", "decay=1"], ["--region", "--method naive"]),
    (["--method", "conventional", "--region", "decay=1"], ["--region", "--method conventional"]),
    (["--method", "conventional", "--lqr-q", "3"], ["--lqr-q", "--method conventional"]),
    (["--method", "naive", "--lqr-r", "2"], ["--lqr-r", "--method naive"]),
    (["--method", "naive", "--max-decay"], ["--max-decay", "--method naive"]),
    (["--method", "conventional", "--max-decay"], ["--max-decay", "--method conventional"]),
    (["--method", "naive", "--form", "local"], ["--form", "--method naive"]),
    (["--method", "retrofit", "--form", "local"], ["--form", "--method retrofit"]),
    (["--method", "retrofit", "--subsets", "all"], ["--subsets", "--method retrofit"]),
    (["--method", "conventional", "--max-subsystems", "5"],
     ["--max-subsystems", "--method conventional"]),
    (["--method", "naive", "--subsets", "strongly_connected", "--max-subsystems", "5"],
     ["--max-subsystems", "--subsets strongly_connected"]),
    (["--method", "naive", "--jobs", "2"], ["--jobs", "--method naive"]),
    (["--method", "conventional", "--backend", "processes"],
     ["--backend", "--method conventional"]),
    (["--method", "zero", "--decay", "1"], ["--decay", "--method zero"]),
    (["--method", "zero", "--max-gain", "3"], ["--max-gain", "--method zero"]),
    (["--method", "conventional", "--form", "local", "--decay", "1"],
     ["--decay", "--form local"]),
    (["--method", "conventional", "--form", "local", "--max-gain", "2"],
     ["--max-gain", "--form local"]),
    (["--max-gain", "3"], ["--max-gain", "--lqr-q"]),  # retrofit's Riccati route
])
def test_design_inapplicable_options_name_both(args, flags):
    line = assert_bad_input(*invoke("design", "--example", "path6", *args))
    for f in flags:
        assert f in line, (f, line)


@pytest.mark.parametrize("args,flag", [
    (["--method", "naive", "--decay", "-1"], "--decay -1"),
    (["--method", "conventional", "--decay", "-0.5"], "--decay -0.5"),
    (["--decay", "-1"], "--decay -1"),
    (["--region", "decay=-1,sector=0.5"], "--region decay=-1"),
    (["--method", "naive", "--max-subsystems", "-5"], "--max-subsystems -5"),
    (["--method", "naive", "--max-subsystems", "0"], "--max-subsystems 0"),
    (["--method", "naive", "--max-gain", "0"], "--max-gain 0"),
    (["--method", "conventional", "--max-gain", "-2"], "--max-gain -2"),
    (["--max-decay", "--max-gain", "inf"], "--max-gain inf"),
])
def test_design_values_validated_with_the_flag(args, flag):
    line = assert_bad_input(*invoke("design", "--example", "path6", *args))
    assert flag in line, line


def test_design_decay_zero_means_stable(tmp_path):
    g = design(tmp_path, "--method", "naive", "--decay", "0")
    assert max(absc(RAW.errors(sub, g)[1]) for sub in SUBSETS) < 0


def test_naive_forced_past_guard_refused_with_memory_estimate(tmp_path):
    import time

    sysfile = tmp_path / "feeder16.json"
    write_system(sysfile, radial_feeder(16))
    t = time.perf_counter()
    line = assert_bad_input(*invoke("design", str(sysfile), "--method", "naive",
                                    "--max-subsystems", "20"))
    assert time.perf_counter() - t < 10  # refused up front, nothing built
    # 2^14 ((32)^2 + 16 * 4) = 17,825,792 entries, 7 coefficients each, 600 bytes: 74.9 GB
    m = re.search(r"about ([0-9.]+) GB", line)
    assert m and "65,535 LMIs" in line, line
    np.testing.assert_allclose(float(m.group(1)),
                               2**14 * (32**2 + 16 * 4) * 7 * 600 / 1e9, rtol=1e-2)
