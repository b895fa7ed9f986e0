"""The settings schema (fpe.app.settings): one source for flags, TOML keys, sweep axes and the docs table.

Also the input rules that the schema makes systematic: keys a command or model does not use are
refused, sweep grids are checked point by point before anything runs, and awkward values
(negative exponents, binary config files) give one-line exit-2 errors.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import fpe.app.commands as commands
import fpe.app.sweep as sweep
from fpe.app import settings as schema
from fpe.app.cli import build_parser, main
from fpe.app.config import load_config
from fpe.app.sweep_grid import load_sweep_config, point_id
from fpe.engine.errors import ParameterError
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

ROOT = Path(__file__).resolve().parents[1]
FAST = ["--closure", "coarse-grained", "--L", "20", "--resolution", "coarse"]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line(err: str, *words: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], (word, lines[0])


# --------------------------------------------------------------------------- the schema itself


def test_docs_table_is_the_generated_one():
    """docs/cli.md holds exactly the table the schema generates (regenerate: python -m fpe.app.settings ...)."""
    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert schema.replace_table(text) == text, "run: python -m fpe.app.settings --write-docs docs/cli.md"


def test_every_parameter_field_is_a_key_with_unit_and_default():
    for cls in (OpticalTrapParameters, PhotonNudgingParameters, FreeABPParameters):
        model = cls().to_dict()["model"]
        for f in dataclasses.fields(cls):
            key = f.metadata.get("key", f.name)
            setting = schema.SETTINGS[key]
            assert setting.field == f.name
            assert setting.help and setting.allowed
            if key != "rotation" or model != "photon-nudging":
                assert model in setting.models
                assert setting.default_for(model) == f.default or setting.default == f.default


def test_alpha0_names_say_the_unit():
    """The key alpha0 and the field alpha0_deg are degrees; alpha0_rad is radians."""
    setting = schema.SETTINGS["alpha0"]
    assert setting.unit == "degrees" and setting.field == "alpha0_deg"
    p = PhotonNudgingParameters(alpha0_deg=45.0)
    assert p.alpha0_rad == pytest.approx(math.pi / 4, rel=1e-15)
    assert p.alpha0 == p.alpha0_rad


@pytest.mark.parametrize("command", schema.COMMANDS)
def test_every_key_of_a_command_is_a_flag_and_a_toml_key(command, tmp_path):
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices[command]  # argparse has no public accessor
    dests = {a.dest for a in sub._actions} - {"help"}
    assert dests == set(schema.keys_for(command))
    assert set(schema.keys_for(command, toml=True)) == set(schema.keys_for(command)) - {"config"}


def test_sweep_axes_include_every_key_of_the_single_solves():
    """Every key that mfpt, arrival or mc read for the physics is a sweep axis (outer_boundary was missing)."""
    axes = set(schema.sweep_keys(scalar=False))
    run_only = {"workers", "backend", "checkpoint", "obstacle", "wall", "target", "json", "force", "config",
                "strict", "quiet", "seed", "out"}
    for kind in schema.KINDS:
        assert set(schema.keys_for(kind)) - run_only <= axes, kind
    assert "outer_boundary" in axes


def test_sweep_flag_outer_boundary_reaches_the_points(tmp_path, monkeypatch, capsys):
    """`fpe sweep --outer-boundary absorbing` used to be accepted and silently dropped."""
    seen = {}
    monkeypatch.setattr(sweep, "run_sweep", lambda spec, **_: seen.setdefault("spec", spec) and {})
    monkeypatch.setattr(sweep, "format_summary", lambda *a, **k: 0)
    cfg = tmp_path / "g.toml"
    cfg.write_text('[sweep]\nmodel = "photon-nudging"\nL = [5, 6]\nouter_radius = 40\n', encoding="utf-8")
    code, _, err = run(["sweep", "--config", cfg, "--out", tmp_path / "o", "--outer-boundary", "absorbing"], capsys)
    assert code == 0, err
    assert all(p["outer_boundary"] == "absorbing" for p in seen["spec"].points)


# --------------------------------------------------------------------------- round trip

#: A non-default value of every sweep axis (the test fails when a new key has none).
EXAMPLES = {
    "rotation": "3d", "closure": "linear", "coords": "x,phi", "resolution": "coarse", "phi0": 0.5,
    "beta": 7.5, "v0": 0.8, "eta0": 0.2, "tau_r": 50.0, "delay": 2.0, "d_trans": 0.01, "L": 15.0,
    "x_min": -40.0, "f0": 5.0, "alpha0": 45.0, "capture_radius": 1.5, "outer_radius": 30.0,
    "outer_boundary": "absorbing", "extrapolate": False, "plane_transport": "faces", "survival_tol": 1e-5,
    "forward": "split", "t_max": 500.0, "dynamics": "self-consistent", "orientation": "true", "clip": "raise",
    "n": 123, "dt": 0.05, "reflecting_wall": False,
}
#: Options of one run (not of the physics): the CLI may add them (workers), the sweep sets its own.
RUN_KEYS = {"workers", "seed", "quiet", "json", "out", "force", "backend", "checkpoint", "config"}


class _Captured(Exception):
    pass


def _capture(monkeypatch):
    """Replace the three solvers by a recorder of the settings they receive."""
    seen: list[dict] = []

    def record(settings, **options):
        seen.append({k: v for k, v in settings.items() if v is not None and k not in RUN_KEYS and v != []})
        raise _Captured

    for name in ("solve_mfpt", "solve_arrival", "run_monte_carlo"):
        monkeypatch.setattr(commands, name, record)
    return seen


def _toml(value):
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def _flag(key, value):
    setting = schema.SETTINGS[key]
    if setting.type is bool:
        return [setting.option] if value != setting.default else []
    return [setting.option, str(value)]


def _cases():
    for key in schema.sweep_keys(scalar=False):
        if key in ("kind", "model"):
            continue
        for kind in schema.KINDS:
            if kind in schema.SETTINGS[key].commands:
                yield key, kind


def test_every_axis_has_an_example():
    assert {k for k, _ in _cases()} == set(EXAMPLES)


@pytest.mark.parametrize(("key", "kind"), list(_cases()))
def test_key_round_trips_cli_toml_sweep(key, kind, tmp_path, monkeypatch):
    """The same settings reach the solver from a flag, from a TOML file and from a sweep point."""
    value = EXAMPLES[key]
    model = schema.SETTINGS[key].models[0]
    expected = {"model": model, key: value}
    seen = _capture(monkeypatch)

    with pytest.raises(_Captured):
        main([kind, "--model", model, *_flag(key, value), "--quiet"] if kind == "mc" else
             [kind, "--model", model, *_flag(key, value)])
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'[{kind}]\nmodel = "{model}"\n{key} = {_toml(value)}\n', encoding="utf-8")
    assert load_config(cfg, section=kind)[key] == value
    with pytest.raises(_Captured):
        main([kind, "--config", str(cfg)])
    grid = tmp_path / "grid.toml"
    grid.write_text(f'[sweep]\nkind = "{kind}"\nmodel = "{model}"\n{key} = [{_toml(value)}]\n', encoding="utf-8")
    spec = load_sweep_config(grid)
    (point,) = spec.points
    record = sweep.run_point({"index": 0, "point_id": point_id(point), "settings": point, "seed": 5,
                              "root_seed": 1})
    assert record["status"] == "error" and "_Captured" in record["error"]
    assert record["settings"][key] == value  # the point's record (and CSV row) carries the value
    cli, toml, swept = seen
    assert cli == toml == swept == expected, (cli, toml, swept)


@pytest.mark.parametrize(("model", "settings"), [
    ("optical-trap", {"beta": 7.5, "v0": 0.8, "eta0": 0.2, "tau_r": 50.0, "delay": 2.0, "d_trans": 0.01, "L": 15.0,
                      "x_min": -40.0, "closure": "coarse-grained", "resolution": "coarse"}),
    ("photon-nudging", {"v0": 0.12, "f0": 5.0, "alpha0": 45.0, "tau_r": 50.0, "delay": 2.0, "L": 5.0,
                        "capture_radius": 1.5, "outer_radius": 30.0, "outer_boundary": "absorbing",
                        "resolution": "coarse"}),
])
def test_sweep_point_and_single_command_agree(model, settings, tmp_path, capsys):
    """A real solve: the sweep row and `fpe mfpt --json` have the same parameters and the same MFPT."""
    argv = ["mfpt", "--model", model]
    for key, value in settings.items():
        argv += _flag(key, value)
    with np.errstate(under="ignore"):
        code, out, err = run([*argv, "--json"], capsys)
        assert code == 0, err
        single = json.loads(out)
        grid = tmp_path / "g.toml"
        grid.write_text("[sweep]\n" + f'model = "{model}"\n' + "".join(
            f"{k} = {_toml(v)}\n" for k, v in settings.items()), encoding="utf-8")
        spec = load_sweep_config(grid)
        (point,) = spec.points
        record = sweep.run_point({"index": 0, "point_id": point_id(point), "settings": point, "seed": None,
                                  "root_seed": 1})
    assert record["status"] == "ok", record["error"]
    for key, value in settings.items():
        field = schema.SETTINGS[key].field
        if field is not None:
            assert record["params"][field] == single["params"][field] == value, key
    assert record["results"]["mfpt"] == single["mfpt"]  # same code path, bit-identical


# --------------------------------------------------------------------------- defaults and refusals


def test_default_closure_is_self_consistent(capsys):
    assert schema.default("closure") == "self-consistent"
    code, out, err = run(["mfpt", "--L", "20", "--resolution", "coarse", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["closure"] == "self-consistent"


def test_negative_numbers_in_exponent_form_parse():
    args = build_parser().parse_args(["mfpt", "--x-min", "-1e6", "--phi0", "-1e-3", "--d-trans", "-.5"])
    assert (args.x_min, args.phi0, args.d_trans) == (-1e6, -1e-3, -0.5)
    args = build_parser().parse_args(["mc", "--t-max", "-2.5E+1"])
    assert args.t_max == -25.0


@pytest.mark.parametrize("content", [b"\x00\x01\x02\xff\xfe binary", "beta = 1 # \xe9\n".encode("latin-1")])
def test_binary_or_non_utf8_config_exit_2(content, tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(content)
    for argv in (["mfpt", "--config", cfg], ["sweep", "--config", cfg, "--out", tmp_path / "o"]):
        code, _, err = run(argv, capsys)
        assert code == 2
        one_line(err, "--config", "UTF-8")


def test_config_directory_exit_2(tmp_path, capsys):
    code, _, err = run(["mfpt", "--config", tmp_path], capsys)
    assert code == 2
    one_line(err, "--config", "directory")


def test_huge_sweep_range_is_refused_before_it_is_built(tmp_path, capsys):
    cfg = tmp_path / "g.toml"
    cfg.write_text("[sweep]\nbeta = {start = 0, stop = 10, step = 1e-9}\n", encoding="utf-8")
    code, _, err = run(["sweep", "--config", cfg, "--out", tmp_path / "o"], capsys)
    assert code == 2
    one_line(err, "beta", str(schema.MAX_SWEEP_POINTS))
    cfg.write_text("[sweep]\nbeta = {start = 1, stop = 10, num = 1000}\ntau_r = {start = 1, stop = 10, num = 1000}\n",
                   encoding="utf-8")
    code, _, err = run(["sweep", "--config", cfg, "--out", tmp_path / "o"], capsys)
    assert code == 2
    one_line(err, "sweep grid", "1e+06 points")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("text", "words"), [
    ('kind = "mc"\nL = 20\nn = 50\ndt = [0.05, 0.03]\n', ("dt", "0.03", "integer")),
    ('model = ["optical-trap", "photon-nudging"]\nbeta = 10\n', ("beta", "optical-trap")),
    ('kind = "mfpt"\nn = 100\n', ("n", "kind mfpt")),
    ('kind = "mfpt"\ndt = [0.1, 0.2]\n', ("dt", "kind mfpt")),
    ('kind = "mc"\nL = 20\nresolution = "coarse"\n', ("resolution", "kind mc")),
])
def test_bad_sweep_point_is_exit_2_with_nothing_computed(text, words, tmp_path, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("a point was computed")

    monkeypatch.setattr(sweep, "run_point", never)
    cfg = tmp_path / "g.toml"
    cfg.write_text("[sweep]\n" + text, encoding="utf-8")
    code, _, err = run(["sweep", "--config", cfg, "--out", tmp_path / "o", "--scheduler", "serial"], capsys)
    assert code == 2
    one_line(err, *words)
    assert not (tmp_path / "o").exists()


def test_mixed_kinds_keep_keys_used_by_one_of_them(tmp_path):
    """n is used by the mc points of a mixed sweep: accepted (the mfpt points do not read it)."""
    cfg = tmp_path / "g.toml"
    cfg.write_text('[sweep]\nkind = ["mfpt", "mc"]\nL = 20\nn = 50\ndt = 0.05\n', encoding="utf-8")
    assert len(load_sweep_config(cfg).points) == 2


@pytest.mark.parametrize(("argv", "words"), [
    (["mc", "--dynamics", "coarse-grained", "--phi0", "1", "--n", "10"], ("phi0", "coarse-grained")),
    (["mc", "--model", "free-abp", "--delay", "2", "--t-max", "1", "--n", "10"], ("delay", "free-abp")),
    (["mfpt", "--model", "photon-nudging", "--x-min", "-5"], ("x_min", "optical-trap")),
])
def test_settings_another_model_or_dynamics_would_ignore_are_refused(argv, words, capsys):
    code, _, err = run(argv, capsys)
    assert code == 2
    one_line(err, *words)


@pytest.mark.parametrize("flag", [["--L", "20"], ["--x-min", "-5"], ["--phi0", "1"]])
def test_steady_refuses_keys_it_does_not_use(flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["steady", *flag])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{flag[0]} is not used by fpe steady" in err and "Traceback" not in err


def test_steady_refuses_keys_it_does_not_use_in_toml(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text("L = 20\n", encoding="utf-8")
    code, _, err = run(["steady", "--config", cfg], capsys)
    assert code == 2
    one_line(err, "'L'", "not used by fpe steady")


def test_key_at_top_level_and_in_the_command_table_is_refused(tmp_path, capsys):
    cfg = tmp_path / "r.toml"
    cfg.write_text("beta = 5\n[mfpt]\nbeta = 10\n", encoding="utf-8")
    code, _, err = run(["mfpt", "--config", cfg, *FAST], capsys)
    assert code == 2
    one_line(err, "beta", "top level", "[mfpt]")
    cfg.write_text("beta = 5\n[sweep]\nbeta = [10, 20]\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=r"top level.*\[sweep\]"):
        load_sweep_config(cfg)


def test_check_point_runs_no_solver(monkeypatch):
    """check_point validates a Monte Carlo point through make_config without simulating."""
    import langevin_check

    monkeypatch.setattr(langevin_check, "simulate_first_passage", None)
    commands.check_point("mc", {"L": 20.0, "n": 10, "dt": 0.05})
    with pytest.raises(ParameterError, match="dt"):
        commands.check_point("mc", {"L": 20.0, "n": 10, "dt": 0.03})
