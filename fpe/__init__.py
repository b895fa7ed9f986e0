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
    "Axis": "fpe.grid",
    "Grid": "fpe.grid",
    "uniform_axis": "fpe.grid",
    "stretched_axis": "fpe.grid",
    "Reflecting": "fpe.boundary",
    "Absorbing": "fpe.boundary",
    "Periodic": "fpe.boundary",
    "DriftDiffusionModel": "fpe.model",
    # assembly
    "Generator": "fpe.assembly",
    "assemble_generator": "fpe.assembly",
    # solvers
    "propagate": "fpe.forward",
    "arrival_time_distribution": "fpe.forward",
    "split_arrival_time_distribution": "fpe.transport",
    "mean_first_passage_time": "fpe.backward",
    "first_passage_moments": "fpe.backward",
    "splitting_probabilities": "fpe.backward",
    "occupation_density": "fpe.backward",
    "finite_difference_mfpt": "fpe.finite_difference",
    "slowest_relaxation_rate": "fpe.spectrum",
    "stationary_distribution": "fpe.spectrum",
    # results
    "ArrivalTimeDistribution": "fpe.results",
    "MFPTResult": "fpe.results",
    "Provenance": "fpe.results",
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
