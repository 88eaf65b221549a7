"""Every verdict is right or says it cannot decide (issue 10).

Each finding of the issue has a test here that fails on the code before the fix; the
property tests compare check, brute force and verify with each other and with a
high-precision reference (mpmath eigenvalues of the whole ``A_cl(I)`` formed in
60-digit arithmetic from the float data).
"""

from __future__ import annotations

import itertools
import time

import mpmath
import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from retro_lmi import numerics
from retro_lmi.exact import exact_det_is_zero
from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import radial_feeder, random_network
from retro_lmi.resilience import (
    check_assumption1,
    check_brute_force,
    check_exact,
)
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import verify_gains

LAM = -0.002
#: a defective 2 x 2 block with double eigenvalue LAM that is not triangular
DEFECTIVE = [[LAM + 1.0, -1.0], [1.0, LAM - 1.0]]


def cascade(n: int, a=DEFECTIVE, *, Z=None, L=((1.0,), (0.0,)), W=((1.0, 0.0),)) -> Network:
    """One-way chain s0 -> s1 -> ... of identical subsystems."""
    order = len(a)
    C = [[1.0] + [0.0] * (order - 1)]
    subs = [Subsystem(f"s{k}", a, [list(r) for r in L][:order], [list(r) for r in W],
                      C, Z=Z) for k in range(n)]
    return Network(subs, {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(n - 1)})


def place_gains(net: Network, poles=(-1.0, -2.0)) -> dict[str, np.ndarray]:
    """Gains H_i with A_i + H_i C_i of characteristic polynomial (s+1)(s+2), by hand
    for the order-2 subsystems above (C = [1, 0]): H = -[h1; h2] with
    trace A - h1 = sum(poles), det = product."""
    out = {}
    for s in net.subsystems:
        a = s.A
        # A + H C = [[a11 + k1, a12], [a21 + k2, a22]]
        tr, det = sum(poles), float(np.prod(poles))
        k1 = tr - a[0, 0] - a[1, 1]
        # det = (a11 + k1) a22 - a12 (a21 + k2)
        k2 = ((a[0, 0] + k1) * a[1, 1] - det) / a[0, 1] - a[1, 0]
        out[s.id] = np.array([[k1], [k2]])
    return out


# ------------------------------------------------------------------ finding 1
def test_whole_matrix_eigenvalues_of_a_cascade_are_wrong():
    """The pitfall itself: LAPACK on the whole non-normal cascade is far off."""
    net = cascade(8)
    assert np.linalg.eigvals(net.subnetwork().A_cl).real.max() > 0.01


@pytest.mark.parametrize("check", [check_exact, check_brute_force, check_assumption1])
def test_defective_cascade_holds(check):
    net = cascade(8)
    r = check(net)
    assert r.verdict == "holds" and r.holds
    # closed form: every sub-network is block triangular with eigenvalue LAM only
    np.testing.assert_allclose(r.worst_abscissa, LAM, rtol=1e-6, atol=1e-12)
    assert r.n_unstable == 0 and r.n_undecided == 0


def test_defective_cascade_verify_with_pole_placement():
    net = cascade(8)
    H = place_gains(net)
    for s in net.subsystems:  # the hand-placed poles are right
        np.testing.assert_allclose(sorted(np.linalg.eigvals(s.A + H[s.id] @ s.C).real),
                                   [-2.0, -1.0], atol=1e-9)
    rep = verify_gains(net, H)
    assert rep.verdict == "verified" and rep.passed
    # closed forms: zero and retrofit carry the plant mode LAM, conventional is block
    # triangular with the local blocks A_i + H_i C_i (C_cl = C here): abscissa -1
    np.testing.assert_allclose(rep["zero"].worst_abscissa, LAM, rtol=1e-6)
    np.testing.assert_allclose(rep["retrofit"].worst_abscissa, LAM, rtol=1e-6)
    np.testing.assert_allclose(rep["conventional"].worst_abscissa, -1.0, rtol=1e-6)
    assert all(v.status == "stable" for v in rep.results.values())
    assert rep["retrofit"].theorem_max_error < numerics.BLOCK_ZERO_RTOL


