"""The transport-sweep Krylov solver (fpe.engine.kinetic_solver) against SuperLU, and its wiring and validation."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp

from fpe import mean_first_passage_time
from fpe.engine.backward import solver_method
from fpe.engine.errors import ConvergenceError, ParameterError
from fpe.engine.forward import arrival_time_distribution, propagate
from fpe.engine.kinetic_solver import KineticLayout, KineticSolver, _compiled_kernels, downwind_order, kinetic_layout
from fpe.engine.linalg import DirectSolver, make_solver
from fpe.models import OpticalTrapParameters
from fpe.models.optical_trap import Resolution, optical_trap_generator
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.photon_nudging import NudgingResolution, photon_nudging_generator

BACKENDS = ["scipy"] + (["numba"] if _compiled_kernels() is not None else [])


def _nudging(n: int = 24, n_angle: int = 12, d_trans: float = 0.0, transport: str = "faces"):
    params = PhotonNudgingParameters(outer_radius=25, outer_boundary="absorbing", d_trans=d_trans)
    return photon_nudging_generator(params, coords="x,y,phi", resolution=NudgingResolution(16, n_angle, n),
                                    plane_transport=transport)


def _trap(d_trans: float = 0.0):
    params = OpticalTrapParameters(beta=10, L=100, x_min=-50, d_trans=d_trans)
    return optical_trap_generator(params, closure="linear", coords="x,y,phi", resolution=Resolution(24, 12, 8))


CASES = {
    "nudging-faces-DT0": lambda: _nudging(),
    "nudging-lattice-DT0": lambda: _nudging(transport="lattice"),
    "nudging-rays-DT0": lambda: _nudging(n_angle=16, transport="rays"),
    "nudging-faces-DT0.005": lambda: _nudging(d_trans=0.005),
    "trap-DT0": lambda: _trap(),
    "trap-DT0.01": lambda: _trap(d_trans=0.01),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    gen = CASES[request.param]()
    return request.param, gen, DirectSolver(gen.matrix)


@pytest.mark.parametrize("backend", BACKENDS)
def test_adjoint_and_forward_solves_agree_with_superlu(case, backend):
    name, gen, direct = case
    solver = KineticSolver(gen.matrix, kinetic_layout(gen), rtol=1e-11, backend=backend)
    b = -np.ones(gen.size)
    p0 = gen.initial_distribution({"x": 0.0, "y": 0.0})
    for rhs, transpose in ((b, True), (-p0, False)):
        exact = direct.solve(rhs, transpose=transpose)
        x = solver.solve(rhs, transpose=transpose)
        # rtol 1e-11 on the residual; the condition number of these M-matrices is < 1e3
        # relative to the solution scale, so 1e-8 of max|x| is a safe, still tight bound.
        assert np.max(np.abs(x - exact)) <= 1e-8 * np.max(np.abs(exact)), name
    assert solver.max_residual <= 1e-11
    info = solver.info()
    assert info["backend"] == backend and len(info["iterations"]) == 2


def test_sweep_is_exact_for_pure_advection():
    """D_T = 0: each angle slice is acyclic, so the downwind order makes it exactly triangular."""
    gen = _nudging(transport="lattice")
    layout = kinetic_layout(gen)
    a = gen.matrix.T.tocsr()
    coo = sp.coo_matrix(a)
    keep = layout.angle[coo.row] == layout.angle[coo.col]
    assert not keep.all()  # the angular couplings are there, and must not enter the order
    block = sp.csr_matrix((coo.data[keep], (coo.row[keep], coo.col[keep])), shape=a.shape)
    order = downwind_order(block, layout.angle)
    permuted = block[order][:, order]
    assert sp.triu(permuted, 1).nnz == 0
    assert np.array_equal(np.sort(order), np.arange(gen.size))


@pytest.mark.parametrize("transpose", [False, True])
def test_solver_sweep_stays_exact_with_asymmetric_angular_couplings(transpose):
    """An angular drift makes the phi couplings asymmetric: the solver's own sweep must stay triangular."""
    gen = _nudging(transport="lattice")
    layout = kinetic_layout(gen)
    coo = sp.coo_matrix(gen.matrix)
    cross = layout.angle[coo.row] != layout.angle[coo.col]
    scale = np.where(cross, np.random.default_rng(5).uniform(0.3, 1.7, coo.nnz), 1.0)
    data = coo.data * scale
    off = coo.row != coo.col
    matrix = sp.csr_matrix((data, (coo.row, coo.col)), shape=coo.shape)
    # restore zero column sums (conservation) after rescaling the off-diagonal rates
    loss = np.bincount(coo.col[off], weights=data[off], minlength=gen.size) + np.asarray(
        sum(gen.sinks.values())).ravel()
    matrix = (matrix - sp.diags(matrix.diagonal()) - sp.diags(loss)).tocsr()
    solver = KineticSolver(matrix, layout)
    solver.prepare(transpose=transpose)
    assert solver.info()["sweep_upper_fraction"] == 0.0
    x = solver.solve(-np.ones(gen.size), transpose=transpose)
    direct = DirectSolver(matrix).solve(-np.ones(gen.size), transpose=transpose)
    assert np.allclose(x, direct, rtol=1e-8)


