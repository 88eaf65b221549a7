"""Discrete-time networks (issue 23): the time base, Assumption 1 as spectral radius
< 1 - margin on every route, exact Schur stability, sampling a continuous network,
DARE gains, the discrete retrofit spectrum theorem, simulation by the difference
equations, and the command line.

Every expected value is computed independently here: spectral radii of every subset by
numpy enumeration, the zero-order hold by the augmented matrix exponential (Van Loan)
and by python-control, the DARE gain by ``control.dlqe``, the simulated states by a
plain loop over the difference equations.
"""

from __future__ import annotations

import itertools
import json
import math
import warnings
from typing import Any

import control
import numpy as np
import pytest
import scipy.linalg as sla
from cli_helpers import assert_bad_input, invoke

import retro_lmi as rl
from retro_lmi.exact import exact_schur_stability, fmpq_matrix
from retro_lmi.exceptions import BadInputError, FormatError, InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.io import read_system, system_from_dict, system_to_dict, write_system
from retro_lmi.numerics import STABLE, UNSTABLE, radius_bounds
from retro_lmi.observers.realize import error_matrix
from retro_lmi.observers.riccati import dare_gain
from retro_lmi.system import Network, SamplingWarning, Subsystem, discretize
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.simulate import disconnect, simulate


def _random_discrete(seed: int, N: int = 5, loops: bool = False, dt: float = 0.05
                     ) -> Network:
    """Eigenvalues of the subsystems spread over (-1.05, 0.98): many with negative real
    part, some unstable, several near the unit circle; weak random couplings."""
    rng = np.random.default_rng(seed)
    subs = []
    for k in range(N):
        n = int(rng.integers(1, 3))
        A = np.diag(rng.uniform(-1.05, 0.98, n)) + np.triu(rng.standard_normal((n, n)) * 0.1, 1)
        subs.append(Subsystem(f"s{k}", A, rng.standard_normal((n, 1)) * 0.3,
                              rng.standard_normal((1, n)) * 0.3, np.eye(1, n),
                              Z=[[rng.standard_normal() * 0.3]] if loops else None))
    cpl = {(f"s{i}", f"s{j}"): [[rng.standard_normal() * 0.3]]
           for i in range(N) for j in range(N) if i != j and rng.random() < 0.4}
    return Network(subs, cpl, dt=dt)


def _enumerated(net: Network, margin: float = 0.0) -> tuple[bool, float]:
    """Every subset's spectral radius by numpy: (all < 1 - margin, worst rho - 1)."""
    worst = -math.inf
    for r in range(1, net.N + 1):
        for S in itertools.combinations(range(net.N), r):
            rho = float(np.max(np.abs(np.linalg.eigvals(net.subnetwork(list(S)).A_cl))))
            worst = max(worst, rho - 1.0)
    return worst < -margin, worst


# ------------------------------------------------------------------ model and format
def test_time_base_round_trip_and_refusals(tmp_path):
    net = _random_discrete(0)
    d = system_to_dict(net)
    assert d["dt"] == 0.05
    back = system_from_dict(d)
    assert back.dt == 0.05 and back.is_discrete and all(s.dt == 0.05 for s in back.subsystems)
    path = tmp_path / "d.json"
    write_system(path, net)
    assert read_system(path).dt == 0.05
    cont = system_to_dict(radial_feeder(2))
    assert "dt" not in cont and system_from_dict(cont).dt is None
    assert system_from_dict({**cont, "dt": None}).dt is None
    for bad in (0, -0.1, True, "0.1", math.inf):
        with pytest.raises(FormatError, match="'dt'"):
            system_from_dict({**cont, "dt": bad})
    with pytest.raises(FormatError, match="unknown top-level key.*Dt"):
        system_from_dict({**cont, "Dt": 0.1})     # a misspelt dt is not ignored


