"""Validity map of the ``delayed`` closure against delayed Monte Carlo of eq. ``bl``.

Run (one command, prints the table and writes ``<out>/delayed_closure_map.md`` and ``.json``)::

    OMP_NUM_THREADS=1 python benchmarks/delayed_closure_map.py --out delayed-map

Grid: beta sigma in {2.5, 5, 10, 15, 20} x tau_R in {130, 65, 26, 13, 6.5} (delta = 1,
v0 = 1, eta0 = 0.1, D_T = 0, L = 200, 2d rotation).  Monte Carlo and Fokker--Planck
share the reflecting wall at x = -100.  The Monte Carlo is
:func:`langevin_check.simulate_first_passage` with ``dynamics="delayed"`` (exact history
buffer, intensity clipped at 0), the same call the ``validity_map`` figure makes, at
N = 1e4 and dt = 0.02 (as the ``validity_map`` figure); the points in ``DT_CHECK`` are repeated at dt/2 with an
independent seed (dt convergence).  Every chunk is checkpointed under
``<out>/checkpoints`` so an interrupted run resumes; ``--stage mc`` runs only the
Monte Carlo, ``--stage fpe`` only the (fast) Fokker--Planck columns and the table.

Columns: delayed MC mean arrival time +- SE; relative error of the self-consistent and
of the delayed closure; the delayed closure's error estimate (relative); whole-call
time of the delayed closure (seconds, includes the memory solve and three x-grids).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

BETAS = (2.5, 5.0, 10.0, 15.0, 20.0)
TAU_RS = (130.0, 65.0, 26.0, 13.0, 6.5)
L, X_MIN = 200.0, -100.0
N, DT, SEED = 10_000, 0.02, 151
DT_CHECK = ((20.0, 6.5), (5.0, 13.0), (10.0, 65.0))


def _params(beta: float, tau_r: float):
    from fpe.models import OpticalTrapParameters

    return OpticalTrapParameters(beta=beta, tau_r=tau_r, L=L, x_min=X_MIN)


def _mc(out: Path, beta: float, tau_r: float, dt: float, seed: int, n: int) -> dict:
    from langevin_check import simulate_first_passage

    key = f"b{beta:g}_t{tau_r:g}_dt{dt:g}_n{n}_s{seed}"
    r = simulate_first_passage(_params(beta, tau_r), dynamics="delayed", n=n, dt=dt, seed=seed, x_min=X_MIN,
                               checkpoint_dir=out / "checkpoints" / key)
    return {"mfpt": r.mfpt, "sem": r.sem, "clipped_fraction": r.clipped_fraction, "dt": dt, "n": n,
            "wall_s": r.wall_s}


def run_mc(out: Path, n: int) -> dict:
    """Delayed MC at every grid point (dt) and at the DT_CHECK points (dt/2)."""
    path = out / "mc.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    # Shortest arrival times (largest delta/tau_R) first: the informative rows finish early.
    jobs = [(b, t, DT, SEED) for t in sorted(TAU_RS) for b in BETAS]
    jobs[10:10] = [(b, t, DT / 2, SEED + 1) for b, t in DT_CHECK]
    for beta, tau_r, dt, seed in jobs:
        key = f"{beta:g},{tau_r:g},{dt:g}"
        if key in done and done[key]["n"] == n:
            continue
        done[key] = _mc(out, beta, tau_r, dt, seed, n)
        print(f"MC beta={beta:g} tau_R={tau_r:g} dt={dt:g}: {done[key]['mfpt']:.2f} +- {done[key]['sem']:.2f} "
              f"({done[key]['wall_s']:.0f} s)", flush=True)
        path.write_text(json.dumps(done, indent=1))
    return done


def run_fpe(out: Path) -> dict:
    """Self-consistent and delayed closures at every grid point, with the whole-call time."""
    from fpe.models.solve import optical_trap_mfpt

    path = out / "fpe.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    for tau_r in TAU_RS:
        for beta in BETAS:
            key = f"{beta:g},{tau_r:g}"
            if key in done:
                continue
            p = _params(beta, tau_r)
            sc = optical_trap_mfpt(p, closure="self-consistent")
            start = time.perf_counter()
            de = optical_trap_mfpt(p, closure="delayed")
            done[key] = {"self-consistent": sc.mfpt, "delayed": de.mfpt,
                         "closure_error_estimate": de.closure_error_estimate,
                         "grid_error_estimate": de.grid_error_estimate, "seconds": time.perf_counter() - start}
            print(f"FPE beta={beta:g} tau_R={tau_r:g}: sc {sc.mfpt:.2f}, delayed {de.mfpt:.2f} "
                  f"+- {de.closure_error_estimate:.2f} ({done[key]['seconds']:.1f} s)", flush=True)
            path.write_text(json.dumps(done, indent=1))
    return done


def table(mc: dict, fpe: dict) -> str:
    """Markdown table of the map (relative errors in %)."""
    lines = ["| δ/τ_R | βσ | delayed MC (dt = 0.02) | MC at dt/2 | self-consistent | delayed | "
             "error estimate | |delayed error|/SE | s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for tau_r in TAU_RS:
        for beta in BETAS:
            m, f = mc.get(f"{beta:g},{tau_r:g},{DT:g}"), fpe.get(f"{beta:g},{tau_r:g}")
            if m is None or f is None:
                continue
            half = mc.get(f"{beta:g},{tau_r:g},{DT / 2:g}")
            half_s = f"{half['mfpt']:.1f} ± {half['sem']:.1f}" if half else ""
            t = m["mfpt"]
            rel = {c: 100.0 * (f[c] / t - 1.0) for c in ("self-consistent", "delayed")}
            est = 100.0 * f["closure_error_estimate"] / f["delayed"]
            z = abs(f["delayed"] - t) / m["sem"] if m["sem"] > 0 else math.nan
            lines.append(f"| 1/{tau_r:g} | {beta:g} | {t:.1f} ± {m['sem']:.1f} | {half_s} | "
                         f"{rel['self-consistent']:+.1f} % | {rel['delayed']:+.1f} % | ±{est:.1f} % | "
                         f"{z:.1f} | {f['seconds']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="delayed-map", help="output and checkpoint directory")
    ap.add_argument("--stage", choices=("all", "mc", "fpe"), default="all")
    ap.add_argument("--n", type=int, default=N, help="MC particles per point")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mc = run_mc(out, args.n) if args.stage in ("all", "mc") else \
        (json.loads((out / "mc.json").read_text()) if (out / "mc.json").exists() else {})
    fpe = run_fpe(out) if args.stage in ("all", "fpe") else {}
    if fpe:
        text = table(mc, fpe)
        (out / "delayed_closure_map.md").write_text(text + "\n")
        (out / "delayed_closure_map.json").write_text(json.dumps({"mc": mc, "fpe": fpe}, indent=1))
        print(text)


if __name__ == "__main__":
    main()
