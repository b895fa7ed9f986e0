"""Pure-advection (D_T = 0) fluxes into curved absorbing regions, and the kappa reconstruction.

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
from fpe.errors import NegativeProbabilityError, ParameterError
from fpe.grid import Grid, stretched_axis, uniform_axis
from fpe.schemes import upwind3_weights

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
