"""The normalisation gamma_i of the local tests (``gamma="network"`` / ``"local"``)
against closed forms, and the run settings recorded in the JSON.

Two scalar subsystems coupled both ways with gain ``k`` (``|k| < 1``), ``A_i = -1``,
``B_i = C_i = W_i = L_i = 1``, zero observer: the estimation error obeys
``e' = A_cl e - B a`` with ``A_cl = [[-1, k], [k, -1]]``, so the residual
``eps = -e`` settles at ``(-A_cl)^{-1} B a``, whose diagonal is ``1 / (1 - k^2)``: the
network DC gain of a reference attack on either subsystem to its own residual. Alone,
each subsystem's is ``1 / 1 = 1``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_helpers import invoke

import retro_lmi.io as rio
from retro_lmi.exceptions import BadInputError, InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack
from retro_lmi.timedomain.compare import compare_designs, normalisation
from retro_lmi.timedomain.isolation import isolate
from retro_lmi.timedomain.simulate import Simulator


def _two_way(k: float) -> Network:
    subs = [Subsystem(s, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]]) for s in "ab"]
    return Network(subs, {("b", "a"): [[k]], ("a", "b"): [[k]]}, name="two-way pair")


@pytest.mark.parametrize("k", [0.3, 0.8])
def test_network_and_local_gamma_closed_form(k: float) -> None:
    sim = Simulator(_two_way(k), None, design="zero")
    attack = Attack("b", "r", 0, "step", 1.0, start=1.0)
    net_g = normalisation(sim, attack, "network")
    loc_g = normalisation(sim, attack, "local")
    for sid in "ab":
        assert net_g[sid][0] == pytest.approx(1.0 / (1.0 - k * k), rel=1e-12)
        assert loc_g[sid][0] == pytest.approx(1.0, rel=1e-12)


def test_local_gamma_changes_the_detection_time_as_the_closed_form_says() -> None:
    """With a unit step on b at t_a = 1 and the zero observer, the normalised residual
    of b is eps_b(t) / gamma_b; eps_b(t) = [(-A_cl)^{-1} (I - exp(A_cl s)) B]_b with
    s = t - t_a. The crossing of 0.95 differs between the two normalisations; both
    times are found by bisection on the closed form and compared with the run."""
    k, dt = 0.5, 1e-3
    Acl = np.array([[-1.0, k], [k, -1.0]])
    from scipy.linalg import expm

    def eps_b(s: float) -> float:
        return float((np.linalg.solve(-Acl, (np.eye(2) - expm(Acl * s)) @ [0.0, 1.0]))[1])

    def crossing(gamma: float) -> float:
        lo, hi = 0.0, 30.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if eps_b(mid) / gamma < 0.95 else (lo, mid)
        return 1.0 + hi

    for mode, gamma in (("network", 1.0 / (1.0 - k * k)), ("local", 1.0)):
        cmp = compare_designs(_two_way(k), None, ["zero"], attacks=["b:r[0]:step:1@1"],
                              t_end=20.0, dt=dt, gamma=mode)
        row = cmp.rows[0]
        assert row.gamma["b"][0] == pytest.approx(gamma, rel=1e-12)
        # the run's crossing is interpolated between samples: within a step
        assert row.detection_time == pytest.approx(crossing(gamma), abs=dt)
        assert cmp.to_dict()["gamma"] == mode


def test_local_gamma_needs_a_locally_stable_observer() -> None:
    """A gain that stabilises the network but not Sigma_b alone (A_b + H_b C_b = +0.5)
    has no local DC gain: refused with a message; the network one exists. Couplings
    +2 (b to a) and -2 (a to b): the observer's error matrix [[-4, 2], [-2, 0.5]] has
    trace -3.5 and determinant 2, so it is stable; the plant's [[-1, 2], [-2, -1]]
    too."""
    subs = [Subsystem(s, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]]) for s in "ab"]
    net = Network(subs, {("a", "b"): [[2.0]], ("b", "a"): [[-2.0]]})
    gains = {"a": np.array([[-3.0]]), "b": np.array([[1.5]])}   # error matrix A + H C
    sim = Simulator(net, gains, design="eq2")
    attack = Attack("b", "r", 0, "step", 1.0, start=1.0)
    F = sim._topology(frozenset(net.ids)).F
    assert np.max(np.linalg.eigvals(F).real) < 0    # the network run is stable
    normalisation(sim, attack, "network")
    with pytest.raises(BadInputError, match="not stable"):
        normalisation(sim, attack, "local")


def test_bad_gamma_refused() -> None:
    with pytest.raises(InvalidOptionError, match="gamma 'global'"):
        compare_designs(_two_way(0.3), None, ["zero"], gamma="global")  # type: ignore[arg-type]


def test_settings_record_the_start_and_gamma(tmp_path) -> None:  # type: ignore[no-untyped-def]
    net = _two_way(0.3)
    system = tmp_path / "pair.json"
    rio.write_system(system, net)
    x0 = json.dumps({"a": [0.5]})
    rc, out, err = invoke("simulate", system, "--design", "zero", "--attack",
                          "b:r[0]:step:1@1", "--x0", x0, "--arm-after", "0.2", "--gamma",
                          "local", "--t-end", "3", "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["x0"] == {"a": [0.5], "b": [0.0]} and rep["e0"] == {"a": [0.0], "b": [0.0]}
    assert rep["arm_after"] == 0.2 and rep["gamma"] == "local"
    assert math.isclose(rep["designs"]["zero"]["gamma"]["b"][0], 1.0, rel_tol=1e-12)
    iso = isolate(net, None, ["zero"], t_end=3.0, x0={"a": [0.5]}, gamma="local")
    s = iso.to_dict()["settings"]
    assert s["x0"] == {"a": [0.5], "b": [0.0]} and s["gamma"] == "local"
    rc, _, err = invoke("isolate", system, "--design", "zero", "--gamma", "wide")
    assert rc == 2 and "--gamma 'wide'" in err and "Traceback" not in err


def test_local_gamma_refuses_what_it_cannot_normalise() -> None:
    """An attack on w reaches no residual of Sigma_i alone: local gamma would be 0 and
    the test could never alarm (found by review: it passed silently)."""
    from retro_lmi.generators import radial_feeder

    net = radial_feeder(3)
    sim = Simulator(net, None, design="zero")
    on_w = Attack("s2", "w", 0, "step", 1.0, start=1.0)
    with pytest.raises(InvalidOptionError, match="gamma='local' is undefined"):
        normalisation(sim, on_w, "local")
    assert any(np.any(g) for g in normalisation(sim, on_w, "network").values())
    with pytest.raises(InvalidOptionError, match="gamma 'Network'"):
        normalisation(sim, on_w, "Network")  # type: ignore[arg-type]


def test_dc_gain_cache_follows_the_observer_topology() -> None:
    """The DC-gain factorisation is cached per (plant, observer) topology, like the
    simulator's own caches: changing after_cut on a simulator gives the new gains."""
    from retro_lmi.generators import radial_feeder
    from retro_lmi.observers.designs import conventional_design
    from retro_lmi.timedomain.detect import residual_dc_gain

    net = radial_feeder(3)
    gains = conventional_design(net).gains
    a = Attack("s2", "r", 0, "step", 1.0, start=1.0)
    sim = Simulator(net, gains, design="conventional")
    before = residual_dc_gain(sim, a, connected=["s2", "s3"])
    sim.after_cut = "unchanged"
    after = residual_dc_gain(sim, a, connected=["s2", "s3"])
    fresh = residual_dc_gain(Simulator(net, gains, design="conventional",
                                       after_cut="unchanged"), a, connected=["s2", "s3"])
    for sid in net.ids:
        np.testing.assert_array_equal(after[sid], fresh[sid])
    assert any(not np.allclose(before[s], after[s]) for s in net.ids)


def test_far_refuses_events_and_multi_attack_isolation() -> None:
    """The Monte Carlo of far runs on the connected network with one attack: events
    (and so after_cut) and simultaneous attacks are refused, not ignored."""
    from retro_lmi.generators import radial_feeder
    from retro_lmi.timedomain.simulate import disconnect

    net = radial_feeder(3)
    kw = {"noise": {"y": 0.01}, "far": 10.0, "runs": 1, "calibration_seconds": 20.0,
          "t_end": 3.0}
    with pytest.raises(InvalidOptionError, match="far with events"):
        compare_designs(net, None, ["zero"], attacks=["s2:r[0]:step:1@1"],
                        events=[disconnect(["s1"], 1.5)], **kw)
    with pytest.raises(InvalidOptionError, match="far with auto_disconnect"):
        compare_designs(net, None, ["zero"], attacks=["s2:r[0]:step:1@1"],
                        auto_disconnect=True, **kw)
    with pytest.raises(InvalidOptionError, match="one attack per scenario"):
        isolate(net, None, ["zero"], attacks=[["s2:r[0]:step:1@1", "s1:r[0]:step:1@1"]],
                **kw)
