r"""First-order correction of the delayed trap's x-velocity for rotational diffusion during the window.

Given the present orientation e = e_x(t), the delayed x-velocity of eq. ``bl`` / ``bio1``
(D_T = 0, intensity clipped at 0),

.. math::  \dot x(t) = F(e_x(t), \Delta(t)),\qquad \Delta(t) = \int_0^\infty K(s)\,\dot x(t - s)\,ds,

depends on the orientation's past.  For the paper's window K = 1 on [0, delta] (box); the
one-state memory of :mod:`fpe.models.delayed_closure` has K(s) = 2 e^{-2s/delta}
(exponential).  With the orientation frozen the velocity sits at the self-consistent
fixed point g(e) = F(e, delta g(e)).  Conditioned on the present, the stationary past
orientation is the same diffusion run backwards (the uniform orientation is reversible):

.. math::  e(t - s) = e + \mu s + \sigma B(s) + \dots,\qquad \sigma^2 = 2 D_R (1 - e^2),\quad
           \mu = -D_R e\ (2d),\ \ -2 D_R e\ (3d),

B a standard Brownian motion.  Expanding F around (e, delta g) to second order in the
deviation (F is linear in e, so F_ee = 0), the first-order velocity v_1 and the mean
m_2 = E[v_2] of the second-order one solve the linear delay equations

.. math::  v_1 = F_e \sigma B + F_\Delta\,(K \star v_1),\qquad
           m_2 = F_\Delta\,(K \star m_2) + F_e \mu s + \tfrac12 F_{\Delta\Delta} E[D_1^2]
                 + F_{e\Delta}\,\sigma\,E[B\,D_1],

with D_1 = K ⋆ v_1 the first-order window displacement and ⋆ the convolution into the
past.  The conditional mean velocity is g(e) + m_2(t) + O((D_R tau_mem)^2), tau_mem the
memory time of the linearised loop.  The equations are discretised on a past of
``memory_delays`` delays (doubled until m_2 no longer changes) with ``steps_per_delay``
steps per delay (trapezoid weights); deviations before that start are dropped.

The expansion parameter is D_R tau_mem, not D_R delta: with the box window the loop
rings with period ~delta and, at large beta delta v0 (the feedback gain f_w = dF/dDelta
of forward orientations is about -8 at beta = 10, -18 at beta = 20), is weakly damped:
at beta = 20 the correction needs 320 delays of past to converge, and the shape correction
m_2(box) - m_2(exponential) is largest (up to 2.5 sigma/delta at tau_R = 6.5) at the
orientations where the damping is weakest.

:func:`window_shape_correction` returns m_2(box) - m_2(exponential): the first-order
effect of the window's *shape*.  Added to the exactly solved one-state memory it gives
a velocity law that is exact to first order in D_R for the box window, while the
parts of the expansion common to both kernels (the slow linear loop of sideways
orientations, where the expansion itself is poor) cancel.

Convergence (tau_R = 6.5, 2d, mean over 32 orientations): 20 -> 40 steps per delay change
the mean window-shape correction by 6e-5 (beta = 2.5) to 6e-4 sigma/delta (beta = 10; 4e-4 at
beta = 20, where single orientations move by up to 0.015 sigma/delta), i.e. <= 0.03 % of the
mean velocity.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from fpe.engine.checks import require_positive_int
from fpe.engine.errors import ConvergenceError, ParameterError
from fpe.models.closures import closure_law
from fpe.models.parameters import OpticalTrapParameters

__all__ = ["KERNELS", "first_order_velocity_correction", "window_shape_correction"]

FloatArray = NDArray[np.float64]

#: Window kernels: the paper's box on [0, delta] and the one-state memory's 2 exp(-2 s / delta).
KERNELS = ("box", "exponential")
#: Steps per delay, and the first length of the discretised past in delays (module docstring).
DEFAULT_STEPS_PER_DELAY = 20
DEFAULT_MEMORY_DELAYS = 40.0
#: The past doubles until m_2 changes by less than this (sigma/delta), up to MAX_MEMORY_DELAYS delays.
MEMORY_TOLERANCE = 1e-6
MAX_MEMORY_DELAYS = 5120.0


def _kernel_series(kernel: str, h: float, delay: float) -> tuple[FloatArray, FloatArray]:
    """W as a ratio of polynomials in the lag shift z: (numerator, denominator) coefficients.

    W is the lower-triangular Toeplitz matrix of the trapezoid rule, (W v)_k ~ int K(s) v(t_k - s) ds
    with step h; a lower-triangular Toeplitz matrix is a power series in z truncated at n terms.
    Box: h (1/2 + z + ... + z^(m-1) + z^m / 2), m = delta / h.  Exponential, h K(j h) with
    K(s) = 2 e^(-2 s / delta) (weight delta): c (1/2 + q z + q^2 z^2 + ...) = (c / 2)(1 + q z) / (1 - q z),
    c = 2 h, q = e^(-2 h / delta).
    """
    if kernel == "box":
        m = round(delay / h)
        weights = np.full(m + 1, h)
        weights[[0, m]] *= 0.5
        return weights, np.ones(1)
    c, q = 2.0 * h, float(np.exp(-2.0 * h / delay))
    return 0.5 * c * np.array([1.0, q]), np.array([1.0, -q])


def _one_orientation(params: OpticalTrapParameters, e: float, g: float, kernel: tuple[FloatArray, FloatArray],
                     h: float, n: int) -> float:
    """m_2 at the present for orientation e with fixed-point velocity g, on n steps of past (module docstring).

    Every matrix here is lower-triangular Toeplitz (it depends on the lag only), i.e. a power
    series: L = I - f_w W = (a - f_w b) / a for W = b / a, so L^-1 and G = L^-1 W are recursive
    filters, and the moments of D_1 = f_e sigma G B follow from prefix sums.  Cost and memory O(n).
    """
    p = params
    window = p.delay * g
    intensity = 1.0 + p.beta * window
    if intensity <= 0.0:  # clipped: F vanishes around the fixed point, and so do its derivatives
        return 0.0
    f_e = p.v0 * intensity
    f_w = p.beta * (p.v0 * e - p.eta0 * window) - p.eta0 * intensity
    f_ew = p.v0 * p.beta
    f_ww = -2.0 * p.beta * p.eta0
    rate = 1.0 if p.rotation == "2d" else 2.0
    sigma2 = 2.0 * p.d_rot * max(1.0 - e * e, 0.0)
    mu = -rate * p.d_rot * e
    numerator, denominator = kernel
    loop = np.zeros(max(numerator.size, denominator.size))
    loop[:denominator.size] += denominator
    loop[:numerator.size] -= f_w * numerator
    impulse = np.zeros(n)
    impulse[0] = 1.0
    response = lfilter(denominator, loop, impulse)  # first column of L^-1
    green = lfilter(numerator, loop, impulse)  # first column of G = L^-1 W
    # Index k = 0 is the far past, n - 1 the present; B_k = B(s_k), s_k = (n - 1 - k) h, so that
    # Cov(B_i, B_j) = h (U U^T)_ij with U_il = 1 for i <= l < n - 1.  Row k of G U is
    # Gamma_k - Gamma_m for m = k - 1 ... 0 (Gamma the prefix sums of G's column), then Gamma_k in
    # the n - 1 - k columns l >= k: its squares sum to (n - 1) Gamma_k^2 - 2 Gamma_k P1_k + P2_k
    # with P1_k, P2_k the sums of Gamma_m, Gamma_m^2 over m < k.
    gamma = np.cumsum(green)
    before = np.concatenate([[0.0], gamma[:-1]])
    p1, p2 = np.cumsum(before), np.cumsum(before**2)
    k = np.arange(n)
    row_sq = (n - 1) * gamma**2 - 2.0 * gamma * p1 + p2
    row_upper = (n - 1 - k) * gamma  # the sum over l >= k of row k of G U
    mean_d1_sq = f_e**2 * sigma2 * h * row_sq
    mean_b_d1 = f_e * h * row_upper
    past = h * (n - 1 - k)
    source = f_e * mu * past + 0.5 * f_ww * mean_d1_sq + f_ew * sigma2 * mean_b_d1
    return float(np.dot(response[::-1], source))  # the present's row of L^-1 applied to the source


def first_order_velocity_correction(params: OpticalTrapParameters, e_x: ArrayLike, *, kernel: str = "box",
                                    steps_per_delay: int = DEFAULT_STEPS_PER_DELAY,
                                    memory_delays: float = DEFAULT_MEMORY_DELAYS,
                                    memory_tolerance: float = MEMORY_TOLERANCE) -> FloatArray:
    """m_2(e): the first-order (in D_R) change of the stationary conditional x-velocity, sigma/delta.

    The discretised past starts at ``memory_delays`` delays and doubles until doubling it
    once more changes no m_2 by more than ``memory_tolerance`` (sigma/delta): at large beta
    the linearised loop rings with period ~delta and decays slowly (beta = 20: 320 delays).

    Parameters
    ----------
    params : OpticalTrapParameters
        Model parameters (``d_trans`` must be 0; 2d or 3d rotation).
    e_x : array_like
        Present orientations e_x = cos(phi) (2d) or u (3d), in [-1, 1].
    kernel : {"box", "exponential"}
        Window kernel K (module docstring).
    steps_per_delay : int
        Time steps per delay of the discretised linear response (>= 4).
    memory_delays : float
        Initial length of the discretised past, in delays (>= 2).
    memory_tolerance : float
        Accepted change of m_2 when the past doubles (sigma/delta, > 0).

    Returns
    -------
    ndarray, shape of ``e_x``
        m_2 at each orientation (the conditional mean velocity is g(e) + m_2(e) to first order).

    Raises
    ------
    ConvergenceError
        If m_2 still changes by more than ``memory_tolerance`` at MAX_MEMORY_DELAYS delays of past.
    """
    if kernel not in KERNELS:
        raise ParameterError("kernel", kernel, " or ".join(repr(k) for k in KERNELS))
    steps = require_positive_int("steps_per_delay", steps_per_delay)
    if steps < 4:
        raise ParameterError("steps_per_delay", steps_per_delay, ">= 4", "e.g. 20")
    if not (np.isfinite(memory_delays) and 2.0 <= memory_delays <= MAX_MEMORY_DELAYS):
        raise ParameterError("memory_delays", memory_delays, f"in [2, {MAX_MEMORY_DELAYS:g}] delays", "e.g. 40")
    if not (np.isfinite(memory_tolerance) and memory_tolerance > 0.0):
        raise ParameterError("memory_tolerance", memory_tolerance, "> 0 (sigma/delta)", "e.g. 1e-6")
    if params.d_trans != 0.0:
        raise ParameterError("d_trans", params.d_trans, "0 for the delayed closure",
                             "translational noise is not part of its memory model")
    e = np.asarray(e_x, dtype=float)
    if np.any(np.abs(e) > 1.0):
        raise ParameterError("e_x", float(np.abs(e).max()), "values in [-1, 1]")
    h = params.delay / steps
    series = _kernel_series(kernel, h, params.delay)
    g = closure_law("self-consistent", params).x_velocity(e.ravel())

    def on(delays: float) -> FloatArray:
        n = round(delays * steps) + 1
        # The loop's response decays into the past and its far tail underflows: harmless zeros.
        with np.errstate(under="ignore"):
            return np.array([_one_orientation(params, float(ei), float(gi), series, h, n)
                             for ei, gi in zip(e.ravel(), g, strict=True)])

    delays, current = float(memory_delays), on(memory_delays)
    while True:
        longer_delays = min(2.0 * delays, MAX_MEMORY_DELAYS)
        longer = on(longer_delays)
        change = float(np.max(np.abs(longer - current), initial=0.0))
        if change <= memory_tolerance:
            return longer.reshape(e.shape)
        if longer_delays >= MAX_MEMORY_DELAYS:
            raise ConvergenceError(
                f"the window correction did not converge in the length of the past: m_2 still changes by "
                f"{change:.2e} sigma/delta (tolerance {memory_tolerance:.1e}) at {longer_delays:g} delays; the "
                "linearised delay loop is too weakly damped at these parameters")
        delays, current = longer_delays, longer


def window_shape_correction(params: OpticalTrapParameters, e_x: ArrayLike, **options: float) -> FloatArray:
    """m_2(box) - m_2(exponential) at ``e_x`` (sigma/delta): what the box window adds to the one-state memory.

    ``options`` go to :func:`first_order_velocity_correction` (steps_per_delay, memory_delays,
    memory_tolerance).
    """
    return (first_order_velocity_correction(params, e_x, kernel="box", **options)
            - first_order_velocity_correction(params, e_x, kernel="exponential", **options))
