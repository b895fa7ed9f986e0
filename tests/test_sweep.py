"""``fpe sweep``: grid expansion, schedulers give identical tables, resume after a kill, failing points."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fpe.app.sweep as sweep
import fpe.app.sweep_grid as sweep_grid
from fpe.app.cli import main
from fpe.engine.errors import ParameterError

ISSUE_CONFIG = """\
[sweep]
kind = "mfpt"
model = "optical-trap"
closure = "self-consistent"
coords = "x,phi"
beta = [5, 10]
L = [100, 250]
"""

# Markov Monte Carlo (cheap) on a 2 x 2 grid plus nothing else: bit-identical across schedulers.
MC_CONFIG = """\
[sweep]
kind = "mc"
dynamics = "linear"
L = 20
n = 150
dt = 0.05
seed = 7
beta = [5, 10]
x_min = [-50, -100]
"""


@pytest.fixture(autouse=True)
def _numpy_default_underflow():
    """Underflow is silent under numpy's defaults (the CLI's); conftest makes it raise."""
    with np.errstate(under="ignore"):
        yield


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def table(out: Path, drop=("wall_s",)) -> list[dict[str, str]]:
    with open(out / "sweep.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# --------------------------------------------------------------------------- configuration


def test_issue_config_parses_as_written(tmp_path):
    spec = sweep_grid.load_sweep_config(write(tmp_path / "g.toml", ISSUE_CONFIG))
    assert spec.axes == {"beta": [5.0, 10.0], "L": [100.0, 250.0]}
    assert spec.fixed == {"kind": "mfpt", "model": "optical-trap", "closure": "self-consistent", "coords": "x,phi"}
    assert [(p["beta"], p["L"]) for p in spec.points] == [(5, 100), (5, 250), (10, 100), (10, 250)]
    assert spec.scheduler == "pool" and spec.root_seed == 1


def test_ranges(tmp_path):
    text = ("[sweep]\nbeta = {start = 5, stop = 20, num = 4}\ntau_r = {start = 20, stop = 80, step = 20}\n"
            "n = {start = 100, stop = 300, num = 3}\nkind = \"mc\"\n")
    spec = sweep_grid.load_sweep_config(write(tmp_path / "r.toml", text))
    assert spec.axes["beta"] == [5.0, 10.0, 15.0, 20.0]
    assert spec.axes["tau_r"] == [20.0, 40.0, 60.0, 80.0]
    assert spec.axes["n"] == [100, 200, 300] and all(isinstance(v, int) for v in spec.axes["n"])
    assert len(spec.points) == 4 * 4 * 3
    bad = {"beta = {start = 5, stop = 20}": "a range", "beta = {start = 5, stop = 1, step = 1}": "step",
           "n = {start = 1, stop = 2, num = 3}": "int", "beta = {start = 5, stop = 20, nm = 3}": "'num'"}
    for line, words in bad.items():
        with pytest.raises(ParameterError, match=words):
            sweep_grid.load_sweep_config(write(tmp_path / "b.toml", f"[sweep]\n{line}\n"))


def test_unknown_key_names_nearest(tmp_path):
    with pytest.raises(ParameterError, match=r"betta.*did you mean 'beta'"):
        sweep_grid.load_sweep_config(write(tmp_path / "u.toml", "[sweep]\nbetta = [1, 2]\n"))


def test_flags_override_file(tmp_path):
    spec = sweep_grid.load_sweep_config(write(tmp_path / "g.toml", ISSUE_CONFIG),
                                   overrides={"L": 50.0, "scheduler": "serial", "seed": 3})
    assert spec.axes == {"beta": [5.0, 10.0]} and spec.fixed["L"] == 50.0
    assert spec.scheduler == "serial" and spec.root_seed == 3


def test_scheduler_parsing():
    assert sweep_grid.parse_scheduler("serial") == ("serial", None)
    assert sweep_grid.parse_scheduler("pool:3") == ("pool", 3)
    assert sweep_grid.parse_scheduler("local:2") == ("local", 2)
    assert sweep_grid.parse_scheduler("tcp://10.0.0.1:8786") == ("dask", "tcp://10.0.0.1:8786")
    with pytest.raises(ParameterError, match="scheduler"):
        sweep_grid.parse_scheduler("pool:0")


def test_point_seeds_are_spawned_children():
    children = np.random.SeedSequence(7).spawn(3)
    for i, child in enumerate(children):
        state = child.generate_state(2, dtype=np.uint32)
        assert sweep_grid.point_seed(7, i) == (int(state[0]) << 31) ^ int(state[1])
    assert len({sweep_grid.point_seed(7, i) for i in range(100)}) == 100


# --------------------------------------------------------------------------- running


def test_issue_config_runs_serially(tmp_path, capsys):
    cfg = write(tmp_path / "g.toml", ISSUE_CONFIG)
    code, out, err = run(["sweep", "--config", cfg, "--out", tmp_path / "o", "--scheduler", "serial", "--quiet"],
                         capsys)
    assert code == 0, err + out
    rows = table(tmp_path / "o")
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert [(r["beta"], r["L"]) for r in rows] == [("5.0", "100.0"), ("5.0", "250.0"), ("10.0", "100.0"),
                                                  ("10.0", "250.0")]
    for column in ("mfpt", "grid_error_estimate", "closure", "coords", "tau_r", "version", "seed", "kind", "error"):
        assert column in rows[0]
    mfpt = [float(r["mfpt"]) for r in rows]
    assert mfpt[0] > mfpt[2] and mfpt[1] > mfpt[0]  # stronger feedback is faster, a longer way slower
    assert json.loads((tmp_path / "o" / "provenance.json").read_text())["command"] == "sweep"


def _dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("scheduler", ["pool:2", pytest.param("local:2", marks=pytest.mark.skipif(
    not _dask_available(), reason="dask.distributed (optional extra) not installed"))])
def test_schedulers_give_identical_tables(tmp_path, capsys, scheduler):
    cfg = write(tmp_path / "mc.toml", MC_CONFIG + "\n")
    code, out, err = run(["sweep", "--config", cfg, "--out", tmp_path / "serial", "--scheduler", "serial",
                          "--quiet"], capsys)
    assert code == 0, err + out
    code, out, err = run(["sweep", "--config", cfg, "--out", tmp_path / "other", "--scheduler", scheduler,
                          "--quiet"], capsys)
    assert code == 0, err + out
    reference, other = table(tmp_path / "serial"), table(tmp_path / "other")
    assert len(reference) == 4
    assert reference == other  # bit-identical: every float is written with repr
    assert len({r["seed"] for r in reference}) == 4


def test_failing_point_is_recorded_and_sweep_continues(tmp_path, capsys):
    text = ('[sweep]\nkind = "mfpt"\nclosure = "coarse-grained"\nresolution = "coarse"\nL = 20\n'
            'coords = ["x", "x,phi", "x,y"]\n')
    cfg = write(tmp_path / "f.toml", text)
    code, out, _ = run(["sweep", "--config", cfg, "--out", tmp_path / "o", "--scheduler", "serial", "--quiet"],
                       capsys)
    assert code == 3  # the table is complete but some points failed
    rows = table(tmp_path / "o")
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert rows[1]["error"].startswith("ParameterError") and "coords" in rows[1]["error"]
    assert rows[1]["mfpt"] == "" and float(rows[2]["mfpt"]) == pytest.approx(float(rows[0]["mfpt"]), rel=1e-2)
    assert "point 1 failed" in out


def test_interrupted_sweep_resumes_without_loss_or_duplicates(tmp_path, capsys, monkeypatch):
    cfg = write(tmp_path / "mc.toml", MC_CONFIG)
    argv = ["sweep", "--config", cfg, "--out", tmp_path / "o", "--scheduler", "serial", "--quiet"]
    real, calls = sweep.run_point, []

    def interrupted(task):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(task["index"])
        return real(task)

    monkeypatch.setattr(sweep, "run_point", interrupted)
    code, _, err = run(argv, capsys)
    assert code == 130 and "resume" in err
    assert len(list((tmp_path / "o" / "points").glob("*.json"))) == 2
    assert not (tmp_path / "o" / "sweep.csv").exists()
    monkeypatch.setattr(sweep, "run_point", real)
    computed = []
    monkeypatch.setattr(sweep, "run_point", lambda task: computed.append(task["index"]) or real(task))
    code, out, _ = run([*argv, "--json"], capsys)
    assert code == 0
    assert sorted(computed) == [2, 3]  # finished points are kept, only the missing ones computed
    summary = json.loads(out)
    assert summary["loaded"] == 2 and summary["computed"] == 2
    monkeypatch.setattr(sweep, "run_point", real)
    code, _, _ = run(["sweep", "--config", cfg, "--out", tmp_path / "fresh", "--scheduler", "serial", "--quiet"],
                     capsys)
    assert table(tmp_path / "o") == table(tmp_path / "fresh")
    # a third run finds everything done
    code, out, _ = run([*argv, "--json"], capsys)
    assert json.loads(out)["computed"] == 0


def test_resume_removes_a_killed_writers_temporary_and_keeps_other_files(tmp_path, capsys):
    """A sweep killed while renaming a point into place leaves ``.<point>.json.<random>.tmp``; the
    resumed sweep deletes it (the folder's lock guarantees no live writer owns it)."""
    cfg = write(tmp_path / "mc.toml", MC_CONFIG.replace("x_min = [-50, -100]", ""))
    out = tmp_path / "o"
    argv = ["sweep", "--config", cfg, "--out", out, "--scheduler", "serial", "--quiet"]
    assert run(argv, capsys)[0] == 0
    points = out / "points"
    orphan = points / ".000001-0123456789ab.json.k2x9_q.tmp"
    orphan.write_text("{")
    notes = points / "notes.tmp"  # not a point temporary: left alone
    notes.write_text("mine")
    assert run(argv, capsys)[0] == 0
    assert not orphan.exists() and notes.read_text() == "mine"


@pytest.mark.skipif(sys.platform == "win32", reason="the folder lock is POSIX flock")
def test_second_sweep_into_a_folder_in_use_is_refused(tmp_path, capsys):
    import fcntl

    cfg = write(tmp_path / "mc.toml", MC_CONFIG.replace("x_min = [-50, -100]", ""))
    out = tmp_path / "o"
    argv = ["sweep", "--config", cfg, "--out", out, "--scheduler", "serial", "--quiet"]
    assert run(argv, capsys)[0] == 0
    before = sorted(p.name for p in (out / "points").iterdir())
    holder = os.open(out, os.O_RDONLY)  # another process's sweep, as the kernel sees it
    try:
        fcntl.flock(holder, fcntl.LOCK_EX)
        code, _, err = run(argv, capsys)
        assert code == 2 and "--out" in err and "another fpe sweep" in err
        # --force is refused too, before it clears anything of the running sweep's.
        other = write(tmp_path / "other.toml", MC_CONFIG.replace("x_min = [-50, -100]", "x_min = -70"))
        code, _, err = run(["sweep", "--config", other, "--out", out, "--scheduler", "serial", "--quiet", "--force"],
                           capsys)
        assert code == 2 and "another fpe sweep" in err
        assert sorted(p.name for p in (out / "points").iterdir()) == before
    finally:
        os.close(holder)
    assert run(argv, capsys)[0] == 0  # released: the same sweep resumes


def test_out_directory_policy(tmp_path, capsys):
    cfg = write(tmp_path / "mc.toml", MC_CONFIG.replace("x_min = [-50, -100]", ""))
    out = tmp_path / "o"
    out.mkdir()
    (out / "foreign.txt").write_text("x")
    base = ["sweep", "--config", cfg, "--out", out, "--scheduler", "serial", "--quiet"]
    code, _, err = run(base, capsys)
    assert code == 2 and "--force" in err
    code, _, _ = run([*base, "--force"], capsys)
    assert code == 0 and len(table(out)) == 2
    # a different grid into the same folder needs --force too, and then replaces the points
    code, _, err = run([*base, "--L", "15"], capsys)
    assert code == 2
    code, _, _ = run([*base, "--L", "15", "--force"], capsys)
    assert code == 0
    assert {r["L"] for r in table(out)} == {"15.0"}
    assert len(list((out / "points").glob("*.json"))) == 2


def test_killed_subprocess_resumes(tmp_path):
    """SIGKILL a real sweep after its first point file appears; the rerun completes it exactly once."""
    text = MC_CONFIG.replace("dynamics = \"linear\"", "dynamics = \"delayed\"").replace("n = 150", "n = 60")
    cfg = write(tmp_path / "k.toml", text.replace("x_min = [-50, -100]", "x_min = [-50, -60, -100]"))
    out = tmp_path / "o"
    argv = [sys.executable, "-m", "fpe", "sweep", "--config", str(cfg), "--out", str(out), "--scheduler", "serial",
            "--quiet", "--json"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any((out / "points").glob("*.json")) if (out / "points").is_dir() else False:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.01)
    proc.communicate(timeout=60)
    done_before = len(list((out / "points").glob("*.json")))
    assert done_before >= 1
    finished = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert finished.returncode == 0, finished.stderr
    summary = json.loads(finished.stdout)
    assert summary["loaded"] == done_before and summary["loaded"] + summary["computed"] == 6
    assert summary["computed"] >= 1  # it really was killed midway
    rows = table(out)
    assert [int(r["index"]) for r in rows] == list(range(6))
    assert len({r["point_id"] for r in rows}) == 6
    assert len(list((out / "points").glob("*.json"))) == 6
    assert not list(out.rglob("*.tmp"))


def test_assemble_table_is_sorted_and_tidy():
    records = [{"index": 1, "point_id": "b", "kind": "mc", "status": "ok", "error": "", "settings": {"beta": 2.0},
                "params": {"v0": 1.0}, "results": {"mfpt": 0.1}, "wall_s": 1.0, "version": "x", "seed": 5,
                "root_seed": 1},
               {"index": 0, "point_id": "a", "kind": "mc", "status": "error", "error": "E: boom",
                "settings": {"beta": 1.0}, "params": {}, "results": {}, "wall_s": 1.0, "version": "x", "seed": 4,
                "root_seed": 1}]
    rows = list(csv.DictReader(io.StringIO(sweep.assemble_table(records, ["beta"]))))
    assert [r["index"] for r in rows] == ["0", "1"]
    assert rows[0]["error"] == "E: boom" and rows[1]["mfpt"] == "0.1" and rows[0]["mfpt"] == ""
