r"""Transport-sweep Krylov solver for generators on (plane, plane, angle) grids.

On an (x, y, phi) grid with D_T = 0 the generator is a kinetic transport
operator: advection in the plane, diffusion only in the angle,

.. math::  (Q^T T)(x, \phi) = v(x, \phi)\, e(\phi)\cdot\nabla T + D_R\, \partial_\phi^2 T .

For one fixed angle cell the plane part is pure upwind (or lattice-jump)
advection, whose dependency graph is acyclic: in downwind (topological) order
the slice block is triangular, and one ordered pass -- a *transport sweep* --
inverts it exactly in O(n).  The angular coupling of one spatial cell is a
(periodic) tridiagonal line, also solved exactly.  Their coupling is what is
iterated: GMRES, preconditioned by one multiplicative cycle

1. sweep every angle slice (exact when D_T = 0; a Gauss--Seidel pass in the
   same order over the downwind-dominant part when D_T > 0),
2. solve every angular line exactly,
3. sweep again,
4. a Galerkin coarse correction on the first angular Fourier modes
   (1, cos phi, sin phi) of spatial aggregates.

Step 4 is the synthetic acceleration of transport codes (Adams & Larsen 2002):
the slow error of steps 1-3 is smooth in space and in angle, the diffusion
limit.  The angle average alone (a P0 coarse space) misses that limit -- its
Galerkin operator keeps only the numerical diffusion of the upwinding -- and
did not reduce the iteration count (measured: 163 -> 124 iterations on
photon nudging, 100^2 x 32 cells), while the first moments (P1) did
(163 -> 32).  Everything is extracted from the assembled CSR matrix, so it
applies to every model, to absorbing sinks, periodic angles and reflecting
faces, to Q, Q^T and the implicit-step matrices c I - h Q alike.
"""

from __future__ import annotations

import copy
import functools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from fpe.engine.checks import require_choice, require_positive_int
from fpe.engine.errors import ConvergenceError, NonFiniteError, ParameterError

