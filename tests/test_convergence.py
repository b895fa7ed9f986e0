"""Convergence orders against closed forms (slopes fitted on >= 3 resolutions).

Measured orders (this engine, these problems) are quoted next to each
assertion; the asserted bound leaves room for the pre-asymptotic coarse grids.
"""

import numpy as np
import pytest
import scipy.linalg
from oracles import fitted_order, wall_target_generator
from scipy.sparse.linalg import expm_multiply

import fpe
from fpe.engine.grid import Grid, stretched_axis, uniform_axis
from fpe.models import analytic
from fpe.models.parameters import FreeABPParameters

V, D, X_MIN, L, X0 = 1.0, 0.5, -1.0, 1.0, 0.0
T_EXACT = analytic.drift_diffusion_mfpt(L=L, v=V, D=D, x0=X0, x_min=X_MIN)


def _mfpt_errors(ns, scheme, stretched=False):
    errors = []
    for n in ns:
        edges = (
            stretched_axis("x", X_MIN, L, n, refine="upper", ratio=3.0).edges if stretched else None
        )
        gen = wall_target_generator(n, v=V, D=D, x_min=X_MIN, L=L, scheme=scheme, edges=edges)
        errors.append(abs(fpe.mean_first_passage_time(gen, {"x": X0}, moments=1).value - T_EXACT))
    return errors


# ---------------------------------------------------------------------------
# 1D MFPT with a reflecting wall
# ---------------------------------------------------------------------------
def test_mfpt_order_sg():
    ns = [20, 40, 80, 160]
    errors = _mfpt_errors(ns, "sg")
    order = fitted_order(ns, errors)
    # half-cell absorbing face + CIC start: measured 2.00 (errors 2.3e-3 ... 3.5e-5)
    assert order > 1.9, (errors, order)
    assert errors[-1] < 5e-5


def test_mfpt_order_sg_on_a_stretched_grid():
    ns = [20, 40, 80, 160]
    errors = _mfpt_errors(ns, "sg", stretched=True)
    # smooth tanh stretching keeps second order: measured 1.98
    assert fitted_order(ns, errors) > 1.85, errors


def test_mfpt_order_upwind():
    ns = [40, 80, 160, 320]
    errors = _mfpt_errors(ns, "upwind")
    order = fitted_order(ns, errors)
    # numerical diffusion v h / 2: first order; measured 0.94 (0.98 on 160..640)
    assert 0.85 < order < 1.1, (errors, order)


# ---------------------------------------------------------------------------
# first-passage density (inverse Gaussian; wall far away)
# ---------------------------------------------------------------------------
def test_first_passage_density_order_sg():
    # Wall at -6: the chance to reach it against v = 1 is ~exp(-v 6 / D) = 6e-6,
    # below the finest discretisation error (1.3e-3).  rtol 1e-7 keeps the time
    # error (measured 1.2e-5 relative vs rtol 1e-9) out of the spatial order.
    t_eval = np.linspace(0.2, 3.0, 15)
    exact = analytic.drift_diffusion_fpt_density(t_eval, L=L, v=V, D=D, x0=X0)
    ns = [56, 112, 224]
    errors = []
    for n in ns:
        gen = wall_target_generator(n, v=V, D=D, x_min=-6.0, L=L)
        dist = fpe.arrival_time_distribution(gen, {"x": X0}, t_eval=t_eval, rtol=1e-7)
        errors.append(np.abs(dist.density - exact).max() / exact.max())
    order = fitted_order(ns, errors)
    # measured 1.9 (relative max errors 1.9e-2, 5.1e-3, 1.3e-3)
    assert order > 1.7, (errors, order)
    assert errors[-1] < 3e-3


# ---------------------------------------------------------------------------
# Ornstein-Uhlenbeck variance
# ---------------------------------------------------------------------------
def _ou_generator(n, k=1.0, d=0.5):
    g = Grid((uniform_axis("y", -5.0, 5.0, n),))
    model = fpe.DriftDiffusionModel(("y",), lambda y: (-k * y,), lambda y: {(0, 0): d + 0 * y})
    return fpe.assemble_generator(g, model)


def _variance(p, y):
    m = p @ y
    return p @ y**2 - m * m


def test_ou_time_dependent_variance_order():
    # start at y = 0, a cell centre for odd n; t = 0.5; walls 7 stationary sigma away.
    # expm is exact in time, so the fitted slope is the spatial order.
    k, d, t = 1.0, 0.5, 0.5
    exact = float(analytic.ou_variance(t, k=k, D=d))
    ns = [21, 41, 81, 161]
    errors = []
    for n in ns:
        gen = _ou_generator(n, k, d)
        sol = fpe.propagate(gen, {"y": 0.0}, method="expm", dt=t, t_max=t)
        errors.append(abs(_variance(sol.final_state, gen.grid.axes[0].centers) - exact))
    order = fitted_order(ns, errors)
    # measured 2.00 (2.1e-2 ... 3.5e-4)
    assert order > 1.9, (errors, order)


def test_ou_variance_snapshot_from_bdf2_matches_expm():
    # the time integrator does not spoil the variance: BDF2 snapshot vs expm at
    # the same resolution, measured 2e-6 apart at rtol 1e-7
    t = 0.5
    gen = _ou_generator(41)
    y = gen.grid.axes[0].centers
    bdf = fpe.propagate(gen, {"y": 0.0}, t_max=t, snapshots=[t], rtol=1e-7)
    ref = expm_multiply(gen.matrix * t, gen.initial_distribution(y=0.0))
    assert _variance(bdf.snapshots[t], y) == pytest.approx(_variance(ref, y), abs=2e-5)


