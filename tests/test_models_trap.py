"""The optical-trap model: exact reductions, channel width, 3d rotation, MFPT convergence, the wall.

Numbers quoted in comments were measured with the presets of
fpe.models.optical_trap.RESOLUTIONS (see docs/models.md for the tables).
"""

from __future__ import annotations

import numpy as np
import pytest

from fpe.engine.backward import mean_first_passage_time
from fpe.engine.spectrum import stationary_distribution
from fpe.models.formulas import (
    coarse_grained_channel_width_y2,
    coarse_grained_mean_arrival_time,
    exact_channel_width_y2_beta0,
    paper_channel_width_y2,
)
from fpe.models.optical_trap import Resolution, channel_half_width, optical_trap_generator
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_channel, optical_trap_mfpt

TRAP_CLOSURES = ("linear", "self-consistent")


# ----------------------------------------------------------------------------
# exact reductions
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("closure", TRAP_CLOSURES)
def test_xyphi_mfpt_equals_xphi_mfpt(closure):
    """(x, y, phi) reproduces (x, phi) at beta = 10, L = 100.

    The x-fluxes depend on (x, phi) only, so on the same (n_x, n_angle) the MFPT
    field of the 3d chain is the 2d field copied along y (the y- and phi-parts
    of Q^T annihilate functions constant in y): the two agree to solver
    precision, not just to discretisation accuracy.  Measured: 4e-15 relative;
    1e-10 leaves room for the residual tolerance rtol = 1e-10 of the solves.
    n_y = 8 keeps the direct solve at 1.8 s / 0.24 GB (n_y = 32: 118 s / 3.6 GB).
    """
    p = OpticalTrapParameters(beta=10.0, L=100.0)
    res = Resolution(n_x=128, n_angle=32, n_y=8)
    g2 = optical_trap_generator(p, closure=closure, coords="x,phi", resolution=res)
    g3 = optical_trap_generator(p, closure=closure, coords="x,y,phi", resolution=res)
    t2 = mean_first_passage_time(g2, {"x": 0.0}, moments=1, wall_diagnostics=False)
    t3 = mean_first_passage_time(g3, {"x": 0.0, "y": 0.0}, moments=1, wall_diagnostics=False)
    assert t3.value == pytest.approx(t2.value, rel=1e-10)
    # The whole field is y-independent, not only its value at the start.
    field = t3.field
    assert np.abs(field - field[:, :1, :]).max() <= 1e-10 * field.max()
    # Against the converged (x, phi) value (Richardson, "default"): the 128-cell
    # x-grid is first order, error ~ dx / (2 L) ~ 0.4-0.7 %; 1 % is asserted.
    ref = optical_trap_mfpt(p, closure=closure, resolution="default").mfpt
    assert t3.value == pytest.approx(ref, rel=1e-2)


@pytest.mark.parametrize("closure", TRAP_CLOSURES)
def test_closed_xyphi_y_marginal_equals_yphi_stationary(closure):
    """closed=True: summing the (x, y, phi) stationary state over x gives the (y, phi) stationary state.

    Sum over x of the x-fluxes is zero, and the y/phi-fluxes do not depend on x,
    so the x-marginal satisfies the (y, phi) balance; that stationary state is
    unique, hence equal.  Exact up to the direct solves (1e-9 of the maximum,
    measured 1e-13; conditioning of the bordered system ~1e4).
    """
    p = OpticalTrapParameters(beta=10.0, L=100.0)
    res = Resolution(n_x=8, n_angle=16, n_y=32)  # 4096 cells: the bordered direct solve has a dense row
    half = channel_half_width(p)
    g3 = optical_trap_generator(p, closure=closure, coords="x,y,phi", resolution=res, closed=True,
                                y_half_width=half)
    g2 = optical_trap_generator(p, closure=closure, coords="y,phi", resolution=res, y_half_width=half)
    with np.errstate(under="ignore"):  # the x-profile decays geometrically away from x = L
        p3 = stationary_distribution(g3).sum(axis=0)
        p2 = stationary_distribution(g2)
    assert np.abs(p3 - p2).max() <= 1e-9 * p2.max()


