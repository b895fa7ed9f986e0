"""The one settings schema of the ``fpe`` command: every key, its type, unit, range, default and owners.

Every flag of ``fpe mfpt|arrival|steady|mc|validate|sweep``, every TOML key,
every sweep axis and the key table of ``docs/cli.md`` is generated from
:data:`SETTINGS`.  The physical keys (``beta``, ``L``, ``alpha0``, ...) are read
from the field metadata of the parameter dataclasses in
:mod:`fpe.models.parameters` (unit, help, admissible range, per-model default),
so a new parameter field is a new flag, TOML key and sweep axis at once; the
solver and run options (``closure``, ``n``, ``scheduler``, ...) are listed
here.

Each key names its *owners*: the commands that use it (a key given to a
command that does not use it is refused, exit code 2, instead of being
ignored) and the models that use it (a key of another model is refused the
same way, see :func:`check_models`).

Regenerate the table in ``docs/cli.md`` with ``python -m fpe.app.settings --write-docs docs/cli.md``.

This module imports only the standard library at top level (the parameter
dataclasses are read on first use), so spawned sweep workers can pin their
BLAS threads before numpy loads.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "COMMANDS",
    "MAX_SWEEP_POINTS",
    "MODELS",
    "SETTINGS",
    "Setting",
    "check_commands",
    "check_models",
    "choices_for",
    "default",
    "keys_for",
    "markdown_table",
    "sweep_keys",
]

#: The subcommands whose options come from the schema (demo, figures and info have their own few flags).
COMMANDS = ("mfpt", "arrival", "steady", "mc", "validate", "sweep")
#: The sweep kinds: what one grid point computes, with the single command of the same name.
KINDS = ("mfpt", "arrival", "mc")
MODELS = ("optical-trap", "photon-nudging", "free-abp")
#: Largest sweep grid (points) accepted; a larger grid is refused before it is built.
MAX_SWEEP_POINTS = 100_000

FPE = ("mfpt", "arrival", "steady", "validate", "sweep")
ALL = COMMANDS

#: Argument groups of ``--help``, in order.
GROUPS = {
    "model": "model (defaults: the paper's parameters)",
    "solver": "Fokker-Planck solver",
    "geometry": "geometry (photon nudging, --coords x,y,phi; start (0, 0), target (L, 0))",
    "mc": "Monte Carlo",
    "sweep": "sweep",
    "output": "input/output",
}


@dataclass(frozen=True)
class Setting:
    """One settings key: a flag, a TOML key and (if ``sweep``) a sweep axis.

    Attributes
    ----------
    key : str
        TOML key and ``argparse`` destination (``tau_r``); the flag is ``--tau-r``.
    type : type
        ``float`` (accepts integers), ``int`` (accepts integral floats), ``str``, ``bool`` or ``list``.
    help : str
        One line for ``--help`` and the docs.
    unit : str
        Unit of the value (lengths sigma, times delta), "" for none.
    allowed : str
        The admissible values as text (range or choices).
    default : Any
        The default, or a mapping {model or command: default} when it depends on them, or None (unset).
    commands : tuple of str
        The commands that use the key (the ``sweep`` command included when it may appear in a sweep).
    models : tuple of str
        The models that use it.
    choices : tuple of str or None
        The admissible strings, checked when the value is read.
    sweep : {"axis", "scalar", None}
        In a ``[sweep]`` table: may be a list/range (``axis``), only one value (``scalar``), or absent.
    group : str
        Argument group of ``--help`` (a key of :data:`GROUPS`).
    field : str or None
        The parameter-dataclass field behind the key (``alpha0_deg`` for ``alpha0``; None: not a model parameter).
    flag : str or None
        The flag when it is not ``--`` + key with ``-`` for ``_`` (``--no-extrapolate``).
    toml : bool
        Whether the key may be set in a TOML file (``config`` itself may not).
    default_note : str
        The default as text when it is decided later (``workers``: the number of cores).
    """

    key: str
    type: type
    help: str
    unit: str = ""
    allowed: str = ""
    default: Any = None
    commands: tuple[str, ...] = ALL
    models: tuple[str, ...] = MODELS
    choices: tuple[str, ...] | None = None
    sweep: str | None = "axis"
    group: str = "model"
    field: str | None = None
    flag: str | None = None
    toml: bool = True
    default_note: str = ""

    @property
    def option(self) -> str:
        """The command-line flag."""
        return self.flag or "--" + self.key.replace("_", "-")

    def default_for(self, context: str | None = None) -> Any:
        """The default in ``context`` (a model or a command name), or None."""
        if isinstance(self.default, Mapping):
            return self.default.get(context)
        return self.default

    def default_text(self) -> str:
        """The default as text for ``--help`` and the docs."""
        if self.default_note:
            return self.default_note
        if isinstance(self.default, Mapping):
            return "; ".join(f"{_show(v)} ({k})" for k, v in self.default.items())
        return "unset" if self.default is None else _show(self.default)


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return "unset" if value is None else str(value)


# --------------------------------------------------------------------------- the keys

_MODEL_CHOICE = Setting(
    "model", str, "physical model (free-abp only for mc: it has no target)", allowed="optical-trap, photon-nudging, "
    "free-abp", default="optical-trap", choices=MODELS)

# Solver, Monte Carlo, sweep and output keys (the physical keys come from the parameter dataclasses).
_OPTION_SETTINGS: tuple[Setting, ...] = (
    Setting("closure", str, "Markov closure of the delayed model: self-consistent (eq. sc), linear (eq. fl), "
            "coarse-grained, or delayed (one memory state for the window displacement plus the first-order "
            "window-shape correction, D_T = 0, with a closure error estimate); in validate: restrict the table "
            "to this closure (unset: every closure)",
            allowed="self-consistent, linear, coarse-grained, delayed", default="self-consistent",
            commands=FPE, models=("optical-trap",),
            choices=("self-consistent", "linear", "coarse-grained", "delayed")),
    Setting("coords", str, "reduction of the state space", allowed="x,phi | x,y,phi | y,phi | x | x,y | x,u | "
            "rho,chi", default={"photon-nudging": "rho,chi", "steady": "y,phi"},
            default_note="trap: x,phi (2d), x,u (3d), x (coarse-grained); nudging: rho,chi; steady: y,phi",
            commands=FPE, models=("optical-trap", "photon-nudging")),
    Setting("resolution", str, "grid preset", allowed="coarse, default, fine", default="default", commands=FPE,
            models=("optical-trap", "photon-nudging"), choices=("coarse", "default", "fine")),
    Setting("phi0", float, "fixed start orientation", unit="rad", allowed="real", default_note="uniform",
            commands=("mfpt", "arrival", "mc", "validate", "sweep"), models=("optical-trap", "free-abp")),
    Setting("extrapolate", bool, "three-grid Richardson extrapolation in dx (--no-extrapolate: finest grid only)",
            allowed="true, false", default=True, commands=("mfpt", "sweep"), models=("optical-trap", "photon-nudging"),
            group="solver", flag="--no-extrapolate"),
    Setting("plane_transport", str, "photon nudging on x,y,phi: (x, y) transport by face fluxes, by lattice "
            "jumps with little crosswind diffusion (D_T = 0 only), or by rays (headings on the 32 lattice "
            "directions, no crosswind diffusion; D_T = 0, absorbing outer circle, no obstacles); auto: rays "
            "where they apply, lattice with obstacles or D_T = 0, faces otherwise",
            allowed="auto, faces, lattice, rays", default="auto", commands=("mfpt", "sweep"),
            choices=("auto", "faces", "lattice", "rays"), models=("optical-trap", "photon-nudging"), group="solver"),
    Setting("survival_tol", float, "stop the forward propagation when S(t) < this", allowed="(0, 1)",
            default=1e-6, commands=("arrival", "sweep"), models=("optical-trap", "photon-nudging"), group="solver"),
    Setting("forward", str, "optical trap: adaptive BDF2 on the generator, or the semi-Lagrangian split solver "
            "that keeps the D_T = 0 arrival front sharp", allowed="generator, split", default="generator",
            commands=("arrival", "sweep"), models=("optical-trap", "photon-nudging"),
            choices=("generator", "split"), group="solver"),
    Setting("t_max", float, "latest time (arrival) / Monte Carlo censoring time", unit="delta", allowed="> 0",
            commands=("arrival", "mc", "validate", "sweep"), group="solver"),
    Setting("obstacle", list, "reflecting disk X,Y,R (repeatable)", unit="sigma", allowed="X,Y,R",
            commands=("mfpt", "arrival", "mc"), models=("photon-nudging",), sweep=None, group="geometry"),
    Setting("wall", list, "reflecting straight wall X,Y,NX,NY through (X, Y); the side of the normal is solid "
            "(repeatable; two make a channel)", unit="sigma", allowed="X,Y,NX,NY",
            commands=("mfpt", "arrival", "mc"), models=("photon-nudging",), sweep=None, group="geometry"),
    Setting("target", list, "extra absorbing disk X,Y,R, sinks target2, target3, ... (repeatable)", unit="sigma",
            allowed="X,Y,R", commands=("mfpt", "arrival", "mc"), models=("photon-nudging",), sweep=None,
            group="geometry"),
    Setting("dynamics", str, "equations integrated by the Monte Carlo: the delayed equations or the Markov "
            "model of a closure (small-delay: the old name of linear)", default="delayed",
            allowed="delayed, linear, self-consistent, coarse-grained, small-delay", commands=("mc", "sweep"),
            models=("optical-trap", "photon-nudging"),
            choices=("delayed", "linear", "self-consistent", "coarse-grained", "small-delay"), group="mc"),
    Setting("orientation", str, "nudging heading read by the controller: estimated (the paper's delayed estimate "
            "r(t) - r(t - delta); the Monte Carlo integrates it, the FPE solves its lag-averaged closure, D_T = 0 "
            "and no obstacles, plus one true-orientation solve for its closure error estimate) or true",
            default={"mfpt": "true", "arrival": "true", "mc": "estimated"},
            default_note="true (mfpt, arrival and a sweep's FPE kinds); estimated (mc and a sweep's Monte Carlo)",
            allowed="estimated, true", commands=("mfpt", "arrival", "mc", "sweep"), models=("photon-nudging",),
            choices=("estimated", "true"), group="model"),
    Setting("reflecting_wall", bool, "run the trap's Monte Carlo without the reflecting wall at x_min (as the paper's "
            "simulations; the FPE always has its wall)", allowed="true, false", default=True,
            commands=("mc", "sweep"), models=("optical-trap",), group="mc", flag="--no-wall"),
    Setting("clip", str, "negative intensity: clip at 0 or raise", allowed="zero, raise", default="zero",
            commands=("mc", "validate", "sweep"), choices=("zero", "raise"), group="mc"),
    Setting("n", int, "number of particles (per ensemble)", allowed=">= 1",
            default={"mc": 10_000, "validate": 2000, "sweep": 10_000}, commands=("mc", "validate", "sweep"),
            group="mc"),
    Setting("dt", float, "time step; delay/dt must be an integer for history dynamics", unit="delta",
            allowed="> 0", default={"mc": 0.01, "validate": 0.02, "sweep": 0.01},
            commands=("mc", "validate", "sweep"), group="mc"),
    Setting("seed", int, "root random seed (sweep: point i uses SeedSequence(seed, spawn_key=(i,)))",
            allowed=">= 0", default=1, commands=("mc", "validate", "sweep"), sweep="scalar", group="mc"),
    Setting("workers", int, "worker processes per ensemble (results do not depend on it)", allowed=">= 1",
            default_note="the number of cores", commands=("mc", "validate"), sweep=None, group="mc"),
    Setting("backend", str, "Monte Carlo time loop: compiled numba kernels when installed (auto), numpy, "
            "or numba", allowed="auto, numpy, numba", default="auto", commands=("mc",),
            choices=("auto", "numpy", "numba"), sweep=None, group="mc"),
    Setting("checkpoint", str, "directory for resumable per-chunk files", allowed="a directory path",
            commands=("mc",), sweep=None, group="mc"),
    Setting("strict", bool, "exit 3 if an FPE solve disagrees with Monte Carlo of its own Markov model by more "
            "than 4 standard errors", allowed="true, false", default=False, commands=("validate",), sweep=None,
            group="mc"),
    Setting("kind", str, "what each sweep point computes (may be a list)", allowed="mfpt, arrival, mc",
            default="mfpt", commands=("sweep",), choices=KINDS, group="sweep"),
    Setting("scheduler", str, "pool (pool:N workers), serial, local:N (dask LocalCluster) or a dask scheduler "
            "address tcp://HOST:PORT", allowed="pool, pool:N, serial, local:N, tcp://HOST:PORT", default="pool",
            commands=("sweep",), sweep="scalar", group="sweep"),
    Setting("quiet", bool, "no progress output on stderr", allowed="true, false", default=False,
            commands=("mc", "validate", "sweep"), sweep="scalar", group="output"),
    Setting("config", str, "TOML file with any of these settings (flags override it)", allowed="a TOML file",
            sweep=None, group="output", toml=False),
    Setting("json", bool, "print the summary as one JSON object", allowed="true, false", default=False,
            sweep=None, group="output"),
    Setting("out", str, "directory for results and the JSON provenance record (required by sweep)",
            allowed="a new or empty directory (or one fpe wrote, with --force); checked before any work",
            sweep="scalar", group="output"),
    Setting("force", bool, "reuse a non-empty --out: remove what earlier fpe commands wrote there, keep other files",
            allowed="true, false", default=False, sweep=None,
            group="output"),
)

#: Trap parameters the steady channel (y, phi) does not use: refused there instead of ignored.
_NOT_IN_STEADY = ("L", "x_min")
#: Option keys listed before the dataclass fields (in --help and the docs table).
_SELECTORS = ("closure", "coords", "resolution", "phi0")


def _parameter_settings() -> list[Setting]:
    """The physical keys, one per parameter-dataclass field (merged over the models that have it)."""
    import dataclasses

    # Read on first use: fpe.models imports numpy (see the module docstring).
    from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

    classes = {"optical-trap": OpticalTrapParameters, "photon-nudging": PhotonNudgingParameters,
               "free-abp": FreeABPParameters}
    found: dict[str, dict[str, Any]] = {}
    for model, cls in classes.items():
        for f in dataclasses.fields(cls):
            meta = f.metadata
            key = meta.get("key", f.name)
            entry = found.setdefault(key, {"meta": meta, "field": f.name, "models": [], "defaults": {}})
            entry["models"].append(model)
            entry["defaults"][model] = f.default
    out = []
    for key, entry in found.items():
        meta, models, defaults = entry["meta"], tuple(entry["models"]), entry["defaults"]
        if key == "rotation":  # photon nudging has the field but only its "2d" value
            models = ("optical-trap", "free-abp")
            defaults = {m: defaults[m] for m in models}
        values = set(map(repr, defaults.values()))
        default = next(iter(defaults.values())) if len(values) == 1 else dict(defaults)
        in_steady = "optical-trap" in models and key not in _NOT_IN_STEADY
        commands = tuple(c for c in COMMANDS if c != "steady" or in_steady)
        # The dataclass fields are floats (or None) unless they have choices (strings).
        kind = str if meta.get("choices") else float
        out.append(Setting(key, kind, meta["help"], unit=meta["unit"], allowed=meta["allowed"], default=default,
                           commands=commands, models=models, choices=meta.get("choices"),
                           field=entry["field"]))
    return out


@functools.cache
def _schema() -> dict[str, Setting]:
    """model, rotation, the FPE selectors and phi0, the dataclass fields, then the options."""
    physical = {s.key: s for s in _parameter_settings()}
    selectors = [s for s in _OPTION_SETTINGS if s.key in _SELECTORS]
    options = [s for s in _OPTION_SETTINGS if s.key not in _SELECTORS]
    keys = [_MODEL_CHOICE, physical.pop("rotation"), *selectors, *physical.values(), *options]
    return {s.key: s for s in keys}


class _Schema(Mapping[str, Setting]):
    """Read-only mapping key -> :class:`Setting`, built on first use."""

    def __getitem__(self, key: str) -> Setting:
        return _schema()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(_schema())

    def __len__(self) -> int:
        return len(_schema())


#: Every settings key, in the order of ``--help`` and the docs table.
SETTINGS: Mapping[str, Setting] = _Schema()


def keys_for(command: str, *, toml: bool = False) -> tuple[str, ...]:
    """The keys ``command`` uses (only those a TOML file may set when ``toml``)."""
    return tuple(k for k, s in SETTINGS.items() if command in s.commands and (s.toml or not toml))


def sweep_keys(*, scalar: bool | None = None) -> tuple[str, ...]:
    """Keys of a ``[sweep]`` table (``scalar=True``: those that take one value only, ``False``: the axes)."""
    return tuple(k for k, s in SETTINGS.items()
                 if s.sweep is not None and (scalar is None or (s.sweep == "scalar") == scalar))


def choices_for(key: str, command: str) -> tuple[str, ...] | None:
    """The admissible strings of ``key`` in ``command`` (the free ABP has no target: ``mc`` only)."""
    choices = SETTINGS[key].choices
    if key == "model" and command != "mc" and choices is not None:
        return tuple(c for c in choices if c != "free-abp")
    return choices


def default(key: str, context: str | None = None) -> Any:
    """The default of ``key`` in ``context`` (a model or a command name)."""
    return SETTINGS[key].default_for(context)


def check_models(model: str, settings: Mapping[str, Any]) -> None:
    """Refuse a key of another model (it would be silently ignored), naming the models that use it.

    Raises :class:`~fpe.engine.errors.ParameterError` (exit code 2).
    """
    from fpe.engine.errors import ParameterError

    for key, value in settings.items():
        setting = SETTINGS.get(key)
        if value is None or setting is None or model in setting.models or value == []:
            continue
        owners = " or ".join(setting.models)
        raise ParameterError(key, value, f"only with --model {owners}", f"--model {model} does not use it; remove it")


def check_commands(command: str, settings: Mapping[str, Any], *, kinds: Iterable[str] = ()) -> None:
    """Refuse a key that ``command`` (or, for a sweep, every one of its ``kinds``) does not use."""
    from fpe.engine.errors import ParameterError

    kinds = tuple(kinds)
    for key, value in settings.items():
        setting = SETTINGS.get(key)
        if value is None or setting is None:
            continue
        if command not in setting.commands:
            users = ", ".join(c for c in setting.commands)
            raise ParameterError(key, value, f"not used by fpe {command} (used by: {users})", "remove it")
        if kinds and key in sweep_keys(scalar=False) and key not in ("kind", "model") and not any(
                k in setting.commands for k in kinds):
            users = ", ".join(c for c in setting.commands if c in KINDS)
            raise ParameterError(key, value, f"not used by a sweep of kind {' / '.join(kinds)} (used by kind "
                                 f"{users})", "remove it, or add that kind")


# --------------------------------------------------------------------------- docs

TABLE_START = "<!-- settings-table: generated by `python -m fpe.app.settings --write-docs docs/cli.md` -->"
TABLE_END = "<!-- end of settings-table -->"

_SHORT = {"optical-trap": "trap", "photon-nudging": "nudging", "free-abp": "free ABP"}


def markdown_table() -> str:
    """The key table of ``docs/cli.md`` (between :data:`TABLE_START` and :data:`TABLE_END`)."""

    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    rows = ["| key | flag | type | unit | allowed | default | commands | models | meaning |",
            "|-----|------|------|------|---------|---------|----------|--------|---------|"]
    for s in SETTINGS.values():
        models = "all" if set(s.models) == set(MODELS) else ", ".join(_SHORT[m] for m in s.models)
        commands = "all" if s.commands == ALL else ", ".join(s.commands)
        sweep = {"axis": "", "scalar": " (sweep: one value)", None: ""}[s.sweep]
        rows.append(f"| `{s.key}` | `{s.option}` | {s.type.__name__} | {cell(s.unit) or '-'} | {cell(s.allowed)} | "
                    f"{cell(s.default_text())} | {commands}{sweep} | {models} | {cell(s.help)} |")
    return "\n".join(rows)


def replace_table(text: str) -> str:
    """``text`` (the contents of docs/cli.md) with its generated block replaced by :func:`markdown_table`."""
    head, start, rest = text.partition(TABLE_START)
    _, end, tail = rest.partition(TABLE_END)
    if not start or not end:
        raise ValueError("the docs file has no settings-table markers")
    return f"{head}{TABLE_START}\n\n{markdown_table()}\n\n{TABLE_END}{tail}"


def main(argv: list[str] | None = None) -> int:
    """``python -m fpe.app.settings [--write-docs FILE]``: print (or write into FILE) the key table."""
    from pathlib import Path

    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--write-docs"] and len(argv) == 2:
        path = Path(argv[1])
        path.write_text(replace_table(path.read_text(encoding="utf-8")), encoding="utf-8")
        return 0
    print(markdown_table())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
