"""First-order window correction of the delayed trap (fpe.models.window_correction): exact limits, order, rules."""

from __future__ import annotations

import numpy as np
import pytest

from fpe.engine.errors import ConvergenceError, ParameterError
from fpe.models import OpticalTrapParameters
from fpe.models.delayed_closure import memory_velocity_law
from fpe.models.window_correction import first_order_velocity_correction, window_shape_correction

ORIENTATIONS = np.array([-0.9, -0.3, 0.2, 0.7, 1.0])


def _first_order_without_feedback(p: OpticalTrapParameters) -> np.ndarray:
    # beta = 0: xdot = v0 e - eta0 Delta is linear and E[e(t - s) | e] = e exp(-lambda s) (lambda = D_R in 2d,
    # 2 D_R for u in 3d), so E[xdot | e] = v0 e / (1 + eta0 int_0^inf K(s) e^{-lambda s} ds).  Box and
    # exponential kernels share weight delta and first moment delta^2 / 2, hence the same d/dlambda at 0:
    # v0 e eta0 delta^2 / (2 (1 + eta0 delta)^2).
    lam = p.d_rot * (1.0 if p.rotation == "2d" else 2.0)
    return ORIENTATIONS * lam * p.v0 * p.eta0 * p.delay**2 / (2.0 * (1.0 + p.eta0 * p.delay) ** 2)


@pytest.mark.parametrize(("rotation", "delay"), [("2d", 1.0), ("3d", 1.0), ("2d", 2.0)])
def test_box_window_without_feedback_is_the_exact_first_order_term(rotation, delay):
    p = OpticalTrapParameters(beta=0.0, tau_r=6.5, rotation=rotation, delay=delay)
    exact = _first_order_without_feedback(p)
    box = first_order_velocity_correction(p, ORIENTATIONS, steps_per_delay=10)
    # The first-order response grows linearly in the past and the box has no interior kink: the
    # trapezoid rule is exact up to rounding (measured 7e-16).
    np.testing.assert_allclose(box, exact, rtol=1e-12)


@pytest.mark.parametrize("delay", [1.0, 2.0])
def test_exponential_kernel_converges_at_second_order_to_the_same_term(delay):
    p = OpticalTrapParameters(beta=0.0, tau_r=6.5, delay=delay)
    exact = _first_order_without_feedback(p)
    errors = [np.max(np.abs(first_order_velocity_correction(p, ORIENTATIONS, kernel="exponential",
                                                            steps_per_delay=steps) / exact - 1.0))
              for steps in (10, 20, 40)]
    # Trapezoid rule on e^{-2s/delta}: second order (measured 3.9e-3, 9.8e-4, 2.5e-4).
    assert errors[0] < 5e-3
    assert errors[1] / errors[0] == pytest.approx(0.25, abs=0.02)
    assert errors[2] / errors[1] == pytest.approx(0.25, abs=0.02)
    # Without feedback the window's shape does not matter at first order.
    shape = window_shape_correction(p, ORIENTATIONS, steps_per_delay=40)
    assert np.max(np.abs(shape)) < 1e-3 * np.max(np.abs(exact))


def test_correction_converges_in_the_time_step():
    e = np.cos(np.linspace(0.05, np.pi - 0.05, 9))
    fast = window_shape_correction(OpticalTrapParameters(beta=5.0, tau_r=6.5), e)
    finer = window_shape_correction(OpticalTrapParameters(beta=5.0, tau_r=6.5), e, steps_per_delay=40)
    # Halving the time step moves it by 4e-3 sigma/delta at most (measured), against |m_2| up to 0.9.
    assert np.max(np.abs(finer - fast)) < 6e-3


def test_weakly_damped_loop_gets_a_longer_past():
    # beta = 20: forward orientations ring with period ~delta; 40 delays of past are not enough.
    p = OpticalTrapParameters(beta=20.0, tau_r=6.5)
    e = np.array([0.0, 0.3, 0.6])
    converged = window_shape_correction(p, e)
    longer = window_shape_correction(p, e, memory_delays=640.0)
    np.testing.assert_allclose(converged, longer, atol=5e-6)
    with pytest.raises(ConvergenceError, match="length of the past"):
        first_order_velocity_correction(p, np.array([0.3]), memory_delays=2560.0, memory_tolerance=1e-300)


