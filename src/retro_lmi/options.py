"""String options from a fixed set (``method``, ``design``, ``backend``, ``test``, ...),
and lists of them.

The library's signatures type each as a ``Literal`` alias next to the concept it
belongs to (:data:`retro_lmi.timedomain.simulate.DesignName`,
:data:`retro_lmi.verification.VerifyMethod`, :data:`retro_lmi.timedomain.detect.TestKind`,
:data:`retro_lmi.parallel.Backend`, ...), with the
tuple of its values beside it. A caller holding a plain string (a command-line flag, a
configuration file) turns it into the typed value with :func:`one_of`, which raises
:class:`~retro_lmi.exceptions.InvalidOptionError` naming the option. Where a list is
expected (``designs``, ``attacks``), :func:`as_list` takes a single value as a list of
one, so that ``designs="retrofit"`` is not read letter by letter.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, TypeVar

from .exceptions import InvalidOptionError

__all__ = ["as_list", "check_scalar", "check_time_limit", "one_of"]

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


def as_list(value: object, name: str, single: tuple[type, ...] = (str,)) -> list[Any]:
    """``value`` as a list, a single item (a string, or an instance of ``single``) as a
    list of one.

    Parameters
    ----------
    value : object
        An iterable of items, or one item.
    name : str
        The parameter as the caller knows it, named in the error.
    single : tuple of type
        What counts as one item rather than a list of them (default: ``str``; a string
        is iterable, but never a list of its characters here).

    Returns
    -------
    list

    Raises
    ------
    TypeError
        ``value`` is neither one item nor iterable; the message names ``name``.

    Examples
    --------
    >>> as_list("retrofit", "designs")
    ['retrofit']
    >>> as_list(("zero", "retrofit"), "designs")
    ['zero', 'retrofit']
    >>> as_list(3, "designs")
    Traceback (most recent call last):
    ...
    TypeError: designs: give one str or a sequence of them; got int
    """
    if isinstance(value, single):
        return [value]
    if isinstance(value, Iterable) and not isinstance(value, bytes):
        return list(value)
    names = " or ".join(t.__name__ for t in single)
    raise TypeError(f"{name}: give one {names} or a sequence of them; got "
                    f"{type(value).__name__}")


def check_scalar(value: object, name: str, *, minimum: float | None = None,
                 strict: bool = True, integer: bool = False, unit: str | None = None
                 ) -> float:
    """``value`` as a finite number (float), or an :class:`InvalidOptionError` that
    names the parameter (in the spirit of scikit-learn's ``check_scalar``).

    Parameters
    ----------
    value : object
        A real number (``bool`` is refused: ``True`` is no number of seconds).
    name : str
        The parameter as the caller knows it.
    minimum : float, optional
        Lower bound; ``strict``: the bound itself is refused (``> minimum``), else
        allowed (``>= minimum``).
    integer : bool
        The value must be an integer (returned as a float all the same).
    unit : str, optional
        Said in parentheses after the rule (``"s"``, ``"false alarms per hour"``).

    Returns
    -------
    float

    Examples
    --------
    >>> check_scalar(2, "t_end", minimum=0.0)
    2.0
    >>> check_scalar(float("nan"), "t_end", minimum=0.0)
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.InvalidOptionError: t_end == nan, must be a finite number > 0
    """
    import math
    import numbers

    rule = "an integer" if integer else "a finite number"
    if minimum is not None:
        rule += f" {'>' if strict else '>='} {minimum:g}"
    if unit:
        rule += f" ({unit})"
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        x = float(value)  # type: ignore[arg-type]
        ok = math.isfinite(x) and (not integer or x == int(x)) and (
            minimum is None or (x > minimum if strict else x >= minimum))
    if not ok:
        raise InvalidOptionError(f"{name} == {value!r}, must be {rule}")
    return x


def check_time_limit(time_limit: float | None, name: str = "time_limit") -> None:
    """Raise :class:`~retro_lmi.exceptions.InvalidOptionError` unless ``time_limit`` is
    ``None`` or a number > 0 (``inf`` allowed: no limit).

    Parameters
    ----------
    time_limit : float or None
        A solver's time limit in seconds.
    name : str
        The parameter as the caller knows it (the error names it).

    Raises
    ------
    InvalidOptionError
        ``time_limit`` is not None and not a number > 0.

    Examples
    --------
    >>> check_time_limit(None); check_time_limit(0.5)
    """
    if time_limit is not None and not (isinstance(time_limit, int | float)
                                       and not isinstance(time_limit, bool)
                                       and time_limit > 0):
        raise InvalidOptionError(f"{name} == {time_limit!r}, must be None or a number of "
                                 "seconds > 0")
