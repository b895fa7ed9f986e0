"""Atomic per-chunk checkpoint files, so a killed run resumes without losing or repeating work.

Each finished chunk is written to ``<checkpoint_dir>/chunk_<index>.npz``
through a temporary file in the same directory followed by :func:`os.replace`
(atomic on POSIX and Windows), so a file either holds a complete chunk or does
not exist.  The file stores the configuration fingerprint; loading a chunk of a
different configuration raises instead of mixing runs.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from fpe.engine.errors import ParameterError

from .engine import ChunkOutcome

__all__ = ["chunk_path", "load_chunk", "save_chunk"]

_TRAJECTORY_KEYS = ("t", "x", "y", "phi")


def chunk_path(directory: str | os.PathLike, index: int) -> Path:
    """File holding chunk ``index``."""
    return Path(directory) / f"chunk_{index:06d}.npz"


def save_chunk(directory: str | os.PathLike, index: int, outcome: ChunkOutcome,
               fingerprint: str) -> Path:
    """Write ``outcome`` atomically (temporary file + os.replace) and return its path."""
    target = chunk_path(directory, index)
    temporary = target.with_name(f"{target.name}.tmp-{os.getpid()}")
    arrays = {
        "arrival_times": outcome.arrival_times,
        "counts": np.array([outcome.clipped_steps, outcome.particle_steps,
                            outcome.breakdown_steps], dtype=np.int64),
        "fingerprint": np.array(fingerprint),
    }
    if outcome.trajectory is not None:
        arrays.update({f"trajectory_{key}": outcome.trajectory[key] for key in _TRAJECTORY_KEYS})
    with open(temporary, "wb") as handle:
        np.savez(handle, **arrays)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, target)
    return target


def load_chunk(directory: str | os.PathLike, index: int, fingerprint: str) -> ChunkOutcome | None:
    """The stored outcome of chunk ``index``, or None if it is absent or unreadable.

    Raises
    ------
    ParameterError
        Naming ``checkpoint_dir`` if the file belongs to a different configuration.
    """
    path = chunk_path(directory, index)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = str(data["fingerprint"])
            arrival = np.array(data["arrival_times"])
            clipped, steps, breakdown = (int(v) for v in data["counts"])
            trajectory = None
            if "trajectory_t" in data.files:
                trajectory = {key: np.array(data[f"trajectory_{key}"]) for key in _TRAJECTORY_KEYS}
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        # A damaged file cannot come from save_chunk's atomic write; recompute it.
        return None
    if stored != fingerprint:
        raise ParameterError(
            "checkpoint_dir", str(directory), "a directory of chunks of this configuration",
            f"{path.name} was written by a different configuration; use a fresh directory",
        )
    return ChunkOutcome(arrival, clipped, steps, breakdown, trajectory)
