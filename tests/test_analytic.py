"""Oracles in fpe.models.analytic checked against independent numerics (quadrature, ODEs, SDEs)."""

import math

import numpy as np
import pytest
from scipy import integrate

from fpe.engine.errors import ParameterError
from fpe.models import analytic as A
from fpe.models.parameters import FreeABPParameters

# A moderate drift-diffusion case (Peclet number v (L - x0) / D = 8) for the quadratures.
L, V, D, X0 = 10.0, 2.0, 2.5, 0.0


def _quad(f, a, b, **kw):
    val, _ = integrate.quad(f, a, b, epsabs=0.0, epsrel=1e-12, limit=400, **kw)
    return val


def _density(t, **kw):
    return float(A.drift_diffusion_fpt_density(t, **kw))


# ----------------------------------------------------------------------------- no wall
def test_density_normalised_mean_variance():
    kw = dict(L=L, v=V, D=D, x0=X0)
    mean = A.drift_diffusion_mfpt(**kw)
    var = A.drift_diffusion_fpt_variance(**kw)
    assert mean == pytest.approx((L - X0) / V, rel=1e-15)
    assert var == pytest.approx(2 * D * (L - X0) / V**3, rel=1e-15)
    # Integrate to mean + 60 sd: the neglected tail is < exp(-100).  quad's error
    # estimate is ~1e-12 relative, so 1e-9 leaves room for round-off.
    top = mean + 60 * math.sqrt(var)
    pts = [0.5 * mean, mean, 2 * mean]
    mass = _quad(lambda t: _density(t, **kw), 0, top, points=pts)
    m1 = _quad(lambda t: t * _density(t, **kw), 0, top, points=pts)
    m2 = _quad(lambda t: t * t * _density(t, **kw), 0, top, points=pts)
    assert mass == pytest.approx(1.0, rel=1e-9)
    assert m1 == pytest.approx(mean, rel=1e-9)
    assert m2 - m1**2 == pytest.approx(var, rel=1e-8)  # variance: one cancellation more
    assert A.drift_diffusion_fpt_second_moment(**kw) == pytest.approx(m2, rel=1e-9)


@pytest.mark.parametrize("v", [2.0, 0.0, -0.3])
def test_survival_is_one_minus_integrated_density(v):
    kw = dict(L=L, v=v, D=D, x0=X0)
    ts = np.array([0.05, 0.5, 2.0, 5.0, 20.0])
    surv = A.drift_diffusion_survival(ts, **kw)
    for t, s in zip(ts, surv, strict=True):
        absorbed = _quad(lambda u: _density(u, **kw), 0, t)
        # quad is good to ~1e-12 relative of the absorbed mass; S is O(1) here.
        assert s == pytest.approx(1.0 - absorbed, abs=1e-11)
    assert A.drift_diffusion_survival(0.0, **kw) == 1.0


def test_survival_tail_keeps_relative_accuracy():
    """Deep in the tail (S ~ 1e-30) S must equal the integral of the density beyond t."""
    kw = dict(L=L, v=V, D=D, x0=X0)
    t = 150.0  # thirty times the mean
    s = float(A.drift_diffusion_survival(t, **kw))
    assert 1e-40 < s < 1e-20
    tail = _quad(lambda u: _density(u, **kw), t, t + 300.0)
    # the erfcx branch loses ~ eps * v t / a relative accuracy (here ~ 1e-15);
    # 1e-9 is the quadrature's relative accuracy on a fast-decaying integrand.
    assert s == pytest.approx(tail, rel=1e-9)


