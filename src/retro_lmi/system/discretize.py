"""Sampling a continuous network: each subsystem discretised on its own.

The sampled-data network is that of digital controllers exchanging samples: every
subsystem ``Sigma_i`` holds its inputs (the interconnection input ``v_i`` and the
reference ``r_i``) between samples, advances its own dynamics over one period ``T``,
and the algebraic equations of the interconnection hold at the sample times:

.. math::

    x_i[k+1] = A^d_i x_i[k] + L^d_i v_i[k] + B^d_i r_i[k], \\qquad
    w_i[k] = W^d_i x_i[k] + Z^d_i v_i[k] + U^d_i r_i[k], \\qquad
    y_i[k] = C^d_i x_i[k] + E^d_i v_i[k] + D^d_i r_i[k],

and ``v_i[k] = sum_j M_ij w_j[k]``. The couplings ``M`` are unchanged.

``method="zoh"`` (zero-order hold, the default) is exact for inputs held constant
between samples: ``A^d = exp(A T)``, ``[L^d B^d] = int_0^T exp(A s) ds [L B]``, and the
output matrices are unchanged. ``method="tustin"`` is the bilinear transform (scipy's
``bilinear``, ``alpha = 1/2``): ``A^d = (I - A T/2)^{-1} (I + A T/2)``, and the output
matrices change too (``C^d = C (I - A T/2)^{-1}``, ``D^d = D + C^d B^d / 2`` in the
stacked form), so the algebraic loop ``Z`` of the sampled network is not that of the
continuous one.

Only the subsystems are sampled, each with its own inputs held: the sampled network is
*not* ``exp`` of the continuous network's closed-loop matrix (the couplings act at the
samples only). For a small period the two agree to first order in ``T``; a subsystem
whose own dynamics are fast for the period (a pole with ``|lambda| T > 1``) is named in
a :class:`SamplingWarning`.
"""

from __future__ import annotations

import math
import warnings
from typing import Literal

import numpy as np

from ..exceptions import BadInputError, InvalidOptionError
from .network import Network
from .subsystem import Subsystem

__all__ = ["DISCRETIZE_METHODS", "DiscretizeMethod", "SamplingWarning", "discretize",
           "fast_subsystems"]

DiscretizeMethod = Literal["zoh", "tustin"]
#: The values of :data:`DiscretizeMethod`.
DISCRETIZE_METHODS: tuple[DiscretizeMethod, ...] = ("zoh", "tustin")
#: A subsystem pole with ``|lambda| T`` above this is fast for the period.
FAST_POLE_PRODUCT = 1.0


class SamplingWarning(UserWarning):
    """A subsystem's own dynamics are fast for the sampling period (``|lambda| T > 1``)."""


def fast_subsystems(network: Network, dt: float) -> dict[str, float]:
    """The subsystems with a pole of ``|lambda| dt > 1``, with their largest product.

    Parameters
    ----------
    network : Network
        Continuous time.
    dt : float
        The sampling period (s).

    Returns
    -------
    dict
        ``{id: max |lambda| dt}`` of the fast subsystems only.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> fast_subsystems(radial_feeder(2), 0.01), list(fast_subsystems(radial_feeder(2), 10.0))
    ({}, ['s1', 's2'])
    """
    out = {}
    for s in network.subsystems:
        product = float(np.max(np.abs(np.linalg.eigvals(s.A)))) * float(dt)
        if product > FAST_POLE_PRODUCT:
            out[s.id] = product
    return out


