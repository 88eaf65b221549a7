"""The ``conventional`` design: eq. 2 gains chosen on the full network only.

``method="structured"``: one LMI on the full network with block-diagonal
``P = blkdiag(P_i)`` and ``Y = blkdiag(Y_i)``, ``H_i = P_i^{-1} Y_i``;
``method="local"``: the local (retrofit) gains used in eq. 2, accepted only if they
stabilise the full network's eq. 2 error dynamics. Either way the design promises the
full network and nothing else.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numpy as np

from ...exceptions import InvalidOptionError
from ...system import Network
from ..local import DEFAULT_EPS, LocalMethod, local_gains
from .base import Design, _local_notes, _weight_repr
from .block_lmi import DEFAULT_LMI_MAX_GAIN, _block_lmis, _check_design_options, _lmi_notes
from .subnetworks import (
    _check_detectable_network,
    _components,
    _error_bounds,
    _fmt_ids,
    _verify_error_stability,
)

__all__ = ["conventional_design"]


def conventional_design(
    network: Network,
    *,
    method: Literal["structured", "local"] = "structured",
    decay: float | None = None,
    eps: float = DEFAULT_EPS,
    max_gain: float | None = None,
    solver: str | None = None,
    local_method: LocalMethod = "riccati",
    Q: Any = None,
    R: Any = None,
) -> Design:
    """Eq. 2 gains chosen on the full network only (may break under disconnection).

    The design promises a stable eq. 2 error on the full network and nothing else. It
    runs the PBH test on the full network first, and verifies the promise before it
    returns (module notes).

    Parameters
    ----------
    network : Network
    method : {"structured", "local"}
        ``structured``: one block-diagonal LMI on the full network (decay ``decay``).
        ``local``: local gains (``local_method``, ``Q``, ``R``) accepted when they
        stabilise the full network's eq. 2 error dynamics.
    decay : float, optional
        Required decay rate (``structured``, ``>= 0``); default: the largest one
        reachable with ``||Y_i|| <= max_gain`` (bisection; ``max_gain`` default 10).
    eps, max_gain, solver
        LMI options (``structured``).
    local_method, Q, R
        Local synthesis options (``local``).

    Returns
    -------
    Design

    Raises
    ------
    NotDetectableError
        The full network has an unstable mode that no measurement sees.
    InfeasibleError
        No structured gains exist.
    UnstableDesignError
        The gains found do not make the full network's error dynamics stable (the
        local gains, or a maximised decay rate below 0).
    UndecidedError
        The arithmetic cannot decide whether they do.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = conventional_design(radial_feeder(3))
    >>> d.n_lmis, d.subsets_covered, d.verification["status"]
    (1, 1, 'stable')
    """
    t0 = time.perf_counter()
    _check_design_options(decay, eps, max_gain)
    if method not in ("structured", "local"):
        raise InvalidOptionError(f"method == {method!r}, must be 'structured' or 'local'")
    full = tuple(range(network.N))
    blocks = _components(network, full)
    what = f"conventional design ({method})"

    def where(blk: tuple[int, ...]) -> str:
        part = "" if len(blk) == network.N else \
            f" (mode of its strongly connected part {_fmt_ids(network, blk)})"
        return "on the full network" + part

    _check_detectable_network(network, [full], what=what)
    if method == "local":
        loc = local_gains(network, method=local_method, Q=Q, R=R)
        gains = {k: g.H for k, g in loc.items()}
        ver = _verify_error_stability(network, gains, blocks, what=what, where=where,
                                      certified=False)
        ver["promise"] = "the full network"
        return Design("conventional", gains, seconds=time.perf_counter() - t0,
                      n_riccati=network.N if local_method == "riccati" else 0,
                      n_lmis=0 if local_method == "riccati" else network.N,
                      subsets_covered=1, local=loc,
                      settings={"method": "local", "local_method": local_method,
                                "Q": _weight_repr(Q), "R": _weight_repr(R)},
                      notes=[f"local gains in eq. 2; full-network error abscissa "
                             f"{ver['worst_abscissa']:.6g} (proved <= "
                             f"{ver['worst_abscissa_bound']:.6g})"] + _local_notes(loc),
                      verification=ver)
    if decay is None and max_gain is None:
        max_gain = DEFAULT_LMI_MAX_GAIN
    start = float(np.max(_error_bounds(network, None, blocks).value))
    gains, info = _block_lmis(network, [full], decay=decay, eps=eps, max_gain=max_gain,
                              solver=solver, context="conventional design (full network)",
                              start_abscissa=start)
    certified = info["decay"] >= 0
    ver = _verify_error_stability(network, gains, blocks, what=what, where=where,
                                  certified=certified)
    ver["lmi_decay"] = info["decay"]
    ver["promise"] = "the full network"
    notes = [f"one block-diagonal LMI on the full network; decay rate {info['decay']:.6g} "
             "certified by the re-checked LMI" + ("" if certified else
                                                  " (below 0: stability rests on the "
                                                  "eigenvalue enclosure)"),
             f"full-network error abscissa {ver['worst_abscissa']:.6g} (proved <= "
             f"{ver['worst_abscissa_bound']:.6g})"]
    return Design("conventional", gains, status=info["status"], solver=info["solver"],
                  seconds=time.perf_counter() - t0, build_seconds=info["build"],
                  solve_seconds=info["solve"], n_lmis=info["n_lmis"], subsets_covered=1,
                  settings={"method": "structured", "decay": info["decay"], "eps": eps,
                            "max_gain": max_gain, "decay_maximised": decay is None,
                            "n_solves": info["n_solves"]},
                  notes=notes + _lmi_notes(info), verification=ver)
