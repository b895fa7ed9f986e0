"""High-level solves of the paper's models: MFPT with grid-convergence control, arrival-time
distributions and channel statistics.  The ``fpe`` command is a thin layer over these functions.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fpe.engine.assembly import Generator
from fpe.engine.backward import mean_first_passage_time
from fpe.engine.checks import require_choice
from fpe.engine.errors import ParameterError
from fpe.engine.forward import arrival_time_distribution
from fpe.engine.io import to_jsonable
from fpe.engine.results import ArrivalTimeDistribution, MFPTResult, Provenance, ResultBase
from fpe.engine.spectrum import stationary_distribution
from fpe.engine.transport import split_arrival_time_distribution
from fpe.models.delayed_closure import memory_velocity_law
from fpe.models.formulas import paper_mean_arrival_time, paper_mean_arrival_time_3d
from fpe.models.optical_trap import (
    RESOLUTIONS,
    TRAP_CLOSURES,
    Resolution,
    default_coordinates,
    optical_trap_generator,
    resolve_resolution,
)
from fpe.models.parameters import OpticalTrapParameters
from fpe.models.validity import validity_note

__all__ = [
    "FORWARD_PRESET_CELL_LIMIT_3D",
    "PRESET_CELL_LIMIT_3D",
    "XYPHI_TRAP_RESOLUTIONS",
    "ChannelStatistics",
    "ModelMFPT",
    "optical_trap_arrival",
    "optical_trap_channel",
    "optical_trap_mfpt",
    "paper_formula_for",
    "refined_mfpt",
    "refuse_large_forward_preset",
    "refuse_large_preset",
]


def richardson(values: list[float]) -> tuple[float, float, bool, float]:
    """Three-grid Richardson extrapolation of values on spacings 4h, 2h, h.

    Returns (best, observed_order, extrapolated, error_estimate).  The order
    p = log2((v_2h - v_4h)/(v_h - v_2h)) is accepted in [0.5, 3]; otherwise the
    finest value is returned with the last difference as the error estimate.
    """
    best, order, extrapolated = values[-1], float("nan"), False
    error = abs(values[-1] - values[-2]) if len(values) >= 2 else float("nan")
    if len(values) == 3:
        d1, d2 = values[1] - values[0], values[2] - values[1]
        if d2 == 0.0:
            return best, order, False, 0.0
        if d1 * d2 > 0:
            order = float(np.log2(d1 / d2))
            if 0.5 <= order <= 3.0:
                best = values[2] + d2 / (2.0**order - 1.0)
                extrapolated = True
                error = abs(best - values[2])
    return float(best), order, extrapolated, float(error)


def paper_formula_for(params: OpticalTrapParameters) -> float:
    """The paper's closed form for the mean arrival time: 2L/(v0^2 beta delta) (2d) or 3L/(...) (3d)."""
    return paper_mean_arrival_time(params) if params.rotation == "2d" else paper_mean_arrival_time_3d(params)


