r"""Closed-form results used as test oracles for the Fokker--Planck solvers.

Everything here is exact for the stated model (no asymptotics), written so that
it stays accurate in the limits the solvers probe (small times, vanishing
drift, far walls) and never trips ``np.seterr(all="raise")``: exponentials that
legitimately underflow to 0 are evaluated inside ``np.errstate(under="ignore")``,
cancellations are removed with ``expm1`` / ``erfcx`` / ``log_ndtr`` or Taylor
series.

Three families:

1. **1D drift--diffusion** :math:`dX = v\,dt + \sqrt{2D}\,dW`, started at
   ``x0``, absorbed at ``L > x0``; optionally reflected at ``x_min < x0``.
   This is the x-part of the coarse-grained model (paper eq. ``flf``), with
   v = beta delta v0^2 <e_x^2> and D = D_T + v0^2 tau_r <e_x^2>
   (:func:`fpe.models.closures.coarse_grained_drift`, ``coarse_grained_diffusion``).
2. **Ornstein--Uhlenbeck** :math:`dY = -k Y\,dt + \sqrt{2D}\,dW` (the y-part of ``flf``).
3. **Free active Brownian particle** (paper eqs. ``1``, ``fokki``, ``mean``,
   ``eq:3D``), disk-like (2d) or spherical (3d) rotation with planar motion.

Units are whatever the caller uses consistently; in the project they are the
particle size sigma for lengths and the delay delta for times.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike, NDArray
from scipy import special

from fpe.engine.checks import require_nonnegative, require_positive, require_real
from fpe.engine.errors import ParameterError
from fpe.models.closures import orientation_second_moment
from fpe.models.parameters import FreeABPParameters

__all__ = [
    "abp_mean_position",
    "abp_msd",
    "abp_orientation_autocorrelation",
    "drift_diffusion_fpt_density",
    "drift_diffusion_fpt_second_moment",
    "drift_diffusion_fpt_variance",
    "drift_diffusion_hitting_probability",
    "drift_diffusion_mfpt",
    "drift_diffusion_survival",
    "ou_mean",
    "ou_stationary_variance",
    "ou_variance",
]

FloatArray = NDArray[np.float64]

_SQRT2 = math.sqrt(2.0)


# ----------------------------------------------------------------------------
# input helpers
# ----------------------------------------------------------------------------
def _times(name: str, t: ArrayLike) -> FloatArray:
    """``t`` as a float array of finite values >= 0, or ParameterError naming ``name``."""
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, t, "finite real numbers >= 0", "give times as floats") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, t, "finite real numbers >= 0",
                             "NaN and infinity are not admissible times")
    if np.any(arr < 0.0):
        raise ParameterError(name, t, "finite real numbers >= 0",
                             f"smallest value given is {float(arr.min())!r}")
    return arr


def _positions(name: str, x: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, x, "finite real numbers", "give positions as floats") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, x, "finite real numbers", "NaN and infinity are not admissible")
    return arr


def _scalar_or_array(arr: FloatArray) -> Any:
    return float(arr) if arr.ndim == 0 else arr


def _check_free_domain(L: Any, v: Any, D: Any, x0: Any) -> tuple[float, float, float, float]:
    L = require_real("L", L)
    v = require_real("v", v)
    D = require_positive("D", D, hint="the diffusion constant of dX = v dt + sqrt(2D) dW")
    x0 = require_real("x0", x0)
    if not x0 < L:
        raise ParameterError("x0", x0, f"< L = {L!r}",
                             "the start must lie below the absorbing level")
    return L, v, D, x0


def _check_abp(params: Any) -> FreeABPParameters:
    if not isinstance(params, FreeABPParameters):
        raise ParameterError("params", params, "a FreeABPParameters instance",
                             "build one with fpe.models.parameters.FreeABPParameters(...)")
    return params


# ----------------------------------------------------------------------------
# stable elementary functions
# ----------------------------------------------------------------------------
def _g(z: FloatArray) -> FloatArray:
    r"""g(z) = (e^{-z} - 1 + z)/z^2, with g(0) = 1/2; stable for all z (inf on overflow).

    For |z| < 0.1 the Taylor series sum_n (-z)^n/(n+2)! (13 terms, truncation
    < 1e-25) replaces the cancelling ``expm1(-z) + z``.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    small = np.abs(z) < 0.1
    zs = z[small]
    acc = np.zeros_like(zs)
    for n in range(12, -1, -1):
        acc = acc * (-zs) + 1.0 / math.factorial(n + 2)
    out[small] = acc
    zl = z[~small]
    with np.errstate(over="ignore"):
        out[~small] = (np.expm1(-zl) + zl) / (zl * zl)
    return out


