"""The paper's optical-trap figures: trajectories (``et``, ``2et``), mean arrival time vs L (``3et``, ``3d``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from fpe.app.figures.core import Context, FigureResult
from fpe.app.plotting import (
    METHOD_STYLES,
    ONE_COLUMN,
    legend_handle,
    new_figure,
    plot_curve,
    plot_mc_points,
    plot_trajectory,
)
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.solve import optical_trap_mfpt, paper_formula_for
from langevin_check import NO_WALL

__all__ = ["BETA_COLORS", "make_2et", "make_3d", "make_3et", "make_et", "mfpt_vs_distance", "trap_trajectories"]

CLOSURE_ORDER = ("self-consistent", "linear", "coarse-grained")
#: The paper's colours (brown, black, red, green, blue) mapped onto Okabe--Ito.
BETA_COLORS = {0.0: "#E69F00", 5.0: "#000000", 10.0: "#D55E00", 15.0: "#009E73", 20.0: "#0072B2"}


def beta_color(beta: float) -> str:
    return BETA_COLORS.get(float(beta), "#CC79A7")


# ----------------------------------------------------------------------------- trajectories

TRAJ_FULL = {"betas": [0.0, 5.0, 10.0, 15.0, 20.0], "L": 1000.0, "dt": 0.02, "stride": 50, "t_max": 3000.0,
             "seed": 7, "offset": 80.0}
TRAJ_QUICK = {"dt": 0.05, "stride": 20}


def trap_trajectories(ctx: Context, s: dict[str, Any]) -> dict[float, dict[str, Any]]:
    """One delayed-model trajectory per beta (eq. ``bl``), recorded once per delay; shared by ``et`` and ``2et``."""
    out = {}
    for k, beta in enumerate(s["betas"]):
        params = OpticalTrapParameters(beta=beta, L=s["L"])
        mc = ctx.monte_carlo("trajectories", params, dynamics="delayed", n=1, dt=s["dt"], seed=s["seed"] + k,
                             t_max=s["t_max"], record=1, stride=s["stride"], x_min=NO_WALL)
        tr = mc.trajectories
        keep = np.isfinite(tr.x[:, 0])
        arrival = float(mc.times[0]) if mc.arrived else float("nan")
        out[float(beta)] = {"t": tr.t[keep], "x": tr.x[keep, 0], "y": tr.y[keep, 0], "arrival": arrival,
                            "rms_y": float(np.sqrt(np.mean(tr.y[keep, 0] ** 2))),
                            "min_x": float(np.min(tr.x[keep, 0]))}
    return out


def _traj_caption_numbers(traj: dict[float, dict[str, Any]], s: dict[str, Any]) -> str:
    parts = []
    for beta, d in traj.items():
        arr = f"arrives at t = {d['arrival']:.0f}" if np.isfinite(d["arrival"]) else f"not arrived by {s['t_max']:g}"
        parts.append(f"βσ = {beta:g}: {arr}, min x = {d['min_x']:.0f}σ, rms y = {d['rms_y']:.1f}σ")
    return "; ".join(parts)


def make_et(ctx: Context) -> FigureResult:
    """Paper Fig. ``et``: x-y trajectories of the delayed model, one per beta, shifted by Delta y = 80 sigma."""
    s = ctx.settings("et", TRAJ_QUICK, TRAJ_FULL)
    traj = trap_trajectories(ctx, s)
    fig = new_figure(ONE_COLUMN, 2.7)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {"trajectory": {}, "labels": {}}
    for k, (beta, d) in enumerate(traj.items()):
        offset = k * s["offset"]
        color = beta_color(beta)
        (line,) = plot_trajectory(ax, d["x"], d["y"], offset=offset, color=color)
        artists["trajectory"][beta] = line
        artists["labels"][beta] = ax.text(1.01, offset, rf"$\beta\sigma={beta:g}$", color=color, va="center",
                                          ha="left", fontsize=6.5, transform=ax.get_yaxis_transform())
    ax.axvline(s["L"], color="0.6", linewidth=0.6, linestyle="--")
    ax.set_xlabel(r"$x$ ($\sigma$)")
    ax.set_ylabel(r"$y + k\,\Delta y_A$ ($\sigma$)")
    ax.set_ylim(-40, (len(traj) - 1) * s["offset"] + 40)
    x_lo = min(float(np.min(d["x"])) for d in traj.values())
    ax.set_xlim(min(x_lo - 20, -50), s["L"] * 1.03)
    caption = (f"Trajectories of the delayed model (eq. bl) in the x-y plane for βσ = "
               f"{', '.join(f'{b:g}' for b in traj)} (bottom to top, shifted by Δy_A = {s['offset']:g}σ), "
               f"start (0, 0), target line x = {s['L']:g}σ (dashed).  τ_R = 65δ, v0 = 1σ/δ, η0 = 0.1/δ, D_T = 0; "
               f"Euler-Maruyama dt = {s['dt']:g}δ, one sample per {s['dt'] * s['stride']:g}δ, "
               f"censored at t = {s['t_max']:g}δ.  "
               f"{_traj_caption_numbers(traj, s)}.")
    data = {str(b): {"arrival": d["arrival"], "rms_y": d["rms_y"], "min_x": d["min_x"]} for b, d in traj.items()}
    return FigureResult("et", fig, artists, data, caption, s)


def make_2et(ctx: Context) -> FigureResult:
    """Paper Fig. ``2et``: x(t) of the same trajectories as ``et``."""
    s = ctx.settings("2et", TRAJ_QUICK, TRAJ_FULL)
    traj = trap_trajectories(ctx, s)
    fig = new_figure(ONE_COLUMN, 2.5)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {"trajectory": {}}
    for beta, d in traj.items():
        (line,) = plot_trajectory(ax, d["t"], d["x"], color=beta_color(beta), linewidth=0.8,
                                  label=rf"$\beta\sigma={beta:g}$")
        artists["trajectory"][beta] = line
    ax.axhline(s["L"], color="0.6", linewidth=0.6, linestyle="--")
    ax.set_xlabel(r"time $t$ ($\delta$)")
    ax.set_ylabel(r"$x$ ($\sigma$)")
    ax.set_xlim(0, s["t_max"])
    artists["legend"] = ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), handlelength=1.2)
    caption = (f"x-component of the trajectories of Fig. et against time (eq. bl) for βσ = "
               f"{', '.join(f'{b:g}' for b in traj)}; dashed: the target x = {s['L']:g}σ.  Same parameters and "
               f"random streams as fig_et.  {_traj_caption_numbers(traj, s)}.")
    data = {str(b): {"arrival": d["arrival"], "min_x": d["min_x"]} for b, d in traj.items()}
    return FigureResult("2et", fig, artists, data, caption, s)


# ----------------------------------------------------------------------------- mean arrival time vs L

MFPT_FULL = {"betas": [5.0, 10.0, 15.0, 20.0], "L_mc": [100.0, 250.0, 500.0, 750.0, 1000.0], "n": 1000,
             "dt": 0.02, "seed": 11, "L_curve": [50.0, 100.0, 200.0, 300.0, 500.0, 750.0, 1000.0],
             "resolution": "default", "closures": list(CLOSURE_ORDER), "x_min_fpe": -100.0}
MFPT_QUICK = {"L_mc": [100.0, 200.0, 400.0], "n": 100, "dt": 0.05, "L_curve": [50.0, 100.0, 200.0, 400.0],
              "resolution": "coarse"}
#: spherical rotation is ~2x slower per step and its MFPT 1.5x longer: fewer distances in --quick
MFPT_QUICK_3D = {**MFPT_QUICK, "L_mc": [100.0, 250.0], "L_curve": [50.0, 100.0, 250.0]}


def mfpt_vs_distance(ctx: Context, name: str, s: dict[str, Any], rotation: str) -> dict[str, Any]:
    """Delayed MC (no wall, as in the paper), FPE per closure (wall at x_min_fpe) and the paper's formula vs L."""
    data: dict[str, Any] = {"betas": list(s["betas"]), "L_mc": list(s["L_mc"]), "L_curve": list(s["L_curve"]),
                            "mc": {}, "fpe": {c: {} for c in s["closures"]},
                            "fpe_error": {c: {} for c in s["closures"]}, "paper": {}}
    for beta in s["betas"]:
        rows = []
        for L in s["L_mc"]:
            params = OpticalTrapParameters(beta=beta, L=L, rotation=rotation)
            mc = ctx.monte_carlo(name, params, dynamics="delayed", n=s["n"], dt=s["dt"], seed=s["seed"], x_min=NO_WALL)
            rows.append((mc.mfpt, mc.sem, mc.clipped_fraction))
        data["mc"][beta] = {"mfpt": [r[0] for r in rows], "sem": [r[1] for r in rows],
                            "clipped_fraction": [r[2] for r in rows]}
        curve_params = [OpticalTrapParameters(beta=beta, L=L, rotation=rotation, x_min=s["x_min_fpe"])
                        for L in s["L_curve"]]
        data["paper"][beta] = [paper_formula_for(p) for p in curve_params]
        for closure in s["closures"]:
            solved = [optical_trap_mfpt(p, closure=closure, resolution=s["resolution"]) for p in curve_params]
            data["fpe"][closure][beta] = [r.mfpt for r in solved]
            data["fpe_error"][closure][beta] = [r.grid_error_estimate for r in solved]
    return data


