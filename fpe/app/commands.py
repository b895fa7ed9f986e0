"""Dispatch from a flat settings mapping (CLI flags / TOML keys) to the model solvers.

This is the only place that knows how the command-line vocabulary
(``--model``, ``--closure``, ``--coords``, ``--dynamics``) maps onto the Python
API; the CLI and sweeps both go through it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from fpe.app.config import build_parameters
from fpe.app.settings import KINDS, MODELS, check_models, default
from fpe.engine.checks import require_choice
from fpe.engine.errors import ParameterError
from fpe.models.analytic import abp_mean_position
from fpe.models.photon_nudging import photon_nudging_arrival, photon_nudging_mfpt
from fpe.models.solve import optical_trap_arrival, optical_trap_channel, optical_trap_mfpt
from langevin_check import NO_WALL, simulate_first_passage, simulate_free_abp
from langevin_check.config import make_config

__all__ = ["check_point", "run_monte_carlo", "solve_arrival", "solve_mfpt", "solve_steady"]


def _model(settings: Mapping[str, Any], *, allowed: tuple[str, ...] = MODELS[:2]) -> str:
    """The model name, refusing settings that belong to another model (they would be silently ignored)."""
    model = require_choice("model", settings.get("model") or default("model"), allowed)
    check_models(model, settings)
    return model


def _given(settings: Mapping[str, Any], key: str, context: str) -> Any:
    # "is None", not "or": an explicit 0 must reach the validation, not become the default.
    return default(key, context) if settings.get(key) is None else settings[key]


def _fpe_options(settings: Mapping[str, Any], model: str) -> dict[str, Any]:
    """Closure, coordinates, resolution and start orientation of an FPE solve (the defaults of the schema)."""
    if model == "photon-nudging":
        return {"coords": settings.get("coords") or default("coords", model),
                "resolution": settings.get("resolution") or default("resolution"),
                "orientation": settings.get("orientation") or default("orientation", "mfpt")}
    return {"closure": settings.get("closure") or default("closure"), "coords": settings.get("coords"),
            "resolution": settings.get("resolution") or default("resolution"), "phi0": settings.get("phi0")}


def _mfpt_call(settings: Mapping[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
    """(solver, parameters, keyword arguments) of ``solve_mfpt``, every input checked."""
    model = _model(settings)
    params = build_parameters(settings)
    options = {**_fpe_options(settings, model), "extrapolate": settings.get("extrapolate", True) is not False}
    if model == "photon-nudging":
        return photon_nudging_mfpt, params, {**options, "plane_transport": settings.get("plane_transport") or "auto"}
    if settings.get("plane_transport") not in (None, "faces"):
        raise ParameterError("plane_transport", settings["plane_transport"], "'faces' for the optical trap",
                             "the lattice jumps are for photon nudging on coords x,y,phi")

    return optical_trap_mfpt, params, options


def solve_mfpt(settings: Mapping[str, Any], *, geometry: Any = None) -> Any:
    """MFPT of the configured model (a :class:`~fpe.models.solve.ModelMFPT` for both models).

    ``geometry`` (a :class:`fpe.engine.geometry.Geometry`, photon nudging on x,y,phi) adds shapes;
    every other option (resolution, extrapolation, transport, orientation) is the same as without.
    """
    solver, params, options = _mfpt_call(settings)
    if geometry is not None:
        options = {**options, "geometry": geometry}
    return solver(params, **options)


def _arrival_call(settings: Mapping[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
    """(solver, parameters, keyword arguments) of ``solve_arrival``, every input checked."""
    model = _model(settings)
    params = build_parameters(settings)
    options = _fpe_options(settings, model)
    for key in ("survival_tol", "t_max"):
        if settings.get(key) is not None:
            options[key] = settings[key]
    if model == "photon-nudging":

        if settings.get("forward") not in (None, "generator"):
            raise ParameterError("forward", settings["forward"], "'generator' for photon nudging",
                                 "the split solver needs an x-velocity independent of x (optical trap)")
        return photon_nudging_arrival, params, options

    return optical_trap_arrival, params, {**options, "forward": settings.get("forward") or default("forward")}


def solve_arrival(settings: Mapping[str, Any]) -> Any:
    """Arrival-time distribution of the configured model."""
    solver, params, options = _arrival_call(settings)
    return solver(params, **options)


def solve_steady(settings: Mapping[str, Any]) -> Any:
    """Stationary channel statistics (optical trap, coords y,phi)."""
    if _model(settings) != "optical-trap":
        raise ParameterError("model", settings.get("model"), "'optical-trap' for fpe steady")
    coords = settings.get("coords") or default("coords", "steady")
    if coords != "y,phi":
        raise ParameterError("coords", coords, "'y,phi' for fpe steady")

    return optical_trap_channel(build_parameters(settings), closure=settings.get("closure") or default("closure"),
                                resolution=settings.get("resolution") or default("resolution"))


def _monte_carlo_call(settings: Mapping[str, Any]) -> tuple[str, Any, dict[str, Any]]:
    """(``"free-abp"`` or the dynamics, parameters, keyword arguments of ``simulate_first_passage``)."""
    model = _model(settings, allowed=MODELS)
    params = build_parameters(settings)
    dynamics = settings.get("dynamics") or default("dynamics")
    common = {"n": _given(settings, "n", "mc"), "dt": _given(settings, "dt", "mc"),
              "seed": _given(settings, "seed", "mc"), "t_max": settings.get("t_max"),
              "workers": 1 if settings.get("workers") is None else settings["workers"],
              "checkpoint_dir": settings.get("checkpoint"), "phi0": settings.get("phi0"),
              "clip": _given(settings, "clip", "mc")}
    if model == "free-abp":
        if settings.get("dynamics") not in (None, "delayed"):
            raise ParameterError("dynamics", settings["dynamics"], "not set for the free ABP",
                                 "the free ABP has no feedback dynamics to choose")
        if settings.get("t_max") is None:
            raise ParameterError("t_max", None, "a final time > 0 for the free ABP", "e.g. --t-max 100")
        return "free-abp", params, common
    if model == "photon-nudging":
        if dynamics != "delayed":
            raise ParameterError("dynamics", dynamics, "'delayed' for photon nudging",
                                 "choose the heading with --orientation estimated|true")
        return "nudging", params, {**common, "orientation": settings.get("orientation") or default("orientation", "mc")}
    if dynamics == "coarse-grained" and settings.get("phi0") is not None:
        raise ParameterError("phi0", settings["phi0"], "not set with --dynamics coarse-grained",
                             "the coarse-grained dynamics has no orientation (x only)")
    if settings.get("reflecting_wall") is False:
        if settings.get("x_min") is not None:
            raise ParameterError("reflecting_wall", False, "not together with x_min",
                                 "--no-wall runs without the wall; --x-min moves it")
        return dynamics, params, {**common, "x_min": NO_WALL}
    return dynamics, params, {**common, "x_min": settings.get("x_min")}


def run_monte_carlo(settings: Mapping[str, Any]) -> Any:
    """Langevin Monte Carlo of the configured model and dynamics (``MonteCarloResult``)."""
    dynamics, params, options = _monte_carlo_call(settings)
    if dynamics == "free-abp":
        return _free_abp_monte_carlo(params, settings, options)
    return simulate_first_passage(params, dynamics=dynamics, **options)


def check_point(kind: str, settings: Mapping[str, Any]) -> None:
    """Every input check of one ``kind`` ("mfpt", "arrival", "mc") without solving anything.

    This is what a sweep runs on each grid point before the first solve, so a bad
    value is exit code 2 with nothing computed.  Monte Carlo settings go through
    :func:`langevin_check.config.make_config` (delay/dt integral, n, seed, ...).

    Raises
    ------
    ParameterError
        The first inadmissible setting.
    """
    require_choice("kind", kind, KINDS)
    if kind == "mfpt":
        _mfpt_call(settings)
    elif kind == "arrival":
        _arrival_call(settings)
    else:

        dynamics, params, options = _monte_carlo_call(settings)
        if dynamics != "free-abp":
            kwargs = {k: v for k, v in options.items() if k not in ("workers", "checkpoint_dir")}
            make_config(params, dynamics=dynamics, **kwargs)


class FreeABPSummary:
    """Monte Carlo mean position of the free ABP against eq. ``mean`` (``fpe mc --model free-abp``)."""

    def __init__(self, moments: Any, params: Any, phi0: float, wall_s: float) -> None:

        self.moments, self.params, self.phi0, self.wall_s = moments, params, phi0, wall_s
        self.times = np.zeros(0)
        t_end = float(moments.t[-1])
        self.exact = np.asarray(abp_mean_position(params, np.array([t_end]), phi0=phi0))[0]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary; there is no target, so ``mfpt`` is None."""
        m = self.moments
        return {"mfpt": None, "sem": None, "n": m.n, "arrived_fraction": None, "clipped_fraction": 0.0,
                "t": float(m.t[-1]), "mean_x": float(m.mean_x[-1]), "sem_x": float(m.sem_x[-1]),
                "mean_y": float(m.mean_y[-1]), "sem_y": float(m.sem_y[-1]), "msd": float(m.msd[-1]),
                "exact_mean_x": float(self.exact[0]), "exact_mean_y": float(self.exact[1]), "phi0": self.phi0,
                "params": self.params.to_dict(), "wall_s": self.wall_s}


def _free_abp_monte_carlo(params: Any, settings: Mapping[str, Any], common: Mapping[str, Any]) -> FreeABPSummary:


    phi0 = 0.0 if settings.get("phi0") is None else float(settings["phi0"])
    start = time.perf_counter()
    moments = simulate_free_abp(params, n=common["n"], dt=common["dt"], t_max=float(settings["t_max"]),
                                seed=common["seed"], phi0=phi0)
    return FreeABPSummary(moments, params, phi0, time.perf_counter() - start)
