r"""Euler--Maruyama for the delayed optical trap (paper eqs. ``bl`` and ``bio1``).

.. math::

    \dot x &= I\,(v_0 e_x - \eta_0 \Delta x) + \sqrt{2 D_T}\,\xi_{T,x},\qquad
    \dot y  = I\,(v_0 e_y - \eta_0 y) + \sqrt{2 D_T}\,\xi_{T,y},\\
    I &= 1 + \beta\,\Delta x,\qquad \Delta x = x(t) - x(t-\delta),

with e = (cos phi, sin phi) for disk-like rotation and e on the unit sphere for
spherical rotation (D_R = ``params.d_rot``).  The start is (0, 0) with the
history x(t <= 0) = 0, so Delta x(0) = 0 and I(0) = 1.

The delayed position is read from an exact ring buffer of past positions.
The compiled kernel's ring has m = delta/dt levels (shape (m, W), one
contiguous row per time level): at step k the row ``k mod m`` holds x_{k-m}
of every slot; it is read and then overwritten by x_k.  The numpy steps keep
(x, y) themselves in a ring of m + 1 levels (shape (m + 1, 2, W)), so the
new position is written over the level of x_{k-m} once that is read and no
per-step copy is made.  A particle that enters a slot gets a zero column (its
history x(t <= 0) = 0).  The formulas of a step are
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
        # The step's scalar operands as 0-d arrays (a numpy call converts a Python float anew each time).
        self._beta, self._one, self._eta0_dt = np.array(self.beta), np.array(1.0), np.array(self.eta0_dt)
        self._v0_dt = np.array(self.v0_dt)
        self._velocity: tuple[int, np.ndarray] | None = None  # (first step, v0 dt e of the block's steps)
        self._velocities = np.empty((0, 2, 0))
        self.history = np.zeros((self.m, width))
        self._bind(np.zeros((2, width)), np.zeros((2, width)))
        self._noise_block: tuple[int, np.ndarray] | None = None  # (first step, scaled normals (steps, 2, W))
        self._scaled = np.empty((0, 2, 0))
        # Without a compiled kernel the positions live in a ring of m + 1 levels (see _enter_ring).
        self._ring: np.ndarray | None = None
        self._ring_views: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._ring_row = 0
        self._allocate(width)

    def _bind(self, position: np.ndarray, spare: np.ndarray) -> None:
        """Make (x, y) the rows of ``position`` (2, W) and x_old the first row of ``spare``.

        Stacked, a step updates both coordinates with one numpy call per operation; the
        two arrays are swapped every step (double buffering), with their row views made once.
        """
        self._views = ((position, position[0], position[1]), (spare, spare[0], spare[1]))
        self._swap()

    def _swap(self) -> None:
        """Exchange the current and the spare position arrays."""
        current, spare = self._views
        self._position, self.x, self.y = current
        self._spare, self.x_old = spare[0], spare[1]
        self._views = (spare, current)

    def _fresh_extra(self, rows: np.ndarray) -> None:
        if self._ring is None:
            self.history[:, rows] = 0.0
        else:
            self._ring[:, :, rows] = 0.0

    def _enter_ring(self, step: int) -> None:
        """Move (x, y) and the delay history into the ring of the numpy steps (before step ``step``).

        The ring holds (x_j, y_j) at level j mod (m + 1) for j = step - m .. step, so a step reads
        x_{k-m} at level (k + 1) mod (m + 1) and then writes (x_{k+1}, y_{k+1}) over it: the
        position is the history, with no per-step copy.  The kernel's (m, W) history (level
        k mod m holds x_{k-m}) stays for the compiled steps.
        """
        m = self.m
        ring = np.zeros((m + 1, 2, self.x.size))
        for i in range(m):
            ring[(step - m + i) % (m + 1), 0] = self.history[(step + i) % m]
        ring[step % (m + 1), 0], ring[step % (m + 1), 1] = self.x, self.y
        self._set_ring(ring, step % (m + 1))

    def _set_ring(self, ring: np.ndarray, row: int) -> None:
        """Use ``ring`` (m + 1, 2, W) with the current (x, y) at level ``row``."""
        self._ring = ring
        self._ring_views = [(level, level[0], level[1]) for level in ring]
        self._ring_row = row
        self._position, self.x, self.y = self._ring_views[row]
        self.x_old = self._ring_views[row - 1][1]

    def _allocate(self, width: int) -> None:
        """Scratch arrays of the in-place step (the working set is narrow in the tail, where
        numpy's per-call and allocation overhead, not arithmetic, sets the cost of a step)."""
        self._lag, self._intensity = np.empty(width), np.empty(width)
        self._drift, self._product = np.empty((2, width)), np.empty((2, width))

    def prepare(self, pieces: list[tuple[int, np.ndarray]], step: int) -> bool:
        """Precompute what the chunks' normals (steps ``step`` ..) alone determine (disk rotation).

        The orientation increments (see :meth:`DiskOrientation.prepare
        <langevin_check.orientation.DiskOrientation.prepare>`) and the translational
        kicks sqrt(2 D_T dt) (z_x, z_y) of the block; True (every step needs nothing else).
        """
        if self.rotation_rows != 1:
            return False
        ori = self.orientation
        # Without a kernel nobody else moves e during the block: it may be rotated through it at once.
        ori.prepare([(start, piece[:, 0]) for start, piece in pieces], step, whole=self.kernel is None)
        self._velocity = None
        if ori.whole is not None:
            headings = ori.whole[2]
            steps, width = headings.shape[0] - 1, headings.shape[1]
            if self._velocities.shape != (steps, 2, width):
                self._velocities = np.empty((steps, 2, width))
            np.multiply(headings.real[:steps], self._v0_dt, out=self._velocities[:, 0])
            np.multiply(headings.imag[:steps], self._v0_dt, out=self._velocities[:, 1])
            self._velocity = (step, self._velocities)
        if self.noisy:
            steps, width = pieces[0][1].shape[0], self.x.size
            if self._scaled.shape != (steps, 2, width):
                self._scaled = np.empty((steps, 2, width))
            for start, piece in pieces:
                np.multiply(piece[:, 1:3], self.noise_amplitude, out=self._scaled[:, :, start:start + piece.shape[2]])
            self._noise_block = (step, self._scaled)
        return True

    def fresh(self, rows: np.ndarray, particles: np.ndarray) -> None:
        """Start group particles ``particles`` at (0, 0) in slots ``rows`` (and their block's v0 dt e)."""
        super().fresh(rows, particles)
        velocity = self._velocity  # set only while the (disk) orientation has a whole block
        if velocity is not None and self.orientation.whole is not None:
            i, headings = self.orientation._row, self.orientation.whole[2]
            steps = headings.shape[0] - 1
            if i < steps:
                velocity[1][i:, 0, rows] = headings.real[i:steps, rows] * self._v0_dt
                velocity[1][i:, 1, rows] = headings.imag[i:steps, rows] * self._v0_dt

    def _kicks(self, z: np.ndarray, step: int) -> np.ndarray:
        """sqrt(2 D_T dt) (z_x, z_y) of step ``step``: prepared for the block, else from ``z``."""
        block = self._noise_block
        if block is not None and 0 <= step - block[0] < block[1].shape[0]:
            return block[1][step - block[0]]
        r = self.rotation_rows
        return np.multiply(z[r:r + 2], self.noise_amplitude, out=self._product)

    def step(self, z: np.ndarray, step: int, table) -> None:
        """One Euler--Maruyama step of eq. ``bl`` / ``bio1`` for the whole working set.

        In place on preallocated arrays, with the operations of
        :func:`~langevin_check.physics.trap_intensity` and
        :func:`~langevin_check.physics.delayed_trap_move` in their order (so the
        compiled kernel agrees bit for bit); (x, y) are stacked, in the ring of
        :meth:`_enter_ring` (numpy steps only) or double-buffered (steps between kernel calls).
        """
        if self._ring is None:
            if self.kernel is None:
                self._enter_ring(step)
            elif self._lag.shape != self.x.shape:
                self._allocate(self.x.size)
        position, x, y = self._position, self.x, self.y
        lag, intensity = self._lag, self._intensity
        ring = self._ring is not None
        if ring:
            row = (step + 1) % (self.m + 1)
            levels = self._ring_views[row]
            new, delayed = levels[0], levels[1]
            np.subtract(x, delayed, out=lag)
        else:
            new, delayed = self._spare, self.history[step % self.m]
            np.subtract(x, delayed, out=lag)
            np.copyto(delayed, x)
        np.multiply(lag, self._beta, out=intensity)
        np.add(intensity, self._one, out=intensity)
        if np.minimum.reduce(intensity) < 0.0:
            self.clip_intensity(intensity, table, out=intensity)
        r = self.rotation_rows
        ori = self.orientation
        # (x', y') = (x, y) + I (v0 dt e - eta0 dt (lag, y)) [+ sqrt(2 D_T dt) (z_x, z_y)], both rows at once
        drift, product = self._drift, self._product
        np.multiply(lag, self._eta0_dt, out=product[0])
        np.multiply(y, self._eta0_dt, out=product[1])
        velocity = self._velocity
        if velocity is not None and 0 <= step - velocity[0] < velocity[1].shape[0]:
            np.subtract(velocity[1][step - velocity[0]], product, out=drift)
        else:
            np.multiply(ori.e if r == 1 else ori.e[:2], self._v0_dt, out=drift)
            drift -= product
        drift *= intensity
        np.add(position, drift, out=new)
        if self.noisy:
            new += self._kicks(z, step)
        if ring:
            self._ring_row = row
            self._position, self.x, self.y = levels
            self.x_old = x
        else:
            self._swap()
        ori.advance(z[:r], step)
        if self._wall is not None and not self.noisy:  # apply_wall's wall_stop, inline (every step)
            np.maximum(self.x, self._wall, out=self.x)
        else:
            self.apply_wall(noisy=self.noisy)

    def _compact_extra(self, keep: np.ndarray) -> None:
        self._noise_block = self._velocity = None
        self._allocate(keep.size)
        if self._ring is not None:  # the kernel's history is not kept up to date by ring steps
            self._set_ring(np.take(self._ring, keep, axis=2), self._ring_row)
            return
        self.history = np.take(self.history, keep, axis=1)
        spare = np.empty((2, keep.size))
        spare[0] = self.x_old
        self._bind(np.stack([self.x, self.y]), spare)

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
