"""Seeds, worker independence and checkpoint/resume."""

import numpy as np
import pytest

from fpe.engine.errors import ParameterError
from fpe.models.parameters import OpticalTrapParameters
from langevin_check import simulate_first_passage
from langevin_check.checkpoint import chunk_path

PARAMS = OpticalTrapParameters(beta=10.0, L=15.0)
OPTIONS = {"dynamics": "delayed", "n": 300, "dt": 0.02, "t_max": 200.0, "chunk_size": 100}


def test_same_seed_identical_and_different_seed_different():
    a = simulate_first_passage(PARAMS, seed=7, **OPTIONS)
    b = simulate_first_passage(PARAMS, seed=7, **OPTIONS)
    c = simulate_first_passage(PARAMS, seed=8, **OPTIONS)
    np.testing.assert_array_equal(a.times, b.times)
    assert a.mfpt == b.mfpt and a.clipped_fraction == b.clipped_fraction
    assert not np.array_equal(a.times, c.times)
    assert a.config_hash == b.config_hash != c.config_hash


def test_one_and_two_workers_are_bit_identical():
    serial = simulate_first_passage(PARAMS, seed=3, workers=1, **OPTIONS)
    parallel = simulate_first_passage(PARAMS, seed=3, workers=2, **OPTIONS)
    np.testing.assert_array_equal(serial.times, parallel.times)
    assert serial.particle_steps == parallel.particle_steps
    assert serial.to_dict() | {"wall_s": 0} == parallel.to_dict() | {"wall_s": 0}


def test_checkpoint_resume_recomputes_only_the_missing_chunk(tmp_path):
    first = simulate_first_passage(PARAMS, seed=5, checkpoint_dir=tmp_path, **OPTIONS)
    assert first.chunks_computed == 3 and first.chunks_loaded == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "chunk_000000.npz", "chunk_000001.npz", "chunk_000002.npz"]
    chunk_path(tmp_path, 1).unlink()
    resumed = simulate_first_passage(PARAMS, seed=5, checkpoint_dir=tmp_path, **OPTIONS)
    assert resumed.chunks_computed == 1 and resumed.chunks_loaded == 2
    np.testing.assert_array_equal(first.times, resumed.times)
    assert resumed.mfpt == first.mfpt
    again = simulate_first_passage(PARAMS, seed=5, checkpoint_dir=tmp_path, **OPTIONS)
    assert again.chunks_computed == 0


def test_checkpoint_of_another_configuration_is_refused(tmp_path):
    simulate_first_passage(PARAMS, seed=5, checkpoint_dir=tmp_path, **OPTIONS)
    with pytest.raises(ParameterError) as info:
        simulate_first_passage(PARAMS, seed=6, checkpoint_dir=tmp_path, **OPTIONS)
    assert info.value.name == "checkpoint_dir"
