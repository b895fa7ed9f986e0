"""Every validation rule raises a named ParameterError with the parameter and allowed range."""

import numpy as np
import pytest
from oracles import drift_diffusion_1d, wall_target_generator

import fpe
from fpe.engine.errors import BoundaryError, GridError, ParameterError, StabilityLimitError
from fpe.engine.grid import Axis, Grid, uniform_axis


def _raises(error, name, allowed, func, *args, **kwargs):
    """Call func, require ``error`` whose message names ``name`` and contains ``allowed``."""
    with pytest.raises(error) as info:
        func(*args, **kwargs)
    exc = info.value
    assert isinstance(exc, ParameterError)
    message = str(exc)
    assert name in message, message
    assert allowed in message, message
    assert exc.name == name or name in exc.name
    return exc


def _grid1d(n=10):
    return Grid((uniform_axis("x", -1, 1, n),))


# --- model coefficients ------------------------------------------------------
def test_negative_diffusion():
    model = fpe.DriftDiffusionModel(("x",), lambda x: (0 * x,), lambda x: {(0, 0): 0.5 - x})
    exc = _raises(
        ParameterError, "diffusion D[x,x]", ">= 0", fpe.assemble_generator, _grid1d(), model
    )
    assert exc.value < 0


def test_nan_diffusion():
    model = fpe.DriftDiffusionModel(
        ("x",), lambda x: (0 * x,), lambda x: {(0, 0): np.where(x > 0, np.nan, 1.0)}
    )
    _raises(ParameterError, "diffusion D[x,x]", "finite", fpe.assemble_generator, _grid1d(), model)


def test_model_coordinates_must_be_distinct():
    _raises(
        ParameterError,
        "coordinates",
        "1 to 3 distinct names",
        fpe.DriftDiffusionModel,
        ("x", "x"),
        lambda x, y: (x, y),
        lambda x, y: {},
    )


# --- grids -------------------------------------------------------------------
@pytest.mark.parametrize("edges", [[], [0.0]])
def test_empty_grid(edges):
    _raises(GridError, "x.edges", "at least 2 edges", Axis, "x", edges)


def test_zero_cells():
    _raises(GridError, "x.n", "an integer >= 1", uniform_axis, "x", 0.0, 1.0, 0)


@pytest.mark.parametrize("edges", [[0.0, 2.0, 1.0], [0.0, 1.0, 1.0]])
def test_unsorted_edges(edges):
    _raises(GridError, "x.edges", "strictly increasing", Axis, "x", edges)


def test_non_finite_edges():
    _raises(GridError, "x.edges", "finite", Axis, "x", [0.0, np.inf])


def test_reversed_bounds():
    _raises(GridError, "x.upper", "> lower", uniform_axis, "x", 1.0, 0.0, 4)


def test_periodic_axis_needs_three_cells():
    _raises(GridError, "phi.n", ">= 3 cells", uniform_axis, "phi", 0, 1, 2, periodic=True)


def test_radial_measure_needs_nonnegative_edges():
    _raises(GridError, "rho.measure", ">= 0", Axis, "rho", [-1.0, 0.0, 1.0], measure="radial")


def test_unknown_measure_suggests():
    exc = _raises(GridError, "x.measure", "'uniform'", Axis, "x", [0.0, 1.0], measure="radail")
    assert "did you mean 'radial'" in str(exc)


def test_stretch_ratio_below_one():
    _raises(GridError, "ratio", ">= 1", fpe.stretched_axis, "x", 0, 1, 5, ratio=0.5)


def test_duplicate_axis_names():
    _raises(
        GridError,
        "axes",
        "distinct axis names",
        Grid,
        (uniform_axis("x", 0, 1, 2), uniform_axis("x", 0, 1, 2)),
    )


def test_grid_inconsistent_with_model_coordinates():
    g = Grid((uniform_axis("y", 0, 1, 4),))
    _raises(
        GridError,
        "grid axes",
        "the model's coordinates",
        fpe.assemble_generator,
        g,
        drift_diffusion_1d(1, 1),
    )
    g2 = Grid((uniform_axis("phi", 0, 1, 4, periodic=True), uniform_axis("x", 0, 1, 4)))
    model = fpe.DriftDiffusionModel(("x", "phi"), lambda x, p: (x, p), lambda x, p: {})
    _raises(GridError, "grid axes", "the model's coordinates", fpe.assemble_generator, g2, model)