def test_mfpt_method_kinetic_matches_direct_and_auto_rule():
    gen = _nudging(n=20, n_angle=8)
    direct = mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, method="direct")
    kinetic = mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, method="kinetic")
    assert kinetic.value == pytest.approx(direct.value, rel=1e-9)
    # The target splitting is 0 here: an absolute bound of the solver's tolerance (rtol 1e-10 on the
    # residual); below COMPLEMENT_FLOOR it is solved for, not taken as 1 minus the other sinks'.
    assert kinetic.splitting["target"] == pytest.approx(direct.splitting["target"], rel=1e-9, abs=1e-9)
    assert kinetic.moments[1] == pytest.approx(direct.moments[1], rel=1e-8)
    assert kinetic.diagnostics["solver"].startswith("iterative (GMRES + transport sweeps")
    assert kinetic.diagnostics["peak_rss_mb"] > 0
    assert gen.size < 10_000 and solver_method(gen, "auto") == "auto"  # make_solver's SuperLU rule
    big = _nudging(n=40, n_angle=16)
    assert big.size > 10_000 and solver_method(big, "auto") == "kinetic"


def test_forward_kinetic_steps_and_duality():
    """Implicit steps with the kinetic solver equal the SuperLU ones; the mean equals the adjoint MFPT."""
    gen = _nudging(n=12, n_angle=6)
    start = {"x": 0.0, "y": 0.0}
    direct = arrival_time_distribution(gen, start, linear_solver="direct", survival_tol=1e-4)
    kinetic = arrival_time_distribution(gen, start, linear_solver="kinetic", survival_tol=1e-4)
    assert kinetic.diagnostics["linear_solver"] == "kinetic"
    assert kinetic.diagnostics["steps"] == direct.diagnostics["steps"]
    assert np.max(np.abs(kinetic.density - direct.density)) <= 1e-7 * np.max(direct.density)
    adjoint = mean_first_passage_time(gen, start, method="kinetic", moments=1)
    # The forward mean carries the adaptive stepper's error (rtol 1e-4 per step), not the solver's.
    assert kinetic.mean == pytest.approx(adjoint.value, rel=2e-3)


def test_failure_raises_convergence_error():
    gen = _nudging(n=20, n_angle=8)
    solver = KineticSolver(gen.matrix, kinetic_layout(gen), rtol=1e-14, restart=1, maxiter=1)
    with pytest.raises(ConvergenceError, match="kinetic GMRES did not converge"):
        solver.solve(-np.ones(gen.size), transpose=True)


def test_unconverged_solve_raises_convergence_error():
    gen = _nudging(n=16, n_angle=8)
    closed = gen.matrix + sp.diags(np.asarray(gen.matrix.sum(axis=0)).ravel() * -1.0)
    with pytest.raises(ConvergenceError, match="did not converge"):
        KineticSolver(closed, kinetic_layout(gen), maxiter=2).solve(np.ones(gen.size), transpose=True)


def test_forward_kinetic_refusal_names_linear_solver():
    gen = _trap()
    two_axis = optical_trap_generator(OpticalTrapParameters(beta=10, L=100, x_min=-50), closure="linear",
                                      coords="x,phi", resolution=Resolution(24, 12, 8))
    with pytest.raises(ParameterError, match="linear_solver"):
        propagate(two_axis, {"x": 0.0}, t_max=1.0, linear_solver="kinetic")
    assert gen.grid.axes[2].periodic


