"""Independent Monte Carlo of photon nudging (true orientation) with an absorbing outer circle.

`langevin_check` has only the reflecting outer wall, so this script adds
absorption at the outer circle to its nudged particles (true orientation) and
runs them through langevin_check's own time loop: same parameters object,
motility law, exact rotation, capture-disk crossing interpolation; start at
(0, 0) with a uniform heading.  It is the reference for the (rho, chi) and
(x, y, phi) solves with ``outer_boundary="absorbing"`` (docs/models.md).

Run::

    python benchmarks/nudging_absorbing_mc.py --n 80000 --dt 0.05 --seed 2
    python benchmarks/nudging_absorbing_mc.py --n 40000 --dt 0.02 --seed 3

Measured (2 cores, one process each): 248.38 +- 0.93 (dt = 0.05, N = 8e4, 35 s) and
250.00 +- 1.32 (dt = 0.02, N = 4e4, 42 s) against (rho, chi) 249.17.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from fpe.models.parameters import PhotonNudgingParameters
from langevin_check.engine import ChunkSpec, run_group
from langevin_check.nudging import NudgedParticles
from langevin_check.orientation import initial_orientations


class _AbsorbingOuterCircle:
    """langevin_check's nudged particles (no wall) plus absorption beyond R_out, for the shared time loop.

    The capture disk, motility law, rotation and crossing interpolation are
    langevin_check's own; a particle ending a step beyond R_out is absorbed
    at the step's end.  For D_T = 0 this is exact up to the step's kink; for
    D_T > 0 neither boundary has a Brownian-bridge correction, so exits
    inside a step are missed (a bias of order sqrt(D_T dt): check with two dt).
    ``captured`` is indexed by the original particle number.
    """

    kernel = None

    def __init__(self, params: PhotonNudgingParameters, *, n: int, dt: float, rng: np.random.Generator) -> None:
        free = params.replace(outer_radius=None, outer_boundary="reflecting")  # no wall: absorption is done here
        self.inner = NudgedParticles(free, orientation="true", width=n, dt=dt,
                                     initial=initial_orientations(rng, n, "2d", None))
        self.dt, self.noise_rows = dt, self.inner.noise_rows
        self.centre, self.r_out = (params.L, 0.0), params.effective_outer_radius
        self.captured = np.zeros(n, dtype=bool)

    def fresh(self, rows: np.ndarray, particles: np.ndarray) -> None:
        self.inner.fresh(rows, particles)

    def step(self, z: np.ndarray, step: int, table) -> None:
        self.inner.step(z, step, table)

    def hits(self, step: int, table) -> tuple[np.ndarray, np.ndarray]:
        rows, fraction = self.inner.hits(step, table)
        self.captured[table.pid[rows]] = True
        x, y = self.inner.positions()
        out = table.active & (np.hypot(x - self.centre[0], y - self.centre[1]) > self.r_out)
        out[rows] = False
        exits = np.flatnonzero(out)
        return np.concatenate([rows, exits]), np.concatenate([fraction, np.ones(exits.size)])

    def compact(self, keep: np.ndarray) -> None:
        self.inner.compact(keep)

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.positions()

    def angle(self, rows: np.ndarray) -> np.ndarray:
        return self.inner.angle(rows)


def simulate(params: PhotonNudgingParameters, *, n: int, dt: float, seed: int) -> dict[str, float]:
    """Exit times through the capture disk or the outer circle; returns mean, SE and the capture fraction."""
    rng = np.random.default_rng(seed)
    model = _AbsorbingOuterCircle(params, n=n, dt=dt, rng=rng)
    spec = ChunkSpec(index=0, size=n, width=n, rng=rng, key=0)
    times = run_group(model, [spec], t_max=None)[0].arrival_times
    p = float(model.captured.mean())
    return {"mfpt": float(times.mean()), "sem": float(times.std(ddof=1) / math.sqrt(n)),
            "p_target": p, "p_target_se": math.sqrt(p * (1.0 - p) / n), "n": n, "dt": dt, "seed": seed,
            "d_trans": params.d_trans}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--outer-radius", type=float, default=25.0)
    ap.add_argument("--f0", type=float, default=7.0, help="motility boost (0: a plain ABP)")
    ap.add_argument("--d-trans", type=float, default=0.0, help="translational diffusion D_T (sigma^2/delta)")
    args = ap.parse_args()
    params = PhotonNudgingParameters(outer_radius=args.outer_radius, outer_boundary="absorbing", f0=args.f0,
                                     d_trans=args.d_trans)
    start = time.perf_counter()
    result = simulate(params, n=args.n, dt=args.dt, seed=args.seed)
    result["wall_s"] = time.perf_counter() - start
    print(json.dumps(result))


if __name__ == "__main__":
    main()
