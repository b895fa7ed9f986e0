"""Shapes in the (x, y) plane: validation, the FPE with obstacles and extra targets, the MC reflection rule."""

import math

import numpy as np
import pytest

from fpe.engine.errors import ParameterError
from fpe.engine.geometry import Disk, Geometry, Target, Wall, channel
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import (
    NudgingResolution,
    photon_nudging_arrival,
    photon_nudging_generator,
    photon_nudging_mfpt,
)
from langevin_check.obstacles import reflect_into_free_space, simulate_geometry

SMALL = NudgingResolution(8, 16, 32)


def _params(**kw):
    base = {"alpha0_deg": 45.0, "L": 10.0, "capture_radius": 1.0, "d_trans": 0.005, "outer_radius": 25.0,
            "outer_boundary": "absorbing"}
    return PhotonNudgingParameters(**{**base, **kw})


# --- validation ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [lambda: Disk(0, 0, -1), lambda: Disk(0, 0, 0), lambda: Disk(float("nan"), 0, 1),
                                  lambda: Wall(0, 0, 0, 0), lambda: Target(5, 5, -1),
                                  lambda: Target(5, 5, 1, label="outer"), lambda: Target(5, 5, 1, label="target"),
                                  lambda: channel(0.0)])
def test_bad_shapes_raise(make):
    with pytest.raises(ParameterError):
        make()


def test_geometry_refuses_duplicate_or_overlapping_targets():
    with pytest.raises(ParameterError, match="unique"):
        Geometry(targets=(Target(5, 5, 1, "a"), Target(5, -5, 1, "a")))
    with pytest.raises(ParameterError, match="disjoint"):
        Geometry(targets=(Target(5, 5, 1, "a"), Target(5, 6, 1, "b")))
    with pytest.raises(ParameterError, match="obstacles"):
        Geometry(obstacles=("disk",))
    with pytest.raises(ParameterError, match="targets"):
        Geometry(targets=((5, 5, 1),))


@pytest.mark.parametrize("geometry, match", [
    (Geometry((Disk(0.5, 0, 1),)), "start"),                       # covers the start (0, 0)
    (Geometry((Disk(10, 2.5, 2),)), "capture disk"),              # touches the capture disk at (10, 0)
    (Geometry((Wall(8, 0, 1, 0),)), "capture disk"),              # the solid x > 8 holds the target
    (Geometry((Disk(5, 0, 2),), (Target(5, 2.5, 1, "t2"),)), "obstacle"),
    (Geometry(targets=(Target(0, 0.5, 1, "t2"),)), "start"),
    (Geometry(targets=(Target(10, 1.8, 1, "t2"),)), "capture disk"),
    (Geometry(targets=(Target(10, 24.5, 1, "t2"),)), "outer circle"),
    (Geometry((Disk(10, 40, 2),)), "outer circle"),
])
def test_validate_against_start_target_and_outer_circle(geometry, match):
    with pytest.raises(ParameterError, match=match):
        photon_nudging_generator(_params(), coords="x,y,phi", resolution=SMALL, geometry=geometry)


def test_shapes_need_cartesian_coordinates():
    with pytest.raises(ParameterError, match="geometry"):
        photon_nudging_generator(_params(), coords="rho,chi", geometry=Geometry((Disk(5, 0, 2),)))


def test_cli_rejects_bad_shape_text_and_other_models(capsys):
    from fpe.app.cli import main

    common = ["mfpt", "--model", "photon-nudging", "--coords", "x,y,phi"]
    assert main([*common, "--obstacle", "5,0"]) == 2
    assert "--obstacle" in capsys.readouterr().err
    assert main(["mfpt", "--model", "optical-trap", "--obstacle", "5,0,2"]) == 2
    assert "photon-nudging" in capsys.readouterr().err
    assert main(["mfpt", "--model", "photon-nudging", "--obstacle", "5,0,2"]) == 2  # (rho, chi) default
    assert "x,y,phi" in capsys.readouterr().err


