"""Forward propagation: duality with the adjoint, moments, mass balance, positivity, steppers."""

import numpy as np
import pytest
from oracles import drift_diffusion_1d, wall_target_generator
from scipy.sparse.linalg import expm_multiply

import fpe
from fpe.engine.errors import StabilityLimitError
from fpe.engine.grid import Grid, uniform_axis
from fpe.models import analytic


@pytest.fixture(scope="module")
def gen():
    """1D drift-diffusion v = 1, D = 0.5 on [-1, 1], reflecting at -1, absorbing at 1 (40 cells)."""
    return wall_target_generator(40)


@pytest.fixture(scope="module")
def adjoint(gen):
    return fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=2)


def _trapezoid(t, y):
    return float(np.sum(np.diff(t) * (y[1:] + y[:-1]) / 2))


# ---------------------------------------------------------------------------
# duality: integral of S from the forward solve = adjoint MFPT
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [0.01, 0.02])
def test_implicit_euler_trapezoid_equals_adjoint_plus_half_step(gen, adjoint, dt):
    # With P_n = (I - hQ)^{-n} P0: h sum_{n>=0} S_n = 1^T (-Q)^{-1} P0 + h, so the
    # trapezoid sum over all steps is T + h/2 exactly.
    sol = fpe.propagate(gen, {"x": 0.0}, method="implicit-euler", dt=dt, survival_tol=1e-10)
    assert sol.status == 0 and sol.survival[-1] < 1e-10
    s, f = sol.survival, sol.flux["target"]
    lam = f[-1] / s[-1]
    total = _trapezoid(sol.t, s) + s[-1] / lam
    # the truncated tail is < 1e-10 * T; measured 5e-13 relative
    assert total == pytest.approx(adjoint.value + dt / 2, rel=1e-11)


def test_implicit_euler_duality_with_exponential_tail(gen, adjoint):
    dt = 0.01
    sol = fpe.propagate(gen, {"x": 0.0}, method="implicit-euler", dt=dt, survival_tol=1e-6)
    s, f = sol.survival, sol.flux["target"]
    assert 1e-7 < s[-1] < 1e-6
    lam = f[-1] / s[-1]
    total = _trapezoid(sol.t, s) + s[-1] / lam
    # the continuous tail S/lam differs from the discrete geometric one by
    # h S_end / 2 = 5e-9 here (measured 5.3e-9 relative): 1e-8 relative
    assert total == pytest.approx(adjoint.value + dt / 2, rel=1e-8)
    # without the tail the sum misses ~S_end/lam ~ 1e-6 relative: the tail matters
    assert abs(_trapezoid(sol.t, s) / (adjoint.value + dt / 2) - 1) > 1e-7


@pytest.mark.parametrize(("rtol", "tol"), [(1e-4, 1e-3), (1e-6, 1e-4)])
def test_adaptive_bdf2_mean_and_variance_agree_with_adjoint(gen, adjoint, rtol, tol):
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, rtol=rtol)
    # global error of the error-controlled BDF2: measured 4.1e-4 (rtol 1e-4)
    # and 2.1e-5 (rtol 1e-6) relative for the mean
    assert dist.mean == pytest.approx(adjoint.value, rel=tol)
    # the variance (second moment minus the squared mean) loses a factor ~4:
    # measured 1.5e-3 and 8.5e-5
    assert dist.variance == pytest.approx(adjoint.variance, rel=4 * tol)
    assert dist.success and dist.splitting["target"] == pytest.approx(1.0, abs=1e-9)


def test_forward_moments_match_closed_form_through_the_adjoint(gen, adjoint):
    # The forward variance vs the *closed form* (wall variance): dominated by the
    # O(h^2) space error at 40 cells, measured 1.6e-3 (forward) and 1.7e-3 (adjoint)
    exact = analytic.drift_diffusion_fpt_variance(L=1.0, v=1.0, D=0.5, x0=0.0, x_min=-1.0)
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, rtol=1e-6)
    assert dist.variance == pytest.approx(exact, rel=3e-3)
    assert adjoint.variance == pytest.approx(exact, rel=3e-3)


