"""New figures: arrival-time densities, the closure validity map, grid convergence and the channel width."""

from __future__ import annotations

from typing import Any

import numpy as np

from fpe.app.figures.core import Context, FigureResult
from fpe.app.plotting import (
    METHOD_STYLES,
    ONE_COLUMN,
    TWO_COLUMN,
    new_figure,
    plot_arrival_density,
    plot_convergence,
    plot_curve,
    plot_error_map,
    plot_mc_histogram,
    plot_mc_points,
    plot_mc_survival,
    plot_survival,
)
from fpe.models.formulas import coarse_grained_channel_width_y2, exact_channel_width_y2_beta0, paper_channel_width_y2
from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters
from fpe.models.photon_nudging import photon_nudging_mfpt
from fpe.models.solve import optical_trap_arrival, optical_trap_channel, optical_trap_mfpt
from langevin_check import NO_WALL

__all__ = ["CLOSURE_COLORS", "make_arrival_densities", "make_channel_width", "make_grid_convergence",
           "make_validity_map"]

CLOSURES = ("self-consistent", "linear", "coarse-grained")
CLOSURE_COLORS = {"self-consistent": "#D55E00", "linear": "#0072B2", "coarse-grained": "#009E73"}


# ----------------------------------------------------------------------------- arrival densities

DENS_FULL = {"betas": [5.0, 20.0], "L": 200.0, "n": 10000, "dt": 0.02, "seed": 21, "resolution": "default",
             "survival_tol": 1e-5, "bins": 60}
DENS_QUICK = {"betas": [10.0], "L": 100.0, "n": 1000, "dt": 0.05, "resolution": "coarse", "survival_tol": 1e-4,
              "bins": 40}


def make_arrival_densities(ctx: Context) -> FigureResult:
    """Arrival-time densities of each closure over the delayed-MC histogram, and survival curves on log axes."""
    s = ctx.settings("arrival_densities", DENS_QUICK, DENS_FULL)
    rows = len(s["betas"])
    fig = new_figure(TWO_COLUMN, 2.2 * rows)
    axes = fig.subplots(rows, 2, squeeze=False)
    artists: dict[str, Any] = {"fpe_density": {}, "fpe_survival": {}, "mc_hist": {}, "mc_survival": {}}
    data: dict[str, Any] = {}
    parts = []
    for row, beta in enumerate(s["betas"]):
        params = OpticalTrapParameters(beta=beta, L=s["L"])
        mc = ctx.monte_carlo("arrival_densities", params, dynamics="delayed", n=s["n"], dt=s["dt"], seed=s["seed"],
                             x_min=NO_WALL)
        ax1, ax2 = axes[row]
        t_lo, t_hi = float(np.min(mc.times)) * 0.8, float(np.max(mc.times)) * 1.1
        artists["mc_hist"][beta] = plot_mc_histogram(ax1, mc.times, bins=np.geomspace(t_lo, t_hi, s["bins"]),
                                                     n_total=mc.n, label=f"delayed MC (n = {mc.n})")
        (artists["mc_survival"][beta],) = plot_mc_survival(ax2, mc.times, n_total=mc.n, color="0.35",
                                                           linewidth=1.6, label="delayed MC")
        data[str(beta)] = {"mc": {"mfpt": mc.mfpt, "sem": mc.sem, "median": float(np.median(mc.times))}}
        stats = [f"MC {mc.mfpt:.0f} ± {mc.sem:.1f}"]
        for closure in CLOSURES:
            dist = optical_trap_arrival(params, closure=closure, resolution=s["resolution"],
                                        survival_tol=s["survival_tol"])
            style = {**METHOD_STYLES[closure], "color": CLOSURE_COLORS[closure]}
            (artists["fpe_density"][(beta, closure)],) = plot_arrival_density(ax1, dist, label=f"FPE {closure}",
                                                                              **style)
            (artists["fpe_survival"][(beta, closure)],) = plot_survival(ax2, dist, label=f"FPE {closure}", **style)
            data[str(beta)][closure] = {"mean": dist.mean, "std": dist.std, "median": dist.quantiles.get(0.5)}
            stats.append(f"{closure} {dist.mean:.0f}")
        parts.append(f"βσ = {beta:g}: mean " + ", ".join(stats))
        ax1.set_xscale("log")
        ax1.set_xlim(t_lo, t_hi)
        ax1.set_ylabel(r"density $f(t)$ ($1/\delta$)")
        ax2.text(0.97, 0.95, rf"$\beta\sigma={beta:g}$, $L={s['L']:g}\sigma$", transform=ax2.transAxes,
                 ha="right", va="top")
        ax2.set_xlim(0, t_hi)
        ax2.set_ylim(max(1.0 / mc.n, 1e-5) / 2, 1.3)
        ax2.set_ylabel(r"survival $S(t)$")
        if row == rows - 1:
            ax1.set_xlabel(r"arrival time $t$ ($\delta$)")
            ax2.set_xlabel(r"time $t$ ($\delta$)")
    axes[0][0].legend(loc="upper right", fontsize=6.0)
    fig.tight_layout()
    caption = (f"Arrival-time densities (left, log time axis, log-spaced bins) and survival probabilities on a log "
               f"axis (right) at L = {s['L']:g}σ: "
               f"grey histogram and step line, delayed Monte Carlo of eq. bl ({s['n']} particles, dt = {s['dt']:g}δ, "
               f"no wall; normalised over all particles); lines, Fokker-Planck forward solves of each closure "
               f"({s['resolution']} grid, wall at -100σ, run until S < {s['survival_tol']:g}).  Other parameters as in "
               f"the paper (v0 = 1, η0 = 0.1, τ_R = 65, δ = 1, D_T = 0).  " + "; ".join(parts) + " (δ).")
    return FigureResult("arrival_densities", fig, artists, data, caption, s)


