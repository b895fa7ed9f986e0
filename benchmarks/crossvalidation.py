"""Cross-validation study: Langevin Monte Carlo versus the Fokker--Planck solves and the closed forms.

Run (full study, ~15 min with 2 workers on a loaded 2-core machine)::

    nice -n 10 python benchmarks/crossvalidation.py --out crossvalidation-results --workers 2

or ``--quick`` for a smoke run (~1.5 min, small N, few points).  Stages (``--stages``,
plus ``report``, which writes ``<out>/tables.md`` from the finished stages):

``markov``
    MC of each Markov model against its reference at N = 1e4: linear-closure MC vs FPE
    ``linear``, self-consistent MC vs FPE ``self-consistent``, coarse-grained MC vs the
    analytic mean with the wall (:func:`fpe.models.formulas.coarse_grained_mean_arrival_time`)
    and, for the KS test, the FPE ``coarse-grained`` distribution.  MC and FPE use the
    same reflecting wall x_min = -100.
``dtcheck``
    The ``markov`` runs of one point repeated at dt/2 (independent seed): the
    time-discretisation bias must be below ~1 SE.
``order``
    Weak order of the delayed integrator at beta = 20 (dt, dt/2, dt/4), for a
    low-variance observable (phi0 = 0, L = 20) and for the uniform start at L = 100.
``table``
    The paper's grid beta in {5, 10, 15, 20}, L in {100, 250, 500, 1000}, 2d and 3d:
    delayed MC (no wall, as in the paper) vs each closure (FPE, wall at -100 and -300)
    vs the paper's formula.
``wall``
    Delayed MC with the wall at x_min = -100 on the same random streams as the
    no-wall run (the difference is exactly the wall's effect).

Every MC run is checkpointed under ``<out>/checkpoints/<key>`` (a rerun resumes), every
finished stage is written to ``<out>/<stage>.csv`` and ``<out>/<stage>.json`` and is not
recomputed on a rerun unless ``--force``.  Units: sigma and delta.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fpe.models.formulas import coarse_grained_mean_arrival_time
from fpe.models.optical_trap import Resolution
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_arrival, optical_trap_mfpt, paper_formula_for
from langevin_check import compare_with_distribution, simulate_first_passage
from langevin_check.statistics import weak_order

# --------------------------------------------------------------------------------------
# configuration (imported by tests/test_crossvalidation.py: one source of truth)
# --------------------------------------------------------------------------------------
X_MIN = -100.0
#: Markov dynamics -> FPE closure.
MODELS = {"linear": "linear", "self-consistent": "self-consistent", "coarse-grained": "coarse-grained"}
#: (beta, L, rotation) of the Markov comparisons.
MARKOV_POINTS = [(5.0, 50.0, "2d"), (10.0, 100.0, "2d"), (20.0, 100.0, "2d"), (10.0, 100.0, "3d")]
MARKOV_N = 10_000
MARKOV_DT = 0.02
MARKOV_SEED = 1000
#: Point of the dt/2 check (largest velocities: beta = 20).
DTCHECK_POINT = (20.0, 100.0, "2d")
CHUNK = 2500
#: FPE resolutions of the arrival-time distributions used by the KS tests (the MFPT is
#: always the Richardson-extrapolated value at the "default" preset).  With D_T = 0 the
#: generator's upwinded x-transport smears the ballistic arrival front t ~ L / max g (the
#: CDF there converges like dx^1/2), so the small-delay and self-consistent distributions
#: come from the semi-Lagrangian split solver (``forward="split"``, sharp front); the KS
#: test is run against the finer grid and, as a check, the coarser one.  The coarse-grained
#: model (D > 0 in x) uses the generator and the Richardson combination 2 F_h - F_2h.
KS_RESOLUTIONS = (Resolution(n_x=512, n_angle=48, n_y=8), Resolution(n_x=1024, n_angle=48, n_y=8))
KS_QUICK = (Resolution(n_x=128, n_angle=48, n_y=8), Resolution(n_x=256, n_angle=48, n_y=8))

TABLE_BETAS = (5.0, 10.0, 15.0, 20.0)
TABLE_LS = (100.0, 250.0, 500.0, 1000.0)
TABLE_DT = 0.01
TABLE_SEED = 5000
ORDER_BETA = 20.0
ORDER_SEED = 9000


def table_n(L: float, rotation: str) -> int:
    """Particles per table point: 1e3 (the paper's statistic), 2e3 where cheap (2d, L <= 250)."""
    return 2000 if (rotation == "2d" and L <= 250.0) else 1000


def markov_seed(index: int, model: str, dt: float) -> int:
    """Distinct, reproducible root seed of one Markov run."""
    return MARKOV_SEED + 100 * index + 10 * list(MODELS).index(model) + (0 if dt == MARKOV_DT else 5)


def point_params(beta: float, L: float, rotation: str, x_min: float = X_MIN) -> OpticalTrapParameters:
    """Paper parameters (v0 = 1, eta0 = 0.1, tau_r = 65, delta = 1, D_T = 0) at (beta, L, rotation)."""
    return OpticalTrapParameters(beta=beta, L=L, rotation=rotation, x_min=x_min)


def _key(*parts: Any) -> str:
    return "_".join(str(p).replace(".", "p").replace("-", "m") for p in parts)


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def fpe_mfpt(params: OpticalTrapParameters, closure: str, resolution: str = "default") -> dict[str, Any]:
    """Richardson-extrapolated FPE MFPT with its grid-error estimate and wall diagnostic."""
    r = optical_trap_mfpt(params, closure=closure, resolution=resolution)
    wall = r.result.diagnostics.get("wall_layer_fraction") or {}
    return {"mfpt": r.mfpt, "grid_err": r.grid_error_estimate, "order_dx": r.observed_order,
            "wall_layer_fraction": float(wall.get("x.lower", float("nan"))), "fpe_s": r.wall_s}


def mc_summary(r) -> dict[str, Any]:
    """The numbers of a MonteCarloResult that go into the tables."""
    return {"mc_mean": r.mfpt, "mc_se": r.sem, "n": r.n, "arrived": r.arrived, "censored": r.censored,
            "clipped_fraction": r.clipped_fraction, "breakdown_fraction": r.breakdown_fraction,
            "dt": r.dt, "seed": r.seed, "mc_s": r.wall_s, "chunks_loaded": r.chunks_loaded}


def markov_run(params: OpticalTrapParameters, model: str, *, n: int, dt: float, seed: int,
               workers: int = 1, checkpoint_dir: str | Path | None = None):
    """One Markov-model MC run with the FPE wall (same x_min in MC and FPE)."""
    return simulate_first_passage(params, dynamics=model, n=n, dt=dt, seed=seed, x_min=params.x_min,
                                  t_max=None, workers=workers, chunk_size=CHUNK, checkpoint_dir=checkpoint_dir)


class TabulatedCDF:
    """A CDF on a time grid (the reference interface of compare_with_distribution)."""

    def __init__(self, t: np.ndarray, cdf: np.ndarray, mean: float) -> None:
        self.t, self.cdf, self.mean = t, cdf, mean


def extrapolated_cdf(coarse, fine, mean: float) -> TabulatedCDF:
    """First-order Richardson combination 2 F_h - F_2h on the union time grid, made a CDF again."""
    t = np.union1d(coarse.t, fine.t)
    f_h = np.interp(t, fine.t, fine.cdf)
    f_2h = np.interp(t, coarse.t, coarse.cdf)
    cdf = np.maximum.accumulate(np.clip(2.0 * f_h - f_2h, 0.0, 1.0))
    return TabulatedCDF(t, cdf, mean)


def markov_reference(params: OpticalTrapParameters, model: str, *, resolution: str = "default",
                     ks_resolutions=KS_RESOLUTIONS) -> tuple[dict[str, Any], list[Any]]:
    """Reference mean (FPE or analytic) and the FPE arrival distributions for the KS tests.

    Returns the reference record and [F_finest, 2 F_h - F_2h].
    """
    closure = MODELS[model]
    ref = fpe_mfpt(params, closure, resolution)
    if model == "coarse-grained":
        ref["fpe_mfpt"] = ref["mfpt"]
        ref["mfpt"] = coarse_grained_mean_arrival_time(params, wall=True)
        ref["grid_err"] = 0.0
        ref["reference"] = "analytic (wall)"
    else:
        ref["reference"] = f"FPE {closure}"
    t0 = time.perf_counter()
    forward = "generator" if model == "coarse-grained" else "split"
    dists = [optical_trap_arrival(params, closure=closure, resolution=r, forward=forward) for r in ks_resolutions]
    ref["ks_fpe_s"] = time.perf_counter() - t0
    ref["ks_n_x"] = ks_resolutions[-1].n_x
    ref["ks_forward"] = forward
    ref["ks_dist_mean"] = dists[-1].mean
    check = dists[0] if forward == "split" else extrapolated_cdf(dists[0], dists[1], dists[-1].mean)
    return ref, [dists[-1], check]


def front_time(params: OpticalTrapParameters, model: str) -> float:
    """Ballistic arrival front L / max g(e_x) of a closure (0 for the coarse-grained model)."""
    if model == "coarse-grained":
        return 0.0
    from fpe.models.closures import closure_law

    e = np.linspace(-1.0, 1.0, 2001)
    return params.L / float(np.max(closure_law(MODELS[model], params).x_velocity(e)))


def truncated_ks(times: np.ndarray, dist, t_c: float) -> dict[str, float]:
    """KS test of the arrivals after t_c against F conditioned on T > t_c, and the mass before t_c.

    The FPE's first-order upwinding (D_T = 0) smears the ballistic front; beyond
    t_c = 2 L / max g the CDF is grid-converged, so this tests the rest of the distribution.
    ``mass_z`` is the binomial z of the MC fraction arrived by t_c against the FPE's F(t_c).
    """
    from scipy import stats

    times = np.asarray(times, dtype=float)
    f_c = float(np.interp(t_c, dist.t, dist.cdf, left=0.0))
    late = times[times > t_c]

    def conditional(t):
        return np.clip((np.interp(t, dist.t, dist.cdf, left=0.0) - f_c) / (1.0 - f_c), 0.0, 1.0)

    ks = stats.kstest(late, conditional)
    frac = 1.0 - late.size / times.size
    sd = math.sqrt(max(f_c * (1.0 - f_c), 1e-12) / times.size)
    return {"t_c": t_c, "ks_D_late": float(ks.statistic), "ks_p_late": float(ks.pvalue),
            "mc_frac_before_t_c": frac, "fpe_frac_before_t_c": f_c, "mass_z": (frac - f_c) / sd}


def compare(mc, ref: dict[str, Any], dists, t_c: float = 0.0) -> dict[str, Any]:
    """z of the MC mean against the reference mean (SE and grid error combined) and the KS tests."""
    ks = compare_with_distribution(mc, dists[0])
    ks_x = compare_with_distribution(mc, dists[1])
    combined = math.sqrt(mc.sem**2 + ref["grid_err"] ** 2)
    # where the KS distance is attained (the ballistic front if the FPE grid is at fault)
    ts = np.sort(mc.times)
    gap = np.abs(np.interp(ts, dists[0].t, dists[0].cdf) - np.arange(1, ts.size + 1) / ts.size)
    row = {"z": (mc.mfpt - ref["mfpt"]) / combined, "ks_D": ks.ks_statistic, "ks_p": ks.ks_pvalue,
           "ks_t_at_D": float(ts[np.argmax(gap)]), "mc_t01": float(np.percentile(ts, 1)),
           "ks_D_check": ks_x.ks_statistic, "ks_p_check": ks_x.ks_pvalue,
           "rel_diff": mc.mfpt / ref["mfpt"] - 1.0}
    row.update(truncated_ks(mc.times, dists[0], 2.0 * t_c) if t_c > 0 else
               {"t_c": 0.0, "ks_D_late": ks.ks_statistic, "ks_p_late": ks.ks_pvalue,
                "mc_frac_before_t_c": 0.0, "fpe_frac_before_t_c": 0.0, "mass_z": 0.0})
    return row


class Study:
    """Stage runner with per-stage CSV/JSON output and per-run checkpoints."""

    def __init__(self, out: Path, *, quick: bool, workers: int, force: bool) -> None:
        self.out, self.quick, self.workers, self.force = out, quick, workers, force
        self.out.mkdir(parents=True, exist_ok=True)
        self.ckpt = out / "checkpoints"

    def log(self, *msg: Any) -> None:
        print(f"[{time.strftime('%H:%M:%S')}]", *msg, flush=True)

    def done(self, stage: str) -> list[dict[str, Any]] | None:
        path = self.out / f"{stage}.json"
        if path.exists() and not self.force:
            return json.loads(path.read_text())["rows"]
        return None

    def save(self, stage: str, rows: list[dict[str, Any]], wall_s: float, **extra: Any) -> None:
        keys: list[str] = []
        for row in rows:
            keys += [k for k in row if k not in keys]
        with open(self.out / f"{stage}.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: row.get(k, "") for k in keys})
        payload = {"stage": stage, "quick": self.quick, "wall_s": wall_s, "rows": rows, **extra}
        tmp = self.out / f"{stage}.json.tmp"
        tmp.write_text(json.dumps(payload, indent=1, default=float))
        tmp.replace(self.out / f"{stage}.json")
        self.log(f"stage {stage} done in {wall_s:.0f} s -> {self.out / (stage + '.csv')}")

    # ---------------------------------------------------------------- markov / dtcheck
    def markov(self, stage: str = "markov") -> list[dict[str, Any]]:
        if (rows := self.done(stage)) is not None:
            return rows
        start, rows = time.perf_counter(), []
        n = 2000 if self.quick else MARKOV_N
        if stage == "markov":
            todo = [(i, pt, MARKOV_DT) for i, pt in enumerate(MARKOV_POINTS)]
            if self.quick:
                todo = todo[1:2]
        else:
            todo = [(MARKOV_POINTS.index(DTCHECK_POINT), DTCHECK_POINT, MARKOV_DT / 2.0)]
        for index, (beta, L, rotation), dt in todo:
            params = point_params(beta, L, rotation)
            for model in MODELS:
                ref, dists = markov_reference(params, model,
                                              ks_resolutions=KS_QUICK if self.quick else KS_RESOLUTIONS)
                seed = markov_seed(index, model, dt)
                mc = markov_run(params, model, n=n, dt=dt, seed=seed, workers=self.workers,
                                checkpoint_dir=self.ckpt / _key(stage, model, beta, L, rotation, dt, n))
                row = {"beta": beta, "L": L, "rotation": rotation, "x_min": X_MIN, "model": model,
                       **ref, **mc_summary(mc),
                       **compare(mc, ref, dists, front_time(params, model))}
                rows.append(row)
                self.log(f"{stage} {model:15s} beta={beta:g} L={L:g} {rotation} dt={dt:g}: "
                         f"MC {mc.mfpt:.3f} +- {mc.sem:.3f}  ref {ref['mfpt']:.3f}  z={row['z']:+.2f} "
                         f"KS p={row['ks_p']:.3f} (check {row['ks_p_check']:.3f}, D at t={row['ks_t_at_D']:.2f}; "
                         f"T>{row['t_c']:.1f}: p={row['ks_p_late']:.3f}, mass z={row['mass_z']:+.1f})  "
                         f"({mc.wall_s:.0f} s)")
        self.save(stage, rows, time.perf_counter() - start)
        return rows

    # ---------------------------------------------------------------- weak order
    def order(self) -> list[dict[str, Any]]:
        if (rows := self.done("order")) is not None:
            return rows
        start, rows, estimates = time.perf_counter(), [], []
        setups = [
            # (label, L, phi0, n, dts): phi0 = 0 removes the orientation-turning variance.
            ("phi0=0", 20.0, 0.0, 20_000 if self.quick else 200_000, (0.04, 0.02, 0.01, 0.005)),
            ("uniform", 100.0, None, 1000 if self.quick else 10_000, (0.04, 0.02, 0.01)),
        ]
        for label, L, phi0, n, dts in setups:
            params = point_params(ORDER_BETA, L, "2d")
            runs = []
            for k, dt in enumerate(dts):
                seed = ORDER_SEED + 10 * (label == "uniform") + k   # independent streams per level
                r = simulate_first_passage(params, dynamics="delayed", n=n, dt=dt, seed=seed, phi0=phi0,
                                           workers=self.workers, chunk_size=max(CHUNK, n // 8),
                                           checkpoint_dir=self.ckpt / _key("order", label, L, dt, n))
                runs.append(r)
                rows.append({"start": label, "beta": ORDER_BETA, "L": L, **mc_summary(r)})
                self.log(f"order {label} L={L:g} dt={dt:g}: {r.mfpt:.5f} +- {r.sem:.5f} ({r.wall_s:.0f} s)")
            for j in range(len(dts) - 2):
                w = weak_order(dts[j:j + 3], [r.mfpt for r in runs[j:j + 3]], [r.sem for r in runs[j:j + 3]])
                estimates.append({"start": label, "L": L, "n": n, "dts": list(w.dts), "means": list(w.means),
                                  "sems": list(w.sems), "order": w.order, "order_se": w.order_sem,
                                  "richardson_mean": w.richardson_mean, "richardson_se": w.richardson_sem,
                                  "extrapolation_order": w.extrapolation_order,
                                  "diff_1": w.means[0] - w.means[1],
                                  "diff_1_se": math.hypot(w.sems[0], w.sems[1]),
                                  "diff_2": w.means[1] - w.means[2],
                                  "diff_2_se": math.hypot(w.sems[1], w.sems[2])})
                self.log("weak order", estimates[-1])
        self.save("order", rows, time.perf_counter() - start, estimates=estimates)
        return rows

    # ---------------------------------------------------------------- paper table
    def table(self) -> list[dict[str, Any]]:
        if (rows := self.done("table")) is not None:
            return rows
        start, rows = time.perf_counter(), []
        betas, Ls = (TABLE_BETAS, TABLE_LS) if not self.quick else ((10.0, 20.0), (100.0,))
        for rotation in ("2d", "3d"):
            for L in Ls:
                for beta in betas:
                    params = point_params(beta, L, rotation)
                    n = table_n(L, rotation) // (4 if self.quick else 1)
                    seed = TABLE_SEED + int(beta) * 10 + int(L) * 1000 + (1 if rotation == "3d" else 0)
                    mc = simulate_first_passage(params, dynamics="delayed", n=n, dt=TABLE_DT, seed=seed,
                                                x_min=None, t_max=None, workers=self.workers, chunk_size=CHUNK,
                                                checkpoint_dir=self.ckpt / _key("table", beta, L, rotation, n))
                    row = {"beta": beta, "L": L, "rotation": rotation, **mc_summary(mc),
                           "feedback_number": params.feedback_number, "paper": paper_formula_for(params),
                           "cg_nowall": coarse_grained_mean_arrival_time(params, wall=False),
                           "cg_wall": coarse_grained_mean_arrival_time(params, wall=True)}
                    for closure in ("linear", "self-consistent", "coarse-grained"):
                        f = fpe_mfpt(params, closure, "coarse" if self.quick else "default")
                        tag = {"linear": "lin", "self-consistent": "sc", "coarse-grained": "cg"}[closure]
                        row.update({f"fpe_{tag}": f["mfpt"], f"fpe_{tag}_err": f["grid_err"],
                                    f"fpe_{tag}_wall_layer": f["wall_layer_fraction"]})
                        if closure != "coarse-grained":
                            g = fpe_mfpt(point_params(beta, L, rotation, x_min=-300.0), closure,
                                         "coarse" if self.quick else "default")
                            row[f"fpe_{tag}_xmin300"] = g["mfpt"]
                    row["z_delayed_vs_sc"] = (mc.mfpt - row["fpe_sc"]) / mc.sem
                    rows.append(row)
                    self.log(f"table {rotation} L={L:g} beta={beta:g}: delayed {mc.mfpt:.1f} +- {mc.sem:.1f} "
                             f"(clip {mc.clipped_fraction:.2%}) sc {row['fpe_sc']:.1f} lin {row['fpe_lin']:.1f} "
                             f"cg {row['fpe_cg']:.1f} paper {row['paper']:.1f} ({mc.wall_s:.0f} s)")
        self.save("table", rows, time.perf_counter() - start)
        return rows

    # ---------------------------------------------------------------- wall effect on the delayed MC
    def wall(self) -> list[dict[str, Any]]:
        if (rows := self.done("wall")) is not None:
            return rows
        start, rows = time.perf_counter(), []
        points = [(5.0, 100.0, "2d"), (5.0, 1000.0, "2d")] if not self.quick else [(10.0, 100.0, "2d")]
        for beta, L, rotation in points:
            params = point_params(beta, L, rotation)
            n = table_n(L, rotation) // (4 if self.quick else 1)
            seed = TABLE_SEED + int(beta) * 10 + int(L) * 1000
            out = {}
            for label, x_min in (("nowall", None), ("wall", X_MIN)):
                # identical configuration except x_min: same streams, paths differ only after a wall contact
                out[label] = simulate_first_passage(
                    params, dynamics="delayed", n=n, dt=TABLE_DT, seed=seed, x_min=x_min, t_max=None,
                    workers=self.workers, chunk_size=CHUNK,
                    checkpoint_dir=self.ckpt / _key("table" if x_min is None else "wall", beta, L, rotation, n))
            a, b = out["nowall"].times, out["wall"].times
            diff = a - b
            rows.append({"beta": beta, "L": L, "rotation": rotation, "n": n,
                         "nowall_mean": out["nowall"].mfpt, "nowall_se": out["nowall"].sem,
                         "wall_mean": out["wall"].mfpt, "wall_se": out["wall"].sem,
                         "paired_diff": float(diff.mean()),
                         "paired_diff_se": float(diff.std(ddof=1) / math.sqrt(diff.size)),
                         "particles_changed": int(np.count_nonzero(diff != 0.0))})
            self.log("wall", rows[-1])
        self.save("wall", rows, time.perf_counter() - start)
        return rows

    # ---------------------------------------------------------------- markdown tables
    def report(self) -> str:
        """Markdown tables of every finished stage (written to <out>/tables.md)."""
        def load(stage):
            path = self.out / f"{stage}.json"
            return json.loads(path.read_text()) if path.exists() else None

        def f(x, nd=2):
            return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"

        lines: list[str] = []
        for stage in ("markov", "dtcheck"):
            data = load(stage)
            if not data:
                continue
            lines += [f"### {stage}", "",
                      "| model | beta | L | rot | dt | N | MC mean ± SE | reference | z | KS p (full) "
                      "| KS p (check: n_x/2 split, or 2F_h−F_2h) | FPE forward | t_c | KS p (T>t_c) | mass z | MC s |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for r in data["rows"]:
                ref = f"{f(r['mfpt'], 3)} ± {f(r['grid_err'], 3)} ({r['reference']})"
                lines.append(f"| {r['model']} | {r['beta']:g} | {r['L']:g} | {r['rotation']} | {r['dt']:g} | {r['n']} "
                             f"| {f(r['mc_mean'], 3)} ± {f(r['mc_se'], 3)} | {ref} | {r['z']:+.2f} | {r['ks_p']:.3g} "
                             f"| {r.get('ks_p_check', float('nan')):.3g} | {r.get('ks_forward', 'generator')} "
                             f"| {r['t_c']:.1f} | {r['ks_p_late']:.3g} | {r['mass_z']:+.1f} "
                             f"| {r['mc_s']:.0f} |")
            lines.append("")
        data = load("order")
        if data:
            lines += ["### order (delayed, beta = 20)", "",
                      "| start | L | N | dt | MFPT ± SE | clipped |", "|---|---|---|---|---|---|"]
            for r in data["rows"]:
                lines.append(f"| {r['start']} | {r['L']:g} | {r['n']} | {r['dt']:g} | {f(r['mc_mean'], 5)} ± "
                             f"{f(r['mc_se'], 5)} | {r['clipped_fraction']:.3%} |")
            lines += ["", "| start | dts | m1−m2 | m2−m3 | order p ± SE | Richardson mean ± SE |",
                      "|---|---|---|---|---|---|"]
            for e in data["estimates"]:
                lines.append(f"| {e['start']} | {', '.join(f'{d:g}' for d in e['dts'])} | {e['diff_1']:+.5f} ± "
                             f"{e['diff_1_se']:.5f} | {e['diff_2']:+.5f} ± {e['diff_2_se']:.5f} | "
                             f"{f(e['order'])} ± {f(e['order_se'])} | {f(e['richardson_mean'], 5)} ± "
                             f"{f(e['richardson_se'], 5)} |")
            lines.append("")
        data = load("table")
        if data:
            lines += ["### table (delayed MC, no wall, dt = 0.01)", "",
                      "| rot | L | beta | N | delayed MC ± SE | clipped | FPE self-consistent | z(del−sc) "
                      "| FPE linear (fl) | FPE coarse-grained | paper | sc: x_min −300 − (−100) "
                      "| lin: x_min −300 − (−100) | wall layer (sc) |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for r in data["rows"]:
                lines.append(
                    f"| {r['rotation']} | {r['L']:g} | {r['beta']:g} | {r['n']} | {f(r['mc_mean'], 1)} ± "
                    f"{f(r['mc_se'], 1)} | {r['clipped_fraction']:.2%} | {f(r['fpe_sc'], 1)} | "
                    f"{r['z_delayed_vs_sc']:+.1f} | {f(r['fpe_lin'], 1)} | {f(r['fpe_cg'], 1)} | {f(r['paper'], 0)} | "
                    f"{r['fpe_sc_xmin300'] - r['fpe_sc']:+.3f} | {r['fpe_lin_xmin300'] - r['fpe_lin']:+.4f} | "
                    f"{r['fpe_sc_wall_layer']:.1e} |")
            lines.append("")
        data = load("wall")
        if data:
            lines += ["### wall (delayed MC, same streams with and without x_min = -100)", "",
                      "| beta | L | N | no wall | wall | paired diff ± SE | particles changed |",
                      "|---|---|---|---|---|---|---|"]
            for r in data["rows"]:
                lines.append(f"| {r['beta']:g} | {r['L']:g} | {r['n']} | {f(r['nowall_mean'], 2)} ± "
                             f"{f(r['nowall_se'], 2)} | {f(r['wall_mean'], 2)} ± {f(r['wall_se'], 2)} | "
                             f"{r['paired_diff']:+.3f} ± {r['paired_diff_se']:.3f} | {r['particles_changed']} |")
            lines.append("")
        text = "\n".join(lines)
        (self.out / "tables.md").write_text(text)
        return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("crossvalidation-results"), help="output directory")
    parser.add_argument("--quick", action="store_true", help="smoke run: small N, few points, coarse grids")
    parser.add_argument("--workers", type=int, default=1, help="MC processes (results do not depend on it)")
    parser.add_argument("--stages", default="markov,dtcheck,order,table,wall,report",
                        help="comma-separated subset of markov,dtcheck,order,table,wall,report")
    parser.add_argument("--force", action="store_true", help="recompute finished stages (checkpoints still load)")
    args = parser.parse_args(argv)
    out = args.out / "quick" if args.quick else args.out
    study = Study(out, quick=args.quick, workers=args.workers, force=args.force)
    start = time.perf_counter()
    for stage in args.stages.split(","):
        stage = stage.strip()
        if stage in ("markov", "dtcheck"):
            study.markov(stage)
        elif stage in ("order", "table", "wall"):
            getattr(study, stage)()
        elif stage == "report":
            print(study.report())
        else:
            parser.error(f"unknown stage {stage!r}")
    study.log(f"total {time.perf_counter() - start:.0f} s; results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
