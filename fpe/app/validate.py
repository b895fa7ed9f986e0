"""``fpe validate``: every applicable Fokker--Planck closure against Monte Carlo, for one parameter set.

For the optical trap each closure (``linear``, ``self-consistent``,
``coarse-grained``) is solved twice by the public API of
:mod:`fpe.app.commands` -- the adjoint MFPT (:func:`~fpe.app.commands.solve_mfpt`)
and the forward arrival-time distribution (:func:`~fpe.app.commands.solve_arrival`)
-- and compared with

* the delayed Monte Carlo (dynamics ``delayed``, the model all closures
  approximate): relative deviation of the MFPT with the 95 % confidence
  interval from the Monte Carlo standard error, and the Kolmogorov--Smirnov
  distance between the Monte Carlo arrival times and the FPE distribution;
* the Monte Carlo of the closure's *own* Markov model (the dynamics of the
  same name: ``linear``, ``self-consistent``, ``coarse-grained``), run with the FPE's
  reflecting wall x_min: the z-score (FPE - MC) / sqrt(sem^2 + grid_error^2)
  is a self-consistency check -- FPE and MC solve the same equations, so
  |z| > 4 is an alarm (``--strict`` turns it into exit code 3).

For photon nudging the FPE solves the true-orientation model
(``true-orientation``); its own Monte Carlo uses orientation ``true`` and the
delayed Monte Carlo the estimated heading p = r(t) - r(t - delta).
"""

from __future__ import annotations

import csv
import io
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fpe.app import commands as api
from fpe.app.config import build_parameters
from fpe.engine.errors import ParameterError
from fpe.engine.io import atomic_write_json, atomic_write_text
from fpe.models.optical_trap import COORDINATES
from langevin_check import compare_with_distribution

__all__ = ["ALARM_Z", "CLOSURE_DYNAMICS", "ValidationRow", "format_table", "run_validation", "write_tables"]

#: |z| above which an FPE solve and the Monte Carlo of its own Markov model disagree.
ALARM_Z = 4.0
#: Monte Carlo dynamics that integrates the Markov model behind each FPE closure.
CLOSURE_DYNAMICS = {"linear": "linear", "self-consistent": "self-consistent", "coarse-grained": "coarse-grained"}
CLOSURE_ORDER = ("linear", "self-consistent", "coarse-grained")
#: Monte Carlo defaults of fpe validate (four ensembles are run, so smaller than fpe mc's).
DEFAULT_N, DEFAULT_DT = 2000, 0.02
_Z95 = 1.959963984540054

CSV_COLUMNS = ("method", "kind", "mfpt", "mfpt_sem", "grid_error_estimate", "rel_dev", "rel_dev_low", "rel_dev_high",
               "ks_delayed", "ks_delayed_pvalue", "own_dynamics", "own_mc_mfpt", "own_mc_sem", "z_own", "ks_own",
               "ks_own_pvalue", "check")


@dataclass
class ValidationRow:
    """One line of the validation table.

    ``kind`` is ``"fpe"`` (a closure, solved by the FPE) or ``"mc"`` (the delayed
    Monte Carlo reference).  Relative deviations are (MFPT / MFPT_delayed - 1)
    with the 95 % interval from the delayed Monte Carlo's standard error;
    ``ks_*`` are Kolmogorov--Smirnov distances between Monte Carlo arrival times
    and the FPE arrival-time distribution; ``z_own`` compares the FPE MFPT with
    the Monte Carlo of its own Markov model; ``check`` is ``ok``, ``ALARM``
    (|z_own| > 4), ``reference``, ``n/a`` or ``censored`` (the own-model ensemble has
    no MFPT: more than half of it was still racing at t_max, and a comparison of
    restricted means over [0, t_max] is no check of the model).
    """

    method: str
    kind: str
    mfpt: float
    mfpt_sem: float = math.nan
    grid_error_estimate: float = math.nan
    rel_dev: float = math.nan
    rel_dev_low: float = math.nan
    rel_dev_high: float = math.nan
    ks_delayed: float = math.nan
    ks_delayed_pvalue: float = math.nan
    own_dynamics: str = ""
    own_mc_mfpt: float = math.nan
    own_mc_sem: float = math.nan
    z_own: float = math.nan
    ks_own: float = math.nan
    ks_own_pvalue: float = math.nan
    check: str = "n/a"


def _relative_deviation(value: float, reference: float, sem: float) -> tuple[float, float, float]:
    """value/reference - 1 and its 95 % interval from the reference's standard error (value exact)."""
    if not (math.isfinite(value) and math.isfinite(reference) and reference > 0):
        return math.nan, math.nan, math.nan
    dev = value / reference - 1.0
    if not math.isfinite(sem):
        return dev, math.nan, math.nan
    high_ref, low_ref = reference + _Z95 * sem, reference - _Z95 * sem
    low = value / high_ref - 1.0
    high = value / low_ref - 1.0 if low_ref > 0 else math.inf
    return dev, low, high


