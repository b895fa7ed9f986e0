"""Free active Brownian particle by forward propagation: paper eq. ``mean``.

<x(t)> = v0 tau_r (1 - exp(-t/tau_r)) from x = 0, phi(0) = 0 (2d) and
<x(t)> = v0 tau_r (1 - exp(-t/tau_r)) u0 from u(0) = u0 (3d, u = e_x, Jacobi
diffusion with tau_r = 1/(2 D_R)).  Built directly with fpe.DriftDiffusionModel.

Why the tolerance is met on coarse grids: with D_T = 0 the x-transport is
upwinded on a uniform grid, for which d/dt sum_i x_i P_i = sum_i v_i P_i
exactly (no x-discretisation error in the mean while no mass reaches a wall),
so only the angular discretisation (relaxation rate of <cos phi> is
D_R (1 - O(h^2))) and the time stepper (rtol 1e-4 per step) enter.
"""

from __future__ import annotations

import numpy as np

import fpe
from fpe.models.analytic import abp_mean_position
from fpe.models.parameters import FreeABPParameters

TIMES = (10.0, 65.0, 150.0)


def _propagate_mean_x(generator, initial, times):
    sol = fpe.propagate(generator, initial, t_max=max(times), snapshots=times)
    x = generator.grid.axis("x").centers
    out = []
    for t in times:
        state = generator.expand(sol.snapshots[t], fill=0.0)  # active-cell vector -> grid shape, x first
        marginal = state.reshape(state.shape[0], -1).sum(axis=1)
        out.append(float(marginal @ x / marginal.sum()))
    return np.array(out), sol


def test_free_abp_2d_mean_position():
    params = FreeABPParameters(v0=1.0, tau_r=65.0)
    n_phi = 32
    h = 2 * np.pi / n_phi
    # phi axis shifted by h/2 so that phi = 0 is a cell centre (the start is the cell containing 0)
    grid = fpe.Grid((fpe.uniform_axis("x", -160.0, 160.0, 160),
                     fpe.uniform_axis("phi", -h / 2, 2 * np.pi - h / 2, n_phi, periodic=True)))
    v0, d_r = params.v0, params.d_rot
    model = fpe.DriftDiffusionModel(("x", "phi"), lambda x, phi: (v0 * np.cos(phi), 0.0),
                                    lambda x, phi: {(1, 1): d_r}, name="free-abp")
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Reflecting())})
    with np.errstate(under="ignore"):  # probabilities far from the front underflow to 0
        mean_x, sol = _propagate_mean_x(gen, {"x": 0.0, "phi": 0.0}, TIMES)
    exact = abp_mean_position(params, np.array(TIMES))[:, 0]
    # closed form v0 tau_r (1 - e^{-t/tau_r}) by hand, as printed in the paper
    np.testing.assert_allclose(exact, 65.0 * -np.expm1(-np.array(TIMES) / 65.0), rtol=1e-14)
    # issue requirement 0.5 %; measured <= 0.15 % (angular grid, 32 cells)
    np.testing.assert_allclose(mean_x, exact, rtol=5e-3)
    assert sol.mass_balance < 1e-8  # closed domain: mass is conserved


def test_free_abp_3d_mean_position():
    """Spherical rotation from u(0) = 1 (e along x): <x(t)> = v0 tau_r (1 - e^{-t/tau_r}) as in 2d."""
    params = FreeABPParameters(v0=1.0, tau_r=65.0, rotation="3d")
    grid = fpe.Grid((fpe.uniform_axis("x", -160.0, 160.0, 160), fpe.uniform_axis("u", -1.0, 1.0, 32)))
    v0, d_r = params.v0, params.d_rot
    model = fpe.DriftDiffusionModel(("x", "u"), lambda x, u: (v0 * u, -2.0 * d_r * u),
                                    lambda x, u: {(1, 1): d_r * (1.0 - u * u)}, name="free-abp-3d")
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Reflecting())})
    u_axis = gen.grid.axis("u")
    u0 = float(u_axis.centers[-1])  # the start cell is the last u-cell; its centre is 1 - 1/32
    with np.errstate(under="ignore"):
        mean_x, _ = _propagate_mean_x(gen, {"x": 0.0, "u": 1.0}, TIMES)
    exact = abp_mean_position(params, np.array(TIMES), theta0=np.pi / 2)[:, 0] * u0
    # 0.5 % as in 2d (measured <= 2e-4 against the start cell's centre u0)
    np.testing.assert_allclose(mean_x, exact, rtol=5e-3)
