"""The gains format ``retro-lmi/gains@1``: ``{id: H_i}`` to and from dicts and files,
checked against a network (see :mod:`retro_lmi.io` for the layout and the sign
convention)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import DimensionError, FormatError
from ..system import Network
from .files import _read_json, write_json_atomic
from .matrices import _check_format, _matrix, _tolist

__all__ = [
    "GAINS_FORMAT",
    "DesignLike",
    "as_gains",
    "check_gains",
    "design_to_gains_dict",
    "gains_from_dict",
    "gains_to_dict",
    "read_gains",
    "write_gains",
]


GAINS_FORMAT = "retro-lmi/gains@1"


def gains_from_dict(
    data: Mapping[str, Any],
    network: Network | None = None,
    *,
    source: str = "gains",
) -> dict[str, NDArray[np.float64]]:
    """Parse a ``retro-lmi/gains@1`` dict; with ``network``, check ids and shapes.

    Parameters
    ----------
    data : mapping
    network : Network, optional
        When given, every subsystem must have a gain of shape ``n_i x l_i`` and no
        unknown ids may appear.
    source : str
        Named in error messages.

    Returns
    -------
    dict
        ``{id: H_i}``.

    Examples
    --------
    >>> gains_from_dict({"format": "retro-lmi/gains@1", "gains": {"a": [[-1.0]]}})["a"].shape
    (1, 1)
    """
    _check_format(data, GAINS_FORMAT, source)
    if "gains" not in data:
        raise FormatError(f"{source}: missing required key 'gains'")
    raw = data["gains"]
    if not isinstance(raw, Mapping):
        raise FormatError(f"{source}: 'gains' must be an object {{id: matrix}}")
    out = {str(sid): _matrix(H, f"{source}: subsystem {sid!r}, key 'gains'")
           for sid, H in raw.items()}
    if network is not None:
        check_gains(network, out, source=source)
    return out


def check_gains(network: Network, gains: Mapping[str, Any], *, source: str = "gains") -> None:
    """Check that ``gains`` has one ``n_i x l_i`` matrix per subsystem and no others.

    Raises
    ------
    FormatError
        Unknown or missing ids.
    DimensionError
        A gain of the wrong shape.
    """
    unknown = [sid for sid in gains if sid not in network.index]
    if unknown:
        raise FormatError(f"{source}: gains for unknown subsystem(s) {', '.join(unknown)}; "
                          f"known ids: {', '.join(network.ids)}")
    missing = [sid for sid in network.ids if sid not in gains]
    if missing:
        raise FormatError(f"{source}: missing gains for subsystem(s) {', '.join(missing)}")
    for s in network.subsystems:
        H = np.asarray(gains[s.id], dtype=float)
        if H.shape != (s.n, s.l):
            raise DimensionError(f"{source}: subsystem {s.id!r}, key 'gains': expected shape "
                                 f"{(s.n, s.l)} (n_i x l_i), found {H.shape}")
        if not np.all(np.isfinite(H)):
            raise FormatError(f"{source}: subsystem {s.id!r}, key 'gains': non-finite entry")


def gains_to_dict(
    gains: Mapping[str, NDArray[np.float64]],
    *,
    design: str | None = None,
    meta: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Serialise gains to a ``retro-lmi/gains@1`` dict.

    Examples
    --------
    >>> gains_to_dict({"a": np.array([[-1.0]])}, design="retrofit")["design"]
    'retrofit'
    """
    out: dict[str, Any] = {"format": GAINS_FORMAT,
                           "gains": {k: _tolist(np.atleast_2d(v)) for k, v in gains.items()}}
    if design is not None:
        out["design"] = design
    if meta:
        out["meta"] = dict(meta)
    return out


class DesignLike(Protocol):
    """What :func:`design_to_gains_dict` reads of an observer design
    (:class:`retro_lmi.observers.designs.Design`)."""

    @property
    def name(self) -> str: ...

    @property
    def gains(self) -> Mapping[str, NDArray[np.float64]]: ...

    def summary(self) -> dict[str, Any]: ...


def design_to_gains_dict(design: DesignLike) -> dict[str, Any]:
    """Serialise an observer design to a ``retro-lmi/gains@1`` dict (its summary as
    ``meta``).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.observers.designs import zero_design
    >>> d = design_to_gains_dict(zero_design(radial_feeder(2)))
    >>> d["design"], d["gains"]["s1"], d["meta"]["design"]
    ('zero', [[0.0], [0.0]], 'zero')
    """
    return gains_to_dict(design.gains, design=design.name, meta=design.summary())


def as_gains(obj: Any, name: str = "gains") -> Mapping[str, ArrayLike]:
    """``obj`` as the mapping ``{id: H_i}`` of its gains.

    Parameters
    ----------
    obj : Design or mapping
        A :class:`~retro_lmi.observers.designs.Design` (its ``.gains``; duck-typed:
        any object whose ``.gains`` is a mapping) or the mapping itself.
    name : str
        The parameter's name in error messages.

    Returns
    -------
    mapping
        ``{id: H_i}`` (not copied, not checked against a network: see
        :func:`~retro_lmi.io.check_gains`).

    Raises
    ------
    TypeError
        ``obj`` is neither; the message names ``name``.

    Examples
    --------
    >>> as_gains({"s1": [[-1.0]]})
    {'s1': [[-1.0]]}
    >>> as_gains([[-1.0]], "design_or_gains")
    Traceback (most recent call last):
    ...
    TypeError: design_or_gains: give a Design or a mapping {id: H_i}; got list
    """
    gains = getattr(obj, "gains", obj)
    if isinstance(gains, Mapping):
        return gains
    raise TypeError(f"{name}: give a Design or a mapping {{id: H_i}}; got {type(obj).__name__}")


def read_gains(path: str | os.PathLike[str], network: Network | None = None
               ) -> dict[str, NDArray[np.float64]]:
    """Read a ``retro-lmi/gains@1`` file (checked against ``network`` when given)."""
    return gains_from_dict(_read_json(path), network, source=str(path))


def write_gains(path: str | os.PathLike[str], gains: Mapping[str, NDArray[np.float64]], *,
                design: str | None = None, meta: Mapping[str, Any] | None = None) -> Path:
    """Write gains as ``retro-lmi/gains@1`` JSON (atomically)."""
    return write_json_atomic(path, gains_to_dict(gains, design=design, meta=meta))

