"""Tests for :mod:`retro_lmi.io`: the ``retro-lmi/system@1`` and ``retro-lmi/gains@1``
formats (DESIGN.md section 4), atomic writes and the bundled examples."""

from __future__ import annotations

import copy
import errno
import json
import os
import re
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pytest

from retro_lmi import io as rio
from retro_lmi.exceptions import DimensionError, FormatError
from retro_lmi.generators import bundled_example_networks, random_network
from retro_lmi.system import Network, Subsystem

MATRICES = ("A", "L", "W", "C", "B", "Z", "U", "E", "D")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(987654321)


def assert_networks_identical(a: Network, b: Network) -> None:
    assert a.ids == b.ids
    assert a.name == b.name
    for sa, sb in zip(a.subsystems, b.subsystems, strict=True):
        assert sa.m == sb.m
        for k in MATRICES:
            x, y = getattr(sa, k), getattr(sb, k)
            assert x.shape == y.shape, (sa.id, k)
            np.testing.assert_array_equal(x, y, err_msg=f"{sa.id} {k}")
    assert list(a.couplings) == list(b.couplings)
    for key in a.couplings:
        np.testing.assert_array_equal(a.couplings[key], b.couplings[key], err_msg=str(key))


def _full_random(rng: np.random.Generator) -> Network:
    subs = []
    for k, (n, p, q, ll, m) in enumerate([(2, 1, 2, 1, 2), (3, 2, 1, 2, 2), (1, 1, 1, 3, 2)]):
        subs.append(Subsystem(
            f"node-{k}", rng.standard_normal((n, n)), rng.standard_normal((n, p)),
            rng.standard_normal((q, n)), rng.standard_normal((ll, n)),
            B=rng.standard_normal((n, m)), Z=rng.standard_normal((q, p)),
            U=rng.standard_normal((q, m)), E=rng.standard_normal((ll, p)),
            D=rng.standard_normal((ll, m))))
    cpl = {("node-0", "node-1"): rng.standard_normal((1, 1)),
           ("node-1", "node-0"): rng.standard_normal((2, 2)),
           ("node-2", "node-1"): np.zeros((1, 1)),  # all-zero coupling is kept
           ("node-1", "node-1"): rng.standard_normal((2, 1))}
    return Network(tuple(subs), cpl, name="full random ünïcode")


# ------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("name", sorted(bundled_example_networks()))
def test_round_trip_bundled(tmp_path, name):
    net = bundled_example_networks()[name]
    path = rio.write_system(tmp_path / f"{name}.json", net)
    assert path == tmp_path / f"{name}.json"
    assert_networks_identical(net, rio.read_system(path))


@pytest.mark.parametrize("seed", range(4))
def test_round_trip_random_network(tmp_path, seed):
    rng = np.random.default_rng(seed)
    g = nx.gnp_random_graph(6, 0.4, seed=seed, directed=bool(seed % 2))
    net = random_network(g, order=[1, 2, 3, 1, 2, 3], inputs=2, outputs=1, measurements=2,
                         references=1 + seed % 2, algebraic=0.3 * (seed % 2),
                         feedthrough=0.5, rng=rng, name=f"random {seed}")
    path = tmp_path / "net.json"
    rio.write_system(path, net)
    assert_networks_identical(net, rio.read_system(path))


def test_round_trip_all_nine_matrices(tmp_path, rng):
    net = _full_random(rng)
    rio.write_system(tmp_path / "n.json", net)
    back = rio.read_system(tmp_path / "n.json")
    assert_networks_identical(net, back)
    assert ("node-2", "node-1") in back.couplings
    assert not back.graph.has_edge(1, 2)


def test_round_trip_without_references_and_inputs(tmp_path):
    s = Subsystem("a", [[-1.0]], np.zeros((1, 0)), [[1.0]], [[1.0]])
    t = Subsystem("b", [[-2.0, 1.0], [0.0, -3.0]], [[1.0], [0.0]], [[1.0, 1.0]], [[0.0, 1.0]])
    net = Network((s, t), {("b", "a"): [[0.5]]})
    rio.write_system(tmp_path / "n.json", net)
    assert_networks_identical(net, rio.read_system(tmp_path / "n.json"))


