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
    deviations of L are tested (beyond, p < exp(-128)).

Capture disk (photon nudging)
    Arrival when the segment from r_n to r_{n+1} meets the disk |r - B| <= R_c;
    s is the first root of |r_n + s (r_{n+1} - r_n) - B| = R_c on [0, 1].

Reflecting wall x = x_min (optional)
    Without translational noise the particle is stopped at the wall,
    x -> max(x, x_min) (the wall absorbs the normal velocity); with noise the
    step is mirrored, x -> 2 x_min - x, the Euler image of a reflected
    diffusion.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bridge_crossings", "disk_crossings", "line_crossings", "reflect_at_wall"]

_BRIDGE_REACH = 8.0


def line_crossings(x_old: np.ndarray, x_new: np.ndarray, target: float,
                   active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows with x_new >= target among ``active``, and their crossing fraction s."""
    rows = np.flatnonzero((x_new >= target) & active)
    if rows.size == 0:
        return rows, np.empty(0)
    start, end = x_old[rows], x_new[rows]
    jump = end - start
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(jump > 0.0, (target - start) / np.where(jump > 0.0, jump, 1.0), 0.0)
    return rows, np.clip(s, 0.0, 1.0)


def bridge_crossings(rng: np.random.Generator, x_old: np.ndarray, x_new: np.ndarray,
                     target: float, step_variance: float | np.ndarray,
                     candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose Brownian bridge between two sub-target points crossed ``target``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Stream for the acceptance uniforms.
    x_old, x_new : ndarray, shape (n,)
        Positions at the start and end of the step (both < target).
    target : float
        Target line position L (sigma).
    step_variance : float or ndarray
        sigma^2 dt, the variance of the x increment over the step (sigma^2).
    candidates : ndarray of bool, shape (n,)
        Rows still in the race (active and not crossed at the end point).

    Returns
    -------
    rows : ndarray of int
    fraction : ndarray of float
        1/2 for each row (midpoint of the step).
    """
    variance = np.broadcast_to(np.asarray(step_variance, dtype=float), x_new.shape)
    reach = target - _BRIDGE_REACH * np.sqrt(np.max(variance)) if variance.size else target
    near = np.flatnonzero(candidates & (x_new > reach) & (x_old > reach))
    if near.size == 0:
        return near, np.empty(0)
    var = variance[near]
    gap = (target - x_old[near]) * (target - x_new[near])
    with np.errstate(under="ignore", divide="ignore"):
        probability = np.where(var > 0.0, np.exp(-2.0 * gap / np.where(var > 0.0, var, 1.0)), 0.0)
    hit = rng.random(near.size) < probability
    rows = near[hit]
    return rows, np.full(rows.size, 0.5)


def disk_crossings(x_old: np.ndarray, y_old: np.ndarray, x_new: np.ndarray, y_new: np.ndarray,
                   centre: tuple[float, float], radius: float,
                   active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose step segment enters the disk |r - centre| <= radius, and the entry fraction."""
    bx, by = centre
    # Cheap pre-selection: only segments ending within radius + step length can hit.
    dx, dy = x_new - x_old, y_new - y_old
    fx, fy = x_old - bx, y_old - by
    step2 = dx * dx + dy * dy
    near = np.flatnonzero(active & (fx * fx + fy * fy <= (radius + np.sqrt(step2)) ** 2))
    if near.size == 0:
        return near, np.empty(0)
    a = step2[near]
    b = 2.0 * (fx[near] * dx[near] + fy[near] * dy[near])
    c = fx[near] ** 2 + fy[near] ** 2 - radius**2
    disc = b * b - 4.0 * a * c
    inside_now = c <= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * np.where(a > 0.0, a, 1.0))
    enters = (disc >= 0.0) & (a > 0.0) & (root >= 0.0) & (root <= 1.0)
    hit = inside_now | enters
    fraction = np.where(inside_now, 0.0, root)
    return near[hit], np.clip(fraction[hit], 0.0, 1.0)


def reflect_at_wall(x: np.ndarray, x_min: float, *, noisy: bool) -> None:
    """Apply the reflecting wall at x_min in place (mirror if ``noisy`` else stop)."""
    below = x < x_min
    if below.any():
        if noisy:
            x[below] = 2.0 * x_min - x[below]
        else:
            np.maximum(x, x_min, out=x)
