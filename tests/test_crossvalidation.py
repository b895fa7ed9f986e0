"""Statistical cross-validation of the Markov models: Langevin MC versus FPE / closed forms.

Fast tests (default suite, fixed seeds): one small point per Markov model,
beta = 10, L = 20, N = 1e4 (1.4e4 self-consistent), wall x_min = -20 in both MC and FPE (a short domain keeps
the coarse x-grid fine enough for the arrival front), coarse FPE grids.

Slow tests (``-m slow``): the N = 1e4 comparisons of ``benchmarks/crossvalidation.py``
(same configuration and seeds, imported from the script).  Setting the environment
variable ``CROSSVALIDATION_CHECKPOINTS`` to the study's ``<out>/checkpoints`` directory
makes them reuse the study's Monte Carlo chunks instead of recomputing them.

Tolerances are stated next to every assertion.  Everything is deterministic (fixed
seeds), so a "4 SE" bound is not a flaky test: it fails for a fixed sample whose mean
is more than 4 SE off, which for a correct model has probability 6e-5.
"""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import pytest

from fpe.models.formulas import coarse_grained_mean_arrival_time
from fpe.models.optical_trap import Resolution
from fpe.models.solve import optical_trap_arrival, optical_trap_mfpt
from langevin_check import compare_with_distribution, simulate_first_passage

_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "crossvalidation.py"
_spec = importlib.util.spec_from_file_location("crossvalidation", _SCRIPT)
cv = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cv)

# Particles: the self-consistent arrival time has CV ~ 1.4 (orientation turning), so it
# needs more particles for a 5 % error to exceed 3.5 SE.
FAST_N = {"linear": 10_000, "self-consistent": 14_000, "coarse-grained": 10_000}
# Time steps.  With D_T = 0 the closures' x-increment is g(e_x) dt with e_x driven by an
# exactly integrated angle: the only errors are the left Riemann sum of g(e_x(t)) (relative
# O(D_R dt) ~ 1.5e-3 at dt = 0.1) and the O(dt^2) linear crossing interpolation, far below
# the ~1.4 % SE.  The coarse-grained model has noise in x; its Brownian-bridge midpoint
# rule is O(dt), so it gets a smaller step (bias ~ 0.01 SE at dt = 0.01).
FAST_DT = {"linear": 0.05, "self-consistent": 0.1, "coarse-grained": 0.01}
FAST_X_MIN = -20.0
FAST_SEED = 424242
FAST_GRIDS = (Resolution(n_x=128, n_angle=32, n_y=8), Resolution(n_x=256, n_angle=32, n_y=8))


@pytest.fixture(scope="module", params=list(cv.MODELS))
def fast_case(request):
    model = request.param
    params = cv.point_params(10.0, 20.0, "2d", x_min=FAST_X_MIN)
    closure = cv.MODELS[model]
    mfpt = optical_trap_mfpt(params, closure=closure, resolution=FAST_GRIDS[1])
    if model == "coarse-grained":
        reference, grid_err = coarse_grained_mean_arrival_time(params, wall=True), 0.0
    else:
        reference, grid_err = mfpt.mfpt, mfpt.grid_error_estimate
    if model == "coarse-grained":  # D > 0 in x: the generator, Richardson-combined CDF
        coarse, fine = (optical_trap_arrival(params, closure=closure, resolution=r) for r in FAST_GRIDS)
        dist = cv.extrapolated_cdf(coarse, fine, fine.mean)
    else:  # D_T = 0: the split solver keeps the ballistic front sharp (docs/numerics.md)
        dist = optical_trap_arrival(params, closure=closure, resolution=FAST_GRIDS[1], forward="split",
                                    courant=8.0, survival_tol=1e-4)
    mc = simulate_first_passage(params, dynamics=model, n=FAST_N[model], dt=FAST_DT[model], seed=FAST_SEED,
                                x_min=FAST_X_MIN, chunk_size=FAST_N[model])
    return {"model": model, "params": params, "reference": reference, "grid_err": grid_err,
            "fpe_mfpt": mfpt.mfpt, "dist": dist, "mc": mc}


def test_fast_mean_matches_reference(fast_case):
    mc, ref = fast_case["mc"], fast_case["reference"]
    # Every particle arrived: the mean is a plain sample mean, not a censored extrapolation.
    assert mc.arrived == mc.n == FAST_N[fast_case["model"]]
    # Non-vacuity: a 5 % error of the reference would be a > 3.5 SE deviation, i.e. detected.
    assert 0.05 * ref > 3.5 * mc.sem, (mc.sem, ref)
    # The FPE grid error (Richardson estimate) is far below the statistical error.
    assert fast_case["grid_err"] < 0.25 * mc.sem
    # 3.5 SE: two-sided false-alarm probability 5e-4 for a correct model (fixed seed).
    z = (mc.mfpt - ref) / math.hypot(mc.sem, fast_case["grid_err"])
    assert abs(z) < 3.5, (fast_case["model"], mc.mfpt, mc.sem, ref)