def test_mixed_time_bases_are_refused_naming_the_subsystems():
    a = Subsystem("a", [[0.5]], [[1.0]], [[1.0]], [[1.0]], dt=0.1)
    b = Subsystem("b", [[0.5]], [[1.0]], [[1.0]], [[1.0]], dt=0.2)
    c = Subsystem("c", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], dt=0)
    with pytest.raises(BadInputError, match=r"mixed time bases.*dt = 0.1 s: a.*dt = 0.2 s: b"):
        Network([a, b])
    with pytest.raises(BadInputError, match=r"continuous: c"):
        Network([a, c])
    with pytest.raises(BadInputError, match="the network"):
        Network([c], dt=0.1)
    # unspecified subsystems take the network's period, and keep it in sub-networks
    u = Subsystem("u", [[0.5]], [[1.0]], [[1.0]], [[1.0]])
    net = Network([a, u], {("a", "u"): [[0.1]]})
    assert net.dt == 0.1 and net.restrict(["u"]).dt == 0.1
    with pytest.raises(BadInputError, match="sampling period"):
        Subsystem("x", [[0.5]], [[1.0]], [[1.0]], [[1.0]], dt=True)


def test_statespace_carries_the_time_base():
    g = control.ss([[0.5]], [[1.0, 2.0]], [[1.0], [3.0]], [[0.0, 0.0], [0.0, 0.5]], 0.1)
    s = Subsystem.from_statespace("s", g, n_v=1, n_w=1)
    assert s.dt == 0.1
    back = s.to_statespace()
    assert back.dt == 0.1
    np.testing.assert_array_equal(back.A, [[0.5]])
    tf = control.tf([1.0], [1.0, -0.5], 0.2)
    t = Subsystem.from_statespace("t", tf, n_v=0, n_w=0)
    assert t.dt == 0.2 and abs(t.A[0, 0] - 0.5) < 1e-14
    with pytest.raises(BadInputError, match="sampling period"):
        Subsystem.from_statespace("u", control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], True),
                                  n_v=0, n_w=0)
    net = _random_discrete(1, N=3)
    assert net.to_statespace().dt == 0.05
    with pytest.raises(BadInputError, match="mixed time bases"):
        Network([s, Subsystem.from_statespace("c", control.ss([[-1.0]], [[1.0]], [[1.0]],
                                                                   [[0.0]]), 1, 0)])


# ------------------------------------------------------------------ Assumption 1
@pytest.mark.parametrize("seed", range(24))
def test_every_route_agrees_with_the_enumeration(seed):
    net = _random_discrete(seed, loops=seed % 3 == 0)
    holds, worst = _enumerated(net)
    for method in ("exact", "brute", "auto", "search", "certificate"):
        rep = rl.check(net, method)
        assert rep.time_base == "discrete" and rep.dt == 0.05
        if method == "certificate" and rep.verdict == "undecided":
            continue   # a certificate may not exist; it must never be wrong
        assert rep.holds == holds, (method, rep.verdict, worst)
    exact = rl.check(net, "exact")
    if holds:  # the exact route reports the worst rho - 1 of the enumeration
        assert abs(exact.worst_abscissa - worst) < 1e-9


def test_negative_real_part_outside_the_unit_circle_fails_on_every_route():
    """rho = 1.5 with eigenvalue -1.5: Hurwitz in continuous time, unstable here. A
    continuous Lyapunov certificate would call it stable."""
    s = [Subsystem("a", [[-1.5]], [[0.1]], [[1.0]], [[1.0]]),
         Subsystem("b", [[-0.2]], [[0.1]], [[1.0]], [[1.0]])]
    net = Network(s, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]}, dt=0.1)
    for method in ("exact", "brute", "auto", "search", "certificate"):
        assert rl.check(net, method).verdict == "fails", method


def test_margin_is_a_contraction_requirement():
    s = [Subsystem(k, [[0.9]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[0.05]], ("b", "a"): [[0.05]]}, dt=0.1)
    # rho of the pair is 0.95, of each alone 0.9
    assert rl.check(net, "exact", margin=0.04).holds
    assert not rl.check(net, "exact", margin=0.06).holds
    cert = rl.check(net, "certificate")
    assert cert.holds and abs(cert.certified_margin - 0.05) < 5e-3


def test_small_period_gives_the_continuous_answer():
    """ZOH at a small period maps a continuous eigenvalue lambda to about
    exp(lambda T): where the continuous margin is clear the verdicts agree."""
    stable = radial_feeder(4)
    assert rl.check(stable).holds
    assert rl.check(discretize(stable, 1e-3)).holds
    fragile = rl.load_example("fragile3")
    want = rl.check(fragile).holds
    assert rl.check(discretize(fragile, 1e-3)).holds == want


