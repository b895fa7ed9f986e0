"""Run configuration for the ``fpe`` command: TOML files, flag merging, parameter objects, output folders.

Precedence: package defaults < ``--config`` file < command-line flags.  A TOML
file holds the keys at top level or in a table named after the subcommand
(``[mfpt]``, ``[mc]``, ...); an unknown key is an error naming the key and the
nearest valid one.  The keys, their types and choices come from the settings
schema :mod:`fpe.app.settings`.
"""

from __future__ import annotations

import platform
import sys
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from fpe import __version__
from fpe.app.settings import MODELS, SETTINGS, choices_for, default, keys_for
from fpe.engine.checks import nearest_name, require_choice
from fpe.engine.errors import ParameterError
from fpe.engine.geometry import Disk, Geometry, Target, Wall
from fpe.engine.io import atomic_write_json
from fpe.engine.io import json_dumps as _strict_json_dumps
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

__all__ = [
    "GEOMETRY_KEYS",
    "build_geometry",
    "build_parameters",
    "check_value",
    "load_config",
    "merge_settings",
    "provenance_record",
    "read_toml",
    "validate_keys",
    "write_record",
]

#: Shapes in the (x, y) plane (photon nudging on x,y,phi and its Monte Carlo): lists of "X,Y,R" / "X,Y,NX,NY".
GEOMETRY_KEYS = tuple(k for k, s in SETTINGS.items() if s.group == "geometry")


def check_value(key: str, value: Any, *, command: str | None = None) -> Any:
    """``value`` converted to the schema type of ``key`` (float keys accept ints, int keys integral floats).

    A string key with choices must be one of them (those of ``command`` when given).
    Raises :class:`~fpe.engine.errors.ParameterError` naming the key.
    """
    expected = SETTINGS[key].type
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, expected) or (expected is not bool and isinstance(value, bool)):
        raise ParameterError(key, value, f"a {expected.__name__}", "check the TOML value's type")
    choices = choices_for(key, command) if command else SETTINGS[key].choices
    if choices is not None:
        require_choice(key, value, choices)
    return value


