"""Shared state of the optical-trap models: positions, target line x = L, optional wall.

Subclasses (:mod:`langevin_check.delayed`, :mod:`langevin_check.markov`)
implement :meth:`LineTargetModel.step`; this base class provides arrival
detection (linear interpolation plus the Brownian-bridge test, formulas in
:mod:`langevin_check.physics`), the intensity-clipping bookkeeping, fresh
particles for refilled slots and working-set compaction of the arrays it owns.
"""

from __future__ import annotations

import numpy as np

from fpe.engine.errors import NegativeIntensityError

from .physics import BRIDGE_REACH, bridge_probability, bridge_uniform, line_fraction, wall_mirror

__all__ = ["LineTargetModel"]

_NO_ROWS = np.zeros(0, dtype=np.intp)
_NO_FRACTION = np.zeros(0)
_FMAX = np.fmax.reduce


class LineTargetModel:
    """Particles in the plane racing towards the line x = L from (0, 0).

    Parameters
    ----------
    width : int
        Working-set slots.
    dt : float
        Time step (delta).
    target : float
        Target line position L (sigma).
    clip : {"zero", "raise"}
        Negative intensity policy.
    x_min : float or None
        Reflecting wall (sigma), None for none.
    orientation : DiskOrientation, SphereOrientation or None
        Orientation process (None for the coarse-grained model).
    initial : ndarray, shape (k, P) or None
        Initial orientation of every particle of the group (see
        :func:`langevin_check.orientation.initial_orientations`).
    """

    def __init__(self, *, width: int, dt: float, target: float, clip: str, x_min: float | None,
                 orientation=None, initial: np.ndarray | None = None) -> None:
        self.dt = dt
        self.target = target
        self.clip = clip
        self.x_min = x_min
        self.orientation = orientation
        self.initial = initial
        self.x = np.zeros(width)
        self.y = np.zeros(width)
        self.x_old = np.zeros(width)
        self.variance: float | np.ndarray = 0.0
        self.kernel = None
        self._reach: tuple[float, float, float] | None = None  # (scalar variance, as float, reach of the bridge test)
        # The wall as a 0-d array (a numpy call converts a Python float anew each time).
        self._wall = None if x_min is None else np.array(float(x_min))
        self._negative = np.empty(0, dtype=bool)  # scratch mask of clip_intensity

    # --- hooks for subclasses -------------------------------------------------
    def _fresh_extra(self, rows: np.ndarray) -> None:
        """Reset subclass-owned state of refilled rows."""

    def _compact_extra(self, keep: np.ndarray) -> None:
        """Compact subclass-owned arrays."""

    # --- shared machinery -----------------------------------------------------
    def fresh(self, rows: np.ndarray, particles: np.ndarray) -> None:
        """Start group particles ``particles`` at (0, 0) in slots ``rows``."""
        self.x[rows] = 0.0
        self.y[rows] = 0.0
        if self.orientation is not None:
            self.orientation.fresh(rows, self.initial[:, particles])
        self._fresh_extra(rows)

    def clip_intensity(self, intensity: np.ndarray, table, out: np.ndarray | None = None) -> np.ndarray:
        """Apply the clip policy to the intensity factor, counting clipped active rows per chunk.

        Only the (few) negative rows are touched: they are set to 0, the values of
        max(I, 0); the other rows, NaN included, keep their value.
        """
        if self._negative.shape != intensity.shape:
            self._negative = np.empty(intensity.shape, dtype=bool)
        negative = np.less(intensity, 0.0, out=self._negative).nonzero()[0]
        if negative.size:
            clipped = negative[table.active[negative]]
            if clipped.size and self.clip == "raise":
                raise NegativeIntensityError(
                    f"intensity factor 1 + beta*(x(t) - x(t - delta)) < 0 for {clipped.size} particle(s) "
                    "(clip='raise'); use clip='zero' or a smaller beta"
                )
            if clipped.size == 1:  # the usual case: one particle, one chunk
                table.counts[table.chunk[clipped[0]], 1] += 1
            elif clipped.size:
                table.counts[:, 1] += np.bincount(table.chunk[clipped], minlength=table.counts.shape[0])
        if out is None:
            out = intensity.copy()
        elif out is not intensity:
            np.copyto(out, intensity)
        out[negative] = 0.0
        return out

    def prepare(self, pieces: list[tuple[int, np.ndarray]], step: int) -> bool:
        """Hook: precompute from the normals of steps ``step`` .. (numpy backend).

        ``pieces`` holds (first slot, block of shape (steps, rows, width)) of every chunk
        with slots.  Returns True if the steps then need no block of normals.
        """
        return False

    def park(self, rows: np.ndarray) -> None:
        """Put idle rows (no particle left to start) back at the origin.

        An idle row is never read (every test is masked by ``active``), but it keeps
        being stepped until compaction; parked at x = 0 it stays clear of the target,
        so the cheap ``x.max()`` test of :meth:`hits` keeps ruling out arrivals.
        """
        self.x[rows] = 0.0
        self.y[rows] = 0.0
        self._fresh_extra(rows)

    def apply_wall(self, *, noisy: bool) -> None:
        """Reflect at x_min if a wall is configured (the mirror only when some x < x_min)."""
        if self.x_min is None:
            return
        if not noisy:  # wall_stop, in place (one call; cheaper than testing whether it is needed)
            np.maximum(self.x, self._wall, out=self.x)
        elif np.minimum.reduce(self.x) < self.x_min:  # in place: x may be a view (see DelayedTrap)
            self.x[...] = wall_mirror(self.x, self.x_min)

    def hits(self, step: int, table) -> tuple[np.ndarray, np.ndarray]:
        """Active rows that reached x = L during step ``step`` and the in-step fraction."""
        x, variance, cached = self.x, self.variance, self._reach
        if cached is not None and cached[0] is variance:  # a scalar variance's reach, cached (the usual step)
            if not _FMAX(x) >= cached[2]:  # nobody near the line (fmax skips NaN rows)
                return _NO_ROWS, _NO_FRACTION
        x_old, target = self.x_old, self.target
        if isinstance(variance, np.ndarray):
            largest = float(variance.max()) if variance.size else 0.0
            reach = target - BRIDGE_REACH * np.sqrt(largest) if largest > 0.0 else target
        else:
            largest = float(variance)
            reach = target - BRIDGE_REACH * np.sqrt(largest) if largest > 0.0 else target
            self._reach = (variance, largest, reach)
        if not _FMAX(x) >= reach:
            return _NO_ROWS, _NO_FRACTION
        rows = np.flatnonzero(x >= target)
        rows = rows[table.active[rows]]
        fraction = line_fraction(x_old[rows], x[rows], target)
        if largest > 0.0:
            near = np.flatnonzero(x > target - BRIDGE_REACH * np.sqrt(largest))
            var = np.broadcast_to(np.asarray(variance), x.shape)[near]
            reach = target - BRIDGE_REACH * np.sqrt(var)
            near_ok = table.active[near] & (x[near] < target) & (var > 0.0) & (x[near] > reach) & (x_old[near] > reach)
            near, var = near[near_ok], var[near_ok]
            if near.size:
                chunk = table.chunk[near]
                particle = (table.pid[near] - table.offset[chunk]).astype(np.uint64)
                age = (step - table.birth[near]).astype(np.uint64)
                u = bridge_uniform(table.keys[chunk], particle, age)
                bridged = near[u < bridge_probability(x_old[near], x[near], target, var)]
                rows = np.concatenate([rows, bridged])
                fraction = np.concatenate([fraction, np.full(bridged.size, 0.5)])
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
        self.x = self.x[keep]
        self.y = self.y[keep]
        self.x_old = self.x_old[keep]
        if isinstance(self.variance, np.ndarray):
            self.variance = self.variance[keep]
        if self.orientation is not None:
            self.orientation.compact(keep)
        self._compact_extra(keep)
