"""Versioned JSON formats: ``retro-lmi/system@1`` and ``retro-lmi/gains@1``.

System::

    {"format": "retro-lmi/system@1", "name": "...",
     "subsystems": [{"id": "s1", "A": [[..]], "L": [[..]], "W": [[..]], "C": [[..]],
                     "B": .., "Z": .., "U": .., "E": .., "D": ..}],   (B Z U E D optional)
     "couplings": [{"to": "s1", "from": "s2", "M": [[..]]}]}

Gains::

    {"format": "retro-lmi/gains@1", "gains": {"s1": [[..]], ...}}

each ``H_i`` of shape ``n_i x l_i`` in the sign convention ``H_i (y_hat_i - y_i)``
(so that ``A_i + H_i C_i`` is Hurwitz). Optional keys ``design`` and ``meta`` are kept.

Readers reject, with a message naming the file, the subsystem, the key and the shapes:
unknown format versions, missing required keys, non-numeric or non-finite entries,
inconsistent shapes, couplings that name unknown subsystems, duplicate ids. Every such
error is a :class:`~retro_lmi.exceptions.BadInputError` (a ``ValueError``); a file that
cannot be read or written raises an ``OSError`` whose message names the user's path.

Writers write atomically (a temporary file renamed over the target), so an existing
file is never left half-written. They never create folders: a missing parent folder is
an error (a mistyped path must not "succeed"), and an error names the target, never the
hidden temporary file.
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ._process_state import current_umask
from .exceptions import DimensionError, FormatError, InvalidOptionError, RetroLMIError
from .system import MATRIX_NAMES, Network, Subsystem

__all__ = [
    "GAINS_FORMAT",
    "SYSTEM_FORMAT",
    "check_gains",
    "check_output_path",
    "design_to_gains_dict",
    "example_names",
    "example_path",
    "gains_from_dict",
    "gains_to_dict",
    "load_example",
    "read_gains",
    "read_system",
    "system_from_dict",
    "system_to_dict",
    "write_atomic",
    "write_gains",
    "write_json_atomic",
    "write_system",
]

SYSTEM_FORMAT = "retro-lmi/system@1"
GAINS_FORMAT = "retro-lmi/gains@1"

_REQUIRED = ("A", "L", "W", "C")
_OPTIONAL = ("B", "Z", "U", "E", "D")


def _check_format(data: Any, expected: str, what: str) -> None:
    if not isinstance(data, Mapping):
        raise FormatError(f"{what}: expected a JSON object, found {type(data).__name__}")
    if "format" not in data:
        raise FormatError(f"{what}: missing required key 'format' (expected {expected!r})")
    fmt = data["format"]
    if fmt != expected:
        family = expected.split("@")[0]
        if isinstance(fmt, str) and fmt.startswith(family + "@"):
            raise FormatError(
                f"{what}: unsupported format version {fmt!r}; this retro_lmi reads {expected!r}"
            )
        raise FormatError(f"{what}: unknown format {fmt!r}; expected {expected!r}")


def _matrix(value: Any, where: str) -> NDArray[np.float64]:
    """A list-of-lists matrix with numeric, finite entries (rectangular)."""
    if not isinstance(value, list | tuple):
        raise FormatError(f"{where}: expected a matrix (a list of rows), found "
                          f"{type(value).__name__}")
    rows = list(value)
    for r, row in enumerate(rows):
        if not isinstance(row, list | tuple):
            raise FormatError(f"{where}: row {r} is not a list (found {type(row).__name__}); "
                              "matrices are lists of rows, e.g. [[1.0, 2.0]]")
        for c, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise FormatError(f"{where}: entry [{r}][{c}] = {x!r} is not a number")
            try:
                ok = math.isfinite(float(x))
            except OverflowError:
                ok = False
            if not ok:
                shown = x if isinstance(x, float) else f"an integer with {len(str(x))} digits"
                raise FormatError(f"{where}: entry [{r}][{c}] = {shown} is not finite "
                                  "(as a float)")
    widths = {len(row) for row in rows}
    if len(widths) > 1:
        raise DimensionError(f"{where}: rows have different lengths {sorted(widths)}")
    if not rows:
        return np.zeros((0, 0))
    return np.array(rows, dtype=float).reshape(len(rows), widths.pop())


def _where(sid: str, key: str) -> str:
    return f"subsystem {sid!r}, key {key!r}"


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
        Unknown format, missing keys, non-numeric or non-finite entries, unknown ids
        in couplings, duplicate ids.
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
        return Network(tuple(subs), cpl, name=str(name))
    except ValueError as exc:
        raise _in_source(exc, source) from None


def _in_source(exc: ValueError, source: str) -> ValueError:
    """A validation error of the model classes, with the file named in front.

    The model classes (:mod:`retro_lmi.system`) reject values with retro_lmi's own
    classes (kept) or with a plain ``ValueError`` carrying a validation message (a
    :class:`FormatError` here: the file holds the value). Any other ``ValueError``
    subclass (``numpy.linalg.LinAlgError``, a decoding error) is not a validation
    message and is re-raised unchanged.
    """
    if isinstance(exc, RetroLMIError):
        return type(exc)(f"{source}: {exc}")
    if type(exc) is ValueError:
        return FormatError(f"{source}: {exc}")
    return exc


def _tolist(a: NDArray[np.float64]) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(a)]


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
    return {"format": SYSTEM_FORMAT, "name": network.name, "subsystems": subs, "couplings": cpl}


def _os_error(cls: type[OSError], code: int | None, message: str) -> OSError:
    """``cls(message)`` whose ``str`` is ``message`` and whose ``errno`` is ``code``."""
    try:
        exc = cls(message)
    except TypeError:  # an OSError subclass with another constructor
        exc = OSError(message)
    exc.errno = code
    return exc


def check_output_path(path: str | os.PathLike[str]) -> Path:
    """Check that a file can be written at ``path``: its folder exists, it is no folder.

    Folders are never created: a missing folder is most often a mistyped path.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Path

    Raises
    ------
    FileNotFoundError
        ``cannot write X: folder Y does not exist``.
    NotADirectoryError
        The parent is a file.
    IsADirectoryError
        ``path`` is a folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> check_output_path(d / "x.json") == d / "x.json"
    True
    >>> check_output_path(d / "nope" / "x.json")
    Traceback (most recent call last):
    ...
    FileNotFoundError: cannot write .../nope/x.json: folder .../nope does not exist
    """
    target = Path(path)
    parent = target.parent
    if not parent.exists():
        raise _os_error(FileNotFoundError, errno.ENOENT,
                        f"cannot write {target}: folder {parent} does not exist")
    if not parent.is_dir():
        raise _os_error(NotADirectoryError, errno.ENOTDIR,
                        f"cannot write {target}: {parent} is not a folder")
    if target.is_dir():
        raise _os_error(IsADirectoryError, errno.EISDIR,
                        f"cannot write {target}: it is a folder; give a file name")
    return target


def write_atomic(path: str | os.PathLike[str], write: Callable[[str], Any], *,
                 suffix: str = ".tmp") -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it over ``path``.

    The one safe file writer of the package (JSON, trajectories, reports). The folder
    must exist (:func:`check_output_path`). On any exception the temporary file is
    removed and the exception propagates: a file error (``OSError``) is re-raised as
    the same class and ``errno`` with a message naming ``path`` (never the hidden
    temporary file); anything else (a bug, an interrupt) is re-raised unchanged, and an
    existing file is left as it was.

    Parameters
    ----------
    path : path-like
    write : callable
        Called with the temporary file's path; writes the content there.
    suffix : str
        Suffix of the temporary file (some writers choose the format by it).

    Returns
    -------
    Path
        The written path.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> write_atomic(d / "x.txt", lambda tmp: pathlib.Path(tmp).write_text("hi")).read_text()
    'hi'
    """
    target = check_output_path(path)
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix,
                                   dir=target.parent)
        os.close(fd)
        write(tmp)
        os.chmod(tmp, _file_mode(target))
        os.replace(tmp, target)
    except BaseException as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise _os_error(type(exc), exc.errno, f"cannot write {target}: {reason}"
                            ) from None
        raise
    return target


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """Write JSON to ``path`` atomically (temporary file in the same folder, renamed).

    Parameters
    ----------
    path : path-like
        The target. Its folder must exist (see :func:`check_output_path`).
    data : object
        JSON-serialisable, without NaN or infinities (else ``ValueError``, and nothing
        is written).

    Returns
    -------
    Path
        The written path.

    Raises
    ------
    OSError
        The folder is missing, or the file cannot be written; the message names
        ``path`` (never the temporary file), and an existing file is left unchanged.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> json.loads(write_json_atomic(d / "x.json", {"a": [1, 2]}).read_text())
    {'a': [1, 2]}
    """
    text = json.dumps(data, indent=1, allow_nan=False)
    return write_atomic(path, lambda tmp: Path(tmp).write_text(text + "\n",
                                                               encoding="utf-8"))