def test_round_trip_references_with_zero_B(tmp_path):
    s = Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[0.0, 0.0]], D=[[0.0, 2.0]])
    net = Network((s,))
    rio.write_system(tmp_path / "n.json", net)
    back = rio.read_system(tmp_path / "n.json")
    assert back["a"].m == 2
    assert_networks_identical(net, back)


def test_round_trip_no_interconnection_outputs(tmp_path):
    s = Subsystem("a", [[-1.0]], [[1.0]], np.zeros((0, 1)), [[1.0]])
    net = Network((s,))
    rio.write_system(tmp_path / "n.json", net)
    assert_networks_identical(net, rio.read_system(tmp_path / "n.json"))


def test_round_trip_no_measurements(tmp_path):
    s = Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], np.zeros((0, 1)))
    net = Network((s,))
    rio.write_system(tmp_path / "n.json", net)
    assert_networks_identical(net, rio.read_system(tmp_path / "n.json"))


def test_written_file_follows_the_format(tmp_path, rng):
    net = _full_random(rng)
    rio.write_system(tmp_path / "n.json", net)
    doc = json.loads((tmp_path / "n.json").read_text(encoding="utf-8"))
    assert doc["format"] == "retro-lmi/system@1"
    assert doc["name"] == net.name
    assert [s["id"] for s in doc["subsystems"]] == list(net.ids)
    s0 = doc["subsystems"][0]
    np.testing.assert_array_equal(np.array(s0["A"]), net["node-0"].A)
    assert {(c["to"], c["from"]) for c in doc["couplings"]} == set(net.couplings)


def test_zero_optional_blocks_are_omitted(tmp_path):
    s = Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    doc = rio.system_to_dict(Network((s,)))
    assert set(doc["subsystems"][0]) == {"id", "A", "L", "W", "C"}


def test_gains_round_trip(tmp_path, rng):
    net = _full_random(rng)
    gains = {s.id: rng.standard_normal((s.n, s.l)) for s in net.subsystems}
    rio.write_gains(tmp_path / "g.json", gains, design="retrofit", meta={"alpha": 0.5})
    back = rio.read_gains(tmp_path / "g.json", net)
    assert list(back) == list(gains)
    for k, H in gains.items():
        np.testing.assert_array_equal(back[k], H)
    doc = json.loads((tmp_path / "g.json").read_text(encoding="utf-8"))
    assert doc["format"] == "retro-lmi/gains@1"
    assert doc["design"] == "retrofit" and doc["meta"] == {"alpha": 0.5}
    # without a network: no checks, same values
    back2 = rio.read_gains(tmp_path / "g.json")
    for k, H in gains.items():
        np.testing.assert_array_equal(back2[k], H)


def test_exception_classes_are_value_errors():
    assert issubclass(FormatError, ValueError)
    assert issubclass(DimensionError, ValueError)


# ------------------------------------------------------------------------- rejections
def _doc() -> dict[str, Any]:
    """A valid system: s1 (n=2, p=1, q=1, l=1, m=1) and s2 (n=1, p=1, q=1, l=1)."""
    return {
        "format": "retro-lmi/system@1",
        "name": "two",
        "subsystems": [
            {"id": "s1", "A": [[-1.0, 0.5], [0.0, -2.0]], "L": [[1.0], [0.0]],
             "W": [[0.0, 1.0]], "C": [[1.0, 0.0]], "B": [[0.0], [1.0]],
             "Z": [[0.1]], "E": [[0.2]]},
            {"id": "s2", "A": [[-1.0]], "L": [[1.0]], "W": [[1.0]], "C": [[1.0]]},
        ],
        "couplings": [{"to": "s1", "from": "s2", "M": [[0.5]]},
                      {"to": "s2", "from": "s1", "M": [[0.25]]}],
    }


