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
Each point is solved through :mod:`fpe.app.commands` (the same code as ``fpe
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

import contextlib
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from fpe.app.output import check_output_dir, open_output_dir
from fpe.app.sweep_grid import (
    BLAS_ENV,
    KINDS,
    MANIFEST,
    POINT_DIR,
    RESULT_KEYS,
    TABLE,
    SweepSpec,
    parse_scheduler,
    point_id,
    point_seed,
)
from fpe.engine.processes import ignore_sigint, terminate_pool, workers_ignore_sigint

# The grid half (SweepSpec, load_sweep_config, point_seed, parse_scheduler, ...) lives in
# fpe.app.sweep_grid and is imported above; it is documented there.
__all__ = ["assemble_table", "format_summary", "run_point", "run_sweep"]

#: Seconds to wait for a dask scheduler given as tcp://HOST:PORT.
DASK_CONNECT_TIMEOUT_S = 3.0


def _pin_blas_threads() -> None:
    """One BLAS/OpenMP thread in this process (env for libraries loaded later, threadpoolctl for loaded ones)."""
    for name in BLAS_ENV:
        os.environ[name] = "1"
    # The kinetic solver's sweep threads (fpe.engine.kinetic_solver.THREADS_ENV, not imported here:
    # the CLI starts without scipy.sparse): the workers are one process per CPU already.
    os.environ["FPE_SOLVER_THREADS"] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=1)


def _init_worker() -> None:
    """Initializer of pool and dask workers."""
    _pin_blas_threads()


def _init_pool_worker() -> None:
    """Initializer of pool workers: one BLAS thread, and Ctrl-C left to the driver."""
    ignore_sigint()
    _pin_blas_threads()


def _results(kind: str, settings: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The point's result columns, its parameters and its result summary (status, message, ...)."""
    from fpe.app import commands as api

    if kind == "mfpt":
        d = api.solve_mfpt(settings).summary()
        res = {k: d.get(k) for k in RESULT_KEYS["mfpt"] if k in d}
        res["coords_used"] = d.get("coords")
        return res, dict(d.get("params") or {}), d
    if kind == "arrival":
        summary = api.solve_arrival(settings).summary()
        q = summary["quantiles"]
        res = {k: summary[k] for k in ("mean", "std", "survival_end", "t_end", "mass_balance")}
        res.update(median=q.get("0.5"), q05=q.get("0.05"), q95=q.get("0.95"), arrival_status=summary["status"])
        return res, dict(summary["params"] or {}), summary
    d = api.run_monte_carlo(settings).summary()
    # The Monte Carlo record's params carry the wall it used (the model's x_min unless NO_WALL).
    return {k: d.get(k) for k in RESULT_KEYS["mc"]}, dict(d.get("params") or {}), d


def run_point(task: Mapping[str, Any]) -> dict[str, Any]:
    """Solve one grid point; never raises for a failing point (status ``error`` with the message instead).

    A point whose result comes back with a failed status (e.g. a Monte Carlo run without an MFPT, an
    arrival run stopped at t_max) keeps its results and gets status ``failed`` with the result's message.

    ``task`` holds ``index``, ``point_id``, ``settings`` (flat CLI keys, with ``kind``) and ``seed``.
    """
    from fpe import __version__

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
        results, params, summary = _results(kind, settings)
        ok = summary.get("status") in (None, 0)
        record.update(status="ok" if ok else "failed", error="" if ok else str(summary.get("message")),
                      results=results, params=params)
    except Exception as exc:  # a failing point is recorded, never fatal for the sweep
        record.update(status="error", error=f"{type(exc).__name__}: {exc}", results={}, params={})
    record["wall_s"] = time.perf_counter() - start
    return record


# --------------------------------------------------------------------------- schedulers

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
                               initializer=_init_pool_worker)
    # One try from the first submit on: a SIGTERM while the workers start must stop them too.
    try:
        try:
            with workers_ignore_sigint():  # the workers start here; Ctrl-C is the driver's
                futures = [pool.submit(run_point, task) for task in tasks]
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
        for future in as_completed(futures):
            yield future.result()
    except BaseException:
        terminate_pool(pool)
        raise
    pool.shutdown()


