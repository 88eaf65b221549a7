"""Events of a simulation: disconnections, reconnections and reference changes."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import InvalidOptionError
from ...options import as_list

__all__ = ["Event", "disconnect", "reconnect", "set_reference"]


@dataclass(frozen=True)
class Event:
    """A change at time ``time``: ``disconnect`` / ``reconnect`` subsystems, or set a
    ``reference`` (``{id: values}``)."""

    time: float
    kind: str
    subsystems: tuple[str, ...] = ()
    reference: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("disconnect", "reconnect", "reference"):
            raise InvalidOptionError(f"event kind {self.kind!r}: use disconnect, reconnect or "
                                      "reference")
        if not (isinstance(self.time, int | float) and math.isfinite(self.time)):
            raise InvalidOptionError(
                f"{self.kind} event: time {self.time!r} must be a finite number")
        if self.time < 0:
            raise InvalidOptionError(f"{self.kind} event at t = {self.time:g}: negative time")


def disconnect(subsystems: str | Iterable[str], at: float) -> Event:
    """Disconnect subsystems (one id or several) at time ``at``.

    Examples
    --------
    >>> disconnect(["s3", "s4"], at=5.0).subsystems
    ('s3', 's4')
    >>> disconnect("s3", at=5.0).subsystems
    ('s3',)
    """
    return Event(float(at), "disconnect", tuple(as_list(subsystems, "subsystems")))


def reconnect(subsystems: str | Iterable[str], at: float) -> Event:
    """Reconnect (restore) subsystems (one id or several) at time ``at``."""
    return Event(float(at), "reconnect", tuple(as_list(subsystems, "subsystems")))


def set_reference(values: Mapping[str, ArrayLike], at: float) -> Event:
    """Change the references of some subsystems at time ``at`` (``{id: r_i}``)."""
    ref = {k: tuple(float(x) for x in np.atleast_1d(np.asarray(v, dtype=float)))
           for k, v in values.items()}
    return Event(float(at), "reference", reference=ref)

