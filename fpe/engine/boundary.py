"""Boundary conditions as small value objects, validated against a grid.

Each side of each bounded axis is :class:`Reflecting` (zero flux) or
:class:`Absorbing` into a named sink; a periodic axis takes :class:`Periodic`
on both sides.  Absorbing *regions* inside the domain (e.g. a capture disk)
are cell masks given separately to :func:`fpe.assemble_generator`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fpe.engine.errors import BoundaryError
from fpe.engine.grid import Grid

__all__ = ["Absorbing", "BoundaryCondition", "Periodic", "Reflecting", "resolve_boundaries"]


@dataclass(frozen=True)
class Reflecting:
    """Zero probability flux through the face (a hard wall)."""


@dataclass(frozen=True)
class Absorbing:
    """Probability leaving through the face is absorbed into sink ``sink`` (density 0 at the face).

    Parameters
    ----------
    sink : str
        Label of the sink, e.g. ``"target"`` or ``"left"``; several faces may share a label.
    """

    sink: str = "target"

    def __post_init__(self) -> None:
        if not isinstance(self.sink, str) or not self.sink:
            raise BoundaryError("sink", self.sink, "a non-empty label such as 'target'")


@dataclass(frozen=True)
class Periodic:
    """The axis wraps around; only valid on a periodic axis."""


BoundaryCondition = Reflecting | Absorbing | Periodic


def resolve_boundaries(grid: Grid, boundaries: Mapping[str, Any] | None) -> tuple[tuple[Any, Any], ...]:
    """Validate ``boundaries`` against ``grid`` and return (lower, upper) conditions per axis.

    Parameters
    ----------
    grid : Grid
        The grid.
    boundaries : mapping
        ``{axis_name: condition}`` (both sides) or ``{axis_name: (lower, upper)}``.
        Bounded axes default to reflecting on both sides, periodic axes to periodic.
    """
    boundaries = dict(boundaries or {})
    unknown = set(boundaries) - set(grid.names)
    if unknown:
        name = sorted(unknown)[0]
        raise BoundaryError("boundaries", name, "one of the axis names " + ", ".join(grid.names))
    resolved = []
    for axis in grid.axes:
        spec = boundaries.get(axis.name, Periodic() if axis.periodic else Reflecting())
        sides = tuple(spec) if isinstance(spec, (tuple, list)) else (spec, spec)
        if len(sides) != 2:
            raise BoundaryError(f"boundaries[{axis.name!r}]", spec, "one condition or a (lower, upper) pair")
        for side, cond in zip(("lower", "upper"), sides, strict=True):
            if not isinstance(cond, (Reflecting, Absorbing, Periodic)):
                raise BoundaryError(f"boundaries[{axis.name!r}].{side}", cond,
                                    "Reflecting(), Absorbing(sink) or Periodic()")
            if axis.periodic and not isinstance(cond, Periodic):
                raise BoundaryError(f"boundaries[{axis.name!r}].{side}", cond,
                                    "Periodic() on a periodic axis",
                                    "an absorbing or reflecting side needs a bounded axis")
            if not axis.periodic and isinstance(cond, Periodic):
                raise BoundaryError(f"boundaries[{axis.name!r}].{side}", cond,
                                    "Reflecting() or Absorbing() on a bounded axis",
                                    "make the axis periodic=True instead")
        resolved.append(sides)
    return tuple(resolved)