# --- the FPE ------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("transport", ["faces", "lattice"])
def test_obstacle_generator_is_conservative_m_matrix_with_inactive_disk_and_wall(transport):
    geometry = Geometry((Disk(5, 0, 2), Wall(0, 9, 0, 1)), (Target(5, 6, 1, "target2"),))
    gen = photon_nudging_generator(_params(), coords="x,y,phi", resolution=SMALL, geometry=geometry,
                                   plane_transport=transport)
    assert gen.is_m_matrix
    assert gen.column_sum_residual() < 1e-12
    assert set(gen.sinks) == {"target", "target2", "outer"}
    x, y, _ = (np.broadcast_to(c, gen.grid.shape).ravel()[gen.active] for c in gen.grid.center_coordinates())
    assert not np.any(np.hypot(x - 5, y) < 2.0)  # no active cell centre inside the obstacle
    assert y.max() < 9.0  # nor beyond the wall y = 9


def test_far_obstacle_without_cells_leaves_the_face_generator_unchanged():
    # A disk between cell centres far from the path: no inactive cell, and the faces
    # (staircase) transport has no other use of the shapes, so the solve must not change.
    p = _params(d_trans=0.0)
    gen0 = photon_nudging_generator(p, coords="x,y,phi", resolution=SMALL, plane_transport="faces")
    h = float(gen0.grid.axes[0].widths[0])
    xc, yc = gen0.grid.axes[0].centers, gen0.grid.axes[1].centers
    far = Disk(0.5 * (xc[3] + xc[4]), 0.5 * (yc[20] + yc[21]), 0.2 * h)
    gen1 = photon_nudging_generator(p, coords="x,y,phi", resolution=SMALL, plane_transport="faces",
                                    geometry=Geometry((far,)))
    assert gen1.size == gen0.size
    assert abs(gen1.matrix - gen0.matrix).max() == 0.0


def test_far_obstacle_on_the_lattice_barely_changes_the_mfpt():
    # On the lattice the cells near an obstacle slide; a small disk far off the path towards
    # the target (x = 0, y = -20, reached by few trajectories) may change the MFPT only a little.
    p = _params(d_trans=0.0)
    ref = photon_nudging_mfpt(p, coords="x,y,phi", resolution=SMALL, plane_transport="lattice", moments=1)
    far = photon_nudging_mfpt(p, coords="x,y,phi", resolution=SMALL, plane_transport="lattice", moments=1,
                              geometry=Geometry((Disk(0.0, -20.0, 1.0),)))
    # 1 %: the disk blocks ~0.1 % of the area, in a corner that few paths reach before the outer circle.
    assert abs(far.mfpt / ref.mfpt - 1.0) < 0.01
    assert abs(far.result.splitting["target"] - ref.result.splitting["target"]) < 0.005


def test_splitting_probabilities_sum_to_one_and_respect_mirror_symmetry():
    geometry = Geometry((Disk(5, 0, 2),), (Target(5, 6, 1, "up"), Target(5, -6, 1, "down")))
    r = photon_nudging_mfpt(_params(), coords="x,y,phi", resolution=SMALL, geometry=geometry, moments=1)
    split = r.result.splitting
    assert set(split) == {"target", "up", "down", "outer"}
    assert abs(sum(split.values()) - 1.0) < 1e-8  # the solver's rtol is 1e-10 per sink
    assert all(0.0 < v < 1.0 for v in split.values())
    # The start, the obstacle, the grid and the motility are symmetric under y -> -y.
    assert abs(split["up"] - split["down"]) < 1e-6
    assert r.result.status == 0


# --- the Monte Carlo reflection ------------------------------------------------------------------------------------

def test_reflection_keeps_points_out_and_mirrors_by_the_penetration_depth(rng):
    geometry = Geometry((Disk(0, 0, 1), Wall(0, 2, 0, 1)))
    x, y = rng.uniform(-3, 3, 5000), rng.uniform(-3, 3, 5000)
    depth_disk = 1.0 - np.hypot(x, y)
    xs, ys = x.copy(), y.copy()
    reflect_into_free_space(geometry, xs, ys, noisy=False)
    for shape in geometry.obstacles:
        assert shape.signed_distance(xs, ys).min() >= -1e-12
    xm, ym = x.copy(), y.copy()
    reflect_into_free_space(geometry, xm, ym, noisy=True)
    inside = (depth_disk > 0) & (y < 1.0)  # inside the disk only (mirroring cannot reach the wall)
    assert np.allclose(np.hypot(xm[inside], ym[inside]) - 1.0, depth_disk[inside])
    above = y > 2.0
    assert np.allclose(ym[above], 4.0 - y[above])


