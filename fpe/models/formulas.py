r"""The paper's closed forms, re-derived, with corrections where the paper is wrong.

Each function states in its name whether it is the paper's expression
(``paper_*``), the exact result of the coarse-grained model ``flf``
(``coarse_grained_*``) or an exact result of the microscopic model
(``exact_*``).  Every docstring re-derives its formula.  The discrepancies
found while doing so are listed in :data:`PAPER_DISCREPANCIES` (and in
``docs/formulas.md``).

Numbers quoted below are at the paper's parameters (the defaults of
:class:`~fpe.models.parameters.OpticalTrapParameters`): beta = 10, v0 = 1,
eta0 = 0.1, tau_r = 65, delta = 1, D_T = 0, L = 1000, x_min = -100, 2d rotation.
Units: sigma and delta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from numpy.typing import ArrayLike, NDArray

from fpe.engine.errors import ParameterError
from fpe.models.analytic import _times, drift_diffusion_mfpt, ou_variance
from fpe.models.closures import (
    coarse_grained_diffusion,
    coarse_grained_drift,
    orientation_second_moment,
)
from fpe.models.parameters import OpticalTrapParameters

__all__ = [
    "PAPER_DISCREPANCIES",
    "PaperDiscrepancy",
    "coarse_grained_channel_width_y2",
    "coarse_grained_mean_arrival_time",
    "exact_channel_width_y2_beta0",
    "paper_channel_width_y2",
    "paper_mean_arrival_time",
    "paper_mean_arrival_time_3d",
]


def _check_params(params: Any) -> OpticalTrapParameters:
    if not isinstance(params, OpticalTrapParameters):
        raise ParameterError("params", params, "an OpticalTrapParameters instance",
                             "build one with fpe.models.parameters.OpticalTrapParameters(...)")
    return params


def _require_rotation(params: OpticalTrapParameters, rotation: str, alternative: str) -> None:
    if params.rotation != rotation:
        raise ParameterError("params.rotation", params.rotation, repr(rotation),
                             f"the paper's formula is for {rotation} rotation; use {alternative}")


# ----------------------------------------------------------------------------
# mean arrival time
# ----------------------------------------------------------------------------
def paper_mean_arrival_time(params: OpticalTrapParameters) -> float:
    r"""Paper eq. ``arrive``: tau_arr = 2 L / (v0^2 beta delta), disk-like rotation.

    Derivation.  The coarse-grained model ``flf`` is, in x, the drift--diffusion
    dX = v dt + sqrt(2 D_eff) dW with v = beta delta v0^2 <cos^2 phi> =
    beta delta v0^2 / 2 (:func:`~fpe.models.closures.coarse_grained_drift`).
    On the open half-line x < L the MFPT of drift--diffusion is exactly L/v
    for v > 0, independent of D_eff (Wald's identity E[X_T] = v E[T] with
    X_T = L, or the backward equation D T'' + v T' = -1 with bounded
    solution T = (L - x)/v).  Hence tau_arr = 2 L/(v0^2 beta delta).  The
    paper reaches the same number from <x(t)> = v t, which is only a
    heuristic (it fails e.g. with a wall, see
    :func:`coarse_grained_mean_arrival_time`), but the result is exact for
    ``flf`` without a wall.

    At the paper's parameters: 2 * 1000 / (1 * 10 * 1) = 200 delta.

    Parameters
    ----------
    params : OpticalTrapParameters
        Needs ``rotation="2d"``.  beta = 0 gives ``inf``.

    Returns
    -------
    float
        Mean arrival time (delta).
    """
    p = _check_params(params)
    _require_rotation(p, "2d", "paper_mean_arrival_time_3d")
    rate = p.v0**2 * p.beta * p.delay
    return math.inf if rate == 0.0 else 2.0 * p.L / rate


def paper_mean_arrival_time_3d(params: OpticalTrapParameters) -> float:
    r"""Paper eq. ``arrive_3d``: tau_arr^{3d} = 3 L / (v0^2 beta delta), spherical rotation.

    Derivation.  With planar propulsion v0 (e_x, e_y) and e uniform on the
    sphere at long times, the coarse-grained drift is beta delta v0^2 <e_x^2>
    with <e_x^2> = 1/3 (isotropy: <e_x^2> = <e_y^2> = <e_z^2>, sum 1); the
    no-wall MFPT L/v then gives 3 L/(v0^2 beta delta).

    The paper instead replaces v0^2 by <(v0 sin theta)^2> = (2/3) v0^2 in the
    2d formula 2L/(v0^2 beta delta).  That is legitimate for the *drift*
    because the 2d formula already contains <cos^2 phi> = 1/2 and, under the
    uniform measure on the sphere, theta and phi are independent, so
    <sin^2 theta cos^2 phi> = <sin^2 theta><cos^2 phi> = (2/3)(1/2) = 1/3.
    The claim that eqs. ``bio1`` "become identical" to the 2d ones with a
    modified motility v0 sin theta is not: v0 sin theta fluctuates and the
    azimuth on the sphere does not diffuse like a planar angle.  So: right
    result, reasoning valid only for the one-time average entering the drift.

    At the paper's parameters: 3 * 1000 / 10 = 300 delta (exactly 3/2 of the
    2d value; the paper reports "almost fifty percent" larger simulated times).

    Parameters
    ----------
    params : OpticalTrapParameters
        Needs ``rotation="3d"``.  beta = 0 gives ``inf``.
    """
    p = _check_params(params)
    _require_rotation(p, "3d", "paper_mean_arrival_time")
    rate = p.v0**2 * p.beta * p.delay
    return math.inf if rate == 0.0 else 3.0 * p.L / rate


def coarse_grained_mean_arrival_time(params: OpticalTrapParameters, *, wall: bool = True) -> float:
    r"""Exact MFPT from x = 0 to x = L of the coarse-grained model ``flf`` (2d or 3d).

    The x-part of ``flf`` is dX = v dt + sqrt(2 D) dW with
    v = beta delta v0^2 <e_x^2> and D = D_T + v0^2 tau_r <e_x^2>
    (:func:`~fpe.models.closures.coarse_grained_drift`,
    :func:`~fpe.models.closures.coarse_grained_diffusion`; <e_x^2> = 1/2 in
    2d, 1/3 in 3d).  With the reflecting wall at ``params.x_min`` that closes
    the domain of the Fokker--Planck solves, the MFPT solves
    D T'' + v T' = -1, T(L) = 0, T'(x_min) = 0
    (:func:`fpe.models.analytic.drift_diffusion_mfpt`):

    .. math::  T(0) = \frac{L}{v} + \frac{D}{v^2}\left[e^{-v(L - x_{min})/D}
               - e^{v x_{min}/D}\right].

    This is what the coarse-grained FPE solve must reproduce.  Effect of the
    wall: it can only shorten the passage (it removes backward excursions);
    the correction is -(D/v^2) e^{-v|x_min|/D} up to e^{-vL/D}.  At the
    paper's parameters (v = 5, D = 32.5, |x_min| = 100, v|x_min|/D = 15.4)
    it is -2.7e-7 delta on 200 delta, i.e. invisible.  It matters when
    v |x_min| / D is O(1), and for beta = 0 the wall is what makes the MFPT
    finite: ((L - x_min)^2 - x_min^2)/(2 D) = 18461.5 delta at the paper's
    parameters.

    Parameters
    ----------
    params : OpticalTrapParameters
    wall : bool
        True: reflecting wall at ``params.x_min``.  False: open half-line,
        L / v (``inf`` for beta = 0), equal to eq. ``arrive`` / ``arrive_3d``.

    Returns
    -------
    float
        Mean arrival time (delta).
    """
    p = _check_params(params)
    v = coarse_grained_drift(p)
    D = coarse_grained_diffusion(p)
    x_min = p.x_min if wall else None
    return float(drift_diffusion_mfpt(L=p.L, v=v, D=D, x0=0.0, x_min=x_min))


# ----------------------------------------------------------------------------
# channel width <y^2>
# ----------------------------------------------------------------------------
def paper_channel_width_y2(params: OpticalTrapParameters, t: ArrayLike) -> NDArray:
    r"""Paper eq. ``y2`` as printed: <y^2(t)> = (D'/eta0)(1 - e^{-2 eta0 t}).

    D' = 2 D_T + tau_r v0^2.

    **This is twice the correct value of the model it is derived from**; see
    :func:`coarse_grained_channel_width_y2`.  D' is the squared noise
    amplitude of the y-equation of ``flf``, y' = -eta0 y + sqrt(D') xi
    (D' = 2 D_eff, D_eff = D_T + tau_r v0^2/2 from eq. ``backf``).  The
    symbol tau in the paper's D' is read as tau_R.  Paper's long-time limit
    D'/eta0 = 650 sigma^2 at its parameters.

    Parameters
    ----------
    params : OpticalTrapParameters
        Needs ``rotation="2d"`` (the paper gives ``y2`` for disk rotation only).
        eta0 = 0 gives the limit 2 D' t.
    t : array_like
        Times >= 0 (delta), any shape.

    Returns
    -------
    ndarray
        Shape of ``t`` (sigma^2).
    """
    p = _check_params(params)
    _require_rotation(p, "2d", "coarse_grained_channel_width_y2")
    t = _times("t", t)
    d_prime = 2.0 * coarse_grained_diffusion(p)  # = 2 D_T + tau_r v0^2 in 2d
    # (D'/eta0)(1 - e^{-2 eta0 t}) is ou_variance with "D" = D'
    return ou_variance(t, k=p.eta0, D=d_prime)


def coarse_grained_channel_width_y2(params: OpticalTrapParameters, t: ArrayLike) -> NDArray:
    r"""Corrected ``y2``: <y^2(t)> of the OU part of ``flf``, from y(0) = 0 (2d or 3d).

    y' = -eta0 y + sqrt(2 D_eff) xi with D_eff = D_T + v0^2 tau_r <e_y^2>
    (:func:`~fpe.models.closures.coarse_grained_diffusion`).  The variance
    obeys dVar/dt = -2 eta0 Var + 2 D_eff, Var(0) = 0, so

    .. math::  \langle y^2(t)\rangle = \frac{D_{eff}}{\eta_0}\left(1 - e^{-2\eta_0 t}\right)
               = \frac{D'}{2\eta_0}\left(1 - e^{-2\eta_0 t}\right),

    half of the paper's eq. ``y2``.  Stationary value D_eff/eta0 = 325
    sigma^2 at the paper's parameters (216.7 for 3d rotation).  This assumes
    the coarse-graining condition eta0 tau_r << 1; at the paper's
    eta0 tau_r = 6.5 it overestimates the exact beta = 0 value 43.3 sigma^2
    by the factor 1 + eta0 tau_r = 7.5 (:func:`exact_channel_width_y2_beta0`).

    Parameters
    ----------
    params : OpticalTrapParameters
        eta0 = 0 gives free diffusion 2 D_eff t.
    t : array_like
        Times >= 0 (delta), any shape.
    """
    p = _check_params(params)
    t = _times("t", t)
    return ou_variance(t, k=p.eta0, D=coarse_grained_diffusion(p))


def exact_channel_width_y2_beta0(params: OpticalTrapParameters) -> float:
    r"""Exact stationary <y^2> of the trapped ABP without feedback (beta = 0).

    Model (eq. ``bl`` at beta = 0): y' = v0 e_y - eta0 y + sqrt(2 D_T) xi_y,
    e rotating freely.  In the stationary state

    .. math::  y(t) = v_0\int_0^\infty e^{-\eta_0 s} e_y(t - s)\,ds
               + \sqrt{2D_T}\int_0^\infty e^{-\eta_0 s}\xi_y(t - s)\,ds,

    the two parts are independent, and <e_y(s) e_y(s')> = <e_y^2> e^{-|s-s'|/tau_r}
    with <e_y^2> = 1/2 (disk, tau_r = 1/D_R) or 1/3 (sphere, tau_r = 1/(2 D_R)).
    With ∫∫_0^∞ e^{-eta0 (s+s')} e^{-|s - s'|/tau} ds ds' = 1/(eta0 (eta0 + 1/tau))
    (split at s = s', integrate the inner exponential),

    .. math::  \langle y^2\rangle = \frac{D_T}{\eta_0}
               + \frac{\langle e_y^2\rangle v_0^2 \tau_r}{\eta_0 (1 + \eta_0 \tau_r)},

    i.e. v0^2 tau_r / (2 eta0 (1 + eta0 tau_r)) + D_T/eta0 for disk rotation.
    For eta0 tau_r -> 0 this tends to the coarse-grained OU value D_eff/eta0;
    in general the ratio (exact active part)/(OU active part) = 1/(1 + eta0 tau_r).

    At the paper's parameters (eta0 tau_r = 6.5, D_T = 0, beta set to 0):
    exact 43.33 sigma^2 (2d) / 28.89 (3d); coarse-grained OU 325 / 216.7
    (7.5x too large); paper's eq. ``y2`` 650 (15x too large).

    Parameters
    ----------
    params : OpticalTrapParameters
        Must have beta = 0 (use ``params.replace(beta=0.0)``) and eta0 > 0.

    Returns
    -------
    float
        Stationary <y^2> (sigma^2).
    """
    p = _check_params(params)
    if p.beta != 0.0:
        raise ParameterError("params.beta", p.beta, "0 (the result is exact only without feedback)",
                             "pass params.replace(beta=0.0)")
    if p.eta0 <= 0.0:
        raise ParameterError("params.eta0", p.eta0, "> 0",
                             "without the trap y diffuses and has no stationary width")
    ey2 = orientation_second_moment(p.rotation)
    active = ey2 * p.v0**2 * p.tau_r / (p.eta0 * (1.0 + p.eta0 * p.tau_r))
    return p.d_trans / p.eta0 + active


# ----------------------------------------------------------------------------
# discrepancies
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PaperDiscrepancy:
    """One place where the paper's text or formula disagrees with its own model.

    Attributes
    ----------
    label : str
        Equation label (or section) of the paper, plus a short tag.
    paper_statement : str
        What the paper says.
    corrected_statement : str
        What is right.
    evidence : str
        Derivation or number that shows it (and where it is tested).
    """

    label: str
    paper_statement: str
    corrected_statement: str
    evidence: str


PAPER_DISCREPANCIES: tuple[PaperDiscrepancy, ...] = (
    PaperDiscrepancy(
        "y2: factor 2",
        "<y^2(t)> = (D'/eta0)(1 - exp(-2 eta0 t)), long-time limit D'/eta0",
        "<y^2(t)> = (D'/(2 eta0))(1 - exp(-2 eta0 t)), limit D'/(2 eta0) = D_eff/eta0",
        "y' = -eta0 y + sqrt(D') xi gives dVar/dt = -2 eta0 Var + D'. Paper parameters: "
        "650 vs 325 sigma^2 (tests/test_formulas.py::test_corrected_y2_is_half_the_paper).",
    ),
    PaperDiscrepancy(
        "y2: coarse-graining outside its validity",
        "flf (and y2) describe <y^2> at the simulated parameters eta0 = 0.1, tau_R = 65",
        "the multiscale expansion needs eta0 tau_R << 1 (orientation relaxes before y does); "
        "here eta0 tau_R = 6.5. Exact beta = 0 result: v0^2 tau_R/(2 eta0 (1 + eta0 tau_R)) "
        "+ D_T/eta0",
        "exact 43.33, OU 325 (x7.5), paper 650 (x15) sigma^2 at beta = 0; exact value checked "
        "by Euler-Maruyama of (y, phi) (test_exact_beta0_width_matches_simulation).",
    ),
    PaperDiscrepancy(
        "y2: D'",
        "D' = 2 D_T + tau v0^2 (tau undefined), flf noise sqrt(2 D_T + tau_R v0^2)",
        "D' = 2 D_T + tau_R v0^2 = 2 D_eff, the squared noise amplitude of flf; "
        "D_eff = D_T + tau_R v0^2/2 is the diffusion constant of backf",
        "backf's Laplacian coefficient D_T + tau_R v0^2/2 = (noise amplitude)^2/2; consistent "
        "with flf once tau is read as tau_R.",
    ),
    PaperDiscrepancy(
        "fl: noise inside the eta0-term",
        "-eta0 y (1 + beta delta v0 cos phi + beta delta sqrt(2 D_T) xi_{T,y})",
        "-eta0 y (1 + beta delta v0 cos phi + beta delta sqrt(2 D_T) xi_{T,x})",
        "the intensity factor is 1 + beta (x(t) - x(t - delta)) ~ 1 + beta delta xdot with "
        "xdot = v0 cos phi + sqrt(2 D_T) xi_{T,x} + O(delta); xi_{T,y} never enters xdot. "
        "Immaterial for D_T = 0 (the paper's runs); fpe.models.closures uses xi_{T,x}.",
    ),
    PaperDiscrepancy(
        "fl: small-delay truncation at beta delta v0 = 10",
        "first-order expansion in delta, applied at beta sigma = 5 ... 20, delta = 1, v0 = 1",
        "the truncation is first order in beta delta v0 (and eta0 delta), which is 5 ... 20, "
        "not small; the linear intensity 1 + beta delta v0 cos phi is negative for "
        "cos phi < -1/(beta delta v0)",
        "at beta = 10 that is a fraction arccos(0.1)/pi = 0.468 of uniformly distributed "
        "orientations, violating the paper's own condition beta delta xdot > -1.",
    ),
    PaperDiscrepancy(
        "fl1: scaling limit",
        "tau_R and delta both small, 'their ratio is finite and tends to zero, delta/tau_R -> 0'",
        "with delta = c eps, tau_R = k eps the ratio delta/tau_R = c/k stays fixed; "
        "what tends to zero is tau_R eta0 (and delta eta0)",
        "self-contradictory wording; the O(1) term -eta0 y against O(1/eps) rotation is "
        "exactly the assumption eta0 tau_R << 1 that the paper's parameters violate.",
    ),
    PaperDiscrepancy(
        "fokki: missing D_R",
        "d_t psi = {div(grad U - v0 e + D_T grad) + d_phi^2} psi",
        "d_t psi = {div(grad U - v0 e + D_T grad) + D_R d_phi^2} psi",
        "the generator of phidot = sqrt(2 D_R) xi_R is D_R d_phi^2; without D_R eq. mean would "
        "have tau_R = 1, not 1/D_R = 65.",
    ),
    PaperDiscrepancy(
        "eq:3D: orientation correlation",
        "<e(t) - e(0)> = exp(-t/tau_R); '(see eqn (mean) below)'",
        "<e(t) . e(0)> = exp(-t/tau_R), tau_R = 1/((d-1) D_R) (this relation is correct); "
        "eq. mean is above",
        "<e(t) - e(0)> = (exp(-t/tau_R) - 1) e(0) is a vector; the l = 1 eigenvalue of the "
        "Laplacian on S^{d-1} is d - 1 (test_orientation_autocorrelation_3d).",
    ),
    PaperDiscrepancy(
        "eq:3D: noise interpretation",
        "edot = sqrt(2 D_R) e x xi_r, 'multiplicative' (interpretation unstated)",
        "Stratonovich; the Ito form is de = -2 D_R e dt + sqrt(2 D_R) e x dW",
        "only the Stratonovich reading conserves |e| = 1 and gives <e(t)> = exp(-2 D_R t) e(0).",
    ),
    PaperDiscrepancy(
        "eq:3D: angle names",
        "e = (sin theta cos phi, sin theta sin phi, cos theta) 'with phi and theta being the "
        "polar and azimuthal angle, respectively'",
        "theta is the polar angle, phi the azimuthal one",
        "theta is measured from the z-axis in that parametrisation.",
    ),
    PaperDiscrepancy(
        "arrive: derivation",
        "<x(t)> = beta delta v0^2 t/2, hence tau_arr = 2L/(v0^2 beta delta)",
        "result exact for flf without a wall, but because of Wald's identity / the backward "
        "equation (MFPT of drift-diffusion = L/v, independent of D), not because of <x(t)>",
        "with the FPE wall at x_min = -100 the exact MFPT is 200 - 2.7e-7; for beta = 0 the "
        "mean-position argument gives inf while the walled MFPT is 18461.5.",
    ),
    PaperDiscrepancy(
        "arrive_3d: derivation",
        "3d equations become the 2d ones with v0' = v0 sin theta; replace v0^2 by "
        "<v0'^2> = 2 v0^2/3 in eq. arrive",
        "drift = beta delta v0^2 <e_x^2> with <e_x^2> = 1/3; the substitution is right for the "
        "drift only because theta, phi are independent under the uniform measure",
        "<sin^2 theta cos^2 phi> = (2/3)(1/2) = 1/3, so 3L/(v0^2 beta delta) = 300 is correct; "
        "the equations are not identical (v0 sin theta fluctuates; azimuth diffuses with "
        "D_R/sin^2 theta).",
    ),
    PaperDiscrepancy(
        "backi/backf: forward vs backward",
        "the PDF psi obeys the backward Kolmogorov equation",
        "the transition density as a function of the initial state obeys the backward "
        "equation; the PDF in the final state obeys the forward one, "
        "d_t p = -v d_x p + eta0 d_y (y p) + D_eff Laplacian p",
        "terminology only; the drift signs in backi/backf are those of a backward generator.",
    ),
    PaperDiscrepancy(
        "s4: units of eta0",
        "eta0 = 0.1 sigma delta^-2",
        "eta0 = 0.1 delta^-1 (overdamped stiffness divided by friction)",
        "in eq. bl eta0 multiplies a length and must give a velocity.",
    ),
    PaperDiscrepancy(
        "s3: 'root mean squared displacement <y^2>'",
        "the deviation is quantified through the root mean squared displacement <y^2>",
        "<y^2> is the mean squared displacement; its square root is the rms width",
        "wording; quantities in eq. y2 are mean squares.",
    ),
)
