"""Generator structure: conservation, M-matrix, Boltzmann steady state, property tests."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles import drift_diffusion_1d, fitted_order, potential_model

import fpe
from fpe.engine.grid import Axis, Grid, stretched_axis, uniform_axis

# Column sums are sums of O(10) rates per column, each at most the largest
# diagonal entry in magnitude: a residual (relative to that entry) of a few
# hundred ulp is round-off; anything above 1e-12 is a real leak.
COLUMN_TOL = 1e-12


def _null_vector(gen):
    """Normalised null vector of a (small, closed) generator, via the dense SVD."""
    basis = scipy.linalg.null_space(gen.matrix.toarray())
    assert basis.shape[1] == 1, "a connected closed generator has a one-dimensional kernel"
    p = basis[:, 0]
    return p / p.sum()


# ---------------------------------------------------------------------------
# conservation and positivity on fixed examples
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["sg", "upwind", "central"])
def test_column_sums_plus_sinks_vanish(scheme):
    g = Grid(
        (
            stretched_axis("x", -1, 1, 12, refine="both"),
            uniform_axis("phi", 0, 2 * np.pi, 5, periodic=True),
        )
    )
    model = fpe.DriftDiffusionModel(
        ("x", "phi"),
        lambda x, phi: (1.0 + 0.5 * np.cos(phi) + 0 * x, 0.3 * np.sin(x) + 0 * phi),
        lambda x, phi: {(0, 0): 0.2 + 0.1 * x**2 + 0 * phi, (1, 1): 0.5 + 0 * x * phi},
    )
    gen = fpe.assemble_generator(
        g, model, {"x": (fpe.Absorbing("wall"), fpe.Absorbing("target"))}, scheme=scheme
    )
    assert gen.column_sum_residual() < 1e-15 * 10  # ~1e-15: a handful of ulp, see COLUMN_TOL
    assert set(gen.sink_labels) == {"wall", "target"}
    assert np.all(gen.total_sink_rate >= 0)
    if scheme != "central":
        assert gen.min_off_diagonal() >= 0.0 and gen.is_m_matrix


def test_central_scheme_loses_positivity_at_high_peclet():
    # Pe = V h / D = 10 * 0.1 / 0.01 = 100 > 2: central differencing gives a negative rate
    g = Grid((uniform_axis("x", 0, 1, 10),))
    gen = fpe.assemble_generator(g, drift_diffusion_1d(10.0, 0.01), scheme="central")
    assert gen.min_off_diagonal() < 0 and not gen.is_m_matrix
    sg = fpe.assemble_generator(g, drift_diffusion_1d(10.0, 0.01), scheme="sg")
    assert sg.is_m_matrix


def test_zero_diffusion_axis_is_pure_upwind():
    g = Grid((uniform_axis("x", 0, 1, 4),))
    gen = fpe.assemble_generator(
        g, drift_diffusion_1d(2.0, 0.0), {"x": (fpe.Reflecting(), fpe.Absorbing())}
    )
    q = gen.matrix.toarray()
    # transport to the right at rate v/h = 8 per cell; the last cell exits into the sink
    np.testing.assert_allclose(np.diag(q, -1), 8.0, rtol=1e-14)
    np.testing.assert_array_equal(np.diag(q, 1), 0.0)
    np.testing.assert_allclose(gen.sinks["target"], [0, 0, 0, 8.0], rtol=1e-14)


# ---------------------------------------------------------------------------
# Boltzmann steady state
# ---------------------------------------------------------------------------
def test_boltzmann_exact_for_linear_potential_on_nonuniform_grid(rng):
    # U = f x: SG integrates the constant V/D exactly between any two centres,
    # so the kernel is exp(-U(x_c)/D) * width_c to round-off (cond ~ e^{fL/D}).
    f, D = 1.7, 0.4
    edges = np.concatenate([[0.0], np.sort(rng.uniform(0, 2, 18)), [2.0]])
    g = Grid((Axis("x", edges),))
    gen = fpe.assemble_generator(g, potential_model(lambda x: f + 0 * x, D))
    p = _null_vector(gen)
    x, w = g.axes[0].centers, g.axes[0].widths
    expected = np.exp(-f * x / D) * w
    np.testing.assert_allclose(p, expected / expected.sum(), rtol=1e-10)


def test_boltzmann_exact_in_2d_for_linear_potential():
    fx, fy, D = 0.8, -1.2, 0.5
    g = Grid(
        (
            stretched_axis("x", 0, 1, 7, refine="upper", ratio=3.0),
            stretched_axis("y", -1, 1, 6, refine="both"),
        )
    )
    model = fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (-fx + 0 * x * y, -fy + 0 * x * y),
        lambda x, y: {(0, 0): D + 0 * x * y, (1, 1): D + 0 * x * y},
    )
    gen = fpe.assemble_generator(g, model)
    p = _null_vector(gen)
    X, Y = g.center_coordinates()
    expected = (np.exp(-(fx * X + fy * Y) / D) * g.cell_volumes.reshape(g.shape)).ravel()
    # dense SVD on a 42-cell matrix: round-off ~1e-13
    np.testing.assert_allclose(p, expected / expected.sum(), rtol=1e-10)


def test_boltzmann_converges_for_nonlinear_potential():
    # double well U = x^4 - 2 x^2 (+ tilt): on a uniform grid the face drift
    # -U'(x_f) differs from the secant -(U_R - U_L)/h by O(h^2), so the kernel
    # converges at second order.
    D = 0.5
    U = lambda x: x**4 - 2 * x**2 + 0.3 * x  # noqa: E731
    dU = lambda x: 4 * x**3 - 4 * x + 0.3  # noqa: E731
    ns, errs = [16, 32, 64], []
    for n in ns:
        g = Grid((uniform_axis("x", -2, 2, n),))
        p = _null_vector(fpe.assemble_generator(g, potential_model(dU, D)))
        x, w = g.axes[0].centers, g.axes[0].widths
        expected = np.exp(-U(x) / D) * w
        errs.append(np.abs(p - expected / expected.sum()).sum())
    order = fitted_order(ns, errs)
    # measured ~2.0; 1.8 leaves room for the pre-asymptotic coarsest grid
    assert order > 1.8, (errs, order)
    assert errs[-1] < 2e-3  # L1 error of the finest kernel (measured ~7e-4)


@pytest.mark.parametrize("drift", ["noise-induced", "none"])
def test_ito_steady_state_with_variable_diffusion(drift):
    # Ito zero flux A psi = (D psi)': with A = D' the density is uniform, with
    # A = 0 it is psi ~ 1/D.  The face velocity V = A - dD/dq is what makes the
    # difference; on a stretched grid it converges at second order (measured 2.00).
    def d_of(x):
        return 0.3 + 0.2 * np.sin(2 * x)

    def a_of(x):
        return 0.4 * np.cos(2 * x) if drift == "noise-induced" else 0 * x

    model = fpe.DriftDiffusionModel(("x",), lambda x: (a_of(x),), lambda x: {(0, 0): d_of(x)})
    ns, errs = [16, 32, 64], []
    for n in ns:
        axis = stretched_axis("x", -1, 2, n, refine="both", ratio=3.0)
        p = _null_vector(fpe.assemble_generator(Grid((axis,)), model))
        psi = np.ones(n) if drift == "noise-induced" else 1.0 / d_of(axis.centers)
        expected = psi * axis.widths
        errs.append(np.abs(p - expected / expected.sum()).sum())
    assert fitted_order(ns, errs) > 1.8, errs  # 1.8: margin below the measured 2.00
    assert errs[-1] < 1e-3, errs  # measured 2.6e-4 (noise-induced drift) at n = 64


# ---------------------------------------------------------------------------
# cross-diffusion
# ---------------------------------------------------------------------------
def _cross_model(c):
    return fpe.DriftDiffusionModel(
        ("x", "y"),
        lambda x, y: (0 * x * y, 0 * x * y),
        lambda x, y: {(0, 0): 1 + 0 * x * y, (1, 1): 1 + 0 * x * y, (0, 1): c + 0 * x * y},
    )


def test_cross_diffusion_assembles_conserves_and_reports_m_matrix():
    g = Grid((uniform_axis("x", -6, 6, 21), uniform_axis("y", -6, 6, 21)))
    gen = fpe.assemble_generator(g, _cross_model(0.5))
    assert gen.has_cross_diffusion
    assert gen.column_sum_residual() < COLUMN_TOL
    # the central 9-point cross stencil has corner rates of both signs
    assert gen.is_m_matrix is False
    assert gen.is_m_matrix == (gen.min_off_diagonal() >= 0)
    assert gen.describe()["m_matrix"] is False and gen.describe()["cross_diffusion"] is True
    plain = fpe.assemble_generator(g, _cross_model(0.0))
    assert not plain.has_cross_diffusion and plain.is_m_matrix


def test_cross_diffusion_gives_the_right_covariance():
    # Ito: d<xy>/dt = 2 D_xy for a pure constant diffusion, so Cov(t) = 2 D_xy t.
    # Walls 6 sigma away; expm is exact in time.  On 41^2 cells the measured
    # error is ~1e-7 (second-order discretisation of a smooth Gaussian).
    c, t = 0.5, 0.5
    g = Grid((uniform_axis("x", -6, 6, 41), uniform_axis("y", -6, 6, 41)))
    gen = fpe.assemble_generator(g, _cross_model(c))
    # negative_tol: not an M-matrix, a delta start acquires small negative cells
    sol = fpe.propagate(gen, {"x": 0.0, "y": 0.0}, method="expm", dt=t, t_max=t, negative_tol=1e-3)
    p = sol.final_state.reshape(g.shape)
    X, Y = g.center_coordinates()
    assert (p * X * Y).sum() == pytest.approx(2 * c * t, abs=1e-5)
    assert (p * X * X).sum() == pytest.approx(2 * t, abs=1e-5)


# ---------------------------------------------------------------------------
# absorbing regions, restrict/expand
# ---------------------------------------------------------------------------
def test_absorbing_region_removes_cells_and_feeds_its_sink():
    g = Grid((uniform_axis("x", -1, 1, 10), uniform_axis("y", -1, 1, 10)))
    model = _cross_model(0.0)
    gen = fpe.assemble_generator(
        g, model, absorbing_regions={"trap": lambda x, y: x**2 + y**2 < 0.2}
    )
    n_trap = int(np.sum(np.add.outer(g.axes[0].centers ** 2, g.axes[1].centers ** 2) < 0.2))
    assert gen.size == g.size - n_trap > 0
    assert gen.sink_labels == ("trap",)
    assert gen.column_sum_residual() < COLUMN_TOL
    assert gen.is_m_matrix
    # only the ring of cells next to the trap feeds it
    feeding = gen.expand(gen.sinks["trap"], fill=-1.0)
    assert np.all(feeding[feeding >= 0] >= 0)
    assert 0 < np.count_nonzero(gen.sinks["trap"]) < gen.size
    # expand / restrict are inverse on the active cells; trap cells get the fill value
    values = np.arange(gen.size, dtype=float)
    full = gen.expand(values)
    assert np.isnan(full).sum() == n_trap
    np.testing.assert_array_equal(gen.restrict(full), values)


def test_region_and_boundary_sinks_combine():
    g = Grid((uniform_axis("x", 0, 1, 8), uniform_axis("y", 0, 1, 4)))
    mask = np.zeros(g.shape, dtype=bool)
    mask[3, 1] = True
    gen = fpe.assemble_generator(
        g,
        _cross_model(0.0),
        {"x": (fpe.Reflecting(), fpe.Absorbing("edge"))},
        absorbing_regions={"hole": mask},
    )
    assert gen.sink_labels == ("edge", "hole")
    assert gen.column_sum_residual() < COLUMN_TOL


# ---------------------------------------------------------------------------
# property tests over random admissible coefficients
# ---------------------------------------------------------------------------
_MAX_CELLS = {1: 12, 2: 7, 3: 4}


@st.composite
def _axis(draw, name, periodic, max_cells):
    n = draw(st.integers(3 if periodic else 2, max_cells))
    # Rounded to 1e-6: a lower edge like -2.5e-306 (a normal float) makes the test's own
    # drift b*sin(2q) underflow under np.seterr(all="raise") -- a property of the strategy,
    # not of the engine.
    lower = round(draw(st.floats(-2.0, 0.0)), 6)
    length = draw(st.floats(0.5, 2.0))
    kind = "random" if periodic else draw(st.sampled_from(["uniform", "stretched", "random"]))
    if kind == "uniform":
        return uniform_axis(name, lower, lower + length, n, periodic=periodic)
    if kind == "stretched":
        return stretched_axis(
            name,
            lower,
            lower + length,
            n,
            refine=draw(st.sampled_from(["upper", "lower", "both"])),
            ratio=draw(st.floats(1.0, 8.0)),
        )
    # sorted random edges with width ratio <= 50
    widths = np.array(draw(st.lists(st.floats(0.02, 1.0), min_size=n, max_size=n)))
    edges = lower + length * np.concatenate([[0.0], np.cumsum(widths)]) / widths.sum()
    edges[-1] = lower + length
    return Axis(name, edges, periodic=periodic)


@st.composite
def problems(draw, need_sink=False, min_diffusion=0.0):
    """A random admissible (grid, model, boundaries, scheme)."""
    ndim = draw(st.integers(1, 3))
    names = ("x", "y", "z")[:ndim]
    axes, bcs = [], {}
    sides = st.sampled_from([fpe.Reflecting(), fpe.Absorbing("a"), fpe.Absorbing("b")])
    for k, name in enumerate(names):
        periodic = False if (k == 0 and need_sink) else draw(st.booleans())
        axes.append(draw(_axis(name, periodic, _MAX_CELLS[ndim])))
        if not periodic:
            lower = draw(sides)
            upper = fpe.Absorbing("target") if (k == 0 and need_sink) else draw(sides)
            bcs[name] = (lower, upper)
    # coefficients are 0 or of magnitude >= 1e-3 (a subnormal coefficient would
    # make the *test's* callables underflow, which is not what is tested here)
    amp = st.one_of(st.just(0.0), st.floats(1e-3, 1.0), st.floats(-1.0, -1e-3))
    a = draw(st.lists(amp, min_size=ndim, max_size=ndim))
    b = draw(st.lists(amp, min_size=ndim, max_size=ndim))
    dif = (
        st.floats(min_diffusion, 2.0)
        if min_diffusion > 0
        else st.one_of(st.just(0.0), st.floats(1e-3, 2.0))
    )
    d = draw(st.lists(dif, min_size=ndim, max_size=ndim))

    def drift(*q):
        s = sum(q)
        return tuple(a[k] + b[k] * np.sin(2.0 * q[k] + s) for k in range(ndim))

    def diffusion(*q):
        # D_kk >= d_k / 2 >= 0, varying in space (so the -dD/dq drift term is exercised)
        return {
            (k, k): d[k] * (1.0 + 0.5 * np.cos(q[0] + q[k])) + 0.0 * sum(q) for k in range(ndim)
        }

    model = fpe.DriftDiffusionModel(names, drift, diffusion)
    scheme = draw(st.sampled_from(["sg", "upwind"]))
    return Grid(tuple(axes)), model, bcs, scheme


_PROPERTY_SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@_PROPERTY_SETTINGS
@given(problems())
def test_property_conservation_and_m_matrix(problem):
    grid, model, bcs, scheme = problem
    gen = fpe.assemble_generator(grid, model, bcs, scheme=scheme)
    assert gen.column_sum_residual() < COLUMN_TOL
    # diagonal diffusion with SG or upwind: every off-diagonal rate is >= 0
    assert gen.min_off_diagonal() >= 0.0
    assert np.all(gen.matrix.diagonal() <= 0.0)
    assert all(np.all(r >= 0) for r in gen.sinks.values())
    absorbing = {c.sink for sides in bcs.values() for c in sides if isinstance(c, fpe.Absorbing)}
    assert set(gen.sink_labels) == absorbing


@_PROPERTY_SETTINGS
@given(problems(need_sink=True, min_diffusion=0.3))
def test_property_mfpt_is_positive_and_finite(problem):
    # D_kk >= 0.15 and |A| <= 2 on axes of length <= 2 keep every cell
    # connected to the sink and T below ~e^{27}: finite and well conditioned.
    grid, model, bcs, scheme = problem
    gen = fpe.assemble_generator(grid, model, bcs, scheme=scheme)
    start = {name: 0.5 * (grid.axis(name).lower + grid.axis(name).upper) for name in grid.names}
    result = fpe.mean_first_passage_time(gen, start, moments=2, wall_diagnostics=False)
    assert np.isfinite(result.value) and result.value > 0
    field = result.field
    assert np.all(np.isfinite(field)) and np.all(field > 0)
    # the second moment dominates the squared mean (variance >= 0) up to round-off
    assert result.moments[1] >= result.value**2 * (1 - 1e-9)
    assert sum(result.splitting.values()) == pytest.approx(1.0, abs=1e-8)  # solves to rtol 1e-10
