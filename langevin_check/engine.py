"""The time loop shared by every dynamics: slots, refills, arrivals, censoring, compaction.

Chunks and slots
    A *chunk* is a fixed set of particles with its own random streams (see
    :mod:`langevin_check.streams`).  It runs in ``width`` working-set *slots*;
    when a particle arrives (or is censored) its slot is refilled at once with
    the chunk's next particle, in ascending slot order, so the working set stays
    full until the chunk's queue is empty and only its last tail runs narrow.
    The normals of a chunk come in blocks of shape (block, rows, width), one
    column per slot; a particle's initial orientation and its bridge uniforms are
    tied to the particle itself.  A chunk's numbers therefore depend on the
    seed, its index and the configuration only.

Groups
    One task runs a *group* of chunks side by side in one set of arrays
    (lockstep), so numpy's per-call overhead during the narrow tails is paid
    once per group instead of once per chunk.  Every chunk keeps its own slot
    segment, normal block, queue and compaction schedule, and all chunks of a
    group start at step 0, so the grouping (a scheduling decision) changes no
    number.

Per step
    arrived particles get t = (age + s) dt with the in-step fraction s reported
    by the model; particles older than t_max are censored (arrival time NaN),
    never silently dropped.  At block boundaries, a chunk whose queue is empty
    is compacted once at least 1/8 of its slots are idle.  |x| > 1e12 or a
    non-finite position of an active particle raises
    :class:`~fpe.engine.errors.BlowUpError` instead of letting a NaN into the mean.

Backends
    The numpy backend calls the model's ``step``/``hits`` on the whole working
    set every step; the numba backend calls the model's compiled kernel once
    per block (:mod:`langevin_check.kernels`), which runs the same per-particle
    physics (:mod:`langevin_check.physics`) and the same slot rules, chunk
    after chunk, and (without recording) draws each chunk's block of normals
    from the chunk's SFC64 state itself, bit for bit the numbers numpy draws.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fpe.engine.errors import BlowUpError, NegativeIntensityError

from .kernels import compiled
from .streams import restore_sfc64_states, sfc64_states

__all__ = ["BLOCK", "BLOW_UP_BOUND", "ChunkOutcome", "ChunkSpec", "SlotTable", "run_group"]

#: Positions beyond this magnitude (sigma) count as a run-away simulation.
BLOW_UP_BOUND = 1e12
#: Steps per block of normals; compaction and kernel calls happen at block boundaries.
BLOCK = 32
_CHECK_EVERY = 16
# Progress callbacks (possibly a queue to the parent process) at most this often.
_REPORT_EVERY_S = 0.5
# The block of a step whose model prepared everything it needs (see run_group); never indexed by a row.
_NO_BLOCK = np.empty((BLOCK, 0, 0))
# The streams argument of a kernel that reads numpy-drawn normals.
_NO_STATES = np.zeros((0, 4), dtype=np.uint64)
#: Kernel status codes (see langevin_check.kernels).
STATUS_OK, STATUS_BLOW_UP, STATUS_NEGATIVE = 0, 1, 2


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


@dataclass(frozen=True)
class ChunkSpec:
    """One chunk of a group: its index, particle count, slot count and streams.

    Attributes
    ----------
    index : int
        Chunk index in the run.
    size : int
        Particles in the chunk.
    width : int
        Working-set slots of the chunk (<= size).
    rng : numpy.random.Generator
        The chunk's stream for initial orientations and normals.
    key : int
        The chunk's 64-bit key of the counter-based bridge uniforms.
    """

    index: int
    size: int
    width: int
    rng: np.random.Generator
    key: int


class SlotTable:
    """Bookkeeping of a group's slots: which particle sits where, since when, and the queues.

    All attributes are numpy arrays, shared with the compiled kernels.

    Attributes
    ----------
    pid : int64 (W,)
        Group particle index in each slot (chunk offset + index in chunk).
    chunk : int64 (W,)
        Group-local chunk number of each slot.
    birth : int64 (W,)
        Step at which the slot's particle started.
    active : bool (W,)
        Slot holds a racing particle.
    next_pid, end_pid, offset : int64 (G,)
        Next particle to start, end of the chunk's particles, first particle of the chunk.
    active_count : int64 (G,)
        Active slots per chunk.
    counts : int64 (G, 3)
        Particle-steps, clipped steps, breakdown steps per chunk.
    keys : uint64 (G,)
        Bridge-uniform keys.
    arrival : float (P,)
        Arrival time of every particle of the group (NaN until arrived).
    """

    def __init__(self, specs: list[ChunkSpec]) -> None:
        sizes = np.array([s.size for s in specs], dtype=np.int64)
        widths = np.array([s.width for s in specs], dtype=np.int64)
        self.offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.end_pid = self.offset + sizes
        self.next_pid = self.offset + widths
        self.pid = np.concatenate([o + np.arange(w) for o, w in zip(self.offset, widths, strict=True)])
        self.chunk = np.repeat(np.arange(len(specs), dtype=np.int64), widths)
        self.birth = np.zeros(self.pid.size, dtype=np.int64)
        self.active = np.ones(self.pid.size, dtype=bool)
        self.active_count = widths.copy()
        self.widths = widths.copy()
        self.counts = np.zeros((len(specs), 3), dtype=np.int64)
        self.keys = np.array([s.key for s in specs], dtype=np.uint64)
        self.arrival = np.full(int(sizes.sum()), np.nan)
        self.remaining = int(sizes.sum())
        self.pending = 0  # numpy steps whose particle-steps are not yet in counts (see flush)

    def flush(self) -> None:
        """Add the particle-steps of the ``pending`` steps run since active_count last changed to counts."""
        if self.pending:
            self.counts[:, 0] += self.active_count * self.pending
            self.pending = 0

    def release(self, rows: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Free ``rows`` (ascending) after step ``step``; refill from their chunks' queues.

        Returns the refilled rows and their new particles; the other rows become idle.
        """
        self.flush()
        refilled, particles = [], []
        for row in rows.tolist():
            c = int(self.chunk[row])
            self.remaining -= 1
            if self.next_pid[c] < self.end_pid[c]:
                self.pid[row] = self.next_pid[c]
                self.next_pid[c] += 1
                self.birth[row] = step + 1
                refilled.append(row)
                particles.append(int(self.pid[row]))
            else:
                self.active[row] = False
                self.active_count[c] -= 1
        return np.array(refilled, dtype=np.intp), np.array(particles, dtype=np.int64)

    def compaction(self) -> np.ndarray | None:
        """Rows to keep if a chunk with an empty queue has >= 1/8 idle slots, else None."""
        idle = self.widths - self.active_count
        due = (self.next_pid == self.end_pid) & (self.widths > 0) & (8 * idle >= self.widths)
        if not due.any():
            return None
        keep = self.active | ~due[self.chunk]
        rows = np.flatnonzero(keep)
        for name in ("pid", "chunk", "birth", "active"):
            setattr(self, name, getattr(self, name)[rows])
        self.widths = np.bincount(self.chunk, minlength=self.widths.size).astype(np.int64)
        return rows


