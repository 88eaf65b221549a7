"""The start of a run: the initial plant state ``x0`` and estimation error ``e0``
(``e = x_hat - x``, so the observers start at ``x_hat0 = x0 + e0``), given as the
stacked vector or per subsystem, and the detector arming time.

What :func:`retro_lmi.timedomain.compare.compare_designs` and
:func:`retro_lmi.timedomain.isolation.isolate`
(and ``retro-lmi simulate`` / ``isolate`` with ``--x0``, ``--e0``, ``--arm-after``)
do with them:

Every run (with attacks, nominal, Monte Carlo) starts from the plant
state ``x0`` with the estimation error ``e0`` (``e = x_hat - x``: the observers start
at ``x_hat0 = x0 + e0``; the retrofit compensator at ``chi = 0``); default zeros. The
detectors are **armed** at ``arm_after`` (s, default 0): a threshold crossing before
it is neither a false alarm nor a detection: the samples before it raise no alarm, as
if the statistic were below the threshold. ``false_alarms`` counts the up-crossings in
``[arm_after, onset)`` (the onset: the first sample the attack can move; the earliest
attack start when another starts earlier), a statistic already above the threshold at
the first armed sample counting one, at that sample; a test is "already in alarm at
the attack start" only if it is armed then; the detection time is the first alarm at
or after ``max(onset, arm_after)``; and in closed loop (``auto_disconnect``) no subsystem is
cut before it. The calibration runs of ``far`` are noise-only from the zero state
(the stationary statistic): arming does not apply to them; the Monte Carlo runs with
the attack start from ``x0``/``e0`` and are armed at ``arm_after``.

The counting itself is :func:`retro_lmi.timedomain.detect.detections` (``arm_after``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import InvalidOptionError
from ...system import Network
from ..attacks import TIME_TOL

__all__ = ["InitialValue", "armed", "check_arm_after", "initial_vector", "observer_start",
           "start_settings"]

FloatArray = NDArray[np.float64]
#: A stacked state vector (``n`` values in network order) or ``{id: x_i}`` (the
#: subsystems left out start at zero).
InitialValue = Mapping[str, ArrayLike] | ArrayLike | None


def initial_vector(network: Network, value: InitialValue, name: str) -> FloatArray:
    """The stacked ``n``-vector of ``value`` (``x0``, ``e0`` or ``x_hat0``).

    Parameters
    ----------
    network : Network
    value : array_like, mapping or None
        The stacked vector, ``{id: vector of n_i values}`` (missing ids: zeros), or
        None (zeros).
    name : str
        The argument's name, for the messages.

    Returns
    -------
    ndarray (n,)

    Raises
    ------
    InvalidOptionError
        An unknown subsystem id, a vector of the wrong length or with NaN or inf (the
        message names the subsystem).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> initial_vector(radial_feeder(2), {"s2": [1.0, -1.0]}, "e0")
    array([ 0.,  0.,  1., -1.])
    """
    n = network.dims["n"]
    if value is None:
        return np.zeros(n)
    if isinstance(value, Mapping):
        out = np.zeros(n)
        off = network.offsets["n"]
        for sid, val in value.items():
            if sid not in network.index:
                raise InvalidOptionError(f"{name}: unknown subsystem id {sid!r}; known ids: "
                                         f"{', '.join(network.ids)}")
            k = network.index[sid]
            size = int(off[k + 1] - off[k])
            try:
                v = np.atleast_1d(np.asarray(val, dtype=float))
            except (TypeError, ValueError):
                raise InvalidOptionError(f"{name} of {sid!r}: expected {size} number(s), "
                                         f"got {val!r}") from None
            if v.shape != (size,):
                raise InvalidOptionError(f"{name} of {sid!r}: expected {size} value(s) "
                                         f"(its state), got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise InvalidOptionError(f"{name} of {sid!r}: values must be finite (found "
                                         "NaN or inf)")
            out[off[k]:off[k + 1]] = v
        return out
    try:
        a = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidOptionError(f"{name}: expected {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise InvalidOptionError(f"{name}: expected {n} values, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidOptionError(f"{name}: values must be finite (found NaN or inf)")
    return a


def observer_start(network: Network, x0: InitialValue, e0: InitialValue,
                   x_hat0: InitialValue = None) -> tuple[FloatArray, FloatArray]:
    """``(x(0), x_hat(0))`` from the initial state and error.

    ``x_hat0 = x0 + e0`` when ``e0`` is given; ``x_hat0`` itself when it is given;
    zeros when neither is (the observers start at zero, so ``e(0) = -x0``). Giving both
    ``e0`` and ``x_hat0`` is refused.
    """
    if e0 is not None and x_hat0 is not None:
        raise InvalidOptionError("give e0 (x_hat0 = x0 + e0) or x_hat0, not both")
    x = initial_vector(network, x0, "x0")
    if e0 is not None:
        return x, x + initial_vector(network, e0, "e0")
    return x, initial_vector(network, x_hat0, "x_hat0")


def check_arm_after(arm_after: Any, name: str = "arm_after") -> float:
    """``arm_after`` as a float: a finite number >= 0 (seconds), else
    :class:`InvalidOptionError`."""
    if isinstance(arm_after, bool) or not (isinstance(arm_after, int | float | np.floating)
                                           and math.isfinite(arm_after) and arm_after >= 0):
        raise InvalidOptionError(f"{name} == {arm_after!r}, must be a finite number >= 0 "
                                 "(seconds)")
    return float(arm_after)


def armed(step: Callable[[float, FloatArray], Iterable[str]], arm_after: float
          ) -> Callable[[float, FloatArray], Iterable[str]]:
    """The closed-loop alarm callable ``step`` (``on_step`` of
    :meth:`~retro_lmi.timedomain.simulate.Simulator.run`) silenced before ``arm_after`` (s): it is
    still called at every step, but the ids it returns before then are dropped (no
    subsystem is cut before the detectors are armed)."""
    if arm_after <= 0:
        return step

    def armed_step(t: float, eps: FloatArray) -> Iterable[str]:
        fired = list(step(t, eps))
        return fired if t >= arm_after - TIME_TOL else []

    return armed_step


def start_settings(network: Network, x0: InitialValue, e0: InitialValue,
                   arm_after: float) -> dict[str, Any]:
    """A run's start as JSON-safe settings: ``x0`` and ``e0`` as ``{id: [..]}`` (zeros
    included, so the record is complete) and ``arm_after``.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> start_settings(radial_feeder(2), {"s1": [1.0, 0.0]}, None, 0.5)["x0"]
    {'s1': [1.0, 0.0], 's2': [0.0, 0.0]}
    """
    off = network.offsets["n"]

    def per_id(value: InitialValue, name: str) -> dict[str, list[float]]:
        vec = initial_vector(network, value, name)
        return {sid: vec[off[k]:off[k + 1]].tolist() for k, sid in enumerate(network.ids)}

    return {"x0": per_id(x0, "x0"), "e0": per_id(e0, "e0"), "arm_after": float(arm_after)}
