r"""Markov (no history) optical-trap models: the closures of :mod:`fpe.models.closures`.

Linear (paper eq. ``fl``, the small-delay expansion; old name ``"small-delay"``) and self-consistent closure
    Ito equations, e_x = cos phi (2d) or the x-component of e on the sphere (3d),

    .. math::

        \dot x &= g(e_x) + n(e_x)\,\xi_x,\\
        \dot y &= I(e_x)\,(v_0 e_y - \eta_0 y) + c(e_x)\,(v_0 e_y - \eta_0 y)\,\xi_x
                  + \sqrt{2 D_T}\,\xi_y,

    the SDE of :func:`fpe.models.dynamics.optical_trap_sde` (g, n, I, c from
    :func:`fpe.models.closures.closure_law`), the same one the Fokker--Planck
    models are derived from (never re-derived here).  For the linear closure
    I = 1 + beta delta v0 e_x is negative whenever beta delta v0 e_x < -1; the
    model's drift uses max(I, 0) (the y-trap would otherwise become repulsive and
    y run away), and the clip policy counts or refuses those steps.  The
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

from fpe.models.closures import coarse_grained_diffusion, coarse_grained_drift, self_consistent_breakdown
from fpe.models.dynamics import optical_trap_sde
from fpe.models.parameters import OpticalTrapParameters

from .kernels import compiled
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
        self.sde = optical_trap_sde(params, closure)
        self.count_breakdown = closure == "self-consistent"
        self.noisy = params.d_trans > 0.0
        self.rotation_rows = orientation.noise_rows
        self.noise_rows = self.rotation_rows + (2 if self.noisy else 0)
        self.sqrt_dt = np.sqrt(dt)

    def step(self, z: np.ndarray, step: int, table) -> None:
        """One Ito Euler--Maruyama step of the closure's SDE; sets the bridge variance (sigma sigma^T)_xx dt.

        q += A(q) dt + sigma(q) sqrt(dt) z with A, sigma of
        :func:`fpe.models.dynamics.optical_trap_sde` (the drift clips the intensity
        at 0; here the steps with I < 0 are counted, or refused with ``clip="raise"``).
        """
        sde, dt = self.sde, self.dt
        ex, ey = self.orientation.ex, self.orientation.ey
        self.x_old = self.x
        self.clip_intensity(sde.intensity(ex), table)
        if self.count_breakdown:
            broken = self_consistent_breakdown(ex, self.params) & table.active
            table.counts[:, 2] += np.bincount(table.chunk[broken], minlength=table.counts.shape[0])
        a_x, a_y = sde.drift(self.x, self.y, ex, ey)
        dx = a_x * dt
        dy = a_y * dt
        if self.noisy:
            r = self.rotation_rows
            sigma = sde.noise(self.x, self.y, ex, ey)
            kicks = (z[r] * self.sqrt_dt, z[r + 1] * self.sqrt_dt)
            dx = _add_noise(dx, sigma, 0, kicks)
            dy = _add_noise(dy, sigma, 1, kicks)
            self.variance = (sigma.get((0, 0), 0.0) ** 2 + sigma.get((0, 1), 0.0) ** 2) * dt
        self.x = self.x + dx
        self.y = self.y + dy
        self.orientation.advance(z[: self.rotation_rows], step)
        self.apply_wall(noisy=self.noisy)


def _add_noise(increment, sigma, row: int, kicks):
    """increment + sum_k sigma[row, k] kick_k over the non-zero entries (k = 0: W_x, 1: W_y)."""
    for k, kick in enumerate(kicks):
        if (row, k) in sigma:
            increment = increment + sigma[(row, k)] * kick
    return increment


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

        kernel = compiled()["coarse-grained"]

        def run(table, z, states, k0, k1, max_steps):
            k, status, finished = kernel(
                self.x, self.y, self.drift_dt, self.eta0_dt, self.amplitude, self.target,
                0.0 if self.x_min is None else float(self.x_min), self.x_min is not None, self.dt,
                table.pid, table.birth, table.active, table.next_pid, table.end_pid, table.offset,
                table.active_count, table.counts, table.keys, table.widths, table.arrival, z, states, k0, k1,
                max_steps)
            table.remaining -= finished
            return k, status

        return run
