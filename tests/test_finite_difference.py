"""The findiff backward equation: convergence orders, agreement with the FV generator, refusals."""

import numpy as np
import pytest

import fpe
from fpe.engine.errors import ParameterError
from fpe.engine.finite_difference import backward_operator, finite_difference_mfpt
from fpe.engine.grid import Axis, stretched_axis, uniform_axis
from fpe.models.analytic import drift_diffusion_mfpt

REFLECT_ABSORB = {"x": (fpe.Reflecting(), fpe.Absorbing("target"))}


def _drift_1d(v: float, D: float) -> fpe.DriftDiffusionModel:
    return fpe.DriftDiffusionModel(("x",), drift=lambda x: (v + 0.0 * x,), diffusion=lambda x: {(0, 0): D + 0.0 * x})


@pytest.mark.parametrize("acc", [2, 4])
def test_mfpt_field_converges_at_the_stencil_order(acc):
    model = _drift_1d(0.7, 0.4)
    errors = []
    for n in (40, 80, 160):
        grid = fpe.Grid((uniform_axis("x", -1.0, 2.0, n),))
        result = finite_difference_mfpt(grid, model, REFLECT_ABSORB, initial={"x": 0.5}, acc=acc)
        exact = drift_diffusion_mfpt(L=2.0, v=0.7, D=0.4, x0=result.nodes[0], x_min=-1.0)
        errors.append(np.abs(result.field - exact).max())
        assert result.success
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # One-sided Neumann stencils are of the same order as the interior ones, so the nodal
    # maximum error must fall at the nominal order; 0.3 allows the pre-asymptotic drift.
    assert orders[-1] > acc - 0.3, (errors, orders)


def test_start_between_nodes_is_interpolated_to_fourth_order():
    model = _drift_1d(0.7, 0.4)
    exact = drift_diffusion_mfpt(L=2.0, v=0.7, D=0.4, x0=0.33, x_min=-1.0)
    errors = []
    for n in (40, 80):
        grid = fpe.Grid((uniform_axis("x", -1.0, 2.0, n),))
        errors.append(abs(finite_difference_mfpt(grid, model, REFLECT_ABSORB, initial={"x": 0.33}, acc=6).mfpt
                          - exact))
    # acc = 6 stencils leave the cubic spline's h^4 as the leading error: a factor >= 2^4 / 1.5.
    assert errors[1] < errors[0] / 10


def _cross_diffusion_model() -> fpe.DriftDiffusionModel:
    def drift(x, y):
        return 0.3 + 0.2 * np.sin(y), -0.1 * x

    def diffusion(x, y):
        return {(0, 0): 0.2 + 0.05 * x**2, (1, 1): 0.15 + 0.0 * y, (0, 1): 0.05 * np.cos(x) * np.cos(y)}

    return fpe.DriftDiffusionModel(("x", "y"), drift=drift, diffusion=diffusion)


def test_matches_the_fv_generator_with_variable_cross_diffusion_on_stretched_grids():
    model = _cross_diffusion_model()
    boundaries = {"x": (fpe.Reflecting(), fpe.Absorbing("right")), "y": (fpe.Reflecting(), fpe.Absorbing("top"))}
    start = {"x": 0.0, "y": 0.0}

    def grid(n):
        return fpe.Grid((stretched_axis("x", -1.0, 2.0, n, refine="upper", ratio=3.0),
                         stretched_axis("y", -1.0, 1.0, n, refine="upper", ratio=3.0)))

    fd = finite_difference_mfpt(grid(48), model, boundaries, initial=start, acc=4)
    fd_fine = finite_difference_mfpt(grid(72), model, boundaries, initial=start, acc=4)
    # the fourth-order solution is converged far below the FV errors tested against it
    assert abs(fd.mfpt - fd_fine.mfpt) < 1e-5 * fd_fine.mfpt
    fv_errors = []
    for n in (24, 48):
        g = grid(n)
        gen = fpe.assemble_generator(g, model, boundaries)
        result = fpe.mean_first_passage_time(gen, start, moments=1, wall_diagnostics=False)
        # compare at the centre of the cell holding the start, where the cell value is second order
        cell = tuple(int(np.searchsorted(a.edges, 0.0) - 1) for a in g.axes)
        centre = {a.name: float(a.centers[i]) for a, i in zip(g.axes, cell, strict=True)}
        reference = finite_difference_mfpt(grid(72), model, boundaries, initial=centre, acc=4)
        fv_errors.append(abs(result.field[cell] - reference.mfpt))
        split_error = abs(result.splitting_fields["top"][cell] - reference.splitting["top"])
    # the FV generator is second order: the gap to FD must shrink by ~4 per halving (>= 3 allowed)
    assert fv_errors[1] < fv_errors[0] / 3, fv_errors
    assert fv_errors[1] < 2e-3 * fd_fine.mfpt
    assert split_error < 2e-3
    assert abs(sum(fd_fine.splitting.values()) - 1.0) < 1e-8