# --- boundaries ----------------------------------------------------------------
def _periodic_setup():
    g = Grid((uniform_axis("x", 0, 1, 4), uniform_axis("phi", 0, 1, 4, periodic=True)))
    model = fpe.DriftDiffusionModel(
        ("x", "phi"),
        lambda x, p: (0 * x, 0 * p),
        lambda x, p: {(0, 0): 1 + 0 * x, (1, 1): 1 + 0 * p},
    )
    return g, model


def test_absorbing_side_on_periodic_axis():
    g, model = _periodic_setup()
    exc = _raises(
        BoundaryError,
        "boundaries['phi'].lower",
        "Periodic() on a periodic axis",
        fpe.assemble_generator,
        g,
        model,
        {"phi": fpe.Absorbing("t")},
    )
    assert "bounded axis" in exc.hint


def test_periodic_on_bounded_axis():
    g, model = _periodic_setup()
    _raises(
        BoundaryError,
        "boundaries['x'].upper",
        "Reflecting() or Absorbing() on a bounded axis",
        fpe.assemble_generator,
        g,
        model,
        {"x": (fpe.Reflecting(), fpe.Periodic())},
    )


def test_unknown_axis_in_boundaries():
    g, model = _periodic_setup()
    exc = _raises(
        BoundaryError,
        "boundaries",
        "one of the axis names x, phi",
        fpe.assemble_generator,
        g,
        model,
        {"z": fpe.Absorbing()},
    )
    assert "'z'" in str(exc)


def test_bad_boundary_objects():
    g, model = _periodic_setup()
    _raises(
        BoundaryError,
        "boundaries['x']",
        "(lower, upper) pair",
        fpe.assemble_generator,
        g,
        model,
        {"x": (fpe.Reflecting(),) * 3},
    )
    _raises(
        BoundaryError,
        "boundaries['x'].lower",
        "Reflecting(), Absorbing(sink) or Periodic()",
        fpe.assemble_generator,
        g,
        model,
        {"x": "absorbing"},
    )
    _raises(BoundaryError, "sink", "non-empty label", fpe.Absorbing, "")


def test_overlapping_or_total_absorbing_regions():
    g = Grid((uniform_axis("x", 0, 1, 4),))
    model = drift_diffusion_1d(0, 1)
    _raises(
        BoundaryError,
        "absorbing_regions",
        "non-overlapping",
        fpe.assemble_generator,
        g,
        model,
        absorbing_regions={"a": lambda x: x < 0.7, "b": lambda x: x > 0.3},
    )
    _raises(
        BoundaryError,
        "absorbing_regions",
        "leave some cells active",
        fpe.assemble_generator,
        g,
        model,
        absorbing_regions={"a": lambda x: x > -1},
    )


# --- starts --------------------------------------------------------------------
@pytest.mark.parametrize("x0", [-1.5, 1.01])
def test_start_outside_domain(x0):
    gen = wall_target_generator(10)
    _raises(ParameterError, "x", "in [-1, 1]", fpe.mean_first_passage_time, gen, {"x": x0})


def test_start_inside_absorbing_region():
    g = Grid((uniform_axis("x", -1, 1, 10),))
    gen = fpe.assemble_generator(
        g, drift_diffusion_1d(0, 1), absorbing_regions={"hole": lambda x: x > 0.5}
    )
    _raises(
        ParameterError,
        "start",
        "outside the absorbing regions",
        fpe.propagate,
        gen,
        {"x": 0.8},
        t_max=1.0,
    )


def test_unknown_start_coordinate_suggests():
    gen = wall_target_generator(10)
    exc = _raises(
        ParameterError,
        "start coordinate",
        "one of 'x'",
        fpe.mean_first_passage_time,
        gen,
        {"xx": 0.0},
    )
    assert "did you mean 'x'" in str(exc)


def test_bad_initial_arrays():
    gen = wall_target_generator(10)
    _raises(
        ParameterError,
        "initial",
        "(10,) active cells",
        fpe.mean_first_passage_time,
        gen,
        np.ones(3) / 3,
    )
    _raises(
        ParameterError,
        "initial",
        "non-negative",
        fpe.mean_first_passage_time,
        gen,
        -np.ones(10) / 10,
    )
    _raises(ParameterError, "initial", "in (0, 1]", fpe.mean_first_passage_time, gen, np.ones(10))
    _raises(ParameterError, "initial", "coordinate mapping", fpe.mean_first_passage_time, gen, None)