@dataclass(frozen=True)
class ModelMFPT(ResultBase):
    """Mean arrival time of a model, with its grid-refinement evidence.

    Attributes
    ----------
    mfpt : float
        Best estimate of the mean arrival time (delta): the Richardson-extrapolated
        value if ``extrapolated`` is True, else the finest grid's value.
    mfpt_grid : float
        Value on the finest grid.
    extrapolated : bool
        Whether ``mfpt`` is a Richardson extrapolation in the x-spacing.
    observed_order : float
        Order of convergence in dx estimated from three grids (NaN with fewer).
    grid_error_estimate : float
        |mfpt - mfpt_grid| (or the last refinement difference), an estimate of the discretisation error;
        plus ``angular_error_estimate`` where that was measured.
    refinement : list of dict
        One entry per grid: dx (largest cell width along the first axis), cells, shape, mfpt, seconds.
    std : float
        Standard deviation of the arrival time on the finest grid.
    paper_formula : float
        The paper's closed form at these parameters (for comparison only).
    closure, coords, resolution : str
        What was solved.
    result : MFPTResult
        The finest grid's full backward result (field, moments, splitting, diagnostics, provenance).
    wall_s : float
        Wall time of all solves (s).
    angular_error_estimate : float
        |T(n) - T(n/2)|/3 from one extra solve with half the angular cells on the
        finest grid (second-order angular error), or NaN where not measured.
    closure_error_estimate : float
        Closure ``"delayed"``: |T_delayed - T_memory| on the same grids, the size of the last
        level of its hierarchy (the window-shape correction added to the one-state memory).  Photon nudging with
        ``orientation="estimated"``: |T_estimated - T_true|, the spread between the lag-averaged
        closure and the model without heading lag.  NaN otherwise.
    domain_error_estimate : float
        Photon nudging with the default (open-plane) domain: the change of the mean when the
        outer radius last grew (see :func:`fpe.models.photon_nudging.open_plane_domain`;
        on (x, y, phi) the open-plane error of its bounded circle); NaN otherwise.
    validity : str
        A note on the model's validity at these parameters (the closure's measured error at the
        nearest point of :mod:`fpe.models.validity`), or "" where there is none.
    """

    mfpt: float
    mfpt_grid: float
    extrapolated: bool
    observed_order: float
    grid_error_estimate: float
    refinement: list[dict[str, Any]]
    std: float
    paper_formula: float
    closure: str
    coords: str
    resolution: str
    result: MFPTResult = field(repr=False)
    wall_s: float = 0.0
    angular_error_estimate: float = float("nan")
    closure_error_estimate: float = float("nan")
    domain_error_estimate: float = float("nan")
    validity: str = ""

    status: int = 0
    message: str = "converged"

    @property
    def provenance(self) -> Provenance:
        """Provenance of the finest grid's solve."""
        return self.result.provenance

    def to_dict(self) -> dict[str, Any]:
        """Same as :meth:`summary` (the name used before the result protocol)."""
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (keys used by ``fpe mfpt --json``)."""
        r = self.result
        return to_jsonable({
            **self._protocol_keys(),
            "mfpt": self.mfpt, "mfpt_grid": self.mfpt_grid, "extrapolated": self.extrapolated,
            "observed_order": self.observed_order, "grid_error_estimate": self.grid_error_estimate,
            "angular_error_estimate": self.angular_error_estimate,
            "closure_error_estimate": self.closure_error_estimate,
            "domain_error_estimate": self.domain_error_estimate, "validity": self.validity,
            "std": self.std, "moments": list(r.moments), "splitting": r.splitting,
            "paper_formula": self.paper_formula, "closure": self.closure, "coords": self.coords,
            "resolution": self.resolution, "refinement": self.refinement,
            "params": r.provenance.parameters, "grid": r.provenance.grid, "scheme": r.provenance.scheme,
            "wall_layer_fraction": r.diagnostics.get("wall_layer_fraction"),
            "residual": r.residual, "version": r.provenance.version, "wall_s": self.wall_s,
            "linear_solver": r.diagnostics.get("solver"), "peak_rss_mb": r.diagnostics.get("peak_rss_mb"),
        })


def _start_spec(params: OpticalTrapParameters, coords: str, phi0: float | None) -> dict[str, Any]:
    spec: dict[str, Any] = {}
    names = coords.split(",")
    if "x" in names:
        spec["x"] = 0.0
    if "y" in names:
        spec["y"] = 0.0
    if phi0 is not None:
        if "phi" in names:
            spec["phi"] = float(phi0)
        elif "u" in names:
            spec["u"] = float(np.cos(phi0))
        else:
            raise ParameterError("phi0", phi0, "only for coords with an orientation (phi or u)")
    return spec


def optical_trap_mfpt(
    params: OpticalTrapParameters,
    *,
    closure: str = "self-consistent",
    coords: str | None = None,
    resolution: str | Resolution = "default",
    extrapolate: bool = True,
    phi0: float | None = None,
    moments: int = 2,
    method: str = "auto",
) -> ModelMFPT:
    """Mean arrival time at x = L of the optical-trap model under ``closure``.

    With ``extrapolate`` (default) the problem is solved on three x-spacings
    dx, 2dx, 4dx at the preset's angular resolution; the observed order p
    gives the Richardson limit T(dx) + (T(dx) - T(2dx))/(2^p - 1).  (With
    D_T = 0 the x-transport is upwinded, so p ~ 1; the angular error is second
    order and controlled by the preset.)  If p falls outside [0.5, 3] the
    finest value is returned unextrapolated and the error estimate is the last
    refinement difference.

    Parameters
    ----------
    params : OpticalTrapParameters
        Model parameters.
    closure : {"self-consistent", "linear", "coarse-grained", "delayed"}
        Markov closure (default ``"self-consistent"``, as ``fpe --closure``); ``"delayed"`` is the memory
        closure of :mod:`fpe.models.delayed_closure` (D_T = 0), whose result carries ``closure_error_estimate``.
    coords : str, optional
        Coordinates (default: the fast exact reduction x,phi / x,u / x).
    resolution : {"coarse", "default", "fine"} or Resolution
        Finest grid.
    extrapolate : bool
        Three-grid Richardson extrapolation in dx.
    phi0 : float, optional
        Fixed start orientation (radians from the x-axis); default uniform.
    moments : int
        Raw moments to compute on the finest grid.
    method : str
        Linear solver (see :func:`fpe.mean_first_passage_time`).
    """
    start = time.perf_counter()
    require_choice("closure", closure, TRAP_CLOSURES)
    coords = coords or default_coordinates(params.rotation, closure)
    res = trap_resolution(resolution, coords)
    refuse_unresolved_grid(params, res, closure)
    try:
        formula = paper_formula_for(params)
    except ParameterError:
        formula = float("nan")
    # The memory closure's velocity law is one stationary solve, shared by all x-grids.
    law = memory_velocity_law(params) if closure == "delayed" else None

    def solved(velocity_law: Any, moments_: int) -> ModelMFPT:
        return refined_mfpt(
            lambda factor: optical_trap_generator(params, closure=closure, coords=coords,
                                                  resolution=res.coarsened(factor), velocity_law=velocity_law),
            _start_spec(params, coords, phi0), factors=[4, 2, 1] if extrapolate else [1], moments=moments_,
            method=method, paper_formula=formula, closure=closure, coords=coords,
            resolution=resolution if isinstance(resolution, str) else "custom", started=start)

    result = solved(law, moments)
    if law is None:
        return replace(result, validity=validity_note(params, closure))
    # The level below (the one-state memory without the window correction) on the same grids.
    lower = solved(law.memory_only(), 1)
    # The memory-grid error (relative change of the mean velocity at half the memory cells) adds to the grid error.
    if lower.status != 0:
        result = replace(result, status=1, message=f"{result.message}; the one-state memory solve behind the "
                         f"closure error estimate failed: {lower.message}".removeprefix("converged; "))
    return replace(result, closure_error_estimate=abs(result.mfpt - lower.mfpt),
                   grid_error_estimate=result.grid_error_estimate + abs(result.mfpt) * law.memory_grid_error,
                   wall_s=time.perf_counter() - start, validity=validity_note(params, closure))


#: Presets of the full (x, y, phi) trap.  The arrival at x = L does not depend on y
#: (the x-equation involves only x and phi), so the discrete T(x, y, phi) equals the
#: (x, phi) one on every y-grid (4e-15, docs/models.md); n_y = 8 keeps the 3-axis
#: solves inside the one-minute budget.  Pass a Resolution for a finer y-field.
XYPHI_TRAP_RESOLUTIONS = {name: replace(res, n_y=8) for name, res in RESOLUTIONS.items()}

#: Largest finest grid (active cells) a named optical-trap preset may solve on three coupled
#: axes (photon nudging has its own, ``fpe.models.photon_nudging.XYPHI_NUDGING_CELL_LIMIT``).
#: Measured (shared machine, CPU time): one kinetic adjoint solve of 1e6 trap cells takes
#: ~22 s and the finest grid gets 3-4 solves, so the "fine" preset (1.05e6 cells) would
#: need 70-90 s; it is refused, "default" (2.6e5 cells) runs.  An explicit Resolution runs anyway.
PRESET_CELL_LIMIT_3D = 600_000


def trap_resolution(resolution: str | Resolution, coords: str) -> Resolution:
    """The trap grid preset for ``coords`` (:data:`XYPHI_TRAP_RESOLUTIONS` on x,y,phi)."""
    if coords == "x,y,phi" and isinstance(resolution, str):
        return XYPHI_TRAP_RESOLUTIONS[require_choice("resolution", resolution, tuple(XYPHI_TRAP_RESOLUTIONS))]
    return resolve_resolution(resolution)


#: The finest x-cell may be at most L / MIN_CELLS_PER_L wide: wider cells cannot resolve the distance to
#: the target (x_min = -1e6 on the coarse preset gave 3900-sigma cells for L = 1000 and a mean of 8.8 against
#: 790 on the finest grid alone).
MIN_CELLS_PER_L = 10


def refuse_unresolved_grid(params: OpticalTrapParameters, res: Resolution, closure: str = "self-consistent") -> None:
    """ParameterError if the finest x-spacing dx = (L - x_min)/n_x cannot resolve the problem.

    Refused: dx > L / MIN_CELLS_PER_L (the distance to the target), and, for the closures
    with an orientation, a cell Peclet number v0 dx / (2 D_x) > 1, D_x = D_T + v0^2 tau_R/2
    (2d) or D_T + v0^2 tau_R/3 (3d) the x-diffusion of the free ABP at long times: then the
    upwind flux's numerical diffusion v0 dx/2 exceeds the physical spreading (the persistence
    length v0 tau_R is below one cell), and the answer would be the scheme's, not the model's.
    """
    dx = (params.L - params.x_min) / res.n_x
    if dx > params.L / MIN_CELLS_PER_L:
        needed = int(np.ceil(MIN_CELLS_PER_L * (params.L - params.x_min) / params.L))
        closest = -(res.n_x / MIN_CELLS_PER_L - 1.0) * params.L
        raise ParameterError(
            "x_min", params.x_min, f">= {closest:.6g} for L = {params.L:g} on {res.n_x} x-cells (a spacing "
            f"<= L/{MIN_CELLS_PER_L})",
            f"the x-cells would be {dx:.4g} sigma wide, too wide to resolve the distance L = {params.L:g} to the "
            f"target; move the reflecting wall closer (e.g. --x-min -100), use a finer --resolution, or pass a "
            f"Resolution with n_x >= {needed} (Python API)")
    spread = params.d_trans + params.v0**2 * params.tau_r / (2.0 if params.rotation == "2d" else 3.0)
    if closure != "coarse-grained" and params.v0 * dx / (2.0 * spread) > 1.0:
        raise ParameterError(
            "tau_r", params.tau_r, f"a persistence length v0 tau_R resolved by the x-cells (cell Peclet number "
            f"v0 dx/(2 D_x) <= 1; here {params.v0 * dx / (2.0 * spread):.3g} with dx = {dx:.3g} sigma)",
            "the orientation decorrelates within one cell, so the grid's numerical diffusion would exceed the "
            "physical one; use a larger --tau-r, a shorter domain (--L, --x-min), a finer --resolution, or "
            "--closure coarse-grained (the diffusive limit)")


def refuse_large_preset(cells: int, shape: tuple[int, ...], resolution: str, cell_limit: int, *,
                        counted: str = "active cells") -> None:
    """Refuse a named preset whose finest 3-axis grid is too large to finish in about a minute.

    Parameters
    ----------
    cells : int
        Size of the finest grid, counted as ``counted`` says.
    shape : tuple of int
        Its grid shape (only grids with three or more axes of more than one cell are refused).
    resolution : str
        The preset's name; ``"custom"`` (an explicit grid) always runs.
    cell_limit : int
        Largest allowed ``cells``.
    counted : str
        What ``cells`` counts, for the message: "active cells" (an assembled generator) or
        "grid cells" (a grid checked before assembly, which costs nothing).

    Raises
    ------
    ParameterError
        Naming ``resolution``, the limit and the grid's size.
    """
    if resolution != "custom" and sum(n > 1 for n in shape) >= 3 and cells > cell_limit:
        raise ParameterError("resolution", resolution,
                             f"a preset whose finest 3-axis grid has <= {cell_limit:,} {counted}",
                             f"this one has {cells:,} {counted} (shape {shape}) and would run for "
                             "minutes; use a coarser --resolution, the exact reduction, or pass a grid "
                             "explicitly (Python API) to run it anyway")


#: Largest 3-axis grid a named preset may propagate forward (arrival-time densities):
#: the implicit steps need one Krylov solve each (hundreds of steps), measured 154 s
#: CPU at 9.8e4 cells (trap x,y,phi, --resolution coarse), so every named
#: (x, y, phi) preset is refused; an explicit grid runs anyway.
FORWARD_PRESET_CELL_LIMIT_3D = 50_000


def refuse_large_forward_preset(cells: int, shape: tuple[int, ...], resolution: Any) -> None:
    """Refuse a forward (arrival-time) run on a named 3-axis preset above ``FORWARD_PRESET_CELL_LIMIT_3D``.

    Parameters
    ----------
    cells : int
        Cells of the grid (active cells, or all grid cells when checked before assembly).
    shape : tuple of int
        Its grid shape.
    resolution : str or Resolution
        A preset name is refused above the limit; an explicit grid always runs.

    Raises
    ------
    ParameterError
        Naming ``resolution``, the limit and the grid's size.
    """
    if isinstance(resolution, str) and sum(n > 1 for n in shape) >= 3 and cells > FORWARD_PRESET_CELL_LIMIT_3D:
        raise ParameterError("resolution", resolution,
                             f"a preset whose 3-axis grid has <= {FORWARD_PRESET_CELL_LIMIT_3D:,} cells for a "
                             "forward (arrival-time) run",
                             f"this one has {cells:,} cells and the implicit steps would run for minutes; "
                             "use the exact reduction (default --coords), fpe mfpt for the mean and moments, "
                             "or pass a grid explicitly (Python API) to run it anyway")


def refined_mfpt(
    build: Callable[[int], Generator],
    start_spec: Mapping[str, Any],
    *,
    factors: Sequence[int],
    moments: int,
    method: str,
    paper_formula: float,
    closure: str,
    coords: str,
    resolution: str,
    started: float,
    build_half_angles: Callable[[], Generator] | None = None,
    cell_limit: int | None = None,
) -> ModelMFPT:
    """Solve the MFPT on the grids ``build(factor)`` (coarsest first) and Richardson-extrapolate.

    Shared by every model: ``build(f)`` returns the generator on the grid coarsened
    ``f`` times along the axes with a first-order error; the finest grid (factor 1)
    also gets the requested moments and the wall diagnostics.  ``build_half_angles``,
    if given, returns the finest grid with half the angular cells; its solve adds
    the angular error estimate to ``grid_error_estimate``.  A named preset whose finest
    3-axis grid has more than ``cell_limit`` active cells (default :data:`PRESET_CELL_LIMIT_3D`)
    is refused before any solve.
    """
    refinement: list[dict[str, Any]] = []
    result: MFPTResult | None = None
    # The finest grid is built first so that a preset too large to finish is refused before any solve.
    t_finest = time.perf_counter()
    finest_gen = build(factors[-1])
    refuse_large_preset(finest_gen.size, finest_gen.grid.shape, resolution,
                        PRESET_CELL_LIMIT_3D if cell_limit is None else cell_limit)
    finest_build = time.perf_counter() - t_finest
    for factor in factors:
        finest = factor == factors[-1]
        t0 = time.perf_counter() - (finest_build if finest else 0.0)
        gen = finest_gen if finest else build(factor)
        result = mean_first_passage_time(gen, start_spec, moments=moments if finest else 1, method=method,
                                         wall_diagnostics=finest)
        refinement.append({"dx": float(gen.grid.axes[0].widths.max()), "cells": gen.size,
                           "shape": list(gen.grid.shape), "mfpt": result.value,
                           "seconds": time.perf_counter() - t0, "status": int(result.status),
                           "message": result.message})
    assert result is not None
    failed = [(r, f) for r, f in zip(refinement, factors, strict=True) if r["status"] != 0]
    if failed:
        # A failed solve is never extrapolated: the finest value stands alone if it succeeded, else NaN.
        best, order, extrapolated = (result.value if result.status == 0 else float("nan")), float("nan"), False
        error = float("nan")
        status = 1
        message = "; ".join(f"the solve on grid {r['shape']} (coarsened {f}x) failed: {r['message']}"
                            for r, f in failed) + " -- not extrapolated"
    else:
        best, order, extrapolated, error = richardson([r["mfpt"] for r in refinement])
        status, message = 0, "converged"
    angular = float("nan")
    if build_half_angles is not None:
        # Kept out of ``refinement``, whose records are one per spacing of the first axis.
        half = mean_first_passage_time(build_half_angles(), start_spec, moments=1, method=method,
                                       wall_diagnostics=False)
        if half.status != 0:
            status, message = 1, f"the half-angle solve failed: {half.message} -- no angular error estimate"
        else:
            # Second order in the angular step: the error of the fine value is a third of the difference.
            angular = abs(result.value - half.value) / 3.0
    return ModelMFPT(
        mfpt=float(best), mfpt_grid=float(result.value), extrapolated=extrapolated,
        observed_order=order, grid_error_estimate=float(error) + (0.0 if np.isnan(angular) else angular),
        refinement=refinement, std=result.std, paper_formula=paper_formula, closure=closure, coords=coords,
        resolution=resolution, result=result, wall_s=time.perf_counter() - started,
        angular_error_estimate=angular, status=status, message=message,
    )


def optical_trap_arrival(
    params: OpticalTrapParameters,
    *,
    closure: str = "self-consistent",
    coords: str | None = None,
    resolution: str | Resolution = "default",
    phi0: float | None = None,
    forward: str = "generator",
    **options: Any,
) -> ArrivalTimeDistribution:
    """Arrival-time distribution at x = L on the preset grid (default closure ``"self-consistent"``).

    ``forward="generator"`` (default) integrates dP/dt = Q P with the adaptive
    stepper; ``options`` go to :func:`fpe.arrival_time_distribution`
    (survival_tol, t_max, method, rtol, ...).  ``forward="split"`` uses the
    semi-Lagrangian split solver :func:`fpe.engine.transport.split_arrival_time_distribution`
    (D_T = 0 and a closure whose x-velocity depends on the orientation only: linear,
    self-consistent), which keeps the ballistic arrival front sharp; ``options``
    then go to that function (dt, courant, survival_tol, t_max).
    """
    require_choice("forward", forward, ("generator", "split"))
    coords = coords or default_coordinates(params.rotation, closure)
    refuse_unresolved_grid(params, trap_resolution(resolution, coords), closure)
    law = memory_velocity_law(params) if closure == "delayed" else None
    gen = optical_trap_generator(params, closure=closure, coords=coords, resolution=trap_resolution(resolution, coords),
                                 velocity_law=law)
    if forward != "split":
        refuse_large_forward_preset(gen.size, gen.grid.shape, resolution)
    if forward == "split":

        dist = split_arrival_time_distribution(gen, _start_spec(params, coords, phi0), **options)
    else:
        dist = arrival_time_distribution(gen, _start_spec(params, coords, phi0), **options)
    # The closure's measured error against the delayed model, as for the MFPT (ModelMFPT.validity).
    return replace(dist, diagnostics={**dist.diagnostics, "validity": validity_note(params, closure)})


@dataclass(frozen=True)
class ChannelStatistics(ResultBase):
    """Stationary channel statistics of the (y, phi) reduction (no target: the channel is closed).

    Attributes
    ----------
    mean_y2 : float
        Stationary <y^2> (sigma^2), Richardson-extrapolated in the y-spacing if ``extrapolated``.
    mean_y2_grid : float
        <y^2> on the finest grid.
    extrapolated : bool
        Whether ``mean_y2`` is extrapolated.
    observed_order : float
        Observed convergence order in dy.
    grid_error_estimate : float
        Estimated discretisation error of ``mean_y2``.
    refinement : list of dict
        n_y, mean_y2 per grid.
    y : ndarray
        Cell centres along y (finest grid).
    density_y : ndarray
        Stationary marginal density p(y) (1/sigma).
    wall_mass : float
        Probability in the outermost y-cells (large values mean the domain truncates the channel).
    closure : str
        Closure used.
    params : dict
        Parameters.
    grid : dict
        Finest grid description.
    wall_s : float
        Wall time (s).
    status : int
        0: every stationary solve succeeded (a failed solve raises).
    message : str
        Human-readable status.
    """

    mean_y2: float
    mean_y2_grid: float
    extrapolated: bool
    observed_order: float
    grid_error_estimate: float
    refinement: list[dict[str, Any]]
    y: np.ndarray
    density_y: np.ndarray
    wall_mass: float
    closure: str
    params: dict[str, Any]
    grid: dict[str, Any]
    wall_s: float
    status: int = 0
    message: str = "converged"

    @property
    def provenance(self) -> Provenance:
        """Parameters and the finest grid of the channel solve."""
        return Provenance(parameters=self.params, grid=self.grid,
                          scheme={"solver": "stationary", "extrapolated": self.extrapolated})

    def to_dict(self) -> dict[str, Any]:
        """Same as :meth:`summary` (the name used before the result protocol)."""
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (keys used by ``fpe steady --json``)."""
        return to_jsonable({**self._protocol_keys(), "mean_y2": self.mean_y2, "mean_y2_grid": self.mean_y2_grid,
                "extrapolated": self.extrapolated,
                "observed_order": self.observed_order, "grid_error_estimate": self.grid_error_estimate,
                "refinement": self.refinement, "wall_mass": self.wall_mass, "closure": self.closure,
                "params": self.params, "grid": self.grid, "wall_s": self.wall_s})


