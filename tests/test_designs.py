"""The four observer designs (``retro_lmi.observers.designs``) against independent
references.

The error systems are assembled here from the definitions (eq. 1 plant with
``w_j = 0`` outside ``I``; eq. 2 and eq. 6 observers; algebraic loops solved with
numpy), never through ``retro_lmi.observers.realize``. LMI solutions are not unique,
so only properties are checked: spectra, stability on every subset (brute force),
the retrofit spectrum theorem.
"""

from __future__ import annotations

import itertools
import math
import warnings

import cvxpy as cp
import networkx as nx
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import retro_lmi.lmi as rlmi
import retro_lmi.observers.designs as rdesigns
import retro_lmi.observers.designs.block_lmi as rblock_lmi
import retro_lmi.observers.designs.retrofit as rretrofit
import retro_lmi.observers.local as rlocal
import retro_lmi.observers.local_lmi as rlocal_lmi
from retro_lmi.exceptions import (
    InfeasibleError,
    InvalidOptionError,
    NotDetectableError,
    SolverError,
    UndecidedError,
    UnstableDesignError,
    VerificationError,
)
from retro_lmi.generators import radial_feeder, random_network
from retro_lmi.observers.designs import (
    conventional_design,
    naive_design,
    naive_memory_estimate,
    retrofit_design,
    zero_design,
)
from retro_lmi.observers.local import lmi_gain
from retro_lmi.resilience import check_brute_force
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import verify_gains


@pytest.fixture(autouse=True)
def _quiet_inaccurate():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ===================================================================== references
def _blkdiag(blocks):
    r = sum(b.shape[0] for b in blocks)
    c = sum(b.shape[1] for b in blocks)
    out = np.zeros((r, c))
    i = j = 0
    for b in blocks:
        out[i:i + b.shape[0], j:j + b.shape[1]] = b
        i += b.shape[0]
        j += b.shape[1]
    return out


def stacks(net: Network, members):
    """Stacked raw blocks over ``members`` (w_j = 0 outside: couplings inside only)."""
    subs = [net.subsystems[k] for k in members]
    st = {k: _blkdiag([np.asarray(getattr(s, k), dtype=float) for s in subs])
          for k in ("A", "L", "W", "Z", "C", "E")}
    ps = np.concatenate([[0], np.cumsum([s.L.shape[1] for s in subs])]).astype(int)
    qs = np.concatenate([[0], np.cumsum([s.W.shape[0] for s in subs])]).astype(int)
    M = np.zeros((ps[-1], qs[-1]))
    ids = [s.id for s in subs]
    for (to, frm), Mij in net.couplings.items():
        if to in ids and frm in ids:
            i, j = ids.index(to), ids.index(frm)
            M[ps[i]:ps[i + 1], qs[j]:qs[j + 1]] = Mij
    st["M"] = M
    return st


def loop_map(st, rhs):
    """Solve w = rhs + Z v, v = M w for w (rhs: q x k); returns w."""
    q, p = st["Z"].shape
    K = np.block([[np.eye(q), -st["Z"]], [-st["M"], np.eye(p)]])
    sol = np.linalg.solve(K, np.vstack([rhs, np.zeros((p, rhs.shape[1]))]))
    return sol[:q]


def plant_cl(net, members):
    st = stacks(net, members)
    w = loop_map(st, st["W"])  # w = w x
    Acl = st["A"] + st["L"] @ st["M"] @ w
    Ccl = st["C"] + st["E"] @ st["M"] @ w
    return st, Acl, Ccl


def gain_block(net, members, gains):
    return _blkdiag([np.asarray(gains[net.ids[k]], dtype=float) for k in members])


def joint_eq6(net, members, gains):
    """State matrix of plant + eq. 6 observer on Sigma_I, state (x, x_hat, chi)."""
    st = stacks(net, members)
    n = st["A"].shape[0]
    H = gain_block(net, members, gains)
    Z0 = np.zeros((n, n))
    I_ = np.eye(n)
    Sx, Sh, Sc = (np.hstack(b) for b in ([I_, Z0, Z0], [Z0, I_, Z0], [Z0, Z0, I_]))
    w = loop_map(st, st["W"] @ Sx)                    # plant interconnection
    w_hat = loop_map(st, st["W"] @ Sh - st["W"] @ Sc)  # nu = -W chi enters w_hat
    y = st["C"] @ Sx + st["E"] @ st["M"] @ w
    y_hat = st["C"] @ Sh + st["E"] @ st["M"] @ w_hat
    mu = H @ (y_hat - y)
    return np.vstack([st["A"] @ Sx + st["L"] @ st["M"] @ w,
                      st["A"] @ Sh + st["L"] @ st["M"] @ w_hat + mu,
                      st["A"] @ Sc + mu])