# --- solvers -------------------------------------------------------------------
def test_explicit_step_above_stability_limit():
    gen = wall_target_generator(10)
    limit = 1.0 / np.abs(gen.matrix.diagonal()).max()
    exc = _raises(
        StabilityLimitError,
        "dt",
        "<= 1/max|Q_cc|",
        fpe.propagate,
        gen,
        {"x": 0.0},
        method="explicit-euler",
        dt=2 * limit,
    )
    assert f"{limit:.4g}" in str(exc)


def test_fixed_step_methods_need_dt():
    gen = wall_target_generator(10)
    for method in ("explicit-euler", "expm"):
        _raises(
            ParameterError, "dt", "a fixed step > 0", fpe.propagate, gen, {"x": 0.0}, method=method
        )
    _raises(ParameterError, "dt", "> 0", fpe.propagate, gen, {"x": 0.0}, dt=-0.1)


def test_unknown_scheme_suggests():
    g = _grid1d()
    exc = _raises(
        ParameterError,
        "scheme",
        "one of 'sg', 'upwind', 'central'",
        fpe.assemble_generator,
        g,
        drift_diffusion_1d(1, 1),
        scheme="sgg",
    )
    assert "did you mean 'sg'" in str(exc)


@pytest.mark.parametrize(("bad", "good"), [("bdf", "bdf2"), ("implicit_euler", "implicit-euler")])
def test_unknown_forward_method_suggests(bad, good):
    gen = wall_target_generator(10)
    exc = _raises(
        ParameterError, "method", "one of 'bdf2'", fpe.propagate, gen, {"x": 0.0}, method=bad
    )
    assert f"did you mean {good!r}" in str(exc)


def test_unknown_backward_method_suggests():
    gen = wall_target_generator(10)
    exc = _raises(
        ParameterError,
        "method",
        "one of 'auto', 'direct'",
        fpe.mean_first_passage_time,
        gen,
        {"x": 0.0},
        method="drect",
    )
    assert "did you mean 'direct'" in str(exc)


@pytest.mark.parametrize("moments", [0, -1, 1.5, True])
def test_moments_must_be_positive_integer(moments):
    gen = wall_target_generator(10)
    _raises(
        ParameterError,
        "moments",
        "an integer >= 1",
        fpe.mean_first_passage_time,
        gen,
        {"x": 0.0},
        moments=moments,
    )


def test_mfpt_without_sinks():
    gen = fpe.assemble_generator(_grid1d(), drift_diffusion_1d(1, 1))
    exc = _raises(
        ParameterError,
        "generator",
        "a generator with an absorbing boundary or region",
        fpe.mean_first_passage_time,
        gen,
        {"x": 0.0},
    )
    assert "infinite" in exc.hint
    _raises(
        ParameterError, "generator", "absorbing", fpe.arrival_time_distribution, gen, {"x": 0.0}
    )


def test_propagate_without_sinks_needs_finite_t_max():
    gen = fpe.assemble_generator(_grid1d(), drift_diffusion_1d(1, 1))
    _raises(ParameterError, "t_max", "a finite time", fpe.propagate, gen, {"x": 0.0})
    _raises(ParameterError, "t_max", "> 0", fpe.propagate, gen, {"x": 0.0}, t_max=0.0)


@pytest.mark.parametrize(
    ("option", "value", "allowed"),
    [
        ("survival_tol", 0.0, "in (0, 1)"),
        ("survival_tol", 1.0, "in (0, 1)"),
        ("rtol", -1e-3, "> 0"),
        ("rtol", np.nan, "finite"),
        ("max_steps", 0, "an integer >= 1"),
    ],
)
def test_propagate_tolerances(option, value, allowed):
    gen = wall_target_generator(10)
    _raises(ParameterError, option, allowed, fpe.propagate, gen, {"x": 0.0}, **{option: value})


def test_bad_t_eval_and_quantile_level():
    gen = wall_target_generator(10)
    _raises(
        ParameterError,
        "t_eval",
        "strictly increasing",
        fpe.arrival_time_distribution,
        gen,
        {"x": 0.0},
        t_eval=[0.0, 2.0, 1.0],
    )
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0})
    _raises(ParameterError, "q", "in (0, 1)", dist.quantile, 1.0)


def test_error_families():
    # ParameterError is a ValueError; numerical errors are ArithmeticErrors
    assert issubclass(ParameterError, ValueError)
    assert issubclass(fpe.engine.errors.NumericalError, ArithmeticError)
    assert issubclass(StabilityLimitError, ParameterError) and issubclass(GridError, ParameterError)