def test_fast_distribution_matches_fpe(fast_case):
    # Criterion: KS p > 0.01 on the whole distribution (a correct model fails it
    # with probability 0.01 for a fixed seed).  With D_T = 0 the generator's upwinded x-transport
    # smears the ballistic arrival front (FPE CDF there 0.058 / 0.048 / 0.040 at n_x = 128 / 256 /
    # 512 against the MC's 0.0002), so the 2d closures are compared with the split solver's
    # distribution.  In addition: KS beyond t_c = 2 L / max g on the conditioned CDF and the mass
    # arrived by t_c within 4 binomial SE (probability 6e-5 for a correct model).
    # At this short L = 20 the self-consistent front (t_f = 2.2) is resolved by the split solver
    # only from n_x = 512 on (measured KS p = 0.001-0.007 at 256 x 48-64 cells, 0.024 at 512 x 48,
    # Courant 2, at every MC dt of 0.1 / 0.05 / 0.02), too slow for this suite: that case is
    # test_slow_short_self_consistent_front; the study's points (L >= 50) pass at 1024 x 48.
    model, mc, dist = fast_case["model"], fast_case["mc"], fast_case["dist"]
    if model != "self-consistent":
        assert compare_with_distribution(mc, dist).ks_pvalue > 0.01
    t_c = 2.0 * cv.front_time(fast_case["params"], model)
    if t_c == 0.0:   # coarse-grained: no front
        return
    check = cv.truncated_ks(mc.times, dist, t_c)
    assert check["ks_p_late"] > 0.01, (model, check)
    assert abs(check["mass_z"]) < 4.0, (model, check)
    # Non-vacuity: the conditional test sees most of the sample.
    assert 0.3 < 1.0 - check["mc_frac_before_t_c"]


def test_fast_ks_has_power():
    # Non-vacuity of the KS test at this N: the linear-closure sample must be rejected
    # against the self-consistent FPE distribution (a different model, 4x slower).
    params = cv.point_params(10.0, 20.0, "2d", x_min=FAST_X_MIN)
    wrong = optical_trap_arrival(params, closure="self-consistent", resolution=FAST_GRIDS[0])
    mc = simulate_first_passage(params, dynamics="linear", n=2000, dt=FAST_DT["linear"],
                                seed=FAST_SEED + 1, x_min=FAST_X_MIN, chunk_size=2000)
    assert compare_with_distribution(mc, wrong).ks_pvalue < 1e-6


def test_fast_wall_enters_the_coarse_grained_reference(fast_case):
    # With x_min = -20 the wall shortens the coarse-grained MFPT by 1.4 % (> 1.5 SE) compared
    # with L/v; the MC must see the wall (it is closer to the walled value).
    if fast_case["model"] != "coarse-grained":
        pytest.skip("coarse-grained only")
    params, mc = fast_case["params"], fast_case["mc"]
    open_line = coarse_grained_mean_arrival_time(params, wall=False)
    walled = fast_case["reference"]
    assert open_line - walled > 1.5 * mc.sem   # the wall effect is resolvable at this N
    assert abs(mc.mfpt - walled) < abs(mc.mfpt - open_line)


# ----------------------------------------------------------------------------------------
# slow: the N = 1e4 comparisons of the study
# ----------------------------------------------------------------------------------------
SLOW_CASES = [(i, pt, model) for i, pt in enumerate(cv.MARKOV_POINTS) for model in cv.MODELS]


@pytest.mark.slow
@pytest.mark.parametrize("index,point,model", SLOW_CASES,
                         ids=[f"{m}-b{p[0]:g}-L{p[1]:g}-{p[2]}" for _, p, m in SLOW_CASES])
def test_slow_markov_crossvalidation(index, point, model):
    beta, L, rotation = point
    params = cv.point_params(beta, L, rotation)
    root = os.environ.get("CROSSVALIDATION_CHECKPOINTS")
    ckpt = None if root is None else Path(root) / cv._key("markov", model, beta, L, rotation,
                                                          cv.MARKOV_DT, cv.MARKOV_N)
    ref, dists = cv.markov_reference(params, model)
    mc = cv.markov_run(params, model, n=cv.MARKOV_N, dt=cv.MARKOV_DT,
                       seed=cv.markov_seed(index, model, cv.MARKOV_DT), checkpoint_dir=ckpt)
    row = cv.compare(mc, ref, dists, cv.front_time(params, model))
    assert mc.arrived == mc.n
    # Non-vacuity: at N = 1e4 (SE 0.25-1.4 %) a 5 % error is a > 3 SE deviation.
    assert 0.05 * ref["mfpt"] > 3.0 * mc.sem
    # Criterion: means within 3 SE (SE and FPE grid error combined).
    assert abs(row["z"]) < 3.0, row
    # KS at the 1 % level on the whole distribution (the split solver's CDF for the 2d/3d
    # closures, see test_fast_distribution_matches_fpe), beyond the ballistic front, and the
    # mass before the front within 4 binomial SE.
    assert row["ks_p"] > 0.01, row
    assert row["ks_p_late"] > 0.01, row
    assert abs(row["mass_z"]) < 4.0, row


@pytest.mark.slow
def test_slow_short_self_consistent_front():
    """The fast self-consistent point with the split solver at 512 x 48, Courant 2: whole-distribution KS.

    Measured p = 0.024 (D = 0.0126, at the front t = 2.22).
    """
    params = cv.point_params(10.0, 20.0, "2d", x_min=FAST_X_MIN)
    mc = simulate_first_passage(params, dynamics="self-consistent", n=FAST_N["self-consistent"],
                                dt=FAST_DT["self-consistent"], seed=FAST_SEED, x_min=FAST_X_MIN,
                                chunk_size=FAST_N["self-consistent"])
    dist = optical_trap_arrival(params, closure="self-consistent", resolution=Resolution(n_x=512, n_angle=48, n_y=8),
                                forward="split", courant=2.0, survival_tol=1e-4)
    assert compare_with_distribution(mc, dist).ks_pvalue > 0.01  # KS at the 1 % level