def test_negative_drift_is_defective():
    kw = dict(L=L, v=-0.3, D=D, x0=X0)
    p_hit = A.drift_diffusion_hitting_probability(**kw)
    assert p_hit == pytest.approx(math.exp(-0.3 * L / D), rel=1e-15)
    # ∫ f = P(hit): integrate in log t to capture the long t^{-3/2} e^{-v^2 t/4D} tail.
    mass = _quad(lambda s: math.exp(s) * _density(math.exp(s), **kw), -8.0, 12.0)
    assert mass == pytest.approx(p_hit, rel=1e-9)  # quad accuracy, smooth integrand
    s_inf = float(A.drift_diffusion_survival(1e7, **kw))
    assert s_inf == pytest.approx(1.0 - p_hit, rel=1e-12)  # remaining tail ~ e^{-9e4}
    assert A.drift_diffusion_mfpt(**kw) == math.inf
    assert A.drift_diffusion_mfpt(L=L, v=0.0, D=D) == math.inf
    assert A.drift_diffusion_hitting_probability(L=L, v=0.0, D=D) == 1.0


def test_extreme_times_do_not_raise():
    # conftest makes every floating-point exception raise; these must underflow quietly.
    t = np.array([0.0, 1e-300, 1e-8, 1e3, 1e12])
    for v in (5.0, 0.0, -5.0):
        f = A.drift_diffusion_fpt_density(t, L=1000.0, v=v, D=32.5)
        s = A.drift_diffusion_survival(t, L=1000.0, v=v, D=32.5)
        assert np.all(np.isfinite(f)) and np.all((s >= 0) & (s <= 1))
    assert A.drift_diffusion_fpt_density(1e-8, L=1000.0, v=5.0, D=32.5) == 0.0


# ----------------------------------------------------------------------------- wall
def _shooting_moments(L_, v, D_, x_min, x0):
    """T1, T2 at x0 from D T'' + v T' = -n T_{n-1}, T(L) = 0, T'(x_min) = 0.

    The problem is linear: integrate from the wall with T'(x_min) = 0 and a trial
    T(x_min); adding the constant that makes T(L) = 0 solves it (constants solve
    the homogeneous equation).  Done for T1, then for T2 with the true T1.
    """

    def rhs(x, y):
        return [y[1], (-1.0 - v * y[1]) / D_, y[3], (-2.0 * y[0] - v * y[3]) / D_]

    def shoot(c1):
        with np.errstate(under="ignore"):  # scipy's step-size control underflows harmlessly
            return integrate.solve_ivp(rhs, (x_min, L_), [c1, 0.0, 0.0, 0.0], method="DOP853",
                                       rtol=1e-13, atol=1e-14, dense_output=True)

    c1 = -shoot(0.0).y[0, -1]
    sol = shoot(c1)
    c2 = -sol.y[2, -1]
    y = sol.sol(x0)
    return y[0], y[2] + c2


@pytest.mark.parametrize("v", [0.7, 0.05, -0.3, 0.0])
def test_wall_moments_solve_the_backward_equations(v):
    L_, D_, x_min = 3.0, 0.4, -2.0  # Peclet |v| (L - x_min)/D = 8.75, 0.63, 3.75, 0
    x0 = np.linspace(x_min, L_, 11)
    ref1, ref2 = _shooting_moments(L_, v, D_, x_min, x0)
    t1 = A.drift_diffusion_mfpt(L=L_, v=v, D=D_, x0=x0, x_min=x_min)
    t2 = A.drift_diffusion_fpt_second_moment(L=L_, v=v, D=D_, x0=x0, x_min=x_min)
    # DOP853 at rtol=1e-13 over a smooth solution: global error well below 1e-10
    # of the largest value; the dense-output interpolant is of the same order.
    np.testing.assert_allclose(t1, ref1, rtol=0, atol=1e-10 * ref1.max())
    np.testing.assert_allclose(t2, ref2, rtol=0, atol=1e-10 * ref2.max())
    assert t1[-1] == 0.0
    assert abs(t2[-1]) < 1e-13 * ref2.max()  # round-off of the closed form at x0 = L


def test_wall_closed_form_matches_textbook_expression():
    L_, v, D_, x_min, x0 = 3.0, 0.7, 0.4, -2.0, 0.5
    ref = (L_ - x0) / v + D_ / v**2 * (math.exp(-v * (L_ - x_min) / D_)
                                       - math.exp(-v * (x0 - x_min) / D_))
    # the textbook form has a 1/v^2 cancellation of ~ 1 digit here
    assert A.drift_diffusion_mfpt(L=L_, v=v, D=D_, x0=x0, x_min=x_min) == pytest.approx(
        ref, rel=1e-13)