# ----------------------------------------------------------------------------
# channel width
# ----------------------------------------------------------------------------
def test_channel_width_beta0_matches_exact():
    """<y^2> = v0^2 tau_r / (2 eta0 (1 + eta0 tau_r)) = 43.33 at the paper's parameters, beta = 0.

    Measured -0.18 % at "default" (Richardson in dy); 0.5 % is asserted.
    Both closures coincide at beta = 0 (intensity 1), so one solve suffices.
    """
    p = OpticalTrapParameters(beta=0.0)
    exact = exact_channel_width_y2_beta0(p)
    assert exact == pytest.approx(65.0 / (2 * 0.1 * 7.5), rel=1e-14)
    channel = optical_trap_channel(p, closure="linear", resolution="default")
    assert channel.mean_y2 == pytest.approx(exact, rel=5e-3)
    assert channel.wall_mass < 1e-12  # 8 standard deviations of domain: the walls are not felt
    # The paper's eq. y2 (D'/eta0 = 650) and the coarse-grained OU value (325) are 15x and 7.5x larger.
    t_long = 1e4  # 2 eta0 t = 2000: the exponential is 0 in double precision
    assert paper_channel_width_y2(p, t_long) / exact == pytest.approx(15.0, rel=1e-12)
    assert coarse_grained_channel_width_y2(p, t_long) / exact == pytest.approx(7.5, rel=1e-12)


def test_linear_closure_channel_is_confined_by_the_clipped_intensity():
    """beta = 10: the linear intensity 1 + beta delta v0 cos(phi) < 0 for cos(phi) < -0.1 is clipped at 0.

    The model's drift uses max(I, 0) (the laser intensity cannot be negative,
    and the Monte Carlo integrates the same SDE): where I would be negative the
    trap is off, never repulsive, so the (y, phi) stationary state stays away from
    the reflecting walls and its width does not depend on Y (measured <y^2> =
    62.5 at Y = 50, 61.2 at Y = 100; unclipped, the mass piled up at the walls
    and <y^2> grew like Y^2).  The self-consistent closure has I > 0 everywhere
    (measured 53.0 / 53.5).  Coarse grids without extrapolation.
    """
    p = OpticalTrapParameters(beta=10.0)
    res = Resolution(n_x=64, n_angle=32, n_y=128)
    lin = [optical_trap_channel(p, closure="linear", resolution=res, y_half_width=y, extrapolate=False)
           for y in (50.0, 100.0)]
    sc = [optical_trap_channel(p, closure="self-consistent", resolution=res, y_half_width=y, extrapolate=False)
          for y in (50.0, 100.0)]
    for runs in (lin, sc):
        assert all(c.wall_mass < 1e-12 for c in runs)
        # dy doubles with Y at fixed n_y (first order upwind): 3 % covers the grid error.
        assert runs[1].mean_y2 == pytest.approx(runs[0].mean_y2, rel=3e-2)
    assert 40.0 < sc[0].mean_y2 < 60.0
    # Clipping switches the trap off for a range of headings: a wider channel than self-consistent.
    assert lin[0].mean_y2 > 1.1 * sc[0].mean_y2


# ----------------------------------------------------------------------------
# spherical (3d) rotation
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("closure", TRAP_CLOSURES)
@pytest.mark.parametrize("n_angle", [16, 64])
def test_3d_u_marginal_is_uniform(closure, n_angle):
    """Jacobi diffusion of u = e_x (drift -2 D_R u, D_uu = D_R (1 - u^2)) has the uniform density 1/2.

    Closed x-domain: the u-marginal of the (x, u) stationary state is uniform.
    Measured to 3e-14 at every n_angle (the discrete u-chain is in detailed
    balance with the uniform cell measure), so round-off, not discretisation, sets the tolerance.
    """
    p = OpticalTrapParameters(beta=10.0, L=100.0, rotation="3d")
    gen = optical_trap_generator(p, closure=closure, coords="x,u", resolution=Resolution(64, n_angle), closed=True)
    with np.errstate(under="ignore"):
        marginal = stationary_distribution(gen).sum(axis=0)
    density = marginal / gen.grid.axis("u").widths
    np.testing.assert_allclose(density, 0.5, rtol=1e-11)


@pytest.mark.parametrize(("beta", "L", "x_min"), [(10.0, 1000.0, -100.0), (5.0, 100.0, -20.0)])
def test_coarse_grained_3d_mfpt(beta, L, x_min):
    """Coarse-grained 3d MFPT = 3L/(v0^2 beta delta) up to the wall term of the exact walled formula.

    SG is second order here (D = 65/3 > 0): "default" Richardson error < 1e-5 relative; 1e-5 is the tolerance.
    """
    p = OpticalTrapParameters(beta=beta, L=L, x_min=x_min, rotation="3d")
    r = optical_trap_mfpt(p, closure="coarse-grained")
    assert r.mfpt == pytest.approx(coarse_grained_mean_arrival_time(p), rel=1e-5)
    open_line = coarse_grained_mean_arrival_time(p, wall=False)
    assert open_line == pytest.approx(3 * L / (beta * p.delay * p.v0**2), rel=1e-14)
    assert r.paper_formula == pytest.approx(open_line, rel=1e-14)
    if x_min == -100.0:  # v |x_min| / D = 15.4: the wall is invisible
        assert r.mfpt == pytest.approx(open_line, rel=1e-5)
    else:  # v |x_min| / D = 1.5: the wall shortens the passage by 2.8 %
        assert r.mfpt < 0.98 * open_line