def _one_minus_exp_over(k: float, t: FloatArray) -> FloatArray:
    """(1 - e^{-k t}) / k, continuous at k = 0 (= t)."""
    if k == 0.0:
        return t.copy()
    return -np.expm1(-k * t) / k


@lru_cache(maxsize=1)
def _moment_series(n_terms: int = 24) -> tuple[tuple[Polynomial, ...], tuple[Polynomial, ...]]:
    r"""Taylor coefficients in z of the dimensionless first and second FPT moments.

    With s = (x0 - x_min)/b, b = L - x_min and Peclet number z = v b / D, the
    moments T_n = (b^2/D)^n tau_n(s; z) solve

        tau_1'' + z tau_1' = -1,   tau_2'' + z tau_2' = -2 tau_1,
        tau_n(1) = 0,  tau_n'(0) = 0.

    Writing tau = sum_k z^k c_k(s) gives c_k'' = -h_k - c_{k-1}' with the same
    boundary conditions, integrated exactly in polynomial arithmetic.  The
    coefficients decay like 1/k! (|c_20| ~ 5e-17), so 24 terms are exact to
    round-off for |z| < 1.
    """

    def solve(h: list[Polynomial]) -> tuple[Polynomial, ...]:
        out: list[Polynomial] = []
        prev = Polynomial([0.0])
        for k in range(n_terms):
            rhs = -(h[k] if k < len(h) else Polynomial([0.0])) - prev.deriv()
            c = rhs.integ(lbnd=0.0).integ()  # c'(0) = 0
            c = c - c(1.0)  # c(1) = 0
            out.append(c)
            prev = c
        return tuple(out)

    c1 = solve([Polynomial([1.0])])
    c2 = solve([2.0 * c for c in c1])
    return c1, c2


def _tau2(s: FloatArray, z: float) -> FloatArray:
    """Dimensionless second moment tau_2(s; z) (see :func:`_moment_series`)."""
    if abs(z) < 1.0:
        _, c2 = _moment_series()
        acc = np.zeros_like(s)
        for c in reversed(c2):
            acc = acc * z + c(s)
        return acc
    # Closed form (derived with sympy from the double-integral solution, checked
    # against the series to 1e-14 at |z| = 0.5 .. 1).
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        e_sz = np.exp(-s * z)
        e_s1z = np.exp(-(s + 1.0) * z)
        e_z = np.exp(np.float64(-z))
        e_2z = np.exp(np.float64(-2.0 * z))
        val = ((1.0 - s) ** 2 / z**2
               + (2.0 * (1.0 - s) - 2.0 * (1.0 + s) * e_sz + (6.0 - 2.0 * s) * e_z) / z**3
               + (-2.0 * e_s1z - 4.0 * e_sz + 4.0 * e_z + 2.0 * e_2z) / z**4)
        val = np.where(np.isnan(val), np.inf, val)  # inf - inf: beyond float range
    return np.asarray(val, dtype=float)


# ----------------------------------------------------------------------------
# 1D drift-diffusion
# ----------------------------------------------------------------------------
def drift_diffusion_fpt_density(t: ArrayLike, *, L: float, v: float, D: float,
                                x0: float = 0.0) -> FloatArray:
    r"""First-passage-time density of dX = v dt + sqrt(2D) dW to the level L (no wall).

    .. math::  f(t) = \frac{L - x_0}{\sqrt{4\pi D t^3}}
               \exp\!\left(-\frac{(L - x_0 - v t)^2}{4 D t}\right)

    (inverse Gaussian for v > 0).  Valid for every sign of v; for v < 0 it is
    defective, integrating to :func:`drift_diffusion_hitting_probability` < 1.

    Parameters
    ----------
    t : array_like
        Times >= 0 (time units), any shape.  f(0) = 0.
    L : float
        Absorbing level (length), > x0.
    v : float
        Drift velocity (length/time), any sign.
    D : float
        Diffusion constant (length^2/time), > 0.
    x0 : float
        Start (length).

    Returns
    -------
    ndarray
        Density (1/time), shape of ``t``.  Evaluated in logs; values below the
        smallest float are returned as 0.
    """
    L, v, D, x0 = _check_free_domain(L, v, D, x0)
    t = _times("t", t)
    a = L - x0
    pos = t > 0.0
    ts = np.where(pos, t, 1.0)
    logf = math.log(a) - 0.5 * math.log(4.0 * math.pi * D) - 1.5 * np.log(ts) \
        - (a - v * ts) ** 2 / (4.0 * D * ts)
    with np.errstate(under="ignore"):
        f = np.exp(logf)
    return np.where(pos, f, 0.0)