#: Largest stationary probability in the two outermost y-cells of a channel solve; above it the walls of the
#: y-domain, not the trap, set <y^2>.  A confined channel leaves ~1e-19 there (beta = 10, 30, 100, both closures,
#: eta0 = 0.1, default y-domain); a y-domain of +-3 sigma at the paper's parameters leaves far more.  (Eq. fl without
#: the intensity's clip at 0 left 0.38 at beta = 10: a trap that repels where the intensity is negative.)
CHANNEL_WALL_MASS_LIMIT = 1e-3


def _refuse_unconfined(params: OpticalTrapParameters, closure: str, wall_mass: float, half_width: float) -> None:
    """ParameterError if the stationary state piles up at the y-walls (the trap does not confine y)."""
    if wall_mass > CHANNEL_WALL_MASS_LIMIT:
        raise ParameterError(
            "y_half_width", half_width, f"a confined channel (stationary mass in the outermost y-cells <= "
            f"{CHANNEL_WALL_MASS_LIMIT:g})",
            f"with closure={closure!r}, eta0={params.eta0:g} {wall_mass:.1%} of the probability sits at the walls "
            f"y = +-{half_width:.4g}, so <y^2> would be the domain's size, not the channel's: use a wider "
            "y_half_width (the default, None, fits the channel) or a stiffer trap (--eta0)")