def test_radius_enclosures_contain_the_spectral_radius():
    rng = np.random.default_rng(3)
    stack = rng.standard_normal((300, 6, 6)) * 0.35
    b = radius_bounds(stack)
    rho = np.abs(np.linalg.eigvals(stack)).max(axis=-1) - 1.0
    assert np.all((b.lower <= rho + 1e-12) & (rho <= b.upper + 1e-12))
    code = b.classify()
    assert np.all(code[rho < -1e-6] != UNSTABLE) and np.all(code[rho > 1e-6] != STABLE)
    # a Jordan block strictly inside the disk, a rotation just outside
    c, s = 1.001 * math.cos(1.0), 1.001 * math.sin(1.0)
    b = radius_bounds(np.stack([[[0.999, 1.0], [0.0, 0.999]], [[c, -s], [s, c]]]))
    assert b.classify().tolist() == [STABLE, UNSTABLE]


def test_exact_schur_stability_against_numpy_and_on_the_circle():
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(1, 6))
        A = rng.standard_normal((n, n)) * rng.uniform(0.1, 0.6)
        margin = float(rng.choice([0.0, 0.05, 0.2]))
        rho = float(np.abs(np.linalg.eigvals(A)).max())
        if abs(rho - (1 - margin)) < 1e-6:
            continue
        assert exact_schur_stability(fmpq_matrix(A), margin) == (
            STABLE if rho < 1 - margin else UNSTABLE)
    on_circle = [np.array([[0.0, -1.0], [1.0, 0.0]]), np.array([[-1.0]]),
                 np.array([[0.6, -0.8], [0.8, 0.6]])]   # |lambda| = 1 exactly
    for A in on_circle:
        assert exact_schur_stability(fmpq_matrix(A)) == UNSTABLE
    J = fmpq_matrix(np.array([[1 - 2.0**-10, 1.0], [0.0, 1 - 2.0**-10]]))
    assert exact_schur_stability(J) == STABLE
    assert exact_schur_stability(J, 2.0**-10) == UNSTABLE


# ------------------------------------------------------------------ discretize
def _van_loan(A, B, T):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * T, B * T
    E = sla.expm(M)
    return E[:n, :n], E[:n, n:]


def test_zoh_per_subsystem_against_van_loan_and_python_control():
    net = radial_feeder(3)
    T = 0.07
    d = discretize(net, T)
    assert d.dt == T and d.couplings.keys() == net.couplings.keys()
    for s, sd in zip(net.subsystems, d.subsystems, strict=True):
        Ad, Bd = _van_loan(s.A, np.hstack([s.L, s.B]), T)
        np.testing.assert_allclose(sd.A, Ad, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.hstack([sd.L, sd.B]), Bd, rtol=1e-12, atol=1e-14)
        for k in ("W", "C", "Z", "U", "E", "D"):
            np.testing.assert_array_equal(getattr(sd, k), getattr(s, k))
        c = control.c2d(s.to_statespace(), T, method="zoh")
        np.testing.assert_allclose(sd.A, c.A, rtol=1e-12, atol=1e-14)


def test_tustin_against_python_control_and_the_scalar_closed_form():
    net = radial_feeder(2)
    T = 0.2
    d = discretize(net, T, "tustin")
    for s, sd in zip(net.subsystems, d.subsystems, strict=True):
        c = control.c2d(s.to_statespace(), T, method="tustin")
        np.testing.assert_allclose(sd.A, c.A, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.vstack([sd.W, sd.C]), c.C, rtol=1e-12, atol=1e-14)
    a = -3.0
    sc = Network([Subsystem("x", [[a]], [[0.0]], [[0.0]], [[1.0]])])
    assert abs(discretize(sc, T, "tustin")[0].A[0, 0] - (1 + a * T / 2) / (1 - a * T / 2)) \
        < 1e-15
    assert abs(discretize(sc, T)[0].A[0, 0] - math.exp(a * T)) < 1e-15


def test_discretize_notes_fast_subsystems_and_refuses_bad_periods():
    with pytest.warns(SamplingWarning, match=r"s1 \(\|lambda\| T = "):
        discretize(radial_feeder(2), 50.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplingWarning)
        discretize(radial_feeder(2), 0.01)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(InvalidOptionError, match="dt"):
            discretize(radial_feeder(2), bad)
    with pytest.raises(InvalidOptionError, match="already discrete"):
        discretize(discretize(radial_feeder(2), 0.1), 0.1)
    with pytest.raises(InvalidOptionError, match="method"):
        discretize(radial_feeder(2), 0.1, "euler")  # type: ignore[arg-type]


