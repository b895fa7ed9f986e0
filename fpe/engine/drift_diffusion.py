r"""Drift--diffusion models as data.

A :class:`DriftDiffusionModel` is the Ito stochastic differential equation

.. math::  dq_i = A_i(q)\,dt + \sigma_{ij}(q)\,dW_j,\qquad D = \tfrac12 \sigma\sigma^T,

given by two vectorised callables of the coordinates.  Its Fokker--Planck
equation for the density psi per unit coordinate volume is

.. math::  \partial_t\psi = -\partial_i\big(A_i\psi - \partial_j(D_{ij}\psi)\big),

which :func:`fpe.assemble_generator` discretises.  The convention is Ito
throughout; a model written in Stratonovich form must add the noise-induced
drift (1/2) sigma_kj d_k sigma_ij itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.errors import NonFiniteError, ParameterError

__all__ = ["DriftDiffusionModel"]

FloatArray = NDArray[np.float64]
DriftFunction = Callable[..., Sequence[Any]]
DiffusionFunction = Callable[..., Mapping[tuple[int, int], Any]]


@dataclass(frozen=True, eq=False)
class DriftDiffusionModel:
    """An Ito drift--diffusion model on named coordinates.

    Parameters
    ----------
    coordinates : tuple of str
        Coordinate names, in the order the callables take them; must match the grid's axes.
    drift : callable
        ``drift(*q) -> sequence`` of the Ito drift components A_i (scalars or
        arrays broadcastable against the coordinate arrays).
    diffusion : callable
        ``diffusion(*q) -> {(i, j): D_ij}`` for i <= j (D is symmetric;
        missing entries are zero).  D = sigma sigma^T / 2 must be positive
        semi-definite; the diagonal is checked to be >= 0.
    name : str
        Short label used in provenance.
    parameters : mapping
        Physical parameters (JSON-serialisable) recorded with every result.
    """

    coordinates: tuple[str, ...]
    drift: DriftFunction
    diffusion: DiffusionFunction
    name: str = "model"
    parameters: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        coords = tuple(self.coordinates)
        if not 1 <= len(coords) <= 3 or len(set(coords)) != len(coords):
            raise ParameterError("coordinates", coords, "1 to 3 distinct names")
        if not callable(self.drift) or not callable(self.diffusion):
            raise ParameterError("drift/diffusion", (self.drift, self.diffusion), "callables of the coordinates")
        object.__setattr__(self, "coordinates", coords)

    @property
    def ndim(self) -> int:
        """Number of coordinates."""
        return len(self.coordinates)

    def drift_component(self, k: int, coords: Sequence[FloatArray], shape: tuple[int, ...]) -> FloatArray:
        """Drift component A_k evaluated on broadcastable ``coords``, as an array of ``shape``."""
        values = self.drift(*coords)
        if len(values) != self.ndim:
            raise ParameterError("drift", f"{len(values)} components", f"{self.ndim} components")
        out = np.broadcast_to(np.asarray(values[k], dtype=float), shape)
        if not np.all(np.isfinite(out)):
            raise NonFiniteError(f"drift component {self.coordinates[k]!r} is not finite on the grid")
        return out

    def diffusion_entries(
        self, coords: Sequence[FloatArray], shape: tuple[int, ...]
    ) -> dict[tuple[int, int], FloatArray]:
        """Non-zero entries D_ij (i <= j) on broadcastable ``coords``, each an array of ``shape``."""
        raw = self.diffusion(*coords)
        entries: dict[tuple[int, int], FloatArray] = {}
        for key, value in dict(raw).items():
            i, j = sorted(key)
            if not (0 <= i < self.ndim and 0 <= j < self.ndim):
                raise ParameterError("diffusion key", key, f"index pairs in 0..{self.ndim - 1}")
            arr = np.broadcast_to(np.asarray(value, dtype=float), shape)
            name = f"diffusion D[{self.coordinates[i]},{self.coordinates[j]}]"
            if not np.all(np.isfinite(arr)):
                raise ParameterError(name, "NaN/inf", "finite values", "check the model's parameters")
            if i == j and np.any(arr < 0.0):
                raise ParameterError(name, float(arr.min()), ">= 0 everywhere",
                                     "a diffusion coefficient cannot be negative")
            if np.any(arr != 0.0):
                entries[(i, j)] = entries.get((i, j), 0.0) + arr
        return entries

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for provenance records."""
        return {"name": self.name, "coordinates": list(self.coordinates), "convention": "ito",
                "parameters": dict(self.parameters)}
