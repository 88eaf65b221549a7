"""Local Kalman gains: the Riccati gains taken from noise covariances.

**Continuous time (Kalman-Bucy).** Each subsystem ``x_i' = A_i x_i + G_i w_i``,
``y_i = C_i x_i + v_i`` with white process noise ``w_i`` of *intensity* ``W_i``
(``E w(t) w(s)^T = W_i delta(t - s)``) and sensor noise ``v_i`` of intensity
``V_i > 0`` has the stationary Kalman-Bucy filter ``x_hat' = A x_hat + K (y - y_hat)``
with

    A S + S A^T - S C^T V^{-1} C S + G W G^T = 0,      K = S C^T V^{-1},

``S`` the stabilising solution (the steady-state error covariance).

**Discrete time (the discrete Kalman filter).** On a discrete-time network
(``Network.is_discrete``) the same numbers are *per-sample covariances*:
``x_i[k+1] = A_i x_i[k] + G_i w_i[k]``, ``y_i[k] = C_i x_i[k] + v_i[k]``,
``Cov w_i[k] = W_i``, ``Cov v_i[k] = V_i > 0``, white in ``k``. The stationary filter
in predictor form ``x_hat[k+1] = A x_hat[k] + L (y[k] - y_hat[k])`` has

    P = A P A^T - A P C^T (C P C^T + V)^{-1} C P A^T + G W G^T,
    L = A P C^T (C P C^T + V)^{-1},

``P`` the stabilising solution: the steady-state *a-priori* error covariance
``Cov(x[k] - x_hat[k])``, ``x_hat[k]`` the estimate from ``y[0..k-1]``. ``L`` is the
gain of ``control.dlqe(A, G, C, W, V)`` (python-control returns this predictor gain,
with estimator poles ``eig(A - L C)``); the measurement-update (filter) gain is
``M = P C^T (C P C^T + V)^{-1}``, ``L = A M`` (:func:`discrete_kalman_gain`).

**Sign.** The project writes the error feedback ``H_i (y_hat_i - y_i)``
(docs/pages/theory.md). ``K (y - y_hat) = -K (y_hat - y)``, so ``H_i = -K_i`` (in
discrete time ``H_i = -L_i``) and the error ``e = x_hat - x`` obeys
``e' = (A_i + H_i C_i) e`` (``e[k+1] = (A_i + H_i C_i) e[k]``), noise aside: the
filter's stable error matrix is the project's local loop. The gain is the dual-LQR
gain of :func:`~retro_lmi.observers.riccati.riccati_gain` (discrete:
:func:`~retro_lmi.observers.riccati.dare_gain`) with ``Q = G W G^T`` and ``R = V``;
what this module adds is the covariances' checks, the stabilisability test of
``(A, (G W G^T)^{1/2})`` (no mode on the imaginary axis, in discrete time on the unit
circle, without process noise) and the per-subsystem covariances of a network
(:func:`kalman_gains`, which picks the time base of the network).

The gain depends on ``(A_i, C_i, W_i, V_i)`` only, so the retrofit property (local
gains) and the eq. 6 spectrum theorem are untouched.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from ..exceptions import DimensionError, FormatError, InvalidOptionError, VerificationError
from ..numerics import (
    PBH_RTOL,
    PSD_RTOL,
    RICCATI_RTOL,
    growth_bounds,
    input_magnitude_problem,
    singular_rtol,
)
from .detectability import check_detectable, eigen_radius, format_mode, unobservable_modes
from .gain import FloatArray, LocalGain, _as_pair, _finish, _require_hurwitz
from .riccati import dare_gain

__all__ = ["NOISE_FORMAT", "as_covariance", "as_noise_matrix", "discrete_kalman_gain",
           "kalman_gain", "kalman_gains", "read_noise_cov", "resolve_noise_cov"]

#: The ``format`` of a noise-covariance file.
NOISE_FORMAT = "retro-lmi/noise@1"
#: The keys of one subsystem's covariances.
_ENTRY_KEYS = {"process", "sensor", "G"}


def as_noise_matrix(value: Any, shape: tuple[int, int], name: str, who: str) -> FloatArray:
    """A covariance (or a noise input matrix) from a number (times I, square only) or a
    matrix, checked.

    Parameters
    ----------
    value : float or array_like
        The number or the matrix.
    shape : (int, int)
        The shape expected.
    name, who : str
        The matrix and its owner, as the error messages name them.

    Returns
    -------
    ndarray
        The finite matrix of that shape.

    Raises
    ------
    InvalidOptionError
        Not a number or a matrix of finite numbers of a sane magnitude.
    DimensionError
        The wrong shape.

    Examples
    --------
    >>> as_noise_matrix(2, (2, 2), "W", "s1").tolist()
    [[2.0, 0.0], [0.0, 2.0]]
    """
    label = f"{who}, {name}"
    if isinstance(value, bool):
        raise InvalidOptionError(f"{label}: expected a number or a matrix, found {value!r}")
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidOptionError(f"{label}: expected a number or a matrix of numbers") \
            from None
    if m.ndim == 0 and shape[0] == shape[1]:
        m = float(m) * np.eye(shape[0])
    elif m.ndim == 1 and shape == (1, 1) and m.size == 1:
        m = m.reshape(1, 1)
    if m.shape != shape:
        raise DimensionError(f"{label}: expected shape {shape}, found {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InvalidOptionError(f"{label}: entries must be finite")
    if m.size and (problem := input_magnitude_problem(float(np.abs(m).max()))):
        raise InvalidOptionError(f"{label}: an entry {problem}")
    return m


def as_covariance(value: Any, size: int, name: str, who: str, *,
                  definite: bool) -> FloatArray:
    """A symmetric positive (semi)definite ``size x size`` covariance, checked.

    Parameters
    ----------
    value : float or array_like
        A number (times I) or a matrix (symmetric up to rounding).
    size : int
    name, who : str
        The matrix and its owner, as the error messages name them.
    definite : bool
        Positive definite (a sensor covariance), else semidefinite.

    Returns
    -------
    ndarray
        The symmetrised matrix.

    Raises
    ------
    InvalidOptionError
        Not symmetric, not positive (semi)definite, or not a valid matrix.
    DimensionError
        The wrong shape.

    Examples
    --------
    >>> as_covariance([[1.0, 0.5], [0.5, 1.0]], 2, "W", "s1", definite=True).tolist()
    [[1.0, 0.5], [0.5, 1.0]]
    """
    m = as_noise_matrix(value, (size, size), name, who)
    scale = max(1.0, float(np.linalg.norm(m, 2))) if m.size else 1.0
    if m.size and float(np.abs(m - m.T).max()) > RICCATI_RTOL * scale:
        raise InvalidOptionError(f"{who}, {name}: a covariance must be symmetric "
                                 f"(largest asymmetry {float(np.abs(m - m.T).max()):.3g})")
    m = (m + m.T) / 2
    if not m.size:
        return m
    eig = np.linalg.eigvalsh(m)
    if definite and not eig[0] > singular_rtol(size) * max(float(eig[-1]), 0.0):
        raise InvalidOptionError(f"{who}, {name}: the sensor covariance must be positive "
                                 f"definite (smallest eigenvalue {float(eig[0]):.3g})")
    if eig[0] < -PSD_RTOL * scale:
        raise InvalidOptionError(f"{who}, {name}: a covariance must be positive "
                                 f"semidefinite (smallest eigenvalue {float(eig[0]):.3g})")
    return m


def _psd_sqrt(m: FloatArray) -> FloatArray:
    w, U = np.linalg.eigh(m)
    return (U * np.sqrt(np.clip(w, 0.0, None))) @ U.T


def _check_stabilisable(a: FloatArray, w: FloatArray, who: str,
                        discrete: bool = False) -> list[str]:
    """``(A, W^{1/2})`` may miss unstable modes (the filter still stabilises them) but no
    mode on the imaginary axis (``discrete``: on the unit circle): there the filter
    Riccati equation has no stabilising solution. Raise for that; return notes for the
    unstable modes without noise."""
    radius = eigen_radius(growth_bounds(a[None], discrete=discrete))
    tol = max(radius, PBH_RTOL * max(1.0, float(np.linalg.norm(a, 2))))
    modes = unobservable_modes(a.T, _psd_sqrt(w).T, radius=tol, discrete=discrete)
    growth = (lambda z: abs(z) - 1.0) if discrete else (lambda z: z.real)
    marginal = [m for m in modes if not growth(m.eigenvalue) > tol]
    where = "on the unit circle" if discrete else "on the imaginary axis"
    if marginal:
        lam = format_mode(marginal[0].eigenvalue)
        raise InvalidOptionError(
            f"{who}: (A, W^(1/2)) is not stabilisable: the mode lambda = {lam} is {where} "
            "(to within rounding) and receives no process noise, so the "
            f"{'discrete ' if discrete else ''}filter Riccati equation has no stabilising "
            "solution; give that mode process noise (W > 0 on it)")
    gain = "discrete Kalman gain" if discrete else "Kalman-Bucy gain"
    return [f"the unstable mode lambda = {format_mode(m.eigenvalue)} receives no process "
            f"noise; the {gain} still stabilises it" for m in modes if m.unstable]


def _noise_matrices(a: FloatArray, c: FloatArray, W: Any, V: Any, G: Any, who: str,
                    what: str = "covariance") -> tuple[FloatArray, FloatArray]:
    """The checked process noise on ``x`` (``W``, or ``G W G^T``) and sensor noise ``V``
    of one subsystem."""
    n, l_ = a.shape[0], c.shape[0]
    if G is None:
        weff = as_covariance(W, n, f"process noise {what} W", who, definite=False)
    else:
        g = np.asarray(G, dtype=float)
        if g.ndim != 2 or g.shape[0] != n:
            raise DimensionError(f"{who}, process noise input G: expected shape ({n}, g), "
                                 f"found {g.shape}")
        g = as_noise_matrix(g, g.shape, "process noise input G", who)
        wg = as_covariance(W, g.shape[1], f"process noise {what} W", who, definite=False)
        weff = g @ wg @ g.T
        weff = (weff + weff.T) / 2
    v = as_covariance(V, l_, f"sensor noise {what} V", who, definite=True)
    return weff, v


def _checked_problem(A: ArrayLike, C: ArrayLike, W: Any, V: Any, G: Any, subsystem: str,
                     *, discrete: bool) -> tuple[FloatArray, FloatArray, FloatArray,
                                                 FloatArray, str, list[str]]:
    """The checked data of one local filter: ``(A, C)``, the effective process noise
    ``G W G^T`` and ``V``, the name used in errors, and the stabilisability notes
    (detectability and stabilisability tested in the time base)."""
    a, c = _as_pair(A, C, subsystem)
    who = f"subsystem {subsystem!r}" if subsystem else "local design"
    weff, v = _noise_matrices(a, c, W, V, G, who)
    check_detectable(a, c, subsystem=subsystem, discrete=discrete)
    return a, c, weff, v, who, _check_stabilisable(a, weff, who, discrete=discrete)


def kalman_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    W: ArrayLike | float,
    V: ArrayLike | float,
    G: ArrayLike | None = None,
    subsystem: str = "",
) -> LocalGain:
    """The local Kalman-Bucy gain of ``(A, C)`` for process and sensor noise
    intensities (continuous time; for per-sample covariances in discrete time see
    :func:`discrete_kalman_gain`).

    Solves ``A S + S A^T - S C^T V^{-1} C S + G W G^T = 0`` for the stabilising ``S``
    (``scipy.linalg.solve_continuous_are``), re-checks its residual relative to the
    data (:data:`~retro_lmi.numerics.RICCATI_RTOL`), and returns
    ``H = -K = -S C^T V^{-1}``: the filter's ``K (y - y_hat)`` written in the project's
    convention ``H (y_hat - y)``, so that ``A + H C = A - K C`` is Hurwitz (proved by
    :func:`~retro_lmi.numerics.abscissa_bounds`).

    Parameters
    ----------
    A, C : array_like
        ``n x n`` and ``l x n``.
    W : array_like or float
        Process-noise intensity (the covariance of the white noise per unit time,
        ``E w(t) w(s)^T = W delta(t - s)``), positive semidefinite: ``n x n`` on ``x``
        (a number means ``W I``), or ``g x g`` on the noise input ``G``.
    V : array_like or float
        Sensor-noise intensity, ``l x l`` positive definite (a number means ``V I``).
    G : array_like, optional
        ``n x g`` process-noise input matrix (default ``I``: the noise acts on ``x``).
    subsystem : str
        Named in errors.

    Returns
    -------
    LocalGain
        ``method="kalman"``; ``P`` is ``S``, the steady-state error covariance of the
        local filter.

    Raises
    ------
    NotDetectableError
        ``(A, C)`` is not detectable.
    InvalidOptionError, DimensionError
        A covariance of the wrong shape, not symmetric, not positive semidefinite (``W``)
        or definite (``V``); or ``(A, (G W G^T)^{1/2})`` has a mode on the imaginary axis
        that no process noise reaches (no stabilising solution exists).
    VerificationError
        The Riccati solution fails its residual, symmetry or stability re-check.

    Examples
    --------
    >>> g = kalman_gain([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0]], W=1.0, V=0.1)
    >>> bool(g.abscissa < 0), g.method
    (True, 'kalman')
    """
    t0 = time.perf_counter()
    a, c, weff, v, who, notes = _checked_problem(A, C, W, V, G, subsystem, discrete=False)
    n, l_ = a.shape[0], c.shape[0]
    if l_ == 0:  # nothing measured: A is stable (detectable); S from the Lyapunov equation
        S = sla.solve_continuous_lyapunov(a, -weff)
        out = _finish(a, c, np.zeros((n, 0)), "kalman", subsystem, t0, P=(S + S.T) / 2,
                      solver="scipy.solve_continuous_lyapunov")
        out.notes += notes
        return out
    try:
        S = sla.solve_continuous_are(a.T, c.T, weff, v)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise VerificationError(f"{who}: the filter Riccati equation has no stabilising "
                                f"solution ({exc})") from None
    S = (S + S.T) / 2
    vinv_c = np.linalg.solve(v, c)
    res = a @ S + S @ a.T - S @ c.T @ vinv_c @ S + weff
    nS = float(np.linalg.norm(S))
    scale = (2 * float(np.linalg.norm(a)) * nS + nS ** 2 * float(np.linalg.norm(c.T @ vinv_c))
             + float(np.linalg.norm(weff)))
    if float(np.linalg.norm(res)) > RICCATI_RTOL * max(scale, np.finfo(float).tiny):
        raise VerificationError(f"{who}: the filter Riccati solution fails its residual "
                                f"check (relative residual "
                                f"{float(np.linalg.norm(res)) / max(scale, 1e-300):.3g})")
    if np.linalg.eigvalsh(S)[0] < -PSD_RTOL * max(1.0, nS):
        raise VerificationError(f"{who}: the filter Riccati solution is not positive "
                                "semidefinite")
    K = (vinv_c @ S).T  # S C^T V^{-1}
    H = -K
    out = _finish(a, c, H, "kalman", subsystem, t0, P=S, solver="scipy.solve_continuous_are")
    _require_hurwitz(a + H @ c, who, "the Kalman-Bucy gain")
    out.notes += notes
    return out


def discrete_kalman_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    W: ArrayLike | float,
    V: ArrayLike | float,
    G: ArrayLike | None = None,
    subsystem: str = "",
) -> LocalGain:
    """The local steady-state discrete Kalman filter gain of ``(A, C)`` for per-sample
    process and sensor noise covariances (discrete time).

    For ``x[k+1] = A x[k] + G w[k]``, ``y[k] = C x[k] + v[k]`` with ``Cov w[k] = W``,
    ``Cov v[k] = V > 0`` (white, uncorrelated), solves the filter DARE

        P = A P A^T - A P C^T (C P C^T + V)^{-1} C P A^T + G W G^T

    for the stabilising ``P`` (:func:`~retro_lmi.observers.riccati.dare_gain` with
    ``Q = G W G^T`` and ``R = V``), re-checks its residual relative to the sizes of its
    terms (:data:`~retro_lmi.numerics.RICCATI_RTOL`) and that it is positive
    semidefinite, and returns ``H = -L = -A P C^T (C P C^T + V)^{-1}``: the predictor
    filter ``x_hat[k+1] = A x_hat[k] + L (y[k] - y_hat[k])`` written in the project's
    convention ``H (y_hat - y)``, so the error ``e = x_hat - x`` obeys
    ``e[k+1] = (A + H C) e[k] - G w[k] - H v[k]`` and ``A + H C = A - L C`` has
    spectral radius ``< 1`` (proved by :func:`~retro_lmi.numerics.radius_bounds`).
    ``L`` is the gain of ``control.dlqe(A, G, C, W, V)``; the measurement-update
    (filter) gain is ``M = P C^T (C P C^T + V)^{-1}``, with ``L = A M``.

    Parameters
    ----------
    A, C : array_like
        ``n x n`` and ``l x n`` (the discrete-time matrices).
    W : array_like or float
        Per-sample process-noise covariance, positive semidefinite: ``n x n`` on ``x``
        (a number means ``W I``), or ``g x g`` on the noise input ``G``.
    V : array_like or float
        Per-sample sensor-noise covariance, ``l x l`` positive definite (a number means
        ``V I``).
    G : array_like, optional
        ``n x g`` process-noise input matrix (default ``I``).
    subsystem : str
        Named in errors.

    Returns
    -------
    LocalGain
        ``method="kalman"``; ``abscissa`` is ``rho(A + H C) - 1``; ``P`` is the
        steady-state a-priori error covariance ``Cov(x[k] - x_hat[k])`` of the local
        filter, the solution of
        ``P = (A + H C) P (A + H C)^T + G W G^T + H V H^T``.

    Raises
    ------
    NotDetectableError
        ``(A, C)`` is not detectable (a mode with ``|lambda| >= 1`` not seen by ``C``).
    InvalidOptionError, DimensionError
        A covariance of the wrong shape, not symmetric, not positive semidefinite
        (``W``) or definite (``V``); or ``(A, (G W G^T)^{1/2})`` has a mode on the unit
        circle that no process noise reaches (no stabilising solution exists).
    VerificationError
        The DARE has no stabilising solution, or its solution fails the residual,
        semidefiniteness or stability re-check.

    Examples
    --------
    >>> g = discrete_kalman_gain([[1.0, 0.1], [0.0, 1.0]], [[1.0, 0.0]], W=0.01, V=0.1)
    >>> bool(g.abscissa < 0), g.method
    (True, 'kalman')
    """
    t0 = time.perf_counter()
    a, c, weff, v, who, notes = _checked_problem(A, C, W, V, G, subsystem, discrete=True)
    n, l_ = a.shape[0], c.shape[0]
    if l_ == 0:  # nothing measured: A is Schur (detectable); P from the Stein equation
        P = sla.solve_discrete_lyapunov(a, weff)
        out = _finish(a, c, np.zeros((n, 0)), "kalman", subsystem, t0, discrete=True,
                      P=(P + P.T) / 2, solver="scipy.solve_discrete_lyapunov")
        out.notes += notes
        return out
    g = dare_gain(a, c, Q=weff, R=v, subsystem=subsystem)
    assert g.P is not None
    P = (g.P + g.P.T) / 2
    apc = a @ P @ c.T
    s_ = c @ P @ c.T + v
    terms = (a @ P @ a.T, apc @ np.linalg.solve(s_, apc.T), weff, P)
    res = terms[0] - terms[1] + terms[2] - terms[3]
    scale = sum(float(np.linalg.norm(t)) for t in terms)
    if float(np.linalg.norm(res)) > RICCATI_RTOL * max(scale, np.finfo(float).tiny):
        raise VerificationError(f"{who}: the discrete filter Riccati solution fails its "
                                f"residual check (relative residual "
                                f"{float(np.linalg.norm(res)) / max(scale, 1e-300):.3g})")
    if np.linalg.eigvalsh(P)[0] < -PSD_RTOL * max(1.0, float(np.linalg.norm(P))):
        raise VerificationError(f"{who}: the discrete filter Riccati solution is not "
                                "positive semidefinite")
    g.method, g.P, g.seconds = "kalman", P, time.perf_counter() - t0
    g.notes += notes
    return g


def _entry(value: Any, key: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InvalidOptionError(f"noise covariances, {key}: expected an object "
                                 '{"process": W, "sensor": V}')
    unknown = sorted(set(value) - _ENTRY_KEYS)
    if unknown:
        raise InvalidOptionError(f"noise covariances, {key}: unknown key {unknown[0]!r} "
                                 "(use process, sensor and optionally G)")
    return dict(value)


def resolve_noise_cov(network: Any, noise_cov: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each subsystem's ``{"process": W_i, "sensor": V_i[, "G": G_i]}``.

    Parameters
    ----------
    network : Network
    noise_cov : mapping
        ``{id: entry, ..., "default": entry}``: an entry per subsystem id and/or a
        shared ``"default"``; a subsystem's entry overrides the default key by key. The
        file form ``{"format": "retro-lmi/noise@1", "default": entry, "subsystems":
        {id: entry}}`` (:func:`read_noise_cov`) is accepted too. A key that is neither a
        subsystem id nor ``default`` is an error; so is a subsystem left without a
        process or sensor covariance. The numbers are noise intensities on a
        continuous-time network and per-sample covariances on a discrete-time one
        (see :func:`kalman_gains`).

    Returns
    -------
    dict
        ``{id: entry}`` for every subsystem, in network order (matrices unchecked:
        :func:`kalman_gain` / :func:`discrete_kalman_gain` check them, naming the
        subsystem and the matrix).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> sorted(resolve_noise_cov(radial_feeder(2), {"default": {"process": 1, "sensor": 1}}))
    ['s1', 's2']
    """
    if not isinstance(noise_cov, Mapping):
        raise InvalidOptionError("noise covariances: expected a mapping {id: {\"process\": W, "
                                 "\"sensor\": V}, \"default\": ...}")
    ids = list(network.ids)
    flat = dict(noise_cov)
    if "subsystems" in flat and "subsystems" not in ids:  # the file form
        fmt = flat.pop("format", NOISE_FORMAT)
        if fmt != NOISE_FORMAT:
            raise FormatError(f"noise covariances: format {fmt!r}: expected {NOISE_FORMAT!r}")
        subs = flat.pop("subsystems")
        if not isinstance(subs, Mapping):
            raise InvalidOptionError("noise covariances: 'subsystems' must be an object "
                                     "{id: {\"process\": W, \"sensor\": V}}")
        extra = sorted(set(flat) - {"default"})
        if extra:
            raise InvalidOptionError(f"noise covariances: unknown top-level key {extra[0]!r} "
                                     "(use format, default and subsystems)")
        if "default" in subs and "default" in flat:
            raise InvalidOptionError("noise covariances: 'default' given twice")
        flat.update(subs)
    elif "format" in flat and "format" not in ids:
        fmt = flat.pop("format")
        if fmt != NOISE_FORMAT:
            raise FormatError(f"noise covariances: format {fmt!r}: expected {NOISE_FORMAT!r}")
    has_default_id = "default" in ids
    default = {} if has_default_id or "default" not in flat else \
        _entry(flat.pop("default"), "default")
    unknown = sorted(k for k in flat if k not in set(ids))
    if unknown:
        raise InvalidOptionError(f"noise covariances: {unknown[0]!r} is not a subsystem of "
                                 "the network (ids or 'default')")
    out: dict[str, dict[str, Any]] = {}
    for sid in ids:
        entry = {**default, **(_entry(flat[sid], f"subsystem {sid!r}") if sid in flat else {})}
        for key, what in (("process", "process noise covariance W"),
                          ("sensor", "sensor noise covariance V")):
            if key not in entry:
                raise InvalidOptionError(f"subsystem {sid!r}, {what}: missing (give "
                                         f"{key!r} for it or in 'default')")
        out[sid] = entry
    return out