def test_memory_law_adds_the_correction_and_keeps_the_level_below():
    p = OpticalTrapParameters(beta=5.0, tau_r=6.5)
    law = memory_velocity_law(p, n_angle=32, n_memory=240)
    plain = memory_velocity_law(p, n_angle=32, n_memory=240, window_correction=False)
    np.testing.assert_array_equal(law.memory_velocity, plain.velocity)
    np.testing.assert_allclose(law.velocity, plain.velocity + window_shape_correction(p, np.cos(law.nodes)))
    assert law.mean_velocity == pytest.approx(plain.mean_velocity + law.window_correction.mean())
    below = law.memory_only()
    np.testing.assert_array_equal(below.velocity, plain.velocity)
    assert below.mean_velocity == plain.mean_velocity and not below.window_correction.any()
    # The box window turns the particle's past more than the memory's kernel weights it: slower.
    assert law.mean_velocity < plain.mean_velocity < plain.self_consistent_mean_velocity


@pytest.mark.parametrize(("change", "name"), [
    ({"kernel": "gauss"}, "kernel"),
    ({"steps_per_delay": 3}, "steps_per_delay"),
    ({"steps_per_delay": 2.5}, "steps_per_delay"),
    ({"memory_delays": 1.0}, "memory_delays"),
    ({"memory_delays": float("inf")}, "memory_delays"),
    ({"memory_tolerance": 0.0}, "memory_tolerance"),
    ({"memory_tolerance": float("nan")}, "memory_tolerance"),
])
def test_refused_options(change, name):
    with pytest.raises(ParameterError, match=name):
        first_order_velocity_correction(OpticalTrapParameters(), [0.5], **change)


def test_refused_orientations_and_noise():
    with pytest.raises(ParameterError, match="e_x"):
        first_order_velocity_correction(OpticalTrapParameters(), [1.5])
    with pytest.raises(ParameterError, match="d_trans"):
        first_order_velocity_correction(OpticalTrapParameters(d_trans=0.1), [0.5])


def _dense_first_order(p: OpticalTrapParameters, e: float, kernel: str, steps: int, delays: float) -> float:
    """m_2 by dense matrices (module docstring of fpe.models.window_correction), an independent reference."""
    from fpe.models.closures import closure_law

    h = p.delay / steps
    n = round(delays * steps) + 1
    k = np.arange(n)
    lag = k[:, None] - k[None, :]
    if kernel == "box":
        w = np.where((lag >= 0) & (lag <= steps), h, 0.0)
        w[lag == steps] *= 0.5
    else:
        w = np.where(lag >= 0, 2.0 * h * np.exp(-2.0 * np.maximum(lag, 0) * h / p.delay), 0.0)
    w[lag == 0] *= 0.5
    g = float(closure_law("self-consistent", p).x_velocity(e))
    window = p.delay * g
    intensity = 1.0 + p.beta * window
    f_e, f_ew, f_ww = p.v0 * intensity, p.v0 * p.beta, -2.0 * p.beta * p.eta0
    f_w = p.beta * (p.v0 * e - p.eta0 * window) - p.eta0 * intensity
    sigma2 = 2.0 * p.d_rot * (1.0 - e * e)
    mu = -(1.0 if p.rotation == "2d" else 2.0) * p.d_rot * e
    loop = np.eye(n) - f_w * w
    green = w @ np.linalg.inv(loop)
    cov = h * (n - 1 - np.maximum(k[:, None], k[None, :]))
    d1_sq = f_e**2 * sigma2 * np.einsum("ij,jl,il->i", green, cov, green)
    b_d1 = f_e * sigma2 * np.einsum("ij,ji->i", green, cov)
    source = f_e * mu * h * (n - 1 - k) + 0.5 * f_ww * d1_sq + f_ew * b_d1
    return float(np.linalg.solve(loop, source)[-1])


@pytest.mark.parametrize(("kernel", "rotation", "beta"), [("box", "2d", 5.0), ("exponential", "2d", 5.0),
                                                          ("box", "3d", 10.0), ("box", "2d", 20.0)])
def test_filters_and_prefix_sums_equal_the_dense_matrices(kernel, rotation, beta):
    # With feedback every term of the source counts (F_ww, F_ew != 0), which beta = 0 does not test.
    p = OpticalTrapParameters(beta=beta, tau_r=6.5, rotation=rotation, delay=1.5)
    e = np.array([-0.7, 0.1, 0.5, 0.95])
    # memory_delays 20 and a tolerance nothing fails: exactly one doubling, to 40 delays of past.
    fast = first_order_velocity_correction(p, e, kernel=kernel, steps_per_delay=8, memory_delays=20.0,
                                           memory_tolerance=1e9)
    dense = [_dense_first_order(p, float(x), kernel, 8, 40.0) for x in e]
    np.testing.assert_allclose(fast, dense, rtol=1e-9, atol=1e-12)  # the same sums in another order
