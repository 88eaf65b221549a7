"""The public functions (``import retro_lmi as rl``) and python-control in and out.

Round trips are checked block by block; the API's answers are compared with the
functions behind them called directly (and with a network written as JSON).
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

import retro_lmi as rl
from retro_lmi import io as rio
from retro_lmi.exceptions import BadInputError
from retro_lmi.generators import random_network
from retro_lmi.system import Network, Subsystem


def _random_subsystem(rng, sid, n=3, p=2, m=1, q=2, l_=1):
    mats = {k: rng.normal(size=s) for k, s in
            {"A": (n, n), "L": (n, p), "W": (q, n), "C": (l_, n), "B": (n, m),
             "Z": (q, p), "U": (q, m), "E": (l_, p), "D": (l_, m)}.items()}
    mats["A"] -= 4 * np.eye(n)
    return Subsystem(sid, mats["A"], mats["L"], mats["W"], mats["C"], B=mats["B"],
                     Z=mats["Z"], U=mats["U"], E=mats["E"], D=mats["D"])


@pytest.mark.parametrize("seed", range(5))
def test_from_statespace_round_trip(seed):
    rng = np.random.default_rng(seed)
    s = _random_subsystem(rng, "s")
    sys = s.to_statespace()
    assert sys.ninputs == s.p + s.m and sys.noutputs == s.q + s.l
    back = Subsystem.from_statespace("s", sys, n_v=s.p, n_w=s.q)
    for k in "ALWCBZUED":
        assert_allclose(getattr(back, k), getattr(s, k), rtol=0, atol=0, err_msg=k)


def test_from_statespace_blocks_by_hand():
    A = [[-1.0, 0.5], [0.0, -2.0]]
    B = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]          # inputs (v1, v2, r1)
    C = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]        # outputs (w1, y1, y2)
    D = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]
    s = Subsystem.from_statespace("x", control.ss(A, B, C, D), n_v=2, n_w=1)
    assert_allclose(s.L, [[1, 2], [4, 5]])
    assert_allclose(s.B, [[3], [6]])
    assert_allclose(s.W, [[1, 0]])
    assert_allclose(s.C, [[0, 1], [1, 1]])
    assert_allclose(s.Z, [[0.1, 0.2]])
    assert_allclose(s.U, [[0.3]])
    assert_allclose(s.E, [[0.4, 0.5], [0.7, 0.8]])
    assert_allclose(s.D, [[0.6], [0.9]])


def test_from_statespace_refuses_bad_splits_and_periodless_discrete_time():
    g = control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(BadInputError, match="n_v"):
        Subsystem.from_statespace("s", g, n_v=2, n_w=0)
    # a discrete system takes its period (issue 23); one without a period is refused
    d = Subsystem.from_statespace("s", control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1),
                                  n_v=1, n_w=1)
    assert d.dt == 0.1
    with pytest.raises(BadInputError, match="sampling period"):
        Subsystem.from_statespace("s", control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], True),
                                  n_v=1, n_w=1)


@pytest.mark.parametrize("seed", range(4))
def test_statespace_network_same_answer_as_json(seed, tmp_path):
    """A network rebuilt from StateSpace subsystems gives the same Assumption 1 answer
    as the same network written to and read from JSON."""
    import networkx as nx

    net = random_network(nx.path_graph(4), order=2, coupling=0.6, seed=seed)
    rebuilt = Network([Subsystem.from_statespace(s.id, s.to_statespace(), s.p, s.q)
                       for s in net.subsystems], net.couplings, name=net.name)
    rio.write_system(tmp_path / "n.json", net)
    from_file = rio.read_system(tmp_path / "n.json")
    a, b = rl.check(rebuilt, method="exact"), rl.check(from_file, method="exact")
    assert a.holds == b.holds and a.verdict == b.verdict
    assert_allclose(a.worst_abscissa, b.worst_abscissa, rtol=1e-12)


def test_api_matches_the_functions_behind_it():
    from retro_lmi.observers.designs import retrofit_design
    from retro_lmi.resilience import check_assumption1
    from retro_lmi.verification import verify_gains

    net = rl.load_example("path6")
    rep = rl.check(net)
    direct = check_assumption1(net)
    assert rep.verdict == direct.verdict and rep.worst_abscissa == direct.worst_abscissa
    d = rl.design(net, "retrofit")
    ref = retrofit_design(net)
    for k in d.gains:
        assert_allclose(d.gains[k], ref.gains[k], rtol=1e-12, atol=1e-12)
    v = rl.api.verify(net, d)
    w = verify_gains(net, d.gains)
    assert v.passed == w.passed and v.verdict == w.verdict
    assert rl.api.verify(net, d.gains).verdict == v.verdict
    with pytest.raises(TypeError, match="design_or_gains: give a Design or a mapping"):
        rl.api.verify(net, 3.0)


def test_import_is_light():
    """``import retro_lmi`` exposes the API without loading solvers or grids."""
    import subprocess
    import sys

    code = ("import sys, retro_lmi as rl; rl.check; rl.design; "
            "print([m for m in ('cvxpy', 'pandapower') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_verify_and_report_are_plain_functions(tmp_path):
    """``rl.verify`` and ``rl.report`` are the functions of :mod:`retro_lmi.api` (their
    signatures, their help), not modules; the code behind them lives in
    :mod:`retro_lmi.verification` and :mod:`retro_lmi.reporting`."""
    import inspect
    import types

    import retro_lmi.api as api
    import retro_lmi.reporting as report_module
    import retro_lmi.verification as verify_module

    assert rl.verify is api.verify and rl.report is api.report
    assert not isinstance(rl.verify, types.ModuleType)
    assert list(inspect.signature(rl.verify).parameters)[:2] == ["network", "design_or_gains"]
    assert "gains" in inspect.signature(rl.report).parameters
    net = rl.load_example("path6")
    d = rl.design(net, "retrofit")
    v = rl.verify(net, d)
    assert v.verdict == verify_module.verify_gains(net, d.gains).verdict
    opts = report_module.ReportOptions(naive_budget_s=1.0, figure_budget_s=1.0)
    rep = rl.report(net, d, opts, path=tmp_path / "r.md")
    assert (tmp_path / "r.md").is_file()
    assert rep is not None
    from retro_lmi.timedomain.compare import compare_designs

    assert rl.compare_designs is compare_designs
