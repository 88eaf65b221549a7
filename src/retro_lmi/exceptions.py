"""Exceptions and warnings raised by retro_lmi.

Every exception subclasses a built-in, so ``except ValueError`` keeps working for
callers that do not know this package. All of them also subclass
:class:`RetroLMIError`, which is how the command line tells a user's error from a bug:

* :class:`BadInputError` and its subclasses (:class:`InvalidOptionError`,
  :class:`FormatError`, :class:`DimensionError`, :class:`IllPosedError`,
  :class:`NotDetectableError`) are the user's input: exit status 2, one line;
* :class:`SolverError` (and :class:`InfeasibleError`) and :class:`VerificationError` are
  a negative answer: exit status 1;
* :class:`UndecidedError` (and :class:`SolverTimeLimit`, a solver stopped by its time
  limit, the budget) is no answer: exit status 3;
* any other exception, including a plain ``ValueError`` or
  ``numpy.linalg.LinAlgError``, is a bug: exit status 4.

So library code that rejects a user's value raises one of these classes, never a bare
``ValueError``.
"""

from __future__ import annotations

from collections.abc import Sequence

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
    "SolverTimeLimit",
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


class SolverTimeLimit(UndecidedError):
    """A solver stopped at its time limit (the budget) before it reached an answer.

    Undecided (exit status 3), never infeasible: the problem may well be feasible with
    more time. Not a :class:`SolverError`, so ``except SolverError`` (a negative answer)
    does not catch it; callers that budget their work treat it as "undecided because
    of the budget" and stop (a fallback solver would have no time left either).

    Parameters
    ----------
    message : str
        Why, and what to try (a larger budget).
    time_limit : float, optional
        The limit the solver was given, in seconds.
    seconds : float, optional
        Wall time spent before the solver stopped.

    Examples
    --------
    >>> exc = SolverTimeLimit("Lyapunov certificate: time limit", time_limit=1.0)
    >>> isinstance(exc, UndecidedError), isinstance(exc, SolverError), exc.time_limit
    (True, False, 1.0)
    """

    def __init__(self, message: str, *, time_limit: float | None = None,
                 seconds: float | None = None) -> None:
        super().__init__(message)
        self.time_limit = time_limit
        self.seconds = seconds

    @classmethod
    def stopped(cls, context: str, time_limit: float, seconds: float,
                attempts: Sequence[str] = ()) -> SolverTimeLimit:
        """The error of a solve that stopped at its time limit (raise it).

        Parameters
        ----------
        context : str
            What was solved (the start of the message).
        time_limit : float
            The limit the solver was given, in seconds.
        seconds : float
            Wall time spent.
        attempts : sequence of str, optional
            What each attempt did (said in parentheses).

        Returns
        -------
        SolverTimeLimit

        Examples
        --------
        >>> exc = SolverTimeLimit.stopped("sparse SDP", 1.0, 1.25)
        >>> exc.time_limit, exc.seconds, "undecided, not infeasible" in str(exc)
        (1.0, 1.25, True)
        """
        done = f" ({'; '.join(attempts)})" if attempts else ""
        return cls(
            f"{context}: the solver stopped at its time limit of {time_limit:.3g} s after "
            f"{seconds:.3g} s{done}: undecided, not infeasible; give it more time (a larger "
            "--budget)",
            time_limit=time_limit, seconds=seconds)

    def __reduce__(self) -> tuple[object, ...]:  # picklable across worker processes
        return (_rebuild_time_limit, (str(self), self.time_limit, self.seconds))


def _rebuild_time_limit(message: str, time_limit: float | None,
                        seconds: float | None) -> SolverTimeLimit:
    return SolverTimeLimit(message, time_limit=time_limit, seconds=seconds)


class InaccurateSolutionWarning(UserWarning):
    """A solver returned an inaccurate status; the answer was verified, but check it."""
