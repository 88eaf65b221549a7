"""Local Kalman-Bucy gains: the Riccati gains taken from noise covariances.

Each subsystem ``x_i' = A_i x_i + G_i w_i``, ``y_i = C_i x_i + v_i`` with white process
noise ``w_i`` (covariance ``W_i``) and sensor noise ``v_i`` (covariance ``V_i > 0``)
has the stationary Kalman-Bucy filter ``x_hat' = A x_hat + K (y - y_hat)`` with

    A S + S A^T - S C^T V^{-1} C S + G W G^T = 0,      K = S C^T V^{-1},

``S`` the stabilising solution (the steady-state error covariance).

**Sign.** The project writes the error feedback ``H_i (y_hat_i - y_i)``
(docs/pages/theory.md). ``K (y - y_hat) = -K (y_hat - y)``, so ``H_i = -K_i`` and the
error ``e = x_hat - x`` obeys ``e' = (A_i + H_i C_i) e = (A_i - K_i C_i) e`` (noise
aside): the filter's stable error matrix is the project's local loop. The gain is the
dual-LQR gain of :func:`~retro_lmi.observers.riccati.riccati_gain` with
``Q = G W G^T`` and ``R = V``; what this module adds is the covariances' checks, the
stabilisability test of ``(A, (G W G^T)^{1/2})`` and the per-subsystem covariances of
a network (:func:`kalman_gains`).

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
    abscissa_bounds,
    input_magnitude_problem,
    singular_rtol,
)
from .detectability import check_detectable, eigen_radius, format_mode, unobservable_modes
from .gain import FloatArray, LocalGain, _as_pair, _finish, _require_hurwitz

__all__ = ["NOISE_FORMAT", "as_covariance", "as_noise_matrix", "kalman_gain", "kalman_gains",
           "read_noise_cov", "resolve_noise_cov"]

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


def _check_stabilisable(a: FloatArray, w: FloatArray, who: str) -> list[str]:
    """``(A, W^{1/2})`` may miss unstable modes (the filter still stabilises them) but no
    mode on the imaginary axis: there the filter Riccati equation has no stabilising
    solution. Raise for that; return notes for the unstable modes without noise."""
    radius = eigen_radius(abscissa_bounds(a[None]))
    tol = max(radius, PBH_RTOL * max(1.0, float(np.linalg.norm(a, 2))))
    modes = unobservable_modes(a.T, _psd_sqrt(w).T, radius=tol)
    marginal = [m for m in modes if not m.eigenvalue.real > tol]
    if marginal:
        lam = format_mode(marginal[0].eigenvalue)
        raise InvalidOptionError(
            f"{who}: (A, W^(1/2)) is not stabilisable: the mode lambda = {lam} is on the "
            "imaginary axis (to within rounding) and receives no process noise, so the "
            "filter Riccati equation has no stabilising solution; give that mode process "
            "noise (W > 0 on it)")
    return [f"the unstable mode lambda = {format_mode(m.eigenvalue)} receives no process "
            "noise; the Kalman-Bucy gain still stabilises it" for m in modes if m.unstable]


def kalman_gain(
    A: ArrayLike,
    C: ArrayLike,
    *,
    W: ArrayLike | float,
    V: ArrayLike | float,
    G: ArrayLike | None = None,
    subsystem: str = "",
) -> LocalGain:
    """The local Kalman-Bucy gain of ``(A, C)`` for process and sensor noise.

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
        Process-noise covariance, positive semidefinite: ``n x n`` on ``x`` (a number
        means ``W I``), or ``g x g`` on the noise input ``G``.
    V : array_like or float
        Sensor-noise covariance, ``l x l`` positive definite (a number means ``V I``).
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
    a, c = _as_pair(A, C, subsystem)
    n, l_ = a.shape[0], c.shape[0]
    who = f"subsystem {subsystem!r}" if subsystem else "local design"
    if G is None:
        weff = as_covariance(W, n, "process noise covariance W", who, definite=False)
    else:
        g = np.asarray(G, dtype=float)
        if g.ndim != 2 or g.shape[0] != n:
            raise DimensionError(f"{who}, process noise input G: expected shape ({n}, g), "
                                 f"found {g.shape}")
        g = as_noise_matrix(g, g.shape, "process noise input G", who)
        wg = as_covariance(W, g.shape[1], "process noise covariance W", who, definite=False)
        weff = g @ wg @ g.T
        weff = (weff + weff.T) / 2
    v = as_covariance(V, l_, "sensor noise covariance V", who, definite=True)
    check_detectable(a, c, subsystem=subsystem)
    notes = _check_stabilisable(a, weff, who)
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
        process or sensor covariance.

    Returns
    -------
    dict
        ``{id: entry}`` for every subsystem, in network order (matrices unchecked:
        :func:`kalman_gain` checks them, naming the subsystem and the matrix).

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
    """:func:`kalman_gain` for every subsystem, each from its own ``(A_i, C_i)`` and
    covariances (:func:`resolve_noise_cov`).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> gs = kalman_gains(radial_feeder(2), {"default": {"process": 1.0, "sensor": 0.1}})
    >>> all(g.abscissa < 0 for g in gs.values())
    True
    """
    cov = resolve_noise_cov(network, noise_cov)
    return {s.id: kalman_gain(s.A, s.C, W=cov[s.id]["process"], V=cov[s.id]["sensor"],
                              G=cov[s.id].get("G"), subsystem=s.id)
            for s in network.subsystems}


def read_noise_cov(path: str | Path) -> dict[str, Any]:
    """Read a noise-covariance file (``retro-lmi/noise@1``).

    ``{"format": "retro-lmi/noise@1", "default": {"process": W, "sensor": V},
    "subsystems": {"s1": {"process": W_1, "sensor": V_1, "G": G_1}}}``; ``default``,
    ``subsystems`` and ``G`` are optional, a number means that multiple of the identity.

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
