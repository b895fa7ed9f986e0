"""The ``delayed`` memory closure (fpe.models.delayed_closure): limits, invariants, input rules, one MC check."""

from __future__ import annotations

import numpy as np
import pytest

from fpe.engine.errors import ParameterError
from fpe.models import OpticalTrapParameters
from fpe.models.closures import closure_law
from fpe.models.delayed_closure import clipped_velocity, memory_velocity_law
from fpe.models.optical_trap import optical_trap_generator
from fpe.models.solve import optical_trap_channel, optical_trap_mfpt


def _orientation(law):
    return np.cos(law.nodes) if law.params.rotation == "2d" else law.nodes


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_linear_memory_without_feedback_matches_the_exact_conditional_mean(rotation):
    # beta = 0: w' = 2 v0 e - (2 eta0 + 2/delta) w is linear, and by time reversal of the orientation
    # E[e_x(t - s) | e_x(t)] = e_x e^{-lambda s} (lambda = D_R in 2d, 2 D_R for u = e_x in 3d), so
    # h(e) = v0 e (1 - 2 eta0 / (2 eta0 + 2/delta + lambda)) exactly.
    p = OpticalTrapParameters(beta=0.0, tau_r=6.5, rotation=rotation)
    lam = p.d_rot * (1.0 if rotation == "2d" else 2.0)
    errors = []
    for n_memory in (240, 960):
        law = memory_velocity_law(p, n_angle=32, n_memory=n_memory, window_correction=False)
        exact = p.v0 * _orientation(law) * (1.0 - 2.0 * p.eta0 / (2.0 * p.eta0 + 2.0 / p.delay + lam))
        errors.append(np.max(np.abs(law.velocity - exact)))
    # Upwinded memory flux: first order in the memory cells (measured 5.5e-3 and 1.4e-3, largest at
    # e_x = +-1 where the density sits at the ends of the memory interval); 4x the cells -> error / 4.
    assert errors[0] < 0.01 * p.v0
    assert errors[1] < 0.35 * errors[0]


def test_reduces_to_self_consistent_as_rotation_freezes():
    # D_R delta -> 0: the stationary w sits on the self-consistent fixed point delta g(e), so h -> g up to
    # the first-order memory-grid error, which halves when the memory cells double.
    p = OpticalTrapParameters(beta=10.0, tau_r=1e5)
    errors = []
    for n_memory in (240, 480):
        law = memory_velocity_law(p, n_angle=16, n_memory=n_memory)
        g = closure_law("self-consistent", p).x_velocity(_orientation(law))
        errors.append(np.max(np.abs(law.velocity - g)))
    assert errors[1] < 0.65 * errors[0]  # first order: ratio 1/2 (0.65 leaves room for grid alignment)
    assert abs(law.mean_velocity / law.self_consistent_mean_velocity - 1.0) < 0.01


def test_invariants_of_the_velocity_law():
    p = OpticalTrapParameters(beta=10.0, tau_r=6.5, L=200.0)
    law = memory_velocity_law(p, n_angle=32, n_memory=240)
    # [-v0 delta, delta g(1)] is invariant under the memory flow: nothing reaches the padded edge cells.
    assert law.edge_mass < 1e-12
    assert law.memory_range == pytest.approx((-p.delay * p.v0, p.delay * closure_law("self-consistent", p)
                                              .x_velocity(1.0)))
    # h is a conditional mean of F over w in that interval: bounded by the extremes of F there.
    w = np.linspace(*law.memory_range, 2001)
    e = _orientation(law)
    f = clipped_velocity(e[:, None], w[None, :], p)
    assert np.all(law.velocity <= f.max(axis=1) + 1e-12) and np.all(law.velocity >= f.min(axis=1) - 1e-12)
    # The memory: a particle that has just turned backwards still has intensity and runs back faster
    # than one pointing straight back (frozen, I -> 0+), as in the delayed MC; forward is fastest.
    assert law.velocity.min() < law.velocity[-1] < 0.0 < law.velocity[0] == law.velocity.max()
    assert law.x_velocity(np.array([1.0, -1.0])) == pytest.approx(law.velocity[[0, -1]])


def test_clipped_velocity_is_the_papers_rule():
    p = OpticalTrapParameters(beta=10.0)
    # I = 1 + beta w < 0 (w = -0.2): intensity clipped, no motion; I > 0: I (v0 e - eta0 w).
    assert clipped_velocity(1.0, -0.2, p) == 0.0
    assert clipped_velocity(0.5, 0.3, p) == pytest.approx(4.0 * (0.5 - 0.03))


