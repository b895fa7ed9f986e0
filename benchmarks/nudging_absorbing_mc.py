"""Independent Monte Carlo of photon nudging (true orientation) with an absorbing outer circle.

`langevin_check` has only the reflecting outer wall, so this short, separate
Euler--Maruyama simulation provides the reference for the (rho, chi) and
(x, y, phi) solves with ``outer_boundary="absorbing"`` (docs/models.md).
It reads the same :class:`~fpe.models.parameters.PhotonNudgingParameters`
(motility law, D_R, L, R_c, R_out), starts at (0, 0) with a uniform heading,
captures a particle when its step segment enters the disk of radius R_c
around (L, 0), and absorbs it at the outer circle when a step ends beyond
R_out (D_T = 0: no Brownian-bridge correction is needed).

Run::

    python benchmarks/nudging_absorbing_mc.py --n 80000 --dt 0.05 --seed 2
    python benchmarks/nudging_absorbing_mc.py --n 40000 --dt 0.02 --seed 3

Measured (2 cores, one process each): 249.79 +- 0.93 (dt = 0.05, N = 8e4, 124 s) and
249.20 +- 1.31 (dt = 0.02, N = 4e4, 134 s) against (rho, chi) 249.17.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from fpe.models.parameters import PhotonNudgingParameters


def simulate(params: PhotonNudgingParameters, *, n: int, dt: float, seed: int) -> dict[str, float]:
    """Exit times through the capture disk or the outer circle; returns mean, SE and the capture fraction."""
    if params.d_trans != 0.0:
        raise ValueError("this reference simulation is for D_T = 0 only")
    rng = np.random.default_rng(seed)
    L, r_c, r_out = params.L, params.capture_radius, params.effective_outer_radius
    x, y = np.zeros(n), np.zeros(n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    exit_time = np.full(n, np.nan)
    captured = np.zeros(n, dtype=bool)
    alive = np.arange(n)
    kick = math.sqrt(2.0 * params.d_rot * dt)
    t = 0.0
    while alive.size:
        c, s = np.cos(phi[alive]), np.sin(phi[alive])
        tx, ty = L - x[alive], -y[alive]
        alpha = np.arccos(np.clip((c * tx + s * ty) / np.hypot(tx, ty), -1.0, 1.0))
        step = params.motility(alpha) * dt
        x0, y0 = x[alive], y[alive]
        dx, dy = step * c, step * s
        x[alive] = x0 + dx
        y[alive] = y0 + dy
        phi[alive] += kick * rng.standard_normal(alive.size)
        t += dt
        # closest approach of the step segment to the target: capture inside the step
        u = np.clip(((L - x0) * dx - y0 * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
        cap = np.hypot(x0 + u * dx - L, y0 + u * dy) < r_c
        out = ~cap & (np.hypot(x[alive] - L, y[alive]) > r_out)
        done = cap | out
        exit_time[alive[done]] = t
        captured[alive[done]] = cap[done]
        alive = alive[~done]
    p = float(captured.mean())
    return {"mfpt": float(exit_time.mean()), "sem": float(exit_time.std(ddof=1) / math.sqrt(n)),
            "p_target": p, "p_target_se": math.sqrt(p * (1.0 - p) / n), "n": n, "dt": dt, "seed": seed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--outer-radius", type=float, default=25.0)
    ap.add_argument("--f0", type=float, default=7.0, help="motility boost (0: a plain ABP)")
    args = ap.parse_args()
    params = PhotonNudgingParameters(outer_radius=args.outer_radius, outer_boundary="absorbing", f0=args.f0)
    start = time.perf_counter()
    result = simulate(params, n=args.n, dt=args.dt, seed=args.seed)
    result["wall_s"] = time.perf_counter() - start
    print(json.dumps(result))


if __name__ == "__main__":
    main()
