"""The ``fpe`` command: a thin layer over the public Python API.

Exit codes: 0 success, 2 bad input (one line naming the parameter, its value
and the allowed range), 3 numerical failure (named reason), 130 Ctrl-C, 143
SIGTERM (one line each; worker pools are stopped).

This module imports only the standard library at top level: each command's
modules are imported when that command runs, so that ``fpe --help``, ``fpe info``
and a bad-input refusal answer in a fraction of a second.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fpe import __version__

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_BAD_INPUT, EXIT_NUMERICAL = 0, 2, 3
#: Ctrl-C (SIGINT) and SIGTERM: 128 + the signal number, as a shell reports a process killed by it.
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C, so the same clean-up (worker shutdown) runs."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


def _interrupted(command: str, exc: BaseException, hint: str = "") -> int:
    """Print the one line of an interrupted command; its exit code (130 Ctrl-C, 143 SIGTERM)."""
    terminated = isinstance(exc, Terminated)
    name = f"fpe {command}" if command else "fpe"
    print(f"{name}: interrupted by {'SIGTERM' if terminated else 'Ctrl-C (SIGINT)'}{hint}", file=sys.stderr)
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED

DESCRIPTION = """\
Arrival-time (first-passage-time) distributions of feedback-controlled active
particles from finite-volume Fokker-Planck solves, cross-checked by Langevin
Monte Carlo.  Units: lengths in sigma (particle size), times in delta (delay).

  fpe mfpt --beta 10 --L 1000 --closure self-consistent --json
  fpe arrival --beta 10 --L 100 --out run1
  fpe steady --coords y,phi --beta 0 --json
  fpe mc --dynamics delayed --beta 10 --L 100 --n 10000 --dt 0.01 --seed 1 --json
  fpe demo
"""


#: A negative number in any form argparse's own matcher misses (``-1e6``, ``-1.5E-3``, ``-.5``).
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class _Parser(argparse.ArgumentParser):
    """``argparse`` that reads ``--x-min -1e6`` as a value: argparse alone takes ``-1e6`` for an option."""

    def _parse_optional(self, arg_string: str) -> Any:
        if _NEGATIVE_NUMBER.match(arg_string):
            return None  # a positional-like value, as argparse does for ``-5`` and ``-0.5``
        return super()._parse_optional(arg_string)

    def parse_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> argparse.Namespace:
        """As argparse, but a flag of a key the command does not use names the commands that use it."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            from fpe.app.settings import SETTINGS

            options = {s.option: s for s in SETTINGS.values()}
            message = f"unrecognized arguments: {' '.join(extras)}"
            for token in extras:
                setting = options.get(token.split("=", 1)[0])
                if setting is not None and getattr(parsed, "command", None):
                    message += (f" ({setting.option} is not used by fpe {parsed.command}; it is used by "
                                f"{', '.join(setting.commands)})")
                    break
            self.error(message)
        return parsed



def _add_settings_flags(p: argparse.ArgumentParser, command: str) -> None:
    """The flags of ``command``, one per key of the settings schema (fpe.app.settings) that it uses."""
    from fpe.app.settings import GROUPS, SETTINGS, choices_for, keys_for

    groups: dict[str, Any] = {}
    for key in keys_for(command):
        s = SETTINGS[key]
        group = groups.get(s.group) or groups.setdefault(s.group, p.add_argument_group(GROUPS[s.group]))
        unit = f" ({s.unit})" if s.unit and s.unit != "1" else ""
        text = f"{s.help}{unit}; default {s.default_text()}" if s.type is not bool else s.help
        if s.type is bool:
            action = "store_false" if s.option.startswith("--no-") else "store_true"
            group.add_argument(s.option, dest=key, action=action, default=None, help=text)
        elif s.type is list:
            group.add_argument(s.option, dest=key, action="append", metavar=s.allowed, help=text)
        else:
            group.add_argument(s.option, dest=key, type=s.type, choices=choices_for(key, command), help=text)


