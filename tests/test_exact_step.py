"""The exact step (issue 20, item 2): blocks the float enclosures leave open are decided
in exact rational arithmetic on the stored floats.

The truth these tests compare with is independent of :mod:`retro_lmi.exact` (no flint,
no Routh scheme): either known by construction (dyadic eigenvalues, block triangular
matrices conjugated by unimodular integer matrices, checked exactly in Fractions) or
computed by the small Fraction oracle below (closed loop by Gauss-Jordan, characteristic
polynomial by Faddeev-LeVerrier, Hurwitz determinants as determinants of the explicit
Hurwitz matrix).
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from retro_lmi import exact, numerics
from retro_lmi.kernels import closed_loop_batches, evaluate_components
from retro_lmi.resilience import check_assumption1, check_brute_force, check_exact
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import verify_gains

F = Fraction
EPS12 = 9 * 2.0**-42          # ~ 2.05e-12, dyadic: k * EPS12 is exact for small k
METHODS = ("exact", "brute", "auto", "search")


# ----------------------------------------------------------------- Fraction oracle
def fmat(a):
    return [[F(float(x)) for x in row] for row in np.atleast_2d(np.asarray(a, float))]


def mul(a, b):
    return [[sum((a[i][k] * b[k][j] for k in range(len(b))), F(0)) for j in range(len(b[0]))]
            for i in range(len(a))]


def add(a, b):
    return [[x + y for x, y in zip(r, s, strict=True)] for r, s in zip(a, b, strict=True)]


def eye(n, c=None):
    c = F(1) if c is None else c
    return [[c if i == j else F(0) for j in range(n)] for i in range(n)]


def det(a):
    a = [row[:] for row in a]
    n, d = len(a), F(1)
    for c in range(n):
        p = next((r for r in range(c, n) if a[r][c] != 0), None)
        if p is None:
            return F(0)
        if p != c:
            a[c], a[p] = a[p], a[c]
            d = -d
        d *= a[c][c]
        for r in range(c + 1, n):
            f = a[r][c] / a[c][c]
            for k in range(c, n):
                a[r][k] -= f * a[c][k]
    return d


def solve(a, b):
    n = len(a)
    m = [a[i][:] + b[i][:] for i in range(n)]
    for c in range(n):
        p = next(r for r in range(c, n) if m[r][c] != 0)
        m[c], m[p] = m[p], m[c]
        piv = m[c][c]
        m[c] = [x / piv for x in m[c]]
        for r in range(n):
            if r != c and m[r][c] != 0:
                f = m[r][c]
                m[r] = [x - f * y for x, y in zip(m[r], m[c], strict=True)]
    return [row[n:] for row in m]


def charpoly(a):
    """Faddeev-LeVerrier: coefficients of det(sI - A), descending (monic)."""
    n = len(a)
    coeffs = [F(1)]
    mk = [[F(0)] * n for _ in range(n)]
    c = F(1)
    for k in range(1, n + 1):
        mk = add(mul(a, mk), eye(n, c))
        am = mul(a, mk)
        c = -sum((am[i][i] for i in range(n)), F(0)) / k
        coeffs.append(c)
    return coeffs


def hurwitz_dets(coeffs):
    n = len(coeffs) - 1

    def co(k):
        return coeffs[k] if 0 <= k <= n else F(0)

    h = [[co(2 * (j + 1) - (i + 1)) for j in range(n)] for i in range(n)]
    return [det([row[:k] for row in h[:k]]) for k in range(1, n + 1)]


def oracle_stable(a, margin=0.0):
    """Exact: abscissa(a) < -margin (a: Fraction matrix)."""
    n = len(a)
    if n == 0:
        return True
    shifted = add(a, eye(n, F(margin)))
    return all(d > 0 for d in hurwitz_dets(charpoly(shifted)))


def oracle_closed_loop(net, members):
    """A_cl(I) in Fractions from the stored floats (None when ill-posed)."""
    st_ = net.stacked
    ix, iv, iw = (net.signal_indices(members, s) for s in "npq")
    A = fmat(st_["A"][np.ix_(ix, ix)])
    if iv.size == 0 or iw.size == 0:
        return A
    L, W = fmat(st_["L"][np.ix_(ix, iv)]), fmat(st_["W"][np.ix_(iw, ix)])
    Z, M = fmat(st_["Z"][np.ix_(iw, iv)]), fmat(st_["M"][np.ix_(iv, iw)])
    phi = add(eye(iw.size), [[-x for x in r] for r in mul(Z, M)])
    if det(phi) == 0:
        return None
    return add(A, mul(mul(L, M), solve(phi, W)))


def oracle_verdict(net, margin=0.0):
    """'holds' / 'fails' over every strongly connected sub-network."""
    g = net.graph
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), k):
            if not nx.is_strongly_connected(g.subgraph(sub)):
                continue
            a = oracle_closed_loop(net, list(sub))
            if a is None or not oracle_stable(a, margin):
                return "fails"
    return "holds"


# ----------------------------------------------------------------- constructions
def unimodular(ops, n):
    """T and T^-1 (integer, exact) from elementary row operations (i, j, c)."""
    T, Ti = eye(n), eye(n)
    for i, j, c in ops:
        E, Ei = eye(n), eye(n)
        E[i][j], Ei[i][j] = F(c), F(-c)
        T, Ti = mul(E, T), mul(Ti, Ei)
    return T, Ti


def representable(a):
    return all(F(float(x)) == x for row in a for x in row)


def network_from_matrix(a, sizes, z=None):
    """Subsystems on the diagonal blocks of ``a`` (L = W = I, C = I), couplings the
    off-diagonal blocks: A_cl(full) = a exactly when there are no loops. ``z`` (a float)
    gives every subsystem Z = z I (algebraic loops)."""
    arr = np.array([[float(x) for x in row] for row in a])
    off = np.concatenate([[0], np.cumsum(sizes)])
    subs, coup = [], {}
    for i, n in enumerate(sizes):
        blk = arr[off[i]:off[i + 1], off[i]:off[i + 1]]
        kw = {} if z is None else {"Z": z * np.eye(n)}
        subs.append(Subsystem(f"s{i}", blk, np.eye(n), np.eye(n), np.eye(n), **kw))
    for i, j in itertools.permutations(range(len(sizes)), 2):
        blk = arr[off[i]:off[i + 1], off[j]:off[j + 1]]
        if np.any(blk):
            coup[(f"s{i}", f"s{j}")] = blk
    return Network(subs, coup)


def marginal_pair(delta):
    """Two scalar subsystems whose pair has the eigenvalues ``delta`` and -1 exactly
    (a = -1/2 + delta, b = -1/2, x y = 1/4 + delta/2 with x = 1024: trace delta - 1,
    determinant -delta); the singletons -1/2 + delta and -1/2 are stable. The coupling
    1024 makes the block far from normal: its float enclosure is wider than 1e-11."""
    d = F(delta)
    a = [[F(-1, 2) + d, F(1024)], [(F(1, 4) + d / 2) / 1024, F(-1, 2)]]
    assert representable(a)
    tr, dt = a[0][0] + a[1][1], a[0][0] * a[1][1] - a[0][1] * a[1][0]
    assert (tr, dt) == (d - 1, -d)          # (s - delta)(s + 1)
    return network_from_matrix(a, [1, 1])


def jordan_network():
    """A Jordan block at -2^-10 (~ -1e-3) under the unimodular similarity
    T = [[1000, 999], [1, 1]] (condition ~ 2e6): A = -mu I + T N T^-1 with
    T N T^-1 = [[-1000, 10^6], [-1, 1000]]; cascaded into a stable scalar."""
    mu = F(-1, 1024)
    R = [[mu, F(1)], [F(0), mu]]
    T = [[F(1000), F(999)], [F(1), F(1)]]
    Ti = [[F(1), F(-999)], [F(-1), F(1000)]]
    assert mul(T, Ti) == eye(2)
    a = mul(mul(T, R), Ti)
    assert a == [[mu - 1000, F(10**6)], [F(-1), mu + 1000]]
    assert representable(a)
    arr = np.array([[float(x) for x in r] for r in a])
    assert 1e6 < np.linalg.cond(np.array([[1000.0, 999.0], [1.0, 1.0]])) < 1e7
    s = [Subsystem("j", arr, np.eye(2), np.eye(2), np.eye(2)),
         Subsystem("k", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])]
    return Network(s, {("k", "j"): [[1.0, 0.0]]})


def ring3():
    """-I + P: three scalar subsystems A_i = -1 with unit couplings around the ring
    (eigenvalues -1 + cube roots of unity: exactly 0 is one)."""
    s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "abc"]
    return Network(s, {("b", "a"): [[1.0]], ("c", "b"): [[1.0]], ("a", "c"): [[1.0]]})


def z_loop():
    """Two scalar subsystems, A = -1, L = W = C = 1, Z = 1, couplings 0.5 both ways.

    By hand: w = x + Z v and v = M w with M = [[0, 1/2], [1/2, 0]], so
    w = (I - M)^-1 x, det(I - M) = 3/4, (I - M)^-1 = (4/3) [[1, 1/2], [1/2, 1]],
    M (I - M)^-1 = [[1/3, 2/3], [2/3, 1/3]] and A_cl = -I + that
    = [[-2/3, 2/3], [2/3, -2/3]]: trace -4/3, determinant 0, eigenvalues 0 and -4/3.
    The singletons are -1 + 0 (no self-coupling): stable. Assumption 1 fails.
    """
    s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]})
    acl = oracle_closed_loop(net, [0, 1])
    assert acl == [[F(-2, 3), F(2, 3)], [F(2, 3), F(-2, 3)]]
    return net


CASES = {
    "plus_2e-12": (lambda: marginal_pair(EPS12), "fails"),
    "minus_2e-12": (lambda: marginal_pair(-EPS12), "holds"),
    "jordan": (jordan_network, "holds"),
    "ring": (ring3, "fails"),
    "z_loop": (z_loop, "fails"),
}


# ----------------------------------------------------------------- named cases
@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("method", METHODS)
def test_cases_decided_by_every_method(name, method):
    make, truth = CASES[name]
    net = make()
    assert oracle_verdict(net) == truth
    rep = check_assumption1(net, method=method, budget=120)
    assert rep.verdict == truth, (rep.reason, rep.notes)
    assert rep.n_undecided == 0


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("method", ("exact", "brute"))
def test_cases_undecided_without_exact_step(name, method):
    """The float enclosures alone cannot decide these (so the tests above can fail)."""
    net = CASES[name][0]()
    rep = check_assumption1(net, method=method, exact_step=False)
    assert rep.verdict == "undecided"
    assert "exact step" not in rep.reason


@pytest.mark.parametrize("method", ("auto", "search"))
def test_auto_and_search_without_exact_step_never_wrong(method):
    """Off, auto and search answer today's way: right (a certificate may prove a holding
    case) or undecided, never wrong."""
    for make, truth in CASES.values():
        rep = check_assumption1(make(), method=method, exact_step=False, budget=120)
        assert rep.verdict in ("undecided", truth)


def test_vague_rows_decided():
    """I - Z M singular to working precision (det 2^-52) but invertible: A_cl cannot be
    formed in floats (float verdict undecided); the exact closed loop is unstable
    (A_cl = -I + M (I - M)^-1 with M (I - M)^-1 = (1/det) [[m, 1], [m, m]], m = 1 - 2^-52,
    trace 2m/det - 2 > 0)."""
    m2 = 1.0 - 2.0**-52
    s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[1.0]], ("b", "a"): [[m2]]})
    acl = oracle_closed_loop(net, [0, 1])
    assert acl is not None and not oracle_stable(acl)
    batch = next(b for b in closed_loop_batches(net, [(0, 1)]))
    assert batch.well_posed[0] and not np.isfinite(batch.scale[0])
    assert batch.bounds(exact_step=False).classify()[0] == numerics.UNDECIDED
    assert batch.bounds().classify()[0] == numerics.UNSTABLE
    assert check_exact(net).verdict == "fails"
    assert check_exact(net, exact_step=False).verdict == "undecided"


def test_margin_shift_exact():
    """Stable at margin 0, but an eigenvalue exactly at -margin is unstable."""
    mu = 2.0**-10
    net = jordan_network()
    assert check_exact(net, margin=mu / 2).verdict == "holds"
    assert check_exact(net, margin=mu).verdict == "fails"
    assert oracle_verdict(net, mu) == "fails" and oracle_verdict(net, mu / 2) == "holds"


def test_classify_honours_exact_margins():
    b = numerics.AbscissaBounds(np.zeros(2), np.full(2, -1.0), np.full(2, 1.0), np.ones(2),
                                exact=np.array([1, -1], dtype=np.int8), exact_margin=0.5)
    assert b.classify(0.5).tolist() == [1, -1]
    assert b.classify(0.25).tolist() == [1, 0]     # unstable at 0.5 says nothing at 0.25
    assert b.classify(0.75).tolist() == [0, -1]    # stable at 0.5 says nothing at 0.75
    old = numerics.AbscissaBounds(np.zeros(1), np.full(1, -1.0), np.ones(1), np.ones(1))
    assert old.exact is None and old.classify().tolist() == [0]


def test_over_budget_reason_reaches_report(monkeypatch):
    monkeypatch.setattr(exact, "EXACT_MAX_STATES", 1)
    rep = check_exact(marginal_pair(EPS12))
    assert rep.verdict == "undecided"
    assert "exact step: block of 2 states would need about" in rep.reason
    assert "limit 1 states" in rep.reason
    assert "budget" in rep.advice
    ev = evaluate_components(marginal_pair(EPS12), np.array([3]))
    assert ev.exact_skipped is not None and ev.exact_skipped[0] == 2


def test_time_cap_per_batch_leaves_the_rest_undecided_with_the_reason(monkeypatch):
    # a cap already used up before the first block: nothing is attempted, the verdict is
    # undecided (never a guess) and the reason names the cap
    monkeypatch.setattr(exact, "EXACT_CALL_SECONDS", -1.0)
    rep = check_exact(marginal_pair(EPS12))
    assert rep.verdict == "undecided"
    assert "left open after" in rep.reason and "per batch" in rep.reason


def test_cli_no_exact_step(tmp_path):
    from cli_helpers import invoke

    from retro_lmi.io import write_system

    path = tmp_path / "ring.json"
    write_system(path, ring3())
    rc_on, out_on, _ = invoke("check", path, "--method", "exact", "--json")
    rc_off, out_off, _ = invoke("check", path, "--method", "exact", "--json",
                                "--no-exact-step")
    assert (rc_on, rc_off) == (1, 3), (out_on, out_off)


# ----------------------------------------------------------------- Hurwitz minors
@settings(deadline=None, max_examples=200)
@given(st.lists(st.fractions(min_value=-4, max_value=4, max_denominator=6),
                min_size=1, max_size=8))
@example([F(0)])
@example([F(0), F(1)])
def test_hurwitz_minors_against_determinants(tail):
    coeffs = [F(1)] + tail
    want = hurwitz_dets(coeffs)
    got = [F(int(d.p), int(d.q)) for d in exact.hurwitz_minors(coeffs)]
    # the scheme stops at the first minor <= 0
    k = next((i + 1 for i, d in enumerate(want) if d <= 0), len(want))
    assert got == want[:k]


# ----------------------------------------------------------------- determinants
def fraction_det_is_zero(Z, M):
    q = Z.shape[0]
    phi = add(eye(q), [[-x for x in r] for r in mul(fmat(Z), fmat(M))])
    return det(phi) == 0


@settings(deadline=None, max_examples=100)
@given(st.integers(1, 6), st.integers(1, 4), st.integers(0, 2**31 - 1), st.booleans())
@example(2, 2, 0, True)
def test_det_is_zero_against_fractions(q, p, seed, singular):
    rng = np.random.default_rng(seed)
    Z = rng.integers(-3, 4, (q, p)) / 4.0
    M = rng.integers(-3, 4, (p, q)) / 2.0
    if singular:   # make I - Z M singular: Z M has the eigenvalue 1
        v = rng.integers(1, 3, (q, 1)).astype(float)
        u = np.zeros((1, q))
        u[0, 0] = 1.0 / v[0, 0]
        Z, M = v, u
    assert exact.exact_det_is_zero(Z, M) == fraction_det_is_zero(Z, M)


def test_det_limit_raised():
    assert numerics.EXACT_DET_MAX >= 200
    Z = np.eye(numerics.EXACT_DET_MAX + 1) / 2
    assert exact.exact_det_is_zero(Z, np.eye(Z.shape[0])) is None


# ----------------------------------------------------------------- property tests
EIGS = [0.0, 2.0**-40, -(2.0**-40), EPS12, -EPS12, -0.125, -1.0]


@st.composite
def near_marginal(draw):
    """A block upper triangular R with dyadic eigenvalues (1x1 blocks, and 2x2 blocks
    [[a, b], [-c, a]] with eigenvalues a +- i sqrt(bc)), conjugated by a unimodular
    integer matrix, split into 1-3 subsystems (optionally with loops Z = z I)."""
    sizes = draw(st.lists(st.integers(1, 3), min_size=1, max_size=3))
    n = sum(sizes)
    R = eye(n, F(0))
    i = 0
    while i < n:
        a = F(draw(st.sampled_from(EIGS)))
        if i + 1 < n and draw(st.booleans()):
            b, c = draw(st.sampled_from([1, 2])), draw(st.sampled_from([1, 2]))
            R[i][i] = R[i + 1][i + 1] = a
            R[i][i + 1], R[i + 1][i] = F(b), F(-c)
            i += 2
        else:
            R[i][i] = a
            i += 1
    for r in range(n):
        for c in range(r + 1, n):
            if R[r][c] == 0 and not (c == r + 1 and R[c][r] != 0):
                R[r][c] = F(draw(st.integers(-2, 2)))
    ops = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1),
                                  st.integers(-3, 3)), max_size=4))
    T, Ti = unimodular([(i, j, c) for i, j, c in ops if i != j], n)
    a = mul(mul(T, R), Ti)
    assume(representable(a))
    loops = draw(st.sampled_from([None, None, 0.5, 1.0]))
    worst = max(float(R[k][k]) for k in range(n))
    return a, sizes, loops, worst


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.filter_too_much])
@given(near_marginal(), st.booleans())
@example(([[F(0)]], [1], None, 0.0), True)
@example(([[F(EPS12), F(3)], [F(0), F(-1)]], [1, 1], None, EPS12), True)
@example(([[F(-EPS12), F(1)], [F(-1), F(-EPS12)]], [2], 1.0, -EPS12), False)
def test_never_a_wrong_sign(case, exact_step):
    a, sizes, z, worst = case
    net = network_from_matrix(a, sizes, z)
    if z is None:   # the full network's spectrum is known by construction
        full = oracle_closed_loop(net, list(range(net.N)))
        assert full == a
        assert oracle_stable(a) == (worst < 0)
    # every strongly connected block: the exact step never leaves one open (they are
    # small) and no verdict, float or exact, has the wrong sign
    g = net.graph
    blocks = [sub for k in range(1, net.N + 1) for sub in itertools.combinations(
        range(net.N), k) if nx.is_strongly_connected(g.subgraph(sub))]
    for batch in closed_loop_batches(net, blocks):
        codes = batch.bounds(exact_step=exact_step).classify()
        for row, code, ok in zip(batch.rows, codes, batch.well_posed, strict=True):
            acl = oracle_closed_loop(net, [int(x) for x in row])
            assert ok == (acl is not None)
            if acl is None:
                continue
            want = numerics.STABLE if oracle_stable(acl) else numerics.UNSTABLE
            if exact_step:
                assert code == want, (row, a, sizes, z)
            else:
                assert code in (want, numerics.UNDECIDED), (row, a, sizes, z)
    truth = oracle_verdict(net)
    for check in (check_exact, check_brute_force):
        rep = check(net, exact_step=exact_step)
        if exact_step:
            assert rep.verdict == truth, (rep.reason, a, sizes, z)
        else:
            assert rep.verdict in (truth, "undecided"), (a, sizes, z)


# ----------------------------------------------------------------- verify
def single(a):
    """One subsystem with A = -I, C = I and gains H = a + I: the conventional and the
    retrofit error matrices are A + H C = a exactly (a's entries and a + I are floats)."""
    arr = np.array([[float(x) for x in r] for r in a])
    n = arr.shape[0]
    net = Network([Subsystem("s", -np.eye(n), np.eye(n), np.eye(n), np.eye(n))], {})
    H = arr + np.eye(n)
    assert np.array_equal(-np.eye(n) + H @ np.eye(n), arr)
    return net, {"s": H}


@pytest.mark.parametrize("delta,status", [(EPS12, "unstable"), (-EPS12, "stable"),
                                          (0.0, "unstable")])
def test_verify_decides_marginal_error_matrix(delta, status):
    d = F(delta)
    a = [[F(-1, 2) + d, F(1024)], [(F(1, 4) + d / 2) / 1024, F(-1, 2)]]
    assert oracle_stable(a) == (status == "stable")
    net, gains = single(a)
    on = verify_gains(net, gains, designs=("zero", "conventional", "retrofit"))
    off = verify_gains(net, gains, designs=("zero", "conventional", "retrofit"),
                       exact_step=False)
    assert on["zero"].status == off["zero"].status == "stable"
    for design in ("conventional", "retrofit"):
        assert on[design].status == status
        assert off[design].status == "undecided"


def test_verify_decides_marginal_conventional_on_pair():
    """Eq. 2 on a two-subsystem network: A_cl(I) + H_I C_cl(I) formed exactly."""
    net = marginal_pair(-EPS12)
    # H = 0 on one subsystem, a stabilising scalar on the other: the pair's error
    # matrix is the exactly stable (but float-undecided) A_cl with a shifted entry
    gains = {"s0": np.zeros((1, 1)), "s1": np.zeros((1, 1))}
    on = verify_gains(net, gains, designs=("conventional",))
    off = verify_gains(net, gains, designs=("conventional",), exact_step=False)
    assert on["conventional"].status == "stable"
    assert off["conventional"].status == "undecided"
