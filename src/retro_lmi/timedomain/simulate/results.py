"""What a simulation gives: the trajectories, their per-subsystem columns, and export
to NPZ, CSV and pandas."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...exceptions import InvalidOptionError
from ...io import write_atomic
from ...system import Network
from ..attacks import Attack

__all__ = ["SIGNAL_GROUPS", "SimulationResult", "column_names", "subsystem_slices"]

FloatArray = NDArray[np.float64]
#: The size (``n``, ``l``, ``q``) and the column-name prefix of each stacked signal
#: group: ``x`` (also ``x_hat``, ``chi``), ``y`` (also ``y_hat``, ``residual``), ``w``
#: (also ``w_hat``).
SIGNAL_GROUPS = {"x": "n", "y": "l", "w": "q"}
_GROUP_OF = {"x": "x", "x_hat": "x", "chi": "x", "y": "y", "y_hat": "y", "residual": "y",
             "w": "w", "w_hat": "w"}


def subsystem_slices(network: Network) -> dict[str, dict[str, slice]]:
    """Columns of each subsystem in the stacked signals: ``{group: {id: slice}}`` for
    the groups ``x``, ``y`` and ``w`` (see :data:`SIGNAL_GROUPS`).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> subsystem_slices(radial_feeder(2))["x"]
    {'s1': slice(0, 2, None), 's2': slice(2, 4, None)}
    """
    out: dict[str, dict[str, slice]] = {}
    for group, size in SIGNAL_GROUPS.items():
        off = network.offsets[size]
        out[group] = {sid: slice(int(off[k]), int(off[k + 1]))
                      for k, sid in enumerate(network.ids)}
    return out


def column_names(network: Network) -> dict[str, list[str]]:
    """Column names ``{group: [f"{group}[{id}][{j}]", ...]}`` of the stacked signals."""
    out: dict[str, list[str]] = {}
    for group, size in SIGNAL_GROUPS.items():
        out[group] = [f"{group}[{s.id}][{j}]" for s in network.subsystems
                      for j in range(getattr(s, size))]
    return out


def _slices_from_names(names: Mapping[str, list[str]], ids: tuple[str, ...]
                       ) -> dict[str, dict[str, slice]]:
    """The slices of :func:`subsystem_slices` recovered from the column names (for a
    result built by hand): each id's names are matched whole, never parsed, so ids
    holding brackets (``bus[3]``) are found."""
    out: dict[str, dict[str, slice]] = {}
    for group, cols in names.items():
        pos, per = 0, {}
        for sid in ids:
            start = pos
            while pos < len(cols) and cols[pos] == f"{group}[{sid}][{pos - start}]":
                pos += 1
            per[sid] = slice(start, pos)
        out[group] = per
    return out


@dataclass
class SimulationResult:
    """Trajectories of one simulation (rows are times).

    Attributes
    ----------
    t : ndarray (K,)
    x, x_hat : ndarray (K, n)
        Plant and observer states (stacked in network order).
    chi : ndarray (K, n) or None
        Retrofit compensator states (``design="retrofit"``).
    y, y_hat, residual : ndarray (K, l)
        Measurements (attacked and noisy, as the observer sees them), estimates and
        ``residual = y - y_hat``.
    w, w_hat : ndarray (K, q)
    topology : list of (float, tuple of str)
        From each change on: the connected subsystems.
    alarms : dict
        ``{id: first alarm time}`` in closed-loop mode.
    ids, design, signal_names
        Bookkeeping (names of the columns of ``y``, ``x``, ...).
    slices : dict
        ``{group: {id: slice}}``: the columns of each subsystem in the groups ``x``,
        ``y`` and ``w`` (see :func:`subsystem_slices`; recovered from
        ``signal_names`` when not given).
    """

    t: FloatArray
    x: FloatArray
    x_hat: FloatArray
    chi: FloatArray | None
    y: FloatArray
    y_hat: FloatArray
    residual: FloatArray
    w: FloatArray
    w_hat: FloatArray
    topology: list[tuple[float, tuple[str, ...]]]
    alarms: dict[str, float]
    ids: tuple[str, ...]
    design: str
    signal_names: dict[str, list[str]]
    attacks: list[Attack] = field(default_factory=list)

    slices: dict[str, dict[str, slice]] = field(default_factory=dict)
    #: The sampling period of a discrete-time network's run (its samples are the
    #: instants ``k dt``; alarms are at samples); None in continuous time.
    sample_period: float | None = None

    def __post_init__(self) -> None:
        if not self.slices:
            self.slices = _slices_from_names(self.signal_names, tuple(self.ids))

    def columns(self, signal: str, subsystem: str) -> slice:
        """Columns of one subsystem in a stacked signal (``"residual"``, ``"y"``,
        ``"x_hat"``, ...).

        Raises
        ------
        InvalidOptionError
            Unknown signal or subsystem id.
        """
        group = _GROUP_OF.get(signal)
        if group is None:
            raise InvalidOptionError(f"signal {signal!r}: use {', '.join(_GROUP_OF)}")
        per = self.slices[group]
        if subsystem not in per:
            raise InvalidOptionError(f"unknown subsystem id {subsystem!r}; known ids: "
                                     f"{', '.join(self.ids)}")
        return per[subsystem]

    def residual_of(self, subsystem: str) -> FloatArray:
        """Columns of ``residual`` that belong to one subsystem (``(K, l_i)``)."""
        return self.residual[:, self.columns("residual", subsystem)]

    def output_of(self, subsystem: str) -> FloatArray:
        """Columns of ``y`` that belong to one subsystem."""
        return self.y[:, self.columns("y", subsystem)]

    def arrays(self) -> dict[str, FloatArray]:
        """All trajectories as a dict of arrays (what NPZ export writes)."""
        out = {"t": self.t, "x": self.x, "x_hat": self.x_hat, "y": self.y,
               "y_hat": self.y_hat, "residual": self.residual, "w": self.w,
               "w_hat": self.w_hat}
        if self.chi is not None:
            out["chi"] = self.chi
        return out

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write all trajectories and the topology to an ``.npz`` file (atomically).

        The folder must exist (it is not created: a missing folder is most often a
        mistyped path); an existing file is replaced only once the new one is complete.

        Raises
        ------
        OSError
            The folder is missing or the file cannot be written; the message names
            ``path``, never the temporary file.
        """
        data: dict[str, Any] = dict(self.arrays())
        data["ids"] = np.array(self.ids)
        data["topology_times"] = np.array([t for t, _ in self.topology])
        data["topology_connected"] = np.array([",".join(c) for _, c in self.topology])
        data["alarm_ids"] = np.array(list(self.alarms))
        data["alarm_times"] = np.array(list(self.alarms.values()), dtype=float)
        for k, v in self.signal_names.items():
            data[f"names_{k}"] = np.array(v)
        # the temporary name ends in .npz, else numpy appends it
        return _write_atomic(path, ".npz", lambda tmp: np.savez_compressed(tmp, **data))

    def _columns(self) -> tuple[list[str], FloatArray]:
        names = ["t"]
        cols = [self.t[:, None]]
        for key, arr in (("y", self.y), ("y_hat", self.y_hat), ("residual", self.residual),
                         ("x", self.x), ("x_hat", self.x_hat)):
            base = self.signal_names["y" if key in ("y", "y_hat", "residual") else "x"]
            names += [nm.replace("y[", f"{key}[", 1).replace("x[", f"{key}[", 1)
                      for nm in base]
            cols.append(arr)
        return names, np.hstack(cols)

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write time, y, y_hat, residual, x, x_hat as CSV columns (atomically; the
        folder must exist, as for :meth:`to_npz`)."""
        names, data = self._columns()
        return _write_atomic(path, ".csv", lambda tmp: np.savetxt(
            tmp, data, delimiter=",", header=",".join(names), comments=""))

    def to_dataframe(self) -> Any:
        """The CSV columns as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_dataframe needs pandas (pip install pandas)") from None
        names, data = self._columns()
        return pd.DataFrame(data, columns=names)


def _write_atomic(path: str | os.PathLike[str], suffix: str,
                  write: Callable[[str], Any]) -> Path:
    """:func:`retro_lmi.io.write_atomic` (errors name ``path``; nothing half-written)."""
    return write_atomic(path, write, suffix=suffix)
