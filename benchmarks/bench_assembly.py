"""Wall time and peak memory of one generator assembly on (x, y, phi) against the cell count.

Problem: an active Brownian particle (speed 1, D_rot = 0.1) on the square [-5, 5]^2 with absorbing
edges and an absorbing disk of radius 1 (``region_boundary="crossing"``), 32 angles; at D_T = 0 and
D_T = 0.005 with face fluxes, and at D_T = 0 with ``plane_transport="lattice"``.  Each point runs in
a fresh subprocess: one untimed-by-tracing assembly gives ``seconds`` and ``RSS B/cell`` (growth of
the process's peak resident memory, ``resource`` maxrss, over the call: includes allocator slack),
a second one under tracemalloc gives ``peak B/cell`` (numpy and scipy buffers are traced), both
over the grid's cell count.

    python benchmarks/bench_assembly.py                      # 1e5 and 4e5 cells
    python benchmarks/bench_assembly.py --cells 1e5,1e6

Timings on a shared machine are indicative; the memory columns are not load-dependent.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
import tracemalloc

import numpy as np

import fpe
from fpe.engine.grid import Grid, uniform_axis

ANGLES = 32
CASES = (("faces", 0.0), ("faces", 0.005), ("lattice", 0.0))


def _single(cells: float, transport: str, d_trans: float) -> dict:
    """One assembly in this process: cells, seconds, traced peak and RSS growth per cell, nnz per cell."""
    n = max(4, round(math.sqrt(cells / ANGLES)))
    grid = Grid((uniform_axis("x", -5, 5, n), uniform_axis("y", -5, 5, n),
                 uniform_axis("phi", 0, 2 * np.pi, ANGLES, periodic=True)))

    def drift(x, y, phi):
        return np.cos(phi) + 0 * x * y, np.sin(phi) + 0 * x * y, 0 * phi + 0 * x

    def diffusion(x, y, phi):
        out = {(2, 2): 0.1 + 0 * phi}
        if d_trans:
            out[(0, 0)] = d_trans + 0 * x
            out[(1, 1)] = d_trans + 0 * y
        return out

    def disk(x, y, phi):
        return x**2 + y**2 < 1.0 + 0 * phi

    model = fpe.DriftDiffusionModel(("x", "y", "phi"), drift, diffusion)
    edges = {"x": fpe.Absorbing("edge"), "y": fpe.Absorbing("edge")}

    def assemble() -> fpe.Generator:
        return fpe.assemble_generator(grid, model, edges, absorbing_regions={"disk": disk},
                                      region_boundary="crossing", plane_transport=transport)

    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    start = time.perf_counter()
    gen = assemble()
    seconds = time.perf_counter() - start
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    del gen
    tracemalloc.start()  # a second, traced assembly: tracing slows allocations, so it is not timed
    gen = assemble()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"cells": grid.size, "seconds": seconds, "peak_per_cell": peak / grid.size,
            "rss_per_cell": (rss_after - rss_before) / grid.size, "nnz_per_cell": gen.matrix.nnz / grid.size}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", default="1e5,4e5", help="comma-separated target cell counts")
    parser.add_argument("--single", nargs=3, metavar=("CELLS", "TRANSPORT", "D_T"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.single:
        cells, transport, d_trans = args.single
        print(json.dumps(_single(float(cells), transport, float(d_trans))))
        return
    print(f"{'transport':>9} {'D_T':>6} {'cells':>9} {'seconds':>8} {'peak B/cell':>12} {'RSS B/cell':>11}"
          f" {'nnz/cell':>9}")
    for target in (float(c) for c in args.cells.split(",")):
        for transport, d_trans in CASES:
            run = subprocess.run([sys.executable, __file__, "--single", str(target), transport, str(d_trans)],
                                 capture_output=True, text=True, check=True)
            r = json.loads(run.stdout.strip().splitlines()[-1])
            print(f"{transport:>9} {d_trans:>6g} {r['cells']:>9d} {r['seconds']:>8.2f} {r['peak_per_cell']:>12.0f}"
                  f" {r['rss_per_cell']:>11.0f} {r['nnz_per_cell']:>9.2f}")


if __name__ == "__main__":
    main()
