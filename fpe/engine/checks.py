"""Input checks shared by every public entry point.

Each helper raises :class:`~fpe.engine.errors.ParameterError` (or a subclass given by
``error``) with the parameter name, its value, the allowed range and a hint, so
no bad input reaches numpy or scipy.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from typing import Any

from fpe.engine.errors import ParameterError

__all__ = [
    "nearest_name",
    "require_choice",
    "require_in_range",
    "require_nonnegative",
    "require_positive",
    "require_positive_int",
    "require_real",
]


def require_real(name: str, value: Any, *, error: type[ParameterError] = ParameterError) -> float:
    """Return ``value`` as a finite float, or raise naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(name, value, "a finite real number", "give a number such as 1.0") from None
    if not math.isfinite(number):
        raise error(name, value, "a finite real number", "NaN and infinity are not admissible")
    return number


def require_positive(
    name: str, value: Any, *, hint: str = "", error: type[ParameterError] = ParameterError
) -> float:
    """Return ``value`` as a finite float > 0."""
    number = require_real(name, value, error=error)
    if number <= 0.0:
        raise error(name, value, "> 0", hint)
    return number


def require_nonnegative(
    name: str, value: Any, *, hint: str = "", error: type[ParameterError] = ParameterError
) -> float:
    """Return ``value`` as a finite float >= 0."""
    number = require_real(name, value, error=error)
    if number < 0.0:
        raise error(name, value, ">= 0", hint)
    return number


def require_in_range(
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    closed: tuple[bool, bool] = (True, True),
    hint: str = "",
    error: type[ParameterError] = ParameterError,
) -> float:
    """Return ``value`` as a float inside the interval ``[low, high]`` (or open ends)."""
    number = require_real(name, value, error=error)
    low_ok = number >= low if closed[0] else number > low
    high_ok = number <= high if closed[1] else number < high
    if not (low_ok and high_ok):
        left = "[" if closed[0] else "("
        right = "]" if closed[1] else ")"
        raise error(name, value, f"in {left}{low:g}, {high:g}{right}", hint)
    return number


def require_positive_int(
    name: str, value: Any, *, minimum: int = 1, error: type[ParameterError] = ParameterError
) -> int:
    """Return ``value`` as an int >= ``minimum`` (bools and fractional numbers are refused)."""
    if isinstance(value, bool):
        raise error(name, value, f"an integer >= {minimum}", "give a whole number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(name, value, f"an integer >= {minimum}", "give a whole number") from None
    if not math.isfinite(number) or not number.is_integer():
        raise error(name, value, f"an integer >= {minimum}", "give a whole number")
    if number < minimum:
        raise error(name, value, f"an integer >= {minimum}")
    return int(number)


def nearest_name(word: str, candidates: Iterable[str]) -> str | None:
    """The closest candidate to ``word`` (for 'did you mean' hints), or None."""
    matches = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.5)
    return matches[0] if matches else None


def require_choice(
    name: str, value: Any, choices: Iterable[str], *, error: type[ParameterError] = ParameterError
) -> str:
    """Return ``value`` if it is one of ``choices``; otherwise raise with a suggestion."""
    options = list(choices)
    if value in options:
        return value
    suggestion = nearest_name(str(value), options)
    hint = f"did you mean {suggestion!r}?" if suggestion else ""
    raise error(name, value, "one of " + ", ".join(repr(o) for o in options), hint)
