r"""Photon nudging towards the target B = (L, 0).

Paper eqs. ``vectors``, ``alpa``, ``hvectors``, ``velot``, ``1p``:

.. math::

    \dot x = v(\alpha)\cos\phi + \sqrt{2D_T}\,\xi_{T,x},\quad
    \dot y = v(\alpha)\sin\phi + \sqrt{2D_T}\,\xi_{T,y},\quad
    \dot\phi = \sqrt{2 D_R}\,\xi_R,

with v = ``params.motility(alpha)`` and alpha the angle between the heading
estimate and r_T = (L - x, -y):

* ``orientation="estimated"``: the heading is p = r(t) - r(t - delta), read
  from exact ring buffers of m = delta/dt past positions (x and y);
* ``orientation="true"``: the heading is e = (cos phi, sin phi).

While |p| = 0 the angle is undefined and the laser gives no boost, v = v0
(f = 0).  This happens at the start: the history is r(t <= 0) = r(0) = (0, 0),
so p(0) = 0; from the first step on, p = r(t) - r(0) is non-zero.

Absorption: the step segment from r_n to r_{n+1} entering the disk of radius
``params.capture_radius`` around B; the arrival time is interpolated linearly
along the segment.  There is no Brownian-bridge correction for the disk (the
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

from fpe.errors import ParameterError
from fpe.models.parameters import PhotonNudgingParameters

from .config import steps_per_delay
from .first_passage import disk_crossings
from .orientation import make_orientation
from .streams import NormalBlocks

__all__ = ["NudgedParticles"]


class NudgedParticles:
    """Working set of photon-nudged active particles.

    Parameters
    ----------
    params : PhotonNudgingParameters
        Physical parameters.
    orientation : {"estimated", "true"}
        Heading used by the controller.
    n : int
        Number of particles.
    dt : float
        Time step (delta); for "estimated", delay/dt must be an integer.
    rng : numpy.random.Generator
        The chunk's random stream.
    phi0 : float or None
        Initial orientation angle, None = uniform.
    """

    def __init__(self, params: PhotonNudgingParameters, *, orientation: str, n: int, dt: float,
                 rng: np.random.Generator, phi0: float | None) -> None:
        self.params = params
        self.estimated = orientation == "estimated"
        self.n = n
        self.dt = dt
        self.rotation = make_orientation(rng, n, "2d", params.d_rot, dt, phi0)
        self.noisy = params.d_trans > 0.0
        self.noise = NormalBlocks(rng, 1 + (2 if self.noisy else 0), n)
        self.noise_amplitude = np.sqrt(2.0 * params.d_trans * dt)
        self.x, self.y = np.zeros(n), np.zeros(n)
        self.x_old, self.y_old = np.zeros(n), np.zeros(n)
        self.active = np.ones(n, dtype=bool)
        self.clipped_steps = 0
        self.breakdown_steps = 0
        if params.outer_boundary != "reflecting":
            raise ParameterError("outer_boundary", params.outer_boundary, "'reflecting' for the Monte Carlo",
                                 "the Langevin nudging simulation has no absorbing outer circle; "
                                 "compare the absorbing case between the (rho, chi) and (x, y, phi) solves")
        self.outer_radius = None if params.outer_radius is None else float(params.outer_radius)
        if self.estimated:
            self.m = steps_per_delay(params.delay, dt)
            self.history_x = np.zeros((self.m, n))
            self.history_y = np.zeros((self.m, n))
            self.slot = 0

    def _heading(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.estimated:
            return self.rotation.ex, self.rotation.ey
        delayed_x, delayed_y = self.history_x[self.slot], self.history_y[self.slot]
        px, py = self.x - delayed_x, self.y - delayed_y
        delayed_x[:] = self.x
        delayed_y[:] = self.y
        self.slot = (self.slot + 1) % self.m
        return px, py

    def motility(self) -> np.ndarray:
        """v(alpha) of eq. ``velot`` for the current state (v0 where alpha is undefined)."""
        hx, hy = self._heading()
        tx, ty = self.params.L - self.x, -self.y
        norm = np.sqrt((hx * hx + hy * hy) * (tx * tx + ty * ty))
        defined = norm > 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            cosine = np.where(defined, (hx * tx + hy * ty) / np.where(defined, norm, 1.0), -1.0)
        # alpha = pi where the heading is undefined: motility() then gives no boost.
        alpha = np.arccos(np.clip(cosine, -1.0, 1.0))
        return self.params.motility(alpha)

    def step(self) -> None:
        """One Euler--Maruyama step of eq. ``1p``."""
        z = self.noise.draw()
        speed = self.motility() * self.dt
        np.copyto(self.x_old, self.x)
        np.copyto(self.y_old, self.y)
        self.x += speed * self.rotation.ex
        self.y += speed * self.rotation.ey
        if self.noisy:
            self.x += self.noise_amplitude * z[1]
            self.y += self.noise_amplitude * z[2]
        self.rotation.advance(z[:1])
        if self.outer_radius is not None:
            self._reflect_at_outer_wall()

    def _reflect_at_outer_wall(self) -> None:
        dx, dy = self.x - self.params.L, self.y
        rho = np.sqrt(dx * dx + dy * dy)
        out = rho > self.outer_radius
        if not np.any(out):
            return
        target = 2.0 * self.outer_radius - rho[out] if self.noisy else np.full(int(out.sum()), self.outer_radius)
        scale = np.maximum(target, 0.0) / rho[out]
        self.x[out] = self.params.L + dx[out] * scale
        self.y[out] = dy[out] * scale

    def arrivals(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows whose last step entered the capture disk, and the entry fraction."""
        return disk_crossings(self.x_old, self.y_old, self.x, self.y, (self.params.L, 0.0),
                              self.params.capture_radius, self.active)

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (x, y)."""
        return self.x, self.y

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Orientation angle phi of the given rows."""
        return self.rotation.angle(rows)

    def compact(self, keep: np.ndarray) -> None:
        """Keep only rows ``keep``."""
        self.n = keep.size
        for name in ("x", "y", "x_old", "y_old", "active"):
            setattr(self, name, getattr(self, name)[keep])
        if self.estimated:
            self.history_x = np.ascontiguousarray(self.history_x[:, keep])
            self.history_y = np.ascontiguousarray(self.history_y[:, keep])
        self.rotation.compact(keep)
        self.noise.resize(keep.size)
