"""Whole-solve time and memory of photon nudging on (x, y, phi) with the rays, against the cell count.

Problem: alpha0 = 30 deg, L = 20, R_c = 1, absorbing outer circle at R_out = 25, D_T = 0,
32 headings on the reach-3 lattice directions (``plane_transport="rays"``, the default
there).  Each size is one grid (``extrapolate=False``) and does what one grid of
``fpe mfpt`` does: assembly, two moments and the splitting field.  Printed per size:
active cells, wall seconds, the MFPT and its deviation from (rho, chi) = 249.17, the
GMRES iterations per solve and the process's peak RSS so far; then the least-squares
exponent of time against cells.

    python benchmarks/bench_rays.py                       # n = 112, 160, 224, 320, 448
    python benchmarks/bench_rays.py --sizes 160,320
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_mfpt

#: (rho, chi) at 1024 x 128 cells, Richardson (docs/models.md), +- 0.1.
REFERENCE = 249.17


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="112,160,224,320,448", help="comma-separated plane cells per axis n")
    args = parser.parse_args()
    params = PhotonNudgingParameters(alpha0_deg=30.0, L=20.0, outer_radius=25.0, outer_boundary="absorbing",
                                     d_trans=0.0)
    cells, seconds = [], []
    print(f"{'n':>5} {'cells':>9} {'wall s':>7} {'MFPT':>9} {'vs (rho, chi)':>13}  iterations   peak MB")
    for n in (int(value) for value in args.sizes.split(",")):
        start = time.perf_counter()
        result = photon_nudging_mfpt(params, coords="x,y,phi", resolution=NudgingResolution(16, 32, n),
                                     extrapolate=False)
        seconds.append(time.perf_counter() - start)
        cells.append(result.refinement[-1]["cells"])
        diagnostics = result.result.diagnostics
        deviation = 100 * (result.mfpt / REFERENCE - 1)
        print(f"{n:>5} {cells[-1]:>9} {seconds[-1]:>7.1f} {result.mfpt:>9.3f} {deviation:>+12.2f}%"
              f"  {diagnostics['iterations']}  {diagnostics['peak_rss_mb']:>8.0f}", flush=True)
    if len(cells) >= 2:
        exponent = np.polyfit(np.log(cells), np.log(seconds), 1)[0]
        print(f"fitted exponent of wall time vs cells: {exponent:.2f} ({len(cells)} sizes)")


if __name__ == "__main__":
    main()