def drift_diffusion_survival(t: ArrayLike, *, L: float, v: float, D: float,
                             x0: float = 0.0) -> FloatArray:
    r"""Survival probability S(t) = P(T > t) of dX = v dt + sqrt(2D) dW below the level L.

    With a = L - x0 and s = sqrt(2 D t),

    .. math::  S(t) = \Phi\!\left(\frac{a - v t}{s}\right)
                    - e^{v a / D}\,\Phi\!\left(\frac{-a - v t}{s}\right),

    (method of images with the drift's Girsanov factor).  S(0) = 1 and
    S(inf) = 1 - :func:`drift_diffusion_hitting_probability`.  Where
    v t > a the two terms share the Gaussian factor exp(-(a - v t)^2/(4 D t))
    and S is evaluated as (1/2) e^{-(a - vt)^2/(4Dt)} [erfcx((vt - a)/(2 sqrt(Dt)))
    - erfcx((vt + a)/(2 sqrt(Dt)))], so the tail keeps relative accuracy
    ~ eps * v t / a instead of cancelling to zero; elsewhere the image term is
    exp(v a/D + log Phi(...)), which cannot overflow.

    Parameters
    ----------
    t : array_like
        Times >= 0, any shape.
    L, v, D, x0 : float
        As in :func:`drift_diffusion_fpt_density`.

    Returns
    -------
    ndarray
        S(t) in [0, 1], shape of ``t``.
    """
    L, v, D, x0 = _check_free_domain(L, v, D, x0)
    t = _times("t", t)
    a = L - x0
    out = np.ones_like(t)
    pos = t > 0.0
    tp = t[pos]
    root = np.sqrt(D * tp)
    res = np.empty_like(tp)
    tail = v * tp > a
    with np.errstate(under="ignore"):
        # branch v t > a (only for v > 0)
        r_minus = (v * tp[tail] - a) / (2.0 * root[tail])
        r_plus = (v * tp[tail] + a) / (2.0 * root[tail])
        res[tail] = 0.5 * np.exp(-r_minus**2) * (special.erfcx(r_minus) - special.erfcx(r_plus))
        # branch v t <= a
        tb, rb = tp[~tail], root[~tail]
        z1 = (a - v * tb) / (_SQRT2 * rb)
        z2 = -(a + v * tb) / (_SQRT2 * rb)
        res[~tail] = special.ndtr(z1) - np.exp(v * a / D + special.log_ndtr(z2))
    out[pos] = np.clip(res, 0.0, 1.0)
    return out


def drift_diffusion_hitting_probability(*, L: float, v: float, D: float, x0: float = 0.0) -> float:
    r"""Probability that dX = v dt + sqrt(2D) dW started at x0 ever reaches L > x0 (no wall).

    1 for v >= 0 and exp(v (L - x0)/D) < 1 for v < 0 (the scale function of the
    process is exp(-v x/D)).  Conditioned on hitting, a v < 0 process is a
    v -> |v| process (Doob h-transform), so its conditional mean is (L - x0)/|v|.
    """
    L, v, D, x0 = _check_free_domain(L, v, D, x0)
    if v >= 0.0:
        return 1.0
    with np.errstate(under="ignore"):
        return float(np.exp(v * (L - x0) / D))


def _wall_geometry(L: Any, v: Any, D: Any, x0: ArrayLike, x_min: Any):
    L = require_real("L", L)
    v = require_real("v", v)
    D = require_positive("D", D, hint="the diffusion constant of dX = v dt + sqrt(2D) dW")
    x0 = _positions("x0", x0)
    if np.any(x0 > L):
        raise ParameterError("x0", x0, f"<= L = {L!r}", "starts must lie below the absorbing level")
    if x_min is not None:
        x_min = require_real("x_min", x_min)
        if not x_min < L:
            raise ParameterError("x_min", x_min, f"< L = {L!r}", "the wall lies behind the target")
        if np.any(x0 < x_min):
            raise ParameterError("x0", x0, f">= x_min = {x_min!r}",
                                 "starts must lie between the wall and the target")
    return L, v, D, x0, x_min


