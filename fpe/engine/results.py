"""Frozen result objects of the forward and backward solvers, with provenance and NPZ + JSON I/O."""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import math
import platform
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy
from numpy.typing import NDArray

from fpe import __version__
from fpe.engine.errors import ParameterError
from fpe.engine.io import atomic_save_npz, atomic_write_json, atomic_write_text, to_jsonable

__all__ = ["MEAN_SURVIVAL_LIMIT", "ArrivalTimeDistribution", "MFPTResult", "Provenance", "Result", "ResultBase",
           "load_result", "make_provenance"]

FloatArray = NDArray[np.float64]

#: Largest survival at the last output time for which an arrival-time distribution states a mean
#: (see :attr:`ArrivalTimeDistribution.has_mean`).
MEAN_SURVIVAL_LIMIT = 0.01


def _dependency_versions() -> dict[str, str]:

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


@runtime_checkable
class Result(Protocol):
    """The contract every result object of the package satisfies.

    ``status`` is 0 on success (any other value names a failure or an unconverged
    run, explained by ``message``); ``success`` is ``status == 0``; ``provenance``
    says where the result came from; :meth:`summary` is a JSON-ready dict (it passes
    ``json.dumps(..., allow_nan=False)``) with at least ``kind``, ``status``,
    ``success`` and ``message``; :meth:`save` writes ``<path>.npz`` (arrays) and
    ``<path>.json`` (summary + the exact state) atomically and :meth:`load` (or
    :func:`load_result`) reads them back into an equal object.
    """

    status: int
    message: str

    @property
    def success(self) -> bool: ...

    @property
    def provenance(self) -> Provenance: ...

    def summary(self) -> dict[str, Any]: ...

    def save(self, path: str | Path) -> tuple[Path, Path]: ...

    @classmethod
    def load(cls, path: str | Path) -> Any: ...


#: Packages whose dataclasses may be rebuilt by :func:`load_result` (nothing else is imported from a file).
_LOADABLE_PACKAGES = ("fpe.", "langevin_check.")
_FORMAT = 2


def _encode(value: Any, key: str, arrays: dict[str, Any]) -> Any:
    """Exact, JSON-ready description of ``value``; arrays go to ``arrays`` under ``key``."""
    if isinstance(value, np.ndarray):
        arrays[key] = value.astype("U") if value.dtype == object else value
        return {"__array__": key}
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return {"__float__": repr(value)}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: _encode(getattr(value, f.name), f"{key}.{f.name}", arrays)
                           for f in fields(value) if f.init}}
    if isinstance(value, dict):
        return {"__dict__": [[_encode(k, key, {}), _encode(v, f"{key}/{i}", arrays)]
                             for i, (k, v) in enumerate(value.items())]}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, f"{key}#{i}", arrays) for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, f"{key}#{i}", arrays) for i, v in enumerate(value)]
    if isinstance(value, Path):
        return {"__path__": str(value)}
    raise TypeError(f"{key}: cannot store a {type(value).__name__} in a result file")


def _result_class(name: str) -> type:
    module, _, qualname = name.partition(":")
    if not module.startswith(_LOADABLE_PACKAGES):
        raise ParameterError("path", name, "a result written by this package")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and is_dataclass(obj)):
        raise ParameterError("path", name, "a result dataclass of this package")
    return obj


def _decode(value: Any, arrays: Mapping[str, Any]) -> Any:
    """Inverse of :func:`_encode`."""
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    if not isinstance(value, dict):
        return value
    if "__array__" in value:
        return arrays[value["__array__"]]
    if "__float__" in value:
        return float(value["__float__"])
    if "__tuple__" in value:
        return tuple(_decode(v, arrays) for v in value["__tuple__"])
    if "__dict__" in value:
        return {_decode(k, arrays): _decode(v, arrays) for k, v in value["__dict__"]}
    if "__path__" in value:
        return Path(value["__path__"])
    if "__dataclass__" in value:
        cls = _result_class(value["__dataclass__"])
        return cls(**{k: _decode(v, arrays) for k, v in value["fields"].items()})
    raise ParameterError("path", "a malformed result file", "a file written by a result's save()")


