"""Each Markov closure's MFPT error against the delayed-model Monte Carlo of the validity map.

Run (one command, prints a table per closure and the dict literal of
``fpe.models.validity.MAP_RELATIVE_ERROR``)::

    OMP_NUM_THREADS=1 python benchmarks/validity_closures.py [--closures linear,coarse-grained]

The Monte Carlo means are ``fpe.models.validity.MAP_MC`` (made by
``benchmarks/delayed_closure_map.py --dt 0.02``); the Fokker--Planck MFPTs are
``optical_trap_mfpt`` on the default grids at the map's settings (L = 200, x_min = -100,
v0 = 1, eta0 = 0.1, delta = 1, D_T = 0, 2d).
"""

from __future__ import annotations

import argparse
import time

from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_mfpt
from fpe.models.validity import MAP_BETAS, MAP_MC, MAP_SETTINGS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--closures", default="linear,coarse-grained,self-consistent")
    parser.add_argument("--resolution", default="default")
    args = parser.parse_args()
    settings = {k: v for k, v in MAP_SETTINGS.items() if k not in ("rotation",)}
    taus = sorted({tau for tau, _ in MAP_MC}, reverse=True)
    found: dict[str, dict[tuple[float, float], float]] = {}
    for closure in args.closures.split(","):
        found[closure] = {}
        print(f"\n{closure}: T_FPE/T_MC - 1 (%)\n| delta/tau_R | " + " | ".join(f"beta {b:g}" for b in MAP_BETAS)
              + " | s |\n|---|" + "---|" * (len(MAP_BETAS) + 1))
        for tau in taus:
            start, cells = time.perf_counter(), []
            for beta in MAP_BETAS:
                params = OpticalTrapParameters(beta=beta, tau_r=tau, rotation="2d", **settings)
                mean, _ = MAP_MC[(tau, beta)]
                error = optical_trap_mfpt(params, closure=closure, resolution=args.resolution).mfpt / mean - 1.0
                found[closure][(tau, beta)] = round(error, 3)
                cells.append(f"{100 * error:+.1f}")
            print(f"| 1/{tau:g} | " + " | ".join(cells) + f" | {time.perf_counter() - start:.1f} |", flush=True)
    print("\nMAP_RELATIVE_ERROR entries:")
    for closure, values in found.items():
        print(f'    "{closure}": {{' + ", ".join(f"({t:g}, {b:g}): {v:+.3f}" for (t, b), v in values.items()) + "},")


if __name__ == "__main__":
    main()
