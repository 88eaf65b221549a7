"""The eigenvector-free (real Schur form) tier of :func:`retro_lmi.numerics.radius_bounds`:
circles ``|z| = r`` (and small circles around the top eigenvalue) decided by the
comparison matrix of the quasi-triangular factor.

Every expected value is independent of the code under test: the verdicts and the
enclosures are checked in exact rational arithmetic (``exact_schur_stability`` decides
``rho(A) < r`` for the float matrix itself and any rational ``r``), the 2 x 2 circle
bounds against ``sigma_min`` from the closed form of a 2 x 2 matrix in 60-digit mpmath
arithmetic, the counts against numpy's eigenvalues. No timing.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator

import mpmath
import numpy as np
import pytest

from retro_lmi import numerics as nm
from retro_lmi.exact import exact_schur_stability, fmpq_matrix
from retro_lmi.numerics import STABLE, UNDECIDED, UNSTABLE, radius_bounds

flint = pytest.importorskip("flint")



@pytest.fixture
def counts() -> Iterator[Counter[str]]:
    old = nm._TIER_COUNTS
    nm._TIER_COUNTS = Counter()
    try:
        yield nm._TIER_COUNTS
    finally:
        nm._TIER_COUNTS = old


class _Exact:
    """Exact facts about the spectral radius of a float matrix (the exact rational it
    stores): the roots of its rational characteristic polynomial isolated in 200-bit
    ball arithmetic (python-flint), so ``lo <= rho <= hi`` with ``hi - lo`` about
    1e-60; a comparison inside that ball (never met here) goes to
    ``exact_schur_stability``."""

    def __init__(self, A: np.ndarray) -> None:
        self.Aq = fmpq_matrix(A)
        old = flint.ctx.prec
        flint.ctx.prec = 200
        try:
            mods = [abs(c) for c, _ in self.Aq.charpoly().complex_roots()]
            self.lo = max((m.lower() for m in mods), key=float)
            self.hi = max((m.upper() for m in mods), key=float)
            for m in mods:   # the max of the points, decided exactly among near-ties
                self.lo = m.lower() if m.lower() > self.lo else self.lo
                self.hi = m.upper() if m.upper() > self.hi else self.hi
        finally:
            flint.ctx.prec = old

    def below(self, x: float) -> bool:
        """``rho(A) < 1 + x``, exactly (``1 + x`` taken exactly)."""
        return self._less(flint.arb(1) + flint.arb(float(x)), -float(x))

    def below_radius(self, r: float) -> bool:
        """``rho(A) < r``, exactly."""
        return self._less(flint.arb(float(r)), 1.0 - float(r))

    def _less(self, r: object, margin: float) -> bool:
        old = flint.ctx.prec
        flint.ctx.prec = 200
        try:
            if self.hi < r:
                return True
            if self.lo >= r:
                return False
            # a tie within 1e-60: the exact Routh test (its margin must be exact)
            assert flint.arb(1) - flint.arb(margin) == r
        finally:
            flint.ctx.prec = old
        return bool(exact_schur_stability(self.Aq, margin) == STABLE)

    def verdict(self, margin: float) -> int:
        """The exact verdict against ``1 - margin``."""
        return STABLE if self.below(-margin) else UNSTABLE


def _check_exact(ex: _Exact, lower: float, upper: float, code: int, margin: float) -> None:
    """``lower <= rho(A) - 1 <= upper`` and the verdict against ``1 - margin``, exactly."""
    if np.isfinite(upper):
        # rho <= 1 + upper (the bounds are strict where the Schur tier proves them)
        assert ex.below(float(np.nextafter(upper, np.inf))), (upper, margin)
    if np.isfinite(lower):
        assert not ex.below(lower), (lower, margin)           # rho >= 1 + lower
    if code != UNDECIDED:
        assert ex.verdict(margin) == code, (code, margin, lower, upper)


def _orth(rng: np.random.Generator, d: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    return q * np.sign(np.diag(r))


def _spectrum(rng: np.random.Generator, d: int, rho: float) -> np.ndarray:
    """Quasi-diagonal real matrix: real eigenvalues of both signs and complex pairs (2 x 2
    blocks ``[[a, w t], [-w / t, a]]``, far from normal for large ``t``), spectral radius
    ``rho`` reached by a random one of them."""
    D = np.zeros((d, d))
    k = 0
    while k < d:
        if k + 1 < d and rng.random() < 0.5:
            mod, ang = rho * rng.uniform(0.2, 1.0), rng.uniform(0.05, np.pi - 0.05)
            t = 10 ** rng.uniform(-1, 1)
            a, w = mod * np.cos(ang), mod * np.sin(ang)
            D[k:k + 2, k:k + 2] = [[a, w * t], [-w / t, a]]
            k += 2
        else:
            D[k, k] = rho * rng.uniform(-1.0, 1.0)
            k += 1
    top = float(np.abs(np.linalg.eigvals(D)).max())
    return D * (rho / top)


def _matrix(rng: np.random.Generator, d: int, family: str, rho: float) -> np.ndarray:
    if family == "ginibre":
        G = rng.standard_normal((d, d)) / np.sqrt(d)
        return G * (rho / float(np.abs(np.linalg.eigvals(G)).max()))
    if family == "jordan":
        # Jordan chains of length 3 with eigenvalues clustered (1e-4) near the circle,
        # of both signs, behind a mildly ill-conditioned similarity
        lam = rho * np.where(rng.random(d) < 0.5, 1.0, -1.0) * (1 - 1e-4 * rng.random(d))
        lam[0] = rho
        J = np.diag(lam) + np.diag((np.arange(d - 1) % 3 != 2).astype(float) * 0.3, 1)
        S = np.eye(d) + 0.3 * rng.standard_normal((d, d)) / np.sqrt(d)
        return np.asarray(S @ J @ np.linalg.inv(S))
    D = _spectrum(rng, d, rho)
    beta = {"normal": 0.0, "nonnormal": 0.5, "strongly_nonnormal": 2.0}[family]
    U = np.triu(rng.standard_normal((d, d)), 1) * beta / np.sqrt(d)
    U[D != 0] = 0.0
    Q = _orth(rng, d)
    return np.asarray(Q @ (D + U) @ Q.T)


FAMILIES = ["ginibre", "normal", "nonnormal", "strongly_nonnormal", "jordan"]


def _sizes(rng: np.random.Generator, n: int, largest: int = 60) -> list[int]:
    """Half of them up to 12 states (Henrici's tier first), half from 13 to ``largest``."""
    small = rng.integers(2, 13, n // 2)
    large = rng.integers(13, largest + 1, n - n // 2)
    return [int(x) for x in np.concatenate([small, large])]


@pytest.mark.parametrize("family", FAMILIES)
def test_radius_bounds_agree_with_the_exact_verdicts(family: str, counts: Counter[str]
                                                     ) -> None:
    """Random matrices of 2..60 states with the spectral radius near ``1 - margin``
    (within 1e-1 .. 1e-7, either side): wherever a tier decides, in particular the Schur
    tier, the verdict is the exact one and the enclosure holds exactly."""
    rng = np.random.default_rng(100 + FAMILIES.index(family))
    by_schur = {STABLE: 0, UNSTABLE: 0}
    calls = 0
    for d in _sizes(rng, 40, 36 if family == "jordan" else 60):
        margin = float(rng.choice([0.0, 0.0, 0.05, 0.3]))
        level = 1.0 - margin
        rel = float(rng.choice([-1e-1, -1e-3, -1e-5, -1e-7, 1e-7, 1e-5, 1e-3, 1e-1]))
        A = _matrix(rng, d, family, level * (1 + rel))
        ex = _Exact(A)
        for m in (margin, margin + 0.5 * rel * level, 0.0):
            before = counts["radius_schur"]
            b = radius_bounds(A[None], margin=m)
            code = int(b.classify(m)[0])
            _check_exact(ex, float(b.lower[0]), float(b.upper[0]), code, m)
            calls += 1
            if counts["radius_schur"] > before:
                assert code != UNDECIDED
                by_schur[code] += 1
    assert sum(counts.values()) == calls
    # the tier does decide (large blocks have no Henrici tier), both ways
    assert by_schur[STABLE] + by_schur[UNSTABLE] >= calls // 4, (by_schur, dict(counts))
    assert min(by_schur.values()) > 0, by_schur


def test_schur_tier_directly_on_small_and_large_blocks() -> None:
    """The circle tier alone (any size, before Bauer-Fike): its verdicts and bounds are
    exact wherever it decides; a numpy cross-check where the gap is clear."""
    rng = np.random.default_rng(7)
    decided = {STABLE: 0, UNSTABLE: 0}
    for trial in range(100):
        d = int(rng.integers(2, 31))
        family = FAMILIES[trial % len(FAMILIES)]
        rho0 = float(rng.choice([0.5, 0.9, 0.999, 1.0001, 1.01, 1.3]))
        A = _matrix(rng, d, family, rho0)
        ex = _Exact(A)
        rho = float(np.abs(np.linalg.eigvals(A)).max())
        T, lam, formed = nm._schur_forms(A[None])
        mod = np.abs(lam).max(axis=-1)
        err = nm.EIG_BACKWARD_FACTOR * d * nm.EPS * nm._frob(A[None])
        for m in (0.0, 1.0 - rho * (1 + 1e-3), 1.0 - rho * (1 - 1e-3), 0.2):
            code, bound = nm._schur_tier(T, formed, mod, err, m, circles=True)
            c, r = int(code[0]), float(bound[0])
            if c == STABLE:
                assert r < 1.0 - m
                assert ex.below_radius(r)                             # rho < r
                assert ex.verdict(m) == STABLE
                assert rho < r * (1 + 1e-9)                           # numpy agrees
            elif c == UNSTABLE:
                assert r >= 1.0 - m
                assert not ex.below_radius(r)                         # rho >= r
                assert ex.verdict(m) == UNSTABLE
                assert rho > r * (1 - 1e-9)
            if c != UNDECIDED:
                decided[c] += 1
    assert decided[STABLE] > 60 and decided[UNSTABLE] > 60, decided


def test_isolating_circle_around_the_top_eigenvalue() -> None:
    """Near-critical unstable Ginibre blocks (circles ``|z| = r`` run through a crowd of
    eigenvalues): the small circle around the top eigenvalue proves ``rho > |c| - r``."""
    rng = np.random.default_rng(11)
    won = 0
    for _ in range(40):
        d = int(rng.integers(20, 50))
        A = _matrix(rng, d, "ginibre", 1.0 + float(rng.uniform(1e-3, 5e-2)))
        T, lam, formed = nm._schur_forms(A[None])
        err = nm.EIG_BACKWARD_FACTOR * d * nm.EPS * nm._frob(A[None])
        ok, bound = nm._schur_isolated(T, formed, lam, err, 0.0)
        if ok[0]:
            won += 1
            lo = float(bound[0])
            assert 1.0 < lo < float(np.abs(lam).max())
            assert not _Exact(A).below(lo - 1.0)                       # rho >= lo exactly
    assert won >= 36, won
    # a margin that leaves no disk (1 - margin <= 0), and an empty batch: nothing decided
    ok, _ = nm._schur_isolated(T, formed, lam, err, 1.0)
    assert not ok.any()
    ok, _ = nm._schur_isolated(T[:0], formed[:0], lam[:0], err[:0], 0.0)
    assert ok.size == 0


def test_tier_decides_most_of_a_benchmark_batch(counts: Counter[str]) -> None:
    """The random stacks of ``benchmarks/bench_discrete.py`` (rho near 1 for about half):
    above Henrici's size the Schur tier decides most blocks, Bauer-Fike the exceptions,
    and every verdict is the exact one."""
    rng = np.random.default_rng(0)
    for b, d, share in [(120, 12, 0.97), (40, 40, 0.8)]:
        counts.clear()
        stack = rng.standard_normal((b, d, d)) / np.sqrt(d)
        bd = radius_bounds(stack)
        assert sum(counts.values()) == b
        assert counts["radius_schur"] >= share * b, dict(counts)
        assert counts["radius_undecided"] == 0
        code = bd.classify()
        for k in range(b):
            assert _Exact(stack[k]).verdict(0.0) == code[k]
        # numpy's radius inside the enclosures (clear gaps only)
        rho = np.abs(np.linalg.eigvals(stack)).max(axis=-1) - 1.0
        assert np.all(bd.lower <= rho + 1e-12) and np.all(rho <= bd.upper + 1e-12)


def _sigma_min_2x2(X: np.ndarray) -> mpmath.mpf:
    """``sigma_min`` of a complex 2 x 2 matrix in 60-digit arithmetic: ``sigma_min =
    (sqrt(f + 2 |det|) - sqrt(f - 2 |det|)) / 2`` with ``f = ||X||_F^2``."""
    with mpmath.workdps(60):
        x = [[mpmath.mpc(complex(X[i, j])) for j in range(2)] for i in range(2)]
        f = sum(abs(x[i][j]) ** 2 for i in range(2) for j in range(2))
        det = abs(x[0][0] * x[1][1] - x[0][1] * x[1][0])
        return (mpmath.sqrt(f + 2 * det) - mpmath.sqrt(max(f - 2 * det, 0))) / 2


def _block(rng: np.random.Generator) -> np.ndarray:
    """A 2 x 2 block with a complex pair as LAPACK standardises it (equal diagonal),
    sometimes with a slightly unequal diagonal; ``b c < 0`` with ``|b| / |c|`` up to 1e6."""
    m = float(rng.uniform(-1.2, 1.2))
    w = float(10 ** rng.uniform(-3, 0))
    t = float(10 ** rng.uniform(-3, 3))
    b, c = w * t, -w / t
    if rng.random() < 0.5:
        b, c = -b, -c
    e = m + (float(rng.uniform(-1e-9, 1e-9)) if rng.random() < 0.3 else 0.0)
    return np.array([[m, b], [c, e]])


def _diagonal(B: np.ndarray, r: float, center: complex | None) -> tuple[float, int]:
    """``(s, outside)`` of the circle diagonal for the single 2 x 2 block ``B``."""
    a = np.array([[B[0, 0], B[1, 1]]])
    e = np.array([[B[1, 1], 0.0]])
    b = np.array([[B[0, 1], 0.0]])
    c = np.array([[B[1, 0], 0.0]])
    pair = np.array([[True, False]])
    single = np.zeros((1, 2), dtype=bool)
    cen = None if center is None else np.array([center])
    s, count = nm._circle_diagonal(np.array([[r]]), a, e, b, c, single, pair, cen)
    return float(s[0, 0, 0]), int(count[0, 0])


@pytest.mark.parametrize("centred", [False, True])
def test_two_by_two_circle_bound(centred: bool) -> None:
    """The lower bound ``s`` of ``sigma_min(zI - B)`` on the circle, against sigma_min at
    sampled points of the circle (and at the points nearest the eigenvalues), and the
    count of eigenvalues outside against numpy."""
    rng = np.random.default_rng(3 + centred)
    positive = 0
    for _ in range(150):
        B = _block(rng)
        lam = np.linalg.eigvals(B)
        center = complex(lam[np.argmax(lam.imag)]) if centred else 0.0
        if centred:
            center += complex(*rng.uniform(-1e-3, 1e-3, 2))
        dist = np.abs(lam - center)
        # radii: far, near and very near an eigenvalue
        near = float(dist.max()) * (1 + float(rng.choice([1e-1, 1e-4, -1e-4, -1e-1, 3.0])))
        r = abs(near) if not centred else float(rng.uniform(0.1, 0.9)) * abs(lam[0].imag)
        if r <= 0:
            continue
        s, outside = _diagonal(B, r, center if centred else None)
        if s <= 0:
            continue
        positive += 1
        assert outside == int(np.sum(dist > r))
        phis = list(np.linspace(0, 2 * np.pi, 65)[:-1])
        for lam_k in lam:
            phis.append(float(np.angle(lam_k - center)))
        for phi in phis:
            z = center + r * np.exp(1j * phi)
            smin = _sigma_min_2x2(z * np.eye(2) - B)
            assert smin >= s, (B, r, center, z, float(smin), s)
    assert positive > 75, positive


def test_two_by_two_circle_bound_is_not_trivial() -> None:
    """On a normal block the bound is the distance of the circle from the spectrum (up to
    rounding), and on an origin circle the 1 x 1 bound is ``|r - |t||``."""
    B = np.array([[0.3, 0.4], [-0.4, 0.3]])   # eigenvalues 0.3 +- 0.4 i, modulus 0.5
    s, outside = _diagonal(B, 0.6, None)
    assert outside == 0 and 0.1 * (1 - 1e-12) <= s <= 0.1
    s, outside = _diagonal(B, 0.45, None)
    assert outside == 2 and 0.05 * (1 - 1e-12) <= s <= 0.05
    # a small circle around 0.3 + 0.4 i holds one eigenvalue, the other is outside
    s, outside = _diagonal(B, 0.1, 0.3 + 0.4j)
    assert outside == 1 and 0.1 * (1 - 1e-12) <= s <= 0.1
    a = np.array([[-0.7, 0.2]])
    z = np.zeros((1, 2))
    single = np.ones((1, 2), dtype=bool)
    s2, cnt = nm._circle_diagonal(np.array([[0.5]]), a, z, z, z, single, ~single)
    assert cnt.tolist() == [[1]]
    assert np.allclose(s2[0, 0], [0.2, 0.3], rtol=1e-15)


def _exact_circle_matrix(rng: np.random.Generator, d: int, top: np.ndarray) -> np.ndarray:
    """A permuted block upper triangular matrix (exact spectrum) of ``d`` states whose
    first diagonal block is ``top`` and the others are well inside the unit disk."""
    T = np.triu(rng.standard_normal((d, d)), 1) * 0.3
    k = top.shape[0]
    T[:k, :k] = top
    T[np.arange(k, d), np.arange(k, d)] = rng.uniform(-0.5, 0.5, d - k)
    perm = rng.permutation(d)
    return T[np.ix_(perm, perm)]


@pytest.mark.parametrize("d", [4, 12, 30])
def test_eigenvalues_within_err_of_the_circle_fall_through(d: int, counts: Counter[str]
                                                          ) -> None:
    """An eigenvalue on the circle, or within the error radius of it: the Schur tier
    cannot prove either side and leaves the block to the next tier; no verdict is ever
    wrong (on the circle is unstable, exactly)."""
    rng = np.random.default_rng(d)
    tops = [np.array([[0.6, -0.8], [0.8, 0.6]]),        # |lambda| = 1 exactly
            np.array([[1.0]]), np.array([[-1.0]]),
            np.array([[1.0 - 2.0**-50]]), np.array([[-(1.0 + 2.0**-50)]]),
            np.array([[0.0, -1.0], [1.0 - 2.0**-48, 0.0]]),  # modulus 1 - 2^-49 (about)
            np.array([[1.0 - 2.0**-45, 1.0], [0.0, 1.0 - 2.0**-45]])]   # defective
    for top in tops:
        A = _exact_circle_matrix(rng, d, top)
        T, lam, formed = nm._schur_forms(A[None])
        err = nm.EIG_BACKWARD_FACTOR * d * nm.EPS * nm._frob(A[None])
        code, _ = nm._schur_tier(T, formed, np.abs(lam).max(axis=-1), err, 0.0,
                                 circles=True)
        assert code[0] == UNDECIDED
        ok, _ = nm._schur_isolated(T, formed, lam, err, 0.0)
        assert not ok[0]
        before = counts["radius_schur"]
        b = radius_bounds(A[None])
        assert counts["radius_schur"] == before
        _check_exact(_Exact(A), float(b.lower[0]), float(b.upper[0]),
                     int(b.classify()[0]), 0.0)
    # an error radius that swallows the gap leaves the comparison test undecided
    T = np.array([[0.999, 5.0], [0.0, -0.2]])
    r = np.array([[0.9995]])
    assert nm._schur_count(T[None], np.array([1e-14]), r, circles=True)[0, 0] == STABLE
    assert nm._schur_count(T[None], np.array([1e-3]), r, circles=True)[0, 0] == UNDECIDED
    # malformed forms (not quasi-triangular, a 2 x 2 block with real eigenvalues)
    bad = np.triu(np.ones((4, 4))) * 0.1
    bad[3, 1] = 1e-3
    assert nm._schur_count(bad[None], np.array([1e-14]), np.array([[0.9]]),
                           circles=True)[0, 0] == UNDECIDED
    real_pair = np.array([[0.2, 0.1], [0.1, 0.2]])
    assert nm._schur_count(real_pair[None], np.array([1e-14]), np.array([[0.9]]),
                           circles=True)[0, 0] == UNDECIDED


def test_margins_that_leave_no_disk_and_empty_stacks() -> None:
    """``1 - margin <= 0``: no circle is tested (the radii must be positive) and the
    verdicts come from the other tiers; empty stacks and empty matrices stay as before."""
    rng = np.random.default_rng(5)
    stack = rng.standard_normal((5, 12, 12)) / np.sqrt(12)
    b = radius_bounds(stack, margin=1.0)
    assert np.all(b.classify(1.0) != STABLE)
    assert radius_bounds(np.zeros((0, 3, 3))).value.shape == (0,)
    assert np.all(radius_bounds(np.zeros((2, 0, 0))).upper == -np.inf)
    # the shift by 1 is rounded outward below rho = 1/2
    assert float(nm._minus_one(np.array([0.1]), np.inf)[0]) > 0.1 - 1.0 - 1e-17
    assert float(nm._minus_one(np.array([0.75]), np.inf)[0]) == -0.25
