"""The generator as a sum of operator contributions (fpe.engine.operators) and the scheme table.

Invariants of every contribution on its own and of their sum: column sums plus sinks vanish,
off-diagonal rates are non-negative for the M-matrix schemes, sink rates are non-negative.
"""

import numpy as np
import pytest

import fpe
import fpe.engine.assembly as assembly
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Grid, stretched_axis, uniform_axis
from fpe.engine.operators import (
    TripletStore,
    add_absorbing_walls,
    add_cross_diffusion,
    add_face_fluxes,
    axis_faces,
)
from fpe.engine.schemes import SCHEME_TABLE, SCHEMES, scheme_spec

COLUMN_TOL = 1e-12  # a few hundred ulp of the largest rate, as in tests/test_assembly.py


def _abp(d_plane):
    def drift(x, y, phi):
        return np.cos(phi) + 0.1 * x + 0 * y, np.sin(phi) - 0.05 * y + 0 * x, 0.2 * np.sin(phi) + 0 * x

    def diffusion(x, y, phi):
        out = {(2, 2): 0.3 + 0 * x * y * phi}
        if d_plane:
            out[(0, 0)] = d_plane + 0.02 * x**2 + 0 * phi
            out[(1, 1)] = d_plane + 0 * x * y * phi
        return out

    return fpe.DriftDiffusionModel(("x", "y", "phi"), drift, diffusion)


def _grid(stretched=False):
    x = stretched_axis("x", -2, 2, 12) if stretched else uniform_axis("x", -2, 2, 12)
    return Grid((x, uniform_axis("y", -2, 2, 14), uniform_axis("phi", 0, 2 * np.pi, 6, periodic=True)))


def _disk(x, y, phi):
    return (x - 0.3) ** 2 + y**2 < 0.49 + 0 * phi


def _outer(x, y, phi):
    return x**2 + y**2 > 3.6 + 0 * phi


EDGES = {"x": (fpe.Absorbing("edge"), fpe.Reflecting()), "y": (fpe.Absorbing("edge"), fpe.Absorbing("top"))}


def _cross_model(c):
    return fpe.DriftDiffusionModel(
        ("x", "y"), lambda x, y: (-x + 0.3 * y, -0.5 * y + 0 * x),
        lambda x, y: {(0, 0): 1.0 + 0.1 * x**2 + 0 * y, (1, 1): 0.8 + 0 * x * y, (0, 1): c + 0.05 * x + 0 * y})


def _assert_conservative(gen, m_matrix):
    assert gen.column_sum_residual() < COLUMN_TOL
    if m_matrix:
        assert gen.is_m_matrix
        assert all(np.all(rates >= 0.0) for rates in gen.sinks.values())


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("region_boundary", ["staircase", "crossing"])
@pytest.mark.parametrize("d_plane", [0.0, 0.1])
@pytest.mark.parametrize("with_inactive", [False, True])
def test_face_generators_conserve_and_stay_m_matrices(scheme, region_boundary, d_plane, with_inactive):
    gen = fpe.assemble_generator(_grid(stretched=with_inactive), _abp(d_plane), EDGES,
                                 absorbing_regions={"disk": _disk}, inactive=_outer if with_inactive else None,
                                 scheme=scheme, region_boundary=region_boundary)
    # central loses positivity at |Pe| > 2 (and everywhere with D = 0); the kappa reconstruction is not monotone
    m_matrix = scheme in ("sg", "upwind")
    _assert_conservative(gen, m_matrix)
    assert list(gen.sinks) == ["edge", "top", "disk"]  # walls in axis order, then the regions as given


@pytest.mark.parametrize("region_boundary", ["staircase", "crossing"])
@pytest.mark.parametrize("with_inactive", [False, True])
def test_lattice_generators_conserve_and_stay_m_matrices(region_boundary, with_inactive):
    mask = np.zeros(_grid().shape, dtype=bool)
    mask[3:5, 6:9, :] = True
    gen = fpe.assemble_generator(_grid(), _abp(0.0), EDGES, absorbing_regions={"box": mask, "disk": _disk},
                                 inactive=_outer if with_inactive else None, region_boundary=region_boundary,
                                 plane_transport="lattice")
    _assert_conservative(gen, m_matrix=True)
    assert list(gen.sinks) == ["edge", "top", "box", "disk"]