def test_scalar_chain_with_feedthrough_holds():
    """A = -1e-3, Z = 3, one-way chain: each block is a scalar with I - Z M = 1."""
    net = cascade(10, [[-1e-3]], Z=[[3.0]], L=((1.0,),), W=((1.0,),))
    for check in (check_exact, check_brute_force):
        r = check(net)
        assert r.verdict == "holds"
        np.testing.assert_allclose(r.worst_abscissa, -1e-3, rtol=1e-9)


# ------------------------------------------------------------------ finding 2
def test_acyclic_feedthrough_chain_agrees():
    net = cascade(12, [[-1.0]], Z=[[20.0]], L=((1.0,),), W=((1.0,),))
    ex, bf = check_exact(net), check_brute_force(net)
    for r in (ex, bf):
        assert r.verdict == "holds" and r.well_posed and r.n_ill_posed == 0
        np.testing.assert_allclose(r.worst_abscissa, -1.0, rtol=1e-12)


# ------------------------------------------------------------------ finding 3
def _two_way_unit_loop() -> Network:
    subs = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    return Network(subs, {("a", "b"): [[1.0]], ("b", "a"): [[1.0]]})


def test_verify_fails_on_an_ill_posed_network():
    net = _two_way_unit_loop()
    r = check_exact(net)
    assert r.verdict == "fails" and r.ill_posed_subsets == [["a", "b"]]
    rep = verify_gains(net, {"a": [[-1.0]], "b": [[-1.0]]})
    assert rep.verdict == "fails" and not rep.passed
    assert rep.n_ill_posed == 1 and rep.ill_posed_subsets == [["a", "b"]]
    assert rep.to_dict()["verdict"] == "fails"


# ------------------------------------------------------------------ undecided
def test_marginal_oscillator_is_undecided_not_stable():
    """A lossless oscillator: eigenvalues +-i exactly; the computed real parts are
    rounding noise, so the float enclosures claim neither "holds" nor a sign; the exact
    step (issue 20) decides: abscissa exactly 0 is not < 0, so it fails."""
    subs = [Subsystem("o", [[0.0, 1.0], [-1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.0]],
                      [[1.0, 0.0]])]
    assert check_exact(Network(subs, {})).verdict == "fails"
    r = check_exact(Network(subs, {}), exact_step=False)
    assert r.verdict == "undecided" and not r.holds
    assert r.n_undecided == 1 and r.undecided_subset == ["o"]
    assert "could not be decided" in r.reason and r.advice
    # with a required decay margin it is decided: not stable with margin 1e-3
    assert check_exact(Network(subs, {}), margin=1e-3).verdict == "fails"


def test_exact_zero_eigenvalue_fails():
    subs = [Subsystem("z", [[0.0]], [[1.0]], [[1.0]], [[1.0]])]
    assert check_exact(Network(subs, {})).verdict == "fails"


def test_nearly_singular_feedthrough_is_undecided():
    """det(I - Z M) is tiny but not zero in the float data: no sign is claimed."""
    z = 0.1
    m = 1.0 / (z * 1.0 * z)          # 1 / (z m z) rounded: det = 1 - z m z m' ~ 1e-16
    subs = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[z]]) for k in "ab"]
    net = Network(subs, {("a", "b"): [[1.0]], ("b", "a"): [[m]]})
    phi = np.eye(2) - net.subnetwork().Z @ net.subnetwork().M
    if exact_det_is_zero(net.subnetwork().Z, net.subnetwork().M):
        pytest.skip("the rounding made the determinant exactly zero on this platform")
    assert np.linalg.svd(phi, compute_uv=False)[-1] < 1e-14
    r = check_exact(net, exact_step=False)
    assert r.verdict == "undecided"
    # the exact step (issue 20) decides from the exact data: with delta = det(I - Z M)
    # = 1 - z^2 m (rationals of the floats), A_cl = -I + [[zm, 1], [m, zm]] / delta has
    # the eigenvalues -1 + (zm +- sqrt(m)) / delta; zm - sqrt(m) ~ -sqrt(m) delta / 2,
    # so one is ~ -1 - sqrt(m) / 2 < 0 and the other has the sign of delta
    from fractions import Fraction

    delta = 1 - Fraction(z) * Fraction(z) * Fraction(m)
    assert delta != 0
    assert check_exact(net).verdict == ("fails" if delta > 0 else "holds")


