"""The paper's closed forms (fpe.models.formulas): values, corrections, exact beta = 0 channel width."""

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from fpe.engine.errors import ParameterError
from fpe.models import formulas as F
from fpe.models.closures import coarse_grained_diffusion, coarse_grained_drift
from fpe.models.parameters import OpticalTrapParameters

PAPER = OpticalTrapParameters()  # beta 10, v0 1, eta0 0.1, tau_r 65, delta 1, D_T 0, L 1000
PAPER_3D = PAPER.replace(rotation="3d")
DOC = Path(__file__).resolve().parents[1] / "docs" / "formulas.md"


# ----------------------------------------------------------------------------- arrival
def test_paper_arrival_times():
    # exact arithmetic in binary floating point: 2000/10, 3000/10
    assert F.paper_mean_arrival_time(PAPER) == 200.0
    assert F.paper_mean_arrival_time_3d(PAPER_3D) == 300.0
    assert F.paper_mean_arrival_time(PAPER.replace(beta=0.0)) == math.inf
    assert F.paper_mean_arrival_time_3d(PAPER_3D.replace(beta=0.0)) == math.inf


@pytest.mark.parametrize("params", [PAPER, PAPER_3D, PAPER.replace(d_trans=3.0, L=50.0)])
def test_coarse_grained_without_wall_is_the_paper_formula(params):
    paper = (F.paper_mean_arrival_time if params.rotation == "2d"
             else F.paper_mean_arrival_time_3d)(params)
    # L / v with v = beta delta v0^2 <e_x^2>: equal up to one rounding
    assert F.coarse_grained_mean_arrival_time(params, wall=False) == pytest.approx(paper, rel=1e-15)


def test_wall_effect_at_paper_parameters():
    v, D = coarse_grained_drift(PAPER), coarse_grained_diffusion(PAPER)
    assert (v, D) == (5.0, 32.5)
    walled = F.coarse_grained_mean_arrival_time(PAPER)
    expected_shift = -(D / v**2) * math.exp(v * PAPER.x_min / D) * (1 - math.exp(-v * PAPER.L / D))
    assert expected_shift == pytest.approx(-2.707e-7, rel=1e-3)  # the number quoted in the docs
    # the shift is ~1e-9 of the value, so compare the difference; 1e-6 relative
    # on the shift is what 200 carries in float64 (eps * 200 / 2.7e-7 ~ 2e-7).
    assert walled - 200.0 == pytest.approx(expected_shift, rel=1e-6)
    # beta = 0: finite only because of the wall, ((L - x_min)^2 - x_min^2) / (2 D)
    assert F.coarse_grained_mean_arrival_time(PAPER.replace(beta=0.0)) == pytest.approx(
        (1100.0**2 - 100.0**2) / 65.0, rel=1e-14)
    assert F.coarse_grained_mean_arrival_time(PAPER.replace(beta=0.0), wall=False) == math.inf


def test_wall_matters_when_close():
    near = PAPER.replace(x_min=-1.0, beta=0.5)  # v = 0.25, D = 32.5: v |x_min| / D << 1
    walled = F.coarse_grained_mean_arrival_time(near)
    open_line = F.coarse_grained_mean_arrival_time(near, wall=False)
    assert walled < open_line
    assert open_line - walled == pytest.approx(32.5 / 0.25**2 * math.exp(-0.25 / 32.5)
                                               * (1 - math.exp(-0.25 * 1000 / 32.5)), rel=1e-10)


# ----------------------------------------------------------------------------- channel width
def test_corrected_y2_is_half_the_paper():
    t = np.array([0.0, 1e-9, 1.0, 10.0, 1e3])
    paper = F.paper_channel_width_y2(PAPER, t)
    corrected = F.coarse_grained_channel_width_y2(PAPER, t)
    # same expression up to the factor 2: one rounding
    np.testing.assert_allclose(corrected, paper / 2, rtol=1e-15)
    assert paper[-1] == pytest.approx(650.0, rel=1e-12)  # D'/eta0, e^{-200} invisible
    assert corrected[-1] == pytest.approx(325.0, rel=1e-12)
    assert corrected[1] == pytest.approx(65.0 * 1e-9, rel=1e-9)  # 2 D_eff t at small t (expm1)
    # eta0 = 0 limit: free diffusion 2 D_eff t
    free = PAPER.replace(eta0=0.0)
    assert F.coarse_grained_channel_width_y2(free, 2.0) == pytest.approx(4 * 32.5, rel=1e-15)


