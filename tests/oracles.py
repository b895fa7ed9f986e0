"""Small closed forms and model builders shared by the engine tests.

The heavy closed forms (inverse Gaussian, wall MFPT and second moment, OU
variance, free-ABP mean position) live in :mod:`fpe.models.analytic`; this module only
adds the two-sink splitting probability, an order fit and a few model builders
so the test files stay short.
"""

from __future__ import annotations

import numpy as np

import fpe


def splitting_upper(x0: float, *, a: float, b: float, v: float, D: float) -> float:
    """Probability that dX = v dt + sqrt(2D) dW started at x0 in [a, b] hits b before a.

    The scale function of the process is s(x) = -exp(-v x / D) (D s'' + v s' = 0),
    so pi_b(x0) = (s(x0) - s(a)) / (s(b) - s(a)); written with expm1 so that it
    is exact as v -> 0, where it tends to (x0 - a)/(b - a).
    """
    if v == 0.0:
        return (x0 - a) / (b - a)
    u = v / D
    return float(np.expm1(-u * (x0 - a)) / np.expm1(-u * (b - a)))


def fitted_order(resolutions, errors) -> float:
    """Convergence order p of errors ~ C h^p, from a least-squares fit on log-log axes.

    ``resolutions`` are cell counts (or 1/h); a positive p means the error
    falls like resolution^-p.
    """
    slope = np.polyfit(
        np.log(np.asarray(resolutions, dtype=float)), np.log(np.asarray(errors, dtype=float)), 1
    )[0]
    return float(-slope)


def drift_diffusion_1d(v: float, D: float) -> fpe.DriftDiffusionModel:
    """dX = v dt + sqrt(2D) dW on the coordinate ``x``."""
    return fpe.DriftDiffusionModel(
        ("x",),
        lambda x: (v + 0.0 * x,),
        lambda x: {(0, 0): D + 0.0 * x},
        name="drift-diffusion",
        parameters={"v": v, "D": D},
    )


def potential_model(dU, D: float) -> fpe.DriftDiffusionModel:
    """Gradient drift A = -U'(x) with constant diffusion D on ``x``."""
    return fpe.DriftDiffusionModel(
        ("x",),
        lambda x: (-dU(x),),
        lambda x: {(0, 0): D + 0.0 * x},
        name="potential",
        parameters={"D": D},
    )


def wall_target_generator(
    n: int,
    *,
    v: float = 1.0,
    D: float = 0.5,
    x_min: float = -1.0,
    L: float = 1.0,
    scheme: str = "sg",
    edges=None,
) -> fpe.Generator:
    """1D drift--diffusion on [x_min, L], reflecting at x_min, absorbing into "target" at L."""
    axis = fpe.Axis("x", edges) if edges is not None else fpe.uniform_axis("x", x_min, L, n)
    return fpe.assemble_generator(
        fpe.Grid((axis,)),
        drift_diffusion_1d(v, D),
        {"x": (fpe.Reflecting(), fpe.Absorbing("target"))},
        scheme=scheme,
    )
