"""``plane_transport="lattice"``: pure advection in the plane by jumps to bracketing lattice neighbours.

Structure (M-matrix, column sums), exact drift, exact straight-line hitting times into a curved or
flat absorbing region, the refusals, and the gain over face fluxes on photon nudging (docs/models.md).
"""

import numpy as np
import pytest

import fpe
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Grid, uniform_axis

COLUMN_TOL = 1e-12  # a few hundred ulp of the largest rate, as in tests/test_assembly.py


def _plane_model(speed=0.8, d_rot=0.05, d_plane=0.0):
    def drift(x, y, phi):
        return speed * np.cos(phi) + 0 * x * y, speed * np.sin(phi) + 0 * x * y, 0 * phi

    def diffusion(x, y, phi):
        out = {(2, 2): d_rot + 0 * x * y * phi}
        if d_plane:
            out[(0, 0)] = d_plane + 0 * x
        return out

    return fpe.DriftDiffusionModel(("x", "y", "phi"), drift, diffusion)


def _grid(n=16, n_phi=8, periodic_x=False):
    return Grid((uniform_axis("x", -2, 2, n, periodic=periodic_x), uniform_axis("y", -2, 2, n),
                 uniform_axis("phi", 0, 2 * np.pi, n_phi, periodic=True)))


def _disk(x, y, phi):
    return (x - 0.3) ** 2 + y**2 < 0.49 + 0 * phi


def _square(label="edge"):
    return {"x": (fpe.Absorbing(label), fpe.Absorbing(label)), "y": (fpe.Absorbing(label), fpe.Absorbing(label))}


def test_lattice_generator_is_a_conservative_m_matrix():
    gen = fpe.assemble_generator(_grid(), _plane_model(), _square(), absorbing_regions={"disk": _disk},
                                 region_boundary="crossing", plane_transport="lattice")
    assert gen.scheme == "sg+lattice"
    assert gen.is_m_matrix
    assert gen.column_sum_residual() < COLUMN_TOL
    assert set(gen.sinks) == {"edge", "disk"}
    assert all(np.all(r >= 0.0) for r in gen.sinks.values())
    assert gen.sinks["disk"].max() > 0.0 and gen.sinks["edge"].max() > 0.0


def test_lattice_drift_is_exact_in_the_interior():
    """The backward operator applied to x and y gives the drift: a E1 + b E2 = V in every interior cell."""
    model = _plane_model(speed=0.8)
    gen = fpe.assemble_generator(_grid(n=12, n_phi=12), model, _square(), plane_transport="lattice")
    x, y, phi = (np.broadcast_to(c, gen.grid.shape).ravel()[gen.active] for c in gen.grid.center_coordinates())
    interior = (np.abs(x) < 1.5) & (np.abs(y) < 1.5)
    q_t = gen.matrix.T.tocsr()
    np.testing.assert_allclose((q_t @ x)[interior], 0.8 * np.cos(phi[interior]), atol=1e-12)
    np.testing.assert_allclose((q_t @ y)[interior], 0.8 * np.sin(phi[interior]), atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi / 4, 1.1, 2.0, 3.5])
def test_lattice_hitting_time_of_a_half_plane_is_exact(angle):
    """Constant velocity V at any angle into the region n.x > c: T = (c - n.x)/(n.V), the crossing included.

    Linear T is exact for the lattice generator (exact drift) and for the cut jumps (rate/lambda); no
    rotation (phi frozen, 1 angle).  Round-off and the 2^-40 bisection only.
    """
    v = 0.7 * np.array([np.cos(angle), np.sin(angle)])
    _, t, exact, x, y = _half_plane_times(v, v / np.linalg.norm(v), 1.37, (41, 37), reach=1)
    # A lattice path deviates from the straight line by at most its length, so from these cells it cannot
    # reach the square's absorbing faces (|x|, |y| = 6) before the line.
    near = (np.abs(x) < 1.5) & (np.abs(y) < 1.5) & (exact * 0.7 < 3.0)
    assert near.sum() > 20
    np.testing.assert_allclose(t[near], exact[near], rtol=1e-9, atol=1e-9)


