"""The public functions take what a user naturally passes, with the same numbers as the
form they stood for (issue 22, item 4):

* a ``FeederModel`` (its ``.network``), a ``SubNetwork`` or the path of a system file
  wherever a network is expected;
* a ``Design`` (its ``.gains``; a mapping or sequence of Designs per design) wherever
  gains are expected;
* one string (or one Attack, Event, id) where a list is expected: a list of one, never
  its characters;
* a python-control ``TransferFunction`` in ``Subsystem.from_statespace``, realised
  minimally (checked against the transfer function at a few frequencies and against
  ``control.tf2ss``);
* ``Network.to_statespace()``, checked against python-control's own closed loop of
  the subsystems' state-space models (``control.append`` and ``control.feedback``, with
  algebraic loops), and composed by signal names with an observer
  (``control.interconnect``);
* anything else is a ``TypeError`` naming the parameter.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import control
import networkx as nx
import numpy as np
import pytest
from numpy.testing import assert_allclose

import retro_lmi as rl
from retro_lmi import io as rio
from retro_lmi.exceptions import BadInputError, InvalidOptionError
from retro_lmi.generators import random_network
from retro_lmi.observers.realize import observer
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack, parse_attack
from retro_lmi.timedomain.compare import compare_designs
from retro_lmi.timedomain.isolation import isolate
from retro_lmi.timedomain.simulate import Simulator, disconnect, simulate

#: Points of the complex plane where transfer functions are compared.
POINTS = (0.3j, 1.0j, 2.0 + 1.0j, 7.0j)
#: A short, coarse run: the comparisons are of equal numbers, not of accuracy.
RUN = {"t_end": 3.0, "dt": 0.05}


@pytest.fixture(scope="module")
def feeder() -> Any:
    return rl.cigre_lv_five()


@pytest.fixture(scope="module")
def path6() -> Network:
    return rl.load_example("path6")


# ------------------------------------------------------------------- FeederModel
def test_check_of_a_feeder_is_the_check_of_its_network(feeder: Any) -> None:
    a, b = rl.check(feeder, method="exact"), rl.check(feeder.network, method="exact")
    assert a.verdict == b.verdict == "holds"
    assert a.worst_abscissa == b.worst_abscissa and a.worst_subset == b.worst_subset
    assert a.subsets_checked == b.subsets_checked
    for fn in (rl.check_assumption1, rl.check_exact, rl.check_brute_force):
        c = fn(feeder)
        assert (c.verdict, c.worst_abscissa) == (b.verdict, b.worst_abscissa), fn.__name__


def test_design_verify_and_certificate_of_a_feeder(feeder: Any) -> None:
    net = feeder.network
    d, ref = rl.design(feeder, "retrofit"), rl.design(net, "retrofit")
    assert d.gains.keys() == ref.gains.keys()
    for k in d.gains:
        assert_allclose(d.gains[k], ref.gains[k], rtol=0, atol=0)
    v, w = rl.verify(feeder, d), rl.verify(net, ref.gains)
    assert v.verdict == w.verdict == "verified"
    for name in ("zero", "conventional", "retrofit"):
        assert v[name].worst_abscissa == w[name].worst_abscissa
    la, lb = rl.lyapunov_certificate(feeder), rl.lyapunov_certificate(net)
    assert (la.holds, la.status) == (lb.holds, lb.status)


def test_compare_and_simulate_a_feeder(feeder: Any) -> None:
    net = feeder.network
    d = rl.design(net)
    a = compare_designs(feeder, d, **RUN).to_dict()
    b = compare_designs(net, d.gains, **RUN).to_dict()
    assert a == b and len(a["rows"]) == 3 * net.N
    attack = parse_attack("dg4:r[0]:step:1@1")
    ra = simulate(feeder, d, 2.0, attacks=[attack])
    rb = Simulator(net, d.gains).run(2.0, attacks=[attack])
    assert_allclose(ra.residual, rb.residual, rtol=0, atol=0)
    assert float(np.abs(ra.residual).max()) > 1e-3


def test_write_system_of_a_feeder(feeder: Any, tmp_path: Path) -> None:
    rio.write_system(tmp_path / "f.json", feeder)
    back = rio.read_system(tmp_path / "f.json")
    assert rio.system_to_dict(back) == rio.system_to_dict(feeder.network)


def test_a_subnetwork_is_its_restriction(path6: Network) -> None:
    sub = path6.subnetwork(["s2", "s3", "s4"])
    a = rl.check(sub, method="exact")
    b = rl.check(path6.restrict(["s2", "s3", "s4"]), method="exact")
    assert (a.verdict, a.worst_abscissa, a.subsets_total) == (
        b.verdict, b.worst_abscissa, b.subsets_total)
    assert a.subsets_total == 7


# -------------------------------------------------------------------------- paths
@pytest.mark.parametrize("kind", [str, Path])
def test_a_path_is_the_network_it_holds(path6: Network, tmp_path: Path, kind: type) -> None:
    file = tmp_path / "p6.json"
    rio.write_system(file, path6)
    loaded = rio.read_system(file)
    a, b = rl.check(kind(file), method="exact"), rl.check(loaded, method="exact")
    assert (a.verdict, a.worst_abscissa, a.worst_subset) == (
        b.verdict, b.worst_abscissa, b.worst_subset)
    d = rl.design(kind(file), "retrofit")
    assert rl.verify(kind(file), d).verdict == rl.verify(loaded, d).verdict == "verified"
    assert (compare_designs(kind(file), d, designs=["retrofit"], **RUN).to_dict()
            == compare_designs(loaded, d, designs=["retrofit"], **RUN).to_dict())


def test_a_report_of_a_path_is_that_of_the_network(path6: Network) -> None:
    from retro_lmi.reporting import ReportOptions

    opts = ReportOptions(naive_budget_s=1.0, figure_budget_s=1.0)
    d = rl.design(path6, "retrofit")
    a = rl.api.report(rio.example_path("path6"), d, opts)
    b = rl.api.report(path6, d.gains, opts)
    assert a.network == b.network
    assert (a.assumption1.verdict, a.assumption1.worst_abscissa) == (
        b.assumption1.verdict, b.assumption1.worst_abscissa)
    assert a.gains == b.gains


def test_a_missing_path_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope.json: no such file"):
        rl.check(tmp_path / "nope.json")


# ------------------------------------------------------------------------ Designs
def test_compare_a_design_equals_compare_its_gains(path6: Network) -> None:
    d = rl.design(path6, "retrofit")
    a = compare_designs(path6, d, **RUN).rows
    b = compare_designs(path6, d.gains, **RUN).rows
    assert len(a) == len(b) == 3 * path6.N
    for ra, rb in zip(a, b, strict=True):
        assert (ra.design, ra.attacked) == (rb.design, rb.attacked)
        assert ra.to_dict() == rb.to_dict()
    # per design: {name: Design} is {name: gains}
    one = compare_designs(path6, {d.name: d}, designs=[d.name, "zero"], **RUN).to_dict()
    assert one == compare_designs(path6, {d.name: d.gains}, designs=[d.name, "zero"],
                                  **RUN).to_dict()


def test_a_sequence_of_designs_gives_each_design_its_own_gains(path6: Network) -> None:
    conv, retro = rl.design(path6, "conventional"), rl.design(path6, "retrofit")
    a = compare_designs(path6, [conv, retro], designs=["conventional", "retrofit"], **RUN)
    b = compare_designs(path6, {"conventional": conv.gains, "retrofit": retro.gains},
                        designs=["conventional", "retrofit"], **RUN)
    assert a.to_dict() == b.to_dict()
    # and not the same gains for both (the conventional rows differ from retrofit's eq. 2)
    c = compare_designs(path6, retro, designs=["conventional"], **RUN)
    assert c.rows[0].to_dict() != a.rows[0].to_dict()
    with pytest.raises(InvalidOptionError, match=r"design 'retrofit' needs gains: gains "
                                                 r"has none for it \(it has conventional\)"):
        compare_designs(path6, [conv], designs=["retrofit"], **RUN)


def test_isolate_and_the_simulator_take_a_design(path6: Network) -> None:
    d = rl.design(path6, "retrofit")
    a = isolate(path6, d, designs=["conventional", "retrofit"], **RUN).to_dict()
    b = isolate(path6, d.gains, designs=["conventional", "retrofit"], **RUN).to_dict()
    assert a == b and set(a["correct"]["retrofit"]) == set(path6.ids)
    ra = Simulator(path6, d, design="eq2").run(2.0, x0=np.ones(path6.dims["n"]))
    rb = Simulator(path6, d.gains, design="eq2").run(2.0, x0=np.ones(path6.dims["n"]))
    assert_allclose(ra.residual, rb.residual, rtol=0, atol=0)


# ------------------------------------------------------------ one string, one list
def test_one_string_is_a_list_of_one(path6: Network) -> None:
    d = rl.design(path6)
    label = "s4:r[0]:step:1@1"
    a = compare_designs(path6, d, designs="retrofit", attacks=label, **RUN).to_dict()
    b = compare_designs(path6, d, designs=["retrofit"], attacks=[label], **RUN).to_dict()
    assert a == b and [r["attacked"] for r in a["rows"]] == ["s4"]
    c = compare_designs(path6, d, designs=("retrofit",), attacks=parse_attack(label),
                        **RUN).to_dict()
    assert c == b
    # isolate reads its scenarios the same way
    ia = isolate(path6, d, designs=["retrofit"], attacks=label, **RUN).to_dict()
    ib = isolate(path6, d, designs=["retrofit"], attacks=[label], **RUN).to_dict()
    assert ia == ib and list(ia["matrix"]["retrofit"]) == ["s4"]
    ic = isolate(path6, d, designs="retrofit", attacks=label, **RUN).to_dict()
    assert ic == ib


def test_isolate_takes_a_feeder_and_a_path(tmp_path) -> None:  # type: ignore[no-untyped-def]
    feeder = rl.cigre_lv_five()
    d = rl.design(feeder.network)
    want = isolate(feeder.network, d, designs=["retrofit"], **RUN).to_dict()
    assert isolate(feeder, d, designs=["retrofit"], **RUN).to_dict() == want
    path = tmp_path / "cigre.json"
    rl.write_system(path, feeder.network)
    assert isolate(str(path), d, designs=["retrofit"], **RUN).to_dict() == want


def test_one_attack_event_or_id_is_a_list_of_one(path6: Network) -> None:
    sim = Simulator(path6, rl.design(path6).gains)
    attack = Attack("s2", "r", 0, "step", 1.0, start=0.5)
    cut = disconnect("s3", at=1.0)
    assert cut.subsystems == ("s3",)
    a = sim.run(2.0, attacks=attack, events=cut)
    b = sim.run(2.0, attacks=[attack], events=[disconnect(["s3"], at=1.0)])
    assert_allclose(a.residual, b.residual, rtol=0, atol=0)
    assert a.topology == b.topology and len(a.topology) == 2
    assert path6.subnetwork("s3").ids == ("s3",)
    assert path6.subnetwork(2).ids == ("s3",)
    assert path6.restrict("s3").ids == ("s3",)
    v = rl.verify(path6, rl.design(path6), designs="retrofit")
    assert list(v.results) == ["retrofit"]


# ------------------------------------------------------------- TransferFunction
def _random_subsystem(rng: np.random.Generator, sid: str, n: int = 3, p: int = 2,
                      m: int = 1, q: int = 2, l_: int = 1) -> Subsystem:
    mats = {k: rng.normal(size=s) for k, s in
            {"A": (n, n), "L": (n, p), "W": (q, n), "C": (l_, n), "B": (n, m),
             "Z": (q, p), "U": (q, m), "E": (l_, p), "D": (l_, m)}.items()}
    mats["A"] -= 4 * np.eye(n)
    mats["Z"] *= 0.3
    return Subsystem(sid, mats["A"], mats["L"], mats["W"], mats["C"], B=mats["B"],
                     Z=mats["Z"], U=mats["U"], E=mats["E"], D=mats["D"])


def _values(sys: Any) -> np.ndarray:
    return np.array([np.asarray(sys(s)).reshape(sys.noutputs, sys.ninputs)
                     for s in POINTS])


def test_siso_transfer_function_against_tf2ss() -> None:
    g = control.tf([2.0, 3.0], [1.0, 4.0, 5.0])
    s = Subsystem.from_statespace("s", g, n_v=0, n_w=0)
    ref = control.tf2ss(g)
    assert (s.n, s.p, s.q, s.l, s.m) == (ref.nstates, 0, 0, 1, 1)
    assert_allclose(np.sort_complex(np.linalg.eigvals(s.A)),
                    np.sort_complex(np.linalg.eigvals(ref.A)), rtol=1e-12)
    assert_allclose(_values(s.to_statespace()), _values(ref), rtol=1e-12)
    assert_allclose(_values(s.to_statespace()), _values(g), rtol=1e-12)


def test_cancelling_and_shared_poles_give_the_mcmillan_degree() -> None:
    # (s+1)/((s+1)(s+2)) is 1/(s+2): one state (control.tf2ss keeps two)
    g = control.tf([1.0, 1.0], [1.0, 3.0, 2.0])
    s = Subsystem.from_statespace("s", g, 0, 0)
    assert s.n == 1 and control.tf2ss(g).nstates == 2
    assert_allclose(s.A, [[-2.0]], rtol=1e-12)
    # [1/(s+1), 2/(s+1)]: v and r share the pole, one state; [1/(s+1); 1/(s+2)]: two
    row = control.tf([[[1.0], [2.0]]], [[[1.0, 1.0], [1.0, 1.0]]])
    assert Subsystem.from_statespace("row", row, 1, 0).n == 1
    col = control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]])
    t = Subsystem.from_statespace("col", col, 0, 1)
    assert t.n == 2 and (t.q, t.l) == (1, 1)
    assert_allclose(_values(t.to_statespace()), _values(col), rtol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_mimo_transfer_function_is_the_subsystem(seed: int) -> None:
    """A subsystem's (v, r) -> (w, y) transfer function (MIMO, converted without
    slycot) rebuilds a subsystem with the same transfer function, the same state count
    and, in a network, the same Assumption 1 answer."""
    rng = np.random.default_rng(900 + seed)
    subs = [_random_subsystem(rng, f"s{k}") for k in range(3)]
    cpl = {(a, b): 0.4 * rng.normal(size=(2, 2))
           for a, b in [("s0", "s1"), ("s1", "s0"), ("s1", "s2"), ("s2", "s1")]}
    net = Network(subs, cpl)
    rebuilt = []
    for s in subs:
        g = control.ss2tf(s.to_statespace())
        t = Subsystem.from_statespace(s.id, g, n_v=s.p, n_w=s.q)
        assert (t.n, t.p, t.q, t.l, t.m) == (s.n, s.p, s.q, s.l, s.m)
        assert_allclose(_values(t.to_statespace()), _values(s.to_statespace()),
                        rtol=1e-8, atol=1e-10)
        rebuilt.append(t)
    a = rl.check(Network(rebuilt, cpl), method="exact")
    b = rl.check(net, method="exact")
    assert a.verdict == b.verdict
    assert_allclose(a.worst_abscissa, b.worst_abscissa, rtol=1e-8)
    # and the whole network's transfer function r -> y is the same
    assert_allclose(_values(Network(rebuilt, cpl).to_statespace()),
                    _values(net.to_statespace()), rtol=1e-7, atol=1e-10)


def test_transfer_function_refusals() -> None:
    with pytest.raises(BadInputError, match=r"entry \(0, 0\) is improper"):
        Subsystem.from_statespace("s", control.tf([1.0, 2.0, 3.0], [1.0, 1.0]), 0, 0)
    # a discrete transfer function is taken with its period (issue 23); one without a
    # period (python-control's dt=True) is refused
    assert Subsystem.from_statespace("s", control.tf([1.0], [1.0, 0.5], 0.1), 0, 0).dt == 0.1
    with pytest.raises(BadInputError, match="sampling period"):
        Subsystem.from_statespace("s", control.tf([1.0], [1.0, 0.5], True), 0, 0)
    with pytest.raises(TypeError, match=r"subsystem 's': sys must be a control.StateSpace, "
                                        r"a control.TransferFunction .*; got float"):
        Subsystem.from_statespace("s", 3.0, 0, 0)


# ---------------------------------------------------------- Network.to_statespace
def _closed_by_feedback(net: Network) -> Any:
    """The closed loop built by python-control: every subsystem's own (v, r) -> (w, y)
    model side by side (``control.append``), closed by the positive feedback
    ``v = M w`` (``control.feedback``, which solves the algebraic loop through D), read
    from the references to the measurements."""
    blocks = [s.to_statespace() for s in net.subsystems]
    open_loop = control.append(*blocks)
    v: dict[str, list[int]] = {}
    w: dict[str, list[int]] = {}
    r_cols: list[int] = []
    y_rows: list[int] = []
    at_in = at_out = 0
    for s in net.subsystems:
        v[s.id] = list(range(at_in, at_in + s.p))
        r_cols += range(at_in + s.p, at_in + s.p + s.m)
        w[s.id] = list(range(at_out, at_out + s.q))
        y_rows += range(at_out + s.q, at_out + s.q + s.l)
        at_in, at_out = at_in + s.p + s.m, at_out + s.q + s.l
    K = np.zeros((open_loop.ninputs, open_loop.noutputs))
    for (to, frm), M in net.couplings.items():
        K[np.ix_(v[to], w[frm])] = M
    closed = control.feedback(open_loop, K, sign=1)
    return control.ss(closed.A, closed.B[:, r_cols], closed.C[y_rows, :],
                      closed.D[np.ix_(y_rows, r_cols)])


@pytest.mark.parametrize("seed", range(3))
def test_network_to_statespace_against_feedback(seed: int) -> None:
    rng = np.random.default_rng(700 + seed)
    subs = [_random_subsystem(rng, f"s{k}") for k in range(3)]
    cpl = {(a, b): 0.4 * rng.normal(size=(2, 2))
           for a, b in [("s0", "s1"), ("s1", "s0"), ("s1", "s2"), ("s2", "s1")]}
    net = Network(subs, cpl, name=f"random {seed}")
    assert net.has_algebraic_loops
    sys = net.to_statespace()
    ref = _closed_by_feedback(net)
    assert isinstance(sys, control.StateSpace) and sys.name == f"random {seed}"
    assert (sys.ninputs, sys.noutputs, sys.nstates) == (ref.ninputs, ref.noutputs,
                                                        ref.nstates)
    assert sys.input_labels == [f"r[s{k}][0]" for k in range(3)]
    assert sys.output_labels == [f"y[s{k}][0]" for k in range(3)]
    assert sys.state_labels == [f"x[s{k}][{j}]" for k in range(3) for j in range(3)]
    assert_allclose(_values(sys), _values(ref), rtol=1e-9, atol=1e-12)
    assert_allclose(np.sort_complex(np.linalg.eigvals(sys.A)),
                    np.sort_complex(np.linalg.eigvals(ref.A)), rtol=1e-8, atol=1e-10)


def test_network_to_statespace_composes_with_an_observer_by_name(path6: Network) -> None:
    """The plant's y and r are the observer's inputs by name: from rest, a reference
    the observer knows leaves the retrofit residual at zero (its transfer function
    from r is 0), while the plant's y moves."""
    plant = path6.to_statespace()
    obs = observer(path6, rl.design(path6).gains, kind="retrofit").to_statespace()
    eps = [o for o in obs.output_labels if o.startswith("eps")]
    loop = control.interconnect([plant, obs], inplist=plant.input_labels,
                                outlist=eps + plant.output_labels, check_unused=False)
    assert loop.ninputs == path6.dims["m"] and loop.nstates == plant.nstates + obs.nstates
    values = _values(loop)
    assert np.abs(values[:, :len(eps)]).max() < 1e-10
    assert np.abs(values[:, len(eps):]).max() > 1e-2