__all__ = ["BACKENDS", "KineticLayout", "KineticSolver", "downwind_order", "kinetic_layout"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Accepted values of :class:`KineticSolver`'s ``backend``.
BACKENDS = ("auto", "numba", "scipy")


@dataclass(frozen=True)
class KineticLayout:
    """Which active cells share an angle slice, a spatial cell, a coarse aggregate.

    Attributes
    ----------
    angle : ndarray of int, shape (n,)
        Index of each active cell along the angle axis.
    space : ndarray of int, shape (n,)
        Flat index of each active cell's spatial (plane) cell.
    aggregate : ndarray of int, shape (n,)
        Coarse spatial aggregate (blocks of ``aggregation`` x ``aggregation`` plane cells), 0..n_aggregates-1.
    phase : ndarray, shape (n,)
        Angle of each cell's centre in radians on a 2 pi period (for the Fourier modes).
    n_angle : int
        Cells along the angle axis.
    n_aggregates : int
        Number of coarse aggregates.
    aggregation : int
        Plane cells per aggregate along each plane axis.
    angle_axis : str
        Name of the angle axis.
    """

    angle: IntArray
    space: IntArray
    aggregate: IntArray
    phase: FloatArray
    n_angle: int
    n_aggregates: int
    aggregation: int
    angle_axis: str


def kinetic_layout(generator: Any, *, coarse_cells: int = 8000) -> KineticLayout:
    """The :class:`KineticLayout` of a generator on a 3-axis grid with one periodic (angle) axis.

    Parameters
    ----------
    generator : Generator
        Assembled generator; its grid must have three axes with more than one
        cell, the angle being the (last) periodic one.
    coarse_cells : int
        Target number of spatial aggregates of the coarse correction (the
        aggregation factor is the smallest that keeps the count at or below it).
    """
    coarse_cells = require_positive_int("coarse_cells", coarse_cells)
    grid = generator.grid
    axes = [k for k, axis in enumerate(grid.axes) if axis.n > 1]
    periodic = [k for k in axes if grid.axes[k].periodic]
    if len(axes) != 3 or not periodic:
        raise ParameterError("method", "kinetic", "a generator on three axes, one of them a periodic angle",
                             f"this grid has axes {grid.names} with shape {grid.shape}; use method='direct' "
                             "or 'amg'")
    k_angle = periodic[-1]
    plane = [k for k in axes if k != k_angle]
    index = np.unravel_index(generator.active, grid.shape)
    angle_axis = grid.axes[k_angle]
    angle = np.asarray(index[k_angle], dtype=np.int64)
    i, j = (np.asarray(index[k], dtype=np.int64) for k in plane)
    n_j = grid.shape[plane[1]]
    space = i * n_j + j
    n_plane = int(np.unique(space).size)
    aggregation = max(1, int(np.ceil(np.sqrt(n_plane / coarse_cells))))
    while True:
        key = (i // aggregation) * (n_j // aggregation + 1) + j // aggregation
        labels, aggregate = np.unique(key, return_inverse=True)
        if labels.size <= coarse_cells or aggregation >= max(grid.shape):
            break
        aggregation += 1
    phase = 2.0 * np.pi * (angle_axis.centers[angle] - angle_axis.lower) / angle_axis.length
    return KineticLayout(angle=angle, space=space, aggregate=aggregate.astype(np.int64), phase=phase,
                         n_angle=angle_axis.n,
                         n_aggregates=int(labels.size), aggregation=aggregation, angle_axis=angle_axis.name)


def downwind_order(block: sp.spmatrix, groups: IntArray | None = None) -> IntArray:
    """A cell order in which ``block`` is (nearly) lower triangular: the transport sweep order.

    Row r depends on column c where ``block[r, c] != 0``.  Of each pair of
    mutual couplings (diffusive faces, D_T > 0) only the larger one is kept as
    a dependency, so the graph is the downwind-dominant one; pure advection
    (D_T = 0) keeps every coupling and the order makes the block exactly
    triangular.  Kahn's algorithm runs level by level (a wavefront: all cells
    whose upwind cells are done), vectorised over each level; a cycle that
    survives the dominance rule is broken by releasing the cells with the
    fewest unfinished dependencies.

    ``groups`` (e.g. the angle slice of each cell, when no coupling crosses
    groups) sorts the cells group by group, wavefront by wavefront inside a
    group: with the cells held angle-major (:class:`KineticSolver`) a sweep
    then touches one slice's memory at a time.

    Returns
    -------
    ndarray of int, shape (n,)
        The permutation (cells in sweep order).
    """
    n = block.shape[0]
    coo = sp.coo_matrix(block)
    off = (coo.row != coo.col) & (coo.data != 0)
    row, col = coo.row[off].astype(np.int64), coo.col[off].astype(np.int64)
    # Equal mutual couplings (no drift) are ordered by index through a 1e-9 bias.
    weight = sp.csr_matrix((np.abs(coo.data[off]) * (1.0 + 1e-9 * (row > col)), (row, col)), shape=(n, n))
    kept = (weight > weight.T).tocoo()
    downstream = sp.csr_matrix((np.ones(kept.nnz, dtype=np.int8), (kept.col, kept.row)), shape=(n, n))
    pending = np.bincount(kept.row, minlength=n).astype(np.int64)
    level = np.empty(n, dtype=np.int64)
    placed = np.zeros(n, dtype=bool)
    front = np.flatnonzero(pending == 0)
    done = depth = 0
    while done < n:
        if front.size == 0:
            left = np.flatnonzero(~placed)
            front = left[pending[left] == pending[left].min()]
        level[front] = depth
        depth += 1
        done += front.size
        placed[front] = True
        starts, stops = downstream.indptr[front], downstream.indptr[front + 1]
        counts = stops - starts
        if counts.sum() == 0:
            front = np.empty(0, dtype=np.int64)
            continue
        offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        targets = downstream.indices[np.arange(counts.sum()) + offsets]
        candidates, hits = np.unique(targets, return_counts=True)
        pending[candidates] -= hits
        front = candidates[(pending[candidates] == 0) & ~placed[candidates]]
    keys = (np.arange(n), level) if groups is None else (np.arange(n), level, groups)
    return np.lexsort(keys).astype(np.int64)


def _sweep_kernel(indptr: Any, indices: Any, data: Any, diagonal: Any, r: Any) -> Any:
    """Forward substitution with a strictly lower CSR part and its diagonal, rows in sweep order."""
    x = np.empty_like(r)
    for i in range(r.size):
        total = r[i]
        for k in range(indptr[i], indptr[i + 1]):
            total -= data[k] * x[indices[k]]
        x[i] = total / diagonal[i]
    return x


def _cyclic_thomas(lower: Any, diagonal: Any, upper: Any, rhs: Any) -> Any:
    """Solve every periodic tridiagonal line at once; arrays of shape (m, lines), line index fastest.

    Row k of a line reads lower[k] x[k-1] + diagonal[k] x[k] + upper[k] x[k+1] = rhs[k]
    (indices mod m, m >= 3).  Thomas elimination on the line without its two
    corners, corrected by Sherman--Morrison (the cyclic algorithm).  Written in
    array operations so that numpy runs it vectorised over lines and numba
    compiles the same code.
    """
    m = diagonal.shape[0]
    gamma = -diagonal[0]
    corner_low, corner_up = lower[0], upper[m - 1]
    b = diagonal.copy()
    b[0] = diagonal[0] - gamma
    b[m - 1] = diagonal[m - 1] - corner_low * corner_up / gamma
    u = np.zeros_like(rhs)
    u[0] = gamma
    u[m - 1] = corner_up
    cp = np.empty_like(rhs)
    y = np.empty_like(rhs)
    z = np.empty_like(rhs)
    cp[0] = upper[0] / b[0]
    y[0] = rhs[0] / b[0]
    z[0] = u[0] / b[0]
    for k in range(1, m):
        denominator = b[k] - lower[k] * cp[k - 1]
        cp[k] = upper[k] / denominator
        y[k] = (rhs[k] - lower[k] * y[k - 1]) / denominator
        z[k] = (u[k] - lower[k] * z[k - 1]) / denominator
    for k in range(m - 2, -1, -1):
        y[k] = y[k] - cp[k] * y[k + 1]
        z[k] = z[k] - cp[k] * z[k + 1]
    factor = (y[0] + corner_low * y[m - 1] / gamma) / (1.0 + z[0] + corner_low * z[m - 1] / gamma)
    return y - factor * z


@functools.cache
def _compiled_kernels() -> tuple[Any, Any] | None:
    """The numba-compiled sweep and line kernels, or None without numba.

    numba is optional and imported here, on first use, because importing it
    costs ~0.5 s that every ``fpe`` command would otherwise pay; without it
    the sweep falls back to a SuperLU triangular solve and the lines to numpy
    (same result, slower per application).
    """
    try:
        import numba  # lazy: optional compiled sweeps, and ~1 s to import
    except ImportError:
        return None
    jit = numba.njit(cache=True, nogil=True)
    return jit(_sweep_kernel), jit(_cyclic_thomas)


class _Preconditioner:
    """One multiplicative cycle sweep -> angular lines -> sweep -> coarse P1 correction, for one matrix.

    Works in the solver's angle-major cell order (each angle slice contiguous),
    so one slice's sweep touches one block of memory.
    """

    def __init__(self, matrix: sp.csr_matrix, layout: KineticLayout, order: IntArray, *,
                 kernels: tuple[Any, Any] | None) -> None:
        self.matrix = matrix
        self.kernels = kernels
        n = matrix.shape[0]
        coo = matrix.tocoo()
        same_angle = layout.angle[coo.row] == layout.angle[coo.col]
        same_space = layout.space[coo.row] == layout.space[coo.col]
        self.order = order
        self.inverse = np.empty(n, dtype=np.int64)
        self.inverse[order] = np.arange(n)
        rows, cols = self.inverse[coo.row[same_angle]], self.inverse[coo.col[same_angle]]
        lower = rows >= cols
        self.upper_fraction = float(np.abs(coo.data[same_angle][~lower]).sum()
                                    / max(np.abs(coo.data[same_angle]).sum(), 1e-300))
        # The slice blocks in downwind order; their lower triangle is the whole block when
        # D_T = 0.  Stored in sweep order so the substitution streams through it (reading
        # the rows in place, in sweep order, was 5x slower at 1e6 cells: cache misses).
        rows, cols, vals = rows[lower], cols[lower], coo.data[same_angle][lower]
        if kernels is None:
            # SuperLU with the natural order and no pivoting factorises a triangular matrix
            # without fill: a compiled triangular solve.
            self.sweep = _factor(sp.csc_matrix((vals, (rows, cols)), shape=(n, n)), natural=True,
                                 what="transport sweep")
        else:
            diagonal = np.zeros(n)
            np.add.at(diagonal, rows[rows == cols], vals[rows == cols])
            if np.any(diagonal == 0.0):
                raise ConvergenceError("a cell of the transport sweep has no outflow (zero diagonal); "
                                       "every cell must be able to reach a sink -- try method='amg'")
            strict = rows != cols
            self.sweep = (sp.csr_matrix((vals[strict], (rows[strict], cols[strict])), shape=(n, n)), diagonal)
        self.line_bands = _periodic_lines(coo, same_space, layout)
        self.lines = None
        if self.line_bands is None:
            # Incomplete or non-tridiagonal lines: factorise them, each line contiguous.
            self.line_order = np.lexsort((layout.angle, layout.space))
            self.line_inverse = np.empty(n, dtype=np.int64)
            self.line_inverse[self.line_order] = np.arange(n)
            rows, cols = self.line_inverse[coo.row[same_space]], self.line_inverse[coo.col[same_space]]
            lines = sp.csc_matrix((coo.data[same_space], (rows, cols)), shape=(n, n))
            self.lines = _factor(lines, natural=True, what="angular lines")
        # Coarse space: (1, cos phi, sin phi) on each spatial aggregate, Galerkin operator.
        m = layout.n_aggregates
        modes = (np.ones(n), np.cos(layout.phase), np.sin(layout.phase))
        cells = np.arange(n)
        self.prolongation = sp.csr_matrix(
            (np.concatenate(modes), (np.tile(cells, 3), np.concatenate([layout.aggregate + q * m for q in range(3)]))),
            shape=(n, 3 * m))
        self.restriction = self.prolongation.T.tocsr()
        coarse = (self.restriction @ matrix @ self.prolongation).tocsc()
        self.coarse = _factor(coarse, natural=False, what="coarse angular-moment operator")
        self.coarse_size = coarse.shape[0]

    def __call__(self, r: FloatArray) -> FloatArray:
        a = self.matrix
        x = self.transport_sweep(r)
        x += self.angular_lines(r - a @ x)
        x += self.transport_sweep(r - a @ x)
        x += self.prolongation @ self.coarse.solve(self.restriction @ (r - a @ x))
        return x

    def transport_sweep(self, r: FloatArray) -> FloatArray:
        """One sweep of every angle slice in downwind order (exact inverse of the slice blocks if acyclic)."""
        if self.kernels is None:
            return self.sweep.solve(r[self.order])[self.inverse]
        lower, diagonal = self.sweep
        return self.kernels[0](lower.indptr, lower.indices, lower.data, diagonal, r[self.order])[self.inverse]

    def angular_lines(self, r: FloatArray) -> FloatArray:
        """Exact solve of the angular coupling of every spatial cell."""
        if self.lines is not None:
            return self.lines.solve(r[self.line_order])[self.line_inverse]
        lower, diagonal, upper = self.line_bands
        solve = _cyclic_thomas if self.kernels is None else self.kernels[1]
        return solve(lower, diagonal, upper, r.reshape(diagonal.shape)).reshape(-1)


def _periodic_lines(coo: sp.coo_matrix, same_space: NDArray[np.bool_],
                    layout: KineticLayout) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """(lower, diagonal, upper) bands, shape (n_angle, lines), of complete periodic tridiagonal lines, or None.

    Needs the angle-major order: cell k * lines + s is angle k of spatial cell s.
    """
    m = layout.n_angle
    n = layout.angle.size
    if m < 3 or n % m:
        return None
    shape = (m, n // m)
    if np.any(layout.angle.reshape(shape) != np.arange(m)[:, None]) or np.any(
            layout.space.reshape(shape) != layout.space[: n // m][None, :]):
        return None
    row, col, val = coo.row[same_space], coo.col[same_space], coo.data[same_space]
    k_row, k_col = layout.angle[row], layout.angle[col]
    line = row % shape[1]
    bands = []
    matched = np.zeros(row.size, dtype=bool)
    for shift in (-1, 0, 1):
        hit = k_col == (k_row + shift) % m
        matched |= hit
        band = np.zeros(shape)
        band[k_row[hit], line[hit]] = val[hit]  # canonical CSR: one entry per position
        bands.append(band)
    if not matched.all():
        return None
    return bands[0], bands[1], bands[2]


def _factor(matrix: sp.csc_matrix, *, natural: bool, what: str) -> Any:
    try:
        if natural:
            return spla.splu(matrix, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True})
        return spla.splu(matrix)
    except RuntimeError as exc:
        raise ConvergenceError(f"the {what} of the kinetic preconditioner is singular ({exc}); "
                               "every cell must be able to reach a sink -- try method='amg'") from exc


class KineticSolver:
    """GMRES with the transport-sweep preconditioner (see module docstring); residual checked.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The matrix A (the generator Q, or c I - h Q for implicit steps).
    layout : KineticLayout
        Cell structure from :func:`kinetic_layout`.
    rtol : float
        Required true relative residual ||A x - b||_2 / ||b||_2.
    restart : int
        GMRES restart length (memory: restart + 2 vectors of n).
    maxiter : int
        GMRES iteration limit per attempt (in restart cycles).
    order : ndarray of int, optional
        Sweep order of the angle-major matrix (``sweep_order`` of another solver
        for a matrix of the same sparsity pattern and dominance, e.g. c I - h Q
        for another h); computed if None.
    backend : {"auto", "numba", "scipy"}
        Sweep and line kernels: compiled loops (numba, if installed: "auto"),
        or a SuperLU triangular solve and numpy-vectorised lines.
    """

    kind = "iterative"

    def __init__(self, matrix: sp.spmatrix, layout: KineticLayout, *, rtol: float = 1e-10, restart: int = 20,
                 maxiter: int = 40, order: IntArray | None = None, backend: str = "auto") -> None:
        matrix = sp.csr_matrix(matrix)
        if matrix.shape[0] != layout.angle.size:
            raise ParameterError("layout", f"{layout.angle.size} cells", f"{matrix.shape[0]} cells (the matrix)")
        if not (0.0 < rtol < 1.0):
            raise ParameterError("rtol", rtol, "in (0, 1)", "e.g. 1e-10")
        self.rtol = float(rtol)
        self.restart = require_positive_int("restart", restart)
        self.maxiter = require_positive_int("maxiter", maxiter)
        require_choice("backend", backend, BACKENDS)
        self.kernels = None if backend == "scipy" else _compiled_kernels()
        if backend == "numba" and self.kernels is None:
            raise ParameterError("backend", backend, "'auto' or 'scipy' (numba is not installed)",
                                 "pip install numba")
        self.backend = "numba" if self.kernels is not None else "scipy"
        # Angle-major cell order: each slice contiguous in memory (measured at 1e6 cells: the
        # compiled sweep over the C-order cells, angle fastest, took 0.4-0.9 s against 0.05 s).
        self.permutation = np.lexsort((layout.space, layout.angle)).astype(np.int64)
        self.matrix = matrix[self.permutation][:, self.permutation].tocsr()
        self.matrix.sum_duplicates()
        p = self.permutation
        self.layout = KineticLayout(angle=layout.angle[p], space=layout.space[p], aggregate=layout.aggregate[p],
                                    phase=layout.phase[p], n_angle=layout.n_angle, n_aggregates=layout.n_aggregates,
                                    aggregation=layout.aggregation, angle_axis=layout.angle_axis)
        self._order = order
        self._preconditioners: dict[bool, _Preconditioner] = {}
        self.factor_seconds = 0.0
        self.solves = 0
        self.iterations: list[int] = []
        self.max_residual = 0.0

    @property
    def sweep_order(self) -> IntArray:
        """Sweep order of the (untransposed, angle-major) matrix."""
        if self._order is None:
            # Only the couplings inside an angle slice decide the order: the angular ones are
            # handled by the lines, and an asymmetric angular coupling (an angular drift) would
            # otherwise create cross-slice cycles that the cycle breaker resolves inside a slice.
            coo = self.matrix.tocoo()
            same = self.layout.angle[coo.row] == self.layout.angle[coo.col]
            block = sp.csr_matrix((coo.data[same], (coo.row[same], coo.col[same])), shape=self.matrix.shape)
            self._order = downwind_order(block, self.layout.angle)
        return self._order

    def shifted(self, c: float, h: float) -> KineticSolver:
        """A solver for c I - h A that shares this one's cell order, layout and sweep order.

        The implicit steps of :func:`fpe.propagate` solve with c I - h Q for a few
        step sizes h: the pattern and the downwind dominance of the couplings are
        those of Q, so only the preconditioner's blocks are rebuilt.
        """
        other = copy.copy(self)
        n = self.matrix.shape[0]
        other.matrix = (c * sp.identity(n, format="csr") - h * self.matrix).tocsr()
        other.matrix.sum_duplicates()
        other._order = self.sweep_order
        other._preconditioners = {}
        other.factor_seconds, other.solves, other.iterations, other.max_residual = 0.0, 0, [], 0.0
        return other

    def _preconditioner(self, transpose: bool) -> _Preconditioner:
        if transpose not in self._preconditioners:
            start = time.perf_counter()
            # The transpose reverses every dependency: the reversed order sweeps it.
            order = self.sweep_order[::-1].copy() if transpose else self.sweep_order
            a = self.matrix.T.tocsr() if transpose else self.matrix
            self._preconditioners[transpose] = _Preconditioner(a, self.layout, order, kernels=self.kernels)
            self.factor_seconds += time.perf_counter() - start
        return self._preconditioners[transpose]

    def prepare(self, *, transpose: bool = False) -> None:
        """Build the preconditioner of A (or A^T) now, not at the first solve (its time goes to factor_seconds)."""
        self._preconditioner(transpose)

    def solve(self, b: Any, *, transpose: bool = False) -> FloatArray:
        """Solve A x = b (or A^T x = b); raise ConvergenceError if the true residual exceeds rtol."""
        b = np.asarray(b, dtype=float)[self.permutation]
        pre = self._preconditioner(transpose)
        a = pre.matrix
        n = a.shape[0]
        operator = spla.LinearOperator((n, n), matvec=pre, dtype=float)
        count = [0]

        def callback(_: Any) -> None:
            count[0] += 1

        x = None
        residual = np.inf
        norm_b = max(float(np.linalg.norm(b)), 1e-300)
        tol = 0.1 * self.rtol
        # GMRES stops on its preconditioned residual; restart from the iterate with a
        # tighter tolerance until the true residual meets rtol.
        for _ in range(3):
            x, _ = spla.gmres(a, b, x0=x, M=operator, rtol=tol, atol=0.0, restart=self.restart,
                              maxiter=self.maxiter, callback=callback, callback_type="pr_norm")
            if not np.all(np.isfinite(x)):
                raise NonFiniteError("kinetic GMRES returned NaN/inf")
            with np.errstate(under="ignore"):
                residual = float(np.linalg.norm(a @ x - b)) / norm_b
            if residual <= self.rtol:
                break
            tol *= 0.1
        self.solves += 1
        self.iterations.append(count[0])
        self.max_residual = max(self.max_residual, residual)
        if residual > self.rtol:
            raise ConvergenceError(
                f"kinetic GMRES did not converge: relative residual {residual:.2e} > rtol {self.rtol:.1e} "
                f"after {count[0]} iterations; try a larger maxiter, method='amg' or method='direct'")
        assert x is not None
        out = np.empty_like(x)
        out[self.permutation] = x
        return out

    def info(self) -> dict[str, Any]:
        """Diagnostics of the preconditioners and the solves."""
        pre = next(iter(self._preconditioners.values()), None)
        return {"solver": "iterative (GMRES + transport sweeps, angular lines, P1 coarse correction)",
                "factor_seconds": self.factor_seconds, "solves": self.solves, "iterations": self.iterations,
                "max_relative_residual": self.max_residual, "restart": self.restart, "backend": self.backend,
                "coarse_size": pre.coarse_size if pre else 0, "aggregation": self.layout.aggregation,
                "sweep_upper_fraction": pre.upper_fraction if pre else float("nan")}
