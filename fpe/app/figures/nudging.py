"""Photon-nudging figures: the paper's trajectories (``5et``) and mean arrival time vs distance (``6et``), and the
new capture time vs translational noise (``translational_noise``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from fpe.app.figures.core import Context, FigureResult
from fpe.app.plotting import (
    METHOD_STYLES,
    ONE_COLUMN,
    draw_circle,
    legend_handle,
    new_figure,
    plot_curve,
    plot_mc_points,
    plot_trajectory,
)
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import photon_nudging_mfpt

__all__ = ["ALPHA_COLORS", "make_5et", "make_6et", "make_translational_noise", "nudging_mfpt_vs_distance"]

#: The paper's colours for alpha0 = 15, 30, 45 (black, red, green) in Okabe--Ito.
ALPHA_COLORS = {15.0: "#000000", 30.0: "#D55E00", 45.0: "#009E73"}


def alpha_color(alpha: float) -> str:
    return ALPHA_COLORS.get(float(alpha), "#CC79A7")


TRAJ_FULL = {"alphas": [15.0, 30.0, 45.0], "L": 20.0, "dt": 0.05, "stride": 20, "t_max": 20000.0, "seed": 5,
             "max_tries": 6, "t_zoom": 400.0}
TRAJ_QUICK = {"dt": 0.1, "stride": 10, "t_max": 6000.0, "max_tries": 3}


def _nudging_trajectory(ctx: Context, alpha: float, s: dict[str, Any], first_seed: int) -> dict[str, Any]:
    """The first seed (first_seed, first_seed + 1, ...) whose particle reaches the target disk before t_max."""
    params = PhotonNudgingParameters(alpha0_deg=alpha, L=s["L"])
    for attempt in range(s["max_tries"]):
        mc = ctx.monte_carlo("5et", params, dynamics="nudging", orientation="estimated", n=1, dt=s["dt"],
                             seed=first_seed + attempt, t_max=s["t_max"], record=1, stride=s["stride"])
        if mc.arrived:
            break
    tr = mc.trajectories
    keep = np.isfinite(tr.x[:, 0])
    return {"t": tr.t[keep], "x": tr.x[keep, 0], "y": tr.y[keep, 0],
            "arrival": float(mc.times[0]) if mc.arrived else float("nan"), "seed": first_seed + attempt}


def make_5et(ctx: Context) -> FigureResult:
    """Paper Fig. ``5et``: nudging trajectories with the estimated orientation; inset: the full trajectories."""

    s = ctx.settings("5et", TRAJ_QUICK, TRAJ_FULL)
    traj = {float(a): _nudging_trajectory(ctx, a, s, s["seed"] + 100 * k) for k, a in enumerate(s["alphas"])}
    fig = new_figure(ONE_COLUMN, 2.0)
    ax, inset = fig.subplots(1, 2, width_ratios=(1.0, 1.0))
    artists: dict[str, Any] = {"zoom": {}, "full": {}}
    for alpha, d in traj.items():
        color = alpha_color(alpha)
        early = d["t"] <= s["t_zoom"]
        (artists["zoom"][alpha],) = plot_trajectory(ax, d["x"][early], d["y"][early], color=color, linewidth=0.7,
                                                    label=rf"$\alpha_0={alpha:g}^\circ$")
        (artists["full"][alpha],) = plot_trajectory(inset, d["x"], d["y"], color=color, linewidth=0.4)
    for a in (ax, inset):
        a.plot([0.0], [0.0], marker="o", color="0.3", markersize=2.5, linestyle="none")
        draw_circle(a, (s["L"], 0.0), 1.0, edgecolor="0.3", linewidth=0.6)
    ax.set_xlabel(r"$x$ ($\sigma$)")
    ax.set_ylabel(r"$y$ ($\sigma$)")
    ax.set_aspect("equal", adjustable="datalim")
    inset.set_aspect("equal", adjustable="datalim")
    ax.set_title(rf"first {s['t_zoom']:g}$\delta$", fontsize=7, pad=3)
    inset.set_title("full trajectories", fontsize=7, pad=3)
    inset.set_xlabel(r"$x$ ($\sigma$)")
    artists["inset"] = inset
    artists["legend"] = fig.legend(handles=list(artists["zoom"].values()), loc="lower center", ncol=3,
                                   bbox_to_anchor=(0.5, 1.0), fontsize=6.5, handlelength=1.5)
    fig.tight_layout()
    parts = [f"α0 = {a:g}°: " + (f"captured at t = {d['arrival']:.0f}δ" if np.isfinite(d["arrival"])
                                 else f"not captured by {s['t_max']:g}δ") + f", min x = {np.min(d['x']):.1f}σ"
             for a, d in traj.items()]
    caption = (f"Photon-nudging trajectories (eqs. vectors, alpa, velot, 1p) with the estimated orientation "
               f"p = r(t) - r(t - δ) for cut-offs α0 = {', '.join(f'{a:g}' for a in traj)}° (black, red, green); "
               f"left: the first {s['t_zoom']:g}δ, right (the paper's inset): the full paths from the start (0, 0) "
               f"(dot) to the "
               f"capture disk of radius 1σ around (L, 0) = ({s['L']:g}σ, 0) (circle).  f0 = 7, τ_R = 65δ, v0 = 0.1σ/δ, "
               f"D_T = 0; dt = {s['dt']:g}δ, one sample per {s['dt'] * s['stride']:g}δ; for each α0 the first "
               f"particle captured before {s['t_max']:g}δ is shown (seeds in fig_5et.json).  " + "; ".join(parts)
               + ".")
    data = {str(a): {"arrival": d["arrival"], "seed": d["seed"], "min_x": float(np.min(d["x"]))}
            for a, d in traj.items()}
    return FigureResult("5et", fig, artists, data, caption, s)


# The MC runs in the open plane (the paper's set-up); the FPE needs an outer wall, placed at 400 sigma where
# the MFPT no longer depends on it: measured (512 x 128) R_out = 200 / 400 / 800 give 3386 / 3389 / 3389
# (alpha0 = 15, L = 5), 2004 / 2003 / 2004 (30, 20), 1576 / 1575 / 1576 (45, 10); the old 2L + 10 wall gave
# 1561, 1780, 1311.
MFPT_FULL = {"alphas": [15.0, 30.0, 45.0], "L_mc": [5.0, 10.0, 20.0, 30.0], "n": 1000, "dt": 0.05,
             "t_max": 20000.0, "seed": 13, "L_curve": [3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0],
             "resolution": "fine", "fpe_outer_radius": 400.0}
MFPT_QUICK = {"L_mc": [10.0, 20.0], "n": 40, "dt": 0.1, "t_max": 3000.0, "L_curve": [3.0, 5.0, 10.0, 15.0, 20.0],
              "resolution": "coarse"}


def nudging_mfpt_vs_distance(ctx: Context, s: dict[str, Any]) -> dict[str, Any]:
    """MC (estimated and true orientation) and the FPE MFPT (true orientation, lag-averaged closure) against L."""
    data: dict[str, Any] = {"alphas": list(s["alphas"]), "L_mc": list(s["L_mc"]), "L_curve": list(s["L_curve"]),
                            "mc": {"estimated": {}, "true": {}}, "fpe": {}, "fpe_error": {}, "fpe_estimated": {},
                            "fpe_estimated_error": {}}
    for alpha in s["alphas"]:
        for orientation in ("estimated", "true"):
            rows = []
            for L in s["L_mc"]:
                mc = ctx.monte_carlo("6et", PhotonNudgingParameters(alpha0_deg=alpha, L=L), dynamics="nudging",
                                     orientation=orientation, n=s["n"], dt=s["dt"], seed=s["seed"], t_max=s["t_max"])
                rows.append((mc.mfpt, mc.sem, mc.censored_fraction, mc.restricted_mean))
            data["mc"][orientation][alpha] = {key: [r[i] for r in rows] for i, key in
                                              enumerate(("mfpt", "sem", "censored_fraction", "restricted_mean"))}
        walled = [PhotonNudgingParameters(alpha0_deg=alpha, L=L, outer_radius=s["fpe_outer_radius"])
                  for L in s["L_curve"]]
        solves = [photon_nudging_mfpt(p, resolution=s["resolution"]) for p in walled]
        data["fpe"][alpha] = [r.mfpt for r in solves]
        data["fpe_error"][alpha] = [r.grid_error_estimate for r in solves]
        # The closure's spread to the true-orientation model is the pair of curves itself.
        lagged = [photon_nudging_mfpt(p, resolution=s["resolution"], orientation="estimated", closure_error=False)
                  for p in walled]
        data["fpe_estimated"][alpha] = [r.mfpt for r in lagged]
        data["fpe_estimated_error"][alpha] = [r.grid_error_estimate for r in lagged]
    return data


def make_6et(ctx: Context) -> FigureResult:
    """Paper Fig. ``6et``: nudging MFPT vs distance, estimated (circles) vs true orientation (stars), FPE curve."""

    s = ctx.settings("6et", MFPT_QUICK, MFPT_FULL)
    data = nudging_mfpt_vs_distance(ctx, s)
    fig = new_figure(ONE_COLUMN, 3.2)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {"estimated": {}, "true": {}, "fpe": {}, "closure": {}}
    shift = 0.012 * max(data["L_curve"])  # keep the two MC sets at the same L apart
    for alpha in data["alphas"]:
        color = alpha_color(alpha)
        (artists["fpe"][alpha],) = plot_curve(ax, data["L_curve"], data["fpe"][alpha], method="true-orientation",
                                              color=color, zorder=1)
        (artists["closure"][alpha],) = plot_curve(ax, data["L_curve"], data["fpe_estimated"][alpha],
                                                  method="estimated-orientation", color=color, zorder=2)
        est, true = data["mc"]["estimated"][alpha], data["mc"]["true"][alpha]
        x = np.asarray(data["L_mc"])
        artists["estimated"][alpha] = plot_mc_points(ax, x - shift, est["mfpt"], est["sem"], color=color,
                                                     marker="o", filled=False, zorder=3)
        artists["true"][alpha] = plot_mc_points(ax, x + shift, true["mfpt"], true["sem"], color=color, marker="*",
                                                markersize=5.0, zorder=3)
    ax.set_xlabel(r"distance to the target $L$ ($\sigma$)")
    ax.set_ylabel(r"mean capture time ($\delta$)")
    ax.set_xlim(0, max(data["L_curve"]) * 1.05)
    ax.set_ylim(0, None)
    handles = [legend_handle(color="0.2", marker="o", markerfacecolor="white", linestyle="none", markersize=3.5,
                      label="MC, estimated orientation"),
               legend_handle(color="0.2", marker="*", linestyle="none", markersize=5.0,
                      label="MC, true orientation"),
               legend_handle(color="0.2", label="FPE, true orientation"),
               legend_handle(color="0.2", label="FPE, lag-averaged closure", **METHOD_STYLES["estimated-orientation"])]
    handles += [legend_handle(color=alpha_color(a), linewidth=2.0, label=rf"$\alpha_0={a:g}^\circ$")
                for a in data["alphas"]]
    artists["legend"] = ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2,
                                  fontsize=6.0, handlelength=1.6, columnspacing=1.0)
    fig.tight_layout()
    L = data["L_mc"][-1]
    j = data["L_curve"].index(L) if L in data["L_curve"] else None
    parts = []
    for alpha in data["alphas"]:
        est, true = data["mc"]["estimated"][alpha], data["mc"]["true"][alpha]
        text = (f"α0 = {alpha:g}°: estimated {est['mfpt'][-1]:.0f} ± {est['sem'][-1]:.0f}, "
                f"true {true['mfpt'][-1]:.0f} ± {true['sem'][-1]:.0f}")
        if j is not None:
            text += f", FPE true {data['fpe'][alpha][j]:.0f}, closure {data['fpe_estimated'][alpha][j]:.0f}"
        parts.append(text)
    censored = max(max(v["censored_fraction"]) for o in data["mc"].values() for v in o.values())
    caption = (f"Mean capture time of photon nudging against the distance L for α0 = "
               f"{', '.join(f'{a:g}' for a in data['alphas'])}° (black, red, green).  Open circles: Monte Carlo with "
               f"the estimated orientation p = r(t) - r(t - δ); stars: Monte Carlo with the true orientation "
               f"(shifted by ±{shift:.2g}σ in L for visibility); {s['n']} particles per point, dt = {s['dt']:g}δ, "
               f"censored at t_max = {s['t_max']:g}δ (at most {100 * censored:.0f} % censored; the MFPT then adds an "
               f"exponential-tail extrapolation to the restricted mean), error bars one standard error.  Lines: "
               f"Fokker-Planck MFPT with the true orientation on (ρ, χ), {s['resolution']} grid, reflecting outer "
               f"circle at {s['fpe_outer_radius']:g}σ, far enough to be the open plane of the MC (moving it from "
               f"200σ to 800σ changes the MFPT by < 0.2 %; a wall at 2L + 10σ would lower it by up to 55 %); "
               f"dashed: the lag-averaged closure of the estimated orientation (motility averaged over the "
               f"Gaussian heading error of variance 2D_Rδ/3, docs/theory.md), same grid.  "
               f"f0 = 7, τ_R = 65δ, v0 = 0.1σ/δ, capture radius 1σ.  "
               f"At L = {L:g}σ (δ): " + "; ".join(parts) + ".")
    return FigureResult("6et", fig, artists, data, caption, s)


NOISE_FULL = {"alphas": [15.0, 30.0, 45.0], "L": 20.0,
              "d_curve": [0.0, 2.5e-4, 5e-4, 1e-3, 2e-3, 3.5e-3, 5e-3, 7.5e-3, 1e-2, 1.5e-2, 2e-2],
              "d_mc": [0.0, 1.0 / 195.0], "n": 1000, "dt": 0.05, "t_max": 40000.0, "seed": 17,
              "resolution": "default"}
NOISE_QUICK = {"d_curve": [0.0, 1e-3, 5e-3, 1e-2, 2e-2], "n": 40, "dt": 0.1, "t_max": 8000.0,
               "resolution": "coarse"}


def make_translational_noise(ctx: Context) -> FigureResult:
    """New: nudging MFPT (true orientation) against the translational diffusion D_T, FPE curves and MC points.

    The paper's eq. ``1p`` carries D_T but its nudging runs do not state it; D_T = 0
    is a singular limit of the capture time (kinetic boundary layer at the capture
    disk), so even the Stokes--Einstein value sigma^2 D_R / 3 of a sphere of
    diameter sigma moves the MFPT by several per cent.
    """
    s = ctx.settings("translational_noise", NOISE_QUICK, NOISE_FULL)
    base = PhotonNudgingParameters(L=s["L"])
    # FPE and MC share a reflecting circle at 2 L + 10 R_c, given explicitly to both (the default of
    # both is the open plane).
    r_out = base.effective_outer_radius
    data: dict[str, Any] = {"alphas": list(s["alphas"]), "d_curve": list(s["d_curve"]), "d_mc": list(s["d_mc"]),
                            "outer_radius": r_out, "fpe": {}, "fpe_error": {}, "mc": {}}
    for alpha in s["alphas"]:
        solves = [photon_nudging_mfpt(base.replace(alpha0_deg=alpha, d_trans=d, outer_radius=r_out),
                                      resolution=s["resolution"]) for d in s["d_curve"]]
        data["fpe"][alpha] = [r.mfpt for r in solves]
        data["fpe_error"][alpha] = [r.grid_error_estimate for r in solves]
        rows = []
        for d in s["d_mc"]:
            params = base.replace(alpha0_deg=alpha, d_trans=d, outer_radius=r_out)
            mc = ctx.monte_carlo("translational_noise", params, dynamics="nudging", orientation="true", n=s["n"],
                                 dt=s["dt"], seed=s["seed"], t_max=s["t_max"])
            rows.append((mc.mfpt, mc.sem, mc.censored_fraction))
        data["mc"][alpha] = {key: [r[i] for r in rows] for i, key in enumerate(("mfpt", "sem", "censored_fraction"))}
    stokes_einstein = 1.0 / (3.0 * base.tau_r)
    fig = new_figure(ONE_COLUMN, 2.8)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {"fpe": {}, "mc": {}}
    shift = 0.008 * max(data["d_curve"])  # keep the error bars of the alpha0 sets apart
    for k, alpha in enumerate(data["alphas"]):
        color = alpha_color(alpha)
        (artists["fpe"][alpha],) = plot_curve(ax, data["d_curve"], data["fpe"][alpha], method="true-orientation",
                                              color=color, label=rf"$\alpha_0={alpha:g}^\circ$")
        mc = data["mc"][alpha]
        x = np.asarray(data["d_mc"]) + k * shift  # to the right only: no point at a negative D_T
        artists["mc"][alpha] = plot_mc_points(ax, x, mc["mfpt"], mc["sem"], color=color, marker="*",
                                              markersize=5.0, zorder=3)
    artists["stokes_einstein"] = ax.axvline(stokes_einstein, color="0.5", linestyle=":", linewidth=0.8)
    ax.annotate(r"$\sigma^2 D_R/3$", (stokes_einstein, 1.0), xycoords=("data", "axes fraction"),
                xytext=(2, -8), textcoords="offset points", fontsize=6.0, color="0.35")
    ax.set_xlabel(r"translational diffusion $D_T$ ($\sigma^2/\delta$)")
    ax.set_ylabel(r"mean capture time ($\delta$)")
    ax.set_ylim(0, None)
    artists["legend"] = ax.legend(loc="lower left", fontsize=6.0, handlelength=1.6)
    fig.tight_layout()
    parts = []
    for alpha in data["alphas"]:
        fpe = data["fpe"][alpha]
        parts.append(f"α0 = {alpha:g}°: FPE {fpe[0]:.0f} at D_T = {data['d_curve'][0]:g} → {fpe[-1]:.0f} at "
                     f"{data['d_curve'][-1]:g} "
                     f"({100 * (fpe[-1] / fpe[0] - 1):+.1f} %); MC " + ", ".join(
                         f"{m:.0f} ± {e:.0f} at {d:.3g}" for m, e, d in
                         zip(data["mc"][alpha]["mfpt"], data["mc"][alpha]["sem"], data["d_mc"], strict=True)))
    censored = max(max(v["censored_fraction"]) for v in data["mc"].values())
    caption = (f"Mean capture time of photon nudging with the true orientation against the translational diffusion "
               f"D_T (eq. 1p), L = {s['L']:g}σ, α0 = {', '.join(f'{a:g}' for a in data['alphas'])}° (black, red, "
               f"green).  Lines: Fokker-Planck MFPT on (ρ, χ), {s['resolution']} grid, reflecting outer circle at "
               f"{r_out:g}σ; stars: Monte Carlo with the same circle, {s['n']} particles per point, dt = {s['dt']:g}δ, "
               f"censored at {s['t_max']:g}δ (at most {100 * censored:.0f} %), one standard error (the α0 sets "
               f"shifted right by {shift:.2g} in D_T for visibility).  Dotted: the "
               f"Stokes-Einstein value σ²D_R/3 = {stokes_einstein:.4f} σ²/δ of a sphere of diameter σ with "
               f"τ_R = {base.tau_r:g}δ.  D_T = 0 is a singular limit (the slope is steepest there): the capture "
               f"disk's kinetic boundary layer.  f0 = 7, v0 = 0.1σ/δ, capture radius 1σ.  " + "; ".join(parts) + ".")
    return FigureResult("translational_noise", fig, artists, data, caption, s)
