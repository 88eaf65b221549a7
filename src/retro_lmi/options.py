"""String options from a fixed set (``method``, ``design``, ``backend``, ``test``, ...).

The library's signatures type each as a ``Literal`` alias next to the concept it
belongs to (:data:`retro_lmi.simulate.DesignName`, :data:`retro_lmi.verify.VerifyMethod`,
:data:`retro_lmi.detect.TestKind`, :data:`retro_lmi.parallel.Backend`, ...), with the
tuple of its values beside it. A caller holding a plain string (a command-line flag, a
configuration file) turns it into the typed value with :func:`one_of`, which raises
:class:`~retro_lmi.exceptions.InvalidOptionError` naming the option.
"""

from __future__ import annotations

from typing import TypeVar

from .exceptions import InvalidOptionError

__all__ = ["one_of"]

T = TypeVar("T", bound=str)


def one_of(name: str, value: object, allowed: tuple[T, ...], *,
           message: str | None = None) -> T:
    """``value`` as one of ``allowed``, or an :class:`InvalidOptionError`.

    Parameters
    ----------
    name : str
        The option as the caller knows it (``method``, ``--method``).
    value : object
    allowed : tuple of str
        The values of the option's ``Literal`` alias.
    message : str, optional
        The error message (default ``NAME 'VALUE': use A, B or C``).

    Returns
    -------
    str
        ``value``, typed as the alias.

    Examples
    --------
    >>> one_of("method", "exact", ("auto", "exact", "brute"))
    'exact'
    >>> one_of("--method", "fast", ("auto", "exact", "brute"))
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.InvalidOptionError: --method 'fast': use auto, exact or brute
    """
    for option in allowed:
        if value == option:
            return option
    if message is None:
        listed = ", ".join(allowed[:-1]) + (" or " if len(allowed) > 1 else "") + allowed[-1]
        message = f"{name} {value!r}: use {listed}"
    raise InvalidOptionError(message)