def test_corrected_y2_matches_ou_simulation(rng):
    # Independent check of D'/(2 eta0): exact OU updates of y' = -eta0 y + sqrt(D') xi.
    eta0, d_prime, dt, steps, n = 0.1, 65.0, 1.0, 60, 20000
    y = np.zeros(n)
    a = math.exp(-eta0 * dt)
    sd = math.sqrt(d_prime / (2 * eta0) * (1 - a * a))
    for _ in range(steps):
        y = a * y + sd * rng.standard_normal(n)
    y2 = y**2
    target = float(F.coarse_grained_channel_width_y2(PAPER, steps * dt))
    # 4 SE (fixed seed); the exact-update scheme has no discretisation bias.
    assert abs(y2.mean() - target) < 4 * y2.std(ddof=1) / math.sqrt(n)


def test_exact_beta0_width_values():
    p0 = PAPER.replace(beta=0.0)
    assert F.exact_channel_width_y2_beta0(p0) == pytest.approx(65 / (2 * 0.1 * 7.5), rel=1e-15)
    assert F.exact_channel_width_y2_beta0(p0.replace(rotation="3d")) == pytest.approx(
        65 / (3 * 0.1 * 7.5), rel=1e-15)
    # translational noise adds D_T / eta0
    assert F.exact_channel_width_y2_beta0(p0.replace(d_trans=0.5)) == pytest.approx(
        65 / 1.5 + 5.0, rel=1e-15)
    # ratios quoted in the docs: OU / exact = 1 + eta0 tau_r = 7.5, paper / exact = 15
    exact = F.exact_channel_width_y2_beta0(p0)
    ou = float(F.coarse_grained_channel_width_y2(p0, 1e4))
    paper = float(F.paper_channel_width_y2(p0, 1e4))
    assert ou / exact == pytest.approx(7.5, rel=1e-12)
    assert paper / exact == pytest.approx(15.0, rel=1e-12)


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_exact_width_tends_to_ou_as_eta0_tau_vanishes(rotation):
    base = OpticalTrapParameters(beta=0.0, eta0=0.1, d_trans=0.3, rotation=rotation)
    gaps = []
    for tau in (1.0, 1e-1, 1e-2, 1e-3):
        p = base.replace(tau_r=tau)
        exact = F.exact_channel_width_y2_beta0(p)
        ou = float(F.coarse_grained_channel_width_y2(p, 1e4))  # stationary (e^{-2000})
        gaps.append(abs(ou - exact) / ou)
    # the relative gap is O(eta0 tau_r): it must shrink ~10x per decade and be < 1e-4 at the end
    assert all(b < 0.2 * a for a, b in itertools.pairwise(gaps))
    assert gaps[-1] < 1e-4


@pytest.mark.parametrize("rotation", ["2d", "3d"])
def test_exact_width_is_the_double_integral(rotation):
    # <y^2> = v0^2 <e_y^2> ∫∫ e^{-eta0 (s+s')} e^{-|s-s'|/tau} + D_T/eta0, by quadrature.
    p = OpticalTrapParameters(beta=0.0, eta0=0.3, tau_r=2.0, d_trans=0.2, rotation=rotation)
    ey2 = 0.5 if rotation == "2d" else 1 / 3
    # symmetric in (s1, s2): twice the triangle s1 < s2, where the integrand is smooth
    inner = 2 * integrate.dblquad(
        lambda s1, s2: math.exp(-p.eta0 * (s1 + s2) - (s2 - s1) / p.tau_r),
        0, 200, 0, lambda s2: s2, epsabs=1e-13, epsrel=1e-11)[0]
    # quad to 1e-11 relative on a smooth integrand; the cut at s = 200 leaves e^{-60}
    assert F.exact_channel_width_y2_beta0(p) == pytest.approx(
        ey2 * p.v0**2 * inner + p.d_trans / p.eta0, rel=1e-9)


