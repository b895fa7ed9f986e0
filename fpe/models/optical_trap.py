r"""The optical-trap model as Fokker--Planck problems on its exact reductions.

Coordinates (``coords``) and what they resolve:

``x,phi`` (2d) / ``x,u`` (3d)
    Arrival at x = L.  The x-equation of every closure involves only x and the
    orientation (e_x = cos phi, or u = e_x on the sphere), never y, so the
    first-passage problem is *exactly* two-dimensional.  For spherical
    rotation u = e_x performs Jacobi diffusion with backward generator
    D_R[(1 - u^2) d_u^2 - 2u d_u] (Ito drift -2 D_R u, D_uu = D_R (1 - u^2)),
    whose stationary density is uniform on [-1, 1].
``x,y,phi``
    The full state space of ``fl`` (2d only); reproduces both reductions.
``y,phi``
    Channel statistics: the y-equation involves only y and phi (2d).
``x`` / ``x,y``
    The coarse-grained model ``backf``/``flf`` (closure ``coarse-grained``).

The x-domain is [x_min, L] with a reflecting wall at x_min (a parameter:
:attr:`OpticalTrapParameters.x_min`) and absorption into sink ``"target"`` at
x = L.  The y-domain is [-Y, Y] with reflecting walls, Y from
:func:`channel_half_width`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fpe.engine.assembly import Generator, assemble_generator
from fpe.engine.boundary import Absorbing, Reflecting
from fpe.engine.checks import require_choice
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Grid, uniform_axis
from fpe.models.closures import CLOSURES
from fpe.models.delayed_closure import MemoryVelocityLaw, delayed_closure_sde, memory_velocity_law
from fpe.models.dynamics import optical_trap_sde
from fpe.models.parameters import OpticalTrapParameters

__all__ = [
    "COORDINATES",
    "RESOLUTIONS",
    "TRAP_CLOSURES",
    "Resolution",
    "channel_half_width",
    "optical_trap_generator",
    "optical_trap_grid",
    "optical_trap_model",
    "resolve_resolution",
]

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Resolution:
    """Grid size preset.

    Attributes
    ----------
    n_x : int
        Cells along x on [x_min, L] (the spacing scales with the domain).
    n_angle : int
        Cells along phi (periodic) or u = e_x.
    n_y : int
        Cells along y on [-Y, Y].
    """

    n_x: int
    n_angle: int
    n_y: int = 64

    def coarsened(self, factor: int) -> Resolution:
        """The same preset with ``factor`` times fewer x- and y-cells (for Richardson extrapolation)."""
        return Resolution(max(8, self.n_x // factor), self.n_angle, max(8, self.n_y // factor))


# The angular error is second order, the x (and y) error first order when
# D_T = 0 (upwinding), removed by Richardson extrapolation in fpe.models.solve.
# Measured against (n_x = 1100, n_angle = 192) extrapolated, over beta in {5, 20},
# L in {100, 1000}, both closures and rotations: "default" is within 0.03 %.
RESOLUTIONS: dict[str, Resolution] = {
    "coarse": Resolution(n_x=256, n_angle=48, n_y=128),
    "default": Resolution(n_x=512, n_angle=64, n_y=256),
    "fine": Resolution(n_x=1024, n_angle=128, n_y=512),
}

COORDINATES = {
    ("2d", "linear"): ("x,phi", "x,y,phi", "y,phi"),
    ("2d", "self-consistent"): ("x,phi", "x,y,phi", "y,phi"),
    ("2d", "coarse-grained"): ("x", "x,y"),
    ("3d", "linear"): ("x,u",),
    ("3d", "self-consistent"): ("x,u",),
    ("3d", "coarse-grained"): ("x",),
    ("2d", "delayed"): ("x,phi",),
    ("3d", "delayed"): ("x,u",),
}

#: Every closure the optical-trap solvers accept: the three Markov closures of
#: :mod:`fpe.models.closures` and the memory closure of :mod:`fpe.models.delayed_closure`.
TRAP_CLOSURES = (*CLOSURES, "delayed")


def default_coordinates(rotation: str, closure: str) -> str:
    """The fast exact reduction for arrival times: ``x,phi``, ``x,u`` or ``x``."""
    return COORDINATES[(rotation, closure)][0]


def channel_half_width(params: OpticalTrapParameters) -> float:
    """Half-width Y of the y-domain: 8 standard deviations of the beta = 0 channel, at least 20 sigma.

    The stationary <y^2> at beta = 0 is v0^2 tau_r / (2 eta0 (1 + eta0 tau_r)) + D_T/eta0
    (see :mod:`fpe.models.formulas`); with eta0 = 0 there is no channel and Y = 40 sigma.
    """
    if params.eta0 <= 0:
        return 40.0
    var = params.v0**2 * params.tau_r / (2 * params.eta0 * (1 + params.eta0 * params.tau_r))
    var += params.d_trans / params.eta0
    return float(max(20.0, 8.0 * np.sqrt(var), 2.0 * params.v0 / params.eta0))


def _x_axis(params: OpticalTrapParameters, res: Resolution) -> Any:
    return uniform_axis("x", params.x_min, params.L, res.n_x)


def optical_trap_model(params: OpticalTrapParameters, *, closure: str, coords: str,
                       velocity_law: MemoryVelocityLaw | None = None) -> DriftDiffusionModel:
    """The Ito drift--diffusion model of ``closure`` on ``coords`` (see module docstring).

    Derived from the closure's one SDE (:func:`fpe.models.dynamics.optical_trap_sde`, which the
    Monte Carlo integrates too) by :meth:`~fpe.models.dynamics.ParticleSDE.reduced`.
    ``velocity_law`` is the precomputed law of closure ``"delayed"`` (computed here if omitted).
    """
    require_choice("closure", closure, TRAP_CLOSURES)
    allowed = COORDINATES[(params.rotation, closure)]
    require_choice(f"coords (rotation={params.rotation}, closure={closure})", coords, allowed)
    described = {**params.to_dict(), "closure": closure, "coords": coords}
    if closure == "delayed":
        law = velocity_law if velocity_law is not None else memory_velocity_law(params)
        sde = delayed_closure_sde(params, law)
    else:
        sde = optical_trap_sde(params, closure)
    return sde.reduced(coords, name=f"optical-trap/{closure}", described=described)


def resolve_resolution(resolution: str | Resolution) -> Resolution:
    """A :class:`Resolution` from a preset name ("coarse", "default", "fine") or a Resolution."""
    if isinstance(resolution, Resolution):
        return resolution
    return RESOLUTIONS[require_choice("resolution", resolution, tuple(RESOLUTIONS))]


def optical_trap_grid(params: OpticalTrapParameters, *, coords: str, resolution: str | Resolution = "default",
                      y_half_width: float | None = None) -> Grid:
    """The grid of ``coords`` at a resolution preset (``"coarse"``, ``"default"``, ``"fine"``) or a Resolution."""
    res = resolve_resolution(resolution)
    half = channel_half_width(params) if y_half_width is None else float(y_half_width)
    axes = []
    for name in coords.split(","):
        if name == "x":
            axes.append(_x_axis(params, res))
        elif name == "y":
            axes.append(uniform_axis("y", -half, half, res.n_y))
        elif name == "phi":
            axes.append(uniform_axis("phi", 0.0, TWO_PI, res.n_angle, periodic=True))
        elif name == "u":
            axes.append(uniform_axis("u", -1.0, 1.0, res.n_angle))
        else:
            raise ParameterError("coords", coords, "axes among x, y, phi, u")
    return Grid(tuple(axes))


def optical_trap_generator(
    params: OpticalTrapParameters,
    *,
    closure: str = "self-consistent",
    coords: str | None = None,
    resolution: str | Resolution = "default",
    scheme: str = "sg",
    closed: bool = False,
    y_half_width: float | None = None,
    velocity_law: MemoryVelocityLaw | None = None,
) -> Generator:
    """Assemble the optical-trap generator.

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters (units sigma, delta).
    closure : {"self-consistent", "linear", "coarse-grained", "delayed"}
        Markov closure of the delayed model (default ``"self-consistent"``).
    coords : str, optional
        Reduction; default the fastest exact one for arrival times.
    resolution : {"coarse", "default", "fine"} or Resolution
        Grid preset.
    scheme : str
        Face-flux scheme.
    closed : bool
        Reflect at x = L as well (no sink), e.g. for channel statistics in (x, y, phi).
    y_half_width : float, optional
        Half-width of the y-domain; default :func:`channel_half_width`.
    velocity_law : MemoryVelocityLaw, optional
        Precomputed law of closure ``"delayed"``.
    """
    coords = coords or default_coordinates(params.rotation, closure)
    model = optical_trap_model(params, closure=closure, coords=coords, velocity_law=velocity_law)
    grid = optical_trap_grid(params, coords=coords, resolution=resolution, y_half_width=y_half_width)
    boundaries: dict[str, Any] = {}
    if "x" in grid.names:
        boundaries["x"] = (Reflecting(), Reflecting() if closed else Absorbing("target"))
    return assemble_generator(grid, model, boundaries, scheme=scheme)
