r"""Per-step physics of every Monte Carlo dynamics, written once for both backends.

Each function here is plain arithmetic plus ``np.sqrt``/``np.cos``/``np.sin``/
``np.exp``/``np.arccos``/``np.maximum``/``np.minimum``, so it works unchanged on
scalars and on arrays:

* the numpy backend (:mod:`langevin_check.delayed`, :mod:`~langevin_check.nudging`,
  :mod:`~langevin_check.markov`) calls it on the whole working set;
* the compiled backend (:mod:`langevin_check.kernels`) compiles the *same*
  Python function with ``numba.njit`` and calls it per particle.

The formulas that the Fokker--Planck models share (the nudging motility and
heading angle, the trap's y-force) live in :mod:`fpe.models.kinematics` and
are re-exported here.  Control flow (which rows a wall or an arrival applies
to) stays with the caller; the formulas do not.  The functions do not call each other, so that
each compiles on its own.  Because the two backends evaluate the same
expressions in the same order, +, -, *, / and sqrt agree bit for bit;
``cos``/``sin`` agree on x86-64 glibc (numpy calls libm for float64), while
numpy's AVX-512 ``exp``/``arccos`` may differ from libm in the last bit (see
``docs/langevin_check.md``).

Units: lengths sigma, times delta; ``*_dt`` arguments are already multiplied
by the time step.
"""

from __future__ import annotations

import numpy as np

# Written once in the physics layer, used there by the Fokker--Planck models; re-exported
# here so that the kernels compile them with the other formulas.
from fpe.models.kinematics import heading_angle, nudging_motility

__all__ = [
    "BRIDGE_REACH",
    "bridge_probability",
    "bridge_uniform",
    "coarse_grained_move",
    "delayed_trap_move",
    "disk_entry",
    "free_abp_move",
    "heading_angle",
    "line_fraction",
    "nudging_motility",
    "outer_wall_radius",
    "rotate_disk",
    "rotate_sphere",
    "small_angle_cos_sin",
    "trap_intensity",
    "wall_mirror",
    "wall_stop",
]

#: Bridge test only within this many step standard deviations of the line (beyond, p < exp(-128)).
BRIDGE_REACH = 8.0

_TINY = 1e-300
# splitmix64 constants (Steele, Lea & Flood 2014): a counter-based 64-bit mixer.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


def trap_intensity(lag, beta):
    """Laser intensity factor I = 1 + beta (x(t) - x(t - delta)) of eq. ``bl`` (before clipping)."""
    return 1.0 + beta * lag


def delayed_trap_move(x, y, lag, intensity, ex, ey, zx, zy, v0_dt, eta0_dt, amplitude):
    r"""Euler--Maruyama step of eq. ``bl``/``bio1``: new (x, y).

    x += I (v0 e_x - eta0 Dx) dt + sqrt(2 D_T dt) z_x,  y += I (v0 e_y - eta0 y) dt + sqrt(2 D_T dt) z_y,
    with ``lag`` = Dx = x(t) - x(t - delta) and ``intensity`` = I already clipped.
    """
    return (x + intensity * (v0_dt * ex - eta0_dt * lag) + amplitude * zx,
            y + intensity * (v0_dt * ey - eta0_dt * y) + amplitude * zy)


def coarse_grained_move(x, y, zx, zy, drift_dt, eta0_dt, amplitude):
    """Step of eq. ``flf``: x += V dt + sqrt(2 D_eff dt) z_x, y += -eta0 y dt + sqrt(2 D_eff dt) z_y."""
    return x + drift_dt + amplitude * zx, y + (-eta0_dt * y) + amplitude * zy


def free_abp_move(x, y, ex, ey, zx, zy, v0_dt, amplitude):
    """Step of eq. ``1``: r += v0 e dt + sqrt(2 D_T dt) z."""
    return x + v0_dt * ex + amplitude * zx, y + v0_dt * ey + amplitude * zy


def rotate_disk(ex, ey, a):
    r"""Rotate e = (e_x, e_y) by the small angle ``a`` (rad) with cos a ~ 1 - a^2/2 + a^4/24, sin a ~ a - a^3/6.

    The angle errs by O(a^5/120) per step; callers resynchronise e from phi
    periodically and use exact cos/sin for kicks above 0.05 rad
    (:class:`langevin_check.orientation.DiskOrientation`).
    """
    a2 = a * a
    c = 1.0 + a2 * (a2 * (1.0 / 24.0) - 0.5)
    s = a * (1.0 - a2 * (1.0 / 6.0))
    return ex * c - ey * s, ey * c + ex * s


