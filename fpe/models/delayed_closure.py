r"""The ``delayed`` closure: one memory state for the window displacement, projected on the orientation.

The memory's exponential kernel is then corrected to the paper's box window at first order in
D_R (:mod:`fpe.models.window_correction`, ``window_correction=True``, the default).

The delayed equation ``bl`` / ``bio1`` with the paper's clipping rule and D_T = 0 is

.. math::  \dot x = F(e_x, \Delta),\qquad F(e, \Delta) = \max(0, 1 + \beta\Delta)\,(v_0 e - \eta_0\Delta),
           \qquad \Delta(t) = \int_0^\delta \dot x(t - s)\,ds .

Its x-velocity depends on the orientation *history* through the window
displacement Delta.  The self-consistent closure slaves Delta to the present,
Delta = delta xdot.  This closure keeps one memory state w for Delta, with the
exponential kernel that has the window's weight and first moment,

.. math::  w(t) = \int_0^\infty K(s)\,\dot x(t - s)\,ds,\quad K(s) = 2 e^{-2s/\delta},\quad
           \int K = \delta,\ \int s K = \delta^2/2 ,

i.e. :math:`\dot w = 2F(e_x, w) - 2w/\delta` (the (1,1) Padé approximant of the
window's transfer function (1 - e^{-\lambda\delta})/\lambda).  The stationary state
of the two-dimensional Markov process (orientation, w) is solved on a grid
(phi periodic with D_R in 2d; u = e_x with Jacobi diffusion in 3d, see
:mod:`fpe.models.optical_trap`), and the x-velocity is its conditional mean
given the orientation,

.. math::  h(e) = E[F(e_x, w) \mid e_x = e] .

It is evaluated from the conditional mean mu(e) = E[w | e] of the memory: multiplying
the stationary equation 0 = -d_w(a p) + L* p (a = 2F - 2w/delta, L* the orientation's
forward operator, uniform orientation marginal) by w and integrating over w gives

.. math::  h = \mu/\delta - \tfrac{D_R}{2}\,\partial_\phi^2\mu \ (2d),\qquad
           h = \mu/\delta - \tfrac{D_R}{2}\,\partial_u\bigl[(1 - u^2)\,\partial_u\mu\bigr] \ (3d),

which needs only the smooth first moment of w, not F at the kink w = -1/beta.

The arrival problem is then solved on (x, phi) / (x, u) with ``xdot = h(e_x)``,
the *stationary* conditional mean: an approximation that keeps the stationary
mean velocity exactly but ignores the correlation of w with x and the start-up
transient (w(0) = 0 is not stationary); it is not Gyöngy's exact mimicking
projection, which would condition on the reduced process's whole state.  As D_R delta -> 0 the
stationary w concentrates on the self-consistent fixed point w = delta g(e)
and h -> g: the closure reduces to ``self-consistent``.

Where the state stays: w is confined to [-v0 delta, delta g(1)] (g the
self-consistent velocity): below -v0 delta the velocity F >= -v0 makes w grow,
and above the larger fixed point of F(1, w) = w/delta it makes w shrink.  The
memory grid covers this interval plus a 5 % margin, with a quarter of its cells
in the band just above the clipping kink w = -1/beta where backward-pointing
particles sit.

What the memory alone neglects (measured on the validation page): the window is a box,
not an exponential (the one-state memory underestimates the spread of Delta at
fixed orientation, most at large beta where the delayed velocity rings with
period delta).  The window correction adds the box's effect at first order in D_R;
what remains neglected is its higher orders and the velocity fluctuations around
h(e) at fixed orientation beyond their effect on the mean (the projection on the
orientation).  The error estimate offered by the solvers is the size of the
correction, |T - T_memory|; it is not a bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fpe.engine.assembly import assemble_generator
from fpe.engine.boundary import Reflecting
from fpe.engine.checks import require_positive_int
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Axis, Grid, uniform_axis
from fpe.engine.spectrum import stationary_distribution
from fpe.models.closures import closure_law
from fpe.models.dynamics import ParticleSDE
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.window_correction import window_shape_correction

__all__ = ["MemoryVelocityLaw", "clipped_velocity", "delayed_closure_sde", "memory_velocity_law"]

FloatArray = NDArray[np.float64]

#: Memory-grid defaults.  Mean velocity from the first-moment identity at 240, 480, 960, 1920
#: memory cells (64 angular): beta = 20, tau_R = 65: 2.9118, 2.9082, 2.9099, 2.9092; beta = 10,
#: tau_R = 6.5: 2.5832, 2.5863, 2.5854, 2.5852 (spread <= 0.15 %).  The angular cells matter
#: less (48 to 192: < 0.1 %).  :attr:`MemoryVelocityLaw.memory_grid_error` measures the rest.
DEFAULT_ANGLE_CELLS = 64
DEFAULT_MEMORY_CELLS = 480


def clipped_velocity(e_x: ArrayLike, window: ArrayLike, params: OpticalTrapParameters) -> FloatArray:
    """x-velocity F = max(0, 1 + beta w)(v0 e_x - eta0 w) of eq. ``bl`` for window displacement w (sigma/delta)."""
    e = np.asarray(e_x, dtype=float)
    w = np.asarray(window, dtype=float)
    return np.maximum(0.0, 1.0 + params.beta * w) * (params.v0 * e - params.eta0 * w)


@dataclass(frozen=True)
class MemoryVelocityLaw:
    """The ``delayed`` closure's velocity law h(e_x), tabulated (see module docstring).

    Attributes
    ----------
    params : OpticalTrapParameters
        Parameters it was computed for.
    nodes : ndarray, shape (k,)
        Abscissae of the table, increasing: the angle phi in [0, pi] (2d) or u = e_x in [-1, 1] (3d).
    velocity : ndarray, shape (k,)
        h at ``nodes`` (sigma/delta).
    mean_velocity : float
        Stationary mean x-velocity E[h(e_x)] (sigma/delta), orientation uniform.
    self_consistent_mean_velocity : float
        The same for the self-consistent law g on the same nodes (the level below).
    memory_range : tuple of float
        [w_min, w_max] of the memory grid (sigma).
    edge_mass : float
        Stationary probability in the outermost memory cells (should be ~0: the interval is invariant).
    memory_spread : float
        Orientation average of the conditional standard deviation of w given the orientation (sigma),
        to compare with that of the delayed model's window displacement.
    memory_grid_error : float
        |1 - v(n_memory/2)/v(n_memory)|, the relative change of the one-state memory's mean
        velocity when the memory cells are halved (an estimate of the memory-grid error of the
        MFPT, relative).
    memory_velocity : ndarray, shape (k,)
        The one-state memory's h at ``nodes`` alone (sigma/delta), before the window correction.
    window_correction : ndarray, shape (k,)
        The first-order window-shape correction at ``nodes`` (sigma/delta,
        :func:`fpe.models.window_correction.window_shape_correction`; zeros when it is off):
        ``velocity = memory_velocity + window_correction``.
    memory_mean_velocity : float
        Stationary mean of ``memory_velocity`` (sigma/delta).
    shape : tuple of int
        (angle cells, memory cells) of the stationary solve.
    seconds : float
        Wall time of the two stationary solves (n_memory and n_memory/2 cells) and the correction.
    """

    params: OpticalTrapParameters
    nodes: FloatArray
    velocity: FloatArray
    mean_velocity: float
    self_consistent_mean_velocity: float
    memory_range: tuple[float, float]
    edge_mass: float
    memory_spread: float
    memory_grid_error: float
    shape: tuple[int, int]
    seconds: float
    memory_velocity: FloatArray
    window_correction: FloatArray
    memory_mean_velocity: float

    def memory_only(self) -> MemoryVelocityLaw:
        """The same law without the window correction: the one-state memory alone (the level below)."""
        return replace(self, velocity=self.memory_velocity, mean_velocity=self.memory_mean_velocity,
                       window_correction=np.zeros_like(self.window_correction))

    def x_velocity(self, e_x: ArrayLike) -> FloatArray:
        """h(e_x) by linear interpolation in phi = arccos(e_x) (2d) or in u = e_x (3d) (sigma/delta)."""
        e = np.clip(np.asarray(e_x, dtype=float), -1.0, 1.0)
        where = np.arccos(e) if self.params.rotation == "2d" else e
        return np.interp(where, self.nodes, self.velocity)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        return {"mean_velocity": self.mean_velocity, "memory_mean_velocity": self.memory_mean_velocity,
                "self_consistent_mean_velocity": self.self_consistent_mean_velocity,
                "memory_range": list(self.memory_range), "edge_mass": self.edge_mass,
                "memory_spread": self.memory_spread, "memory_grid_error": self.memory_grid_error,
                "shape": list(self.shape), "seconds": self.seconds}


def delayed_closure_sde(params: OpticalTrapParameters, law: MemoryVelocityLaw) -> ParticleSDE:
    """The ``delayed`` closure as a :class:`~fpe.models.dynamics.ParticleSDE`: dx = h(e_x) dt, no noise (D_T = 0).

    Only the x-row is modelled (the memory law describes the arrival problem), so the
    exact reductions are ``x,phi`` (2d) and ``x,u`` (3d); the y-row is identically 0.
    """
    _check(params)

    def drift(x: ArrayLike, y: ArrayLike, ex: ArrayLike, ey: ArrayLike) -> tuple[FloatArray, float]:
        return law.x_velocity(ex), 0.0

    def noise(x: ArrayLike, y: ArrayLike, ex: ArrayLike, ey: ArrayLike) -> dict[tuple[int, int], float]:
        return {}

    return ParticleSDE("delayed", params.rotation, params.d_rot, drift, noise,
                       {**params.to_dict(), "closure": "delayed"})


def _check(params: OpticalTrapParameters) -> None:
    if params.d_trans != 0.0:
        raise ParameterError("d_trans", params.d_trans, "0 for the delayed closure",
                             "translational noise is not part of its memory model; use closure "
                             "'self-consistent' or the delayed Monte Carlo")
    # The same admissibility rule as the self-consistent law (its fixed point bounds the memory grid).
    closure_law("self-consistent", params)


def memory_velocity_law(params: OpticalTrapParameters, *, n_angle: int = DEFAULT_ANGLE_CELLS,
                        n_memory: int = DEFAULT_MEMORY_CELLS, window_correction: bool = True) -> MemoryVelocityLaw:
    """Solve the stationary (orientation, w) memory process and return h(e_x) = E[F | e_x].

    With ``window_correction`` (default) the first-order window-shape correction of
    :mod:`fpe.models.window_correction` is added at the table's nodes: the law is then
    the one-state memory solved exactly plus what the box window changes at first
    order in D_R.

    Parameters
    ----------
    params : OpticalTrapParameters
        Model parameters; ``d_trans`` must be 0.
    n_angle : int
        Angular cells (phi periodic in 2d, even; u in 3d).
    n_memory : int
        Cells on the memory interval [-v0 delta, delta g(1)].
    window_correction : bool
        Add the first-order window-shape correction (False: the one-state memory alone).

    Raises
    ------
    ParameterError
        For D_T > 0, an odd ``n_angle`` in 2d, or parameters the self-consistent law refuses.
    """
    start = time.perf_counter()
    _check(params)
    n_angle = require_positive_int("n_angle", n_angle)
    n_memory = require_positive_int("n_memory", n_memory)
    if n_angle < 8 or n_memory < 8:
        raise ParameterError("n_angle/n_memory", (n_angle, n_memory), ">= 8 cells each")
    if params.rotation == "2d" and n_angle % 2:
        raise ParameterError("n_angle", n_angle, "even in 2d", "the table uses the phi -> -phi symmetry")
    nodes, table, mean, edge, (w_lo, w_hi), spread = _stationary_law(params, n_angle, n_memory)
    coarse_mean = _stationary_law(params, n_angle, max(8, n_memory // 2))[2]
    sc = closure_law("self-consistent", params)
    if params.rotation == "2d":
        phi = np.pi * (np.arange(n_angle) + 0.5) / (n_angle / 2)
        sc_mean = float(sc.x_velocity(np.cos(phi)).mean())
    else:
        u = -1.0 + (np.arange(n_angle) + 0.5) * 2.0 / n_angle
        sc_mean = float(sc.x_velocity(u).mean())
    # The nodes are the centres of a uniform half (2d) or whole (3d) orientation axis, so the mean of
    # the correction over them is its stationary mean.
    correction = (window_shape_correction(params, np.cos(nodes) if params.rotation == "2d" else nodes)
                  if window_correction else np.zeros_like(table))
    return MemoryVelocityLaw(params=params, nodes=nodes, velocity=table + correction,
                             mean_velocity=mean + float(correction.mean()),
                             self_consistent_mean_velocity=sc_mean, memory_range=(w_lo, w_hi), edge_mass=edge,
                             memory_spread=spread,
                             memory_grid_error=abs(1.0 - coarse_mean / mean) if mean != 0 else float("nan"),
                             shape=(n_angle, n_memory), seconds=time.perf_counter() - start,
                             memory_velocity=table, window_correction=correction, memory_mean_velocity=mean)


def _memory_axis(p: OpticalTrapParameters, w_lo: float, w_hi: float, n: int) -> Axis:
    """Memory cells on [w_lo, w_hi] plus a 5 % margin, a quarter of them in the backward band.

    Pointing backwards the particle sits between the clipping kink w = -1/beta and its fixed point
    delta g(-1) > -1/beta, a band of width ~1/beta (0.1 sigma at beta = 10); the lowest 5 % of the
    interval above the kink gets n/4 cells so that the band is resolved (the margin absorbs the
    upwind smearing beyond the invariant interval).
    """
    span = w_hi - w_lo
    pad = 0.05 * span
    kink = -1.0 / p.beta if p.beta > 0.0 else w_lo
    split = max(kink, w_lo) + 0.05 * span
    n_low = max(4, n // 4)
    low = np.linspace(w_lo - pad, split, n_low + 1)
    high = np.linspace(split, w_hi + pad, n - n_low + 1)
    return Axis("w", np.concatenate([low, high[1:]]))


def _stationary_law(p: OpticalTrapParameters, n_angle: int, n_memory: int):
    """(nodes, h at nodes, mean velocity, edge mass, invariant interval, spread) of one stationary memory solve."""
    sc = closure_law("self-consistent", p)
    w_lo = -p.v0 * p.delay
    w_hi = p.delay * float(sc.x_velocity(1.0))
    memory = _memory_axis(p, w_lo, w_hi, n_memory)
    rate = 2.0 / p.delay

    def memory_drift(e: ArrayLike, w: ArrayLike) -> FloatArray:
        return rate * (p.delay * clipped_velocity(e, w, p) - np.asarray(w))

    d_r = p.d_rot
    if p.rotation == "2d":
        angle = uniform_axis("phi", 0.0, 2.0 * np.pi, n_angle, periodic=True)
        model = DriftDiffusionModel(("phi", "w"), lambda phi, w: (0.0, memory_drift(np.cos(phi), w)),
                                    lambda phi, w: {(0, 0): d_r}, name="optical-trap/delayed-memory")
    else:
        angle = uniform_axis("u", -1.0, 1.0, n_angle)
        model = DriftDiffusionModel(("u", "w"), lambda u, w: (-2.0 * d_r * u, memory_drift(u, w)),
                                    lambda u, w: {(0, 0): d_r * (1.0 - u * u)},
                                    name="optical-trap/delayed-memory")
    grid = Grid((angle, memory))
    generator = assemble_generator(grid, model, {"w": (Reflecting(), Reflecting())})
    density = stationary_distribution(generator).reshape(grid.shape)
    # h from the conditional mean mu(e) = E[w | e] through the stationarity identity (module docstring)
    # rather than as the density-weighted F of the cells: F has a kink at w = -1/beta and the density
    # of a slaved memory sits within a cell or two, so the cell average converges erratically, while
    # mu is a smooth first moment.
    mu = (density * memory.centers[None, :]).sum(axis=1) / density.sum(axis=1)
    second = (density * memory.centers[None, :] ** 2).sum(axis=1) / density.sum(axis=1)
    spread = float(np.mean(np.sqrt(np.maximum(second - mu**2, 0.0))))
    if p.rotation == "2d":
        step = angle.widths[0]
        curvature = (np.roll(mu, -1) - 2.0 * mu + np.roll(mu, 1)) / step**2
        h = mu / p.delay - 0.5 * d_r * curvature
        half = n_angle // 2
        # phi -> 2 pi - phi maps cell i to n - 1 - i; averaging removes the solver's round-off asymmetry.
        h_sym = 0.5 * (h + h[::-1])
        nodes, table = angle.centers[:half], h_sym[:half]
        mean = float(h_sym.mean())
    else:
        # d/du[(1 - u^2) mu'] in flux form; the flux vanishes at u = +-1 with the factor (1 - u^2).
        faces = angle.edges[1:-1]
        flux = np.zeros(n_angle + 1)
        flux[1:-1] = (1.0 - faces**2) * np.diff(mu) / np.diff(angle.centers)
        h = mu / p.delay - 0.5 * d_r * np.diff(flux) / angle.widths
        nodes, table = angle.centers, h
        mean = float(np.sum(h * angle.widths) / 2.0)
    edge = float(density[:, 0].sum() + density[:, -1].sum())
    return np.asarray(nodes, float), np.asarray(table, float), mean, edge, (w_lo, w_hi), spread