def drift_diffusion_mfpt(*, L: float, v: float, D: float, x0: ArrayLike = 0.0,
                         x_min: float | None = None) -> Any:
    r"""Mean first-passage time of dX = v dt + sqrt(2D) dW from x0 to L.

    **No wall** (``x_min=None``): (L - x0)/v for v > 0 (Wald's identity; exact,
    independent of D); ``inf`` for v <= 0 (v = 0: heavy t^{-3/2} tail;
    v < 0: the level is missed with probability 1 - exp(v(L - x0)/D)).

    **Reflecting wall at x_min < x0**: T solves the backward equation

    .. math::  D T'' + v T' = -1,\qquad T(L) = 0,\quad T'(x_{min}) = 0,

    whose solution is

    .. math::  T(x_0) = \frac{L - x_0}{v} + \frac{D}{v^2}\left[e^{-v(L - x_{min})/D}
               - e^{-v(x_0 - x_{min})/D}\right]
               = \frac{b^2 g(v b/D) - a^2 g(v a/D)}{D},

    with a = x0 - x_min, b = L - x_min and g(z) = (e^{-z} - 1 + z)/z^2.  The
    second form is what is evaluated: it is free of the 1/v^2 cancellation and
    continuous at v = 0, where T = (b^2 - a^2)/(2D).  Finite for every v; for
    v < 0 it grows like e^{|v| b/D} and is returned as ``inf`` beyond the
    float range.  The wall only shortens the passage: for v > 0 the correction
    -(D/v^2) e^{-v a/D} (1 - e^{-v(L - x0)/D}) vanishes exponentially in the
    wall distance v a / D.

    Parameters
    ----------
    L : float
        Absorbing level (length).
    v : float
        Drift (length/time), any sign.
    D : float
        Diffusion constant (length^2/time), > 0.
    x0 : array_like
        Start(s), x_min <= x0 <= L (length); the result has its shape.
    x_min : float or None
        Reflecting wall (length), < L, or None for the open half-line.

    Returns
    -------
    float or ndarray
        Mean first-passage time (time units).
    """
    L, v, D, x0, x_min = _wall_geometry(L, v, D, x0, x_min)
    if x_min is None:
        if v <= 0.0:
            return _scalar_or_array(np.where(x0 == L, 0.0, np.inf))
        return _scalar_or_array((L - x0) / v)
    a = x0 - x_min
    b = L - x_min
    u = v / D
    with np.errstate(over="ignore", invalid="ignore"):
        gb = _g(np.asarray(u * b))
        ga = _g(u * a)
        val = (b * b * gb - a * a * ga) / D
        val = np.where(np.isnan(val), np.inf, val)  # inf - inf: beyond float range
    return _scalar_or_array(np.maximum(val, 0.0))


def drift_diffusion_fpt_second_moment(*, L: float, v: float, D: float, x0: ArrayLike = 0.0,
                                      x_min: float | None = None) -> Any:
    r"""Second moment <T^2> of the first-passage time of dX = v dt + sqrt(2D) dW to L.

    **No wall**: (L - x0)^2/v^2 + 2 D (L - x0)/v^3 for v > 0, ``inf`` otherwise.

    **Reflecting wall at x_min**: T2 solves D T2'' + v T2' = -2 T1 with
    T2(L) = 0, T2'(x_min) = 0 and T1 = :func:`drift_diffusion_mfpt`.  In the
    variables s = (x0 - x_min)/b, z = v b/D (b = L - x_min), T2 = (b^2/D)^2 tau2(s; z),

    .. math::  \tau_2 = \frac{(1-s)^2}{z^2}
        + \frac{2(1-s) - 2(1+s)e^{-sz} + (6-2s)e^{-z}}{z^3}
        + \frac{2e^{-2z} + 4e^{-z} - 4e^{-sz} - 2e^{-(1+s)z}}{z^4},

    used for |z| >= 1; for |z| < 1 its Taylor series in z (polynomial
    coefficients generated by the recursion in :func:`_moment_series`) is
    summed instead, avoiding the 1/z^4 cancellation.  At z = 0,
    tau2 = (5 - 6 s^2 + s^4)/12.

    Parameters and returns as in :func:`drift_diffusion_mfpt` (time^2 units).
    """
    L, v, D, x0, x_min = _wall_geometry(L, v, D, x0, x_min)
    if x_min is None:
        if v <= 0.0:
            return _scalar_or_array(np.where(x0 == L, 0.0, np.inf))
        a = L - x0
        return _scalar_or_array(a * a / v**2 + 2.0 * D * a / v**3)
    b = L - x_min
    s = (x0 - x_min) / b
    z = v * b / D
    with np.errstate(over="ignore"):
        val = (b * b / D) ** 2 * _tau2(np.asarray(s, dtype=float), z)
    return _scalar_or_array(np.maximum(val, 0.0))


