"""The ``zero`` design: no error feedback (``H_i = 0``)."""

from __future__ import annotations

import numpy as np

from ...system import Network
from .base import Design

__all__ = ["zero_design"]


def zero_design(network: Network) -> Design:
    """``H_i = 0`` for every subsystem (no error feedback).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> d = zero_design(radial_feeder(3))
    >>> d.gains["s1"].tolist()
    [[0.0], [0.0]]
    """
    return Design("zero", {s.id: np.zeros((s.n, s.l)) for s in network.subsystems},
                  notes=["no error feedback: the error dynamics are the plant's A_cl(I)",
                         "the zero design promises nothing beyond the plant: its error is "
                         "stable on a sub-network exactly where the plant is (Assumption 1, "
                         "not checked here: run retro-lmi check)"],
                  verification={"status": "none", "promise": "none"})
