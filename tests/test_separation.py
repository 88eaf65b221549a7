"""Separation after disconnection (issue 14, item 4): the detection subunit of a cut
subsystem keeps monitoring its island (``after_cut="separate"``, the default), against a
detection unit left with the full network's couplings (``"unchanged"``).

Two scalar subsystems; every expected value is a closed form computed here by hand
(exponentials of the island's modes, DC gains from the raw numbers with numpy).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke
from numpy.testing import assert_allclose

import retro_lmi.io as rio
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.separation import island_modes, separation_report
from retro_lmi.timedomain.simulate import Simulator, disconnect
from retro_lmi.timedomain.simulate.joint import joint_matrices

# x_i' = a_i x_i + l_i v_i + b_i r_i, w_i = w_i x_i, y_i = x_i; v_1 = m12 w_2, v_2 = m21 w_1
A1, B1, W1, A2, B2, W2, M12, M21 = -1.0, 2.0, 0.8, -1.5, 1.0, 0.6, 0.7, 0.9
H1, H2 = -2.0, -1.0
NET = Network([Subsystem("s1", [[A1]], [[1.0]], [[W1]], [[1.0]], B=[[B1]]),
               Subsystem("s2", [[A2]], [[1.0]], [[W2]], [[1.0]], B=[[B2]])],
              {("s1", "s2"): [[M12]], ("s2", "s1"): [[M21]]})
GAINS = {"s1": np.array([[H1]]), "s2": np.array([[H2]])}
T_CUT = 1.0


def _sim(design: str, after_cut: str = "separate", dt: float = 0.01) -> Simulator:
    return Simulator(NET, None if design == "zero" else GAINS, design=design, dt=dt,
                     after_cut=after_cut)  # type: ignore[arg-type]


def _full_gamma(design: str) -> float:
    """DC gain of a unit step on r_1 to eps_1 on the connected network, by hand."""
    Acl = np.array([[A1, M12 * W2], [M21 * W1, A2]])
    b = np.array([B1, 0.0])
    H = np.zeros((2, 2)) if design == "zero" else np.diag([H1, H2])
    if design == "retrofit":   # (e - chi, chi): e~' = Acl e~ - b a, chi' = H e~ + (A + H) chi
        et = np.linalg.solve(Acl, b)
        chi = -np.linalg.solve(np.diag([A1, A2]) + H, H @ et)
        return float(abs(et[0] + chi[0]))
    return float(abs(np.linalg.solve(Acl + H, b)[0]))   # e' = (Acl + H) e - b a, eps = -e


@pytest.mark.parametrize("design", ["conventional", "retrofit"])
def test_separated_error_decays_as_the_island_modes(design: str) -> None:
    """(a) After the cut, e_1 = e_1(t_c) exp((a_1 + h_1) tau); retrofit: also
    chi_1 = exp(a_1 tau) chi_c + e_c (exp((a_1 + h_1) tau) - exp(a_1 tau))."""
    res = _sim(design).run(4.0, x0=[1.0, -0.5], e0=[0.3, 0.2],
                           events=[disconnect(["s1"], T_CUT)])
    e1 = res.x_hat[:, 0] - res.x[:, 0]
    after = res.t >= T_CUT - 1e-12
    k = int(np.flatnonzero(after)[0])
    tau = res.t[after] - T_CUT
    assert abs(e1[k]) > 0.01   # a nonzero error at the cut, so the check can fail
    assert_allclose(e1[after], e1[k] * np.exp((A1 + H1) * tau), rtol=1e-9, atol=1e-13)
    E, closed = island_modes(NET, GAINS, "s1", design)  # type: ignore[arg-type]
    if design == "retrofit":
        assert res.chi is not None
        chi = res.chi[:, 0]
        want = np.exp(A1 * tau) * chi[k] + e1[k] * (np.exp((A1 + H1) * tau)
                                                     - np.exp(A1 * tau))
        assert_allclose(chi[after], want, rtol=1e-9, atol=1e-13)
        assert sorted(np.linalg.eigvals(E).real) == pytest.approx([A1 + H1, A1])
        assert closed == pytest.approx(A1)
    else:
        assert E.tolist() == [[A1 + H1]] and closed == A1 + H1
    rep = separation_report(NET, GAINS, "s1:r[0]:step:1@0.5", [design], cut_at=T_CUT,
                            t_end=3.0, modes=["separate"])
    assert rep.case(design).subunit_abscissa == pytest.approx(closed, abs=1e-12)


@pytest.mark.parametrize("design", ["zero", "conventional", "retrofit"])
def test_continuing_attack_residual_tends_to_the_island_dc_gain(design: str) -> None:
    """(b) eps_1 -> -c b amp / (a + h c) after separation (h = 0 for zero), and the
    test stays above the threshold exactly when that prediction says so."""
    amp = 3.0
    h = 0.0 if design == "zero" else H1
    island = -B1 * amp / (A1 + h)          # c = 1: eps_ss = -c b amp / (a + h c)
    res = _sim(design).run(14.0, attacks=[parse_attack(f"s1:r[0]:step:{amp}@0.5")],
                           events=[disconnect(["s1"], T_CUT)])
    assert res.residual[-1, 0] == pytest.approx(island, rel=1e-5)
    gamma = _full_gamma(design)
    predicted = abs(island) / amp / gamma
    for cut_at, thr in ((T_CUT, 0.95), (None, 0.5), (None, 0.95)):
        rep = separation_report(NET, GAINS, f"s1:r[0]:step:{amp}@0.5", [design],
                                cut_at=cut_at, t_end=14.0, threshold=thr,
                                modes=["separate"])
        c = rep.case(design)
        if c.cut_time is None:   # at 0.95 the healthy s2 alarms first and is cut
            assert (cut_at, thr) == (None, 0.95) and c.wrong_cuts == ["s2"]
            assert c.attacked_predicted is None and c.still_detects is None
            continue
        assert c.attacked_predicted == pytest.approx(predicted, rel=1e-9)
        assert c.island_dc_gain == pytest.approx([island / amp], rel=1e-9)
        assert c.attacked_final == pytest.approx(predicted, rel=1e-4)
        assert c.remaining == ("s2",)
        # zero: a_2; eq. 2: a_2 + h_2; retrofit: max(a_2, a_2 + h_2) = a_2
        want = A2 + H2 if design == "conventional" else A2
        assert c.remaining_abscissa == pytest.approx(want, abs=1e-12)
        if cut_at is None:   # cut at its alarm, and the island keeps it above
            assert predicted > thr and c.still_detects is True
        elif predicted < thr:   # the island's DC gain is too small: the test drops out
            assert c.attacked_final is not None and c.attacked_final < thr
            assert c.still_detects is False
    json.dumps(rep.to_dict(), allow_nan=False)


def test_retrofit_remaining_modes() -> None:
    """(b) retrofit's remaining observer on {s2}: spec A_2 U spec(A_2 + H_2)."""
    rep = separation_report(NET, GAINS, "s1:r[0]:step:1@0.5", ["retrofit"], cut_at=T_CUT,
                            t_end=3.0)
    assert rep.case("retrofit").remaining_abscissa == pytest.approx(max(A2, A2 + H2))
    assert rep.case("retrofit").remaining_stable is True
    # unchanged: the full network's observer keeps running (its abscissa, by hand)
    Acl = np.array([[A1, M12 * W2], [M21 * W1, A2]])
    full = max(np.linalg.eigvals(Acl).real.max(), A1 + H1, A2 + H2)
    assert rep.case("retrofit", "unchanged").remaining_abscissa == pytest.approx(full)
    assert rep.case("retrofit", "unchanged").subunit_abscissa is None


