"""Fluxes into curved absorbing regions (pure advection and diffusive cut faces), and the kappa reconstruction.

``region_boundary="crossing"`` (Shortley--Weller) and ``scheme="sg-upwind3"``
of :func:`fpe.assemble_generator`; measured numbers in docs/numerics.md and
docs/models.md.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import drift_diffusion_1d

import fpe
from fpe.engine.errors import NegativeProbabilityError, ParameterError
from fpe.engine.grid import Grid, stretched_axis, uniform_axis
from fpe.engine.schemes import upwind3_weights

COLUMN_TOL = 1e-12  # a few hundred ulp of the largest rate, see tests/test_assembly.py


def _advection_1d(n, boundary, velocity=0.7, region=lambda x: x > 0.537, scheme="sg", axis=None):
    grid = Grid((axis or uniform_axis("x", 0.0, 1.0, n),))
    return fpe.assemble_generator(grid, drift_diffusion_1d(velocity, 0.0), absorbing_regions={"target": region},
                                  region_boundary=boundary, scheme=scheme)


@pytest.mark.parametrize("n", [7, 16, 33])
def test_crossing_makes_linear_transport_exact(n):
    """T(x0) = (b - x0)/V for transport at speed V towards a region starting at b (not on a face).

    With the crossing point the backward solution is exact for linear T (round-off only); the
    staircase puts the boundary on the cell face, an O(h) error.
    """
    b, v, x0 = 0.537, 0.7, 0.2
    exact = (b - x0) / v
    crossing = fpe.mean_first_passage_time(_advection_1d(n, "crossing"), {"x": x0}).value
    staircase = fpe.mean_first_passage_time(_advection_1d(n, "staircase"), {"x": x0}).value
    assert crossing == pytest.approx(exact, rel=1e-9)  # exact up to bisection (2^-40) and round-off
    assert abs(staircase - exact) > 1e-3 / n  # the staircase is off by a fraction of a cell


def test_crossing_keeps_conservation_and_positivity():
    grid = Grid((uniform_axis("x", -2, 2, 24), uniform_axis("y", -2, 2, 20),
                 uniform_axis("phi", 0, 2 * np.pi, 8, periodic=True)))
    model = fpe.DriftDiffusionModel(("x", "y", "phi"),
                                    lambda x, y, phi: (np.cos(phi) + 0 * x * y, np.sin(phi) + 0 * x * y, 0 * phi),
                                    lambda x, y, phi: {(2, 2): 0.3 + 0 * x * y * phi})

    def disk(x, y, phi):
        return x**2 + y**2 < 0.81 + 0 * phi

    gen = fpe.assemble_generator(grid, model, absorbing_regions={"disk": disk}, region_boundary="crossing")
    staircase = fpe.assemble_generator(grid, model, absorbing_regions={"disk": disk})
    assert gen.column_sum_residual() < COLUMN_TOL
    assert gen.is_m_matrix and np.all(gen.sinks["disk"] >= 0)
    # only the absorption rates change: every boundary cell absorbs at least as fast as on the staircase
    assert np.all(gen.sinks["disk"] >= staircase.sinks["disk"] - 1e-12)
    assert np.any(gen.sinks["disk"] > 1.01 * staircase.sinks["disk"])


def test_crossing_ignores_mask_regions():
    """An array mask has no boundary to locate: the staircase is kept (identical generator)."""
    grid = Grid((uniform_axis("x", 0.0, 1.0, 10),))
    mask = grid.center_coordinates()[0] > 0.537
    gens = [fpe.assemble_generator(grid, drift_diffusion_1d(0.7, 0.0), absorbing_regions={"t": mask},
                                   region_boundary=rb) for rb in ("staircase", "crossing")]
    assert (gens[0].matrix != gens[1].matrix).nnz == 0
    np.testing.assert_array_equal(gens[0].sinks["t"], gens[1].sinks["t"])


def test_region_boundary_is_validated():
    with pytest.raises(ParameterError, match="region_boundary"):
        _advection_1d(8, "cut-cell")


# ---------------------------------------------------------------------------
# kappa reconstruction ("sg-upwind3")
# ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
# Coefficients rounded to 1e-6: a drawn b = 1e-300 would make the test's own products underflow.
@given(st.lists(st.floats(0.05, 2.0), min_size=3, max_size=3), st.sampled_from([1.0 / 3.0, 1.0, -1.0]),
       st.floats(-3, 3).map(lambda v: round(v, 6)), st.floats(-3, 3).map(lambda v: round(v, 6)))
def test_upwind3_weights_reproduce_linear_profiles(gaps, kappa, a, b):
    """Weights sum to zero and reconstruct psi = a + b q at the face exactly, on any spacing."""
    q_far = 0.0
    q_up = q_far + gaps[0]
    q_face = q_up + 0.5 * gaps[1]
    q_down = q_up + gaps[1] + gaps[2]
    w = upwind3_weights(np.array(q_far), np.array(q_up), np.array(q_down), np.array(q_face), kappa)
    assert abs(sum(w)) < 1e-12
    psi = [a + b * q for q in (q_far, q_up, q_down)]
    assert sum(wi * p for wi, p in zip(w, psi, strict=True)) == pytest.approx(b * (q_face - q_up), abs=1e-9)


@pytest.mark.parametrize("boundary", ["staircase", "crossing"])
def test_upwind3_conserves_probability(boundary):
    axis = stretched_axis("x", 0.0, 1.0, 20, refine="upper", ratio=4.0)
    gen = _advection_1d(20, boundary, scheme="sg-upwind3", axis=axis)
    assert gen.column_sum_residual() < COLUMN_TOL
    assert not gen.is_m_matrix  # the far-upwind weight is negative: documented, not a positive scheme
    grid = Grid((uniform_axis("x", 0.0, 1.0, 16),))
    outflow = fpe.assemble_generator(grid, drift_diffusion_1d(0.7, 0.0), {"x": (fpe.Reflecting(), fpe.Absorbing())},
                                     scheme="sg-upwind3")
    assert outflow.column_sum_residual() < COLUMN_TOL


def test_upwind3_forward_point_start_undershoots():
    """A point start is a discontinuity: the linear kappa scheme undershoots and the forward solver says so."""
    grid = Grid((uniform_axis("x", 0.0, 1.0, 64),))
    gen = fpe.assemble_generator(grid, drift_diffusion_1d(1.0, 0.0), {"x": (fpe.Reflecting(), fpe.Absorbing())},
                                 scheme="sg-upwind3")
    with pytest.raises(NegativeProbabilityError):
        fpe.propagate(gen, gen.initial_distribution(x=0.3), t_max=0.5)


def _diffusion_1d(n, boundary, velocity, diffusion, b=0.537, axis=None):
    grid = Grid((axis or uniform_axis("x", 0.0, 1.0, n),))
    return fpe.assemble_generator(grid, drift_diffusion_1d(velocity, diffusion),
                                  absorbing_regions={"target": lambda x: x > b}, region_boundary=boundary)


@pytest.mark.parametrize("n", [7, 16, 33])
def test_crossing_makes_pure_diffusion_exact_for_quadratic_t(n):
    """D T'' = -1, reflecting at 0, T = 0 at b (between centres): T(x) = (b^2 - x^2)/(2D), a quadratic.

    The Shortley--Weller rates 2D/(s(s + h)), 2D/(h(s + h)) make the three-point stencil exact for it
    (round-off); the staircase puts the boundary at the absorbing cell's centre, an O(h) error.
    """
    b, d = 0.537, 0.3
    crossing = _diffusion_1d(n, "crossing", 0.0, d, b)
    staircase = _diffusion_1d(n, "staircase", 0.0, d, b)
    x = crossing.grid.axes[0].centers[crossing.active]
    t = fpe.mean_first_passage_time(crossing, {"x": 0.1}).field.ravel()[crossing.active]
    # The reflecting wall at 0 is a zero-flux face: exact for T' = 0 there, i.e. for this even quadratic.
    np.testing.assert_allclose(t, (b**2 - x**2) / (2 * d), rtol=1e-9)
    ts = fpe.mean_first_passage_time(staircase, {"x": 0.1}).field.ravel()[staircase.active]
    assert np.max(np.abs(ts - (b**2 - x**2) / (2 * d))) > 1e-3 / n
    assert crossing.column_sum_residual() < COLUMN_TOL and crossing.is_m_matrix


def _drift_diffusion_mfpt(x0, b, v, d):
    """Exact MFPT to b > x0 with drift v towards b, diffusion d, reflecting at 0 (scipy quad)."""
    from scipy.integrate import quad

    def psi(y):
        return np.exp(v * y / d)

    inner = lambda y: quad(lambda z: psi(z), 0.0, y)[0] / (d * psi(y))  # noqa: E731
    return quad(inner, x0, b)[0]


def test_crossing_with_drift_converges_at_second_order():
    """Drift + diffusion into a curved boundary: second order with crossing, first with the staircase.

    v = 0.7, D = 0.05 (cell Peclet 0.4-3.5 over the grids): the fitted stencil is exact for linear T
    and Shortley--Weller for V -> 0.  Measured orders ~2 (crossing) and ~1 (staircase).
    """
    b, v, d, x0 = 0.537, 0.7, 0.05, 0.2
    exact = _drift_diffusion_mfpt(x0, b, v, d)
    errors = {}
    for boundary in ("crossing", "staircase"):
        errors[boundary] = [abs(fpe.mean_first_passage_time(_diffusion_1d(n, boundary, v, d, b), {"x": x0}).value
                                - exact) for n in (40, 80, 160, 320)]
    order = np.log2(np.array(errors["crossing"][:-1]) / np.array(errors["crossing"][1:]))
    assert np.all(order > 1.7), order  # second order up to the point-start interpolation
    assert errors["crossing"][-1] < 0.2 * errors["staircase"][-1]


def _annulus_errors(n, boundary, r1=0.3, r2=1.0, d=0.5):
    """Max error of the backward field against the exact annulus MFPT (both circles absorbing), 2-D Cartesian."""
    grid = Grid((uniform_axis("x", -1.1, 1.1, n), uniform_axis("y", -1.1, 1.1, n)))
    model = fpe.DriftDiffusionModel(("x", "y"), lambda x, y: (0 * x * y, 0 * x * y),
                                    lambda x, y: {(0, 0): d + 0 * x * y, (1, 1): d + 0 * x * y})
    regions = {"inner": lambda x, y: x**2 + y**2 < r1**2, "outer": lambda x, y: x**2 + y**2 > r2**2}
    gen = fpe.assemble_generator(grid, model, absorbing_regions=regions, region_boundary=boundary)
    t = fpe.mean_first_passage_time(gen, {"x": 0.6, "y": 0.0}, moments=1).field.ravel()[gen.active]
    x, y = (c.ravel()[gen.active] for c in np.meshgrid(*(a.centers for a in grid.axes), indexing="ij"))
    r = np.hypot(x, y)
    exact = ((r2**2 - r**2) - (r2**2 - r1**2) * np.log(r2 / r) / np.log(r2 / r1)) / (4 * d)
    return gen, float(np.max(np.abs(t - exact)))


def test_crossing_on_diffusive_faces_in_two_dimensions():
    """Brownian MFPT in an annulus on a Cartesian grid: the fitted cut faces converge at second order.

    T = [(R2^2 - r^2) - (R2^2 - R1^2) ln(R2/r)/ln(R2/R1)]/(4D).  Measured max errors, n = 22/44/88/176:
    crossing 8.6e-4 / 2.1e-4 / 5.5e-5 / 1.4e-5 (orders 2.05, 1.93, 2.01); staircase 3.5e-2 / 2.5e-2 /
    1.5e-2 / 7.3e-3 (first order at best), 270x larger at n = 88.
    """
    crossing = [_annulus_errors(n, "crossing") for n in (22, 44, 88)]
    staircase = [_annulus_errors(n, "staircase")[1] for n in (22, 44, 88)]
    gen = crossing[-1][0]
    assert gen.column_sum_residual() < COLUMN_TOL and gen.is_m_matrix
    errors = np.array([e for _, e in crossing])
    order = np.log2(errors[:-1] / errors[1:])
    assert np.all(order > 1.6), (errors, order)  # second order; the cut cells' local error is O(h) at one row
    assert errors[-1] < 0.2 * staircase[-1], (errors, staircase)
