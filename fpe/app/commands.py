"""Dispatch from a flat settings mapping (CLI flags / TOML keys) to the model solvers.

This is the only place that knows how the command-line vocabulary
(``--model``, ``--closure``, ``--coords``, ``--dynamics``) maps onto the Python
API; the CLI and sweeps both go through it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fpe.app.config import build_parameters
from fpe.engine.checks import require_choice
from fpe.engine.errors import ParameterError

__all__ = ["run_monte_carlo", "solve_arrival", "solve_mfpt", "solve_steady"]


_ONLY_FOR = {
    "optical-trap": ("beta", "eta0", "x_min", "closure", "rotation"),
    "photon-nudging": ("f0", "alpha0", "capture_radius", "outer_radius", "outer_boundary", "orientation"),
}


def _model(settings: Mapping[str, Any]) -> str:
    """The model name, refusing settings that belong to another model (they would be silently ignored)."""
    model = require_choice("model", settings.get("model") or "optical-trap",
                           ("optical-trap", "photon-nudging", "free-abp"))
    for owner, keys in _ONLY_FOR.items():
        if owner == model:
            continue
        for key in keys:
            if settings.get(key) is not None and not (model == "free-abp" and key == "rotation"):
                raise ParameterError(key, settings[key], f"only with --model {owner}",
                                     f"--model {model} does not use it; remove it")
    return model


def solve_mfpt(settings: Mapping[str, Any]) -> Any:
    """MFPT of the configured model (a :class:`~fpe.models.solve.ModelMFPT` for both models)."""
    model = _model(settings)
    params = build_parameters(settings)
    if model == "photon-nudging":
        from fpe.models.photon_nudging import photon_nudging_mfpt

        if settings.get("phi0") is not None:
            raise ParameterError("phi0", settings["phi0"], "not set for photon nudging",
                                 "the nudging solves start with a uniform heading")
        return photon_nudging_mfpt(params, coords=settings.get("coords") or "rho,chi",
                                   resolution=settings.get("resolution") or "default",
                                   extrapolate=settings.get("extrapolate", True) is not False,
                                   plane_transport=settings.get("plane_transport") or "faces")
    if settings.get("plane_transport") not in (None, "faces"):
        raise ParameterError("plane_transport", settings["plane_transport"], "'faces' for the optical trap",
                             "the lattice jumps are for photon nudging on coords x,y,phi")
    from fpe.models.solve import optical_trap_mfpt

    return optical_trap_mfpt(params, closure=settings.get("closure") or "linear", coords=settings.get("coords"),
                             resolution=settings.get("resolution") or "default",
                             extrapolate=settings.get("extrapolate", True) is not False,
                             phi0=settings.get("phi0"))


def solve_arrival(settings: Mapping[str, Any]) -> Any:
    """Arrival-time distribution of the configured model."""
    model = _model(settings)
    params = build_parameters(settings)
    options: dict[str, Any] = {}
    if settings.get("survival_tol") is not None:
        options["survival_tol"] = settings["survival_tol"]
    if settings.get("t_max") is not None:
        options["t_max"] = settings["t_max"]
    if model == "photon-nudging":
        from fpe.models.photon_nudging import photon_nudging_arrival

        if settings.get("phi0") is not None:
            raise ParameterError("phi0", settings["phi0"], "not set for photon nudging",
                                 "the nudging solves start with a uniform heading")
        if settings.get("forward") not in (None, "generator"):
            raise ParameterError("forward", settings["forward"], "'generator' for photon nudging",
                                 "the split solver needs an x-velocity independent of x (optical trap)")

        return photon_nudging_arrival(params, coords=settings.get("coords") or "rho,chi",
                                      resolution=settings.get("resolution") or "default", **options)
    from fpe.models.solve import optical_trap_arrival

    return optical_trap_arrival(params, closure=settings.get("closure") or "linear", coords=settings.get("coords"),
                                resolution=settings.get("resolution") or "default", phi0=settings.get("phi0"),
                                forward=settings.get("forward") or "generator", **options)


def solve_steady(settings: Mapping[str, Any]) -> Any:
    """Stationary channel statistics (optical trap, coords y,phi)."""
    if _model(settings) != "optical-trap":
        raise ParameterError("model", settings.get("model"), "'optical-trap' for fpe steady")
    coords = settings.get("coords") or "y,phi"
    if coords != "y,phi":
        raise ParameterError("coords", coords, "'y,phi' for fpe steady")
    from fpe.models.solve import optical_trap_channel

    return optical_trap_channel(build_parameters(settings), closure=settings.get("closure") or "linear",
                                resolution=settings.get("resolution") or "default")


def run_monte_carlo(settings: Mapping[str, Any]) -> Any:
    """Langevin Monte Carlo of the configured model and dynamics (``MonteCarloResult``)."""
    from langevin_check import simulate_first_passage

    model = _model(settings)
    params = build_parameters(settings)
    dynamics = settings.get("dynamics") or "delayed"

    def given(key: str, default: Any) -> Any:
        # "is None", not "or": an explicit 0 must reach the validation, not become the default.
        return default if settings.get(key) is None else settings[key]

    common = {"n": given("n", 10_000), "dt": given("dt", 0.01), "seed": given("seed", 1),
              "t_max": settings.get("t_max"), "workers": given("workers", 1),
              "checkpoint_dir": settings.get("checkpoint"), "phi0": settings.get("phi0"),
              "clip": given("clip", "zero")}
    if model == "free-abp" and settings.get("dynamics") not in (None, "delayed"):
        raise ParameterError("dynamics", settings["dynamics"], "not set for the free ABP",
                             "the free ABP has no feedback dynamics to choose")
    if model == "free-abp":
        return _free_abp_monte_carlo(params, settings, common)
    if model == "photon-nudging":
        if dynamics != "delayed":
            raise ParameterError("dynamics", dynamics, "'delayed' for photon nudging",
                                 "choose the heading with --orientation estimated|true")
        return simulate_first_passage(params, dynamics="nudging",
                                      orientation=settings.get("orientation") or "estimated", **common)
    return simulate_first_passage(params, dynamics=dynamics, x_min=settings.get("x_min"), **common)


class FreeABPSummary:
    """Monte Carlo mean position of the free ABP against eq. ``mean`` (``fpe mc --model free-abp``)."""

    def __init__(self, moments: Any, params: Any, phi0: float, wall_s: float) -> None:
        from fpe.models.analytic import abp_mean_position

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
    import time

    from langevin_check import simulate_free_abp

    if settings.get("t_max") is None:
        raise ParameterError("t_max", None, "a final time > 0 for the free ABP", "e.g. --t-max 100")
    phi0 = 0.0 if settings.get("phi0") is None else float(settings["phi0"])
    start = time.perf_counter()
    moments = simulate_free_abp(params, n=common["n"], dt=common["dt"], t_max=float(settings["t_max"]),
                                seed=common["seed"], phi0=phi0)
    return FreeABPSummary(moments, params, phi0, time.perf_counter() - start)
