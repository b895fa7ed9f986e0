"""Semi-Lagrangian split solver for D = 0 transport (fpe.engine.transport): exactness, invariants, validation."""

import numpy as np
import pytest
from oracles import drift_diffusion_1d

import fpe
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Grid, stretched_axis, uniform_axis
from fpe.engine.transport import split_arrival_time_distribution
from fpe.models.optical_trap import Resolution, optical_trap_generator
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_arrival


def _ballistic(n=40, velocity=(1.0, -0.5), d_rot=0.0):
    """(x, s): x-velocity c(s) per column, s a two-state 'orientation' axis with diffusion d_rot."""
    grid = Grid((uniform_axis("x", 0.0, 1.0, n), uniform_axis("s", 0.0, 2.0, len(velocity))))
    c = np.asarray(velocity)
    model = fpe.DriftDiffusionModel(("x", "s"), lambda x, s: (np.interp(s, [0.5, 1.5], c) + 0 * x, 0 * s),
                                    lambda x, s: {(1, 1): d_rot + 0 * x * s})
    return fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("target"))})


def _ballistic_start(gen):
    start = np.zeros((40, 2))
    start[:, 0] = gen.grid.initial_distribution(x=0.3).reshape(40, 2)[:, 0] * 2.0  # speed-1 column only
    return start.ravel()


def test_ballistic_arrival_at_courant_one_is_exact():
    """Speed 1 from the two cells around x0 = 0.3 to L = 1, |c| dt = dx: the remap is an exact shift.

    The start occupies [0.275, 0.325], so the CDF rises linearly from t = 0.675 to 0.725, mean 0.7.
    """
    gen = _ballistic()
    dist = split_arrival_time_distribution(gen, _ballistic_start(gen), dt=0.025, t_eval=np.linspace(0, 1.5, 301))
    assert dist.cdf[np.searchsorted(dist.t, 0.67)] == 0.0
    assert dist.cdf[np.searchsorted(dist.t, 0.73)] == pytest.approx(1.0, abs=1e-14)
    assert dist.mean == pytest.approx(0.7, abs=1e-12)
    assert dist.splitting["target"] == pytest.approx(1.0, abs=1e-12)


def test_ballistic_front_is_sharper_than_upwind():
    """At Courant 0.4 the limited remap spreads the step (1 %-99 % width 0.22 measured), upwinding twice as much."""
    gen = _ballistic()
    t = np.linspace(0, 1.5, 1501)
    split = split_arrival_time_distribution(gen, _ballistic_start(gen), dt=0.01, t_eval=t)
    upwind = fpe.arrival_time_distribution(gen, _ballistic_start(gen), t_eval=t)

    def width(d):
        return float(np.interp(0.99, d.cdf, t) - np.interp(0.01, d.cdf, t))

    assert split.mean == pytest.approx(0.7, abs=2e-3)
    assert width(split) < 0.6 * width(upwind), (width(split), width(upwind))


def test_mass_balance_and_positivity_with_rotation():
    gen = _ballistic(d_rot=0.3)
    dist = split_arrival_time_distribution(gen, {"x": 0.5}, courant=3.0, survival_tol=1e-8)
    assert dist.mass_balance < 1e-12  # remap and exponential conserve probability to round-off
    assert dist.status == 0 and dist.survival_end < 1e-8
    assert np.all(np.diff(dist.cdf) >= -1e-15)  # a CDF


def test_split_mean_agrees_with_the_backward_mfpt():
    """Optical trap, self-consistent, beta = 10, L = 20: split mean vs the generator's adjoint MFPT.

    Both discretise the same Markov model; the adjoint has an O(dx) upwind error (its Richardson
    limit is used), the split solver O(dx^2) + O(dt^2).  Measured agreement: 7e-5 at 256 x 32.
    """
    params = OpticalTrapParameters(beta=10.0, L=20.0, x_min=-20.0)
    res = Resolution(n_x=128, n_angle=24, n_y=8)
    mfpt = fpe.models.solve.optical_trap_mfpt(params, closure="self-consistent", resolution=res)
    split = optical_trap_arrival(params, closure="self-consistent", resolution=res, forward="split",
                                 survival_tol=1e-3, courant=8.0)  # the rest is the exponential tail
    assert split.mean == pytest.approx(mfpt.mfpt, rel=1e-3)  # measured 7e-5 (256 x 32), 1.5e-4 here