def eq2_error(net, members, gains):
    """Eq. 2 error matrix, read off the joint plant + observer system in (x, e)."""
    st = stacks(net, members)
    n = st["A"].shape[0]
    H = gain_block(net, members, gains)
    I_, Z0 = np.eye(n), np.zeros((n, n))
    Sx, Sh = np.hstack([I_, Z0]), np.hstack([Z0, I_])
    w = loop_map(st, st["W"] @ Sx)
    w_hat = loop_map(st, st["W"] @ Sh)
    y = st["C"] @ Sx + st["E"] @ st["M"] @ w
    y_hat = st["C"] @ Sh + st["E"] @ st["M"] @ w_hat
    J = np.vstack([st["A"] @ Sx + st["L"] @ st["M"] @ w,
                   st["A"] @ Sh + st["L"] @ st["M"] @ w_hat + H @ (y_hat - y)])
    T = np.block([[I_, Z0], [-I_, I_]])  # (x, e = x_hat - x)
    Jt = T @ J @ np.linalg.inv(T)
    assert np.abs(Jt[n:, :n]).max() < 1e-9 * max(1.0, np.abs(J).max())
    return Jt[n:, n:]


def abscissa(m) -> float:
    return float(np.max(np.linalg.eigvals(m).real)) if m.size else -math.inf


def match_error(got, want) -> float:
    got, want = np.asarray(got, complex), np.asarray(want, complex)
    assert got.shape == want.shape
    cost = np.abs(got[:, None] - want[None, :])
    r, c = linear_sum_assignment(cost)
    return float(np.max(cost[r, c] / np.maximum(1.0, np.abs(want[c]))))


def all_subsets(N):
    for k in range(1, N + 1):
        yield from itertools.combinations(range(N), k)


def local_abscissas(net, gains):
    return {s.id: abscissa(s.A + np.asarray(gains[s.id]) @ s.C) for s in net.subsystems}


# ====================================================================== networks
GRAPHS = {"path": nx.path_graph, "cycle": nx.cycle_graph, "complete": nx.complete_graph}


