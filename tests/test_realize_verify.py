"""Observer realisations (``retro_lmi.observers.realize``) and design verification
(``retro_lmi.verification``).

The realisations are connected to the plant by hand and simulated exactly (matrix
exponentials of the joint system with the step reference as a constant state); the
verification numbers are compared with a brute force over all subsets built here from
the raw subsystem matrices.
"""

from __future__ import annotations

import itertools

import control
import networkx as nx
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from retro_lmi.generators import random_network
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.observers.local import riccati_gain
from retro_lmi.observers.realize import error_matrix, observer, retrofit_condition_markov
from retro_lmi.resilience import check_brute_force
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import verify_gains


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


def stacks(net, members):
    subs = [net.subsystems[k] for k in members]
    st = {k: _blkdiag([np.asarray(getattr(s, k), dtype=float) for s in subs])
          for k in ("A", "L", "W", "Z", "C", "E")}
    ps = np.concatenate([[0], np.cumsum([s.L.shape[1] for s in subs])]).astype(int)
    qs = np.concatenate([[0], np.cumsum([s.W.shape[0] for s in subs])]).astype(int)
    ids = [s.id for s in subs]
    M = np.zeros((ps[-1], qs[-1]))
    for (to, frm), Mij in net.couplings.items():
        if to in ids and frm in ids:
            i, j = ids.index(to), ids.index(frm)
            M[ps[i]:ps[i + 1], qs[j]:qs[j + 1]] = Mij
    st["M"] = M
    return st


def phi_inv(st, rhs):
    return np.linalg.solve(np.eye(st["Z"].shape[0]) - st["Z"] @ st["M"], rhs)


def ref_matrices(net, members, gains):
    """(A_cl, eq. 2 error, eq. 6 error in (e, chi)) from the definitions."""
    st = stacks(net, members)
    n = st["A"].shape[0]
    H = _blkdiag([np.asarray(gains[net.ids[k]], dtype=float) for k in members])
    G = phi_inv(st, st["W"])
    Acl = st["A"] + st["L"] @ st["M"] @ G
    Ccl = st["C"] + st["E"] @ st["M"] @ G
    # eq. 6 errors: omega = W e + Z M omega - W chi, psi = C e + E M omega, mu = H psi
    I_, Z0 = np.eye(n), np.zeros((n, n))
    Se, Sc = np.hstack([I_, Z0]), np.hstack([Z0, I_])
    omega = phi_inv(st, st["W"] @ (Se - Sc))
    psi = st["C"] @ Se + st["E"] @ st["M"] @ omega
    mu = H @ psi
    E6 = np.vstack([st["A"] @ Se + st["L"] @ st["M"] @ omega + mu, st["A"] @ Sc + mu])
    return Acl, Acl + H @ Ccl, E6


def abscissa(m) -> float:
    return float(np.max(np.linalg.eigvals(m).real))


def all_subsets(N):
    for k in range(1, N + 1):
        yield from itertools.combinations(range(N), k)


def own_worst(net, gains):
    """Brute force (value, fewest-member subset) per design: zero, conventional,
    retrofit."""
    vals = {"zero": {}, "conventional": {}, "retrofit": {}}
    for sub in all_subsets(net.N):
        Acl, E2, E6 = ref_matrices(net, sub, gains)
        vals["zero"][sub] = abscissa(Acl)
        vals["conventional"][sub] = abscissa(E2)
        vals["retrofit"][sub] = abscissa(E6)
    out = {}
    for d, v in vals.items():
        w = max(v.values())
        tol = 1e-9 * max(1.0, abs(w))
        sub = min((s for s, x in v.items() if x >= w - tol), key=lambda s: (len(s), s))
        out[d] = (w, [net.ids[k] for k in sub], v)
    return out


def with_refs(net: Network, rng) -> Network:
    """The same network with nonzero U and D (reference feedthrough)."""
    subs = []
    for s in net.subsystems:
        subs.append(Subsystem(s.id, s.A, s.L, s.W, s.C, B=s.B, Z=s.Z, E=s.E,
                              U=rng.standard_normal((s.q, s.m)),
                              D=rng.standard_normal((s.l, s.m))))
    return Network(subs, dict(net.couplings), name=net.name)


