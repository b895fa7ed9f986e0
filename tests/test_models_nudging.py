"""Photon nudging with the true orientation on (rho, chi): refinement, outer radius, the kink at alpha0.

Paper parameters (eqs. ``velot``, ``1p``): v0 = 0.1, f0 = 7, alpha0 = 30 deg,
tau_r = 65, L = 20, R_c = 1.  Numbers in comments: docs/models.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from fpe import mean_first_passage_time
from fpe.engine.errors import ParameterError
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator, photon_nudging_mfpt


def test_motility_is_continuous_at_the_cut_off():
    """v = v0 (1 + f0 (alpha0 - alpha)/alpha0) below alpha0, v0 above: continuous, slope jumps."""
    p = PhotonNudgingParameters()
    eps = 1e-9
    below, above = p.motility(np.array([p.alpha0 - eps, p.alpha0 + eps]))
    assert below == pytest.approx(above, abs=1e-8) and above == p.v0
    assert p.motility(np.array([0.0]))[0] == pytest.approx(p.v0 * (1 + p.f0), rel=1e-15)


def _refined(outer_radius, resolutions):
    p = PhotonNudgingParameters(outer_radius=outer_radius)
    return [photon_nudging_mfpt(p, resolution=r) for r in resolutions]


def test_rho_chi_mfpt_converges_coarse_default():
    """R_out = 25 (closest wall): coarse 1373.1 +- 5.9, default 1367.5 +- 3.2 (Richardson in rho).

    The two agree within the sum of their error estimates.  This holds at R_out = 25, where the
    rho-error dominates; see the slow test for what the estimate misses.
    """
    coarse, default = _refined(25.0, ("coarse", "default"))
    assert coarse.extrapolated and default.extrapolated
    assert abs(coarse.mfpt - default.mfpt) <= coarse.grid_error_estimate + default.grid_error_estimate
    assert default.mfpt == pytest.approx(1367.5, rel=2e-3)  # regression value with its 0.2 % error


@pytest.mark.slow
@pytest.mark.parametrize("outer_radius", [25.0, None])
def test_rho_chi_mfpt_converges_to_fine(outer_radius):
    """coarse -> default -> fine: differences shrink and default is within 0.2 % of fine.

    The stated grid_error_estimate covers only the rho-spacing (Richardson at
    fixed n_angle); the chi-error (second order, 64 -> 128 -> 256 cells) is not
    in it.  At the default R_out = 2L + 10 R_c = 50 this matters: coarse 1788.4
    +- 0.47, default 1779.9 +- 0.21, fine 1778.0 +- 0.34, i.e. the default's
    real error (~1.8) is ~9x its estimate.  So the test asserts convergence,
    not that the estimates bound the differences.
    """
    coarse, default, fine = _refined(outer_radius, ("coarse", "default", "fine"))
    assert abs(default.mfpt - fine.mfpt) < abs(coarse.mfpt - default.mfpt)
    assert default.mfpt == pytest.approx(fine.mfpt, rel=2e-3)


def test_outer_radius_matters():
    """The reflecting outer circle shortens the capture time: R_out = 25 -> 1367, 50 -> 1780, 100 -> 1980.

    "coarse" without extrapolation is enough for the ordering (differences 400 >> grid error 10).
    """
    values = [photon_nudging_mfpt(PhotonNudgingParameters(outer_radius=r), resolution="coarse").mfpt
              for r in (25.0, 50.0, 100.0)]
    assert values[0] < values[1] < values[2]
    assert values[1] - values[0] > 300 and values[2] - values[1] > 100


@pytest.mark.parametrize("outer_radius", [25.0, None])
def test_kink_at_alpha0_gives_no_oscillation(outer_radius):
    """The MFPT field T(rho, chi) along chi at fixed rho has no spurious extrema.

    It is symmetric in chi (round-off), increases monotonically in |chi| over
    |chi| <= 120 deg -- across the kink of v at alpha0 = 30 deg -- and is
    unimodal in |chi| (at most one sign change of the slope).  The one physical
    non-monotonicity: close to the capture disk (rho < 1.3) with R_out = 25, T
    peaks near |chi| ~ 140 deg and falls by 2e-5 relative towards 180 deg
    (a particle pointing straight away turns towards chi = pi and drifts away
    radially, one pointing at 140 deg passes the disk tangentially first); it is
    smooth, not an oscillation.
    """
    p = PhotonNudgingParameters(outer_radius=outer_radius)
    gen = photon_nudging_generator(p, resolution="default")
    field = photon_nudging_mfpt(p, resolution="default", extrapolate=False, moments=1).result.field
    chi = gen.grid.axis("chi").centers
    pos = chi > 0
    t_pos = field[:, pos]  # |chi| increasing
    t_neg = field[:, ~pos][:, ::-1]  # chi -> -chi
    scale = field.max()
    assert np.abs(t_pos - t_neg).max() <= 1e-10 * scale  # mirror symmetry; measured 2e-14
    slopes = np.diff(t_pos, axis=1)
    up_to_120 = chi[pos][1:] <= np.radians(120.0)
    assert (slopes[:, up_to_120] > 0).all()
    sign_changes = (np.diff(np.sign(slopes), axis=1) != 0).sum(axis=1)
    assert sign_changes.max() <= 1
    assert slopes.min() >= -1e-4 * scale  # the physical dip near the disk is ~2e-5 of the maximum


def _absorbing(**kw):
    return PhotonNudgingParameters(outer_radius=25.0, outer_boundary="absorbing", **kw)


def test_absorbing_outer_circle_is_a_second_sink():
    """(rho, chi) with sink "outer": splitting probabilities sum to 1; value 249.2 at n_rho = 512, 128 angles."""
    r = photon_nudging_mfpt(_absorbing(), resolution=NudgingResolution(n_rho=256, n_angle=64, n_xy=16),
                            extrapolate=False, moments=1).result
    assert set(r.splitting) == {"target", "outer"}
    assert sum(r.splitting.values()) == pytest.approx(1.0, abs=1e-9)
    assert r.value == pytest.approx(249.4, rel=3e-3)  # 249.42 at 256 x 64; angular error +0.13 % (docs/models.md)


def test_absorbing_circle_square_faces_absorb():
    """The outer circle touches the square at four points; the square's faces there must absorb.

    Regression: with reflecting square faces, D_T = 0 particles heading out near (L - R_out, 0) stuck
    there (MFPT 267.5 instead of 228.5 at 64^2 x 16).  The cell next to the tangent point must lose
    outward-heading probability to the sink "outer".
    """
    gen = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution=NudgingResolution(16, 16, 48),
                                   plane_transport="faces")
    _, y, phi = gen.grid.axes
    outer = gen.expand(gen.sinks["outer"], fill=0.0)
    j = int(np.argmin(np.abs(y.centers)))
    backwards = np.cos(phi.centers) < -0.5
    assert np.all(outer[0, j, backwards] > 0.0)


@pytest.mark.slow
def test_x_y_phi_converges_towards_rho_chi():
    """alpha0 = 30 deg, L = 20, R_c = 1, absorbing outer circle at R_out = 25: (x, y, phi) vs (rho, chi).

    Measured (docs/models.md): 229.48 (100^2 x 32) and 236.21 (200^2 x 32) vs (rho, chi) 249.17 -- monotone from
    below, gap ratio 0.66 for halved dx (observed order ~0.5).  1 % agreement is NOT reached at affordable
    grids; this asserts the measured convergence: below the reference, and the gap shrinks by at least 20 %.
    """
    ref = mean_first_passage_time(photon_nudging_generator(_absorbing(), resolution=NudgingResolution(512, 128, 16)),
                                  {"rho": 20.0}, moments=1).value
    values = []
    for n in (100, 200):
        gen = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution=NudgingResolution(16, 32, n),
                                       plane_transport="faces")
        values.append(mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1, method="amg").value)
    gaps = [ref - v for v in values]
    assert gaps[0] > gaps[1] > 0.0
    assert gaps[1] < 0.8 * gaps[0]


@pytest.mark.slow
def test_x_y_phi_default_preset_agrees_with_rho_chi_at_stokes_einstein_translational_noise():
    """D_T = 0.005 (~ sigma^2 D_R / 3): the layers have a physical width, the circles are cut cells.

    Measured (docs/models.md): n = 128 / 181 / 256 -> -2.9 / -1.7 / -0.84 % against (rho, chi)
    235.32, monotone from below.  The default preset (256^2 x 32 and its 128^2 grid, kinetic
    solver, ~45 s) is within 1 %; its coarse grid is farther off and below (the convergence is
    real, not a cancellation), and the error estimate covers the measured gap.
    """
    params = _absorbing(d_trans=0.005)
    ref = mean_first_passage_time(photon_nudging_generator(params, resolution=NudgingResolution(512, 128, 16)),
                                  {"rho": 20.0}, moments=1).value
    r = photon_nudging_mfpt(params, coords="x,y,phi", moments=1)
    assert abs(r.mfpt / ref - 1.0) < 0.01
    assert r.refinement[0]["mfpt"] < r.mfpt < ref
    assert r.grid_error_estimate > ref - r.mfpt


@pytest.mark.slow
def test_lattice_plane_transport_closes_most_of_the_gap_at_d_t_zero():
    """D_T = 0, absorbing circle at 25, n = 200^2 x 32: faces -5.2 %, lattice jumps -1.70 % (measured).

    The lattice removes most of the crosswind numerical diffusion in the kinetic layers
    (docs/models.md: n = 300 / 400 / 500 -> -1.29 / -1.03 / -0.85 %).  Asserted: lattice within 2 %,
    below 0.4 of the faces' error.
    """
    params = _absorbing()
    ref = mean_first_passage_time(photon_nudging_generator(params, resolution=NudgingResolution(512, 128, 16)),
                                  {"rho": 20.0}, moments=1).value
    errors = {}
    for transport in ("faces", "lattice"):
        gen = photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(16, 32, 200),
                                       plane_transport=transport)
        value = mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1, method="amg").value
        errors[transport] = abs(value / ref - 1.0)
    assert errors["lattice"] < 0.02
    assert errors["lattice"] < 0.4 * errors["faces"]


def _absorbing_mc_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "nudging_absorbing_mc.py"
    spec = importlib.util.spec_from_file_location("nudging_absorbing_mc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("d_trans", [0.0, 0.005])
def test_rho_chi_with_absorbing_circle_matches_independent_mc(d_trans):
    """(rho, chi), sink "outer" at 25, against the independent Euler simulation of benchmarks/nudging_absorbing_mc.py.

    N = 6000, dt = 0.05, seed 7 (measured): D_T = 0: 251.30 +- 3.46, capture 0.264 +- 0.006 vs (rho, chi) 249.5;
    D_T = 0.005: 236.18 +- 3.17, capture 0.263 +- 0.006 vs 236.09 / 0.266 (the D_T terms D_T/rho and
    D_T/rho^2 of the reduction enter).  3.5 SE: false alarm 5e-4 for a fixed seed.  The MC has no Brownian
    bridge at the circles; its bias at dt = 0.05 (capture -0.003, docs/models.md) is below 1 SE here.
    """
    params = _absorbing(d_trans=d_trans)
    mc = _absorbing_mc_module().simulate(params, n=6000, dt=0.05, seed=7)
    r = photon_nudging_mfpt(params, resolution=NudgingResolution(n_rho=256, n_angle=64, n_xy=16),
                            extrapolate=False, moments=1).result
    assert abs(mc["mfpt"] - r.value) < 3.5 * mc["sem"]
    assert abs(mc["p_target"] - r.splitting["target"]) < 3.5 * mc["p_target_se"]
    assert 0.05 * r.value > 3.5 * mc["sem"]  # non-vacuity: a 5 % error would be detected


def test_weak_translational_noise_shortens_capture_measurably():
    """The D_T = 0 capture time is a singular limit: D_T = 0.001 (a fifth of the Stokes--Einstein value
    sigma^2 D_R / 3 = 1/195) already lowers it by 1.7 % (measured 249.2 -> 244.9 at 512 x 128; the MC of
    benchmarks/nudging_absorbing_mc.py, N = 8e4, sees 248.4 +- 0.9 -> 245.6 +- 0.9).  This is why first-order
    upwinding in (x, y, phi), whose numerical diffusion is ~v dx/4, cannot reach 1 % at D_T = 0 (docs/models.md).
    Bounds: the measured 0.983 with a margin that still fails if D_T were ignored (ratio 1) or doubled (0.966).
    """
    res = NudgingResolution(n_rho=256, n_angle=64, n_xy=16)
    values = [photon_nudging_mfpt(_absorbing(d_trans=d), resolution=res, extrapolate=False, moments=1).mfpt
              for d in (0.0, 0.001, 0.0025, 0.005, 0.01)]
    assert 0.975 < values[1] / values[0] < 0.99
    assert all(np.diff(values) < 0.0)  # monotone over the measured ladder


def test_angular_error_estimate_predicts_the_error_of_the_angular_step():
    """photon_nudging_mfpt adds |T(n_chi) - T(n_chi/2)|/3 (second order) to its error estimate.

    Measured (absorbing circle): at n_rho = 512 T(32/64/128/256) = 250.78 / 249.48 / 249.17 / 249.08; at
    n_rho = 128 and 64 angles the estimate is 0.43 against the error 0.39 w.r.t. 256 angles.
    Bounds [0.5, 1.5] x estimate: a first-order or a vanishing estimate fails.
    """
    coarse = NudgingResolution(n_rho=128, n_angle=64, n_xy=16)
    r = photon_nudging_mfpt(_absorbing(), resolution=coarse, moments=1)
    fine_angles = photon_nudging_mfpt(_absorbing(), resolution=NudgingResolution(128, 256, 16), extrapolate=False,
                                      moments=1).mfpt
    error = abs(r.mfpt_grid - fine_angles)
    assert 0.5 * r.angular_error_estimate < error < 1.5 * r.angular_error_estimate
    assert r.grid_error_estimate >= r.angular_error_estimate
    assert np.isnan(photon_nudging_mfpt(_absorbing(), resolution=coarse, extrapolate=False).angular_error_estimate)


def test_x_y_phi_auto_transport_follows_the_measured_errors():
    """The auto rule (docs/models.md): rays at D_T = 0 in an absorbing circle, lattice with walls, faces with noise."""
    small = NudgingResolution(16, 32, 24)
    cases = ((_absorbing(), small, "rays"), (_absorbing(d_trans=0.005), small, "faces"),
             (_absorbing(), NudgingResolution(16, 12, 24), "lattice"),  # 12 headings are no lattice directions
             (_absorbing(), NudgingResolution(16, 16, 24), "lattice"),  # rays on 16 only when asked for
             (PhotonNudgingParameters(alpha0_deg=30, L=5, outer_radius=8), small, "lattice"))  # reflecting circle
    for params, res, expected in cases:
        auto = photon_nudging_generator(params, coords="x,y,phi", resolution=res)
        explicit = photon_nudging_generator(params, coords="x,y,phi", resolution=res, plane_transport=expected)
        assert (auto.matrix != explicit.matrix).nnz == 0, expected
        assert np.array_equal(auto.grid.axes[2].centers, explicit.grid.axes[2].centers)
    staircase = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution=small, region_boundary="staircase")
    assert staircase.scheme == "sg+lattice"  # clustered cells: no rays
    # the (rho, chi) reduction keeps its face fluxes whatever D_T
    assert photon_nudging_generator(_absorbing(), resolution=NudgingResolution(32, 16, 16)).size == 32 * 16


def test_rays_put_every_heading_on_one_lattice_direction():
    """plane_transport='rays': 32 headings on the reach-3 directions, each cell one jump (no bracketing pair)."""
    from fpe.engine.lattice import lattice_offsets

    gen = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution=NudgingResolution(16, 32, 32),
                                   plane_transport="rays")
    assert gen.scheme.endswith("+lattice3")
    offsets = lattice_offsets(3)
    np.testing.assert_allclose(gen.grid.axes[2].centers, np.arctan2(offsets[:, 1], offsets[:, 0]) % (2 * np.pi))
    # each column: one plane jump (or a sink) plus two angular neighbours and the diagonal
    counts = np.diff(gen.matrix.tocsc().indptr)
    assert counts.max() <= 4


@pytest.mark.parametrize("change, match", [
    (dict(res=NudgingResolution(16, 24, 32)), "n_angle"),
    (dict(params=_absorbing(d_trans=0.005)), "D_T = 0"),
    (dict(params=PhotonNudgingParameters(alpha0_deg=30, L=5, outer_radius=8)), "absorbing outer circle"),
    (dict(region_boundary="staircase"), "region_boundary"),
])
def test_rays_refuse_what_their_long_jumps_cannot_carry(change, match):
    """Rays need 8/16/32/48/80 headings, D_T = 0 and no walls (a reflecting circle is a staircase wall)."""
    params, res = change.get("params", _absorbing()), change.get("res", NudgingResolution(16, 32, 32))
    with pytest.raises(ParameterError, match=match):
        photon_nudging_generator(params, coords="x,y,phi", resolution=res, plane_transport="rays",
                                 region_boundary=change.get("region_boundary", "crossing"))


def _no_assembly(monkeypatch):
    import fpe.models.photon_nudging as nudging

    def refuse(*args, **kwargs):
        raise AssertionError("the grid was assembled before the refusal")

    monkeypatch.setattr(nudging, "assemble_generator", refuse)


def test_x_y_phi_fine_preset_is_refused_before_assembly(monkeypatch):
    """A named (x, y, phi) preset above the cell limit is refused at once (no minutes-long assembly)."""
    from fpe.models.photon_nudging import XYPHI_NUDGING_CELL_LIMIT, XYPHI_NUDGING_RESOLUTIONS, XYPHI_RAY_RESOLUTIONS

    for table in (XYPHI_NUDGING_RESOLUTIONS, XYPHI_RAY_RESOLUTIONS):
        fine, default = table["fine"], table["default"]
        assert fine.n_xy**2 * fine.n_angle > XYPHI_NUDGING_CELL_LIMIT >= default.n_xy**2 * default.n_angle
    _no_assembly(monkeypatch)
    for params in (_absorbing(), _absorbing(d_trans=0.005)):  # rays, faces
        with pytest.raises(ParameterError, match="resolution"):
            photon_nudging_mfpt(params, coords="x,y,phi", resolution="fine")


def test_x_y_phi_presets_follow_the_plane_transport():
    """Rays (D_T = 0, absorbing circle) get their own, larger presets; faces and the lattice the others."""
    from fpe.models.photon_nudging import XYPHI_NUDGING_RESOLUTIONS, XYPHI_RAY_RESOLUTIONS

    rays = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution="coarse")
    assert rays.scheme.endswith("+lattice3") and rays.grid.shape[0] == XYPHI_RAY_RESOLUTIONS["coarse"].n_xy
    lattice = photon_nudging_generator(_absorbing(), coords="x,y,phi", resolution="coarse", plane_transport="lattice")
    assert lattice.grid.shape[0] == XYPHI_NUDGING_RESOLUTIONS["coarse"].n_xy < rays.grid.shape[0]


def test_x_y_phi_mfpt_reports_the_half_grid_difference_as_its_error():
    """Two grids on (x, y, phi): the finest value, not extrapolated, error = the refinement difference."""
    r = photon_nudging_mfpt(_absorbing(), coords="x,y,phi", resolution=NudgingResolution(16, 8, 32), moments=1)
    assert [row["shape"] for row in r.refinement] == [[16, 16, 8], [32, 32, 8]]
    assert not r.extrapolated and r.mfpt == r.mfpt_grid == r.refinement[-1]["mfpt"]
    assert r.grid_error_estimate == pytest.approx(abs(r.refinement[1]["mfpt"] - r.refinement[0]["mfpt"]))
    assert r.grid_error_estimate > 0.0


def test_x_y_phi_presets_with_obstacles_have_fewer_plane_cells():
    """Obstacles make each cell dearer (sliding lattice + D_T faces), so their presets are smaller."""
    from fpe.engine.geometry import Disk, Geometry
    from fpe.models.photon_nudging import XYPHI_NUDGING_RESOLUTIONS, XYPHI_OBSTACLE_RESOLUTIONS

    assert all(XYPHI_OBSTACLE_RESOLUTIONS[name].n_xy <= XYPHI_NUDGING_RESOLUTIONS[name].n_xy
               for name in XYPHI_NUDGING_RESOLUTIONS)
    assert XYPHI_OBSTACLE_RESOLUTIONS["default"].n_xy == 192
    params = PhotonNudgingParameters(alpha0_deg=45, L=10, d_trans=0.005, outer_radius=25, outer_boundary="absorbing")
    gen = photon_nudging_generator(params, coords="x,y,phi", resolution="coarse", geometry=Geometry((Disk(5, 0, 2),)))
    assert gen.grid.shape == (96, 96, 32)
    with pytest.raises(ParameterError, match="resolution"):
        photon_nudging_mfpt(params, coords="x,y,phi", resolution="fine", geometry=Geometry((Disk(5, 0, 2),)))


def test_x_y_phi_arrival_preset_is_refused_before_assembly(monkeypatch):
    """Forward runs on a named (x, y, phi) preset are refused from the grid size, at once."""
    from fpe.models.photon_nudging import photon_nudging_arrival

    _no_assembly(monkeypatch)
    with pytest.raises(ParameterError, match="forward"):
        photon_nudging_arrival(_absorbing(), coords="x,y,phi")


def test_rays_approach_the_reduction_monotonically_from_below():
    """Rays at D_T = 0 (absorbing circle at 25): n = 64 / 128 give 227.65 / 238.08 below (rho, chi) 249.17.

    Measured over n = 64 ... 512 (docs/models.md) the approach is monotone from below; a regression
    of the scheme (a wrong jump, a lost sink) breaks the ordering or the values (0.1 % tolerance:
    the grids are fixed, only the solver's 1e-10 residual and rounding differ between machines).
    """
    values = [photon_nudging_mfpt(_absorbing(), coords="x,y,phi", resolution=NudgingResolution(16, 32, n),
                                  extrapolate=False, moments=1).mfpt for n in (64, 128)]
    assert values[0] < values[1] < 249.17
    assert values == pytest.approx([227.65, 238.08], rel=1e-3)


@pytest.mark.slow
def test_rays_default_preset_is_within_one_percent_of_the_reduction():
    """The default (x, y, phi) preset at D_T = 0 (rays, 320^2 x 32): -0.84 % from (rho, chi) 249.17 (+-0.1).

    Asserted: within 1 % (the criterion the preset was chosen for) and the capture probability within
    3.5 % of 0.2620 (measured 2.8 % low, not improving with n; docs/models.md).
    """
    r = photon_nudging_mfpt(_absorbing(), coords="x,y,phi")
    assert r.result.solver == "iterative"
    assert abs(r.mfpt / 249.17 - 1.0) < 0.01
    assert abs(r.result.splitting["target"] / 0.2620 - 1.0) < 0.035