def _file_mode(target: Path) -> int:
    """Mode of the existing target, else 0o666 less the umask (mkstemp makes 0o600)."""
    try:
        return target.stat().st_mode & 0o777
    except FileNotFoundError:
        return 0o666 & ~current_umask()


def _read_json(path: str | os.PathLike[str]) -> Any:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _os_error(FileNotFoundError, errno.ENOENT, f"{p}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{p}: is a directory, not a JSON file") from None
    except UnicodeDecodeError as exc:
        raise FormatError(f"{p}: not a UTF-8 text file (byte {exc.start}: {exc.reason})"
                          ) from None
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise _os_error(type(exc), exc.errno, f"cannot read {p}: {reason}") from None

    # NaN / Infinity literals are parsed as floats so that the matrix readers reject
    # them with the subsystem and key in the message
    try:
        return json.loads(text, parse_constant=float)
    except json.JSONDecodeError as exc:
        raise FormatError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno}, "
                          f"column {exc.colno})") from None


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
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = write_system(d / "s.json", load_example("path6"))
    >>> read_system(d / "s.json").N
    6
    """
    return system_from_dict(_read_json(path), source=str(path))


def write_system(path: str | os.PathLike[str], network: Network) -> Path:
    """Write a network as ``retro-lmi/system@1`` JSON (atomically).

    Returns
    -------
    Path
    """
    return write_json_atomic(path, system_to_dict(network))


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


def read_gains(path: str | os.PathLike[str], network: Network | None = None
               ) -> dict[str, NDArray[np.float64]]:
    """Read a ``retro-lmi/gains@1`` file (checked against ``network`` when given)."""
    return gains_from_dict(_read_json(path), network, source=str(path))


def write_gains(path: str | os.PathLike[str], gains: Mapping[str, NDArray[np.float64]], *,
                design: str | None = None, meta: Mapping[str, Any] | None = None) -> Path:
    """Write gains as ``retro-lmi/gains@1`` JSON (atomically)."""
    return write_json_atomic(path, gains_to_dict(gains, design=design, meta=meta))


def example_names() -> list[str]:
    """Names of the bundled example systems.

    Examples
    --------
    >>> "path6" in example_names()
    True
    """
    root = resources.files("retro_lmi") / "examples"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def example_path(name: str) -> Path:
    """Filesystem path of a bundled example (``name`` without ``.json``)."""
    names = example_names()
    if name not in names:
        raise InvalidOptionError(f"unknown example {name!r}; bundled examples: "
                                 f"{', '.join(names)}")
    return Path(str(resources.files("retro_lmi") / "examples" / f"{name}.json"))


def load_example(name: str) -> Network:
    """Load a bundled example system by name (see :func:`example_names`).

    Examples
    --------
    >>> load_example("path6").N
    6
    """
    return read_system(example_path(name))