def _slide_time(dt):
    """Constant velocity (1, 0) from (-3, 0.2) against the unit disk: time until the particle passes x = 0."""
    geometry = Geometry((Disk(0, 0, 1),))
    x, y = np.array([-3.0]), np.array([0.2])
    t = 0.0
    while x[0] < 0.0:
        x += dt
        reflect_into_free_space(geometry, x, y, noisy=False)
        t += dt
    return t, y[0]


def test_projection_slides_along_the_disk_and_converges():
    # Exact D_T = 0 sliding: the particle meets the circle at angle theta0 (from +x), then
    # d(theta)/dt = -sin(theta) (tangential part of (1, 0) on the unit circle) until theta = pi/2,
    # the top, where it reaches x = 0: t = (x_hit + 3) + ln(tan(theta0/2)).
    theta0 = math.pi - math.asin(0.2)
    exact = (3.0 - math.cos(math.asin(0.2))) + math.log(math.tan(theta0 / 2.0))
    errors = []
    for dt in (0.02, 0.01, 0.005):
        t, y_end = _slide_time(dt)
        errors.append(abs(t - exact))
        assert abs(y_end - 1.0) < 0.05  # it leaves over the top, y -> 1
    # First order in dt (the projected Euler scheme): each halving must at least not grow the error
    # and the finest must be within a few steps of the exact time.
    assert errors[2] <= errors[0] + 1e-12
    assert errors[2] < 3 * 0.005


def test_projection_slides_along_an_oblique_wall_at_the_tangential_velocity():
    # Solid x - y > 0 (a 45 degree wall); velocity (1, 0) pressed into it slides at (1/2, 1/2).
    geometry = Geometry((Wall(0, 0, 1, -1),))
    x, y = np.array([0.0]), np.array([0.0])
    for _ in range(1000):
        x += 0.01
        reflect_into_free_space(geometry, x, y, noisy=False)
    assert np.allclose([x[0], y[0]], [5.0, 5.0], atol=1e-9)


def test_geometry_monte_carlo_is_reproducible_and_splits_to_one():
    params = _params(L=6.0, outer_radius=8.0, v0=1.0)
    geometry = Geometry((Disk(3, 0, 1),), (Target(3, 4, 1, "target2"),))
    a = simulate_geometry(params, geometry, n=200, dt=0.1, seed=3, chunk_size=64, orientation="true")
    b = simulate_geometry(params, geometry, n=200, dt=0.1, seed=3, chunk_size=64, orientation="true")
    assert np.array_equal(a.arrival_times, b.arrival_times) and np.array_equal(a.sinks, b.sinks)
    assert abs(sum(a.splitting.values()) - 1.0) < 1e-12
    assert a.censored == 0 and np.all(a.arrival_times > 0)
    with pytest.raises(ParameterError, match="start"):
        simulate_geometry(params, Geometry((Disk(0, 0, 0.5),)), n=10, dt=0.1, seed=1)


def test_free_abp_in_a_channel_stays_between_the_walls():
    from fpe.models.parameters import FreeABPParameters
    from langevin_check import simulate_free_abp

    params = FreeABPParameters(v0=1.0, tau_r=2.0, d_trans=0.05)
    walls = Geometry(channel(1.0))
    m = simulate_free_abp(params, n=400, dt=0.01, t_max=20.0, seed=2, phi0=None, geometry=walls, stride=100)
    var_y = m.sem_y**2 * m.n  # sample variance of y (the mean is ~0)
    assert np.all(var_y <= 1.0 + 1e-12)  # |y| <= 1 for every particle at every record
    # Along the channel the motion is free: <x^2> keeps growing (active then diffusive).
    assert m.msd[-1] > 10.0
    with pytest.raises(ParameterError, match="start"):
        simulate_free_abp(params, n=10, dt=0.01, t_max=1.0, seed=1, geometry=Geometry((Wall(0, -0.5, 0, 1),)))


