"""The batched Hamiltonian Riccati solver against scipy's solve_continuous_are."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from retro_lmi.observers.local import riccati_gains_batch


@pytest.mark.parametrize(("n", "l"), [(1, 1), (2, 1), (3, 2), (4, 1)])
def test_batch_matches_scipy(n, l):  # noqa: E741
    rng = np.random.default_rng(10 * n + l)
    A = rng.standard_normal((60, n, n))
    C = rng.standard_normal((60, l, n))
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.5, 2.0, l))
    gains = riccati_gains_batch(A, C, Q=Q, R=R)
    for k, g in enumerate(gains):
        X = sla.solve_continuous_are(A[k].T, C[k].T, Q, R)
        H = -X @ C[k].T @ np.linalg.inv(R)
        np.testing.assert_allclose(g.H, H, rtol=1e-7, atol=1e-9 * (1 + np.abs(H).max()))
        assert np.linalg.eigvals(A[k] + g.H @ C[k]).real.max() < 0


def test_scalar_closed_form():
    a = np.array([-1.0, 0.0, 2.0, 5.0])
    c, q, r = 2.0, 3.0, 0.5
    gains = riccati_gains_batch(a.reshape(-1, 1, 1), np.full((4, 1, 1), c), Q=q, R=r)
    x = (a * r + np.sqrt(a**2 * r**2 + q * c**2 * r)) / c**2
    np.testing.assert_allclose([g.H[0, 0] for g in gains], -x * c / r, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose([g.abscissa for g in gains], -np.sqrt(a**2 + q * c**2 / r),
                               rtol=1e-10, atol=1e-12)


def test_undetectable_in_batch_falls_back_and_raises():
    from retro_lmi.exceptions import NotDetectableError

    A = np.stack([np.diag([1.0, -1.0]), np.diag([1.0, -1.0])])
    C = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])
    with pytest.raises(NotDetectableError, match="not detectable"):
        riccati_gains_batch(A, C, subsystems=["ok", "bad"])