# ------------------------------------------------------------------ finding 6
def _complete(n: int, order: int, a: float, c: float) -> Network:
    subs = [Subsystem(f"s{k}", (a * np.eye(order)).tolist(), np.ones((order, 1)).tolist(),
                      (np.ones((1, order)) / order).tolist(), np.ones((1, order)).tolist())
            for k in range(n)]
    return Network(subs, {(f"s{i}", f"s{j}"): [[c]] for i in range(n) for j in range(n)
                          if i != j})


def test_auto_fails_fast_on_plainly_unstable_complete_graph():
    net = _complete(30, 1, -1.0, 0.2)     # full network: eigenvalue -1 + 29 * 0.2 > 0
    t0 = time.perf_counter()
    r = check_assumption1(net)
    assert time.perf_counter() - t0 < 20
    assert r.verdict == "fails" and r.smallest_unstable is not None
    # the witness is really unstable (independent numpy check)
    sub = net.subnetwork(r.smallest_unstable)
    assert np.linalg.eigvals(sub.A_cl).real.max() > 0
    assert "witness" in r.decided_by


def test_auto_decides_complete_graph_by_certificate():
    net = _complete(35, 2, -1.0, 0.01)
    r = check_assumption1(net, max_subsets=10_000)
    assert r.verdict == "holds" and r.decided_by == "block-diagonal Lyapunov certificate"
    assert r.worst_abscissa < 0


def _force_whole_network_certificates_to_fail(monkeypatch):
    from retro_lmi import resilience

    def no_cert(*a, **k):
        return resilience.LyapunovCertificate(False, True, [], np.nan, np.nan, np.nan,
                                              np.nan, "infeasible", "", 0.0, "forced")

    def no_diss(*a, **k):
        return resilience.DissipativityCertificate(False, [], [], [], [], np.nan, np.nan,
                                                   np.nan, "infeasible", "", 0.0, "forced")

    # where they are looked up: the auto route, and the search's dissipativity bound
    from retro_lmi.resilience import bounds, routes, search

    monkeypatch.setattr(routes, "lyapunov_certificate", no_cert)
    monkeypatch.setattr(routes, "dissipativity_certificate", no_diss)
    monkeypatch.setattr(bounds, "dissipativity_certificate", no_diss)

    # and the compositional certificates (per part, in the route and in the search)
    def no_comp(*a, **k):
        return bounds.PartBound(False, np.nan, "aggregate certificate", "forced")

    monkeypatch.setattr(routes, "compositional_bound", no_comp)
    monkeypatch.setattr(search, "compositional_bound", no_comp)


def test_auto_goes_on_with_the_search_when_the_whole_network_certificates_fail(monkeypatch):
    # a complete graph of 24 with weak coupling: diagonally dominant, so it holds
    # (symmetric part of A_cl = -I + 0.01 (J - I) < 0); 2^24 subsets do not fit
    _force_whole_network_certificates_to_fail(monkeypatch)
    net = _complete(24, 1, -1.0, 0.01)
    r = check_assumption1(net, max_subsets=5000, budget=60)
    assert r.verdict == "holds" and r.method == "search"
    assert isinstance(r.decided_by, list) and r.decided_by
    assert r.certified_margin is not None
    # never above the true worst margin: every sub-network of J-coupled scalars has
    # abscissa -1 + 0.01 (k - 1) <= -1 + 0.23 (k = 24)
    assert r.certified_margin <= 1 - 0.23 + 1e-9


def test_auto_undecided_when_no_certificate_decides_and_enumeration_does_not_fit(monkeypatch):
    from retro_lmi import lmi
    from retro_lmi.resilience import bounds, patterns

    _force_whole_network_certificates_to_fail(monkeypatch)

    def no_lmi(*a, **k):
        raise RuntimeError("forced")

    monkeypatch.setattr(lmi, "block_lyapunov_clarabel", no_lmi)  # bounds.block_certificate
    monkeypatch.setattr(
        bounds, "pattern_certificate",
        lambda network, members, clusters=(), **k: patterns.PatternCertificate(
            False, tuple(members), tuple(tuple(c) for c in clusters), 0.0, np.nan, np.nan,
            0, "forced", "", 0.0, "forced"))
    net = _complete(24, 1, -1.0, 0.01)
    t0 = time.perf_counter()
    r = check_assumption1(net, max_subsets=5000, budget=10)
    assert time.perf_counter() - t0 < 60
    assert r.verdict == "undecided" and not r.holds
    assert r.reason and r.advice and "budget=" in r.advice and "--" not in r.advice


