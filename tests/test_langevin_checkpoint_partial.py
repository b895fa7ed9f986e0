"""Checkpoint granularity of interrupted Monte Carlo runs, and the backend fallback without numba."""

import os

import numpy as np
import pytest

import langevin_check.engine as engine
from fpe.models import OpticalTrapParameters
from langevin_check import simulate_first_passage

KW = {"dynamics": "delayed", "n": 600, "dt": 0.02, "seed": 1, "chunk_size": 100, "t_max": 400.0,
      "backend": "numpy", "workers": 1}


def test_interrupted_group_keeps_finished_chunks_and_resumes_bit_identically(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "_REPORT_EVERY_S", 0.0)  # report progress at every noise block
    params = OpticalTrapParameters(beta=10, L=15.0)
    reference = simulate_first_passage(params, **KW)
    finished = [0]

    def interrupt(count):
        finished[0] += count
        if finished[0] >= 540:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate_first_passage(params, checkpoint_dir=tmp_path, progress=interrupt, **KW)
    saved = [f for f in os.listdir(tmp_path) if not f.startswith(".")]
    # 540 of 600 particles finished: at least one 100-particle chunk was complete and must be on disk
    assert saved, "no chunk was checkpointed before the interrupt"
    resumed = simulate_first_passage(params, checkpoint_dir=tmp_path, **KW)
    assert np.array_equal(resumed.times, reference.times)
    assert resumed.mfpt == reference.mfpt


def test_without_numba_auto_falls_back_to_numpy_and_numba_is_refused(monkeypatch):
    import langevin_check.kernels as kernels
    from fpe.engine.errors import ParameterError

    monkeypatch.setattr(kernels, "numba_available", lambda: False)
    assert kernels.resolve_backend("auto") == "numpy"
    with pytest.raises(ParameterError, match="numba is not installed"):
        kernels.resolve_backend("numba")
    result = simulate_first_passage(OpticalTrapParameters(beta=10, L=5.0), dynamics="delayed", n=50, dt=0.02,
                                    seed=2, backend="auto", workers=1)
    assert result.arrived == 50
