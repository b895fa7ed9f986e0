"""Time steppers with one contract (fpe.engine.steppers): exact single steps, orders, mass balance, dense output."""

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
from oracles import drift_diffusion_1d

import fpe
from fpe.engine.forward import propagate
from fpe.engine.grid import Grid, uniform_axis
from fpe.engine.steppers import BDF2, ExplicitEuler, FactorCache, ImplicitEuler, State, hermite_combine

# A three-state chain 0 <-> 1 <-> 2 with a sink from state 2 (rate 0.5): column sums + sink = 0.
Q = np.array([[-1.0, 0.3, 0.0], [1.0, -0.8, 0.2], [0.0, 0.5, -0.7]])
RATES = np.array([[0.0, 0.0, 0.5]])
P0 = np.array([1.0, 0.0, 0.0])


def _start():
    return State(0.0, P0.copy(), np.zeros(1))


def _exact(t):
    """P(t) = exp(t Q) P0 (dense, 3 x 3)."""
    return scipy.linalg.expm(t * Q) @ P0


def _run(stepper, h, steps):
    for _ in range(steps):
        stepper.accept(stepper.step(h))
    return stepper.history[-1]


def _implicit(kind):
    return kind(FactorCache(sp.csr_matrix(Q)), RATES, _start())


def test_single_steps_are_the_textbook_formulas():
    h = 0.1
    explicit = ExplicitEuler(sp.csr_matrix(Q), RATES, _start()).step(h)
    np.testing.assert_allclose(explicit.p, P0 + h * Q @ P0, rtol=0, atol=1e-15)
    implicit = _implicit(ImplicitEuler).step(h)
    np.testing.assert_allclose(implicit.p, np.linalg.solve(np.eye(3) - h * Q, P0), rtol=1e-14)
    assert implicit.t == explicit.t == h


@pytest.mark.parametrize("kind", [ImplicitEuler, BDF2])
def test_fixed_step_orders(kind):
    """Error at t = 2 with h and h/2: ratio ~2 for implicit Euler, ~4 for BDF2 (its IE start is O(h^2) locally)."""
    errors = [np.abs(_run(_implicit(kind), 2.0 / n, n).p - _exact(2.0)).sum() for n in (40, 80)]
    order = np.log2(errors[0] / errors[1])
    expected = 1.0 if kind is ImplicitEuler else 2.0
    assert order == pytest.approx(expected, abs=0.15)  # asymptotic regime at h = 0.05; measured within 0.05


@pytest.mark.parametrize("kind", ["explicit", ImplicitEuler, BDF2])
def test_absorbed_mass_closes_the_balance(kind):
    stepper = ExplicitEuler(sp.csr_matrix(Q), RATES, _start()) if kind == "explicit" else _implicit(kind)
    final = _run(stepper, 0.05, 60)
    assert final.p.sum() + final.a.sum() == pytest.approx(1.0, abs=1e-13)  # round-off of 60 steps


def test_local_error_needs_history_and_tracks_the_true_error():
    stepper = _implicit(BDF2)
    h = 0.05
    estimates = []
    for _ in range(6):
        trial = stepper.step(h)
        estimates.append(stepper.local_error(trial, h))
        stepper.accept(trial)
    assert estimates[:3] == [None, None, None]  # two IE start steps, then the predictor needs three states
    assert all(e is not None and 0 < e < 1e-3 for e in estimates[3:])


def test_factorisations_are_reused_per_step_size():
    cache = FactorCache(sp.csr_matrix(Q))
    stepper = BDF2(cache, RATES, _start())
    _run(stepper, 0.1, 10)
    # c0 = 1 for the two IE steps; one BDF2 c0 for the constant step (w = 1)
    assert cache.factorisations == 2
    assert cache.solver(1.0, 0.1) is cache.solver(1.0, 0.1)


def test_hermite_basis_is_exact_for_cubics():
    t0, h = 0.3, 0.7

    def y(t):
        return 1.0 - 2.0 * t + 0.5 * t**2 + 3.0 * t**3

    def dy(t):
        return -2.0 + t + 9.0 * t**2

    x = np.linspace(0.0, 1.0, 11)
    value = hermite_combine(x, h, y(t0), dy(t0), y(t0 + h), dy(t0 + h))
    np.testing.assert_allclose(value, y(t0 + x * h), rtol=1e-13)


@pytest.mark.parametrize("method", ["explicit-euler", "implicit-euler"])
def test_survival_reached_on_the_last_allowed_step_is_a_success(method):
    """The stop rule is checked before max_steps: reaching S < survival_tol on step max_steps is status 0."""
    gen = fpe.assemble_generator(Grid((uniform_axis("x", 0.0, 1.0, 10),)), drift_diffusion_1d(1.0, 0.05),
                                 {"x": (fpe.Reflecting(), fpe.Absorbing())})
    full = propagate(gen, {"x": 0.2}, method=method, dt=0.01, survival_tol=1e-2)
    assert full.status == 0
    steps = full.diagnostics["steps"]
    exact = propagate(gen, {"x": 0.2}, method=method, dt=0.01, survival_tol=1e-2, max_steps=steps)
    assert exact.status == 0 and exact.diagnostics["steps"] == steps
    short = propagate(gen, {"x": 0.2}, method=method, dt=0.01, survival_tol=1e-2, max_steps=steps - 1)
    assert short.status == 1 and "max_steps" in short.message


@pytest.mark.parametrize("method,dt", [("bdf2", None), ("implicit-euler", None), ("bdf2", 0.5),
                                       ("explicit-euler", 0.01)])
def test_no_step_passes_t_max(method, dt):
    """Adaptive or fixed, the last (or even the first) step is shortened to end on t_max, never beyond."""
    gen = fpe.assemble_generator(Grid((uniform_axis("x", 0.0, 1.0, 10),)), drift_diffusion_1d(1.0, 0.05),
                                 {"x": (fpe.Reflecting(), fpe.Absorbing())})
    for t_max in (1e-9, 0.37):
        sol = propagate(gen, {"x": 0.2}, method=method, dt=dt, t_max=t_max, survival_tol=1e-12)
        assert sol.status == 1 and "t_max" in sol.message
        assert sol.t[-1] == pytest.approx(t_max, rel=1e-12)  # the state reported is the state at t_max
        assert np.all(sol.t <= t_max * (1 + 1e-12))
