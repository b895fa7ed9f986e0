"""The result record of a Monte Carlo first-passage run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fpe.engine.io import to_jsonable
from fpe.engine.results import Provenance, ResultBase

__all__ = ["MonteCarloResult", "Trajectories"]


@dataclass(frozen=True)
class Trajectories:
    """Recorded trajectories of a few particles (for trajectory figures).

    Attributes
    ----------
    t : ndarray, shape (k,)
        Recording times (delta), every ``stride`` steps from t = 0.
    x, y : ndarray, shape (k, r)
        Positions (sigma) of particles 0 .. r-1; NaN after a particle arrived.
    phi : ndarray, shape (k, r)
        Orientation angle (rad; unwrapped phi in 2d, azimuth of e in 3d, NaN
        for the coarse-grained model).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray


@dataclass(frozen=True)
class MonteCarloResult(ResultBase):
    """First-passage statistics of one Monte Carlo run.

    ``status`` is 0 when ``mfpt`` is an estimate of the mean first-passage time (no
    censoring, or a tail extrapolation from a run in which at least half the particles
    arrived) and 1 when the run has no MFPT (more than half censored at t_max: only the
    restricted mean E[min(T, t_max)], a lower bound, is known); ``message`` says which.

    Attributes
    ----------
    times : ndarray
        Arrival times (delta) of the particles that arrived, in particle order.
    n : int
        Number of simulated particles.
    arrived : int
        Number that reached the target before t_max.
    censored : int
        Number still racing at t_max (n - arrived).
    arrived_fraction, censored_fraction : float
        arrived / n and censored / n.
    mfpt : float
        Mean first-passage time (delta).  Without censoring the sample mean;
        with censoring the tail-extrapolated estimate (see ``mfpt_method``),
        NaN when that is unavailable (more than half the particles censored:
        :func:`~langevin_check.statistics.censored_mean`).
    sem : float
        Standard error of ``mfpt`` (delta).
    mfpt_method : str
        ``"sample mean"``, ``"restricted mean + exponential tail (extrapolated)"``
        or ``"unavailable (see restricted_mean)"``.
    mfpt_arrived : float
        Mean over the arrived particles only (delta), biased low under censoring.
    restricted_mean, restricted_sem : float
        E[min(T, t_max)] and its SE (delta); a strict lower bound of the MFPT.
    t_max : float or None
        Censoring time (delta).
    clipped_fraction : float
        Fraction of active particle-steps at which the intensity factor was
        negative and clipped to zero (always 0 under ``clip="raise"``).
    breakdown_fraction : float
        Fraction of particle-steps at which the self-consistent closure had no
        real root (0 for other dynamics).
    particle_steps : int
        Active particle-steps simulated (work done).
    wall_s : float
        Wall-clock time of the run (s), including chunks loaded from checkpoints.
    seed : int
        Root seed.
    dt : float
        Time step (delta).
    dynamics : str
        Dynamics name.
    orientation : str or None
        Heading used by the nudging controller.
    clip : str
        Intensity policy.
    x_min : float or None
        Reflecting wall (sigma).
    params : dict
        ``params.to_dict()`` of the physical parameters.
    n_chunks, chunks_computed, chunks_loaded : int
        Chunk bookkeeping; computed + loaded = n_chunks.
    config_hash : str
        Fingerprint of the configuration (ties checkpoints to the run).
    version : str
        Package version.
    backend : str
        ``"numpy"`` or ``"numba"``: the backend that ran the time loop.
    trajectories : Trajectories or None
        Recorded trajectories (``record`` > 0).
    """

    times: np.ndarray
    n: int
    arrived: int
    censored: int
    arrived_fraction: float
    censored_fraction: float
    mfpt: float
    sem: float
    mfpt_method: str
    mfpt_arrived: float
    restricted_mean: float
    restricted_sem: float
    t_max: float | None
    clipped_fraction: float
    breakdown_fraction: float
    particle_steps: int
    wall_s: float
    seed: int
    dt: float
    dynamics: str
    orientation: str | None
    clip: str
    x_min: float | None
    params: dict[str, Any]
    n_chunks: int
    chunks_computed: int
    chunks_loaded: int
    config_hash: str
    version: str
    backend: str = "numpy"
    trajectories: Trajectories | None = field(default=None, repr=False)

    @property
    def status(self) -> int:
        """0 if ``mfpt`` estimates the MFPT, 1 if the run has none (see the class docstring)."""
        return 0 if math.isfinite(self.mfpt) else 1

    @property
    def message(self) -> str:
        """What ``mfpt`` is, and why it is missing when it is."""
        if self.censored == 0:
            return f"sample mean of all {self.n} arrival times"
        tail = (f"{self.censored} of {self.n} particles ({self.censored_fraction:.0%}) still racing at "
                f"t_max = {self.t_max:g}")
        if math.isfinite(self.mfpt):
            return f"{tail}; mfpt = {self.mfpt_method}"
        return (f"no MFPT: {tail}; only the restricted mean E[min(T, t_max)] = {self.restricted_mean:.6g} "
                f"+- {self.restricted_sem:.2g} (a lower bound of the MFPT) is known -- raise --t-max")

    @property
    def provenance(self) -> Provenance:
        """Parameters, time-stepping settings, version and seed of the run."""
        scheme = {"dynamics": self.dynamics, "orientation": self.orientation, "clip": self.clip, "dt": self.dt,
                  "n": self.n, "t_max": self.t_max, "x_min": self.x_min, "backend": self.backend,
                  "n_chunks": self.n_chunks, "config_hash": self.config_hash}
        return Provenance(parameters=dict(self.params), grid={}, scheme=scheme, version=self.version,
                          seed=self.seed)

    def to_dict(self) -> dict[str, Any]:
        """Same as :meth:`summary` (the name used before the result protocol)."""
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (the keys of ``fpe mc --json``; no arrays; non-finite numbers become null)."""
        floats = ("mfpt", "sem", "mfpt_arrived", "restricted_mean", "restricted_sem",
                  "arrived_fraction", "censored_fraction", "clipped_fraction",
                  "breakdown_fraction", "wall_s", "dt")
        record: dict[str, Any] = {**self._protocol_keys(), **{name: float(getattr(self, name)) for name in floats}}
        for name in ("n", "arrived", "censored", "particle_steps", "seed", "n_chunks",
                     "chunks_computed", "chunks_loaded"):
            record[name] = int(getattr(self, name))
        for name in ("mfpt_method", "dynamics", "orientation", "clip", "config_hash", "version", "backend"):
            record[name] = getattr(self, name)
        record["t_max"] = None if self.t_max is None else float(self.t_max)
        record["x_min"] = None if self.x_min is None else float(self.x_min)
        record["params"] = dict(self.params)
        return to_jsonable(record)
