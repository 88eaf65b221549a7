"""Threshold crossings of a statistic series: the first one (interpolated) and the
up-crossings counted as alarms."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["first_crossing"]

FloatArray = NDArray[np.float64]


def first_crossing(t: FloatArray, s: FloatArray, threshold: float,
                   after: float = -math.inf, *, sampled: bool = False) -> float:
    """First time ``s`` exceeds ``threshold`` at or after ``after``, interpolated
    linearly between samples (``sampled``: the first sample above it, as a digital
    detector that runs at the samples sees it); ``nan`` if never.

    A primitive: when ``s`` is already above the threshold at ``after``, the answer is
    the first sample at or after ``after``. That is *not* a detection time of an attack
    starting at ``after`` (the test was already in alarm); see :func:`detections`.

    Examples
    --------
    >>> first_crossing(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 1.5]), 1.0)
    1.5
    """
    idx = np.nonzero((s > threshold) & (t >= after))[0]
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if sampled or k == 0 or t[k - 1] < after or s[k - 1] > threshold:
        return float(t[k])
    s0, s1 = float(s[k - 1]), float(s[k])
    return float(t[k - 1] + (threshold - s0) / (s1 - s0) * (t[k] - t[k - 1]))


def _upcrossing_counts(above: NDArray[np.bool_], axis: int = -1) -> NDArray[np.int64]:
    """Alarms along ``axis`` of a series of "statistic above the threshold" flags: its
    rises, plus one when it starts above (the one counting rule of this package)."""
    a = np.moveaxis(above, axis, -1)
    return (np.count_nonzero(a[..., 1:] & ~a[..., :-1], axis=-1)
            + a[..., 0]).astype(np.int64)


def _upcrossings(s: FloatArray, thr: float) -> int:
    return int(np.sum(_upcrossing_counts(s > thr)))


def _false_alarms(t: FloatArray, s: FloatArray, threshold: float,
                  before: float) -> tuple[int, float]:
    pre = t < before
    if not np.any(pre):
        return 0, math.nan
    return _upcrossings(s[pre], threshold), first_crossing(t[pre], s[pre], threshold)
