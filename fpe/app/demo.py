"""``fpe demo``: the paper's optical-trap case solved by every closure and checked against delayed Monte Carlo.

Writes to the output folder (default ``./fpe-demo/``):

* ``summary.csv`` / ``summary.json`` -- MFPT, std and the deviation from the delayed
  Monte Carlo (with a 95 % interval) and the KS distance of each method;
* ``arrival_<closure>.csv`` -- FPE arrival-time densities, survival, CDF;
* ``delayed_mc_times.npz`` -- the Monte Carlo arrival times;
* ``fig_demo.pdf`` / ``fig_demo.png`` -- densities over the MC histogram, survival on log axes;
* ``provenance.json`` -- parameters, versions, seeds, timings.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fpe import __version__
from fpe.app.config import provenance_record
from fpe.app.output import check_output_dir, open_output_dir
from fpe.app.plotting import (
    TWO_COLUMN,
    new_figure,
    paper_style,
    plot_arrival_density,
    plot_mc_histogram,
    plot_mc_survival,
    plot_survival,
    savefig,
)
from fpe.engine.io import atomic_save_npz, atomic_write_json, atomic_write_text
from fpe.models.formulas import paper_mean_arrival_time
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_arrival, optical_trap_mfpt
from langevin_check import compare_with_distribution, simulate_first_passage

__all__ = ["run_demo"]

CLOSURES = ("linear", "self-consistent", "coarse-grained")


def _csv(path: Path, header: str, rows: list[list[Any]]) -> None:
    lines = [header] + [",".join(f"{v:.10g}" if isinstance(v, float) else str(v) for v in row) for row in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def run_demo(*, beta: float = 10.0, L: float = 1000.0, n: int = 2000, dt: float = 0.02, seed: int = 1,
             out: str | Path = "fpe-demo", echo: bool = True) -> dict[str, Any]:
    """Run the demo and return its summary (also written to ``out``).

    Parameters
    ----------
    beta, L : float
        Feedback strength (1/sigma) and target distance (sigma); the other
        parameters are the paper's (v0 = 1, eta0 = 0.1, tau_r = 65, delta = 1, D_T = 0).
    n, dt, seed : int, float, int
        Delayed Monte Carlo ensemble size, time step (delta/dt must be an integer) and root seed.
    out : path
        Output directory, checked before any work and created when the Monte Carlo has finished
        (existing files of the same names are replaced).
    echo : bool
        Print progress and the headline numbers on stderr (stdout stays free for ``--json``).

    Raises
    ------
    ParameterError
        For a bad parameter or an unusable ``out`` (a file, below a file, not writable), before
        anything is computed or created.
    """
    start = time.perf_counter()
    say = (lambda *a, **k: print(*a, **k, file=sys.stderr)) if echo else (lambda *a, **k: None)
    check_output_dir(out, allow_existing=True)
    params = OpticalTrapParameters(beta=beta, L=L)
    say(f"fpe demo: optical trap, beta={beta:g}, L={L:g} (v0=1, eta0=0.1, tau_r=65, delta=1, D_T=0)")

    say(f"  delayed Monte Carlo (eq. bl): n={n}, dt={dt:g}, seed={seed} ...", flush=True)
    mc = simulate_first_passage(params, dynamics="delayed", n=n, dt=dt, seed=seed)
    say(f"    MFPT {mc.mfpt:.2f} +- {mc.sem:.2f}  (clipped intensity in {100 * mc.clipped_fraction:.2f} % of steps, "
        f"{mc.wall_s:.1f} s)")
    # Created only now: a parameter the Monte Carlo refuses leaves no empty folder behind.
    directory = open_output_dir(out, allow_existing=True)
    atomic_write_json(directory / "delayed_mc.json", mc.to_dict())

    atomic_save_npz(directory / "delayed_mc_times.npz", {"times": mc.times})

    rows: list[list[Any]] = [["delayed", "Monte Carlo", mc.mfpt, float(np.std(mc.times)), mc.sem, 0.0, 0.0, 0.0,
                              float("nan")]]
    distributions = {}
    # A failed solve or Monte Carlo still gets its row (NaN-safe), and the demo then reports it and exits 3.
    failures = [] if mc.success else [f"delayed Monte Carlo: {mc.message}"]
    for closure in CLOSURES:
        say(f"  FPE closure {closure} ...", flush=True)
        mfpt = optical_trap_mfpt(params, closure=closure)
        dist = optical_trap_arrival(params, closure=closure)
        distributions[closure] = dist
        failures += [f"{closure} {what}: {r.message}" for what, r in (("mfpt", mfpt), ("arrival", dist))
                     if not r.success]
        cmp = compare_with_distribution(mc, dist)
        dev = mfpt.mfpt / mc.mfpt - 1.0
        # 95 % interval of the relative deviation from the MC standard error (delta method).
        half = 1.96 * mfpt.mfpt * mc.sem / mc.mfpt**2
        rows.append([closure, "Fokker-Planck", mfpt.mfpt, dist.std, mfpt.grid_error_estimate, dev, dev - half,
                     dev + half, float(cmp.ks_statistic)])
        dist.to_csv(directory / f"arrival_{closure}.csv")
        say(f"    MFPT {mfpt.mfpt:.2f} (grid error ~{mfpt.grid_error_estimate:.2g}); "
            f"{100 * dev:+.1f} % vs delayed MC; KS distance {cmp.ks_statistic:.3f}")

    paper = paper_mean_arrival_time(params)
    rows.append(["paper eq. arrive", "closed form", paper, float("nan"), 0.0, paper / mc.mfpt - 1.0,
                 float("nan"), float("nan"), float("nan")])
    header = "method,kind,mfpt,std,error,rel_dev_from_delayed_mc,ci95_low,ci95_high,ks_distance"
    _csv(directory / "summary.csv", header, rows)

    figure_paths = _figure(directory, mc, distributions, params)
    wall = time.perf_counter() - start
    summary = {
        "params": params.to_dict(), "n": n, "dt": dt, "seed": seed,
        "methods": [dict(zip(header.split(","), row, strict=True)) for row in rows],
        "files": sorted(str(p.name) for p in directory.iterdir()), "wall_s": wall, "version": __version__,
        "status": 1 if failures else 0, "success": not failures,
        "message": "; ".join(failures) if failures else "every solve and the Monte Carlo succeeded",
    }
    atomic_write_json(directory / "summary.json", summary)
    atomic_write_json(directory / "provenance.json",
                      provenance_record("demo", {"beta": beta, "L": L, "n": n, "dt": dt, "seed": seed,
                                                 "out": str(directory)}, {"wall_s": wall}, wall_s=wall))
    say(f"  paper formula 2L/(v0^2 beta delta) = {paper:.1f} ({100 * (paper / mc.mfpt - 1):+.1f} % vs delayed MC)")
    say(f"wrote {directory}/: summary.csv, summary.json, arrival_*.csv, delayed_mc_times.npz, "
        f"{', '.join(Path(p).name for p in figure_paths)}, provenance.json  ({wall:.1f} s)")
    return summary


def _figure(directory: Path, mc: Any, distributions: dict[str, Any], params: OpticalTrapParameters) -> list[str]:
    with paper_style():
        fig = new_figure(TWO_COLUMN, 2.4)
        ax1, ax2 = fig.subplots(1, 2)
        t_hi = float(np.quantile(mc.times, 0.995)) if len(mc.times) else 1.0
        plot_mc_histogram(ax1, mc.times, bins=np.linspace(0, t_hi, 50), n_total=mc.n, label="delayed MC (eq. bl)")
        plot_mc_survival(ax2, mc.times, n_total=mc.n, color="0.4", label="delayed MC (eq. bl)")
        styles = {"linear": "-", "self-consistent": "--", "coarse-grained": ":"}
        colors = {"linear": "C5", "self-consistent": "C6", "coarse-grained": "C3"}
        for closure, dist in distributions.items():
            color = colors[closure]
            plot_arrival_density(ax1, dist, label=f"FPE {closure}", linestyle=styles[closure], color=color)
            plot_survival(ax2, dist, label=f"FPE {closure}", linestyle=styles[closure], color=color)
        ax1.set_xlim(0, t_hi)
        ax1.set_xlabel(r"arrival time $t$ ($\delta$)")
        ax1.set_ylabel(r"density $f(t)$ ($1/\delta$)")
        ax1.set_title(rf"$\beta\sigma={params.beta:g}$, $L={params.L:g}\sigma$", loc="left")
        ax1.legend(loc="upper right")
        t_last = float(np.max(mc.times)) if len(mc.times) else t_hi
        ax2.set_xlim(0, 1.25 * t_last)
        # Below 1/n the empirical survival has no resolution.
        ax2.set_ylim(0.5 / max(mc.n, 1), 1.2)
        ax2.set_xlabel(r"time $t$ ($\delta$)")
        ax2.set_ylabel(r"survival $S(t)$")
        fig.tight_layout()
        paths = savefig(fig, directory / "fig_demo")
    return paths