# ----------------------------------------------------------------------------
# MFPT convergence
# ----------------------------------------------------------------------------
CLOSURES = ("linear", "self-consistent", "coarse-grained")


def _default_vs_fine(closure: str, L: float) -> tuple[float, float]:
    p = OpticalTrapParameters(beta=10.0, L=L)
    default = optical_trap_mfpt(p, closure=closure, resolution="default")
    fine = optical_trap_mfpt(p, closure=closure, resolution="fine")
    return default, fine


@pytest.mark.parametrize("closure", CLOSURES)
def test_mfpt_default_agrees_with_fine_L100(closure):
    """Richardson "default" vs Richardson "fine" within 0.1 % (measured <= 4.7e-4, linear closure).

    Also: the observed order in dx is ~1 for the microscopic closures (D_T = 0:
    x-transport is upwinded) and ~2 for the coarse-grained one (D = 32.5: SG is central).
    """
    default, fine = _default_vs_fine(closure, 100.0)
    assert default.extrapolated and fine.extrapolated
    assert default.mfpt == pytest.approx(fine.mfpt, rel=1e-3)
    expected_order = 2.0 if closure == "coarse-grained" else 1.0
    # measured 1.002 (linear), 1.07 (self-consistent), 1.998 (coarse-grained)
    assert default.observed_order == pytest.approx(expected_order, abs=0.15)
    # the stated error estimate is an honest bound on the distance to the finer answer (x2 safety)
    assert abs(default.mfpt - fine.mfpt) <= 2 * default.grid_error_estimate + 1e-9 * fine.mfpt


@pytest.mark.slow
@pytest.mark.parametrize("closure", CLOSURES)
def test_mfpt_default_agrees_with_fine_L1000(closure):
    """Same at the paper's L = 1000 (fine grid: 131k cells, 2-10 s each depending on load)."""
    default, fine = _default_vs_fine(closure, 1000.0)
    assert default.mfpt == pytest.approx(fine.mfpt, rel=1e-3)


def test_wall_position_has_a_visible_effect():
    """beta = 5, L = 100: moving the wall from -100 to -20 changes the MFPT by more than the grid error.

    Self-consistent: 141.68 -> 140.21 (1 %), grid error 0.04; the wall layer
    holds 14 % of the occupation time at x_min = -20 (0.18 % at -100).
    Coarse-grained: 40.00 -> 38.88 (exact walled formula).  Linear: no effect
    (49.4762 vs 49.4764): its drift 5 e^2 + 0.9 e is bounded below by
    -0.9^2/20 = -0.04, so the particle almost never travels 20 sigma backwards.
    """
    results = {}
    for x_min in (-20.0, -100.0):
        p = OpticalTrapParameters(beta=5.0, L=100.0, x_min=x_min)
        results[x_min] = {c: optical_trap_mfpt(p, closure=c) for c in CLOSURES}
    for closure in ("self-consistent", "coarse-grained"):
        near, far = results[-20.0][closure], results[-100.0][closure]
        grid_error = max(near.grid_error_estimate, far.grid_error_estimate)
        assert far.mfpt - near.mfpt > 10 * grid_error  # the wall shortens the passage
        frac_near = near.result.diagnostics["wall_layer_fraction"]["x.lower"]
        frac_far = far.result.diagnostics["wall_layer_fraction"]["x.lower"]
        assert frac_near > 10 * frac_far
    assert results[-20.0]["self-consistent"].result.diagnostics["wall_layer_fraction"]["x.lower"] > 0.05
    p = OpticalTrapParameters(beta=5.0, L=100.0, x_min=-20.0)
    assert results[-20.0]["coarse-grained"].mfpt == pytest.approx(coarse_grained_mean_arrival_time(p), rel=1e-5)
    lin_near, lin_far = results[-20.0]["linear"], results[-100.0]["linear"]
    assert lin_near.mfpt == pytest.approx(lin_far.mfpt, rel=2 * lin_far.grid_error_estimate / lin_far.mfpt)
    assert lin_near.result.diagnostics["wall_layer_fraction"]["x.lower"] < 1e-30
