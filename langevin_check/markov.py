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
from .physics import coarse_grained_move

__all__ = ["ClosureTrap", "CoarseGrainedTrap"]


class ClosureTrap(LineTargetModel):
    """Working set of a Markov closure of the delayed trap (numpy backend only).

    The closure laws of :mod:`fpe.models.closures` are numpy functions of the
    parameter object, so this dynamics has no compiled kernel.

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters.
    closure : {"linear", "self-consistent"}
        Closure name of :mod:`fpe.models.closures`.
    width, dt, clip, x_min, initial
        As for :class:`langevin_check.delayed.DelayedTrap`.
    """

    def __init__(self, params: OpticalTrapParameters, *, closure: str, width: int, dt: float,
                 clip: str, x_min: float | None, initial: np.ndarray) -> None:
        orientation = make_orientation(params.rotation, width, params.d_rot, dt)
        super().__init__(width=width, dt=dt, target=params.L, clip=clip, x_min=x_min,
                         orientation=orientation, initial=initial)
        self.params = params
        self.law = closure_law(closure, params)
        self.count_breakdown = closure == "self-consistent"
        self.noisy = params.d_trans > 0.0
        self.rotation_rows = orientation.noise_rows
        self.noise_rows = self.rotation_rows + (2 if self.noisy else 0)
        self.sqrt_dt = np.sqrt(dt)
        self.y_noise_amplitude = np.sqrt(2.0 * params.d_trans * dt)

    def step(self, z: np.ndarray, step: int, table) -> None:
        """One Ito Euler--Maruyama step of the closure equations; sets the bridge variance n(e_x)^2 dt."""
        law, p, dt = self.law, self.params, self.dt
        ex, ey = self.orientation.ex, self.orientation.ey
        self.x_old = self.x
        intensity = self.clip_intensity(law.intensity(ex), table)
        if self.count_breakdown:
            broken = self_consistent_breakdown(ex, p) & table.active
            table.counts[:, 2] += np.bincount(table.chunk[broken], minlength=table.counts.shape[0])
        force = p.v0 * ey - p.eta0 * self.y
        dx = law.x_velocity(ex) * dt
        dy = intensity * force * dt
        if self.noisy:
            r = self.rotation_rows
            amplitude = law.x_noise(ex)
            kick = z[r] * self.sqrt_dt
            dx += amplitude * kick
            dy += law.y_intensity_noise(ex) * force * kick + self.y_noise_amplitude * z[r + 1]
            self.variance = amplitude * amplitude * dt
        self.x = self.x + dx
        self.y = self.y + dy
        self.orientation.advance(z[: self.rotation_rows], step)
        self.apply_wall(noisy=self.noisy)


class CoarseGrainedTrap(LineTargetModel):
    """Working set of the coarse-grained drift-diffusion model (eq. ``flf``).

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters (drift and diffusion via :mod:`fpe.models.closures`).
    width, dt, x_min
        As for :class:`langevin_check.delayed.DelayedTrap`.
    """

    noise_rows = 2

    def __init__(self, params: OpticalTrapParameters, *, width: int, dt: float, clip: str,
                 x_min: float | None) -> None:
        super().__init__(width=width, dt=dt, target=params.L, clip=clip, x_min=x_min)
        self.drift_dt = coarse_grained_drift(params) * dt
        self.amplitude = float(np.sqrt(2.0 * coarse_grained_diffusion(params) * dt))
        self.eta0_dt = params.eta0 * dt
        self.variance = self.amplitude**2

    def step(self, z: np.ndarray, step: int, table) -> None:
        """One Euler--Maruyama step of eq. ``flf``."""
        self.x_old = self.x
        self.x, self.y = coarse_grained_move(self.x, self.y, z[0], z[1], self.drift_dt, self.eta0_dt,
                                             self.amplitude)
        self.apply_wall(noisy=self.amplitude > 0.0)

    def numba_kernel(self):
        """The compiled step loop bound to this working set (see :mod:`langevin_check.kernels`)."""
        from .kernels import compiled

        kernel = compiled()["coarse-grained"]

        def run(table, z, k0, k1, max_steps):
            k, status, finished = kernel(
                self.x, self.y, self.drift_dt, self.eta0_dt, self.amplitude, self.target,
                0.0 if self.x_min is None else float(self.x_min), self.x_min is not None, self.dt,
                table.pid, table.chunk, table.birth, table.active, table.next_pid, table.end_pid,
                table.offset, table.active_count, table.counts, table.keys, table.arrival, z, k0, k1, max_steps)
            table.remaining -= finished
            return k, status

        return run
