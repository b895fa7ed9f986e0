r"""Photon nudging towards the target B = (L, 0).

Paper eqs. ``vectors``, ``alpa``, ``hvectors``, ``velot``, ``1p``:

.. math::

    \dot x = v(\alpha)\cos\phi + \sqrt{2D_T}\,\xi_{T,x},\quad
    \dot y = v(\alpha)\sin\phi + \sqrt{2D_T}\,\xi_{T,y},\quad
    \dot\phi = \sqrt{2 D_R}\,\xi_R,

with v = :func:`~fpe.models.kinematics.nudging_motility` (the formula behind
``params.motility`` and the Fokker--Planck model) at alpha =
:func:`~fpe.models.kinematics.heading_angle`, the angle between the heading
estimate and r_T = (L - x, -y):

* ``orientation="estimated"``: the heading is p = r(t) - r(t - delta), read
  from exact ring buffers of m = delta/dt past positions (x and y);
* ``orientation="true"``: the heading is e = (cos phi, sin phi); this is the
  Markov model :func:`fpe.models.dynamics.photon_nudging_sde` that the
  Fokker--Planck solves use, integrated by Euler--Maruyama.

While |p| = 0 the angle is undefined and the laser gives no boost, v = v0
(f = 0).  This happens at the start: the history is r(t <= 0) = r(0) = (0, 0),
so p(0) = 0; from the first step on, p = r(t) - r(0) is non-zero.

Absorption: the step segment from r_n to r_{n+1} entering the disk of radius
``params.capture_radius`` around B (:func:`~langevin_check.physics.disk_entry`);
the arrival time is interpolated linearly along the segment.  There is no Brownian-bridge correction for the disk (the
paper's case D_T = 0 needs none).

Outer wall: the plane is unbounded (the paper's setting) unless
``params.outer_radius`` is set explicitly; then a particle that ends a step
farther than R_out from B is put back on the circle (D_T = 0: the zero-flux wall
of the Fokker--Planck solve, where the particle slides along the wall until its
heading turns inwards) or mirrored to 2 R_out - rho (D_T > 0).  The
Fokker--Planck solves always need a wall (default 2L + 10 R_c), so compare
against Monte Carlo with ``outer_radius`` given explicitly.
"""

from __future__ import annotations

import numpy as np

from fpe.engine.errors import ParameterError
from fpe.models.parameters import PhotonNudgingParameters

from .config import steps_per_delay
from .first_passage import disk_crossings
from .kernels import compiled
from .orientation import make_orientation
from .physics import free_abp_move, heading_angle, nudging_motility, outer_wall_radius

__all__ = ["NudgedParticles"]