def _stem(path: str | Path) -> Path:
    stem = Path(path)
    return stem.with_suffix("") if stem.suffix in {".npz", ".json"} else stem


class ResultBase:
    """Shared behaviour of the frozen result dataclasses (the :class:`Result` protocol).

    Subclasses are frozen dataclasses with ``status`` and ``message`` (fields or
    properties) and, where they have one, a ``provenance`` field.  ``summary()``
    defaults to every field that is not an array, in JSON-ready form; results with
    a documented JSON layout (the ``--json`` output of a command) override it.
    ``save``/``load`` are lossless: arrays (also inside dicts, tuples and nested
    results) go to the NPZ file, everything else to the JSON file's ``state``
    (non-finite floats and tuples tagged so that they read back as they were).
    """

    @property
    def success(self) -> bool:
        """True if ``status == 0``."""
        return int(self.status) == 0  # type: ignore[attr-defined]

    def _protocol_keys(self) -> dict[str, Any]:
        return {"kind": type(self).__name__, "status": int(self.status),  # type: ignore[attr-defined]
                "success": self.success, "message": self.message}  # type: ignore[attr-defined]

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars and metadata (no arrays): ``kind``, ``status``, ``success``, ``message``, fields."""
        out: dict[str, Any] = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if _holds_array(value):
                continue
            out[f.name] = value.to_dict() if isinstance(value, Provenance) else value
        return to_jsonable({**out, **self._protocol_keys()})

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (summary, provenance, exact state) atomically."""
        stem = _stem(path)
        arrays: dict[str, Any] = {}
        state = _encode(self, "result", arrays)
        provenance = getattr(self, "provenance", None)
        record = {"kind": type(self).__name__, "format": _FORMAT, "summary": self.summary(),
                  "provenance": provenance.to_dict() if isinstance(provenance, Provenance) else provenance,
                  "state": state}
        npz = atomic_save_npz(stem.with_suffix(".npz"), arrays)
        js = atomic_write_json(stem.with_suffix(".json"), record)
        return npz, js

    @classmethod
    def load(cls, path: str | Path) -> Any:
        """Read a result written by :meth:`save` (give the stem or either file); it must be a ``cls``."""
        result = load_result(path)
        if not isinstance(result, cls):
            raise ParameterError("path", str(path), f"a file written by {cls.__name__}.save",
                                 f"it holds a {type(result).__name__}")
        return result


def _holds_array(value: Any) -> bool:
    """Whether ``value`` is, or directly holds, a numpy array or a nested result (kept out of summaries)."""
    if isinstance(value, np.ndarray) or isinstance(value, ResultBase):
        return True
    if isinstance(value, dict):
        return any(isinstance(v, np.ndarray) for v in value.values())
    if isinstance(value, (tuple, list)):
        return any(isinstance(v, np.ndarray) for v in value)
    return is_dataclass(value) and not isinstance(value, (type, Provenance))


