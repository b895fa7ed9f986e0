r"""Reflecting obstacles and extra absorbing targets for the Monte Carlo (the shapes of :mod:`fpe.engine.geometry`).

Reflection rule, applied after every Euler--Maruyama step to the particles
that ended the step inside an obstacle:

* D_T = 0: the particle is put back on the surface along the normal (the
  projected Euler scheme).  The inward normal part of the step is removed and
  the tangential part kept, so a particle pushed against the wall slides
  along it at the tangential velocity until its heading turns away -- the
  D_T -> 0 limit of the Fokker--Planck no-flux wall.
* D_T > 0: the particle is mirrored at the surface (put outside at its
  penetration depth), the reflection of the reflected Brownian motion; its
  error at a flat wall vanishes as dt -> 0.

Overlapping shapes are resolved by repeating the pass (a few times at most).
A step shorter than the thinnest obstacle cannot jump over it; the step
length is v dt + O(sqrt(D_T dt)), so keep it well below the obstacles' size.

:func:`simulate_geometry` runs photon nudging with the true orientation
(or a plain ABP: ``f0 = 0``) among the shapes, with extra target disks and an
optionally absorbing outer circle, and reports the splitting probability of
every sink.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fpe.engine.checks import require_choice, require_positive, require_positive_int
from fpe.engine.errors import BlowUpError, ParameterError
from fpe.engine.geometry import MAIN_TARGET, Geometry
from fpe.engine.io import to_jsonable
from fpe.engine.results import Provenance, ResultBase
from fpe.models.parameters import PhotonNudgingParameters

from .config import steps_per_delay
from .first_passage import disk_crossings
from .statistics import censored_mean, mean_and_sem
from .streams import chunk_generator

__all__ = ["GeometryMonteCarlo", "reflect_into_free_space", "simulate_geometry"]

_PASSES = 4  # repeated passes for overlapping obstacles
_UNLIMITED = 10**12


def reflect_into_free_space(geometry: Geometry | None, x: np.ndarray, y: np.ndarray, *, noisy: bool) -> int:
    """Move every point inside an obstacle back to the free side, in place; returns how many were moved.

    ``noisy=False`` projects onto the surface (slide), ``noisy=True`` mirrors
    (outside at the penetration depth).  See the module docstring.
    """
    if geometry is None or not geometry.obstacles:
        return 0
    moved = 0
    for _ in range(_PASSES):
        changed = 0
        for shape in geometry.obstacles:
            depth = shape.signed_distance(x, y)
            rows = np.flatnonzero(depth < 0.0)
            if rows.size:
                shape.push_out(x, y, rows, -depth[rows] if noisy else np.zeros(rows.size))
                changed += rows.size
        moved += changed
        if not changed:
            break
    return moved


class _Ensemble:
    """One chunk of nudged particles among the shapes, with the capture disk, extra targets and the outer circle.

    The stepping is eq. ``1p`` with the true heading e = (cos phi, sin phi)
    (or the estimated one, p = r(t) - r(t - delay) from ring buffers) and the
    motility law of :meth:`~fpe.models.parameters.PhotonNudgingParameters.motility`,
    as in :class:`langevin_check.nudging.NudgedParticles`; phi gets its exact
    Gaussian increment.  It is written out here (a vectorised loop of its own)
    so that the shapes act between the move and the arrival test.
    """

    def __init__(self, params: PhotonNudgingParameters, geometry: Geometry, *, orientation: str, n: int,
                 dt: float, rng: np.random.Generator) -> None:
        self.params, self.geometry, self.dt, self.rng = params, geometry, dt, rng
        self.noisy = params.d_trans > 0.0
        self.amplitude = math.sqrt(2.0 * params.d_trans * dt)
        self.turn = math.sqrt(2.0 * params.d_rot * dt)
        self.phi = rng.uniform(0.0, 2.0 * math.pi, n)
        self.x, self.y = np.zeros(n), np.zeros(n)
        self.ids = np.arange(n)
        self.sink = np.full(n, -1)
        self.times = np.full(n, np.nan)
        self.absorbing_outer = params.outer_boundary == "absorbing"
        self.r_out = params.effective_outer_radius if (self.absorbing_outer or params.outer_radius is not None) \
            else None
        self.history = None
        if orientation == "estimated":
            m = steps_per_delay(params.delay, dt)
            self.history = np.zeros((m, 2, n))  # r(t <= 0) = r(0) = (0, 0)
            self.slot = 0

    def _heading(self) -> tuple[np.ndarray, np.ndarray]:
        if self.history is None:
            return np.cos(self.phi), np.sin(self.phi)
        delayed = self.history[self.slot]
        hx, hy = self.x - delayed[0], self.y - delayed[1]
        delayed[0], delayed[1] = self.x, self.y
        self.slot = (self.slot + 1) % self.history.shape[0]
        return hx, hy

    def _motility(self) -> np.ndarray:
        hx, hy = self._heading()
        tx, ty = self.params.L - self.x, -self.y
        norm = np.sqrt((hx * hx + hy * hy) * (tx * tx + ty * ty))
        defined = norm > 0.0
        # alpha = pi where the heading is undefined (|p| = 0 at the start): no boost.
        cosine = np.where(defined, (hx * tx + hy * ty) / np.where(defined, norm, 1.0), -1.0)
        return self.params.motility(np.arccos(np.clip(cosine, -1.0, 1.0)))

    def step(self, index: int) -> None:
        """Move, turn, reflect, then absorb; arrivals get t = (index + s) dt."""
        z = self.rng.standard_normal((3 if self.noisy else 1, self.x.size))
        speed = self._motility() * self.dt
        x_old, y_old = self.x.copy(), self.y.copy()
        self.x += speed * np.cos(self.phi)
        self.y += speed * np.sin(self.phi)
        if self.noisy:
            self.x += self.amplitude * z[1]
            self.y += self.amplitude * z[2]
        self.phi += self.turn * z[0]
        if self.r_out is not None and not self.absorbing_outer:
            self._outer_wall()
        reflect_into_free_space(self.geometry, self.x, self.y, noisy=self.noisy)
        live = np.ones(self.x.size, dtype=bool)
        best = np.full(self.x.size, np.inf)
        which = np.full(self.x.size, -1)
        disks = [(self.params.L, 0.0, self.params.capture_radius)] + [(t.x, t.y, t.radius)
                                                                       for t in self.geometry.targets]
        for label, (cx, cy, radius) in enumerate(disks):
            hit, s = disk_crossings(x_old, y_old, self.x, self.y, (cx, cy), radius, live)
            earlier = s < best[hit]
            best[hit[earlier]], which[hit[earlier]] = s[earlier], label
        if self.absorbing_outer:
            out = (which < 0) & (np.hypot(self.x - self.params.L, self.y) > self.r_out)
            best[out], which[out] = 1.0, len(disks)
        done = np.flatnonzero(which >= 0)
        if done.size:
            self.sink[self.ids[done]] = which[done]
            self.times[self.ids[done]] = (index + best[done]) * self.dt
            self._keep(np.flatnonzero(which < 0))

    def _outer_wall(self) -> None:
        dx, dy = self.x - self.params.L, self.y
        rho = np.hypot(dx, dy)
        out = rho > self.r_out
        if out.any():
            target = np.maximum(2.0 * self.r_out - rho[out], 0.0) if self.noisy else self.r_out
            self.x[out] = self.params.L + dx[out] * target / rho[out]
            self.y[out] = dy[out] * target / rho[out]

    def _keep(self, rows: np.ndarray) -> None:
        self.x, self.y, self.phi, self.ids = self.x[rows], self.y[rows], self.phi[rows], self.ids[rows]
        if self.history is not None:
            self.history = np.ascontiguousarray(self.history[:, :, rows])

    def run(self, max_steps: int) -> None:
        """Step until every particle is absorbed or ``max_steps`` steps (the rest stay censored, NaN)."""
        index = 0
        while self.x.size and index < max_steps:
            self.step(index)
            index += 1
            if index % 64 == 0 and not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y))):
                raise BlowUpError(f"a position became non-finite by t = {index * self.dt:g}; reduce dt")


@dataclass(frozen=True)
class GeometryMonteCarlo(ResultBase):
    """First-passage statistics among obstacles and several sinks.

    ``status`` is 0 when ``mfpt`` estimates the mean exit time and 1 when the run has
    none (more than half censored: only the restricted mean is known), as for
    :class:`~langevin_check.result.MonteCarloResult`.

    Attributes
    ----------
    arrival_times : ndarray, shape (n,)
        Time of absorption in any sink (delta); NaN if censored at t_max.
    sinks : ndarray of str, shape (n,)
        Sink label of each particle ("" if censored).
    mfpt, sem : float
        Mean absorption time and its standard error (delta).  Without censoring the sample
        mean; with censored particles the restricted mean plus an exponential tail fitted to
        the late arrivals (:func:`langevin_check.statistics.censored_mean`), NaN if no tail
        can be fitted -- never the mean of the absorbed particles alone, which is biased low.
    mfpt_method : str
        How ``mfpt`` was estimated.
    restricted_mean, restricted_sem : float
        E[min(tau, t_max)] and its standard error (delta); equal to ``mfpt`` without censoring.
    splitting, splitting_se : dict of str to float
        Fraction of all particles ending in each sink, and its binomial standard error.
    censored : int
        Particles still free at t_max.
    n, dt, seed : int, float, int
        Ensemble size, time step (delta), root seed.
    params, geometry : dict
        Parameters and shapes that were simulated.
    wall_s : float
        Wall time of the run (s).
    """

    arrival_times: np.ndarray = field(repr=False)
    sinks: np.ndarray = field(repr=False)
    mfpt: float
    sem: float
    splitting: dict[str, float]
    splitting_se: dict[str, float]
    censored: int
    n: int
    dt: float
    seed: int
    params: dict[str, Any]
    geometry: dict[str, Any]
    wall_s: float
    mfpt_method: str = "sample mean"
    restricted_mean: float = math.nan
    restricted_sem: float = math.nan

    @property
    def status(self) -> int:
        """0 if ``mfpt`` estimates the mean exit time, 1 if the run has none."""
        return 0 if math.isfinite(self.mfpt) else 1

    @property
    def message(self) -> str:
        """What ``mfpt`` is, and why it is missing when it is."""
        if self.censored == 0:
            return f"sample mean of all {self.n} exit times"
        tail = f"{self.censored} of {self.n} particles still free at t_max"
        if math.isfinite(self.mfpt):
            return f"{tail}; mfpt = {self.mfpt_method}"
        return (f"no mean exit time: {tail}; only the restricted mean {self.restricted_mean:.6g} "
                f"+- {self.restricted_sem:.2g} (a lower bound) is known -- raise --t-max")

    @property
    def provenance(self) -> Provenance:
        """Parameters, shapes, time step and seed of the run."""
        return Provenance(parameters=dict(self.params), grid={"geometry": self.geometry},
                          scheme={"n": self.n, "dt": self.dt}, seed=self.seed)

    def to_dict(self) -> dict[str, Any]:
        """Same as :meth:`summary` (the name used before the result protocol)."""
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (used by ``fpe mc --obstacle/--target``)."""
        return to_jsonable({**self._protocol_keys(), "mfpt": self.mfpt, "sem": self.sem,
                "mfpt_method": self.mfpt_method,
                "restricted_mean": self.restricted_mean, "restricted_sem": self.restricted_sem,
                "splitting": self.splitting, "splitting_se": self.splitting_se,
                "censored": self.censored, "n": self.n, "dt": self.dt, "seed": self.seed, "params": self.params,
                "geometry": self.geometry, "wall_s": self.wall_s})