# ----------------------------------------------------------------------------- validity map

#: The map's closures: the three of the other figures and the memory closure ``delayed``.
MAP_CLOSURES = ("self-consistent", "delayed", "linear", "coarse-grained")
MAP_FULL = {"betas": [2.5, 5.0, 10.0, 15.0, 20.0], "tau_rs": [130.0, 65.0, 26.0, 13.0, 6.5], "L": 200.0,
            "n": 10_000, "dt": 0.02, "seed": 31, "x_min": -100.0, "resolution": "default", "vmax": 1.0}
MAP_QUICK = {"betas": [2.5, 5.0, 10.0, 20.0], "tau_rs": [65.0, 26.0, 6.5], "L": 100.0, "n": 200, "dt": 0.05,
             "resolution": "coarse"}


def validity_data(ctx: Context, s: dict[str, Any]) -> dict[str, Any]:
    """Delayed MC and each closure's FPE MFPT on the (beta, delta/tau_R) grid, same reflecting wall for both."""
    nb, nt = len(s["betas"]), len(s["tau_rs"])
    mc = np.full((nt, nb), np.nan)
    sem = np.full((nt, nb), np.nan)
    fpe = {c: np.full((nt, nb), np.nan) for c in MAP_CLOSURES}
    for i, tau in enumerate(s["tau_rs"]):
        for j, beta in enumerate(s["betas"]):
            params = OpticalTrapParameters(beta=beta, tau_r=tau, L=s["L"], x_min=s["x_min"])
            r = ctx.monte_carlo("validity_map", params, dynamics="delayed", n=s["n"], dt=s["dt"], seed=s["seed"],
                                x_min=s["x_min"])
            mc[i, j], sem[i, j] = r.mfpt, r.sem
            for c in MAP_CLOSURES:
                fpe[c][i, j] = optical_trap_mfpt(params, closure=c, resolution=s["resolution"]).mfpt
    return {"betas": list(s["betas"]), "delta_over_tau_r": [1.0 / t for t in s["tau_rs"]], "mc": mc, "sem": sem,
            "fpe": fpe, "rel_error": {c: fpe[c] / mc - 1.0 for c in MAP_CLOSURES}}


