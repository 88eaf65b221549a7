"""``retro-lmi grid NET --root BUS`` cuts whatever is above the root, meshed or not.

The net: a 110 kV ring (three buses, three lines, the ext_grid at one of them and a
load at another) and a 25 MVA 110/20 kV transformer from the third down to a radial
20 kV feeder with four customer buses. The ring is meshed, so without ``--root`` the
net is refused (the models need a radial path from the supply); with ``--root`` at the
transformer's LV bus (or at the ring bus feeding it) the part above the root is left
out, and the model must be the one of the same feeder built on its own with the
supply at the root (``ext_grid`` at 1 p.u.): the system files written by the two runs
are compared entry by entry, and the note counts the elements left out (counted here
from how the net is built). A loop *below* the root is still refused.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pp = pytest.importorskip("pandapower")

from grid_helpers import assert_bad_input, grid_json, run  # noqa: E402

DGS = "F2,F3,F4"
#: Elements above the root S (the LV bus of the transformer): the three ring buses,
#: the three ring lines, the transformer, the ext_grid and the ring's load.
ABOVE_S = {"buses": 3, "lines": 3, "transformer": 1, "ext_grid": 1, "load": 1}
#: Above the ring bus H2 (which feeds the transformer): two buses, the three lines.
ABOVE_H2 = {"buses": 2, "lines": 3, "ext_grid": 1, "load": 1}


def _feeder(net: Any, top: int, *, loop: bool = False) -> None:
    """Four 20 kV customer buses F1..F4 below ``top``: F1 - F2 - F3 and F2 - F4
    (radial; ``loop`` adds a line F3 - F4)."""
    ends = {1: top}
    for k, up in ((1, 0), (2, 1), (3, 2), (4, 2)):
        b = pp.create_bus(net, 20.0, name=f"F{k}")
        ends[k + 1] = b
        src = top if up == 0 else ends[up + 1]
        pp.create_line_from_parameters(net, src, b, length_km=1.0 + 0.3 * k,
                                       r_ohm_per_km=0.3, x_ohm_per_km=0.35,
                                       c_nf_per_km=10.0, max_i_ka=0.4, name=f"LF{k}")
        pp.create_load(net, b, p_mw=0.3 + 0.05 * k, q_mvar=0.1)
    if loop:
        pp.create_line_from_parameters(net, ends[4], ends[5], length_km=0.8,
                                       r_ohm_per_km=0.3, x_ohm_per_km=0.35,
                                       c_nf_per_km=10.0, max_i_ka=0.4, name="LOOP")


def _trafo(net: Any, hv: int, lv: int) -> None:
    pp.create_transformer(net, hv, lv, std_type="25 MVA 110/20 kV", name="T1")


def ring_net(*, loop: bool = False) -> Any:
    """The ring above the transformer above the feeder."""
    net = pp.create_empty_network()
    h = [pp.create_bus(net, 110.0, name=f"H{k}") for k in range(3)]
    pp.create_ext_grid(net, h[0], vm_pu=1.02)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        pp.create_line_from_parameters(net, h[a], h[b], length_km=10.0, r_ohm_per_km=0.1,
                                       x_ohm_per_km=0.4, c_nf_per_km=9.0, max_i_ka=1.0,
                                       name=f"R{a}{b}")
    pp.create_load(net, h[1], p_mw=20.0, q_mvar=5.0)
    s = pp.create_bus(net, 20.0, name="S")
    _trafo(net, h[2], s)
    _feeder(net, s, loop=loop)
    return net


def feeder_net(*, with_trafo: bool) -> Any:
    """The same feeder on its own, supplied at 1 p.u. at its root: at S, or
    (``with_trafo``) at a 110 kV bus H2 above the transformer."""
    net = pp.create_empty_network()
    if with_trafo:
        h2 = pp.create_bus(net, 110.0, name="H2")
        pp.create_ext_grid(net, h2, vm_pu=1.0)
        s = pp.create_bus(net, 20.0, name="S")
        _trafo(net, h2, s)
    else:
        s = pp.create_bus(net, 20.0, name="S")
        pp.create_ext_grid(net, s, vm_pu=1.0)
    _feeder(net, s)
    return net


@pytest.fixture(scope="module")
def nets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("grid_root")
    out = {}
    for key, net in (("ring", ring_net()), ("ring_loop", ring_net(loop=True)),
                     ("alone", feeder_net(with_trafo=False)),
                     ("alone_trafo", feeder_net(with_trafo=True))):
        out[key] = d / f"{key}.json"
        pp.to_json(net, str(out[key]))
    out["dir"] = d
    return out


def _numbers(doc: Any) -> list[float]:
    """Every number of a JSON document, in document order (keys sorted)."""
    if isinstance(doc, dict):
        return [x for k in sorted(doc) for x in _numbers(doc[k])]
    if isinstance(doc, list):
        return [x for v in doc for x in _numbers(v)]
    if isinstance(doc, bool) or not isinstance(doc, int | float):
        return []
    return [float(doc)]


def _same_model(a: Path, b: Path) -> None:
    """Two system files with the same structure and numbers equal to 1e-12 (relative
    to the largest entry of each matrix's document)."""
    da, db = (json.loads(p.read_text(encoding="utf-8")) for p in (a, b))
    da.pop("name", None)
    db.pop("name", None)
    for sa, sb in zip(da["subsystems"], db["subsystems"], strict=True):
        assert sa["id"] == sb["id"]
        assert sorted(sa) == sorted(sb)
        for key in sa:
            xa, xb = np.array(_numbers(sa[key])), np.array(_numbers(sb[key]))
            assert xa.shape == xb.shape, key
            scale = max(float(np.max(np.abs(xa), initial=0.0)), 1e-300)
            assert np.max(np.abs(xa - xb), initial=0.0) <= 1e-12 * scale, (sa["id"], key)
    assert [(c["from"], c["to"]) for c in da["couplings"]] == \
        [(c["from"], c["to"]) for c in db["couplings"]]
    xa, xb = np.array(_numbers(da["couplings"])), np.array(_numbers(db["couplings"]))
    assert np.max(np.abs(xa - xb)) <= 1e-12 * np.max(np.abs(xa))


def _left_out(notes: list[str]) -> str:
    hits = [n for n in notes if "upstream of it is left out" in n]
    assert len(hits) == 1, notes
    return hits[0]


def _counts(note: str) -> dict[str, int]:
    """``{"buses": 3, "lines": 3, ...}`` from the note's list ``3 buses, 3 lines, ...``."""
    listed = note.split("left out: ", 1)[1].rstrip(")")
    out = {}
    for item in listed.split(", "):
        k, what = item.split(" ", 1)
        out[what] = int(k)
    return out


# ------------------------------------------------------------------ without --root
def test_ring_without_root_refused(nets: dict[str, Path]) -> None:
    """The supply's path runs through the ring: refused, the ring's lines named."""
    msg = assert_bad_input(run("grid", nets["ring"], "--dg-buses", DGS))
    assert "not radial" in msg, msg
    assert all(name in msg for name in ("R01", "R12", "R20")), msg


# ------------------------------------------------------------------ --root below the ring
@pytest.mark.parametrize("model", ["ac", "lindistflow"])
def test_root_cuts_the_meshed_ring(nets: dict[str, Path], model: str) -> None:
    d = nets["dir"]
    cut, alone = d / f"cut_{model}.json", d / f"alone_{model}.json"
    summary = grid_json(run("grid", nets["ring"], "--dg-buses", DGS, "--root", "S",
                            "--model", model, "-o", cut, "--json"))
    assert summary["N"] == 3 and summary["root"] == "S" and summary["root_held"] is True
    note = _left_out(summary["notes"])
    assert note.startswith("root S held at "), note
    assert _counts(note) == ABOVE_S, note
    # the transformer is above the root: no note puts it on the supply path
    assert not any("on the supply path" in n for n in summary["notes"]), summary["notes"]
    grid_json(run("grid", nets["alone"], "--dg-buses", DGS, "--model", model, "-o", alone,
                  "--json"))
    _same_model(cut, alone)
    # the same feeder on its own with --root S: nothing is above it
    held = d / f"held_{model}.json"
    again = grid_json(run("grid", nets["alone"], "--dg-buses", DGS, "--root", "S",
                          "--model", model, "-o", held, "--json"))
    assert not any("left out" in n for n in again["notes"]), again["notes"]
    assert any("nothing is upstream" in n for n in again["notes"]), again["notes"]
    _same_model(cut, held)


def test_root_on_the_ring_keeps_the_transformer(nets: dict[str, Path]) -> None:
    """The root at the ring bus H2: the other two ring buses and all three ring lines
    are left out, the transformer below H2 is modelled."""
    d = nets["dir"]
    cut, alone = d / "cut_h2.json", d / "alone_h2.json"
    summary = grid_json(run("grid", nets["ring"], "--dg-buses", DGS, "--root", "H2",
                            "-o", cut, "--json"))
    assert _counts(_left_out(summary["notes"])) == ABOVE_H2
    assert any(re.match(r"trafo \d+ 'T1' .* on the supply path", n)
               for n in summary["notes"]), summary["notes"]
    grid_json(run("grid", nets["alone_trafo"], "--dg-buses", DGS, "-o", alone, "--json"))
    _same_model(cut, alone)


def test_root_text_output_names_the_counts(nets: dict[str, Path]) -> None:
    res = run("grid", nets["ring"], "--dg-buses", DGS, "--root", "S")
    assert res.exit_code == 0, res.stderr
    assert ("note: root S held at 11547 V (what is upstream of it is left out: 3 buses, "
            "3 lines, 1 transformer, 1 ext_grid, 1 load)") in res.stdout, res.stdout


# ------------------------------------------------------------------ what stays refused
def test_loop_below_the_root_refused(nets: dict[str, Path]) -> None:
    msg = assert_bad_input(run("grid", nets["ring_loop"], "--dg-buses", DGS, "--root", "S"))
    assert "the feeder below the root bus" in msg and "'S'" in msg and "not radial" in msg, msg
    assert "LOOP" in msg, msg
    assert not any(name in msg for name in ("R01", "R12", "R20")), msg


def test_dg_above_the_root_refused(nets: dict[str, Path]) -> None:
    msg = assert_bad_input(run("grid", nets["ring"], "--dg-buses", "F2,H1", "--root", "S"))
    assert "not on the feeder rooted at" in msg and "'H1'" in msg, msg


def test_library_leaves_the_users_net_alone() -> None:
    """feeder_from_pandapower works on a copy: the ring stays in service in the net."""
    from retro_lmi.grids import feeder_from_pandapower

    net = ring_net()
    before = {t: net[t].in_service.tolist() for t in ("bus", "line", "trafo", "ext_grid",
                                                      "load")}
    fm = feeder_from_pandapower(net, DGS.split(","), root="S")
    assert fm.network.N == 3 and fm.meta["root"] == "S"
    assert {t: net[t].in_service.tolist() for t in before} == before
