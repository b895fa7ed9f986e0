r"""Shapes in the (x, y) plane as data: reflecting disks and walls, extra absorbing target disks.

One :class:`Geometry` is read by both the Fokker--Planck (x, y, phi) assembly
(:func:`fpe.models.photon_nudging.photon_nudging_generator`) and the Monte
Carlo (:mod:`langevin_check.obstacles`), so the two solve the same problem:

* :class:`Disk` -- a reflecting obstacle ``|r - c| < R``.  In the FPE its cells
  (centre inside) are inactive, so every flux into them is cancelled: a
  no-flux (staircase) wall.  In the MC a particle that ends a step inside is
  put back on the circle along the normal (D_T = 0: it slides along the
  wall) or mirrored by its penetration depth (D_T > 0).
* :class:`Wall` -- a reflecting straight wall through (x, y); the half-plane
  on the side of its normal (nx, ny) is solid.  Two walls make a channel
  (:func:`channel`).
* :class:`Target` -- an extra absorbing disk with its own sink ``label``; the
  splitting probability of each label is the probability of ending there.

The main capture disk (centre (L, 0), radius R_c, label ``"target"``) and the
start (0, 0) belong to the model's parameters; :meth:`Geometry.validate`
checks the shapes against them.  The motility law still aims at (L, 0): extra
targets are passive absorbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpe.engine.checks import require_positive, require_real
from fpe.engine.errors import ParameterError

__all__ = ["Disk", "Geometry", "Target", "Wall", "channel"]

#: Sink label of the model's own capture disk (and reserved names of other sinks).
MAIN_TARGET = "target"
_RESERVED = (MAIN_TARGET, "outer")


@dataclass(frozen=True)
class Disk:
    """Reflecting disk ``|r - (x, y)| < radius`` (sigma)."""

    x: float
    y: float
    radius: float

    def __post_init__(self) -> None:
        require_real("obstacle x", self.x)
        require_real("obstacle y", self.y)
        require_positive("obstacle radius", self.radius, hint="a disk X,Y,R needs R > 0")

    def signed_distance(self, x: Any, y: Any) -> Any:
        """Distance from the surface, negative inside (sigma)."""
        return np.hypot(np.asarray(x) - self.x, np.asarray(y) - self.y) - self.radius

    def push_out(self, x: np.ndarray, y: np.ndarray, rows: np.ndarray, depth: np.ndarray) -> None:
        """Move ``rows`` (inside) along the outward normal to distance ``depth`` >= 0 outside, in place."""
        dx, dy = x[rows] - self.x, y[rows] - self.y
        r = np.hypot(dx, dy)
        # A point exactly at the centre has no normal: push it out along +x.
        safe = np.where(r > 0.0, r, 1.0)
        ux, uy = np.where(r > 0.0, dx / safe, 1.0), np.where(r > 0.0, dy / safe, 0.0)
        x[rows] = self.x + (self.radius + depth) * ux
        y[rows] = self.y + (self.radius + depth) * uy


@dataclass(frozen=True)
class Wall:
    """Reflecting straight wall through (x, y); the side its normal (nx, ny) points to is solid."""

    x: float
    y: float
    nx: float
    ny: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "nx", "ny"):
            require_real(f"wall {name}", getattr(self, name))
        norm = math.hypot(self.nx, self.ny)
        if not norm > 0.0:
            raise ParameterError("wall normal", (self.nx, self.ny), "a non-zero vector (nx, ny)",
                                 "e.g. Wall(0, 5, 0, 1) makes y > 5 solid")
        object.__setattr__(self, "nx", self.nx / norm)
        object.__setattr__(self, "ny", self.ny / norm)

    def signed_distance(self, x: Any, y: Any) -> Any:
        """Distance from the wall line, negative on the solid side (sigma)."""
        return -((np.asarray(x) - self.x) * self.nx + (np.asarray(y) - self.y) * self.ny)

    def push_out(self, x: np.ndarray, y: np.ndarray, rows: np.ndarray, depth: np.ndarray) -> None:
        """Move ``rows`` (solid side) along the normal to distance ``depth`` >= 0 on the free side, in place."""
        inside = -self.signed_distance(x[rows], y[rows])
        x[rows] -= (inside + depth) * self.nx
        y[rows] -= (inside + depth) * self.ny


@dataclass(frozen=True)
class Target:
    """Extra absorbing disk ``|r - (x, y)| <= radius`` with sink ``label`` (not "target" or "outer")."""

    x: float
    y: float
    radius: float
    label: str = "target2"

    def __post_init__(self) -> None:
        require_real("target x", self.x)
        require_real("target y", self.y)
        require_positive("target radius", self.radius, hint="a target X,Y,R needs R > 0")
        if not isinstance(self.label, str) or not self.label or self.label in _RESERVED:
            raise ParameterError("target label", self.label, f"a non-empty name other than {_RESERVED}",
                                 "those are the capture disk's and the outer circle's sinks")

    def signed_distance(self, x: Any, y: Any) -> Any:
        """Distance from the rim, negative inside (sigma)."""
        return np.hypot(np.asarray(x) - self.x, np.asarray(y) - self.y) - self.radius


Obstacle = Disk | Wall


def channel(half_width: float, *, centre_y: float = 0.0) -> tuple[Wall, Wall]:
    """Two reflecting walls at y = centre_y +- half_width (the channel between them is free)."""
    w = require_positive("channel half_width", half_width)
    return Wall(0.0, centre_y + w, 0.0, 1.0), Wall(0.0, centre_y - w, 0.0, -1.0)


@dataclass(frozen=True)
class Geometry:
    """Reflecting obstacles and extra absorbing targets in the (x, y) plane.

    Attributes
    ----------
    obstacles : tuple of Disk or Wall
        Reflecting shapes; they may overlap (the solid is their union).
    targets : tuple of Target
        Extra absorbing disks, pairwise disjoint, labels unique.
    """

    obstacles: tuple[Obstacle, ...] = ()
    targets: tuple[Target, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "targets", tuple(self.targets))
        for shape in self.obstacles:
            if not isinstance(shape, Disk | Wall):
                raise ParameterError("obstacles", type(shape).__name__, "Disk or Wall instances")
        for t in self.targets:
            if not isinstance(t, Target):
                raise ParameterError("targets", type(t).__name__, "Target instances")
        labels = [t.label for t in self.targets]
        if len(set(labels)) != len(labels):
            raise ParameterError("target label", labels, "unique labels", "give each extra target its own label")
        for i, a in enumerate(self.targets):
            for b in self.targets[i + 1:]:
                if math.hypot(a.x - b.x, a.y - b.y) <= a.radius + b.radius:
                    raise ParameterError("targets", (a.label, b.label), "disjoint target disks")

    @property
    def empty(self) -> bool:
        """No obstacles and no extra targets."""
        return not self.obstacles and not self.targets

    @property
    def labels(self) -> tuple[str, ...]:
        """Sink labels of the extra targets."""
        return tuple(t.label for t in self.targets)

    def solid(self, x: Any, y: Any) -> Any:
        """Boolean array: inside an obstacle (strictly)."""
        out = np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=bool)
        for shape in self.obstacles:
            out |= shape.signed_distance(x, y) < 0.0
        return out

    def nearest_surface(self, x: Any, y: Any) -> tuple[Any, Any, Any]:
        """Distance to the nearest obstacle surface (negative inside) and the unit normal into that obstacle.

        Returns ``(distance, nx, ny)`` broadcast over ``x`` and ``y``; with
        no obstacles the distance is +inf and the normal zero.
        """
        shape = np.broadcast(np.asarray(x), np.asarray(y)).shape
        best, nx, ny = np.full(shape, np.inf), np.zeros(shape), np.zeros(shape)
        for obstacle in self.obstacles:
            d = np.broadcast_to(obstacle.signed_distance(x, y), shape)
            if isinstance(obstacle, Disk):
                dx, dy = obstacle.x - np.asarray(x, dtype=float), obstacle.y - np.asarray(y, dtype=float)
                r = np.hypot(dx, dy)
                safe = np.where(r > 0.0, r, 1.0)
                ux, uy = np.broadcast_to(dx / safe, shape), np.broadcast_to(dy / safe, shape)
            else:
                ux, uy = np.full(shape, obstacle.nx), np.full(shape, obstacle.ny)
            closer = d < best
            best, nx, ny = np.where(closer, d, best), np.where(closer, ux, nx), np.where(closer, uy, ny)
        return best, nx, ny

    def slide(self, vx: Any, vy: Any, x: Any, y: Any, band: float) -> tuple[Any, Any]:
        """Velocity with its component into the nearest obstacle removed within ``band`` of its surface.

        The D_T -> 0 limit of a no-flux wall: a particle pushed against it
        moves with the tangential part v - (v.n) n, n the normal into the
        obstacle.  Outside the band (and where v.n <= 0) v is returned.
        """
        distance, nx, ny = self.nearest_surface(x, y)
        vx, vy = np.broadcast_arrays(np.asarray(vx, dtype=float), np.asarray(vy, dtype=float), distance)[:2]
        into = vx * nx + vy * ny
        push = np.where((distance < band) & (into > 0.0), into, 0.0)
        return vx - push * nx, vy - push * ny

    def validate(self, *, start: tuple[float, float], target: tuple[float, float, float] | None = None,
                 outer: tuple[float, float, float] | None = None) -> Geometry:
        """Check the shapes against the start point, the main capture disk and the outer circle (if given).

        Raises
        ------
        ParameterError
            If the start lies in an obstacle or a target, an obstacle or an
            extra target touches the capture disk, an extra target touches an
            obstacle, or a shape lies wholly outside the outer circle.
        """
        sx, sy = start
        for shape in self.obstacles:
            name = f"obstacle {shape}"
            if shape.signed_distance(sx, sy) <= 0.0:
                raise ParameterError("obstacle", shape, "a shape that leaves the start (0, 0) free",
                                     "move or shrink it")
            if target is not None and shape.signed_distance(target[0], target[1]) <= target[2]:
                raise ParameterError("obstacle", shape, f"no overlap with the capture disk (L, 0), R_c = {target[2]}",
                                     "keep obstacles clear of the target")
            if outer is not None and isinstance(shape, Disk) and (
                    math.hypot(shape.x - outer[0], shape.y - outer[1]) - shape.radius >= outer[2]):
                raise ParameterError(name, shape, f"inside the outer circle R_out = {outer[2]}")
        for t in self.targets:
            if t.signed_distance(sx, sy) <= 0.0:
                raise ParameterError("target", t, "a disk that leaves the start (0, 0) outside")
            if target is not None and math.hypot(t.x - target[0], t.y - target[1]) <= t.radius + target[2]:
                raise ParameterError("target", t, f"disjoint from the capture disk (L, 0), R_c = {target[2]}")
            if outer is not None and math.hypot(t.x - outer[0], t.y - outer[1]) + t.radius >= outer[2]:
                raise ParameterError("target", t, f"a disk inside the outer circle R_out = {outer[2]}")
            for shape in self.obstacles:
                if shape.signed_distance(t.x, t.y) <= t.radius:
                    raise ParameterError("target", t, f"no overlap with obstacle {shape}")
        return self

    def describe(self) -> dict[str, Any]:
        """JSON-ready description for provenance records."""
        return {"obstacles": [{"type": type(s).__name__, **vars(s)} for s in self.obstacles],
                "targets": [vars(t).copy() for t in self.targets]}