def networks():
    out = []
    rng = np.random.default_rng(55)
    specs = [(nx.path_graph(3), 2, 0.0, 0.0), (nx.cycle_graph(3), 1, 0.3, 0.5),
             (nx.DiGraph([(0, 1), (1, 2), (2, 0), (2, 3)]), 2, 0.3, 0.5),
             (nx.complete_graph(4), 1, 0.0, 0.5)]
    for k, (g, order, alg, ft) in enumerate(specs):
        for seed in range(50):
            net = random_network(g, order=order, algebraic=alg, feedthrough=ft,
                                 coupling=0.5, seed=100 * k + seed, name=f"net{k}")
            if check_brute_force(net).holds:
                out.append(with_refs(net, rng))
                break
    return out


NETS = networks()


# ================================================================ simulation by hand
def closed_loop(net, subset, obs):
    """Joint (plant Sigma_I, observer) with state (x, z, r) and r' = 0; returns the
    state matrix and the residual output map."""
    sub = net.subnetwork(subset)
    Acl, Bcl, Ccl, Dcl = sub.A_cl, sub.B_cl, sub.C_cl, sub.D_cl
    n, m, l_ = Acl.shape[0], Bcl.shape[1], Ccl.shape[0]
    nz = obs.A.shape[0]
    Boy, Bor = obs.B[:, :l_], obs.B[:, l_:]
    rs = obs.output_slice("residual")
    Ce, Dey, Der = obs.C[rs], obs.D[rs, :l_], obs.D[rs, l_:]
    F = np.block([
        [Acl, np.zeros((n, nz)), Bcl],
        [Boy @ Ccl, obs.A, Boy @ Dcl + Bor],
        [np.zeros((m, n + nz + m))],
    ])
    R = np.hstack([Dey @ Ccl, Ce, Dey @ Dcl + Der])
    Y = np.hstack([Ccl, np.zeros((l_, nz)), Dcl])
    return F, R, Y


def simulate(F, s0, dt, steps):
    """Exact samples s(k dt), k = 0..steps (one matrix exponential)."""
    step = sla.expm(F * dt)
    out = [s0]
    for _ in range(steps):
        out.append(step @ out[-1])
    return np.array(out)


@pytest.mark.parametrize("kind", ["eq2", "retrofit"])
def test_zero_initial_error_gives_zero_residual(kind):
    rng = np.random.default_rng(3)
    for net in NETS:
        gains = retrofit_design(net).gains
        for sub in [tuple(range(net.N)), (0,), (0, 1)]:
            obs = observer(net, gains, subset=sub, kind=kind)
            F, R, Y = closed_loop(net, sub, obs)
            n = net.subnetwork(sub).A_cl.shape[0]
            x0 = rng.standard_normal(n)
            r0 = rng.standard_normal(F.shape[0] - obs.A.shape[0] - n)
            z0 = x0 if kind == "eq2" else np.concatenate([x0, np.zeros(n)])
            s0 = np.concatenate([x0, z0, r0])
            traj = simulate(F, s0, 0.1, 80)
            eps = traj @ R.T
            y = traj @ Y.T
            assert np.abs(eps).max() <= 1e-9 * (1 + np.abs(y).max()), (net.name, sub, kind)
            assert np.abs(y).max() > 1e-3  # the plant does move


def test_nonzero_initial_error_residual_decays_retrofit_every_subset():
    rng = np.random.default_rng(4)
    for net in NETS:
        gains = retrofit_design(net).gains
        for sub in all_subsets(net.N):
            obs = observer(net, gains, subset=sub, kind="retrofit")
            F, R, _ = closed_loop(net, sub, obs)
            n = net.subnetwork(sub).A_cl.shape[0]
            m = F.shape[0] - 3 * n
            s0 = np.concatenate([rng.standard_normal(n), rng.standard_normal(2 * n),
                                 rng.standard_normal(m)])
            eig = np.linalg.eigvals(F[: 3 * n, : 3 * n])
            alpha = eig.real.max()
            assert alpha < 0
            T = 30.0 / abs(alpha)
            e0 = np.abs(R @ s0).max()
            eT = np.abs(R @ (sla.expm(F * T) @ s0)).max()
            assert e0 > 1e-6
            assert eT < 1e-6 * max(1.0, e0), (net.name, sub, e0, eT)


