"""Local observer gains (``retro_lmi.observers.local``).

Sign convention (DESIGN.md §2): the error feedback is ``H (y_hat - y)``, so a good gain
makes ``A + H C`` Hurwitz. Every check here is recomputed in numpy from the returned
matrices (eigenvalues, the filter Riccati residual, the LMI at the returned ``P``) or
compared with a closed form; no particular LMI solution is assumed.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

from retro_lmi.exceptions import (
    DimensionError,
    NotDetectableError,
    UndecidedError,
    VerificationError,
)
from retro_lmi.observers.local import (
    LocalLMISynthesizer,
    Region,
    check_detectable,
    lmi_gain,
    max_decay_gain,
    riccati_gain,
    riccati_gains_batch,
)


@pytest.fixture(autouse=True)
def _quiet_inaccurate():
    # inaccurate solver statuses are re-verified by the code and by these tests
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ----------------------------------------------------------------- helpers (numpy)
def abscissa(m: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(m).real))


def in_region(z: np.ndarray, *, decay=None, disk=None, sector=None) -> bool:
    """Own geometric test of the region (strict)."""
    z = np.asarray(z, dtype=complex).ravel()
    ok = np.ones(z.shape, dtype=bool)
    if decay is not None:
        ok &= z.real < -decay
    if disk is not None:
        c, r = disk
        ok &= np.abs(z - c) < r
    if sector is not None:
        ok &= np.abs(z.imag) < -z.real * math.tan(sector) if sector < math.pi / 2 \
            else z.real < 0
    return bool(np.all(ok))


def observability_margin(A: np.ndarray, C: np.ndarray) -> float:
    n = A.shape[0]
    obs = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(n)])
    return float(np.linalg.svd(obs, compute_uv=False)[-1])


def random_pairs(rng: np.random.Generator, count: int, *, n_range=(1, 4), l_range=(1, 2),
                 min_obs: float = 0.2):
    """Random (A, C) with A possibly unstable, well observable (so LMIs are not
    ill-conditioned)."""
    out = []
    while len(out) < count:
        n = int(rng.integers(n_range[0], n_range[1] + 1))
        l_ = int(rng.integers(l_range[0], l_range[1] + 1))
        A = rng.standard_normal((n, n))
        C = rng.standard_normal((l_, n))
        if observability_margin(A, C) > min_obs:
            out.append((A, C))
    return out


def lyap_region_lmis(P, A, C, H, *, decay=None, disk=None, sector=None):
    """Chilali–Gahinet matrices at (P, P H), recomputed here (each must be < 0)."""
    X = P @ (A + H @ C)
    out = []
    if decay is not None:
        out.append(X + X.T + 2 * decay * P)
    if disk is not None:
        c, r = disk
        out.append(np.block([[-r * P, -c * P + X], [-c * P + X.T, -r * P]]))
    if sector is not None:
        s, co = math.sin(sector), math.cos(sector)
        out.append(np.block([[s * (X + X.T), co * (X - X.T)], [co * (X.T - X), s * (X + X.T)]]))
    return [(b + b.T) / 2 for b in out]


# ----------------------------------------------------------------------- Riccati
def test_riccati_random_pairs_are_residual_and_hurwitz():
    rng = np.random.default_rng(101)
    for A, C in random_pairs(rng, 40):
        n, l_ = A.shape[0], C.shape[0]
        for Q, R in [(None, None), ("rand", "rand")]:
            if Q == "rand":
                G = rng.standard_normal((n, n))
                Qm = G @ G.T + 0.1 * np.eye(n)
                F = rng.standard_normal((l_, l_))
                Rm = F @ F.T + 0.5 * np.eye(l_)
            else:
                Qm, Rm = np.eye(n), np.eye(l_)
            g = riccati_gain(A, C, Q=None if Q is None else Qm, R=None if R is None else Rm)
            assert abscissa(A + g.H @ C) < 0
            X = g.P
            assert X is not None
            np.testing.assert_allclose(X, X.T, rtol=0, atol=1e-9 * max(1, np.abs(X).max()))
            assert np.linalg.eigvalsh((X + X.T) / 2)[0] > -1e-9
            Ri = np.linalg.inv(Rm)
            res = A @ X + X @ A.T - X @ C.T @ Ri @ C @ X + Qm
            scale = max(1.0, np.linalg.norm(A, 2) * np.linalg.norm(X, 2),
                        np.linalg.norm(X @ C.T @ Ri @ C @ X, 2), np.linalg.norm(Qm, 2))
            assert np.linalg.norm(res, 2) < 1e-8 * scale
            np.testing.assert_allclose(g.H, -X @ C.T @ Ri, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(g.abscissa, abscissa(A + g.H @ C), rtol=1e-9,
                                       atol=1e-12)


@pytest.mark.parametrize("a,c,q,r", [(2.0, 3.0, 5.0, 0.5), (-1.0, 1.0, 1.0, 1.0),
                                     (0.0, -2.0, 0.3, 4.0), (4.0, 0.5, 10.0, 0.1)])
def test_riccati_scalar_closed_form(a, c, q, r):
    g = riccati_gain([[a]], [[c]], Q=q, R=r)
    x = (a * r + math.sqrt(a * a * r * r + q * c * c * r)) / c**2
    h = -x * c / r
    pole = -math.sqrt(a * a + q * c * c / r)
    np.testing.assert_allclose(g.P[0, 0], x, rtol=1e-10)
    np.testing.assert_allclose(g.H[0, 0], h, rtol=1e-10)
    np.testing.assert_allclose(g.eigenvalues.real, [pole], rtol=1e-10)
    np.testing.assert_allclose(a + g.H[0, 0] * c, pole, rtol=1e-10)


def test_riccati_bad_weights():
    A, C = np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([[1.0, 1.0]])
    with pytest.raises(DimensionError, match=r"LQR weight Q: expected shape \(2, 2\)"):
        riccati_gain(A, C, Q=np.eye(3))
    with pytest.raises(ValueError, match="R positive definite"):
        riccati_gain(A, C, R=-1.0)
    with pytest.raises(ValueError, match="finite"):
        riccati_gain(A, C, Q=[[np.nan, 0.0], [0.0, 1.0]])


def test_riccati_batch_matches_scipy_and_are():
    rng = np.random.default_rng(111)
    for n, l_ in [(1, 1), (3, 2), (4, 1)]:
        A = rng.standard_normal((25, n, n))
        C = rng.standard_normal((25, l_, n))
        gs = riccati_gains_batch(A, C, Q=2.0, R=0.5, subsystems=[f"b{k}" for k in range(25)])
        assert len(gs) == 25
        for k, g in enumerate(gs):
            X = g.P
            res = A[k] @ X + X @ A[k].T - X @ C[k].T @ C[k] @ X / 0.5 + 2.0 * np.eye(n)
            assert np.linalg.norm(res, 2) < 1e-7 * max(1.0, np.linalg.norm(X, 2) ** 2)
            assert abscissa(A[k] + g.H @ C[k]) < 0
            np.testing.assert_allclose(g.abscissa, abscissa(A[k] + g.H @ C[k]), rtol=1e-9)
            # a second method: scipy's solver through riccati_gain
            ref = riccati_gain(A[k], C[k], Q=2.0, R=0.5)
            np.testing.assert_allclose(g.H, ref.H, rtol=1e-7, atol=1e-9)


def test_riccati_batch_scalar_closed_form():
    a = np.array([2.0, -1.0, 0.0, 4.0])
    c = np.array([3.0, 1.0, -2.0, 0.5])
    q, r = 5.0, 0.5
    gs = riccati_gains_batch(a[:, None, None], c[:, None, None], Q=q, R=r)
    for k, g in enumerate(gs):
        x = (a[k] * r + math.sqrt(a[k] ** 2 * r * r + q * c[k] ** 2 * r)) / c[k] ** 2
        np.testing.assert_allclose(g.H[0, 0], -x * c[k] / r, rtol=1e-9)
        np.testing.assert_allclose(g.abscissa, -math.sqrt(a[k] ** 2 + q * c[k] ** 2 / r),
                                   rtol=1e-9)


def test_riccati_batch_undetectable_and_shapes():
    A = np.stack([np.diag([1.0, -1.0]), np.diag([-2.0, -1.0])])
    C = np.array([[[0.0, 1.0]], [[1.0, 0.0]]])
    with pytest.raises(NotDetectableError, match="'u1'"):
        riccati_gains_batch(A, C, subsystems=["u1", "u2"])
    with pytest.raises(DimensionError, match=r"LQR weight Q"):
        riccati_gains_batch(A[1:], C[1:], Q=np.eye(3))


def test_riccati_batch_rejects_indefinite_R():
    A = np.stack([np.array([[-1.0, 0.5], [-0.5, -1.0]])] * 2)
    C = np.stack([np.array([[1.0, 0.0]])] * 2)
    with pytest.raises(ValueError, match="R positive definite"):
        riccati_gain(A[0], C[0], R=-1.0)
    with pytest.raises(ValueError, match="R positive definite"):
        riccati_gains_batch(A, C, R=-1.0)


# --------------------------------------------------------------------------- LMI
@pytest.mark.parametrize("alpha", [0.0, 0.5, 2.0])
def test_lmi_decay_random_pairs(alpha):
    rng = np.random.default_rng(202 + int(10 * alpha))
    for A, C in random_pairs(rng, 12):
        g = lmi_gain(A, C, decay=alpha)
        eig = np.linalg.eigvals(A + g.H @ C)
        assert np.max(eig.real) < -alpha
        # the LMI itself, recomputed at the returned P
        for blk in lyap_region_lmis(g.P, A, C, g.H, decay=alpha):
            assert np.linalg.eigvalsh(blk)[-1] < 0
        assert np.linalg.eigvalsh(g.P)[0] > 0
        np.testing.assert_allclose(g.gain_norm, np.linalg.norm(g.H, 2), rtol=1e-9)


REGIONS = [
    {"disk": (-3.0, 2.0)},
    {"sector": math.pi / 4},
    {"sector": math.pi / 6},
    {"decay": 1.0, "sector": math.pi / 3},
    {"decay": 0.5, "disk": (-3.0, 2.5)},
    {"decay": 0.5, "disk": (-3.0, 2.9), "sector": math.pi / 3},
]


@pytest.mark.parametrize("parts", REGIONS, ids=lambda p: ",".join(sorted(p)))
def test_lmi_regions_random_pairs(parts):
    rng = np.random.default_rng(303)
    reg = Region(**parts)
    for A, C in random_pairs(rng, 5, n_range=(1, 3), min_obs=0.3):
        g = lmi_gain(A, C, region=reg)
        eig = np.linalg.eigvals(A + g.H @ C)
        assert in_region(eig, **parts), (parts, eig)
        for blk in lyap_region_lmis(g.P, A, C, g.H, **parts):
            assert np.linalg.eigvalsh(blk)[-1] < 0
        assert np.linalg.eigvalsh(g.P)[0] > 0


def test_region_geometry_agrees_with_own_test():
    rng = np.random.default_rng(7)
    z = rng.uniform(-6, 2, 400) + 1j * rng.uniform(-4, 4, 400)
    for parts in REGIONS + [{"decay": -0.5}]:
        reg = Region(**parts)
        for zk in z:
            assert reg.contains(np.array([zk])) == in_region(np.array([zk]), **parts)


@pytest.mark.parametrize("a,c,alpha", [(1.0, 2.0, 0.5), (1.0, 2.0, 3.0), (-2.0, 2.0, 0.5),
                                       (-2.0, 1.0, 3.0), (0.5, -1.5, 1.0), (3.0, 0.7, 0.0)])
def test_lmi_scalar_minimum_gain(a, c, alpha):
    g = lmi_gain([[a]], [[c]], decay=alpha)
    pole = a + g.H[0, 0] * c
    assert pole < -alpha
    hmin = max(0.0, (a + alpha) / abs(c))
    np.testing.assert_allclose(abs(g.H[0, 0]), hmin, rtol=1e-2, atol=2e-3)
    if hmin > 0:  # the pole sits at the boundary, less the LMI margin
        np.testing.assert_allclose(pole, -alpha, rtol=0, atol=1e-2 * max(1, alpha))


@pytest.mark.parametrize("gmax", [0.5, 2.0, 10.0])
def test_max_decay_scalar(gmax):
    g = max_decay_gain([[0.0]], [[1.0]], max_gain=gmax)
    pole = g.eigenvalues.real.max()
    assert g.gain_norm <= gmax * (1 + 1e-6)
    np.testing.assert_allclose(pole, -gmax, rtol=2e-2)
    assert any("maximal decay rate" in n for n in g.notes)


def test_max_decay_respects_bound_and_beats_open_loop():
    # path6's subsystem: the bound is respected, the decay improves on H = 0, and it
    # can never beat the brute-force optimum over ||H|| <= g
    A = np.array([[-1.0, 0.5], [-0.5, -1.0]])
    C = np.array([[1.0, 0.0]])
    g = max_decay_gain(A, C, max_gain=5.0)
    assert g.gain_norm <= 5.0 * (1 + 1e-6)
    assert g.abscissa < abscissa(A) - 0.1
    assert g.abscissa >= _brute_best_decay(A, C, 5.0) - 1e-6


def _brute_best_decay(A, C, gmax):
    best = math.inf
    for rad in np.linspace(0, gmax, 101):
        for th in np.linspace(0, 2 * math.pi, 361):
            H = np.array([[rad * math.cos(th)], [rad * math.sin(th)]])
            best = min(best, abscissa(A + H @ C))
    return best


@pytest.mark.xfail(strict=True, reason="KNOWN LIMITATION (documented): max_decay_gain "
                   "bounds ||P H|| with P >= I, not ||H||; its decay can be below the "
                   "largest one reachable with ||H||_2 <= max_gain")
def test_max_decay_is_the_largest_reachable_with_gain_bound():
    A = np.array([[-1.0, 0.5], [-0.5, -1.0]])
    C = np.array([[1.0, 0.0]])
    g = max_decay_gain(A, C, max_gain=5.0)
    best = _brute_best_decay(A, C, 5.0)  # about -2.49 (||H|| = 5); the LMI gives -1.59
    assert g.abscissa <= 0.9 * best


# ------------------------------------------------------------------ detectability
UNDETECTABLE = [
    ([[1.0, 0.0], [0.0, -1.0]], [[0.0, 1.0]]),                         # unstable unseen
    ([[0.0]], [[0.0]]),                                                  # zero mode (exact)
    ([[2.0, 0.0], [0.0, 2.0]], [[1.0, 0.0]]),                           # repeated
]


@pytest.mark.parametrize("A,C", UNDETECTABLE)
def test_undetectable_pairs_raise_with_subsystem_id(A, C):
    with pytest.raises(NotDetectableError, match="'sub7'.*not detectable"):
        check_detectable(A, C, subsystem="sub7")
    with pytest.raises(NotDetectableError, match="'sub7'"):
        riccati_gain(A, C, subsystem="sub7")
    with pytest.raises(NotDetectableError, match="'sub7'"):
        lmi_gain(A, C, decay=0.1, subsystem="sub7")
    with pytest.raises(NotDetectableError, match="'sub7'"):
        max_decay_gain(A, C, subsystem="sub7")


def test_unseen_mode_on_the_axis_is_undecided():
    """+-i unseen by C: the computed real part is 0 only to within rounding, so whether
    the mode is stable (and the pair detectable) is undecided, never a wrong sign."""
    A = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    C = [[0.0, 0.0, 1.0]]
    for f in (check_detectable, riccati_gain, lmi_gain, max_decay_gain):
        with pytest.raises(UndecidedError, match=r"'sub7'.*lambda = \S+ \+- 1i.*within rounding"):
            f(A, C, subsystem="sub7")
    # the same mode damped by 1e-6 is decided: stable, so the pair is detectable
    A2 = np.array(A) - 1e-6 * np.eye(3)
    check_detectable(A2, C)
    assert abscissa(A2 + riccati_gain(A2, C).H @ np.array(C)) < 0


def test_undetectable_after_similarity_transform():
    rng = np.random.default_rng(11)
    T = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    Ti = np.linalg.inv(T)
    A = T @ np.diag([0.7, -1.0, -2.0]) @ Ti
    C = np.array([[0.0, 1.0, 1.0]]) @ Ti  # the unstable mode 0.7 is not seen
    with pytest.raises(NotDetectableError, match="'x'"):
        riccati_gain(A, C, subsystem="x")


def test_detectable_but_unobservable_passes():
    rng = np.random.default_rng(12)
    T = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    Ti = np.linalg.inv(T)
    A = T @ np.diag([0.7, -1.0, -2.0]) @ Ti
    C = np.array([[1.0, 1.0, 0.0]]) @ Ti  # mode -2 unseen but stable
    assert observability_margin(A, C) < 1e-8 * np.linalg.norm(A, 2) ** 2  # unobservable
    check_detectable(A, C, subsystem="x")
    g = riccati_gain(A, C)
    assert abscissa(A + g.H @ C) < 0
    eig = np.linalg.eigvals(A + g.H @ C)
    assert np.min(np.abs(eig + 2.0)) < 1e-6  # the unobservable mode cannot move
    g2 = lmi_gain(A, C, decay=0.5)
    assert abscissa(A + g2.H @ C) < -0.5
    check_detectable([[1.0, 0.0], [0.0, -1.0]], [[1.0, 0.0]])


# ----------------------------------------------------------- compiled synthesizer
def test_synthesizer_200_random_pairs_all_verified(capsys):
    rng = np.random.default_rng(404)
    alpha = 0.5
    syn = LocalLMISynthesizer(2, 1, Region(decay=alpha))
    failures = 0
    t0 = time.perf_counter()
    for _ in range(200):
        A = rng.standard_normal((2, 2))
        C = rng.standard_normal((1, 2))
        try:
            g = syn.solve(A, C)
        except VerificationError:
            failures += 1
            continue
        ok = abscissa(A + g.H @ C) < -alpha and np.linalg.eigvalsh(g.P)[0] > 0 and all(
            np.linalg.eigvalsh(b)[-1] < 0
            for b in lyap_region_lmis(g.P, A, C, g.H, decay=alpha))
        failures += not ok
    per = (time.perf_counter() - t0) / 200
    with capsys.disabled():
        print(f"\nLocalLMISynthesizer(2, 1, decay): {1e3 * per:.2f} ms per solve")
    assert failures == 0


def test_synthesizer_region_numbers_may_change_but_not_kind():
    syn = LocalLMISynthesizer(1, 1, Region(decay=1.0))
    for alpha in (0.0, 1.0, 4.0):
        g = syn.solve([[1.0]], [[1.0]], region=Region(decay=alpha))
        assert g.eigenvalues.real.max() < -alpha
    with pytest.raises(ValueError, match="region kind"):
        syn.solve([[1.0]], [[1.0]], region=Region(disk=(-2.0, 1.0)))
    with pytest.raises(DimensionError, match="compiled for n=1"):
        syn.solve(np.eye(2), np.ones((1, 2)))


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("A,C,match", [
    (np.ones((2, 3)), np.ones((1, 3)), r"matrix A: expected a nonempty square"),
    (np.ones(3), np.ones((1, 3)), r"matrix A"),
    (np.zeros((0, 0)), np.zeros((1, 0)), r"matrix A"),
    (np.eye(2), np.ones((1, 3)), r"matrix C: expected shape \(l, 2\)"),
    (np.eye(2), np.ones(2), r"matrix C"),
])
def test_wrong_shapes(A, C, match):
    for f in (riccati_gain, lmi_gain, max_decay_gain, check_detectable):
        with pytest.raises(DimensionError, match=match):
            f(A, C, subsystem="q")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(bad):
    A = np.array([[1.0, bad], [0.0, -1.0]])
    for f in (riccati_gain, lmi_gain, max_decay_gain, check_detectable):
        with pytest.raises(ValueError, match="finite"):
            f(A, [[1.0, 0.0]])
        with pytest.raises(ValueError, match="finite"):
            f(np.eye(2), [[1.0, bad]])


@pytest.mark.parametrize("kw,match", [
    ({"disk": (-1.0, 0.0)}, "radius > 0"),
    ({"disk": (-1.0, -2.0)}, "radius > 0"),
    ({"disk": (np.nan, 1.0)}, "finite center"),
    ({"sector": 0.0}, r"sector.*\(0, pi/2\]"),
    ({"sector": -0.3}, r"sector.*\(0, pi/2\]"),
    ({"sector": math.pi / 2 + 1e-6}, r"sector.*\(0, pi/2\]"),
    ({"decay": np.inf}, "finite"),
])
def test_bad_regions(kw, match):
    with pytest.raises(ValueError, match=match):
        Region(**kw)


def test_sector_half_plane_edge_is_allowed():
    reg = Region(sector=math.pi / 2)  # the open left half-plane
    g = lmi_gain([[1.0]], [[1.0]], region=reg)
    assert g.eigenvalues.real.max() < 0


def test_region_and_decay_exclusive():
    with pytest.raises(ValueError, match="either region or decay"):
        lmi_gain([[1.0]], [[1.0]], region=Region(decay=1.0), decay=1.0)