_DESCRIPTIONS = {
    "mfpt": ("mean arrival time from the adjoint equation",
             "Mean arrival time (and higher moments) by one sparse adjoint solve per grid; three x-spacings give a "
             "Richardson-extrapolated value and an error estimate.", None),
    "arrival": ("arrival-time distribution (density, survival, CDF) by forward propagation", None, None),
    "steady": ("stationary channel statistics <y^2>, p(y) from the (y, phi) reduction", None, None),
    "mc": ("Langevin Monte Carlo of the delayed equations or a closure", None, None),
    "validate": ("every closure vs delayed Monte Carlo and vs Monte Carlo of its own model",
                 "For one parameter set: every applicable FPE closure (linear, self-consistent, coarse-grained; "
                 "true-orientation for photon nudging) and the delayed Monte Carlo, as a table of MFPT, relative "
                 "deviation from the delayed MC with its 95% CI and KS distance of the arrival-time distributions; "
                 "each FPE solve is also checked against Monte Carlo of its own Markov model (same reflecting wall "
                 "x_min).  --closure restricts the table to one closure.",
                 "exit codes: 0 success; 2 bad input; 3 numerical failure, or (with --strict) an FPE solve that "
                 "disagrees with Monte Carlo of its own Markov model by more than 4 standard errors"),
    "sweep": ("parameter grid of FPE solves / Monte Carlo from a TOML [sweep] table",
              "Runs every point of the grid in a TOML [sweep] table (lists or ranges {start, stop, num|step} over "
              "any key) through the same solvers as mfpt/arrival/mc and writes one tidy CSV (OUT/sweep.csv, one row "
              "per point).  Finished points are kept in OUT/points/, so rerunning the same command resumes a killed "
              "sweep.  Flags override the file.",
              "exit codes: 0 every point succeeded; 2 bad input (nothing run); 3 the table is complete but some "
              "points failed (see their error column)"),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``fpe`` command (the flags of the settings commands from the schema)."""
    parser = _Parser(prog="fpe", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"fpe-arrival {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    for command, (summary, description, epilog) in _DESCRIPTIONS.items():
        p = sub.add_parser(command, help=summary, description=description or summary, epilog=epilog)
        _add_settings_flags(p, command)

    p = sub.add_parser("demo", help="the paper's optical-trap case: every closure vs delayed Monte Carlo")
    p.add_argument("--beta", type=float, default=10.0, help="feedback strength (default 10)")
    p.add_argument("--L", dest="L", type=float, default=1000.0, help="distance to the target (default 1000)")
    p.add_argument("--n", type=int, default=2000, help="Monte Carlo particles (default 2000)")
    p.add_argument("--dt", type=float, default=0.02, help="Monte Carlo time step (default 0.02)")
    p.add_argument("--seed", type=int, default=1, help="root seed (default 1)")
    p.add_argument("--out", default="fpe-demo", help="output directory (default ./fpe-demo)")
    p.add_argument("--force", action="store_true", default=True, help=argparse.SUPPRESS)
    p.add_argument("--json", action="store_true", default=None, help="print the summary as JSON")

    p = sub.add_parser("figures", help="the paper's figures and the diagnostic figures (PDF, PNG, caption)",
                       description="Builds fig_<label>.pdf/.png/.md/.json in --out: the paper's et, 2et, 3et, 3d, "
                       "5et, 6et and arrival_densities, validity_map, grid_convergence, channel_width.  Monte Carlo "
                       "is checkpointed under OUT/checkpoints, so a rerun resumes.")
    p.add_argument("--only", help="comma-separated figure names (default: all)")
    p.add_argument("--quick", action="store_true", help="small ensembles and coarse grids (~2 minutes in total)")
    p.add_argument("--out", default="figures", help="output directory (default ./figures)")
    p.add_argument("--workers", type=int, help="worker processes per Monte Carlo ensemble (default: the number of "
                   "cores)")
    p.add_argument("--quiet", action="store_true", help="no progress bars on stderr")
    p.add_argument("--list", action="store_true", help="list the figures and exit")

    p = sub.add_parser("info", help="versions, defaults and where results go")
    p.add_argument("--json", action="store_true", default=None, help="print as JSON")
    return parser


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """The merged settings of ``args.command``: package defaults < ``--config`` file < flags."""
    from fpe.app.config import load_config, merge_settings
    from fpe.app.settings import keys_for

    flags = {k: getattr(args, k) for k in keys_for(args.command) if k != "config" and hasattr(args, k)}
    file_values = load_config(args.config, section=args.command) if getattr(args, "config", None) else {}
    return merge_settings(file_values, flags)


def _num(value: Any, spec: str = ".6g") -> str:
    """``value`` formatted with ``spec``; ``n/a`` for a missing (null) or non-finite number."""
    return "n/a" if value is None or value != value or value in (float("inf"), float("-inf")) else format(value, spec)


def _refuse_channel_coords(settings: dict[str, Any]) -> None:
    """mfpt/arrival need the target's axis: (y, phi) is the channel cross-section of ``fpe steady``."""
    from fpe.engine.errors import ParameterError

    if settings.get("coords") == "y,phi":
        raise ParameterError("--coords", "y,phi", "a reduction with the target's axis (x,phi, x,y,phi, x, x,y, x,u; "
                             "rho,chi for photon nudging)", "y,phi has no target: it is the channel of fpe steady")


def _check_out(settings: dict[str, Any]) -> None:
    """Refuse an unusable --out before any work (exit 2), not after the computation."""
    from fpe.app.output import check_output_dir

    check_output_dir(settings.get("out"), force=bool(settings.get("force")), keep=(settings.get("checkpoint"),))
    # The checkpoint folder is written from the first finished chunk on: the same place checks.
    check_output_dir(settings.get("checkpoint"), allow_existing=True, name="--checkpoint")


def _finish(args: argparse.Namespace, settings: dict[str, Any], summary: dict[str, Any], start: float,
            write: Callable[[Path], None] | None = None, table: str | None = None) -> int:
    """Write ``--out``, print the summary (table or JSON); exit 3 with one line if the result's status failed."""
    from fpe.app.config import json_dumps, provenance_record, write_record
    from fpe.app.output import listing, open_output_dir

    summary.setdefault("wall_s", time.perf_counter() - start)
    out = settings.get("out")
    if out is not None:
        keep = (settings.get("checkpoint"),)
        directory = open_output_dir(out, force=bool(settings.get("force")), keep=keep)
        before = set(listing(directory, keep))  # files no fpe command wrote (kept by --force)
        if write is not None:
            write(directory)
        record = provenance_record(args.command, settings, summary, wall_s=time.perf_counter() - start)
        # What this run wrote, so that a later --force removes exactly the files of fpe commands.
        record["files"] = sorted((set(listing(directory, keep)) - before) | {"provenance.json"})
        write_record(directory / "provenance.json", record)
        summary["out"] = str(directory)
    if settings.get("json"):
        print(json_dumps(summary))
    else:
        print(table if table is not None else "\n".join(f"{k}: {v}" for k, v in summary.items()
                                                         if not isinstance(v, (dict, list))))
        if out:
            print(f"results written to {summary['out']}/")
    if summary.get("status") not in (None, 0):
        reason = str(summary.get("message") or f"status {summary['status']}").splitlines()[0]
        print(f"fpe {args.command}: failed (exit {EXIT_NUMERICAL}): {reason}", file=sys.stderr)
        return EXIT_NUMERICAL
    return EXIT_OK


def _cmd_mfpt(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    settings = _settings(args)
    _check_out(settings)
    _refuse_channel_coords(settings)
    from fpe.app.commands import solve_mfpt

    result = solve_mfpt(settings, geometry=_geometry(settings))
    summary = result.to_dict()

    def write(directory: Path) -> None:
        result.result.save(directory / "mfpt")

    splitting = summary.get("splitting") or {}
    # With a second sink (an absorbing outer circle, extra targets) the mean is that of the exit time
    # through any sink; the capture probability says how many particles reach the target.
    label = "mean exit time" if len(splitting) > 1 else "mean arrival time"
    table = (f"{label} {_num(summary['mfpt'])} delta  (grid value {_num(summary['mfpt_grid'])}, "
             f"error estimate {_num(summary['grid_error_estimate'], '.2g')}")
    closure_error = summary.get("closure_error_estimate")
    if closure_error is not None:
        table += f", closure error estimate {_num(closure_error, '.2g')}"
    paper = summary.get("paper_formula")
    table += f"; paper formula {_num(paper)})" if paper is not None else ")"
    domain_error = summary.get("domain_error_estimate")
    if domain_error is not None and domain_error == domain_error:  # None/NaN: a bounded domain was asked for
        r_out = _num(summary["params"].get("outer_radius_used"))
        table += f"\nouter circle at R_out = {r_out}; open-plane error estimate {_num(domain_error, '.2g')}"
        mean = summary["mfpt"]  # None (JSON null) when the solve failed: _finish then exits 3
        if mean is not None and domain_error > 1e-3 * abs(mean):  # (x, y, phi) keeps its circle at 2L + 10 R_c
            print(f"fpe {args.command}: warning: the reflecting circle at R_out = {r_out} moves the mean by about "
                  f"{_num(domain_error, '.2g')} from the open plane (measured on rho,chi); use the default coords "
                  "rho,chi for the open plane", file=sys.stderr)
    table += _validity_line(args.command, summary.get("validity"))
    if len(splitting) > 1:
        shares = ", ".join(f"{k} {_num(v, '.4g')}" for k, v in splitting.items())
        table += f"\nsplitting (capture) probabilities: {shares}"
    return _finish(args, settings, summary, start, write, table)


def _validity_line(command: str, note: Any) -> str:
    """The result's validity note as a table line; on stderr too where the closure's error was not measured."""
    if not note:
        return ""
    if "outside the mapped range" in note:
        print(f"fpe {command}: warning: {note}", file=sys.stderr)
    return f"\n{note}"


def _cmd_arrival(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    settings = _settings(args)
    _check_out(settings)
    _refuse_channel_coords(settings)
    from fpe.app.commands import solve_arrival
    from fpe.app.settings import default

    geometry = _geometry(settings)
    if geometry is not None:
        from fpe.models.photon_nudging import photon_nudging_arrival

        options = {k: settings[k] for k in ("survival_tol", "t_max") if settings.get(k) is not None}
        dist = photon_nudging_arrival(_nudging_parameters(settings), coords="x,y,phi",
                                      resolution=settings.get("resolution") or "default", geometry=geometry,
                                      orientation=settings.get("orientation") or default("orientation", "arrival"),
                                      **options)
    else:
        dist = solve_arrival(settings)
    summary = dist.summary()
    summary.setdefault("validity", dist.diagnostics.get("validity"))

    def write(directory: Path) -> None:
        dist.to_csv(directory / "arrival.csv")
        dist.save(directory / "arrival")

    if dist.has_mean:
        table = (f"mean {dist.mean:.6g}, std {dist.std:.6g}, median {_num(dist.quantiles.get(0.5))}; "
                 f"survival at t_end={dist.t[-1]:.6g}: {dist.survival_end:.2e}; mass balance {dist.mass_balance:.1e}")
    else:
        table = (f"no mean: the distribution is not resolved by t_end = {dist.t[-1]:.6g} (survival "
                 f"{dist.survival_end:.3g}, arrived fraction {dist.arrived_fraction:.3g}); integral of S up to t_end "
                 f"{dist.mean_truncated:.6g} (a lower bound of the mean) -- raise --t-max")
    table += _validity_line(args.command, summary.get("validity"))
    return _finish(args, settings, summary, start, write, table)


def _cmd_steady(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    settings = _settings(args)
    _check_out(settings)
    from fpe.app.commands import solve_steady

    stats = solve_steady(settings)
    summary = stats.to_dict()

    def write(directory: Path) -> None:
        from fpe.engine.io import atomic_write_text

        lines = ["y,density"] + [f"{y:.10g},{d:.10g}" for y, d in zip(stats.y, stats.density_y, strict=True)]
        atomic_write_text(directory / "channel.csv", "\n".join(lines) + "\n")

    # An unconfined channel (mass piled up at the y-walls) never gets here: optical_trap_channel refuses it.
    table = (f"stationary <y^2> = {stats.mean_y2:.6g} sigma^2 (error estimate {stats.grid_error_estimate:.2g}, "
             f"mass in the outermost y-cells {stats.wall_mass:.1e})")
    return _finish(args, settings, summary, start, write, table)


def _cmd_mc(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    settings = _settings(args)
    _check_out(settings)
    from fpe.app.commands import run_monte_carlo

    geometry = _geometry(settings, mc=True)
    if geometry is not None:
        return _geometry_mc(args, settings, geometry, start)
    from langevin_check.kernels import use_backend
    from langevin_check.progress import progress_bars
    from langevin_check.runner import default_workers

    if settings.get("workers") is None:
        settings["workers"] = default_workers()
    with progress_bars(not (settings.get("json") or settings.get("quiet"))), \
            use_backend(settings.get("backend") or "auto"):
        result = run_monte_carlo(settings)
    summary = result.to_dict()

    def write(directory: Path) -> None:
        from fpe.engine.io import atomic_save_npz

        atomic_save_npz(directory / "arrival_times.npz", {"times": result.times})

    if result.status != 0:
        table = (f"no MFPT: {result.censored} of {result.n} particles still racing at t_max = {result.t_max:g}; "
                 f"restricted mean E[min(T, t_max)] {result.restricted_mean:.6g} +- {result.restricted_sem:.2g} "
                 "(a lower bound, not the MFPT) -- raise --t-max")
    else:
        table = (f"MFPT {summary['mfpt']} +- {summary['sem']} (n={summary['n']}, arrived "
                 f"{summary['arrived_fraction']}, clipped {summary['clipped_fraction']})")
    if result.censored and result.status == 0:
        table += (f"\nwarning: {result.censored} of {result.n} particles censored at t_max = {result.t_max:g}; the "
                  f"MFPT estimate: {result.mfpt_method}; restricted mean E[min(T, t_max)] {result.restricted_mean:.6g} "
                  f"+- {result.restricted_sem:.2g} -- raise --t-max for a direct estimate")
    return _finish(args, settings, summary, start, write, table)


def _geometry(settings: dict[str, Any], *, mc: bool = False) -> Any:
    """The shapes of --obstacle/--wall/--target, or None; refused outside photon nudging on x,y,phi."""
    from fpe.app.config import build_geometry
    from fpe.engine.errors import ParameterError

    geometry = build_geometry(settings)
    if geometry is None:
        return None
    if (settings.get("model") or "optical-trap") != "photon-nudging":
        raise ParameterError("--model", settings.get("model") or "optical-trap", "photon-nudging with shapes",
                             "--obstacle/--wall/--target need --model photon-nudging (--f0 0: a plain ABP)")
    if not mc and settings.get("coords") != "x,y,phi":
        raise ParameterError("--coords", settings.get("coords"), "x,y,phi with shapes",
                             "obstacles break the rotational symmetry of (rho, chi)")
    for key in ("phi0", "closure", "forward") if not mc else ("phi0",):
        if settings.get(key) not in (None, "generator"):
            raise ParameterError(key, settings[key], "not set with shapes",
                                 "the start heading is uniform; the forward solve is the generator's")
    return geometry


def _nudging_parameters(settings: dict[str, Any]) -> Any:
    from fpe.app.config import build_parameters

    return build_parameters(settings)


def _geometry_mc(args: argparse.Namespace, settings: dict[str, Any], geometry: Any, start: float) -> int:
    """``fpe mc`` among shapes: langevin_check.obstacles (sinks target, target2, ..., outer)."""
    from fpe.engine.errors import ParameterError
    from langevin_check.obstacles import simulate_geometry

    for key in ("dynamics", "workers", "checkpoint", "clip"):
        if settings.get(key) not in (None, "delayed", 1, "zero"):
            raise ParameterError(f"--{key}", settings[key], "not set with shapes",
                                 "the shapes' Monte Carlo runs serially, without checkpoints")
    result = simulate_geometry(_nudging_parameters(settings), geometry,
                               n=settings.get("n") if settings.get("n") is not None else 10_000,
                               dt=settings.get("dt") if settings.get("dt") is not None else 0.01,
                               seed=settings.get("seed") if settings.get("seed") is not None else 1,
                               orientation=settings.get("orientation") or "estimated", t_max=settings.get("t_max"))
    summary = result.to_dict()

    def write(directory: Path) -> None:
        from fpe.engine.io import atomic_save_npz

        atomic_save_npz(directory / "arrival_times.npz", {"times": result.arrival_times,
                                                          "sinks": result.sinks.astype("U")})

    split = ", ".join(f"{k} {v:.4f} +- {result.splitting_se[k]:.4f}" for k, v in result.splitting.items())
    table = f"mean exit time {_num(result.mfpt)} +- {_num(result.sem, '.2g')} (n={result.n}); splitting: {split}"
    if result.censored:
        table += (f"\nwarning: {result.censored} particles censored at t_max; the mean is "
                  f"{result.mfpt_method}; restricted mean {result.restricted_mean:.6g} +- {result.restricted_sem:.2g}")
    return _finish(args, settings, summary, start, write, table)


def _cmd_validate(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    settings = _settings(args)
    _check_out(settings)
    from fpe.app.validate import checked, format_table, run_validation, stderr_progress, write_tables
    from langevin_check.progress import progress_bars
    from langevin_check.runner import default_workers

    if settings.get("workers") is None:
        settings["workers"] = default_workers()
    quiet = bool(settings.get("quiet")) or bool(args.json)
    with progress_bars(not quiet):
        report = run_validation(settings, progress=stderr_progress(bool(settings.get("quiet"))))
    code = _finish(args, settings, report, start, lambda d: write_tables(d, report), format_table(report))
    if settings.get("strict") and report["alarms"]:
        print(f"fpe validate: --strict: {', '.join(report['alarms'])} disagree(s) with Monte Carlo of the same "
              f"Markov model by more than {report['alarm_z']:g} standard errors", file=sys.stderr)
        return EXIT_NUMERICAL
    if settings.get("strict") and code == EXIT_OK and not checked(report):
        print("fpe validate: --strict: no FPE solve could be checked against Monte Carlo of its own Markov model "
              "(every check n/a: too few arrivals?); raise --n or --t-max", file=sys.stderr)
        return EXIT_NUMERICAL
    return code


def _cmd_sweep(args: argparse.Namespace) -> int:
    from fpe.app.settings import sweep_keys
    from fpe.app.sweep import format_summary, run_sweep
    from fpe.app.sweep_grid import load_sweep_config

    flags = {k: getattr(args, k) for k in sweep_keys() if getattr(args, k, None) is not None}
    spec = load_sweep_config(args.config, overrides=flags, force=bool(args.force))
    try:
        summary = run_sweep(spec, command_settings={**flags, "config": args.config})
    except KeyboardInterrupt as exc:
        return _interrupted("sweep", exc, f"; finished points are kept in {spec.out}/points/ -- rerun the same "
                            "command to resume")
    return format_summary(summary, as_json=bool(args.json))


def _cmd_demo(args: argparse.Namespace) -> int:
    from fpe.app.demo import run_demo

    summary = run_demo(beta=args.beta, L=args.L, n=args.n, dt=args.dt, seed=args.seed, out=args.out)
    if args.json:
        from fpe.app.config import json_dumps

        print(json_dumps(summary))
    else:  # the progress went to stderr; the table is the command's output
        print(f"{'method':<18}{'MFPT':>12}  {'vs delayed MC':>14}  {'KS distance':>11}")
        for row in summary["methods"]:
            ks = row["ks_distance"]
            print(f"{row['method']:<18}{row['mfpt']:>12.6g}  {100 * row['rel_dev_from_delayed_mc']:>+13.1f}%  "
                  f"{'-' if ks != ks else format(ks, '.3f'):>11}")
        print(f"results written to {args.out}/")
    if not summary["success"]:
        print(f"fpe demo: {summary['message']}", file=sys.stderr)
        return EXIT_NUMERICAL
    return EXIT_OK


def _cmd_figures(args: argparse.Namespace) -> int:
    from fpe.app.figures import FIGURES, describe, run_figures

    if args.list:
        for name, text in describe().items():
            print(f"{name:18s} {text}")
        return EXIT_OK
    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only is not None else None
    if only == []:
        from fpe.engine.errors import ParameterError

        raise ParameterError("--only", args.only, "comma-separated figure names", "fpe figures --list names them")
    command = "fpe " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["figures"] else None
    from langevin_check.progress import progress_bars
    from langevin_check.runner import default_workers

    workers = default_workers() if args.workers is None else args.workers
    with progress_bars(not args.quiet):
        run_figures(args.out, only=only or list(FIGURES), quick=args.quick, workers=workers, command=command)
    return EXIT_OK


def _cmd_info(args: argparse.Namespace) -> int:
    from fpe.app.config import json_dumps
    from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters

    info = {"version": __version__, "python": sys.version.split()[0],
            "defaults": {"optical-trap": OpticalTrapParameters().to_dict(),
                         "photon-nudging": PhotonNudgingParameters().to_dict()},
            "results": "written only where --out DIR says (atomically, with provenance.json); "
                       "fpe demo writes ./fpe-demo/",
            "exit_codes": {"0": "success", "2": "bad input", "3": "numerical failure",
                           "130": "interrupted (Ctrl-C, SIGINT)", "143": "terminated (SIGTERM)"}}
    try:
        import numpy
        import scipy

        info["numpy"], info["scipy"] = numpy.__version__, scipy.__version__
    except ImportError:  # pragma: no cover - both are hard dependencies
        pass
    if args.json:
        print(json_dumps(info))
    else:
        print(f"fpe-arrival {__version__} (python {info['python']}, numpy {info.get('numpy')}, "
              f"scipy {info.get('scipy')})")
        for model, values in info["defaults"].items():
            print(f"{model} defaults: " + ", ".join(f"{k}={v}" for k, v in values.items() if k != "model"))
        print(f"results: {info['results']}")
        print("exit codes: " + ", ".join(f"{code} {text}" for code, text in info["exit_codes"].items()))
    return EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "mfpt": _cmd_mfpt, "arrival": _cmd_arrival, "steady": _cmd_steady, "mc": _cmd_mc,
    "demo": _cmd_demo, "info": _cmd_info, "validate": _cmd_validate, "sweep": _cmd_sweep,
    "figures": _cmd_figures,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fpe`` command; returns the exit code."""
    from fpe.engine.errors import NumericalError, ParameterError

    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt as exc:  # Ctrl-C while the settings schema loads (its imports): one line too
        return _interrupted(next((a for a in (sys.argv[1:] if argv is None else argv) if a in COMMANDS), ""), exc)
    # SIGTERM unwinds like Ctrl-C (worker pools are shut down, one line, exit 143); only the main
    # thread may install a handler, and the previous one is restored for in-process callers.
    previous = (signal.signal(signal.SIGTERM, _raise_terminated)
                if threading.current_thread() is threading.main_thread() else None)
    try:
        return COMMANDS[args.command](args)
    except ParameterError as exc:
        print(f"fpe {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NumericalError as exc:
        print(f"fpe {args.command}: numerical failure ({type(exc).__name__}): {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    except KeyboardInterrupt as exc:
        checkpoint = getattr(args, "checkpoint", None)
        hint = (f"; finished chunks are kept in {checkpoint}/ -- rerun the same command to resume"
                if checkpoint else "")
        return _interrupted(args.command, exc, hint)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
