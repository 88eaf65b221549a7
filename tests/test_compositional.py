"""The aggregate and compositional certificates of Assumption 1 against brute force.

Everything is re-derived here, independently of retro_lmi.resilience.compositional:

* soundness: whenever a certificate ``holds`` with decay ``a``, numpy eigenvalues of the
  principal block submatrix of ``A_cl = A + L M W`` over every nonempty subset (these
  networks have no algebraic loops) have real parts ``< -a``; conversely a network with
  a subset of abscissa ``>= 0`` (or ``>= -decay``) is never certified;
* the certificates' own inequalities (local blocks, coupling bounds, comparison matrix;
  local dissipation LMIs, the coupling form ``H`` built here from ``M``), and the
  consequence of the compositional proof that ``blkdiag(P_i)`` is a quadratic Lyapunov
  function of every sub-network (so it can never hold on :func:`hard_cluster`);
* the decay option, ``members``, algebraic loops, bad options, a single subsystem, and
  networks of 2000 subsystems.

Nothing here depends on wall-clock time.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable, Iterator

import networkx as nx
import numpy as np
import pytest

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import (
    fragile_triangle,
    hard_cluster,
    passive_network,
    plant_unstable_pair,
    random_network,
    random_tree_network,
)
from retro_lmi.resilience.compositional import (
    aggregate_certificate,
    compositional_certificate,
)
from retro_lmi.system import Network, Subsystem

Case = tuple[str, Network]


# ------------------------------------------------------------------ brute force
def _acl(net: Network) -> np.ndarray:
    st = net.stacked
    return np.asarray(st["A"] + st["L"] @ st["M"] @ st["W"])


def _subsets(members: tuple[int, ...]) -> Iterator[tuple[int, ...]]:
    for r in range(1, len(members) + 1):
        yield from itertools.combinations(members, r)


def _state_index(net: Network, sub: tuple[int, ...]) -> np.ndarray:
    off = net.offsets["n"]
    return np.concatenate([np.arange(off[k], off[k + 1]) for k in sub])


def _abscissas(net: Network, members: tuple[int, ...] | None = None
               ) -> dict[tuple[int, ...], float]:
    """numpy abscissa of A_cl(I) for every nonempty subset I of ``members``."""
    acl = _acl(net)
    mem = tuple(range(net.N)) if members is None else members
    out = {}
    for sub in _subsets(mem):
        idx = _state_index(net, sub)
        out[sub] = float(np.linalg.eigvals(acl[np.ix_(idx, idx)]).real.max())
    return out


# ------------------------------------------------------------------ families
def _with_couplings(net: Network, fn: Callable[[str, str, np.ndarray], np.ndarray | None]
                    ) -> Network:
    cpl = {}
    for (to, frm), m in net.couplings.items():
        new = fn(to, frm, np.array(m, dtype=float))
        if new is not None:
            cpl[(to, frm)] = new
    return Network(net.subsystems, cpl, name=net.name + " (perturbed)")


def _symmetrised(net: Network) -> Network:
    """Every pair ``M_ji := M_ij^T`` for ``i < j`` (symmetric instead of skew)."""
    pos = net.index

    def fn(to: str, frm: str, m: np.ndarray) -> np.ndarray:
        if pos[to] < pos[frm]:
            return m
        return np.array(net.couplings[(frm, to)], dtype=float).T

    return _with_couplings(net, fn)


def _with_self(net: Network, g: np.random.Generator, scale: float) -> Network:
    """Add random self-couplings ``M_ii`` (part of a subsystem: ``A_i + L_i M_ii W_i``)."""
    cpl = dict(net.couplings)
    for s in net.subsystems:
        cpl[(s.id, s.id)] = scale * g.standard_normal((s.p, s.q))
    return Network(net.subsystems, cpl, name=net.name + " (self-coupled)")


def _passive_cases() -> list[Case]:
    out = []
    tops = ("tree", "path", "grid", "random")
    for k in range(16):
        N = 3 + k % 6
        out.append(("passive", passive_network(
            N, order=1 + k % 3, topology=tops[k % 4], degree=2.5,
            strictness=(0.05, 0.2, 1.0)[k % 3], seed=100 + k)))
    return out


def _tree_cases() -> list[Case]:
    out = []
    for k in range(14):
        N = 3 + k % 6
        out.append(("tree", random_tree_network(
            N, order=1 + k % 2, coupling=(0.5, 0.8, 0.95)[k % 3], seed=200 + k)))
    return out


def _perturbed_cases() -> list[Case]:
    """Scaled couplings, symmetric instead of skew ones, unstable subsystems."""
    g = np.random.default_rng(300)
    out: list[Case] = []
    for k in range(8):   # lossless couplings scaled up: still lossless, still stable
        net = passive_network(3 + k % 6, topology=("tree", "random")[k % 2], seed=310 + k)
        f = float(g.uniform(2.0, 6.0))
        out.append(("scaled", _with_couplings(net, lambda a, b, m, f=f: f * m)))
    for k in range(8):   # a tree's couplings scaled past its small-gain bound
        net = random_tree_network(3 + k % 6, seed=320 + k)
        f = float(g.uniform(1.0, 12.0))
        out.append(("scaled", _with_couplings(net, lambda a, b, m, f=f: f * m)))
    for k in range(10):  # symmetric instead of skew couplings, small to large
        net = passive_network(3 + k % 6, topology=("path", "tree", "grid")[k % 3],
                              strictness=0.5, seed=330 + k)
        f = (0.15, 0.5, 1.5, 3.0, 6.0)[k % 5]
        out.append(("symmetric", _symmetrised(
            _with_couplings(net, lambda a, b, m, f=f: f * m))))
    for k in range(6):   # an unstable subsystem
        N = 3 + k % 6
        out.append(("unstable", passive_network(N, topology="random", unstable=[k % N],
                                                seed=340 + k)))
    return out


def _mixed_cases() -> list[Case]:
    """Full network stable with a subset not; random networks of every port shape,
    with self-couplings; lossless ones with self-couplings."""
    g = np.random.default_rng(301)
    out: list[Case] = [("fragile", fragile_triangle())]
    for k in range(5):
        net, _ = plant_unstable_pair(random_tree_network(4 + k, seed=350 + k),
                                     strength=1.2 + 0.2 * k)
        out.append(("fragile", net))
    # fragile by a seeded search: scalar units, random couplings (the first 4 found)
    found = 0
    for seed in range(1000):
        h = np.random.default_rng(seed)
        N = 3 + seed % 3
        units = [Subsystem(f"u{k}", [[-h.uniform(0.5, 1.5)]], [[1.0]], [[1.0]], [[1.0]])
                 for k in range(N)]
        cpl = {(f"u{i}", f"u{j}"): [[2.0 * h.standard_normal()]]
               for i in range(N) for j in range(N) if i != j and h.uniform() < 0.7}
        net = Network(units, cpl, name=f"fragile search {seed}")
        ab = _abscissas(net)
        if ab[tuple(range(N))] < 0 <= max(ab.values()):
            out.append(("fragile", net))
            found += 1
            if found == 4:
                break
    assert found == 4
    # random networks: square and non-square ports, self-couplings, directed graphs
    for k in range(12):
        N = 3 + k % 6
        graph = (nx.path_graph(N), nx.cycle_graph(N), nx.star_graph(N - 1),
                 nx.gnp_random_graph(N, 0.5, seed=k, directed=True))[k % 4]
        p = 1 + k % 2
        q = p if k % 3 else 3 - p
        net = random_network(graph, order=1 + k % 3, inputs=p, outputs=q,
                             coupling=(0.1, 0.3, 0.8)[k % 3], seed=360 + k)
        if k % 2:
            net = _with_self(net, g, 0.3)
        out.append(("random", net))
    for k in range(4):   # lossless with self-couplings (still lossless if M_ii skew <= 0)
        net = passive_network(3 + k, topology="tree", seed=380 + k)
        out.append(("passive+self", _with_couplings(
            _with_self(net, g, 0.0), lambda a, b, m: m - 0.3 * np.eye(1) if a == b else m)))
    return out


FAMILIES: dict[str, Callable[[], list[Case]]] = {
    "passive": _passive_cases,
    "tree": _tree_cases,
    "perturbed": _perturbed_cases,
    "mixed": _mixed_cases,
}


def _run(cases: list[Case]) -> tuple[Counter[str], list[dict[str, object]]]:
    """Both certificates and the brute force on every case; soundness asserted."""
    seen: Counter[str] = Counter()
    rows = []
    for fam, net in cases:
        ab = _abscissas(net)
        worst = max(ab.values())
        agg = aggregate_certificate(net)
        com = compositional_certificate(net)
        for tag, c in (("aggregate", agg), ("compositional", com)):
            assert c.applicable
            seen[f"{fam}/{tag}/{'holds' if c.holds else 'fails'}"] += 1
            if c.holds:
                assert c.decay >= 0
                assert worst < -c.decay, (fam, net.name, tag, worst, c.decay)
        if worst >= 0:
            seen[f"{fam}/some subset unstable"] += 1
            assert not agg.holds and not com.holds, (fam, net.name)
            if ab[tuple(range(net.N))] < 0:
                seen[f"{fam}/full stable, a subset not"] += 1
        rows.append({"family": fam, "net": net, "worst": worst, "agg": agg, "com": com})
    return seen, rows


# ------------------------------------------------------------------ 2. re-derived
def _coupling(net: Network, i: int, j: int) -> np.ndarray:
    si, sj = net.subsystems[i], net.subsystems[j]
    return np.array(net.couplings.get((si.id, sj.id), np.zeros((si.p, sj.q))), dtype=float)


def _check_aggregate(net: Network, c: object, asked: float) -> None:
    mem = c.members
    assert c.holds and len(c.P) == len(mem) == c.mu.size == c.d.size
    for t, k in enumerate(mem):
        s = net.subsystems[k]
        P = np.asarray(c.P[t])
        assert np.allclose(P, P.T)
        assert np.linalg.eigvalsh(P)[0] > 0
        ahat = s.A + s.L @ _coupling(net, k, k) @ s.W
        lhs = 2 * c.mu[t] * P - (ahat.T @ P + P @ ahat)
        assert np.linalg.eigvalsh((lhs + lhs.T) / 2)[0] >= -1e-12 * np.linalg.norm(P)
    # every coupling inside members has its bound, and each bound holds
    where = {k: t for t, k in enumerate(mem)}
    want = {(where[net.index[to]], where[net.index[frm]])
            for (to, frm), m in net.couplings.items()
            if to != frm and net.index[to] in where and net.index[frm] in where
            and np.any(m)}
    assert {(i, j) for i, j, _ in c.gamma} == want
    G = np.diag(np.asarray(c.mu, dtype=float))
    for ti, tj, gam in c.gamma:
        assert gam >= 0
        si, sj = net.subsystems[mem[ti]], net.subsystems[mem[tj]]
        K = si.L @ _coupling(net, mem[ti], mem[tj]) @ sj.W
        lhs = gam**2 * np.asarray(c.P[tj]) - K.T @ np.asarray(c.P[ti]) @ K
        assert np.linalg.eigvalsh((lhs + lhs.T) / 2)[0] >= -1e-12 * np.linalg.norm(lhs)
        G[ti, tj] = gam
    d = np.asarray(c.d, dtype=float)
    assert np.all(d > 0)
    Gd = G @ d
    assert np.all(Gd + asked * d < 0)
    assert c.decay >= asked
    assert np.all(Gd + c.decay * d <= 1e-12 * (np.abs(G) @ d))
    assert c.beta == pytest.approx(float(np.min(-Gd / d)), rel=1e-9, abs=1e-12)


def _check_compositional(net: Network, c: object, asked: float,
                         subsets: bool = True) -> None:
    import scipy.sparse as sp
    from scipy.linalg import block_diag

    mem = c.members
    assert c.holds and c.decay >= asked
    assert len(c.P) == len(c.Q) == len(c.S) == len(c.R) == c.tau.size == len(mem)
    for t, k in enumerate(mem):
        s = net.subsystems[k]
        P, Q, S, R = (np.asarray(x, dtype=float) for x in (c.P[t], c.Q[t], c.S[t], c.R[t]))
        assert P.shape == (s.n, s.n) and Q.shape == (s.p, s.p)
        assert S.shape == (s.p, s.q) and R.shape == (s.q, s.q)
        assert np.linalg.eigvalsh(P)[0] > 0
        assert np.linalg.eigvalsh((Q + Q.T) / 2)[0] >= 0     # the subset argument needs it
        assert c.tau[t] > 0
        ahat = s.A + c.decay * np.eye(s.n)                   # without the self-coupling
        # [[A^T P + P A + tau I, P L], [L^T P, 0]] - [v; W x]^T Pi [v; W x] < 0
        X = np.zeros((s.n + s.p, s.n + s.p))
        X[:s.n, :s.n] = ahat.T @ P + P @ ahat + c.tau[t] * np.eye(s.n)
        X[:s.n, s.n:] = P @ s.L
        X[s.n:, :s.n] = s.L.T @ P
        X[s.n:, s.n:] -= Q
        X[:s.n, s.n:] -= s.W.T @ S.T
        X[s.n:, :s.n] -= S @ s.W
        X[:s.n, :s.n] -= s.W.T @ R @ s.W
        assert np.linalg.eigvalsh((X + X.T) / 2)[-1] < 0
    # H = M^T Q M + M^T S + S^T M + R over the members' channels, weakly dominant
    pv = np.concatenate([np.arange(net.offsets["p"][k], net.offsets["p"][k + 1])
                         for k in mem])
    qw = np.concatenate([np.arange(net.offsets["q"][k], net.offsets["q"][k + 1])
                         for k in mem])
    Mf = sp.csr_matrix(net.sparse["M"])[pv][:, qw]
    Qb, Sb, Rb = (sp.block_diag([np.asarray(x) for x in xs], format="csr")
                  for xs in (c.Q, c.S, c.R))
    H = sp.csr_matrix(Mf.T @ Qb @ Mf + Mf.T @ Sb + Sb.T @ Mf + Rb)
    assert abs(H - H.T).max() <= 1e-12 * (abs(H).max() + 1)
    diag = H.diagonal()
    rows = np.asarray(abs(H).sum(axis=1)).ravel()
    off = rows - np.abs(diag)
    assert np.all(diag <= 0)
    assert np.all(-diag - off >= -1e-12 * (rows + 1))
    assert float(np.min(-diag - off)) == pytest.approx(c.slack, rel=1e-6, abs=1e-9)
    if H.shape[0] <= 300:
        Hd = H.toarray()
        assert np.linalg.eigvalsh(Hd)[-1] <= 1e-10 * (np.abs(Hd).max() + 1)
    if not subsets:
        return
    # the proof's consequence: blkdiag(P_i) is a Lyapunov function of every sub-network,
    # (A_cl(I) + a I)^T P_I + P_I (A_cl(I) + a I) <= -blkdiag(tau_i I)
    acl = _acl(net)
    where = {k: t for t, k in enumerate(mem)}
    for sub in _subsets(mem):
        idx = _state_index(net, sub)
        A = acl[np.ix_(idx, idx)] + c.decay * np.eye(idx.size)
        P = block_diag(*[np.asarray(c.P[where[k]]) for k in sub])
        T = np.concatenate([np.full(net.subsystems[k].n, c.tau[where[k]]) for k in sub])
        lyap = A.T @ P + P @ A + np.diag(T)
        assert np.linalg.eigvalsh((lyap + lyap.T) / 2)[-1] <= 1e-9 * (np.linalg.norm(lyap) + 1)


def _expect(fam: str, seen: Counter[str], n: int) -> None:
    """The families are not vacuous: certificates hold, unstable subsets occur."""
    if fam == "passive":
        assert seen["passive/compositional/holds"] == n      # lossless: always
        assert seen["passive/some subset unstable"] == 0
    elif fam == "tree":
        assert seen["tree/aggregate/holds"] == n
        assert seen["tree/compositional/holds"] >= 0.8 * n
        assert seen["tree/some subset unstable"] == 0
    elif fam == "perturbed":
        assert seen["unstable/some subset unstable"] == 6
        assert seen["symmetric/some subset unstable"] >= 2
        assert seen["scaled/some subset unstable"] >= 1
        assert seen["scaled/compositional/holds"] >= 8      # the scaled lossless ones
        assert seen["symmetric/compositional/holds"] + seen["symmetric/aggregate/holds"] >= 2
        assert sum(v for k, v in seen.items() if k.endswith("aggregate/holds")) >= 3
    else:
        assert seen["fragile/some subset unstable"] == 10
        assert seen["fragile/full stable, a subset not"] >= 5
        assert seen["random/some subset unstable"] >= 2
        assert seen["random/aggregate/holds"] + seen["random/compositional/holds"] >= 3
        assert seen["passive+self/compositional/holds"] == 4


@pytest.mark.parametrize("fam", sorted(FAMILIES))
def test_soundness_and_rederived(fam: str) -> None:
    """1. soundness against brute force; 2. every holding certificate re-derived; 3. on
    some of them, a positive decay proved only below the true margin, none above it."""
    seen, rows = _run(FAMILIES[fam]())
    _expect(fam, seen, len(rows))
    for r in rows:
        net = r["net"]
        if r["agg"].holds:
            _check_aggregate(net, r["agg"], 0.0)
        if r["com"].holds:
            _check_compositional(net, r["com"], 0.0)
    for r in rows[::5]:
        net, worst = r["net"], float(r["worst"])
        if worst >= 0:
            continue
        for fn in (aggregate_certificate, compositional_certificate):
            c = fn(net, decay=0.5 * -worst)
            if c.holds:
                assert c.decay >= 0.5 * -worst and worst < -c.decay
            assert not fn(net, decay=1.01 * -worst).holds


def test_rederived_with_decay() -> None:
    net = random_tree_network(6, seed=7)
    worst = max(_abscissas(net).values())
    a = aggregate_certificate(net, decay=0.3 * -worst)
    _check_aggregate(net, a, 0.3 * -worst)
    c = compositional_certificate(passive_network(6, topology="grid", seed=7), decay=0.05)
    _check_compositional(passive_network(6, topology="grid", seed=7), c, 0.05)


def test_no_compositional_certificate_on_hard_clusters() -> None:
    """Every subset stable, no block-diagonal Lyapunov function (a Farkas witness, see
    tests/test_generators_search.py): the compositional certificate would give one."""
    for order, seed in ((1, None), (2, None), (2, 3), (3, 4)):
        net = hard_cluster(order=order, seed=seed)
        worst = max(_abscissas(net).values())
        assert worst < 0
        assert not compositional_certificate(net).holds
        a = aggregate_certificate(net)
        if a.holds:
            assert worst < -a.decay


# ------------------------------------------------------------------ 3. decay
@pytest.mark.parametrize("make", [
    lambda: passive_network(5, topology="random", seed=11),
    lambda: passive_network(6, topology="tree", strictness=1.0, seed=12),
    lambda: random_tree_network(6, seed=13),
    lambda: random_tree_network(4, order=1, coupling=0.5, seed=14),
])
def test_decay_beyond_the_true_margin_never_holds(make: Callable[[], Network]) -> None:
    net = make()
    margin = -max(_abscissas(net).values())
    assert margin > 0
    held = 0
    for fn in (aggregate_certificate, compositional_certificate):
        held += fn(net).holds
        for ask in (margin * (1 + 1e-6), margin + 0.01, 2 * margin, 10 * margin):
            c = fn(net, decay=ask)
            assert not c.holds and c.applicable
        c = fn(net, decay=0.9 * margin)   # may or may not hold, but never wrongly
        if c.holds:
            assert margin > c.decay >= 0.9 * margin
    assert held >= 1


def test_aggregate_decay_monotone() -> None:
    """The aggregate's blocks do not depend on the decay asked: it holds for every decay
    below the one it proves, and not above."""
    net = random_tree_network(7, seed=21)
    c = aggregate_certificate(net)
    assert c.holds
    assert aggregate_certificate(net, decay=0.99 * c.decay).holds
    assert not aggregate_certificate(net, decay=1.01 * c.decay).holds


# ------------------------------------------------------------------ 4. edge cases
def test_members_strict_subset() -> None:
    # unit 0 unstable: the whole network fails, the others are certified
    net = passive_network(6, topology="random", degree=3.0, unstable=[0], seed=31)
    assert not compositional_certificate(net).holds
    assert not aggregate_certificate(net).holds
    mem = (1, 2, 3, 4, 5)
    worst = max(_abscissas(net, mem).values())
    c = compositional_certificate(net, members=[5, 3, 1, 2, 4, 3])   # unsorted, repeated
    assert c.members == mem and c.holds and worst < -c.decay
    _check_compositional(net, c, 0.0)
    tree = random_tree_network(7, seed=32)
    sub = (0, 2, 3, 6)
    a = aggregate_certificate(tree, members=sub)
    assert a.members == sub and a.holds
    assert max(_abscissas(tree, sub).values()) < -a.decay
    _check_aggregate(tree, a, 0.0)
    for fn in (aggregate_certificate, compositional_certificate):
        for bad in ([], [7], [-1], [0, 99]):
            with pytest.raises(InvalidOptionError):
                fn(tree, members=bad)


def test_algebraic_loops_not_applicable() -> None:
    net = random_network(nx.cycle_graph(4), coupling=0.1, algebraic=0.3, seed=41)
    assert net.has_algebraic_loops
    for fn in (aggregate_certificate, compositional_certificate):
        c = fn(net)
        assert not c.applicable and not c.holds and c.reason
    # loops only at unit 0: the members without it are a network without loops
    base = random_tree_network(5, seed=42)
    subs = list(base.subsystems)
    s0 = subs[0]
    subs[0] = Subsystem(s0.id, s0.A, s0.L, s0.W, s0.C, B=s0.B, Z=0.2 * np.ones((1, 1)))
    mixed = Network(tuple(subs), base.couplings)
    for fn in (aggregate_certificate, compositional_certificate):
        c = fn(mixed)
        assert not c.applicable and not c.holds
        c = fn(mixed, members=[0, 1])
        assert not c.applicable and not c.holds
        c = fn(mixed, members=[1, 2, 3, 4])
        assert c.applicable
        if c.holds:
            assert max(_abscissas(mixed, (1, 2, 3, 4)).values()) < -c.decay


@pytest.mark.parametrize("decay", [-1.0, -1e-12, math.nan, math.inf, -math.inf, "0.1",
                                   None])
def test_bad_decay(decay: object) -> None:
    net = passive_network(3, seed=51)
    for fn in (aggregate_certificate, compositional_certificate):
        with pytest.raises(InvalidOptionError):
            fn(net, decay=decay)  # type: ignore[arg-type]


def test_single_subsystem() -> None:
    stable = Network([Subsystem("a", [[-1.0, 2.0], [-2.0, -1.0]], [[1.0], [0.0]],
                                [[0.0, 1.0]], [[1.0, 0.0]])])
    unstable = Network([Subsystem("a", [[0.1, 2.0], [-2.0, 0.1]], [[1.0], [0.0]],
                                  [[0.0, 1.0]], [[1.0, 0.0]])])
    # a self-coupling k that destabilises: A + L k W = [[-1, 2 + k], [-2, -1]], with
    # k = -4 eigenvalues -1 +/- 2
    selfish = Network(stable.subsystems, {("a", "a"): [[-4.0]]})
    assert float(np.linalg.eigvals(_acl(selfish)).real.max()) == pytest.approx(1.0)
    for fn in (aggregate_certificate, compositional_certificate):
        c = fn(stable)
        assert c.holds and c.members == (0,) and 0 < c.decay < 1.0
        assert not fn(unstable).holds
        assert not fn(selfish).holds
        assert not fn(stable, decay=1.0).holds
    _check_aggregate(stable, aggregate_certificate(stable), 0.0)
    _check_compositional(stable, compositional_certificate(stable), 0.0)


# ------------------------------------------------------------------ 5. scale
def test_scale_compositional_2000() -> None:
    net = passive_network(2000, topology="random", seed=61)
    c = compositional_certificate(net)
    assert c.holds and len(c.P) == 2000
    _check_compositional(net, c, 0.0, subsets=False)


def test_scale_aggregate_2000() -> None:
    tree = random_tree_network(2000, seed=62)
    a = aggregate_certificate(tree)
    assert a.holds and a.beta > 0.1
    _check_aggregate(tree, a, 0.0)


def test_local_sdps_on_a_process_pool_give_the_serial_answer():
    """The chunks of local SDPs as tasks of a pool (issue 21, item 3): the same supplies,
    so the same certificate, as in this process."""
    from retro_lmi.numerics import COMPOSITIONAL_CHUNK
    from retro_lmi.parallel import open_pool

    net = passive_network(2 * COMPOSITIONAL_CHUNK + 40, topology="random", seed=3)
    serial = compositional_certificate(net)
    with open_pool(net.restrict([0]), jobs=2, backend="processes") as pool:
        pooled = compositional_certificate(net, pool=pool)
    assert serial.holds and pooled.holds
    assert pooled.decay == serial.decay
    assert np.array_equal(pooled.tau, serial.tau)
    assert all(np.array_equal(a, b) for a, b in zip(pooled.P, serial.P, strict=True))


class _FailingPool:
    """A pool that runs its first task and then fails like a Dask cluster whose comms
    time out."""

    slots = 2

    def __init__(self) -> None:
        self._tasks: dict[int, tuple[object, tuple[object, ...]]] = {}
        self.served = 0

    @property
    def pending(self) -> int:
        return len(self._tasks)

    def submit(self, func, args):  # type: ignore[no-untyped-def]
        tok = len(self._tasks) + 1000 * self.served
        self._tasks[tok] = (func, args)
        return tok

    def wait_any(self):  # type: ignore[no-untyped-def]
        if self.served:
            raise TimeoutError("timed out after 60 s.")
        tok, (func, args) = next(iter(self._tasks.items()))
        del self._tasks[tok]
        self.served += 1
        return [(tok, func(None, *args))]

    def cancel(self, tok: int) -> None:
        self._tasks.pop(tok, None)


def test_a_failing_pool_falls_back_to_this_process_with_a_note():
    """A cluster that fails after one chunk: the other chunks run here, the certificate
    is the serial one, and the notes say what happened."""
    from retro_lmi.numerics import COMPOSITIONAL_CHUNK

    net = passive_network(2 * COMPOSITIONAL_CHUNK + 40, topology="random", seed=3)
    serial = compositional_certificate(net)
    pool = _FailingPool()
    got = compositional_certificate(net, pool=pool)
    assert pool.served == 1
    assert got.holds and got.decay == serial.decay
    assert np.array_equal(got.tau, serial.tau)
    assert any("the task pool failed (TimeoutError: timed out after 60 s.) after 1 of"
               in n for n in got.notes), got.notes