def make_validity_map(ctx: Context) -> FigureResult:
    """Relative MFPT error of each closure against delayed MC over beta (= beta delta v0) and delta/tau_R."""
    s = ctx.settings("validity_map", MAP_QUICK, MAP_FULL)
    data = validity_data(ctx, s)
    fig = new_figure(TWO_COLUMN, 2.35)
    axes = fig.subplots(1, len(MAP_CLOSURES), sharey=True)
    artists: dict[str, Any] = {"image": {}, "text": {}}
    x_labels = [f"{b:g}" for b in s["betas"]]
    y_labels = [f"1/{t:g}" for t in s["tau_rs"]]
    for ax, closure in zip(axes, MAP_CLOSURES, strict=True):
        image, texts = plot_error_map(ax, data["rel_error"][closure], x_labels=x_labels, y_labels=y_labels,
                                      vmax=s["vmax"])
        artists["image"][closure], artists["text"][closure] = image, texts
        ax.set_title(f"FPE {closure}", fontsize=7.5)
        ax.set_xlabel(r"$\beta\delta v_0$  ($=\beta\sigma$)")
    axes[0].set_ylabel(r"$\delta/\tau_R$")
    fig.tight_layout(rect=(0, 0, 0.93, 1))
    cax = fig.add_axes((0.94, 0.22, 0.012, 0.62))
    bar = fig.colorbar(artists["image"][MAP_CLOSURES[0]], cax=cax)
    bar.set_label(r"$\tau_{FPE}/\tau_{MC}-1$ (%)", fontsize=7)
    ticks = np.linspace(-s["vmax"], s["vmax"], 5)
    bar.set_ticks(ticks, labels=[f"{100 * t:+.0f}" for t in ticks])
    bar.ax.tick_params(labelsize=6)
    artists["colorbar"] = bar
    rel_se = float(np.nanmax(data["sem"] / data["mc"]))
    best = {c: float(np.nanmedian(np.abs(data["rel_error"][c]))) for c in MAP_CLOSURES}
    i65 = s["tau_rs"].index(65.0) if 65.0 in s["tau_rs"] else None
    row = ""
    if i65 is not None:
        row = "  At the paper's τ_R = 65δ: " + "; ".join(
            f"{c} " + ", ".join(f"{100 * v:+.0f}" for v in data["rel_error"][c][i65]) + " %" for c in MAP_CLOSURES) \
            + f" for βσ = {', '.join(x_labels)}."
    caption = (f"Validity map: relative error τ_FPE/τ_MC - 1 (numbers in %) of the mean arrival time of each Markov "
               f"closure (self-consistent; delayed, one memory state for the window displacement plus the "
               f"window-shape correction; linear = paper "
               f"eq. fl; coarse-grained = paper eq. flf/arrive) against "
               f"delayed Monte Carlo of eq. bl, over the feedback number βδv0 and the delay ratio δ/τ_R "
               f"(δ = 1, v0 = 1, η0 = 0.1, D_T = 0, L = {s['L']:g}σ; MC and FPE share the reflecting wall at "
               f"x = {s['x_min']:g}σ).  MC: {s['n']} particles per cell, dt = {s['dt']:g}δ, relative standard error "
               f"at most {100 * rel_se:.1f} %.  Colour saturates at ±{100 * s['vmax']:.0f} %.  Median |error|: "
               + ", ".join(f"{c} {100 * v:.0f} %" for c, v in best.items()) + "." + row
               + "  Trust a closure where its cell is pale.")
    return FigureResult("validity_map", fig, artists, data, caption, s)


# ----------------------------------------------------------------------------- grid convergence

GRID_FULL = {"beta": 10.0, "L": 1000.0, "resolutions": ["coarse", "default", "fine"], "alpha0": 30.0,
             "L_nudging": 20.0}
GRID_QUICK = {"resolutions": ["coarse", "default"]}


