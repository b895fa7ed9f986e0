"""Atomic writes of results and their provenance records.

Every file is written to a temporary sibling and moved into place with
:func:`os.replace`, so a killed run never leaves a half-written result.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_save_npz", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "json_dumps",
           "to_jsonable"]


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + rename)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        # mkstemp creates the file 0600; give results the usual permissions (0666 minus umask).
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(value: Any) -> Any:
    """The one JSON converter of the package: numpy scalars/arrays, tuples, sets and paths to JSON types.

    Non-finite floats (NaN, +-inf) become ``None`` (JSON ``null``): strict JSON has no
    such numbers, and a string such as ``"inf"`` would read back as text.  Dict keys
    become strings (``0.5`` -> ``"0.5"``).  Objects with a ``summary()`` method (the
    result protocol of :mod:`fpe.engine.results`) are replaced by their summary.
    The output always passes ``json.dumps(..., allow_nan=False)``.
    """
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    summary = getattr(value, "summary", None)
    if callable(summary) and not isinstance(value, type):
        return to_jsonable(summary())
    return value


def json_dumps(payload: Any, *, indent: int | None = None) -> str:
    """``payload`` as strict JSON text through :func:`to_jsonable` (sorted keys; compact unless ``indent``)."""
    return json.dumps(to_jsonable(payload), indent=indent, sort_keys=True, allow_nan=False)


def atomic_write_json(path: str | os.PathLike[str], payload: Any) -> Path:
    """Write ``payload`` as indented strict JSON atomically (see :func:`to_jsonable`)."""
    return atomic_write_text(path, json_dumps(payload, indent=2) + "\n")


def atomic_save_npz(path: str | os.PathLike[str], arrays: dict[str, Any]) -> Path:
    """Save ``arrays`` to a compressed ``.npz`` file atomically."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
    return atomic_write_bytes(path, buffer.getvalue())
