"""The compiled (numba) backend against the numpy backend, and the shared per-step physics.

The numba tests are skipped when numba is not installed (CI installs ``.[test]``
only); the physics tests run everywhere.  Both backends evaluate the formulas
of langevin_check.physics in the same order, so +, -, *, /, sqrt, cos and sin
agree bit for bit on x86-64; numpy's AVX-512 exp/arccos may differ from libm
in the last bit, which can move a nudging arrival time by round-off.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fpe.engine.errors import NegativeIntensityError, ParameterError
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters
from langevin_check import simulate_first_passage, simulate_free_abp
from langevin_check.config import make_config
from langevin_check.delayed import DelayedTrap
from langevin_check.kernels import compiled, numba_available, resolve_backend
from langevin_check.physics import bridge_uniform, disk_entry, nudging_motility, rotate_disk, rotate_sphere
from langevin_check.runner import compute_group
from langevin_check.streams import chunk_generator, restore_sfc64_states, sfc64_states

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not installed (optional extra 'fast')")


def test_motility_formula_equals_the_parameter_objects_law():
    params = PhotonNudgingParameters(f0=7.0, alpha0_deg=60.0)
    alpha = np.random.default_rng(0).uniform(0.0, np.pi, 1000)
    np.testing.assert_array_equal(nudging_motility(alpha, params.v0, params.f0, params.alpha0),
                                  params.motility(alpha))


def test_small_angle_disk_rotation_matches_exact_rotation_to_fifth_order():
    a = np.array([1e-3, -2e-2, 5e-2])
    ex, ey = rotate_disk(np.cos(0.3), np.sin(0.3), a)
    # Error of the truncated series: O(a^5 / 120) in the angle, |a| <= 0.05 -> < 3e-9.
    np.testing.assert_allclose(ex, np.cos(0.3 + a), atol=3e-9)
    np.testing.assert_allclose(ey, np.sin(0.3 + a), atol=3e-9)


def test_sphere_rotation_is_a_rotation_about_w():
    rng = np.random.default_rng(1)
    e = rng.standard_normal((3, 50))
    e /= np.linalg.norm(e, axis=0)
    w = 0.3 * rng.standard_normal((3, 50))
    out = np.array(rotate_sphere(*e, *w))
    np.testing.assert_allclose(np.linalg.norm(out, axis=0), 1.0, atol=1e-14)
    # A rotation about w keeps the component along w.
    np.testing.assert_allclose(np.einsum("ij,ij->j", out, w), np.einsum("ij,ij->j", e, w), atol=1e-14)


def test_disk_entry_finds_the_first_crossing_and_misses():
    inside, s = disk_entry(np.array([-3.0, -3.0, 0.5]), np.array([0.0, 5.0, 0.0]),
                           np.array([0.0, 0.0, 0.6]), np.array([0.0, 5.0, 0.0]), 0.0, 0.0, 1.0)
    np.testing.assert_array_equal(inside, [False, False, True])
    assert s[0] == pytest.approx(2.0 / 3.0)  # from x = -3 to 0 enters at x = -1
    assert not 0.0 <= s[1] <= 1.0


def test_bridge_uniforms_are_uniform_and_depend_only_on_particle_and_age():
    key = np.uint64(123456789)
    particle = np.repeat(np.arange(200, dtype=np.uint64), 500)
    age = np.tile(np.arange(500, dtype=np.uint64), 200)
    u = bridge_uniform(key, particle, age)
    assert np.all((u >= 0.0) & (u < 1.0))
    # 1e5 uniforms: mean 1/2 with SE 1/sqrt(12e5) = 9e-4, tolerance 4 SE; lag-1 correlation SE 3e-3.
    assert abs(u.mean() - 0.5) < 4 * 9.2e-4
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 4 * 3.2e-3
    np.testing.assert_array_equal(u[7:9], bridge_uniform(key, particle[7:9], age[7:9]))


def test_backend_validation():
    with pytest.raises(ParameterError, match="backend"):
        resolve_backend("fortran")
    assert resolve_backend("numpy") == "numpy"


def test_refilled_slots_give_the_same_statistics_as_a_full_working_set():
    # Slots < chunk size refill from the queue: different streams, same law.
    params = OpticalTrapParameters(beta=10.0, L=5.0, d_trans=0.05)
    # The wall at x = -2 keeps the slow tail short (no particle wanders far back).
    full = simulate_first_passage(params, dynamics="delayed", n=600, dt=0.05, seed=3, backend="numpy",
                                  chunk_size=300, x_min=-2.0)
    refill = simulate_first_passage(params, dynamics="delayed", n=600, dt=0.05, seed=3, backend="numpy",
                                    chunk_size=300, slots=30, x_min=-2.0)
    assert refill.particle_steps > 0 and not np.array_equal(full.times, refill.times)
    # Independent ensembles: the means agree within 4 combined standard errors.
    assert abs(full.mfpt - refill.mfpt) < 4 * np.hypot(full.sem, refill.sem)


@needs_numba
@pytest.mark.parametrize("rotation", ["2d", "3d"])
@pytest.mark.parametrize("d_trans", [0.0, 0.05])
def test_numba_delayed_trap_is_bit_identical_to_numpy(rotation, d_trans):
    params = OpticalTrapParameters(beta=10.0, L=8.0, rotation=rotation, d_trans=d_trans)
    runs = [simulate_first_passage(params, dynamics="delayed", n=300, dt=0.05, seed=5, x_min=-3.0,
                                   chunk_size=128, slots=64, t_max=40.0, backend=backend)
            for backend in ("numpy", "numba")]
    assert runs[1].backend == "numba"
    np.testing.assert_array_equal(runs[0].times, runs[1].times)
    assert runs[0].particle_steps == runs[1].particle_steps
    assert runs[0].clipped_fraction == runs[1].clipped_fraction


@needs_numba
@pytest.mark.parametrize("stride", [1, 7, 45])
def test_recording_on_the_numba_backend_is_bit_identical_to_numpy(stride):
    # With record, numba runs every step but the recorded ones (numpy takes those and the snapshot);
    # the trajectories, including the censored particles' last frames, must not depend on that.
    params = OpticalTrapParameters(beta=10.0, L=8.0)
    runs = [simulate_first_passage(params, dynamics="delayed", n=200, dt=0.05, seed=3, x_min=-3.0,
                                   chunk_size=100, slots=100, t_max=30.0, record=6, stride=stride,
                                   backend=backend) for backend in ("numpy", "numba")]
    assert runs[1].backend == "numba"
    np.testing.assert_array_equal(runs[0].times, runs[1].times)
    assert runs[0].particle_steps == runs[1].particle_steps
    for name in ("t", "x", "y", "phi"):
        np.testing.assert_array_equal(getattr(runs[0].trajectories, name), getattr(runs[1].trajectories, name))


@needs_numba
def test_numba_coarse_grained_is_bit_identical_to_numpy():
    params = OpticalTrapParameters(beta=10.0, L=5.0)
    runs = [simulate_first_passage(params, dynamics="coarse-grained", n=300, dt=0.05, seed=2, x_min=-2.0,
                                   chunk_size=100, slots=32, backend=backend) for backend in ("numpy", "numba")]
    np.testing.assert_array_equal(runs[0].times, runs[1].times)


@needs_numba
@pytest.mark.parametrize("orientation", ["estimated", "true"])
def test_numba_nudging_agrees_with_numpy_to_round_off(orientation):
    params = PhotonNudgingParameters(v0=0.5, L=4.0, capture_radius=1.0, tau_r=5.0, outer_radius=8.0,
                                     d_trans=0.01)
    runs = [simulate_first_passage(params, dynamics="nudging", orientation=orientation, n=300, dt=0.05,
                                   seed=4, chunk_size=150, slots=50, t_max=100.0, backend=backend)
            for backend in ("numpy", "numba")]
    a, b = runs[0].times, runs[1].times
    # numpy's AVX-512 arccos and libm's may differ in the last bit: the arrival times agree to
    # round-off except where a last-bit difference moves an arrival by a step (then the refill
    # order of that slot shifts).  Most particles are unaffected; the means agree to a fraction of an SE.
    same = np.isclose(a, b, rtol=1e-9, atol=0.0)
    assert same.mean() > 0.9
    assert abs(runs[0].mfpt - runs[1].mfpt) < 0.5 * runs[0].sem


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_a_chunk_does_not_depend_on_the_chunks_it_runs_beside(backend):
    # A worker runs its chunks side by side; which chunks share a group is a scheduling decision.
    config = make_config(OpticalTrapParameters(beta=10.0, L=5.0, d_trans=0.05), dynamics="delayed", n=300,
                         dt=0.05, seed=6, chunk_size=100, slots=40, t_max=30.0)
    together = compute_group(config, [0, 1, 2], backend=backend)
    apart = {**compute_group(config, [0], backend=backend), **compute_group(config, [1, 2], backend=backend)}
    for index in range(3):
        np.testing.assert_array_equal(together[index].arrival_times, apart[index].arrival_times)
        assert together[index].particle_steps == apart[index].particle_steps


@needs_numba
@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_numba_free_abp_agrees_with_numpy(rotation):
    params = FreeABPParameters(v0=1.0, tau_r=5.0, d_trans=0.1, rotation=rotation)
    a, b = (simulate_free_abp(params, n=500, dt=0.01, t_max=2.0, seed=3, stride=50, backend=backend)
            for backend in ("numpy", "numba"))
    np.testing.assert_array_equal(a.t, b.t)
    # Same trajectories; only the order of the ensemble sums differs.
    np.testing.assert_allclose(a.mean_x, b.mean_x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.msd, b.msd, rtol=1e-12, atol=1e-14)


@needs_numba
@pytest.mark.parametrize("shape", [(32, 1, 4096), (32, 3, 1000)])
def test_in_kernel_normals_are_numpys_bit_for_bit(shape):
    # 1.3e5 and 1e5 normals per call, 8 calls: the ziggurat's wedge (~1 % of draws) and tail
    # (~3e-4) branches occur hundreds of times, so each path of the generator is compared.
    kernels = compiled()
    assert kernels["in_kernel_normals"]
    expected_rng, rng = chunk_generator(9, 4), chunk_generator(9, 4)
    states = sfc64_states([rng])
    ours, theirs = np.empty(shape), np.empty(shape)
    for _ in range(8):
        kernels["fill_normals"](states, 0, ours, *shape)
        expected_rng.standard_normal(out=theirs)
        np.testing.assert_array_equal(ours.view(np.uint64), theirs.view(np.uint64))
    restore_sfc64_states([rng], states)
    np.testing.assert_array_equal(rng.bit_generator.state["state"]["state"],
                                  expected_rng.bit_generator.state["state"]["state"])
    assert rng.standard_normal() == expected_rng.standard_normal()


def test_sfc64_states_refuses_other_bit_generators():
    assert sfc64_states([chunk_generator(1, 0), np.random.default_rng(1)]) is None


@needs_numba
def test_a_failing_group_reports_its_earliest_failure():
    # The compiled kernels run a group chunk after chunk; a failure must still report the earliest
    # step of any chunk, as a step-by-step loop over all slots would.
    config = make_config(OpticalTrapParameters(beta=20.0, L=20.0), dynamics="delayed", n=300, dt=0.01, seed=4,
                         chunk_size=100, t_max=100.0, clip="raise")
    times = {}
    for indices in ([0], [1], [2], [0, 1, 2], [2, 1, 0]):
        with pytest.raises(NegativeIntensityError) as info:
            compute_group(config, list(indices), backend="numba")
        times[tuple(indices)] = float(str(info.value).split("at t = ")[1].split()[0])
    earliest = min(times[(0,)], times[(1,)], times[(2,)])
    assert times[(0, 1, 2)] == times[(2, 1, 0)] == earliest
    assert len({times[(0,)], times[(1,)], times[(2,)]}) > 1  # the chunks fail at different steps


def test_delayed_ring_steps_continue_the_double_buffered_steps_bit_for_bit():
    # Numpy steps keep (x, y) in an (m+1)-level ring; steps run beside a kernel keep the kernel's
    # (m, W) history. Switching to the ring mid-run (step 7, the ring wraps after m = 20) must
    # change no bit of the positions.
    params = OpticalTrapParameters(beta=10.0, L=8.0, d_trans=0.05)
    width, steps = 16, 70
    z = np.random.default_rng(0).standard_normal((steps, 3, width))
    table = SimpleNamespace(active=np.ones(width, dtype=bool), chunk=np.zeros(width, dtype=np.int64),
                            counts=np.zeros((1, 3), dtype=np.int64))
    finals = []
    for switch in (steps, 7, 0):
        model = DelayedTrap(params, width=width, dt=0.05, clip="zero", x_min=-3.0,
                            initial=np.linspace(0.0, 6.0, width)[np.newaxis, :])
        model.fresh(np.arange(width), np.arange(width))
        model.kernel = object()  # stands for a compiled kernel: the double-buffered steps
        for k in range(steps):
            if k == switch:
                model.kernel = None
            model.step(z[k], k, table)
        finals.append((model.x.copy(), model.y.copy(), model.x_old.copy()))
    assert model._ring is not None  # the last run took the ring path
    for final in finals[1:]:
        for a, b in zip(finals[0], final, strict=True):
            np.testing.assert_array_equal(a, b)
