"""Each Markov model is defined once: the FPE models and the Monte Carlo steppers must agree on it.

For every model, at random states (seeded rng), the Fokker--Planck model's drift and
diffusion equal what the Monte Carlo stepper actually does in one Euler--Maruyama step:
its drift (x_new - x)/dt with all normals zero, and 1/2 sigma sigma^T with sigma's
column k = (response to a unit normal in row k - response to zero)/sqrt(dt) (the step is
affine in the normals).  The stepper is run, not its formulas re-read, so a model
written twice (or a clip applied by one solver only) fails here.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from fpe.app.cli import main
from fpe.engine.errors import ParameterError
from fpe.models.dynamics import (
    DYNAMICS_ALIASES,
    canonical_dynamics,
    free_abp_sde,
    optical_trap_sde,
    photon_nudging_sde,
)
from fpe.models.optical_trap import optical_trap_model
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters
from fpe.models.photon_nudging import photon_nudging_model
from langevin_check import NO_WALL, simulate_first_passage
from langevin_check.markov import ClosureTrap, CoarseGrainedTrap
from langevin_check.nudging import NudgedParticles
from langevin_check.physics import free_abp_move

W = 64        # random states per model
DT = 1e-3     # time step of the probed Euler--Maruyama steps (delta)
# The drift and sigma of a step are recovered by differences of O(1) positions over dt:
# round-off 1e-16 / dt ~ 1e-13 relative; 1e-9 is far above that and far below any model error.
RTOL = 1e-9


def _table(width: int) -> SimpleNamespace:
    """The slot table fields a numpy step reads (all slots active, one chunk)."""
    return SimpleNamespace(active=np.ones(width, bool), counts=np.zeros((1, 3), np.int64),
                           chunk=np.zeros(width, np.intp))


def _probe(build, rows: int, state_of):
    """Drift and sigma columns of one step of ``build()`` (a fresh working set per probe)."""
    def run(z: np.ndarray) -> np.ndarray:
        model = build()
        before = state_of(model)
        model.step(z, 0, _table(W))
        return state_of(model) - before

    base = run(np.zeros((rows, W)))
    columns = []
    for k in range(rows):
        z = np.zeros((rows, W))
        z[k] = 1.0
        # Central difference: exact for an affine step, and it cancels the even orders of the sphere's rotation.
        columns.append((run(z) - run(-z)) / (2.0 * np.sqrt(DT)))
    return base / DT, columns


def _half_square(columns, i: int, j: int) -> np.ndarray:
    return 0.5 * sum(c[i] * c[j] for c in columns)


def _assert_model_matches(model, coords, drift, columns, rows_of):
    """FPE drift and D on ``coords`` (arrays) equal the stepper's, for the state rows ``rows_of``."""
    fpe_drift = model.drift(*coords)
    fpe_diffusion = model.diffusion(*coords)
    for a, row in enumerate(rows_of):
        if row is not None:
            np.testing.assert_allclose(np.broadcast_to(fpe_drift[a], (W,)), drift[row], rtol=RTOL, atol=1e-12)
    for a, ra in enumerate(rows_of):
        for b, rb in enumerate(rows_of):
            if b < a or ra is None or rb is None:
                continue
            expected = np.broadcast_to(fpe_diffusion.get((a, b), 0.0), (W,))
            np.testing.assert_allclose(expected, _half_square(columns, ra, rb), rtol=RTOL, atol=1e-12)


def _random_states(seed: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-40.0, 40.0, W), rng.uniform(-15.0, 15.0, W), rng.uniform(0.0, 2 * np.pi, W)


@pytest.mark.parametrize("closure", ["linear", "self-consistent"])
@pytest.mark.parametrize("d_trans", [0.0, 0.3])
def test_trap_closure_fpe_equals_mc_step_2d(closure, d_trans):
    """beta = 10 makes the linear intensity negative for cos(phi) < -0.1: both solvers must clip it alike."""
    p = OpticalTrapParameters(beta=10.0, eta0=0.1, d_trans=d_trans, L=100.0)
    x, y, phi = _random_states(1)

    def build() -> ClosureTrap:
        model = ClosureTrap(p, closure=closure, width=W, dt=DT, clip="zero", x_min=None, initial=phi[None, :])
        model.fresh(np.arange(W), np.arange(W))
        model.x, model.y = x.copy(), y.copy()
        return model

    def state(model) -> np.ndarray:
        return np.array([model.x, model.y, model.orientation.phi])

    probe = build()
    drift, columns = _probe(build, probe.noise_rows, state)
    assert np.any(np.cos(phi) < -0.1)  # states with a clipped intensity are probed
    full = optical_trap_model(p, closure=closure, coords="x,y,phi")
    _assert_model_matches(full, (x, y, phi), drift, columns, (0, 1, 2))
    _assert_model_matches(optical_trap_model(p, closure=closure, coords="x,phi"), (x, phi), drift, columns, (0, 2))
    _assert_model_matches(optical_trap_model(p, closure=closure, coords="y,phi"), (y, phi), drift, columns, (1, 2))