def test_far_wall_recovers_open_line():
    kw = dict(L=L, v=V, D=D, x0=X0)
    for x_min in (-5.0, -20.0, -60.0):
        t1 = A.drift_diffusion_mfpt(**kw, x_min=x_min)
        var = A.drift_diffusion_fpt_variance(**kw, x_min=x_min)
        gap = math.exp(-V * abs(x_min) / D)  # size of the wall correction
        # the wall shortens the passage and its effect decays like e^{-v |x_min| / D}
        assert t1 <= A.drift_diffusion_mfpt(**kw)
        assert abs(t1 - L / V) <= 2 * D / V**2 * gap + 1e-13 * L / V
        assert var == pytest.approx(2 * D * L / V**3, rel=10 * gap + 1e-12)


def test_zero_drift_limit_is_continuous():
    L_, D_, x_min = 1000.0, 32.5, -100.0
    b, a = L_ - x_min, -x_min
    t1_0 = (b * b - a * a) / (2 * D_)
    t2_0 = (b * b / D_) ** 2 * (5 - 6 * (a / b) ** 2 + (a / b) ** 4) / 12
    for v in (0.0, 1e-14, -1e-14, 1e-9, -1e-9):
        t1 = A.drift_diffusion_mfpt(L=L_, v=v, D=D_, x_min=x_min)
        t2 = A.drift_diffusion_fpt_second_moment(L=L_, v=v, D=D_, x_min=x_min)
        # first-order change is ~ z = v b / D <= 3.4e-7 relative; the round-off
        # target is 1e-14.  rel=1e-6 admits the physical O(z) change only.
        assert t1 == pytest.approx(t1_0, rel=1e-6)
        assert t2 == pytest.approx(t2_0, rel=1e-6)
    assert A.drift_diffusion_mfpt(L=L_, v=0.0, D=D_, x_min=x_min) == pytest.approx(t1_0, rel=1e-15)


@pytest.mark.parametrize("z", [1.0, -1.0])
def test_second_moment_continuous_across_series_switch(z):
    # |z| = 1 is where the Taylor series hands over to the closed form.
    L_, D_, x_min = 2.0, 1.0, -1.0
    v = z * D_ / (L_ - x_min)
    x0 = np.array([-1.0, 0.0, 1.5])
    lo = A.drift_diffusion_fpt_second_moment(L=L_, v=v * (1 - 1e-12), D=D_, x0=x0, x_min=x_min)
    hi = A.drift_diffusion_fpt_second_moment(L=L_, v=v * (1 + 1e-12), D=D_, x0=x0, x_min=x_min)
    # both branches are accurate to ~1e-14 at |z| = 1; the true change is ~1e-12
    np.testing.assert_allclose(lo, hi, rtol=1e-11)


def test_strong_negative_drift_overflows_to_inf():
    t1 = A.drift_diffusion_mfpt(L=1000.0, v=-50.0, D=1.0, x_min=-100.0)
    t2 = A.drift_diffusion_fpt_second_moment(L=1000.0, v=-50.0, D=1.0, x_min=-100.0)
    assert t1 == math.inf and t2 == math.inf


