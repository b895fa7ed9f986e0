"""Shared machinery of the figure builders: run context, checkpointed Monte Carlo, results, captions."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fpe.engine.io import to_jsonable
from langevin_check import simulate_first_passage

__all__ = ["Context", "FigureResult"]


@dataclass
class Context:
    """Where and how figures are made.

    Attributes
    ----------
    out : Path
        Output directory; Monte Carlo checkpoints go to ``out/checkpoints/<figure>/<hash>``.
    quick : bool
        Small ensembles and coarse grids (everything in ~2 minutes) instead of the paper's statistics.
    workers : int
        Worker processes per Monte Carlo ensemble (results do not depend on it).
    overrides : dict
        ``{figure name: {setting: value}}`` replacing preset settings (tests use tiny ones).
    echo : callable
        Progress printer.
    """

    out: Path
    quick: bool = False
    workers: int = 1
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    echo: Callable[..., None] = print
    mc_wall_s: float = 0.0

    def settings(self, name: str, quick: dict[str, Any], full: dict[str, Any]) -> dict[str, Any]:
        """The preset of figure ``name`` (quick or full) updated with the overrides."""
        base = {**full, **(quick if self.quick else {})}
        base.update(self.overrides.get(name, {}))
        return base

    def monte_carlo(self, figure: str, params: Any, **options: Any) -> Any:
        """:func:`langevin_check.simulate_first_passage` with a checkpoint directory keyed by the configuration.

        A rerun with the same output folder and settings loads the finished chunks instead of recomputing.
        """
        key = json.dumps({"params": params.to_dict(), **options}, sort_keys=True, default=str)
        digest = hashlib.sha1(key.encode()).hexdigest()[:12]
        checkpoint = Path(self.out) / "checkpoints" / figure / digest
        start = time.perf_counter()
        result = simulate_first_passage(params, workers=self.workers, checkpoint_dir=checkpoint, **options)
        self.mc_wall_s += time.perf_counter() - start
        return result


@dataclass
class FigureResult:
    """A built figure before it is saved.

    Attributes
    ----------
    name : str
        File stem after ``fig_`` (the paper's label, or a plain name for new figures).
    fig : matplotlib.figure.Figure
        The figure.
    artists : dict
        The plotted artists, keyed for tests (e.g. ``artists["mc"][beta]``).
    data : dict
        The plotted numbers (written to ``fig_<name>.json``).
    caption : str
        Caption text with the numbers that matter.
    settings : dict
        Parameters used (written to the caption file).
    """

    name: str
    fig: Any
    artists: dict[str, Any]
    data: dict[str, Any]
    caption: str
    settings: dict[str, Any]

    def caption_markdown(self, *, command: str, wall_s: float, version: str) -> str:
        """The text of ``fig_<name>.md``: caption, parameters and the command that made the figure."""
        params = json.dumps(to_jsonable(self.settings), indent=1, sort_keys=True)
        return (f"# fig_{self.name}\n\n{self.caption}\n\n## Parameters\n\n```json\n{params}\n```\n\n"
                f"## Made by\n\n`{command}` (fpe-arrival {version}; {wall_s:.1f} s wall).  "
                f"Plotted numbers: `fig_{self.name}.json`.\n")

    def data_json(self) -> dict[str, Any]:
        """The plotted numbers, JSON-ready."""
        return to_jsonable({"figure": self.name, "settings": self.settings, "data": self.data})