def test_valid_doc_is_accepted():
    net = rio.system_from_dict(_doc())
    assert net.ids == ("s1", "s2")
    np.testing.assert_array_equal(net["s1"].Z, [[0.1]])
    np.testing.assert_array_equal(net.couplings[("s2", "s1")], [[0.25]])


def _mutated(path: tuple[Any, ...], value: Any, delete: bool = False) -> dict[str, Any]:
    doc = copy.deepcopy(_doc())
    node: Any = doc
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


SYSTEM_REJECTIONS = [
    # (id, path, value, delete, exception, match)
    ("version", ("format",), "retro-lmi/system@2", False, FormatError,
     r"unsupported format version 'retro-lmi/system@2'.*'retro-lmi/system@1'"),
    ("unknown-format", ("format",), "something/else@1", False, FormatError,
     r"unknown format 'something/else@1'"),
    ("gains-format", ("format",), "retro-lmi/gains@1", False, FormatError,
     r"unknown format 'retro-lmi/gains@1'"),
    ("format-not-str", ("format",), 1, False, FormatError, r"unknown format 1"),
    ("missing-format", ("format",), None, True, FormatError,
     r"missing required key 'format'"),
    ("missing-subsystems", ("subsystems",), None, True, FormatError,
     r"missing required key 'subsystems'"),
    ("empty-subsystems", ("subsystems",), [], False, FormatError,
     r"'subsystems' must be a non-empty list"),
    ("missing-A", ("subsystems", 1, "A"), None, True, FormatError,
     r"subsystem 's2' is missing required key 'A'"),
    ("missing-L", ("subsystems", 0, "L"), None, True, FormatError,
     r"subsystem 's1' is missing required key 'L'"),
    ("missing-W", ("subsystems", 1, "W"), None, True, FormatError,
     r"subsystem 's2' is missing required key 'W'"),
    ("missing-C", ("subsystems", 0, "C"), None, True, FormatError,
     r"subsystem 's1' is missing required key 'C'"),
    ("missing-id", ("subsystems", 1, "id"), None, True, FormatError,
     r"subsystems\[1\] is missing required key 'id'"),
    ("empty-id", ("subsystems", 1, "id"), "", False, FormatError,
     r"subsystems\[1\]: 'id' must be a non-empty string"),
    ("unknown-key", ("subsystems", 1, "Q"), [[1.0]], False, FormatError,
     r"subsystem 's2': unknown key\(s\) Q"),
    ("string-entry", ("subsystems", 0, "A", 1, 0), "x", False, FormatError,
     r"subsystem 's1', key 'A': entry \[1\]\[0\] = 'x' is not a number"),
    ("bool-entry", ("subsystems", 1, "C", 0, 0), True, False, FormatError,
     r"subsystem 's2', key 'C': entry \[0\]\[0\] = True is not a number"),
    ("null-entry", ("subsystems", 0, "W", 0, 1), None, False, FormatError,
     r"subsystem 's1', key 'W': entry \[0\]\[1\] = None is not a number"),
    ("nested-entry", ("subsystems", 0, "B", 0, 0), [1.0], False, FormatError,
     r"subsystem 's1', key 'B': entry \[0\]\[0\] = \[1.0\] is not a number"),
    ("nan-entry", ("subsystems", 0, "E", 0, 0), float("nan"), False, FormatError,
     r"subsystem 's1', key 'E': entry \[0\]\[0\] = nan is not finite"),
    ("inf-entry", ("subsystems", 1, "L", 0, 0), float("-inf"), False, FormatError,
     r"subsystem 's2', key 'L': entry \[0\]\[0\] = -inf is not finite"),
    ("matrix-is-number", ("subsystems", 1, "A"), -1.0, False, FormatError,
     r"subsystem 's2', key 'A': expected a matrix"),
    ("row-is-number", ("subsystems", 0, "A", 1), 3.0, False, FormatError,
     r"subsystem 's1', key 'A': row 1 is not a list"),
    ("ragged", ("subsystems", 0, "A", 1), [0.0], False, DimensionError,
     r"subsystem 's1', key 'A': rows have different lengths \[1, 2\]"),
    ("L-rows", ("subsystems", 0, "L"), [[1.0], [0.0], [2.0]], False, DimensionError,
     r"subsystem 's1', matrix L: expected shape \(2, 1\), found \(3, 1\)"),
    ("W-cols", ("subsystems", 0, "W"), [[1.0, 2.0, 3.0]], False, DimensionError,
     r"subsystem 's1', matrix W: expected shape \(1, 2\), found \(1, 3\)"),
    ("C-cols", ("subsystems", 1, "C"), [[1.0, 2.0]], False, DimensionError,
     r"subsystem 's2', matrix C: expected shape \(1, 1\), found \(1, 2\)"),
    ("A-non-square", ("subsystems", 1, "A"), [[1.0, 2.0]], False, DimensionError,
     r"subsystem 's2', matrix A: expected a square matrix, found \(1, 2\)"),
    ("B-rows", ("subsystems", 0, "B"), [[1.0]], False, DimensionError,
     r"subsystem 's1', matrix B: expected shape \(2, 1\), found \(1, 1\)"),
    ("Z-shape", ("subsystems", 0, "Z"), [[0.1, 0.2]], False, DimensionError,
     r"subsystem 's1', matrix Z: expected shape \(1, 1\), found \(1, 2\)"),
    ("E-shape", ("subsystems", 0, "E"), [[0.1], [0.2]], False, DimensionError,
     r"subsystem 's1', matrix E: expected shape \(1, 1\), found \(2, 1\)"),
    ("D-cols", ("subsystems", 0, "D"), [[0.1, 0.2]], False, DimensionError,
     r"subsystem 's1', matrix D: expected 1 columns.*found 2"),
    ("U-rows", ("subsystems", 0, "U"), [[0.1], [0.2]], False, DimensionError,
     r"subsystem 's1', matrix U: expected shape \(1, 1\), found \(2, 1\)"),
    ("M-shape", ("couplings", 0, "M"), [[0.5], [0.5]], False, DimensionError,
     r"coupling to 's1' from 's2', matrix M: expected shape \(1, 1\), found \(2, 1\)"),
    ("M-non-numeric", ("couplings", 1, "M"), [["a"]], False, FormatError,
     r"coupling to 's2' from 's1', key 'M': entry \[0\]\[0\] = 'a' is not a number"),
    ("unknown-to", ("couplings", 0, "to"), "s9", False, FormatError,
     r"couplings\[0\] \('to'\) names unknown subsystem 's9'"),
    ("unknown-from", ("couplings", 1, "from"), "zz", False, FormatError,
     r"couplings\[1\] \('from'\) names unknown subsystem 'zz'"),
    ("coupling-missing-M", ("couplings", 1, "M"), None, True, FormatError,
     r"couplings\[1\] is missing required key 'M'"),
    ("couplings-not-list", ("couplings",), {"to": "s1"}, False, FormatError,
     r"'couplings' must be a list"),
    ("duplicate-id", ("subsystems", 1, "id"), "s1", False, FormatError,
     r"duplicate subsystem id 's1'"),
    ("duplicate-coupling", ("couplings", 1),
     {"to": "s1", "from": "s2", "M": [[1.0]]}, False, FormatError,
     r"coupling to 's1' from 's2' is given twice"),
]


