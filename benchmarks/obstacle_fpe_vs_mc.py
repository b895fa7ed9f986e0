"""Photon nudging past a reflecting disk: the (x, y, phi) FPE on several grids against the obstacle Monte Carlo.

Case (both solvers read the same :class:`fpe.engine.geometry.Geometry`): true
orientation, alpha0 = 45 deg, L = 10, R_c = 1, D_T = 0.005, a reflecting disk
of radius 2 at (5, 0), absorbing outer circle R_out = 25 around the target;
``--case two`` adds a second absorbing target of radius 1 at (5, 6).  The FPE
runs on the lattice transport with sliding at the obstacle (the default with
obstacles) at each ``--n-xy`` (doubling); three grids give a Richardson
extrapolation with the observed order (two: the first-order 2 T(n) - T(n/2),
the plane transport being first order).  The table
prints the mean exit time and every splitting probability with the Monte
Carlo standard error and z = (FPE - MC)/SE.

Run::

    python benchmarks/obstacle_fpe_vs_mc.py --case obstacle --n-xy 48 96 192 --mc-n 10000 --dt 0.05
    python benchmarks/obstacle_fpe_vs_mc.py --case two --n-xy 48 96 192 --mc-n 10000 --dt 0.05

(FPE at n = 192: ~1 M cells, minutes with the AMG solver; MC N = 1e4: ~1-3 min.)
"""

from __future__ import annotations

import argparse
import json
import time

from fpe.engine.geometry import Disk, Geometry, Target
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_mfpt
from fpe.models.solve import richardson
from langevin_check.obstacles import simulate_geometry

CASES = {
    "none": Geometry(),
    "obstacle": Geometry((Disk(5.0, 0.0, 2.0),)),
    "two": Geometry((Disk(5.0, 0.0, 2.0),), (Target(5.0, 6.0, 1.0, "target2"),)),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=tuple(CASES), default="obstacle")
    ap.add_argument("--n-xy", type=int, nargs="+", default=[48, 96, 192], help="FPE cells along x and y")
    ap.add_argument("--n-angle", type=int, default=32, help="FPE cells along phi")
    ap.add_argument("--method", default="amg",
                    help="linear solver of fpe.mean_first_passage_time (the table in docs/models.md: amg)")
    ap.add_argument("--mc-n", type=int, default=10000)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--json", action="store_true", help="also print the raw numbers as JSON")
    args = ap.parse_args()
    params = PhotonNudgingParameters(alpha0_deg=45.0, L=10.0, capture_radius=1.0, d_trans=0.005, outer_radius=25.0,
                                     outer_boundary="absorbing")
    geometry = CASES[args.case]
    rows = []
    for n in args.n_xy:
        t0 = time.perf_counter()
        r = photon_nudging_mfpt(params, coords="x,y,phi", resolution=NudgingResolution(8, args.n_angle, n),
                                geometry=geometry, moments=1, method=args.method, extrapolate=False)
        rows.append({"n_xy": n, "cells": r.refinement[-1]["cells"], "mfpt": r.mfpt, **r.result.splitting,
                     "seconds": time.perf_counter() - t0})
    mc = simulate_geometry(params, geometry, n=args.mc_n, dt=args.dt, seed=args.seed, orientation="true")
    keys = ["mfpt", *mc.splitting]
    columns = [f"FPE n={r['n_xy']}" for r in rows]
    extrapolated = None
    if len(rows) >= 3:
        # Three grids n/4, n/2, n: Richardson with the observed order (fpe.models.solve.richardson).
        extrapolated = {k: richardson([r[k] for r in rows[-3:]])[0] for k in keys}
        orders = {k: richardson([r[k] for r in rows[-3:]])[1] for k in keys}
        columns.append("Richardson")
        print("observed orders: " + ", ".join(f"{k} {v:.2f}" for k, v in orders.items()))
    elif len(rows) == 2:
        a, b = rows[-2], rows[-1]
        extrapolated = {k: 2.0 * b[k] - a[k] for k in keys}
        columns.append(f"extrap. {a['n_xy']}->{b['n_xy']}")
    print(f"case {args.case}: MC N = {mc.n}, dt = {mc.dt}, seed = {mc.seed} ({mc.wall_s:.0f} s); "
          + ", ".join(f"FPE n={r['n_xy']}: {r['cells']} cells {r['seconds']:.0f} s" for r in rows))
    print(f"{'quantity':10s} " + " ".join(f"{c:>18s}" for c in columns) + f" {'MC':>18s} {'z (last FPE col)':>18s}")
    for k in keys:
        se = mc.sem if k == "mfpt" else mc.splitting_se[k]
        value = mc.mfpt if k == "mfpt" else mc.splitting[k]
        fpe_values = [r[k] for r in rows] + ([extrapolated[k]] if extrapolated else [])
        z = (fpe_values[-1] - value) / se
        print(f"{k:10s} " + " ".join(f"{v:18.4f}" for v in fpe_values) + f" {value:11.4f} +- {se:.4f} {z:18.2f}")
    if args.json:
        print(json.dumps({"fpe": rows, "extrapolated": extrapolated, "mc": mc.to_dict()}))


if __name__ == "__main__":
    main()
