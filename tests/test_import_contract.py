"""The package's layers are a checked contract, not a convention.

``lint-imports`` (import-linter, configured in pyproject.toml) verifies that the engine imports
nothing above it, physics nothing but the engine, the Monte Carlo nothing from the application,
and that matplotlib stays in the plotting module.  It reads function-body imports as well, so a
lazy import cannot hide an upward dependency.
"""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
LINT = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(no_cache=True, no_logo=True))"


def test_layer_contracts_are_kept():
    run = subprocess.run([sys.executable, "-c", LINT], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "KEPT" in run.stdout and "BROKEN" not in run.stdout
