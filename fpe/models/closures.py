r"""Velocity laws of the optical-trap model under the three Markov closures.

These vectorised functions are the single definition of each closure: the
Fokker--Planck models (:mod:`fpe.models.optical_trap`) evaluate them on cell
faces and the Monte Carlo (:mod:`langevin_check`) evaluates them per particle,
so the two cannot disagree about a coefficient.

Every closure has the Ito form (``e_x`` = cos(phi) in 2d, ``e_x`` = u in 3d)

.. math::

    \dot x &= g(e_x) + n(e_x)\,\xi_x, \\
    \dot y &= I(e_x)\,(v_0 e_y - \eta_0 y) + c(e_x)\,(v_0 e_y - \eta_0 y)\,\xi_x
              + \sqrt{2 D_T}\,\xi_y ,

with drift ``g``, x-noise amplitude ``n``, intensity factor ``I`` and the
intensity noise coupling ``c``.

``linear`` (paper eq. ``fl``)
    Taylor expansion x(t) - x(t-delta) ~ delta xdot to first order, solved to
    first order in delta: g = v0 e + beta delta v0^2 e^2 - eta0 v0 delta e,
    n = sqrt(2 D_T) (1 + beta delta v0 e - eta0 delta), I = 1 + beta delta v0 e,
    c = beta delta sqrt(2 D_T).  (The paper prints xi_{T,y} inside the
    eta0-term of the y-equation; expanding ``bl`` gives xi_{T,x}, used here.)

``self-consistent`` (new)
    Keep x(t) - x(t - delta) ~ delta xdot but solve ``bl`` for xdot exactly.
    For the deterministic part, with e = e_x,

    .. math::  a \dot x^2 + b \dot x - v_0 e = 0,\quad a = \eta_0\beta\delta^2,\quad
               b = 1 + \eta_0\delta - \beta\delta v_0 e,

    whose root continuous with xdot -> v0 e as delta -> 0 is
    g = 2 v0 e / (b + sqrt(b^2 + 4 a v0 e)).  Because the quadratic evaluated
    at xdot = -1/(beta delta) equals -1/(beta delta) < 0, this root always has
    I = 1 + beta delta g > 0: the paper's intensity rule holds automatically
    (no clipping).  With w = beta delta v0 |e| for e < 0 the discriminant is
    b^2 + 4 a v0 e = w^2 + 2 (1 - eta0 delta) w + (1 + eta0 delta)^2, a quadratic
    in w with negative discriminant -16 eta0 delta, so it is > 0 for every
    orientation whenever eta0 delta > 0: the root always exists.  With eta0 = 0
    the equation is linear and for beta delta v0 >= 1 has no admissible root at
    forward orientations; :func:`closure_law` refuses that case.
    Translational noise enters linearised around the root:
    n = sqrt(2 D_T) / sqrt(b^2 + 4 a v0 e) = sqrt(2 D_T)/(-G'(g)) and c = beta delta n.
    To first order in beta delta v0 (and eta0 delta) all four coincide with ``linear``.

``coarse-grained`` (paper eqs. ``backf``, ``flf``; 3d ours)
    Orientation averaged out: xdot = beta delta v0^2 <e_x^2> + sqrt(2 D_eff) xi,
    ydot = -eta0 y + sqrt(2 D_eff) xi', with <e_x^2> = 1/2 (2d), 1/3 (3d) and
    D_eff = D_T + v0^2 tau_r <e_x^2> (tau_r the orientation relaxation time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fpe.engine.checks import require_choice
from fpe.engine.errors import ParameterError
from fpe.models.parameters import OpticalTrapParameters

__all__ = [
    "CLOSURES",
    "ClosureLaw",
    "closure_law",
    "coarse_grained_diffusion",
    "coarse_grained_drift",
    "orientation_second_moment",
    "self_consistent_breakdown",
]

CLOSURES = ("linear", "self-consistent", "coarse-grained")

FloatArray = NDArray[np.float64]


def orientation_second_moment(rotation: str) -> float:
    """<e_x^2> for a uniformly distributed orientation: 1/2 (2d) or 1/3 (3d)."""
    require_choice("rotation", rotation, ("2d", "3d"))
    return 0.5 if rotation == "2d" else 1.0 / 3.0


def coarse_grained_drift(params: OpticalTrapParameters) -> float:
    """Coarse-grained drift velocity beta delta v0^2 <e_x^2> (sigma/delta)."""
    return params.beta * params.delay * params.v0**2 * orientation_second_moment(params.rotation)


def coarse_grained_diffusion(params: OpticalTrapParameters) -> float:
    """Coarse-grained diffusion constant D_T + v0^2 tau_r <e_x^2> (sigma^2/delta)."""
    return params.d_trans + params.v0**2 * params.tau_r * orientation_second_moment(params.rotation)


def _self_consistent_coefficients(e: FloatArray, p: OpticalTrapParameters):
    a = p.eta0 * p.beta * p.delay**2
    b = 1.0 + p.eta0 * p.delay - p.beta * p.delay * p.v0 * e
    disc = b * b + 4.0 * a * p.v0 * e
    return a, b, disc


def self_consistent_breakdown(e_x: ArrayLike, params: OpticalTrapParameters) -> NDArray[np.bool_]:
    """True where the self-consistent quadratic has no real root (closure invalid there)."""
    e = np.asarray(e_x, dtype=float)
    _, _, disc = _self_consistent_coefficients(e, params)
    return disc < 0.0


@dataclass(frozen=True)
class ClosureLaw:
    """Vectorised coefficient functions of one closure (see module docstring).

    Attributes
    ----------
    name : str
        ``"linear"`` or ``"self-consistent"``.
    params : OpticalTrapParameters
        The parameter set the law was built from.
    """

    name: str
    params: OpticalTrapParameters

    def x_velocity(self, e_x: ArrayLike) -> FloatArray:
        """Deterministic x-velocity g(e_x) (sigma/delta)."""
        p = self.params
        e = np.asarray(e_x, dtype=float)
        if self.name == "linear":
            return p.v0 * e + p.beta * p.delay * p.v0**2 * e**2 - p.eta0 * p.v0 * p.delay * e
        a, b, disc = _self_consistent_coefficients(e, p)
        root = np.sqrt(np.maximum(disc, 0.0))
        # Two cancellation-free forms of the same root: 2c/(b + sqrt(disc)) for
        # b >= 0 (well defined as a -> 0) and (sqrt(disc) - b)/(2a) for b < 0
        # (then a > 0, see closure_law); disc > 0 whenever eta0 delta > 0 (module docstring).
        positive_b = b >= 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            small_a = 2.0 * p.v0 * e / np.where(positive_b, b + root, 1.0)
            large_b = (root - b) / (2.0 * a) if a > 0.0 else np.zeros_like(b)
        return np.where(positive_b, small_a, large_b)

    def intensity(self, e_x: ArrayLike) -> FloatArray:
        """Laser intensity factor I = 1 + beta delta xdot multiplying motility and stiffness."""
        p = self.params
        e = np.asarray(e_x, dtype=float)
        if self.name == "linear":
            return 1.0 + p.beta * p.delay * p.v0 * e
        return 1.0 + p.beta * p.delay * self.x_velocity(e)

    def x_noise(self, e_x: ArrayLike) -> FloatArray:
        """Amplitude n(e_x) multiplying the x white noise (sigma/sqrt(delta))."""
        p = self.params
        e = np.asarray(e_x, dtype=float)
        s = np.sqrt(2.0 * p.d_trans)
        if self.name == "linear":
            return s * (1.0 + p.beta * p.delay * p.v0 * e - p.eta0 * p.delay)
        _, _, disc = _self_consistent_coefficients(e, p)
        return s / np.sqrt(np.maximum(disc, 1e-300))

    def y_intensity_noise(self, e_x: ArrayLike) -> FloatArray:
        """Coefficient c(e_x) of (v0 e_y - eta0 y) xi_x in the y-equation (1/sqrt(delta) * delta)."""
        p = self.params
        e = np.asarray(e_x, dtype=float)
        if self.name == "linear":
            return np.full_like(e, p.beta * p.delay * np.sqrt(2.0 * p.d_trans))
        return p.beta * p.delay * self.x_noise(e)


def closure_law(name: str, params: OpticalTrapParameters) -> ClosureLaw:
    """The coefficient functions of closure ``name`` ("linear" or "self-consistent").

    Raises
    ------
    ParameterError
        For ``"self-consistent"`` with eta0 = 0 and beta delta v0 >= 1: the
        equation is then linear, b xdot = v0 e, and for forward orientations with
        b <= 0 it has no solution with a positive intensity (the closure breaks down).
    """
    require_choice("closure", name, ("linear", "self-consistent"))
    if name == "self-consistent" and params.eta0 == 0.0 and params.beta * params.delay * params.v0 >= 1.0:
        raise ParameterError("eta0", params.eta0, "> 0 for the self-consistent closure when beta*delay*v0 >= 1",
                             f"beta*delay*v0 = {params.beta * params.delay * params.v0:g}: without stiffness the "
                             "self-consistent velocity diverges at e_x = 1/(beta delta v0)")
    return ClosureLaw(name, params)