# ------------------------------------------------------------------ designs
def test_dare_gains_equal_dlqe():
    rng = np.random.default_rng(11)
    for _ in range(30):
        n, l_ = int(rng.integers(1, 5)), int(rng.integers(1, 3))
        A = rng.standard_normal((n, n)) * 0.8
        C = rng.standard_normal((l_, n))
        Q, R = np.eye(n) * rng.uniform(0.5, 2), np.eye(l_) * rng.uniform(0.5, 2)
        g = dare_gain(A, C, Q=Q, R=R)
        L, _, _ = control.dlqe(A, np.eye(n), C, Q, R)
        np.testing.assert_allclose(g.H, -np.asarray(L), rtol=1e-10, atol=1e-10)
        assert np.max(np.abs(np.linalg.eigvals(A + g.H @ C))) < 1


@pytest.mark.parametrize("T", [0.001, 0.01, 0.1, 0.5])
def test_discrete_retrofit_spectrum_theorem_on_every_subnetwork(T):
    """spec(error dynamics of eq. 6 on Sigma_S) = spec A_cl(S) U spec(A_i + H_i C_i),
    i in S, for the sampled CIGRE feeder and every sub-network S."""
    net = discretize(rl.cigre_lv_five().network, T)
    design = rl.design(net, "retrofit")
    H = design.gains
    for r in range(1, net.N + 1):
        for S in itertools.combinations(net.ids, r):
            got = np.sort_complex(np.linalg.eigvals(error_matrix(net, H, S, kind="retrofit")))
            parts = [np.linalg.eigvals(net.subnetwork([net.index[k] for k in S]).A_cl)]
            parts += [np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C) for k in S]
            want = np.sort_complex(np.concatenate(parts))
            np.testing.assert_allclose(got, want, atol=1e-8)
    v = rl.verify(net, design)
    assert v.passed and v.results["retrofit"].worst_abscissa < 0


@pytest.mark.parametrize("seed", range(4))
def test_discrete_lmi_designs_against_the_enumeration(seed):
    """The eq. 2 LMIs in Stein form: the conventional gains make the full network's
    error dynamics contract at the certified margin, the naive ones every sub-network
    (numpy spectral radii of A_cl(S) + H_S C_cl(S) on every subset)."""
    rng = np.random.default_rng(seed)
    subs = [Subsystem(f"s{k}", np.diag(rng.uniform(0.3, 1.1, 2)) + np.triu(
        rng.standard_normal((2, 2)) * 0.2, 1), rng.standard_normal((2, 1)) * 0.2,
        rng.standard_normal((1, 2)) * 0.2, rng.standard_normal((1, 2))) for k in range(4)]
    cpl = {(f"s{i}", f"s{j}"): [[rng.standard_normal() * 0.3]] for i in range(4)
           for j in range(4) if i != j and rng.random() < 0.5}
    net = Network(subs, cpl, dt=0.1)

    def rho(gains, S):
        sub = net.subnetwork(list(S))
        H = sla.block_diag(*[np.asarray(gains[net.ids[k]]) for k in S])
        return float(np.max(np.abs(np.linalg.eigvals(sub.A_cl + H @ sub.C_cl))))

    conv = rl.design(net, "conventional")
    assert rho(conv.gains, range(net.N)) < 1.0
    naive = rl.design(net, "naive")
    for r in range(1, net.N + 1):
        for S in itertools.combinations(range(net.N), r):
            assert rho(naive.gains, S) < 1.0, S
    # verify (eq. 2 with the naive gains, every sub-network): stable, as enumerated; the
    # plant itself is not (some A_i has rho > 1), so the zero design is unstable
    v = rl.verify(net, naive)
    assert v.results["conventional"].status == "stable"
    assert (v.results["zero"].status == "stable") == all(
        rho({k: np.zeros((2, 1)) for k in net.ids}, S) < 1
        for r in range(1, net.N + 1) for S in itertools.combinations(range(net.N), r))


def test_continuous_only_options_are_refused_on_a_discrete_network():
    net = discretize(radial_feeder(3), 0.05)
    with pytest.raises(InvalidOptionError, match="discrete Riccati"):
        rl.design(net, "retrofit", decay=0.5)


