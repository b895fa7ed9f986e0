r"""Photon nudging with the *estimated* orientation as a Markov closure: the lag-averaged motility.

The paper's controller (eqs. ``vectors``, ``alpa``, ``velot``, ``1p``) reads the
heading from the displacement p = r(t) - r(t - delta), not from the true
orientation e(t).  With D_T = 0 and a speed v that changes little over one
delay,

.. math::

    \mathbf p(t) = \int_0^\delta v(t-s)\,\mathbf e(\phi(t) - B(s))\,ds,
    \qquad B(s) = \phi(t) - \phi(t-s),

and the angle of p measured from e(t) is, to first order in the turning,

.. math::

    \varepsilon(t) = -\frac1\delta\int_0^\delta B(s)\,ds .

For free rotational diffusion the backward increments B(s) are a Brownian
motion with Var B(s) = 2 D_R s, independent of the present angle phi(t)
(phi is uniform on the circle and its increments are independent of it).  The
closure also takes them independent of the present position (rho, chi), which
depends on the window only through the speed history.  So epsilon is Gaussian
with mean 0 and

.. math::

    s_\varepsilon^2 = \frac{2D_R}{\delta^2}\int_0^\delta\!\!\int_0^\delta \min(s, u)\,ds\,du
    = \frac{2}{3} D_R \delta .

The controller sees the angle alpha_est = |chi + epsilon| (chi the true angle
between e and the direction to the target) where the true-orientation model
sees |chi|.  epsilon decorrelates in about one delay, fast compared with the
rotation time tau_R and the capture time (though not with the turning of the
target direction, v sin(chi) / rho, next to the capture disk: rho / v is about
1.25 delta at rho = 1 with the full boost), so the closure replaces the motility
by its average over epsilon (the averaging principle):

.. math::

    \bar v(\chi) = \mathbb E\,v(|\chi + \varepsilon|)
    = v_0\Big[1 + \frac{f_0}{\alpha_0}\sum_k \big(G(\chi_k + \alpha_0) - 2G(\chi_k) + G(\chi_k - \alpha_0)\big)\Big],

with chi_k = chi + 2 pi k, G(x) = x Phi(x/s) + s varphi(x/s) the Gaussian
average of the ramp max(x, 0) (Phi, varphi the standard normal distribution
and density), because the tent max(alpha0 - |a|, 0) is R(a + alpha0) -
2 R(a) + R(a - alpha0) in ramps R.  The particle still moves along its true
heading; only the speed is averaged.  Nothing in it is fitted: s^2 = 2 D_R
delta / 3 follows from the window.

What it leaves out, and so where to expect it to fail: the speed weighting of
the window (v(t - s) varies with the estimated angle inside it), the
correlation of epsilon with the rotational noise that follows (epsilon(t)
jumps opposite to each increment of phi), the fluctuation of the speed about
its average (an extra diffusion along e of order Var(v) delta), and the
small-angle approximation (s^2 = 0.10 at delta/tau_R = 1/6.5).  Its measured
error against the delayed Monte Carlo is in docs/validation.md.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["heading_lag_variance", "lag_averaged_motility"]

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
#: Periodic images of the tent kept in the average: |k| <= this.  The first dropped images (|k| = 3)
#: are at least 6 pi - 2 pi = 4 pi away from any alpha in [0, pi]; their Gaussian weight
#: exp(-(4 pi)^2 / (2 s^2)) is below 1e-12 up to s = 1.7 rad (delta / tau_R = 4.5) and below 1e-300
#: for s < 0.5 rad.
_IMAGES = 2


def heading_lag_variance(d_rot: float, delay: float) -> float:
    r"""Variance s^2 = 2 D_R delta / 3 of the angle between p = r(t) - r(t - delta) and e(t) (rad^2).

    Parameters
    ----------
    d_rot : float
        Rotational diffusion constant D_R (1/delta).
    delay : float
        Feedback delay delta (delta).
    """
    return 2.0 * d_rot * delay / 3.0


def _smoothed_ramp(x: Any, s: float) -> Any:
    """E max(x + epsilon, 0) for epsilon ~ N(0, s^2): x Phi(x/s) + s varphi(x/s)."""
    from scipy.special import ndtr  # lazy: scipy.special takes 0.24 s to import, half of a Monte Carlo worker's start

    z = x / s
    # Far from the kinks (periodic images, tiny s) the density term is below the smallest double; 0 is
    # then the correctly rounded value, so underflow is not an error here.
    with np.errstate(under="ignore"):
        return x * ndtr(z) + s * _INV_SQRT_2PI * np.exp(-0.5 * z * z)


def lag_averaged_motility(alpha: Any, v0: float, f0: float, alpha0: float, lag_variance: float) -> Any:
    r"""Motility of eq. ``velot`` averaged over a Gaussian heading error: E v(|alpha + epsilon|).

    Parameters
    ----------
    alpha : array_like
        True angle between the heading and the direction to the target (rad, in [0, pi]).
    v0 : float
        Base motility (sigma/delta).
    f0 : float
        Motility boost below the cut-off angle.
    alpha0 : float
        Cut-off angle (rad).
    lag_variance : float
        Variance s^2 of the heading error epsilon (rad^2), :func:`heading_lag_variance`;
        0 gives the true-orientation motility v0 (1 + f0 max(alpha0 - alpha, 0) / alpha0).

    Returns
    -------
    ndarray
        The averaged motility (sigma/delta), same shape as ``alpha``; it lies in [v0, v0 (1 + f0)].
    """
    a = np.asarray(alpha, dtype=float)
    if lag_variance <= 0.0:
        return v0 * (1.0 + f0 * np.maximum(alpha0 - np.abs(a), 0.0) / alpha0)
    s = math.sqrt(lag_variance)
    tent = np.zeros_like(a)
    for k in range(-_IMAGES, _IMAGES + 1):
        c = a + 2.0 * math.pi * k
        tent = tent + _smoothed_ramp(c + alpha0, s) - 2.0 * _smoothed_ramp(c, s) + _smoothed_ramp(c - alpha0, s)
    # A boost below the smallest double (far from the cone, tiny f0) rounds to 0, as it should.
    with np.errstate(under="ignore"):
        return v0 * (1.0 + f0 * np.clip(tent, 0.0, alpha0) / alpha0)
