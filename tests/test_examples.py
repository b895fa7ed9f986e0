"""Every gallery script in docs/examples runs headless, prints its numbers and draws a figure.

The documentation build runs the same scripts with sphinx-gallery (docs/conf.py), which embeds the
figures left open at the end of each script; a script that draws nothing would leave its gallery page
without a picture, so the figure count is checked here too.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
SCRIPTS = sorted(EXAMPLES.glob("[0-9][0-9]_*.py"))
# Scripts measured above ~15 s on the CI machine (2 cores) run here only with -m slow; CI's docs
# build still runs every script (sphinx-gallery), so a slow one is not run twice in CI.
SLOW: set[str] = {"05_obstacle.py"}  # "about half a minute" (its docstring)

# Runs the script as __main__ on the Agg backend, as sphinx-gallery does, then reports the open figures.
RUNNER = """
import runpy, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
runpy.run_path(sys.argv[1], run_name="__main__")
print(f"OPEN_FIGURES={len(plt.get_fignums())}")
"""


def test_examples_exist() -> None:
    assert len(SCRIPTS) >= 4, f"gallery scripts missing in {EXAMPLES}"


def test_gallery_header_exists() -> None:
    # sphinx-gallery refuses an examples folder without a header file
    assert (EXAMPLES / "README.rst").is_file()


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_example_docstring_is_a_gallery_title(script: Path) -> None:
    # sphinx-gallery takes the page title from an underlined first line of the module docstring
    text = script.read_text(encoding="utf-8")
    match = re.match(r'"""\n(?P<title>[^\n]+)\n(?P<rule>=+)\n', text)
    assert match, f"{script.name}: the docstring must open with a title line underlined by '='"
    assert len(match["rule"]) >= len(match["title"]), f"{script.name}: title underline too short"


@pytest.mark.parametrize(
    "script",
    [pytest.param(s, id=s.stem, marks=[pytest.mark.slow] if s.name in SLOW else []) for s in SCRIPTS],
)
def test_example_runs(script: Path, tmp_path: Path) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", RUNNER, str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout}\n{proc.stderr}"
    *printed, last = proc.stdout.splitlines()
    assert "".join(printed).strip(), f"{script.name} printed nothing"
    assert last.startswith("OPEN_FIGURES="), proc.stdout
    figures = int(last.removeprefix("OPEN_FIGURES="))
    assert figures >= 1, f"{script.name} leaves no figure open: its gallery page would have no picture"
    # the scripts write no files (the gallery captures the figures itself)
    assert not list(tmp_path.iterdir()), f"{script.name} wrote {[p.name for p in tmp_path.iterdir()]}"
    assert not any(p.suffix in {".pdf", ".png", ".csv", ".npz"} for p in EXAMPLES.iterdir())
