"""Throughput of the delayed optical-trap Monte Carlo (particle-steps per second).

Run with ``python benchmarks/bench_langevin.py [--quick]``.  Measures

1. the vectorised kernel alone (full working set, no arrivals: the steady state);
2. ``simulate_first_passage`` end to end with 1 and 2 workers (target far away,
   so every particle runs for the whole ``t_max``);
3. ``simulate_first_passage`` on a real first-passage problem (L = 100), where
   the shrinking working set of the arrival tail lowers the average rate;
4. a naive per-particle Python loop of the same equations;
5. jitcdde and sdeint, if installed (reported as "not installed" otherwise),

and prints the ratios.  Timing is deliberately not a unit test.
"""

from __future__ import annotations

import argparse
import math
import random
import time
from collections import deque

import numpy as np

from fpe.models.parameters import OpticalTrapParameters
from langevin_check import simulate_first_passage
from langevin_check.delayed import DelayedTrap
from langevin_check.streams import chunk_generator

PAPER = OpticalTrapParameters(beta=10.0, L=100.0)
DT = 0.01


def kernel_rate(n: int, steps: int) -> float:
    """Particle-steps/s of DelayedTrap.step + arrival check on n particles."""
    model = DelayedTrap(PAPER.replace(L=1e9), n=n, dt=DT, rng=chunk_generator(0, 0),
                        clip="zero", x_min=None, phi0=None)
    with np.errstate(all="ignore"):
        for _ in range(50):
            model.step()
        start = time.perf_counter()
        for _ in range(steps):
            model.step()
            model.arrivals()
        elapsed = time.perf_counter() - start
    return n * steps / elapsed


def end_to_end_rate(n: int, t_max: float, workers: int, params=None) -> tuple[float, object]:
    """Particle-steps/s of simulate_first_passage including chunking and process start-up."""
    params = PAPER.replace(L=1e9) if params is None else params
    start = time.perf_counter()
    result = simulate_first_passage(params, dynamics="delayed", n=n, dt=DT, seed=1,
                                    t_max=t_max, workers=workers)
    return result.particle_steps / (time.perf_counter() - start), result


def naive_rate(steps: int) -> float:
    """Particle-steps/s of a plain Python loop over one particle (math + deque history)."""
    p, rng = PAPER, random.Random(0)
    m = round(p.delay / DT)
    history = deque([0.0] * m, maxlen=m)
    x = y = 0.0
    phi = rng.uniform(0.0, 2.0 * math.pi)
    kick = math.sqrt(2.0 * p.d_rot * DT)
    start = time.perf_counter()
    for _ in range(steps):
        dx = x - history[0]
        history.append(x)
        intensity = max(1.0 + p.beta * dx, 0.0)
        x += intensity * (p.v0 * math.cos(phi) - p.eta0 * dx) * DT
        y += intensity * (p.v0 * math.sin(phi) - p.eta0 * y) * DT
        phi += kick * rng.gauss(0.0, 1.0)
    return steps / (time.perf_counter() - start)


def jitcdde_rate(steps: int) -> str | float:
    """Deterministic delayed trap with frozen orientation phi = 0 through jitcdde."""
    try:
        from jitcdde import jitcdde, t, y
    except ImportError:
        return "not installed"
    p = PAPER
    dx = y(0) - y(0, t - p.delay)
    intensity = 1 + p.beta * dx
    system = jitcdde([intensity * (p.v0 - p.eta0 * dx)])
    system.constant_past([0.0])
    system.step_on_discontinuities()
    start = time.perf_counter()
    for time_point in system.t + DT * np.arange(1, steps + 1):
        system.integrate(time_point)
    return steps / (time.perf_counter() - start)


def sdeint_rate(steps: int) -> str | float:
    """The small-delay (Markov) closure of one particle, (x, y, phi), through sdeint.itoint."""
    try:
        import sdeint
    except ImportError:
        return "not installed"
    from fpe.models.closures import closure_law

    p, law = PAPER, closure_law("linear", PAPER)

    def drift(state, _t):
        _, yy, phi = state
        e = math.cos(phi)
        return np.array([float(law.x_velocity(e)),
                         float(law.intensity(e)) * (p.v0 * math.sin(phi) - p.eta0 * yy), 0.0])

    def diffusion(_state, _t):
        return np.diag([0.0, 0.0, math.sqrt(2.0 * p.d_rot)])

    times = DT * np.arange(steps + 1)
    start = time.perf_counter()
    sdeint.itoint(drift, diffusion, np.zeros(3), times)
    return steps / (time.perf_counter() - start)


def _fmt(rate) -> str:
    return rate if isinstance(rate, str) else f"{rate:12.4g} particle-steps/s"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problem sizes")
    args = parser.parse_args()
    scale = 1 if args.quick else 4
    print(f"delayed optical trap (eq. bl), beta={PAPER.beta}, dt={DT}, "
          f"history m={round(PAPER.delay / DT)} steps, D_T={PAPER.d_trans}")
    rates: dict[str, float | str] = {}
    for n in (1000, 4096, 16384):
        rates[f"kernel n={n}"] = kernel_rate(n, 500 * scale)
    rates["end-to-end, 1 worker"], _ = end_to_end_rate(8192 * scale, 25.0, 1)
    rates["end-to-end, 2 workers"], _ = end_to_end_rate(8192 * scale, 25.0, 2)
    rate, result = end_to_end_rate(1000 * scale, 1e4, 1, params=PAPER)
    rates["first passage L=100, 1 worker"] = rate
    rates["naive Python loop"] = naive_rate(20000 * scale)
    rates["jitcdde (deterministic, 1 particle)"] = jitcdde_rate(2000)
    rates["sdeint (small-delay Markov, 1 particle)"] = sdeint_rate(2000)
    for name, value in rates.items():
        print(f"  {name:42s} {_fmt(value)}")
    print(f"  (first passage: MFPT = {result.mfpt:.4g} +- {result.sem:.2g}, "
          f"clipped fraction = {result.clipped_fraction:.3g})")
    reference = rates["kernel n=4096"]
    print("ratios (kernel n=4096 / other):")
    for name, value in rates.items():
        if isinstance(value, float) and name != "kernel n=4096":
            print(f"  vs {name:39s} {reference / value:10.3g}x")
        elif isinstance(value, str):
            print(f"  vs {name:39s} {value}")
    target = 2e7
    verdict = "meets" if reference >= target else "MISSES"
    print(f"kernel at n=4096 {verdict} the 2e7 particle-steps/s target")


if __name__ == "__main__":
    main()
