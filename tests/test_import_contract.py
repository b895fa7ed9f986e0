"""The package's layers are a checked contract, not a convention.

``lint-imports`` (import-linter, configured in pyproject.toml) verifies that the engine imports
nothing above it, physics nothing but the engine, the Monte Carlo nothing from the application,
and that matplotlib stays in the plotting module.  It reads function-body imports as well, so a
lazy import cannot hide an upward dependency.
"""

import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter is in the test extra")
def test_layer_contracts_are_kept():
    run = subprocess.run(["lint-imports"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "broken" not in run.stdout.lower().replace("0 broken", "")