def test_conventional_residual_diverges_where_retrofit_converges():
    subs = [Subsystem(f"s{k}", [[-3.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]])
            for k in (1, 2, 3)]
    net = Network(subs, {("s1", "s2"): [[2.0]], ("s2", "s1"): [[2.0]],
                         ("s2", "s3"): [[-3.0]], ("s3", "s2"): [[3.0]]})
    gains = {k: np.array([[2.0]]) for k in net.ids}
    sub = ("s1", "s2")
    F2, R2, _ = closed_loop(net, sub, observer(net, gains, subset=sub, kind="eq2"))
    s0_2 = np.array([1.0, 0.5, 0.0, 0.0, 1.0, -1.0])  # x, x_hat = 0, r
    grow = np.abs(R2 @ sla.expm(F2 * 10.0) @ s0_2).max()
    assert grow > 1e3  # the +1 error mode of [[-1, 2], [2, -1]]
    F6, R6, _ = closed_loop(net, sub, observer(net, gains, subset=sub, kind="retrofit"))
    s0_6 = np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0, -1.0])  # x, x_hat, chi, r
    assert np.abs(R6 @ s0_6).max() > 0.1
    assert np.abs(R6 @ sla.expm(F6 * 30.0) @ s0_6).max() < 1e-8


def test_realisation_against_python_control_interconnection():
    # the same closed loop through python-control (series + feedback of y)
    net = NETS[1]
    gains = retrofit_design(net).gains
    sub = (0, 1)
    obs = observer(net, gains, subset=sub, kind="retrofit")
    plant = net.subnetwork(sub).to_statespace()  # r -> y
    l_ = plant.noutputs
    m = plant.ninputs
    # observer inputs [y; r]: augment the plant with r passthrough, then series
    aug = control.ss(plant.A, plant.B, np.vstack([plant.C, np.zeros((m, plant.nstates))]),
                     np.vstack([plant.D, np.eye(m)]))
    rs = obs.output_slice("residual")
    res_sys = control.ss(obs.A, obs.B, obs.C[rs], obs.D[rs])
    loop = control.series(aug, res_sys)  # r -> residual, zero for matched states
    t = np.linspace(0, 5, 201)
    resp = control.forced_response(loop, t, np.ones((m, t.size)))
    assert np.abs(resp.outputs).max() < 1e-8
    assert loop.noutputs == l_
    # and from a mismatched state it is nonzero and decays
    x0 = np.zeros(loop.nstates)
    x0[: plant.nstates] = 1.0
    resp2 = control.initial_response(loop, np.linspace(0, 60, 61), x0)
    out = np.atleast_2d(resp2.outputs)
    assert np.abs(out[:, 0]).max() > 1e-3 and np.abs(out[:, -1]).max() < 1e-6