def test_lattice_plane_is_assembled_in_one_pass(monkeypatch):
    """The lattice jumps join the face contributions in the same store: the assembler does not recurse."""
    calls = []
    original = assembly.assemble_generator

    def counting(*args, **kwargs):
        calls.append(kwargs.get("plane_transport"))
        return original(*args, **kwargs)

    monkeypatch.setattr(assembly, "assemble_generator", counting)
    assembly.assemble_generator(_grid(), _abp(0.0), EDGES, absorbing_regions={"disk": _disk},
                                plane_transport="lattice")
    assert calls == ["lattice"]


@pytest.mark.parametrize("c", [0.0, 0.4])
def test_cross_diffusion_contribution_conserves_on_its_own(c):
    grid = Grid((stretched_axis("x", -3, 3, 11), uniform_axis("y", -3, 3, 9)))
    gen = fpe.assemble_generator(grid, _cross_model(c), {"x": fpe.Absorbing("x")})
    assert gen.has_cross_diffusion
    assert gen.column_sum_residual() < COLUMN_TOL


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("problem", ["cross-diffusion", "abp-crossing"])
def test_each_contribution_conserves_on_its_own(scheme, problem):
    """Every contribution's triplets have column sums equal to minus its own sink rates (cut faces included)."""
    if problem == "cross-diffusion":
        grid = Grid((stretched_axis("x", -3, 3, 11), uniform_axis("y", -3, 3, 9)))
        model, bcs, regions = _cross_model(0.3), {"x": fpe.Absorbing("x"), "y": fpe.Absorbing("y")}, None
    else:
        grid, model, bcs, regions = _grid(), _abp(0.05), EDGES, {"disk": _disk}
    ctx, _, _ = assembly._assembly_context(grid, model, bcs, absorbing_regions=regions, inactive=None,
                                           scheme=scheme_spec(scheme), crossing=regions is not None, lattice=False)
    for k in range(grid.ndim):
        faces = axis_faces(ctx, k)
        for contribution in (add_face_fluxes, add_absorbing_walls, add_cross_diffusion):
            store = TripletStore(grid.size)
            contribution(store, ctx, faces)
            if not store.rows:
                continue
            q = store.matrix()
            sinks = sum(store.sinks.values(), np.zeros(grid.size))
            residual = np.abs(np.asarray(q.sum(axis=0)).ravel() + sinks).max()
            assert residual <= COLUMN_TOL * np.abs(q.diagonal()).max(), (contribution.__name__, k)


def test_scheme_table_is_the_one_list_of_names():
    assert SCHEMES == tuple(SCHEME_TABLE)
    assert {s.two_point for s in SCHEME_TABLE.values()} <= {"sg", "upwind", "central"}
    assert scheme_spec("sg-upwind3").upwind3 and scheme_spec("sg-upwind3").two_point == "sg"
    with pytest.raises(ParameterError, match="scheme"):
        scheme_spec("sg-upwind5")


@pytest.mark.parametrize("transport", ["faces", "lattice"])
@pytest.mark.parametrize("d_plane", [0.0, 0.05])
def test_slab_conversion_gives_the_same_matrix_bit_for_bit(monkeypatch, transport, d_plane):
    """TripletStore.matrix converts the rows slab by slab above slab_triplets: the same CSR arrays, bit for bit.

    A slab keeps each row's triplets in their order of arrival, so every entry sums its
    duplicates in the same order as one conversion; exact zeros are dropped in both.
    """
    if transport == "lattice" and d_plane:
        pytest.skip("the lattice jumps need D = 0 in the plane")

    def build():
        return fpe.assemble_generator(_grid(), _abp(d_plane), EDGES, absorbing_regions={"disk": _disk},
                                      inactive=_outer, region_boundary="crossing", plane_transport=transport)

    whole = build()
    monkeypatch.setattr(TripletStore, "slab_triplets", 97)  # dozens of slabs, boundaries inside rows' ranges
    slabs = build()
    for name in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(whole.matrix, name), getattr(slabs.matrix, name)), name
    assert whole.sinks.keys() == slabs.sinks.keys()
    assert all(np.array_equal(whole.sinks[k], slabs.sinks[k]) for k in whole.sinks)
    assert not np.any(whole.matrix.data == 0.0)
