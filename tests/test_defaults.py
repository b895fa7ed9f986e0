"""Defaults that solve the problem the user asked: the open plane for photon nudging, a confined
channel for ``fpe steady``, grids that resolve the target distance and the persistence length,
and the validity note of every optical-trap result."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fpe.app.cli import main
from fpe.engine.backward import mean_first_passage_time
from fpe.engine.errors import ParameterError
from fpe.models.optical_trap import Resolution
from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters
from fpe.models.photon_nudging import (
    FAR_WIDTH_CAP,
    NUDGING_RESOLUTIONS,
    OPEN_PLANE_TOLERANCE,
    near_radius,
    nudging_rho_axis,
    open_plane_domain,
    photon_nudging_generator,
    photon_nudging_mfpt,
)
from fpe.models.solve import optical_trap_arrival, optical_trap_channel, optical_trap_mfpt
from fpe.models.validity import MAP_MC, MAP_RELATIVE_ERROR, nearest_map_point, validity_note

NUDGING_L5 = PhotonNudgingParameters(L=5.0)


# ----------------------------------------------------------------------------- photon nudging: open plane


def test_default_nudging_domain_is_converged_in_the_outer_radius() -> None:
    domain = open_plane_domain(NUDGING_L5, resolution="coarse")
    assert domain.outer_radius > near_radius(NUDGING_L5)
    assert domain.domain_error_estimate <= OPEN_PLANE_TOLERANCE * domain.values[-1]
    # Independent of the stopping rule: a circle twice as far out (same grid family, coarsest grid)
    # moves T by less than the tolerance, whereas the old default circle at 2 L + 10 R_c is >> 1 % off.
    coarse = NUDGING_RESOLUTIONS["coarse"].coarsened(4)
    farther = 2.0 * domain.outer_radius - NUDGING_L5.L
    t_far = mean_first_passage_time(photon_nudging_generator(NUDGING_L5, resolution=coarse,
                                                             open_plane_radius=farther),
                                    {"rho": NUDGING_L5.L}, moments=1, wall_diagnostics=False).value
    assert abs(t_far - domain.values[-1]) <= OPEN_PLANE_TOLERANCE * t_far
    assert domain.values[0] < 0.9 * t_far  # measured 1110 vs ~1640 at L = 5


def test_default_nudging_mfpt_reports_the_open_plane() -> None:
    result = photon_nudging_mfpt(NUDGING_L5, resolution="coarse", extrapolate=False)
    bounded = photon_nudging_mfpt(NUDGING_L5.replace(outer_radius=near_radius(NUDGING_L5)), resolution="coarse",
                                  extrapolate=False)
    summary = result.to_dict()
    assert summary["domain_error_estimate"] <= OPEN_PLANE_TOLERANCE * result.mfpt
    assert summary["params"]["outer_radius_used"] > near_radius(NUDGING_L5)
    assert summary["params"]["domain"] == "open plane"
    # The bounded circle at 2 L + 10 R_c is ~30 % faster (the grid error is ~1 %, far below that).
    assert result.mfpt > 1.2 * bounded.mfpt
    assert np.isnan(bounded.domain_error_estimate)


def test_explicit_outer_radius_keeps_its_bounded_grid() -> None:
    params = NUDGING_L5.replace(outer_radius=40.0)
    axis = nudging_rho_axis(params, 64, outer_radius=500.0)
    assert axis.edges[0] == params.capture_radius and axis.edges[-1] == 40.0 and axis.n == 64


def test_open_plane_far_cells_continue_the_near_cells_and_stay_bounded() -> None:
    for params, outer in ((PhotonNudgingParameters(L=20.0), 360.0), (NUDGING_L5, 300.0)):
        near = nudging_rho_axis(params.replace(outer_radius=near_radius(params)), 128)
        axis = nudging_rho_axis(params, 128, outer_radius=outer)
        widths = np.diff(axis.edges)
        assert np.all(widths > 0) and axis.edges[-1] == outer
        np.testing.assert_array_equal(axis.edges[:129], near.edges)
        last_near = near.widths[-1]
        # The map's first far cell matches the continuous slope of the near map (discrete last cell within 2 %).
        assert widths[128] == pytest.approx(last_near, rel=0.02)
        # Widest far cell: FAR_WIDTH_CAP x the last near cell, or 4 l_p / n_rho where that is wider
        # (l_p = v0 (1 + f0) tau_r = 52 sigma; at L = 20 both are ~0.81 sigma x 2 at n_rho = 128).
        persistence = params.v0 * (1.0 + params.f0) * params.tau_r
        widest = max(FAR_WIDTH_CAP * last_near, FAR_WIDTH_CAP * 2.0 * persistence / 128)
        assert widths.max() <= widest * 1.02
        assert widths.max() >= 0.98 * widest


def test_open_plane_refuses_no_drift() -> None:
    with pytest.raises(ParameterError, match="outer_radius"):
        open_plane_domain(NUDGING_L5.replace(f0=0.0), resolution="coarse")


# ----------------------------------------------------------------------------- fpe steady: a confined channel


def test_steady_refuses_a_channel_without_trap(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["steady", "--eta0", "0", "--resolution", "coarse"]) == 2
    assert "eta0" in capsys.readouterr().err


def test_channel_piled_up_at_the_walls_is_refused() -> None:
    # A y-domain of +-3 sigma for a channel of rms width ~7 sigma: the walls, not the trap, set <y^2>.
    with pytest.raises(ParameterError, match="confined channel"):
        optical_trap_channel(OpticalTrapParameters(), closure="self-consistent", resolution="coarse",
                             y_half_width=3.0)


def test_default_steady_is_a_confined_channel(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["steady", "--resolution", "coarse", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    # Confined: no mass at the y-walls, and <y^2> far below the domain's (a flat density on +-Y has Y^2 / 3).
    assert summary["wall_mass"] < 1e-12
    assert summary["mean_y2"] < 0.1 * summary["grid"]["axes"][0]["upper"] ** 2 / 3


# ----------------------------------------------------------------------------- grids that resolve the problem


def test_x_cells_wider_than_a_tenth_of_l_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mfpt", "--x-min=-1e6", "--resolution", "coarse"]) == 2
    err = capsys.readouterr().err
    assert "x_min" in err and "--x-min" in err
    with pytest.raises(ParameterError, match="x_min"):
        optical_trap_arrival(OpticalTrapParameters(x_min=-1e6), resolution="coarse")


def test_unresolved_persistence_length_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mfpt", "--tau-r", "1e-6", "--resolution", "coarse"]) == 2
    assert "tau_r" in capsys.readouterr().err
    # The coarse-grained closure is the diffusive limit itself (no orientation to resolve).
    coarse_grained = optical_trap_mfpt(OpticalTrapParameters(tau_r=1e-3, L=20.0), closure="coarse-grained",
                                       resolution="coarse")
    assert np.isfinite(coarse_grained.mfpt)


# ----------------------------------------------------------------------------- validity note


def test_validity_note_gives_the_measured_error_at_the_nearest_map_point() -> None:
    params = OpticalTrapParameters(beta=9.0, tau_r=70.0, L=200.0, x_min=-100.0)
    assert nearest_map_point(params) == (65.0, 10.0)
    note = validity_note(params, "self-consistent")
    assert f"{100 * MAP_RELATIVE_ERROR['self-consistent'][(65.0, 10.0)]:+.1f} %" in note
    assert "measured at" not in note  # the map's own settings
    assert "L = 1000" in validity_note(params.replace(L=1000.0), "self-consistent")


def test_validity_note_outside_the_map() -> None:
    for params in (OpticalTrapParameters(beta=0.0), OpticalTrapParameters(tau_r=500.0),
                   OpticalTrapParameters(beta=100.0)):
        assert "outside the mapped range" in validity_note(params, "self-consistent")


def test_map_data_cover_every_point_for_every_closure() -> None:
    for closure, errors in MAP_RELATIVE_ERROR.items():
        assert set(errors) == set(MAP_MC), closure


def test_mfpt_and_arrival_results_carry_the_note(capsys: pytest.CaptureFixture[str]) -> None:
    params = OpticalTrapParameters(L=20.0, x_min=-20.0)
    assert "validity" in optical_trap_mfpt(params, resolution="coarse").to_dict()["validity"]
    dist = optical_trap_arrival(params, resolution=Resolution(n_x=64, n_angle=16), survival_tol=1e-3)
    assert dist.diagnostics["validity"].startswith("validity:")
    assert main(["mfpt", "--tau-r", "500", "--resolution", "coarse"]) == 0
    captured = capsys.readouterr()
    assert "outside the mapped range" in captured.err and "outside the mapped range" in captured.out


def test_nudging_cli_states_the_domain(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mfpt", "--model", "photon-nudging", "--L", "5", "--resolution", "coarse", "--no-extrapolate"]) == 0
    captured = capsys.readouterr()
    assert "outer circle at R_out" in captured.out and "open-plane error estimate" in captured.out
    assert "warning" not in captured.err  # converged: the open plane itself
    assert main(["mfpt", "--model", "photon-nudging", "--L", "5", "--resolution", "coarse", "--outer-radius", "20",
                 "--no-extrapolate"]) == 0
    assert "outer circle" not in capsys.readouterr().out  # a bounded cell was asked for


def test_nudging_results_carry_the_estimated_orientation_note():
    """Photon nudging's FPE (true orientation) says how far the paper's estimated-orientation model was."""
    from fpe.models.parameters import PhotonNudgingParameters
    from fpe.models.photon_nudging import photon_nudging_arrival, photon_nudging_mfpt
    from fpe.models.validity import NUDGING_MC, nudging_validity_note

    params = PhotonNudgingParameters(alpha0_deg=30.0, L=5.0, outer_radius=40.0)
    est, _, true, _ = NUDGING_MC[(30.0, 5.0)]
    note = nudging_validity_note(params)
    assert "true-orientation" in note and f"{est / true:.2f}" in note
    assert photon_nudging_mfpt(params, resolution="coarse").validity == note
    dist = photon_nudging_arrival(params, resolution="coarse", survival_tol=1e-3)
    assert dist.diagnostics["validity"] == note
    assert "outside the mapped range" in nudging_validity_note(params.replace(alpha0_deg=120.0))
    assert "this run has f0 = 3" in nudging_validity_note(params.replace(f0=3.0))