@pytest.mark.parametrize(("path", "value", "delete", "exc", "match"),
                         [r[1:] for r in SYSTEM_REJECTIONS],
                         ids=[r[0] for r in SYSTEM_REJECTIONS])
def test_system_rejections(path, value, delete, exc, match):
    doc = _mutated(path, value, delete)
    with pytest.raises(exc, match=r"^mysource: .*" + match):
        rio.system_from_dict(doc, source="mysource")


def test_system_rejection_from_file_names_the_file(tmp_path):
    doc = _mutated(("subsystems", 0, "L"), [[1.0], [0.0], [2.0]])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(DimensionError, match=rf"^{_re(p)}: subsystem 's1', matrix L"):
        rio.read_system(p)


def _re(p: Path) -> str:
    return re.escape(str(p))


def _nan_text(literal: str) -> str:
    text = json.dumps(_doc())
    return text.replace('"A": [[-1.0]]', f'"A": [[{literal}]]', 1)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_literal_in_file_rejected(tmp_path, literal):
    p = tmp_path / "nan.json"
    p.write_text(_nan_text(literal), encoding="utf-8")
    assert literal in p.read_text(encoding="utf-8")
    want = {"NaN": "nan", "Infinity": "inf", "-Infinity": "-inf"}[literal]
    with pytest.raises(FormatError, match=rf"{_re(p)}.*= {want} is not finite"):
        rio.read_system(p)