def test_annulus_in_polar_coordinates_matches_the_exact_mfpt():
    # 2-D Brownian motion between a reflecting circle r = a and an absorbing circle r = R, in
    # (rho, phi) with the Ito drift D/rho:  T(r) = (R^2 - r^2)/(4D) + a^2/(2D) ln(r/R).
    a, R, D = 0.5, 2.0, 0.3
    model = fpe.DriftDiffusionModel(("rho", "phi"), drift=lambda rho, phi: (D / rho, 0.0 * phi),
                                    diffusion=lambda rho, phi: {(0, 0): D + 0.0 * rho, (1, 1): D / rho**2})
    exact = (R**2 - 1.0) / (4 * D) + a**2 / (2 * D) * np.log(1.0 / R)
    errors = []
    for n in (40, 80):
        grid = fpe.Grid((Axis("rho", np.linspace(a, R, n + 1), measure="radial"),
                         uniform_axis("phi", 0.0, 2 * np.pi, 12, periodic=True)))
        result = finite_difference_mfpt(grid, model, {"rho": (fpe.Reflecting(), fpe.Absorbing())},
                                        initial={"rho": 1.0, "phi": 0.3}, acc=4, moments=2)
        errors.append(abs(result.mfpt - exact))
    # fourth order (measured 1.4e-4 -> 6.6e-6, order 4.4): >= 2^3.5 per halving, and small in absolute terms
    assert errors[1] < errors[0] / 2**3.5, errors
    assert errors[1] < 1e-5 * exact
    assert np.ptp(result.field, axis=1).max() < 1e-8  # rotational symmetry is kept
    averaged = finite_difference_mfpt(grid, model, {"rho": (fpe.Reflecting(), fpe.Absorbing())},
                                      initial={"rho": 1.0}, acc=4)
    assert averaged.mfpt == pytest.approx(result.mfpt, rel=1e-10)


def test_refusals_name_the_parameter():
    model = _drift_1d(0.7, 0.4)
    grid = fpe.Grid((uniform_axis("x", -1.0, 2.0, 20),))
    with pytest.raises(ParameterError, match="acc"):
        backward_operator(grid, model, REFLECT_ABSORB, acc=3)
    with pytest.raises(ParameterError, match="D\\[x,x\\]"):
        finite_difference_mfpt(grid, _drift_1d(0.7, 0.0), REFLECT_ABSORB, initial={"x": 0.0})
    with pytest.raises(ParameterError, match="no absorbing side"):
        finite_difference_mfpt(grid, model, {"x": fpe.Reflecting()}, initial={"x": 0.0})
    with pytest.raises(ParameterError, match="initial\\['x'\\]"):
        finite_difference_mfpt(grid, model, REFLECT_ABSORB, initial={"x": 5.0})
    with pytest.raises(ParameterError, match="initial"):
        finite_difference_mfpt(grid, model, REFLECT_ABSORB, initial={"q": 0.0})
    with pytest.raises(ParameterError, match="initial"):
        finite_difference_mfpt(grid, model, REFLECT_ABSORB, initial=0.0)
    with pytest.raises(ParameterError, match=r"model\.coordinates"):
        finite_difference_mfpt(fpe.Grid((uniform_axis("y", -1.0, 2.0, 20),)), model, None, initial={"y": 0.0})
    uneven = fpe.Grid((Axis("phi", np.array([0.0, 1.0, 3.0, 2 * np.pi]), periodic=True),))
    periodic_model = fpe.DriftDiffusionModel(("phi",), drift=lambda p: (0.0 * p,), diffusion=lambda p: {(0, 0): 1.0})
    with pytest.raises(ParameterError, match=r"phi\.edges"):
        backward_operator(uneven, periodic_model)