def _mc_settings(settings: Mapping[str, Any], **extra: Any) -> dict[str, Any]:
    mc = {k: v for k, v in settings.items() if k not in ("closure", "coords", "resolution", "out", "force", "json",
                                                          "strict", "quiet", "config")}
    mc.setdefault("n", DEFAULT_N)
    mc.setdefault("dt", DEFAULT_DT)
    mc.setdefault("seed", 1)
    mc.update(extra)
    return mc


def _fpe_settings(settings: Mapping[str, Any], closure: str | None) -> dict[str, Any]:

    fpe = {k: v for k, v in settings.items() if k not in ("n", "dt", "seed", "t_max", "workers", "clip", "out",
                                                           "force", "json", "strict", "quiet", "config")}
    if closure is not None:
        fpe["closure"] = closure
        rotation = fpe.get("rotation") or "2d"
        if fpe.get("coords") and fpe["coords"] not in COORDINATES.get((rotation, closure), ()):
            fpe.pop("coords")  # e.g. coords x,phi does not apply to the coarse-grained closure
    return fpe


def _compare(mc: Any, dist: Any) -> tuple[float, float, float]:
    """KS distance, its p-value and the z-score of the mean of ``mc`` against ``dist`` (NaN if impossible)."""
    if mc.arrived == 0:
        return math.nan, math.nan, math.nan
    try:
        c = compare_with_distribution(mc, dist)
    except ParameterError:
        return math.nan, math.nan, math.nan
    return c.ks_statistic, c.ks_pvalue, c.z_score


def _own_z(fpe_mfpt: float, grid_error: float, mc: Any, censored_z: float) -> float:
    """z-score of FPE vs own-model MC: uncensored MFPT with grid error in quadrature, else the restricted mean's."""
    if mc.censored == 0 and math.isfinite(mc.sem) and mc.sem > 0:
        spread = math.sqrt(mc.sem**2 + (grid_error if math.isfinite(grid_error) else 0.0) ** 2)
        return (fpe_mfpt - mc.mfpt) / spread
    return -censored_z if math.isfinite(censored_z) else math.nan


