"""Local observer gains: ``H_i`` with ``A_i + H_i C_i`` in a region of the plane.

Sign convention (docs/pages/theory.md): the error feedback is ``H_i (y_hat_i - y_i)``, so a
stabilising gain makes ``A_i + H_i C_i`` Hurwitz.

This module runs the local designs over a network (:func:`local_gains`: batched by
shape, or in chunks on workers); the parts are

* :mod:`~retro_lmi.observers.regions`: the LMI regions (:class:`Region`);
* :mod:`~retro_lmi.observers.gain`: the result (:class:`LocalGain`) and the Hurwitz
  checks;
* :mod:`~retro_lmi.observers.detectability`: the PBH test (:func:`check_detectable`);
* :mod:`~retro_lmi.observers.riccati`: **Riccati / LQR** (the paper's choice),
  :func:`riccati_gain` and :func:`riccati_gains_batch`;
* :mod:`~retro_lmi.observers.kalman`: **Kalman** gains from process and sensor noise
  (``noise_cov``): Kalman-Bucy gains from intensities in continuous time
  (:func:`kalman_gain`), steady-state discrete Kalman filter gains from per-sample
  covariances in discrete time (:func:`discrete_kalman_gain`), and :func:`kalman_gains`;
* :mod:`~retro_lmi.observers.local_lmi`: **LMI** (Chilali & Gahinet D-regions),
  :func:`lmi_gain`, :func:`max_decay_gain` and the compiled
  :class:`LocalLMISynthesizer` (with the direct CLARABEL form of
  :mod:`~retro_lmi.observers.local_conic`).

Every observer name this module had before the split is still importable from it (a
test that substitutes a function patches the part that looks it up, e.g.
:mod:`~retro_lmi.observers.local_lmi` for ``solve``). Every answer
is re-verified in numpy before it is returned, and every fallback and retry is
recorded in :attr:`LocalGain.notes`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from ..exceptions import InvalidOptionError
from ..numerics import STABLE
from ..system import Network
from .detectability import UnobservableMode as UnobservableMode
from .detectability import check_detectable as check_detectable
from .detectability import eigen_radius as eigen_radius
from .detectability import format_mode as format_mode
from .detectability import unobservable_modes as unobservable_modes
from .gain import FloatArray as FloatArray
from .gain import LocalGain as LocalGain
from .gain import hurwitz_codes as hurwitz_codes
from .kalman import discrete_kalman_gain as discrete_kalman_gain
from .kalman import kalman_gain as kalman_gain
from .kalman import kalman_gains
from .local_lmi import DEFAULT_EPS as DEFAULT_EPS
from .local_lmi import DEFAULT_MAX_GAIN as DEFAULT_MAX_GAIN
from .local_lmi import LocalLMISynthesizer as LocalLMISynthesizer
from .local_lmi import lmi_gain as lmi_gain
from .local_lmi import max_decay_gain as max_decay_gain
from .regions import Region as Region
from .riccati import riccati_gain as riccati_gain
from .riccati import riccati_gains_batch as riccati_gains_batch

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_MAX_GAIN",
    "LocalGain",
    "LocalLMISynthesizer",
    "LocalMethod",
    "Region",
    "UnobservableMode",
    "check_detectable",
    "discrete_kalman_gain",
    "eigen_radius",
    "format_mode",
    "hurwitz_codes",
    "kalman_gain",
    "lmi_gain",
    "local_gains",
    "max_decay_gain",
    "riccati_gain",
    "riccati_gains_batch",
    "unobservable_modes",
]

LocalMethod = Literal["riccati", "lmi", "max-decay"]


def _local_one(args: tuple[str, FloatArray, FloatArray, str, dict[str, Any]]) -> LocalGain:
    sid, A, C, method, kw = args
    if method == "riccati":
        return riccati_gain(A, C, Q=kw.get("Q"), R=kw.get("R"), subsystem=sid)
    if method == "lmi":
        return lmi_gain(A, C, region=kw.get("region"), eps=kw.get("eps", DEFAULT_EPS),
                        max_gain=kw.get("max_gain"), solver=kw.get("solver"), subsystem=sid)
    if method == "max-decay":
        mg = kw.get("max_gain")
        return max_decay_gain(A, C, max_gain=DEFAULT_MAX_GAIN if mg is None else mg,
                              eps=kw.get("eps", DEFAULT_EPS), solver=kw.get("solver"),
                              subsystem=sid)
    raise InvalidOptionError(f"local method {method!r}: use riccati, lmi or max-decay")


def local_gains(
    network: Network,
    *,
    method: LocalMethod = "riccati",
    region: Region | None = None,
    decay: float | None = None,
    Q: Any = None,
    R: Any = None,
    max_gain: float | None = None,
    eps: float = DEFAULT_EPS,
    solver: str | None = None,
    jobs: int = 1,
    chunk_size: int = 2000,
    backend: str = "auto",
    scheduler: str | None = None,
    noise_cov: Mapping[str, Any] | None = None,
) -> dict[str, LocalGain]:
    """Local gains for every subsystem, each from its own ``(A_i, C_i)`` only.

    Parameters
    ----------
    network : Network
    method : {"riccati", "lmi", "max-decay"}
        Riccati/LQR (weights ``Q``, ``R``), an LMI for a region (or ``decay``), or the
        maximal decay rate with ``||H_i|| <= max_gain`` (bisection).
    region, decay : optional
        LMI region (``decay`` is shorthand for ``Region(decay=decay)``).
    Q, R : optional
        LQR weights (scalars or matrices), default identities.
    max_gain, eps, solver
        LMI options.
    jobs : int
        Workers (chunks of ``chunk_size`` subsystems).
    chunk_size : int
    backend, scheduler
        Where the chunks run (see :mod:`retro_lmi.parallel`): ``processes`` or
        ``dask`` (a LocalCluster of ``jobs`` workers, or the scheduler given).
    noise_cov : mapping, optional
        Per subsystem id ``{"process": W_i, "sensor": V_i}`` (and/or a shared
        ``"default"``; see :func:`~retro_lmi.observers.kalman.resolve_noise_cov`): the
        gains are then the local Kalman gains, solved one by one (each a small Riccati
        equation). On a continuous-time network ``W_i``, ``V_i`` are intensities and the
        gains the Kalman-Bucy gains (:func:`~retro_lmi.observers.kalman.kalman_gain`,
        ``H_i = -S_i C_i^T V_i^{-1}``); on a discrete-time network they are per-sample
        covariances and the gains those of the steady-state discrete Kalman filter
        (:func:`~retro_lmi.observers.kalman.discrete_kalman_gain`,
        ``H_i = -A_i P_i C_i^T (C_i P_i C_i^T + V_i)^{-1}``). Only with
        ``method="riccati"`` and without ``Q``, ``R``, ``region`` or ``decay``.

    Returns
    -------
    dict
        ``{id: LocalGain}``.
    """
    if region is not None and decay is not None:
        raise InvalidOptionError("give either region or decay, not both")
    if network.is_discrete:
        return _discrete_gains(network, method, Q, R, region, decay, noise_cov)
    if region is not None and decay is not None:
        raise InvalidOptionError("give either region or decay, not both")
    if decay is not None:
        region = Region(decay=decay)
    if noise_cov is not None:
        if method != "riccati" or region is not None or Q is not None or R is not None:
            raise InvalidOptionError("noise_cov gives Kalman-Bucy gains (the Riccati route "
                                     "with Q = W and R = V): it excludes method='lmi' / "
                                     "'max-decay', region, decay, Q and R")
        return kalman_gains(network, noise_cov)
    if method == "riccati" and region is not None:
        raise InvalidOptionError("a region or decay needs method='lmi' (Riccati takes Q and "
                                 "R)")
    kw = {"Q": Q, "R": R, "region": region, "max_gain": max_gain, "eps": eps,
          "solver": solver}
    N = network.N
    if method == "riccati" and jobs <= 1 and scheduler is None:
        return _riccati_batched(network, Q, R)
    if (jobs <= 1 and scheduler is None) or N < 2 * chunk_size:
        if method == "riccati":
            return _riccati_batched(network, Q, R)
        return {s.id: _local_one((s.id, s.A, s.C, method, kw)) for s in network.subsystems}
    from ..parallel import map_chunks

    tasks = ((k, (start, min(N, start + chunk_size), method, kw))
             for k, start in enumerate(range(0, N, chunk_size)))
    parts = dict(map_chunks(network, _local_range, tasks, jobs=jobs, backend=backend,
                            scheduler=scheduler))
    out: dict[str, LocalGain] = {}
    for k in sorted(parts):
        out.update(parts[k])
    return {s.id: out[s.id] for s in network.subsystems}


def _discrete_gains(network: Network, method: str, Q: Any, R: Any, region: Any,
                    decay: Any, noise_cov: Any) -> dict[str, LocalGain]:
    """Local gains of a discrete-time network, each from its own ``(A_i, C_i)``: the
    DARE (:func:`~retro_lmi.observers.riccati.dare_gain`, ``method="riccati"``), the
    steady-state discrete Kalman filter of per-sample noise covariances (``noise_cov``,
    :func:`~retro_lmi.observers.kalman.discrete_kalman_gain`), or the LMI of a disk
    region inside the unit disk (``method="lmi"``; ``decay=m`` is the disk
    ``|z| < 1 - m``, default the unit disk)."""
    from .riccati import dare_gain

    where = f"network {network.name!r} is discrete (dt = {network.dt:g})"
    if noise_cov is not None:
        if method != "riccati" or region is not None or decay is not None or \
                Q is not None or R is not None:
            raise InvalidOptionError(f"{where}: noise_cov gives the discrete Kalman filter "
                                     "gains of the per-sample covariances (the DARE with "
                                     "Q = G W G^T and R = V): it excludes method='lmi' / "
                                     "'max-decay', region, decay, Q and R")
        return kalman_gains(network, noise_cov)
    if method == "riccati":
        if region is not None or decay is not None:
            raise InvalidOptionError(f"{where}: its Riccati gains come from the discrete "
                                     "Riccati equation (Q and R); a region or decay needs "
                                     "method='lmi'")
        return {s.id: dare_gain(s.A, s.C, Q=Q, R=R, subsystem=s.id)
                for s in network.subsystems}
    if method == "lmi":
        if decay is not None:
            if not (isinstance(decay, int | float) and 0 <= decay < 1):
                raise InvalidOptionError(f"{where}: decay == {decay!r} is a contraction "
                                         "margin there, in [0, 1)")
            region = Region(disk=(0.0, 1.0 - float(decay)))
        reg = region if region is not None else Region(disk=(0.0, 1.0))
        return {s.id: lmi_gain(s.A, s.C, region=reg, subsystem=s.id, discrete=True)
                for s in network.subsystems}
    raise InvalidOptionError(f"{where}: local method {method!r}: use riccati (DARE) or lmi "
                             "(a disk region)")


def _local_range(network: Network, start: int, stop: int, method: str,
                 kw: dict[str, Any]) -> dict[str, LocalGain]:
    """Local gains of subsystems ``start:stop`` (a chunk for a worker)."""
    if method == "riccati":
        sub = Network(network.subsystems[start:stop])
        return _riccati_batched(sub, kw.get("Q"), kw.get("R"))
    return {s.id: _local_one((s.id, s.A, s.C, method, kw))
            for s in network.subsystems[start:stop]}


def _riccati_batched(network: Network, Q: Any, R: Any) -> dict[str, LocalGain]:
    """Riccati gains for all subsystems, batched by shape (detectability checked)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for k, s in enumerate(network.subsystems):
        groups.setdefault((s.n, s.l), []).append(k)
    # PBH only where A_i is not proved stable (one batched screen per shape), in order
    todo: list[int] = []
    for ks in groups.values():
        for start in range(0, len(ks), 4096):
            chunk = ks[start:start + 4096]
            codes = hurwitz_codes(np.stack([network.subsystems[k].A for k in chunk]))
            todo += [k for k, c in zip(chunk, codes, strict=True) if c != STABLE]
    for k in sorted(todo):
        s = network.subsystems[k]
        check_detectable(s.A, s.C, subsystem=s.id)
    out: dict[str, LocalGain] = {}
    for ks in groups.values():
        subs = [network.subsystems[k] for k in ks]
        for start in range(0, len(subs), 4096):
            part = subs[start:start + 4096]
            gains = riccati_gains_batch(np.stack([s.A for s in part]),
                                        np.stack([s.C for s in part]), Q=Q, R=R,
                                        subsystems=[s.id for s in part])
            out.update({s.id: g for s, g in zip(part, gains, strict=True)})
    return {s.id: out[s.id] for s in network.subsystems}