def make_grid_convergence(ctx: Context) -> FigureResult:
    """Grid refinement of the FPE MFPT (ModelMFPT.refinement): error against the finest extrapolated value."""
    s = ctx.settings("grid_convergence", GRID_QUICK, GRID_FULL)
    params = OpticalTrapParameters(beta=s["beta"], L=s["L"])
    fig = new_figure(TWO_COLUMN * 0.75, 2.3)
    ax1, ax2 = fig.subplots(1, 2)
    artists: dict[str, Any] = {"trap": {}, "nudging": None}
    data: dict[str, Any] = {"trap": {}, "nudging": {}}
    parts = []
    for closure in CLOSURES:
        solves = [optical_trap_mfpt(params, closure=closure, resolution=r) for r in s["resolutions"]]
        points = {round(rec["dx"], 12): rec["mfpt"] for sol in solves for rec in sol.refinement}
        dx = np.array(sorted(points, reverse=True))
        values = np.array([points[h] for h in dx])
        ref = solves[-1].mfpt
        rel = np.abs(values / ref - 1.0)
        keep = rel > 0
        artists["trap"][closure] = plot_convergence(ax1, dx[keep], rel[keep], order=1.0, label=closure,
                                                    color=CLOSURE_COLORS[closure], markersize=3,
                                                    linestyle=METHOD_STYLES[closure]["linestyle"])
        data["trap"][closure] = {"dx": dx, "mfpt": values, "reference": ref, "rel_error": rel,
                                 "observed_order": solves[-1].observed_order,
                                 "error_estimate": solves[-1].grid_error_estimate}
        parts.append(f"{closure}: τ = {ref:.2f}δ, finest-grid error {100 * rel[-1]:.2g} %, observed order "
                     f"{solves[-1].observed_order:.2f}")
    ax1.set_xlabel(r"cell width $\Delta x$ ($\sigma$)")
    ax1.set_ylabel(r"$|\tau(\Delta x)/\tau_\infty - 1|$")
    ax1.set_title(rf"optical trap, $\beta\sigma={s['beta']:g}$, $L={s['L']:g}\sigma$", fontsize=7)
    ax1.legend(loc="lower right", fontsize=6.0)
    # A fixed reflecting circle at 2 L + 10 R_c: the open-plane default sizes its domain per preset, which
    # would mix a (< 0.1 %) domain change into the grid convergence.
    nud = PhotonNudgingParameters(alpha0_deg=s["alpha0"], L=s["L_nudging"], outer_radius=2.0 * s["L_nudging"] + 10.0)
    solves = [photon_nudging_mfpt(nud, resolution=r) for r in s["resolutions"]]
    points = {rec["shape"][0]: rec["mfpt"] for sol in solves for rec in sol.refinement}
    n_rho = np.array(sorted(points))
    span = nud.effective_outer_radius - nud.capture_radius
    h = span / n_rho
    values = np.array([points[n] for n in n_rho])
    ref = solves[-1].mfpt
    rel = np.abs(values / ref - 1.0)
    keep = rel > 0
    artists["nudging"] = plot_convergence(ax2, h[keep], rel[keep], order=1.0, color="0.2", markersize=3,
                                          label="true orientation")
    data["nudging"] = {"n_rho": n_rho, "mean_drho": h, "mfpt": values, "reference": ref, "rel_error": rel}
    ax2.set_xlabel(r"mean cell width $\Delta\rho$ ($\sigma$)")
    ax2.set_title(rf"photon nudging, $\alpha_0={s['alpha0']:g}^\circ$, $L={s['L_nudging']:g}\sigma$", fontsize=7)
    fig.tight_layout()
    caption = (f"Grid convergence of the Fokker-Planck mean arrival time: relative difference of each grid's value "
               f"from the Richardson-extrapolated value of the finest preset ({s['resolutions'][-1]}), from the "
               f"refinement records (ModelMFPT.refinement) of the presets {', '.join(s['resolutions'])}; dotted: "
               f"first order (the x/ρ transport is upwinded with D_T = 0; the angular grid is fixed per preset).  "
               f"Left: optical trap (paper parameters), " + "; ".join(parts) + f".  Right: photon nudging with the "
               f"true orientation on (ρ, χ), τ = {ref:.1f}δ, finest-grid error {100 * rel[-1]:.2g} %.")
    return FigureResult("grid_convergence", fig, artists, data, caption, s)


# ----------------------------------------------------------------------------- channel width

CHAN_FULL = {"betas": [0.0, 2.5, 5.0, 10.0, 15.0, 20.0], "resolution": "default", "k": 100, "t_max": 5000.0,
             "t_burn": 200.0, "dt": 0.02, "stride": 25, "seed": 41}
CHAN_QUICK = {"resolution": "coarse", "k": 16, "t_max": 1000.0, "dt": 0.05, "stride": 10}


