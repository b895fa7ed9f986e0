"""``fpe sweep``: a parameter grid of FPE solves and Monte Carlo ensembles, resumable, on any executor.

Configuration (TOML, table ``[sweep]``; the flags of ``fpe sweep`` override it)::

    [sweep]
    kind = "mfpt"                      # "mfpt" | "arrival" | "mc" (or a list of them)
    model = "optical-trap"
    closure = "self-consistent"
    coords = "x,phi"
    beta = [5, 10]                     # a list ...
    L = {start = 100, stop = 250, num = 2}          # ... or linspace(start, stop, num)
    # tau_r = {start = 20, stop = 80, step = 20}    # ... or start, start+step, ... <= stop

Every key of the single-run commands may be a scalar (fixed), a list or a range;
the grid is the Cartesian product of the lists/ranges in the order they appear.
Each point is solved through :mod:`fpe.models.api` (the same code as ``fpe
mfpt``/``arrival``/``mc``), its record is written atomically to
``<out>/points/<index>-<id>.json`` by the driver as soon as it finishes, and
``<out>/sweep.csv`` (one row per point) is assembled atomically from those
files.  Rerunning the same sweep into the same ``--out`` keeps the finished
points and computes only the missing ones.  Monte Carlo point ``i`` uses the
seed ``SeedSequence(root_seed, spawn_key=(i,))`` so every scheduler gives the
same table.

Schedulers: ``serial``; ``pool`` / ``pool:N`` (default; local spawn process
pool, BLAS pinned to one thread per worker); ``local:N`` (a dask
``LocalCluster`` with N single-threaded worker processes); ``tcp://HOST:PORT``
(an existing dask.distributed scheduler; workers need this package installed).

This module imports only the standard library at top level, so a spawned
worker can pin its BLAS threads before numpy is imported.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "KINDS",
    "SWEEP_KEYS",
    "SweepSpec",
    "assemble_table",
    "expand_grid",
    "load_sweep_config",
    "parse_scheduler",
    "point_seed",
    "run_point",
    "run_sweep",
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
    from .runconfig import _check_type

    return _check_type(key, value)


def _expand_range(key: str, spec: Mapping[str, Any]) -> list[Any]:
    from .errors import ParameterError
    from .validation import nearest_name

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
    from .errors import ParameterError

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, value, "a finite number")
    return float(value)


def _wants_int(key: str) -> bool:
    from .runconfig import KEY_TYPES

    return KEY_TYPES.get(key) is int


def _integral(value: float) -> Any:
    rounded = round(value)
    return int(rounded) if abs(value - rounded) <= 1e-9 * max(1.0, abs(value)) else value


def _values(key: str, value: Any) -> list[Any] | Any:
    """A list of admissible values (swept key) or one value (fixed key)."""
    from .errors import ParameterError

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

    Raises :class:`~fpe.errors.ParameterError` (exit code 2) for an unknown key
    (naming the nearest valid one), a wrong type, a bad range or an
    inadmissible parameter value at any grid point.
    """

    from .errors import ParameterError
    from .validation import nearest_name

    if path is None:
        raise ParameterError("--config", None, "a TOML file with a [sweep] table", "fpe sweep --config grid.toml")
    from .runconfig import read_toml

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
    from .runconfig import build_parameters
    from .validation import require_choice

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


def _pin_blas_threads() -> None:
    """One BLAS/OpenMP thread in this process (env for libraries loaded later, threadpoolctl for loaded ones)."""
    for name in BLAS_ENV:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=1)


def _init_worker() -> None:
    """Initializer of pool and dask workers."""
    _pin_blas_threads()


