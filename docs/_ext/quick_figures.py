"""Sphinx extension: build the ``fpe figures --quick`` figures during the docs build and embed them.

At ``builder-inited`` the extension starts ``python -m fpe figures --quick --only ... --out figures``
in ``docs/_generated/``, split over a few processes (as many as cores, at most 4; the figures are
independent and do not depend on the split), which run while sphinx-gallery executes the examples
and Sphinx reads the pages; the first page that embeds a figure waits for them.  Subprocesses keep
the figure code's
matplotlib state and memory out of the Sphinx process.  The result is cached:
``docs/_generated/figures/stamp.json`` records a hash of the installed ``fpe`` and
``langevin_check`` sources and the figure names, and a build whose hash matches reuses the files.
When the hash differs the folder is removed first, so no Monte Carlo checkpoint of older code is
reused.  A failing ``fpe figures`` run raises :class:`sphinx.errors.ExtensionError`: the build
fails, it never silently goes without a figure.

Pages embed a figure with the ``fpe-figure`` directive (MyST)::

    ```{fpe-figure} 3et
    ```

which inserts ``fig_3et.png`` with its caption from ``fig_3et.md``.  An unknown or unbuilt
figure name is an error, and so is a built figure that no page embeds (a warning, fatal under -W).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

from docutils import nodes
from docutils.parsers.rst import directives
from sphinx.errors import ExtensionError
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

try:
    import fcntl  # POSIX; without it (Windows) concurrent builds of one tree are not serialised
except ImportError:  # pragma: no cover
    fcntl = None

logger = logging.getLogger(__name__)

# Folder (relative to the docs source directory) that holds the generated figures.
OUT = Path("_generated") / "figures"
# The command as recorded in the captions; run from docs/_generated so that no absolute path is recorded.
COMMAND = ("-m", "fpe", "figures", "--quick", "--out", "figures")


def _source_hash(names: list[str]) -> str:
    """Hash of the code that draws the figures (installed fpe + langevin_check) and of the figure list."""
    import fpe
    import langevin_check

    digest = hashlib.sha256(json.dumps({"names": names, "version": fpe.__version__}).encode())
    for package in (fpe, langevin_check):
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _figure_names() -> list[str]:
    from fpe.app.figures import FIGURES

    return list(FIGURES)


def _complete(out: Path, names: list[str]) -> bool:
    return all((out / f"fig_{name}.{ext}").is_file() for name in names for ext in ("png", "md"))


# Relative cost of each quick figure (wall seconds of one clean build, shared 2-core machine); the
# previous build's fig_<name>.json times replace them when present.  Only the balance depends on them.
DEFAULT_COST = {"et": 42, "2et": 2, "3et": 32, "3d": 16, "5et": 56, "6et": 21, "arrival_densities": 26,
                "validity_map": 15, "grid_convergence": 20, "channel_width": 71, "translational_noise": 15}
# 2et redraws the trajectories of et from its Monte Carlo checkpoints: same process, after et.
TOGETHER = (("et", "2et"),)


def _groups(names: list[str], cost: dict[str, float], jobs: int) -> list[list[str]]:
    """Split the figures over ``jobs`` processes, longest first onto the least loaded (LPT), keeping
    TOGETHER figures in one process and the registry order inside each process."""
    units: list[list[str]] = []
    for name in names:
        partner = next((u for u in units for pair in TOGETHER if name in pair and set(pair) & set(u)), None)
        if partner is None:
            units.append([name])
        else:
            partner.append(name)
    loads: list[tuple[float, list[str]]] = [(0.0, []) for _ in range(max(1, min(jobs, len(units))))]
    for unit in sorted(units, key=lambda u: -sum(cost.get(n, 30.0) for n in u)):
        index = min(range(len(loads)), key=lambda i: loads[i][0])
        loads[index] = (loads[index][0] + sum(cost.get(n, 30.0) for n in unit), loads[index][1] + unit)
    return [sorted(group, key=names.index) for _, group in loads if group]


def _previous_cost(out: Path, names: list[str]) -> dict[str, float]:
    cost = dict(DEFAULT_COST)
    for name in names:
        try:
            cost[name] = float(json.loads((out / f"fig_{name}.json").read_text())["wall_s"])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return cost


def start_quick_figures(app) -> None:
    """``builder-inited`` (before sphinx-gallery): start ``fpe figures --quick`` unless the cache is current.

    The figures are split over a few processes (one Monte Carlo worker each) that run while
    sphinx-gallery executes the examples and Sphinx reads the first pages; :func:`finish_quick_figures`
    waits for them.
    """
    out = Path(app.srcdir) / OUT
    names = _figure_names()
    key = _source_hash(names)
    stamp = out / "stamp.json"
    app.quick_figures_run = None
    # Two builds of the same source tree share the folder: the second waits here until the first
    # has finished its figures (the lock is released in finish_quick_figures), then reuses them.
    out.parent.mkdir(parents=True, exist_ok=True)
    lock = (out.parent / "figures.lock").open("w")
    if fcntl is not None:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            logger.info("quick figures: another docs build is making them; waiting ...")
            fcntl.flock(lock, fcntl.LOCK_EX)
    if stamp.is_file() and _complete(out, names):
        try:
            if json.loads(stamp.read_text())["hash"] == key:
                logger.info("quick figures: up to date in %s", OUT)
                lock.close()
                return
        except (ValueError, KeyError):
            pass  # unreadable stamp: rebuild
    cost = _previous_cost(out, names)
    if out.exists():
        shutil.rmtree(out)  # code changed: drop the old figures and their Monte Carlo checkpoints
    out.mkdir(parents=True)
    jobs = app.config.quick_figures_jobs or min(os.cpu_count() or 1, 4)
    runs = []
    for index, group in enumerate(_groups(names, cost, jobs)):
        command = [sys.executable, *COMMAND, "--only", ",".join(group), "--workers", "1"]
        log = out / f"build-{index}.log"
        with log.open("w") as handle:  # a file, not a pipe: a full pipe would block the child
            runs.append((group, log, subprocess.Popen(command, cwd=out.parent, stdout=handle,
                                                      stderr=subprocess.STDOUT)))
        logger.info("quick figures: started `fpe figures --quick --only %s`", ",".join(group))
    app.quick_figures_run = {"key": key, "names": names, "runs": runs, "start": time.perf_counter(), "lock": lock}


def finish_quick_figures(app, *args) -> None:
    """Wait for the figure processes; any failure fails the build.

    Called by the first ``{fpe-figure}`` directive, so that the pages before it (the API reference,
    the gallery) are read while the figures are drawn; at ``env-updated`` in case no page that embeds
    a figure was read; and at ``env-before-read-docs`` when the pages are read in parallel processes
    (``-j``), which cannot wait for children of the main process.
    """
    run = getattr(app, "quick_figures_run", None)
    if not run:
        return
    app.quick_figures_run = None
    out = Path(app.srcdir) / OUT
    failed = []
    try:
        for group, log, proc in run["runs"]:
            if proc.wait() != 0 or not _complete(out, group):
                tail = "\n".join(log.read_text(errors="replace").splitlines()[-40:])
                failed.append(f"`fpe figures --quick --only {','.join(group)}` exit {proc.returncode}:\n{tail}")
        wall = time.perf_counter() - run["start"]
        if failed:
            raise ExtensionError(f"quick figures failed after {wall:.0f} s:\n" + "\n\n".join(failed))
        (out / "stamp.json").write_text(json.dumps({"hash": run["key"], "names": run["names"],
                                                    "wall_s": round(wall, 1)}, indent=1))
    finally:
        if run.get("lock") is not None:
            run["lock"].close()  # releases the flock
    logger.info("quick figures: %d figures in %.0f s (%d processes)", len(run["names"]), wall, len(run["runs"]))


def _finish_if_parallel(app, env, docnames) -> None:
    if app.parallel > 1:
        finish_quick_figures(app)


def _stop_quick_figures(app, exception) -> None:
    """``build-finished``: a build that failed elsewhere does not leave figure processes behind."""
    run = getattr(app, "quick_figures_run", None)
    for _, _, proc in (run or {}).get("runs", []):
        if proc.poll() is None:
            proc.terminate()
            proc.wait()
    if run and run.get("lock") is not None:
        run["lock"].close()


def _caption(markdown: str, name: str) -> str:
    """The caption paragraph of ``fig_<name>.md`` (between the title and the Parameters section)."""
    match = re.search(rf"^# fig_{re.escape(name)}\n(.*?)^## Parameters", markdown, flags=re.S | re.M)
    if not match or not match.group(1).strip():
        raise ExtensionError(f"fig_{name}.md has no caption (expected '# fig_{name}', text, '## Parameters')")
    return " ".join(match.group(1).split())


def _width(png: Path) -> str:
    """Display width: a two-column (7 in) figure fills the text column, a one-column (3.4 in) one 60 % of it."""
    header = png.read_bytes()[:24]
    if header[:8] != b"\x89PNG\r\n\x1a\n":
        raise ExtensionError(f"{png.name} is not a PNG file")
    pixels = int.from_bytes(header[16:20], "big")  # IHDR width; the figures are saved at 300 dpi
    return f"{min(100, max(60, round(100 * pixels / 1700)))}%"


class FpeFigure(SphinxDirective):
    """``{fpe-figure} NAME``: the quick version of figure NAME with its caption."""

    required_arguments = 1
    has_content = False
    option_spec: ClassVar[dict] = {"width": directives.length_or_percentage_or_unitless}

    def run(self) -> list[nodes.Node]:
        name = self.arguments[0]
        names = _figure_names()
        if name not in names:
            raise ExtensionError(f"{self.env.docname}: fpe-figure {name!r} is not one of {', '.join(names)}")
        finish_quick_figures(self.env.app)  # no-op once the figures are done
        out = Path(self.env.srcdir) / OUT
        png, md = out / f"fig_{name}.png", out / f"fig_{name}.md"
        if not (png.is_file() and md.is_file()):
            raise ExtensionError(f"{self.env.docname}: fig_{name} was not built in {OUT}")
        self.env.note_dependency(str(md))
        self.env.quick_figures_used.setdefault(self.env.docname, set()).add(name)

        figure = nodes.figure(ids=[f"quick-figure-{name}"])
        figure += nodes.image(uri=f"/{OUT.as_posix()}/fig_{name}.png", width=self.options.get("width", _width(png)),
                              alt=f"figure {name}, quick version")
        caption = nodes.caption()
        caption += nodes.strong(text=f"Fig. {name} (quick version). ")
        caption += nodes.Text(_caption(md.read_text(encoding="utf-8"), name))
        figure += caption
        legend = nodes.legend()
        note = nodes.paragraph()
        note += nodes.Text("Drawn during the documentation build by ")
        note += nodes.literal(text="fpe figures --quick")
        note += nodes.Text(" (small ensembles, coarse grids); the paper's statistics: ")
        note += nodes.literal(text=f"fpe figures --only {name} --out figs")
        note += nodes.Text(".")
        legend += note
        figure += legend
        return [figure]


def _init_env(app, env, docnames) -> None:
    if not hasattr(env, "quick_figures_used"):
        env.quick_figures_used = {}


def _purge(app, env, docname) -> None:
    getattr(env, "quick_figures_used", {}).pop(docname, None)


def _merge(app, env, docnames, other) -> None:
    for docname in docnames:
        if docname in getattr(other, "quick_figures_used", {}):
            env.quick_figures_used[docname] = other.quick_figures_used[docname]


def _check_all_embedded(app, env) -> None:
    used = set().union(*getattr(env, "quick_figures_used", {}).values())
    unused = [n for n in _figure_names() if n not in used]
    if unused:
        logger.warning("quick figures built but embedded on no page: %s", ", ".join(unused))


def setup(app):
    app.add_config_value("quick_figures_jobs", 0, "env", types=[int])
    # priority 400: start before sphinx-gallery's builder-inited (500) so that both run at once
    app.connect("builder-inited", start_quick_figures, priority=400)
    app.connect("env-before-read-docs", _finish_if_parallel, priority=100)
    app.connect("env-updated", finish_quick_figures)
    app.connect("build-finished", _stop_quick_figures)
    app.connect("env-before-read-docs", _init_env)
    app.connect("env-purge-doc", _purge)
    app.connect("env-merge-info", _merge)
    app.connect("env-check-consistency", _check_all_embedded)
    app.add_directive("fpe-figure", FpeFigure)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