def test_exact_beta0_width_matches_simulation(rng):
    """Euler-Maruyama of y' = v0 sin phi - eta0 y, phi' = sqrt(2/tau_r) xi, paper's values."""
    p = PAPER.replace(beta=0.0)
    n, dt, t_end = 20000, 0.1, 200.0  # e^{-eta0 t_end} = 2e-9: stationary
    steps = round(t_end / dt)
    phi = rng.uniform(0, 2 * np.pi, n)
    y = np.zeros(n)
    decay = math.exp(-p.eta0 * dt)
    gain = p.v0 * (1 - decay) / p.eta0  # exact integration of y with phi frozen over dt
    kick = math.sqrt(2 * p.d_rot * dt)
    for _ in range(steps):
        # phi at the midpoint of the step: the propulsion error is O(dt^2 / tau_r^2)
        dphi = kick * rng.standard_normal(n)
        y = decay * y + gain * np.sin(phi + 0.5 * dphi)
        phi += dphi
    y2 = y**2
    exact = F.exact_channel_width_y2_beta0(p)
    se = y2.std(ddof=1) / math.sqrt(n)
    # 4 SE with a fixed seed; SE is ~1% of 43.3, the scheme's bias < 1e-4 relative.
    assert abs(y2.mean() - exact) < 4 * se
    # and it is nowhere near the coarse-grained OU value (325) or the paper's (650)
    assert y2.mean() < 0.2 * float(F.coarse_grained_channel_width_y2(p, t_end))


# ----------------------------------------------------------------------------- discrepancies
def test_discrepancy_records():
    assert len(F.PAPER_DISCREPANCIES) >= 8
    labels = [d.label for d in F.PAPER_DISCREPANCIES]
    assert len(set(labels)) == len(labels)
    doc = DOC.read_text(encoding="utf-8")
    for d in F.PAPER_DISCREPANCIES:
        assert dataclasses.is_dataclass(d)
        with pytest.raises(dataclasses.FrozenInstanceError):
            d.label = "x"
        assert d.paper_statement and d.corrected_statement and d.evidence
        assert d.label in doc, f"docs/formulas.md does not mention {d.label!r}"
        # evidence that cites a test must cite one that exists
        for word in d.evidence.replace("(", " ").replace(")", " ").replace("::", " ").split():
            if word.startswith("test_") and not word.endswith(".py"):
                assert f"def {word}(" in _TEST_SOURCES, word


_TEST_SOURCES = "".join(
    (Path(__file__).parent / name).read_text(encoding="utf-8")
    for name in ("test_formulas.py", "test_analytic.py")
)


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: F.paper_mean_arrival_time(object()), "params"),
        (lambda: F.paper_mean_arrival_time(PAPER_3D), "params.rotation"),
        (lambda: F.paper_mean_arrival_time_3d(PAPER), "params.rotation"),
        (lambda: F.coarse_grained_mean_arrival_time({"beta": 1}), "params"),
        (lambda: F.paper_channel_width_y2(PAPER_3D, 1.0), "params.rotation"),
        (lambda: F.paper_channel_width_y2(PAPER, -1.0), "t"),
        (lambda: F.coarse_grained_channel_width_y2(PAPER, [1.0, np.nan]), "t"),
        (lambda: F.coarse_grained_channel_width_y2(None, 1.0), "params"),
        (lambda: F.exact_channel_width_y2_beta0(PAPER), "params.beta"),
        (lambda: F.exact_channel_width_y2_beta0(PAPER.replace(beta=0.0, eta0=0.0)), "params.eta0"),
        (lambda: F.exact_channel_width_y2_beta0("paper"), "params"),
    ],
)
def test_parameter_errors_name_the_parameter(call, name):
    with pytest.raises(ParameterError) as info:
        call()
    assert info.value.name == name
    assert info.value.allowed
    assert name.split(".")[-1] in str(info.value)