# ------------------------------------------------------------------ simulation
def test_simulation_is_the_difference_equations():
    net = discretize(rl.load_example("path6"), 0.05)
    a = parse_attack("s4:r[0]:step:1@1.02")           # starts between two samples
    res = simulate(net, None, 3.0, design="zero", attacks=[a])
    assert res.sample_period == 0.05
    np.testing.assert_allclose(res.t, np.arange(61) * 0.05, rtol=0, atol=1e-12)
    sys = net.to_statespace()
    col = list(sys.input_labels).index("r[s4][0]")
    x = np.zeros(sys.A.shape[0])
    for k in range(res.t.size):
        np.testing.assert_allclose(res.x[k], x, rtol=1e-12, atol=1e-12)
        r = np.zeros(sys.B.shape[1])
        r[col] = 1.0 if res.t[k] >= 1.02 - 1e-9 else 0.0   # the sample held over a step
        x = sys.A @ x + sys.B @ r
    # first alarm at a sample, never between two
    cmp = rl.compare_designs(net, None, "zero", ["s4:r[0]:step:1@1"], t_end=10.0)
    t_alarm = cmp.rows[0].detections["s4"].time
    assert abs(t_alarm / 0.05 - round(t_alarm / 0.05)) < 1e-9


def test_simulation_refuses_steps_and_events_off_the_samples():
    net = discretize(radial_feeder(2), 0.05)
    with pytest.raises(InvalidOptionError, match="sampling period"):
        simulate(net, None, 1.0, design="zero", dt=0.01)
    with pytest.raises(InvalidOptionError, match="not a sample instant"):
        simulate(net, None, 1.0, design="zero", events=[disconnect("s2", 0.33)])
    res = simulate(net, None, 1.0, design="zero", events=[disconnect("s2", 0.35)])
    assert res.topology[-1][0] == pytest.approx(0.35)


# ------------------------------------------------------------------ command line
def test_cli_discretize_check_and_bad_input(tmp_path):
    src = tmp_path / "c.json"
    write_system(src, radial_feeder(3))
    out = tmp_path / "d.json"
    rc, stdout, _ = invoke("discretize", str(src), "--dt", "0.05", "-o", str(out), "--json")
    assert rc == 0, stdout
    assert json.loads(stdout)["dt"] == 0.05 and read_system(out).dt == 0.05
    rc, stdout, _ = invoke("check", str(out), "--json")
    d = json.loads(stdout)
    assert rc == 0 and d["time_base"] == "discrete" and d["dt"] == 0.05
    rc, stdout, _ = invoke("check", str(src), "--json")
    assert json.loads(stdout)["time_base"] == "continuous"
    # bad input: one line, exit 2
    assert "already discrete" in assert_bad_input(
        *invoke("discretize", str(out), "--dt", "0.1", "-o", str(tmp_path / "x.json")))
    assert "--dt" in assert_bad_input(
        *invoke("discretize", str(src), "--dt", "0", "-o", str(tmp_path / "x.json")))
    assert "disk inside the unit disk" in assert_bad_input(
        *invoke("design", str(out), "--method", "retrofit", "--decay", "0.5"))
    assert "sampling period" in assert_bad_input(
        *invoke("simulate", str(out), "--design", "zero", "--attack", "s1:r[0]:step:1@1",
                "--dt", "0.01"))
    mixed = system_to_dict(read_system(out))
    mixed["dt"] = 0.1
    bad = tmp_path / "mixed.json"
    bad.write_text(json.dumps({**mixed, "dT": 1}))
    assert "unknown top-level key" in assert_bad_input(*invoke("check", str(bad)))


