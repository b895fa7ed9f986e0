r"""Each Markov model of the package, defined once as an Ito SDE for both solvers.

A :class:`ParticleSDE` is the Ito stochastic differential equation of a particle
at (x, y) with orientation e (unit vector; angle phi in 2d, point on the sphere in 3d):

.. math::

    d\begin{pmatrix}x\\y\end{pmatrix} = A(x, y, e)\,dt + \sigma(x, y, e)\,
        d\begin{pmatrix}W_x\\W_y\end{pmatrix},\qquad
    \text{2d: } d\phi = \sqrt{2D_R}\,dW_R,\qquad
    \text{3d: } de = -2D_R\,e\,dt + \sqrt{2D_R}\;e\times dW_R .

The translational drift A and the 2 x 2 noise matrix sigma are functions of
(x, y, e_x, e_y), given once per model (built from :mod:`fpe.models.closures`
and :mod:`fpe.models.kinematics`).  Both solvers are derived from them:

* the Fokker--Planck model of every reduction (:meth:`ParticleSDE.reduced`) is
  the drift and D = 1/2 sigma sigma^T of the kept coordinates, evaluated at a
  full state lifted from the reduced coordinates (a dropped position is 0; on
  the sphere e = (u, sqrt(1 - u^2), 0)).  A reduction is exact when the kept
  rows do not depend on the dropped coordinates (tests/test_dynamics.py checks
  it at random states); the polar reduction (rho, chi) about a target is Ito's
  formula applied to the same coefficients (:meth:`ParticleSDE.polar`);
* the Monte Carlo Euler--Maruyama steps (:mod:`langevin_check.markov`,
  :mod:`langevin_check.nudging`, :mod:`langevin_check.free_abp`) evaluate the
  same coefficients (or the same :mod:`fpe.models.kinematics` formulas in the
  compiled kernels) per particle.

The models (canonical names; :data:`DYNAMICS_ALIASES` lists accepted old names):

``linear``, ``self-consistent``
    Markov closures of the delayed trap (:mod:`fpe.models.closures`):
    A = (g(e_x), I+(e_x) F), sigma = [[n(e_x), 0], [c(e_x) F, sqrt(2 D_T)]],
    F = v0 e_y - eta0 y (:func:`~fpe.models.kinematics.trap_push`).  The laser
    intensity cannot be negative: I+ = max(I, 0) (for ``linear``, I = 1 + beta
    delta v0 e_x < 0 where beta delta v0 e_x < -1; ``self-consistent`` has I > 0).
``coarse-grained``
    A = (V, -eta0 y), sigma = sqrt(2 D_eff) 1 (eq. ``flf``); no orientation.
``nudging``
    Photon nudging with the true orientation: A = v(alpha) e, alpha the angle between
    e and the direction to the target (L, 0), sigma = sqrt(2 D_T) 1 (eqs. ``velot``, ``1p``).
``free-abp``
    A = v0 e, sigma = sqrt(2 D_T) 1 (eq. ``1``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fpe.engine.checks import require_choice
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import ParameterError
from fpe.models.closures import closure_law, coarse_grained_diffusion, coarse_grained_drift
from fpe.models.estimated_heading import heading_lag_variance, lag_averaged_motility
from fpe.models.kinematics import heading_angle, nudging_motility, trap_push
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

__all__ = [
    "DYNAMICS_ALIASES",
    "MARKOV_DYNAMICS",
    "ParticleSDE",
    "canonical_dynamics",
    "free_abp_sde",
    "optical_trap_sde",
    "photon_nudging_sde",
]

#: Canonical names of the Markov models defined here (the FPE closure names of the trap).
MARKOV_DYNAMICS = ("linear", "self-consistent", "coarse-grained", "nudging", "free-abp")
#: Old names still accepted, with the canonical name they mean (deprecated).
DYNAMICS_ALIASES = {"small-delay": "linear"}

TranslationDrift = Callable[..., tuple[Any, Any]]
TranslationNoise = Callable[..., Mapping[tuple[int, int], Any]]


def canonical_dynamics(name: str) -> str:
    """The canonical name of a dynamics; an alias of :data:`DYNAMICS_ALIASES` gives a DeprecationWarning."""
    if name in DYNAMICS_ALIASES:
        canonical = DYNAMICS_ALIASES[name]
        warnings.warn(f"dynamics {name!r} is deprecated; it is the {canonical!r} closure, use {canonical!r}",
                      DeprecationWarning, stacklevel=3)
        return canonical
    return name


@dataclass(frozen=True, eq=False)
class ParticleSDE:
    """An Ito SDE of a particle's position, driven by its orientation process (see module docstring).

    Parameters
    ----------
    name : str
        Canonical model name (:data:`MARKOV_DYNAMICS`).
    rotation : {"2d", "3d"} or None
        Orientation process: disk (angle phi), sphere (unit vector e), or none
        (the coefficients then ignore e_x, e_y).
    d_rot : float
        Rotational diffusion constant D_R (1/delta).
    drift : callable
        ``drift(x, y, ex, ey) -> (A_x, A_y)`` (sigma/delta), vectorised.
    noise : callable
        ``noise(x, y, ex, ey) -> {(i, k): sigma_ik}``, i the position row (0 = x,
        1 = y) and k the Wiener process (0 = W_x, 1 = W_y) (sigma/sqrt(delta));
        missing entries are zero.
    parameters : mapping
        JSON-ready description recorded with every derived model.
    intensity : callable, optional
        ``intensity(ex) -> I`` before clipping, for models with a laser intensity
        factor (the trap closures): the drift uses max(I, 0), and the Monte Carlo
        counts (or refuses, ``clip="raise"``) the steps with I < 0.
    """

    name: str
    rotation: str | None
    d_rot: float
    drift: TranslationDrift
    noise: TranslationNoise
    parameters: Mapping[str, Any] = field(default_factory=dict)
    intensity: Callable[[Any], Any] | None = None

    @property
    def state(self) -> tuple[str, ...]:
        """Names of the full state: (x, y, phi) in 2d, (x, y, ex, ey, ez) in 3d, (x, y) without orientation."""
        if self.rotation == "2d":
            return ("x", "y", "phi")
        if self.rotation == "3d":
            return ("x", "y", "ex", "ey", "ez")
        return ("x", "y")

    @property
    def noises(self) -> tuple[str, ...]:
        """Names of the Wiener processes, in the column order of :meth:`full_noise`."""
        rotational = {"2d": ("W_R",), "3d": ("W_Rx", "W_Ry", "W_Rz")}.get(self.rotation or "", ())
        return ("W_x", "W_y", *rotational)

    def _orientation(self, state: tuple[Any, ...]) -> tuple[Any, Any]:
        if self.rotation == "2d":
            return np.cos(state[2]), np.sin(state[2])
        if self.rotation == "3d":
            return state[2], state[3]
        return 0.0, 0.0

    def full_drift(self, *state: Any) -> tuple[Any, ...]:
        """Ito drift of every state coordinate (in :attr:`state` order)."""
        ex, ey = self._orientation(state)
        a_x, a_y = self.drift(state[0], state[1], ex, ey)
        if self.rotation == "2d":
            return a_x, a_y, 0.0
        if self.rotation == "3d":
            # Ito form of the Stratonovich rotation e x o dW on the unit sphere: drift -(d - 1) D_R e.
            return a_x, a_y, *(-2.0 * self.d_rot * state[k] for k in (2, 3, 4))
        return a_x, a_y

    def full_noise(self, *state: Any) -> dict[tuple[int, int], Any]:
        """Non-zero entries sigma_ik of the noise matrix (rows :attr:`state`, columns :attr:`noises`)."""
        ex, ey = self._orientation(state)
        out = dict(self.noise(state[0], state[1], ex, ey))
        s = np.sqrt(2.0 * self.d_rot)
        if self.rotation == "2d":
            out[(2, 2)] = s
        elif self.rotation == "3d":
            e = state[2:5]
            # (e x dW)_i = eps_ijk e_j dW_k: row i, column 2 + k.
            for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
                out[(2 + i, 2 + k)] = s * e[j]
                out[(2 + i, 2 + j)] = -s * e[k]
        return out

    def diffusion(self, *state: Any) -> dict[tuple[int, int], Any]:
        """D = 1/2 sigma sigma^T of the full state, entries (i, j) with i <= j.

        The translational block is 1/2 sigma sigma^T of :attr:`noise`; the
        orientation block is written in closed form, D_R in 2d and
        D_R (delta_ij - e_i e_j) on the sphere (1/2 sigma sigma^T of
        :meth:`full_noise` with |e| = 1), so that it is exact to the last bit.
        """
        ex, ey = self._orientation(state)
        out = _half_square(self.noise(state[0], state[1], ex, ey))
        if self.rotation == "2d":
            out[(2, 2)] = self.d_rot + 0.0 * state[2]
        elif self.rotation == "3d":
            e = state[2:5]
            for i in range(3):
                out[(2 + i, 2 + i)] = self.d_rot * (1.0 - e[i] * e[i])
                for j in range(i + 1, 3):
                    out[(2 + i, 2 + j)] = -self.d_rot * e[i] * e[j]
        return out

    def reduced(self, coords: str, *, name: str | None = None,
                described: Mapping[str, Any] | None = None) -> DriftDiffusionModel:
        """The Fokker--Planck model on ``coords`` (state names; ``u`` is e_x on the sphere).

        The kept coordinates' drift and 1/2 sigma sigma^T, at the full state
        lifted from the reduced one (see module docstring).
        """
        names = tuple(coords.split(","))
        # On the sphere the y-row needs e_y, which (x, u) does not determine: only (x, u) is exact.
        allowed = ("x", "u") if self.rotation == "3d" else self.state
        if len(set(names)) != len(names) or not set(names) <= set(allowed):
            raise ParameterError("coords", coords, f"distinct axes among {allowed} for {self.name}")
        index = [self.state.index("ex" if c == "u" else c) for c in names]

        def lift(q: tuple[Any, ...]) -> tuple[Any, ...]:
            values: list[Any] = [0.0] * len(self.state)
            for k, value in zip(index, q, strict=True):
                values[k] = value
            if self.rotation == "3d":
                u = values[2]
                values[3] = np.sqrt(np.maximum(1.0 - u * u, 0.0))
                values[4] = 0.0 * u
            return tuple(values)

        def drift(*q: Any) -> tuple[Any, ...]:
            full = self.full_drift(*lift(q))
            return tuple(full[k] for k in index)

        def diffusion(*q: Any) -> dict[tuple[int, int], Any]:
            full = self.diffusion(*lift(q))
            position = {k: n for n, k in enumerate(index)}
            return {(position[i], position[j]): value for (i, j), value in full.items()
                    if i in position and j in position}

        return DriftDiffusionModel(names, drift, diffusion, name=name or self.name,
                                   parameters=dict(described if described is not None else self.parameters))

    def polar(self, target_x: float, *, name: str | None = None,
              described: Mapping[str, Any] | None = None) -> DriftDiffusionModel:
        r"""The Fokker--Planck model on (rho, chi) about the target B = (target_x, 0) (2d rotation only).

        rho = |B - r| and chi = phi - theta_T, theta_T the angle of B - r, follow
        from Ito's formula, q'_a = f_a(x, y, phi):
        A'_a = grad f_a . A + sum_ij (d_i d_j f_a) D_ij and sigma' = (grad f) sigma,
        evaluated at the lifted state r = (target_x - rho, 0), phi = chi.  Exact for
        a model that depends on the orientation only relative to the target direction.
        """
        if self.rotation != "2d":
            raise ParameterError("rotation", self.rotation, "'2d' for the (rho, chi) reduction")

        def lifted(rho: Any, chi: Any) -> tuple[Any, Any, Any]:
            return target_x - rho + 0.0 * chi, 0.0 * rho + 0.0 * chi, chi + 0.0 * rho

        def jet(rho: Any, chi: Any) -> tuple[tuple[Any, ...], list[dict[int, Any]], list[dict[tuple[int, int], Any]]]:
            x, y, phi = lifted(rho, chi)
            dx, dy = x - target_x, y
            r2 = dx * dx + dy * dy
            r = np.sqrt(r2)
            nx, ny = dx / r, dy / r
            # X = L - x, Y = -y, theta_T = atan2(Y, X); second derivatives in (x, y) equal those in (X, Y).
            big_x, big_y = -dx, -dy
            r4 = r2 * r2
            grad = [{0: nx, 1: ny}, {0: -big_y / r2, 1: big_x / r2, 2: 1.0}]
            hess = [{(0, 0): (1.0 - nx * nx) / r, (1, 1): (1.0 - ny * ny) / r, (0, 1): -nx * ny / r},
                    {(0, 0): -2.0 * big_x * big_y / r4, (1, 1): 2.0 * big_x * big_y / r4,
                     (0, 1): -(big_y * big_y - big_x * big_x) / r4}]
            return (x, y, phi), grad, hess

        def drift(rho: Any, chi: Any) -> tuple[Any, Any]:
            state, grad, hess = jet(rho, chi)
            a, dif = self.full_drift(*state), self.diffusion(*state)
            out = []
            for g, h in zip(grad, hess, strict=True):
                value = sum(g[i] * a[i] for i in g)
                for (i, j), hij in h.items():
                    value = value + (1.0 if i == j else 2.0) * hij * dif.get((i, j), 0.0)
                out.append(value)
            return out[0], out[1]

        def diffusion(rho: Any, chi: Any) -> dict[tuple[int, int], Any]:
            state, grad, _ = jet(rho, chi)
            sigma = self.full_noise(*state)
            rows: dict[tuple[int, int], Any] = {}
            for a, g in enumerate(grad):
                for (i, k), s in sigma.items():
                    if i in g:
                        rows[(a, k)] = rows.get((a, k), 0.0) + g[i] * s
            return _half_square(rows)

        return DriftDiffusionModel(("rho", "chi"), drift, diffusion, name=name or self.name,
                                   parameters=dict(described if described is not None else self.parameters))


def _half_square(sigma: Mapping[tuple[int, int], Any]) -> dict[tuple[int, int], Any]:
    """1/2 sigma sigma^T from the non-zero entries {(row, column): value}, entries (i, j) with i <= j."""
    columns: dict[int, list[tuple[int, Any]]] = {}
    for (i, k), value in sigma.items():
        columns.setdefault(k, []).append((i, value))
    out: dict[tuple[int, int], Any] = {}
    for entries in columns.values():
        for i, si in entries:
            for j, sj in entries:
                if i <= j:
                    out[(i, j)] = out.get((i, j), 0.0) + 0.5 * si * sj
    return out


def optical_trap_sde(params: OpticalTrapParameters, closure: str) -> ParticleSDE:
    """The Markov model of the trap under ``closure`` ("linear", "self-consistent", "coarse-grained")."""
    require_choice("closure", closure, ("linear", "self-consistent", "coarse-grained"))
    described = {**params.to_dict(), "closure": closure}
    d_t, v0, eta0 = params.d_trans, params.v0, params.eta0
    if closure == "coarse-grained":
        velocity = coarse_grained_drift(params)
        amplitude = float(np.sqrt(2.0 * coarse_grained_diffusion(params)))

        def cg_drift(x: Any, y: Any, ex: Any, ey: Any) -> tuple[Any, Any]:
            return velocity + 0.0 * x, -eta0 * y

        def cg_noise(x: Any, y: Any, ex: Any, ey: Any) -> dict[tuple[int, int], Any]:
            return {(0, 0): amplitude, (1, 1): amplitude} if amplitude > 0.0 else {}

        return ParticleSDE(closure, None, 0.0, cg_drift, cg_noise, described)
    law = closure_law(closure, params)
    y_amplitude = float(np.sqrt(2.0 * d_t))

    def trap_drift(x: Any, y: Any, ex: Any, ey: Any) -> tuple[Any, Any]:
        return law.x_velocity(ex), np.maximum(law.intensity(ex), 0.0) * trap_push(ey, y, v0, eta0)

    def trap_noise(x: Any, y: Any, ex: Any, ey: Any) -> dict[tuple[int, int], Any]:
        if d_t <= 0.0:
            return {}
        return {(0, 0): law.x_noise(ex), (1, 0): law.y_intensity_noise(ex) * trap_push(ey, y, v0, eta0),
                (1, 1): y_amplitude}

    return ParticleSDE(closure, params.rotation, params.d_rot, trap_drift, trap_noise, described,
                       intensity=law.intensity)


def photon_nudging_sde(params: PhotonNudgingParameters, orientation: str = "true") -> ParticleSDE:
    """Photon nudging: the heading of eq. ``alpa`` is e (``"true"``), or its lag-averaged closure (``"estimated"``).

    ``"estimated"`` is the Markov closure of the delayed controller (p = r(t) - r(t - delta)):
    the motility averaged over the Gaussian heading error of the window,
    :func:`fpe.models.estimated_heading.lag_averaged_motility`.  The Monte Carlo's
    ``orientation="estimated"`` integrates the delayed equations themselves, not this SDE.
    """
    require_choice("orientation", orientation, ("true", "estimated"))
    if orientation == "estimated" and params.d_trans > 0.0:
        # Translational noise adds sqrt(2 D_T delta) to a displacement of v delta: a heading error of order
        # 2 D_T / (v^2 delta), about 1 rad^2 at v0 = 0.1 and D_T = 0.005, which the closure does not model.
        raise ParameterError("orientation", orientation, "'true' when d_trans > 0",
                             f"the lag-averaged closure models the rotational lag of the heading estimate only; "
                             f"translational noise (d_trans = {params.d_trans:g}) adds a heading error it does not "
                             "model; fpe mc simulates the estimated orientation with D_T > 0")
    d_t, v0, f0, alpha0, L = params.d_trans, params.v0, params.f0, params.alpha0, params.L
    amplitude = float(np.sqrt(2.0 * d_t))
    lag = heading_lag_variance(params.d_rot, params.delay) if orientation == "estimated" else 0.0

    def drift(x: Any, y: Any, ex: Any, ey: Any) -> tuple[Any, Any]:
        alpha = heading_angle(ex, ey, x, y, L)
        v = nudging_motility(alpha, v0, f0, alpha0) if lag == 0.0 else lag_averaged_motility(alpha, v0, f0, alpha0, lag)
        return v * ex, v * ey

    def noise(x: Any, y: Any, ex: Any, ey: Any) -> dict[tuple[int, int], Any]:
        return {(0, 0): amplitude, (1, 1): amplitude} if d_t > 0.0 else {}

    described = {**params.to_dict(), "orientation": orientation}
    if lag:
        described["heading_lag_variance"] = lag
    name = "nudging" if orientation == "true" else "nudging-estimated"
    return ParticleSDE(name, "2d", params.d_rot, drift, noise, described)


def free_abp_sde(params: FreeABPParameters) -> ParticleSDE:
    """The free active Brownian particle (eq. ``1``)."""
    d_t, v0 = params.d_trans, params.v0
    amplitude = float(np.sqrt(2.0 * d_t))

    def drift(x: Any, y: Any, ex: Any, ey: Any) -> tuple[Any, Any]:
        return v0 * ex + 0.0 * x, v0 * ey + 0.0 * y

    def noise(x: Any, y: Any, ex: Any, ey: Any) -> dict[tuple[int, int], Any]:
        return {(0, 0): amplitude, (1, 1): amplitude} if d_t > 0.0 else {}

    return ParticleSDE("free-abp", params.rotation, params.d_rot, drift, noise, params.to_dict())