@pytest.mark.parametrize("closure", ["linear", "self-consistent"])
def test_trap_closure_fpe_equals_mc_step_3d(closure):
    """Sphere: x-row exactly; the u = e_x row's diffusion D_R (1 - u^2) from the Rodrigues step.

    The Rodrigues rotation is exact in law, not Euler--Maruyama: its central-difference
    response to a unit normal is linear only up to O(kick^2) = O(2 D_R dt) (here 1.5e-5),
    hence the looser tolerance (1e-4) on the orientation row; its drift -2 D_R u is second order in the
    normals and is not probed here (<e(t).e(0)> = exp(-t/tau_r) is tested in
    tests/test_langevin_physics.py).
    """
    p = OpticalTrapParameters(beta=5.0, d_trans=0.2, rotation="3d", L=100.0)
    x, y, _ = _random_states(2)
    rng = np.random.default_rng(3)
    e = rng.normal(size=(3, W))
    e /= np.linalg.norm(e, axis=0)

    def build() -> ClosureTrap:
        model = ClosureTrap(p, closure=closure, width=W, dt=DT, clip="zero", x_min=None, initial=e)
        model.fresh(np.arange(W), np.arange(W))
        model.x, model.y = x.copy(), y.copy()
        return model

    def state(model) -> np.ndarray:
        return np.array([model.x, model.y, model.orientation.ex])

    drift, columns = _probe(build, build().noise_rows, state)
    fpe_model = optical_trap_model(p, closure=closure, coords="x,u")
    u = e[0]
    np.testing.assert_allclose(fpe_model.drift(x, u)[0], drift[0], rtol=RTOL)
    d = fpe_model.diffusion(x, u)
    np.testing.assert_allclose(d[(0, 0)], _half_square(columns, 0, 0), rtol=RTOL)
    np.testing.assert_allclose(d[(1, 1)], _half_square(columns, 2, 2), rtol=1e-4, atol=1e-9)
    assert (0, 1) not in d and np.allclose(_half_square(columns, 0, 2), 0.0, atol=1e-12)


@pytest.mark.parametrize("d_trans", [0.0, 0.5])
def test_coarse_grained_fpe_equals_mc_step(d_trans):
    p = OpticalTrapParameters(beta=10.0, d_trans=d_trans, L=100.0)
    x, y, _ = _random_states(4)

    def build() -> CoarseGrainedTrap:
        model = CoarseGrainedTrap(p, width=W, dt=DT, clip="zero", x_min=None)
        model.x, model.y = x.copy(), y.copy()
        return model

    drift, columns = _probe(build, 2, lambda m: np.array([m.x, m.y]))
    _assert_model_matches(optical_trap_model(p, closure="coarse-grained", coords="x,y"), (x, y), drift, columns,
                          (0, 1))
    _assert_model_matches(optical_trap_model(p, closure="coarse-grained", coords="x"), (x,), drift, columns, (0,))


@pytest.mark.parametrize("d_trans", [0.0, 0.2])
def test_nudging_true_orientation_fpe_equals_mc_step(d_trans):
    p = PhotonNudgingParameters(alpha0_deg=30.0, L=20.0, d_trans=d_trans)
    x, y, phi = _random_states(5)

    def build() -> NudgedParticles:
        model = NudgedParticles(p, orientation="true", width=W, dt=DT, initial=phi[None, :])
        model.fresh(np.arange(W), np.arange(W))
        model.x, model.y = x.copy(), y.copy()
        return model

    drift, columns = _probe(build, build().noise_rows, lambda m: np.array([m.x, m.y, m.rotation.phi]))
    # MC noise rows: 0 = W_R, 1 = W_x, 2 = W_y; reorder the state rows to (x, y, phi) = (0, 1, 2).
    _assert_model_matches(photon_nudging_model(p, coords="x,y,phi"), (x, y, phi), drift, columns, (0, 1, 2))


