"""Parameter grids for ``fpe sweep``: the TOML ``[sweep]`` table, ranges, validation, point ids and seeds.

Only the standard library is imported at top level (numpy lazily), so spawned
sweep workers can pin their BLAS threads before numpy loads.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fpe.app.settings import KINDS, MAX_SWEEP_POINTS, SETTINGS, sweep_keys

__all__ = [
    "KINDS",
    "SweepSpec",
    "expand_grid",
    "load_sweep_config",
    "parse_scheduler",
    "point_id",
    "point_seed",
]

BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
# The keys of a [sweep] table (axes and one-value keys) are those of the settings schema with a
# ``sweep`` role: fpe.app.settings.sweep_keys().
RANGE_FORMS = ("start", "stop", "num", "step")
#: Per-kind result columns (in CSV order).
RESULT_KEYS = {
    "mfpt": ("mfpt", "mfpt_grid", "grid_error_estimate", "closure_error_estimate", "domain_error_estimate",
             "extrapolated", "observed_order", "std", "paper_formula", "coords_used", "residual"),
    "arrival": ("mean", "std", "median", "q05", "q95", "survival_end", "t_end", "mass_balance", "arrival_status"),
    "mc": ("mfpt", "sem", "arrived", "censored", "arrived_fraction", "restricted_mean", "restricted_sem",
           "clipped_fraction", "mfpt_method", "config_hash"),
}
POINT_DIR = "points"
MANIFEST = "sweep.json"
TABLE = "sweep.csv"


# --------------------------------------------------------------------------- configuration

def _check_value(key: str, value: Any) -> Any:
    from fpe.app.config import check_value

    return check_value(key, value, command="sweep")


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
        count = spec["num"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ParameterError(f"{key}.num", count, "an integer >= 1")
    else:
        step = _number(f"{key}.step", spec["step"])
        if step == 0 or (stop - start) * step < 0:
            raise ParameterError(f"{key}.step", step, "non-zero, pointing from start to stop")
        count = math.floor((stop - start) / step + 1e-9) + 1
    # Counted before the values are built: a tiny step must be refused, not fill the memory.
    if count > MAX_SWEEP_POINTS:
        raise ParameterError(key, dict(spec), f"a range with at most {MAX_SWEEP_POINTS} values (this one has "
                             f"{count:.3g})", "use a larger step or a smaller num")
    if "num" in spec:
        values = [start] if count == 1 else [start + (stop - start) * i / (count - 1) for i in range(count)]
    else:
        values = [start + i * step for i in range(count)]
    return [_check_value(key, _integral(v) if _wants_int(key) else v) for v in values]


def _number(key: str, value: Any) -> float:
    from fpe.engine.errors import ParameterError

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, value, "a finite number")
    return float(value)


def _wants_int(key: str) -> bool:
    return SETTINGS[key].type is int


def _integral(value: float) -> Any:
    rounded = round(value)
    return int(rounded) if abs(value - rounded) <= 1e-9 * max(1.0, abs(value)) else value


def _values(key: str, value: Any) -> list[Any] | Any:
    """A list of admissible values (swept key) or one value (fixed key)."""
    from fpe.engine.errors import ParameterError

    if isinstance(value, (list, dict)) and key in sweep_keys(scalar=True):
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
        table = data.pop("sweep")
        for key in table:
            if key in data:  # one of the two values would be ignored
                raise ParameterError("config key", key, "set once: at top level or in [sweep]",
                                     f"it is set in both (top level {data[key]!r}, [sweep] {table[key]!r})")
        data.update(table)
    keys = sweep_keys()
    for key in data:
        if key not in keys:
            near = nearest_name(key, keys)
            if isinstance(data[key], dict) and near is None:
                raise ParameterError("config table", key, "[sweep]")
            users = SETTINGS[key].commands if key in SETTINGS else ()
            hint = (f"did you mean {near!r}?" if near and not users else
                    f"{key!r} is not a sweep key (used by: {', '.join(users)})" if users else "remove it")
            raise ParameterError("sweep key", key, "one of " + ", ".join(sorted(keys)), hint)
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
    size = math.prod(len(v) for v in axes.values())
    if size > MAX_SWEEP_POINTS:
        shape = " x ".join(f"{len(v)} {k}" for k, v in axes.items())
        raise ParameterError("sweep grid", f"{size:.3g} points ({shape})", f"at most {MAX_SWEEP_POINTS} points",
                             "split the sweep or use fewer values per axis")
    spec = SweepSpec(fixed=fixed, axes=axes, root_seed=root_seed, out=out, scheduler=scheduler, quiet=quiet,
                     force=force)
    parse_scheduler(scheduler)
    _prevalidate(spec.points)
    return spec


def _prevalidate(points: Sequence[Mapping[str, Any]]) -> None:
    """Refuse a grid with an inadmissible value before any work is scheduled (exit code 2).

    Every distinct point goes through all the input checks of its kind
    (:func:`fpe.app.commands.check_point`: the model's parameters, the keys of
    another model, delay/dt for the Monte Carlo, ...); a key that no kind of
    the sweep uses is refused rather than ignored.
    """
    from fpe.app.commands import check_point
    from fpe.app.settings import check_commands

    kinds = sorted({p["kind"] for p in points})
    seen: set[str] = set()
    for point in points:
        check_commands("sweep", point, kinds=kinds)
        signature = json.dumps(point, sort_keys=True, default=str)
        if signature not in seen:
            seen.add(signature)
            check_point(point["kind"], {k: v for k, v in point.items() if k != "kind"})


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