def _half_plane_times(v, normal, c, shape, reach):
    """Backward times into n.x > c under the constant velocity v, one frozen heading, and the exact ones."""
    def drift(x, y, phi):
        return v[0] + 0 * x * y, v[1] + 0 * x * y, 0 * phi

    model = fpe.DriftDiffusionModel(("x", "y", "phi"), drift, lambda x, y, phi: {(2, 2): 0 * phi})
    grid = Grid((uniform_axis("x", -6, 6, shape[0]), uniform_axis("y", -6, 6, shape[1]),
                 uniform_axis("phi", 0.0, 1.0, 1)))  # one frozen heading: no rotation

    def beyond(x, y, phi):
        return normal[0] * x + normal[1] * y > c + 0 * phi

    gen = fpe.assemble_generator(grid, model, _square(), absorbing_regions={"line": beyond},
                                 region_boundary="crossing", plane_transport="lattice", lattice_reach=reach)
    t = fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1).field.ravel()[gen.active]
    x, y = (np.broadcast_to(g, grid.shape).ravel()[gen.active] for g in grid.center_coordinates()[:2])
    return gen, t, (c - normal[0] * x - normal[1] * y) / (normal @ v), x, y


def test_lattice_refuses_plane_diffusion_periodic_plane_and_one_axis():
    with pytest.raises(ParameterError, match="plane_transport"):
        fpe.assemble_generator(_grid(), _plane_model(d_plane=0.01), _square(), plane_transport="lattice")
    with pytest.raises(ParameterError, match="plane_transport"):
        fpe.assemble_generator(_grid(periodic_x=True), _plane_model(), {"y": fpe.Absorbing("edge")},
                               plane_transport="lattice")
    one = Grid((uniform_axis("x", 0, 1, 8),))
    model = fpe.DriftDiffusionModel(("x",), lambda x: (1.0 + 0 * x,), lambda x: {})
    with pytest.raises(ParameterError, match="plane_transport"):
        fpe.assemble_generator(one, model, {"x": fpe.Absorbing("end")}, plane_transport="lattice")
    with pytest.raises(ParameterError, match="plane_transport"):
        fpe.assemble_generator(_grid(), _plane_model(), _square(), plane_transport="diagonal")


@pytest.mark.parametrize("degrees", [20.0, 40.0, 45.0, 70.0])
def test_blocked_diagonals_slide_along_a_reflecting_wall(degrees):
    """Channel 0 < y < 2 with reflecting y faces, velocity at an angle, absorbing at x = 10: T = (10 - x)/V_x.

    A diagonal jump into the wall becomes its two axis components and the normal one is dropped, so the
    particle slides at the tangential velocity: exact from the start cell (centre x = 0.125).  (Dropping
    the blocked jump instead gave 13.5 at 20 deg, 65 at 40 deg and a singular generator at 45 deg.)
    """
    theta = np.radians(degrees)
    v = np.array([np.cos(theta), np.sin(theta)])
    model = fpe.DriftDiffusionModel(("x", "y", "phi"), lambda x, y, phi: (v[0] + 0 * x * y, v[1] + 0 * x * y, 0 * phi),
                                    lambda x, y, phi: {(2, 2): 0 * phi})
    grid = Grid((uniform_axis("x", 0, 10, 40), uniform_axis("y", 0, 2, 8), uniform_axis("phi", 0.0, 1.0, 1)))
    gen = fpe.assemble_generator(grid, model, {"x": (fpe.Reflecting(), fpe.Absorbing("end")),
                                               "y": (fpe.Reflecting(), fpe.Reflecting())}, plane_transport="lattice")
    assert set(gen.sinks) == {"end"}
    assert gen.column_sum_residual() < COLUMN_TOL and gen.is_m_matrix
    value = fpe.mean_first_passage_time(gen, {"x": 0.1, "y": 0.1}, moments=1).value
    assert value == pytest.approx((10.0 - 0.125) / v[0], rel=1e-10)


def test_diagonal_jumps_do_not_cross_a_thin_diagonal_wall():
    """Inactive cells on the anti-diagonal i + j = 9 of a 10 x 10 plane: no rate links its two sides."""
    model = fpe.DriftDiffusionModel(("x", "y", "phi"), lambda x, y, phi: (1.0 + 0 * x * y, 0.9 + 0 * x * y, 0 * phi),
                                    lambda x, y, phi: {(2, 2): 0 * phi})
    grid = Grid((uniform_axis("x", 0, 10, 10), uniform_axis("y", 0, 10, 10), uniform_axis("phi", 0.0, 1.0, 1)))
    i, j = np.meshgrid(np.arange(10), np.arange(10), indexing="ij")
    wall = (i + j == 9)[:, :, None]
    gen = fpe.assemble_generator(grid, model, _square(), inactive=wall, plane_transport="lattice")
    ii, jj, _ = np.unravel_index(gen.active, grid.shape)
    below = (ii + jj < 9)
    coo = gen.matrix.tocoo()
    off = coo.row != coo.col
    assert not np.any(below[coo.row[off]] != below[coo.col[off]])
    assert gen.column_sum_residual() < COLUMN_TOL and gen.is_m_matrix


