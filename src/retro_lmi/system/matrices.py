"""The matrices of the model: their names, validation on input, and block stacking.

Every matrix held by a :class:`~retro_lmi.system.Subsystem` or a
:class:`~retro_lmi.system.Network` is a finite, read-only, 2-D float array built by
:func:`_as_matrix`; :func:`block_diag` stacks them (empty blocks allowed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import DimensionError, FormatError

__all__ = ["MATRIX_NAMES", "FloatArray", "block_diag"]

FloatArray = NDArray[np.float64]

_REQUIRED = ("A", "L", "W", "C")
_OPTIONAL = ("B", "Z", "U", "E", "D")
MATRIX_NAMES = _REQUIRED + _OPTIONAL


def _as_matrix(value: ArrayLike, owner: str, name: str) -> FloatArray:
    """Convert ``value`` to a finite 2-D float array or raise a clear error."""
    try:
        raw = np.asarray(value) if not isinstance(value, np.ndarray) else value
    except (TypeError, ValueError) as exc:
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers in a "
                         f"rectangular matrix ({exc})") from None
    if raw.dtype.kind in "USb" or (raw.dtype.kind == "O" and any(
            isinstance(x, str | bool) for x in raw.ravel())):
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers (found "
                         f"{raw.dtype.kind == 'b' and 'booleans' or 'text'})")
    try:
        arr = np.array(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise FormatError(f"{owner}, matrix {name}: entries must be numbers ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(
            f"{owner}, matrix {name}: expected a 2-D matrix, found an array with "
            f"{arr.ndim} dimension(s) and shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise FormatError(f"{owner}, matrix {name}: entries must be finite (found NaN or inf)")
    arr.setflags(write=False)
    return arr


def _check_shape(arr: FloatArray, owner: str, name: str, expected: tuple[int, int]) -> None:
    if arr.shape != expected:
        raise DimensionError(
            f"{owner}, matrix {name}: expected shape {expected}, found {arr.shape}"
        )


def block_diag(blocks: Sequence[FloatArray], rows: int | None = None) -> FloatArray:
    """Block-diagonal matrix of possibly empty (``k x 0`` or ``0 x k``) blocks.

    Parameters
    ----------
    blocks : sequence of 2-D arrays
        The diagonal blocks, in order.
    rows : int, optional
        Unused; kept for symmetry with :func:`scipy.linalg.block_diag`.

    Returns
    -------
    ndarray
        Matrix of shape ``(sum of rows, sum of columns)``.

    Examples
    --------
    >>> block_diag([np.eye(1), np.zeros((2, 0)), 2 * np.eye(1)]).shape
    (4, 2)
    """
    r = sum(b.shape[0] for b in blocks)
    c = sum(b.shape[1] for b in blocks)
    out = np.zeros((r, c))
    i = j = 0
    for b in blocks:
        out[i : i + b.shape[0], j : j + b.shape[1]] = b
        i += b.shape[0]
        j += b.shape[1]
    return out
