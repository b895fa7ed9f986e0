"""Validity map of the ``delayed`` closure against delayed Monte Carlo of eq. ``bl``.

Run (one command, prints the table and writes ``<out>/delayed_closure_map.md`` and ``.json``)::

    OMP_NUM_THREADS=1 python benchmarks/delayed_closure_map.py --out delayed-map

Grid: beta sigma in {2.5, 5, 10, 15, 20} x tau_R in {130, 65, 26, 13, 6.5} (delta = 1,
v0 = 1, eta0 = 0.1, D_T = 0, L = 200, 2d rotation).  Monte Carlo and Fokker--Planck
share the reflecting wall at x = -100.  The Monte Carlo is
:func:`langevin_check.simulate_first_passage` with ``dynamics="delayed"`` (exact history
buffer, intensity clipped at 0), the same call the ``validity_map`` figure makes, at
N = 1e4 and dt = 0.01 (``--dt``); the points in ``DT_CHECK`` are repeated at dt/2 with an
independent seed (dt convergence), and a run with ``--dt 0.02`` into the same folder adds a
2 dt column at every point.  Every chunk is checkpointed under
``<out>/checkpoints`` so an interrupted run resumes; ``--stage mc`` runs only the
Monte Carlo, ``--stage fpe`` only the (fast) Fokker--Planck columns and the table.

Independent ensembles (``--seed``, ``--dt``, one folder each, ``--stage mc``) are pooled by
``--stage fpe --pool FOLDER ...`` into one table (inverse-variance mean, chi2 of the runs).

``--stage diagnose`` measures where the closures' error comes from, at DIAGNOSE_POINTS: a
stationary delayed ensemble (no target, burn-in 30 delta) gives the mean velocity and the
conditional mean velocity E[xdot | phi] (64 bins); the (x, phi) Fokker--Planck problem with
that measured law is the best any orientation-only closure can do (the projection error); the
mean position from the start, x(t) - v t for t >> delta, is the start-up offset.

Columns: delayed MC mean arrival time +- SE at dt, dt/2 and 2 dt, and extrapolated to
dt -> 0 from dt and 2 dt; relative error of the self-consistent closure, of the one-state
memory alone and of the delayed closure (memory plus window correction), against the MC at
dt, and for the delayed closure against the extrapolation; the delayed closure's error
estimate (relative); wall time of the delayed-closure call (seconds, includes its memory
solves, the window correction, three x-grids and the memory-only solves of its error
estimate).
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
N, DT, SEED = 10_000, 0.01, 151
DT_CHECK = ((20.0, 6.5), (5.0, 13.0), (20.0, 13.0), (10.0, 65.0))


DIAGNOSE_POINTS = ((5.0, 6.5), (20.0, 6.5), (5.0, 65.0), (20.0, 65.0))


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


def load_mc(out: Path) -> dict:
    """Every Monte Carlo result in ``out`` (files mc*.json, keys "beta,tau_R,dt")."""
    merged: dict = {}
    for path in sorted(out.glob("mc*.json")):
        merged.update(json.loads(path.read_text()))
    return merged


def run_mc(out: Path, n: int, dt: float, seed: int = SEED) -> dict:
    """Delayed MC at every grid point (dt) and at the DT_CHECK points (dt/2)."""
    path = out / f"mc_dt{dt:g}.json"
    done = load_mc(out)  # results of earlier runs at any step size count as done
    # Shortest arrival times (largest delta/tau_R) first: the informative rows finish early.
    jobs = [(b, t, dt, seed) for t in sorted(TAU_RS) for b in BETAS]
    jobs[10:10] = [(b, t, dt / 2, seed + 1) for b, t in DT_CHECK]
    for beta, tau_r, dt, seed in jobs:
        key = f"{beta:g},{tau_r:g},{dt:g}"
        if key in done and done[key]["n"] == n:
            continue
        done[key] = _mc(out, beta, tau_r, dt, seed, n)
        print(f"MC beta={beta:g} tau_R={tau_r:g} dt={dt:g}: {done[key]['mfpt']:.2f} +- {done[key]['sem']:.2f} "
              f"({done[key]['wall_s']:.0f} s)", flush=True)
        path.write_text(json.dumps(done, indent=1))
    return done


def _memory_only_mfpt(params) -> float:
    """The level below the delayed closure (one memory state, no window correction), by the same solver path."""
    import fpe.models.solve as solve
    from fpe.models.delayed_closure import memory_velocity_law

    original = solve.memory_velocity_law
    solve.memory_velocity_law = lambda p: memory_velocity_law(p, window_correction=False)
    try:
        return solve.optical_trap_mfpt(params, closure="delayed").mfpt
    finally:
        solve.memory_velocity_law = original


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
            memory = _memory_only_mfpt(p)
            start = time.perf_counter()
            de = optical_trap_mfpt(p, closure="delayed")
            done[key] = {"self-consistent": sc.mfpt, "memory": memory, "delayed": de.mfpt,
                         "closure_error_estimate": de.closure_error_estimate,
                         "grid_error_estimate": de.grid_error_estimate, "seconds": time.perf_counter() - start}
            print(f"FPE beta={beta:g} tau_R={tau_r:g}: sc {sc.mfpt:.2f}, delayed {de.mfpt:.2f} "
                  f"+- {de.closure_error_estimate:.2f} ({done[key]['seconds']:.1f} s)", flush=True)
            path.write_text(json.dumps(done, indent=1))
    return done


def table(mc: dict, fpe: dict, dt: float) -> str:
    """Markdown table of the map (relative errors in %).

    The reference is the MC at ``dt``; where a second step size exists, also the first-order
    extrapolation to dt -> 0 from the two finest of dt/2, dt, 2 dt, 2 T(h) - T(2 h) (the Euler
    scheme has weak order 1), with its standard error.
    """
    lines = [f"| δ/τ_R | βσ | delayed MC, dt = {dt:g} | dt/2 | 2 dt | extrapolated dt → 0 | self-consistent | "
             "one memory state | delayed | delayed vs extrapolated | error estimate | s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def run(beta: float, tau_r: float, step: float) -> dict | None:
        return mc.get(f"{beta:g},{tau_r:g},{step:g}")

    def cell(r: dict | None) -> str:
        return f"{r['mfpt']:.1f} ± {r['sem']:.1f}" if r else ""

    for tau_r in TAU_RS:
        for beta in BETAS:
            m, f = run(beta, tau_r, dt), fpe.get(f"{beta:g},{tau_r:g}")
            if m is None or f is None:
                continue
            half, coarse = run(beta, tau_r, dt / 2), run(beta, tau_r, 2 * dt)
            t = m["mfpt"]
            rel = {c: 100.0 * (f[c] / t - 1.0) for c in ("self-consistent", "memory", "delayed")}
            extrapolated, versus = "", ""
            pair = (half, m) if half else ((m, coarse) if coarse else None)
            if pair:
                t0 = 2.0 * pair[0]["mfpt"] - pair[1]["mfpt"]
                se0 = math.hypot(2.0 * pair[0]["sem"], pair[1]["sem"])
                extrapolated = f"{t0:.1f} ± {se0:.1f}"
                versus = f"{100.0 * (f['delayed'] / t0 - 1.0):+.1f} ± {100.0 * se0 / t0:.1f} %"
            est = 100.0 * f["closure_error_estimate"] / f["delayed"]
            lines.append(f"| 1/{tau_r:g} | {beta:g} | {cell(m)} | {cell(half)} | {cell(coarse)} | "
                         f"{extrapolated} | {rel['self-consistent']:+.1f} % | {rel['memory']:+.1f} % | "
                         f"{rel['delayed']:+.1f} % | {versus} | "
                         f"±{est:.1f} % | {f['seconds']:.1f} |")
    return "\n".join(lines)


def pooled_table(folders: list[Path], fpe: dict) -> str:
    """Markdown table of the closures against the inverse-variance pool of every folder's reference column.

    Each folder holds one ``--stage mc`` run (its own ``--seed`` and ``--dt``); the pool's standard
    error is (sum 1/SE^2)^-1/2, and chi2 (folders - 1 degrees of freedom) says whether the runs agree.
    """
    runs = []
    for folder in folders:
        mc = load_mc(folder)
        steps = {float(k.split(",")[2]) for k in mc}
        runs.append((folder, mc, max(steps, key=lambda h: sum(k.endswith(f",{h:g}") for k in mc))))
    header = " | ".join(f"MC dt = {h:g} ({folder.name})" for folder, _, h in runs)
    lines = [f"| δ/τ_R | βσ | {header} | pooled | self-consistent | one memory state | delayed | z | χ² | "
             "error estimate |", "|---|---|" + "---|" * (len(runs) + 7)]
    for tau_r in TAU_RS:
        for beta in BETAS:
            f = fpe.get(f"{beta:g},{tau_r:g}")
            values = [mc.get(f"{beta:g},{tau_r:g},{h:g}") for _, mc, h in runs]
            if f is None or any(v is None for v in values):
                continue
            weights = [1.0 / v["sem"] ** 2 for v in values]
            mean = sum(w * v["mfpt"] for w, v in zip(weights, values, strict=True)) / sum(weights)
            se = sum(weights) ** -0.5
            chi2 = sum(((v["mfpt"] - mean) / v["sem"]) ** 2 for v in values)
            rel = {c: 100.0 * (f[c] / mean - 1.0) for c in ("self-consistent", "memory", "delayed")}
            cells = " | ".join(f"{v['mfpt']:.1f} ± {v['sem']:.1f}" for v in values)
            lines.append(f"| 1/{tau_r:g} | {beta:g} | {cells} | {mean:.1f} ± {se:.1f} | "
                         f"{rel['self-consistent']:+.1f} % | {rel['memory']:+.1f} % | **{rel['delayed']:+.1f} %** | "
                         f"{(f['delayed'] - mean) / se:+.1f} | {chi2:.1f} | "
                         f"±{100.0 * f['closure_error_estimate'] / f['delayed']:.1f} % |")
    return "\n".join(lines)


def _projected_mfpt(params, angles, velocity) -> float:
    """MFPT of the (x, phi) model with the tabulated x-velocity law velocity(phi) (default grids)."""
    import numpy as np

    from fpe import DriftDiffusionModel, assemble_generator
    from fpe.engine.boundary import Absorbing, Reflecting
    from fpe.models.optical_trap import optical_trap_grid, resolve_resolution
    from fpe.models.solve import refined_mfpt

    table_phi, table_v = np.r_[angles, angles[0] + 2 * np.pi], np.r_[velocity, velocity[0]]

    def law(phi):
        return np.interp(np.mod(phi - angles[0], 2 * np.pi) + angles[0], table_phi, table_v)

    model = DriftDiffusionModel(("x", "phi"), lambda x, phi: (law(phi), 0.0), lambda x, phi: {(1, 1): params.d_rot})
    res = resolve_resolution("default")

    def build(factor):
        grid = optical_trap_grid(params, coords="x,phi", resolution=res.coarsened(factor))
        return assemble_generator(grid, model, {"x": (Reflecting(), Absorbing("target"))})

    return refined_mfpt(build, {"x": 0.0}, factors=[4, 2, 1], moments=1, method="auto", paper_formula=math.nan,
                        closure="measured", coords="x,phi", resolution="default", started=time.perf_counter()).mfpt


class _StationaryDelayed:
    """Euler--Maruyama of eq. ``bl`` (2d, D_T = 0, clipped intensity, no target, no wall).

    The same scheme as :mod:`langevin_check.delayed` (exact ring buffer of m = delta/dt past
    positions, I = max(0, 1 + beta Delta), x += I (v0 cos phi - eta0 Delta) dt), written out
    here because the diagnosis needs the window displacement and orientation of every particle
    at every step, which the first-passage runner does not expose.
    """

    def __init__(self, params, n: int, dt: float, seed: int) -> None:
        import numpy as np

        self.p, self.dt = params, dt
        self.rng = np.random.default_rng(seed)
        self.m = round(params.delay / dt)
        self.x = np.zeros(n)
        self.phi = self.rng.uniform(0.0, 2.0 * np.pi, n)
        self.history = np.zeros((self.m, n))
        self.k = 0
        self.velocity = np.zeros(n)
        self.window = np.zeros(n)
        self.heading = self.phi

    def step(self) -> None:
        import numpy as np

        p = self.p
        slot = self.history[self.k % self.m]
        self.window = self.x - slot
        slot[:] = self.x
        intensity = np.maximum(0.0, 1.0 + p.beta * self.window)
        self.velocity = intensity * (p.v0 * np.cos(self.phi) - p.eta0 * self.window)
        self.x = self.x + self.velocity * self.dt
        self.heading = self.phi  # the orientation this step's velocity used
        self.phi = self.phi + np.sqrt(2.0 * p.d_rot * self.dt) * self.rng.standard_normal(self.x.size)
        self.k += 1


def diagnose(out: Path, mc: dict, dt: float) -> str:
    """Stationary velocity statistics of the delayed model and the projection test (module docstring)."""
    import numpy as np

    from fpe.models.delayed_closure import memory_velocity_law

    rows = ["| δ/τ_R | βσ | v̄ delayed (stationary) | v̄ self-consistent | v̄ delayed closure | "
            "mean E[Δ\\|φ] | mean sd(Δ\\|φ) | memory closure: mean sd(w\\|φ) | start-up delay (δ) | "
            "MFPT, measured E[ẋ\\|φ] on (x, φ) | delayed MC |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    n, step, bins = 8000, 0.01, 64
    for beta, tau_r in DIAGNOSE_POINTS:
        params = _params(beta, tau_r)
        sim = _StationaryDelayed(params, n, step, seed=11)
        times, means = [], []
        for k in range(int(30 / step)):
            sim.step()
            if k % 50 == 49:
                times.append((k + 1) * step)
                means.append(float(sim.x.mean()))
        start_x = sim.x.copy()
        sums = {key: np.zeros(bins) for key in ("count", "v", "w", "w2")}
        for k in range(int(40 / step)):
            sim.step()
            if k % 5 == 0:
                which = (np.mod(sim.heading, 2 * np.pi) / (2 * np.pi) * bins).astype(int) % bins
                for key, values in (("count", 1.0), ("v", sim.velocity), ("w", sim.window),
                                    ("w2", sim.window**2)):
                    np.add.at(sums[key], which, values)
        v_bar = float((sim.x - start_x).mean() / 40.0)
        measured = sums["v"] / sums["count"]
        measured = 0.5 * (measured + measured[::-1])  # phi -> -phi symmetry of the bins
        mean_window = sums["w"] / sums["count"]
        spread = float(np.mean(np.sqrt(np.maximum(sums["w2"] / sums["count"] - mean_window**2, 0.0))))
        centres = (np.arange(bins) + 0.5) / bins * 2 * np.pi
        late = np.asarray(times) >= 10.0
        offset = float(np.mean(np.asarray(means)[late] - v_bar * np.asarray(times)[late]) / v_bar)
        law = memory_velocity_law(params)
        projected = _projected_mfpt(params, centres, measured)
        ref = mc.get(f"{beta:g},{tau_r:g},{dt:g}") or mc.get(f"{beta:g},{tau_r:g},{2 * dt:g}")
        ref_s = f"{ref['mfpt']:.1f} ± {ref['sem']:.1f}" if ref else ""
        rows.append(f"| 1/{tau_r:g} | {beta:g} | {v_bar:.3f} | {law.self_consistent_mean_velocity:.3f} | "
                    f"{law.mean_velocity:.3f} | {float(mean_window.mean()):.2f} | {spread:.2f} | "
                    f"{law.memory_spread:.2f} | {-offset:+.2f} | "
                    f"{projected:.1f} | {ref_s} |")
        print(rows[-1], flush=True)
    text = "\n".join(rows)
    (out / "diagnosis.md").write_text(text + "\n")
    return text


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="delayed-map", help="output and checkpoint directory")
    ap.add_argument("--stage", choices=("all", "mc", "fpe", "diagnose"), default="all")
    ap.add_argument("--n", type=int, default=N, help="MC particles per point")
    ap.add_argument("--dt", type=float, default=DT, help="MC time step (delta) of the reference column")
    ap.add_argument("--seed", type=int, default=SEED, help="MC seed of the reference column (dt/2: seed + 1)")
    ap.add_argument("--pool", nargs="+", type=Path, default=None,
                    help="with --stage fpe: also tabulate the closures against the pool of these folders' MC")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.stage in ("all", "mc"):
        run_mc(out, args.n, args.dt, args.seed)
    mc = load_mc(out)
    if args.stage == "diagnose":
        print(diagnose(out, mc, args.dt))
        return
    fpe = run_fpe(out) if args.stage in ("all", "fpe") else {}
    if fpe:
        text = table(mc, fpe, args.dt)
        (out / "delayed_closure_map.md").write_text(text + "\n")
        (out / "delayed_closure_map.json").write_text(json.dumps({"mc": mc, "fpe": fpe}, indent=1))
        print(text)
        if args.pool:
            pooled = pooled_table(args.pool, fpe)
            (out / "delayed_closure_pooled.md").write_text(pooled + "\n")
            print(pooled)


if __name__ == "__main__":
    main()
