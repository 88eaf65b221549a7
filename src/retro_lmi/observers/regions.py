"""Chilali–Gahinet LMI regions of the complex plane for the local gains.

A region ``{z : L_r + M_r z + M_r^T conj(z) < 0}`` (half-plane, disk, conic sector, or
their intersection) contains the eigenvalues of ``A + H C`` iff some ``P > 0`` gives
``L_r (x) P + M_r (x) (PA + YC) + M_r^T (x) (PA + YC)^T < 0`` with ``Y = P H``
(:mod:`retro_lmi.observers.local_lmi` solves it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import InvalidOptionError

__all__ = ["Region"]


@dataclass(frozen=True)
class Region:
    """A Chilali–Gahinet LMI region: the intersection of the parts that are given.

    Parameters
    ----------
    decay : float, optional
        Half-plane ``Re z < -decay`` (``decay`` may be 0 or negative).
    disk : (center, radius), optional
        Disk ``|z - center| < radius`` with a real center.
    sector : float, optional
        Conic sector ``|Im z| < -Re z tan(sector)`` around the negative real axis,
        half-angle ``sector`` in radians, ``0 < sector <= pi/2``.

    Raises
    ------
    InvalidOptionError
        A part out of range, or parts with no common point (an empty region, e.g. a
        decay rate larger than the disk allows: :meth:`real_interval`).

    Examples
    --------
    >>> r = Region(decay=1.0, sector=np.pi / 4)
    >>> r.contains(np.array([-2 + 1j])), r.contains(np.array([-2 + 3j]))
    (True, False)
    """

    decay: float | None = None
    disk: tuple[float, float] | None = None
    sector: float | None = None

    def __post_init__(self) -> None:
        if self.decay is None and self.disk is None and self.sector is None:
            object.__setattr__(self, "decay", 0.0)
        if self.decay is not None and not math.isfinite(self.decay):
            raise InvalidOptionError(f"decay == {self.decay!r}, must be finite")
        if self.disk is not None:
            c, r = self.disk
            if not (math.isfinite(c) and math.isfinite(r) and r > 0):
                raise InvalidOptionError(f"disk == {self.disk!r}: need a finite center and "
                                         "radius > 0")
        if self.sector is not None and not 0 < self.sector <= math.pi / 2:
            raise InvalidOptionError(f"sector == {self.sector!r}, must be in (0, pi/2] "
                                     "radians")
        lo, hi = self.real_interval()
        if not lo < hi:
            raise InvalidOptionError(f"the region is empty: no z satisfies "
                                     f"{self.describe()} (on the real axis: {lo:g} < z < "
                                     f"{hi:g})")

    def real_interval(self) -> tuple[float, float]:
        """The region's points on the real axis, the open interval ``(lo, hi)``.

        Every part is convex and symmetric about the real axis, so the region holds a
        point iff it holds a real one (the midpoint of ``z`` and its conjugate): it is
        empty iff ``lo >= hi``.

        >>> Region(decay=1.0, disk=(-3.0, 2.5)).real_interval()
        (-5.5, -1.0)
        """
        lo, hi = -math.inf, math.inf
        if self.decay is not None:
            hi = -self.decay
        if self.disk is not None:
            c, r = self.disk
            lo, hi = c - r, min(hi, c + r)
        if self.sector is not None:
            hi = min(hi, 0.0)
        return lo, hi

    @property
    def key(self) -> tuple[bool, bool, bool]:
        """Which parts are present (the compiled-problem shape)."""
        return (self.decay is not None, self.disk is not None, self.sector is not None)

    def violation(self, eigs: ArrayLike) -> float:
        """Largest violation of the region's inequalities over ``eigs`` (``< 0``: inside).

        Examples
        --------
        >>> Region(decay=1.0).violation([-3.0, -2.0])
        -1.0
        """
        z = np.asarray(eigs, dtype=complex).ravel()
        if z.size == 0:
            return -math.inf
        parts = []
        if self.decay is not None:
            parts.append(z.real + self.decay)
        if self.disk is not None:
            c, r = self.disk
            parts.append(np.abs(z - c) - r)
        if self.sector is not None:
            t = self.sector
            parts.append(np.sin(t) * z.real + np.cos(t) * np.abs(z.imag))
        return float(np.max(np.stack(parts)))

    def contains(self, eigs: ArrayLike, tol: float = 0.0) -> bool:
        """Whether all ``eigs`` lie in the region (violation ``< -tol``)."""
        return self.violation(eigs) < -tol

    def describe(self) -> str:
        """A short text for reports, e.g. ``'Re z < -1 and |z + 5| < 4'``."""
        parts = []
        if self.decay is not None:
            parts.append(f"Re z < {-self.decay:g}")
        if self.disk is not None:
            parts.append(f"|z - ({self.disk[0]:g})| < {self.disk[1]:g}")
        if self.sector is not None:
            parts.append(f"|Im z| < -Re z tan({self.sector:g})")
        return " and ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"decay": self.decay, "disk": list(self.disk) if self.disk else None,
                "sector": self.sector}


def _region_blocks(X: Any, P: Any, n: int, alpha: Any, q: Any, r: Any, s: Any, c: Any,
                   key: tuple[bool, bool, bool], bmat: Any) -> list[Any]:
    """The region LMI matrices (each must be ``< 0``) for ``X = P (A + H C)``.

    Works for cvxpy expressions (``bmat = cp.bmat``) and numpy arrays
    (``bmat = np.block``); ``q`` is minus the disk center.
    """
    XT = X.T
    out = []
    if key[0]:
        out.append(X + XT + 2 * alpha * P)
    if key[1]:
        out.append(bmat([[-r * P, q * P + X], [q * P + XT, -r * P]]))
    if key[2]:
        out.append(bmat([[s * (X + XT), c * (X - XT)], [c * (XT - X), s * (X + XT)]]))
    return out