# ------------------------------------------------------------------ evidence and audit
def test_discrete_certificates_are_audited_exactly(tmp_path):
    """The second program re-checks discrete evidence: enumeration blocks by the exact
    Schur test, the Stein inequality exactly, a witness of rho >= 1; a continuous kind
    of evidence on a discrete system (or a Stein one on a continuous system) is invalid."""
    from retro_lmi.auditor import audit

    s = [Subsystem(k, [[-0.9]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[0.05]], ("b", "a"): [[0.05]]}, dt=0.1)
    sysd = system_to_dict(net)
    for method, kind in (("exact", "enumeration"), ("certificate", "stein")):
        path = tmp_path / f"{method}.json"
        assert rl.check(net, method, certificate=path).holds
        res = audit(sysd, path)
        assert res.status == "valid" and res.parts[0]["kind"] == kind, res
    cert = json.loads((tmp_path / "certificate.json").read_text())
    forged = json.loads(json.dumps(cert))
    forged["parts"][0]["evidence"]["kind"] = "lyapunov"
    assert audit(sysd, forged).status == "invalid"
    wrong = json.loads(json.dumps(cert))
    P = wrong["parts"][0]["evidence"]["P"]
    P[next(iter(P))] = [[1e-9]]           # P_a tiny: P - Ad^T P Ad is not positive
    assert audit(sysd, wrong).status == "invalid"
    # rho = 1.5 with a negative eigenvalue: the witness is checked by the Schur test
    s2 = [Subsystem("a", [[-1.5]], [[0.1]], [[1.0]], [[1.0]]),
          Subsystem("b", [[-0.2]], [[0.1]], [[1.0]], [[1.0]])]
    bad = Network(s2, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]}, dt=0.1)
    path = tmp_path / "fails.json"
    assert rl.check(bad, "exact", certificate=path).verdict == "fails"
    res = audit(system_to_dict(bad), path)
    assert res.status == "valid" and res.verdict == "fails"
    write_system(tmp_path / "bad.json", bad)
    rc, _, _ = invoke("audit", str(tmp_path / "bad.json"), str(path))
    assert rc == 0
    # the audit reads the system as the package does: a misspelt "dt" is refused
    from retro_lmi.auditor import AuditInputError

    with pytest.raises(AuditInputError, match="unknown top-level key"):
        audit({**system_to_dict(bad), "Dt": 0.1}, path)


def test_disk_region_lmi_gains_place_the_local_loops_in_the_disk():
    """The local LMI of a disk region (Chilali-Gahinet) in discrete time: every
    eigenvalue of A_i + H_i C_i in |z - c| < r, checked by numpy; a half-plane region is
    refused (it does not make a loop Schur)."""
    from retro_lmi.observers.designs import retrofit_design
    from retro_lmi.observers.local_lmi import lmi_gain
    from retro_lmi.observers.regions import Region

    rng = np.random.default_rng(8)
    for _ in range(10):
        n = int(rng.integers(1, 4))
        A = rng.standard_normal((n, n)) * 0.9
        C = rng.standard_normal((1, n))
        for disk in ((0.0, 0.7), (0.3, 0.5)):
            g = lmi_gain(A, C, region=Region(disk=disk), discrete=True)
            eig = np.linalg.eigvals(A + g.H @ C)
            assert np.all(np.abs(eig - disk[0]) < disk[1])
            assert abs(g.abscissa - (np.abs(eig).max() - 1.0)) < 1e-12
    net = discretize(rl.load_example("path6"), 0.05)
    d = retrofit_design(net, method="lmi", decay=0.2)
    assert max(np.abs(np.linalg.eigvals(net[k].A + np.asarray(d.gains[k]) @ net[k].C)).max()
               for k in net.ids) < 0.8
    assert rl.verify(net, d).passed
    with pytest.raises(InvalidOptionError, match="disk inside the unit disk"):
        retrofit_design(net, method="lmi", region=Region(decay=0.5))


def _pandapower_nets() -> dict[str, Any]:
    pytest.importorskip("pandapower")
    from test_grid_nets import NETS  # the curated nets and DG buses of the grid tests

    return NETS


@pytest.mark.parametrize("name", ["kerber_landnetz", "kerber_dorfnetz", "kerber_vorstadt",
                                  "dickert_lv", "cigre_lv", "cigre_mv", "synthetic_vc_lv",
                                  "case33bw"])
def test_discrete_retrofit_theorem_on_pandapower_grids(name):
    """The discrete retrofit spectrum theorem on every sub-network of the nets pandapower
    ships (8 grids x 3 periods = 24 sampled grids), against numpy eigenvalues."""
    factory, dgs = _pandapower_nets()[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rl.grid_from_pandapower(factory(), dgs)
    for T in (0.01, 0.1, 0.5):
        net = discretize(model.network, T)
        H = rl.design(net, "retrofit").gains
        for r in range(1, net.N + 1):
            for S in itertools.combinations(net.ids, r):
                got = np.sort_complex(np.linalg.eigvals(
                    error_matrix(net, H, S, kind="retrofit")))
                parts = [np.linalg.eigvals(net.subnetwork([net.index[k] for k in S]).A_cl)]
                parts += [np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C)
                          for k in S]
                np.testing.assert_allclose(got, np.sort_complex(np.concatenate(parts)),
                                           atol=1e-8 * max(1.0, float(np.abs(got).max())))