class NudgedParticles:
    """Working set of photon-nudged active particles.

    Parameters
    ----------
    params : PhotonNudgingParameters
        Physical parameters.
    orientation : {"estimated", "true"}
        Heading used by the controller.
    width : int
        Working-set slots.
    dt : float
        Time step (delta); for "estimated", delay/dt must be an integer.
    initial : ndarray, shape (1, P)
        Initial orientation angle of every particle of the group.
    """

    def __init__(self, params: PhotonNudgingParameters, *, orientation: str, width: int, dt: float,
                 initial: np.ndarray) -> None:
        self.params = params
        self.estimated = orientation == "estimated"
        self.dt = dt
        self.initial = initial
        self.rotation = make_orientation("2d", width, params.d_rot, dt)
        self.noisy = params.d_trans > 0.0
        self.noise_rows = 1 + (2 if self.noisy else 0)
        self.noise_amplitude = float(np.sqrt(2.0 * params.d_trans * dt))
        self.x, self.y = np.zeros(width), np.zeros(width)
        self.x_old, self.y_old = np.zeros(width), np.zeros(width)
        self.kernel = None
        if params.outer_boundary != "reflecting":
            raise ParameterError("outer_boundary", params.outer_boundary, "'reflecting' for the Monte Carlo",
                                 "the Langevin nudging simulation has no absorbing outer circle; "
                                 "compare the absorbing case between the (rho, chi) and (x, y, phi) solves")
        self.outer_radius = None if params.outer_radius is None else float(params.outer_radius)
        self.m = steps_per_delay(params.delay, dt) if self.estimated else 1
        self.history_x = np.zeros((self.m, width))
        self.history_y = np.zeros((self.m, width))

    def fresh(self, rows: np.ndarray, particles: np.ndarray) -> None:
        """Start group particles ``particles`` at (0, 0) with the history r(t <= 0) = 0 in slots ``rows``."""
        self.x[rows] = 0.0
        self.y[rows] = 0.0
        self.history_x[:, rows] = 0.0
        self.history_y[:, rows] = 0.0
        self.rotation.fresh(rows, self.initial[:, particles])

    def _heading(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        if not self.estimated:
            return self.rotation.ex, self.rotation.ey
        delayed_x, delayed_y = self.history_x[step % self.m], self.history_y[step % self.m]
        px, py = self.x - delayed_x, self.y - delayed_y
        delayed_x[:] = self.x
        delayed_y[:] = self.y
        return px, py

    def step(self, z: np.ndarray, step: int, table=None) -> None:
        """One Euler--Maruyama step of eq. ``1p``."""
        p = self.params
        hx, hy = self._heading(step)
        speed = nudging_motility(heading_angle(hx, hy, self.x, self.y, p.L), p.v0, p.f0, p.alpha0) * self.dt
        self.x_old, self.y_old = self.x, self.y
        zx, zy = (z[1], z[2]) if self.noisy else (0.0, 0.0)
        self.x, self.y = free_abp_move(self.x, self.y, self.rotation.ex, self.rotation.ey, zx, zy, speed,
                                       self.noise_amplitude)
        self.rotation.advance(z[:1], step)
        if self.outer_radius is not None:
            self._reflect_at_outer_wall()

    def _reflect_at_outer_wall(self) -> None:
        dx, dy = self.x - self.params.L, self.y
        rho = np.sqrt(dx * dx + dy * dy)
        out = np.flatnonzero(rho > self.outer_radius)
        if out.size == 0:
            return
        scale = outer_wall_radius(rho[out], self.outer_radius, self.noisy) / rho[out]
        self.x[out] = self.params.L + dx[out] * scale
        self.y[out] = dy[out] * scale

    def hits(self, step: int, table) -> tuple[np.ndarray, np.ndarray]:
        """Active rows whose last step entered the capture disk, and the entry fraction."""
        p = self.params
        return disk_crossings(self.x_old, self.y_old, self.x, self.y, (p.L, 0.0), p.capture_radius, table.active)

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (x, y)."""
        return self.x, self.y

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Orientation angle phi of the given rows."""
        return self.rotation.angle(rows)

    def compact(self, keep: np.ndarray) -> None:
        """Keep only rows ``keep``."""
        for name in ("x", "y", "x_old", "y_old"):
            setattr(self, name, getattr(self, name)[keep])
        self.history_x = np.take(self.history_x, keep, axis=1)
        self.history_y = np.take(self.history_y, keep, axis=1)
        self.rotation.compact(keep)

    def numba_kernel(self):
        """The compiled step loop bound to this working set (see :mod:`langevin_check.kernels`)."""

        kernel = compiled()["nudging"]
        p = self.params

        def run(table, z, states, k0, k1, max_steps):
            ori = self.rotation
            k, status, finished = kernel(
                self.x, self.y, self.history_x, self.history_y, ori.phi, ori.ex, ori.ey, self.initial,
                ori.fast, ori.kick, self.estimated, p.L, p.v0, p.f0, p.alpha0, p.capture_radius,
                -1.0 if self.outer_radius is None else self.outer_radius, self.noise_amplitude, self.noisy,
                self.dt, table.pid, table.birth, table.active, table.next_pid, table.end_pid,
                table.active_count, table.counts, table.widths, table.arrival, z, states, k0, k1, max_steps)
            table.remaining -= finished
            return k, status

        return run