def validate_keys(values: Mapping[str, Any], allowed: Iterable[str], *, source: str,
                  command: str | None = None) -> dict[str, Any]:
    """Type-check ``values`` and refuse keys outside ``allowed`` (naming the nearest valid key)."""
    allowed = tuple(allowed)
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in allowed:
            near = nearest_name(key, allowed)
            users = SETTINGS[key].commands if key in SETTINGS else ()
            hint = (f"{key!r} is not used by fpe {command} (used by: {', '.join(users)})" if users and command
                    else f"did you mean {near!r}?" if near else "remove it")
            raise ParameterError(f"{source} key", key, "one of " + ", ".join(sorted(allowed)), hint)
        out[key] = check_value(key, value, command=command)
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is a ParameterError naming ``--config``."""
    path = Path(path)
    if path.is_dir():
        raise ParameterError("--config", str(path), "a TOML file", "it is a directory")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParameterError("--config", str(path), "an existing TOML file") from None
    except UnicodeDecodeError as exc:
        raise ParameterError("--config", str(path), "a UTF-8 text file (TOML)",
                             f"byte {exc.start} is not UTF-8: is it a binary file?") from None
    except OSError as exc:
        raise ParameterError("--config", str(path), "a readable TOML file", exc.strerror or str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--config", str(path), "valid TOML", str(exc)) from None


def section_values(data: Mapping[str, Any], section: str) -> dict[str, Any]:
    """The top-level keys of a parsed TOML file merged with its table ``[section]``.

    Other tables (``[mc]`` in a file read by ``fpe mfpt``) are skipped when
    ``[section]`` exists and refused when it does not; a key set both at top
    level and in ``[section]`` is refused (one of them would be ignored).
    """
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    if section in data and isinstance(data[section], dict):
        table = data[section]
        for key in table:
            if key in top:
                raise ParameterError("config key", key, f"set once: at top level or in [{section}]",
                                     f"it is set in both (top level {top[key]!r}, [{section}] {table[key]!r})")
        return {**top, **table}
    tables = [k for k, v in data.items() if isinstance(v, dict)]
    if tables:
        raise ParameterError("--config table", tables[0], f"[{section}] or top-level keys")
    return top


def load_config(path: str | Path, *, section: str, allowed: Iterable[str] | None = None) -> dict[str, Any]:
    """Read a TOML run configuration, returning the validated keys of ``section`` (or top level).

    ``allowed`` defaults to the schema keys of the command ``section``.
    """
    allowed = keys_for(section, toml=True) if allowed is None else allowed
    return validate_keys(section_values(read_toml(path), section), allowed, source="config", command=section)


def merge_settings(file_values: Mapping[str, Any], flag_values: Mapping[str, Any]) -> dict[str, Any]:
    """File values overridden by every flag that was given (flags left at None do not override)."""
    merged = dict(file_values)
    merged.update({k: v for k, v in flag_values.items() if v is not None})
    return merged


def build_parameters(settings: Mapping[str, Any]) -> Any:
    """The validated parameter object of ``settings['model']`` (defaults from the dataclass).

    Every schema key with a dataclass field of that model is passed (``alpha0``
    as the field ``alpha0_deg``); the others are not model parameters.
    """
    model = require_choice("model", settings.get("model") or default("model"), MODELS)
    classes = {"optical-trap": OpticalTrapParameters, "photon-nudging": PhotonNudgingParameters,
               "free-abp": FreeABPParameters}
    kwargs = {SETTINGS[k].field: v for k, v in settings.items()
              if v is not None and k in SETTINGS and SETTINGS[k].field and model in SETTINGS[k].models}
    return classes[model](**kwargs)


def _numbers(key: str, text: Any, count: int, example: str) -> tuple[float, ...]:
    parts = text.split(",") if isinstance(text, str) else text
    try:
        values = tuple(float(v) for v in parts)
    except (TypeError, ValueError):
        values = ()
    if len(values) != count:
        form = "X,Y,R" if count == 3 else "X,Y,NX,NY"
        raise ParameterError(f"--{key}", text, f"{form} ({count} numbers, sigma)", f"e.g. --{key} {example}")
    return values


def build_geometry(settings: Mapping[str, Any]) -> Any:
    """The :class:`fpe.engine.geometry.Geometry` of the ``obstacle``/``wall``/``target`` settings (None if none).

    ``obstacle`` and ``target`` entries are "X,Y,R" (reflecting disks, extra
    absorbing disks labelled target2, target3, ... in order), ``wall``
    entries "X,Y,NX,NY" (the side the normal points to is solid).
    """
    given = {k: settings.get(k) or [] for k in GEOMETRY_KEYS}
    if not any(given.values()):
        return None
    obstacles = [Disk(*_numbers("obstacle", v, 3, "5,0,2")) for v in given["obstacle"]]
    obstacles += [Wall(*_numbers("wall", v, 4, "0,5,0,1")) for v in given["wall"]]
    targets = [Target(*_numbers("target", v, 3, "5,6,1"), label=f"target{i}")
               for i, v in enumerate(given["target"], start=2)]
    return Geometry(tuple(obstacles), tuple(targets))


def _versions() -> dict[str, str]:
    versions = {"fpe-arrival": __version__, "python": platform.python_version()}
    for name in ("numpy", "scipy", "matplotlib", "findiff", "tqdm"):
        module = sys.modules.get(name)
        if module is not None:
            versions[name] = getattr(module, "__version__", "?")
    return versions


def provenance_record(command: str, settings: Mapping[str, Any], summary: Mapping[str, Any],
                      *, wall_s: float) -> dict[str, Any]:
    """The JSON provenance written next to every result: inputs, outputs, versions, command line."""
    return {"command": command, "argv": sys.argv, "settings": dict(settings), "summary": dict(summary),
            "versions": _versions(), "wall_s": wall_s}


def write_record(path: Path, record: Mapping[str, Any]) -> Path:
    """Write a provenance record atomically."""
    return atomic_write_json(path, record)


def json_dumps(payload: Any) -> str:
    """Compact JSON for ``--json`` output: :func:`fpe.engine.io.json_dumps` (non-finite floats become null)."""
    return _strict_json_dumps(payload)
