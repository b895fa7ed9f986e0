"""Photon nudging's open-plane default: the domain sequence, the MFPT per preset, and the cost.

Run (one command, prints two tables)::

    OMP_NUM_THREADS=1 python benchmarks/nudging_open_plane.py [--alpha0 30] [--L 20] [--presets coarse,default,fine]

Table 1, per preset: the outer radii R_out tried by ``open_plane_domain`` and T on the
coarsest grid at each, the chosen R_out, the open-plane MFPT (Richardson in rho) with its
grid and domain error estimates, the MFPT inside the old default circle 2L + 10 R_c, and
the wall time of each ``photon_nudging_mfpt`` call.  Table 2: wall time of the whole
command ``fpe mfpt --model photon-nudging`` with the default domain and with
``--outer-radius 2L+10`` (same process environment; the ratio is the cost of the open plane).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import near_radius, open_plane_domain, photon_nudging_mfpt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha0", type=float, default=30.0)
    parser.add_argument("--L", type=float, default=20.0)
    parser.add_argument("--presets", default="coarse,default,fine")
    parser.add_argument("--repeat", type=int, default=2, help="whole-command runs per domain (table 2)")
    args = parser.parse_args()
    params = PhotonNudgingParameters(alpha0_deg=args.alpha0, L=args.L)
    bounded = params.replace(outer_radius=near_radius(params))
    print(f"alpha0 = {args.alpha0:g} deg, L = {args.L:g}; old default circle R_near = {near_radius(params):g}\n")
    print("| preset | R_out tried | T (coarsest grid) | R_out | T open plane | grid error | domain error | s "
          "| T in R_near | s |\n|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets.split(","):
        domain = open_plane_domain(params, resolution=preset)
        t0 = time.perf_counter()
        open_ = photon_nudging_mfpt(params, resolution=preset)
        t1 = time.perf_counter()
        near = photon_nudging_mfpt(bounded, resolution=preset)
        t2 = time.perf_counter()
        print(f"| {preset} | {', '.join(f'{r:.4g}' for r in domain.radii)} | "
              f"{', '.join(f'{v:.1f}' for v in domain.values)} | {domain.outer_radius:.4g} | {open_.mfpt:.2f} | "
              f"{open_.grid_error_estimate:.2g} | {open_.domain_error_estimate:.2g} | {t1 - t0:.1f} | "
              f"{near.mfpt:.2f} | {t2 - t1:.1f} |", flush=True)
    base = [sys.executable, "-m", "fpe", "mfpt", "--model", "photon-nudging", "--alpha0", f"{args.alpha0:g}",
            "--L", f"{args.L:g}"]
    print("\n| command | wall s (each run) |\n|---|---|")
    for label, extra in (("default (open plane)", []), (f"--outer-radius {near_radius(params):g}",
                                                         ["--outer-radius", f"{near_radius(params):g}"])):
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run(base + extra, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        print(f"| {label} | {', '.join(f'{w:.2f}' for w in walls)} |", flush=True)


if __name__ == "__main__":
    main()
