"""Parameter grids for ``fpe sweep``: the TOML ``[sweep]`` table, ranges, validation, point ids and seeds.

Only the standard library is imported at top level (numpy lazily), so spawned
sweep workers can pin their BLAS threads before numpy loads.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "KINDS",
    "SWEEP_KEYS",
    "SweepSpec",
    "expand_grid",
    "load_sweep_config",
    "parse_scheduler",
    "point_id",
    "point_seed",
]

KINDS = ("mfpt", "arrival", "mc")
BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Keys that take one value for the whole sweep (never a list or range).
SCALAR_KEYS = ("seed", "out", "scheduler", "quiet")
_MODEL_KEYS = ("model", "rotation", "closure", "coords", "resolution", "beta", "v0", "eta0", "tau_r", "delay",
               "d_trans", "L", "x_min", "f0", "alpha0", "capture_radius", "outer_radius", "phi0")
#: Keys of a ``[sweep]`` table.
SWEEP_KEYS = ("kind", *_MODEL_KEYS, "extrapolate", "survival_tol", "t_max", "dynamics", "orientation", "clip", "n",
              "dt", *SCALAR_KEYS)
RANGE_FORMS = ("start", "stop", "num", "step")
#: Per-kind result columns (in CSV order).
RESULT_KEYS = {
    "mfpt": ("mfpt", "mfpt_grid", "grid_error_estimate", "extrapolated", "observed_order", "std", "paper_formula",
             "coords_used", "residual"),
    "arrival": ("mean", "std", "median", "q05", "q95", "survival_end", "t_end", "mass_balance", "arrival_status"),
    "mc": ("mfpt", "sem", "arrived", "censored", "arrived_fraction", "restricted_mean", "restricted_sem",
           "clipped_fraction", "mfpt_method", "config_hash"),
}
POINT_DIR = "points"
MANIFEST = "sweep.json"
TABLE = "sweep.csv"


# --------------------------------------------------------------------------- configuration

def _check_value(key: str, value: Any) -> Any:
    from fpe.app.config import _check_type

    return _check_type(key, value)


def _expand_range(key: str, spec: Mapping[str, Any]) -> list[Any]:
    from fpe.engine.checks import nearest_name
    from fpe.engine.errors import ParameterError

    for name in spec:
        if name not in RANGE_FORMS:
            near = nearest_name(name, RANGE_FORMS)
            raise ParameterError(f"range key of {key!r}", name, "start, stop and num or step",
                                 f"did you mean {near!r}?" if near else "remove it")
    if "start" not in spec or "stop" not in spec or ("num" in spec) == ("step" in spec):
        raise ParameterError(key, dict(spec), "a range {start, stop, num} (linspace) or {start, stop, step}")
    start, stop = (_number(key, spec[k]) for k in ("start", "stop"))
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ParameterError(f"{key}.num", num, "an integer >= 1")
        values = [start] if num == 1 else [start + (stop - start) * i / (num - 1) for i in range(num)]
    else:
        step = _number(f"{key}.step", spec["step"])
        if step == 0 or (stop - start) * step < 0:
            raise ParameterError(f"{key}.step", step, "non-zero, pointing from start to stop")
        count = math.floor((stop - start) / step + 1e-9) + 1
        values = [start + i * step for i in range(count)]
    if not values or len(values) > 1_000_000:
        raise ParameterError(key, dict(spec), "a range with 1 to 1e6 values")
    return [_check_value(key, _integral(v) if _wants_int(key) else v) for v in values]


def _number(key: str, value: Any) -> float:
    from fpe.engine.errors import ParameterError

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, value, "a finite number")
    return float(value)


def _wants_int(key: str) -> bool:
    from fpe.app.config import KEY_TYPES

    return KEY_TYPES.get(key) is int


def _integral(value: float) -> Any:
    rounded = round(value)
    return int(rounded) if abs(value - rounded) <= 1e-9 * max(1.0, abs(value)) else value


def _values(key: str, value: Any) -> list[Any] | Any:
    """A list of admissible values (swept key) or one value (fixed key)."""
    from fpe.engine.errors import ParameterError

    if isinstance(value, (list, dict)) and key in SCALAR_KEYS:
        raise ParameterError(key, value, "a single value (not a list or range)",
                             "the root seed of the whole sweep" if key == "seed" else "")
    if isinstance(value, list):
        if not value:
            raise ParameterError(key, value, "a non-empty list")
        if len(set(map(repr, value))) != len(value):
            raise ParameterError(key, value, "a list without repeated values")
        return [_check_value(key, v) for v in value]
    if isinstance(value, dict):
        return _expand_range(key, value)
    return _check_value(key, value)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: fixed settings, swept axes (in order) and run options."""

    fixed: dict[str, Any]
    axes: dict[str, list[Any]]
    root_seed: int
    out: str | None
    scheduler: str
    quiet: bool
    force: bool

    @property
    def points(self) -> list[dict[str, Any]]:
        """The grid: one flat settings dict per point (first axis slowest)."""
        return expand_grid(self.fixed, self.axes)


