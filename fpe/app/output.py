"""The ``--out`` folder of every command: checked before any work, cleaned by ``--force``, listed in the record.

A command calls :func:`check_output_dir` as soon as its settings are read, so
a folder it could not write (a path below a file, a read-only place, an empty
string, a non-empty folder without ``--force``) is refused with exit code 2
before anything is computed.  It calls :func:`open_output_dir` when the results
are ready: the same checks again (the folder may have changed meanwhile), then
the folder is created and, with ``--force``, the files an earlier ``fpe``
command wrote there are removed, so a record is never mixed with the files of
another run.  ``--force`` never deletes files that no ``fpe`` command wrote
(notes of the user, say): they are left as they are.

Files a command writes are listed under ``files`` in its ``provenance.json``
(:func:`listing`), which is how a later ``--force`` knows what to remove.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from fpe.engine.errors import ParameterError

__all__ = ["FPE_OUTPUTS", "check_output_dir", "listing", "open_output_dir"]

#: Names (globs) of what the fpe commands write into ``--out``: what ``--force`` removes from a folder
#: of an fpe command whose ``provenance.json`` lists no ``files`` (older records, demo, figures, sweeps).
FPE_OUTPUTS = ("provenance.json", "mfpt.json", "mfpt.npz", "arrival.csv", "arrival.json", "arrival.npz",
               "channel.csv", "arrival_times.npz", "validate.csv", "validate.json", "summary.csv", "summary.json",
               "arrival_*.csv", "delayed_mc.json", "delayed_mc_times.npz", "fig_*.pdf", "fig_*.png", "fig_*.md",
               "fig_*.json", "figures.json", "sweep.csv", "sweep.json", "points", "checkpoints", "*.tmp-*")


def _refuse(out: str | Path, allowed: str, hint: str, name: str = "--out") -> ParameterError:
    return ParameterError(name, str(out), allowed, hint)


def _kept_names(directory: Path, keep: Iterable[str | Path]) -> tuple[set[str], tuple[str, ...]]:
    """Entries of ``directory`` that belong to this run (e.g. its ``--checkpoint`` folder).

    Returns the entry names and the globs of files kept when a kept folder is ``directory`` itself
    (Monte Carlo chunk files of ``--checkpoint`` equal to ``--out``).
    """
    names: set[str] = set()
    patterns: tuple[str, ...] = ()
    base = directory.resolve()
    for path in keep:
        if path is None or str(path) == "":
            continue
        target = Path(path).resolve()
        if target == base:
            patterns = ("chunk_*.npz", "chunk_*.npz.tmp-*")
        elif base in target.parents:
            names.add(target.relative_to(base).parts[0])
    return names, patterns


def _written_by_fpe(directory: Path) -> tuple[set[str], tuple[str, ...]]:
    """Names and globs of the entries an earlier fpe command wrote into ``directory``.

    The ``files`` list of its ``provenance.json`` when there is one; else, in a folder an fpe
    command wrote (``provenance.json``, ``figures.json`` or ``sweep.json`` present), the names
    of :data:`FPE_OUTPUTS`; else nothing (a folder of the user's own files).
    """
    try:
        record = json.loads((directory / "provenance.json").read_text(encoding="utf-8"))
        files = record.get("files") if isinstance(record, dict) else None
        if isinstance(files, list):
            return {str(name) for name in files if "/" not in str(name)} | {"provenance.json"}, ()
    except (OSError, ValueError):
        pass
    markers = ("provenance.json", "figures.json", "sweep.json")
    if any((directory / name).is_file() for name in markers):
        return set(), FPE_OUTPUTS
    return set(), ()


def _foreign_and_stale(directory: Path, keep: Iterable[str | Path]) -> tuple[list[str], list[str]]:
    """(entries no fpe command wrote, entries an fpe command wrote) of an existing folder."""
    kept, patterns = _kept_names(directory, keep)
    recorded, globs = _written_by_fpe(directory)
    foreign, stale = [], []
    for entry in sorted(os.listdir(directory)):
        if entry in kept or any(fnmatch.fnmatch(entry, p) for p in patterns):
            continue
        if entry in recorded or any(fnmatch.fnmatch(entry, p) for p in globs):
            stale.append(entry)
        else:
            foreign.append(entry)
    return foreign, stale


def _probe_writable(out: str | Path, where: Path, name: str) -> None:
    """Create and remove a temporary folder in ``where`` (the only sure test, also for root)."""
    try:
        probe = tempfile.mkdtemp(prefix=".fpe-probe-", dir=where)
    except OSError as exc:
        raise _refuse(out, "a folder this process can write",
                      f"cannot write in {where} ({exc.strerror or exc})", name) from None
    os.rmdir(probe)


def check_output_dir(out: str | Path | None, *, force: bool = False, allow_existing: bool = False,
                     keep: Sequence[str | Path] = (), name: str = "--out") -> Path | None:
    """Refuse an ``--out`` the command could not use, before any work; creates nothing.

    Parameters
    ----------
    out : str, Path or None
        The folder; ``None`` (no ``--out``) is accepted and returns None.
    force : bool
        Accept a non-empty folder: :func:`open_output_dir` then removes the results of earlier
        ``fpe`` commands and keeps every other file.
    allow_existing : bool
        Accept any existing folder (``fpe demo`` and ``fpe figures`` replace files of the same
        names and resume from their checkpoints).
    keep : sequence of path
        Folders of this run that may already exist inside ``out`` (``--checkpoint``).
    name : str
        The option named in the error (``--checkpoint`` for a checkpoint folder).

    Raises
    ------
    ParameterError
        Naming ``name``: an empty string, a file, a path below a file, a folder this process
        cannot write, or a non-empty folder without ``force``.
    """
    if out is None:
        return None
    if not str(out).strip():
        raise _refuse(out, "a folder path", f"an empty {name} writes nothing; omit {name} instead", name)
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise _refuse(out, "a folder path", "it exists and is a file", name)
    ancestor = path
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise _refuse(out, "a folder path", f"{ancestor} is a file, so no folder can be made below it", name)
    _probe_writable(out, ancestor, name)
    if path.is_dir() and not allow_existing and not force:
        foreign, stale = _foreign_and_stale(path, keep)
        if foreign or stale:
            raise _refuse(out, "an empty or new folder", "pass --force to replace the fpe results in it "
                          "(files no fpe command wrote are kept)", name)
    return path


def open_output_dir(out: str | Path, *, force: bool = False, allow_existing: bool = False,
                    keep: Sequence[str | Path] = ()) -> Path:
    """Check ``out`` again, create it, and with ``force`` remove what earlier fpe commands wrote there."""
    path = check_output_dir(out, force=force, allow_existing=allow_existing, keep=keep)
    assert path is not None  # out is never None here
    if path.is_dir() and force and not allow_existing:
        for entry in _foreign_and_stale(path, keep)[1]:
            target = path / entry
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            else:
                target.unlink(missing_ok=True)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _refuse(out, "a folder this process can write", f"cannot create it ({exc.strerror or exc})") from None
    return path


def listing(directory: Path, keep: Sequence[str | Path] = ()) -> list[str]:
    """The entries of ``directory`` written by this run (``keep`` folders excluded), sorted."""
    kept, patterns = _kept_names(directory, keep)
    return sorted(e for e in os.listdir(directory)
                  if e not in kept and not any(fnmatch.fnmatch(e, p) for p in patterns))