def draw_mfpt_vs_distance(data: dict[str, Any], *, rotation: str) -> tuple[Any, dict[str, Any]]:
    """Draw MC symbols, FPE closure curves and the paper's formula; returns (figure, artists)."""

    fig = new_figure(ONE_COLUMN, 3.4)
    ax = fig.add_subplot()
    artists: dict[str, Any] = {"mc": {}, "fpe": {c: {} for c in data["fpe"]}, "paper": {}}
    for beta in data["betas"]:
        color = beta_color(beta)
        (artists["paper"][beta],) = plot_curve(ax, data["L_curve"], data["paper"][beta], method="paper", zorder=1)
        for closure in data["fpe"]:
            (artists["fpe"][closure][beta],) = plot_curve(ax, data["L_curve"], data["fpe"][closure][beta],
                                                          method=closure, color=color, zorder=2)
        mc = data["mc"][beta]
        artists["mc"][beta] = plot_mc_points(ax, data["L_mc"], mc["mfpt"], mc["sem"], color=color, zorder=3)
    ax.set_xlabel(r"distance to the target $L$ ($\sigma$)")
    ax.set_ylabel(r"mean arrival time $\tau_{arr}$ ($\delta$)")
    ax.set_xlim(0, max(data["L_curve"]) * 1.04)
    ax.set_ylim(0, None)
    paper_name = "paper eq. arrive" if rotation == "2d" else "paper eq. arrive_3d"
    method_handles = [legend_handle(color="0.2", marker="o", linestyle="none", markersize=3.5,
                             label="delayed MC (eq. bl)" if rotation == "2d" else "delayed MC (eq. bio1)")]
    method_handles += [legend_handle(color="0.2", label=f"FPE {c}", **{k: v for k, v in METHOD_STYLES[c].items()})
                       for c in data["fpe"]]
    method_handles.append(legend_handle(label=paper_name, **METHOD_STYLES["paper"]))
    beta_handles = [legend_handle(color=beta_color(b), linewidth=2.0, label=rf"$\beta\sigma={b:g}$")
                    for b in data["betas"]]
    artists["legend"] = ax.legend(handles=method_handles + beta_handles, loc="lower center", ncol=3,
                                  bbox_to_anchor=(0.5, 1.0), fontsize=6.0, handlelength=2.2, columnspacing=0.9)
    fig.tight_layout()
    return fig, artists


