"""One result protocol for every result type; failed or unresolved results exit 3 and are never extrapolated.

Every result object has ``status``, ``success``, ``message``, ``provenance``, ``mfpt`` (where it has a
mean) and ``wall_s``; ``summary()`` passes strict JSON (``allow_nan=False``) and ``save``/``load``
give back an equal object.  The command-line tests are the defects they fix: a distribution that
stopped before anything arrived printed a mean of 3792 (7e56 at ``--t-max 1e-9``) and exited 0; a
Monte Carlo run with 79 % censored reported 5.8 +- 0.6 as its MFPT (uncensored: 87 +- 8); a failed
solve was Richardson-extrapolated; ``inf`` was written as the string ``"inf"``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from dataclasses import fields, replace

import numpy as np
import pytest
from oracles import drift_diffusion_1d, wall_target_generator

import fpe
import fpe.engine.backward as backward
from fpe.app.cli import main
from fpe.engine.errors import ParameterError
from fpe.engine.finite_difference import finite_difference_mfpt
from fpe.engine.geometry import Disk, Geometry
from fpe.engine.io import json_dumps, to_jsonable
from fpe.engine.results import Provenance, Result, ResultBase, load_result
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters
from fpe.models.solve import optical_trap_channel, optical_trap_mfpt, refined_mfpt
from langevin_check.free_abp import simulate_free_abp
from langevin_check.obstacles import simulate_geometry
from langevin_check.runner import simulate_first_passage
from langevin_check.statistics import TAIL_FIT_MAX_SURVIVAL, censored_mean

TRAP = ["--beta", "10", "--L", "20", "--x-min", "-50", "--resolution", "coarse"]


@pytest.fixture(autouse=True)
def _numpy_default_underflow():
    """The CLI runs with numpy's defaults, where the wall-layer diagnostic's harmless underflow is silent."""
    with np.errstate(under="ignore"):
        yield


def _two_sink_generator(n: int) -> fpe.Generator:
    """dX = 0.3 dt + sqrt(2 0.5) dW on [-1, 1], absorbing into "left" and "right"."""
    return fpe.assemble_generator(fpe.Grid((fpe.uniform_axis("x", -1.0, 1.0, n),)), drift_diffusion_1d(0.3, 0.5),
                                  {"x": (fpe.Absorbing("left"), fpe.Absorbing("right"))})


def _all_results() -> dict[str, ResultBase]:
    gen = wall_target_generator(24, v=1.0, D=0.5)
    trap = OpticalTrapParameters(beta=10.0, L=20.0, x_min=-50.0)
    nudging = PhotonNudgingParameters(L=5.0, outer_radius=12.0, outer_boundary="absorbing", d_trans=0.005)
    fd_grid = fpe.Grid((fpe.uniform_axis("x", -1.0, 1.0, 40),))
    fd_boundaries = {"x": (fpe.Reflecting(), fpe.Absorbing("target"))}
    return {
        "MFPTResult": fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=2),
        "ArrivalTimeDistribution": fpe.arrival_time_distribution(gen, {"x": 0.0}, n_eval=40),
        "FiniteDifferenceMFPT": finite_difference_mfpt(fd_grid, drift_diffusion_1d(1.0, 0.5), fd_boundaries,
                                                       initial={"x": 0.0}),
        "ModelMFPT": optical_trap_mfpt(trap, closure="linear", resolution="coarse"),
        "ChannelStatistics": optical_trap_channel(trap, closure="self-consistent", resolution="coarse"),
        "MonteCarloResult": simulate_first_passage(trap, dynamics="coarse-grained", n=50, dt=0.05, seed=1,
                                                   x_min=-50.0),
        "MonteCarloResult (censored)": simulate_first_passage(trap, dynamics="coarse-grained", n=50, dt=0.05,
                                                              seed=1, x_min=-50.0, t_max=1.0),
        "GeometryMonteCarlo": simulate_geometry(nudging, Geometry(obstacles=(Disk(2.0, 1.5, 0.5),)), n=40,
                                                dt=0.1, seed=1),
        "FreeABPMoments": simulate_free_abp(FreeABPParameters(), n=20, dt=0.05, t_max=1.0, seed=1, stride=5),
        "ForwardSolution": fpe.propagate(gen, {"x": 0.0}, snapshots=(0.5,)),
    }


@pytest.fixture(scope="module")
def results():
    with np.errstate(under="ignore"):
        return _all_results()


def _same(a, b, where="result"):
    """Deep equality with NaN == NaN, exact for arrays and floats."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype.kind == b.dtype.kind, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, Provenance) or (hasattr(a, "__dataclass_fields__") and not isinstance(a, type)):
        assert type(a) is type(b), where
        for f in fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