def run_validation(settings: Mapping[str, Any], *,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run every applicable FPE closure and Monte Carlo for ``settings`` (flat CLI/TOML keys).

    ``settings["closure"]``, if given, restricts the table to that closure (plus
    the delayed reference).  Returns a JSON-ready report with the result-protocol keys
    ``kind``, ``status`` (1 if an FPE solve failed: ``fpe validate`` exits 3),
    ``success`` and ``message``, and ``rows`` (list of :class:`ValidationRow` as dicts),
    ``alarms`` (rows with |z_own| > 4), ``notes``, ``mc`` (the Monte Carlo summaries)
    and ``fpe`` (the FPE summaries).
    """
    def step(message: str) -> None:
        if progress is not None:
            progress(message)

    start = time.perf_counter()
    model = settings.get("model") or "optical-trap"
    params = build_parameters(settings)  # validates everything before any work
    notes: list[str] = []
    rows: list[ValidationRow] = []
    fpe_summaries: dict[str, Any] = {}
    mc_summaries: dict[str, Any] = {}
    failures: list[str] = []

    if model == "photon-nudging":
        # The FPE and both Monte Carlo runs share the domain, so the own-model check compares the same
        # Markov model: the open plane by default (the FPE grows its reflecting circle until the MFPT no
        # longer depends on it, the MC has none), else the given circle.
        wall = params.outer_radius
        jobs = [("true-orientation", None, {"orientation": "true", "outer_radius": wall})]
        delayed_extra: dict[str, Any] = {"orientation": "estimated", "outer_radius": wall}
        where = ("the open plane (no outer circle)" if wall is None
                 else f"a reflecting outer circle {wall:g} sigma from the target")
        notes.append(f"photon nudging: {where} in the FPE and in both Monte Carlo runs; own-model MC orientation "
                     "'true', delayed MC orientation 'estimated'")
    elif model == "optical-trap":
        closures = (settings["closure"],) if settings.get("closure") else CLOSURE_ORDER
        if closures[0] not in CLOSURE_DYNAMICS:
            raise ParameterError("--closure", closures[0], f"one of {', '.join(CLOSURE_ORDER)} for fpe validate",
                                 "the delayed closure has no Markov model of its own to simulate; compare "
                                 "fpe mfpt --closure delayed with fpe mc")
        jobs = [(c, c, {"dynamics": CLOSURE_DYNAMICS[c], "x_min": params.x_min}) for c in closures]
        wall = params.x_min
        user_wall = settings.get("x_min")
        delayed_extra = {"dynamics": "delayed", "x_min": wall if user_wall is None else user_wall}
        notes.append(f"reflecting wall x_min = {wall:g} sigma in every FPE domain and own-model MC; delayed MC: "
                     + ("the same wall (default)" if user_wall is None else f"--x-min = {user_wall:g}"))
    else:
        raise ParameterError("model", model, "'optical-trap' or 'photon-nudging' for fpe validate",
                             "the free ABP has no target")

    step("delayed Monte Carlo")
    delayed = api.run_monte_carlo(_mc_settings(settings, **delayed_extra))
    mc_summaries["delayed"] = delayed.to_dict()
    if delayed.clipped_fraction > 0:
        notes.append(f"delayed MC: intensity clipped at 0 in {delayed.clipped_fraction:.2%} of the particle-steps")
    if delayed.censored:
        notes.append(f"delayed MC: {delayed.censored} of {delayed.n} particles censored at t_max = {delayed.t_max:g}; "
                     + (f"MFPT estimate: {delayed.mfpt_method}" if delayed.success else
                        "no MFPT (more than half censored), so no relative deviations"))

    for method, closure, extra in jobs:
        fpe = _fpe_settings(settings, closure)
        step(f"{method}: FPE mean first-passage time")
        solved = api.solve_mfpt(fpe)
        step(f"{method}: FPE arrival-time distribution")
        # D_T = 0 trap closures: the split solver keeps the ballistic front sharp, so the KS
        # columns test the model, not the generator's upwind smearing (docs/validation.md).
        split = model == "optical-trap" and closure in ("linear", "self-consistent") and not settings.get("d_trans")
        # S < 1e-4 then the exponential tail: the KS test needs no more, and it halves the run.
        dist = api.solve_arrival({"survival_tol": 1e-4, **fpe, "forward": "split"} if split else fpe)
        own_dynamics = extra.get("dynamics") or f"orientation={extra['orientation']}"
        step(f"{method}: Monte Carlo of its own Markov model ({own_dynamics})")
        own = api.run_monte_carlo(_mc_settings(settings, **extra))
        mc_summaries[method] = own.to_dict()
        arrival = dist.summary()
        fpe_summaries[method] = {"mfpt": solved.mfpt, "mfpt_grid": solved.mfpt_grid,
                                 "grid_error_estimate": solved.grid_error_estimate, "coords": solved.coords,
                                 "resolution": solved.resolution, "status": solved.status,
                                 "message": solved.message, "arrival_mean": arrival["mean"],
                                 "arrival_survival_end": arrival["survival_end"],
                                 "arrival_status": arrival["status"], "arrival_message": arrival["message"],
                                 "arrival_forward": "split" if split else "generator"}
        failures += [f"{method}: {what} failed: {r.message}" for what, r in (("MFPT solve", solved),
                                                                            ("arrival-time solve", dist))
                     if r.status != 0]
        dev, low, high = _relative_deviation(solved.mfpt, delayed.mfpt, delayed.sem)
        ks_d, ks_d_p, _ = _compare(delayed, dist)
        ks_o, ks_o_p, z_censored = _compare(own, dist)
        z = _own_z(solved.mfpt, solved.grid_error_estimate, own, z_censored)
        if not own.success:
            # No MFPT from a mostly censored ensemble: z compares restricted means over [0, t_max], which
            # says little about the model, so the row is no consistency check.
            check = "censored"
        else:
            check = "n/a" if not math.isfinite(z) else ("ALARM" if abs(z) > ALARM_Z else "ok")
        rows.append(ValidationRow(method=method, kind="fpe", mfpt=solved.mfpt,
                                  grid_error_estimate=solved.grid_error_estimate, rel_dev=dev, rel_dev_low=low,
                                  rel_dev_high=high, ks_delayed=ks_d, ks_delayed_pvalue=ks_d_p,
                                  own_dynamics=own_dynamics, own_mc_mfpt=own.mfpt, own_mc_sem=own.sem, z_own=z,
                                  ks_own=ks_o, ks_own_pvalue=ks_o_p, check=check))
        if own.censored:
            notes.append(f"{method} own-model MC: {own.censored} of {own.n} censored at t_max; z compares the "
                         "restricted means E[min(T, t_max)] of FPE and MC, not MFPTs"
                         + ("" if own.success else "; more than half censored: no check (raise --t-max)"))

    dev, low, high = _relative_deviation(delayed.mfpt, delayed.mfpt, delayed.sem)
    rows.append(ValidationRow(method="delayed", kind="mc", mfpt=delayed.mfpt, mfpt_sem=delayed.sem, rel_dev=dev,
                              rel_dev_low=low, rel_dev_high=high, own_dynamics=delayed.dynamics, check="reference"))
    alarms = [r.method for r in rows if r.check == "ALARM"]
    return {"kind": "ValidationReport", "status": 1 if failures else 0, "success": not failures,
            "message": "; ".join(failures) or "every FPE solve converged",
            "model": model, "params": params.to_dict(), "rows": [asdict(r) for r in rows], "alarms": alarms,
            "alarm_z": ALARM_Z, "notes": notes, "mc": mc_summaries, "fpe": fpe_summaries,
            "mc_settings": {"n": delayed.n, "dt": delayed.dt, "seed": delayed.seed, "t_max": delayed.t_max},
            "wall_s": time.perf_counter() - start}


def checked(report: Mapping[str, Any]) -> list[str]:
    """The FPE methods whose own-model check could be made (``ok`` or ``ALARM``, not ``n/a``)."""
    return [r["method"] for r in report["rows"] if r["kind"] == "fpe" and r["check"] in ("ok", "ALARM")]


def _fmt(value: float, spec: str = ".5g") -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, spec)


def format_table(report: Mapping[str, Any]) -> str:
    """The human-readable table printed by ``fpe validate``."""
    p = report["params"]
    mc = report["mc_settings"]
    head = f"fpe validate: {report['model']}"
    shown = ("rotation", "beta", "v0", "eta0", "tau_r", "delay", "d_trans", "L", "x_min", "f0", "alpha0_deg")
    head += " (" + ", ".join(f"{k}={p[k]:g}" if isinstance(p[k], float) else f"{k}={p[k]}"
                             for k in shown if k in p) + ")"
    head += f"; Monte Carlo n={mc['n']}, dt={mc['dt']:g}, seed={mc['seed']}"
    lines = [head]
    header = (f"{'method':<17}{'MFPT':>22}  {'rel.dev vs delayed [95% CI]':<30}{'KS vs delayed':>14}  "
              f"{'own-model MC':<34}{'z':>7}{'KS own':>8}  check")
    lines += [header, "-" * len(header)]
    for r in report["rows"]:
        if r["kind"] == "mc":
            mfpt = f"{_fmt(r['mfpt'])} +- {_fmt(r['mfpt_sem'], '.2g')}"
        else:
            mfpt = f"{_fmt(r['mfpt'])} (grid {_fmt(r['grid_error_estimate'], '.1g')})"
        dev = f"{_fmt(r['rel_dev'], '+.3f')} [{_fmt(r['rel_dev_low'], '+.3f')}, {_fmt(r['rel_dev_high'], '+.3f')}]"
        if r["kind"] == "fpe":
            own = f"{_fmt(r['own_mc_mfpt'])} +- {_fmt(r['own_mc_sem'], '.2g')} ({r['own_dynamics']})"
        else:
            own = f"({r['own_dynamics']} dynamics)"
        lines.append(f"{r['method']:<17}{mfpt:>22}  {dev:<30}{_fmt(r['ks_delayed'], '.3f'):>14}  {own:<34}"
                     f"{_fmt(r['z_own'], '+.2f'):>7}{_fmt(r['ks_own'], '.3f'):>8}  {r['check']}")
    lines += [f"note: {n}" for n in report["notes"]]
    lines.append(f"check: |z| = |FPE - own-model MC| / sqrt(sem^2 + grid_error^2) <= {report['alarm_z']:g}; "
                 + (f"ALARM for {', '.join(report['alarms'])}" if report["alarms"] else
                    "no check was possible (every check n/a)" if not checked(report) else "all consistent"))
    return "\n".join(lines)


def _csv_value(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "" if value is None or math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value) if isinstance(value, float) else str(value)


def write_tables(directory: Path, report: Mapping[str, Any]) -> None:
    """Write ``validate.csv`` and ``validate.json`` atomically into ``directory``."""

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in report["rows"]:
        writer.writerow([_csv_value(row[c]) for c in CSV_COLUMNS])
    atomic_write_text(directory / "validate.csv", buffer.getvalue())
    atomic_write_json(directory / "validate.json", dict(report))


def stderr_progress(quiet: bool) -> Callable[[str], None] | None:
    """A progress printer on stderr (None when quiet or stderr is not a terminal)."""
    if quiet or not sys.stderr.isatty():
        return None

    def show(message: str) -> None:
        print(f"fpe validate: {message} ...", file=sys.stderr, flush=True)

    return show
