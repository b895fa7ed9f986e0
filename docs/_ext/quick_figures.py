"""Sphinx extension: build the ``fpe figures --quick`` figures during the docs build and embed them.

At ``builder-inited`` the extension runs ``python -m fpe figures --quick --out figures`` in
``docs/_generated/`` (a subprocess, so the figure code's matplotlib state and memory stay out of
the Sphinx process).  The result is cached: ``docs/_generated/figures/stamp.json`` records a hash
of the installed ``fpe`` and ``langevin_check`` sources and the figure names, and a build whose
hash matches reuses the files.  When the hash differs the folder is removed first, so no Monte
Carlo checkpoint of older code is reused.  A failing ``fpe figures`` run raises
:class:`sphinx.errors.ExtensionError`: the build fails, it never silently goes without a figure.

Pages embed a figure with the ``fpe-figure`` directive (MyST)::

    ```{fpe-figure} 3et
    ```

which inserts ``fig_3et.png`` with its caption from ``fig_3et.md``.  An unknown or unbuilt
figure name is an error, and so is a built figure that no page embeds (a warning, fatal under -W).
"""

from __future__ import annotations

import hashlib
import json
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
    from fpe.figures import FIGURES

    return list(FIGURES)


def _complete(out: Path, names: list[str]) -> bool:
    return all((out / f"fig_{name}.{ext}").is_file() for name in names for ext in ("png", "md"))


def build_quick_figures(app) -> None:
    """``builder-inited``: make sure ``_generated/figures`` holds the current quick figures."""
    out = Path(app.srcdir) / OUT
    names = _figure_names()
    key = _source_hash(names)
    stamp = out / "stamp.json"
    if stamp.is_file() and _complete(out, names):
        try:
            if json.loads(stamp.read_text())["hash"] == key:
                logger.info("quick figures: up to date in %s", OUT)
                return
        except (ValueError, KeyError):
            pass  # unreadable stamp: rebuild
    if out.exists():
        shutil.rmtree(out)  # code changed: drop the old figures and their Monte Carlo checkpoints
    out.parent.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, *COMMAND]
    workers = app.config.quick_figures_workers
    if workers:
        command += ["--workers", str(workers)]
    logger.info("quick figures: running %s (about 1-2 minutes) ...", " ".join(["python", *command[1:]]))
    start = time.perf_counter()
    proc = subprocess.run(command, cwd=out.parent, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if proc.returncode != 0 or not _complete(out, names):
        missing = [n for n in names if not (out / f"fig_{n}.png").is_file()]
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
        raise ExtensionError(f"`fpe figures --quick` failed (exit {proc.returncode}, {wall:.0f} s); "
                             f"missing figures: {missing or 'none'}\n{tail}")
    stamp.write_text(json.dumps({"hash": key, "names": names, "wall_s": round(wall, 1)}, indent=1))
    logger.info("quick figures: %d figures in %.0f s", len(names), wall)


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
    app.add_config_value("quick_figures_workers", 0, "env", types=[int])
    app.connect("builder-inited", build_quick_figures)
    app.connect("env-before-read-docs", _init_env)
    app.connect("env-purge-doc", _purge)
    app.connect("env-merge-info", _merge)
    app.connect("env-check-consistency", _check_all_embedded)
    app.add_directive("fpe-figure", FpeFigure)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