EXPECTED = ("MFPTResult", "ArrivalTimeDistribution", "FiniteDifferenceMFPT", "ModelMFPT", "ChannelStatistics",
            "MonteCarloResult", "GeometryMonteCarlo", "FreeABPMoments", "ForwardSolution")


def test_every_result_type_is_covered(results):
    assert {type(r).__name__ for r in results.values()} == set(EXPECTED)
    # every ResultBase subclass defined in the package is in the list above
    def subclasses(cls):
        return {c for s in cls.__subclasses__() for c in (s, *subclasses(s))}
    assert {c.__name__ for c in subclasses(ResultBase)} <= set(EXPECTED)


@pytest.mark.parametrize("name", [*EXPECTED, "MonteCarloResult (censored)"])
def test_result_protocol(results, name, tmp_path):
    result = results[name]
    assert isinstance(result, Result)
    assert isinstance(result.status, int) and isinstance(result.message, str) and result.message
    assert result.success is (result.status == 0)
    assert isinstance(result.provenance, Provenance)
    json.dumps(result.provenance.to_dict(), allow_nan=False)
    # one name for the wall time, and for the mean where a result has one
    assert isinstance(result.wall_s, float)
    assert not hasattr(result, "wall_seconds")
    if name not in ("ChannelStatistics", "FreeABPMoments", "ForwardSolution"):
        assert isinstance(result.mfpt, float)
    summary = result.summary()
    text = json.dumps(summary, allow_nan=False)  # strict JSON: no NaN/inf
    assert {"kind", "status", "success", "message"} <= set(summary)
    assert summary["kind"] == type(result).__name__ and summary["status"] == result.status
    assert json.loads(text) == summary
    npz, js = result.save(tmp_path / "sub" / "r")
    assert npz.exists() and js.exists()
    record = json.loads(js.read_text())
    assert record["summary"] == summary and record["kind"] == type(result).__name__
    # results without a provenance field derive it on access, with a fresh creation time
    saved = {k: v for k, v in record["provenance"].items() if k != "created"}
    assert saved == {k: v for k, v in json.loads(json.dumps(result.provenance.to_dict())).items() if k != "created"}
    back = type(result).load(tmp_path / "sub" / "r.json")
    _same(result, back)
    _same(result, load_result(tmp_path / "sub" / "r"))


def test_load_refuses_another_kind(results, tmp_path):
    results["MFPTResult"].save(tmp_path / "m")
    with pytest.raises(ParameterError, match="MonteCarloResult"):
        type(results["MonteCarloResult"]).load(tmp_path / "m")


def test_a_censored_monte_carlo_run_without_its_median_has_no_mfpt(results):
    """With more than half still racing the arrivals are the early ones: no tail fit, no MFPT, status 1."""
    censored = results["MonteCarloResult (censored)"]
    assert censored.censored_fraction > TAIL_FIT_MAX_SURVIVAL
    assert censored.status == 1 and not censored.success and math.isnan(censored.mfpt)
    assert "restricted mean" in censored.message and "lower bound" in censored.message
    summary = censored.summary()
    assert summary["mfpt"] is None and summary["restricted_mean"] == pytest.approx(censored.restricted_mean)
    # the MFPT of the uncensored run of the same seed is far above the restricted mean
    assert results["MonteCarloResult"].mfpt > censored.restricted_mean


def test_censored_mean_fits_a_tail_only_after_half_arrived(rng):
    times = rng.exponential(3.0, 4000)
    for t_max, fitted in ((1.0, False), (5.0, True)):  # S(t_max) = 0.72 and 0.19
        kept = times[times <= t_max]
        summary = censored_mean(kept, censored=times.size - kept.size, t_max=t_max)
        assert math.isfinite(summary.extrapolated_mean) is fitted
        assert summary.restricted_mean < 3.0


def test_one_json_converter_writes_null_for_non_finite_numbers():
    payload = {"paper_formula": math.inf, "low": -math.inf, "nan": float("nan"), "n": np.float64(np.inf),
               "q": {0.5: 1.0}, "t": (1, 2)}
    clean = to_jsonable(payload)
    assert clean == {"paper_formula": None, "low": None, "nan": None, "n": None, "q": {"0.5": 1.0}, "t": [1, 2]}
    assert json.loads(json_dumps(payload)) == clean
    from fpe.app.config import json_dumps as cli_json_dumps

    assert cli_json_dumps(payload) == json_dumps(payload)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_model_mfpt_summary_writes_an_infinite_paper_formula_as_null():
    """``fpe mfpt --beta 0``: the paper's formula 2L/(v0^2 beta delta) is infinite; JSON null, not "inf"."""
    result = optical_trap_mfpt(OpticalTrapParameters(beta=10.0, L=20.0, x_min=-50.0), resolution="coarse",
                               extrapolate=False)
    text = json_dumps(replace(result, paper_formula=math.inf).summary())
    assert json.loads(text)["paper_formula"] is None and '"inf"' not in text


