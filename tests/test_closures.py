"""The Markov closures of the delayed optical-trap model (fpe.models.closures).

What is specified here:

* ``self-consistent`` and ``linear`` are the same law to first order in the
  small-delay parameters beta*delta*v0 and eta0*delta; their difference is
  second order (fitted slope 2 on log-log axes).
* the self-consistent velocity is the larger root of the quadratic
  a g^2 + b g - v0 e = 0, its discriminant is positive for every eta0 > 0, and
  the intensity 1 + beta delta g it implies is positive for every orientation
  (the paper's condition beta delta xdot > -1 holds automatically);
* the linear intensity 1 + beta delta v0 e is negative for e < -1/(beta delta v0);
* the coarse-grained drift and diffusion are beta delta v0^2 <e_x^2> and
  D_T + v0^2 tau_r <e_x^2> with <e_x^2> = 1/2 (2d), 1/3 (3d), and the drift is
  the orientation average of the linear closure's velocity.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpe.models.closures import (
    closure_law,
    coarse_grained_diffusion,
    coarse_grained_drift,
    orientation_second_moment,
    self_consistent_breakdown,
)
from fpe.models.parameters import OpticalTrapParameters
from tests.oracles import fitted_order

# Orientations e_x = cos(phi) over a full turn (endpoints e = +-1 included).
E = np.cos(np.linspace(0.0, np.pi, 101))
QUANTITIES = ("x_velocity", "intensity", "x_noise", "y_intensity_noise")


def _max_difference(quantity: str, params: OpticalTrapParameters) -> float:
    lin = getattr(closure_law("linear", params), quantity)(E)
    sc = getattr(closure_law("self-consistent", params), quantity)(E)
    return float(np.max(np.abs(sc - lin)))


# ----------------------------------------------------------------------------
# first-order agreement
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_closures_agree_to_first_order_in_beta_delta_v0(quantity):
    """eta0 = 0: |self-consistent - linear| ~ (beta delta v0)^2 as beta -> 0.

    Why eta0 = 0 and not "eta0 delta fixed and small": at fixed eta0 delta the
    two laws already differ at beta = 0 (v0 e/(1 + eta0 delta) versus
    v0 e (1 - eta0 delta), a difference O((eta0 delta)^2)), and the mixed term
    (beta delta v0)(eta0 delta) is linear in beta, so the difference would not
    vanish like beta^2.  The joint limit is tested below.
    """
    betas = np.array([1e-3, 2e-3, 4e-3, 8e-3])
    diffs = [_max_difference(quantity, OpticalTrapParameters(beta=b, eta0=0.0, v0=1.0, d_trans=0.5))
             for b in betas]
    # A pure power law c*beta^2 (+ beta^3 corrections ~ 1 %): slope 2 within 0.05.
    assert fitted_order(1.0 / betas, diffs) == pytest.approx(2.0, abs=0.05)


@pytest.mark.parametrize("quantity", QUANTITIES)
def test_closures_agree_to_first_order_jointly(quantity):
    """beta delta v0 and eta0 delta scaled together by s: the difference is O(s^2)."""
    scales = np.array([1e-3, 2e-3, 4e-3, 8e-3])
    diffs = [_max_difference(quantity, OpticalTrapParameters(beta=2.0 * s, eta0=s, v0=1.0, d_trans=0.5))
             for s in scales]
    # Same power-law argument as above; the O(s^3) terms move the slope by < 0.05.
    assert fitted_order(1.0 / scales, diffs) == pytest.approx(2.0, abs=0.05)


def test_first_order_coefficients_are_the_papers():
    """The linear closure is exactly paper eq. ``fl``: g = v0 e + beta delta v0^2 e^2 - eta0 v0 delta e."""
    p = OpticalTrapParameters(beta=7.0, eta0=0.3, v0=0.8, delay=0.5, d_trans=0.2)
    law = closure_law("linear", p)
    bd = p.beta * p.delay
    np.testing.assert_allclose(law.x_velocity(E), p.v0 * E + bd * p.v0**2 * E**2 - p.eta0 * p.v0 * p.delay * E,
                               rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(law.intensity(E), 1.0 + bd * p.v0 * E, rtol=1e-14)
    s = np.sqrt(2 * p.d_trans)
    np.testing.assert_allclose(law.x_noise(E), s * (1.0 + bd * p.v0 * E - p.eta0 * p.delay), rtol=1e-14)
    np.testing.assert_allclose(law.y_intensity_noise(E), bd * s, rtol=1e-14)


# ----------------------------------------------------------------------------
# the self-consistent root
# ----------------------------------------------------------------------------
# eta0 >= 1e-3: below that the root |b|/a grows like 1/eta0 where beta delta v0 e > 1
# (a runaway of the feedback that only the stiffness term limits) and the
# rationalised formula 2 v0 e/(b + sqrt(disc)) loses digits to cancellation for b < 0
# (relative error ~ 1e-16 b^2 / (a v0 e)); see docs/models.md, "Known limitations".
# Orientations: |e| >= 1e-12 or exactly 0 (the suite raises on underflow, and e ~ 1e-300
# only exercises subnormal arithmetic, not the closure).
ORIENTATION = st.floats(-1.0, 1.0).filter(lambda e: e == 0.0 or abs(e) >= 1e-12)
PARAMS = st.builds(
    OpticalTrapParameters,
    beta=st.one_of(st.just(0.0), st.floats(1e-6, 50.0)),  # no subnormal beta (underflow raises)
    eta0=st.floats(1e-3, 5.0),
    delay=st.floats(1e-2, 5.0),
    v0=st.floats(1e-2, 10.0),
)


@settings(max_examples=200, deadline=None)
@given(params=PARAMS, e=ORIENTATION)
def test_self_consistent_intensity_is_positive(params, e):
    """1 + beta delta g > 0 for every orientation: G(-1/(beta delta)) = -1/(beta delta) < 0 and a > 0,
    so the larger root lies above -1/(beta delta)."""
    law = closure_law("self-consistent", params)
    assert law.intensity(np.array([e]))[0] > 0.0


@settings(max_examples=200, deadline=None)
@given(params=PARAMS, e=ORIENTATION)
def test_self_consistent_root_satisfies_the_quadratic(params, e):
    """a g^2 + b g - v0 e = 0 with a = eta0 beta delta^2, b = 1 + eta0 delta - beta delta v0 e."""
    p = params
    g = float(closure_law("self-consistent", p).x_velocity(np.array([e]))[0])
    a = p.eta0 * p.beta * p.delay**2
    b = 1.0 + p.eta0 * p.delay - p.beta * p.delay * p.v0 * e
    scale = max(abs(a) * g * g, abs(b * g), abs(p.v0 * e), 1e-300)
    # Relative to the largest term: the cancellation in b + sqrt(disc) for b < 0 costs
    # up to ~1e-16 b^2/(a v0 e) <= ~1e-16 * 251^2 / 1e-4 ~ 1e-7 in this parameter box.
    assert abs(a * g * g + b * g - p.v0 * e) <= 1e-6 * scale
    # It is the larger root (the one continuous with v0 e as delta -> 0), i.e. G'(g) = 2 a g + b > 0.
    assert 2 * a * g + b > 0.0


@settings(max_examples=200, deadline=None)
@given(params=PARAMS, e=ORIENTATION)
def test_self_consistent_never_breaks_down_for_positive_stiffness(params, e):
    """disc = (1 + eta0 delta - z)^2 + 4 eta0 delta z > 0 (z = beta delta v0 e >= 0), and
    (1 - eta0 delta + |z|)^2 + 4 eta0 delta > 0 for e < 0: the closure has a real root everywhere."""
    assert not self_consistent_breakdown(np.array([e]), params).any()


def test_self_consistent_backward_velocity_is_small_and_negative():
    """At the paper's parameters (beta = 10, eta0 = 0.1) pointing backwards gives g(-1) = -0.0908:
    the intensity 1 + beta delta g = 0.092 nearly switches the laser off (linear closure: g(-1) = +8.9)."""
    p = OpticalTrapParameters()
    g_sc = closure_law("self-consistent", p).x_velocity(np.array([-1.0]))[0]
    g_lin = closure_law("linear", p).x_velocity(np.array([-1.0]))[0]
    assert -0.1 < g_sc < -0.09
    assert g_lin == pytest.approx(-1.0 + 10.0 + 0.1, rel=1e-14)  # -v0 + beta delta v0^2 + eta0 v0 delta


def test_linear_intensity_is_negative_backwards():
    """The linear intensity 1 + beta delta v0 e < 0 exactly for e < -1/(beta delta v0)."""
    p = OpticalTrapParameters(beta=10.0)
    e_c = -1.0 / p.feedback_number
    intensity = closure_law("linear", p).intensity
    assert intensity(np.array([e_c - 1e-9]))[0] < 0.0 < intensity(np.array([e_c + 1e-9]))[0]
    # fraction of uniformly distributed orientations (2d) with negative intensity: arccos(0.1)/pi
    phi = np.linspace(0.0, 2 * np.pi, 200_001)
    frac = np.mean(intensity(np.cos(phi)) < 0.0)
    assert frac == pytest.approx(np.arccos(0.1) / np.pi, abs=1e-4)  # quadrature on 2e5 points


# ----------------------------------------------------------------------------
# coarse-grained closure
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(("rotation", "moment"), [("2d", 0.5), ("3d", 1.0 / 3.0)])
def test_coarse_grained_drift_and_diffusion(rotation, moment):
    p = OpticalTrapParameters(beta=7.0, v0=1.3, tau_r=40.0, delay=0.7, d_trans=0.25, rotation=rotation)
    assert orientation_second_moment(rotation) == moment
    assert coarse_grained_drift(p) == pytest.approx(p.beta * p.delay * p.v0**2 * moment, rel=1e-15)
    assert coarse_grained_diffusion(p) == pytest.approx(p.d_trans + p.v0**2 * p.tau_r * moment, rel=1e-15)


def test_paper_parameters_coarse_grained_values():
    """beta delta v0^2/2 = 5 and v0^2 tau_r/2 = 32.5 (2d); 10/3 and 65/3 (3d)."""
    assert coarse_grained_drift(OpticalTrapParameters()) == pytest.approx(5.0, rel=1e-15)
    assert coarse_grained_diffusion(OpticalTrapParameters()) == pytest.approx(32.5, rel=1e-15)
    p3 = OpticalTrapParameters(rotation="3d")
    assert coarse_grained_drift(p3) == pytest.approx(10.0 / 3.0, rel=1e-15)
    assert coarse_grained_diffusion(p3) == pytest.approx(65.0 / 3.0, rel=1e-15)


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_coarse_grained_drift_is_orientation_average_of_linear(rotation):
    """<v0 e + beta delta v0^2 e^2 - eta0 v0 delta e> = beta delta v0^2 <e^2> for any eta0.

    Uniform measure: phi on the circle (2d) or u = e_x uniform on [-1, 1] (3d).
    Gauss--Legendre / trapezoid on a periodic integrand are exact for these polynomials.
    """
    p = OpticalTrapParameters(beta=12.0, eta0=0.4, v0=0.9, rotation=rotation)
    law = closure_law("linear", p)
    if rotation == "2d":
        phi = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
        mean = law.x_velocity(np.cos(phi)).mean()
    else:
        u, w = np.polynomial.legendre.leggauss(8)
        mean = 0.5 * (w @ law.x_velocity(u))
    assert mean == pytest.approx(coarse_grained_drift(p), rel=1e-13)