def test_ou_stationary_variance_is_spectrally_accurate():
    # For U = k y^2 / 2 on a uniform grid the face drift -k y_f equals the
    # secant -(U_R - U_L)/h, so the SG kernel is exactly exp(-U(y_c)/D): a
    # sampled Gaussian, whose centre-point variance is exact up to the Poisson
    # term exp(-2 pi^2 (D/k) / h^2) < 1e-16 and the wall truncation e^{-25} ~ 1e-11.
    # (No order to fit: the measured errors are 1.6e-11 ... 3.7e-11 at every n.)
    k, d = 1.0, 0.5
    exact = analytic.ou_stationary_variance(k=k, D=d)
    for n in (20, 40, 80):
        gen = _ou_generator(n, k, d)
        p = scipy.linalg.null_space(gen.matrix.toarray())[:, 0]
        p = p / p.sum()
        assert _variance(p, gen.grid.axes[0].centers) == pytest.approx(exact, abs=1e-9)
    # a nonlinear drift loses that exactness: tanh-confined variance converges
    # only algebraically (sanity check that the test above can fail)
    g = Grid((uniform_axis("y", -5.0, 5.0, 20),))
    model = fpe.DriftDiffusionModel(
        ("y",), lambda y: (-2.0 * np.tanh(y),), lambda y: {(0, 0): d + 0 * y}
    )
    gen = fpe.assemble_generator(g, model)
    p = scipy.linalg.null_space(gen.matrix.toarray())[:, 0]
    p = p / p.sum()
    y = g.axes[0].centers
    w = np.cosh(y) ** (-2.0 / d)  # exp(-U/D) with U = 2 log cosh y
    assert abs(_variance(p, y) - _variance(w / w.sum(), y)) > 1e-6


# ---------------------------------------------------------------------------
# free ABP mean position
# ---------------------------------------------------------------------------
def test_free_abp_mean_position_order():
    # x mean is exact for SG with x-independent V, D (B(-Pe) - B(Pe) = Pe), so the
    # error is that of <cos phi>(t) on the periodic phi grid: second order.
    v0, tau, d_t, t = 1.0, 1.0, 0.01, 1.0
    params = FreeABPParameters(v0=v0, tau_r=tau, d_trans=d_t)
    exact = float(analytic.abp_mean_position(params, t)[0])  # v0 tau (1 - e^{-t/tau})
    model = fpe.DriftDiffusionModel(
        ("x", "phi"),
        lambda x, phi: (v0 * np.cos(phi) + 0 * x, 0 * x + 0 * phi),
        lambda x, phi: {(0, 0): d_t + 0 * x + 0 * phi, (1, 1): params.d_rot + 0 * x + 0 * phi},
    )
    ns = [9, 17, 33, 65]
    errors = []
    for n in ns:
        g = Grid(
            (uniform_axis("x", -2.0, 3.0, 50), uniform_axis("phi", -np.pi, np.pi, n, periodic=True))
        )
        gen = fpe.assemble_generator(g, model)  # no sinks: finite t_max, expm exact in time
        sol = fpe.propagate(gen, {"x": 0.0, "phi": 0.0}, method="expm", dt=t, t_max=t)
        p = sol.final_state.reshape(g.shape)
        errors.append(abs(p.sum(axis=1) @ g.axes[0].centers - exact))
    order = fitted_order(ns, errors)
    # measured 2.00 (1.1e-2 ... 2.1e-4)
    assert order > 1.9, (errors, order)


# ---------------------------------------------------------------------------
# time order of the steppers (fixed dt)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(("method", "expected"), [("implicit-euler", 1.0), ("bdf2", 2.0)])
def test_time_order_fixed_step(method, expected):
    gen = wall_target_generator(40)
    p0 = gen.initial_distribution(x=-0.5)
    t_end = 1.0
    exact = expm_multiply(gen.matrix * t_end, p0).sum()  # the semi-discrete solution
    dts = [0.02, 0.01, 0.005]
    errors = []
    for dt in dts:
        sol = fpe.propagate(gen, p0, method=method, dt=dt, t_max=t_end)
        assert sol.t[-1] == pytest.approx(t_end, rel=1e-12)
        errors.append(abs(sol.survival[-1] - exact))
    order = -fitted_order(dts, errors)  # errors grow with dt
    # measured 0.99 (implicit Euler) and 2.01 (BDF2 with implicit-Euler start)
    assert order == pytest.approx(expected, abs=0.1), errors


# ---------------------------------------------------------------------------
# heavier variants
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_mfpt_order_fine_grids():
    ns = [160, 320, 640, 1280]
    sg = _mfpt_errors(ns, "sg")
    up = _mfpt_errors(ns, "upwind")
    assert fitted_order(ns, sg) > 1.95, sg  # asymptotic regime: 2.00
    assert fitted_order(ns, up) > 0.95, up  # asymptotic regime: ~0.99


@pytest.mark.slow
def test_first_passage_density_order_upwind():
    t_eval = np.linspace(0.2, 3.0, 15)
    exact = analytic.drift_diffusion_fpt_density(t_eval, L=L, v=V, D=D, x0=X0)
    ns = [224, 448, 896]
    errors = []
    for n in ns:
        gen = wall_target_generator(n, v=V, D=D, x_min=-6.0, L=L, scheme="upwind")
        dist = fpe.arrival_time_distribution(gen, {"x": X0}, t_eval=t_eval, rtol=1e-7)
        errors.append(np.abs(dist.density - exact).max() / exact.max())
    # first order once h << D/v; pre-asymptotic slope is lower (0.57 on 28..224)
    assert fitted_order(ns, errors) > 0.75, errors
