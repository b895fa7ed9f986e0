"""Input validation of the Langevin Monte Carlo entry points."""

import pytest

from fpe.engine.errors import ParameterError
from fpe.models.parameters import (
    FreeABPParameters,
    OpticalTrapParameters,
    PhotonNudgingParameters,
)
from langevin_check import simulate_first_passage, simulate_free_abp, steps_per_delay

TRAP = OpticalTrapParameters(L=5.0)


def run(**overrides):
    options = {"dynamics": "delayed", "n": 10, "dt": 0.01, "seed": 1, "t_max": 1.0}
    options.update(overrides)
    params = options.pop("params", TRAP)
    return simulate_first_passage(params, **options)


def test_non_integral_delay_over_dt_names_dt():
    with pytest.raises(ParameterError) as info:
        run(dt=0.03)
    assert info.value.name == "dt"
    assert "integer" in str(info.value)


def test_decimal_dt_within_round_off_is_accepted():
    assert steps_per_delay(1.0, 0.01) == 100
    assert steps_per_delay(0.3, 0.1) == 3


def test_nudging_estimated_checks_dt_but_true_orientation_does_not():
    nudge = PhotonNudgingParameters()
    with pytest.raises(ParameterError, match="dt"):
        run(params=nudge, dynamics="nudging", dt=0.3)
    run(params=nudge, dynamics="nudging", orientation="true", dt=0.3)


@pytest.mark.parametrize("n", [0, -3, 1.5, True, "ten"])
def test_bad_particle_number(n):
    with pytest.raises(ParameterError) as info:
        run(n=n)
    assert info.value.name == "n"


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_bad_time_step(dt):
    with pytest.raises(ParameterError) as info:
        run(dt=dt)
    assert info.value.name == "dt"


def test_unknown_dynamics_suggests_the_nearest_name():
    with pytest.raises(ParameterError) as info:
        run(dynamics="delayd")
    assert info.value.name == "dynamics"
    assert "did you mean 'delayed'" in str(info.value)


def test_unknown_clip_policy():
    with pytest.raises(ParameterError) as info:
        run(clip="clamp")
    assert info.value.name == "clip"


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"t_max": 0.0}, "t_max"),
        ({"x_min": 1.0}, "x_min"),
        ({"seed": -1}, "seed"),
        ({"workers": 0}, "workers"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"record": 11}, "record"),
        ({"stride": 0}, "stride"),
        ({"orientation": "true"}, "orientation"),
        ({"params": PhotonNudgingParameters()}, "params"),
        ({"params": FreeABPParameters()}, "params"),
        ({"params": TRAP, "dynamics": "nudging"}, "params"),
        ({"params": PhotonNudgingParameters(), "dynamics": "nudging", "orientation": "guess"},
         "orientation"),
    ],
)
def test_other_bad_arguments_name_the_argument(overrides, name):
    with pytest.raises(ParameterError) as info:
        run(**overrides)
    assert info.value.name == name


def test_free_abp_validation():
    with pytest.raises(ParameterError) as info:
        simulate_free_abp(TRAP, n=10, dt=0.1, t_max=1.0, seed=0)
    assert info.value.name == "params"
    with pytest.raises(ParameterError) as info:
        simulate_free_abp(FreeABPParameters(), n=10, dt=-0.1, t_max=1.0, seed=0)
    assert info.value.name == "dt"


def test_nudging_refuses_an_absorbing_outer_circle():
    """The MC has only the reflecting wall: an absorbing one must not be silently replaced by it."""
    nudge = PhotonNudgingParameters(outer_radius=25.0, outer_boundary="absorbing")
    with pytest.raises(ParameterError) as info:
        run(params=nudge, dynamics="nudging", orientation="true", dt=0.1)
    assert info.value.name == "outer_boundary"


def test_outer_boundary_is_validated():
    with pytest.raises(ParameterError) as info:
        PhotonNudgingParameters(outer_boundary="periodic")
    assert info.value.name == "outer_boundary"