def test_validation_of_new_keywords():
    gen = _nudging(n=16, n_angle=8)
    layout = kinetic_layout(gen)
    with pytest.raises(ParameterError, match="backend"):
        KineticSolver(gen.matrix, layout, backend="fortran")
    with pytest.raises(ParameterError, match="restart"):
        KineticSolver(gen.matrix, layout, restart=0)
    with pytest.raises(ParameterError, match="rtol"):
        KineticSolver(gen.matrix, layout, rtol=0.0)
    with pytest.raises(ParameterError, match="layout"):
        KineticSolver(gen.matrix[:10, :10], layout)
    with pytest.raises(ParameterError, match="coarse_cells"):
        kinetic_layout(gen, coarse_cells=0)
    with pytest.raises(ParameterError, match="layout"):
        make_solver(gen.matrix, method="kinetic")
    with pytest.raises(ParameterError, match="method"):
        mean_first_passage_time(gen, {"x": 0.0, "y": 0.0}, method="sweepy")
    with pytest.raises(ParameterError, match="linear_solver"):
        propagate(gen, {"x": 0.0, "y": 0.0}, linear_solver="cg")
    two_axes = optical_trap_generator(OpticalTrapParameters(beta=10, L=100), closure="linear", coords="x,phi",
                                      resolution=Resolution(16, 8))
    with pytest.raises(ParameterError, match="three axes"):
        mean_first_passage_time(two_axes, {"x": 0.0}, method="kinetic")


def test_trap_xyphi_with_kinetic_solver_equals_the_x_phi_reduction():
    """The trap's arrival at x = L does not depend on y: (x, y, phi) reproduces (x, phi) on any y-grid."""
    from fpe.models.solve import XYPHI_TRAP_RESOLUTIONS

    params = OpticalTrapParameters(beta=10, L=100, x_min=-50)
    res = Resolution(48, 12, 8)
    full = optical_trap_generator(params, closure="linear", coords="x,y,phi", resolution=res)
    reduced = optical_trap_generator(params, closure="linear", coords="x,phi", resolution=res)
    t_full = mean_first_passage_time(full, {"x": 0.0, "y": 0.0}, method="kinetic", moments=1).value
    t_reduced = mean_first_passage_time(reduced, {"x": 0.0}, method="direct", moments=1).value
    assert t_full == pytest.approx(t_reduced, rel=1e-9)  # solver tolerance 1e-10 on the residual
    assert all(r.n_y == 8 for r in XYPHI_TRAP_RESOLUTIONS.values())


def test_named_preset_too_large_for_three_axes_is_refused(monkeypatch):
    import fpe.models.solve as solve

    monkeypatch.setattr(solve, "PRESET_CELL_LIMIT_3D", 1000)
    monkeypatch.setitem(solve.XYPHI_TRAP_RESOLUTIONS, "coarse", Resolution(32, 8, 8))  # 2048 cells: cheap
    with pytest.raises(ParameterError, match="resolution"):
        solve.optical_trap_mfpt(OpticalTrapParameters(beta=10, L=100, x_min=-50), coords="x,y,phi",
                                resolution="coarse")


def test_named_preset_forward_run_on_three_axes_is_refused(monkeypatch):
    import fpe.models.solve as solve

    monkeypatch.setattr(solve, "FORWARD_PRESET_CELL_LIMIT_3D", 1000)
    monkeypatch.setitem(solve.XYPHI_TRAP_RESOLUTIONS, "coarse", Resolution(32, 8, 8))
    with pytest.raises(ParameterError, match="forward"):
        solve.optical_trap_arrival(OpticalTrapParameters(beta=10, L=100, x_min=-50), coords="x,y,phi",
                                   resolution="coarse")
    assert solve.FORWARD_PRESET_CELL_LIMIT_3D < 32 * 8 * 8 < solve.PRESET_CELL_LIMIT_3D


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("transpose", [False, True])
def test_preconditioner_is_one_fixed_linear_map(backend, transpose):
    """M (a r1 + b r2) = a M r1 + b M r2: the reused work arrays carry nothing from one application to the next."""
    gen = _nudging(d_trans=0.005)
    solver = KineticSolver(gen.matrix, kinetic_layout(gen), backend=backend)
    pre = solver._preconditioner(transpose)
    rng = np.random.default_rng(7)
    r1, r2 = rng.standard_normal(gen.size), rng.standard_normal(gen.size)
    out = np.empty(gen.size)
    m1, m2 = pre(r1, out).copy(), pre(r2, out).copy()
    combined = pre(2.0 * r1 - 3.0 * r2, out)
    # Rounding only: the cycle has a few dozen flops per entry on values of order |M r|.
    assert np.max(np.abs(combined - (2.0 * m1 - 3.0 * m2))) <= 1e-11 * np.max(np.abs(m1) + np.abs(m2))
    assert np.array_equal(pre(r1, out), m1)  # the same input gives the same output, bit for bit