def expand_grid(fixed: Mapping[str, Any], axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Cartesian product of ``axes`` (first axis varies slowest), each point with the ``fixed`` keys."""
    names = list(axes)
    return [{**fixed, **dict(zip(names, combo, strict=True))} for combo in itertools.product(*axes.values())]


def load_sweep_config(path: str | Path | None, *, overrides: Mapping[str, Any] | None = None,
                      force: bool = False) -> SweepSpec:
    """Read and validate a sweep TOML file (table ``[sweep]`` or top-level keys); flags in ``overrides`` win.

    Raises :class:`~fpe.engine.errors.ParameterError` (exit code 2) for an unknown key
    (naming the nearest valid one), a wrong type, a bad range or an
    inadmissible parameter value at any grid point.
    """

    from fpe.engine.checks import nearest_name
    from fpe.engine.errors import ParameterError

    if path is None:
        raise ParameterError("--config", None, "a TOML file with a [sweep] table", "fpe sweep --config grid.toml")
    from fpe.app.config import read_toml

    data = read_toml(path)
    if isinstance(data.get("sweep"), dict):
        data = {**{k: v for k, v in data.items() if k != "sweep"}, **data["sweep"]}
    for key in data:
        if key not in SWEEP_KEYS:
            near = nearest_name(key, SWEEP_KEYS)
            if isinstance(data[key], dict) and near is None:
                raise ParameterError("config table", key, "[sweep]")
            raise ParameterError("sweep key", key, "one of " + ", ".join(sorted(SWEEP_KEYS)),
                                 f"did you mean {near!r}?" if near else "remove it")
    merged: dict[str, Any] = {k: _values(k, v) for k, v in data.items()}
    for key, value in (overrides or {}).items():
        if value is not None:
            merged[key] = _check_value(key, value)
    root_seed = merged.pop("seed", 1)
    if root_seed < 0:
        raise ParameterError("seed", root_seed, "an integer >= 0")
    out, scheduler = merged.pop("out", None), merged.pop("scheduler", None) or "pool"
    quiet = bool(merged.pop("quiet", False))
    merged.setdefault("kind", "mfpt")
    axes = {k: v for k, v in merged.items() if isinstance(v, list)}
    fixed = {k: v for k, v in merged.items() if not isinstance(v, list)}
    spec = SweepSpec(fixed=fixed, axes=axes, root_seed=root_seed, out=out, scheduler=scheduler, quiet=quiet,
                     force=force)
    parse_scheduler(scheduler)
    _prevalidate(spec.points)
    return spec


def _prevalidate(points: Iterable[Mapping[str, Any]]) -> None:
    """Refuse a grid with an inadmissible value before any work is scheduled (exit code 2)."""
    from fpe.app.config import build_parameters
    from fpe.engine.checks import require_choice

    choices = {"kind": KINDS, "model": ("optical-trap", "photon-nudging"), "rotation": ("2d", "3d"),
               "closure": ("linear", "self-consistent", "coarse-grained"),
               "resolution": ("coarse", "default", "fine"), "clip": ("zero", "raise"),
               "dynamics": ("delayed", "small-delay", "self-consistent", "coarse-grained"),
               "orientation": ("estimated", "true")}
    seen: set[str] = set()
    for point in points:
        for key, allowed in choices.items():
            if point.get(key) is not None:
                require_choice(key, point[key], allowed)
        signature = json.dumps(point, sort_keys=True, default=str)
        if signature not in seen:
            seen.add(signature)
            build_parameters(point)


# --------------------------------------------------------------------------- points

def point_id(settings: Mapping[str, Any]) -> str:
    """Short content hash of a point's settings (part of its file name)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:12]


def point_seed(root_seed: int, index: int) -> int:
    """Seed of Monte Carlo point ``index``: ``SeedSequence(root_seed, spawn_key=(index,))`` as a 63-bit integer.

    Equal to the state of ``SeedSequence(root_seed).spawn(N)[index]``, so it depends only on
    the root seed and the point's position in the grid (never on the scheduler).
    """
    import numpy as np

    state = np.random.SeedSequence(int(root_seed), spawn_key=(int(index),)).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))


def parse_scheduler(text: str) -> tuple[str, Any]:
    """``serial`` | ``pool`` | ``pool:N`` | ``local:N`` | ``tcp://HOST:PORT`` -> (kind, argument)."""
    from fpe.engine.errors import ParameterError

    allowed = "serial, pool, pool:N, local:N (dask LocalCluster) or a dask address tcp://HOST:PORT"
    if text == "serial":
        return "serial", None
    if "://" in text:
        return "dask", text
    name, _, count = text.partition(":")
    if name in ("pool", "local"):
        if not count:
            return name, None
        if count.isdigit() and int(count) >= 1:
            return name, int(count)
    raise ParameterError("--scheduler", text, allowed)
