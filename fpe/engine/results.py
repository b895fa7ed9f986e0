"""Frozen result objects of the forward and backward solvers, with provenance and NPZ + JSON I/O."""

from __future__ import annotations

import datetime as _dt
import json
import platform
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from fpe import __version__
from fpe.engine.errors import ParameterError
from fpe.engine.io import atomic_save_npz, atomic_write_json, to_jsonable

__all__ = ["ArrivalTimeDistribution", "MFPTResult", "Provenance", "load_result", "make_provenance"]

FloatArray = NDArray[np.float64]


def _dependency_versions() -> dict[str, str]:
    import scipy

    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__}


@dataclass(frozen=True)
class Provenance:
    """Where a result came from.

    Attributes
    ----------
    parameters : dict
        Physical model parameters.
    grid : dict
        Grid description (axes, sizes, bounds, measures).
    scheme : dict
        Discretisation and solver settings (flux scheme, time stepper, tolerances).
    version : str
        ``fpe`` package version.
    dependencies : dict
        Versions of Python, numpy and scipy.
    created : str
        ISO-8601 UTC timestamp.
    seed : int or None
        Random seed, where randomness was involved.
    """

    parameters: dict[str, Any]
    grid: dict[str, Any]
    scheme: dict[str, Any]
    version: str = __version__
    dependencies: dict[str, str] = field(default_factory=_dependency_versions)
    created: str = field(default_factory=lambda: _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    seed: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return to_jsonable({f.name: getattr(self, f.name) for f in fields(self)})


def make_provenance(generator: Any, solver: dict[str, Any]) -> Provenance:
    """Provenance of a solve on ``generator`` with solver settings ``solver``."""
    desc = generator.describe()
    scheme = {"flux": desc["scheme"], "boundaries": desc["boundaries"], "sinks": desc["sinks"],
              "m_matrix": desc["m_matrix"], **solver}
    params = dict(desc["model"]["parameters"])
    params.setdefault("model_name", desc["model"]["name"])
    return Provenance(parameters=params, grid=desc["grid"], scheme=scheme)


class _SavableResult:
    """Shared NPZ + JSON persistence: arrays go to ``<stem>.npz``, everything else to ``<stem>.json``."""

    _array_fields: ClassVar[tuple[str, ...]] = ()
    _dict_array_fields: ClassVar[tuple[str, ...]] = ()

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars and metadata (no large arrays)."""
        out: dict[str, Any] = {"kind": type(self).__name__}
        for f in fields(self):  # type: ignore[arg-type]
            if f.name in self._array_fields or f.name in self._dict_array_fields:
                continue
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, Provenance) else value
        return to_jsonable(out)

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (summary + provenance) atomically."""
        stem = Path(path)
        if stem.suffix in {".npz", ".json"}:
            stem = stem.with_suffix("")
        arrays: dict[str, Any] = {}
        for name in self._array_fields:
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
        for name in self._dict_array_fields:
            for label, value in getattr(self, name).items():
                arrays[f"{name}/{label}"] = value
        npz = atomic_save_npz(stem.with_suffix(".npz"), arrays)
        js = atomic_write_json(stem.with_suffix(".json"), self.summary())
        return npz, js

    @classmethod
    def _from_files(cls, summary: dict[str, Any], arrays: dict[str, Any]) -> Any:
        kwargs: dict[str, Any] = {}
        for f in fields(cls):  # type: ignore[arg-type]
            if f.name in cls._array_fields:
                kwargs[f.name] = arrays.get(f.name)
            elif f.name in cls._dict_array_fields:
                prefix = f.name + "/"
                kwargs[f.name] = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
            elif f.name == "provenance":
                kwargs[f.name] = Provenance(**summary[f.name])
            else:
                value = summary.get(f.name)
                if f.name == "quantiles" and value is not None:
                    value = {float(k): v for k, v in value.items()}
                if isinstance(value, list) and f.name == "moments":
                    value = tuple(value)
                kwargs[f.name] = value
        return cls(**kwargs)


@dataclass(frozen=True)
class ArrivalTimeDistribution(_SavableResult):
    """Arrival-time (first-passage-time) distribution from a forward solve.

    Attributes
    ----------
    t : ndarray, shape (m,)
        Output times (units of the model's time).
    density : ndarray, shape (m,)
        Arrival-time density f(t) = sum_k s_k . P(t): the probability flux into all sinks (1/time).
    survival : ndarray, shape (m,)
        Survival probability S(t) = sum_c P_c(t).
    cdf : ndarray, shape (m,)
        Absorbed probability sum_k A_k(t) (equals 1 - S up to ``mass_balance``).
    sink_density : dict of str to ndarray, shape (m,)
        Flux into each sink.
    sink_absorbed : dict of str to ndarray, shape (m,)
        Cumulative probability absorbed by each sink.
    splitting : dict of str to float
        Final share of each sink, including the exponential tail beyond the last time.
    mean : float
        Mean arrival time: integral of S dt, continued past the last time by the exponential tail.
    variance : float
        Variance, with the same tail continuation.
    std : float
        Standard deviation.
    mean_truncated : float
        integral of S dt up to the last time only.
    quantiles : dict of float to float
        Arrival-time quantiles q -> t_q (NaN where the CDF does not reach q).
    survival_end : float
        S at the last time = probability mass not resolved (continued by the tail).
    tail_rate : float
        Decay rate lambda of the tail f ~ exp(-lambda t) estimated as f/S at the last time (1/time).
    mass_balance : float
        max over the run of |sum P + sum_k A_k - 1|.
    min_probability : float
        Most negative cell probability seen (0 for a positivity-preserving run).
    status : int
        0: survival fell below the tolerance; 1: stopped at t_max (tail-continued).
    message : str
        Human-readable status.
    diagnostics : dict
        Step counts, factorisations, wall times, error-control settings.
    provenance : Provenance
        Parameters, grid, scheme, versions.
    """

    t: FloatArray
    density: FloatArray
    survival: FloatArray
    cdf: FloatArray
    sink_density: dict[str, FloatArray]
    sink_absorbed: dict[str, FloatArray]
    splitting: dict[str, float]
    mean: float
    variance: float
    std: float
    mean_truncated: float
    quantiles: dict[float, float]
    survival_end: float
    tail_rate: float
    mass_balance: float
    min_probability: float
    status: int
    message: str
    diagnostics: dict[str, Any]
    provenance: Provenance

    _array_fields: ClassVar[tuple[str, ...]] = ("t", "density", "survival", "cdf")
    _dict_array_fields: ClassVar[tuple[str, ...]] = ("sink_density", "sink_absorbed")

    @property
    def success(self) -> bool:
        """True if the survival fell below the requested tolerance."""
        return self.status == 0

    def to_csv(self, path: str | Path) -> Path:
        """Write the columns t, density, survival, cdf to ``path`` atomically (10 significant digits)."""
        from fpe.engine.io import atomic_write_text

        rows = np.column_stack([self.t, self.density, self.survival, self.cdf])
        lines = ["t,density,survival,cdf"] + [",".join(f"{v:.10g}" for v in row) for row in rows]
        return atomic_write_text(path, "\n".join(lines) + "\n")

    def quantile(self, q: float) -> float:
        """Arrival-time quantile t_q with CDF(t_q) = q (linear interpolation between output times)."""
        if not 0.0 < q < 1.0:
            raise ParameterError("q", q, "in (0, 1)")
        if self.cdf[-1] < q:
            return float("nan")
        return float(np.interp(q, np.maximum.accumulate(self.cdf), self.t))


@dataclass(frozen=True)
class MFPTResult(_SavableResult):
    """Mean first-passage time and higher moments from the adjoint (backward) equation.

    Attributes
    ----------
    value : float
        Mean arrival time from the start distribution, P0 . T1.
    field : ndarray, grid shape
        T1 on every cell (NaN inside absorbing regions).
    moments : tuple of float
        Raw moments <T^n>, n = 1..len, from Q^T T_n = -n T_{n-1}.
    moment_fields : ndarray, shape (len(moments),) + grid shape
        The fields T_n.
    variance : float
        <T^2> - <T>^2.
    std : float
        Standard deviation of the arrival time.
    splitting : dict of str to float
        Probability to end in each sink, P0 . pi_k.
    splitting_fields : dict of str to ndarray, grid shape
        pi_k on every cell.
    residual : float
        Largest relative residual ||Q^T x - b|| / ||b|| over all solves.
    solver : str
        ``"direct"`` (SuperLU) or ``"iterative"`` (GMRES/BiCGSTAB with ILU).
    status : int
        0 on success.
    message : str
        Human-readable status.
    diagnostics : dict
        Factorisation and solve times, iteration counts, wall occupation.
    provenance : Provenance
        Parameters, grid, scheme, versions.
    """

    value: float
    field: FloatArray
    moments: tuple[float, ...]
    moment_fields: FloatArray
    variance: float
    std: float
    splitting: dict[str, float]
    splitting_fields: dict[str, FloatArray]
    residual: float
    solver: str
    status: int
    message: str
    diagnostics: dict[str, Any]
    provenance: Provenance

    _array_fields: ClassVar[tuple[str, ...]] = ("field", "moment_fields")
    _dict_array_fields: ClassVar[tuple[str, ...]] = ("splitting_fields",)

    @property
    def success(self) -> bool:
        """True if every solve met its residual tolerance."""
        return self.status == 0


_KINDS = {"ArrivalTimeDistribution": ArrivalTimeDistribution, "MFPTResult": MFPTResult}


def load_result(path: str | Path) -> ArrivalTimeDistribution | MFPTResult:
    """Load a result written by ``.save(path)`` (give the stem or either file)."""
    stem = Path(path)
    if stem.suffix in {".npz", ".json"}:
        stem = stem.with_suffix("")
    summary = json.loads(stem.with_suffix(".json").read_text())
    kind = summary.pop("kind", None)
    if kind not in _KINDS:
        raise ParameterError("path", str(path), "a file written by ArrivalTimeDistribution/MFPTResult.save")
    with np.load(stem.with_suffix(".npz")) as data:
        arrays = {k: data[k] for k in data.files}
    return _KINDS[kind]._from_files(summary, arrays)