def test_mfpt_carries_the_closure_error_estimate(monkeypatch):
    import fpe.models.solve as solve

    p = OpticalTrapParameters(beta=10.0, tau_r=13.0, L=100.0)
    delayed = optical_trap_mfpt(p, closure="delayed", resolution="coarse")
    # The level below, solved on its own: the one-state memory without the window correction.
    monkeypatch.setattr(solve, "memory_velocity_law",
                        lambda params: memory_velocity_law(params, window_correction=False))
    memory = optical_trap_mfpt(p, closure="delayed", resolution="coarse")
    monkeypatch.undo()
    sc = optical_trap_mfpt(p, closure="self-consistent", resolution="coarse")
    assert delayed.closure_error_estimate == pytest.approx(abs(delayed.mfpt - memory.mfpt), rel=1e-12)
    assert delayed.to_dict()["closure_error_estimate"] == delayed.closure_error_estimate
    assert np.isnan(sc.closure_error_estimate)
    # Each level is slower at delta/tau_R = 1/13, as the delayed MC is: the turning during the window
    # lowers the mean velocity, and the box window's spread lowers it more than the memory's.
    assert sc.mfpt < memory.mfpt < delayed.mfpt


@pytest.mark.parametrize(("change", "name"), [
    ({"d_trans": 0.1}, "d_trans"),
    ({"eta0": 0.0}, "eta0"),
])
def test_refused_parameters(change, name):
    with pytest.raises(ParameterError, match=name):
        memory_velocity_law(OpticalTrapParameters(**change))


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"n_angle": 33}, "n_angle"),
    ({"n_memory": 4}, "n_angle/n_memory"),
    ({"n_angle": 0}, "n_angle"),
])
def test_refused_grids(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        memory_velocity_law(OpticalTrapParameters(), **kwargs)


def test_refused_coordinates():
    p = OpticalTrapParameters()
    with pytest.raises(ParameterError, match="coords"):
        optical_trap_generator(p, closure="delayed", coords="x,y,phi")
    with pytest.raises(ParameterError, match="coords"):
        optical_trap_channel(p, closure="delayed")


def test_cli_accepts_the_delayed_closure(capsys):
    from fpe.app.cli import main

    code = main(["mfpt", "--closure", "delayed", "--L", "50", "--resolution", "coarse", "--json"])
    assert code == 0
    assert '"closure_error_estimate"' in capsys.readouterr().out


def test_delayed_closure_at_a_short_rotation_time_against_delayed_monte_carlo():
    from langevin_check import simulate_first_passage

    # delta/tau_R = 1/6.5, where the one-state memory alone is 6.5 % fast: the window correction brings
    # the closure to +0.1 % of the delayed MC (docs/validation.md, N = 1e4).  Here N = 4000 (SE 0.7 %),
    # fixed seed (measured z = -0.1); the tolerance is 3 SE plus the FPE's grid error, not the closure's
    # error estimate (6.6 %), so a regression of the correction fails it.
    p = OpticalTrapParameters(beta=5.0, tau_r=6.5, L=200.0, x_min=-100.0)
    fpe_result = optical_trap_mfpt(p, closure="delayed")
    mc = simulate_first_passage(p, dynamics="delayed", n=4000, dt=0.02, seed=11, x_min=-100.0, backend="numpy")
    assert abs(fpe_result.mfpt - mc.mfpt) < 3.0 * mc.sem + fpe_result.grid_error_estimate


@pytest.mark.slow
def test_delayed_closure_against_delayed_monte_carlo():
    from langevin_check import simulate_first_passage

    # tau_R = 65, L = 200, wall at -100 (MC and FPE): measured -0.6 to -1.4 % at beta 5-20 with an
    # error estimate of 1.7-2.2 %; the assertion allows the error estimate plus 3 standard errors.
    p = OpticalTrapParameters(beta=10.0, tau_r=65.0, L=200.0, x_min=-100.0)
    fpe_result = optical_trap_mfpt(p, closure="delayed")
    mc = simulate_first_passage(p, dynamics="delayed", n=4000, dt=0.02, seed=7, x_min=-100.0)
    tolerance = fpe_result.closure_error_estimate + fpe_result.grid_error_estimate + 3.0 * mc.sem
    assert abs(fpe_result.mfpt - mc.mfpt) < tolerance