def _sampled(s: Subsystem, dt: float, method: DiscretizeMethod) -> Subsystem:
    """One subsystem sampled with its inputs ``(v, r)`` held over ``dt``."""
    from scipy.signal import cont2discrete

    n, p, q = s.n, s.p, s.q
    B = np.hstack([s.L, s.B])
    C = np.vstack([s.W, s.C])
    D = np.block([[s.Z, s.U], [s.E, s.D]])
    n_in, n_out = B.shape[1], C.shape[0]
    # cont2discrete wants at least one input and one output: pad with zeros
    Bp = B if n_in else np.zeros((n, 1))
    Cp = C if n_out else np.zeros((1, n))
    Dp = D if n_in and n_out else np.zeros((Cp.shape[0], Bp.shape[1]))
    if method == "tustin":
        resolvent = np.eye(n) - 0.5 * dt * s.A
        if np.linalg.cond(resolvent) > 1.0 / (1e3 * np.finfo(float).eps):
            raise BadInputError(f"subsystem {s.id!r}: I - A T/2 is singular for T = {dt:g} "
                                "(a pole at 2/T): the Tustin transform does not exist; use "
                                "another period or method='zoh'")
    Ad, Bd, Cd, Dd, _ = cont2discrete((s.A, Bp, Cp, Dp), dt,
                                      method="zoh" if method == "zoh" else "bilinear")
    Bd, Cd, Dd = Bd[:, :n_in], Cd[:n_out, :], Dd[:n_out, :n_in]
    return Subsystem(s.id, Ad, Bd[:, :p], Cd[:q, :], Cd[q:, :], B=Bd[:, p:],
                     Z=Dd[:q, :p], U=Dd[:q, p:], E=Dd[q:, :p], D=Dd[q:, p:], m=s.m,
                     dt=float(dt))


def discretize(network: Network, dt: float, method: DiscretizeMethod = "zoh", *,
               name: str | None = None) -> Network:
    """The sampled-data network: each subsystem discretised on its own (module notes).

    Parameters
    ----------
    network : Network
        A continuous-time network.
    dt : float
        Sampling period (s, finite and > 0).
    method : {"zoh", "tustin"}
        Zero-order hold (exact for held inputs; default) or the bilinear transform.
    name : str, optional
        Name of the sampled network (default: the network's, with the period).

    Returns
    -------
    Network
        Discrete time, ``dt`` the period; the same ids, couplings and dimensions.

    Raises
    ------
    InvalidOptionError
        ``dt`` not finite and > 0, an unknown method, or a network already discrete.
    BadInputError
        Tustin with a pole at ``2/dt``.

    Warns
    -----
    SamplingWarning
        Subsystems with a pole of ``|lambda| dt > 1`` (named, with the product).

    Examples
    --------
    A scalar subsystem ``x' = -x + v``: ``A^d = exp(-T)``, ``L^d = 1 - exp(-T)``.

    >>> from retro_lmi.generators import radial_feeder
    >>> d = discretize(radial_feeder(2), 0.1)
    >>> d.dt, d.is_discrete, d.ids
    (0.1, True, ('s1', 's2'))
    """
    from ..options import check_scalar, one_of

    T = check_scalar(dt, "dt", minimum=0.0, unit="sampling period, s")
    how = one_of("method", method, DISCRETIZE_METHODS)
    if network.is_discrete:
        raise InvalidOptionError(f"network {network.name!r} is already discrete "
                                 f"(dt = {network.dt:g}); discretize a continuous network")
    fast = fast_subsystems(network, T)
    if fast:
        listed = ", ".join(f"{k} (|lambda| T = {v:.3g})" for k, v in fast.items())
        warnings.warn(f"sampling period {T:g} s is long for the dynamics of {listed}: the "
                      "sampled model holds, but the period is above the subsystem's "
                      "time constant", SamplingWarning, stacklevel=2)
    subs = tuple(_sampled(s, T, how) for s in network.subsystems)
    label = name if name is not None else (
        f"{network.name} sampled at {T:g} s" if network.name else f"sampled at {T:g} s")
    return Network(subs, {k: np.array(v) for k, v in network.couplings.items()},
                   name=label, dt=T)


def is_period(dt: object) -> bool:
    """``dt`` is a sampling period: a finite real number > 0 (not a bool)."""
    return (isinstance(dt, int | float) and not isinstance(dt, bool)
            and math.isfinite(float(dt)) and float(dt) > 0)