def test_network_without_references_has_one_zero_input() -> None:
    net = random_network(nx.path_graph(3), order=2, coupling=0.4, seed=1)
    bare = Network([Subsystem(s.id, s.A, s.L, s.W, s.C) for s in net.subsystems],
                   net.couplings)
    sys = bare.to_statespace()
    assert sys.input_labels == ["no_reference"] and not np.any(sys.B)


# ----------------------------------------------------------------- type errors
def test_type_errors_name_the_parameter(path6: Network) -> None:
    cases = [
        (lambda: rl.check(3.0), r"^network: give a Network, an object with a \.network "
                                r"\(a FeederModel\), or the path of a retro-lmi/system@1 "
                                r"file; got float$"),
        (lambda: rl.design({"s1": 1}), r"^network: give a Network.*; got dict$"),
        (lambda: rl.verify(path6, [[1.0]]),
         r"^design_or_gains: give a Design or a mapping \{id: H_i\}; got list$"),
        (lambda: rl.api.report(path6, 2), r"^gains: give a Design or a mapping"),
        (lambda: compare_designs(path6, [[1.0]], designs=["retrofit"]),
         r"^gains: give a Design or a mapping \{id: H_i\}; got list$"),
        (lambda: compare_designs(path6, None, designs=3),
         r"^designs: give one str or a sequence of them; got int$"),
        (lambda: compare_designs(path6, None, designs=["zero"], attacks=3),
         r"^attacks: give one str or Attack or a sequence of them; got int$"),
        (lambda: Simulator(None), r"^network: give a Network.*; got NoneType$"),
        (lambda: rl.grid_from_pandapower("file.json"),
         r"^net: give a pandapower net, not a path \('file.json'\); read a saved one "
         r"with pandapower.from_json\(path\)$"),
        (lambda: path6.subnetwork(1.5), r"^subset: give one str or int or integer or a "
                                        r"sequence of them; got float$"),
        (lambda: Simulator(path6, None, design="zero").run(1.0, attacks="s1:r[0]:step:1@0"),
         r"attacks must be Attack objects, got str \(parse_attack reads the command-line "
         r"form\)"),
    ]
    for call, message in cases:
        with pytest.raises(TypeError, match=message):
            call()