@pytest.mark.slow
def test_fpe_matches_monte_carlo_past_an_obstacle():
    # L = 6, R_out = 10 (absorbing), a reflecting disk of radius 1 at (3, 0), D_T = 0.005.
    # Measured: FPE n_xy = 24 / 48 / 96: P(target) 0.1686 / 0.1903 / 0.2012, mean 89.61 / 89.37 / 88.90;
    # MC N = 4000, dt = 0.05, seed 5: 0.2075 +- 0.0064, 88.50 +- 1.04.
    params = _params(L=6.0, outer_radius=10.0)
    geometry = Geometry((Disk(3.0, 0.0, 1.0),))
    fpe_result = photon_nudging_mfpt(params, coords="x,y,phi", resolution=NudgingResolution(8, 24, 96),
                                     geometry=geometry, moments=1, method="amg")
    mc = simulate_geometry(params, geometry, n=4000, dt=0.05, seed=5, orientation="true")
    # 3 SE: the FPE's first-order grid error at n_xy = 96 (~0.011 in P from the n = 48 -> 96 step)
    # is below the MC's 3 SE of 0.019.
    assert abs(fpe_result.result.splitting["target"] - mc.splitting["target"]) < 3 * mc.splitting_se["target"]
    assert abs(fpe_result.mfpt - mc.mfpt) < 3 * mc.sem


def test_forward_arrival_among_shapes_matches_the_adjoint_solve():
    # Duality: integral of S dt = adjoint MFPT, and the sink fluxes' totals = splitting probabilities.
    params = _params(L=6.0, outer_radius=10.0, v0=1.0)
    geometry = Geometry((Disk(3, 0, 1),), (Target(3, 4, 1, "target2"),))
    res = NudgingResolution(8, 8, 16)
    dist = photon_nudging_arrival(params, coords="x,y,phi", resolution=res, geometry=geometry)
    adjoint = photon_nudging_mfpt(params, coords="x,y,phi", resolution=res, geometry=geometry, moments=1)
    assert abs(dist.mean / adjoint.mfpt - 1.0) < 1e-3  # the forward run stops at S < 1e-6 (tail truncation)
    for label, p in adjoint.result.splitting.items():
        assert abs(dist.splitting[label] - p) < 1e-5
    assert dist.mass_balance < 1e-10


def test_cli_mc_with_shapes_reports_every_sink(capsys):
    import json

    from fpe.app.cli import main

    code = main(["mc", "--model", "photon-nudging", "--orientation", "true", "--L", "6", "--outer-radius", "8",
                 "--outer-boundary", "absorbing", "--v0", "1", "--obstacle", "3,0,1", "--target", "3,4,1",
                 "--n", "50", "--dt", "0.1", "--seed", "2", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["splitting"]) == {"target", "target2", "outer"}
    assert abs(sum(summary["splitting"].values()) - 1.0) < 1e-12
    assert summary["geometry"]["obstacles"][0] == {"type": "Disk", "x": 3.0, "y": 0.0, "radius": 1.0}


def test_censored_geometry_mc_is_not_the_mean_of_the_absorbed():
    params = PhotonNudgingParameters(L=5.0, outer_radius=12.0, outer_boundary="absorbing", d_trans=0.005)
    geometry = Geometry(obstacles=(Disk(2.0, 1.5, 0.5),))
    full = simulate_geometry(params, geometry, n=300, dt=0.05, seed=1)
    cut = simulate_geometry(params, geometry, n=300, dt=0.05, seed=1, t_max=0.5 * full.mfpt)
    assert full.censored == 0 and full.mfpt_method == "sample mean"
    assert cut.censored > 0
    absorbed_only = float(np.nanmean(cut.arrival_times))
    # the restricted mean counts the censored at t_max; the absorbed-only mean is biased low
    assert cut.restricted_mean > absorbed_only
    assert cut.mfpt_method != "sample mean"
    assert not (cut.mfpt == pytest.approx(absorbed_only))


def test_cli_shapes_keep_the_solver_options(monkeypatch, capsys):
    """``fpe mfpt`` with shapes passes --no-extrapolate (and the rest) like the solve without shapes."""
    import fpe.app.commands as commands
    from fpe.app.cli import main

    seen = {}

    def recording(params, **options):
        seen.update(options)
        raise ParameterError("resolution", "stop", "recorded", "test double")

    monkeypatch.setattr(commands, "photon_nudging_mfpt", recording)
    argv = ["mfpt", "--model", "photon-nudging", "--coords", "x,y,phi", "--obstacle", "5,0,2", "--L", "10",
            "--resolution", "coarse", "--no-extrapolate", "--plane-transport", "lattice"]
    assert main(argv) == 2
    capsys.readouterr()
    assert seen["extrapolate"] is False and seen["resolution"] == "coarse" and seen["plane_transport"] == "lattice"
    assert seen["geometry"].obstacles and seen["coords"] == "x,y,phi"
