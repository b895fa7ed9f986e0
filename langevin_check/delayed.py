r"""Euler--Maruyama for the delayed optical trap (paper eqs. ``bl`` and ``bio1``).

.. math::

    \dot x &= I\,(v_0 e_x - \eta_0 \Delta x) + \sqrt{2 D_T}\,\xi_{T,x},\qquad
    \dot y  = I\,(v_0 e_y - \eta_0 y) + \sqrt{2 D_T}\,\xi_{T,y},\\
    I &= 1 + \beta\,\Delta x,\qquad \Delta x = x(t) - x(t-\delta),

with e = (cos phi, sin phi) for disk-like rotation and e on the unit sphere for
spherical rotation (D_R = ``params.d_rot``).  The start is (0, 0) with the
history x(t <= 0) = 0, so Delta x(0) = 0 and I(0) = 1.

The delayed position is read from an exact ring buffer of m = delta/dt past
positions (shape (m, W), one contiguous row per time level): at step k the
row ``k mod m`` holds x_{k-m} of every slot; it is read and then overwritten
by x_k.  A particle that enters a slot gets a zero column (its history
x(t <= 0) = 0).  The formulas of a step are
:func:`~langevin_check.physics.trap_intensity` and
:func:`~langevin_check.physics.delayed_trap_move`, shared with the compiled
kernel (:func:`langevin_check.kernels.delayed_trap_kernel`).

Positivity: I < 0 is unphysical (the laser intensity cannot be negative) and
makes the trap repulsive, after which the delayed equations run away.  With
``clip="zero"`` I is replaced by max(I, 0) and the clipped particle-steps are
counted; ``clip="raise"`` raises :class:`~fpe.engine.errors.NegativeIntensityError`.
"""

from __future__ import annotations

import numpy as np

from fpe.models.parameters import OpticalTrapParameters

from .config import steps_per_delay
from .kernels import compiled
from .line_target import LineTargetModel
from .orientation import make_orientation

__all__ = ["DelayedTrap"]


class DelayedTrap(LineTargetModel):
    """Working set of the delayed optical-trap model.

    Parameters
    ----------
    params : OpticalTrapParameters
        Physical parameters (``rotation`` selects eq. ``bl`` or ``bio1``).
    width : int
        Working-set slots.
    dt : float
        Time step (delta); delay/dt must be an integer.
    clip : {"zero", "raise"}
        Negative intensity policy.
    x_min : float or None
        Reflecting wall (sigma).
    initial : ndarray
        Initial orientations of the group's particles, (1, P) in 2d or (3, P) in 3d.
    """

    def __init__(self, params: OpticalTrapParameters, *, width: int, dt: float, clip: str,
                 x_min: float | None, initial: np.ndarray) -> None:
        orientation = make_orientation(params.rotation, width, params.d_rot, dt)
        super().__init__(width=width, dt=dt, target=params.L, clip=clip, x_min=x_min,
                         orientation=orientation, initial=initial)
        self.m = steps_per_delay(params.delay, dt)
        self.beta = params.beta
        self.v0_dt = params.v0 * dt
        self.eta0_dt = params.eta0 * dt
        self.noise_amplitude = float(np.sqrt(2.0 * params.d_trans * dt))
        self.noisy = params.d_trans > 0.0
        self.rotation_rows = orientation.noise_rows
        self.noise_rows = self.rotation_rows + (2 if self.noisy else 0)
        self.variance = self.noise_amplitude**2
        self.history = np.zeros((self.m, width))
        self._allocate(width)

    def _fresh_extra(self, rows: np.ndarray) -> None:
        self.history[:, rows] = 0.0

    def _allocate(self, width: int) -> None:
        """Scratch arrays of the in-place step (the working set is narrow in the tail, where
        numpy's per-call and allocation overhead, not arithmetic, sets the cost of a step)."""
        self._lag, self._intensity = np.empty(width), np.empty(width)
        self._drift, self._product = np.empty((2, width)), np.empty((2, width))
        self._y_spare = np.empty(width)

    def prepare(self, pieces: list[tuple[int, np.ndarray]], step: int) -> bool:
        """Precompute what the chunks' normals (steps ``step`` ..) alone determine (disk rotation).

        True when that is all a step needs (disk rotation without translational noise).
        """
        if self.rotation_rows != 1:
            return False
        self.orientation.prepare([(start, piece[:, 0]) for start, piece in pieces], step)
        return not self.noisy

    def step(self, z: np.ndarray, step: int, table) -> None:
        """One Euler--Maruyama step of eq. ``bl`` / ``bio1`` for the whole working set.

        In place on preallocated arrays, with the operations of
        :func:`~langevin_check.physics.trap_intensity` and
        :func:`~langevin_check.physics.delayed_trap_move` in their order (so the
        compiled kernel agrees bit for bit); x and y are double-buffered.
        """
        if self._lag.shape != self.x.shape:
            self._allocate(self.x.size)
        x, y = self.x, self.y
        lag, intensity = self._lag, self._intensity
        delayed = self.history[step % self.m]
        np.subtract(x, delayed, out=lag)
        np.copyto(delayed, x)
        np.multiply(lag, self.beta, out=intensity)
        intensity += 1.0
        if np.minimum.reduce(intensity) < 0.0:
            self.clip_intensity(intensity, table, out=intensity)
        r = self.rotation_rows
        ori = self.orientation
        x_new, y_new = self.x_old, self._y_spare
        # (x', y') = (x, y) + I (v0 dt e - eta0 dt (lag, y)) [+ sqrt(2 D_T dt) (z_x, z_y)], both rows at once
        drift, product = self._drift, self._product
        np.multiply(ori.e[:2], self.v0_dt, out=drift)
        np.multiply(lag, self.eta0_dt, out=product[0])
        np.multiply(y, self.eta0_dt, out=product[1])
        drift -= product
        drift *= intensity
        np.add(x, drift[0], out=x_new)
        np.add(y, drift[1], out=y_new)
        if self.noisy:
            np.multiply(z[r:r + 2], self.noise_amplitude, out=product)
            x_new += product[0]
            y_new += product[1]
        self.x_old, self.x = x, x_new
        self._y_spare, self.y = y, y_new
        ori.advance(z[:r], step)
        self.apply_wall(noisy=self.noisy)

    def _compact_extra(self, keep: np.ndarray) -> None:
        self.history = np.take(self.history, keep, axis=1)
        self._allocate(keep.size)

    def numba_kernel(self):
        """The compiled step loop bound to this working set (see :mod:`langevin_check.kernels`)."""

        kernel = compiled()["delayed"]
        sphere = self.rotation_rows == 3

        def run(table, z, states, k0, k1, max_steps):
            ori = self.orientation
            state = (ori.e[0], ori.e[1], ori.e[2]) if sphere else (ori.phi, ori.ex, ori.ey)
            fast = True if sphere else ori.fast
            k, status, finished = kernel(
                self.x, self.y, self.history, *state, self.initial, sphere, fast, ori.kick, self.beta,
                self.v0_dt, self.eta0_dt, self.noise_amplitude, self.noisy, self.target,
                0.0 if self.x_min is None else float(self.x_min), self.x_min is not None,
                self.clip == "raise", self.dt, table.pid, table.birth, table.active, table.next_pid,
                table.end_pid, table.offset, table.active_count, table.counts, table.keys, table.widths,
                table.arrival, z, states, k0, k1, max_steps)
            table.remaining -= finished
            return k, status

        return run