@pytest.mark.parametrize("literal", ["NaN", "Infinity"])
def test_non_finite_literal_in_file_names_subsystem_and_key(tmp_path, literal):
    p = tmp_path / "nan.json"
    p.write_text(_nan_text(literal), encoding="utf-8")
    with pytest.raises(FormatError, match=r"subsystem 's2', key 'A'"):
        rio.read_system(p)


def test_overflowing_float_literal_in_file_rejected(tmp_path):
    # 1e400 parses as inf: rejected as non-finite, naming the subsystem and key
    p = tmp_path / "big.json"
    p.write_text(_nan_text("1e400"), encoding="utf-8")
    with pytest.raises(FormatError, match=r"subsystem 's2', key 'A': entry \[0\]\[0\] = inf "
                                          r"is not finite"):
        rio.read_system(p)


def test_huge_integer_literal_in_file_rejected(tmp_path):
    p = tmp_path / "big.json"
    p.write_text(_nan_text("1" * 400), encoding="utf-8")
    with pytest.raises(FormatError, match=r"subsystem 's2', key 'A'"):
        rio.read_system(p)


@pytest.mark.parametrize("role", ["to", "from"])
def test_coupling_id_not_a_string_rejected(role):
    doc = _mutated(("couplings", 0, role), ["s1"])
    with pytest.raises(FormatError, match=rf"couplings\[0\].*{role}"):
        rio.system_from_dict(doc)


