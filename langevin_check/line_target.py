"""Shared state of the optical-trap models: positions, target line x = L, optional wall.

Subclasses (:mod:`langevin_check.delayed`, :mod:`langevin_check.markov`)
implement :meth:`LineTargetModel.step`; this base class provides arrival
detection (linear interpolation plus the Brownian-bridge test of
:mod:`langevin_check.first_passage`), the intensity-clipping bookkeeping and
working-set compaction of the arrays it owns.
"""

from __future__ import annotations

import numpy as np

from fpe.errors import NegativeIntensityError

from .first_passage import bridge_crossings, line_crossings, reflect_at_wall

__all__ = ["LineTargetModel"]


class LineTargetModel:
    """Particles in the plane racing towards the line x = L from (0, 0).

    Parameters
    ----------
    n : int
        Number of particles.
    dt : float
        Time step (delta).
    target : float
        Target line position L (sigma).
    rng : numpy.random.Generator
        Stream for the bridge-acceptance uniforms.
    clip : {"zero", "raise"}
        Negative intensity policy.
    x_min : float or None
        Reflecting wall (sigma), None for none.
    orientation : DiskOrientation, SphereOrientation or None
        Orientation process (None for the coarse-grained model).
    """

    def __init__(self, *, n: int, dt: float, target: float, rng: np.random.Generator,
                 clip: str, x_min: float | None, orientation=None) -> None:
        self.n = n
        self.dt = dt
        self.target = target
        self.rng = rng
        self.clip = clip
        self.x_min = x_min
        self.orientation = orientation
        self.x = np.zeros(n)
        self.y = np.zeros(n)
        self.x_old = np.zeros(n)
        self.active = np.ones(n, dtype=bool)
        self._hit = np.empty(n, dtype=bool)
        self._negative = np.empty(n, dtype=bool)
        self.steps_done = 0
        self.clipped_steps = 0
        self.breakdown_steps = 0

    # --- hooks for subclasses -------------------------------------------------
    def step_variance(self) -> float | np.ndarray:
        """sigma^2 dt of the x increment of the last step (0 without translational noise)."""
        return 0.0

    def _compact_extra(self, keep: np.ndarray) -> None:
        """Compact subclass-owned arrays."""

    # --- shared machinery -----------------------------------------------------
    def clip_intensity(self, intensity: np.ndarray) -> None:
        """Apply the clip policy to the intensity factor in place and count clipped rows."""
        np.less(intensity, 0.0, out=self._negative)
        if not self._negative.any():
            return
        self._negative &= self.active
        count = int(np.count_nonzero(self._negative))
        if count and self.clip == "raise":
            raise NegativeIntensityError(
                f"intensity factor 1 + beta*(x(t) - x(t - delta)) < 0 for {count} particle(s) "
                f"at t = {self.steps_done * self.dt:g} (clip='raise'); use clip='zero' or a "
                "smaller beta"
            )
        self.clipped_steps += count
        np.maximum(intensity, 0.0, out=intensity)

    def apply_wall(self, *, noisy: bool) -> None:
        """Reflect at x_min if a wall is configured."""
        if self.x_min is not None:
            reflect_at_wall(self.x, self.x_min, noisy=noisy)

    def arrivals(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows that reached x = L during the last step and the in-step fraction."""
        np.greater_equal(self.x, self.target, out=self._hit)
        if self._hit.any():
            rows, fraction = line_crossings(self.x_old, self.x, self.target, self.active)
        else:
            rows, fraction = np.empty(0, dtype=np.intp), np.empty(0)
        variance = self.step_variance()
        if np.any(np.asarray(variance) > 0.0):
            candidates = self.active & ~self._hit
            bridge_rows, bridge_fraction = bridge_crossings(
                self.rng, self.x_old, self.x, self.target, variance, candidates)
            if bridge_rows.size:
                rows = np.concatenate([rows, bridge_rows])
                fraction = np.concatenate([fraction, bridge_fraction])
        return rows, fraction

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (x, y) of the working set."""
        return self.x, self.y

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Orientation angle of the given rows (NaN without orientation)."""
        if self.orientation is None:
            return np.full(rows.size, np.nan)
        return self.orientation.angle(rows)

    def compact(self, keep: np.ndarray) -> None:
        """Keep only rows ``keep``; the working set shrinks to keep.size."""
        self.n = keep.size
        self.x = self.x[keep]
        self.y = self.y[keep]
        self.x_old = self.x_old[keep]
        self.active = self.active[keep]
        self._hit = np.empty(self.n, dtype=bool)
        self._negative = np.empty(self.n, dtype=bool)
        if self.orientation is not None:
            self.orientation.compact(keep)
        self._compact_extra(keep)
