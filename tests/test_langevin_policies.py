"""Intensity clipping, blow-up, censoring, nudging, trajectories."""

import json

import numpy as np
import pytest

from fpe.engine.errors import NegativeIntensityError
from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters
from langevin_check import record_trajectories, simulate_first_passage

STRONG = OpticalTrapParameters(beta=20.0, L=20.0)


def test_delayed_model_clips_a_positive_fraction_at_large_beta():
    result = simulate_first_passage(STRONG, dynamics="delayed", n=200, dt=0.01, seed=4,
                                    t_max=100.0)
    assert result.clipped_fraction > 0.0
    assert result.clip == "zero"


def test_clip_raise_raises_negative_intensity_error():
    with pytest.raises(NegativeIntensityError, match="clip='raise'"):
        simulate_first_passage(STRONG, dynamics="delayed", n=200, dt=0.01, seed=4,
                               t_max=100.0, clip="raise")


def test_self_consistent_closure_never_clips():
    result = simulate_first_passage(STRONG, dynamics="self-consistent", n=100, dt=0.01, seed=4,
                                    t_max=50.0)
    assert result.clipped_fraction == 0.0


def test_censoring_is_reported_and_not_hidden():
    params = OpticalTrapParameters(beta=10.0, L=100.0)
    result = simulate_first_passage(params, dynamics="coarse-grained", n=500, dt=0.01, seed=8,
                                    t_max=20.0)
    assert 0.0 < result.censored_fraction < 1.0
    assert result.censored == result.n - result.arrived == result.n - result.times.size
    assert result.mfpt_method != "sample mean"
    assert "extrapolated" in result.mfpt_method
    assert result.mfpt_arrived < result.restricted_mean <= 20.0
    assert result.mfpt > result.restricted_mean
    assert np.all(result.times <= 20.0)
    json.dumps(result.to_dict())


def test_all_censored_gives_no_mfpt_but_a_lower_bound():
    params = OpticalTrapParameters(beta=10.0, L=100.0)
    result = simulate_first_passage(params, dynamics="delayed", n=50, dt=0.01, seed=8,
                                    t_max=1.0)
    assert result.censored_fraction == 1.0
    assert np.isnan(result.mfpt) and result.mfpt_method.startswith("unavailable")
    assert result.restricted_mean == pytest.approx(1.0)
    assert json.loads(json.dumps(result.to_dict()))["mfpt"] is None


@pytest.mark.parametrize("orientation", ["estimated", "true"])
def test_photon_nudging_reaches_a_close_target(orientation):
    params = PhotonNudgingParameters(v0=0.5, L=3.0, capture_radius=1.0, tau_r=5.0)
    result = simulate_first_passage(params, dynamics="nudging", orientation=orientation, n=200,
                                    dt=0.01, seed=3, t_max=300.0, phi0=0.0)
    # Pointing at the target, boosted motion crosses 2 sigma within ~ 2 / (0.5 * 8) = 0.5.
    assert result.arrived_fraction > 0.5
    assert result.times.min() > 0.0


def test_recorded_trajectories_have_the_requested_shape_and_start_at_the_origin():
    traj = record_trajectories(OpticalTrapParameters(L=300.0), dynamics="delayed", record=3,
                               stride=10, dt=0.01, seed=2, t_max=5.0, phi0=0.0)
    assert traj.t.shape == (51,)
    assert traj.x.shape == traj.y.shape == traj.phi.shape == (51, 3)
    assert np.all(traj.x[0] == 0.0) and np.all(traj.phi[0] == 0.0)
    np.testing.assert_allclose(np.diff(traj.t), 0.1)
    assert np.all(traj.x[-1] > 0.0)