def _family():
    out = []
    for seed in range(12):
        N = 3 + seed % 3
        order = 1 + (seed // 3) % 3
        alg = 0.3 if seed % 2 else 0.0
        ft = 0.5 if (seed // 2) % 2 else 0.0
        gname = list(GRAPHS)[seed % 3]
        net = random_network(GRAPHS[gname](N), order=order, algebraic=alg, feedthrough=ft,
                             coupling=0.5, seed=1000 + seed,
                             name=f"{gname} N={N} order={order} Z={alg} E={ft}")
        if check_brute_force(net).holds:
            out.append(net)
    return out


FAMILY = _family()


def test_family_is_varied():
    assert len(FAMILY) >= 10
    assert any(n.has_algebraic_loops for n in FAMILY)
    assert any(not n.has_algebraic_loops for n in FAMILY)
    assert any(n.has_feedthrough and not n.has_algebraic_loops for n in FAMILY)
    assert {n.N for n in FAMILY} == {3, 4, 5}
    assert {n.subsystems[0].n for n in FAMILY} == {1, 2, 3}


def check_retrofit_theorem(net, gains, tol=1e-8):
    """Every local loop Hurwitz; eq. 6 joint spectrum = plant u plant u local."""
    loc = local_abscissas(net, gains)
    assert max(loc.values()) < 0
    local_eigs = {s.id: np.linalg.eigvals(s.A + np.asarray(gains[s.id]) @ s.C)
                  for s in net.subsystems}
    worst = -math.inf
    for sub in all_subsets(net.N):
        _, Acl, _ = plant_cl(net, sub)
        J = joint_eq6(net, sub, gains)
        pe = np.linalg.eigvals(Acl)
        want = np.concatenate([pe, pe] + [local_eigs[net.ids[k]] for k in sub])
        got = np.linalg.eigvals(J)
        assert match_error(got, want) < tol, (net.name, sub)
        assert got.real.max() < 0
        worst = max(worst, got.real.max())
    return worst


@pytest.mark.parametrize("net", FAMILY, ids=lambda n: n.name)
def test_retrofit_riccati_and_lmi(net):
    d = retrofit_design(net)
    assert d.name == "retrofit" and d.n_riccati == net.N and d.n_lmis == 0
    worst = check_retrofit_theorem(net, d.gains)
    rep = verify_gains(net, d.gains, designs=("retrofit",), method="brute")
    np.testing.assert_allclose(rep["retrofit"].worst_abscissa, worst, rtol=1e-8)
    assert rep["retrofit"].theorem_max_error < 1e-8
    d2 = retrofit_design(net, method="lmi", decay=1.0)
    assert max(local_abscissas(net, d2.gains).values()) < -1.0
    assert d2.n_lmis == net.N
    check_retrofit_theorem(net, d2.gains)


MAXDECAY = [n for n in FAMILY if n.subsystems[0].n == 1 or (n.subsystems[0].n == 2
                                                            and n.N <= 4)][:4]


@pytest.mark.parametrize("net", MAXDECAY, ids=lambda n: n.name)
def test_retrofit_max_decay(net):
    d = retrofit_design(net, method="max-decay", max_gain=5.0)
    for s in net.subsystems:
        assert np.linalg.norm(d.gains[s.id], 2) <= 5.0 * (1 + 1e-6)
    check_retrofit_theorem(net, d.gains)


def test_retrofit_max_decay_zero_bound():
    net = radial_feeder(2)
    d = retrofit_design(net, method="max-decay", max_gain=0.0)
    for H in d.gains.values():
        assert np.linalg.norm(H, 2) <= 1e-6  # zero up to the solver's tolerance


def test_retrofit_riccati_rejects_bad_weight():
    with pytest.raises(ValueError, match="positive definite"):
        retrofit_design(radial_feeder(3), R=-1.0)


@pytest.mark.parametrize("net", FAMILY, ids=lambda n: n.name)
def test_zero_design_equals_plant(net):
    d = zero_design(net)
    for s in net.subsystems:
        assert d.gains[s.id].shape == (s.n, s.l) and not np.any(d.gains[s.id])
    rep = verify_gains(net, d.gains, method="brute")
    ref = check_brute_force(net)
    np.testing.assert_allclose(rep["zero"].worst_abscissa, ref.worst_abscissa,
                               rtol=1e-9, atol=1e-12)
    assert rep["zero"].worst_subset == ref.worst_subset
    own = max(abscissa(plant_cl(net, sub)[1]) for sub in all_subsets(net.N))
    np.testing.assert_allclose(own, ref.worst_abscissa, rtol=1e-9, atol=1e-12)


NAIVE = [n for n in FAMILY if n.N <= 4]
NAIVE_DECAY = 0.1


def _eq2_worst(net, gains):
    return max(abscissa(eq2_error(net, sub, gains)) for sub in all_subsets(net.N))


@pytest.mark.parametrize("net", NAIVE, ids=lambda n: n.name)
def test_naive_all_and_strongly_connected(net):
    d = naive_design(net, decay=NAIVE_DECAY)
    assert d.n_lmis == 2**net.N - 1
    assert _eq2_worst(net, d.gains) < -NAIVE_DECAY
    d2 = naive_design(net, decay=NAIVE_DECAY, subsets="strongly_connected")
    n_scc = sum(nx.is_strongly_connected(net.graph.subgraph(sub)) for sub in all_subsets(net.N))
    assert d2.n_lmis == n_scc
    # block-triangular argument: covering the strongly connected subsets is enough
    assert _eq2_worst(net, d2.gains) < -NAIVE_DECAY


def test_naive_full_subsets():
    with_z = [n for n in NAIVE if n.has_algebraic_loops]
    without = [n for n in NAIVE if not n.has_algebraic_loops]
    assert with_z and without
    for net in with_z:
        with pytest.raises(ValueError, match="algebraic loops"):
            naive_design(net, decay=NAIVE_DECAY, subsets="full")
    for net in without:
        d = naive_design(net, decay=NAIVE_DECAY, subsets="full")
        assert d.n_lmis == 1
        assert _eq2_worst(net, d.gains) < -NAIVE_DECAY


@pytest.mark.parametrize("net", FAMILY, ids=lambda n: n.name)
def test_conventional_structured(net):
    d = conventional_design(net, decay=0.1)
    assert d.n_lmis == 1 and d.subsets_covered == 1
    full = tuple(range(net.N))
    assert abscissa(eq2_error(net, full, d.gains)) < -0.1


def test_naive_guard_n13():
    net = radial_feeder(13)
    with pytest.raises(ValueError, match=r"8,191.*max_subsystems|max_subsystems.*8,191"):
        naive_design(net, decay=0.1)


def test_naive_other_subsets_value():
    with pytest.raises(ValueError, match="subsets"):
        naive_design(radial_feeder(2), decay=0.1, subsets="some")  # type: ignore[arg-type]


def test_conventional_default_decay_maximisation():
    net = random_network(nx.path_graph(3), order=2, coupling=0.5, seed=4)
    assert check_brute_force(net).holds
    ok = conventional_design(net, decay=1.0, max_gain=10.0)  # a verified design exists
    assert abscissa(eq2_error(net, (0, 1, 2), ok.gains)) < -1.0
    d = conventional_design(net)
    assert d.settings["decay"] >= 1.0
    assert abscissa(eq2_error(net, (0, 1, 2), d.gains)) < -d.settings["decay"]


def test_subset_lmis_with_mixed_measurements():
    s1 = Subsystem("a", [[-1.0]], [[1.0]], [[0.5]], [[1.0]])
    s2 = Subsystem("b", [[-2.0]], [[1.0]], [[0.5]], [[1.0], [2.0]])
    net = Network([s1, s2], {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    assert max(abscissa(plant_cl(net, sub)[1]) for sub in all_subsets(2)) < 0
    d = naive_design(net, decay=0.5)
    assert _eq2_worst(net, d.gains) < -0.5
    c = conventional_design(net, decay=0.5)
    assert abscissa(eq2_error(net, (0, 1), c.gains)) < -0.5


# ========================================================= the motivating example
def scalar_example() -> Network:
    subs = [Subsystem(f"s{k}", [[-3.0]], [[1.0]], [[1.0]], [[1.0]]) for k in (1, 2, 3)]
    cpl = {("s1", "s2"): [[2.0]], ("s2", "s1"): [[2.0]],
           ("s2", "s3"): [[-3.0]], ("s3", "s2"): [[3.0]]}
    return Network(subs, cpl, name="scalar example")


def test_full_network_stable_subnetwork_unstable():
    net = scalar_example()
    # plant: Assumption 1 by brute force (own assembly)
    plant = {sub: abscissa(plant_cl(net, sub)[1]) for sub in all_subsets(3)}
    assert max(plant.values()) < 0
    np.testing.assert_allclose(max(plant.values()), -1.0, atol=1e-12)
    assert check_brute_force(net).holds
    gains = {k: np.array([[2.0]]) for k in net.ids}
    for s in net.subsystems:
        assert (s.A + gains[s.id] @ s.C)[0, 0] == -1.0
    E_full = eq2_error(net, (0, 1, 2), gains)
    np.testing.assert_allclose(E_full, [[-1, 2, 0], [2, -1, -3], [0, 3, -1]], atol=1e-12)
    want = np.array([-1.0, -1 + 1j * math.sqrt(5), -1 - 1j * math.sqrt(5)])
    assert match_error(np.linalg.eigvals(E_full), want) < 1e-12
    E12 = eq2_error(net, (0, 1), gains)
    np.testing.assert_allclose(E12, [[-1, 2], [2, -1]], atol=1e-12)
    np.testing.assert_allclose(sorted(np.linalg.eigvals(E12).real), [-3.0, 1.0], atol=1e-12)

    rep = verify_gains(net, gains)
    conv = rep["conventional"]
    assert conv.n_unstable >= 1
    assert conv.smallest_unstable == ["s1", "s2"]
    np.testing.assert_allclose(conv.worst_abscissa, 1.0, rtol=1e-12)
    assert conv.worst_subset == ["s1", "s2"]
    np.testing.assert_allclose(conv.full_abscissa, -1.0, rtol=1e-12)
    retro = rep["retrofit"]
    assert retro.stable_everywhere and retro.n_unstable == 0
    np.testing.assert_allclose(retro.worst_abscissa, max(max(plant.values()), -1.0),
                               rtol=1e-9)
    # -1 is a defective eigenvalue here (plant mode of {s1, s2} = both local poles, a
    # Jordan block in the triangular error system): eigenvalues are only computed to
    # about sqrt(machine eps), so the theorem holds to 1e-6, not 1e-8
    assert retro.theorem_max_error < 1e-6
    np.testing.assert_allclose(check_retrofit_theorem(net, gains, tol=1e-6), -1.0,
                               rtol=1e-6)


def test_random_search_conventional_local_breaks_on_subnetwork():
    found = None
    for seed in range(200):
        net = random_network(nx.complete_graph(3), order=1, algebraic=0.8,
                             feedthrough=1.0, coupling=1.0, seed=seed)
        if not check_brute_force(net).holds:
            continue
        try:
            d = conventional_design(net, method="local", Q=100.0)
        except (InfeasibleError, UnstableDesignError):
            continue
        conv = verify_gains(net, d.gains)["conventional"]
        if conv.n_unstable > 0 and conv.full_abscissa < 0:
            found = (seed, net, d, conv)
            break
    assert found is not None, "no seed showed the conventional observer breaking"
    seed, net, d, conv = found
    assert net.has_algebraic_loops
    full = tuple(range(net.N))
    assert abscissa(eq2_error(net, full, d.gains)) < 0  # stable on the full network
    sub = tuple(net.index[k] for k in conv.smallest_unstable)
    own = abscissa(eq2_error(net, sub, d.gains))
    assert own >= 0, (seed, conv.smallest_unstable, own)
    own_worst = max(abscissa(eq2_error(net, sub, d.gains)) for sub in all_subsets(net.N))
    np.testing.assert_allclose(conv.worst_abscissa, own_worst, rtol=1e-9)
    # the same local gains in eq. 6 stay stable everywhere (retrofit theorem)
    check_retrofit_theorem(net, d.gains)


# ================================================ solver answers are never trusted
def _corrupt_Y(problem: cp.Problem) -> None:
    for v in problem.variables():
        if v.ndim == 2 and not v.attributes.get("symmetric") and v.value is not None:
            v.value = -10.0 * np.asarray(v.value)


def _corrupting_solve(calls: list, always: bool = True):
    real = rlmi.solve

    def fake(problem, **kw):
        info = real(problem, **kw)
        calls.append(1)
        if always or len(calls) == 1:
            _corrupt_Y(problem)
        return info

    return fake


def _corrupt_direct(monkeypatch) -> None:
    """The direct CLARABEL route of the local LMI returns a corrupted Y."""
    real = rlocal_lmi._decay_lmi_direct

    def fake(*a, **kw):
        out = real(*a, **kw)
        if out is None:
            return None
        P, Y, status = out
        return P, -10.0 * Y, status

    monkeypatch.setattr(rlocal_lmi, "_decay_lmi_direct", fake)


def _corrupt_every_solve(monkeypatch, calls: list) -> None:
    """Every solve, cvxpy or direct, whatever the caller, returns a corrupted Y."""
    real = cp.Problem.solve

    def fake(self, *a, **kw):
        out = real(self, *a, **kw)
        calls.append(1)
        _corrupt_Y(self)
        return out

    monkeypatch.setattr(cp.Problem, "solve", fake)
    _corrupt_direct(monkeypatch)


def test_lmi_gain_rejects_corrupted_answer(monkeypatch):
    calls: list = []
    _corrupt_every_solve(monkeypatch, calls)
    with pytest.raises(VerificationError, match="numpy re-check"):
        lmi_gain([[1.0]], [[1.0]], decay=2.0, subsystem="bad")
    assert len(calls) >= 3  # every re-solve was tried and rejected


def test_one_corrupted_answer_is_replaced_by_a_verified_one(monkeypatch):
    """A corrupted answer is never returned: the direct route's bad answer is replaced
    by the cvxpy route's, and a bad first cvxpy answer by a re-solve."""
    calls: list = []
    _corrupt_direct(monkeypatch)
    monkeypatch.setattr(rlocal_lmi, "solve", _corrupting_solve(calls))
    g = lmi_gain([[1.0]], [[1.0]], decay=2.0, subsystem="bad")
    assert abscissa(np.array([[1.0]]) + g.H @ np.array([[1.0]])) < -2.0
    assert "direct" not in g.solver
    assert any("re-solved" in n for n in g.notes)


def test_lmi_gain_ladder_recovers_from_one_corrupted_answer(monkeypatch):
    calls: list = []
    monkeypatch.setattr(rlocal_lmi, "_decay_lmi_direct", lambda *a, **kw: None)  # cvxpy route
    monkeypatch.setattr(rlocal_lmi, "solve", _corrupting_solve(calls, always=False))
    g = lmi_gain([[1.0, 0.3], [0.0, 0.5]], [[1.0, 1.0]], decay=2.0, subsystem="ok")
    assert len(calls) == 1  # the synthesizer's own re-solve replaced the bad answer
    A, C = np.array([[1.0, 0.3], [0.0, 0.5]]), np.array([[1.0, 1.0]])
    assert abscissa(A + g.H @ C) < -2.0


def test_designs_reject_corrupted_answers(monkeypatch):
    net = scalar_example()
    calls: list = []
    monkeypatch.setattr(rblock_lmi, "solve", _corrupting_solve(calls))
    with pytest.raises(VerificationError, match="numpy re-check"):
        naive_design(net, decay=2.0)
    with pytest.raises(VerificationError, match="numpy re-check"):
        conventional_design(net, decay=2.0)
    _corrupt_every_solve(monkeypatch, calls)
    with pytest.raises(VerificationError):
        retrofit_design(net, method="lmi", decay=4.0)
    # without the corruption the same designs are fine
    monkeypatch.undo()
    d = naive_design(net, decay=2.0)
    assert _eq2_worst(net, d.gains) < -2.0


def test_verify_reports_wrong_gains():
    net = scalar_example()
    bad = {k: np.array([[4.0]]) for k in net.ids}  # A + H C = +1: positive feedback
    rep = verify_gains(net, bad)
    r = rep["retrofit"]
    assert not r.stable_everywhere and r.n_unstable == 7
    np.testing.assert_allclose(r.local_abscissa["s1"], 1.0)
    assert r.worst_abscissa >= 1.0 - 1e-12
    assert r.theorem_max_error < 1e-8


# ========================================================= clarabel panic handling
class PanicException(BaseException):  # the name pyo3 gives Rust panics
    pass


def _tiny():
    x = cp.Variable()
    return x, cp.Problem(cp.Minimize(x), [x >= 1])


def test_panic_is_retried(monkeypatch):
    real = cp.Problem.solve
    calls = []

    def fake(self, *a, **kw):
        calls.append(kw.get("solver"))
        if len(calls) == 1:
            raise PanicException("index out of bounds: merge_cliques")
        return real(self, *a, **kw)

    monkeypatch.setattr(cp.Problem, "solve", fake)
    x, prob = _tiny()
    info = rlmi.solve(prob, context="panic test")
    assert len(calls) == 2
    assert "panic" in info.attempts[0]
    assert info.status == "optimal"
    np.testing.assert_allclose(x.value, 1.0, atol=1e-6)
    # and through a design: the first solver call panics, the gain is still verified
    calls.clear()
    g = lmi_gain([[1.0]], [[1.0]], decay=1.5)
    assert g.eigenvalues.real.max() < -1.5


def test_panic_everywhere_is_a_solver_error(monkeypatch):
    def fake(self, *a, **kw):
        raise PanicException("always")

    monkeypatch.setattr(cp.Problem, "solve", fake)
    _, prob = _tiny()
    with pytest.raises(SolverError, match="every solver failed.*panic"):
        rlmi.solve(prob, context="panic test")


@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit])
def test_interrupt_propagates(monkeypatch, exc):
    calls = []

    def fake(self, *a, **kw):
        calls.append(1)
        raise exc()

    monkeypatch.setattr(cp.Problem, "solve", fake)
    _, prob = _tiny()
    with pytest.raises(exc):
        rlmi.solve(prob, context="interrupt")
    assert len(calls) == 1


# ============================================ issue 10: designs verified before return
def unstable_unseen() -> Network:
    """The issue's repro: one scalar subsystem, A = +1, C = 0 (unstable, unobservable)."""
    return Network([Subsystem("s1", [[1.0]], [[0.0]], [[0.0]], [[0.0]])], name="unseen")


@pytest.mark.parametrize("make", [lambda n: conventional_design(n),
                                  lambda n: conventional_design(n, decay=0.5),
                                  lambda n: naive_design(n),
                                  lambda n: naive_design(n, decay=0.0),
                                  lambda n: naive_design(n, subsets="full")],
                         ids=["conventional", "conventional-decay", "naive",
                              "naive-decay0", "naive-full"])
def test_unstable_unobservable_mode_is_refused(make):
    # by hand: PBH at lambda = 1: [A - 1; C] = [0; 0] has rank 0 < 1 (and no gain moves
    # the error e' = (1 + H * 0) e = e). The old code returned gains, "optimal", decay -1.0078
    with pytest.raises(NotDetectableError, match=r"lambda = 1 of subsystem 's1'.*not stable"):
        make(unstable_unseen())


def test_unseen_mode_named_through_the_coupling():
    # s1 (measured, stable) drives s2 (A = 2, C = 0); nothing leaves s2, so its mode is
    # seen by no measurement. By hand: A_cl = [[-1, 0], [0.5, 2]], C_cl = [[1, 0], [0, 0]];
    # at lambda = 2 the second column of [A_cl - 2 I; C_cl] is zero: rank 1 < 2.
    s1 = Subsystem("s1", [[-1.0]], [[0.0]], [[1.0]], [[1.0]])
    s2 = Subsystem("s2", [[2.0]], [[1.0]], [[0.0]], [[0.0]])
    net = Network([s1, s2], {("s2", "s1"): [[0.5]]})
    Acl = plant_cl(net, (0, 1))[1]
    np.testing.assert_allclose(Acl, [[-1.0, 0.0], [0.5, 2.0]])
    pbh = np.vstack([Acl - 2 * np.eye(2), [[1.0, 0.0], [0.0, 0.0]]])
    assert np.linalg.matrix_rank(pbh) == 1
    for make in (conventional_design, naive_design):
        with pytest.raises(NotDetectableError, match=r"lambda = 2 of subsystem 's2'"):
            make(net)


def test_detectable_but_not_by_block_diagonal_gains_is_unstable():
    """s1 (A = 1, C = 0) drives s2 (measured): the full network is detectable (s2 sees s1
    through the coupling), but a block-diagonal H cannot use y2 for e1, so e1' = e1 on
    every sub-network holding s1: the design must raise naming {s1} and lambda = 1."""
    s1 = Subsystem("s1", [[1.0]], [[0.0]], [[1.0]], [[0.0]])
    s2 = Subsystem("s2", [[-1.0]], [[1.0]], [[0.0]], [[1.0]])
    net = Network([s1, s2], {("s2", "s1"): [[1.0]]})
    Acl = plant_cl(net, (0, 1))[1]
    Ccl = plant_cl(net, (0, 1))[2]
    assert np.linalg.matrix_rank(np.vstack([Acl - np.eye(2), Ccl])) == 2  # PBH: detectable
    with pytest.raises(UnstableDesignError, match=r"\{s1\}.*lambda = 1\b"):
        conventional_design(net)
    # naive also covers the sub-network {s1} alone, which no measurement sees at all
    with pytest.raises(NotDetectableError, match=r"sub-network \{s1\}.*lambda = 1 of "
                       r"subsystem 's1'"):
        naive_design(net)


def jordan_cascade(N: int, lam: float = -0.002) -> Network:
    """A one-way cascade s(k+1) <- s(k) of order-2 subsystems with a defective A_i
    (double eigenvalue lam, one Jordan block, not triangular) and no useful measurement
    (C = 0): every error matrix is the plant's, block triangular with abscissa exactly
    lam."""
    J = np.array([[lam + 1.0, -1.0], [1.0, lam - 1.0]])  # (J - lam)^2 = 0, J != lam I
    assert np.allclose((J - lam * np.eye(2)) @ (J - lam * np.eye(2)), 0)
    subs = [Subsystem(f"s{k}", J, [[1.0], [0.0]], [[1.0, 0.0]], [[0.0, 0.0]])
            for k in range(N)]
    cpl = {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(N - 1)}
    return Network(subs, cpl, name=f"jordan cascade N={N}")


def test_cascade_design_is_checked_block_by_block():
    net = jordan_cascade(8)
    full = tuple(range(net.N))
    err = eq2_error(net, full, {s.id: np.zeros((2, 1)) for s in net.subsystems})
    # the whole non-normal matrix's computed eigenvalues are far from the exact -0.002
    assert abscissa(err) > -0.002 + 1e-3
    # local gains in eq. 2 (C = 0: the Riccati gains are 0); the old code took the
    # whole matrix's eigenvalues and refused the design as unstable
    d = conventional_design(net, method="local")
    assert all(not np.any(H) for H in d.gains.values())
    ver = d.verification
    assert ver["status"] == "stable" and ver["blocks_checked"] == net.N
    np.testing.assert_allclose(ver["worst_abscissa"], -0.002, rtol=1e-6)
    assert ver["worst_abscissa_bound"] < 0
    for s in net.subsystems:  # each diagonal block by hand: trace 2 lam, det lam^2
        np.testing.assert_allclose([np.trace(s.A), np.linalg.det(s.A)], [-0.004, 4e-6],
                                   atol=1e-12)


def test_negative_decay_is_refused():
    net = radial_feeder(2)
    for make in (conventional_design, naive_design):
        with pytest.raises(InvalidOptionError, match=r"decay == -1.*>= 0"):
            make(net, decay=-1.0)


def test_design_verification_matches_brute_force():
    net = scalar_example()
    d = naive_design(net, decay=0.5)
    ver = d.verification
    own = max(abscissa(eq2_error(net, sub, d.gains)) for sub in all_subsets(net.N))
    assert own < -0.5
    assert ver["status"] == "stable"
    # the worst block over the strongly connected subsets is the worst subset
    np.testing.assert_allclose(ver["worst_abscissa"], own, rtol=1e-9)
    assert ver["worst_abscissa_bound"] >= own
    assert ver["lmi_decay"] == 0.5 and "Lyapunov" in ver["certificate"]
    c = conventional_design(net, decay=0.5)
    np.testing.assert_allclose(c.verification["worst_abscissa"],
                               abscissa(eq2_error(net, (0, 1, 2), c.gains)), rtol=1e-9)


def test_zero_design_says_it_promises_nothing():
    d = zero_design(unstable_unseen())
    assert d.verification["status"] == "none"
    assert any("promises nothing" in n for n in d.notes)


def test_retrofit_local_loops_verified_by_the_policy(monkeypatch):
    net = radial_feeder(3)
    real = rdesigns.local_gains

    def bad(network, **kw):
        out = real(network, **kw)
        s = network.subsystems[1]
        g = out[s.id]
        # A + H C = [[2, *], ...]: an unstable local loop with a known mode
        H = np.linalg.lstsq(s.C.T, (np.diag([2.0, -1.0]) - s.A).T, rcond=None)[0].T
        out[s.id] = type(g)(H=H, eigenvalues=np.linalg.eigvals(s.A + H @ s.C),
                            abscissa=abscissa(s.A + H @ s.C), method="riccati")
        return out

    monkeypatch.setattr(rretrofit, "local_gains", bad)
    with pytest.raises(UnstableDesignError, match=r"not Hurwitz for 's2'.*mode lambda"):
        retrofit_design(net)

    def undecided(network, **kw):
        out = real(network, **kw)
        s = network.subsystems[0]
        # radial_feeder: A = [[-1, 0.5], [-0.5, -1]], C = [1, 0]; A + H C =
        # [[-1 + h1, 0.5], [-0.5 + h2, -1]] with trace t and determinant t^2 / 4: a
        # double, defective eigenvalue t / 2 = -1e-15. Its sign is far below what
        # rounding decides (the old check took the abscissa given here and accepted it)
        np.testing.assert_allclose(s.A, [[-1.0, 0.5], [-0.5, -1.0]])
        t = -2e-15
        h1 = 2.0 + t
        h2 = (-(-1.0 + h1) - t * t / 4) / 0.5 + 0.5
        H = np.array([[h1], [h2]])
        M = s.A + H @ s.C
        np.testing.assert_allclose([np.trace(M), np.linalg.det(M)], [t, 0.0], atol=1e-14)
        out[s.id] = type(out[s.id])(H=H, eigenvalues=np.array([t / 2, t / 2], complex),
                                    abscissa=t / 2, method="riccati")
        return out

    monkeypatch.setattr(rretrofit, "local_gains", undecided)
    with pytest.raises(UndecidedError, match="'s1'"):
        retrofit_design(net)


# ---------------------------------------------------------------- naive memory guard
def test_naive_memory_estimate_against_enumeration():
    rng = np.random.default_rng(5)
    net = random_network(nx.cycle_graph(6), order=[int(x) for x in rng.integers(1, 4, 6)],
                         seed=3)
    ns = [s.n for s in net.subsystems]
    e = naive_memory_estimate(net, "all")
    brute = sum(sum(ns[k] for k in sub) ** 2 for sub in all_subsets(net.N))
    assert e["entries"] == brute and e["n_lmis"] == 2**6 - 1 and e["largest"] == sum(ns)
    e2 = naive_memory_estimate(net, "strongly_connected")
    sc = [sub for sub in all_subsets(net.N) if nx.is_strongly_connected(
        net.graph.subgraph(sub))]
    assert e2["n_lmis"] == len(sc) and e2["complete"]
    assert e2["entries"] == sum(sum(ns[k] for k in sub) ** 2 for sub in sc)
    w = 2 * max(s.n + s.l for s in net.subsystems) + 1
    assert e["bytes"] == e["entries"] * w * rdesigns.NAIVE_BYTES_PER_COEFFICIENT
    # counting stops once over a budget: a lower bound
    e3 = naive_memory_estimate(net, "strongly_connected", stop_above=1.0)
    assert not e3["complete"] and e3["n_lmis"] < len(sc)


def test_naive_forced_past_its_guard_refuses_by_memory():
    t = __import__("time").perf_counter()
    with pytest.raises(InvalidOptionError, match=r"65,535 LMIs.*GB of memory"):
        naive_design(radial_feeder(16), decay=0.1, max_subsystems=20,
                     max_memory=8e9)  # 74.9 GB predicted
    assert __import__("time").perf_counter() - t < 5.0  # refused before building anything
    with pytest.raises(InvalidOptionError, match=r"at least .*GB"):
        naive_design(radial_feeder(8), subsets="strongly_connected", max_memory=1e6)
    d = naive_design(radial_feeder(3), decay=0.1, max_memory=1e9)
    assert d.settings["memory_estimate_bytes"] < 1e9
    for bad in (0, -5):
        with pytest.raises(InvalidOptionError, match="max_subsystems"):
            naive_design(radial_feeder(2), max_subsystems=bad)


# ------------------------------------------------------------- fallbacks are recorded
def test_design_resolve_after_failed_recheck_is_noted(monkeypatch):
    net = scalar_example()
    calls: list = []
    monkeypatch.setattr(rblock_lmi, "solve", _corrupting_solve(calls, always=False))
    d = naive_design(net, decay=2.0)
    assert len(calls) == 2  # the corrupted answer, then the re-solve
    assert _eq2_worst(net, d.gains) < -2.0
    assert any("failed the numpy re-check" in n and "re-solved with SCS" in n
               for n in d.notes), d.notes


def test_bisection_solver_error_is_not_infeasible(monkeypatch):
    """A bisection step where every solver errs is recorded as undecided and taken as
    an unproved upper end of the bracket (the old code silently took it for
    infeasibility)."""
    net = scalar_example()
    real = rlmi.solve
    failed: list = []

    def flaky(problem, **kw):
        a = float(problem.param_dict["alpha"].value)
        if 5.0 < a < 9.0:  # the unconstrained search goes 2, 4, 8, 16, ... (10.94)
            failed.append(a)
            raise SolverError("every solver failed (test)")
        return real(problem, **kw)

    monkeypatch.setattr(rblock_lmi, "solve", flaky)
    d = conventional_design(net, max_gain=10.0)
    assert failed
    undecided = [n for n in d.notes if "undecided" in n]
    assert undecided and any("not proved infeasible" in n for n in undecided), d.notes
    assert any("a larger one may exist" in n for n in d.notes)
    # what is returned is still verified
    assert abscissa(eq2_error(net, (0, 1, 2), d.gains)) < -d.settings["decay"]
    assert 4.0 <= d.settings["decay"] <= 5.0 + 1e-12


def test_inaccurate_status_accepted_only_after_recheck(monkeypatch):
    net = scalar_example()
    real = rlmi.solve

    def inaccurate(problem, **kw):
        info = real(problem, **kw)
        info.status = "optimal_inaccurate"
        return info

    monkeypatch.setattr(rblock_lmi, "solve", inaccurate)
    d = naive_design(net, decay=1.0)
    assert d.status == "optimal_inaccurate"
    assert any("optimal_inaccurate" in n and "re-check" in n for n in d.notes)
    calls: list = []

    def inaccurate_and_wrong(problem, **kw):
        info = inaccurate(problem, **kw)
        calls.append(1)
        _corrupt_Y(problem)
        return info

    monkeypatch.setattr(rblock_lmi, "solve", inaccurate_and_wrong)
    with pytest.raises(VerificationError, match="numpy re-check"):
        naive_design(net, decay=1.0)
    assert len(calls) == 2


def test_local_ladder_retries_are_noted(monkeypatch):
    """First rung (eps): direct route, cvxpy route and both re-solves corrupted; the
    tenfold margin then gives the verified answer, and the notes say so."""
    A, C = np.array([[1.0, 0.3], [0.0, 0.5]]), np.array([[1.0, 1.0]])
    _corrupt_direct(monkeypatch)
    real = cp.Problem.solve
    budget = {"bad": 3}  # cvxpy first answer + two re-solves of the first rung

    def fake(self, *a, **kw):
        out = real(self, *a, **kw)
        if budget["bad"] > 0:
            budget["bad"] -= 1
            _corrupt_Y(self)
        return out

    monkeypatch.setattr(cp.Problem, "solve", fake)
    g = lmi_gain(A, C, decay=2.0, subsystem="x")
    assert abscissa(A + g.H @ C) < -2.0
    text = " | ".join(g.notes)
    assert "direct CLARABEL answer failed the numpy re-check" in text
    assert "first solve (eps 0.001" in text and "retry 1 (eps 0.01" in text, text


def test_max_decay_bisection_error_is_retried_and_noted(monkeypatch):
    real = rlocal.LocalLMISynthesizer.solve
    seen: list = []

    def flaky(self, A, C, *, region=None, **kw):
        # the first solve at each decay in (3, 6) errs; the retry ladder's solve works
        if region is not None and region.decay is not None and 3.0 < region.decay < 6.0 \
                and region.decay not in seen:
            seen.append(region.decay)
            raise SolverError("every solver failed (test)")
        return real(self, A, C, region=region, **kw)

    monkeypatch.setattr(rlocal.LocalLMISynthesizer, "solve", flaky)
    # scalar closed form: A = 0, C = 1, ||P H|| <= 10 with P >= 1: decay up to 10
    g = rlocal.max_decay_gain([[0.0]], [[1.0]], max_gain=10.0)
    assert seen
    assert any("bisection step at decay" in n for n in g.notes), g.notes
    assert g.eigenvalues.real.max() < -9.8  # the ladder decided the steps: still maximal
    # when the retry ladder fails too, the step is undecided and said so
    seen.clear()

    def ladder_fails(*a, **k):
        raise SolverError("ladder failed (test)")

    monkeypatch.setattr(rlocal_lmi, "lmi_gain", ladder_fails)
    g2 = rlocal.max_decay_gain([[0.0]], [[1.0]], max_gain=10.0)
    assert any("undecided" in n for n in g2.notes)
    assert any("a faster one may exist" in n for n in g2.notes)
    assert g2.eigenvalues.real.max() < 0


def test_retrofit_design_collects_local_notes(monkeypatch):
    _corrupt_direct(monkeypatch)
    net = radial_feeder(2)
    d = retrofit_design(net, method="lmi", decay=1.0)
    assert any(n.startswith("'s1', 's2': the direct CLARABEL answer failed") for n in d.notes)
    assert d.verification["status"] == "stable"
