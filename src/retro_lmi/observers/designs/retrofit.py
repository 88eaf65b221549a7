"""The ``retrofit`` design (the paper's): local gains used in the eq. 6 observer.

Each gain is designed from ``(A_i, C_i)`` alone (:func:`retro_lmi.observers.local.local_gains`);
the eq. 6 error spectrum on every sub-network is ``spec A_cl(I) U spec(A_i + H_i C_i)``.
Every local loop ``A_i + H_i C_i`` is proved Hurwitz before the design is returned.
With ``noise_cov`` the local gains are the Kalman gains of the given process and sensor
noise (:mod:`retro_lmi.observers.kalman`): Kalman-Bucy gains of intensities on a
continuous-time network, steady-state discrete Kalman filter gains of per-sample
covariances on a discrete-time one; they are still local, so the theorem holds for them
unchanged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ... import subsets as _subsets
from ...exceptions import UndecidedError, UnstableDesignError
from ...numerics import UNDECIDED, UNSTABLE
from ...system import Network
from ..detectability import format_mode
from ..gain import LocalGain, hurwitz_codes
from ..local import DEFAULT_EPS, LocalMethod, local_gains
from ..regions import Region
from .base import Design, _id_list, _local_notes, _weight_repr

__all__ = ["retrofit_design"]


def retrofit_design(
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
    backend: str = "auto",
    scheduler: str | None = None,
    noise_cov: Mapping[str, Any] | None = None,
) -> Design:
    """The paper's retrofit design: local gains with ``A_i + H_i C_i`` Hurwitz.

    Each gain is designed from ``(A_i, C_i)`` alone (O(N) work); used in eq. 6 the
    observer's error spectrum on every ``Sigma_I`` is
    ``spec A_cl(I) U spec(A_i + H_i C_i)``, stable under Assumption 1.

    Parameters
    ----------
    network : Network
    method, region, decay, Q, R, max_gain, eps, solver, jobs, backend, scheduler
        See :func:`local_gains`.
    noise_cov : mapping, optional
        ``{id: {"process": W_i, "sensor": V_i}, "default": {...}}`` (excludes ``Q``,
        ``R`` and the LMI routes). Continuous time: ``W_i``, ``V_i`` are intensities and
        the local gains the Kalman-Bucy gains ``H_i = -S_i C_i^T V_i^{-1}``
        (:func:`~retro_lmi.observers.kalman.kalman_gain`). Discrete time: they are
        per-sample covariances and the local gains those of the steady-state discrete
        Kalman filter, ``H_i = -A_i P_i C_i^T (C_i P_i C_i^T + V_i)^{-1}``
        (:func:`~retro_lmi.observers.kalman.discrete_kalman_gain`). Recorded in
        ``settings`` and ``notes``; ``Design.local[id].P`` is the local filter's
        steady-state (discrete: a-priori) error covariance.

    Returns
    -------
    Design

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = retrofit_design(radial_feeder(3))
    >>> all(g.abscissa < 0 for g in d.local.values())
    True
    """
    t0 = time.perf_counter()
    loc = local_gains(network, method=method, region=region, decay=decay, Q=Q, R=R,
                      max_gain=max_gain, eps=eps, solver=solver, jobs=jobs, backend=backend,
                      scheduler=scheduler, noise_cov=noise_cov)
    verification = _verify_local_loops(network, loc)
    statuses = {g.status for g in loc.values()}
    solvers = {g.solver for g in loc.values() if g.solver}
    n_lmis = len(loc) if method != "riccati" else 0
    settings: dict[str, Any] = {"method": method}
    if region is not None or decay is not None:
        settings["region"] = (region or Region(decay=decay)).to_dict()
    kalman: list[str] = []
    if noise_cov is not None and network.is_discrete:
        settings["method"] = "kalman"
        settings["local_gains"] = "discrete-kalman"
        settings["noise"] = "discrete Kalman filter, per-sample covariances"
        settings["noise_cov"] = _noise_repr(noise_cov)
        kalman = ["local gains are steady-state discrete Kalman filter gains (discrete "
                  "Kalman filter, per-sample covariances Cov w_i[k] = W_i, Cov v_i[k] = "
                  "V_i): H_i = -A_i P_i C_i^T (C_i P_i C_i^T + V_i)^{-1}, P_i = A_i P_i "
                  "A_i^T - A_i P_i C_i^T (C_i P_i C_i^T + V_i)^{-1} C_i P_i A_i^T + G_i W_i "
                  "G_i^T (Design.local[id].P = P_i, the steady-state a-priori error "
                  "covariance of the local filter)"]
    elif noise_cov is not None:
        settings["method"] = "kalman"
        settings["local_gains"] = "kalman-bucy"
        settings["noise_cov"] = _noise_repr(noise_cov)
        kalman = ["local gains are Kalman-Bucy gains from the given noise covariances: "
                  "H_i = -S_i C_i^T V_i^{-1}, A_i S_i + S_i A_i^T - S_i C_i^T V_i^{-1} C_i S_i "
                  "+ W_i = 0 (process W_i, sensor V_i; Design.local[id].P = S_i, the "
                  "steady-state error covariance of the local filter)"]
    elif method == "riccati":
        settings["Q"] = _weight_repr(Q)
        settings["R"] = _weight_repr(R)
    if max_gain is not None:
        settings["max_gain"] = max_gain
    return Design(
        "retrofit", {k: g.H for k, g in loc.items()},
        status="optimal_inaccurate" if "optimal_inaccurate" in statuses else "optimal",
        solver=", ".join(sorted(solvers)) or "n/a",
        seconds=time.perf_counter() - t0, solve_seconds=sum(g.seconds for g in loc.values()),
        n_lmis=n_lmis, n_riccati=len(loc) if method == "riccati" else 0,
        subsets_covered=_subsets.total_subsets(network.N), local=loc, settings=settings,
        notes=["local gains from (A_i, C_i) only; eq. 6 error spectrum on every "
               "sub-network = spec A_cl(I) U spec(A_i + H_i C_i)",
               f"every A_i + H_i C_i proved {_stable_word(network)}; "
               "stability on every sub-network also needs Assumption 1 (not checked "
               "here: run retro-lmi check)"]
        + kalman + _local_notes(loc),
        verification=verification,
    )


def _noise_repr(noise_cov: Mapping[str, Any]) -> dict[str, Any]:
    """The covariances as given, JSON-ready (numbers stay numbers, matrices lists)."""
    def conv(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, str):
            return v
        return _weight_repr(v)
    return {str(k): conv(v) for k, v in noise_cov.items()}


def _verify_local_loops(network: Network, loc: dict[str, LocalGain]) -> dict[str, Any]:
    """Every ``A_i + H_i C_i`` proved Hurwitz (:func:`~retro_lmi.numerics.abscissa_bounds`,
    batched by order); raise UnstableDesignError / UndecidedError naming the subsystems."""
    groups: dict[int, list[int]] = {}
    for k, s in enumerate(network.subsystems):
        groups.setdefault(s.n, []).append(k)
    unstable: list[str] = []
    undecided: list[str] = []
    for ks in groups.values():
        subs = [network.subsystems[k] for k in ks]
        for start in range(0, len(subs), 4096):
            part = subs[start:start + 4096]
            stack = np.stack([s.A + np.asarray(loc[s.id].H) @ s.C for s in part])
            codes = hurwitz_codes(stack, discrete=network.is_discrete)
            unstable += [s.id for s, c in zip(part, codes, strict=True) if c == UNSTABLE]
            undecided += [s.id for s, c in zip(part, codes, strict=True) if c == UNDECIDED]
    if unstable:
        worst = max(unstable, key=lambda k: loc[k].abscissa)
        raise UnstableDesignError(
            f"retrofit design: A_i + H_i C_i is not "
            f"{'Schur' if network.is_discrete else 'Hurwitz'} for {_id_list(unstable)} "
            f"(subsystem {worst!r}: mode lambda = "
            f"{format_mode(_rightmost(loc[worst].eigenvalues, network.is_discrete))})")
    if undecided:
        raise UndecidedError(
            f"retrofit design: whether A_i + H_i C_i is Hurwitz cannot be decided for "
            f"{_id_list(undecided)} (abscissa {loc[undecided[0]].abscissa:.3g} within "
            "rounding of 0, or an ill-conditioned eigenvalue); ask for a decay rate "
            "(decay=) or rescale the model")
    slowest = max(loc.values(), key=lambda g: g.abscissa) if loc else None
    return {"status": "stable", "promise": "every local loop A_i + H_i C_i",
            "checked": len(loc),
            "worst_local_abscissa": slowest.abscissa if slowest else None,
            "certificate": ("spectral radius enclosure (numerics.radius_bounds)"
                            if network.is_discrete else
                            "eigenvalue enclosure (numerics.abscissa_bounds)")}


def _stable_word(network: Network) -> str:
    """How the local loops are stable in the network's time base."""
    return ("Schur (spectral radius < 1, local DARE gains)" if network.is_discrete
            else "Hurwitz")


def _rightmost(eigs: Any, discrete: bool = False) -> complex:
    z = np.asarray(eigs, dtype=complex).ravel()
    key = np.abs(z) if discrete else z.real
    return complex(z[int(np.argmax(key))]) if z.size else complex(math.nan)
