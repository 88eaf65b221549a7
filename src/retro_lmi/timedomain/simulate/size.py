"""The memory a run needs, and the limits of a run's step and row blocks."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, get_args

from ...system import Network
from ..attacks import Attack
from .events import Event
from .noise import is_noisy

if TYPE_CHECKING:  # pragma: no cover - the annotation only
    from ...observers.realize import Kind

__all__ = ["DESIGN_NAMES", "MIN_DT", "OBSERVER_KIND", "ROW_BLOCK", "DesignName", "TrajectorySize",
           "trajectory_size"]

#: The smallest step (s): event and attack times are matched to ``TIME_TOL`` (1e-9 s),
#: so a step must be much longer than that.
MIN_DT = 1e-7   # 100 TIME_TOL
#: Rows per block when per-step arrays are formed from the stored states (bounds the
#: temporaries of a long run to a few MB).
ROW_BLOCK = 8192
#: The observer a run simulates: ``zero`` (eq. 2 with ``H_i = 0``), ``conventional``,
#: ``naive`` and ``eq2`` (eq. 2 with the gains), ``retrofit`` (eq. 6).
DesignName = Literal["retrofit", "zero", "conventional", "naive", "eq2"]
#: The values of :data:`DesignName`.
DESIGN_NAMES: tuple[DesignName, ...] = get_args(DesignName)
#: The realisation (:func:`retro_lmi.observers.realize.observer` ``kind``) of each.
OBSERVER_KIND: dict[DesignName, Kind] = {"retrofit": "retrofit", "zero": "eq2",
                                         "conventional": "eq2", "naive": "eq2", "eq2": "eq2"}



@dataclass(frozen=True)
class TrajectorySize:
    """Memory a run needs: ``steps`` time samples of ``width`` 8-byte values each.

    ``width`` counts what is held per time sample: the time, the joint plant +
    observer state, the input columns used, the measured / estimated / residual and
    interconnection signals, and the per-sample work arrays (the noise draws, the
    topology index, step lengths, attack waveforms). Arrays of a fixed size (the
    discretised matrices) are not counted.
    """

    steps: int
    width: int
    #: Bytes that do not grow with the run: the row blocks the per-sample arrays are
    #: formed in, and the matrix exponential of one discretisation.
    fixed: int = 0

    @property
    def nbytes(self) -> int:
        """``steps * width * 8 + fixed``."""
        return self.steps * self.width * 8 + self.fixed

    @staticmethod
    def gib(nbytes: float) -> str:
        """``nbytes`` in GiB for a message, e.g. ``"74.5 GiB"``, ``"2,682 GiB"``."""
        g = nbytes / 1024**3
        return f"{g:,.0f} GiB" if g >= 100 else f"{g:.3g} GiB"


def trajectory_size(network: Network, t_end: float, dt: float, *, design: str = "retrofit",
                    attacks: Sequence[Attack] = (), noise: Mapping[str, Any] | None = None,
                    events: Sequence[Event] = ()) -> TrajectorySize:
    """Upper bound on the memory of one :meth:`Simulator.run` (before it allocates).

    Parameters
    ----------
    network : Network
    t_end, dt : float
        Horizon and step (s).
    design : str
        The observer (``retrofit`` has twice the observer states).
    attacks, noise, events
        As for :meth:`Simulator.run` (each attack and each noisy signal adds an input
        column, a ramp one more and a sine two; breakpoints add time samples).

    Returns
    -------
    TrajectorySize

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> size = trajectory_size(radial_feeder(6), 10.0, 1e-9)
    >>> size.steps, TrajectorySize.gib(size.nbytes)
    (10000000002, '6,035 GiB')
    """
    d = network.dims
    n, l_, q, m = d["n"], d["l"], d["q"], d["m"]
    no = n * (2 if design == "retrofit" else 1)   # the eq. 6 compensator states
    steps = int(math.floor(t_end / dt + 1e-9)) + 2
    steps += len(events) + sum(len(a.breakpoints()) for a in attacks)
    noise = noise or {}
    noisy = sum(size for key, size in (("y", l_), ("x", n)) if is_noisy({key: noise.get(key)}))
    # time; joint state; input columns; the noise draw and its scaled copy; y, y_hat,
    # residual, w, w_hat; work arrays of one value per sample (topology index, step
    # lengths and their rounding, an attack waveform and its masks, row indices)
    # (a ramp adds its slope column, a sine its two rotation columns: see exact.py)
    nu = m + len(attacks) + noisy + sum({"ramp": 1, "sin": 2}.get(a.kind, 0) for a in attacks)
    width = 1 + (n + no) + nu + 2 * noisy + 3 * l_ + 2 * q + 8
    block = min(ROW_BLOCK, steps) * (2 * (n + no) + nu + 2 * max(l_, q))
    fixed = 8 * (block + 8 * (n + no + nu) ** 2)
    return TrajectorySize(steps, width, fixed)