def make_channel_width(ctx: Context) -> FigureResult:
    """Stationary <y^2> against beta: FPE self-consistent and linear, delayed MC, the paper's y2 and the OU value."""
    s = ctx.settings("channel_width", CHAN_QUICK, CHAN_FULL)
    betas = [float(b) for b in s["betas"]]
    fpe: dict[str, Any] = {c: {"mean_y2": [], "wall_mass": []} for c in ("self-consistent", "linear")}
    for closure in fpe:
        for beta in betas:
            ch = optical_trap_channel(OpticalTrapParameters(beta=beta), closure=closure, resolution=s["resolution"])
            fpe[closure]["mean_y2"].append(ch.mean_y2)
            fpe[closure]["wall_mass"].append(ch.wall_mass)
    mc_mean, mc_sem = [], []
    for beta in betas:
        params = OpticalTrapParameters(beta=beta, L=1e9)  # never reached: a long, uncensored channel record
        r = ctx.monte_carlo("channel_width", params, dynamics="delayed", n=s["k"], dt=s["dt"], seed=s["seed"],
                            t_max=s["t_max"], record=s["k"], stride=s["stride"])
        tr = r.trajectories
        per_particle = np.nanmean(tr.y[tr.t >= s["t_burn"]] ** 2, axis=0)
        mc_mean.append(float(per_particle.mean()))
        mc_sem.append(float(per_particle.std(ddof=1) / np.sqrt(len(per_particle))))
    base = OpticalTrapParameters()
    paper = float(paper_channel_width_y2(base, 1e6))
    ou = float(coarse_grained_channel_width_y2(base, 1e6))
    exact0 = exact_channel_width_y2_beta0(base.replace(beta=0.0))
    fig = new_figure(ONE_COLUMN, 3.3)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {}
    (artists["paper"],) = ax.plot([min(betas), max(betas)], [paper, paper], color="0.45", linestyle="-.",
                                  linewidth=0.9, label=r"paper eq. y2, $D'/\eta_0$")
    (artists["ou"],) = ax.plot([min(betas), max(betas)], [ou, ou], color="0.45", linestyle=":", linewidth=1.1,
                               label=r"corrected OU, $D'/2\eta_0$")
    (artists["sc"],) = plot_curve(ax, betas, fpe["self-consistent"]["mean_y2"], method="self-consistent",
                                  color=CLOSURE_COLORS["self-consistent"], marker="s", markersize=3,
                                  label="FPE self-consistent")
    lin = np.array(fpe["linear"]["mean_y2"])
    (artists["linear"],) = plot_curve(ax, betas, lin, method="linear", color=CLOSURE_COLORS["linear"], marker="^",
                                      markersize=3, label="FPE linear (intensity clipped at 0)")
    artists["mc"] = plot_mc_points(ax, betas, mc_mean, mc_sem, color="0.1", marker="o",
                                   label=r"delayed MC, time-averaged $y^2$")
    (artists["exact"],) = ax.plot([0.0], [exact0], marker="*", color="#CC79A7", markersize=7, linestyle="none",
                                  zorder=5, label=r"exact, $\beta=0$")
    ax.set_yscale("log")
    ax.set_ylim(20, 1000)
    ax.set_xlim(min(betas) - 0.8, max(betas) + 0.8)
    ax.set_xlabel(r"feedback strength $\beta\sigma$")
    ax.set_ylabel(r"stationary $\langle y^2\rangle$ ($\sigma^2$)")
    artists["legend"] = ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), fontsize=6.0, ncol=2,
                                  columnspacing=1.0, handlelength=2.0)
    fig.tight_layout()
    data = {"betas": betas, "fpe": fpe, "mc": {"mean_y2": mc_mean, "sem": mc_sem}, "paper_y2": paper,
            "corrected_ou_y2": ou, "exact_beta0": exact0}
    j = betas.index(10.0) if 10.0 in betas else -1
    caption = (f"Channel width: stationary ⟨y²⟩ against βσ at the paper's parameters (v0 = 1, η0 = 0.1, τ_R = 65, "
               f"δ = 1, D_T = 0).  Squares: FPE of the self-consistent closure on (y, φ) ({s['resolution']} grid); "
               f"triangles: FPE of the linear closure (paper eq. fl) with its intensity 1 + βδv0 cos φ clipped at 0, "
               f"as in the delayed equations and the Monte Carlo (unclipped, the trap would repel where the intensity "
               f"is negative and no channel would exist for β > 0); largest stationary mass in the outermost y-cells "
               f"{max(fpe['linear']['wall_mass'] + fpe['self-consistent']['wall_mass']):.0e}.  Circles: delayed "
               f"Monte Carlo of eq. bl, "
               f"the TIME-AVERAGED y² over t in [{s['t_burn']:g}, {s['t_max']:g}]δ of {s['k']} long trajectories "
               f"(target out of reach), dt = {s['dt']:g}δ, error bars one standard error over particles.  Star: "
               f"exact β = 0 value v0²τ_R/(2η0(1 + η0τ_R)) = {exact0:.2f}σ².  Lines: the paper's eq. y2 limit "
               f"D'/η0 = {paper:.0f}σ² and the corrected OU value D'/(2η0) = {ou:.0f}σ² (both β-independent).  At "
               f"βσ = {betas[j]:g}: MC {mc_mean[j]:.1f} ± {mc_sem[j]:.1f}, self-consistent "
               f"{fpe['self-consistent']['mean_y2'][j]:.1f}, linear {lin[j]:.1f} σ².")
    return FigureResult("channel_width", fig, artists, data, caption, s)