def drift_diffusion_fpt_variance(*, L: float, v: float, D: float, x0: ArrayLike = 0.0,
                                 x_min: float | None = None) -> Any:
    r"""Variance of the first-passage time, <T^2> - <T>^2.

    No wall, v > 0: 2 D (L - x0)/v^3 (inverse Gaussian), computed directly.
    With a wall: difference of :func:`drift_diffusion_fpt_second_moment` and
    the squared :func:`drift_diffusion_mfpt` (relative accuracy ~ eps * T1^2/Var,
    fine unless the process is almost deterministic, v a/D >> 1e8).
    """
    L, v, D, x0, x_min = _wall_geometry(L, v, D, x0, x_min)
    if x_min is None:
        if v <= 0.0:
            return _scalar_or_array(np.where(x0 == L, 0.0, np.inf))
        return _scalar_or_array(2.0 * D * (L - x0) / v**3)
    t1 = np.asarray(drift_diffusion_mfpt(L=L, v=v, D=D, x0=x0, x_min=x_min))
    t2 = np.asarray(drift_diffusion_fpt_second_moment(L=L, v=v, D=D, x0=x0, x_min=x_min))
    with np.errstate(over="ignore", invalid="ignore"):
        var = t2 - t1 * t1
        var = np.where(np.isnan(var), np.inf, var)
    return _scalar_or_array(np.maximum(var, 0.0))


# ----------------------------------------------------------------------------
# Ornstein-Uhlenbeck
# ----------------------------------------------------------------------------
def ou_mean(t: ArrayLike, *, y0: float, k: float) -> FloatArray:
    r"""Mean of dY = -k Y dt + sqrt(2D) dW from Y(0) = y0: <Y(t)> = y0 e^{-k t}.

    Parameters
    ----------
    t : array_like
        Times >= 0 (any shape).
    y0 : float
        Initial value (length).
    k : float
        Relaxation rate (1/time), >= 0.
    """
    y0 = require_real("y0", y0)
    k = require_nonnegative("k", k, hint="relaxation rate of the OU process")
    t = _times("t", t)
    with np.errstate(under="ignore"):
        return y0 * np.exp(-k * t)


def ou_variance(t: ArrayLike, *, k: float, D: float) -> FloatArray:
    r"""Variance of dY = -k Y dt + sqrt(2D) dW from a fixed start.

    From d Var/dt = -2 k Var + 2 D, Var(0) = 0:
    Var(t) = (D/k)(1 - e^{-2 k t}), evaluated as -D expm1(-2kt)/k (exact at
    small t), and 2 D t at k = 0 (free diffusion).

    Parameters
    ----------
    t : array_like
        Times >= 0 (any shape).
    k : float
        Relaxation rate (1/time), >= 0.
    D : float
        Diffusion constant (length^2/time), >= 0.  Note the noise convention
        sqrt(2D): an OU process written y' = -k y + sqrt(D') xi has D = D'/2.
    """
    k = require_nonnegative("k", k, hint="relaxation rate of the OU process")
    D = require_nonnegative("D", D, hint="diffusion constant of dY = -kY dt + sqrt(2D) dW")
    t = _times("t", t)
    return 2.0 * D * _one_minus_exp_over(2.0 * k, t)


def ou_stationary_variance(*, k: float, D: float) -> float:
    """Stationary variance D/k of dY = -k Y dt + sqrt(2D) dW (k > 0)."""
    k = require_positive("k", k, hint="no stationary state without confinement")
    D = require_nonnegative("D", D)
    return D / k


# ----------------------------------------------------------------------------
# free active Brownian particle
# ----------------------------------------------------------------------------
def abp_orientation_autocorrelation(params: FreeABPParameters, t: ArrayLike) -> FloatArray:
    r"""<e(t) . e(0)> = exp(-t/tau_r) of a freely rotating unit vector.

    Rotational diffusion on the unit sphere S^{d-1} gives d<e>/dt = -(d-1) D_R <e>,
    so <e(t).e(0)> = exp(-(d-1) D_R t) = exp(-t/tau_r) with the package's
    convention D_R = 1/((d-1) tau_r) (disk: D_R = 1/tau_r; sphere: D_R = 1/(2 tau_r)).
    The 3d equation ``eq:3D`` must be read in the Stratonovich sense for this
    to hold (the Ito form carries the drift -2 D_R e).
    """
    p = _check_abp(params)
    t = _times("t", t)
    with np.errstate(under="ignore"):
        return np.exp(-t / p.tau_r)


