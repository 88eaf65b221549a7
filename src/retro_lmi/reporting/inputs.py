"""The inputs section: what a report was built from, so that it can be signed.

Each input file (system, gains, ...) is listed with the SHA-256 of its raw bytes
(:func:`file_sha256`, equal to ``sha256sum FILE``), and the system with the SHA-256 of
its canonical content (:func:`retro_lmi.evidence.system_sha256`), which does not depend
on the file's layout and is the hash a certificate (``retro-lmi/certificate@1``)
names.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..evidence import system_sha256
from ..system import Network

__all__ = ["file_sha256", "inputs_section"]

#: Read files in chunks of this many bytes.
_CHUNK = 1 << 20


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of a file's raw bytes, as lowercase hex (what ``sha256sum`` prints).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    OSError
        The file cannot be read.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x"
    >>> _ = p.write_bytes(b"abc")
    >>> file_sha256(p)[:16]
    'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def inputs_section(network: Network, inputs: Mapping[str, Any] | None,
                   *, gains_given: bool) -> dict[str, Any]:
    """The files a report was built from, each with its SHA-256, and the system's
    canonical SHA-256.

    Parameters
    ----------
    network : Network
    inputs : mapping, optional
        ``{role: path}`` (``system``, ``gains``, ...), the files the network and gains
        were read from; a value None means "not from a file".
    gains_given : bool
        Gains were given (so a missing ``gains`` file is worth saying).

    Returns
    -------
    dict
        ``files`` (list of ``{"role", "path", "name", "sha256", "bytes"}``),
        ``system_sha256`` (:func:`retro_lmi.evidence.system_sha256`), ``no_file``
        (``{role: sentence}`` for inputs not read from a file).

    Raises
    ------
    OSError
        A listed file cannot be read.
    """
    given = {k: v for k, v in (inputs or {}).items() if v is not None}
    files = []
    for role, path in given.items():
        p = Path(path)
        files.append({"role": str(role), "path": os.fspath(p), "name": p.name,
                      "sha256": file_sha256(p), "bytes": p.stat().st_size})
    no_file: dict[str, str] = {}
    if "system" not in given:
        no_file["system"] = ("the system was not read from a file (a Python object, or a "
                             "model built in memory such as --grid): only its canonical "
                             "SHA-256 identifies it; to hash a file, write the system "
                             "(retro_lmi.io.write_system, or retro-lmi grid ... -o "
                             "system.json) and report that file")
    if gains_given and "gains" not in given:
        no_file["gains"] = ("the gains were given as a Python mapping, not read from a file: "
                            "they are listed in the gains section; to hash a file, write "
                            "them (retro_lmi.io.write_gains) and report that file")
    return {"files": files, "system_sha256": system_sha256(network), "no_file": no_file}
