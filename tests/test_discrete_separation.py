"""The separation analysis on a discrete-time network: the two scalar subsystems of
tests/test_separation.py sampled at T = 0.1 s (zero-order hold). Every expected value is
a closed form of the difference equations computed here: powers of the island's modes
and the DC gain at z = 1 of a held step attack."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

import retro_lmi as rl
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.separation import island_modes, separation_report
from retro_lmi.timedomain.simulate import Simulator, disconnect

A1, B1, W1, A2, B2, W2, M12, M21 = -1.0, 2.0, 0.8, -1.5, 1.0, 0.6, 0.7, 0.9
T = 0.1
NET = rl.discretize(Network([Subsystem("s1", [[A1]], [[1.0]], [[W1]], [[1.0]], B=[[B1]]),
                             Subsystem("s2", [[A2]], [[1.0]], [[W2]], [[1.0]], B=[[B2]])],
                            {("s1", "s2"): [[M12]], ("s2", "s1"): [[M21]]}), T)
H1, H2 = -0.3, -0.2
GAINS = {"s1": np.array([[H1]]), "s2": np.array([[H2]])}
AD1 = float(np.exp(A1 * T))                      # the sampled island: x[k+1] = ad x + bd r
BD1 = float((np.exp(A1 * T) - 1.0) / A1 * B1)
T_CUT = 1.0


def test_sampled_model_is_the_closed_form() -> None:
    s1 = NET["s1"]
    assert NET.dt == T
    assert s1.A[0, 0] == pytest.approx(AD1, rel=1e-14)
    assert s1.B[0, 0] == pytest.approx(BD1, rel=1e-13)


@pytest.mark.parametrize("design", ["conventional", "retrofit"])
def test_separated_error_follows_the_island_modes(design: str) -> None:
    """After the cut, e_1[k] = e_1[k_c] (ad + h)^(k - k_c); retrofit also
    chi_1[k] = ad^m chi_c + e_c ((ad + h)^m - ad^m)."""
    sim = Simulator(NET, GAINS, design=design, dt=T)
    res = sim.run(4.0, x0=[1.0, -0.5], e0=[0.3, 0.2], events=[disconnect(["s1"], T_CUT)])
    e1 = res.x_hat[:, 0] - res.x[:, 0]
    after = res.t >= T_CUT - 1e-12
    k = int(np.flatnonzero(after)[0])
    m = np.round((res.t[after] - T_CUT) / T)
    assert abs(e1[k]) > 1e-3   # a nonzero error at the cut, so the check can fail
    assert_allclose(e1[after], e1[k] * (AD1 + H1) ** m, rtol=1e-9, atol=1e-13)
    E, closed = island_modes(NET, GAINS, "s1", design)  # type: ignore[arg-type]
    if design == "retrofit":
        assert res.chi is not None
        chi = res.chi[:, 0]
        want = AD1 ** m * chi[k] + e1[k] * ((AD1 + H1) ** m - AD1 ** m)
        assert_allclose(chi[after], want, rtol=1e-9, atol=1e-13)
        assert closed == pytest.approx(max(abs(AD1), abs(AD1 + H1)) - 1.0)
    else:
        assert closed == pytest.approx(abs(AD1 + H1) - 1.0)
    rep = separation_report(NET, GAINS, "s1:r[0]:step:1@0.5", [design], cut_at=T_CUT,
                            t_end=3.0, modes=["separate"])
    c = rep.case(design)
    assert c.subunit_abscissa == pytest.approx(closed, abs=1e-12)
    assert rep.settings["time_base"] == "discrete" and rep.settings["sample_period"] == T


@pytest.mark.parametrize("design", ["zero", "conventional", "retrofit"])
def test_continuing_attack_residual_tends_to_the_island_dc_gain_at_z_1(design: str) -> None:
    """e[k+1] = (ad + h) e[k] - bd a: eps = -e -> bd a / (1 - ad - h) (h = 0 for zero)."""
    amp = 3.0
    h = 0.0 if design == "zero" else H1
    island = BD1 * amp / (1.0 - AD1 - h)
    sim = Simulator(NET, None if design == "zero" else GAINS, design=design, dt=T)
    res = sim.run(30.0, attacks=[parse_attack(f"s1:r[0]:step:{amp}@0.5")],
                  events=[disconnect(["s1"], T_CUT)])
    assert res.residual[-1, 0] == pytest.approx(island, rel=1e-6)
    rep = separation_report(NET, GAINS, f"s1:r[0]:step:{amp}@0.5", [design], cut_at=T_CUT,
                            t_end=30.0, modes=["separate"])
    c = rep.case(design)
    assert c.island_dc_gain == pytest.approx([island / amp], rel=1e-9)
    assert c.attacked_final == pytest.approx(c.attacked_predicted, rel=1e-5)
    assert c.remaining == ("s2",)
    ad2 = float(np.exp(A2 * T))
    want = abs(ad2 + H2) - 1 if design == "conventional" else abs(ad2) - 1
    if design == "retrofit":
        want = max(abs(ad2), abs(ad2 + H2)) - 1
    assert c.remaining_abscissa == pytest.approx(want, abs=1e-12)
    assert c.remaining_stable is True
    json.dumps(rep.to_dict(), allow_nan=False)


def test_unchanged_observer_on_a_discrete_network() -> None:
    """Under "unchanged" the full network's observer keeps running: its growth is
    rho of the sampled full-network error matrix minus 1 (eq. 2: A_cl + H C)."""
    rep = separation_report(NET, GAINS, "s1:r[0]:step:1@0.5", ["conventional"],
                            cut_at=T_CUT, t_end=3.0, modes=["unchanged"])
    Acl = NET.subnetwork([0, 1]).A_cl
    full = float(np.max(np.abs(np.linalg.eigvals(Acl + np.diag([H1, H2]))))) - 1.0
    c = rep.case("conventional", "unchanged")
    assert c.remaining_abscissa == pytest.approx(full, abs=1e-12)
    assert c.subunit_abscissa is None


def test_every_time_domain_output_names_the_sample_period(tmp_path) -> None:
    """simulate --json, compare_designs, isolate and the separation report all say the
    time base and the period."""
    from cli_helpers import invoke

    from retro_lmi.io import write_system
    from retro_lmi.timedomain.compare import compare_designs
    from retro_lmi.timedomain.isolation import isolate

    cmp = compare_designs(NET, GAINS, ["retrofit"], attacks=[["s1:r[0]:step:1@0.5"]],
                          t_end=2.0).to_dict()
    assert cmp["time_base"] == "discrete" and cmp["sample_period"] == T == cmp["dt"]
    iso = isolate(NET, GAINS, ["retrofit"], t_end=2.0).to_dict()
    assert iso["settings"]["time_base"] == "discrete"
    assert iso["settings"]["sample_period"] == T
    write_system(tmp_path / "s.json", NET)
    rc, out, err = invoke("simulate", tmp_path / "s.json", "--design", "zero",
                          "--attack", "s1:r[0]:step:1@0.5", "--t-end", "2", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["time_base"] == "discrete" and doc["sample_period"] == T == doc["dt"]
