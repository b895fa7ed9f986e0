"""``fpe figures``: the plotted artists carry the solvers' numbers; files are written; reruns resume."""

import json
import subprocess
import sys

import numpy as np
import pytest

from fpe.app.figures import FIGURES, Context, build_figure, run_figures
from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters
from langevin_check import NO_WALL

TINY = {
    "et": {"betas": [0.0, 20.0], "L": 100.0, "t_max": 150.0},
    "2et": {"betas": [0.0, 20.0], "L": 100.0, "t_max": 150.0},
    "3et": {"betas": [10.0], "L_mc": [50.0], "n": 30, "L_curve": [50.0, 100.0]},
    "3d": {"betas": [10.0], "L_mc": [40.0], "n": 20, "L_curve": [40.0], "closures": ["linear"]},
    "6et": {"alphas": [45.0], "L_mc": [5.0], "n": 6, "t_max": 400.0, "L_curve": [3.0, 5.0]},
    "validity_map": {"betas": [10.0], "tau_rs": [65.0], "L": 50.0, "n": 30},
    "channel_width": {"betas": [0.0, 10.0], "k": 4, "t_max": 150.0, "t_burn": 50.0},
    "grid_convergence": {"resolutions": ["coarse"]},
    "translational_noise": {"alphas": [45.0], "L": 5.0, "d_curve": [0.0, 0.01], "d_mc": [0.0, 0.01], "n": 8,
                            "t_max": 8000.0},
}


def _ctx(tmp_path, **kw):
    return Context(out=tmp_path, quick=True, overrides=TINY, echo=lambda *a, **k: None, **kw)


def _errorbar_halfwidths(container):
    """Half-heights of the vertical error bars of an ErrorbarContainer."""
    segments = container.lines[2][0].get_segments()
    return np.array([(s[1][1] - s[0][1]) / 2 for s in segments]), np.array([(s[1][1] + s[0][1]) / 2 for s in segments])


def test_import_fpe_and_cli_do_not_import_matplotlib():
    code = "import sys, fpe, fpe.app.cli, fpe.app.figures; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_3et_curves_error_bars_and_paper_line_are_the_computed_numbers(tmp_path):
    from fpe.models.solve import optical_trap_mfpt
    from langevin_check import simulate_first_passage

    result = build_figure("3et", _ctx(tmp_path))
    s = result.settings
    # FPE curves: the solver's Richardson-extrapolated MFPT at each L, re-solved independently
    for closure in ("self-consistent", "linear", "coarse-grained"):
        expected = [optical_trap_mfpt(OpticalTrapParameters(beta=10.0, L=L), closure=closure,
                                      resolution="coarse").mfpt for L in s["L_curve"]]
        np.testing.assert_allclose(result.artists["fpe"][closure][10.0].get_ydata(), expected, rtol=1e-12)
    # paper's formula 2L/(v0^2 beta delta)
    line = result.artists["paper"][10.0]
    np.testing.assert_allclose(line.get_xdata(), s["L_curve"])
    np.testing.assert_allclose(line.get_ydata(), 2 * np.array(s["L_curve"]) / (1.0 * 10.0 * 1.0))
    # MC symbols: the delayed-model mean with +-1 SE bars (re-run without checkpoints: same streams)
    mc = simulate_first_passage(OpticalTrapParameters(beta=10.0, L=50.0), dynamics="delayed", n=s["n"],
                                dt=s["dt"], seed=s["seed"])
    half, centre = _errorbar_halfwidths(result.artists["mc"][10.0])
    np.testing.assert_allclose(half, [mc.sem], rtol=1e-10)
    np.testing.assert_allclose(centre, [mc.mfpt], rtol=1e-10)
    np.testing.assert_allclose(result.artists["mc"][10.0].lines[0].get_ydata(), [mc.mfpt])
    assert f"{mc.mfpt:.0f} ± {mc.sem:.0f}" in result.caption


def test_3d_paper_line_is_3L_over_v0sq_beta_delta(tmp_path):
    result = build_figure("3d", _ctx(tmp_path))
    np.testing.assert_allclose(result.artists["paper"][10.0].get_ydata(), [3 * 40.0 / 10.0])


def test_6et_fpe_curve_and_mc_symbols(tmp_path):
    from fpe.models.photon_nudging import photon_nudging_mfpt

    result = build_figure("6et", _ctx(tmp_path))
    radius = result.settings["fpe_outer_radius"]
    assert radius == 400.0  # the open plane of the MC, not the 2L + 10 wall (docs/figures.md)
    expected = [photon_nudging_mfpt(PhotonNudgingParameters(alpha0_deg=45.0, L=L, outer_radius=radius),
                                    resolution="coarse").mfpt for L in (3.0, 5.0)]
    np.testing.assert_allclose(result.artists["fpe"][45.0].get_ydata(), expected, rtol=1e-12)
    closure = [photon_nudging_mfpt(PhotonNudgingParameters(alpha0_deg=45.0, L=L, outer_radius=radius),
                                   resolution="coarse", orientation="estimated", closure_error=False).mfpt
               for L in (3.0, 5.0)]
    np.testing.assert_allclose(result.artists["closure"][45.0].get_ydata(), closure, rtol=1e-12)
    for orientation in ("estimated", "true"):
        mc = result.data["mc"][orientation][45.0]
        np.testing.assert_allclose(result.artists[orientation][45.0].lines[0].get_ydata(), mc["mfpt"])


