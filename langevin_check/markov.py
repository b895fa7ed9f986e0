r"""Markov (no history) optical-trap models: the closures of :mod:`fpe.models.closures`.

Small-delay (paper eq. ``fl``, closure ``"linear"``) and self-consistent closure
    Ito equations, e_x = cos phi (2d) or the x-component of e on the sphere (3d),

    .. math::

        \dot x &= g(e_x) + n(e_x)\,\xi_x,\\
        \dot y &= I(e_x)\,(v_0 e_y - \eta_0 y) + c(e_x)\,(v_0 e_y - \eta_0 y)\,\xi_x
                  + \sqrt{2 D_T}\,\xi_y,

    with g, n, I, c taken from :func:`fpe.models.closures.closure_law` (never
    re-derived here).  For the small-delay closure I = 1 + beta delta v0 e_x is
    negative whenever beta delta v0 e_x < -1; the clip policy is applied to this
    factor (the y-trap would otherwise become repulsive and y run away).  The
    self-consistent closure has I > 0 by construction; the particle-steps at
    which its quadratic has no real root are counted (``breakdown_steps``).

Coarse-grained (paper eq. ``flf``)
    .. math::

        \dot x = V + \sqrt{2 D_\mathrm{eff}}\,\xi^{(1)},\qquad
        \dot y = -\eta_0 y + \sqrt{2 D_\mathrm{eff}}\,\xi^{(2)},

    V = :func:`~fpe.models.closures.coarse_grained_drift`,
    D_eff = :func:`~fpe.models.closures.coarse_grained_diffusion`.
"""

from __future__ import annotations

import numpy as np

from fpe.models.closures import (
    closure_law,
    coarse_grained_diffusion,
    coarse_grained_drift,
    self_consistent_breakdown,
)
from fpe.models.parameters import OpticalTrapParameters

from .line_target import LineTargetModel
from .orientation import make_orientation
from .streams import NormalBlocks

__all__ = ["ClosureTrap", "CoarseGrainedTrap"]


class ClosureTrap(LineTargetModel):
    """Working set of a Markov closure of the delayed trap.

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters.
    closure : {"linear", "self-consistent"}
        Closure name of :mod:`fpe.models.closures`.
    n, dt, rng, clip, x_min, phi0
        As for :class:`langevin_check.delayed.DelayedTrap`.
    """

    def __init__(self, params: OpticalTrapParameters, *, closure: str, n: int, dt: float,
                 rng: np.random.Generator, clip: str, x_min: float | None,
                 phi0: float | None) -> None:
        orientation = make_orientation(rng, n, params.rotation, params.d_rot, dt, phi0)
        super().__init__(n=n, dt=dt, target=params.L, rng=rng, clip=clip, x_min=x_min,
                         orientation=orientation)
        self.params = params
        self.law = closure_law(closure, params)
        self.count_breakdown = closure == "self-consistent"
        self.noisy = params.d_trans > 0.0
        self.rotation_rows = orientation.noise_rows
        self.noise = NormalBlocks(rng, self.rotation_rows + (2 if self.noisy else 0), n)
        self.sqrt_dt = np.sqrt(dt)
        self.y_noise_amplitude = np.sqrt(2.0 * params.d_trans * dt)
        self._variance: float | np.ndarray = 0.0

    def step_variance(self) -> float | np.ndarray:
        """n(e_x)^2 dt of the last step (bridge correction)."""
        return self._variance

    def step(self) -> None:
        """One Ito Euler--Maruyama step of the closure equations."""
        z = self.noise.draw()
        law, p, dt = self.law, self.params, self.dt
        ex, ey = self.orientation.ex, self.orientation.ey
        np.copyto(self.x_old, self.x)
        intensity = law.intensity(ex)
        self.clip_intensity(intensity)
        if self.count_breakdown:
            self.breakdown_steps += int(np.count_nonzero(
                self_consistent_breakdown(ex, p) & self.active))
        force = p.v0 * ey - p.eta0 * self.y
        dx = law.x_velocity(ex) * dt
        dy = intensity * force * dt
        if self.noisy:
            r = self.rotation_rows
            amplitude = law.x_noise(ex)
            kick = z[r] * self.sqrt_dt
            dx += amplitude * kick
            dy += law.y_intensity_noise(ex) * force * kick + self.y_noise_amplitude * z[r + 1]
            self._variance = amplitude * amplitude * dt
        self.x += dx
        self.y += dy
        self.orientation.advance(z[: self.rotation_rows])
        self.apply_wall(noisy=self.noisy)
        self.steps_done += 1

    def _compact_extra(self, keep: np.ndarray) -> None:
        self.noise.resize(keep.size)
        if isinstance(self._variance, np.ndarray):
            self._variance = self._variance[keep]


class CoarseGrainedTrap(LineTargetModel):
    """Working set of the coarse-grained drift-diffusion model (eq. ``flf``).

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters (drift and diffusion via :mod:`fpe.models.closures`).
    n, dt, rng, x_min
        As for :class:`langevin_check.delayed.DelayedTrap`.
    """

    def __init__(self, params: OpticalTrapParameters, *, n: int, dt: float,
                 rng: np.random.Generator, clip: str, x_min: float | None) -> None:
        super().__init__(n=n, dt=dt, target=params.L, rng=rng, clip=clip, x_min=x_min)
        self.drift_dt = coarse_grained_drift(params) * dt
        self.amplitude = np.sqrt(2.0 * coarse_grained_diffusion(params) * dt)
        self.eta0_dt = params.eta0 * dt
        self.noise = NormalBlocks(rng, 2, n)

    def step_variance(self) -> float:
        """2 D_eff dt (bridge correction)."""
        return float(self.amplitude**2)

    def step(self) -> None:
        """One Euler--Maruyama step of eq. ``flf``."""
        z = self.noise.draw()
        np.copyto(self.x_old, self.x)
        self.x += self.drift_dt + self.amplitude * z[0]
        self.y += -self.eta0_dt * self.y + self.amplitude * z[1]
        self.apply_wall(noisy=self.amplitude > 0.0)
        self.steps_done += 1

    def _compact_extra(self, keep: np.ndarray) -> None:
        self.noise.resize(keep.size)
