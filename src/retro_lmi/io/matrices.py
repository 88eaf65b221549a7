"""JSON values and matrices: the format-version check and the matrix readers and
writers shared by the system and gains formats (errors name the subsystem and key)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import DimensionError, FormatError, RetroLMIError
from ..numerics import input_magnitude_problem

__all__: list[str] = []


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
    """A list-of-lists matrix with numeric entries (rectangular), each finite and at
    most :data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE` in magnitude."""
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
                value = float(x)
            except OverflowError:  # an integer beyond float64
                value = float("inf")
            problem = input_magnitude_problem(value)
            if problem is not None:
                shown = x if isinstance(x, float) else f"an integer with {len(str(x))} digits"
                raise FormatError(f"{where}: entry [{r}][{c}] = {shown} {problem}")
    widths = {len(row) for row in rows}
    if len(widths) > 1:
        raise DimensionError(f"{where}: rows have different lengths {sorted(widths)}")
    if not rows:
        return np.zeros((0, 0))
    return np.array(rows, dtype=float).reshape(len(rows), widths.pop())


def _where(sid: str, key: str) -> str:
    return f"subsystem {sid!r}, key {key!r}"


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

