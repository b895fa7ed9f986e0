"""Result objects: NPZ + JSON round trip and provenance."""

import json
from dataclasses import fields

import numpy as np
import pytest
from oracles import wall_target_generator

import fpe
from fpe.engine.io import to_jsonable
from fpe.engine.results import ArrivalTimeDistribution, MFPTResult, load_result


@pytest.fixture(scope="module")
def gen():
    return wall_target_generator(24, v=1.0, D=0.5)


def _assert_same(a, b):
    assert type(a) is type(b)
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)  # lossless NPZ
        elif isinstance(x, dict) and x and isinstance(next(iter(x.values())), np.ndarray):
            assert x.keys() == y.keys(), f.name
            for k in x:
                np.testing.assert_array_equal(x[k], y[k], err_msg=f"{f.name}[{k}]")
        elif f.name == "provenance":
            assert x.to_dict() == y.to_dict()
        elif f.name == "diagnostics":
            assert x == y, f.name  # tuples stay tuples: the saved state is exact, not its JSON-ready form
        else:
            assert x == y, f.name  # floats survive JSON exactly (repr round trip)


def test_mfpt_result_round_trip(gen, tmp_path):
    res = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=3)
    npz, js = res.save(tmp_path / "mfpt")
    assert npz.suffix == ".npz" and js.suffix == ".json" and npz.exists() and js.exists()
    back = load_result(tmp_path / "mfpt.json")
    assert isinstance(back, MFPTResult)
    _assert_same(res, back)
    assert isinstance(back.moments, tuple)


def test_arrival_distribution_round_trip(gen, tmp_path):
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0}, n_eval=50)
    dist.save(tmp_path / "sub" / "atd.npz")  # parent created, suffix replaced
    back = load_result(tmp_path / "sub" / "atd")
    assert isinstance(back, ArrivalTimeDistribution)
    _assert_same(dist, back)
    assert back.quantile(0.5) == dist.quantile(0.5)
    assert all(isinstance(q, float) for q in back.quantiles)


def test_provenance_records_version_grid_scheme_parameters(gen):
    res = fpe.mean_first_passage_time(gen, {"x": 0.0})
    prov = res.provenance
    assert prov.version == fpe.__version__
    assert prov.grid["shape"] == [24] and prov.grid["axes"][0]["name"] == "x"
    assert prov.scheme["flux"] == "sg" and prov.scheme["m_matrix"] is True
    assert prov.scheme["sinks"] == ["target"] and prov.scheme["backward"] == "direct"
    assert prov.parameters == {"v": 1.0, "D": 0.5, "model_name": "drift-diffusion"}
    assert {"python", "numpy", "scipy"} <= set(prov.dependencies)
    dist = fpe.arrival_time_distribution(gen, {"x": 0.0})
    assert dist.provenance.scheme["forward"] == "bdf2" and dist.provenance.scheme["rtol"] == 1e-4
    json.dumps(prov.to_dict())  # JSON-ready


def test_files_of_the_previous_layout_still_load(gen, tmp_path):
    """Fields at the top level of the JSON file and arrays by field name (files written before the protocol)."""
    res = fpe.mean_first_passage_time(gen, {"x": 0.0}, moments=2)
    summary = {f.name: getattr(res, f.name) for f in fields(res)
               if f.name not in ("field", "moment_fields", "splitting_fields")}
    summary["provenance"] = res.provenance.to_dict()
    summary["value"] = summary.pop("mfpt")  # the field's name in that layout
    (tmp_path / "old.json").write_text(json.dumps({"kind": "MFPTResult", **to_jsonable(summary)}))
    np.savez(tmp_path / "old.npz", field=res.field, moment_fields=res.moment_fields,
             **{f"splitting_fields/{k}": v for k, v in res.splitting_fields.items()})
    back = load_result(tmp_path / "old")
    assert isinstance(back, MFPTResult) and back.mfpt == res.mfpt == res.value and back.moments == res.moments
    np.testing.assert_array_equal(back.splitting_fields["target"], res.splitting_fields["target"])


def test_load_rejects_foreign_files(tmp_path):
    (tmp_path / "x.json").write_text(json.dumps({"kind": "Something"}))
    np.savez(tmp_path / "x.npz", a=np.zeros(1))
    with pytest.raises(fpe.engine.errors.ParameterError, match="path"):
        load_result(tmp_path / "x")