@pytest.mark.parametrize("d_trans", [0.0, 0.2])
def test_nudging_polar_reduction_is_itos_formula(d_trans):
    """(rho, chi) from the SDE by Ito's formula equals the closed form of the module docstring."""
    p = PhotonNudgingParameters(alpha0_deg=30.0, L=20.0, d_trans=d_trans)
    rng = np.random.default_rng(6)
    rho, chi = rng.uniform(1.0, 60.0, W), rng.uniform(-np.pi, np.pi, W)
    model = photon_nudging_model(p, coords="rho,chi")
    v = p.motility(np.abs(chi))
    a_rho, a_chi = model.drift(rho, chi)
    np.testing.assert_allclose(a_rho, -v * np.cos(chi) + d_trans / rho, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a_chi, v * np.sin(chi) / rho, rtol=1e-12, atol=1e-14)
    d = model.diffusion(rho, chi)
    np.testing.assert_allclose(d[(1, 1)], p.d_rot + d_trans / rho**2, rtol=1e-12)
    np.testing.assert_allclose(np.broadcast_to(d.get((0, 0), 0.0), (W,)), d_trans, rtol=1e-12)
    np.testing.assert_allclose(np.broadcast_to(d.get((0, 1), 0.0), (W,)), 0.0, atol=1e-14)


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_free_abp_fpe_equals_mc_step(rotation):
    """The free ABP step of langevin_check.free_abp (free_abp_move with v0 dt, sqrt(2 D_T dt))."""
    p = FreeABPParameters(v0=1.3, d_trans=0.4, rotation=rotation)
    x, y, phi = _random_states(7)
    ex, ey = np.cos(phi), np.sin(phi)
    amplitude = np.sqrt(2.0 * p.d_trans * DT)

    def step(zx, zy):
        return np.array(free_abp_move(x, y, ex, ey, zx, zy, p.v0 * DT, amplitude)) - np.array([x, y])

    base = step(0.0, 0.0)
    columns = [(step(1.0, 0.0) - base) / np.sqrt(DT), (step(0.0, 1.0) - base) / np.sqrt(DT)]
    sde = free_abp_sde(p)
    if rotation == "2d":
        model = sde.reduced("x,y,phi")
        drift = model.drift(x, y, phi)
        d = model.diffusion(x, y, phi)
    else:
        state = (x, y, ex, ey, 0.0 * ex)  # e in the (x, y) plane, a point of the sphere
        drift, d = sde.full_drift(*state), sde.diffusion(*state)
    np.testing.assert_allclose(drift[0], base[0] / DT, rtol=RTOL)
    np.testing.assert_allclose(drift[1], base[1] / DT, rtol=RTOL)
    for i, j in ((0, 0), (0, 1), (1, 1)):
        np.testing.assert_allclose(np.broadcast_to(d.get((i, j), 0.0), (W,)), _half_square(columns, i, j),
                                   rtol=RTOL, atol=1e-12)


def _sdes():
    trap = OpticalTrapParameters(beta=10.0, d_trans=0.3)
    yield optical_trap_sde(trap, "linear")
    yield optical_trap_sde(trap, "self-consistent")
    yield optical_trap_sde(trap.replace(rotation="3d"), "self-consistent")
    yield optical_trap_sde(trap, "coarse-grained")
    yield photon_nudging_sde(PhotonNudgingParameters(d_trans=0.2))
    yield free_abp_sde(FreeABPParameters(d_trans=0.1, rotation="3d"))


