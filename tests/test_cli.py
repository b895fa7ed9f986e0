"""The ``fpe`` command: config parsing, exit codes 0/2/3, --out/--force, flag precedence, no tracebacks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fpe.app.cli import main
from fpe.engine.errors import ConvergenceError

FAST = ["--model", "optical-trap", "--closure", "coarse-grained", "--L", "20", "--resolution", "coarse"]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def assert_one_line_error(err: str, *words: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_valid_config_runs(tmp_path, capsys):
    cfg = write(tmp_path / "run.toml", '[mfpt]\nclosure = "coarse-grained"\nL = 20\nbeta = 10\nresolution = "coarse"\n')
    code, out, err = run(["mfpt", "--config", cfg, "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["closure"] == "coarse-grained"
    assert summary["params"]["L"] == 20.0
    assert summary["mfpt"] == pytest.approx(4.0, rel=1e-3)  # L / (v0^2 beta delta / 2) with the coarse-grained drift


def test_flags_override_config(tmp_path, capsys):
    cfg = write(tmp_path / "run.toml", 'closure = "coarse-grained"\nL = 20\nbeta = 5\nresolution = "coarse"\n')
    code, out, _ = run(["mfpt", "--config", cfg, "--beta", "10", "--json"], capsys)
    assert code == 0
    assert json.loads(out)["params"]["beta"] == 10.0


def test_unknown_key_names_nearest(tmp_path, capsys):
    cfg = write(tmp_path / "run.toml", "betta = 10\n")
    code, _, err = run(["mfpt", "--config", cfg], capsys)
    assert code == 2
    assert_one_line_error(err, "betta", "'beta'")


def test_wrong_type(tmp_path, capsys):
    cfg = write(tmp_path / "run.toml", 'beta = "ten"\n')
    code, _, err = run(["mfpt", "--config", cfg], capsys)
    assert code == 2
    assert_one_line_error(err, "beta", "float")


def test_out_of_range_value(capsys):
    code, _, err = run(["mfpt", *FAST, "--beta", "-1"], capsys)
    assert code == 2
    assert_one_line_error(err, "beta", "-1")


def test_numerical_failure_exit_3(monkeypatch, capsys):
    import fpe.app.commands

    def broken(settings, **options):
        raise ConvergenceError("GMRES stalled (injected)")

    monkeypatch.setattr(fpe.app.commands, "solve_mfpt", broken)
    code, _, err = run(["mfpt", *FAST], capsys)
    assert code == 3
    assert_one_line_error(err, "ConvergenceError", "injected")


def test_overwrite_refused_without_force(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / "old.txt").write_text("keep me")
    code, _, err = run(["mfpt", *FAST, "--out", out], capsys)
    assert code == 2
    assert_one_line_error(err, "--out", "--force")
    code, _, err = run(["mfpt", *FAST, "--out", out, "--force"], capsys)
    assert code == 0, err
    record = json.loads((out / "provenance.json").read_text())
    assert record["command"] == "mfpt" and record["settings"]["force"] is True


def test_sweep_config_errors_exit_2(tmp_path, capsys):
    cases = {
        '[sweep]\nclosur = "linear"\n': ("closur", "'closure'"),
        "[sweep]\nbeta = [5, \"x\"]\n": ("beta", "float"),
        "[sweep]\nbeta = {start = 1, stop = 2, numb = 3}\n": ("numb", "'num'"),
        "[sweep]\nbeta = [5, -1]\n": ("beta", "-1"),
        "[sweep]\nseed = [1, 2]\n": ("seed", "single value"),
    }
    for i, (text, words) in enumerate(cases.items()):
        cfg = write(tmp_path / f"s{i}.toml", text)
        code, _, err = run(["sweep", "--config", cfg, "--out", tmp_path / f"o{i}"], capsys)
        assert code == 2, text
        assert_one_line_error(err, *words)
        assert not (tmp_path / f"o{i}").exists()  # nothing is run for a bad grid


def test_validate_strict_mismatch_exit_3(tmp_path, monkeypatch, capsys):
    """A deliberately wrong FPE value trips the self-consistency alarm: exit 3, table still written."""
    import dataclasses

    import fpe.app.commands

    real = fpe.app.commands.solve_mfpt
    monkeypatch.setattr(fpe.app.commands, "solve_mfpt",
                        lambda s, **options: dataclasses.replace(real(s), mfpt=3 * real(s).mfpt))
    out = tmp_path / "val"
    code, stdout, err = run(["validate", "--closure", "coarse-grained", "--L", "20", "--beta", "10", "--n", "200",
                             "--dt", "0.05", "--resolution", "coarse", "--strict", "--quiet", "--out", out], capsys)
    assert code == 3
    assert "ALARM" in stdout and "coarse-grained" in err
    assert (out / "validate.csv").exists()
    rows = json.loads((out / "validate.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["coarse-grained", "delayed"]
    assert rows[0]["check"] == "ALARM"
    # the same case without --strict reports the alarm but succeeds
    code, _, _ = run(["validate", "--closure", "coarse-grained", "--L", "20", "--n", "200", "--dt", "0.05",
                      "--resolution", "coarse", "--quiet"], capsys)
    assert code == 0


def test_python_m_fpe_bad_input_has_no_traceback(tmp_path):
    """The one subprocess test: the real interpreter prints one line and exits 2, without a traceback."""
    cfg = write(tmp_path / "bad.toml", "[sweep]\nbeta = [5, 10]\nLL = 100\n")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    for argv in (["mfpt", "--beta", "-1"], ["sweep", "--config", str(cfg), "--out", str(tmp_path / "o")]):
        proc = subprocess.run([sys.executable, "-m", "fpe", *argv], capture_output=True, text=True, env=env,
                              timeout=120, check=False)
        assert proc.returncode == 2, proc.stderr
        assert_one_line_error(proc.stderr)
        assert proc.stdout == ""
    assert "'L'" in proc.stderr
