"""The eigenvector-free Schur tier of :func:`retro_lmi.numerics.abscissa_bounds` (issue 21).

Not timed (``benchmarks/bench_enclosure.py`` measures the cost). These tests check the
tier's rigour against independent computations: the spectral abscissa of the float
matrix, enclosed in 300-bit ball arithmetic (python-flint ``acb_mat.eig``), or known
exactly by construction (permuted triangular matrices: the diagonal is the spectrum).
Every enclosure must contain the true abscissa and no verdict may be wrong; and on the
random path family the tier must decide the blocks, so that eigenvectors are rarely
needed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from fractions import Fraction

import networkx as nx
import numpy as np
import pytest

from retro_lmi import numerics as nm
from retro_lmi.generators import random_network
from retro_lmi.kernels import closed_loop_batches
from retro_lmi.numerics import STABLE, UNDECIDED, UNSTABLE, abscissa_bounds
from retro_lmi.subsets import strongly_connected_subsets

flint = pytest.importorskip("flint")

PREC = 300


@pytest.fixture
def counts() -> Iterator[Counter[str]]:
    old = nm._TIER_COUNTS
    nm._TIER_COUNTS = Counter()
    try:
        yield nm._TIER_COUNTS
    finally:
        nm._TIER_COUNTS = old


def _arb_abscissa(A: np.ndarray) -> tuple[object, object] | None:
    """``(lo, hi)`` (arb points) with ``lo <= alpha(A) <= hi`` for the float matrix
    ``A``, or None when the ball arithmetic cannot isolate the eigenvalues."""
    old = flint.ctx.prec
    flint.ctx.prec = PREC
    try:
        M = flint.acb_mat([[flint.acb(float(x)) for x in row] for row in A])
        try:
            ev = M.eig()
        except (ValueError, ZeroDivisionError):
            return None
        lo = max((e.real.lower() for e in ev), key=lambda z: float(z))
        hi = max((e.real.upper() for e in ev), key=lambda z: float(z))
        # the max of the points, decided exactly among near-ties
        for e in ev:
            if e.real.lower() > lo:
                lo = e.real.lower()
            if e.real.upper() > hi:
                hi = e.real.upper()
        return lo, hi
    finally:
        flint.ctx.prec = old


def _check(A: np.ndarray, lo: object, hi: object, margins: list[float]) -> list[int]:
    """Assert the enclosure and the verdicts against ``lo <= alpha <= hi``; return the
    verdict codes."""
    arb = flint.arb
    codes = []
    for m in margins:
        b = abscissa_bounds(A[None], margin=m)
        up, low = float(b.upper[0]), float(b.lower[0])
        assert not (arb(up) < lo), (up, lo, m)          # upper >= alpha
        assert not (arb(low) > hi), (low, hi, m)        # lower <= alpha
        code = int(b.classify(m)[0])
        if code == STABLE:
            assert not (lo >= arb(-m)), (m, lo, hi)     # alpha < -margin
        elif code == UNSTABLE:
            assert not (hi < arb(-m)), (m, lo, hi)      # alpha >= -margin
        codes.append(code)
    return codes


def _margins(alpha: float) -> list[float]:
    """0 and margins that put ``-margin`` just left and just right of ``alpha``."""
    s = max(abs(alpha), 1e-300)
    return [0.0, -(alpha + 1e-3 * s), -(alpha - 1e-3 * s), -(alpha + 1e-7 * s),
            -(alpha - 1e-7 * s)]


def _orth(rng: np.random.Generator, d: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    return q * np.sign(np.diag(r))


def _spectrum_matrix(rng: np.random.Generator, d: int, shift: float) -> np.ndarray:
    """Real quasi-diagonal matrix with real eigenvalues and complex pairs; the largest
    real part is ``shift``."""
    D = np.zeros((d, d))
    k = 0
    while k < d:
        if k + 1 < d and rng.random() < 0.5:
            a, w = -rng.random() * 2, rng.random() * 3 + 0.1
            t = 10 ** rng.uniform(-1, 1)
            D[k:k + 2, k:k + 2] = [[a, w * t], [-w / t, a]]
            k += 2
        else:
            D[k, k] = -rng.random() * 2
            k += 1
    top = max(np.linalg.eigvals(D).real)
    return D + (shift - top) * np.eye(d)


FAMILIES = ["normal", "nonnormal", "strongly_nonnormal", "jordan_like"]


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("d", [3, 5, 9, 16, 25, 40])
def test_enclosure_contains_the_abscissa(family: str, d: int, counts: Counter[str]) -> None:
    rng = np.random.default_rng(1000 * d + FAMILIES.index(family))
    decided = 0
    for trial in range(3):
        shift = [-0.3, 0.2, -1e-6][trial]
        if family == "jordan_like":
            lam = shift - 0.05 * rng.random()
            # Jordan chains of length 3 with clustered (1e-3) eigenvalues
            J = lam * np.eye(d) + np.diag((np.arange(d - 1) % 3 != 2).astype(float), 1)
            J += 1e-6 * np.triu(rng.standard_normal((d, d)), 1)
            J[np.arange(d), np.arange(d)] = lam - 1e-3 * rng.random(d)
            J[0, 0] = shift
            S = np.eye(d) + 0.3 * rng.standard_normal((d, d)) / np.sqrt(d)
            A = S @ J @ np.linalg.inv(S)
        else:
            D = _spectrum_matrix(rng, d, shift)
            beta = {"normal": 0.0, "nonnormal": 1.0, "strongly_nonnormal": 4.0}[family]
            U = np.triu(rng.standard_normal((d, d)), 1) * beta / np.sqrt(d)
            U[np.abs(D) > 0] = 0.0  # keep the 2 x 2 blocks
            Q = _orth(rng, d)
            A = Q @ (D + U) @ Q.T
        truth = _arb_abscissa(A)
        if truth is None:
            continue
        lo, hi = truth
        codes = _check(A, lo, hi, _margins(float(lo.mid())))
        decided += sum(c != UNDECIDED for c in codes)
    if family != "strongly_nonnormal":  # there "undecided" is the honest answer
        assert decided > 0
    if d > nm.HENRICI_MAX_DIM and family != "strongly_nonnormal":
        assert counts["schur"] > 0


@pytest.mark.parametrize("d", [3, 8, 12, 30])
@pytest.mark.parametrize("lam", [-1e-3, 0.0, 1e-3, -2.0])
def test_defective_exact(d: int, lam: float, counts: Counter[str]) -> None:
    """A permuted Jordan block with a random upper part (exact spectrum: ``lam``, one
    defective eigenvalue of multiplicity ``d``) and complex pairs in 2 x 2 blocks."""
    rng = np.random.default_rng(d)
    T = np.triu(rng.integers(-3, 4, (d, d)).astype(float), 1)
    T[np.arange(d - 1), np.arange(1, d)] = 1.0
    T[np.arange(d), np.arange(d)] = lam
    perm = rng.permutation(d)
    A = T[np.ix_(perm, perm)]
    exact = Fraction(lam)
    lo = hi = flint.arb(float(exact))
    for m in [0.0, -lam - 1e-6, -lam + 1e-6, -lam - 0.5, -lam + 0.5]:
        _check(A, lo, hi, [m])
    # a pair a +- i sqrt(bc) (exact real part) on top of a triangular part
    if d >= 4:
        B = np.triu(rng.standard_normal((d, d)), 1)
        B[np.arange(d), np.arange(d)] = lam - rng.random(d)
        B[1, 0], B[0, 1] = -2.0, 0.5
        B[0, 0] = B[1, 1] = lam
        B[1, 2:] = rng.standard_normal(d - 2)
        B[0, 2:] = rng.standard_normal(d - 2)
        perm = rng.permutation(d)
        A2 = B[np.ix_(perm, perm)]
        _check(A2, lo, hi, [0.0, -lam - 1e-6, -lam + 1e-6, -lam + 0.5])


def test_schur_tier_decides_small_blocks_directly() -> None:
    """The Schur tier alone (before Bauer-Fike, any size): correct where it decides."""
    rng = np.random.default_rng(7)
    decided = 0
    for d in (2, 3, 4, 6, 8, 11):
        for _ in range(6):
            A = _orth(rng, d) @ (_spectrum_matrix(rng, d, rng.choice([-0.5, 0.5, -1e-4]))
                                 + np.triu(rng.standard_normal((d, d)), 2)) @ np.eye(d)
            truth = _arb_abscissa(A)
            if truth is None:
                continue
            lo, hi = truth
            T, lam, formed = nm._schur_forms(A[None])
            value = lam.real.max(axis=-1)
            err = nm.EIG_BACKWARD_FACTOR * d * nm.EPS * nm._frob(A[None])
            for m in (0.0, -float(lo.mid()) + 1e-3, -float(lo.mid()) - 1e-3):
                code, bound = nm._schur_tier(T, formed, value, err, m)
                if code[0] == STABLE:
                    assert not (flint.arb(float(bound[0])) < lo)
                    assert float(bound[0]) < -m and not (lo >= flint.arb(-m))
                    decided += 1
                elif code[0] == UNSTABLE:
                    assert not (flint.arb(float(bound[0])) > hi)
                    assert float(bound[0]) >= -m and not (hi < flint.arb(-m))
                    decided += 1
    assert decided > 30


def test_schur_count_refuses_malformed_forms() -> None:
    """A matrix that is not quasi-triangular (or a 2 x 2 block with real eigenvalues)
    is never decided by the comparison bound."""
    T = np.triu(np.ones((4, 4))) - 3 * np.eye(4)
    T[3, 1] = 1e-3  # below the subdiagonal
    assert nm._schur_count(T[None], np.array([1e-14]), np.array([[0.0]]))[0, 0] == UNDECIDED
    T2 = np.array([[-1.0, 1.0], [1.0, -1.0]])  # bc > 0: not a standardised pair
    assert nm._schur_count(T2[None], np.array([1e-14]), np.array([[0.5]]))[0, 0] == UNDECIDED
    T3 = np.array([[-1.0, 1.0], [-1.0, -1.0]])  # a pair -1 +- i
    out = nm._schur_count(T3[None], np.array([1e-14]), np.array([[0.0, -1.5]]))
    assert out.tolist() == [[STABLE, UNSTABLE]]


def test_error_radius_is_respected() -> None:
    """An error radius that swallows the gap leaves the block undecided."""
    T = np.array([[-1e-3, 5.0], [0.0, -2.0]])
    assert nm._schur_count(T[None], np.array([1e-14]), np.array([[0.0]]))[0, 0] == STABLE
    assert nm._schur_count(T[None], np.array([1e-3]), np.array([[0.0]]))[0, 0] == UNDECIDED


@pytest.mark.parametrize("order", [2, 3])
def test_path_blocks_avoid_the_eigenvector_tier(order: int, counts: Counter[str]) -> None:
    """On random paths the Henrici and Schur tiers decide (almost) every sub-network:
    Bauer-Fike's eigenvectors are the exception."""
    total = 0
    for seed in (0, 1):
        net = random_network(nx.path_graph(24), order=order, seed=seed)
        subsets = list(strongly_connected_subsets(net.graph))
        for b in closed_loop_batches(net, subsets):
            bd = abscissa_bounds(b.A_cl[b.well_posed], b.scale[b.well_posed]
                                 if b.scale is not None else None)
            total += int(b.well_posed.sum())
            assert not np.any(np.isnan(bd.value))
    cheap = counts["henrici"] + counts["numerical"] + counts["schur"]
    assert cheap + counts["bauer_fike"] + counts["undecided"] == total
    assert counts["schur"] > total // 2
    assert counts["bauer_fike"] + counts["undecided"] <= 0.02 * total


def test_schur_verdicts_match_bauer_fike_on_paths() -> None:
    """Where both decide, the Schur tier and the Bauer-Fike tier agree, and the Schur
    enclosure contains the computed abscissa of the eigenvector route."""
    net = random_network(nx.path_graph(16), order=2, seed=3)
    subsets = list(strongly_connected_subsets(net.graph))
    for b in closed_loop_batches(net, subsets):
        A = b.A_cl[b.well_posed]
        if A.shape[-1] <= nm.HENRICI_MAX_DIM:
            continue
        bd = abscissa_bounds(A)
        norm = nm._frob(A)
        err = nm.EIG_BACKWARD_FACTOR * A.shape[-1] * nm.EPS * norm
        lam, rad, _ = nm._bauer_fike(A, norm, norm, err, A.shape[-1])
        val = lam.real.max(axis=-1)
        bf = nm.classify(val - rad, val + rad)
        code = bd.classify()
        both = (bf != UNDECIDED) & (code != UNDECIDED)
        assert np.array_equal(bf[both], code[both])
        assert np.all(bd.lower <= val + rad) and np.all(bd.upper >= val - rad)
