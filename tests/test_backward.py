"""Adjoint solves: MFPT, moments, splitting probabilities, occupation, absorbing regions."""

import numpy as np
import pytest
from oracles import drift_diffusion_1d, splitting_upper, wall_target_generator

import fpe
from fpe.engine.grid import Grid, uniform_axis
from fpe.models import analytic

V, D, X_MIN, L = 1.0, 0.5, -1.0, 1.0


def test_mfpt_matches_wall_closed_form():
    gen = wall_target_generator(80, v=V, D=D, x_min=X_MIN, L=L)
    res = fpe.mean_first_passage_time(gen, {"x": 0.0})
    exact = analytic.drift_diffusion_mfpt(L=L, v=V, D=D, x0=0.0, x_min=X_MIN)
    # second order: measured error 1.4e-4 at n = 80 (h = 0.025), ~0.23 h^2
    assert res.value == pytest.approx(exact, abs=3e-4)
    assert res.success and res.solver == "direct"
    assert res.residual < 1e-12  # SuperLU on a 80x80 tridiagonal: round-off
    # the whole field, against T(x) at the cell centres
    x = gen.grid.axes[0].centers
    t_exact = analytic.drift_diffusion_mfpt(L=L, v=V, D=D, x0=x, x_min=X_MIN)
    np.testing.assert_allclose(res.field, t_exact, atol=5e-4)  # same h^2 error; max measured 2.1e-4


def test_moments_and_variance_match_closed_form():
    gen = wall_target_generator(80, v=V, D=D, x_min=X_MIN, L=L)
    res = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=3)
    t2 = analytic.drift_diffusion_fpt_second_moment(L=L, v=V, D=D, x0=0.0, x_min=X_MIN)
    var = analytic.drift_diffusion_fpt_variance(L=L, v=V, D=D, x0=0.0, x_min=X_MIN)
    # same O(h^2) discretisation error as the mean: measured 3.5e-4 (T2) and
    # 4.2e-4 (variance) relative at n = 80; 1e-3 leaves a factor ~2.5
    assert res.moments[1] == pytest.approx(t2, rel=1e-3)
    assert res.variance == pytest.approx(var, rel=1e-3)
    assert res.std == pytest.approx(np.sqrt(res.variance), rel=1e-15)
    assert len(res.moments) == 3 and res.moments[2] > res.moments[1] * res.value  # log-convexity
    assert res.moment_fields.shape == (3, 80)


def test_first_passage_moments_wrapper_agrees():
    gen = wall_target_generator(30)
    res = fpe.mean_first_passage_time(gen, {"x": 0.2}, moments=2)
    # same factorisation, same right-hand sides: identical numbers
    assert fpe.first_passage_moments(gen, {"x": 0.2}, order=2) == res.moments


@pytest.mark.parametrize("v", [-0.8, 0.0, 1.5])
def test_two_sink_splitting_matches_closed_form_and_sums_to_one(v):
    a, b, d, x0 = -1.0, 1.0, 0.4, 0.3
    g = Grid((uniform_axis("x", a, b, 100),))
    gen = fpe.assemble_generator(
        g, drift_diffusion_1d(v, d), {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))}
    )
    split = fpe.splitting_probabilities(gen, {"x": x0})
    assert set(split) == {"left", "right"}
    # sum rule: Q^T (pi_l + pi_r) = -(s_l + s_r) = Q^T 1, exact up to the solve
    assert split["left"] + split["right"] == pytest.approx(1.0, abs=1e-12)
    # half-cell absorbing faces + CIC start: O(h^2) with h = 0.02; measured
    # 5e-5 (v = -0.8), 1e-15 (v = 0: the linear solution is reproduced), 5e-6 (v = 1.5)
    assert split["right"] == pytest.approx(splitting_upper(x0, a=a, b=b, v=v, D=d), abs=1.5e-4)


def test_splitting_fields_are_probabilities():
    g = Grid((uniform_axis("x", -1, 1, 40),))
    gen = fpe.assemble_generator(
        g, drift_diffusion_1d(0.7, 0.3), {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))}
    )
    res = fpe.mean_first_passage_time(gen, {"x": 0.0})
    left, right = res.splitting_fields["left"], res.splitting_fields["right"]
    # M-matrix: pi in [0, 1], monotone in x for a 1D problem; sum exactly 1 to solve round-off
    assert np.all((right >= -1e-14) & (right <= 1 + 1e-14))
    assert np.all(np.diff(right) > 0)
    np.testing.assert_allclose(left + right, 1.0, atol=1e-12)
    assert res.status == 0