def test_two_sink_splitting_forward_vs_adjoint():
    g = Grid((uniform_axis("x", -1, 1, 40),))
    gen2 = fpe.assemble_generator(
        g, drift_diffusion_1d(0.5, 0.3), {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))}
    )
    adj = fpe.mean_first_passage_time(gen2, {"x": -0.2})
    dist = fpe.arrival_time_distribution(gen2, {"x": -0.2}, rtol=1e-6)
    assert set(dist.sink_density) == {"left", "right"}
    for label in ("left", "right"):
        # the absorbed shares come from the same linear recurrence as P and
        # telescope to s^T (-Q)^{-1} P0: measured 7e-13; 1e-9 allows for the tail share
        assert dist.splitting[label] == pytest.approx(adj.splitting[label], abs=1e-9)
    assert sum(dist.splitting.values()) == pytest.approx(1.0, abs=1e-9)  # mass balance + tail share


# ---------------------------------------------------------------------------
# mass balance and positivity
# ---------------------------------------------------------------------------
def _abp_like():
    g = Grid((uniform_axis("x", -2, 3, 40), uniform_axis("phi", -np.pi, np.pi, 16, periodic=True)))
    model = fpe.DriftDiffusionModel(
        ("x", "phi"),
        lambda x, phi: (np.cos(phi) + 0 * x, 0 * x + 0 * phi),
        lambda x, phi: {(0, 0): 0.01 + 0 * x + 0 * phi, (1, 1): 1.0 + 0 * x + 0 * phi},
    )
    return fpe.assemble_generator(g, model, {"x": (fpe.Reflecting(), fpe.Absorbing())})


@pytest.mark.parametrize("which", ["1d", "2d"])
def test_mass_balance_and_positivity_with_defaults(gen, which):
    generator = gen if which == "1d" else _abp_like()
    start = {"x": 0.0} if which == "1d" else {"x": 0.0, "phi": 0.0}
    sol = fpe.propagate(generator, start)  # defaults: BDF2, rtol 1e-4, survival_tol 1e-6
    assert sol.status == 0 and sol.survival[-1] < 1e-6
    # P and the absorbed mass use the same linear update: the balance is
    # round-off accumulated over a few hundred steps (measured ~4e-14)
    assert sol.mass_balance <= 1e-10
    assert sol.min_probability > -1e-14  # measured exactly 0
    total = sol.survival + sum(sol.absorbed.values())
    np.testing.assert_allclose(total, 1.0, atol=1e-10)


def test_implicit_euler_is_positive():
    gen2 = _abp_like()
    sol = fpe.propagate(gen2, {"x": 0.0, "phi": 0.0}, method="implicit-euler", survival_tol=1e-4)
    # (I - hQ)^{-1} >= 0 for an M-matrix Q: no negative cell beyond round-off
    assert sol.min_probability >= -1e-15


def test_closed_system_conserves_mass():
    g = Grid((uniform_axis("x", -1, 1, 30),))
    closed = fpe.assemble_generator(g, drift_diffusion_1d(0.8, 0.2))
    sol = fpe.propagate(closed, {"x": 0.0}, t_max=2.0)
    assert sol.status == 1 and sol.t[-1] >= 2.0 * (1 - 1e-12)  # stop rule allows 1e-12 round-off
    # no sinks: column sums are 0, so S stays 1 to accumulated round-off
    np.testing.assert_allclose(sol.survival, 1.0, atol=1e-12)


# ---------------------------------------------------------------------------
# explicit Euler, expm, snapshots
# ---------------------------------------------------------------------------
def test_explicit_euler_above_limit_raises(gen):
    limit = 1.0 / np.abs(gen.matrix.diagonal()).max()
    with pytest.raises(StabilityLimitError, match=r"dt=.*<= 1/max\|Q_cc\|"):
        fpe.propagate(gen, {"x": 0.0}, method="explicit-euler", dt=1.01 * limit)


def test_explicit_euler_converges_to_implicit_euler(gen):
    limit = 1.0 / np.abs(gen.matrix.diagonal()).max()
    p0 = gen.initial_distribution(x=0.0)
    n_steps = 300  # end time 300 * 0.9 * limit ~ 0.45, S ~ 0.8
    gaps = []
    for k in (1, 2, 4):
        dt = 0.9 * limit / k
        ee = fpe.propagate(gen, p0, method="explicit-euler", dt=dt, max_steps=n_steps * k)
        ie = fpe.propagate(gen, p0, method="implicit-euler", dt=dt, max_steps=n_steps * k)
        assert ee.min_probability >= 0.0  # below the limit explicit Euler is positive
        assert ee.t[-1] == pytest.approx(ie.t[-1], rel=1e-12)  # same step grid
        gaps.append(np.abs(ee.final_state - ie.final_state).sum())
    # both are first order with opposite leading errors: the gap halves with dt
    # (measured ratios within 1 % of 2)
    ratios = np.array(gaps[:-1]) / np.array(gaps[1:])
    assert np.all((ratios > 1.9) & (ratios < 2.1)), gaps


