"""Writing a report file: :func:`write_report` (atomically; HTML as one file, Markdown
with its PNG figures in ``<stem>_files/``) and :func:`format_for_path` (the format
from the file suffix).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..exceptions import InvalidOptionError
from .options import Format
from .render import render_report
from .results import Report

__all__ = ["SUFFIXES", "format_for_path", "write_report"]

#: Output file suffixes of each format.
SUFFIXES: dict[str, Format] = {".html": "html", ".htm": "html", ".md": "md",
                               ".markdown": "md"}


def format_for_path(path: str | os.PathLike[str], format: str | None = None, *,
                    path_name: str = "path", format_name: str = "format") -> Format:
    """The format of a report file: from its suffix, which must agree with ``format``.

    Parameters
    ----------
    path : path-like
    format : {"html", "md"}, optional
    path_name, format_name : str
        How the messages name the two (e.g. ``-o`` and ``--format`` on the CLI).

    Returns
    -------
    {"html", "md"}

    Raises
    ------
    InvalidOptionError
        An unknown format or suffix, or a suffix that disagrees with ``format``.

    Examples
    --------
    >>> format_for_path("r.md")
    'md'
    >>> format_for_path("r.md", "html")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.InvalidOptionError: path r.md is a Markdown file name but ...
    """
    if format is not None and format not in ("html", "md"):
        raise InvalidOptionError(f"{format_name} {format!r}: use html or md")
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        what = f"suffix {suffix!r}" if suffix else "no suffix"
        raise InvalidOptionError(f"{path_name} {os.fspath(path)}: {what}; a report is .html "
                                 "(or .htm) or .md (or .markdown)")
    found = SUFFIXES[suffix]
    if format is not None and format != found:
        kind = {"html": "an HTML", "md": "a Markdown"}[found]
        want = {"html": ".html", "md": ".md"}[format]
        raise InvalidOptionError(f"{path_name} {os.fspath(path)} is {kind} file name but "
                                 f"{format_name} is {format}: give a {want} file or "
                                 f"{format_name} {found}")
    return found


def _os_error(exc: OSError, target: Path) -> OSError:
    """The same kind of error (``PermissionError``, ...) with a message naming the
    user's path instead of a temporary file."""
    msg = f"cannot write {target}: {exc.strerror or exc or type(exc).__name__}"
    return type(exc)(exc.errno, msg) if exc.errno is not None else type(exc)(msg)


def _write_atomic(target: Path, data: bytes) -> None:
    """Write ``data`` to ``target`` with :func:`retro_lmi.io.write_atomic` (the folder
    must exist; errors name ``target``; an existing file is left unchanged)."""
    from ..io import write_atomic

    write_atomic(target, lambda tmp: Path(tmp).write_bytes(data))


def write_report(report: Report, path: str | os.PathLike[str],
                 format: Format | None = None) -> list[Path]:
    """Write a report, atomically (each file via a temporary file and ``os.replace``).

    Parameters
    ----------
    report : Report
    path : path-like
        The HTML (``.html``, ``.htm``) or Markdown (``.md``, ``.markdown``) file; its
        folder must exist.
    format : {"html", "md"}, optional
        ``html``: one self-contained file. ``md``: ``path`` plus PNG figures in
        ``<stem>_files/`` next to it. Default: from the suffix, which must agree.

    Returns
    -------
    list of Path
        The files written (the report file first).

    Raises
    ------
    InvalidOptionError
        Unknown format or suffix, or the two disagree (:func:`format_for_path`).
    OSError
        The folder does not exist (folders are never created, except ``<stem>_files/``),
        ``path`` is a folder, or writing fails (the message names ``path``, never a
        temporary file).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from retro_lmi.io import load_example
    >>> from retro_lmi.reporting import build_report
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> [p.name for p in write_report(build_report(load_example("fragile3")), d / "r.html")]
    ['r.html']
    """
    from ..io import check_output_path

    target = Path(path)
    fmt = format_for_path(target, format)
    check_output_path(target)
    if fmt == "html":
        text = render_report(report, "html")
        _write_atomic(target, text.encode("utf-8"))
        return [target]
    folder = target.with_name(f"{target.stem}_files")
    images = {k: f"{folder.name}/{k}.png" for k in report.figures}
    text = render_report(report, "md", images=images)  # render first: fail before writing
    written = []
    if report.figures:
        try:
            folder.mkdir(exist_ok=True)  # the figures' own folder, next to the report
        except OSError as exc:
            raise _os_error(exc, folder) from None
    for k, png in report.figures.items():
        p = folder / f"{k}.png"
        _write_atomic(p, png)
        written.append(p)
    _write_atomic(target, text.encode("utf-8"))
    return [target, *written]
