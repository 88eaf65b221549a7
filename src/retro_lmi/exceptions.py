"""Exceptions and warnings raised by retro_lmi.

Every exception subclasses a built-in, so ``except ValueError`` keeps working for
callers that do not know this package.
"""

from __future__ import annotations

__all__ = [
    "DimensionError",
    "FormatError",
    "IllPosedError",
    "InaccurateSolutionWarning",
    "InfeasibleError",
    "NotDetectableError",
    "SolverError",
    "VerificationError",
]


class DimensionError(ValueError):
    """A matrix has the wrong shape.

    The message names the subsystem, the matrix, the expected and the found shape.
    """


class FormatError(ValueError):
    """A file or mapping does not follow a ``retro-lmi/...`` format."""


class IllPosedError(ValueError):
    """``I - Z_I M_II`` is singular (to the documented tolerance) on a sub-network."""


class NotDetectableError(ValueError):
    """A pair ``(A_i, C_i)`` is not detectable, so no stabilising gain exists."""


class SolverError(RuntimeError):
    """A convex solver failed (status other than optimal / optimal_inaccurate)."""


class InfeasibleError(SolverError):
    """A convex program was reported infeasible."""


class VerificationError(RuntimeError):
    """A solver answer failed the independent numpy re-check."""


class InaccurateSolutionWarning(UserWarning):
    """A solver returned an inaccurate status; the answer was verified, but check it."""