def test_translational_noise_curve_mc_points_and_stokes_einstein_line(tmp_path):
    from fpe.models.photon_nudging import photon_nudging_mfpt

    result = build_figure("translational_noise", _ctx(tmp_path))
    expected = [photon_nudging_mfpt(PhotonNudgingParameters(alpha0_deg=45.0, L=5.0, d_trans=d, outer_radius=20.0),
                                    resolution="coarse").mfpt for d in (0.0, 0.01)]
    np.testing.assert_allclose(result.artists["fpe"][45.0].get_ydata(), expected, rtol=1e-12)
    mc = result.data["mc"][45.0]
    np.testing.assert_allclose(result.artists["mc"][45.0].lines[0].get_ydata(), mc["mfpt"])
    half, centre = _errorbar_halfwidths(result.artists["mc"][45.0])
    np.testing.assert_allclose(half, mc["sem"])
    np.testing.assert_allclose(centre, mc["mfpt"])
    assert result.artists["stokes_einstein"].get_xdata()[0] == 1.0 / 195.0  # sigma^2 D_R / 3 at tau_R = 65
    assert result.data["outer_radius"] == 20.0  # the MC got the FPE's circle 2L + 10 R_c explicitly


def test_validity_map_cells_are_relative_errors(tmp_path):
    from fpe.models.solve import optical_trap_mfpt

    result = build_figure("validity_map", _ctx(tmp_path))
    mc = result.data["mc"][0, 0]
    for closure, image in result.artists["image"].items():
        fpe = optical_trap_mfpt(OpticalTrapParameters(beta=10.0, L=50.0), closure=closure, resolution="coarse").mfpt
        np.testing.assert_allclose(np.asarray(image.get_array())[0, 0], fpe / mc - 1.0, rtol=1e-12)
        assert result.artists["text"][closure][0].get_text() == f"{100 * (fpe / mc - 1):+.0f}"


def test_channel_width_lines_and_mc(tmp_path):
    from fpe.models.solve import optical_trap_channel

    result = build_figure("channel_width", _ctx(tmp_path))
    a = result.artists
    np.testing.assert_allclose(a["paper"].get_ydata(), [650.0, 650.0])
    np.testing.assert_allclose(a["ou"].get_ydata(), [325.0, 325.0])
    np.testing.assert_allclose(a["exact"].get_ydata(), [65.0 / (2 * 0.1 * 7.5)])
    sc = optical_trap_channel(OpticalTrapParameters(beta=10.0), closure="self-consistent", resolution="coarse")
    assert a["sc"].get_ydata()[1] == pytest.approx(sc.mean_y2, rel=1e-12)
    half, centre = _errorbar_halfwidths(a["mc"])
    np.testing.assert_allclose(half, result.data["mc"]["sem"])
    np.testing.assert_allclose(centre, result.data["mc"]["mean_y2"])
    # the linear closure is solved with its intensity clipped at 0 (as the MC): a confined channel, no mass at
    # the y-walls (the unclipped eq. fl left 38 % there at beta = 10)
    lin = result.data["fpe"]["linear"]
    assert max(lin["wall_mass"]) < 1e-12
    # beta = 0: intensity 1 for every heading, the two closures are the same model
    assert lin["mean_y2"][0] == pytest.approx(result.data["fpe"]["self-consistent"]["mean_y2"][0], rel=1e-9)
    # beta = 10: the width is the channel's, not the domain's: a 1.5x wider y-domain (a domain-set <y^2> would
    # grow 2.25x) changes it by less than the two solves' Richardson error estimates
    base = optical_trap_channel(OpticalTrapParameters(beta=10.0), closure="linear", resolution="coarse")
    assert a["linear"].get_ydata()[1] == pytest.approx(base.mean_y2, rel=1e-12)
    wide = optical_trap_channel(OpticalTrapParameters(beta=10.0), closure="linear", resolution="coarse",
                                y_half_width=1.5 * base.grid["axes"][0]["upper"])
    assert abs(wide.mean_y2 - base.mean_y2) < base.grid_error_estimate + wide.grid_error_estimate


def test_run_figures_writes_pdf_png_caption_and_resumes(tmp_path):
    names = ["et", "2et", "grid_convergence"]
    summary = run_figures(tmp_path, only=names, quick=True, overrides=TINY, echo=False)
    for name in names:
        pdf = (tmp_path / f"fig_{name}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF") and b"/FontFile2" in pdf  # embedded TrueType, no LaTeX
        assert (tmp_path / f"fig_{name}.png").read_bytes()[:4] == b"\x89PNG"
        caption = (tmp_path / f"fig_{name}.md").read_text()
        assert "fpe figures --quick" in caption and "## Parameters" in caption
        json.loads((tmp_path / f"fig_{name}.json").read_text())
    assert summary["figures"]["2et"]["mc_wall_s"] < summary["figures"]["et"]["mc_wall_s"] + 1.0
    assert any((tmp_path / "checkpoints" / "trajectories").rglob("chunk_*.npz"))
    ctx = _ctx(tmp_path)
    again = ctx.monte_carlo("trajectories", OpticalTrapParameters(beta=20.0, L=100.0), dynamics="delayed", n=1,
                            dt=0.05, seed=8, t_max=150.0, record=1, stride=20, x_min=NO_WALL)
    assert again.chunks_loaded == again.n_chunks  # the rerun loads the checkpoint


def test_cli_figures_list_and_bad_name(tmp_path, capsys):
    from fpe.app.cli import main

    assert main(["figures", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in FIGURES)
    assert main(["figures", "--only", "nope", "--out", str(tmp_path)]) == 2


@pytest.mark.slow
def test_full_quick_run_of_every_figure(tmp_path):
    summary = run_figures(tmp_path, quick=True, echo=False)
    for name in FIGURES:
        for ext in ("pdf", "png", "md", "json"):
            assert (tmp_path / f"fig_{name}.{ext}").stat().st_size > 0
    assert summary["wall_s"] < 240