def test_absorbing_region_in_2d_gives_labelled_sink():
    g = Grid((uniform_axis("x", -2, 2, 24), uniform_axis("y", -2, 2, 24)))
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (-0.2 * x, -0.2 * y),
        lambda x, y: {(0, 0): 0.5 + 0 * x, (1, 1): 0.5 + 0 * y},
    )
    gen = fpe.assemble_generator(
        g,
        model,
        {"x": (fpe.Reflecting(), fpe.Absorbing("edge"))},
        absorbing_regions={"capture": lambda x, y: (x - 0.5) ** 2 + y**2 < 0.3**2},
    )
    res = fpe.mean_first_passage_time(gen, {"x": -1.0, "y": 0.0})
    assert set(res.splitting) == {"edge", "capture"}
    assert 0 < res.splitting["capture"] < 1 and 0 < res.splitting["edge"] < 1
    assert sum(res.splitting.values()) == pytest.approx(1.0, abs=1e-10)  # solve residual 1e-10
    # the captured cells are NaN in the fields, every active cell has T > 0
    field = res.field
    assert np.isnan(field).sum() == g.size - gen.size > 0
    assert np.all(field[~np.isnan(field)] > 0)
    # a start in the capture disk is rejected
    with pytest.raises(fpe.engine.errors.ParameterError, match="start"):
        fpe.mean_first_passage_time(gen, {"x": 0.5, "y": 0.0})


def test_occupation_density_integrates_to_the_mfpt():
    gen = wall_target_generator(40)
    res = fpe.mean_first_passage_time(gen, {"x": 0.0})
    occ = fpe.occupation_density(gen, {"x": 0.0})
    # 1^T (-Q)^{-1} P0 = P0^T (-Q^T)^{-1} 1: two solves of the same system
    assert occ.sum() == pytest.approx(res.value, rel=1e-12)
    assert res.diagnostics["occupation_total"] == pytest.approx(res.value, rel=1e-12)
    assert np.all(occ >= 0)
    layer = res.diagnostics["wall_layer_time"]["x.lower"]
    assert layer == pytest.approx(occ[0], rel=1e-12)
    assert res.diagnostics["wall_layer_fraction"]["x.lower"] == pytest.approx(
        occ[0] / res.value, rel=1e-12
    )


def test_initial_as_arrays_and_distributions():
    gen = wall_target_generator(20)
    p0 = gen.initial_distribution(x=0.0)
    by_coords = fpe.mean_first_passage_time(gen, {"x": 0.0}).value
    assert fpe.mean_first_passage_time(gen, p0).value == pytest.approx(by_coords, rel=1e-15)
    # linearity: the MFPT of a mixture is the mixture of MFPTs
    pa, pb = gen.initial_distribution(x=-0.5), gen.initial_distribution(x=0.5)
    ta = fpe.mean_first_passage_time(gen, pa).value
    tb = fpe.mean_first_passage_time(gen, pb).value
    mix = fpe.mean_first_passage_time(gen, 0.25 * pa + 0.75 * pb).value
    assert mix == pytest.approx(0.25 * ta + 0.75 * tb, rel=1e-13)


def test_iterative_solver_agrees_with_direct():
    g = Grid((uniform_axis("x", -1, 1, 30), uniform_axis("y", 0, 1, 10)))
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (1.0 + 0 * x * y, -0.5 * y + 0 * x),
        lambda x, y: {(0, 0): 0.5 + 0 * x * y, (1, 1): 0.2 + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model, {"x": (fpe.Reflecting(), fpe.Absorbing())})
    direct = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=1)
    for method in ("gmres", "bicgstab", "amg"):
        it = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=1, method=method, rtol=1e-10)
        assert it.solver == "iterative"
        # residual 1e-10 with a condition number ~1e3: ~1e-7 relative at worst
        assert it.value == pytest.approx(direct.value, rel=1e-6)
        assert it.residual <= 1e-10


