"""Run configuration for the ``fpe`` command: TOML files, flag merging, parameter objects, output folders.

Precedence: package defaults < ``--config`` file < command-line flags.  A TOML
file holds the keys at top level or in a table named after the subcommand
(``[mfpt]``, ``[mc]``, ...); an unknown key is an error naming the key and the
nearest valid one.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from fpe import __version__
from fpe.engine.checks import nearest_name, require_choice
from fpe.engine.errors import ParameterError
from fpe.engine.io import atomic_write_json

__all__ = [
    "GEOMETRY_KEYS",
    "KEY_TYPES",
    "MC_KEYS",
    "MODEL_KEYS",
    "OUTPUT_KEYS",
    "build_geometry",
    "build_parameters",
    "load_config",
    "merge_settings",
    "prepare_output_dir",
    "provenance_record",
    "read_toml",
    "write_record",
]

MODELS = ("optical-trap", "photon-nudging", "free-abp")

#: Expected Python type of every configuration key (float keys accept ints).
KEY_TYPES: dict[str, type | tuple[type, ...]] = {
    "model": str, "rotation": str, "closure": str, "coords": str, "resolution": str,
    "beta": float, "v0": float, "eta0": float, "tau_r": float, "delay": float, "d_trans": float,
    "L": float, "x_min": float, "f0": float, "alpha0": float, "capture_radius": float,
    "outer_radius": float, "outer_boundary": str, "phi0": float,
    "dynamics": str, "orientation": str, "clip": str, "n": int, "dt": float, "seed": int,
    "t_max": float, "workers": int, "checkpoint": str,
    "out": str, "force": bool, "json": bool, "quiet": bool, "survival_tol": float, "forward": str,
    "extrapolate": bool, "strict": bool, "scheduler": str, "kind": str, "plane_transport": str,
    "obstacle": list, "wall": list, "target": list,
}
#: Shapes in the (x, y) plane (photon nudging on x,y,phi and its Monte Carlo): lists of "X,Y,R" / "X,Y,NX,NY".
GEOMETRY_KEYS = ("obstacle", "wall", "target")
MODEL_KEYS = ("model", "rotation", "closure", "coords", "resolution", "beta", "v0", "eta0", "tau_r",
              "delay", "d_trans", "L", "x_min", "f0", "alpha0", "capture_radius", "outer_radius",
              "outer_boundary", "phi0")
MC_KEYS = ("dynamics", "orientation", "clip", "n", "dt", "seed", "t_max", "workers", "checkpoint")
OUTPUT_KEYS = ("out", "force", "json", "quiet")


def _check_type(key: str, value: Any) -> Any:
    expected = KEY_TYPES[key]
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, expected) or (expected is not bool and isinstance(value, bool)):
        name = expected.__name__ if isinstance(expected, type) else "/".join(t.__name__ for t in expected)
        raise ParameterError(key, value, f"a {name}", "check the TOML value's type")
    return value


def validate_keys(values: Mapping[str, Any], allowed: Iterable[str], *, source: str) -> dict[str, Any]:
    """Type-check ``values`` and refuse keys outside ``allowed`` (naming the nearest valid key)."""
    allowed = tuple(allowed)
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in allowed:
            near = nearest_name(key, allowed)
            raise ParameterError(f"{source} key", key, "one of " + ", ".join(sorted(allowed)),
                                 f"did you mean {near!r}?" if near else "remove it")
        out[key] = _check_type(key, value)
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file is a ParameterError naming ``--config``."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParameterError("--config", str(path), "an existing TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--config", str(path), "valid TOML", str(exc)) from None


def load_config(path: str | Path, *, section: str, allowed: Iterable[str]) -> dict[str, Any]:
    """Read a TOML run configuration, returning the validated keys of ``section`` (or top level)."""
    data = read_toml(path)
    if section in data and isinstance(data[section], dict):
        data = {**{k: v for k, v in data.items() if not isinstance(v, dict)}, **data[section]}
    else:
        tables = [k for k, v in data.items() if isinstance(v, dict)]
        if tables:
            raise ParameterError("--config table", tables[0], f"[{section}] or top-level keys")
    return validate_keys(data, allowed, source="config")


def merge_settings(file_values: Mapping[str, Any], flag_values: Mapping[str, Any]) -> dict[str, Any]:
    """File values overridden by every flag that was given (flags left at None do not override)."""
    merged = dict(file_values)
    merged.update({k: v for k, v in flag_values.items() if v is not None})
    return merged


def build_parameters(settings: Mapping[str, Any]) -> Any:
    """The validated parameter object of ``settings['model']`` (defaults from the dataclass)."""
    from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

    model = require_choice("model", settings.get("model", "optical-trap"), MODELS)
    pick = {k: settings[k] for k in settings if settings[k] is not None}
    if model == "optical-trap":
        names = ("beta", "v0", "eta0", "tau_r", "delay", "d_trans", "L", "x_min", "rotation")
        return OpticalTrapParameters(**{k: pick[k] for k in names if k in pick})
    if model == "photon-nudging":
        names = ("v0", "f0", "tau_r", "delay", "d_trans", "L", "capture_radius", "outer_radius", "outer_boundary")
        kwargs = {k: pick[k] for k in names if k in pick}
        if "alpha0" in pick:
            kwargs["alpha0_deg"] = pick["alpha0"]
        return PhotonNudgingParameters(**kwargs)
    names = ("v0", "tau_r", "d_trans", "rotation")
    return FreeABPParameters(**{k: pick[k] for k in names if k in pick})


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
    from fpe.engine.geometry import Disk, Geometry, Target, Wall

    given = {k: settings.get(k) or [] for k in GEOMETRY_KEYS}
    if not any(given.values()):
        return None
    obstacles = [Disk(*_numbers("obstacle", v, 3, "5,0,2")) for v in given["obstacle"]]
    obstacles += [Wall(*_numbers("wall", v, 4, "0,5,0,1")) for v in given["wall"]]
    targets = [Target(*_numbers("target", v, 3, "5,6,1"), label=f"target{i}")
               for i, v in enumerate(given["target"], start=2)]
    return Geometry(tuple(obstacles), tuple(targets))


def prepare_output_dir(out: str | Path, *, force: bool) -> Path:
    """Create ``out``; refuse a non-empty existing directory unless ``force``."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ParameterError("--out", str(out), "a directory path", "it exists and is a file")
    if path.exists() and any(path.iterdir()) and not force:
        raise ParameterError("--out", str(out), "an empty or new directory", "pass --force to overwrite")
    path.mkdir(parents=True, exist_ok=True)
    return path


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
    import numpy  # noqa: F401  (so its version is recorded)
    import scipy  # noqa: F401

    return {"command": command, "argv": sys.argv, "settings": dict(settings), "summary": dict(summary),
            "versions": _versions(), "wall_s": wall_s}


def write_record(path: Path, record: Mapping[str, Any]) -> Path:
    """Write a provenance record atomically."""
    return atomic_write_json(path, record)


def json_dumps(payload: Any) -> str:
    """Compact JSON for ``--json`` output (non-finite floats become null)."""
    from fpe.engine.io import to_jsonable

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(to_jsonable(payload)), sort_keys=True)