def simulate_geometry(params: PhotonNudgingParameters, geometry: Geometry, *, n: int, dt: float, seed: int,
                      orientation: str = "true", t_max: float | None = None,
                      chunk_size: int = 4096) -> GeometryMonteCarlo:
    """Photon nudging (``f0 = 0``: a plain ABP) among ``geometry``, start (0, 0), uniform heading.

    Sinks: the capture disk ("target"), each extra target (its label) and,
    with ``params.outer_boundary == "absorbing"``, the outer circle
    ("outer").  A reflecting outer circle needs ``params.outer_radius`` set
    (as in :class:`~langevin_check.nudging.NudgedParticles`; without it the
    plane is open).  ``orientation`` is the controller's heading, "true"
    (the FPE's model) or "estimated" (the delayed p = r(t) - r(t - delay)).
    Chunks of ``chunk_size`` particles use the streams
    ``chunk_generator(seed, i)``; results do not depend on anything else.

    Raises
    ------
    ParameterError
        Bad ``n``, ``dt``, ``seed``, ``t_max`` or shapes (see :meth:`fpe.engine.geometry.Geometry.validate`).
    """
    if not isinstance(params, PhotonNudgingParameters):
        raise ParameterError("params", type(params).__name__, "PhotonNudgingParameters")
    if not isinstance(geometry, Geometry):
        raise ParameterError("geometry", type(geometry).__name__, "an fpe.engine.geometry.Geometry")
    n = require_positive_int("n", n)
    dt = require_positive("dt", dt)
    chunk_size = require_positive_int("chunk_size", chunk_size)
    require_choice("orientation", orientation, ("true", "estimated"))
    if t_max is not None:
        t_max = require_positive("t_max", t_max)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", seed, "an integer >= 0")
    outer = (params.L, 0.0, params.effective_outer_radius)
    geometry.validate(start=(0.0, 0.0), target=(params.L, 0.0, params.capture_radius), outer=outer)
    labels = np.array([MAIN_TARGET, *geometry.labels, "outer"])
    max_steps = _UNLIMITED if t_max is None else max(1, math.floor(t_max / dt + 1e-9))
    start = time.perf_counter()
    times, sinks = [], []
    for index, first in enumerate(range(0, n, chunk_size)):
        size = min(chunk_size, n - first)
        chunk = _Ensemble(params, geometry, orientation=orientation, n=size, dt=dt, rng=chunk_generator(seed, index))
        chunk.run(max_steps)
        times.append(chunk.times)
        sinks.append(np.where(chunk.sink >= 0, labels[np.maximum(chunk.sink, 0)], ""))
    arrival, sink = np.concatenate(times), np.concatenate(sinks)
    done = arrival[np.isfinite(arrival)]
    present = labels if params.outer_boundary == "absorbing" else labels[:-1]
    splitting = {str(k): float(np.mean(sink == k)) for k in present}
    censored = int(n - done.size)
    if censored == 0:
        mfpt, sem = mean_and_sem(done)
        method, restricted, restricted_sem = "sample mean", mfpt, sem
    else:
        summary = censored_mean(done, censored=censored, t_max=float(t_max))
        mfpt, sem = summary.extrapolated_mean, summary.extrapolated_sem
        restricted, restricted_sem = summary.restricted_mean, summary.restricted_sem
        method = ("restricted mean + exponential tail (extrapolated)" if math.isfinite(mfpt)
                  else "unavailable (see restricted_mean)")
    return GeometryMonteCarlo(
        arrival_times=arrival, sinks=sink, mfpt=mfpt, sem=sem, mfpt_method=method,
        restricted_mean=restricted, restricted_sem=restricted_sem,
        splitting=splitting, splitting_se={k: math.sqrt(p * (1.0 - p) / n) for k, p in splitting.items()},
        censored=censored, n=n, dt=dt, seed=seed, params=params.to_dict(), geometry=geometry.describe(),
        wall_s=time.perf_counter() - start)