def _iter_dask(tasks: list[dict[str, Any]], kind: str, argument: Any) -> Iterator[dict[str, Any]]:
    import logging

    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - depends on the optional extra
        from fpe.engine.errors import ParameterError

        raise ParameterError("--scheduler", kind, "pool or serial without dask.distributed",
                             "pip install 'fpe-arrival[distributed]'") from None
    cluster = None
    if kind == "local":
        cluster = LocalCluster(n_workers=argument or _default_workers(len(tasks)), threads_per_worker=1,
                               processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            # An address where no scheduler answers fails in seconds, not after dask's 30 s default.
            client = Client(argument, timeout=DASK_CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:  # ValueError: no host or port (tcp://)
            from fpe.engine.errors import ParameterError

            raise ParameterError("--scheduler", argument, "the address of a running dask scheduler, tcp://HOST:PORT",
                                 f"none answered within {DASK_CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: "
                                 f"{str(exc).splitlines()[0] if str(exc) else 'no answer'})") from None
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
    from fpe.engine.errors import ParameterError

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
    # --force: the points, table and records of earlier fpe commands go (other files stay), so the
    # new table never sits beside another run's results.
    open_output_dir(directory, force=force)
    (directory / POINT_DIR).mkdir(parents=True, exist_ok=True)
    return False


@contextlib.contextmanager
def _exclusive(directory: Path) -> Iterator[None]:
    """Hold an exclusive lock on the sweep folder ``directory`` for the duration of the block.

    Two sweeps writing one folder would compute the same points twice and race on the table; the
    second is refused instead, ``--force`` or not (it is taken before the folder is examined or
    cleared).  The lock is an ``flock`` on the folder itself: no lock file to leave behind or to be
    removed by ``--force``, and the kernel releases it when its holder dies (SIGKILL included), so a
    killed sweep never leaves a stale lock.  Platforms without :mod:`fcntl` run unlocked.
    """
    from fpe.engine.errors import ParameterError

    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ParameterError("--out", str(directory), "a sweep folder no other fpe sweep is writing",
                                 "another fpe sweep holds it: wait for it to finish, or choose another --out") from None
        yield
    finally:
        os.close(descriptor)  # releases the lock


def _remove_orphaned_temporaries(directory: Path) -> None:
    """Delete the temporary point files a killed sweep left behind (``.<point file>.*.tmp``).

    A point file is written to a temporary sibling and renamed into place, so a sweep killed during
    that write leaves the temporary behind and never a half-written point.  Called only under
    :func:`_exclusive`, when no other sweep can be writing one.
    """
    for path in (directory / POINT_DIR).glob(".*.json.*.tmp"):
        path.unlink(missing_ok=True)


def run_sweep(spec: SweepSpec, *, command_settings: Mapping[str, Any] | None = None,
              on_record: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) ``spec`` into ``spec.out``; returns a summary (``records`` included).

    Finished points already in ``<out>/points/`` are kept; the others are
    computed on ``spec.scheduler`` and each record is written atomically as it
    arrives; ``sweep.csv`` and ``provenance.json`` are written atomically at the end.
    """
    from fpe.engine.errors import ParameterError

    start = time.perf_counter()
    if not spec.out:
        raise ParameterError("--out", None, "a directory for the sweep table and its point files")
    # A file, a path below a file or a read-only place: refused before any point runs (resuming a
    # folder of the same sweep is _prepare's decision).
    check_output_dir(spec.out, allow_existing=True)
    directory = Path(spec.out)
    points = spec.points
    tasks = []
    for index, settings in enumerate(points):
        seed = point_seed(spec.root_seed, index) if settings.get("kind") == "mc" else None
        tasks.append({"index": index, "point_id": point_id({**settings, "seed": seed}), "settings": settings,
                      "seed": seed, "root_seed": spec.root_seed})
    fingerprint = _fingerprint(tasks)
    directory.mkdir(parents=True, exist_ok=True)
    with _exclusive(directory):
        resumed = _prepare(directory, fingerprint, spec.force)
        _remove_orphaned_temporaries(directory)
        return _run_locked(spec, directory, tasks, fingerprint, resumed, command_settings, on_record, start)


def _run_locked(spec: SweepSpec, directory: Path, tasks: list[dict[str, Any]], fingerprint: str, resumed: bool,
                command_settings: Mapping[str, Any] | None, on_record: Callable[[dict[str, Any]], None] | None,
                start: float) -> dict[str, Any]:
    """The body of :func:`run_sweep`, run while this process holds the folder's lock."""
    from fpe.app.config import provenance_record, write_record
    from fpe.engine.io import atomic_write_json, atomic_write_text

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
    from fpe.app.config import json_dumps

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