def abp_mean_position(params: FreeABPParameters, t: ArrayLike, *, phi0: float = 0.0,
                      theta0: float = math.pi / 2) -> FloatArray:
    r"""Mean in-plane position <(x, y)(t)> of a free ABP started at the origin.

    From d<r>/dt = v0 <e_par> and <e(t)> = e(0) exp(-t/tau_r)
    (:func:`abp_orientation_autocorrelation`):

    .. math::  \langle \mathbf r_\parallel(t)\rangle
               = v_0 \tau_r \left(1 - e^{-t/\tau_r}\right) \mathbf e_\parallel(0),

    with e(0) = (cos phi0, sin phi0) (2d) or
    (sin theta0 cos phi0, sin theta0 sin phi0, cos theta0) (3d, only the
    (x, y) part propels).  For 2d and phi0 = 0 this is paper eq. ``mean``.
    Translational noise does not change the mean.  1 - e^{-t/tau} is evaluated
    with expm1.

    Parameters
    ----------
    params : FreeABPParameters
        v0 (length/time), tau_r (time), rotation.
    t : array_like
        Times >= 0, any shape.
    phi0 : float
        Initial azimuth (rad).
    theta0 : float
        Initial polar angle from the z-axis (rad); must be pi/2 for 2d rotation.

    Returns
    -------
    ndarray
        Shape ``t.shape + (2,)``: <x>, <y> (length).
    """
    p = _check_abp(params)
    t = _times("t", t)
    phi0 = require_real("phi0", phi0)
    theta0 = require_real("theta0", theta0)
    if p.rotation == "2d" and theta0 != math.pi / 2:
        raise ParameterError("theta0", theta0, "pi/2 for disk-like (2d) rotation",
                             "theta0 only applies to rotation='3d'")
    amp = p.v0 * p.tau_r * (-np.expm1(-t / p.tau_r))
    ex = math.sin(theta0) * math.cos(phi0)
    ey = math.sin(theta0) * math.sin(phi0)
    return np.stack([amp * ex, amp * ey], axis=-1)


def abp_msd(params: FreeABPParameters, t: ArrayLike) -> FloatArray:
    r"""In-plane mean squared displacement <|r(t) - r(0)|^2> of a free ABP (orientation uniform).

    With <e_i(s) e_j(s')> = (delta_ij/d) e^{-|s - s'|/tau_r} for isotropic
    rotation in d dimensions and ∫∫_0^t e^{-|s-s'|/tau} = 2 tau^2 (t/tau - 1 + e^{-t/tau}),

    .. math::  \mathrm{MSD}(t) = 4 D_T t + 2\cdot\frac{2}{d}\, v_0^2 \tau_r^2
               \left(\frac{t}{\tau_r} - 1 + e^{-t/\tau_r}\right):

    disk (d = 2): 4 D_T t + 2 v0^2 tau_r^2 (...); sphere with planar motion
    (d = 3): 4 D_T t + (4/3) v0^2 tau_r^2 (...), i.e. 2/3 of the 3D active MSD.
    The bracket is evaluated as (t/tau)^2 g(t/tau) (series at small t, where
    MSD ~ 4 D_T t + (2/d) v0^2 t^2 is ballistic).

    Initial orientation: in 2d e_x^2 + e_y^2 = 1, so the result holds for any
    fixed phi(0); in 3d the in-plane norm e_x^2 + e_y^2 relaxes from its initial
    value, so the formula is for a uniformly distributed (stationary) e(0).

    Parameters
    ----------
    params : FreeABPParameters
        v0 (length/time), tau_r (time), d_trans (length^2/time), rotation.
    t : array_like
        Times >= 0, any shape.

    Returns
    -------
    ndarray
        Shape of ``t`` (length^2).
    """
    p = _check_abp(params)
    t = _times("t", t)
    x = t / p.tau_r
    bracket = x * x * _g(x)
    active = 4.0 * orientation_second_moment(p.rotation) * p.v0**2 * p.tau_r**2 * bracket
    return 4.0 * p.d_trans * t + active
