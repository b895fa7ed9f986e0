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
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from fpe import __version__
from fpe.errors import ParameterError
from fpe.validation import require_positive_int

from .checkpoint import load_chunk, save_chunk
from .config import CLOSURE_OF_DYNAMICS, SimulationConfig, make_config
from .delayed import DelayedTrap
from .engine import ChunkOutcome, run_particles
from .markov import ClosureTrap, CoarseGrainedTrap
from .nudging import NudgedParticles
from .result import MonteCarloResult, Trajectories
from .statistics import WeakOrderEstimate, censored_mean, mean_and_sem, weak_order
from .streams import chunk_generator

__all__ = ["dt_convergence", "record_trajectories", "simulate_first_passage"]


def _build_model(config: SimulationConfig, size: int, rng: np.random.Generator):
    p, common = config.params, {"n": size, "dt": config.dt, "rng": rng}
    if config.dynamics == "delayed":
        return DelayedTrap(p, clip=config.clip, x_min=config.x_min, phi0=config.phi0, **common)
    if config.dynamics in CLOSURE_OF_DYNAMICS:
        return ClosureTrap(p, closure=CLOSURE_OF_DYNAMICS[config.dynamics], clip=config.clip,
                           x_min=config.x_min, phi0=config.phi0, **common)
    if config.dynamics == "coarse-grained":
        return CoarseGrainedTrap(p, clip=config.clip, x_min=config.x_min, **common)
    return NudgedParticles(p, orientation=config.orientation, phi0=config.phi0, **common)


def compute_chunk(config: SimulationConfig, index: int,
                  checkpoint_dir: str | None = None) -> ChunkOutcome:
    """Simulate chunk ``index`` of ``config`` (top-level, hence picklable for process pools).

    The chunk is saved to ``checkpoint_dir`` (if given) before returning.
    """
    _, size = config.chunk_bounds(index)
    rng = chunk_generator(config.seed, index)
    record = config.record if index == 0 else 0
    # Run-away states are detected explicitly (BlowUpError) from the positions;
    # the intermediate inf/NaN arithmetic of such a state must not pre-empt that.
    with np.errstate(over="ignore", invalid="ignore", under="ignore", divide="ignore"):
        model = _build_model(config, size, rng)
        outcome = run_particles(model, n=size, dt=config.dt, t_max=config.t_max,
                                record=record, stride=config.stride)
    if checkpoint_dir is not None:
        save_chunk(checkpoint_dir, index, outcome, config.fingerprint())
    return outcome


def _run_chunks(config: SimulationConfig, indices: list[int], *, workers: int,
                executor: Executor | None, checkpoint_dir: str | None) -> dict[int, ChunkOutcome]:
    if not indices:
        return {}
    if executor is None and workers == 1:
        return {i: compute_chunk(config, i, checkpoint_dir) for i in indices}
    owned = executor is None
    if owned:
        executor = ProcessPoolExecutor(max_workers=workers,
                                       mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = {i: executor.submit(compute_chunk, config, i, checkpoint_dir) for i in indices}
        return {i: future.result() for i, future in futures.items()}
    finally:
        if owned:
            executor.shutdown(cancel_futures=True)


def _summarise(config: SimulationConfig, outcomes: list[ChunkOutcome], *, computed: int,
               wall_s: float) -> MonteCarloResult:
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
        # The parameter object's x_min is the Fokker--Planck wall; record the wall this run actually used.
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
        config_hash=config.fingerprint(), version=__version__,
        trajectories=None if trajectory is None else Trajectories(**trajectory),
    )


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
    chunk_size: int = 4096,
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
    dynamics : {"delayed", "small-delay", "self-consistent", "coarse-grained", "nudging"}
        ``"delayed"``: eqs. ``bl`` (rotation "2d") / ``bio1`` ("3d"),
        :math:`\dot x = I (v_0 e_x - \eta_0 \Delta x) + \sqrt{2D_T}\xi_x`,
        :math:`I = 1 + \beta \Delta x`, :math:`\Delta x = x(t) - x(t-\delta)`.
        ``"small-delay"`` (eq. ``fl``) and ``"self-consistent"``: the Markov closures of
        :mod:`fpe.models.closures`.  ``"coarse-grained"``: eq. ``flf``.  ``"nudging"``:
        eqs. ``velot``/``1p`` with target disk at (L, 0).
    orientation : {"estimated", "true"}, optional
        Nudging only: heading p = r(t) - r(t - delta) (default) or the true e.
    clip : {"zero", "raise"}
        Negative intensity factor: clip at 0 (counted in ``clipped_fraction``) or
        raise :class:`~fpe.errors.NegativeIntensityError`.
    n : int
        Number of particles.
    dt : float
        Time step (delta); delay/dt must be an integer for history-based dynamics.
    seed : int
        Root seed; the result depends on it (and the configuration) only.
    t_max : float, optional
        Censoring time (delta).  ``None`` runs until every particle arrived
        (may not terminate for dynamics without drift, e.g. beta = 0).
    x_min : float, optional
        Reflecting wall x = x_min < 0 (sigma) for the trap dynamics; ``None`` = no wall.
    workers : int
        Processes for the chunks (1 = in-process).  Results do not depend on it.
    chunk_size : int
        Particles per chunk; part of the configuration (changes the streams).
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
                         phi0=phi0, record=record, stride=stride)
    workers = require_positive_int("workers", workers)
    start = time.perf_counter()
    outcomes: dict[int, ChunkOutcome] = {}
    directory = None
    if checkpoint_dir is not None:
        directory = str(checkpoint_dir)
        if Path(directory).exists() and not Path(directory).is_dir():
            raise ParameterError("checkpoint_dir", directory, "a directory (new or existing)",
                                 "it exists and is a file")
        Path(directory).mkdir(parents=True, exist_ok=True)
        fingerprint = config.fingerprint()
        for index in range(config.n_chunks):
            stored = load_chunk(directory, index, fingerprint)
            if stored is not None:
                outcomes[index] = stored
    missing = [i for i in range(config.n_chunks) if i not in outcomes]
    outcomes.update(_run_chunks(config, missing, workers=workers, executor=executor,
                                checkpoint_dir=directory))
    ordered = [outcomes[i] for i in range(config.n_chunks)]
    return _summarise(config, ordered, computed=len(missing),
                      wall_s=time.perf_counter() - start)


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