@pytest.mark.parametrize("design", ["conventional", "retrofit"])
def test_unchanged_moves_the_healthy_residuals(design: str) -> None:
    """(c) Zero initial error, no attack: under separate every residual stays zero
    through the cut; under unchanged the observers' model no longer matches the cut
    plant and the healthy s2's residual moves (equal before the cut)."""
    ev = [disconnect(["s1"], T_CUT)]
    sep = _sim(design).run(4.0, x0=[1.0, -0.5], e0=[0.0, 0.0], events=ev)
    unc = _sim(design, "unchanged").run(4.0, x0=[1.0, -0.5], e0=[0.0, 0.0], events=ev)
    assert np.max(np.abs(sep.residual)) < 1e-13
    before = sep.t < T_CUT - 1e-12
    assert np.array_equal(sep.residual[before], unc.residual[before])
    assert np.max(np.abs(unc.residual[~before, 1])) > 1e-2
    # no cut: the two modes are the same system, bit for bit
    a = _sim(design).run(2.0, x0=[1.0, -0.5], e0=[0.3, 0.0])
    b = _sim(design, "unchanged").run(2.0, x0=[1.0, -0.5], e0=[0.3, 0.0])
    assert np.array_equal(a.residual, b.residual) and np.array_equal(a.x_hat, b.x_hat)


# residual[k, i] for k in (10, 30, 80), i in (0, 1), computed with the code before the
# option existed (commit cdb6427), x0 = [1, -0.5], e0 = [0.3, 0.2], s1:r[0] step at 0.5,
# s1 cut at 1, dt = 0.05
BEFORE = {
    "conventional": ["-0x1.49b33facf0438p-4", "-0x1.647d0d019fa06p-4",
                     "0x1.422fd124a81c7p-1", "0x1.96701c73d7ea0p-7",
                     "0x1.55529f546080cp-1", "0x1.91b85fe1cdf00p-16"],
    "retrofit": ["-0x1.5f63091e8bcf8p-4", "-0x1.b7d7ed0792e15p-4", "0x1.4140a495429f0p-1",
                 "0x1.65991afb259f0p-7", "0x1.55527d770cb98p-1", "0x1.61727f4910a00p-16"],
    "zero": ["-0x1.b075a5311c06cp-3", "-0x1.41b1f3d766836p-3", "0x1.2d8e4de1def30p+0",
             "0x1.16317ac824c40p-10", "0x1.eeb9c71b0fae0p+0", "0x1.a2b7f93815500p-16"],
}


