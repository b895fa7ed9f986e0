r"""Euler--Maruyama for the delayed optical trap (paper eqs. ``bl`` and ``bio1``).

.. math::

    \dot x &= I\,(v_0 e_x - \eta_0 \Delta x) + \sqrt{2 D_T}\,\xi_{T,x},\qquad
    \dot y  = I\,(v_0 e_y - \eta_0 y) + \sqrt{2 D_T}\,\xi_{T,y},\\
    I &= 1 + \beta\,\Delta x,\qquad \Delta x = x(t) - x(t-\delta),

with e = (cos phi, sin phi) for disk-like rotation and e on the unit sphere for
spherical rotation (D_R = ``params.d_rot``).  The start is (0, 0) with the
history x(t <= 0) = 0, so Delta x(0) = 0 and I(0) = 1.

The delayed position is read from an exact ring buffer of m = delta/dt past
positions (shape (m, n), one contiguous row per time level): at step k the
row ``k mod m`` holds x_{k-m}; it is read and then overwritten by x_k.  All
updates are in place on preallocated arrays and the normals come in blocks,
so a step allocates nothing (the throughput target is 2e7 particle-steps/s).

Positivity: I < 0 is unphysical (the laser intensity cannot be negative) and
makes the trap repulsive, after which the delayed equations run away.  With
``clip="zero"`` I is replaced by max(I, 0) and the clipped particle-steps are
counted; ``clip="raise"`` raises :class:`~fpe.errors.NegativeIntensityError`.
"""

from __future__ import annotations

import numpy as np

from fpe.models.parameters import OpticalTrapParameters

from .config import steps_per_delay
from .line_target import LineTargetModel
from .orientation import make_orientation
from .streams import NormalBlocks

__all__ = ["DelayedTrap"]


class DelayedTrap(LineTargetModel):
    """Working set of the delayed optical-trap model.

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters (``rotation`` selects eq. ``bl`` or ``bio1``).
    n : int
        Number of particles.
    dt : float
        Time step (delta); delay/dt must be an integer.
    rng : numpy.random.Generator
        The chunk's random stream.
    clip : {"zero", "raise"}
        Negative intensity policy.
    x_min : float or None
        Reflecting wall (sigma).
    phi0 : float or None
        Initial orientation angle, None = uniform.
    """

    def __init__(self, params: OpticalTrapParameters, *, n: int, dt: float,
                 rng: np.random.Generator, clip: str, x_min: float | None,
                 phi0: float | None) -> None:
        orientation = make_orientation(rng, n, params.rotation, params.d_rot, dt, phi0)
        super().__init__(n=n, dt=dt, target=params.L, rng=rng, clip=clip, x_min=x_min,
                         orientation=orientation)
        self.m = steps_per_delay(params.delay, dt)
        self.beta = params.beta
        self.v0_dt = params.v0 * dt
        self.eta0_dt = params.eta0 * dt
        self.noise_amplitude = np.sqrt(2.0 * params.d_trans * dt)
        self.noisy = params.d_trans > 0.0
        self.rotation_rows = orientation.noise_rows
        rows = self.rotation_rows + (2 if self.noisy else 0)
        self.noise = NormalBlocks(rng, rows, n)
        self.history = np.zeros((self.m, n))
        self.slot = 0
        self._allocate_work(n)

    def _allocate_work(self, n: int) -> None:
        self.dx = np.empty(n)
        self.intensity = np.empty(n)
        self.tmp = np.empty(n)

    def step_variance(self) -> float:
        """Variance 2 D_T dt of the x increment (bridge correction)."""
        return float(self.noise_amplitude**2)

    def step(self) -> None:
        """One Euler--Maruyama step of eq. ``bl`` / ``bio1`` for the whole working set."""
        z = self.noise.draw()
        x, y, dx, intensity, tmp = self.x, self.y, self.dx, self.intensity, self.tmp
        np.copyto(self.x_old, x)
        delayed = self.history[self.slot]
        np.subtract(x, delayed, out=dx)
        np.copyto(delayed, x)
        self.slot = (self.slot + 1) % self.m
        np.multiply(dx, self.beta, out=intensity)
        intensity += 1.0
        self.clip_intensity(intensity)
        ori = self.orientation
        # x: I (v0 e_x - eta0 Dx) dt, written into tmp; dx is reused as scratch.
        np.multiply(ori.ex, self.v0_dt, out=tmp)
        np.multiply(dx, self.eta0_dt, out=dx)
        tmp -= dx
        tmp *= intensity
        x += tmp
        np.multiply(ori.ey, self.v0_dt, out=tmp)
        np.multiply(y, self.eta0_dt, out=dx)
        tmp -= dx
        tmp *= intensity
        y += tmp
        if self.noisy:
            r = self.rotation_rows
            np.multiply(z[r], self.noise_amplitude, out=tmp)
            x += tmp
            np.multiply(z[r + 1], self.noise_amplitude, out=tmp)
            y += tmp
        ori.advance(z[: self.rotation_rows])
        self.apply_wall(noisy=self.noisy)
        self.steps_done += 1

    def _compact_extra(self, keep: np.ndarray) -> None:
        self.history = np.ascontiguousarray(self.history[:, keep])
        self.noise.resize(keep.size)
        self._allocate_work(keep.size)
