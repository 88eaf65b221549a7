"""Attack signals on the channels of eq. 1 and on the reference.

An :class:`Attack` adds a signal to one component of one channel of one subsystem:

* ``x``: ``a_{i,x}``, added to ``x_i'``;
* ``w``: ``a_{i,w}``, added to ``w_i``;
* ``y``: ``a_{i,y}``, added to the measurement ``y_i``;
* ``r``: added to the reference ``r_i`` *of the plant* (the paper's fabricated
  reference); the observers keep the true reference (the paper's implicit assumption
  that ``r_i`` reaching the detector is not fabricated).

Waveforms, all zero before ``start``: ``step`` (``amplitude``), ``ramp``
(``amplitude`` per second), ``sin`` (``amplitude sin(freq (t - start))``), ``pulse``
(``amplitude`` during ``duration`` seconds) and ``array`` (user samples: ``values[k]``
on ``[start + times[k], start + times[k+1])``; the last sample time ends the signal
unless ``hold_last``, which keeps the last value).

The command-line form is ``ID:CHANNEL[INDEX]:KIND:PARAMS@START``, for example
``s4:r[0]:step:1.0@1.0``, ``s2:y[0]:ramp:0.5@2``, ``s1:x[1]:sin:1.0,6.28@1`` (amplitude,
frequency in rad/s) or ``s3:w[0]:pulse:2.0,0.5@1`` (amplitude, duration).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidOptionError
from ..numerics import MAX_INPUT_MAGNITUDE, input_magnitude_problem
from ..options import as_list
from ..system import Network

__all__ = ["ATTACK_START_S", "CHANNELS", "KINDS", "Attack", "attack_column", "attack_columns",
           "channel_size", "parse_attack", "validate_attacks"]

#: Start of the default attacks (s).
ATTACK_START_S = 1.0
CHANNELS = ("x", "w", "y", "r")
#: Times closer than this to a breakpoint (start, pulse end, array sample) count as at it.
TIME_TOL = 1e-9
KINDS = ("step", "ramp", "sin", "pulse", "array")
_SIZE = {"x": "n", "w": "q", "y": "l", "r": "m"}


def channel_size(channel: str) -> str:
    """The dimension of a channel, as the :class:`~retro_lmi.system.Subsystem` attribute
    (and :attr:`~retro_lmi.system.Network.offsets` key) that holds it.

    Parameters
    ----------
    channel : {"x", "w", "y", "r"}

    Returns
    -------
    str
        ``n`` (states), ``q`` (interconnection outputs), ``l`` (measurements) or ``m``
        (references).

    Examples
    --------
    >>> [channel_size(c) for c in CHANNELS]
    ['n', 'q', 'l', 'm']
    """
    return _SIZE[channel]


@dataclass(frozen=True)
class Attack:
    """An additive attack signal on one component of one channel.

    Parameters
    ----------
    subsystem : str
        Id of the attacked subsystem.
    channel : {"x", "w", "y", "r"}
    index : int
        Component of the channel (0-based).
    kind : {"step", "ramp", "sin", "pulse", "array"}
    amplitude : float
        Step height, ramp slope (per second), sine or pulse amplitude.
    start : float
        Start time (s), >= 0.
    freq : float
        ``sin`` only: angular frequency (rad/s).
    duration : float
        ``pulse`` only: length (s), > 0.
    times, values : array_like
        ``array`` only: sample times (relative to ``start``, increasing, first 0) and
        values.
    hold_last : bool
        ``array`` only: keep the last value after the last sample.

    Raises
    ------
    InvalidOptionError
        One line naming the attack (its :attr:`label`) and the field: an unknown
        channel or kind, a negative index or start, a number (``amplitude``, ``start``,
        ``freq``, ``duration``, array ``times`` and ``values``) that is not finite or
        larger in magnitude than :data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE`
        (:func:`~retro_lmi.numerics.input_magnitude_problem`), a pulse duration
        ``<= 0``, array samples that are not 1-D, equally long and increasing from 0.

    Examples
    --------
    >>> a = Attack("s4", "r", 0, "step", 1.0, start=1.0)
    >>> a.value(np.array([0.5, 1.0, 2.0])).tolist()
    [0.0, 1.0, 1.0]
    """

    subsystem: str
    channel: str
    index: int
    kind: str
    amplitude: float = 1.0
    start: float = 0.0
    freq: float = 1.0
    duration: float = 1.0
    times: tuple[float, ...] = field(default_factory=tuple)
    values: tuple[float, ...] = field(default_factory=tuple)
    hold_last: bool = False

    def __post_init__(self) -> None:
        if self.channel not in CHANNELS:
            raise InvalidOptionError(f"attack on {self.subsystem!r}: channel {self.channel!r}, "
                                      f"must be one of {', '.join(CHANNELS)}")
        if self.kind not in KINDS:
            raise InvalidOptionError(f"attack on {self.subsystem!r}: kind {self.kind!r}, must be "
                                      f"one of {', '.join(KINDS)}")
        if not isinstance(self.index, int | np.integer) or self.index < 0:
            raise InvalidOptionError(f"attack on {self.subsystem!r}: index {self.index!r} must be "
                                      "an integer >= 0")
        for name in ("amplitude", "start", "freq", "duration"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise InvalidOptionError(f"attack {self._name()}: {name} = {v!r} is not a "
                                          "number")
            problem = input_magnitude_problem(float(v))
            if problem is not None:
                raise InvalidOptionError(f"attack {self._name()}: {self._role(name)} = "
                                          f"{float(v):g} {problem}")
        if self.start < 0:
            raise InvalidOptionError(f"attack on {self.subsystem!r}: start time {self.start} < 0")
        if self.kind == "pulse" and not self.duration > 0:
            raise InvalidOptionError(f"attack on {self.subsystem!r}: pulse duration must be > 0")
        if self.kind == "array":
            t = np.asarray(self.times, dtype=float)
            v = np.asarray(self.values, dtype=float)
            if t.ndim != 1 or t.size == 0 or t.shape != v.shape:
                raise InvalidOptionError(
                    f"attack on {self.subsystem!r}: array attacks need equally "
                    f"long 1-D times and values, got {t.shape} and {v.shape}")
            for name, arr in (("times", t), ("values", v)):
                bad = np.flatnonzero(~(np.abs(arr) <= MAX_INPUT_MAGNITUDE))
                if bad.size:
                    k = int(bad[0])
                    raise InvalidOptionError(
                        f"attack {self._name()}: {name}[{k}] = {arr[k]:g} "
                        f"{input_magnitude_problem(float(arr[k]))}")
            if t[0] != 0 or np.any(np.diff(t) <= 0):
                raise InvalidOptionError(
                    f"attack on {self.subsystem!r}: array times must start at "
                    "0 (relative to start) and increase strictly")
            object.__setattr__(self, "times", tuple(float(x) for x in t))
            object.__setattr__(self, "values", tuple(float(x) for x in v))

    def _name(self) -> str:
        """The label, or ``on 'ID'`` while the fields cannot form one."""
        try:
            return self.label
        except (TypeError, ValueError, KeyError):
            return f"on {self.subsystem!r}"

    def _role(self, name: str) -> str:
        """The parameter as messages name it (the ramp's amplitude is its slope)."""
        return {("ramp", "amplitude"): "amplitude (the ramp's slope per second)",
                ("sin", "freq"): "freq (rad/s)"}.get((self.kind, name), name)

    @property
    def label(self) -> str:
        """Command-line form, e.g. ``s4:r[0]:step:1@1``."""
        params = {"step": f"{self.amplitude:g}", "ramp": f"{self.amplitude:g}",
                  "sin": f"{self.amplitude:g},{self.freq:g}",
                  "pulse": f"{self.amplitude:g},{self.duration:g}",
                  "array": f"{len(self.values)} samples"}[self.kind]
        return f"{self.subsystem}:{self.channel}[{self.index}]:{self.kind}:{params}@{self.start:g}"

    def value(self, t: ArrayLike) -> NDArray[np.float64]:
        """The signal at times ``t`` (array).

        Examples
        --------
        >>> Attack("s1", "y", 0, "ramp", 2.0, start=1.0).value([0.0, 2.0]).tolist()
        [0.0, 2.0]
        """
        tt = np.asarray(t, dtype=float)
        s = tt - self.start
        # times within TIME_TOL of a breakpoint count as at it (decimal times such as
        # 0.7 + 0.45 are not exact in floating point)
        on = s >= -TIME_TOL
        if self.kind == "step":
            out = np.where(on, self.amplitude, 0.0)
        elif self.kind == "ramp":
            out = np.where(on, self.amplitude * np.maximum(s, 0.0), 0.0)
        elif self.kind == "sin":
            out = np.where(on, self.amplitude * np.sin(self.freq * np.maximum(s, 0.0)), 0.0)
        elif self.kind == "pulse":
            out = np.where(on & (s < self.duration - TIME_TOL), self.amplitude, 0.0)
        else:
            times = np.asarray(self.times)
            vals = np.asarray(self.values)
            k = np.searchsorted(times, s + TIME_TOL, side="right") - 1
            out = np.where(on, vals[np.clip(k, 0, len(vals) - 1)], 0.0)
            if not self.hold_last:
                out = np.where(s >= times[-1] - TIME_TOL, 0.0, out)
        return np.asarray(out, dtype=float)

    def breakpoints(self) -> list[float]:
        """Times where the signal jumps (for the simulator's time grid)."""
        if self.kind == "pulse":
            return [self.start, self.start + self.duration]
        if self.kind == "array":
            return [self.start + x for x in self.times]
        return [self.start]


_PATTERN = re.compile(
    r"^(?P<id>[^:]+):(?P<ch>[a-z])\[(?P<idx>\d+)\]:(?P<kind>[a-z]+):(?P<params>[^@]*)@"
    r"(?P<start>[^@]+)$")


def parse_attack(text: str) -> Attack:
    """Parse ``ID:CHANNEL[INDEX]:KIND:PARAMS@START``.

    Examples
    --------
    >>> parse_attack("s4:r[0]:step:1.0@1.0")
    Attack(subsystem='s4', channel='r', index=0, kind='step', amplitude=1.0, start=1.0, \
freq=1.0, duration=1.0, times=(), values=(), hold_last=False)
    >>> parse_attack("s1:x[1]:sin:2,3.14@0.5").freq
    3.14
    """
    m = _PATTERN.match(text.strip())
    if m is None:
        raise InvalidOptionError(f"attack {text!r}: expected ID:CHANNEL[INDEX]:KIND:PARAMS@START, "
                                  "e.g. s4:r[0]:step:1.0@1.0")
    kind = m["kind"]
    try:
        params = [float(x) for x in m["params"].split(",") if x.strip()]
        start = float(m["start"])
    except ValueError:
        raise InvalidOptionError(f"attack {text!r}: parameters and start time must be numbers"
                                  ) from None
    need = {"step": 1, "ramp": 1, "sin": 2, "pulse": 2}
    if kind == "array":
        raise InvalidOptionError(f"attack {text!r}: array attacks are given in Python or JSON, "
                                  "not on the command line")
    if kind not in need:
        raise InvalidOptionError(
            f"attack {text!r}: kind {kind!r}, must be one of step, ramp, sin, "
            "pulse")
    if len(params) != need[kind]:
        raise InvalidOptionError(f"attack {text!r}: {kind} takes {need[kind]} parameter(s), got "
                                  f"{len(params)}")
    freq = params[1] if kind == "sin" else 1.0
    duration = params[1] if kind == "pulse" else 1.0
    return Attack(m["id"], m["ch"], int(m["idx"]), kind, amplitude=params[0], start=start,
                  freq=freq, duration=duration)


def validate_attacks(network: Network, attacks: Attack | Iterable[Attack],
                     t_end: float | None = None) -> list[Attack]:
    """Check attacks against a network (and a horizon); return them as a list.

    Parameters
    ----------
    network : Network
    attacks : Attack or iterable of Attack
        One attack is a list of one.
    t_end : float, optional
        The horizon: every attack must start in ``[0, t_end)``.

    Returns
    -------
    list of Attack

    Raises
    ------
    InvalidOptionError
        Unknown subsystem id, a component index outside the channel, a start time
        outside ``[0, t_end)``, a ramp whose value by ``t_end`` is larger than
        :data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE`.
    TypeError
        An item that is not an :class:`Attack` (a command-line string included: read
        it with :func:`parse_attack`).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> validate_attacks(radial_feeder(2), [parse_attack("s3:r[0]:step:1@0")])
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.InvalidOptionError: attack s3:r[0]:step:1@0: unknown subsystem id ...
    """
    out = as_list(attacks, "attacks", single=(str, Attack))
    for a in out:
        if not isinstance(a, Attack):
            hint = " (parse_attack reads the command-line form)" if isinstance(a, str) else ""
            raise TypeError(f"attacks must be Attack objects, got {type(a).__name__}{hint}")
        if a.subsystem not in network.index:
            raise InvalidOptionError(
                f"attack {a.label}: unknown subsystem id {a.subsystem!r}; known "
                f"ids: {', '.join(network.ids)}")
        size = getattr(network[a.subsystem], channel_size(a.channel))
        if a.index >= size:
            raise InvalidOptionError(
                f"attack {a.label}: channel {a.channel} of {a.subsystem!r} has "
                f"{size} component(s), index {a.index} is out of range")
        if t_end is not None and not a.start < t_end:
            raise InvalidOptionError(f"attack {a.label}: start time {a.start:g} is outside the "
                                      f"horizon [0, {t_end:g})")
        if t_end is not None and a.kind == "ramp" and np.isfinite(t_end):
            peak = abs(a.amplitude) * (float(t_end) - a.start)
            problem = input_magnitude_problem(peak)
            if problem is not None:
                raise InvalidOptionError(
                    f"attack {a.label}: amplitude (the ramp's slope per second) = "
                    f"{a.amplitude:g} reaches {peak:g} by t_end = {t_end:g}, which {problem}")
    return out


def attack_column(network: Network, attack: Attack) -> int:
    """Index of the attacked component in the network's stacked signal of its channel.

    Parameters
    ----------
    network : Network
    attack : Attack

    Returns
    -------
    int
        ``offsets[size][k] + index`` for the attacked subsystem ``k`` (see
        :func:`channel_size`).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> attack_column(radial_feeder(3), parse_attack("s3:x[1]:step:1@0"))
    5
    """
    off = network.offsets[channel_size(attack.channel)]
    return int(off[network.index[attack.subsystem]] + attack.index)


def attack_columns(network: Network, attacks: Sequence[Attack]) -> dict[str, list[int]]:
    """Stacked-signal index of each attack, grouped by channel (for the simulator)."""
    cols: dict[str, list[int]] = {c: [] for c in CHANNELS}
    for a in attacks:
        cols[a.channel].append(attack_column(network, a))
    return cols