def small_angle_cos_sin(a):
    """The factors (cos a ~ 1 - a^2/2 + a^4/24, sin a ~ a - a^3/6) of :func:`rotate_disk`, same operations.

    The numpy backend evaluates them for a whole block of steps at once and then
    rotates with e' = (e_x c - e_y s, e_y c + e_x s), bit for bit what
    :func:`rotate_disk` gives.
    """
    a2 = a * a
    return 1.0 + a2 * (a2 * (1.0 / 24.0) - 0.5), a * (1.0 - a2 * (1.0 / 6.0))


def rotate_sphere(ex, ey, ez, wx, wy, wz):
    r"""Rotate the unit vector e by the rotation vector w (Rodrigues' formula), eq. ``eq:3D``.

    e' = e cos t + (w x e) sin(t)/t + w (w.e)(1 - cos t)/t^2 with t = |w|; keeps |e| = 1 to round-off.
    """
    theta2 = wx * wx + wy * wy + wz * wz
    theta = np.sqrt(theta2)
    cos_t = np.cos(theta)
    # theta > 0 with probability one; the floors only guard the divisions.
    sin_over = np.sin(theta) / np.maximum(theta, _TINY)
    dot_term = (wx * ex + wy * ey + wz * ez) * ((1.0 - cos_t) / np.maximum(theta2, _TINY))
    return (ex * cos_t + (wy * ez - wz * ey) * sin_over + wx * dot_term,
            ey * cos_t + (wz * ex - wx * ez) * sin_over + wy * dot_term,
            ez * cos_t + (wx * ey - wy * ex) * sin_over + wz * dot_term)


def wall_mirror(x, x_min):
    """Reflecting wall with translational noise: x -> 2 x_min - x below the wall, x unchanged above."""
    return x + 2.0 * np.maximum(x_min - x, 0.0)


def wall_stop(x, x_min):
    """Wall without translational noise: x -> max(x, x_min) (the wall absorbs the normal velocity)."""
    return np.maximum(x, x_min)


def line_fraction(x_old, x_new, target):
    """Fraction s in (0, 1] of the step at which x crossed ``target`` (x_old < target <= x_new)."""
    return np.minimum((target - x_old) / (x_new - x_old), 1.0)


def bridge_probability(x_old, x_new, target, variance):
    r"""Probability exp(-2 (L - x_n)(L - x_{n+1}) / (s^2 dt)) that a Brownian bridge crossed L.

    ``variance`` = s^2 dt > 0, the variance of the x increment over the step.
    """
    return np.exp(-2.0 * (target - x_old) * (target - x_new) / variance)


def bridge_uniform(key, particle, age):
    """Uniform in [0, 1) that depends only on (key, particle, age): a counter-based stream.

    The Brownian-bridge acceptance draws from this instead of a sequential
    generator, so its value cannot depend on the order in which a backend
    visits the particles.  ``key`` is the chunk's 64-bit key, ``particle`` the
    particle's index in its chunk and ``age`` its step count (all uint64).
    Two rounds of the splitmix64 finaliser; the numpy backend calls it on
    uint64 arrays (whose overflow wraps silently, as intended).
    """
    z = key + particle * _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = (z ^ (z >> _S31)) + age * _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) * (1.0 / 9007199254740992.0)


def disk_entry(x_old, y_old, x_new, y_new, centre_x, centre_y, radius):
    r"""First fraction s of the segment r_n -> r_{n+1} on the circle |r - B| = R_c.

    Returns ``(inside_now, s)``: ``inside_now`` where r_n is already in the
    disk; otherwise the segment entered the disk iff 0 <= s <= 1 (s = -1 where
    the line misses the circle or the step is zero).
    """
    dx = x_new - x_old
    dy = y_new - y_old
    fx = x_old - centre_x
    fy = y_old - centre_y
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    c = fx * fx + fy * fy - radius * radius
    disc = b * b - 4.0 * a * c
    root = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * np.maximum(a, _TINY))
    misses = (disc < 0.0) | (a <= 0.0)
    return c <= 0.0, root - misses * (root + 1.0)


def outer_wall_radius(rho, outer_radius, noisy):
    """Distance from B after the outer wall: 2 R_out - rho (mirror, D_T > 0) or R_out (slide, D_T = 0)."""
    return np.maximum(2.0 * outer_radius - rho, 0.0) if noisy else outer_radius + 0.0 * rho
