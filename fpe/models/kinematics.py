r"""Plain-arithmetic formulas shared by the Fokker--Planck models and the Monte Carlo kernels.

Every function here is written once and used by both solvers: the
Fokker--Planck models (:mod:`fpe.models.dynamics`, :mod:`fpe.models.parameters`)
call it on arrays of cell faces, the numpy Monte Carlo on arrays of particles,
and the compiled Monte Carlo (:mod:`langevin_check.kernels`) compiles the
*same* Python function with ``numba.njit`` and calls it per particle.  So the
bodies use only arithmetic and ``np.sqrt``/``np.arccos``/``np.maximum``/
``np.minimum`` (numba-compatible, valid on scalars and arrays), and they import
nothing from the package (:mod:`fpe.models.parameters` imports this module).

Units: lengths sigma, times delta, angles rad.
"""

from __future__ import annotations

import numpy as np

__all__ = ["heading_angle", "nudging_motility", "trap_push"]

_TINY = 1e-300


def trap_push(ey, y, v0, eta0):
    r"""The y-force of the co-moving trap, v0 e_y - eta0 y (eqs. ``bl``, ``fl``; sigma/delta).

    The laser intensity factor multiplies it (I (v0 e_y - eta0 y)); the closures'
    intensity-noise term multiplies it too.
    """
    return v0 * ey - eta0 * y


def nudging_motility(alpha, v0, f0, alpha0):
    """Motility v(alpha) = v0 (1 + f0 max(alpha0 - alpha, 0) / alpha0) of eq. ``velot`` (alpha in rad).

    Continuous at alpha0 (the boost f0 (alpha0 - alpha)/alpha0 vanishes there); only its slope jumps.
    """
    return v0 * (1.0 + f0 * np.maximum(alpha0 - alpha, 0.0) / alpha0)


def heading_angle(hx, hy, x, y, target_x):
    r"""Angle alpha (rad, in [0, pi]) between the heading h and r_T = (L - x, -y), eq. ``alpa``.

    Where |h| |r_T| = 0 the angle is undefined; it is set to pi, where the
    laser gives no boost (:func:`nudging_motility` = v0).
    """
    tx = target_x - x
    ty = -y
    norm = np.sqrt((hx * hx + hy * hy) * (tx * tx + ty * ty))
    # Where norm = 0 the dot product is 0 too, so the first term is 0 and cos alpha = -1.
    cosine = (hx * tx + hy * ty) / np.maximum(norm, _TINY) - (norm <= 0.0) * 1.0
    return np.arccos(np.minimum(np.maximum(cosine, -1.0), 1.0))