def test_budget_stops_an_explicit_exact_run():
    net = radial_feeder(110)
    t0 = time.perf_counter()
    r = check_exact(net, budget=0.3)
    elapsed = time.perf_counter() - t0
    assert r.verdict == "undecided" and "budget" in r.reason
    assert 0 < r.subsets_checked < 110 * 111 // 2
    assert elapsed < 30


def test_checkpoint_with_certificate_is_rejected(tmp_path):
    with pytest.raises(InvalidOptionError, match="checkpoint"):
        check_assumption1(radial_feeder(3), method="certificate",
                          checkpoint=tmp_path / "c.json")


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf")])
def test_budget_validated(bad):
    with pytest.raises(InvalidOptionError, match="budget"):
        check_assumption1(radial_feeder(3), budget=bad)


# ------------------------------------------------------------ property tests
def _mp_abscissa(net: Network, members: tuple[int, ...], dps: int = 60) -> float | None:
    """Abscissa of the whole A_cl(I) in mpmath (None when I - Z M is singular)."""
    sub = net.subnetwork(members)
    with mpmath.workdps(dps):
        A, L, W, Z, M = (mpmath.matrix(np.atleast_2d(x).tolist()) if x.size else None
                         for x in (sub.A, sub.L, sub.W, sub.Z, sub.M))
        if sub.W.shape[0] and sub.L.shape[1]:
            q = sub.W.shape[0]
            phi = mpmath.eye(q) - Z * M
            if mpmath.det(phi) == 0:
                return None
            acl = A + L * M * (mpmath.inverse(phi) * W)
        else:
            acl = A
        ev = mpmath.eig(acl, left=False, right=False)
        return float(max(mpmath.re(e) for e in ev))


def _assert_never_wrong(net: Network) -> None:
    ex, bf = check_exact(net), check_brute_force(net)
    refs = {}
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), k):
            refs[sub] = _mp_abscissa(net, sub)
    truth_ill = any(v is None for v in refs.values())
    truth_unstable = any(v is not None and v >= 0 for v in refs.values())
    for r in (ex, bf):
        if r.verdict == "holds":
            assert not truth_ill and not truth_unstable
        elif r.verdict == "fails":
            assert truth_ill or truth_unstable
            if r.smallest_unstable is not None:
                ref = refs[net.positions(r.smallest_unstable)]
                assert ref is not None and ref >= 0
    if "undecided" not in (ex.verdict, bf.verdict):
        assert ex.verdict == bf.verdict
    if ex.verdict != "undecided" and not truth_ill:
        worst = max(v for v in refs.values() if v is not None)
        np.testing.assert_allclose(ex.worst_abscissa, worst, rtol=1e-6, atol=1e-7)
    # verify with zero gains sees the plant: the zero design agrees with the check
    H = {s.id: np.zeros((s.n, s.l)) for s in net.subsystems}
    rep = verify_gains(net, H, designs=("zero",), method="brute")
    z = rep["zero"]
    if ex.verdict == "holds":
        assert z.status == "stable" and rep.verdict == "verified"
    if z.status == "stable" and rep.n_ill_posed == 0:
        assert not truth_unstable


@st.composite
def cascades(draw):
    """One-way chains and small cycles of defective or nearly defective blocks."""
    n = draw(st.integers(2, 5))
    lam = draw(st.sampled_from([-0.002, -1e-3, -0.5, 0.0, 1e-3]))
    delta = draw(st.sampled_from([0.0, 1e-12, 1e-8, 1e-3]))
    shear = draw(st.sampled_from([0.5, 1.0, 3.0]))
    # eigenvalues lam +- sqrt(-delta) ... a defective block sheared by a similarity
    J = np.array([[lam, 1.0], [-delta, lam]])
    T = np.array([[1.0, shear], [0.0, 1.0]])
    a = T @ J @ np.linalg.inv(T)
    back = draw(st.sampled_from([0.0, 0.0, 1e-6, 0.3]))
    subs = [Subsystem(f"s{k}", a, [[1.0], [0.0]], [[1.0, 0.0]], [[1.0, 0.0]])
            for k in range(n)]
    cpl = {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(n - 1)}
    if back:
        cpl[("s0", f"s{n - 1}")] = [[back]]
    return Network(subs, cpl)


@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])
@given(cascades())
@example(cascade(5))
def test_property_cascades_never_wrong(net):
    _assert_never_wrong(net)