def test_lattice_refuses_a_one_cell_plane_axis():
    grid = Grid((uniform_axis("x", 0, 1, 10), uniform_axis("y", 0, 1, 1), uniform_axis("phi", 0.0, 1.0, 1)))
    with pytest.raises(ParameterError, match="at least 2 cells"):
        fpe.assemble_generator(grid, _plane_model(), _square(), plane_transport="lattice")


def test_lattice_beats_faces_on_photon_nudging():
    """(x, y, phi) nudging, absorbing circle at 25, n = 50 x 50 x 16, vs (rho, chi) 249.17.

    Measured at 16 angles: faces -10.9 %, lattice -4.3 % (at 32 angles -11.4 / -5.7 %, docs/models.md);
    asserted: the lattice error is below 0.7 of the faces' error on the same cells.
    """
    from fpe.models.parameters import PhotonNudgingParameters
    from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator

    params = PhotonNudgingParameters(outer_radius=25.0, outer_boundary="absorbing")
    ref = 249.17
    errors = {}
    for transport in ("faces", "lattice"):
        gen = photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(16, 16, 50),
                                       plane_transport=transport)
        errors[transport] = abs(fpe.mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, moments=1,
                                                            method="amg").value / ref - 1.0)
    assert errors["lattice"] < 0.7 * errors["faces"], errors


def test_photon_nudging_refuses_lattice_on_rho_chi():
    from fpe.models.parameters import PhotonNudgingParameters
    from fpe.models.photon_nudging import photon_nudging_generator

    with pytest.raises(ParameterError, match="plane_transport"):
        photon_nudging_generator(PhotonNudgingParameters(), coords="rho,chi", plane_transport="lattice")
    with pytest.raises(ParameterError, match="plane_transport"):
        photon_nudging_generator(PhotonNudgingParameters(), coords="x,y,phi", plane_transport="diagonal")
    with pytest.raises(ParameterError, match="plane_transport"):  # D_T > 0: the lattice is for D = 0
        photon_nudging_generator(PhotonNudgingParameters(d_trans=0.01), coords="x,y,phi",
                                 resolution="coarse", plane_transport="lattice")


@pytest.mark.parametrize("reach, count", [(1, 8), (2, 16), (3, 32), (4, 48), (5, 80)])
def test_lattice_offsets_are_the_primitive_vectors_by_angle(reach, count):
    """All (p, q) with max(|p|, |q|) <= R and gcd 1, counter-clockwise from +x; reach 1 is LATTICE_OFFSETS."""
    import math

    from fpe.engine.lattice import LATTICE_OFFSETS, lattice_direction_axis, lattice_offsets

    offsets = lattice_offsets(reach)
    assert offsets.shape == (count, 2)
    assert all(math.gcd(int(p), int(q)) == 1 and max(abs(p), abs(q)) <= reach for p, q in offsets)
    angles = np.arctan2(offsets[:, 1], offsets[:, 0]) % (2 * np.pi)
    assert angles[0] == 0.0 and np.all(np.diff(angles) > 0)
    axis = lattice_direction_axis("phi", reach)
    np.testing.assert_array_equal(axis.centers, angles)
    assert axis.periodic and axis.length == pytest.approx(2 * np.pi)
    if reach == 1:
        eight = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]
        np.testing.assert_array_equal(offsets, eight)
        np.testing.assert_array_equal(LATTICE_OFFSETS, eight)


@pytest.mark.parametrize("reach", [0, 6, 2.5, True, "3"])
def test_lattice_reach_outside_one_to_five_is_refused(reach):
    with pytest.raises(ParameterError, match="lattice_reach"):
        fpe.assemble_generator(_grid(), _plane_model(), _square(), plane_transport="lattice", lattice_reach=reach)


def _ray_grid(reach, n=24):
    from fpe.engine.lattice import lattice_direction_axis

    return Grid((uniform_axis("x", -3, 3, n), uniform_axis("y", -3, 3, n), lattice_direction_axis("phi", reach)))