# ----------------------------------------------------------------------------- OU
def test_ou_moments_solve_moment_odes():
    k, D_, y0 = 0.3, 0.7, 2.0
    ts = np.linspace(0, 20, 41)
    with np.errstate(under="ignore"):  # scipy's step-size control underflows harmlessly
        sol = integrate.solve_ivp(lambda t, m: [-k * m[0], -2 * k * m[1] + 2 * D_], (0, 20),
                                  [y0, 0.0], t_eval=ts, rtol=1e-12, atol=1e-14)
    # rtol=1e-12 in the integrator; 1e-9 covers its global error accumulation
    np.testing.assert_allclose(A.ou_mean(ts, y0=y0, k=k), sol.y[0], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(A.ou_variance(ts, k=k, D=D_), sol.y[1], rtol=1e-9, atol=1e-13)
    assert A.ou_stationary_variance(k=k, D=D_) == pytest.approx(D_ / k, rel=1e-15)
    # small-t accuracy (expm1): Var = 2 D t (1 - k t + ...)
    assert A.ou_variance(1e-12, k=k, D=D_) == pytest.approx(2 * D_ * 1e-12, rel=1e-11)
    np.testing.assert_allclose(A.ou_variance([0.0, 3.0], k=0.0, D=D_), [0.0, 6 * D_], rtol=1e-15)


# ----------------------------------------------------------------------------- ABP
def test_abp_mean_is_paper_eq_mean():
    p = FreeABPParameters(v0=1.0, tau_r=65.0)
    t = np.array([0.0, 1e-10, 65.0, 1e4])
    m = A.abp_mean_position(p, t)
    assert m.shape == (4, 2)
    np.testing.assert_allclose(m[:, 0], -65.0 * np.expm1(-t / 65.0), rtol=1e-14)
    assert m[1, 0] == pytest.approx(1e-10, rel=1e-9)  # ballistic start, kept by expm1
    np.testing.assert_array_equal(m[:, 1], 0.0)


def test_abp_2d_mean_and_msd_by_simulation(rng):
    tau, v0, dt_ = 2.0, 1.5, 0.01
    p = FreeABPParameters(v0=v0, tau_r=tau, d_trans=0.1)
    n, steps = 20000, 200
    phi0 = 0.7
    phi = np.full(n, phi0)
    x = np.zeros((n, 2))
    for _ in range(steps):
        # midpoint orientation: exact Brownian bridge mean, O(dt^2) propulsion error
        dphi = math.sqrt(2 * dt_ / tau) * rng.standard_normal(n)
        mid = phi + 0.5 * dphi
        x[:, 0] += v0 * np.cos(mid) * dt_
        x[:, 1] += v0 * np.sin(mid) * dt_
        x += math.sqrt(2 * 0.1 * dt_) * rng.standard_normal((n, 2))
        phi += dphi
    t = steps * dt_
    mean = A.abp_mean_position(p, t, phi0=phi0)
    se = x.std(axis=0, ddof=1) / math.sqrt(n)
    # 4 standard errors: a fixed-seed test that fails with probability ~6e-5 per
    # component; the time-stepping bias (~1e-4 of the signal) is far smaller.
    np.testing.assert_array_less(np.abs(x.mean(axis=0) - mean), 4 * se)
    r2 = (x**2).sum(axis=1)
    assert abs(r2.mean() - A.abp_msd(p, t)) < 4 * r2.std(ddof=1) / math.sqrt(n)


def _sphere_step(e, d_rot, dt_, rng):
    # Stratonovich rotation by a small random angle: Rodrigues formula about the
    # Gaussian axis w, |w| ~ sqrt(2 D_R dt), exact in distribution for small steps.
    w = math.sqrt(2 * d_rot * dt_) * rng.standard_normal(e.shape)
    ang = np.linalg.norm(w, axis=1, keepdims=True)
    k = w / ang
    cos, sin = np.cos(ang), np.sin(ang)
    return e * cos + np.cross(k, e) * sin + k * (k * e).sum(axis=1, keepdims=True) * (1 - cos)


def test_orientation_autocorrelation_3d(rng):
    tau, v0, dt_ = 2.0, 1.0, 0.01
    p = FreeABPParameters(v0=v0, tau_r=tau, rotation="3d")
    assert p.d_rot == pytest.approx(1 / (2 * tau))
    n, steps = 20000, 200
    theta0, phi0 = 1.1, 0.4
    e0 = np.array([math.sin(theta0) * math.cos(phi0), math.sin(theta0) * math.sin(phi0),
                   math.cos(theta0)])
    e = np.tile(e0, (n, 1))
    x = np.zeros(n)
    for _ in range(steps):
        new = _sphere_step(e, p.d_rot, dt_, rng)
        x += v0 * 0.5 * (e[:, 0] + new[:, 0]) * dt_  # trapezoid, O(dt^2) bias
        e = new
    t = steps * dt_
    corr = e @ e0
    # 4 SE, as above (fixed seed).
    se = corr.std(ddof=1) / math.sqrt(n)
    assert abs(corr.mean() - float(A.abp_orientation_autocorrelation(p, t))) < 4 * se
    mean_x = A.abp_mean_position(p, t, phi0=phi0, theta0=theta0)[0]
    assert abs(x.mean() - mean_x) < 4 * x.std(ddof=1) / math.sqrt(n)


def test_msd_3d_is_two_thirds_of_3d_active_msd():
    p2 = FreeABPParameters(v0=1.0, tau_r=3.0, rotation="2d")
    p3 = FreeABPParameters(v0=1.0, tau_r=3.0, rotation="3d", d_trans=0.2)
    t = np.array([1e-6, 0.1, 3.0, 300.0])
    x = t / 3
    bracket = np.where(x < 1e-3, x**2 / 2 - x**3 / 6 + x**4 / 24, x - 1 + np.exp(-x))
    active3d = 2 * 9.0 * bracket
    # 2/3 of the 3D active MSD plus 4 D_T t.  The reference cancels catastrophically
    # at t = 1e-6 (relative error ~ eps/x^2 ~ 1e-3), so it is written with the
    # Taylor series there; 1e-12 is then round-off.
    np.testing.assert_allclose(A.abp_msd(p3, t), 4 * 0.2 * t + 2 / 3 * active3d, rtol=1e-12)
    # the 2d active part is the 3D expression itself: 2 v0^2 tau^2 (...)
    np.testing.assert_allclose(A.abp_msd(p2, t), active3d, rtol=1e-12)
    # ballistic limit, exact to round-off with the series: (2/d) v0^2 t^2
    assert float(A.abp_msd(p2, 1e-9)) == pytest.approx(1e-18, rel=1e-8)


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: A.drift_diffusion_fpt_density(1.0, L=1.0, v=1.0, D=0.0), "D"),
        (lambda: A.drift_diffusion_fpt_density(1.0, L=1.0, v=1.0, D=1.0, x0=1.0), "x0"),
        (lambda: A.drift_diffusion_fpt_density(-1.0, L=1.0, v=1.0, D=1.0), "t"),
        (lambda: A.drift_diffusion_survival([1.0, np.nan], L=1.0, v=1.0, D=1.0), "t"),
        (lambda: A.drift_diffusion_survival("x", L=1.0, v=1.0, D=1.0), "t"),
        (lambda: A.drift_diffusion_hitting_probability(L=1.0, v=np.inf, D=1.0), "v"),
        (lambda: A.drift_diffusion_mfpt(L=1.0, v=1.0, D=1.0, x0=2.0), "x0"),
        (lambda: A.drift_diffusion_mfpt(L=1.0, v=1.0, D=1.0, x0=-2.0, x_min=-1.0), "x0"),
        (lambda: A.drift_diffusion_mfpt(L=1.0, v=1.0, D=1.0, x0=0.0, x_min=2.0), "x_min"),
        (lambda: A.drift_diffusion_fpt_second_moment(L="a", v=1.0, D=1.0), "L"),
        (lambda: A.drift_diffusion_fpt_variance(L=1.0, v=1.0, D=-1.0), "D"),
        (lambda: A.ou_mean(1.0, y0=0.0, k=-1.0), "k"),
        (lambda: A.ou_variance(1.0, k=1.0, D=-1.0), "D"),
        (lambda: A.ou_stationary_variance(k=0.0, D=1.0), "k"),
        (lambda: A.abp_mean_position(object(), 1.0), "params"),
        (lambda: A.abp_mean_position(FreeABPParameters(), 1.0, theta0=1.0), "theta0"),
        (lambda: A.abp_msd(FreeABPParameters(), -1.0), "t"),
        (lambda: A.abp_orientation_autocorrelation(FreeABPParameters(), np.inf), "t"),
    ],
)
def test_parameter_errors_name_the_parameter(call, name):
    with pytest.raises(ParameterError) as info:
        call()
    assert info.value.name == name
    assert info.value.allowed