# ================================================================ residual sign
def test_residual_sign_scalar_by_hand():
    a, lv, w, c, b, u, d, h = -1.0, 0.5, 2.0, 3.0, 1.5, 0.7, 0.4, -0.8
    s = Subsystem("s", [[a]], [[lv]], [[w]], [[c]], B=[[b]], U=[[u]], D=[[d]])
    net = Network([s])
    gains = {"s": np.array([[h]])}
    o2 = observer(net, gains, kind="eq2")
    # x_hat' = a x_hat + b r + h (y_hat - y), y_hat = c x_hat + d r, w_hat = w x_hat + u r
    np.testing.assert_allclose(o2.A, [[a + h * c]], atol=1e-15)
    np.testing.assert_allclose(o2.B, [[-h, b + h * d]], atol=1e-15)
    np.testing.assert_allclose(o2.C, [[c], [w], [-c]], atol=1e-15)
    np.testing.assert_allclose(o2.D, [[0, d], [0, u], [1, -d]], atol=1e-15)
    o6 = observer(net, gains, kind="retrofit")
    # chi' = a chi + mu, mu = h (y_hat - y), nu = -w chi in w_hat
    np.testing.assert_allclose(o6.A, [[a + h * c, 0], [h * c, a]], atol=1e-15)
    np.testing.assert_allclose(o6.B, [[-h, b + h * d], [-h, h * d]], atol=1e-15)
    np.testing.assert_allclose(o6.C, [[c, 0], [w, -w], [-c, 0]], atol=1e-15)
    np.testing.assert_allclose(o6.D, [[0, d], [0, u], [1, -d]], atol=1e-15)
    # residual = y - y_hat: with y = 1, r = 0 and zero states it is +1
    for o in (o2, o6):
        rs = o.output_slice("residual")
        np.testing.assert_allclose(o.D[rs] @ [1.0, 0.0], [1.0])
        assert o.outputs[rs][0].startswith("eps")
    # plant x = 1, estimate 0 (e = -1): residual c x - c x_hat = +3
    F, R, _ = closed_loop(net, None, o2)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [c])
    assert error_matrix(net, gains, kind="eq2")[0, 0] == pytest.approx(a + h * c)


# ===================================================== retrofit condition G K = 0
def gk(A, W, H, s, W_nu=None):
    """G_{omega(mu,nu)}(s) K(s) from the transfer functions (nu = -W_nu chi)."""
    W_nu = W if W_nu is None else W_nu
    n = A.shape[0]
    Rs = np.linalg.inv(s * np.eye(n) - A)
    K = np.vstack([H, -W_nu @ Rs @ H])  # (mu; nu) per unit psi
    q = W.shape[0]
    G = np.hstack([W @ Rs, np.eye(q)])  # omega from (mu; nu)
    return G @ K


def test_retrofit_condition_random():
    rng = np.random.default_rng(8)
    for _ in range(30):
        n, q, l_ = (int(v) for v in rng.integers(1, 5, 3))
        A = rng.standard_normal((n, n))
        W = rng.standard_normal((q, n))
        H = rng.standard_normal((n, l_))
        assert retrofit_condition_markov(A, W, H) < 1e-10
        W2 = W + 0.1 * rng.standard_normal((q, n))
        for s in rng.standard_normal(3) + 1j * rng.standard_normal(3):
            ref = np.linalg.norm(W, 2) * np.linalg.norm(H, 2) * np.linalg.norm(
                np.linalg.inv(s * np.eye(n) - A), 2)
            assert np.linalg.norm(gk(A, W, H, s)) < 1e-10 * max(1.0, ref)
            assert np.linalg.norm(gk(A, W, H, s, W2)) > 1e-6 * ref  # would be caught


def test_retrofit_condition_catches_a_perturbed_construction(monkeypatch):
    rng = np.random.default_rng(9)
    A = rng.standard_normal((3, 3))
    W = rng.standard_normal((2, 3))
    H = rng.standard_normal((3, 1))
    assert retrofit_condition_markov(A, W, H) < 1e-10
    real_series = control.series
    dW = 0.05 * rng.standard_normal((2, 3))

    def perturbed(K, G):  # nu = -(W + dW) chi instead of -W chi
        C = np.array(K.C, dtype=float)
        C[3:, :] -= dW
        return real_series(control.ss(K.A, K.B, C, K.D), G)

    monkeypatch.setattr(control, "series", perturbed)
    assert retrofit_condition_markov(A, W, H) > 1e-3


