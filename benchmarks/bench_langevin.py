"""Monte Carlo throughput on real first-passage runs: numpy vs numba, 1 and 2 workers, vs the normal-variate limit.

Run::

    python benchmarks/bench_langevin.py            # every dynamics, ~10-20 min on 2 cores
    python benchmarks/bench_langevin.py --quick    # smaller ensembles
    python benchmarks/bench_langevin.py --target   # the delayed-trap run of docs/langevin_check.md only
    python benchmarks/bench_langevin.py --only delayed-2d,nudging-true --workers 1

Every row is a whole ``simulate_first_passage`` call on a first-passage
problem (the working set empties as particles arrive, so the long tail
counts), timed end to end including process start-up for 2 workers.  The
rate is active particle-steps per second of wall time; for one worker the
rate per CPU second of this process is printed too (less sensitive to a
shared machine's load).

The *normal limit* is the physical floor of this Monte Carlo: the time its
backend needs to draw the standard normals alone (SFC64, blocks of
(32, rows, 512), one chunk's block, rows normals per particle-step), measured
in the same process right after each run, so machine load affects both alike.
The numpy backend draws with ``Generator.standard_normal``, the compiled
kernels with their own copy of numpy's generator
(:func:`langevin_check.kernels.fill_normals`, the same numbers, faster), so
each backend is compared with its own limit.  ``ratio`` = rate / limit rate
(1.0 would mean the physics, arrivals and bookkeeping cost nothing).
Timing is deliberately not a unit test.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters
from langevin_check import simulate_first_passage, simulate_free_abp
from langevin_check.kernels import compiled, numba_available
from langevin_check.streams import sfc64_states


@dataclass(frozen=True)
class Case:
    """One benchmark problem: dynamics, parameters, options and normals per particle-step."""

    name: str
    dynamics: str
    params: Any
    options: dict
    normals: int
    compiled: bool = True


def _cases(scale: float) -> list[Case]:
    trap = OpticalTrapParameters(beta=5.0, L=100.0)
    nudging = PhotonNudgingParameters()
    n = int(4000 * scale)
    wall = {"x_min": -50.0, "dt": 0.01, "n": n}
    return [
        Case("delayed-2d", "delayed", trap, wall, 1),
        Case("delayed-2d-noise", "delayed", trap.replace(d_trans=0.05), wall, 3),
        Case("delayed-3d", "delayed", trap.replace(rotation="3d"), wall, 3),
        Case("linear", "linear", trap, wall, 1, compiled=False),
        Case("self-consistent", "self-consistent", trap, wall, 1, compiled=False),
        Case("coarse-grained", "coarse-grained", trap, wall, 2),
        Case("nudging-estimated", "nudging", nudging, {"orientation": "estimated", "dt": 0.01, "n": n // 2}, 1),
        Case("nudging-true", "nudging", nudging, {"orientation": "true", "dt": 0.01, "n": n // 2}, 1),
        Case("free-abp", "free-abp", FreeABPParameters(v0=1.0, tau_r=65.0), {"n": n, "dt": 0.01, "t_max": 200.0}, 1),
    ]


def _target_case() -> Case:
    """``fpe mc --model optical-trap --x-min -50 --dynamics delayed --beta 5 --L 1000 --n 10000 --dt 0.01``."""
    return Case("target delayed L=1000", "delayed", OpticalTrapParameters(beta=5.0, L=1000.0),
                {"x_min": -50.0, "dt": 0.01, "n": 10000}, 1)


def normal_limit_rate(rows: int, backend: str = "numpy", seconds: float = 1.0) -> float:
    """Particle-steps/s if a step cost only its ``rows`` standard normals (SFC64, blocks of 32 steps x 512 slots).

    ``backend`` "numpy": ``Generator.standard_normal``; "numba": the kernels' generator (the same numbers).
    """
    rng = np.random.Generator(np.random.SFC64(0))
    block = np.empty((32, rows, 512))
    if backend == "numba":
        fill, states = compiled()["fill_normals"], sfc64_states([rng])

        def draw() -> None:
            fill(states, 0, block, *block.shape)
    else:

        def draw() -> None:
            rng.standard_normal(out=block)
    draw()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        draw()
        count += 1
    return count * block[:, 0].size / (time.perf_counter() - start)


def run_case(case: Case, backend: str, workers: int) -> tuple[float, float, int, str]:
    """(wall seconds, CPU seconds of this process, particle-steps, result summary) of one whole run.

    The CPU time counts this process only, so it is the run's cost for one worker (which
    runs in-process) and meaningless for more; on a shared machine the rate per CPU
    second is the less load-dependent figure.
    """
    start, cpu = time.perf_counter(), time.process_time()
    if case.dynamics == "free-abp":
        moments = simulate_free_abp(case.params, seed=1, backend=backend, stride=1000, **case.options)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        steps = case.options["n"] * round(case.options["t_max"] / case.options["dt"])
        return wall, cpu, steps, f"<x(T)> = {moments.mean_x[-1]:.4g}"
    result = simulate_first_passage(case.params, dynamics=case.dynamics, seed=1, backend=backend, workers=workers,
                                    **case.options)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return wall, cpu, result.particle_steps, f"MFPT {result.mfpt:.5g} +- {result.sem:.2g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="quarter-size ensembles")
    parser.add_argument("--target", action="store_true", help="only the delayed-trap run with L = 1000, N = 1e4")
    parser.add_argument("--only", help="comma-separated case names")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    parser.add_argument("--backends", default="numpy,numba", help="comma-separated backends (default numpy,numba)")
    args = parser.parse_args()
    cases = [_target_case()] if args.target else _cases(0.25 if args.quick else 1.0)
    if args.only:
        wanted = set(args.only.split(","))
        cases = [c for c in cases if c.name in wanted]
    backends = [b for b in args.backends.split(",") if b != "numba" or numba_available()]
    workers_list = [int(w) for w in args.workers.split(",")]
    if numba_available():
        # Load numba and the cached kernels once, outside the timings of the in-process runs.
        run_case(Case("warm-up", "delayed", OpticalTrapParameters(L=1.0), {"dt": 0.05, "n": 8}, 1), "numba", 1)
    header = (f"{'case':24s} {'backend':7s} {'workers':>7s} {'wall s':>8s} {'particle-steps/s':>17s} "
              f"{'per CPU s':>10s} {'normal limit /s':>16s} {'ratio':>6s}  result")
    print(header)
    print("-" * len(header))
    for case in cases:
        for backend in backends:
            if backend == "numba" and not case.compiled:
                print(f"{case.name:24s} {backend:7s} {'':>7s} {'(no kernel: runs on numpy)':>33s}")
                continue
            for workers in workers_list:
                if case.dynamics == "free-abp" and workers > 1:
                    continue
                wall, cpu, steps, summary = run_case(case, backend, workers)
                rate = steps / wall
                per_cpu = f"{steps / cpu:10.4g}" if workers == 1 else f"{'-':>10s}"
                # The limit of w workers is w times the one-core limit on a machine with >= w free cores.
                # The free ABP's kernel takes numpy-drawn blocks (langevin_check.free_abp).
                drawn_by = "numpy" if case.dynamics == "free-abp" else backend
                limit = normal_limit_rate(case.normals, drawn_by) * workers
                print(f"{case.name:24s} {backend:7s} {workers:7d} {wall:8.2f} {rate:17.4g} {per_cpu} {limit:16.4g} "
                      f"{rate / limit:6.2f}  {summary}", flush=True)


if __name__ == "__main__":
    main()