class _GroupNoise:
    """Each chunk's block of normals (block, rows, width) from its own stream; the group's (block, rows, W)."""

    def __init__(self, specs: list[ChunkSpec], rows: int) -> None:
        self.rngs = [s.rng for s in specs]
        self.rows = rows
        self.buffer = np.empty((0, 0, 0))
        self.scratch: dict[int, np.ndarray] = {}

    def draw(self, widths: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """(first slot, block) of every chunk with slots; a single chunk draws straight into the group block."""
        total = int(widths.sum())
        if self.buffer.shape != (BLOCK, self.rows, total):
            self.buffer = np.empty((BLOCK, self.rows, total))
        if self.rows == 0 or total == 0:
            return []
        if len(self.rngs) == 1:
            self.rngs[0].standard_normal(out=self.buffer)
            return [(0, self.buffer)]
        pieces, start = [], 0
        for c, (rng, width) in enumerate(zip(self.rngs, widths.tolist(), strict=True)):
            if width:
                # Each chunk's block has its own (block, rows, width) layout, whatever its neighbours;
                # drawn into a reused contiguous scratch array (no allocation per block).
                scratch = self.scratch.get(c)
                if scratch is None or scratch.shape[2] != width:
                    scratch = self.scratch[c] = np.empty((BLOCK, self.rows, width))
                rng.standard_normal(out=scratch)
                pieces.append((start, scratch))
            start += width
        return pieces

    def assemble(self, pieces: list[tuple[int, np.ndarray]]) -> np.ndarray:
        """The group's block of the chunks' blocks ``pieces`` (see :meth:`draw`)."""
        for start, piece in pieces:
            if piece is not self.buffer:
                self.buffer[:, :, start:start + piece.shape[2]] = piece
        return self.buffer


def _check_bounds(model, active: np.ndarray, time: float) -> None:
    for name, values in zip(("x", "y"), model.positions(), strict=True):
        # Two reductions instead of |values| <= bound over the array (a NaN fails both comparisons).
        if values.size and not (np.maximum.reduce(values) <= BLOW_UP_BOUND
                                and np.minimum.reduce(values) >= -BLOW_UP_BOUND):
            bad = ~(np.abs(values) <= BLOW_UP_BOUND) & active
            if bad.any():
                raise BlowUpError(
                    f"{name} of {int(bad.sum())} particle(s) left |{name}| <= {BLOW_UP_BOUND:g} "
                    f"or became non-finite by t = {time:g}; reduce dt or beta"
                )


def _raise_for_status(status: int, model, step: int) -> None:
    if status == STATUS_BLOW_UP:
        raise BlowUpError(f"a particle left |x|, |y| <= {BLOW_UP_BOUND:g} or became non-finite by "
                          f"t = {step * model.dt:g}; reduce dt or beta")
    if status == STATUS_NEGATIVE:
        raise NegativeIntensityError(
            f"intensity factor 1 + beta*(x(t) - x(t - delta)) < 0 at t = {step * model.dt:g} "
            "(clip='raise'); use clip='zero' or a smaller beta")


def _numpy_step(model, table: SlotTable, z: np.ndarray, step: int, max_steps: int | None,
                snapshot: Callable[[np.ndarray], None] | None) -> None:
    model.step(z, step, table)
    rows, fraction = model.hits(step, table)
    if rows.size:
        table.arrival[table.pid[rows]] = ((step - table.birth[rows]) + fraction) * model.dt
    if snapshot is not None:
        # Recorded before the slots are freed: arrived particles show NaN, censored ones their last position.
        snapshot(rows)
    if max_steps is not None and table.birth.min() <= step + 1 - max_steps:
        old = np.flatnonzero(table.active & (table.birth <= step + 1 - max_steps))
        old = np.setdiff1d(old, rows, assume_unique=True)
        rows = np.concatenate([rows, old])
    if rows.size:
        rows = np.sort(rows)
        refilled, particles = table.release(rows, step)
        if refilled.size:
            model.fresh(refilled, particles)
        if refilled.size < rows.size and hasattr(model, "park"):
            model.park(rows[~table.active[rows]])


def _kernel_streams(model, specs: list[ChunkSpec], table: SlotTable) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The chunks' SFC64 states and a scratch block, for a compiled kernel that draws its own normals.

    The kernel then draws each chunk's block itself, the numbers numpy would draw
    (:func:`langevin_check.kernels.fill_normals`), without their pass through a
    group-wide block in memory.  (None, None) if a stream is not SFC64 or the
    ziggurat tables are unavailable: the engine then draws the blocks with numpy.
    """
    if not compiled()["in_kernel_normals"]:
        return None, None
    states = sfc64_states([s.rng for s in specs])
    if states is None:
        return None, None
    return states, np.empty((BLOCK, model.noise_rows, int(table.widths.max(initial=0))))


def run_group(model, specs: list[ChunkSpec], *, t_max: float | None, backend: str = "numpy",
              record: int = 0, stride: int = 1,
              progress: Callable[[int], None] | None = None,
              on_chunk_done: Callable[[int, ChunkOutcome], None] | None = None) -> list[ChunkOutcome]:
    """Advance a group of chunks until every particle arrived or was censored.

    Parameters
    ----------
    model
        Dynamics object of :mod:`langevin_check.delayed`, ``markov`` or ``nudging``,
        sized for ``sum(s.width for s in specs)`` slots, all rows fresh.
    specs : list of ChunkSpec
        The group's chunks, in slot order.
    t_max : float or None
        Censoring age (delta); None = run until all arrived.
    backend : {"numpy", "numba"}
        Resolved backend (see :func:`langevin_check.kernels.resolve_backend`).
    record : int
        Record the trajectories of particles 0 .. record-1 (specs[0] must be chunk 0).
    stride : int
        Recording stride (steps).
    progress : callable, optional
        Called with the number of particles finished since the last call (at most every 0.5 s).
    on_chunk_done : callable, optional
        Called as ``on_chunk_done(position, outcome)`` (position in ``specs``) as soon as a chunk's
        last particle has finished, checked at every noise block, so that a checkpoint can keep
        the finished chunks of a group that is interrupted later.
    """
    dt = model.dt
    table = SlotTable(specs)
    model.fresh(np.arange(table.pid.size), table.pid.copy())
    noise = _GroupNoise(specs, model.noise_rows)
    max_steps = None if t_max is None else max(1, math.floor(t_max / dt + 1e-9))
    samples: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def snapshot(time: float, arrived: np.ndarray | None = None) -> None:
        tracked = (table.pid < record) & table.active & (table.birth == 0)
        if arrived is not None:
            tracked[arrived] = False
        rows = np.flatnonzero(tracked)
        x, y = model.positions()
        frame = np.full((3, record), np.nan)
        frame[0, table.pid[rows]] = x[rows]
        frame[1, table.pid[rows]] = y[rows]
        frame[2, table.pid[rows]] = model.angle(rows)
        samples.append((time, *frame))

    kernel = model.kernel if backend == "numba" else None
    states, scratch = _kernel_streams(model, specs, table) if kernel is not None and not record else (None, None)
    # Models may precompute per block what the normals alone determine (numpy steps only);
    # prepare(pieces, step) says whether the steps still need the group's block.
    prepare = getattr(model, "prepare", None) if kernel is None or record else None
    emitted = np.zeros(len(specs), dtype=bool)
    # The recorded chunk's trajectory is complete only at the end, so it is reported last.
    if record:
        emitted[0] = on_chunk_done is None
        snapshot(0.0)

    def emit_finished() -> None:
        finished = ~emitted & (table.next_pid == table.end_pid) & (table.active_count == 0)
        if record:
            finished[0] = False
        for c in np.flatnonzero(finished):
            emitted[c] = True
            on_chunk_done(int(c), _chunk_outcome(table, int(c), specs[c], None))

    step, reported, next_report = 0, table.remaining, time.monotonic() + _REPORT_EVERY_S
    while table.remaining:
        if step % BLOCK == 0:
            table.flush()
            if on_chunk_done is not None:
                emit_finished()
            keep = table.compaction()
            if keep is not None:
                model.compact(keep)
            if states is None:
                pieces = noise.draw(table.widths)
                # A model that took all its steps need from the chunks' blocks spares their copy into one.
                prepared = prepare is not None and prepare(pieces, step)
                block = _NO_BLOCK if prepared and kernel is None else noise.assemble(pieces)
            if progress is not None and reported != table.remaining and time.monotonic() > next_report:
                progress(reported - table.remaining)
                reported, next_report = table.remaining, time.monotonic() + _REPORT_EVERY_S
        if kernel is not None:
            # With recording, the kernel stops before each recorded step, which numpy then runs
            # (on the same arrays; the two backends agree step by step) to take the snapshot.
            # Without, it runs whole blocks, drawing their normals itself if it has the states.
            stop = (step // BLOCK + 1) * BLOCK
            if record:
                stop = min(stop, step + (stride - 1 - step % stride))
            if stop > step:
                table.flush()
                z, streams = (block[step % BLOCK:], _NO_STATES) if states is None else (scratch, states)
                step_end, status = kernel(table, z, streams, step, stop, -1 if max_steps is None else max_steps)
                _raise_for_status(status, model, step_end)
                step = step_end
                continue
        table.pending += 1  # this step's particle-steps, added to counts at the next flush
        due = record and (step + 1) % stride == 0
        _numpy_step(model, table, block[step % BLOCK], step, max_steps,
                    (lambda arrived, t=(step + 1) * dt: snapshot(t, arrived)) if due else None)
        step += 1
        if step % _CHECK_EVERY == 0:
            _check_bounds(model, table.active, step * dt)
    _check_bounds(model, table.active, step * dt)
    table.flush()
    if states is not None:
        restore_sfc64_states([s.rng for s in specs], states)
    if progress is not None and reported != table.remaining:
        progress(reported - table.remaining)
    outcomes = []
    for c, spec in enumerate(specs):
        trajectory = None
        if record and c == 0:
            trajectory = {name: np.array([s[i] for s in samples]) for i, name in enumerate(("t", "x", "y", "phi"))}
        outcome = _chunk_outcome(table, c, spec, trajectory)
        outcomes.append(outcome)
        if on_chunk_done is not None and not emitted[c]:
            on_chunk_done(c, outcome)
    return outcomes


def _chunk_outcome(table: SlotTable, c: int, spec: ChunkSpec, trajectory: dict | None) -> ChunkOutcome:
    """The finished chunk ``c``'s arrival times and step counts (copies: the table keeps running)."""
    start = int(table.offset[c])
    steps, clipped, breakdown = (int(v) for v in table.counts[c])
    return ChunkOutcome(table.arrival[start:start + spec.size].copy(), clipped, steps, breakdown, trajectory)
