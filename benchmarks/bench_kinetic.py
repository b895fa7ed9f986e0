"""Wall time and peak memory of one (x, y, phi) adjoint solve against the cell count, per linear solver.

Problem: photon nudging on (x, y, phi) (alpha0 = 30 deg, L = 20, R_c = 1, absorbing
outer circle at R_out = 25, face fluxes, 32 angles), the backward solve Q^T T = -1
to a true relative residual of 1e-10 (``--rtol``), at D_T = 0 and D_T = 0.005.  Each
point runs in a fresh subprocess, so its peak RSS (``resource`` maxrss) is its own:
``asm GiB`` after the assembly, ``peak GiB`` after the solve (the process's peak over
both); assembly is timed separately and not part of the solve time.  ``load`` is
the 1-minute load average at the end of the point.  A method is skipped at every
size above the first one where it exceeded ``--cap`` seconds (or failed / timed out).

    python benchmarks/bench_kinetic.py                      # 0.1 M ... 10 M cells, all methods
    python benchmarks/bench_kinetic.py --cells 1e5,3e5 --methods kinetic,amg --cap 120

The exponent is the least-squares slope of log(solve time) against log(cells), for
the wall time and for the process CPU time (less sensitive to other load on a shared
machine; rerun on a quiet one for wall times).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

ANGLES = 32
ACTIVE_FRACTION = math.pi / 4  # the absorbing circle inscribed in the square domain


def _single(cells: float, method: str, d_trans: float, rtol: float) -> dict:
    import resource

    import numpy as np

    from fpe.engine.backward import generator_solver
    from fpe.engine.linalg import single_threaded_blas
    from fpe.models.parameters import PhotonNudgingParameters
    from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator

    n = max(16, round(math.sqrt(cells / (ANGLES * ACTIVE_FRACTION))))
    params = PhotonNudgingParameters(outer_radius=25, outer_boundary="absorbing", d_trans=d_trans)
    start = time.perf_counter()
    gen = photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(16, ANGLES, n),
                                   plane_transport="faces")
    assembly = time.perf_counter() - start
    assembly_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2

    @single_threaded_blas
    def solve() -> tuple[float, dict]:
        solver = generator_solver(gen, method, rtol)
        t = solver.solve(-np.ones(gen.size), transpose=True)
        p0 = gen.initial_distribution({"x": 0.0, "y": 0.0})
        return float(p0 @ t), solver.info()

    start, cpu = time.perf_counter(), time.process_time()
    value, info = solve()
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {"n": n, "cells": gen.size, "method": method, "d_trans": d_trans, "assembly_s": assembly,
            "solve_s": seconds, "solve_cpu_s": cpu, "mfpt": value, "iterations": info.get("iterations"),
            "residual": info.get("max_relative_residual"),
            "assembly_gb": assembly_gb, "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
            "load": os.getloadavg()[0]}


def _run(cells: float, method: str, d_trans: float, rtol: float, timeout: float) -> dict:
    command = [sys.executable, __file__, "--single", f"{cells:g},{method},{d_trans:g},{rtol:g}"]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, check=False)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if done.returncode != 0:
        return {"error": (done.stderr.strip().splitlines() or ["failed"])[-1][:80]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _exponent(points: list[dict], key: str) -> float:
    if len(points) < 2:
        return float("nan")
    xs = [math.log(p["cells"]) for p in points]
    ys = [math.log(max(p[key], 1e-3)) for p in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum((x - mx) ** 2 for x in xs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", default="1e5,3e5,1e6,3e6,1e7", help="comma-separated target cell counts")
    parser.add_argument("--methods", default="kinetic,amg,direct", help="linear solvers (make_solver)")
    parser.add_argument("--d-trans", default="0,0.005", help="comma-separated D_T values")
    parser.add_argument("--cap", type=float, default=300.0, help="skip a method above the size where it took longer")
    parser.add_argument("--rtol", type=float, default=1e-10, help="required true relative residual")
    parser.add_argument("--single", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.single:
        cells, method, d_trans, rtol = args.single.split(",")
        print(json.dumps(_single(float(cells), method, float(d_trans), float(rtol))))
        return 0
    sizes = [float(c) for c in args.cells.split(",")]
    print(f"{'D_T':>6} {'method':>8} {'cells':>10} {'n':>5} {'assembly s':>10} {'solve s':>9} {'cpu s':>8} "
          f"{'iters':>12} {'residual':>9} {'asm GiB':>7} {'peak GiB':>8} {'MFPT':>10} {'load':>5}")
    for d_trans in (float(d) for d in args.d_trans.split(",")):
        for method in args.methods.split(","):
            points: list[dict] = []
            for cells in sizes:
                if points and points[-1].get("skip"):
                    break
                row = _run(cells, method, d_trans, args.rtol, timeout=3 * args.cap + 600)
                if "error" in row:
                    print(f"{d_trans:>6g} {method:>8} {cells:>10.3g}  skipped from here: {row['error']}", flush=True)
                    break
                points.append(row)
                iters = ",".join(str(i) for i in row["iterations"] or []) or "-"
                print(f"{d_trans:>6g} {method:>8} {row['cells']:>10d} {row['n']:>5d} {row['assembly_s']:>10.1f} "
                      f"{row['solve_s']:>9.1f} {row['solve_cpu_s']:>8.1f} {iters:>12} {row['residual']:>9.1e} "
                      f"{row['assembly_gb']:>6.2f} {row['peak_gb']:>7.2f} {row['mfpt']:>10.4f} {row['load']:>5.1f}",
                      flush=True)
                if row["solve_s"] > args.cap:
                    print(f"{d_trans:>6g} {method:>8}  exceeded the {args.cap:g} s cap: larger sizes skipped")
                    row["skip"] = True
            print(f"{d_trans:>6g} {method:>8}  fitted exponent of solve time vs cells: wall "
                  f"{_exponent(points, 'solve_s'):.2f}, cpu {_exponent(points, 'solve_cpu_s'):.2f} "
                  f"({len(points)} sizes)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
