"""fpe -- arrival-time distributions of feedback-controlled active particles without sampling.

Finite-volume Fokker--Planck generators on cell probabilities, forward
propagation to arrival-time densities, adjoint solves for mean first-passage
times, higher moments and splitting probabilities.

The public names are imported lazily so that ``import fpe`` (and the ``fpe``
command) stays fast; nothing here imports matplotlib or sympy.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_PUBLIC = {
    # geometry and model data
    "Axis": "fpe.engine.grid",
    "Grid": "fpe.engine.grid",
    "uniform_axis": "fpe.engine.grid",
    "stretched_axis": "fpe.engine.grid",
    "nodal_axis": "fpe.engine.grid",
    "Reflecting": "fpe.engine.boundary",
    "Absorbing": "fpe.engine.boundary",
    "Periodic": "fpe.engine.boundary",
    "DriftDiffusionModel": "fpe.engine.drift_diffusion",
    # assembly
    "Generator": "fpe.engine.assembly",
    "assemble_generator": "fpe.engine.assembly",
    # solvers
    "propagate": "fpe.engine.forward",
    "arrival_time_distribution": "fpe.engine.forward",
    "split_arrival_time_distribution": "fpe.engine.transport",
    "mean_first_passage_time": "fpe.engine.backward",
    "first_passage_moments": "fpe.engine.backward",
    "splitting_probabilities": "fpe.engine.backward",
    "occupation_density": "fpe.engine.backward",
    "finite_difference_mfpt": "fpe.engine.finite_difference",
    "slowest_relaxation_rate": "fpe.engine.spectrum",
    "stationary_distribution": "fpe.engine.spectrum",
    # results
    "ArrivalTimeDistribution": "fpe.engine.results",
    "MFPTResult": "fpe.engine.results",
    "Provenance": "fpe.engine.results",
}

__all__ = ["__version__", *sorted(_PUBLIC)]


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'fpe' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
