"""Grids: edges, centres, faces, measures, start distributions."""

import numpy as np
import pytest

import fpe
from fpe.engine.errors import GridError
from fpe.engine.grid import Axis, Grid, nodal_axis, stretched_axis, uniform_axis


def test_uniform_axis_geometry():
    axis = uniform_axis("x", -1.0, 3.0, 8)
    assert axis.n == 8
    assert (axis.lower, axis.upper, axis.length) == (-1.0, 3.0, 4.0)
    # linspace edges: widths equal to round-off of a few ulp of the length
    np.testing.assert_allclose(axis.widths, 0.5, rtol=1e-14)
    np.testing.assert_allclose(axis.centers, np.arange(8) * 0.5 - 0.75, rtol=0, atol=1e-14)
    assert axis.faces.size == 9  # bounded: every edge carries a face


def test_periodic_axis_has_one_face_per_cell():
    axis = uniform_axis("phi", -np.pi, np.pi, 6, periodic=True)
    assert axis.faces.size == 6
    assert axis.length == pytest.approx(2 * np.pi, rel=1e-15)  # exact up to round-off


def test_edges_are_read_only():
    axis = Axis("x", [0.0, 1.0, 3.0])
    with pytest.raises(ValueError):
        axis.edges[0] = 5.0


@pytest.mark.parametrize("refine", ["upper", "lower", "both"])
def test_stretched_axis_refines_where_asked(refine):
    axis = stretched_axis("x", 0.0, 2.0, 40, refine=refine, ratio=4.0)
    w = axis.widths
    assert axis.edges[0] == 0.0 and axis.edges[-1] == 2.0  # end points are pinned exactly
    assert np.all(w > 0)
    # the tanh map gives cosh(k)^2 = ratio between s = 0 and s = 1; with 40
    # cells the discrete ratio is within 10 % of it
    assert w.max() / w.min() == pytest.approx(4.0, rel=0.1)
    if refine == "upper":
        assert w[-1] < w[0]
    elif refine == "lower":
        assert w[0] < w[-1]
    else:
        assert w[0] < w[20] and w[-1] < w[20]


def test_stretched_axis_ratio_one_is_uniform():
    axis = stretched_axis("x", 0.0, 1.0, 5, ratio=1.0)
    np.testing.assert_allclose(axis.widths, 0.2, rtol=1e-14)  # linspace round-off only


def test_radial_measure_widths_are_exact():
    # Gauss-Legendre 3 is exact for the linear measure m(rho) = rho:
    # integral over [a, b] is (b^2 - a^2)/2, to round-off.
    axis = Axis("rho", np.array([0.0, 0.3, 1.0, 2.5]), measure="radial")
    e = axis.edges
    np.testing.assert_allclose(axis.measure_widths, 0.5 * (e[1:] ** 2 - e[:-1] ** 2), rtol=1e-14)


def test_callable_measure():
    axis = Axis("u", np.linspace(0.0, 1.0, 4), measure=lambda q: q**2)
    e = axis.edges
    # cubic antiderivative; GL3 is exact for degree <= 5
    np.testing.assert_allclose(axis.measure_widths, (e[1:] ** 3 - e[:-1] ** 3) / 3, rtol=1e-13)


def test_grid_shapes_volumes_and_order():
    g = Grid((uniform_axis("x", 0, 1, 3), uniform_axis("y", 0, 2, 4, measure="radial")))
    assert g.names == ("x", "y") and g.shape == (3, 4) and g.size == 12 and g.ndim == 2
    vol = g.cell_volumes.reshape(g.shape)
    # C order: vol[i, j] = width_x[i] * measure_width_y[j]
    np.testing.assert_allclose(
        vol, np.outer(g.axes[0].widths, g.axes[1].measure_widths), rtol=1e-14
    )
    np.testing.assert_allclose(g.coordinate_volumes, 1.0 / 3.0 * 0.5, rtol=1e-14)
    # measure-weighted volume of the whole domain: 1 * (2^2 / 2)
    assert vol.sum() == pytest.approx(2.0, rel=1e-14)


def test_face_coordinates_put_faces_on_axis_k():
    g = Grid((uniform_axis("x", 0, 1, 3), uniform_axis("y", 0, 1, 2)))
    fx, fy = g.face_coordinates(0)
    assert fx.shape == (4, 1) and fy.shape == (1, 2)
    np.testing.assert_array_equal(fx.ravel(), g.axes[0].edges)
    np.testing.assert_array_equal(fy.ravel(), g.axes[1].centers)


def test_point_start_reproduces_position():
    # Cloud-in-cell weights reproduce linear functions exactly: sum w_c x_c = q
    # (to round-off), for a non-uniform axis as well.
    axis = Axis("x", np.array([0.0, 0.1, 0.4, 0.5, 1.2, 2.0]))
    g = Grid((axis,))
    for q in (0.13, 0.3, 0.77, 1.55):
        p = g.initial_distribution(x=q)
        assert p.sum() == pytest.approx(1.0, abs=1e-15)
        assert p @ axis.centers == pytest.approx(q, abs=1e-14)
        assert np.count_nonzero(p) <= 2


def test_point_start_beyond_outer_centres_goes_to_edge_cell():
    g = Grid((uniform_axis("x", 0, 1, 4),))
    np.testing.assert_array_equal(g.initial_distribution(x=0.01), [1, 0, 0, 0])
    np.testing.assert_array_equal(g.initial_distribution(x=1.0), [0, 0, 0, 1])


