"""Dispatch from a flat settings mapping (CLI flags / TOML keys) to the model solvers.

This is the only place that knows how the command-line vocabulary
(``--model``, ``--closure``, ``--coords``, ``--dynamics``) maps onto the Python
API; the CLI and sweeps both go through it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import ParameterError
from ..runconfig import build_parameters
from ..validation import require_choice

__all__ = ["run_monte_carlo", "solve_arrival", "solve_mfpt", "solve_steady"]


def _model(settings: Mapping[str, Any]) -> str:
    return require_choice("model", settings.get("model") or "optical-trap",
                          ("optical-trap", "photon-nudging", "free-abp"))


def solve_mfpt(settings: Mapping[str, Any]) -> Any:
    """MFPT of the configured model (``ModelMFPT`` for the trap, ``NudgingMFPT`` for nudging)."""
    params = build_parameters(settings)
    model = _model(settings)
    if model == "photon-nudging":
        from .photon_nudging import photon_nudging_mfpt

        return photon_nudging_mfpt(params, coords=settings.get("coords") or "rho,chi",
                                   resolution=settings.get("resolution") or "default")
    from .solve import optical_trap_mfpt

    return optical_trap_mfpt(params, closure=settings.get("closure") or "linear", coords=settings.get("coords"),
                             resolution=settings.get("resolution") or "default",
                             extrapolate=settings.get("extrapolate", True) is not False,
                             phi0=settings.get("phi0"))


def solve_arrival(settings: Mapping[str, Any]) -> Any:
    """Arrival-time distribution of the configured model."""
    params = build_parameters(settings)
    options: dict[str, Any] = {}
    if settings.get("survival_tol") is not None:
        options["survival_tol"] = settings["survival_tol"]
    if settings.get("t_max") is not None:
        options["t_max"] = settings["t_max"]
    if _model(settings) == "photon-nudging":
        from .photon_nudging import photon_nudging_arrival

        return photon_nudging_arrival(params, coords=settings.get("coords") or "rho,chi",
                                      resolution=settings.get("resolution") or "default", **options)
    from .solve import optical_trap_arrival

    return optical_trap_arrival(params, closure=settings.get("closure") or "linear", coords=settings.get("coords"),
                                resolution=settings.get("resolution") or "default", phi0=settings.get("phi0"),
                                **options)


def solve_steady(settings: Mapping[str, Any]) -> Any:
    """Stationary channel statistics (optical trap, coords y,phi)."""
    if _model(settings) != "optical-trap":
        raise ParameterError("model", settings.get("model"), "'optical-trap' for fpe steady")
    coords = settings.get("coords") or "y,phi"
    if coords != "y,phi":
        raise ParameterError("coords", coords, "'y,phi' for fpe steady")
    from .solve import optical_trap_channel

    return optical_trap_channel(build_parameters(settings), closure=settings.get("closure") or "linear",
                                resolution=settings.get("resolution") or "default")


def run_monte_carlo(settings: Mapping[str, Any]) -> Any:
    """Langevin Monte Carlo of the configured model and dynamics (``MonteCarloResult``)."""
    from langevin_check import simulate_first_passage

    model = _model(settings)
    params = build_parameters(settings)
    dynamics = settings.get("dynamics") or "delayed"
    common = {"n": settings.get("n") or 10_000, "dt": settings.get("dt") or 0.01, "seed": settings.get("seed", 1)
              if settings.get("seed") is not None else 1, "t_max": settings.get("t_max"),
              "workers": settings.get("workers") or 1, "checkpoint_dir": settings.get("checkpoint"),
              "phi0": settings.get("phi0"), "clip": settings.get("clip") or "zero"}
    if model == "free-abp":
        raise ParameterError("model", model, "'optical-trap' or 'photon-nudging' for first passage",
                             "the free ABP has no target; use langevin_check.simulate_free_abp")
    if model == "photon-nudging":
        if dynamics != "delayed":
            raise ParameterError("dynamics", dynamics, "'delayed' for photon nudging",
                                 "choose the heading with --orientation estimated|true")
        return simulate_first_passage(params, dynamics="nudging",
                                      orientation=settings.get("orientation") or "estimated", **common)
    return simulate_first_passage(params, dynamics=dynamics, x_min=settings.get("x_min"), **common)
