"""``fpe validate``: every closure vs delayed Monte Carlo and vs Monte Carlo of its own Markov model."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from fpe.app.cli import main
from fpe.app.validate import _relative_deviation, run_validation
from fpe.engine.errors import ParameterError


@pytest.fixture(autouse=True)
def _numpy_default_underflow():
    """Underflow is silent under numpy's defaults (what the CLI runs with); conftest makes it raise, and the
    engine's wall-layer diagnostic (fpe/engine/backward.py) underflows harmlessly at L = 20."""
    with np.errstate(under="ignore"):
        yield


FAST_CASE = ["--L", "20", "--beta", "10", "--n", "400", "--dt", "0.05", "--resolution", "coarse", "--seed", "1"]


def test_fast_case_table_and_strict_pass(tmp_path, capsys):
    out = tmp_path / "val"
    code = main(["validate", *FAST_CASE, "--strict", "--quiet", "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 0, err  # FPE and MC of the same Markov model agree within 4 standard errors
    for method in ("linear", "self-consistent", "coarse-grained", "delayed"):
        assert any(line.startswith(method) for line in stdout.splitlines()), method
    assert "all consistent" in stdout
    assert "x_min = -100" in stdout and "the same wall" in stdout
    with open(out / "validate.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["method"] for r in rows] == ["linear", "self-consistent", "coarse-grained", "delayed"]
    report = json.loads((out / "validate.json").read_text())
    assert report["alarms"] == []
    by_method = {r["method"]: r for r in report["rows"]}
    for method in ("linear", "self-consistent", "coarse-grained"):
        r = by_method[method]
        assert abs(r["z_own"]) <= 4
        assert 0.0 <= r["ks_delayed"] <= 1.0 and 0.0 <= r["ks_own"] <= 1.0
        assert r["rel_dev_low"] <= r["rel_dev"] <= r["rel_dev_high"]
        # the closure's own Markov model matches its FPE much better than the delayed dynamics does
        assert r["ks_own"] < r["ks_delayed"] or method == "self-consistent"
    assert by_method["linear"]["own_dynamics"] == "linear"
    # the Markov MCs ran with the FPE's wall
    assert report["mc"]["linear"]["x_min"] == -100.0 and report["mc"]["delayed"]["x_min"] == -100.0
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["command"] == "validate" and provenance["settings"]["n"] == 400


def test_relative_deviation_interval():
    dev, low, high = _relative_deviation(90.0, 100.0, 5.0)
    assert dev == pytest.approx(-0.1)
    assert low == pytest.approx(90 / (100 + 1.959963984540054 * 5) - 1)
    assert high == pytest.approx(90 / (100 - 1.959963984540054 * 5) - 1)
    assert all(math.isnan(v) for v in _relative_deviation(1.0, math.nan, 1.0))


def test_free_abp_refused():
    with pytest.raises(ParameterError, match="free ABP"):
        run_validation({"model": "free-abp"})


@pytest.mark.slow
def test_photon_nudging(tmp_path, capsys):
    code = main(["validate", "--model", "photon-nudging", "--n", "200", "--dt", "0.05", "--resolution", "coarse",
                 "--strict", "--quiet", "--out", str(tmp_path / "pn")])
    stdout, _ = capsys.readouterr()
    assert code == 0
    assert "true-orientation" in stdout and "delayed" in stdout


def test_a_mostly_censored_own_model_check_is_not_ok(capsys):
    """``--t-max 2``: 9 in 10 particles still race at t_max; comparing restricted means over [0, 2] is no check.

    The row used to read ``ok`` (z from the restricted means) although the KS p-value was 0.006.
    """
    code = main(["validate", "--L", "20", "--beta", "10", "--n", "100", "--dt", "0.05", "--resolution", "coarse",
                 "--closure", "linear", "--t-max", "2", "--workers", "1", "--quiet", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["status"] == 0 and report["success"] is True
    row = next(r for r in report["rows"] if r["method"] == "linear")
    assert report["mc"]["linear"]["status"] == 1 and report["mc"]["linear"]["mfpt"] is None
    assert row["check"] == "censored" and row["check"] != "ok"
    assert any("restricted means" in note and "no check" in note for note in report["notes"])
    assert report["fpe"]["linear"]["status"] == 0
