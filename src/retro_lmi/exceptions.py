"""Exceptions and warnings raised by retro_lmi.

Every exception subclasses a built-in, so ``except ValueError`` keeps working for
callers that do not know this package. All of them also subclass
:class:`RetroLMIError`, which is how the command line tells a user's error from a bug:

* :class:`BadInputError` and its subclasses (:class:`InvalidOptionError`,
  :class:`FormatError`, :class:`DimensionError`, :class:`IllPosedError`,
  :class:`NotDetectableError`) are the user's input: exit status 2, one line;
* :class:`SolverError` (and :class:`InfeasibleError`) and :class:`VerificationError` are
  a negative answer: exit status 1;
* any other exception, including a plain ``ValueError`` or
  ``numpy.linalg.LinAlgError``, is a bug: exit status 4.

So library code that rejects a user's value raises one of these classes, never a bare
``ValueError``.
"""

from __future__ import annotations

__all__ = [
    "BadInputError",
    "DimensionError",
    "FormatError",
    "IllPosedError",
    "InaccurateSolutionWarning",
    "InfeasibleError",
    "InvalidOptionError",
    "NotDetectableError",
    "RetroLMIError",
    "SolverError",
    "UndecidedError",
    "UnstableDesignError",
    "VerificationError",
]


class RetroLMIError(Exception):
    """Base class of every exception retro_lmi raises on purpose."""


class BadInputError(RetroLMIError, ValueError):
    """Input given by the user (a file, a value, a network) cannot be used.

    The message names the thing (the file, the option, the subsystem) and what is
    expected.
    """


class InvalidOptionError(BadInputError):
    """An option's value is out of range, or an option does not apply with the others.

    The message names the option (the CLI flag or the keyword argument) and, for a
    combination, both options.
    """


class DimensionError(BadInputError):
    """A matrix has the wrong shape.

    The message names the subsystem, the matrix, the expected and the found shape.
    """


class FormatError(BadInputError):
    """A file or mapping does not follow a ``retro-lmi/...`` format."""


class IllPosedError(BadInputError):
    """``I - Z_I M_II`` is singular (to the documented tolerance) on a sub-network."""


class NotDetectableError(BadInputError):
    """A pair ``(A_i, C_i)`` is not detectable, so no stabilising gain exists."""


class SolverError(RetroLMIError, RuntimeError):
    """A convex solver failed (status other than optimal / optimal_inaccurate)."""


class InfeasibleError(SolverError):
    """A convex program was reported infeasible."""


class VerificationError(RetroLMIError, RuntimeError):
    """A solver answer failed the independent numpy re-check."""


class UnstableDesignError(VerificationError):
    """An observer design is not stable where it promised to be (exit status 1).

    The message names the sub-network (or subsystem) and the offending mode.
    """


class UndecidedError(RetroLMIError, RuntimeError):
    """The arithmetic cannot decide the answer (exit status 3).

    The message says why and what to try.
    """


class InaccurateSolutionWarning(UserWarning):
    """A solver returned an inaccurate status; the answer was verified, but check it."""