def test_zero_right_hand_side_gives_zero_without_iterations():
    gen = _nudging(n=16, n_angle=8)
    solver = KineticSolver(gen.matrix, kinetic_layout(gen))
    assert np.array_equal(solver.solve(np.zeros(gen.size), transpose=True), np.zeros(gen.size))
    assert solver.iterations == [0]


def test_preconditioner_memory_against_the_matrix():
    """Solver set-up peak and retained memory, in units of the caller's matrix's bytes.

    Retained at D_T = 0 (5 entries a row, 64 bytes a cell): the angle-major cell
    layout and permutation (~20 bytes), the float32 sweep triangle and diagonal
    (~28), five float32 line bands (20), the sweep order (4) and the float32 modes
    (16 for cos/sin of phi and 2 phi): 1.41 of the matrix, measured (1.29 with the
    first modes only), and no reordered copy of the matrix; the solver that held
    an angle-major copy retained 2.24.  The set-up's transients (relabelled entry
    rows and columns, masks, one prolongation block at a time) peaked at 3.62 of
    the matrix, against 4.37 with the copy.  tracemalloc counts numpy's
    allocations exactly, so the bounds sit between the two.
    """
    gen = _nudging(n=48, n_angle=16)
    a = gen.matrix
    matrix_bytes = a.data.nbytes + a.indices.nbytes + a.indptr.nbytes
    layout = kinetic_layout(gen)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        solver = KineticSolver(gen.matrix, layout)
        solver.prepare(transpose=True)
        retained, peak = (value - base for value in tracemalloc.get_traced_memory())
    finally:
        tracemalloc.stop()
    assert np.shares_memory(solver.matrix.data, a.data)  # GMRES multiplies by the caller's matrix, not a copy
    assert retained <= 1.75 * matrix_bytes
    assert peak <= 3.95 * matrix_bytes


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("transpose", [False, True])
def test_any_caller_cell_order(backend, transpose):
    """Cells in a random order (no transpose structure): the gathers into angle-major order and back."""
    gen = _nudging(d_trans=0.005)
    layout = kinetic_layout(gen)
    perm = np.random.default_rng(3).permutation(gen.size)
    matrix = gen.matrix[perm][:, perm].tocsr()
    shuffled = KineticLayout(angle=layout.angle[perm], space=layout.space[perm], aggregate=layout.aggregate[perm],
                             phase=layout.phase[perm], n_angle=layout.n_angle, angular_modes=layout.angular_modes,
                             n_aggregates=layout.n_aggregates, aggregation=layout.aggregation,
                             angle_axis=layout.angle_axis)
    solver = KineticSolver(matrix, shuffled, rtol=1e-11, backend=backend)
    assert solver._block is None
    b = -np.ones(gen.size)
    x = solver.solve(b, transpose=transpose)
    exact = DirectSolver(matrix).solve(b, transpose=transpose)
    # rtol 1e-11 on the residual, condition < 1e3 relative to the solution scale (as above).
    assert np.max(np.abs(x - exact)) <= 1e-8 * np.max(np.abs(exact))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("transpose", [False, True])
def test_angular_lines_that_are_not_tridiagonal(backend, transpose):
    """A jump of two angle cells: the lines are factorised by SuperLU and their couplings kept as a matrix."""
    gen = _nudging()
    layout = kinetic_layout(gen)
    m = layout.n_angle
    cells = np.arange(gen.size)
    assert np.array_equal(layout.angle, cells % m)  # complete lines, angle fastest
    target = cells - cells % m + (cells % m + 2) % m
    rate = 0.05 * np.abs(gen.matrix.diagonal()).mean()
    jump = sp.csr_matrix((np.full(gen.size, rate), (target, cells)), shape=gen.matrix.shape)
    matrix = (gen.matrix + jump - rate * sp.identity(gen.size)).tocsr()  # column sums kept
    solver = KineticSolver(matrix, layout, rtol=1e-11, backend=backend)
    solver.prepare(transpose=transpose)
    assert solver._preconditioner(transpose).lines is not None
    b = -np.ones(gen.size)
    x = solver.solve(b, transpose=transpose)
    exact = DirectSolver(matrix).solve(b, transpose=transpose)
    assert np.max(np.abs(x - exact)) <= 1e-8 * np.max(np.abs(exact))  # as above