def test_expm_agrees_with_scipy_and_bdf2(gen):
    p0 = gen.initial_distribution(x=0.0)
    sol = fpe.propagate(gen, p0, method="expm", dt=0.1, t_max=1.0)
    ref = expm_multiply(gen.matrix * 1.0, p0)
    # the same expm_multiply algorithm on an augmented matrix: ~1e-13
    assert sol.survival[-1] == pytest.approx(ref.sum(), rel=1e-12)
    assert sol.mass_balance < 1e-12
    bdf = fpe.propagate(gen, p0, t_max=1.0, snapshots=[1.0], rtol=1e-7)
    # BDF2 at rtol 1e-7: measured 1.7e-6 (L1) against the exact exponential
    assert np.abs(bdf.snapshots[1.0] - ref).sum() < 5e-6


def test_snapshots_interpolate_between_steps(gen):
    p0 = gen.initial_distribution(x=0.0)
    times = [0.05, 0.333, 0.7]
    sol = fpe.propagate(gen, p0, snapshots=times, rtol=1e-6)
    assert sorted(sol.snapshots) == times
    for t in times:
        ref = expm_multiply(gen.matrix * t, p0)
        # cubic Hermite in time on top of the BDF2 error at rtol 1e-6: measured <= 1.8e-5
        assert np.abs(sol.snapshots[t] - ref).sum() < 5e-5


def test_arrival_distribution_is_consistent(gen):
    t_eval = np.linspace(0.0, 6.0, 61)
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, t_eval=t_eval)
    np.testing.assert_array_equal(dist.t, t_eval)
    assert dist.survival[0] == 1.0 and dist.density[0] == pytest.approx(0.0, abs=1e-12)
    # cdf = 1 - S to the mass balance (plus the tail continuation beyond the run)
    np.testing.assert_allclose(dist.cdf + dist.survival, 1.0, atol=1e-8)
    assert np.all(np.diff(dist.survival) <= 1e-12)  # non-increasing up to Hermite round-off
    # the density integrates to the absorbed probability (trapezoid on the 0.1
    # spacing: O(0.1^2 max|f''|/12), measured 2.4e-4)
    assert _trapezoid(dist.t, dist.density) == pytest.approx(dist.cdf[-1], abs=1e-3)
    # the median from the CDF lies where S = 1/2
    q50 = dist.quantile(0.5)
    # S = 1 - cdf to 1e-13 on the same output grid: measured 8e-14
    assert np.interp(q50, dist.t, dist.survival) == pytest.approx(0.5, abs=1e-9)
    # the quantiles field interpolates on the step grid instead: measured 2e-3 apart
    assert dist.quantiles[0.5] == pytest.approx(q50, rel=1e-2)


def test_propagate_fixed_step_hits_t_max_without_a_sliver_step(gen):
    sol = fpe.propagate(gen, {"x": 0.0}, method="implicit-euler", dt=0.1, t_max=1.0)
    # ten steps of 0.1 reach t = 1 (within round-off); no extra 1e-16 step
    steps = np.diff(sol.t)
    assert steps.min() > 0.05, steps


def test_far_field_underflow_is_harmless():
    # Wall 10 length units upstream of the start against v = 1, D = 0.5: the far
    # cells carry probabilities ~exp(-20 * 10) that underflow to subnormals/0.
    # Under np.seterr(all="raise") neither the stepper nor the residual check
    # of the linear solves may trip on that.
    far = wall_target_generator(200, x_min=-10.0)
    sol = fpe.propagate(far, {"x": 0.0})
    assert sol.status == 0 and sol.mass_balance < 1e-10  # round-off over the run
    res = fpe.mean_first_passage_time(far, {"x": 0.0})
    # the wall is irrelevant: T = (L - x0)/v up to O(h^2) (h = 0.055, measured 7.6e-4)
    assert res.value == pytest.approx(1.0, abs=3e-3)
