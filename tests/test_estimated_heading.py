"""The lag-averaged closure of photon nudging with the estimated orientation (fpe.models.estimated_heading).

Checks: the closed-form Gaussian average against quadrature, its limits and bounds (hypothesis), the
heading-lag variance 2 D_R delta / 3 against sampled rotational paths, and that the FPE solves the
closure's model (it is slower than the true-orientation model and tends to it as D_R delta -> 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from fpe.engine.errors import ParameterError
from fpe.models.dynamics import photon_nudging_sde
from fpe.models.estimated_heading import heading_lag_variance, lag_averaged_motility
from fpe.models.kinematics import nudging_motility
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import photon_nudging_mfpt, photon_nudging_model


def _quadrature(alpha, v0, f0, alpha0, s):
    """E v(|wrap(alpha + eps)|), eps ~ N(0, s^2), by adaptive quadrature over +-12 s."""
    def integrand(eps):
        a = abs(math.remainder(alpha + eps, 2 * math.pi))
        return nudging_motility(a, v0, f0, alpha0) * math.exp(-0.5 * (eps / s) ** 2) / (s * math.sqrt(2 * math.pi))

    kinks = [k - alpha for k in (-alpha0, 0.0, alpha0, 2 * math.pi - alpha0, -2 * math.pi + alpha0)]
    points = sorted(p for p in kinks if -12 * s < p < 12 * s)
    return quad(integrand, -12 * s, 12 * s, points=points or None, limit=200, epsabs=1e-13, epsrel=1e-12)[0]


@pytest.mark.parametrize("alpha0_deg", [15.0, 30.0, 45.0, 120.0, 180.0])
@pytest.mark.parametrize("s", [0.05, 0.1013, 0.3, 1.0])
def test_closed_form_equals_quadrature(alpha0_deg, s):
    """The ramp formula x Phi(x/s) + s phi(x/s) with periodic images is the exact Gaussian average.

    Tolerance 1e-9 relative: quadrature accuracy (epsrel 1e-12) plus the +-12 s truncation (< 1e-30).
    """
    alpha0 = math.radians(alpha0_deg)
    alphas = np.array([0.0, 0.3 * alpha0, alpha0, 1.7 * alpha0, math.pi])
    alphas = alphas[alphas <= math.pi]
    closed = lag_averaged_motility(alphas, 0.1, 7.0, alpha0, s * s)
    exact = [_quadrature(a, 0.1, 7.0, alpha0, s) for a in alphas]
    np.testing.assert_allclose(closed, exact, rtol=1e-9)


def test_zero_lag_is_the_true_orientation_motility():
    alphas = np.linspace(0.0, math.pi, 37)
    np.testing.assert_array_equal(lag_averaged_motility(alphas, 0.1, 7.0, 0.5, 0.0),
                                  nudging_motility(alphas, 0.1, 7.0, 0.5))
    # A tiny lag differs from it only at the kinks, by O(s) there: 1e-6 rad moves nothing by more than 2e-5 v0 f0.
    np.testing.assert_allclose(lag_averaged_motility(alphas, 0.1, 7.0, 0.5, 1e-12),
                               nudging_motility(alphas, 0.1, 7.0, 0.5), atol=2e-5 * 0.7)


@settings(max_examples=60, deadline=None)
@given(alpha0=st.floats(0.05, math.pi), s=st.floats(1e-3, 1.5), f0=st.floats(0.0, 20.0))
def test_average_lies_within_the_motility_range_and_falls_with_the_angle(alpha0, s, f0):
    """v0 <= E v <= v0 (1 + f0), and E v is non-increasing in |alpha| on [0, pi] (a symmetric unimodal tent
    averaged with a symmetric unimodal kernel on the circle stays symmetric unimodal)."""
    alphas = np.linspace(0.0, math.pi, 64)
    v = lag_averaged_motility(alphas, 1.0, f0, alpha0, s * s)
    assert np.all(v >= 1.0 - 1e-12) and np.all(v <= 1.0 + f0 + 1e-12)
    assert np.all(np.diff(v) <= 1e-12 * (1.0 + f0))


def test_lag_variance_matches_sampled_windows(rng):
    """Angle of p = sum_j e(phi(t - j ds)) ds measured from e(t) against the variance of the window mean.

    50 000 paths of N = 200 left-sum steps at D_R delta = 1/65.  The discrete window's exact variance is
    2 D_R ds (N - 1)(2N - 1) / (6N) (0.75 % below the continuum 2 D_R delta / 3 at N = 200, which it tends
    to); the angle of the summed unit vectors differs from the mean angle by about +0.03 % here.  The
    sample variance's relative SE is sqrt(2 / n) = 0.63 %, so the tolerance is 3 SE = 1.9 %.
    """
    d_rot, delay, steps, n = 1.0 / 65.0, 1.0, 200, 50_000
    ds = delay / steps
    backward = np.cumsum(rng.standard_normal((n, steps)) * math.sqrt(2 * d_rot * ds), axis=1)
    angles = np.concatenate([np.zeros((n, 1)), backward[:, :-1]], axis=1)
    px, py = np.cos(angles).sum(axis=1), np.sin(angles).sum(axis=1)
    measured = np.var(np.arctan2(py, px))
    discrete = 2 * d_rot * ds * (steps - 1) * (2 * steps - 1) / (6 * steps)
    assert measured == pytest.approx(discrete, rel=0.019)
    fine = 10**6
    limit = 2 * d_rot * (delay / fine) * (fine - 1) * (2 * fine - 1) / (6 * fine)
    assert limit == pytest.approx(heading_lag_variance(d_rot, delay), rel=2e-6)


def test_estimated_model_is_slower_and_tends_to_the_true_one():
    """Averaging lowers the boost near alpha = 0 more than it raises it near alpha0: capture takes longer.

    Open plane, default grids, alpha0 = 30 deg, L = 20: measured 2083.2 against 2004.8 (+3.9 %); the band
    1.025-1.055 is that value widened by the two grid error estimates (13 and 16, 0.6 % and 0.8 %).  As
    tau_R grows the lag variance 2 D_R delta / 3 vanishes and so does the difference (absorbing circle at
    R_out = 25, coarse grid, so that slow rotation does not strand particles at a wall): measured
    1.6e-2, 3.8e-4, 4.4e-5 at tau_R = 65, 650, 6500.
    """
    def ratio(params, **kwargs):
        true = photon_nudging_mfpt(params, moments=1, **kwargs).mfpt
        return photon_nudging_mfpt(params, orientation="estimated", closure_error=False, moments=1,
                                   **kwargs).mfpt / true

    assert 1.025 < ratio(PhotonNudgingParameters(alpha0_deg=30.0, L=20.0)) < 1.055
    gaps = [abs(ratio(PhotonNudgingParameters(outer_radius=25.0, outer_boundary="absorbing", tau_r=tau),
                      resolution="coarse", extrapolate=False) - 1.0)
            for tau in (65.0, 650.0, 6500.0)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-3


def test_orientation_reaches_the_open_plane_domain_and_the_arrival_solve():
    """The open-plane search and the forward solve use the closure too (not the true-orientation model)."""
    from fpe.models.photon_nudging import open_plane_domain, photon_nudging_arrival

    p = PhotonNudgingParameters(alpha0_deg=45.0, L=10.0)
    true = open_plane_domain(p, resolution="coarse")
    lagged = open_plane_domain(p, resolution="coarse", orientation="estimated")
    assert lagged.values[0] > true.values[0] * 1.02  # the closure is 4 % slower at this point
    bounded = p.replace(outer_radius=25.0, outer_boundary="absorbing")
    mfpt = photon_nudging_mfpt(bounded, resolution="coarse", orientation="estimated", extrapolate=False,
                               moments=1, closure_error=False)
    dist = photon_nudging_arrival(bounded, resolution="coarse", orientation="estimated", survival_tol=1e-6)
    # The forward mean is the same generator's MFPT up to the time integration (BDF2 steps, tail) error.
    assert dist.mean == pytest.approx(mfpt.mfpt, rel=5e-3)
    assert dist.diagnostics["validity"] == mfpt.validity


def test_closure_refuses_translational_noise():
    """D_T > 0 adds a heading error sqrt(2 D_T delta) / (v delta) that the closure does not model."""
    with pytest.raises(ParameterError, match="d_trans"):
        photon_nudging_mfpt(PhotonNudgingParameters(d_trans=0.005), orientation="estimated")
    with pytest.raises(ParameterError, match="d_trans"):
        photon_nudging_sde(PhotonNudgingParameters(d_trans=0.005), "estimated")


def test_model_records_the_orientation_and_the_lag():
    p = PhotonNudgingParameters()
    model = photon_nudging_model(p, orientation="estimated")
    assert model.name == "photon-nudging/estimated"
    assert model.parameters["orientation"] == "estimated"
    assert model.parameters["heading_lag_variance"] == pytest.approx(2.0 / (3.0 * 65.0), rel=1e-15)
    assert "heading_lag_variance" not in photon_nudging_model(p).parameters


def test_unknown_orientation_is_refused():
    with pytest.raises(ParameterError, match="orientation"):
        photon_nudging_sde(PhotonNudgingParameters(), "sideways")


def test_estimated_orientation_is_refused_next_to_reflecting_obstacles():
    from fpe.engine.geometry import Disk, Geometry
    from fpe.models.photon_nudging import photon_nudging_generator

    shapes = Geometry(obstacles=(Disk(5.0, 0.0, 2.0),))
    with pytest.raises(ParameterError, match="orientation"):
        photon_nudging_generator(PhotonNudgingParameters(L=10.0, outer_radius=25.0), coords="x,y,phi",
                                 resolution="coarse", geometry=shapes, orientation="estimated")


def test_validity_notes_state_the_measured_errors_of_both_models():
    """The notes quote NUDGING_CLOSURE_MC: closure and true model against the delayed MC at the nearest point."""
    from fpe.models.validity import NUDGING_CLOSURE_MC, nudging_validity_note

    mc, _, lagged, true = NUDGING_CLOSURE_MC[(30.0, 20.0)]
    p = PhotonNudgingParameters(alpha0_deg=30.0, L=20.0)
    assert f"{100 * (lagged / mc - 1):+.1f} %" in nudging_validity_note(p, "estimated")
    assert f"{100 * (true / mc - 1):+.1f} %" in nudging_validity_note(p, "true")
    assert "--orientation estimated" in nudging_validity_note(p, "true")
    assert "outside the mapped range" in nudging_validity_note(p.replace(alpha0_deg=120.0), "estimated")
    assert "this run has outer_radius = 25" in nudging_validity_note(p.replace(outer_radius=25.0), "estimated")
    # An absorbing default circle is not the open plane of the measurements.
    assert "this run has outer_boundary = absorbing" in nudging_validity_note(
        p.replace(outer_boundary="absorbing"), "estimated")
    # L = 30 is a Fig. 6et point, not the closure table's L = 20.
    assert "L = 30" in nudging_validity_note(p.replace(L=30.0), "true")
    assert "outside the mapped range" in nudging_validity_note(p.replace(L=30.0), "estimated")


def test_estimated_result_carries_its_closure_error_and_note():
    """closure_error_estimate = |T_estimated - T_true| on the same grids; the CLI prints it."""
    p = PhotonNudgingParameters(alpha0_deg=45.0, L=10.0, outer_radius=25.0)
    kwargs = {"resolution": "coarse", "moments": 1, "extrapolate": False}
    est = photon_nudging_mfpt(p, orientation="estimated", **kwargs)
    true = photon_nudging_mfpt(p, **kwargs)
    assert est.closure == "estimated-orientation" and est.status == 0
    assert est.closure_error_estimate == pytest.approx(abs(est.mfpt - true.mfpt), rel=1e-12)
    assert np.isnan(true.closure_error_estimate)


def test_cli_solves_the_closure(capsys):
    import json

    from fpe.app.cli import main

    code = main(["mfpt", "--model", "photon-nudging", "--alpha0", "45", "--L", "10", "--outer-radius", "25",
                 "--resolution", "coarse", "--orientation", "estimated", "--no-extrapolate", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["closure"] == "estimated-orientation"
    assert out["params"]["orientation"] == "estimated" and out["closure_error_estimate"] > 0


def _closure_monte_carlo(params, *, n, dt, seed):
    """Euler--Maruyama of the closure's own SDE (photon_nudging_sde(params, "estimated"), D_T = 0).

    The drift is the SDE object's (the FPE's model comes from the same object), so this checks the
    generator's discretisation, not the closure.  Capture: the step segment enters the target disk
    (exact for a straight step); exit: the step ends beyond the absorbing outer circle.  Returns the
    exit times and whether each particle was captured.
    """
    sde = photon_nudging_sde(params, "estimated")
    rng = np.random.default_rng(seed)
    x, y = np.zeros(n), np.zeros(n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    alive = np.arange(n)
    times, captured = np.full(n, np.nan), np.zeros(n, dtype=bool)
    kick = math.sqrt(2.0 * params.d_rot * dt)
    L, rc, r_out = params.L, params.capture_radius, params.outer_radius
    step = 0
    while alive.size:
        step += 1
        ax, ay, _ = sde.full_drift(x[alive], y[alive], phi[alive])
        x0, y0 = x[alive], y[alive]
        x1, y1 = x0 + ax * dt, y0 + ay * dt
        # Nearest point of the segment to the target centre.
        dx, dy = x1 - x0, y1 - y0
        s = np.clip(((L - x0) * dx - y0 * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
        hit = (x0 + s * dx - L) ** 2 + (y0 + s * dy) ** 2 <= rc * rc
        out = (x1 - L) ** 2 + y1 ** 2 >= r_out * r_out
        done = hit | out
        times[alive[done]] = step * dt
        captured[alive[hit]] = True
        x[alive], y[alive] = x1, y1
        phi[alive] = phi[alive] + kick * rng.standard_normal(alive.size)
        alive = alive[~done]
    return times, captured


@pytest.mark.parametrize("n, dt, seed", [pytest.param(1500, 0.05, 3, id="fast"),
                                          pytest.param(6000, 0.02, 11, id="full", marks=pytest.mark.slow)])
def test_fpe_of_the_closure_matches_monte_carlo_of_the_same_model(n, dt, seed):
    """FPE (rho, chi) of the closure vs Euler--Maruyama of its SDE, absorbing circle at R_out = 10.

    alpha0 = 45 deg, L = 5.  The tolerance is 3 SE of the mean exit time (and of the capture fraction)
    plus the FPE's own grid error estimate; the capture fraction has no Richardson estimate, and the
    0.005 beside its 3 SE is a generous allowance for its grid error (0.21726 / 0.21686 / 0.21677 on
    the coarse / default / fine grids).  The Euler steps' bias
    with exact segment capture is below the SE: at dt = 0.05 two 6000-particle ensembles gave 96.3 +- 0.9
    and 100.2 +- 0.9, at dt = 0.02 97.5 and 99.7 (+- 0.9), at dt = 0.01 98.8 +- 0.9, against the FPE's
    99.12.  The fast case (1500 particles, dt = 0.05, SE 1.8) sits at z = -2.0, the slow one at -1.8.
    """
    p = PhotonNudgingParameters(alpha0_deg=45.0, L=5.0, outer_radius=10.0, outer_boundary="absorbing")
    fpe = photon_nudging_mfpt(p, orientation="estimated", moments=1, closure_error=False)
    times, captured = _closure_monte_carlo(p, n=n, dt=dt, seed=seed)
    mean, sem = times.mean(), times.std(ddof=1) / math.sqrt(times.size)
    assert abs(fpe.mfpt - mean) <= 3.0 * sem + fpe.grid_error_estimate
    share = captured.mean()
    share_se = math.sqrt(share * (1.0 - share) / captured.size)
    assert abs(fpe.result.splitting["target"] - share) <= 3.0 * share_se + 0.005


def test_validity_note_follows_the_rotation_time_scan():
    """Away from tau_R = 65 the note quotes the tau_R scan at alpha0 = 30 deg, L = 20 (docs/validation.md)."""
    from fpe.models.validity import NUDGING_CLOSURE_TAU_SCAN, nudging_validity_note

    mc, _, lagged, _ = NUDGING_CLOSURE_TAU_SCAN[13.0]
    note = nudging_validity_note(PhotonNudgingParameters(tau_r=13.0, alpha0_deg=45.0), "estimated")
    assert "tau_R = 13" in note and f"{100 * (lagged / mc - 1):+.1f} %" in note
    assert "this run has alpha0_deg = 45" in note
    assert "outside the mapped range" in nudging_validity_note(PhotonNudgingParameters(tau_r=1000.0), "estimated")