@pytest.mark.parametrize("sde", list(_sdes()), ids=lambda s: f"{s.name}-{s.rotation}")
def test_diffusion_is_half_sigma_sigma_transpose(sde):
    """diffusion() (closed-form orientation block) equals 1/2 sigma sigma^T of full_noise() at random states."""
    rng = np.random.default_rng(8)
    x, y = rng.uniform(-30, 30, W), rng.uniform(-10, 10, W)
    if sde.rotation == "3d":
        e = rng.normal(size=(3, W))
        state = (x, y, *(e / np.linalg.norm(e, axis=0)))
    elif sde.rotation == "2d":
        state = (x, y, rng.uniform(0, 2 * np.pi, W))
    else:
        state = (x, y)
    sigma = sde.full_noise(*state)
    n = len(sde.state)
    d = sde.diffusion(*state)
    for i in range(n):
        for j in range(i, n):
            expected = 0.5 * sum(sigma.get((i, k), 0.0) * sigma.get((j, k), 0.0) for k in range(len(sde.noises)))
            np.testing.assert_allclose(np.broadcast_to(d.get((i, j), 0.0), (W,)),
                                       np.broadcast_to(expected, (W,)), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("closure", ["linear", "self-consistent"])
def test_reductions_are_exact(closure):
    """The x-row depends on the orientation only, the y-row not on x: the reductions drop nothing."""
    sde = optical_trap_sde(OpticalTrapParameters(beta=10.0, d_trans=0.3), closure)
    rng = np.random.default_rng(9)
    phi = rng.uniform(0, 2 * np.pi, W)
    a = sde.full_drift(rng.uniform(-30, 30, W), rng.uniform(-10, 10, W), phi)
    b = sde.full_drift(rng.uniform(-30, 30, W), rng.uniform(-10, 10, W), phi)
    np.testing.assert_array_equal(a[0], b[0])  # x-drift: no y, no x
    y = rng.uniform(-10, 10, W)
    c = sde.diffusion(rng.uniform(-30, 30, W), y, phi)
    e = sde.diffusion(rng.uniform(-30, 30, W), y, phi)
    for key in c:
        np.testing.assert_array_equal(c[key], e[key])  # no x anywhere


def test_reduced_refuses_unknown_axes():
    sde = optical_trap_sde(OpticalTrapParameters(), "linear")
    with pytest.raises(ParameterError, match="coords"):
        sde.reduced("x,u")
    with pytest.raises(ParameterError, match="rotation"):
        optical_trap_sde(OpticalTrapParameters(rotation="3d"), "linear").polar(10.0)


def test_small_delay_is_a_deprecated_alias_of_linear():
    assert DYNAMICS_ALIASES == {"small-delay": "linear"}
    with pytest.warns(DeprecationWarning, match="linear"):
        assert canonical_dynamics("small-delay") == "linear"
    p = OpticalTrapParameters(beta=10.0, L=10.0)
    with pytest.warns(DeprecationWarning):
        old = simulate_first_passage(p, dynamics="small-delay", n=50, dt=0.05, seed=4, backend="numpy")
    new = simulate_first_passage(p, dynamics="linear", n=50, dt=0.05, seed=4, backend="numpy")
    assert old.dynamics == new.dynamics == "linear"
    np.testing.assert_array_equal(old.times, new.times)


# ---------------------------------------------------------------------------- the shared wall


def test_mc_uses_the_models_wall_by_default():
    """x_min unset: the Monte Carlo reflects at params.x_min, the Fokker--Planck wall."""
    p = OpticalTrapParameters(beta=0.5, L=5.0, x_min=-3.0)
    walled = simulate_first_passage(p, dynamics="delayed", n=64, dt=0.05, seed=2, backend="numpy")
    explicit = simulate_first_passage(p, dynamics="delayed", n=64, dt=0.05, seed=2, backend="numpy", x_min=-3.0)
    free = simulate_first_passage(p, dynamics="delayed", n=64, dt=0.05, seed=2, backend="numpy", x_min=NO_WALL)
    assert walled.x_min == -3.0 and walled.params["x_min"] == -3.0
    np.testing.assert_array_equal(walled.times, explicit.times)
    assert free.x_min is None and free.params["x_min"] is None
    # A wall 3 sigma behind the start stops the backward excursions: the mean arrival is shorter.
    assert walled.mfpt < free.mfpt


def test_an_explicit_wall_replaces_the_models_wall_in_the_record():
    p = OpticalTrapParameters(beta=1.0, L=5.0)
    result = simulate_first_passage(p, dynamics="coarse-grained", n=32, dt=0.05, seed=1, backend="numpy",
                                    x_min=-7.0)
    assert result.x_min == -7.0 and result.params["x_min"] == -7.0


@pytest.mark.parametrize("dynamics", ["delayed", "linear", "self-consistent", "coarse-grained"])
def test_infinite_mfpt_without_t_max_is_refused(dynamics):
    """beta = 0 and no wall: no drift to the target, the MFPT is infinite and the run would never end."""
    p = OpticalTrapParameters(beta=0.0, L=20.0)
    with pytest.raises(ParameterError, match="t_max") as info:
        simulate_first_passage(p, dynamics=dynamics, n=10, dt=0.05, seed=1, x_min=NO_WALL)
    assert "infinite" in str(info.value)
    censored = simulate_first_passage(p, dynamics=dynamics, n=10, dt=0.05, seed=1, x_min=NO_WALL, t_max=5.0,
                                      backend="numpy")
    assert censored.t_max == 5.0


def test_free_nudging_without_t_max_is_refused():
    p = PhotonNudgingParameters(f0=0.0, L=5.0)
    with pytest.raises(ParameterError, match="t_max"):
        simulate_first_passage(p, dynamics="nudging", n=10, dt=0.05, seed=1)


@pytest.mark.timeout(120)
def test_cli_mc_at_beta_zero_ends(capsys):
    """``fpe mc --beta 0 --L 20 --n 200 --dt 0.05`` used to hang (no wall, no t_max); now it has the FPE wall."""
    code = main(["mc", "--beta", "0", "--L", "20", "--n", "200", "--dt", "0.05", "--json", "--workers", "1"])
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    assert record["x_min"] == -100.0 and record["params"]["x_min"] == -100.0
    assert record["censored"] == 0 and math.isfinite(record["mfpt"])


def test_models_equal_the_papers_equations_written_out_by_hand():
    """An independent check of the one definition: the FPE coefficients against the equations written out here.

    Linear closure (paper eq. fl, with the intensity clipped at 0 in the y-equation as in eq. bl):
    dx = v0 e_x (1 + beta delta v0 e_x - eta0 delta) dt + ..., I = 1 + beta delta v0 e_x,
    dy = max(I, 0) (v0 e_y - eta0 y) dt.  Photon nudging (true orientation, eq. alpa):
    v = v0 (1 + f0 (alpha0 - alpha) / alpha0) for alpha < alpha0, else v0; dr = v e dt.
    """
    rng = np.random.default_rng(3)
    x, y, phi = rng.uniform(-50, 50, 200), rng.uniform(-20, 20, 200), rng.uniform(0, 2 * np.pi, 200)
    p = OpticalTrapParameters(beta=10.0, L=100.0)
    model = optical_trap_model(p, closure="linear", coords="x,y,phi")
    e_x, e_y = np.cos(phi), np.sin(phi)
    a_x, a_y, a_phi = (np.broadcast_to(np.asarray(v, float), x.shape) for v in model.drift(x, y, phi))
    intensity = 1.0 + p.beta * p.delay * p.v0 * e_x
    np.testing.assert_allclose(a_x, p.v0 * e_x * (1.0 + p.beta * p.delay * p.v0 * e_x - p.eta0 * p.delay),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a_y, np.maximum(intensity, 0.0) * (p.v0 * e_y - p.eta0 * y), rtol=1e-12, atol=1e-12)
    assert np.all(a_phi == 0.0)
    assert model.diffusion(x, y, phi)[(2, 2)] == pytest.approx(1.0 / p.tau_r)

    q = PhotonNudgingParameters(alpha0_deg=30.0, L=20.0)
    nudge = photon_nudging_model(q, coords="x,y,phi")
    b_x, b_y, _ = (np.broadcast_to(np.asarray(v, float), x.shape) for v in nudge.drift(x, y, phi))
    to_target = np.stack([q.L - x, -y])
    cos_alpha = (e_x * to_target[0] + e_y * to_target[1]) / np.hypot(*to_target)
    alpha = np.arccos(np.clip(cos_alpha, -1.0, 1.0))
    alpha0 = np.radians(q.alpha0_deg)
    speed = np.where(alpha < alpha0, q.v0 * (1.0 + q.f0 * (alpha0 - alpha) / alpha0), q.v0)
    np.testing.assert_allclose(b_x, speed * e_x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(b_y, speed * e_y, rtol=1e-10, atol=1e-12)


def test_reduction_on_the_sphere_keeps_only_exact_axes():
    sde = optical_trap_sde(OpticalTrapParameters(rotation="3d"), "linear")
    with pytest.raises(ParameterError, match="coords"):
        sde.reduced("x,y,u")


def test_cli_mc_without_the_wall(capsys):
    """--no-wall runs the paper's set-up (no wall at all); it cannot be combined with a wall position."""
    argv = ["mc", "--beta", "10", "--L", "10", "--n", "50", "--dt", "0.05", "--seed", "2", "--backend", "numpy",
            "--quiet", "--json"]
    assert main([*argv, "--no-wall"]) == 0
    assert json.loads(capsys.readouterr().out)["x_min"] is None
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["x_min"] == -100.0
    assert main([*argv, "--no-wall", "--x-min", "-50"]) == 2
    assert "wall" in capsys.readouterr().err