def test_split_front_is_grid_converged_where_upwind_is_not():
    """CDF just after the ballistic front t_f = L / max g: split at n_x = 128 and 256 agree; upwind does not."""
    params = OpticalTrapParameters(beta=10.0, L=20.0, x_min=-20.0)
    t = np.array([1.3])  # ~1.2 t_f (max g = 9.0 at beta = 10)
    cdf = {}
    for forward in ("split", "generator"):
        cdf[forward] = [float(optical_trap_arrival(params, closure="self-consistent", forward=forward,
                                                   resolution=Resolution(n_x=n, n_angle=32, n_y=8), t_max=2.0,
                                                   t_eval=np.concatenate([[0.0], t, [2.0]])).cdf[1])
                        for n in (128, 256)]
    split_change = abs(cdf["split"][1] - cdf["split"][0])
    upwind_change = abs(cdf["generator"][1] - cdf["generator"][0])
    assert split_change < 0.25 * upwind_change, cdf


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda: fpe.assemble_generator(Grid((uniform_axis("x", 0, 1, 8),)), drift_diffusion_1d(1.0, 0.1),
                                        {"x": (fpe.Reflecting(), fpe.Absorbing())}), "diffusion"),
        (lambda: fpe.assemble_generator(Grid((stretched_axis("x", 0, 1, 8, refine="upper"),)),
                                        drift_diffusion_1d(1.0, 0.0), {"x": (fpe.Reflecting(), fpe.Absorbing())}),
         "stretched"),
        (lambda: fpe.assemble_generator(Grid((uniform_axis("x", 0, 1, 8),)),
                                        fpe.DriftDiffusionModel(("x",), lambda x: (1.0 + x,), lambda x: {}),
                                        {"x": (fpe.Reflecting(), fpe.Absorbing())}), "varies"),
        (lambda: fpe.assemble_generator(Grid((uniform_axis("x", 0, 1, 8),)), drift_diffusion_1d(1.0, 0.0)),
         "absorbing"),
    ],
)
def test_unsupported_problems_are_refused(build, name):
    with pytest.raises(ParameterError, match=name):
        split_arrival_time_distribution(build(), {"x": 0.5})


def test_bad_time_step_is_refused():
    gen = _ballistic()
    with pytest.raises(ParameterError, match="dt"):
        split_arrival_time_distribution(gen, {"x": 0.5}, dt=-1.0)
    with pytest.raises(ParameterError, match="forward"):
        optical_trap_arrival(OpticalTrapParameters(L=5.0), forward="upwind")


def test_optical_trap_generator_is_what_the_split_solver_reads():
    """The split solver uses the generator's own model and boundaries (one source of truth)."""
    gen = optical_trap_generator(OpticalTrapParameters(L=5.0, x_min=-5.0), resolution=Resolution(32, 16, 8))
    dist = split_arrival_time_distribution(gen, {"x": 0.0})
    assert dist.provenance.parameters["L"] == 5.0
    assert dist.provenance.scheme["forward"] == "split-semi-lagrangian"


def test_both_ends_may_share_one_sink():
    """Absorbing() on both ends is the same sink label 'target': counted once, all mass arrives there."""
    grid = Grid((uniform_axis("x", 0.0, 1.0, 20), uniform_axis("s", 0.0, 2.0, 2)))
    model = fpe.DriftDiffusionModel(("x", "s"), lambda x, s: (np.where(s < 1, 1.0, -1.0) + 0 * x, 0 * s),
                                    lambda x, s: {(1, 1): 0.2 + 0 * x * s})
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Absorbing(), fpe.Absorbing())})
    dist = split_arrival_time_distribution(gen, {"x": 0.4}, courant=1.0)
    assert set(dist.splitting) == {"target"}
    assert dist.splitting["target"] == pytest.approx(1.0, abs=1e-6)


def test_one_step_run_and_partial_start_mass():
    """A run that stops after one step still returns a distribution; mass balance is relative to the start mass."""
    gen = _ballistic(d_rot=0.3)
    dist = split_arrival_time_distribution(gen, 0.5 * gen.initial_distribution(x=0.5), dt=0.01, t_max=0.01)
    assert dist.status == 1 and dist.t[-1] == pytest.approx(0.01)
    assert dist.mass_balance < 1e-12


def test_absorbing_other_axis_and_bad_t_max_are_refused():
    grid = Grid((uniform_axis("x", 0.0, 1.0, 8), uniform_axis("y", 0.0, 1.0, 4)))
    model = fpe.DriftDiffusionModel(("x", "y"), lambda x, y: (1.0 + 0 * x * y, 0 * y), lambda x, y: {(1, 1): 0.1})
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing()),
                                               "y": (fpe.Reflecting(), fpe.Absorbing("side"))})
    with pytest.raises(ParameterError, match="absorbing boundary on 'y'"):
        split_arrival_time_distribution(gen, {"x": 0.5})
    with pytest.raises(ParameterError, match="t_max"):
        split_arrival_time_distribution(_ballistic(), {"x": 0.5}, t_max=-1.0)
