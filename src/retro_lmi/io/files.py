"""Files: the one atomic writer of the package (:func:`write_atomic`, used by every
writer, also the report and the checkpoints), output-path checks and the JSON reader
whose errors name the user's path.

Writers write atomically (a temporary file renamed over the target), so an existing
file is never left half-written. They never create folders: a missing parent folder is
an error (a mistyped path must not "succeed"), and an error names the target, never the
hidden temporary file.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..exceptions import FormatError
from ..process_state import current_umask

__all__ = ["check_output_path", "write_atomic", "write_json_atomic"]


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

