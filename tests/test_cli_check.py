"""Tests for ``retro-lmi check``: exit codes, the ``--json`` contract and bad input.

The CLI runs both as a real process (``python -m retro_lmi.cli``, all such runs started
concurrently by one module fixture to keep the suite fast) and in-process through
``typer.testing.CliRunner``. Verdicts are compared with an independent brute force over
all subsets, with the closed-loop matrices assembled here from the raw example JSON.
"""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pytest
from cli_helpers import assert_bad_input as _assert_bad_input
from cli_helpers import invoke

import retro_lmi

EXAMPLES = Path(retro_lmi.__file__).parent / "examples"
JSON_KEYS = {"assumption1", "well_posed", "worst_abscissa", "worst_subset",
             "smallest_unstable", "ill_posed_subsets", "subsets_checked", "subsets_total",
             "method", "seconds", "verdict"}


# ------------------------------------------------------------- independent reference
def _raw_example(name: str) -> dict[str, Any]:
    return json.loads((EXAMPLES / f"{name}.json").read_text(encoding="utf-8"))


def _assemble(doc: dict[str, Any], members: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(I - Z M, A_cl) of Sigma_I from a raw system document (no retro_lmi code)."""
    subs = [doc["subsystems"][k] for k in members]
    ids = [s["id"] for s in subs]

    def mat(s: dict[str, Any], key: str, shape: tuple[int, int]) -> np.ndarray:
        return np.array(s[key], dtype=float).reshape(shape) if key in s else np.zeros(shape)

    ns = [len(s["A"]) for s in subs]
    ps = [np.array(s["L"], dtype=float).reshape(n, -1).shape[1]
          for s, n in zip(subs, ns, strict=True)]
    qs = [len(s["W"]) for s in subs]
    no, po, qo = (np.concatenate([[0], np.cumsum(v)]).astype(int) for v in (ns, ps, qs))
    A = np.zeros((no[-1], no[-1]))
    L = np.zeros((no[-1], po[-1]))
    W = np.zeros((qo[-1], no[-1]))
    Z = np.zeros((qo[-1], po[-1]))
    M = np.zeros((po[-1], qo[-1]))
    for k, s in enumerate(subs):
        n, p, q = ns[k], ps[k], qs[k]
        A[no[k]:no[k + 1], no[k]:no[k + 1]] = mat(s, "A", (n, n))
        L[no[k]:no[k + 1], po[k]:po[k + 1]] = mat(s, "L", (n, p))
        W[qo[k]:qo[k + 1], no[k]:no[k + 1]] = mat(s, "W", (q, n))
        Z[qo[k]:qo[k + 1], po[k]:po[k + 1]] = mat(s, "Z", (q, p))
    for c in doc.get("couplings", []):
        if c["to"] in ids and c["from"] in ids:
            i, j = ids.index(c["to"]), ids.index(c["from"])
            M[po[i]:po[i + 1], qo[j]:qo[j + 1]] = np.array(c["M"], dtype=float)
    phi = np.eye(qo[-1]) - Z @ M
    # v = M w, w = W x + Z v: solve the stacked system for each unit state
    K = np.block([[np.eye(qo[-1]), -Z], [-M, np.eye(po[-1])]])
    if np.linalg.matrix_rank(K) < K.shape[0]:
        return phi, np.full_like(A, np.nan)
    V = np.linalg.solve(K, np.vstack([W, np.zeros((po[-1], no[-1]))]))[qo[-1]:]
    return phi, A + L @ V


def _brute(name: str, margin: float = 1e-9) -> dict[str, Any]:
    doc = _raw_example(name)
    ids = [s["id"] for s in doc["subsystems"]]
    N = len(ids)
    alpha: dict[tuple[int, ...], float] = {}
    ill = []
    for k in range(1, N + 1):
        for sub in itertools.combinations(range(N), k):
            phi, acl = _assemble(doc, list(sub))
            if phi.size and np.linalg.svd(phi, compute_uv=False)[-1] < 1e-12:
                ill.append(sub)
                continue
            alpha[sub] = float(np.max(np.linalg.eigvals(acl).real))
    worst = max(alpha.values())
    tol = 1e-9 * max(1.0, abs(worst))
    worst_sub = min((s for s, v in alpha.items() if v >= worst - tol),
                    key=lambda s: (len(s), s))
    unstable = [s for s, v in alpha.items() if v >= -margin]
    smallest = min(unstable, key=lambda s: (len(s), -alpha[s], s)) if unstable else None
    g = nx.DiGraph()
    g.add_nodes_from(range(N))
    for c in doc.get("couplings", []):
        if np.any(np.array(c["M"], dtype=float)):
            g.add_edge(ids.index(c["from"]), ids.index(c["to"]))
    scc = [s for k in range(1, N + 1) for s in itertools.combinations(range(N), k)
           if nx.is_strongly_connected(g.subgraph(s))]

    def names(s: tuple[int, ...]) -> list[str]:
        return [ids[k] for k in s]

    return {"worst": worst, "worst_subset": names(worst_sub),
            "smallest_unstable": None if smallest is None else names(smallest),
            "ill_posed": {tuple(names(s)) for s in ill}, "n_unstable_all": len(unstable),
            "n_unstable_scc": len([s for s in unstable if s in scc]),
            "n_scc": len(scc), "total": 2**N - 1, "holds": not ill and not unstable}


def test_reference_fragile3_matrix():
    # the brute force above, on the matrix stated in the brief
    _, acl = _assemble(_raw_example("fragile3"), [0, 1, 2])
    np.testing.assert_allclose(acl, [[-1, 2, 0], [2, -1, -3], [0, 3, -1]], rtol=0, atol=1e-15)
    ref = _brute("fragile3")
    np.testing.assert_allclose(ref["worst"], 1.0, rtol=1e-12, atol=1e-12)
    assert ref["worst_subset"] == ["s1", "s2"] == ref["smallest_unstable"]
    assert ref["n_scc"] == 6


# ------------------------------------------------------------------ helpers for runs
def assert_bad_input(rc: int, stdout: str, stderr: str) -> str:
    return _assert_bad_input(rc, stdout, stderr, empty_stdout=True)


def assert_json_contract(d: dict[str, Any]) -> None:
    assert JSON_KEYS <= set(d)
    assert isinstance(d["assumption1"], bool)
    assert d["verdict"] in ("holds", "fails", "undecided")
    assert d["assumption1"] is (d["verdict"] == "holds")
    assert isinstance(d["well_posed"], bool)
    assert isinstance(d["worst_abscissa"], float)
    assert isinstance(d["worst_subset"], list)
    assert all(isinstance(x, str) for x in d["worst_subset"])
    assert d["smallest_unstable"] is None or (
        isinstance(d["smallest_unstable"], list)
        and all(isinstance(x, str) for x in d["smallest_unstable"]))
    assert isinstance(d["ill_posed_subsets"], list)
    assert all(isinstance(s, list) and all(isinstance(x, str) for x in s)
               for s in d["ill_posed_subsets"])
    for k in ("subsets_checked", "subsets_total"):
        assert isinstance(d[k], int) and not isinstance(d[k], bool)
    assert d["method"] in ("exact", "brute", "certificate", "auto")
    if d["method"] == "auto":  # decided by the quick tests of auto: a counterexample
        assert d["decided_by"].startswith("witness") and d["verdict"] == "fails"
    assert isinstance(d["seconds"], float) and d["seconds"] >= 0


# -------------------------------------------------------------- malformed system files
def _good_doc() -> dict[str, Any]:
    return {"format": "retro-lmi/system@1", "name": "tiny",
            "subsystems": [{"id": "s1", "A": [[-1.0]], "L": [[1.0]], "W": [[1.0]],
                            "C": [[1.0]]},
                           {"id": "s2", "A": [[-2.0]], "L": [[1.0]], "W": [[1.0]],
                            "C": [[1.0]]}],
            "couplings": [{"to": "s1", "from": "s2", "M": [[0.5]]}]}


def _bad(**change: Any) -> str:
    doc = _good_doc()
    for path, value in change.items():
        *head, last = path.split("__")
        node: Any = doc
        for key in head:
            node = node[int(key)] if key.isdigit() else node[key]
        last_key: Any = int(last) if last.isdigit() else last
        if value is _DELETE:
            del node[last_key]
        else:
            node[last_key] = value
    return json.dumps(doc)


_DELETE = object()

MALFORMED = {
    "invalid-json": ('{"format": "retro-lmi/system@1", ', r"not valid JSON"),
    "empty-file": ("", r"not valid JSON"),
    "json-list": ("[1, 2]", r"expected a JSON object, found list"),
    "version": (_bad(format="retro-lmi/system@9"), r"unsupported format version"),
    "no-format": (_bad(format=_DELETE), r"missing required key 'format'"),
    "no-subsystems": (_bad(subsystems=_DELETE), r"missing required key 'subsystems'"),
    "missing-A": (_bad(subsystems__1__A=_DELETE),
                  r"subsystem 's2' is missing required key 'A'"),
    "string-entry": (_bad(subsystems__0__C=[["one"]]),
                     r"subsystem 's1', key 'C': entry \[0\]\[0\] = 'one' is not a number"),
    "null-entry": (_bad(subsystems__0__W=[[None]]), r"subsystem 's1', key 'W'"),
    "ragged": (_bad(subsystems__1__A=[[-1.0, 0.0], [1.0]]),
               r"subsystem 's2', key 'A': rows have different lengths"),
    "L-shape": (_bad(subsystems__1__L=[[1.0], [2.0]]),
                r"subsystem 's2', matrix L: expected shape \(1, 1\), found \(2, 1\)"),
    "M-shape": (_bad(couplings__0__M=[[0.5, 0.5]]),
                r"coupling to 's1' from 's2', matrix M: expected shape \(1, 1\)"),
    "unknown-coupling-id": (_bad(couplings__0__from="s7"), r"unknown subsystem 's7'"),
    "duplicate-id": (_bad(subsystems__1__id="s1"), r"duplicate subsystem id 's1'"),
    "nan-literal": (json.dumps(_good_doc()).replace("-2.0", "NaN"),
                    r"subsystem 's\d', key 'A'.*nan is not finite"),
    "infinity-literal": (json.dumps(_good_doc()).replace("-2.0", "-Infinity"),
                         r"subsystem 's\d', key 'A'.*inf is not finite"),
    "ill-posed-structure": (_bad(subsystems__0__Z=[[1.0, 2.0]]),
                            r"subsystem 's1', matrix Z"),
}
# input a user can write that currently escapes as an exception with a traceback
MALFORMED_BUGS = {
    "huge-integer": (json.dumps(_good_doc()).replace("-2.0", "-" + "9" * 400),
                     r"subsystem 's2', key 'A'"),
    "coupling-to-list": (_bad(couplings__0__to=["s1"]), r"couplings\[0\]"),
}


# ------------------------------------------------------- real processes, run at once
@pytest.fixture(scope="module")
def proc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[int, str, str]]:
    d = tmp_path_factory.mktemp("cli")
    # few real processes (each imports cvxpy, ~1 s); the rest runs in-process below
    cases = {
        "path6": ["check", "--example", "path6"],
        "fragile3": ["check", "--example", "fragile3", "--json"],
        "illposed3": ["check", "--example", "illposed3", "--json"],
        "missing": ["check", str(d / "does-not-exist.json")],
        "jobs2": ["check", "--example", "path6", "--json", "--jobs", "2"],
    }
    procs = {k: subprocess.Popen([sys.executable, "-m", "retro_lmi.cli", *args],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 cwd=d)
             for k, args in cases.items()}
    out = {}
    for k, p in procs.items():
        stdout, stderr = p.communicate(timeout=120)
        out[k] = (p.returncode, stdout, stderr)
    return out


def test_subprocess_path6_holds(proc):
    rc, out, err = proc["path6"]
    assert rc == 0, err
    assert "Assumption 1 HOLDS" in out
    assert "Traceback" not in err


def test_subprocess_fragile3_json(proc):
    rc, out, err = proc["fragile3"]
    assert rc == 1, err
    d = json.loads(out)
    assert_json_contract(d)
    ref = _brute("fragile3")
    assert d["assumption1"] is False and d["well_posed"] is True
    np.testing.assert_allclose(d["worst_abscissa"], ref["worst"], rtol=1e-9, atol=1e-12)
    assert d["worst_subset"] == ref["worst_subset"] == ["s1", "s2"]
    assert d["smallest_unstable"] == ref["smallest_unstable"] == ["s1", "s2"]
    assert d["ill_posed_subsets"] == []
    assert d["subsets_total"] == 7
    assert d["subsets_checked"] <= ref["n_scc"]  # auto stops at a counterexample


def test_subprocess_illposed3_json(proc):
    rc, out, err = proc["illposed3"]
    assert rc == 1, err
    d = json.loads(out)
    assert_json_contract(d)
    ref = _brute("illposed3")
    assert ref["ill_posed"] == {("s1", "s2"), ("s2", "s3")}
    assert d["assumption1"] is False and d["well_posed"] is False
    assert {tuple(s) for s in d["ill_posed_subsets"]} == ref["ill_posed"]
    assert d["smallest_unstable"] == ref["smallest_unstable"]
    np.testing.assert_allclose(d["worst_abscissa"], ref["worst"], rtol=1e-9, atol=1e-12)


def test_subprocess_bad_input(proc):
    line = assert_bad_input(*proc["missing"])
    assert "does-not-exist.json: no such file" in line


def test_subprocess_jobs2_equals_jobs1(proc):
    rc2, out2, err2 = proc["jobs2"]
    rc1, out1, err1 = invoke("check", "--example", "path6", "--json", "--jobs", "1")
    assert rc1 == rc2 == 0, (err1, err2)
    d1, d2 = json.loads(out1), json.loads(out2)
    for k in ("assumption1", "well_posed", "worst_subset", "smallest_unstable",
              "ill_posed_subsets", "subsets_checked", "subsets_total", "method"):
        assert d1[k] == d2[k], k
    np.testing.assert_allclose(d2["worst_abscissa"], d1["worst_abscissa"], rtol=1e-12,
                               atol=1e-14)
    ref = _brute("path6")
    np.testing.assert_allclose(d1["worst_abscissa"], ref["worst"], rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------------- in-process runs
@pytest.mark.parametrize(("name", "code"), [("path6", 0), ("fragile3", 1), ("illposed3", 1),
                                            ("algebraic_ring3", 0)])
def test_exit_codes(name, code):
    assert _brute(name)["holds"] is (code == 0)  # the reference agrees with the expectation
    rc, out, err = invoke("check", "--example", name)
    assert rc == code, (out, err)
    assert ("HOLDS" if code == 0 else "FAILS") in out


@pytest.mark.parametrize("method", ["auto", "exact", "brute"])
@pytest.mark.parametrize("name", ["fragile3", "illposed3", "path6", "algebraic_ring3"])
def test_json_matches_brute_force(name, method):
    rc, out, err = invoke("check", "--example", name, "--json", "--method", method)
    ref = _brute(name)
    assert rc == (0 if ref["holds"] else 1), err
    d = json.loads(out)
    assert_json_contract(d)
    assert d["assumption1"] is ref["holds"]
    assert d["well_posed"] is (not ref["ill_posed"])
    np.testing.assert_allclose(d["worst_abscissa"], ref["worst"], rtol=1e-9, atol=1e-12)
    assert d["worst_subset"] == ref["worst_subset"]
    assert d["smallest_unstable"] == ref["smallest_unstable"]
    assert {tuple(s) for s in d["ill_posed_subsets"]} == ref["ill_posed"]
    assert d["subsets_total"] == ref["total"]
    if method == "brute":
        assert d["method"] == "brute"
        assert d["subsets_checked"] == ref["total"]
        assert d["n_unstable"] == ref["n_unstable_all"]
    elif d["method"] == "auto":  # a witness of the quick tests: counts are partial
        assert method == "auto" and not ref["holds"]
        assert d["subsets_checked"] <= ref["n_scc"]
        assert d["n_unstable"] <= ref["n_unstable_scc"]
    else:
        assert d["method"] == "exact"
        assert d["subsets_checked"] == ref["n_scc"]
        assert d["n_unstable"] == ref["n_unstable_scc"]


@pytest.mark.parametrize("method", ["brute", "exact", "certificate"])
def test_path6_methods_hold(method):
    rc, out, err = invoke("check", "--example", "path6", "--json", "--method", method)
    assert rc == 0, err
    d = json.loads(out)
    assert_json_contract(d)
    assert d["assumption1"] is True
    assert d["method"] == method
    ref = _brute("path6")
    if method == "certificate":
        assert d["worst_is_bound"] is True
        assert d["worst_abscissa"] >= ref["worst"] - 1e-12
        assert d["worst_abscissa"] < 0
    else:
        np.testing.assert_allclose(d["worst_abscissa"], ref["worst"], rtol=1e-9, atol=1e-12)


def test_certificate_route_with_algebraic_loops():
    """Z != 0: no Lyapunov certificate; the dissipativity certificate or the exact
    check decides, and the notes say which."""
    rc, out, err = invoke("check", "--example", "algebraic_ring3", "--json",
                          "--method", "certificate")
    assert rc == 0, err
    d = json.loads(out)
    assert d["assumption1"] is True
    if d["method"] == "certificate":
        assert any("dissipativity certificate" in n for n in d["notes"])
    else:
        assert d["method"] == "exact"
        assert any("certificates did not decide" in n for n in d["notes"])


def test_certificate_falls_back_to_exact_when_it_cannot_decide():
    rc, out, err = invoke("check", "--example", "fragile3", "--json", "--method",
                          "certificate")
    assert rc == 1, err
    d = json.loads(out)
    assert d["method"] == "exact" and d["smallest_unstable"] == ["s1", "s2"]
    assert any("certificates did not decide" in n for n in d["notes"])


def test_text_output_fragile3():
    rc, out, _ = invoke("check", "--example", "fragile3")
    assert rc == 1
    assert "smallest unstable: {s1, s2}" in out
    assert "at {s1, s2}" in out


def test_system_file_argument(tmp_path):
    p = tmp_path / "fragile.json"
    p.write_text((EXAMPLES / "fragile3.json").read_text(encoding="utf-8"), encoding="utf-8")
    rc, out, err = invoke("check", str(p), "--json")
    assert rc == 1, err
    assert json.loads(out)["smallest_unstable"] == ["s1", "s2"]
    p.write_text(json.dumps(_good_doc()), encoding="utf-8")
    rc, out, err = invoke("check", str(p), "--json")
    assert rc == 0, err
    assert json.loads(out)["assumption1"] is True


@pytest.mark.parametrize("key", sorted(MALFORMED))
def test_malformed_system_file(tmp_path, key):
    text, match = MALFORMED[key]
    p = tmp_path / "bad.json"
    p.write_text(text, encoding="utf-8")
    line = assert_bad_input(*invoke("check", str(p)))
    assert str(p) in line
    assert re.search(match, line), line


@pytest.mark.parametrize("key", sorted(MALFORMED_BUGS))
def test_malformed_system_file_escaping(tmp_path, key):
    p = tmp_path / "bad.json"
    p.write_text(MALFORMED_BUGS[key][0], encoding="utf-8")
    assert_bad_input(*invoke("check", str(p)))


@pytest.mark.parametrize(("args", "needle"), [
    (["check", "/nonexistent/dir/system.json"], "no such file"),
    (["check", "--example", "nope"], "unknown example 'nope'"),
    (["check", str(EXAMPLES / "path6.json"), "--example", "path6"], "either"),
    (["check"], "either"),
    (["check", "--example", "path6", "--method", "bogus"], "--method 'bogus'"),
])
def test_bad_arguments(args, needle):
    line = assert_bad_input(*invoke(*args))
    assert needle in line


def test_directory_argument(tmp_path):
    line = assert_bad_input(*invoke("check", str(tmp_path)))
    assert "directory" in line


@pytest.mark.parametrize("args", [["--jobs", "0"], ["--jobs", "-3"], ["--margin", "-1"]])
def test_out_of_range_options(args):
    assert_bad_input(*invoke("check", "--example", "path6", *args))


@pytest.mark.parametrize("args", [["--jobs", "0"], ["--margin", "-1"]])
def test_out_of_range_options_exit_two(args):
    rc, out, err = invoke("check", "--example", "path6", *args)
    assert rc == 2 and out == ""
    assert "Traceback" not in err


def test_examples_command():
    rc, out, _ = invoke("examples")
    assert rc == 0
    for name in ("path6", "fragile3", "illposed3", "algebraic_ring3"):
        assert name in out
