"""``fpe figures``: the paper's figures and the new diagnostic figures, one command.

Each figure is built by a ``make_<name>(ctx) -> FigureResult`` function and
written as ``fig_<name>.pdf`` / ``.png`` (package style, :mod:`fpe.app.plotting`)
with ``fig_<name>.md`` (caption, parameters, the command) and
``fig_<name>.json`` (the plotted numbers).  The paper's figures keep the
paper's ``\\label`` (``et``, ``2et``, ``3et``, ``3d``, ``5et``, ``6et``); new
ones have plain names.  Monte Carlo ensembles are checkpointed under
``<out>/checkpoints/`` so a rerun resumes.

matplotlib is imported only when a figure is built, never at ``import fpe``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fpe import __version__
from fpe.app.figures.core import Context, FigureResult
from fpe.app.output import open_output_dir
from fpe.engine.errors import ParameterError
from fpe.engine.io import atomic_write_json, atomic_write_text

__all__ = ["FIGURES", "Context", "FigureResult", "build_figure", "run_figures"]


def _registry() -> dict[str, tuple[Callable[[Context], FigureResult], str]]:
    from fpe.app.figures import diagnostics, nudging, trap  # lazy: they import matplotlib (see above)
    return {
        "et": (trap.make_et, "x-y trajectories of the delayed trap model (paper Fig. et)"),
        "2et": (trap.make_2et, "x(t) of the same trajectories (paper Fig. 2et)"),
        "3et": (trap.make_3et, "mean arrival time vs L, disk rotation: MC, FPE closures, paper formula (Fig. 3et)"),
        "3d": (trap.make_3d, "mean arrival time vs L, spherical rotation (paper Fig. 3d)"),
        "5et": (nudging.make_5et, "photon-nudging trajectories, estimated orientation (paper Fig. 5et)"),
        "6et": (nudging.make_6et, "nudging MFPT vs distance: estimated vs true orientation (paper Fig. 6et)"),
        "arrival_densities": (diagnostics.make_arrival_densities, "FPE arrival-time densities and survival vs MC"),
        "validity_map": (diagnostics.make_validity_map, "relative MFPT error of each closure vs delayed MC"),
        "grid_convergence": (diagnostics.make_grid_convergence, "FPE grid refinement of the MFPT"),
        "channel_width": (diagnostics.make_channel_width, "stationary <y^2> vs beta: FPE, MC, paper, OU"),
        "translational_noise": (nudging.make_translational_noise,
                                "nudging MFPT vs translational diffusion D_T: FPE curves, MC, Stokes-Einstein D_T"),
    }


#: Figure names in build order (the paper's first).
FIGURES = ("et", "2et", "3et", "3d", "5et", "6et", "arrival_densities", "validity_map", "grid_convergence",
           "channel_width", "translational_noise")


def describe() -> dict[str, str]:
    """Figure name -> one-line description."""
    return {name: text for name, (_, text) in _registry().items()}


def build_figure(name: str, ctx: Context) -> FigureResult:
    """Build one figure (in the package style) without saving it."""
    from fpe.app.plotting import paper_style  # lazy: matplotlib only when a figure is built
    registry = _registry()
    if name not in registry:
        raise ParameterError("only", name, f"one of {', '.join(FIGURES)}")
    with paper_style():
        return registry[name][0](ctx)


def run_figures(out: str | Path, *, only: Sequence[str] | None = None, quick: bool = False, workers: int = 1,
                overrides: dict[str, dict[str, Any]] | None = None, echo: bool = True,
                command: str | None = None) -> dict[str, Any]:
    """Build and save figures into ``out``; returns a summary (also written to ``out/figures.json``).

    Parameters
    ----------
    out : path
        Output folder (created).  Reruns resume the Monte Carlo from ``out/checkpoints``.
    only : sequence of str, optional
        Figure names (default: all of :data:`FIGURES`).
    quick : bool
        Small ensembles and coarse grids (CI; ~2 minutes for everything).
    workers : int
        Worker processes per Monte Carlo ensemble.
    overrides : dict, optional
        ``{name: {setting: value}}`` replacing preset settings.
    command : str, optional
        The command line recorded in the caption files.
    """
    from fpe.app.plotting import paper_style, savefig  # lazy: matplotlib only when a figure is built
    names = list(FIGURES if not only else only)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ParameterError("only", ",".join(unknown), f"names from {', '.join(FIGURES)}")
    # A file, a path below a file or a read-only place is refused here, before any work.
    directory = open_output_dir(out, allow_existing=True)
    say = print if echo else (lambda *a, **k: None)
    if command is None:
        command = "fpe figures" + (" --quick" if quick else "") + (f" --only {','.join(names)}" if only else "") \
            + f" --out {directory}"
    ctx = Context(out=directory, quick=quick, workers=workers, overrides=dict(overrides or {}), echo=say)
    summary: dict[str, Any] = {"quick": quick, "out": str(directory), "command": command, "figures": {}}
    total = time.perf_counter()
    for name in names:
        start = time.perf_counter()
        ctx.mc_wall_s = 0.0
        say(f"fpe figures: {name} ...", flush=True)
        result = build_figure(name, ctx)
        with paper_style():
            paths = savefig(result.fig, directory / f"fig_{name}")
        wall = time.perf_counter() - start
        atomic_write_text(directory / f"fig_{name}.md",
                          result.caption_markdown(command=command, wall_s=wall, version=__version__))
        atomic_write_json(directory / f"fig_{name}.json", {**result.data_json(), "wall_s": wall})
        paths += [str(directory / f"fig_{name}.md"), str(directory / f"fig_{name}.json")]
        summary["figures"][name] = {"files": [Path(p).name for p in paths], "wall_s": wall,
                                    "mc_wall_s": ctx.mc_wall_s}
        say(f"  wrote fig_{name}.pdf/.png/.md/.json ({wall:.1f} s, Monte Carlo {ctx.mc_wall_s:.1f} s)")
    summary["wall_s"] = time.perf_counter() - total
    atomic_write_json(directory / "figures.json", summary)
    say(f"fpe figures: {len(names)} figure(s) in {directory}/ ({summary['wall_s']:.1f} s)")
    return summary
