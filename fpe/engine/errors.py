"""Named exceptions of the package.

Two families, so callers (and the CLI's exit codes) can tell them apart:

* :class:`ParameterError` (a :class:`ValueError`) -- bad input.  The message
  always names the parameter, its value, the allowed range and a hint.
* :class:`NumericalError` (an :class:`ArithmeticError`) -- the numbers went
  wrong although the input was admissible: non-finite values, negative
  probability, a broken mass balance, an iterative solver that did not
  converge, a delayed simulation that ran away.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BlowUpError",
    "BoundaryError",
    "ConvergenceError",
    "FPEError",
    "GridError",
    "MassBalanceError",
    "NegativeIntensityError",
    "NegativeProbabilityError",
    "NonFiniteError",
    "NumericalError",
    "ParameterError",
    "StabilityLimitError",
]


class FPEError(Exception):
    """Base class of every error raised on purpose by ``fpe`` and ``langevin_check``."""


def _format_value(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class ParameterError(FPEError, ValueError):
    """An input parameter is outside its admissible range.

    Parameters
    ----------
    name : str
        Name of the offending parameter, as the user spells it.
    value : object
        The value that was given.
    allowed : str
        Human-readable description of the admissible values, e.g. ``"> 0"``.
    hint : str, optional
        What to do about it.
    """

    def __init__(self, name: str, value: Any, allowed: str, hint: str = "") -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        self.hint = hint
        message = f"{name}={_format_value(value)} is not allowed; allowed: {allowed}"
        if hint:
            message += f" (hint: {hint})"
        super().__init__(message)


class GridError(ParameterError):
    """An axis or grid is empty, unsorted, or inconsistent with its boundaries."""


class BoundaryError(ParameterError):
    """A boundary specification is inconsistent with the grid (e.g. absorbing on a periodic axis)."""


class StabilityLimitError(ParameterError):
    """An explicit time step exceeds its stability (CFL / positivity) limit."""


class NumericalError(FPEError, ArithmeticError):
    """A computation with admissible input produced unusable numbers."""


class NonFiniteError(NumericalError):
    """NaN or infinity appeared in a state, a coefficient or a result."""


class NegativeProbabilityError(NumericalError):
    """A probability vector acquired negative entries beyond round-off."""


class MassBalanceError(NumericalError):
    """Surviving plus absorbed probability drifted away from one."""


class ConvergenceError(NumericalError):
    """An iterative solver stopped without reaching its residual tolerance."""


class BlowUpError(NumericalError):
    """A stochastic (delay) simulation ran away: positions became huge or non-finite."""


class NegativeIntensityError(NumericalError):
    """The laser-intensity factor 1 + beta*(x(t) - x(t - delta)) became negative under ``clip="raise"``."""
