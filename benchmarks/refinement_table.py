"""Markdown tables for docs/models.md: closures vs the paper's formulas, and grid refinement.

Usage::

    nice python benchmarks/refinement_table.py            # both tables (~3 min on one core)
    nice python benchmarks/refinement_table.py --quick    # L in {100, 1000}, beta in {5, 20} only

Table 1: MFPT (Richardson-extrapolated, preset "default") of each closure next to the
paper's eq. ``arrive`` (2d) / ``arrive_3d`` (3d) for beta in {5, 10, 15, 20} and
L in {100, 250, 500, 1000} at the paper's other parameters (v0 = 1, eta0 = 0.1,
tau_r = 65, delta = 1, D_T = 0, x_min = -100).
Table 2: coarse/default/fine per closure at a few points, with the observed
order, the grid error estimate and the wall time.
Nothing here is tuned: every value is the solver's output at the stated preset.
"""

from __future__ import annotations

import argparse
import time

from fpe.models.closures import CLOSURES
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_mfpt


def paper_table(betas, lengths) -> str:
    lines = []
    for rotation in ("2d", "3d"):
        factor = "2L" if rotation == "2d" else "3L"
        lines += [f"\n**{rotation} rotation** (paper: {factor}/(v0^2 beta delta))\n",
                  "| beta | L | paper | linear | self-consistent | coarse-grained | lin/paper | sc/paper |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for beta in betas:
            for L in lengths:
                p = OpticalTrapParameters(beta=beta, L=L, rotation=rotation)
                vals = {c: optical_trap_mfpt(p, closure=c, resolution="default") for c in CLOSURES}
                paper = vals["linear"].paper_formula
                lines.append(
                    f"| {beta:g} | {L:g} | {paper:.2f} | {vals['linear'].mfpt:.2f} | "
                    f"{vals['self-consistent'].mfpt:.2f} | {vals['coarse-grained'].mfpt:.2f} | "
                    f"{vals['linear'].mfpt / paper:.3f} | {vals['self-consistent'].mfpt / paper:.3f} |")
    return "\n".join(lines)


def refinement_table(points) -> str:
    lines = ["| rotation | beta | L | closure | preset | cells (finest) | MFPT (grid) | MFPT (Richardson) "
             "| order | grid_error_estimate | wall s |",
             "|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    for rotation, beta, L in points:
        for closure in CLOSURES:
            p = OpticalTrapParameters(beta=beta, L=L, rotation=rotation)
            for preset in ("coarse", "default", "fine"):
                t0 = time.perf_counter()
                r = optical_trap_mfpt(p, closure=closure, resolution=preset)
                wall = time.perf_counter() - t0
                lines.append(
                    f"| {rotation} | {beta:g} | {L:g} | {closure} | {preset} | {r.refinement[-1]['cells']} | "
                    f"{r.mfpt_grid:.4f} | {r.mfpt:.4f} | {r.observed_order:.3f} | {r.grid_error_estimate:.2e} "
                    f"| {wall:.2f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer points")
    args = parser.parse_args()
    betas = (5.0, 20.0) if args.quick else (5.0, 10.0, 15.0, 20.0)
    lengths = (100.0, 1000.0) if args.quick else (100.0, 250.0, 500.0, 1000.0)
    points = [("2d", 10.0, 100.0), ("2d", 10.0, 1000.0)] if args.quick else \
        [("2d", 5.0, 100.0), ("2d", 10.0, 1000.0), ("2d", 20.0, 1000.0), ("3d", 10.0, 1000.0)]
    t0 = time.perf_counter()
    print("### MFPT of the closures vs the paper's formulas\n")
    print(paper_table(betas, lengths))
    print("\n### Grid refinement\n")
    print(refinement_table(points))
    print(f"\n(total wall time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