@settings(deadline=None, max_examples=30, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 5), st.integers(0, 2**31 - 1), st.sampled_from([0.2, 0.8, 1.5]),
       st.booleans(), st.sampled_from([0.0, 0.7]))
def test_property_random_networks_never_wrong(n, seed, coupling, directed, algebraic):
    rng = np.random.default_rng(seed)
    g = nx.gnp_random_graph(n, 0.6, seed=seed, directed=directed)
    net = random_network(g, order=[int(x) for x in rng.integers(1, 3, size=n)],
                         coupling=coupling, algebraic=algebraic, rng=rng)
    _assert_never_wrong(net)


def test_random_networks_are_mostly_decided():
    """Undecided is for real ambiguity: on well-conditioned random networks the checks
    decide (no false modesty)."""
    decided = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        g = nx.gnp_random_graph(5, 0.6, seed=seed, directed=bool(seed % 2))
        net = random_network(g, order=2, coupling=0.6, rng=rng)
        decided += check_exact(net).verdict != "undecided"
    assert decided == 30


# ------------------------------------------------------------ finding 9 (traces)
def test_certificate_fallback_is_recorded_in_the_notes(monkeypatch):
    from retro_lmi import resilience
    from retro_lmi.resilience import certificates

    def broken(*a, **k):
        raise RuntimeError("CLARABEL status NumericalError")

    monkeypatch.setattr(certificates, "block_lyapunov_clarabel", broken)
    net = radial_feeder(4)
    cert = resilience.lyapunov_certificate(net)
    assert cert.holds  # the cvxpy route decided
    assert any("re-solved through cvxpy" in n for n in cert.notes)
    r = check_assumption1(net, method="certificate")
    assert r.verdict == "holds"
    assert any("re-solved through cvxpy" in n for n in r.notes)


def test_corrupted_certificate_is_not_accepted(monkeypatch):
    """A solver answer that fails the numpy re-check never becomes a "holds"."""
    from retro_lmi import resilience
    from retro_lmi.resilience import certificates

    def bad(acl, sizes, eps, **options):
        return [np.eye(n) * 1e-3 for n in sizes], "optimal"

    monkeypatch.setattr(certificates, "block_lyapunov_clarabel", bad)
    cert = resilience.lyapunov_certificate(radial_feeder(4))
    assert not cert.holds and "re-check" in cert.reason


def test_pruned_eigenvalues_keep_the_worst_sub_network():
    """The exact check skips eigenvalues of blocks proved stable far below the worst
    abscissa; the worst value and sub-network still match a direct numpy loop over
    every contiguous stretch of the feeder (its connected sub-networks)."""
    net = radial_feeder(25)       # blocks up to 50 x 50: the numerical-abscissa route
    r = check_exact(net)
    vals = {tuple(range(i, j)): float(np.linalg.eigvals(
        net.subnetwork(range(i, j)).A_cl).real.max())
        for i in range(net.N) for j in range(i + 1, net.N + 1)}
    # documented rule: largest abscissa rounded to 9 decimals, fewest members, first
    top = max(round(a, 9) for a in vals.values())
    arg = min((s for s, a in vals.items() if round(a, 9) == top), key=lambda s: (len(s), s))
    np.testing.assert_allclose(r.worst_abscissa, vals[arg], rtol=1e-9, atol=1e-12)
    assert r.worst_subset == [net.ids[k] for k in arg] and r.verdict == "holds"


def test_verify_budget_stops_and_is_undecided():
    from retro_lmi.observers.designs import retrofit_design

    # a star of 15: 2^14 + 14 connected sub-networks, chunks of 4096
    net = random_network(nx.star_graph(14), order=1, coupling=0.1, seed=3)
    H = retrofit_design(net).gains
    t0 = time.perf_counter()
    rep = verify_gains(net, H, method="exact", budget=0.01)
    assert time.perf_counter() - t0 < 30
    assert not rep.complete and rep.verdict == "undecided" and not rep.passed
    # under load the budget can run out before the first chunk: 0 checked is possible
    assert 0 <= rep["retrofit"].subsets_checked < 2**14 + 14
    assert verify_gains(net, H, method="exact").verdict == "verified"
    assert any("budget" in n for n in rep.notes)
    assert rep.to_dict()["complete"] is False
    with pytest.raises(InvalidOptionError, match="budget"):
        verify_gains(net, H, budget=0)
