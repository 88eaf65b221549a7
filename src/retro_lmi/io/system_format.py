"""The system format ``retro-lmi/system@1``: :class:`~retro_lmi.system.Network` to and
from dicts and files (see :mod:`retro_lmi.io` for the layout)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, TypeAlias

import numpy as np

from ..exceptions import FormatError
from ..system import MATRIX_NAMES, Network, SubNetwork, Subsystem
from .files import _read_json, write_json_atomic
from .matrices import _check_format, _in_source, _matrix, _tolist, _where

__all__ = ["SYSTEM_FORMAT", "TOP_LEVEL_KEYS", "HasNetwork", "NetworkLike", "as_network",
           "read_system", "system_from_dict", "system_to_dict", "write_system"]


SYSTEM_FORMAT = "retro-lmi/system@1"
#: The top-level keys of a system file (any other is refused): ``dt`` is the sampling
#: period of a discrete-time network (absent or null: continuous time).
TOP_LEVEL_KEYS = ("format", "name", "meta", "dt", "subsystems", "couplings")

_REQUIRED = ("A", "L", "W", "C")
_OPTIONAL = ("B", "Z", "U", "E", "D")


def system_from_dict(data: Mapping[str, Any], *, source: str = "system") -> Network:
    """Build a :class:`~retro_lmi.system.Network` from a ``retro-lmi/system@1`` dict.

    Parameters
    ----------
    data : mapping
        The parsed JSON object.
    source : str
        Named in error messages (e.g. the file name).

    Returns
    -------
    Network

    Raises
    ------
    FormatError
        Unknown format, an unknown top-level key, a ``dt`` that is not null or a
        number > 0, missing keys, non-numeric, non-finite or too large entries
        (:data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE`), unknown ids in couplings,
        duplicate ids.
    DimensionError
        Inconsistent shapes (the message names the subsystem, the key, the shapes).

    Examples
    --------
    >>> net = system_from_dict({"format": "retro-lmi/system@1", "subsystems": [
    ...     {"id": "a", "A": [[-1]], "L": [[0]], "W": [[1]], "C": [[1]]}], "couplings": []})
    >>> net.ids
    ('a',)
    """
    _check_format(data, SYSTEM_FORMAT, source)
    unknown_top = set(data) - set(TOP_LEVEL_KEYS)
    if unknown_top:
        raise FormatError(f"{source}: unknown top-level key(s) "
                          f"{', '.join(sorted(map(str, unknown_top)))}; a "
                          f"{SYSTEM_FORMAT} file has {', '.join(TOP_LEVEL_KEYS)}")
    dt = data.get("dt")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, int | float)
                           or not (np.isfinite(dt) and dt > 0)):
        raise FormatError(f"{source}: 'dt' must be null (continuous time) or the sampling "
                          f"period in seconds, a number > 0; found {dt!r}")
    if "subsystems" not in data:
        raise FormatError(f"{source}: missing required key 'subsystems'")
    raw_subs = data["subsystems"]
    if not isinstance(raw_subs, list) or not raw_subs:
        raise FormatError(f"{source}: 'subsystems' must be a non-empty list")
    subs: list[Subsystem] = []
    seen: set[str] = set()
    for k, item in enumerate(raw_subs):
        if not isinstance(item, Mapping):
            raise FormatError(f"{source}: subsystems[{k}] is not an object")
        if "id" not in item:
            raise FormatError(f"{source}: subsystems[{k}] is missing required key 'id'")
        sid = item["id"]
        if not isinstance(sid, str) or not sid:
            raise FormatError(f"{source}: subsystems[{k}]: 'id' must be a non-empty string")
        if sid in seen:
            raise FormatError(f"{source}: duplicate subsystem id {sid!r}")
        seen.add(sid)
        unknown = set(item) - set(MATRIX_NAMES) - {"id", "name", "meta"}
        if unknown:
            raise FormatError(f"{source}: subsystem {sid!r}: unknown key(s) "
                              f"{', '.join(sorted(unknown))}")
        mats: dict[str, Any] = {}
        for key in _REQUIRED:
            if key not in item:
                raise FormatError(f"{source}: subsystem {sid!r} is missing required key {key!r}")
            mats[key] = _matrix(item[key], f"{source}: " + _where(sid, key))
        for key in _OPTIONAL:
            if key in item and item[key] is not None:
                mats[key] = _matrix(item[key], f"{source}: " + _where(sid, key))
        n = mats["A"].shape[0]
        # an empty matrix [] stands for an n x 0 (L, B) or 0 x n (W, C) block; empty
        # optional blocks between empty signals are the default zeros
        for key, shape in (("L", (n, 0)), ("B", (n, 0)), ("W", (0, n)), ("C", (0, n))):
            if key in mats and mats[key].shape == (0, 0) and n > 0:
                mats[key] = np.zeros(shape)
        for key in ("Z", "U", "E", "D"):
            if key in mats and mats[key].size == 0:
                del mats[key]
        try:
            subs.append(Subsystem(sid, **mats))
        except ValueError as exc:
            raise _in_source(exc, source) from None
    raw_cpl = data.get("couplings", [])
    if not isinstance(raw_cpl, list):
        raise FormatError(f"{source}: 'couplings' must be a list")
    cpl: dict[tuple[str, str], Any] = {}
    for k, c in enumerate(raw_cpl):
        if not isinstance(c, Mapping):
            raise FormatError(f"{source}: couplings[{k}] is not an object")
        for key in ("to", "from", "M"):
            if key not in c:
                raise FormatError(f"{source}: couplings[{k}] is missing required key {key!r}")
        to, frm = c["to"], c["from"]
        for role, sid in (("to", to), ("from", frm)):
            if not isinstance(sid, str):
                raise FormatError(f"{source}: couplings[{k}], key {role!r}: expected a "
                                  f"subsystem id (string), found {sid!r}")
            if sid not in seen:
                raise FormatError(
                    f"{source}: couplings[{k}] ({role!r}) names unknown subsystem {sid!r}; "
                    f"known ids: {', '.join(s.id for s in subs)}"
                )
        if (to, frm) in cpl:
            raise FormatError(f"{source}: coupling to {to!r} from {frm!r} is given twice")
        cpl[(to, frm)] = _matrix(c["M"], f"{source}: coupling to {to!r} from {frm!r}, key 'M'")
    name = data.get("name") or ""
    try:
        return Network(tuple(subs), cpl, name=str(name),
                       dt=None if dt is None else float(dt))
    except ValueError as exc:
        raise _in_source(exc, source) from None


def system_to_dict(network: Network) -> dict[str, Any]:
    """Serialise a network to a ``retro-lmi/system@1`` dict (zero optional blocks omitted).

    Examples
    --------
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[1.0]], [[1.0]])])
    >>> sorted(system_to_dict(net)["subsystems"][0])
    ['A', 'C', 'L', 'W', 'id']
    """
    subs = []
    for s in network.subsystems:
        item: dict[str, Any] = {"id": s.id}
        for key in MATRIX_NAMES:
            mat = getattr(s, key)
            if key in _REQUIRED or (mat.size and np.any(mat)) or (key == "B" and s.m > 0):
                item[key] = _tolist(mat)
        subs.append(item)
    cpl = [{"to": to, "from": frm, "M": _tolist(M)} for (to, frm), M in network.couplings.items()]
    out: dict[str, Any] = {"format": SYSTEM_FORMAT, "name": network.name}
    if network.dt is not None:
        out["dt"] = network.dt
    out.update(subsystems=subs, couplings=cpl)
    return out


def read_system(path: str | os.PathLike[str]) -> Network:
    """Read a ``retro-lmi/system@1`` JSON file.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Network

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from retro_lmi.io import load_example
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_system(d / "s.json", load_example("path6"))
    >>> read_system(d / "s.json").N
    6
    """
    return system_from_dict(_read_json(path), source=str(path))


def write_system(path: str | os.PathLike[str], network: NetworkLike) -> Path:
    """Write a network as ``retro-lmi/system@1`` JSON (atomically).

    Parameters
    ----------
    path : path-like
    network : Network or FeederModel
        Anything :func:`as_network` takes.

    Returns
    -------
    Path
    """
    return write_json_atomic(path, system_to_dict(as_network(network)))


class HasNetwork(Protocol):
    """Anything that holds a network as ``.network`` (a
    :class:`retro_lmi.grids.FeederModel`)."""

    @property
    def network(self) -> Network: ...


#: What a public function takes where it needs a network (see :func:`as_network`).
NetworkLike: TypeAlias = Network | SubNetwork | HasNetwork | str | os.PathLike[str]


def as_network(obj: NetworkLike, name: str = "network") -> Network:
    """``obj`` as a :class:`~retro_lmi.system.Network`.

    Parameters
    ----------
    obj : Network, FeederModel, SubNetwork or path
        A network; an object whose ``.network`` is one (a
        :class:`retro_lmi.grids.FeederModel`); a sub-network ``Sigma_I`` (as
        :meth:`Network.restrict <retro_lmi.system.Network.restrict>` of its members);
        or the path (``str`` or ``os.PathLike``) of a ``retro-lmi/system@1`` JSON
        file, read with :func:`~retro_lmi.io.read_system`.
    name : str
        The parameter's name in error messages.

    Returns
    -------
    Network

    Raises
    ------
    TypeError
        ``obj`` is none of these; the message names ``name``.
    OSError, FormatError, DimensionError
        A path that cannot be read or is not a valid system file (as
        :func:`~retro_lmi.io.read_system`).

    Examples
    --------
    >>> from retro_lmi.io import example_path, load_example
    >>> as_network(example_path("path6")).N == load_example("path6").N
    True
    >>> as_network(3.0)
    Traceback (most recent call last):
    ...
    TypeError: network: give a Network, an object with a .network ...; got float
    """
    if isinstance(obj, Network):
        return obj
    if isinstance(obj, SubNetwork):
        return obj.network.restrict(obj.ids)
    held = getattr(obj, "network", None)
    if isinstance(held, Network):
        return held
    if isinstance(obj, str | os.PathLike):
        return read_system(obj)
    raise TypeError(f"{name}: give a Network, an object with a .network (a FeederModel), "
                    f"or the path of a retro-lmi/system@1 file; got {type(obj).__name__}")