def kalman_gains(network: Any, noise_cov: Mapping[str, Any]) -> dict[str, LocalGain]:
    """The local Kalman gain of every subsystem, each from its own ``(A_i, C_i)`` and
    noise (:func:`resolve_noise_cov`), in the network's time base.

    Parameters
    ----------
    network : Network
    noise_cov : mapping
        As :func:`resolve_noise_cov` takes it. On a continuous-time network the numbers
        are intensities and the gains are Kalman-Bucy gains (:func:`kalman_gain`); on a
        discrete-time one (``network.is_discrete``) they are per-sample covariances and
        the gains are those of the steady-state discrete Kalman filter
        (:func:`discrete_kalman_gain`).

    Returns
    -------
    dict
        ``{id: LocalGain}`` in network order.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> gs = kalman_gains(radial_feeder(2), {"default": {"process": 1.0, "sensor": 0.1}})
    >>> all(g.abscissa < 0 for g in gs.values())
    True
    """
    cov = resolve_noise_cov(network, noise_cov)
    one = discrete_kalman_gain if getattr(network, "is_discrete", False) else kalman_gain
    return {s.id: one(s.A, s.C, W=cov[s.id]["process"], V=cov[s.id]["sensor"],
                      G=cov[s.id].get("G"), subsystem=s.id)
            for s in network.subsystems}


def read_noise_cov(path: str | Path) -> dict[str, Any]:
    """Read a noise-covariance file (``retro-lmi/noise@1``).

    ``{"format": "retro-lmi/noise@1", "default": {"process": W, "sensor": V},
    "subsystems": {"s1": {"process": W_1, "sensor": V_1, "G": G_1}}}``; ``default``,
    ``subsystems`` and ``G`` are optional, a number means that multiple of the identity.
    For a continuous-time network ``W`` and ``V`` are intensities (Kalman-Bucy), for a
    discrete-time one per-sample covariances (the discrete Kalman filter).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The file's object, for :func:`resolve_noise_cov`.

    Raises
    ------
    FormatError
        Not JSON, not an object, or another format.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise FormatError(f"{p}: not a JSON file ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise FormatError(f"{p}: expected a JSON object with format {NOISE_FORMAT!r}")
    if data.get("format") != NOISE_FORMAT:
        raise FormatError(f"{p}: format {data.get('format')!r}: expected {NOISE_FORMAT!r}")
    data.setdefault("subsystems", {})
    return data