# ============================================================== verification
def verify_networks():
    out = []
    specs = [(nx.path_graph(4), 2, 0.0, 0.0), (nx.cycle_graph(5), 1, 0.3, 0.5),
             (nx.gnp_random_graph(5, 0.45, seed=3, directed=True), 1, 0.2, 0.3),
             (nx.gnp_random_graph(6, 0.35, seed=4, directed=True), 1, 0.0, 0.5),
             (nx.DiGraph([(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (4, 3), (5, 0)]), 2, 0.3,
              0.0),
             (nx.complete_graph(4), 2, 0.2, 0.4)]
    for k, (g, order, alg, ft) in enumerate(specs):
        g = nx.relabel_nodes(g, {v: i for i, v in enumerate(sorted(g.nodes()))})
        out.append(random_network(g, order=order, algebraic=alg, feedthrough=ft,
                                  coupling=0.8, seed=7000 + k, name=f"verify{k}"))
    # strong algebraic loops: local LQR gains in eq. 2 break a sub-network here
    out.append(random_network(nx.complete_graph(3), order=1, algebraic=0.8, feedthrough=1.0,
                              coupling=1.0, seed=31, name="verify-breaks"))
    return out


VNETS = verify_networks()


@pytest.mark.parametrize("net", VNETS, ids=lambda n: n.name)
def test_verify_exact_vs_brute_vs_own(net):
    gain_sets = {
        "riccati": retrofit_design(net).gains,
        "lqr-q100": {s.id: riccati_gain(s.A, s.C, Q=100.0).H for s in net.subsystems},
    }
    n_scc = sum(nx.is_strongly_connected(net.graph.subgraph(sub)) for sub in all_subsets(net.N))
    for label, gains in gain_sets.items():
        brute = verify_gains(net, gains, method="brute")
        exact = verify_gains(net, gains, method="exact")
        own = own_worst(net, gains)
        assert brute.method == "brute" and exact.method == "exact"
        assert brute.subsets_total == exact.subsets_total == 2**net.N - 1
        for d in ("zero", "conventional", "retrofit"):
            b, e = brute[d], exact[d]
            assert b.subsets_checked == 2**net.N - 1
            assert e.subsets_checked == n_scc
            np.testing.assert_allclose(e.worst_abscissa, b.worst_abscissa, rtol=1e-9,
                                       atol=1e-12)
            assert e.worst_subset == b.worst_subset, (label, d)
            w, sub, vals = own[d]
            np.testing.assert_allclose(b.worst_abscissa, w, rtol=1e-8, atol=1e-10)
            assert b.worst_subset == sub, (label, d)
            n_unst = sum(v >= -1e-9 for v in vals.values())
            assert b.n_unstable == n_unst, (label, d)
            full = tuple(range(net.N))
            np.testing.assert_allclose(b.full_abscissa, vals[full], rtol=1e-8, atol=1e-10)
        assert brute["retrofit"].theorem_max_error < 1e-8
        assert exact["retrofit"].theorem_max_error < 1e-8
        assert brute["retrofit"].retrofit_condition_max < 1e-10
        for s in net.subsystems:
            np.testing.assert_allclose(brute["retrofit"].local_abscissa[s.id],
                                       abscissa(s.A + gains[s.id] @ s.C), rtol=1e-10)


def test_verify_counts_instabilities_somewhere():
    # the comparison above is not vacuous: some network / gains break eq. 2 somewhere
    broken = 0
    for net in VNETS:
        gains = {s.id: riccati_gain(s.A, s.C, Q=100.0).H for s in net.subsystems}
        broken += verify_gains(net, gains)["conventional"].n_unstable > 0
    assert broken >= 1


def mixed_measurements() -> Network:
    """Two scalar subsystems with 1 and 2 measurements (n, p, q equal)."""
    s1 = Subsystem("a", [[-1.0]], [[1.0]], [[0.5]], [[1.0]])
    s2 = Subsystem("b", [[-2.0]], [[1.0]], [[0.5]], [[1.0], [2.0]])
    return Network([s1, s2], {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})


def test_observer_with_mixed_measurements():
    net = mixed_measurements()
    gains = retrofit_design(net).gains
    assert gains["a"].shape == (1, 1) and gains["b"].shape == (1, 2)
    for sub in all_subsets(2):
        _, E2, E6 = ref_matrices(net, sub, gains)
        np.testing.assert_allclose(error_matrix(net, gains, sub, kind="eq2"), E2, atol=1e-12)
        np.testing.assert_allclose(error_matrix(net, gains, sub), E6, atol=1e-12)


def test_verify_with_mixed_measurements():
    net = mixed_measurements()
    gains = retrofit_design(net).gains
    rep = verify_gains(net, gains, method="brute")
    own = own_worst(net, gains)
    for d in ("zero", "conventional", "retrofit"):
        np.testing.assert_allclose(rep[d].worst_abscissa, own[d][0], rtol=1e-9)


def test_verify_bad_arguments():
    net = VNETS[0]
    gains = retrofit_design(net).gains
    with pytest.raises(ValueError, match="design 'naive'"):
        verify_gains(net, gains, designs=("naive",))
    with pytest.raises(ValueError, match="method"):
        verify_gains(net, gains, method="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_brute"):
        verify_gains(net, gains, method="brute", max_brute=3)
    bad = dict(gains)
    bad["s1"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="'s1'.*expected shape"):
        verify_gains(net, bad)
    missing = {k: v for k, v in gains.items() if k != "s2"}
    with pytest.raises(ValueError, match="missing gains.*s2"):
        verify_gains(net, missing)


def test_error_matrix_matches_reference():
    for net in NETS:
        gains = retrofit_design(net).gains
        for sub in all_subsets(net.N):
            _, E2, E6 = ref_matrices(net, sub, gains)
            np.testing.assert_allclose(error_matrix(net, gains, sub, kind="eq2"), E2,
                                       rtol=1e-10, atol=1e-10)
            # the (e, chi) error system of eq. 6: same matrix up to rounding
            np.testing.assert_allclose(error_matrix(net, gains, sub, kind="retrofit"), E6,
                                       rtol=1e-10, atol=1e-10)


def test_theorem_on_realisation_spectrum():
    rng = np.random.default_rng(12)
    for net in NETS:
        gains = {s.id: riccati_gain(s.A, s.C, Q=float(rng.uniform(0.1, 50))).H
                 for s in net.subsystems}
        for sub in all_subsets(net.N):
            Acl, _, E6 = ref_matrices(net, sub, gains)
            want = np.concatenate([np.linalg.eigvals(Acl)] + [
                np.linalg.eigvals(net.subsystems[k].A + gains[net.ids[k]]
                                  @ net.subsystems[k].C) for k in sub])
            got = np.linalg.eigvals(observer(net, gains, subset=sub).error_A)
            cost = np.abs(got[:, None] - want[None, :])
            r, c = linear_sum_assignment(cost)
            assert np.max(cost[r, c] / np.maximum(1, np.abs(want[c]))) < 1e-8


# ====================================== issue 10: a design's own check agrees with verify
def test_naive_and_conventional_design_checks_agree_with_verify_and_brute_force():
    """The stability a design verified before returning its gains (strongly connected
    blocks, numerics.abscissa_bounds) is the one verify and a brute force over all
    subsets (eigenvalues of whole small matrices, built here) find."""
    from retro_lmi.observers.designs import conventional_design, naive_design

    small = [n for n in NETS if n.N <= 4][:3]
    assert small
    for net in small:
        nv = naive_design(net, decay=0.2)
        own = own_worst(net, nv.gains)["conventional"][0]  # eq. 2 over every subset
        assert own < -0.2
        np.testing.assert_allclose(nv.verification["worst_abscissa"], own, rtol=1e-8,
                                   atol=1e-10)
        assert nv.verification["worst_abscissa_bound"] >= own - 1e-12
        rep = verify_gains(net, nv.gains, designs=("conventional",), method="brute")
        np.testing.assert_allclose(rep["conventional"].worst_abscissa, own, rtol=1e-8,
                                   atol=1e-10)
        cv = conventional_design(net, decay=0.2)
        full = tuple(range(net.N))
        np.testing.assert_allclose(cv.verification["worst_abscissa"],
                                   abscissa(ref_matrices(net, full, cv.gains)[1]),
                                   rtol=1e-8, atol=1e-10)
        rep = verify_gains(net, cv.gains, designs=("conventional",), method="brute")
        np.testing.assert_allclose(rep["conventional"].full_abscissa,
                                   cv.verification["worst_abscissa"], rtol=1e-8, atol=1e-10)
