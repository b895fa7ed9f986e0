r"""Arrival detection within a time step, the Brownian-bridge correction and walls.

All functions act on the working-set arrays of one step, old position
(index n) and new position (index n + 1), and return the rows that arrived
together with the fraction s in [0, 1] of the step at which they did, so the
arrival time is t_n + s dt.

Target line x = L (optical trap)
    A particle arrived when x_{n+1} >= L; the crossing time is interpolated
    linearly, s = (L - x_n) / (x_{n+1} - x_n).

Brownian bridge (translational noise present)
    Two sub-threshold end points can hide an excursion beyond L.  For a
    Brownian motion with local step variance sigma^2 dt (sigma^2 = twice the
    local x-diffusion constant: 2 D_T for the delayed trap, n(e_x)^2 for the
    closures, 2 D_eff for the coarse-grained model) pinned at x_n and x_{n+1},
    the crossing probability is exp(-2 (L - x_n)(L - x_{n+1}) / (sigma^2 dt)).
    A particle is declared arrived with that probability, at the midpoint of the
    step (s = 1/2; the bias is O(dt)).  Only particles within 8 step standard
    deviations of L are tested (beyond, p < exp(-128)).  The test itself is in
    :meth:`langevin_check.line_target.LineTargetModel.hits` and the kernels.

Capture disk (photon nudging)
    Arrival when the segment from r_n to r_{n+1} meets the disk |r - B| <= R_c;
    s is the first root of |r_n + s (r_{n+1} - r_n) - B| = R_c on [0, 1].

Reflecting wall x = x_min (optional)
    Without translational noise the particle is stopped at the wall,
    x -> max(x, x_min) (the wall absorbs the normal velocity); with noise the
    step is mirrored, x -> 2 x_min - x, the Euler image of a reflected
    diffusion (:func:`~langevin_check.physics.wall_stop`,
    :func:`~langevin_check.physics.wall_mirror`).
"""

from __future__ import annotations

import numpy as np

from .physics import disk_entry, line_fraction

__all__ = ["disk_crossings", "line_crossings"]


def line_crossings(x_old: np.ndarray, x_new: np.ndarray, target: float,
                   active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows with x_new >= target among ``active``, and their crossing fraction s."""
    rows = np.flatnonzero((x_new >= target) & active)
    return rows, np.clip(line_fraction(x_old[rows], x_new[rows], target), 0.0, 1.0)


def disk_crossings(x_old: np.ndarray, y_old: np.ndarray, x_new: np.ndarray, y_new: np.ndarray,
                   centre: tuple[float, float], radius: float,
                   active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose step segment enters the disk |r - centre| <= radius, and the entry fraction."""
    bx, by = centre
    # Cheap pre-selection: only segments starting within radius + step length can hit.
    dx, dy = x_new - x_old, y_new - y_old
    fx, fy = x_old - bx, y_old - by
    near = np.flatnonzero(active & (fx * fx + fy * fy <= (radius + np.sqrt(dx * dx + dy * dy)) ** 2))
    inside, s = disk_entry(x_old[near], y_old[near], x_new[near], y_new[near], bx, by, radius)
    hit = inside | ((s >= 0.0) & (s <= 1.0))
    return near[hit], np.where(inside[hit], 0.0, s[hit])