def test_periodic_start_wraps():
    axis = uniform_axis("phi", 0.0, 1.0, 4, periodic=True)
    g = Grid((axis,))
    # q = 0 sits half-way between the last centre (0.875 - 1) and the first (0.125)
    np.testing.assert_allclose(g.initial_distribution(phi=0.0), [0.5, 0, 0, 0.5], atol=1e-15)
    # a full period later is the same start
    np.testing.assert_allclose(
        g.initial_distribution(phi=3.3), g.initial_distribution(phi=0.3), atol=1e-12
    )  # mod() of 3.3 loses a few ulp


def test_uniform_start_follows_measure_and_density_inverts_it():
    g = Grid((uniform_axis("x", 0, 1, 2), Axis("rho", np.array([0.0, 1.0, 2.0]), measure="radial")))
    p = g.initial_distribution(x=0.25)
    # rho uniform in the measure: weights 1/2 and 3/2 of total 2, x at the first centre
    np.testing.assert_allclose(p.reshape(g.shape), [[0.25, 0.75], [0.0, 0.0]], atol=1e-15)
    full = g.initial_distribution()
    dens = g.density(full)
    # a uniform physical density is constant per measure volume: 1/total volume
    np.testing.assert_allclose(dens, 1.0 / g.cell_volumes.sum(), rtol=1e-14)


def test_array_start_weights_are_normalised():
    g = Grid((uniform_axis("x", 0, 1, 3),))
    np.testing.assert_allclose(g.initial_distribution(x=np.array([1.0, 0.0, 3.0])), [0.25, 0, 0.75])


def test_describe_is_json_ready():
    import json

    g = Grid((stretched_axis("x", 0, 1, 6), uniform_axis("phi", 0, 1, 3, periodic=True)))
    d = json.loads(json.dumps(g.describe()))
    assert d["shape"] == [6, 3] and d["size"] == 18
    assert d["axes"][1]["periodic"] is True
    assert fpe.Grid is Grid


def test_stretched_axis_ratio_within_an_ulp_of_one():
    # sqrt(1 + 2^-52) rounds to 1, so the tanh map's k would be 0 (0/0)
    axis = stretched_axis("x", 0.0, 1.0, 5, ratio=float(np.nextafter(1.0, 2.0)))
    np.testing.assert_allclose(axis.widths, 0.2, rtol=1e-12)  # uniform to round-off


def test_nodal_axis_centres_its_cells_on_the_nodes():
    """Edges halfway between neighbouring nodes (across the period too); the centres are the nodes."""
    nodes = np.array([0.0, 0.3, 0.5, 1.4, 4.0])
    axis = nodal_axis("phi", nodes, period=2 * np.pi)
    np.testing.assert_array_equal(axis.centers, nodes)
    np.testing.assert_allclose(axis.edges[1:], 0.5 * (nodes + np.append(nodes[1:], 2 * np.pi)))
    assert axis.periodic and axis.length == pytest.approx(2 * np.pi)
    assert axis.widths.sum() == pytest.approx(2 * np.pi)
    assert axis.describe()["nodes"] == list(nodes)
    assert uniform_axis("x", 0, 1, 4).describe()["nodes"] == "midpoints"


def test_nodal_diffusion_moves_the_nodes_with_the_exact_first_two_moments():
    """Two-point rates D / (w_i gap): zero mean and 2 D variance per unit time on any node spacing."""
    nodes = np.array([0.0, 0.3, 0.5, 1.4, 4.0])
    grid = Grid((nodal_axis("phi", nodes, period=2 * np.pi),))
    model = fpe.DriftDiffusionModel(("phi",), lambda phi: (0 * phi,), lambda phi: {(0, 0): 0.7 + 0 * phi})
    q = fpe.assemble_generator(grid, model).matrix.toarray()
    period = 2 * np.pi
    for j in range(nodes.size):
        jump = (nodes - nodes[j] + period / 2) % period - period / 2  # signed distance to each node
        rates = np.where(np.arange(nodes.size) == j, 0.0, q[:, j])
        assert rates @ jump == pytest.approx(0.0, abs=1e-12)
        assert rates @ jump**2 == pytest.approx(2 * 0.7)


@pytest.mark.parametrize("nodes, match", [
    ([0.0, 1.0], "at least 3"), ([0.0, 2.0, 1.0], "strictly increasing"), ([0.0, 1.0, 7.0], "one period"),
])
def test_nodal_axis_refuses_bad_nodes(nodes, match):
    with pytest.raises(GridError, match=match):
        nodal_axis("phi", nodes, period=2 * np.pi)


def test_axis_nodes_must_lie_inside_their_cells_of_a_periodic_axis():
    edges = [0.0, 1.0, 2.0, 3.0]
    with pytest.raises(GridError, match="inside each cell"):
        Axis("q", edges, periodic=True, nodes=[0.5, 1.5, 3.5])
    with pytest.raises(GridError, match="inside each cell"):
        Axis("q", edges, periodic=True, nodes=[0.5])
    with pytest.raises(GridError, match="periodic axis only"):  # a wall measures from the midpoints
        Axis("q", edges, nodes=[0.5, 1.5, 2.5])
    with pytest.raises(GridError, match="finite"):
        nodal_axis("phi", [0.0, np.nan, 2.0], period=2 * np.pi)
