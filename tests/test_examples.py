"""Every gallery script in docs/examples runs headless and exits 0 (the docs double as smoke tests)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"
SCRIPTS = sorted(EXAMPLES.glob("[0-9][0-9]_*.py"))
# scripts measured above ~15 s on the CI machine (2 cores) run only with -m slow
SLOW: set[str] = set()


def test_examples_exist() -> None:
    assert len(SCRIPTS) >= 4, f"gallery scripts missing in {EXAMPLES}"


@pytest.mark.parametrize(
    "script",
    [pytest.param(s, id=s.stem, marks=[pytest.mark.slow] if s.name in SLOW else []) for s in SCRIPTS],
)
def test_example_runs(script: Path, tmp_path: Path) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg", "FPE_EXAMPLE_OUT": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout}\n{proc.stderr}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    # nothing may be written outside the temporary directories
    assert not any(p.suffix in {".pdf", ".png", ".csv", ".npz"} for p in EXAMPLES.iterdir())
