"""The ``fpe`` command under hostile input: clean exit codes, one-line messages, no tracebacks, no hangs.

The table runs each command in-process through :func:`fpe.app.cli.main` (fast)
with captured output; rows that could hang or need signals run as
subprocesses with a 10 s timeout.  Every row asserts: the expected exit code,
the expected words in stdout+stderr, no "Traceback", and a wall time under 10 s.
A row expecting exit 0 also names the words of a real result, so exit 0 with
garbage cannot pass.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import pytest

from fpe.app import cli
from fpe.app.output import check_output_dir, listing, open_output_dir
from fpe.engine.errors import ParameterError
from langevin_check import engine

ROW_TIMEOUT_S = 10.0
FAST = ["--L", "20", "--resolution", "coarse"]
MC_FAST = ["--L", "20", "--n", "40", "--dt", "0.05", "--x-min", "-50", "--workers", "1", "--backend", "numpy"]

CONFIGS = {
    "good.toml": "beta = 10\nL = 20\nresolution = 'coarse'\n",
    "unknown_key.toml": "betta = 10\n",
    "wrong_type.toml": "beta = 'ten'\n",
    "syntax.toml": "beta = = 10\n",
    "bad_table.toml": "[nosuch]\nbeta = 10\n",
    "negative_L.toml": "L = -3\n",
    "sweep_range_key.toml": "[sweep]\nbeta = {start = 1, stop = 2, nun = 2}\n",
    "sweep_huge.toml": "[sweep]\nbeta = {start = 0, stop = 10, step = 1e-9}\n",
    "sweep_dt.toml": "[sweep]\nkind = 'mc'\nL = 20\nn = 20\ndt = [0.05, 0.03]\n",
    "sweep_bad_kind.toml": "[sweep]\nkind = ['mfpt', 'nope']\nL = 20\n",
    "sweep_ok.toml": "[sweep]\nkind = 'mfpt'\nL = 20\nresolution = 'coarse'\nbeta = [10]\n",
    "sweep_bad_value.toml": "[sweep]\nkind = 'mfpt'\nL = 20\nresolution = 'coarse'\nbeta = [10, -1]\n",
    "sweep_two_models.toml": "[sweep]\nmodel = ['optical-trap', 'photon-nudging']\nbeta = 10\nL = 20\n",
    "sweep_mfpt_n.toml": "[sweep]\nkind = 'mfpt'\nL = 20\nn = 100\nresolution = 'coarse'\n",
    "twice.toml": "L = 20\n[mfpt]\nL = 30\n",
}


def _setup(tmp: Path) -> None:
    for name, text in CONFIGS.items():
        (tmp / name).write_text(text, encoding="utf-8")
    (tmp / "afile").write_text("not a folder\n", encoding="utf-8")
    (tmp / "binary.toml").write_bytes(b"\xff\xfe\x00beta\x00=\x9c\x00")
    (tmp / "adir.toml").mkdir()
    (tmp / "nonempty").mkdir()
    (tmp / "nonempty" / "mfpt.json").write_text("{}", encoding="utf-8")
    (tmp / "foreign").mkdir()
    (tmp / "foreign" / "notes.txt").write_text("mine\n", encoding="utf-8")


def run_inprocess(argv: list[str]) -> tuple[int, str, float]:
    """(exit code, stdout + stderr, wall seconds) of ``fpe argv`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse errors and --version
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except Exception:
            code = -1
            err.write(traceback.format_exc())
    return code, out.getvalue() + err.getvalue(), time.perf_counter() - start


def run_subprocess(argv: list[str], cwd: Path) -> tuple[int, str, float]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "fpe", *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=ROW_TIMEOUT_S, env=env)
    return proc.returncode, proc.stdout + proc.stderr, time.perf_counter() - start


# (argv, expected exit code, words expected in stdout+stderr (case-insensitive)); "sub:" = subprocess.
ROWS = [
    # --- the parser
    ([], 2, ["command"]),
    (["nosuch"], 2, ["invalid choice"]),
    (["mfpt", "--beta", "abc"], 2, ["invalid float"]),
    (["mfpt", "--closure", "nope"], 2, ["invalid choice"]),
    (["mfpt", "--resolution", "ultra"], 2, ["invalid choice"]),
    (["mfpt", "--bogus", "1"], 2, ["unrecognized"]),
    (["mc", "--n", "1.5"], 2, ["invalid int"]),
    (["mc", "--n", "10000000000", "--L", "20"], 2, ["n=", "particles per run"]),
    (["mc", "--workers", "100000", "--L", "20", "--n", "10"], 2, ["workers=", "usable cores"]),
    (["sweep", "--kind", "nope"], 2, ["invalid choice"]),
    (["--version"], 0, ["fpe-arrival"]),
    (["info"], 0, ["exit codes", "130", "143", "optical-trap defaults"]),
    (["info", "--json"], 0, ['"143"', '"130"', '"version"']),
    (["figures", "--list"], 0, ["3et", "validity_map"]),
    # --- parameter values
    (["mfpt", "--beta", "-1", *FAST], 2, ["beta"]),
    (["mfpt", *FAST[:0], "--L", "0"], 2, ["L"]),
    (["mfpt", "--L", "-5"], 2, ["L"]),
    (["mfpt", "--tau-r", "0", *FAST], 2, ["tau_r"]),
    (["mfpt", "--delay", "0", *FAST], 2, ["delay"]),
    (["mfpt", "--beta", "nan", *FAST], 2, ["beta"]),
    (["mfpt", "--beta", "inf", *FAST], 2, ["beta"]),
    (["mfpt", "--coords", "y,phi"], 2, ["coords", "fpe steady"]),
    (["arrival", "--coords", "y,phi"], 2, ["coords", "fpe steady"]),
    (["mfpt", "--coords", "q,r"], 2, ["coords"]),
    (["arrival", "--forward", "split", "--closure", "coarse-grained", *FAST], 2, ["coarse-grained", "--forward"]),
    (["mfpt", "--obstacle", "1,2"], 2, ["obstacle"]),
    (["mfpt", "--obstacle", "5,0,1"], 2, ["photon-nudging"]),
    (["mfpt", "--model", "photon-nudging", "--alpha0", "-10"], 2, ["alpha0"]),
    (["mfpt", "--model", "photon-nudging", "--capture-radius", "0"], 2, ["capture_radius"]),
    (["mc", "--dt", "0.03", *MC_FAST[:4]], 2, ["dt"]),
    (["mc", "--dt", "0", "--L", "20"], 2, ["dt"]),
    (["mc", "--dt", "1e-300", "--L", "20", "--n", "10"], 2, ["dt", "history"]),
    (["mc", "--n", "0", "--L", "20"], 2, ["n"]),
    (["mc", "--n", "-5", "--L", "20"], 2, ["n"]),
    (["mc", "--workers", "0", *MC_FAST[:6]], 2, ["workers"]),
    (["mc", "--t-max", "-1", *MC_FAST[:6]], 2, ["t_max"]),
    (["mc", "--checkpoint", "afile", *MC_FAST], 2, ["checkpoint"]),
    (["mc", "--checkpoint", "afile/sub", *MC_FAST], 2, ["--checkpoint", "below it"]),
    (["mc", "--checkpoint", "/proc/fpe-ck", *MC_FAST], 2, ["--checkpoint", "cannot write"]),
    (["mc", "--checkpoint", "", *MC_FAST], 2, ["--checkpoint"]),
    (["steady", "--beta", "-1"], 2, ["beta"]),
    (["demo", "--n", "0", "--out", "demo_rejected"], 2, ["n"]),
    (["demo", "--dt", "0.03", "--out", "demo_rejected"], 2, ["dt"]),
    # --- --out, checked before any work
    (["mfpt", "--out", "", *FAST], 2, ["--out", "empty"]),
    (["mfpt", "--out", "afile", *FAST], 2, ["--out", "is a file"]),
    (["mfpt", "--out", "afile/sub", *FAST], 2, ["--out", "below it"]),
    (["mfpt", "--out", "/proc/fpe-out", *FAST], 2, ["--out", "cannot write"]),
    (["mfpt", "--out", "nonempty", *FAST], 2, ["--out", "--force"]),
    (["mfpt", "--out", "foreign", *FAST], 2, ["--out", "--force"]),
    (["mc", "--out", "afile/sub", *MC_FAST], 2, ["--out", "below it"]),
    (["mc", "--out", "/proc/fpe-out", *MC_FAST], 2, ["--out", "cannot write"]),
    (["arrival", "--out", "nonempty", *FAST], 2, ["--out", "--force"]),
    (["steady", "--out", "afile"], 2, ["--out"]),
    (["validate", "--out", "nonempty", *FAST, "--n", "10"], 2, ["--out", "--force"]),
    (["validate", "--closure", "delayed", *FAST, "--n", "10"], 2, ["--closure", "delayed"]),
    (["figures", "--only", ",,", "--out", "figs"], 2, ["--only"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", "sw", "--scheduler", "tcp://"], 2, ["--scheduler"]),
    (["demo", "--out", "afile"], 2, ["--out", "is a file"]),
    (["demo", "--out", "afile/sub"], 2, ["--out", "below it"]),
    (["figures", "--only", "et", "--quick", "--out", "afile"], 2, ["--out", "is a file"]),
    (["figures", "--only", "et", "--quick", "--out", "afile/sub"], 2, ["--out", "below it"]),
    (["figures", "--only", "nope", "--out", "figs"], 2, ["only"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", "afile"], 2, ["--out"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", "afile/sub"], 2, ["--out", "below it"]),
    # --- TOML configs
    (["mfpt", "--config", "missing.toml"], 2, ["config"]),
    (["mfpt", "--config", "unknown_key.toml"], 2, ["betta", "did you mean"]),
    (["mfpt", "--config", "wrong_type.toml"], 2, ["beta"]),
    (["mfpt", "--config", "syntax.toml"], 2, ["config"]),
    (["mfpt", "--config", "bad_table.toml"], 2, ["nosuch"]),
    (["mfpt", "--config", "negative_L.toml"], 2, ["L"]),
    (["sweep", "--out", "sw"], 2, ["--config", "[sweep]"]),
    (["sweep", "--config", "sweep_range_key.toml", "--out", "sw"], 2, ["nun", "did you mean"]),
    (["sweep", "--config", "sweep_bad_kind.toml", "--out", "sw"], 2, ["nope"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", "sw", "--scheduler", "bogus"], 2, ["scheduler"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", "sw_tcp", "--scheduler", "tcp://127.0.0.1:1"], 2,
     ["--scheduler", "tcp://127.0.0.1:1"]),
    (["sweep", "--config", "sweep_ok.toml", "--out", ""], 2, ["--out"]),
    # --- defaults and silent answers
    (["mfpt", *FAST, "--json"], 0, ['"closure": "self-consistent"', '"validity"']),
    (["mfpt", "--tau-r", "1e-6", *FAST], 2, ["--tau-r"]),
    (["steady"], 0, ["stationary <y^2>", "error estimate 0."]),  # the default channel is confined
    (["mfpt", "--x-min=-1e6", *FAST], 2, ["L/10"]),
    (["mfpt", "--x-min", "-1e6", *FAST], 2, ["L/10"]),
    (["mfpt", "--phi0", "-1e-3", *FAST], 0, ["mean arrival time", "validity"]),
    (["arrival", *FAST, "--t-max", "1"], 3, ["survival", "t_max"]),
    (["arrival", *FAST, "--t-max", "1e-9"], 3, ["survival", "t_max"]),
    (["mc", "--L", "20", "--n", "200", "--t-max", "3", "--dt", "0.05", "--backend", "numpy", "--workers", "1"], 3,
     ["no MFPT", "restricted mean"]),
    (["mfpt", "--beta", "0", *FAST, "--json"], 0, ['"paper_formula": null']),
    (["mc", "--dynamics", "coarse-grained", "--phi0", "1", *MC_FAST], 2, ["phi0"]),
    (["steady", "--L", "5"], 2, ["--L"]),
    (["mfpt", "--config", "adir.toml"], 2, ["directory"]),
    (["mfpt", "--config", "binary.toml"], 2, ["UTF-8"]),
    (["mfpt", "--config", "twice.toml"], 2, ["set once"]),
    (["sweep", "--config", "sweep_huge.toml", "--out", "sw"], 2, ["at most"]),
    (["sweep", "--config", "sweep_dt.toml", "--out", "sw"], 2, ["dt", "integer"]),
    (["sweep", "--config", "sweep_two_models.toml", "--out", "sw"], 2, ["beta"]),
    (["sweep", "--config", "sweep_mfpt_n.toml", "--out", "sw"], 2, ["n=100", "kind mfpt"]),
    # --- results that must be real (exit 0 names the numbers)
    (["mfpt", *FAST, "--json"], 0, ['"mfpt"', '"grid_error_estimate"']),
    (["mfpt", *FAST, "--out", "fresh"], 0, ["mean arrival time", "results written to fresh"]),
    (["mc", *MC_FAST, "--json"], 0, ['"mfpt"', '"sem"', '"arrived_fraction"']),
    (["mfpt", "--config", "good.toml"], 0, ["mean arrival time"]),
]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    _setup(tmp_path)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _row_id(row) -> str:
    return " ".join(row[0])[:60] or "(no arguments)"


@pytest.mark.parametrize(("argv", "code", "words"), ROWS, ids=[_row_id(r) for r in ROWS])
def test_adversarial_row(workdir, argv, code, words):
    got, text, wall = run_inprocess(argv)
    assert "Traceback" not in text, text
    assert got == code, text
    low = text.lower()
    for word in words:
        assert word.lower() in low, f"{word!r} not in {text!r}"
    assert wall < ROW_TIMEOUT_S, f"{wall:.1f} s"
    if code == 2 and "usage:" not in text and argv[:1] in (["mfpt"], ["arrival"], ["steady"], ["mc"]):
        # one line naming the problem, never a dump (argparse's own errors print the usage first)
        assert len([line for line in text.splitlines() if line.strip()]) <= 3, text


def test_table_is_large_enough():
    assert len(ROWS) >= 60


# --------------------------------------------------------------------------- item by item

def _forbid(monkeypatch, module: str, name: str) -> None:
    def computed(*args, **kwargs):
        raise AssertionError(f"{name} ran although --out was unusable")

    monkeypatch.setattr(f"{module}.{name}", computed)


@pytest.mark.parametrize("out", ["nonempty", "afile/sub", "/proc/fpe-out", ""])
def test_out_is_checked_before_any_work(workdir, monkeypatch, out):
    _forbid(monkeypatch, "fpe.app.commands", "solve_mfpt")
    _forbid(monkeypatch, "fpe.app.commands", "run_monte_carlo")
    _forbid(monkeypatch, "fpe.app.validate", "run_validation")
    for argv in (["mfpt", *FAST], ["mc", *MC_FAST], ["validate", *FAST, "--n", "10"]):
        code, text, _ = run_inprocess([*argv, "--out", out])
        assert code == 2 and "--out" in text and "Traceback" not in text, text


def test_rejected_demo_parameter_leaves_no_folder(workdir):
    code, _text, _ = run_inprocess(["demo", "--n", "0", "--out", "demo_rejected"])
    assert code == 2
    assert not (workdir / "demo_rejected").exists()


def test_demo_progress_goes_to_stderr(workdir):
    """stdout of ``fpe demo --json`` is only the JSON: the progress lines are on stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(["demo", "--n", "0", "--json", "--out", "demo_rejected"])
    assert code == 2
    assert out.getvalue() == ""
    assert "fpe demo: optical trap" in err.getvalue()


@pytest.mark.slow
def test_demo_json_is_the_only_stdout(tmp_path):
    """``fpe demo --json | python -m json.tool`` works: stdout holds the JSON alone (minutes)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "fpe", "demo", "--L", "20", "--n", "100", "--json", "--out", "d"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert {m["method"] for m in summary["methods"]} >= {"delayed", "self-consistent"}
    assert "fpe demo: optical trap" in proc.stderr and "Traceback" not in proc.stderr


def test_force_replaces_the_results_of_another_command(workdir):
    assert run_inprocess(["mfpt", *FAST, "--out", "mix"])[0] == 0
    assert (workdir / "mix" / "mfpt.json").exists()
    recorded = json.loads((workdir / "mix" / "provenance.json").read_text())["files"]
    assert "mfpt.json" in recorded and "provenance.json" in recorded
    code, text, _ = run_inprocess(["mc", *MC_FAST, "--out", "mix"])
    assert code == 2 and "--force" in text
    code, text, _ = run_inprocess(["mc", *MC_FAST, "--out", "mix", "--force"])
    assert code == 0, text
    assert sorted(os.listdir(workdir / "mix")) == ["arrival_times.npz", "provenance.json"]


def test_sweep_force_replaces_other_results(workdir):
    assert run_inprocess(["mfpt", *FAST, "--out", "mix"])[0] == 0
    code, text, _ = run_inprocess(["sweep", "--config", "sweep_ok.toml", "--out", "mix", "--scheduler", "serial"])
    assert code == 2 and "--force" in text
    (workdir / "mix" / "notes.txt").write_text("mine\n", encoding="utf-8")
    code, text, _ = run_inprocess(["sweep", "--config", "sweep_ok.toml", "--out", "mix", "--scheduler", "serial",
                                   "--force"])
    assert code == 0, text
    assert sorted(os.listdir(workdir / "mix")) == ["notes.txt", "points", "provenance.json", "sweep.csv",
                                                   "sweep.json"]


def test_force_removes_nothing_from_a_folder_no_fpe_command_wrote(workdir):
    (workdir / "mine").mkdir()
    (workdir / "mine" / "summary.json").write_text("{}", encoding="utf-8")  # an fpe name, but the user's file
    code, text, _ = run_inprocess(["mfpt", *FAST, "--out", "mine", "--force"])
    assert code == 0, text
    assert (workdir / "mine" / "summary.json").read_text() == "{}"


def test_force_never_deletes_foreign_files(workdir):
    code, text, _ = run_inprocess(["mfpt", *FAST, "--out", "foreign", "--force"])
    assert code == 0, text
    assert (workdir / "foreign" / "notes.txt").read_text() == "mine\n"
    record = json.loads((workdir / "foreign" / "provenance.json").read_text())
    assert "notes.txt" not in record["files"] and "mfpt.json" in record["files"]
    code, text, _ = run_inprocess(["mc", *MC_FAST, "--out", "foreign", "--force"])
    assert code == 0, text
    assert sorted(os.listdir(workdir / "foreign")) == ["arrival_times.npz", "notes.txt", "provenance.json"]


def test_checkpoint_folder_may_be_the_out_folder(workdir):
    argv = ["mc", *MC_FAST, "--checkpoint", "same", "--out", "same", "--json"]
    code, text, _ = run_inprocess(argv)
    assert code == 0, text
    first = json.loads(text.strip().splitlines()[-1])
    chunks = sorted(p.name for p in (workdir / "same").glob("chunk_*.npz"))
    assert chunks and (workdir / "same" / "arrival_times.npz").exists()
    # The rerun resumes from its own checkpoint (and --force replaces only the record).
    code, text, _ = run_inprocess([*argv, "--force"])
    assert code == 0, text
    again = json.loads(text.strip().splitlines()[-1])
    assert again["mfpt"] == first["mfpt"] and again["chunks_loaded"] == first["n_chunks"]
    assert sorted(p.name for p in (workdir / "same").glob("chunk_*.npz")) == chunks
    # Without --force the finished record is still protected.
    code, text, _ = run_inprocess(argv)
    assert code == 2 and "--force" in text


def test_validate_strict_with_every_check_na_is_not_consistent(workdir, monkeypatch):
    from dataclasses import asdict

    from fpe.app import validate

    rows = [asdict(validate.ValidationRow(method=m, kind="fpe", mfpt=10.0, check="n/a"))
            for m in ("linear", "self-consistent")]
    rows.append(asdict(validate.ValidationRow(method="delayed", kind="mc", mfpt=float("nan"), check="reference")))
    report = {"model": "optical-trap", "params": {"beta": 10.0, "L": 20.0}, "rows": rows, "alarms": [],
              "alarm_z": 4.0, "notes": [], "mc": {}, "fpe": {},
              "mc_settings": {"n": 1, "dt": 0.02, "seed": 1, "t_max": None}}
    monkeypatch.setattr(validate, "run_validation", lambda settings, progress=None: report)
    code, text, _ = run_inprocess(["validate", *FAST, "--n", "1", "--strict"])
    assert code == 3, text
    assert "all consistent" not in text and "no check was possible" in text
    code, text, _ = run_inprocess(["validate", *FAST, "--n", "1"])
    assert code == 0 and "no check was possible" in text


def test_unreachable_dask_scheduler_fails_fast(workdir):
    pytest.importorskip("distributed")
    start = time.perf_counter()
    code, text, _ = run_inprocess(["sweep", "--config", "sweep_ok.toml", "--out", "sw_tcp",
                                   "--scheduler", "tcp://127.0.0.1:1"])
    wall = time.perf_counter() - start
    assert code == 2 and "Traceback" not in text, text
    assert len(text.strip().splitlines()) == 1, text
    assert wall < 8.0, f"{wall:.1f} s"


def test_output_helpers(tmp_path):
    assert check_output_dir(None) is None
    with pytest.raises(ParameterError, match="--out"):
        check_output_dir("   ")
    target = tmp_path / "a" / "b"
    assert check_output_dir(target) == target and not (tmp_path / "a").exists()  # checking creates nothing
    made = open_output_dir(target)
    assert made.is_dir()
    (made / "chunk_000000.npz").write_bytes(b"x")
    assert check_output_dir(made, keep=(made,)) == made  # its own checkpoint chunks are allowed
    assert listing(made, keep=(made,)) == []
    with pytest.raises(ParameterError, match="--force"):
        check_output_dir(made)


def test_messages_say_what_is_true(workdir):
    code, text, _ = run_inprocess(["info"])
    assert code == 0 and "130" in text and "143" in text

    source = Path(engine.__file__).read_text(encoding="utf-8")
    # clip='zero' is the default, so a blow-up never advises it
    assert "or use clip='zero' for the intensity" not in source
    assert "MFPT by " not in Path(cli.__file__).with_name("validate.py").read_text(encoding="utf-8")


def test_absorbing_outer_circle_reports_an_exit_time(workdir):
    code, text, _ = run_inprocess(["mfpt", "--model", "photon-nudging", "--L", "5", "--resolution", "coarse",
                                   "--outer-boundary", "absorbing", "--outer-radius", "20"])
    assert code == 0, text
    assert "mean exit time" in text and "mean arrival time" not in text
    assert "target" in text and "outer" in text and "capture" in text


# --------------------------------------------------------------------------- signals (subprocesses)

def _children(pid: int) -> list[int]:
    psutil = pytest.importorskip("psutil")
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pids: list[int]) -> list[int]:
    psutil = pytest.importorskip("psutil")
    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            pass
    return alive


def _start(argv: list[str], cwd: Path, *, new_group: bool = False) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    # A shell without job control starts background jobs (such as a CI run) with SIGINT ignored, and
    # the child would inherit that: it gets the default disposition, as under an interactive shell.
    return subprocess.Popen([sys.executable, "-m", "fpe", *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=new_group,
                            preexec_fn=_default_sigint)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for_workers(proc: subprocess.Popen, count: int, timeout: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(_children(proc.pid)) >= count:
            time.sleep(0.3)  # a signal may come during their imports: they ignore SIGINT from the start
            return _children(proc.pid)
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the workers did not start")


SLOW_SWEEP = "[sweep]\nkind = 'mc'\nL = 200\nn = 400000\ndt = 0.05\nx_min = -50\nbeta = [5, 10, 15, 20]\n"


@pytest.mark.parametrize(("sig", "code", "word"), [
    (signal.SIGTERM, 143, "SIGTERM"),
    pytest.param(signal.SIGINT, 130, "Ctrl-C", marks=pytest.mark.slow),  # ~10 s of worker start-up each
])
def test_signal_stops_a_pool_sweep_and_its_workers(tmp_path, sig, code, word):
    (tmp_path / "slow.toml").write_text(SLOW_SWEEP, encoding="utf-8")
    proc = _start(["sweep", "--config", "slow.toml", "--scheduler", "pool:2", "--out", "sw", "--quiet"], tmp_path,
                  new_group=True)
    workers = _wait_for_workers(proc, 2)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C in a terminal reaches the whole process group
    else:
        proc.send_signal(sig)  # SIGTERM to the driver alone (e.g. a batch system)
    out, err = proc.communicate(timeout=ROW_TIMEOUT_S)
    assert proc.returncode == code, err
    assert "Traceback" not in out + err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and word in lines[0] and "resume" in lines[0], err
    deadline = time.monotonic() + 5
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(workers), "worker processes survived"


@pytest.mark.parametrize(("sig", "code"), [
    (signal.SIGINT, 130),
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
])
def test_signal_during_mc_is_one_line(tmp_path, sig, code):
    proc = _start(["mc", "--L", "200", "--n", "400000", "--dt", "0.05", "--x-min", "-50", "--workers", "2",
                   "--checkpoint", "ck", "--quiet"], tmp_path, new_group=True)
    workers = _wait_for_workers(proc, 2)
    os.killpg(proc.pid, sig)
    out, err = proc.communicate(timeout=ROW_TIMEOUT_S)
    assert proc.returncode == code, err
    assert "Traceback" not in out + err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "ck" in lines[0], err
    deadline = time.monotonic() + 5
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(workers), "worker processes survived"