@dataclass(frozen=True)
class ArrivalTimeDistribution(ResultBase):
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
        Integral of S dt, continued past the last time by the exponential tail.  It is the mean
        arrival time only if the run resolved the distribution: use :attr:`mfpt` (NaN otherwise,
        see :attr:`has_mean`); :meth:`summary` states no mean then.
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

    @property
    def arrived_fraction(self) -> float:
        """Probability absorbed by the last output time, 1 - ``survival_end``."""
        return 1.0 - float(self.survival_end)

    @property
    def has_mean(self) -> bool:
        """Whether the run resolved the distribution well enough to state a mean.

        The exponential tail adds S(t_end)/lambda to the integral of S up to t_end; for a
        tail that decays at the rate of the whole distribution this is a share of about
        S(t_end) of the mean, so the mean is stated when S(t_end) <= :data:`MEAN_SURVIVAL_LIMIT`
        (the tail is at most ~1 %); above it the distribution has no mean yet.
        """
        return bool(math.isfinite(self.mean) and self.survival_end <= MEAN_SURVIVAL_LIMIT)

    @property
    def mfpt(self) -> float:
        """Mean arrival time ``mean``, or NaN when the run did not resolve it (see :attr:`has_mean`)."""
        return float(self.mean) if self.has_mean else math.nan

    @property
    def wall_s(self) -> float:
        """Wall time of the forward run (s), NaN if not recorded."""
        return float(self.diagnostics.get("wall_seconds", math.nan))

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (the keys of ``fpe arrival --json``; arrays left out).

        ``mean``/``std``/``mfpt`` are null when the survival at the last time is above
        :data:`MEAN_SURVIVAL_LIMIT` (nothing to state); ``mean_truncated`` (the integral of S
        up to ``t_end``, a lower bound of the mean) and ``arrived_fraction`` are always given.
        """
        resolved = self.has_mean
        return to_jsonable({
            **self._protocol_keys(),
            "mean": self.mean if resolved else None, "mfpt": self.mfpt,
            "std": self.std if resolved else None, "variance": self.variance if resolved else None,
            "mean_truncated": self.mean_truncated, "arrived_fraction": self.arrived_fraction,
            "quantiles": self.quantiles, "survival_end": self.survival_end, "t_end": float(self.t[-1]),
            "tail_rate": self.tail_rate, "mass_balance": self.mass_balance,
            "min_probability": self.min_probability, "splitting": self.splitting,
            "params": self.provenance.parameters, "grid": self.provenance.grid,
            "scheme": self.provenance.scheme, "version": self.provenance.version,
            "linear_solver": self.diagnostics.get("linear_solver"),
            "peak_rss_mb": self.diagnostics.get("peak_rss_mb"),
        })

    def to_csv(self, path: str | Path) -> Path:
        """Write the columns t, density, survival, cdf to ``path`` atomically (10 significant digits)."""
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
class MFPTResult(ResultBase):
    """Mean first-passage time and higher moments from the adjoint (backward) equation.

    Attributes
    ----------
    mfpt : float
        Mean arrival time from the start distribution, P0 . T1 (``value`` is its former name).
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

    mfpt: float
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

    @property
    def value(self) -> float:
        """Former name of :attr:`mfpt`."""
        return self.mfpt

    @property
    def wall_s(self) -> float:
        """Wall time of the solves (s), NaN if not recorded."""
        return float(self.diagnostics.get("wall_seconds", math.nan))


def load_result(path: str | Path) -> Any:
    """Load any result written by its ``.save(path)`` (give the stem or either file).

    Files of the previous layout (``ArrivalTimeDistribution``/``MFPTResult`` fields at the top
    level of the JSON file, arrays by field name in the NPZ) are read too.
    """
    stem = _stem(path)
    try:
        record = json.loads(stem.with_suffix(".json").read_text())
        with np.load(stem.with_suffix(".npz")) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ParameterError("path", str(path), "a result written by save() (<stem>.json + <stem>.npz)",
                             str(exc)) from None
    if isinstance(record, dict) and "state" in record:
        return _decode(record["state"], arrays)
    kind = record.pop("kind", None) if isinstance(record, dict) else None
    legacy = {"ArrivalTimeDistribution": ArrivalTimeDistribution, "MFPTResult": MFPTResult}
    if kind not in legacy:
        raise ParameterError("path", str(path), "a file written by a result's save()")
    return _legacy_result(legacy[kind], record, arrays)


def _legacy_result(cls: type, summary: dict[str, Any], arrays: dict[str, Any]) -> Any:
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        prefix = f.name + "/"
        if f.name in arrays:
            kwargs[f.name] = arrays[f.name]
        elif any(k.startswith(prefix) for k in arrays) or f.name in ("sink_density", "sink_absorbed",
                                                                     "splitting_fields"):
            kwargs[f.name] = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
        elif f.name == "provenance":
            kwargs[f.name] = Provenance(**summary[f.name])
        elif f.name == "quantiles":
            kwargs[f.name] = {float(k): v for k, v in (summary.get(f.name) or {}).items()}
        elif f.name == "moments":
            kwargs[f.name] = tuple(summary.get(f.name) or ())
        elif f.name == "mfpt" and "mfpt" not in summary:
            kwargs[f.name] = summary.get("value")  # the field's name in files of the previous layout
        else:
            kwargs[f.name] = summary.get(f.name)
    return cls(**kwargs)