@pytest.mark.parametrize("modes", [1, 2, 3])
def test_coarse_angular_orders_all_solve_to_the_direct_answer(modes):
    """The coarse space's Fourier order K changes the iterations, not the answer."""
    gen = _nudging(d_trans=0.005)
    exact = DirectSolver(gen.matrix).solve(-np.ones(gen.size), transpose=True)
    solver = KineticSolver(gen.matrix, kinetic_layout(gen, angular_modes=modes), rtol=1e-11)
    x = solver.solve(-np.ones(gen.size), transpose=True)
    assert solver.layout.angular_modes == modes
    # rtol 1e-11 on the residual, condition < 1e3 relative to the solution scale (as above).
    assert np.max(np.abs(x - exact)) <= 1e-8 * np.max(np.abs(exact))


def test_coarse_angular_order_needs_2k_plus_1_angle_cells():
    """2 K + 1 modes on fewer angle cells are not independent (a singular coarse operator): refused."""
    gen = _nudging()  # 12 angle cells
    assert kinetic_layout(gen, angular_modes=5).angular_modes == 5
    for modes in (6, 0):
        with pytest.raises(ParameterError, match="angular_modes"):
            kinetic_layout(gen, angular_modes=modes)


@pytest.mark.parametrize("n_angle", [3, 4, 5, 6])
def test_few_angle_cells_get_a_coarse_order_they_resolve(n_angle):
    """The default order is min(2, (n_angle - 1) // 2): few headings still solve (K = 2 on 4 was singular)."""
    gen = _nudging(n_angle=n_angle, d_trans=0.005)
    layout = kinetic_layout(gen)
    assert layout.angular_modes == min(2, (n_angle - 1) // 2)
    exact = DirectSolver(gen.matrix).solve(-np.ones(gen.size), transpose=True)
    x = KineticSolver(gen.matrix, layout, rtol=1e-11).solve(-np.ones(gen.size), transpose=True)
    assert np.max(np.abs(x - exact)) <= 1e-8 * np.max(np.abs(exact))


def test_a_sweep_order_that_interleaves_the_slices_runs_in_one_part():
    """A given order whose angle slices are not contiguous is swept by one thread (parts would race)."""
    from fpe.engine.kinetic_solver import downwind_order

    gen = _nudging(n=40, n_angle=16, d_trans=0.005)
    serial = KineticSolver(gen.matrix, kinetic_layout(gen), threads=1)
    block = serial.matrix[serial.permutation][:, serial.permutation]
    order = downwind_order(block)  # no groups: slices interleave
    solver = KineticSolver(gen.matrix, kinetic_layout(gen), order=order, threads=2)
    b = np.random.default_rng(2).standard_normal(gen.size)
    x = solver.solve(b)
    if solver.kernels is not None:
        assert len(solver._preconditioners[False].sweep_chunks) == 1
    reference = KineticSolver(gen.matrix, kinetic_layout(gen), order=order, threads=1).solve(b)
    assert np.array_equal(x, reference)


def test_solver_threads_default_follows_the_environment(monkeypatch):
    from fpe.engine.kinetic_solver import THREADS_ENV, available_threads

    monkeypatch.setenv(THREADS_ENV, "1")
    assert available_threads() == 1
    assert KineticSolver(_nudging().matrix, kinetic_layout(_nudging())).threads == 1
    monkeypatch.setenv(THREADS_ENV, "zero")
    with pytest.raises(ParameterError, match=THREADS_ENV):
        available_threads()
    from fpe.app import sweep
    from fpe.app.sweep_grid import BLAS_ENV

    for name in (*BLAS_ENV, THREADS_ENV):  # restored by monkeypatch after the test
        monkeypatch.setenv(name, "4")
    sweep._pin_blas_threads()
    assert available_threads() == 1  # sweep and dask workers: one process per CPU already


@pytest.mark.parametrize("transpose", [False, True])
def test_threaded_sweeps_and_lines_give_the_serial_answer_bit_for_bit(transpose):
    """The angle slices and the lines are independent: any thread count gives the same iterates."""
    gen = _nudging(n=40, n_angle=16, d_trans=0.005)
    b = np.random.default_rng(5).standard_normal(gen.size)
    results = {}
    for threads in (1, 2, 3):
        solver = KineticSolver(gen.matrix, kinetic_layout(gen), threads=threads)
        results[threads] = (solver.solve(b, transpose=transpose), solver.iterations)
        if solver.kernels is not None and threads > 1:
            pre = solver._preconditioners[transpose]
            assert len(pre.sweep_chunks) > 1 and len(pre.line_chunks) > 1
    for threads in (2, 3):
        assert np.array_equal(results[threads][0], results[1][0])
        assert results[threads][1] == results[1][1]
    with pytest.raises(ParameterError, match="threads"):
        KineticSolver(gen.matrix, kinetic_layout(gen), threads=0)