def _mfpt_caption(data: dict[str, Any], s: dict[str, Any], rotation: str) -> str:
    L = data["L_mc"][-1]
    j = data["L_curve"].index(L) if L in data["L_curve"] else None
    parts = []
    for beta in data["betas"]:
        mc = data["mc"][beta]
        text = f"βσ = {beta:g}: MC {mc['mfpt'][-1]:.0f} ± {mc['sem'][-1]:.0f}"
        if j is not None:
            text += ", " + ", ".join(f"{c} {data['fpe'][c][beta][j]:.0f}" for c in data["fpe"])
            text += f", paper {data['paper'][beta][j]:.0f}"
        parts.append(text)
    model = "eq. bl (disk-like rotation)" if rotation == "2d" else "eq. bio1 (spherical rotation)"
    formula = "2L/(v0² βδ)" if rotation == "2d" else "3L/(v0² βδ)"
    clipped = max(max(v["clipped_fraction"]) for v in data["mc"].values())
    return (f"Mean arrival time against distance L for βσ = {', '.join(f'{b:g}' for b in data['betas'])} "
            f"(colours).  Symbols: delayed Monte Carlo of {model}, {s['n']} runs per point, dt = {s['dt']:g}δ, no "
            f"wall, error bars one standard error (intensity clipped at 0 in at most {100 * clipped:.1f} % of steps).  "
            f"Coloured lines: Fokker-Planck MFPT of each Markov closure (solid self-consistent, dashed linear = "
            f"paper eq. fl, dotted coarse-grained eq. flf), {s['resolution']} grid, Richardson-extrapolated, "
            f"reflecting wall at x = {s['x_min_fpe']:g}σ.  Grey: the paper's formula {formula} (it coincides with "
            f"the coarse-grained FPE).  At L = {L:g}σ (δ): " + "; ".join(parts) + ".")


def make_3et(ctx: Context) -> FigureResult:
    """Paper Fig. ``3et``: mean arrival time vs L, disk-like rotation."""
    s = ctx.settings("3et", MFPT_QUICK, MFPT_FULL)
    data = mfpt_vs_distance(ctx, "3et", s, "2d")
    fig, artists = draw_mfpt_vs_distance(data, rotation="2d")
    return FigureResult("3et", fig, artists, data, _mfpt_caption(data, s, "2d"), s)


def make_3d(ctx: Context) -> FigureResult:
    """Paper Fig. ``3d``: mean arrival time vs L, spherical rotation (eq. ``bio1``)."""
    s = ctx.settings("3d", MFPT_QUICK_3D, MFPT_FULL)
    data = mfpt_vs_distance(ctx, "3d", s, "3d")
    fig, artists = draw_mfpt_vs_distance(data, rotation="3d")
    return FigureResult("3d", fig, artists, data, _mfpt_caption(data, s, "3d"), s)