def test_invalid_json_rejected(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"format": "retro-lmi/system@1", "subsystems": [', encoding="utf-8")
    with pytest.raises(FormatError, match=rf"^{_re(p)}: not valid JSON .*line 1"):
        rio.read_system(p)


def test_json_list_rejected(tmp_path):
    p = tmp_path / "list.json"
    p.write_text(json.dumps([_doc()]), encoding="utf-8")
    with pytest.raises(FormatError, match=r"expected a JSON object, found list"):
        rio.read_system(p)


def test_missing_file_rejected(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.json: no such file"):
        rio.read_system(tmp_path / "nope.json")


def test_directory_rejected(tmp_path):
    with pytest.raises(FormatError, match="is a directory"):
        rio.read_system(tmp_path)


# ------------------------------------------------------------------------------ gains
def _net() -> Network:
    return rio.system_from_dict(_doc())


def _gains_doc() -> dict[str, Any]:
    return {"format": "retro-lmi/gains@1", "gains": {"s1": [[-1.0], [0.5]], "s2": [[-2.0]]}}


def test_gains_valid():
    g = rio.gains_from_dict(_gains_doc(), _net())
    np.testing.assert_array_equal(g["s1"], [[-1.0], [0.5]])
    np.testing.assert_array_equal(g["s2"], [[-2.0]])


GAINS_REJECTIONS = [
    ("version", {"format": "retro-lmi/gains@2"}, FormatError,
     r"unsupported format version 'retro-lmi/gains@2'"),
    ("system-format", {"format": "retro-lmi/system@1"}, FormatError,
     r"unknown format 'retro-lmi/system@1'"),
    ("unknown-id", {"gains": {"s1": [[-1.0], [0.5]], "s2": [[-2.0]], "zz": [[1.0]]}},
     FormatError, r"gains for unknown subsystem\(s\) zz"),
    ("missing-id", {"gains": {"s1": [[-1.0], [0.5]]}}, FormatError,
     r"missing gains for subsystem\(s\) s2"),
    ("wrong-shape", {"gains": {"s1": [[-1.0, 0.5]], "s2": [[-2.0]]}}, DimensionError,
     r"subsystem 's1', key 'gains': expected shape \(2, 1\) \(n_i x l_i\), found \(1, 2\)"),
    ("nan", {"gains": {"s1": [[-1.0], [float("nan")]], "s2": [[-2.0]]}}, FormatError,
     r"subsystem 's1', key 'gains': entry \[1\]\[0\] = nan is not finite"),
    ("inf", {"gains": {"s1": [[-1.0], [0.5]], "s2": [[float("inf")]]}}, FormatError,
     r"subsystem 's2', key 'gains': entry \[0\]\[0\] = inf is not finite"),
    ("non-numeric", {"gains": {"s1": [[-1.0], ["x"]], "s2": [[-2.0]]}}, FormatError,
     r"subsystem 's1', key 'gains': entry \[1\]\[0\] = 'x' is not a number"),
    ("gains-not-object", {"gains": [[1.0]]}, FormatError, r"'gains' must be an object"),
]


@pytest.mark.parametrize(("update", "exc", "match"), [r[1:] for r in GAINS_REJECTIONS],
                         ids=[r[0] for r in GAINS_REJECTIONS])
def test_gains_rejections(update, exc, match):
    doc = {**_gains_doc(), **update}
    with pytest.raises(exc, match=r"^gsrc: .*" + match):
        rio.gains_from_dict(doc, _net(), source="gsrc")


def test_gains_missing_key_and_format():
    with pytest.raises(FormatError, match=r"missing required key 'gains'"):
        rio.gains_from_dict({"format": "retro-lmi/gains@1"})
    with pytest.raises(FormatError, match=r"missing required key 'format'"):
        rio.gains_from_dict({"gains": {}})


def test_gains_file_rejections(tmp_path):
    p = tmp_path / "g.json"
    p.write_text('{"format": "retro-lmi/gains@1", "gains": {"s2": [[NaN]]}}',
                 encoding="utf-8")
    with pytest.raises(FormatError, match=r"subsystem .s2., key .gains.*nan is not finite"):
        rio.read_gains(p)
    p.write_text(json.dumps({**_gains_doc(), "gains": {"s1": [[1.0]], "s2": [[1.0]]}}),
                 encoding="utf-8")
    with pytest.raises(DimensionError, match=rf"^{_re(p)}: subsystem 's1'.*\(2, 1\).*\(1, 1\)"):
        rio.read_gains(p, _net())


def test_check_gains_rejects_non_finite_arrays():
    g = {"s1": np.array([[np.nan], [0.0]]), "s2": np.array([[1.0]])}
    with pytest.raises(FormatError, match=r"subsystem 's1', key 'gains': non-finite"):
        rio.check_gains(_net(), g)


# ----------------------------------------------------------------------- atomic writes
def test_write_leaves_no_temporary_files(tmp_path, rng):
    net = _full_random(rng)
    (tmp_path / "keep.txt").write_text("x", encoding="utf-8")
    rio.write_system(tmp_path / "n.json", net)
    rio.write_system(tmp_path / "n.json", net)  # overwrite
    rio.write_gains(tmp_path / "g.json", {s.id: np.zeros((s.n, s.l)) for s in net.subsystems})
    assert sorted(os.listdir(tmp_path)) == ["g.json", "keep.txt", "n.json"]


def test_failed_serialisation_keeps_old_content(tmp_path, rng, monkeypatch):
    target = tmp_path / "n.json"
    target.write_text("old content", encoding="utf-8")

    def boom(*args: Any, **kwargs: Any) -> str:
        raise RuntimeError("serialisation failed")

    monkeypatch.setattr(rio.json, "dumps", boom)
    with pytest.raises(RuntimeError, match="serialisation failed"):
        rio.write_system(target, _full_random(rng))
    assert target.read_text(encoding="utf-8") == "old content"
    assert os.listdir(tmp_path) == ["n.json"]


def test_failed_rename_keeps_old_content_and_removes_temp(tmp_path, rng, monkeypatch):
    target = tmp_path / "n.json"
    target.write_text("old content", encoding="utf-8")

    def boom(src: Any, dst: Any) -> None:
        assert Path(src).parent == tmp_path  # the temporary file is in the same folder
        assert Path(src).exists()
        raise OSError("disk full")

    monkeypatch.setattr(rio.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        rio.write_system(target, _full_random(rng))
    assert target.read_text(encoding="utf-8") == "old content"
    assert os.listdir(tmp_path) == ["n.json"]


def test_missing_parent_folder_is_an_error_and_nothing_is_created(tmp_path, rng):
    """A mistyped folder used to be created silently (``mkdir(parents=True)``)."""
    target = tmp_path / "typo" / "deeper" / "n.json"
    with pytest.raises(FileNotFoundError) as info:
        rio.write_system(target, _full_random(rng))
    assert str(info.value) == (f"cannot write {target}: folder {target.parent} "
                               "does not exist")
    assert info.value.errno == errno.ENOENT
    assert os.listdir(tmp_path) == []


def test_parent_that_is_a_file_and_target_that_is_a_folder(tmp_path, rng):
    (tmp_path / "plain").write_text("x", encoding="utf-8")
    with pytest.raises(NotADirectoryError, match=r"cannot write .*plain/n\.json: .*plain "
                                                  r"is not a folder"):
        rio.write_system(tmp_path / "plain" / "n.json", _full_random(rng))
    (tmp_path / "d").mkdir()
    with pytest.raises(IsADirectoryError, match=r"cannot write .*/d: it is a folder"):
        rio.write_gains(tmp_path / "d", {})
    assert sorted(os.listdir(tmp_path)) == ["d", "plain"]
    assert os.listdir(tmp_path / "d") == []


@pytest.mark.parametrize("stage", ["mkstemp", "replace", "chmod"])
def test_write_errors_name_the_target_not_the_temporary_file(tmp_path, rng, monkeypatch,
                                                              stage):
    """An OSError while writing used to name the hidden ``.n.json.xxxx.tmp`` file."""
    target = tmp_path / "n.json"
    target.write_text("old content", encoding="utf-8")
    real = {"mkstemp": rio.tempfile.mkstemp, "replace": rio.os.replace,
            "chmod": rio.os.chmod}[stage]

    def boom(*args: Any, **kwargs: Any) -> Any:
        if stage == "mkstemp":
            real(*args, **kwargs)  # the temporary file would be named in the error
            raise PermissionError(errno.EACCES, "Permission denied",
                                  str(tmp_path / ".n.json.abcd.tmp"))
        raise PermissionError(errno.EACCES, "Permission denied", str(args[0]))

    owner = rio.tempfile if stage == "mkstemp" else rio.os
    monkeypatch.setattr(owner, stage, boom)
    with pytest.raises(PermissionError) as info:
        rio.write_system(target, _full_random(rng))
    assert str(info.value) == f"cannot write {target}: Permission denied"
    assert info.value.errno == errno.EACCES
    assert ".tmp" not in str(info.value)
    assert target.read_text(encoding="utf-8") == "old content"
    if stage != "mkstemp":  # a file made by the real mkstemp above is the test's own
        assert os.listdir(tmp_path) == ["n.json"]


def test_unreadable_and_binary_files(tmp_path, monkeypatch):
    """A binary file was a bare UnicodeDecodeError; a read error is one line naming the
    path (the CLI maps both to exit 2)."""
    binary = tmp_path / "b.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(FormatError, match=r"b\.json: not a UTF-8 text file"):
        rio.read_system(binary)
    locked = tmp_path / "locked.json"
    locked.write_text("{}", encoding="utf-8")

    def denied(self: Path, *args: Any, **kwargs: Any) -> str:
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_text", denied)
    with pytest.raises(PermissionError) as info:
        rio.read_system(locked)
    assert str(info.value) == f"cannot read {locked}: Permission denied"
    assert info.value.errno == errno.EACCES


def test_validation_errors_of_the_model_are_format_errors(monkeypatch):
    """Plain ``ValueError`` messages of the model classes become FormatError (exit 2 on
    the command line); retro_lmi's own classes are kept, with the file named; any other
    ``ValueError`` subclass (a bug, such as ``LinAlgError``) passes unchanged."""
    from retro_lmi.exceptions import BadInputError

    doc = {"format": "retro-lmi/system@1", "subsystems": [
        {"id": "a", "A": [[-1.0]], "L": [[1.0]], "W": [[1.0]], "C": [[1.0]],
         "Z": [[1.0, 2.0]]}]}
    with pytest.raises(DimensionError, match=r"^f\.json: subsystem 'a', matrix Z"):
        rio.system_from_dict(doc, source="f.json")
    del doc["subsystems"][0]["Z"]
    for raised, expected, message in (
            (ValueError("subsystem 'a': m must be >= 0"), FormatError,
             "f.json: subsystem 'a': m must be >= 0"),
            (np.linalg.LinAlgError("Singular matrix"), np.linalg.LinAlgError,
             "Singular matrix")):
        def boom(*args: Any, exc: Exception = raised, **kwargs: Any) -> Any:
            raise exc

        monkeypatch.setattr(rio.system_format, "Subsystem", boom)  # where it is used
        with pytest.raises(ValueError) as info:
            rio.system_from_dict(doc, source="f.json")
        assert type(info.value) is expected
        assert str(info.value) == message
    with pytest.raises(BadInputError, match="unknown example 'nope'"):
        rio.example_path("nope")


def test_non_finite_data_is_not_written(tmp_path):
    target = tmp_path / "x.json"
    target.write_text("old", encoding="utf-8")
    with pytest.raises(ValueError, match="not JSON compliant"):
        rio.write_json_atomic(target, {"x": float("nan")})
    assert target.read_text(encoding="utf-8") == "old"
    assert os.listdir(tmp_path) == ["x.json"]


# ------------------------------------------------------------------------- examples
def test_example_names_match_generators():
    assert rio.example_names() == sorted(bundled_example_networks())
    assert {"path6", "fragile3", "illposed3"} <= set(rio.example_names())


@pytest.mark.parametrize("name", sorted(bundled_example_networks()))
def test_bundled_example_equals_generator(name):
    loaded = rio.load_example(name)
    built = bundled_example_networks()[name]
    assert loaded.ids == built.ids
    assert loaded.name == built.name
    for sa, sb in zip(loaded.subsystems, built.subsystems, strict=True):
        assert sa.m == sb.m
        for k in MATRICES:
            np.testing.assert_allclose(getattr(sa, k), getattr(sb, k), rtol=0, atol=1e-15)
    assert set(loaded.couplings) == set(built.couplings)
    for key in built.couplings:
        np.testing.assert_allclose(loaded.couplings[key], built.couplings[key],
                                   rtol=0, atol=1e-15)


def test_example_path_is_inside_the_package():
    import retro_lmi

    p = rio.example_path("path6")
    assert p.is_file()
    assert Path(retro_lmi.__file__).parent in p.parents


def test_unknown_example_rejected():
    with pytest.raises(ValueError, match=r"unknown example 'nope'.*path6"):
        rio.load_example("nope")
