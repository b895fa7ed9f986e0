"""Golden CLI outputs: the JSON of a fixed set of commands must not change under refactoring.

The records in ``tests/golden/*.json`` were written by ``tests/golden/record.py``.  Every number in a
record must be reproduced to 1e-9 relative (a refactor that keeps the arithmetic keeps the numbers to
rounding; 1e-9 leaves room only for a reordered floating-point sum), every string must be equal, and
keys may be added but not lost.  Machine measurements (wall time, memory, version) are not compared.
A deliberate change of numerics re-records the affected case and says why in the commit.
"""

import json
import math
import pathlib
import sys

import pytest

GOLDEN = pathlib.Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))

from cases import CASES, SLOW_CASES, VOLATILE_KEYS  # noqa: E402
from record import run_case, run_sweep_case  # noqa: E402

RTOL = 1e-9


def _compare(expected, actual, path="$"):
    """Return a list of human-readable differences between a golden value and a new one."""
    if isinstance(expected, dict):
        if not isinstance(actual, dict):
            return [f"{path}: expected an object, got {actual!r}"]
        diffs = []
        for key, value in expected.items():
            if key in VOLATILE_KEYS:
                continue
            if key not in actual:
                diffs.append(f"{path}.{key}: missing")
                continue
            diffs += _compare(value, actual[key], f"{path}.{key}")
        return diffs
    if isinstance(expected, list):
        if not isinstance(actual, list) or len(actual) != len(expected):
            return [f"{path}: expected a list of {len(expected)}, got {actual!r:.80}"]
        pairs = enumerate(zip(expected, actual, strict=True))
        return [d for i, (e, a) in pairs for d in _compare(e, a, f"{path}[{i}]")]
    if isinstance(expected, bool) or expected is None or isinstance(expected, str):
        return [] if expected == actual else [f"{path}: expected {expected!r}, got {actual!r}"]
    if isinstance(expected, (int, float)):
        if isinstance(actual, bool) or not isinstance(actual, (int, float)):
            return [f"{path}: expected {expected!r}, got {actual!r}"]
        if math.isclose(expected, actual, rel_tol=RTOL, abs_tol=1e-300):
            return []
        return [f"{path}: expected {expected!r}, got {actual!r}"]
    return [f"{path}: unsupported golden value {expected!r}"]


def _check(name, actual):
    expected = json.loads((GOLDEN / f"{name}.json").read_text())
    diffs = _compare(expected, actual)
    assert not diffs, f"{name}: {len(diffs)} differences from the golden record:\n" + "\n".join(diffs[:20])


@pytest.mark.parametrize("name,argv", CASES, ids=[c[0] for c in CASES])
def test_cli_json_matches_golden_record(name, argv):
    _check(name, run_case(argv))


@pytest.mark.slow
@pytest.mark.parametrize("name,argv", SLOW_CASES, ids=[c[0] for c in SLOW_CASES])
def test_slow_cli_json_matches_golden_record(name, argv):
    _check(name, run_case(argv))


def test_sweep_table_matches_golden_record(tmp_path):
    _check("sweep", run_sweep_case(tmp_path))


def test_golden_comparison_detects_a_changed_number():
    """The comparison itself can fail: a perturbed number, a lost key and a changed string are reported."""
    golden = {"mfpt": 1.0, "grid": {"n": 3}, "closure": "linear", "wall_s": 5.0}
    assert _compare(golden, {"mfpt": 1.0 + 1e-6, "grid": {"n": 3}, "closure": "linear"})
    assert _compare(golden, {"mfpt": 1.0, "grid": {}, "closure": "linear"})
    assert _compare(golden, {"mfpt": 1.0, "grid": {"n": 3}, "closure": "delayed"})
    assert not _compare(golden, {"mfpt": 1.0, "grid": {"n": 3}, "closure": "linear", "wall_s": 9.0, "new": 1})