def test_arrival_that_stopped_before_anything_arrived_states_no_mean_and_exits_3():
    code, out, err = _run(["arrival", *TRAP, "--t-max", "1", "--json"])
    summary = json.loads(out)
    assert code == 3
    assert summary["status"] == 1 and summary["success"] is False
    assert summary["mean"] is None and summary["mfpt"] is None and summary["std"] is None
    assert summary["survival_end"] > 0.99 and summary["arrived_fraction"] < 0.01
    assert 0.0 < summary["mean_truncated"] <= summary["t_end"] * (1 + 1e-12)
    assert err.count("\n") == 1 and "t_max" in err  # one line naming the reason
    code, out, err = _run(["arrival", *TRAP, "--t-max", "1"])
    assert code == 3 and "no mean" in out and "mean 3" not in out


def test_a_mostly_censored_monte_carlo_run_exits_3_with_the_restricted_mean():
    code, out, err = _run(["mc", "--beta", "10", "--L", "20", "--n", "200", "--t-max", "3", "--dt", "0.05",
                           "--workers", "1", "--backend", "numpy", "--quiet"])
    assert code == 3
    assert out.startswith("no MFPT") and "restricted mean E[min(T, t_max)]" in out and "lower bound" in out
    assert err.count("\n") == 1 and "no MFPT" in err


class _PerturbedSolver:
    """A linear solver whose solutions are 1 % off (a broken solve that still passes its own checks)."""

    def __init__(self, solver):
        self._solver = solver

    def solve(self, b, **kwargs):
        return 1.01 * self._solver.solve(b, **kwargs)

    def __getattr__(self, name):
        return getattr(self._solver, name)


def _break_first_solver(monkeypatch):
    """Perturb the solver of the first grid that is solved (refined_mfpt solves the coarsest first)."""
    real = backward.generator_solver
    calls = []

    def broken(generator, method, rtol, **options):
        calls.append(generator.size)
        solver = real(generator, method, rtol, **options)
        return _PerturbedSolver(solver) if len(calls) == 1 else solver

    monkeypatch.setattr(backward, "generator_solver", broken)
    return calls


def test_a_failed_solve_is_never_extrapolated(monkeypatch):
    started = 0.0
    common = dict(factors=[4, 2, 1], moments=1, method="direct", paper_formula=math.nan, closure="-", coords="x",
                  resolution="custom", started=started)
    good = refined_mfpt(lambda f: _two_sink_generator(96 // f), {"x": 0.0}, **common)
    assert good.success and good.extrapolated
    _break_first_solver(monkeypatch)
    bad = refined_mfpt(lambda f: _two_sink_generator(96 // f), {"x": 0.0}, **common)
    # the coarsest grid's splitting probabilities sum to 1.01: its status fails, so nothing is extrapolated
    assert bad.refinement[0]["status"] == 1 and bad.status == 1 and not bad.success
    assert not bad.extrapolated and bad.mfpt == bad.mfpt_grid == good.mfpt_grid
    assert "not extrapolated" in bad.message and "sum to" in bad.message
    assert json.loads(json_dumps(bad.summary()))["success"] is False


def test_a_forced_solver_failure_exits_3(monkeypatch):
    """``fpe mfpt`` of photon nudging with an absorbing outer circle (two sinks) and a broken coarse solve."""
    argv = ["mfpt", "--model", "photon-nudging", "--alpha0", "30", "--L", "5", "--outer-radius", "20",
            "--outer-boundary", "absorbing", "--resolution", "coarse", "--json"]
    calls = _break_first_solver(monkeypatch)
    code, out, err = _run(argv)
    assert calls, "the solver was not called"
    summary = json.loads(out)
    assert code == 3, err
    assert summary["status"] == 1 and summary["extrapolated"] is False
    assert summary["mfpt"] == summary["mfpt_grid"]
    assert err.count("\n") == 1 and "failed" in err and "sum to" in err


def test_a_sweep_point_whose_result_failed_is_recorded_failed_and_exits_3(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text('[sweep]\nkind = "mc"\nL = 20\nn = 60\ndt = 0.05\nt_max = [3.0]\n')
    code, out, _ = _run(["sweep", "--config", str(config), "--out", str(tmp_path / "out"), "--scheduler", "serial",
                         "--quiet"])
    assert code == 3 and "no MFPT" in out
    record = json.loads(next((tmp_path / "out" / "points").glob("*.json")).read_text())
    assert record["status"] == "failed" and "restricted mean" in record["error"]
    assert record["results"]["mfpt"] is None and record["results"]["restricted_mean"] > 0