@pytest.mark.parametrize("design", ["zero", "conventional", "retrofit"])
def test_default_is_separate_and_unchanged_from_before(design: str) -> None:
    """(d) The default reproduces the trajectories of the code before the option."""
    kw = dict(x0=[1.0, -0.5], e0=[0.3, 0.2], attacks=[parse_attack("s1:r[0]:step:1@0.5")],
              events=[disconnect(["s1"], 1.0)])
    d = Simulator(NET, None if design == "zero" else GAINS, design=design,  # type: ignore
                  dt=0.05).run(4.0, **kw)  # type: ignore[arg-type]
    s = _sim(design, "separate", dt=0.05).run(4.0, **kw)  # type: ignore[arg-type]
    assert np.array_equal(d.residual, s.residual) and np.array_equal(d.x_hat, s.x_hat)
    got = [d.residual[k, i] for k in (10, 30, 80) for i in (0, 1)]
    # equal to the last bits on this machine; rtol 1e-12 leaves room for a change of
    # the discretisation's rounding, not for a change of behaviour
    assert_allclose(got, [float.fromhex(v) for v in BEFORE[design]], rtol=1e-12, atol=0)
    # joint_matrices without an observer topology is the plant's topology
    kind = "eq2" if design != "retrofit" else "retrofit"
    old = joint_matrices(NET, frozenset({"s2"}), GAINS, kind)  # type: ignore[arg-type]
    new = joint_matrices(NET, frozenset({"s2"}), GAINS, kind,  # type: ignore[arg-type]
                         observer_connected=frozenset({"s2"}))
    assert np.array_equal(old.F, new.F)
    unc = joint_matrices(NET, frozenset({"s2"}), GAINS, kind,  # type: ignore[arg-type]
                         observer_connected=frozenset({"s1", "s2"}))
    n = 2
    assert np.array_equal(unc.F[:n, :n], old.F[:n, :n])   # the plant is the cut one
    assert not np.array_equal(unc.F[n:, n:], old.F[n:, n:])


def test_bad_options() -> None:
    with pytest.raises(InvalidOptionError, match="after_cut"):
        Simulator(NET, GAINS, after_cut="keep")  # type: ignore[arg-type]
    with pytest.raises(InvalidOptionError, match="step"):
        separation_report(NET, GAINS, "s1:r[0]:ramp:1@0.5", ["zero"])
    with pytest.raises(InvalidOptionError, match="cut_at"):
        separation_report(NET, GAINS, "s1:r[0]:step:1@0.5", ["zero"], cut_at=20.0)


def test_cli_after_cut(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """(e) --after-cut in simulate and isolate, recorded in the JSON."""
    system, gains = tmp_path / "s.json", tmp_path / "g.json"
    rio.write_system(system, NET)
    rio.write_gains(gains, GAINS)
    base = ["simulate", system, gains, "--design", "conventional", "--attack",
            "s1:r[0]:step:1@0.5", "--disconnect", "s1@1", "--t-end", "3", "--json"]
    out = {}
    for mode in (None, "separate", "unchanged"):
        rc, stdout, err = invoke(*base, *([] if mode is None else ["--after-cut", mode]))
        assert rc == 0, err
        out[mode] = json.loads(stdout)
    assert out[None]["after_cut"] == "separate" and out["unchanged"]["after_cut"] == "unchanged"
    assert out[None]["designs"] == out["separate"]["designs"]
    f_sep = out["separate"]["designs"]["conventional"]["residual_final"]["s2"][0]
    f_unc = out["unchanged"]["designs"]["conventional"]["residual_final"]["s2"][0]
    assert not math.isclose(f_sep, f_unc, rel_tol=1e-6)
    # against the library
    res = _sim("conventional", "unchanged").run(
        3.0, attacks=[parse_attack("s1:r[0]:step:1@0.5")], events=[disconnect(["s1"], 1.0)])
    assert f_unc == pytest.approx(res.residual[-1, 1], rel=1e-12)
    assert_bad_input(*invoke(*base, "--after-cut", "keep"))
    rc, stdout, err = invoke("isolate", system, gains, "--design", "zero", "--t-end", "8",
                             "--auto-disconnect", "--after-cut", "unchanged", "--json")
    assert rc in (0, 1, 3), err
    assert json.loads(stdout)["settings"]["after_cut"] == "unchanged"
