"""Public entry points: chunked, reproducible, resumable first-passage Monte Carlo.

The n particles are split into fixed chunks of ``chunk_size`` (the chunk count
depends only on n).  Chunk i uses its own random stream (see
:mod:`langevin_check.streams`), so the result is bit-identical whatever the
number of workers or the order in which chunks finish.  Chunks run on any
:class:`concurrent.futures.Executor`: in-process by default, a spawn-context
:class:`~concurrent.futures.ProcessPoolExecutor` for ``workers > 1``.  With a
``checkpoint_dir`` each finished chunk is saved atomically by the process that
computed it, and a rerun loads the chunks already there.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from pathlib import Path
from queue import Empty, SimpleQueue
from typing import Any

import numpy as np

from fpe import __version__
from fpe.engine.checks import require_positive_int
from fpe.engine.errors import ParameterError
from fpe.engine.processes import ignore_sigint, terminate_pool, workers_ignore_sigint

from .checkpoint import load_chunk, save_chunk
from .config import CLOSURE_OF_DYNAMICS, DEFAULT_CHUNK_SIZE, SimulationConfig, make_config
from .delayed import DelayedTrap
from .engine import ChunkOutcome, ChunkSpec, run_group
from .kernels import resolve_backend
from .markov import ClosureTrap, CoarseGrainedTrap
from .nudging import NudgedParticles
from .orientation import initial_orientations
from .progress import open_bar
from .result import MonteCarloResult, Trajectories
from .statistics import WeakOrderEstimate, censored_mean, mean_and_sem, weak_order
from .streams import chunk_generator, chunk_key

__all__ = ["default_workers", "dt_convergence", "record_trajectories", "simulate_first_passage"]

# A group's arrays (history m x slots, positions, a block of normals) stay within a few tens of MB.
_MAX_GROUP_SLOTS = 16384
# With a checkpoint, a run is split into at least this many groups (when it has that many chunks).
_CHECKPOINT_GROUPS = 8
#: Dynamics with a compiled kernel (langevin_check.kernels); the others run on numpy.
COMPILED_DYNAMICS = ("delayed", "coarse-grained", "nudging")
#: Refuse more worker processes than this many per usable core.
MAX_WORKERS_PER_CORE = 4


def default_workers() -> int:
    """The number of CPU cores this process may use (sched_getaffinity, else os.cpu_count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _initial_orientations(config: SimulationConfig, specs: list[ChunkSpec]) -> np.ndarray | None:
    if config.dynamics == "coarse-grained":
        return None
    rotation = "2d" if config.dynamics == "nudging" else config.params.rotation
    # Drawn first from each chunk's stream, one per particle, before any normal.
    return np.concatenate([initial_orientations(s.rng, s.size, rotation, config.phi0) for s in specs],
                          axis=1)


def _build_model(config: SimulationConfig, width: int, initial: np.ndarray | None):
    p, common = config.params, {"width": width, "dt": config.dt}
    if config.dynamics == "delayed":
        return DelayedTrap(p, clip=config.clip, x_min=config.x_min, initial=initial, **common)
    if config.dynamics in CLOSURE_OF_DYNAMICS:
        return ClosureTrap(p, closure=CLOSURE_OF_DYNAMICS[config.dynamics], clip=config.clip,
                           x_min=config.x_min, initial=initial, **common)
    if config.dynamics == "coarse-grained":
        return CoarseGrainedTrap(p, clip=config.clip, x_min=config.x_min, **common)
    return NudgedParticles(p, orientation=config.orientation, initial=initial, **common)


def compute_group(config: SimulationConfig, indices: list[int], checkpoint_dir: str | None = None,
                  backend: str = "numpy", progress=None) -> dict[int, ChunkOutcome]:
    """Simulate chunks ``indices`` of ``config`` side by side (top-level, hence picklable for process pools).

    Each chunk's numbers depend only on the configuration and its index, not on
    which chunks share the group (see :mod:`langevin_check.engine`).  Each chunk is
    saved to ``checkpoint_dir`` (if given) as soon as its last particle has finished,
    so an interrupted group keeps its finished chunks.
    ``progress`` is a callable or a queue (``put``) receiving finished-particle counts.
    """
    specs = [ChunkSpec(index=i, size=config.chunk_bounds(i)[1], width=config.chunk_width(i),
                       rng=chunk_generator(config.seed, i), key=chunk_key(config.seed, i)) for i in indices]
    record = config.record if indices[0] == 0 else 0
    report = getattr(progress, "put", progress)
    # Run-away states are detected explicitly (BlowUpError) from the positions;
    # the intermediate inf/NaN arithmetic of such a state must not pre-empt that.
    with np.errstate(over="ignore", invalid="ignore", under="ignore", divide="ignore"):
        initial = _initial_orientations(config, specs)
        model = _build_model(config, sum(s.width for s in specs), initial)
        if backend == "numba":
            model.kernel = model.numba_kernel()
        save = None
        if checkpoint_dir is not None:
            fingerprint = config.fingerprint()

            def save(position: int, outcome: ChunkOutcome) -> None:
                save_chunk(checkpoint_dir, indices[position], outcome, fingerprint)

        outcomes = run_group(model, specs, t_max=config.t_max, record=record, stride=config.stride,
                             backend=backend, progress=report, on_chunk_done=save)
    return dict(zip(indices, outcomes, strict=True))


def _groups(config: SimulationConfig, indices: list[int], workers: int, *,
            checkpointing: bool = False) -> list[list[int]]:
    """Split chunk indices into contiguous groups: about one per worker, at most _MAX_GROUP_SLOTS slots each.

    The chunks of a group run side by side and so finish together, near the group's end.  With a
    checkpoint, groups hold at most 1/_CHECKPOINT_GROUPS of the chunks, so that an interrupted run
    has saved most of its finished work (at the price of more narrow group tails).
    """
    if not indices:
        return []
    per_group = max(1, _MAX_GROUP_SLOTS // max(1, config.slots))
    size = min(per_group, -(-len(indices) // workers))
    if checkpointing:
        size = min(size, max(1, -(-len(indices) // _CHECKPOINT_GROUPS)))
    groups = [indices[i:i + size] for i in range(0, len(indices), size)]
    return groups


def _run_chunks(config: SimulationConfig, indices: list[int], *, workers: int,
                executor: Executor | None, checkpoint_dir: str | None, backend: str,
                progress) -> dict[int, ChunkOutcome]:
    groups = _groups(config, indices, 1 if executor is None and workers == 1 else workers,
                     checkpointing=checkpoint_dir is not None)
    if not groups:
        return {}
    results: dict[int, ChunkOutcome] = {}
    if executor is None and (workers == 1 or len(groups) == 1):
        # One group: a worker process would only add its start-up (imports, kernel loading).
        for group in groups:
            results.update(compute_group(config, group, checkpoint_dir, backend, progress))
        return results
    owned = executor is None
    context = multiprocessing.get_context("spawn")
    if owned:
        # Ctrl-C reaches every worker of the terminal's process group: they leave it to this driver.
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=ignore_sigint)
    manager = queue = None
    try:  # from the manager's start on, so that a SIGTERM during start-up stops the workers too
        if progress is not None and isinstance(executor, ProcessPoolExecutor):
            # Worker processes report through a manager queue; threads share the caller's memory
            # (and a manager process would need a __main__ guard in the user's script).
            with workers_ignore_sigint():
                manager = context.Manager()
            queue = manager.Queue()
        elif progress is not None:
            queue = SimpleQueue()
        with workers_ignore_sigint():  # the workers start here; Ctrl-C is the driver's
            futures = [executor.submit(compute_group, config, group, checkpoint_dir, backend, queue)
                       for group in groups]
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            _drain(queue, progress)
            for future in done:
                results.update(future.result())
        _drain(queue, progress)
        return results
    except BaseException:
        if owned:  # Ctrl-C / SIGTERM: stop the running groups too (their finished chunks are saved)
            terminate_pool(executor)
        raise
    finally:
        if owned:
            executor.shutdown(cancel_futures=True)
        if manager is not None:
            manager.shutdown()


def _drain(queue, progress) -> None:
    if queue is None:
        return
    while True:
        try:
            progress(queue.get_nowait())
        except Empty:
            return


def _summarise(config: SimulationConfig, outcomes: list[ChunkOutcome], *, computed: int,
               wall_s: float, backend: str) -> MonteCarloResult:
    arrival = np.concatenate([o.arrival_times for o in outcomes])
    arrived_mask = ~np.isnan(arrival)
    times = arrival[arrived_mask]
    n, arrived = arrival.size, int(arrived_mask.sum())
    censored = n - arrived
    steps = sum(o.particle_steps for o in outcomes)
    clipped = sum(o.clipped_steps for o in outcomes)
    breakdown = sum(o.breakdown_steps for o in outcomes)
    mfpt_arrived = float(times.mean()) if arrived else math.nan
    if censored == 0:
        mfpt, sem = mean_and_sem(times)
        method, restricted, restricted_sem = "sample mean", mfpt, sem
    else:
        summary = censored_mean(times, censored=censored, t_max=config.t_max)
        mfpt, sem = summary.extrapolated_mean, summary.extrapolated_sem
        restricted, restricted_sem = summary.restricted_mean, summary.restricted_sem
        method = ("restricted mean + exponential tail (extrapolated)" if math.isfinite(mfpt)
                  else "unavailable (see restricted_mean)")
    trajectory = outcomes[0].trajectory
    params = config.params.to_dict()
    if "x_min" in params:
        # config.params carries the wall the run used (make_config); only NO_WALL leaves x_min there unused.
        params["x_min"] = config.x_min
    return MonteCarloResult(
        times=times, n=n, arrived=arrived, censored=censored,
        arrived_fraction=arrived / n, censored_fraction=censored / n,
        mfpt=mfpt, sem=sem, mfpt_method=method, mfpt_arrived=mfpt_arrived,
        restricted_mean=restricted, restricted_sem=restricted_sem, t_max=config.t_max,
        clipped_fraction=clipped / steps if steps else 0.0,
        breakdown_fraction=breakdown / steps if steps else 0.0,
        particle_steps=steps, wall_s=wall_s, seed=config.seed, dt=config.dt,
        dynamics=config.dynamics, orientation=config.orientation, clip=config.clip,
        x_min=config.x_min, params=params, n_chunks=config.n_chunks,
        chunks_computed=computed, chunks_loaded=config.n_chunks - computed,
        config_hash=config.fingerprint(), version=__version__, backend=backend,
        trajectories=None if trajectory is None else Trajectories(**trajectory),
    )


def _stored_chunks(config: SimulationConfig, directory: str) -> dict[int, ChunkOutcome]:
    """The chunks of ``config`` already saved in the checkpoint folder ``directory`` (created if missing)."""
    if Path(directory).exists() and not Path(directory).is_dir():
        raise ParameterError("checkpoint_dir", directory, "a directory (new or existing)",
                             "it exists and is a file")
    Path(directory).mkdir(parents=True, exist_ok=True)
    fingerprint = config.fingerprint()
    outcomes = {}
    for index in range(config.n_chunks):
        stored = load_chunk(directory, index, fingerprint)
        if stored is not None:
            outcomes[index] = stored
    return outcomes


def simulate_first_passage(
    params: Any,
    *,
    dynamics: str,
    orientation: str | None = None,
    clip: str = "zero",
    n: int,
    dt: float,
    seed: int,
    t_max: float | None = None,
    x_min: float | None = None,
    workers: int = 1,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    slots: int | None = None,
    backend: str = "auto",
    progress: Callable[[int], Any] | None = None,
    checkpoint_dir: str | Path | None = None,
    phi0: float | None = None,
    record: int = 0,
    stride: int = 1,
    executor: Executor | None = None,
) -> MonteCarloResult:
    r"""Monte Carlo first-passage times of the paper's models (Euler--Maruyama).

    Parameters
    ----------
    params : OpticalTrapParameters or PhotonNudgingParameters
        Physical parameters (units sigma and delta).
    dynamics : {"delayed", "linear", "self-consistent", "coarse-grained", "nudging"}
        ``"delayed"``: eqs. ``bl`` (rotation "2d") / ``bio1`` ("3d"),
        :math:`\dot x = I (v_0 e_x - \eta_0 \Delta x) + \sqrt{2D_T}\xi_x`,
        :math:`I = 1 + \beta \Delta x`, :math:`\Delta x = x(t) - x(t-\delta)`.
        ``"linear"`` (eq. ``fl``; the old name ``"small-delay"`` is accepted, deprecated),
        ``"self-consistent"``, ``"coarse-grained"`` (eq. ``flf``) and ``"nudging"``
        with ``orientation="true"`` (eqs. ``velot``/``1p``, target disk at (L, 0)): the
        Markov models of :mod:`fpe.models.dynamics`, the same SDEs the Fokker--Planck
        solves are derived from.
    orientation : {"estimated", "true"}, optional
        Nudging only: heading p = r(t) - r(t - delta) (default) or the true e.
    clip : {"zero", "raise"}
        Negative intensity factor: clip at 0 (counted in ``clipped_fraction``) or
        raise :class:`~fpe.engine.errors.NegativeIntensityError`.
    n : int
        Number of particles.
    dt : float
        Time step (delta); delay/dt must be an integer for history-based dynamics.
    seed : int
        Root seed; the result depends on it (and the configuration) only.
    t_max : float, optional
        Censoring time (delta).  ``None`` runs until every particle arrived; a
        run whose MFPT is infinite (trap at beta = 0 without a wall, nudging at
        f0 = 0 without an outer circle) is refused without ``t_max``.
    x_min : float, optional
        Reflecting wall x = x_min < 0 (sigma) of the trap dynamics.  ``None``
        (default): the model's ``params.x_min``, the wall of the Fokker--Planck
        solves, so both solve the same problem; ``langevin_check.NO_WALL``: no wall.
    workers : int
        Processes for the chunks (1 = in-process).  Results do not depend on it;
        :func:`default_workers` gives the number of usable cores.
    chunk_size : int
        Particles per chunk; part of the configuration (changes the streams).
    slots : int, optional
        Working-set slots per chunk (default ``chunk_size``); part of the
        configuration.  With fewer slots than particles, arrived particles'
        slots are refilled from the chunk's queue.
    backend : {"auto", "numpy", "numba"}
        ``"numba"``: compiled kernels (optional extra ``fpe-arrival[fast]``);
        ``"auto"`` uses them when numba is installed and the dynamics has one
        (all but the Markov closures), else numpy.  Both run the same formulas
        (:mod:`langevin_check.physics`) in the same order and agree to round-off
        (see docs/langevin_check.md); with ``record``, the recorded steps run on numpy, the others compiled.
    progress : callable, optional
        Called with the number of particles finished since the last call
        (roughly every block of 32 steps per worker).  Without it, a tqdm bar
        is shown inside :func:`langevin_check.progress.progress_bars`.
    checkpoint_dir : str or Path, optional
        Directory for atomic per-chunk files; a rerun resumes from it.
    phi0 : float, optional
        Initial orientation angle (rad); ``None`` = uniform on the circle/sphere.
    record : int
        Record trajectories of the first ``record`` particles (of chunk 0).
    stride : int
        Recording stride (steps).
    executor : concurrent.futures.Executor, optional
        Run chunks on this executor instead (``workers`` is then ignored).

    Returns
    -------
    MonteCarloResult
    """
    config = make_config(params, dynamics=dynamics, orientation=orientation, clip=clip, n=n,
                         dt=dt, seed=seed, t_max=t_max, x_min=x_min, chunk_size=chunk_size,
                         slots=slots, phi0=phi0, record=record, stride=stride)
    workers = require_positive_int("workers", workers)
    if workers > MAX_WORKERS_PER_CORE * default_workers():
        raise ParameterError("workers", workers, f"<= {MAX_WORKERS_PER_CORE} x the {default_workers()} usable cores",
                             "more processes than cores only add start-up and memory; the results do not "
                             "depend on the worker count")
    backend = resolve_backend(backend, dynamics_supported=dynamics in COMPILED_DYNAMICS)
    start = time.perf_counter()
    directory = None if checkpoint_dir is None else str(checkpoint_dir)
    outcomes = {} if directory is None else _stored_chunks(config, directory)
    missing = [i for i in range(config.n_chunks) if i not in outcomes]
    close = None
    if progress is None:
        todo = sum(config.chunk_bounds(i)[1] for i in missing)
        progress, close = open_bar(todo, f"MC {dynamics}")
    try:
        outcomes.update(_run_chunks(config, missing, workers=workers, executor=executor,
                                    checkpoint_dir=directory, backend=backend, progress=progress))
    finally:
        if close is not None:
            close()
    ordered = [outcomes[i] for i in range(config.n_chunks)]
    return _summarise(config, ordered, computed=len(missing),
                      wall_s=time.perf_counter() - start, backend=backend)


def record_trajectories(params: Any, *, dynamics: str, record: int, stride: int, dt: float,
                        seed: int, t_max: float | None = None, **options: Any) -> Trajectories:
    """Trajectories of ``record`` particles every ``stride`` steps (see simulate_first_passage)."""
    result = simulate_first_passage(params, dynamics=dynamics, n=record, dt=dt, seed=seed,
                                    t_max=t_max, record=record, stride=stride, **options)
    return result.trajectories


def dt_convergence(params: Any, *, dynamics: str, dt: float, n: int, seed: int,
                   assumed_order: float | None = None, **options: Any) -> WeakOrderEstimate:
    """MFPT at dt, dt/2, dt/4 (independent seeds seed, seed+1, seed+2) and its weak order.

    delay/dt integral implies delay/(dt/2) and delay/(dt/4) integral, so the
    history buffers stay exact at every level.  See :func:`statistics.weak_order`.
    """
    dts = (dt, dt / 2.0, dt / 4.0)
    runs = [simulate_first_passage(params, dynamics=dynamics, n=n, dt=h, seed=seed + k, **options)
            for k, h in enumerate(dts)]
    return weak_order(dts, [r.mfpt for r in runs], [r.sem for r in runs],
                      assumed_order=assumed_order)
