"""Input rules added after review: explicit zeros are validated, flags of another model are refused,
survival_tol must be a probability, a checkpoint path must be a directory, nudging validation shares the wall."""

import json

import pytest

from fpe.app.cli import main


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["mc", "--n", "0"], "n=0"),
        (["mc", "--dt", "0", "--n", "10"], "dt=0"),
        (["mc", "--workers", "0", "--n", "10"], "workers=0"),
        (["mc", "--model", "photon-nudging", "--x-min", "-5", "--n", "10"], "x_min"),
        (["mfpt", "--model", "photon-nudging", "--beta", "3"], "beta"),
        (["mfpt", "--model", "photon-nudging", "--phi0", "0"], "phi0"),
        (["mc", "--orientation", "true", "--n", "10"], "orientation"),
        (["mfpt", "--f0", "3"], "f0"),
        (["arrival", "--L", "20", "--survival-tol", "2"], "survival_tol"),
        (["mfpt", "--outer-boundary", "absorbing"], "outer_boundary"),
        (["mc", "--model", "photon-nudging", "--orientation", "true", "--outer-radius", "25",
          "--outer-boundary", "absorbing", "--n", "10"], "outer_boundary"),
        (["mfpt", "--plane-transport", "lattice"], "plane_transport"),
        (["mfpt", "--model", "photon-nudging", "--plane-transport", "lattice"], "plane_transport"),
        (["mfpt", "--model", "photon-nudging", "--coords", "x,y,phi", "--d-trans", "0.01", "--resolution",
          "coarse", "--plane-transport", "lattice"], "plane_transport"),
    ],
)
def test_bad_input_exits_2_naming_the_parameter(argv, name, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert name in err and "allowed" in err
    assert "Traceback" not in err


def test_checkpoint_path_that_is_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "not-a-dir"
    path.write_text("x")
    assert main(["mc", "--n", "10", "--L", "5", "--checkpoint", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--checkpoint" in err and "is a file" in err  # refused before any work, naming the flag


def test_steady_default_closure_gives_a_confined_channel(capsys):
    # The default closure is self-consistent (not linear); its channel at beta = 10 is confined.
    assert main(["steady", "--beta", "10", "--resolution", "coarse", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["closure"] == "self-consistent"
    assert summary["wall_mass"] < 1e-3  # the density does not reach the domain edge