def _varying_speed_model(d_rot=0.05):
    """Speed 0.3 ... 1.1 varying with position and heading, always along e(phi)."""
    def drift(x, y, phi):
        speed = 0.7 + 0.4 * np.sin(1.3 * x + 0.4 * y + phi)
        return speed * np.cos(phi), speed * np.sin(phi), 0 * phi

    return fpe.DriftDiffusionModel(("x", "y", "phi"), drift, lambda x, y, phi: {(2, 2): d_rot + 0 * phi})


@pytest.mark.parametrize("reach", [2, 3, 4, 5])
def test_rays_are_one_exact_jump_per_cell_and_a_conservative_m_matrix(reach):
    """Headings on the reach-R directions: each cell jumps along its own velocity only, drift exact.

    Off-diagonal entries per column: one plane jump (or a sink) and the two angular neighbours.
    """
    gen = fpe.assemble_generator(_ray_grid(reach), _varying_speed_model(), _square(),
                                 absorbing_regions={"disk": _disk}, plane_transport="lattice", lattice_reach=reach)
    assert gen.scheme == f"sg+lattice{reach}"
    assert gen.is_m_matrix
    assert gen.column_sum_residual() < COLUMN_TOL
    q = gen.matrix.tocsc()
    assert np.diff(q.indptr).max() <= 4
    x, y, phi = (np.broadcast_to(c, gen.grid.shape).ravel()[gen.active] for c in gen.grid.center_coordinates())
    speed = 0.7 + 0.4 * np.sin(1.3 * x + 0.4 * y + phi)
    # cells whose longest jump stays inside the square and away from the disk
    h = 6 / 24
    far = (np.abs(x) < 3 - (reach + 1) * h) & (np.abs(y) < 3 - (reach + 1) * h)
    far &= np.hypot(x - 0.3, y) > 0.7 + (reach + 1) * 1.5 * h
    q_t = gen.matrix.T.tocsr()
    np.testing.assert_allclose((q_t @ x)[far], (speed * np.cos(phi))[far], atol=1e-12)
    np.testing.assert_allclose((q_t @ y)[far], (speed * np.sin(phi))[far], atol=1e-12)


@pytest.mark.parametrize("heading", [0, 3, 5, 13, 22])
def test_ray_hitting_time_of_a_half_plane_is_exact(heading):
    """One frozen heading on a reach-3 direction, into n.x > c: T = (c - n.x)/(n.V) with the cut jump."""
    from fpe.engine.lattice import lattice_offsets

    p, q = lattice_offsets(3)[heading]
    v = 0.6 * np.array([p, q]) / np.hypot(p, q)
    normal = np.array([np.cos(0.4), np.sin(0.4)])
    if normal @ v <= 0.1:
        normal = v / np.linalg.norm(v)
    gen, t, exact, x, y = _half_plane_times(v, normal, 1.1, (48, 48), reach=3)
    assert np.diff(gen.matrix.tocsc().indptr).max() <= 2  # one jump and the diagonal: v is on an offset
    # a straight path from these cells meets the line before any face of the square
    near = (np.abs(x) < 1.5) & (np.abs(y) < 1.5) & (exact * 0.6 < 2.5)
    assert near.sum() > 20
    np.testing.assert_allclose(t[near], exact[near], rtol=1e-9, atol=1e-9)


def test_long_jumps_refuse_walls_and_the_reach_needs_the_lattice():
    """Reach > 1 has no sliding rule: reflecting plane faces and inactive cells are refused; faces take no reach."""
    with pytest.raises(ParameterError, match="lattice_reach"):
        fpe.assemble_generator(_ray_grid(3), _varying_speed_model(), {"x": fpe.Absorbing("edge")},
                               plane_transport="lattice", lattice_reach=3)  # y reflects

    def wall(x, y, phi):
        return (x > 1.0) & (np.abs(y) < 0.5) & (phi == phi)

    with pytest.raises(ParameterError, match="lattice_reach"):
        fpe.assemble_generator(_ray_grid(3), _varying_speed_model(), _square(), inactive=wall,
                               plane_transport="lattice", lattice_reach=3)
    with pytest.raises(ParameterError, match="lattice_reach"):
        fpe.assemble_generator(_ray_grid(3), _varying_speed_model(), _square(), lattice_reach=3)
    # reach 1 still slides at the same wall
    gen = fpe.assemble_generator(_ray_grid(1), _varying_speed_model(), _square(), inactive=wall,
                                 plane_transport="lattice")
    assert gen.column_sum_residual() < COLUMN_TOL
