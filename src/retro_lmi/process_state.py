"""Process-wide state changed only inside a context: environment variables and the umask.

Both are shared by every thread of the process. retro_lmi changes them only through the
context managers here, which restore them on exit (also on an exception) and take a
lock, so that threads using them at the same time do not undo each other's changes:

* :func:`environ_set` sets environment variables for the duration of a ``with`` block
  (the process backend's one-BLAS-thread workers inherit them when they are spawned).
  Overlapping blocks, nested or in other threads, are stacked per variable: while
  several are active the variable holds the value of the latest one still active, and
  when the last one ends it gets back the value it had before the first;
* :func:`current_umask` reads the umask without changing it where the system tells
  (Linux: ``/proc/self/status``); elsewhere it makes the ``os.umask`` round trip
  inside :func:`umask_set`, under its lock.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

__all__ = ["current_umask", "environ_set", "umask_set"]

_ENV_LOCK = threading.Lock()
#: ``{variable: [(token, value), ...]}`` of the active :func:`environ_set` blocks.
_ENV_STACK: dict[str, list[tuple[object, str]]] = {}
#: ``{variable: value before the first active block}`` (None: it was unset).
_ENV_ORIGINAL: dict[str, str | None] = {}

_UMASK_LOCK = threading.RLock()
#: Where Linux reports the process's umask (read, never written).
PROC_STATUS = "/proc/self/status"


@contextmanager
def environ_set(values: Mapping[str, str]) -> Iterator[None]:
    """Set environment variables inside a ``with`` block; restore them after it.

    Parameters
    ----------
    values : mapping of str to str
        ``{name: value}`` to set.

    Yields
    ------
    None

    Examples
    --------
    >>> before = os.environ.get("RETRO_LMI_DOCTEST")
    >>> with environ_set({"RETRO_LMI_DOCTEST": "1"}):
    ...     os.environ["RETRO_LMI_DOCTEST"]
    '1'
    >>> os.environ.get("RETRO_LMI_DOCTEST") == before
    True
    """
    token = object()
    items = {str(k): str(v) for k, v in values.items()}
    with _ENV_LOCK:
        for k, v in items.items():
            if k not in _ENV_STACK:
                _ENV_ORIGINAL[k] = os.environ.get(k)
                _ENV_STACK[k] = []
            _ENV_STACK[k].append((token, v))
            os.environ[k] = v
    try:
        yield
    finally:
        with _ENV_LOCK:
            for k in items:
                stack = [e for e in _ENV_STACK[k] if e[0] is not token]
                if stack:
                    _ENV_STACK[k] = stack
                    os.environ[k] = stack[-1][1]
                    continue
                del _ENV_STACK[k]
                original = _ENV_ORIGINAL.pop(k)
                if original is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = original


@contextmanager
def umask_set(mask: int) -> Iterator[int]:
    """Set the process's umask inside a ``with`` block (under a lock); restore it after.

    Parameters
    ----------
    mask : int
        The umask inside the block.

    Yields
    ------
    int
        The umask before the block.

    Examples
    --------
    >>> with umask_set(0o077) as old:
    ...     inside = current_umask()
    >>> inside, current_umask() == old
    (63, True)
    """
    with _UMASK_LOCK:
        old = os.umask(mask)
        try:
            yield old
        finally:
            os.umask(old)


def current_umask() -> int:
    """The process's umask, without changing it where the system reports it.

    Returns
    -------
    int
        The umask (e.g. ``0o022``).
    """
    try:
        with open(PROC_STATUS, encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with umask_set(0) as old:
        return old