def _results(kind: str, settings: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from .models import api

    if kind == "mfpt":
        solved = api.solve_mfpt(settings)
        d = solved.to_dict()
        res = {k: d.get(k) for k in RESULT_KEYS["mfpt"] if k in d}
        res["coords_used"] = d.get("coords")
        return res, dict(d.get("params") or {})
    if kind == "arrival":
        dist = api.solve_arrival(settings)
        q = dist.quantiles
        res = {"mean": dist.mean, "std": dist.std, "median": q.get(0.5), "q05": q.get(0.05), "q95": q.get(0.95),
               "survival_end": dist.survival_end, "t_end": float(dist.t[-1]), "mass_balance": dist.mass_balance,
               "arrival_status": int(dist.status)}
        return res, dict(dist.provenance.parameters or {})
    mc = api.run_monte_carlo(settings)
    d = mc.to_dict()
    params = dict(d.get("params") or {})
    if "x_min" in params:  # the wall the Monte Carlo really used (None = none), not the FPE default in params
        params["x_min"] = d.get("x_min")
    return {k: d.get(k) for k in RESULT_KEYS["mc"]}, params


def run_point(task: Mapping[str, Any]) -> dict[str, Any]:
    """Solve one grid point; never raises for a failing point (status ``error`` with the message instead).

    ``task`` holds ``index``, ``point_id``, ``settings`` (flat CLI keys, with ``kind``) and ``seed``.
    """
    from . import __version__

    start = time.perf_counter()
    settings = dict(task["settings"])
    kind = settings.pop("kind")
    record: dict[str, Any] = {"index": task["index"], "point_id": task["point_id"], "kind": kind,
                              "settings": dict(task["settings"]), "seed": task["seed"],
                              "root_seed": task["root_seed"], "version": __version__}
    if kind == "mc":
        settings["seed"] = task["seed"]
        settings["workers"] = 1
    try:
        results, params = _results(kind, settings)
        record.update(status="ok", error="", results=results, params=params)
    except Exception as exc:  # a failing point is recorded, never fatal for the sweep
        record.update(status="error", error=f"{type(exc).__name__}: {exc}", results={}, params={})
    record["wall_s"] = time.perf_counter() - start
    return record


# --------------------------------------------------------------------------- schedulers

def parse_scheduler(text: str) -> tuple[str, Any]:
    """``serial`` | ``pool`` | ``pool:N`` | ``local:N`` | ``tcp://HOST:PORT`` -> (kind, argument)."""
    from .errors import ParameterError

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


def _default_workers(pending: int) -> int:
    return max(1, min(pending, os.cpu_count() or 1))


def _iter_serial(tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    for task in tasks:
        yield run_point(task)


def _iter_pool(tasks: list[dict[str, Any]], workers: int) -> Iterator[dict[str, Any]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    saved = {name: os.environ.get(name) for name in BLAS_ENV}
    os.environ.update(dict.fromkeys(BLAS_ENV, "1"))  # inherited by the spawned workers before numpy loads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker)
    try:
        futures = [pool.submit(run_point, task) for task in tasks]
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    try:
        for future in as_completed(futures):
            yield future.result()
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _iter_dask(tasks: list[dict[str, Any]], kind: str, argument: Any) -> Iterator[dict[str, Any]]:
    import logging

    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - depends on the optional extra
        from .errors import ParameterError

        raise ParameterError("--scheduler", kind, "pool or serial without dask.distributed",
                             "pip install 'fpe-arrival[distributed]'") from None
    cluster = None
    if kind == "local":
        cluster = LocalCluster(n_workers=argument or _default_workers(len(tasks)), threads_per_worker=1,
                               processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        client = Client(argument)
    try:
        client.run(_init_worker)
        futures = client.map(run_point, tasks, pure=False)
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _executor(scheduler: str, tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    kind, argument = parse_scheduler(scheduler)
    if not tasks:
        return iter(())
    if kind == "serial":
        return _iter_serial(tasks)
    if kind == "pool":
        workers = argument or _default_workers(len(tasks))
        return _iter_serial(tasks) if workers == 1 and argument is None else _iter_pool(tasks, workers)
    return _iter_dask(tasks, kind, argument)


# --------------------------------------------------------------------------- output

def _point_path(directory: Path, index: int, pid: str) -> Path:
    return directory / POINT_DIR / f"{index:06d}-{pid}.json"


def _load_point(path: Path, task: Mapping[str, Any]) -> dict[str, Any] | None:
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if record.get("point_id") != task["point_id"] or record.get("index") != task["index"]:
        return None
    return record


def _csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("" if math.isnan(value) else str(value))
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return str(value)


def assemble_table(records: Sequence[Mapping[str, Any]], swept: Sequence[str]) -> str:
    """The tidy CSV: one row per point (sorted by index) with its settings, parameters, results and provenance."""
    import csv
    import io

    records = sorted(records, key=lambda r: r["index"])
    columns: list[str] = ["index", "point_id", "kind", "status", "error", *[k for k in swept if k != "kind"]]

    def add(names: Iterable[str]) -> None:
        for name in names:
            if name not in columns:
                columns.append(name)

    for r in records:
        add(k for k in r["settings"] if k != "kind")
    for r in records:
        add(r.get("params", {}))
    for kind in KINDS:
        if any(r["kind"] == kind for r in records):
            add(RESULT_KEYS[kind])
    add(("wall_s", "version", "seed", "root_seed"))
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for r in records:
        flat = {**r.get("params", {}), **{k: v for k, v in r["settings"].items()}, **r.get("results", {}),
                **{k: r.get(k) for k in ("index", "point_id", "kind", "status", "error", "wall_s", "version", "seed",
                                         "root_seed")}}
        writer.writerow([_csv_value(flat.get(c)) for c in columns])
    return buffer.getvalue()


def _fingerprint(tasks: Sequence[Mapping[str, Any]]) -> str:
    payload = [(t["index"], t["settings"], t["seed"]) for t in tasks]
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def _prepare(directory: Path, fingerprint: str, force: bool) -> bool:
    """Create/validate the output folder; True when resuming the same sweep."""
    from .errors import ParameterError

    if directory.exists() and not directory.is_dir():
        raise ParameterError("--out", str(directory), "a directory path", "it exists and is a file")
    manifest = directory / MANIFEST
    if manifest.exists():
        try:
            same = json.loads(manifest.read_text(encoding="utf-8")).get("fingerprint") == fingerprint
        except (OSError, ValueError):
            same = False
        if same:
            return True
    if directory.exists() and any(directory.iterdir()):
        if not force:
            raise ParameterError("--out", str(directory), "an empty or new directory, or one holding this same "
                                 "sweep (which is then resumed)", "pass --force to overwrite")
        for stale in (directory / POINT_DIR).glob("*.json") if (directory / POINT_DIR).is_dir() else ():
            stale.unlink()
        for name in (TABLE, MANIFEST):
            (directory / name).unlink(missing_ok=True)
    (directory / POINT_DIR).mkdir(parents=True, exist_ok=True)
    return False


def run_sweep(spec: SweepSpec, *, command_settings: Mapping[str, Any] | None = None,
              on_record: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) ``spec`` into ``spec.out``; returns a summary (``records`` included).

    Finished points already in ``<out>/points/`` are kept; the others are
    computed on ``spec.scheduler`` and each record is written atomically as it
    arrives; ``sweep.csv`` and ``provenance.json`` are written atomically at the end.
    """
    from .errors import ParameterError
    from .io import atomic_write_json, atomic_write_text
    from .runconfig import provenance_record, write_record

    start = time.perf_counter()
    if not spec.out:
        raise ParameterError("--out", None, "a directory for the sweep table and its point files")
    directory = Path(spec.out)
    points = spec.points
    tasks = []
    for index, settings in enumerate(points):
        seed = point_seed(spec.root_seed, index) if settings.get("kind") == "mc" else None
        tasks.append({"index": index, "point_id": point_id({**settings, "seed": seed}), "settings": settings,
                      "seed": seed, "root_seed": spec.root_seed})
    fingerprint = _fingerprint(tasks)
    resumed = _prepare(directory, fingerprint, spec.force)
    if not resumed:
        atomic_write_json(directory / MANIFEST, {"fingerprint": fingerprint, "n_points": len(tasks),
                                                 "root_seed": spec.root_seed, "axes": spec.axes,
                                                 "fixed": spec.fixed, "points": tasks})
    records: dict[int, dict[str, Any]] = {}
    for task in tasks:
        stored = _load_point(_point_path(directory, task["index"], task["point_id"]), task)
        if stored is not None:
            records[task["index"]] = stored
    loaded = len(records)
    pending = [t for t in tasks if t["index"] not in records]
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), initial=loaded, desc="fpe sweep", unit="point", file=sys.stderr,
               disable=spec.quiet or not sys.stderr.isatty(), dynamic_ncols=True)
    try:
        for record in _executor(spec.scheduler, pending):
            atomic_write_json(_point_path(directory, record["index"], record["point_id"]), record)
            records[record["index"]] = _reload(directory, record)
            bar.update(1)
            if on_record is not None:
                on_record(record)
    finally:
        bar.close()
    ordered = [records[i] for i in range(len(tasks))]
    atomic_write_text(directory / TABLE, assemble_table(ordered, list(spec.axes)))
    failed = [r["index"] for r in ordered if r["status"] != "ok"]
    summary = {"points": len(tasks), "computed": len(pending), "loaded": loaded, "failed": len(failed),
               "failed_indices": failed, "table": str(directory / TABLE), "out": str(directory),
               "scheduler": spec.scheduler, "root_seed": spec.root_seed, "axes": spec.axes, "fixed": spec.fixed,
               "wall_s": time.perf_counter() - start}
    write_record(directory / "provenance.json",
                 provenance_record("sweep", dict(command_settings or {}), summary, wall_s=summary["wall_s"]))
    summary["records"] = ordered
    return summary


def _reload(directory: Path, record: Mapping[str, Any]) -> dict[str, Any]:
    """The record as stored on disk (so fresh and resumed points give byte-identical tables)."""
    return json.loads(_point_path(directory, record["index"], record["point_id"]).read_text(encoding="utf-8"))


def format_summary(summary: Mapping[str, Any], *, as_json: bool = False) -> int:
    """Print the outcome of :func:`run_sweep`; the exit code (0 all points ok, 3 some failed)."""
    from .runconfig import json_dumps

    if as_json:
        print(json_dumps({k: v for k, v in summary.items() if k != "records"}))
    else:
        print(f"fpe sweep: {summary['points']} points ({summary['computed']} computed, {summary['loaded']} resumed, "
              f"{summary['failed']} failed) in {summary['wall_s']:.1f} s on {summary['scheduler']}")
        for record in summary["records"]:
            if record["status"] != "ok":
                print(f"  point {record['index']} failed: {record['error']}")
        print(f"table written to {summary['table']}")
    return 3 if summary["failed"] else 0
