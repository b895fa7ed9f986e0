"""Monte Carlo against closed forms: free ABP mean, drift-diffusion MFPT, sphere rotation."""

import numpy as np
import pytest

from fpe.models.closures import coarse_grained_drift
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters
from langevin_check import simulate_first_passage, simulate_free_abp
from langevin_check.orientation import DiskOrientation, SphereOrientation, complex_rotation_exact
from langevin_check.streams import NormalBlocks, chunk_generator


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_free_abp_mean_position_matches_eq_mean(rotation):
    params = FreeABPParameters(v0=1.0, tau_r=5.0, rotation=rotation)
    moments = simulate_free_abp(params, n=3000, dt=0.01, t_max=10.0, seed=11, stride=100)
    expected = params.v0 * params.tau_r * (1.0 - np.exp(-moments.t / params.tau_r))
    later = moments.t > 0
    assert np.all(np.abs(moments.mean_x[later] - expected[later]) < 4 * moments.sem_x[later])
    assert np.all(np.abs(moments.mean_y[later]) < 4 * moments.sem_y[later])
    assert moments.msd[-1] > moments.msd[1]


def test_free_abp_translational_noise_adds_4_dt_t_to_the_msd():
    params = FreeABPParameters(v0=0.0 + 1e-12, tau_r=1.0, d_trans=0.5)
    moments = simulate_free_abp(params, n=4000, dt=0.01, t_max=2.0, seed=3, stride=50,
                                phi0=None)
    expected = 4 * params.d_trans * moments.t
    later = moments.t > 0
    assert np.all(np.abs(moments.msd[later] - expected[later]) < 4 * moments.sem_msd[later])


@pytest.mark.parametrize("beta", [5.0, 10.0])
def test_coarse_grained_mfpt_is_l_over_drift(beta):
    # Drift-diffusion on the half line without wall: E[T] = L / V exactly.
    params = OpticalTrapParameters(beta=beta, L=20.0)
    result = simulate_first_passage(params, dynamics="coarse-grained", n=4000, dt=0.01, seed=5)
    exact = params.L / coarse_grained_drift(params)
    assert result.censored == 0 and result.mfpt_method == "sample mean"
    assert abs(result.mfpt - exact) < 4 * result.sem


def test_reflecting_wall_keeps_particles_behind_it_and_delays_nothing_much():
    params = OpticalTrapParameters(beta=10.0, L=20.0)
    traj = simulate_first_passage(params, dynamics="coarse-grained", n=20, dt=0.01, seed=2,
                                  x_min=-1.0, record=20, stride=1).trajectories
    assert np.nanmin(traj.x) >= -1.0


def test_sphere_rotation_preserves_norm_and_decorrelates_as_exp_minus_t_over_tau():
    tau_r, dt, steps, n = 2.0, 0.01, 200, 4000
    rng = chunk_generator(9, 0)
    sphere = SphereOrientation(n, 1.0 / (2.0 * tau_r), dt)  # starts at e = (1, 0, 0)
    noise = NormalBlocks(rng, 3, n)
    for step in range(steps):
        sphere.advance(noise.draw(), step)
    np.testing.assert_allclose(np.einsum("ij,ij->j", sphere.e, sphere.e), 1.0, atol=1e-12)
    correlation = sphere.e[0]
    expected = np.exp(-steps * dt / tau_r)
    assert abs(correlation.mean() - expected) < 4 * correlation.std() / np.sqrt(n)


def test_all_trap_dynamics_run_and_report(tmp_path):
    params = OpticalTrapParameters(beta=10.0, L=10.0, rotation="3d", d_trans=0.1)
    for dynamics in ("delayed", "linear", "self-consistent", "coarse-grained"):
        result = simulate_first_passage(params, dynamics=dynamics, n=64, dt=0.02, seed=1,
                                        t_max=200.0)
        assert result.n == 64 and result.arrived > 0
        assert np.all((result.times > 0) & (result.times <= 200.0))
        summary = result.to_dict()
        for key in ("mfpt", "sem", "n", "arrived_fraction", "clipped_fraction", "wall_s"):
            assert key in summary


def test_whole_block_disk_rotation_is_the_step_by_step_one_bit_for_bit():
    # A narrow working set rotates e through a block in one complex accumulate; with a refill mid-block
    # and the resynchronisation at step 255 it must still give exactly the per-step numbers.
    if not complex_rotation_exact():
        pytest.skip("this numpy build's complex product is not the rotation's (whole blocks are not used)")
    rng = np.random.default_rng(3)
    width = 40
    whole, stepwise = DiskOrientation(width, 1.0 / 130.0, 0.01), DiskOrientation(width, 1.0 / 130.0, 0.01)
    initial = rng.uniform(0.0, 2.0 * np.pi, (1, width))
    for ori in (whole, stepwise):
        ori.fresh(np.arange(width), initial)
    for start in (192, 224, 256):  # the block of 224 ends with a resynchronisation step
        normals = rng.standard_normal((32, width))
        whole.prepare([(0, normals[:, :25]), (25, normals[:, 25:])], start, whole=True)
        stepwise.prepare([(0, normals)], start)
        assert whole.whole is not None and stepwise.whole is None
        for k in range(32):
            whole.advance(normals[k:k + 1], start + k)
            stepwise.advance(normals[k:k + 1], start + k)
            if k in (10, 31):
                rows, angles = np.array([3, 17, 30]), rng.uniform(0.0, 2.0 * np.pi, (1, 3))
                whole.fresh(rows, angles)
                stepwise.fresh(rows, angles)
            np.testing.assert_array_equal(whole.phi, stepwise.phi)
        np.testing.assert_array_equal(whole.e, stepwise.e)  # e is brought up to date after the block
