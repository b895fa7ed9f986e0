"""The time loop shared by every dynamics: arrivals, censoring, compaction, recording.

A *model* (see :class:`ParticleModel`) owns the state arrays of a working set
of particles and advances them by one Euler--Maruyama step; this module owns
everything that is the same for all models:

* arrived particles are marked inactive at once (their arrival time is
  t_n + s dt with the in-step fraction s reported by the model) and the
  working set is compacted once at least 1/8 of it is inactive, so the cost
  per step falls as particles arrive while compaction (O(history * n)) stays
  rare;
* the run stops at ``t_max`` and the particles still racing are censored
  (arrival time NaN), never silently dropped;
* positions are checked every few steps; |x| > 1e12 or a non-finite value of an
  active particle raises :class:`~fpe.errors.BlowUpError` instead of letting a
  NaN into the mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fpe.errors import BlowUpError

__all__ = ["BLOW_UP_BOUND", "ChunkOutcome", "ParticleModel", "run_particles"]

#: Positions beyond this magnitude (sigma) count as a run-away simulation.
BLOW_UP_BOUND = 1e12
_CHECK_EVERY = 16
_UNLIMITED_STEPS = 10**12


class ParticleModel(Protocol):
    """What :func:`run_particles` needs from a dynamics implementation."""

    active: np.ndarray
    clipped_steps: int
    breakdown_steps: int

    def step(self) -> None:
        """Advance every row by one time step."""

    def arrivals(self) -> tuple[np.ndarray, np.ndarray]:
        """Active rows that reached the target during the last step, with fraction s."""

    def compact(self, keep: np.ndarray) -> None:
        """Keep only rows ``keep`` in every state array."""

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Current x and y arrays of the working set."""

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Orientation angle (rad) of the given rows."""


@dataclass
class ChunkOutcome:
    """Raw result of one chunk.

    Attributes
    ----------
    arrival_times : ndarray, shape (n,)
        First-passage time of each particle (delta); NaN if censored at t_max.
    clipped_steps : int
        Active particle-steps at which the intensity factor was negative (clipped).
    particle_steps : int
        Active particle-steps simulated.
    breakdown_steps : int
        Active particle-steps at which the self-consistent closure had no real root.
    trajectory : dict or None
        ``{"t": (k,), "x": (k, r), "y": (k, r), "phi": (k, r)}`` for the first r
        particles, NaN after their arrival.
    """

    arrival_times: np.ndarray
    clipped_steps: int
    particle_steps: int
    breakdown_steps: int
    trajectory: dict[str, np.ndarray] | None


def _check_bounds(model: ParticleModel, time: float) -> None:
    for name, values in zip(("x", "y"), model.positions(), strict=True):
        if not np.all(np.abs(values) <= BLOW_UP_BOUND):
            bad = ~(np.abs(values) <= BLOW_UP_BOUND) & model.active
            if bad.any():
                raise BlowUpError(
                    f"{name} of {int(bad.sum())} particle(s) left |{name}| <= {BLOW_UP_BOUND:g} "
                    f"or became non-finite by t = {time:g}; reduce dt or beta, or use "
                    "clip='zero' for the intensity"
                )


def run_particles(model: ParticleModel, *, n: int, dt: float, t_max: float | None,
                  record: int = 0, stride: int = 1) -> ChunkOutcome:
    """Advance ``model`` until every particle arrived or t_max, collecting arrival times.

    Parameters
    ----------
    model : ParticleModel
        Initialised working set of ``n`` particles.
    n : int
        Number of particles.
    dt : float
        Time step (delta).
    t_max : float or None
        Censoring time (delta); None = run until all arrived.
    record : int
        Record the trajectories of particles 0 .. record-1.
    stride : int
        Record every ``stride`` steps.
    """
    ids = np.arange(n)
    arrival = np.full(n, np.nan)
    remaining = n
    particle_steps = 0
    max_steps = _UNLIMITED_STEPS if t_max is None else math.floor(t_max / dt + 1e-9)
    samples: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def snapshot(time: float) -> None:
        rows = np.flatnonzero((ids < record) & model.active)
        x, y = model.positions()
        frame = np.full((3, record), np.nan)
        frame[0, ids[rows]] = x[rows]
        frame[1, ids[rows]] = y[rows]
        frame[2, ids[rows]] = model.angle(rows)
        samples.append((time, *frame))

    if record:
        snapshot(0.0)
    step = 0
    while remaining and step < max_steps:
        model.step()
        particle_steps += remaining
        rows, fraction = model.arrivals()
        if rows.size:
            arrival[ids[rows]] = (step + fraction) * dt
            model.active[rows] = False
            remaining -= rows.size
        step += 1
        if record and step % stride == 0:
            snapshot(step * dt)
        if step % _CHECK_EVERY == 0:
            _check_bounds(model, step * dt)
        inactive = ids.size - remaining
        if remaining and 8 * inactive >= ids.size:
            keep = np.flatnonzero(model.active)
            model.compact(keep)
            ids = ids[keep]
    _check_bounds(model, step * dt)
    trajectory = None
    if record:
        trajectory = {
            "t": np.array([s[0] for s in samples]),
            "x": np.array([s[1] for s in samples]),
            "y": np.array([s[2] for s in samples]),
            "phi": np.array([s[3] for s in samples]),
        }
    return ChunkOutcome(arrival, int(model.clipped_steps), int(particle_steps),
                        int(model.breakdown_steps), trajectory)