def optical_trap_channel(
    params: OpticalTrapParameters,
    *,
    closure: str = "self-consistent",
    resolution: str | Resolution = "default",
    y_half_width: float | None = None,
    extrapolate: bool = True,
) -> ChannelStatistics:
    """Stationary <y^2> and p(y) of the channel from the (y, phi) reduction (2d rotation).

    ``closure`` is ``"self-consistent"`` (default) or ``"linear"`` (eq. fl with the
    intensity clipped at 0, as in the Monte Carlo).  With ``extrapolate`` the
    stationary state is solved on n_y/4, n_y/2 and n_y cells (the y-transport is
    upwinded when D_T = 0) and Richardson-extrapolated.
    """
    start = time.perf_counter()
    if closure == "coarse-grained":
        raise ParameterError("closure", closure, "'linear' or 'self-consistent' for the (y, phi) channel",
                             "the coarse-grained channel is the OU process of fpe.models.formulas")
    if params.rotation != "2d":
        raise ParameterError("rotation", params.rotation, "'2d' for the (y, phi) channel")
    if params.eta0 <= 0.0:
        raise ParameterError("eta0", params.eta0, "> 0 for the channel statistics",
                             "without the trap's stiffness nothing confines y and there is no stationary channel; "
                             "the default is 0.1")
    res = resolve_resolution(resolution)
    refinement: list[dict[str, Any]] = []
    for factor in ([4, 2, 1] if extrapolate else [1]):
        gen = optical_trap_generator(params, closure=closure, coords="y,phi", resolution=res.coarsened(factor),
                                     y_half_width=y_half_width)
        p = stationary_distribution(gen)
        y_axis = gen.grid.axis("y")
        marginal = p.sum(axis=1)
        _refuse_unconfined(params, closure, float(marginal[0] + marginal[-1]), float(y_axis.edges[-1]))
        refinement.append({"n_y": y_axis.n, "mean_y2": float(marginal @ y_axis.centers**2)})
    best, order, extrapolated, error = richardson([r["mean_y2"] for r in refinement])
    return ChannelStatistics(
        mean_y2=best, mean_y2_grid=refinement[-1]["mean_y2"], extrapolated=extrapolated,
        observed_order=order, grid_error_estimate=error, refinement=refinement,
        y=y_axis.centers, density_y=marginal / y_axis.widths,
        wall_mass=float(marginal[0] + marginal[-1]), closure=closure,
        params={**params.to_dict(), "closure": closure}, grid=gen.grid.describe(),
        wall_s=time.perf_counter() - start,
    )