@pytest.mark.parametrize("method", ["gmres", "amg"])
def test_iterative_splitting_by_complement_agrees_with_direct(method):
    """With an iterative solver the last sink's field is 1 - the others' (one solve fewer)."""
    g = Grid((uniform_axis("x", -1, 1, 60), uniform_axis("y", 0, 1, 12)))
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (0.6 + 0 * x * y, -0.5 * y + 0 * x),
        lambda x, y: {(0, 0): 0.3 + 0 * x * y, (1, 1): 0.2 + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model, {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))})
    direct = fpe.mean_first_passage_time(gen, {"x": 0.1}, moments=1)
    it = fpe.mean_first_passage_time(gen, {"x": 0.1}, moments=1, method=method, rtol=1e-11)
    assert direct.diagnostics["splitting_complement"] is None
    assert it.diagnostics["splitting_complement"] == "right"
    for label in ("left", "right"):
        # residual 1e-11, condition number ~1e3: the fields agree to ~1e-8, the complement's
        # error being at most the solved field's
        np.testing.assert_allclose(it.splitting_fields[label], direct.splitting_fields[label], atol=1e-7)
    assert 0.05 < it.splitting["left"] < 0.95  # both sinks matter, so the complement is not trivial


def test_a_rare_complemented_sink_is_solved_for_instead():
    """1 - (others) is not used below COMPLEMENT_FLOOR: its absolute error would swamp a rare sink."""
    from fpe.engine.backward import COMPLEMENT_FLOOR

    g = Grid((uniform_axis("x", -1, 1, 60), uniform_axis("y", 0, 1, 12)))
    # strong drift to the left: the right sink is reached with probability ~e^-(v L / D) << 1e-3
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (-3.0 + 0 * x * y, -0.5 * y + 0 * x),
        lambda x, y: {(0, 0): 0.2 + 0 * x * y, (1, 1): 0.2 + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model, {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))})
    direct = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=1)
    it = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=1, method="gmres", rtol=1e-11)
    assert 0.0 < direct.splitting["right"] < COMPLEMENT_FLOOR
    assert it.diagnostics["splitting_complement"] is None
    # solved for, the rare probability keeps its relative accuracy (residual 1e-11)
    assert it.splitting["right"] == pytest.approx(direct.splitting["right"], rel=1e-5)


def test_complement_with_three_sinks_agrees_with_direct():
    """Three sinks, iterative: two fields solved, the third by complement, all as the direct solve's."""
    g = Grid((uniform_axis("x", -1, 1, 40), uniform_axis("y", -1, 1, 40)))
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (0.4 + 0 * x * y, 0.2 + 0 * x * y),
        lambda x, y: {(0, 0): 0.3 + 0 * x * y, (1, 1): 0.3 + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model, {"x": (fpe.Absorbing("left"), fpe.Absorbing("right")),
                                            "y": (fpe.Absorbing("bottom"), fpe.Reflecting())})
    direct = fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1)
    it = fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1, method="gmres", rtol=1e-11)
    assert it.diagnostics["splitting_complement"] == list(gen.sinks)[-1]
    assert all(direct.splitting[k] > 0.01 for k in gen.sinks)
    for label in gen.sinks:
        # residual 1e-11, condition number ~1e3: fields agree to ~1e-8
        np.testing.assert_allclose(it.splitting_fields[label], direct.splitting_fields[label], atol=1e-7)


def test_no_complement_when_probability_leaks_outside_the_sinks():
    """A generator whose columns do not sum to minus its sink rates gets every field solved."""
    import scipy.sparse as sp

    g = Grid((uniform_axis("x", -1, 1, 60), uniform_axis("y", 0, 1, 12)))
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (0.6 + 0 * x * y, 0.0 * y + 0 * x),
        lambda x, y: {(0, 0): 0.3 + 0 * x * y, (1, 1): 0.2 + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model, {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))})
    # an unlabelled loss of rate 1e-3 in every cell: Q^T 1 != -sum_k s_k
    from dataclasses import replace

    gen = replace(gen, matrix=(gen.matrix - 1e-3 * sp.identity(gen.size, format="csr")).tocsr())
    assert gen.column_sum_residual() > 1e-6
    it = fpe.mean_first_passage_time(gen, {"x": 0.1}, moments=1, method="gmres", rtol=1e-11)
    assert it.diagnostics["splitting_complement"] is None
    assert it.status == 1 and "sum to" in it.message  # the leak is reported, not hidden in the last sink

