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
   (1, cos k phi, sin k phi, k <= K; K = 2 by default) of spatial aggregates.

Step 4 is the synthetic acceleration of transport codes (Adams & Larsen 2002):
the slow error of steps 1-3 is smooth in space and in angle, the diffusion
limit.  The angle average alone (a P0 coarse space) misses that limit -- its
Galerkin operator keeps only the numerical diffusion of the upwinding -- and
did not reduce the iteration count (measured: 163 -> 124 iterations on
photon nudging, 100^2 x 32 cells), while the first moments (P1) did
(163 -> 32), and adding the second ones (cos 2 phi, sin 2 phi, on half as many
aggregates) cut it again, e.g. 43 -> 27 on 256^2 x 32 cells at D_T = 0.
Everything is extracted from the assembled CSR matrix, so it applies to
every model, to absorbing sinks, periodic angles and reflecting faces, to
Q, Q^T and the implicit-step matrices c I - h Q alike.

The Krylov method is right-preconditioned restarted GMRES (classical
Gram--Schmidt by matrix products, reorthogonalised when needed), so its
residual estimate is the unpreconditioned residual; the true residual is
computed at the end of every restart cycle.  GMRES works in the caller's cell
order on the caller's matrix; the preconditioner reorders its input to the
angle-major order (each angle slice contiguous) and back, and computes the
residuals between its steps from its own blocks (after a sweep, the angular
couplings and those the sweep drops are left; after a line solve, the plane
ones), so no reordered copy of the matrix is held.  Memory: the sweep's
lower triangle, five bands of the angular lines, the coarse labels and modes
(the preconditioner's arrays in float32: it only preconditions, the residual
is that of the float64 matrix), the angle-major layout, and restart + 1 basis
vectors plus six work vectors.
"""

from __future__ import annotations

import copy
import functools
import itertools
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.sparse import _sparsetools

from fpe.engine.checks import require_choice, require_positive_int
from fpe.engine.errors import ConvergenceError, NonFiniteError, ParameterError

__all__ = ["BACKENDS", "KineticLayout", "KineticSolver", "downwind_order", "kinetic_layout"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Accepted values of :class:`KineticSolver`'s ``backend``.
BACKENDS = ("auto", "numba", "scipy")

# Precision of the preconditioner's stored coefficients (sweep, lines, coarse modes); it only
# preconditions, the residual GMRES tests is that of the float64 matrix.
_PRECONDITIONER_DTYPE = np.float32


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
    phase : ndarray of float32, shape (n,)
        Angle of each cell's centre (node) from the axis' lower edge, in radians on a 2 pi period
        (for the float32 Fourier modes; a constant shift leaves their span unchanged).
    n_angle : int
        Cells along the angle axis.
    angular_modes : int
        Highest angular Fourier order K of the coarse space (1, cos k phi, sin k phi, k <= K).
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
    phase: NDArray[np.float32]
    n_angle: int
    angular_modes: int
    n_aggregates: int
    aggregation: int
    angle_axis: str


def kinetic_layout(generator: Any, *, coarse_cells: int = 4000, angular_modes: int | None = None) -> KineticLayout:
    """The :class:`KineticLayout` of a generator on a 3-axis grid with one periodic (angle) axis.

    Parameters
    ----------
    generator : Generator
        Assembled generator; its grid must have three axes with more than one
        cell, the angle being the (last) periodic one.
    coarse_cells : int
        Target number of spatial aggregates of the coarse correction (the
        aggregation factor, at least 2, is the smallest that keeps the count at or below it).
    angular_modes : int, optional
        Highest Fourier order K of the coarse space per aggregate: 1, cos k phi and
        sin k phi for k = 1..K, i.e. 2 K + 1 unknowns per aggregate, with 2 K + 1 <= n_angle
        (fewer angle cells cannot tell the modes apart: the coarse operator would be
        singular).  Default: min(2, (n_angle - 1) // 2).
        The defaults (K = 2 on 4000 aggregates, 1.6e4 coarse unknowns) were measured
        against K = 1 on 8000 (1.7e4): on photon nudging at 256^2 x 32 cells 27-28
        instead of 43 iterations at D_T = 0 and 34 instead of 58 at D_T = 0.005; on the
        optical trap (x, y, phi) at the default preset 75 instead of 99.
    """
    coarse_cells = require_positive_int("coarse_cells", coarse_cells)
    modes = None if angular_modes is None else require_positive_int("angular_modes", angular_modes)
    grid = generator.grid
    axes = [k for k, axis in enumerate(grid.axes) if axis.n > 1]
    periodic = [k for k in axes if grid.axes[k].periodic]
    if len(axes) != 3 or not periodic:
        raise ParameterError("method", "kinetic", "a generator on three axes, one of them a periodic angle",
                             f"this grid has axes {grid.names} with shape {grid.shape}; use method='direct' "
                             "or 'amg'")
    k_angle = periodic[-1]
    angle_axis = grid.axes[k_angle]
    n_angle = angle_axis.n
    if modes is None:
        modes = min(2, (n_angle - 1) // 2)
    elif 2 * modes + 1 > n_angle:
        raise ParameterError("angular_modes", modes, f"at most (n_angle - 1) // 2 = {(n_angle - 1) // 2}",
                             f"{n_angle} angle cells cannot tell 2 K + 1 Fourier modes apart")
    plane = [k for k in axes if k != k_angle]
    index = np.unravel_index(generator.active, grid.shape)
    angle = np.asarray(index[k_angle], dtype=np.int64)
    i, j = (np.asarray(index[k], dtype=np.int64) for k in plane)
    n_j = grid.shape[plane[1]]
    space = i * n_j + j
    n_plane = int(np.unique(space).size)
    # At least 2 x 2 plane cells an aggregate: with one cell each the 2 K + 1 modes make the coarse
    # operator a sizeable fraction of the matrix (measured at 48^2 x 16 cells, K = 2: the set-up
    # peak 6.98 matrices instead of 3.62 with 2 x 2, for 13 instead of 16 iterations).
    aggregation = max(2, int(np.ceil(np.sqrt(n_plane / coarse_cells))))
    while True:
        key = (i // aggregation) * (n_j // aggregation + 1) + j // aggregation
        labels, aggregate = np.unique(key, return_inverse=True)
        if labels.size <= coarse_cells or aggregation >= max(grid.shape):
            break
        aggregation += 1
    phase = (2.0 * np.pi * (angle_axis.centers[angle] - angle_axis.lower) / angle_axis.length).astype(np.float32)
    small = np.int32 if grid.size < np.iinfo(np.int32).max else np.int64  # 4 bytes a cell less per array
    return KineticLayout(angle=angle.astype(small), space=space.astype(small), aggregate=aggregate.astype(small),
                         phase=phase,
                         n_angle=n_angle, angular_modes=modes,
                         n_aggregates=int(labels.size), aggregation=aggregation, angle_axis=angle_axis.name)


def _csr_rows(matrix: sp.csr_matrix) -> NDArray[np.int32]:
    """The row of every stored entry of a CSR matrix (its COO rows), as the indices' integer type."""
    return np.repeat(np.arange(matrix.shape[0], dtype=matrix.indices.dtype), np.diff(matrix.indptr))


def _csr_filter(matrix: sp.csr_matrix, keep: Any, *, nonzero: bool = False) -> sp.csr_matrix:
    """The entries of a CSR matrix where ``keep(rows, cols)`` (and, if ``nonzero``, the value is not 0).

    Built row-wise from the CSR arrays, without a COO copy of the whole matrix.
    """
    rows = _csr_rows(matrix)
    mask = keep(rows, matrix.indices)
    if nonzero:
        mask &= matrix.data != 0
    counts = np.bincount(rows[mask], minlength=matrix.shape[0])
    del rows
    indptr = np.zeros(matrix.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    return sp.csr_matrix((matrix.data[mask], matrix.indices[mask], indptr), shape=matrix.shape)


def _inverse(permutation: IntArray) -> IntArray:
    """The inverse permutation, in the same integer type."""
    inverse = np.empty_like(permutation)
    inverse[permutation] = np.arange(permutation.size, dtype=permutation.dtype)
    return inverse


def _angle_major_entries(matrix: sp.spmatrix, inverse: IntArray) -> sp.coo_matrix:
    """The entries of a canonical CSR matrix (or of the CSC view of its transpose) relabelled by ``inverse``.

    Cell c of the matrix becomes cell ``inverse[c]``; the values are shared with
    the matrix, not copied, and there is one entry per position.
    """
    rows = _csr_rows(matrix if isinstance(matrix, sp.csr_matrix) else matrix.T)
    np.take(inverse, rows, out=rows, mode="clip")  # in place: the row array is this function's own
    cols = inverse[matrix.indices]
    if isinstance(matrix, sp.csc_matrix):  # the transpose of a CSR matrix: rows and columns swap
        rows, cols = cols, rows
    return sp.coo_matrix((matrix.data, (rows, cols)), shape=matrix.shape, copy=False)


def _negated_part(coo: sp.coo_matrix, mask: NDArray[np.bool_]) -> sp.csr_matrix | None:
    """-(the entries of ``coo`` where ``mask``) as a CSR matrix (float64), or None if there are none."""
    if not np.any(mask):
        return None
    part = sp.csr_matrix((-coo.data[mask], (coo.row[mask], coo.col[mask])), shape=coo.shape)
    part.eliminate_zeros()
    return part if part.nnz else None


def _accumulate(part: sp.csr_matrix | None, x: FloatArray, out: FloatArray) -> FloatArray:
    """out += part @ x (nothing if part is None)."""
    if part is not None:
        _sparsetools.csr_matvec(part.shape[0], part.shape[1], part.indptr, part.indices, part.data, x, out)
    return out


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
    block = sp.csr_matrix(block)
    if not block.has_canonical_format:
        block = block.copy()
        block.sum_duplicates()
    weight = _csr_filter(block, lambda rows, cols: rows != cols, nonzero=True)
    # Equal mutual couplings (no drift) are ordered by index through a 1e-9 bias.
    rows = _csr_rows(weight)
    np.abs(weight.data, out=weight.data)
    weight.data *= 1.0 + 1e-9 * (rows > weight.indices)
    del rows
    kept = (weight > weight.T).tocsr()
    del weight
    # downstream[c] lists the cells that depend on c: the transposed pattern.
    downstream = sp.csr_matrix((np.ones(kept.nnz, dtype=np.int8), kept.indices, kept.indptr), shape=(n, n)).T.tocsr()
    pending = np.diff(kept.indptr).astype(np.int64)
    del kept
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


def _sweep_kernel(indptr: Any, indices: Any, data: Any, diagonal: Any, order: Any, r: Any, x: Any) -> None:
    """Forward substitution in sweep order into x: row i of the strictly lower CSR part is cell ``order[i]``.

    ``indices`` are cell numbers (not sweep positions), so the right-hand side
    is read and the solution written in cell order, without permuted copies.
    """
    for i in range(order.size):
        cell = order[i]
        total = r[cell]
        for k in range(indptr[i], indptr[i + 1]):
            total -= data[k] * x[indices[k]]
        x[cell] = total / diagonal[i]


def _second_sweep_kernel(indptr: Any, indices: Any, data: Any, diagonal: Any, order: Any, d: Any, rest: Any,
                         has_rest: bool, y: Any) -> None:
    """y = the sweep of -(S_L d) + rest (rest = -E d, read only if ``has_rest``); y may be ``rest``.

    The residual after the line solve d, -(S_L + E) d, and the sweep of it in one
    pass over the strictly lower sweep part (S_L): the same coefficients and the
    same cells of d and y.
    """
    for i in range(order.size):
        cell = order[i]
        total = rest[cell] if has_rest else 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            total -= data[k] * (d[j] + y[j])
        y[cell] = total / diagonal[i]


def _transpose_kernel(source: Any, out: Any) -> None:
    """out = source.T for 2-d arrays, in blocks of 256 rows (compiled by numba)."""
    rows, cols = source.shape
    for start in range(0, rows, 256):
        stop = min(start + 256, rows)
        for j in range(cols):
            for i in range(start, stop):
                out[j, i] = source[i, j]


def _band_product(lower: Any, upper: Any, x: Any, out: Any) -> None:
    """out = -(lower[k] x[k-1] + upper[k] x[k+1]) on every periodic line; arrays of shape (m, lines)."""
    np.multiply(lower[1:], x[:-1], out=out[1:])
    np.multiply(lower[0], x[-1], out=out[0])
    out[:-1] += upper[:-1] * x[1:]
    out[-1] += upper[-1] * x[0]
    np.negative(out, out=out)


def _band_product_kernel(lower: Any, upper: Any, x: Any, out: Any) -> None:
    """:func:`_band_product` as scalar loops, line index innermost (compiled by numba)."""
    m, lines = x.shape
    for k in range(m):
        below = k - 1 if k > 0 else m - 1
        above = k + 1 if k < m - 1 else 0
        for s in range(lines):
            out[k, s] = -(lower[k, s] * x[below, s] + upper[k, s] * x[above, s])


def _restrict_kernel(labels: Any, modes: Any, r: Any, out: Any) -> None:
    """out[q] = the sums of r and of modes[:, k] r over the cells of aggregate q; out has shape (m, 1 + K2).

    Cell-major: each cell's modes are one row, each aggregate's moments one row (one cache line).
    """
    out[:] = 0.0
    n_modes = modes.shape[1]
    for i in range(r.size):
        q = labels[i]
        value = r[i]
        out[q, 0] += value
        for k in range(n_modes):
            out[q, k + 1] += modes[i, k] * value


def _prolong_kernel(labels: Any, modes: Any, c: Any, x: Any) -> None:
    """x += the cell values of the aggregate moments c, shape (m, 1 + K2) (the transpose of the restriction)."""
    n_modes = modes.shape[1]
    for i in range(x.size):
        q = labels[i]
        total = c[q, 0]
        for k in range(n_modes):
            total += modes[i, k] * c[q, k + 1]
        x[i] += total


def _cyclic_factor(lower: FloatArray, diagonal: FloatArray,
                   upper: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The elimination factors of every periodic tridiagonal line; arrays of shape (m, lines).

    Row k of a line reads lower[k] x[k-1] + diagonal[k] x[k] + upper[k] x[k+1] = rhs[k]
    (indices mod m, m >= 3).  Thomas elimination on the line without its two
    corners, corrected by Sherman--Morrison (the cyclic algorithm): returns the
    reciprocal pivots, the eliminated upper band, the Sherman--Morrison vector z,
    and per line the corner weight and the reciprocal of the correction's denominator,
    so that :func:`_cyclic_solve` needs one forward and one backward pass.
    """
    m = diagonal.shape[0]
    gamma = -diagonal[0]
    corner_low, corner_up = lower[0], upper[m - 1]
    b = diagonal.copy()
    b[0] = diagonal[0] - gamma
    b[m - 1] = diagonal[m - 1] - corner_low * corner_up / gamma
    pivot = np.empty_like(diagonal)
    cp = np.empty_like(diagonal)
    z = np.zeros_like(diagonal)
    z[0] = gamma
    z[m - 1] = corner_up
    pivot[0] = 1.0 / b[0]
    cp[0] = upper[0] * pivot[0]
    z[0] = z[0] * pivot[0]
    for k in range(1, m):
        pivot[k] = 1.0 / (b[k] - lower[k] * cp[k - 1])
        cp[k] = upper[k] * pivot[k]
        z[k] = (z[k] - lower[k] * z[k - 1]) * pivot[k]
    for k in range(m - 2, -1, -1):
        z[k] = z[k] - cp[k] * z[k + 1]
    weight = corner_low / gamma
    return pivot, cp, z, weight, 1.0 / (1.0 + z[0] + weight * z[m - 1])


def _abs_sum(values: FloatArray, chunk: int = 1 << 20) -> float:
    """sum |values|, a chunk at a time (no temporary of the full length)."""
    return float(sum(np.abs(values[k:k + chunk]).sum() for k in range(0, values.size, chunk)))


def _line_factors(bands: tuple[FloatArray, FloatArray, FloatArray]) -> tuple[Any, ...]:
    """The lower band and the :func:`_cyclic_factor` factors, the (m, lines) arrays in float32.

    The lines only precondition (GMRES checks the float64 residual); float32
    halves their 32 bytes a cell.  The per-line corner weight and denominator
    stay float64.
    """
    lower = bands[0]
    pivot, cp, z, weight, denominator = _cyclic_factor(*bands)
    dtype = _PRECONDITIONER_DTYPE
    return (lower.astype(dtype), pivot.astype(dtype), cp.astype(dtype), z.astype(dtype), weight, denominator)


def _cyclic_solve(lower: Any, pivot: Any, cp: Any, z: Any, weight: Any, denominator: Any, rhs: Any) -> Any:
    """Solve every periodic tridiagonal line with the factors of :func:`_cyclic_factor` (numpy rows)."""
    m = pivot.shape[0]
    y = np.empty_like(rhs)
    y[0] = rhs[0] * pivot[0]
    for k in range(1, m):
        y[k] = (rhs[k] - lower[k] * y[k - 1]) * pivot[k]
    for k in range(m - 2, -1, -1):
        y[k] -= cp[k] * y[k + 1]
    y -= ((y[0] + weight * y[m - 1]) * denominator) * z
    return y


def _cyclic_solve_kernel(lower: Any, pivot: Any, cp: Any, z: Any, weight: Any, denominator: Any, rhs: Any,
                         y: Any) -> None:
    """:func:`_cyclic_solve` into y as scalar loops, line index innermost (compiled by numba)."""
    m, lines = pivot.shape
    for s in range(lines):
        y[0, s] = rhs[0, s] * pivot[0, s]
    for k in range(1, m):
        for s in range(lines):
            y[k, s] = (rhs[k, s] - lower[k, s] * y[k - 1, s]) * pivot[k, s]
    for k in range(m - 2, -1, -1):
        for s in range(lines):
            y[k, s] -= cp[k, s] * y[k + 1, s]
    for s in range(lines):
        f = (y[0, s] + weight[s] * y[m - 1, s]) * denominator[s]
        for k in range(m):
            y[k, s] -= f * z[k, s]


@functools.cache
def _compiled_kernels() -> tuple[Any, ...] | None:
    """The numba-compiled sweep, line and coarse-transfer kernels, or None without numba.

    numba is optional and imported here, on first use, because importing it
    costs ~0.5 s that every ``fpe`` command would otherwise pay; without it
    the sweep falls back to a SuperLU triangular solve, the lines and the
    coarse transfers to numpy (same result, slower per application).
    """
    try:
        import numba  # lazy: optional compiled sweeps, and ~1 s to import
    except ImportError:
        return None
    jit = numba.njit(cache=True, nogil=True)
    return (jit(_sweep_kernel), jit(_cyclic_solve_kernel), jit(_restrict_kernel), jit(_prolong_kernel),
            jit(_second_sweep_kernel), jit(_band_product_kernel), jit(_transpose_kernel))


def _fourier_modes(phase: NDArray[np.float32], order: int) -> NDArray[np.float32]:
    """cos k phi and sin k phi, k = 1..order, of every cell: shape (n, 2 order), preconditioner precision."""
    phase64 = phase.astype(float)
    modes = np.empty((phase.size, 2 * order), dtype=_PRECONDITIONER_DTYPE)
    for k in range(1, order + 1):
        modes[:, 2 * k - 2] = np.cos(k * phase64)
        modes[:, 2 * k - 1] = np.sin(k * phase64)
    return modes


@functools.cache
def _thread_pool(threads: int) -> ThreadPoolExecutor:
    """The process's pool for the preconditioner's parallel parts (created on first use, kept)."""
    return ThreadPoolExecutor(max_workers=threads - 1, thread_name_prefix="fpe-sweep")


# A forked child inherits the pool object but not its threads: it must build its own.
os.register_at_fork(after_in_child=_thread_pool.cache_clear)

#: Environment variable that sets the default ``threads`` of :class:`KineticSolver` (the sweep and
#: dask workers of ``fpe sweep`` set it to 1: they already run one process per CPU).
THREADS_ENV = "FPE_SOLVER_THREADS"


def available_threads() -> int:
    """Default ``threads`` of :class:`KineticSolver`: ``$FPE_SOLVER_THREADS`` if set, else the process's CPUs."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if value:
        count = int(value) if value.isdigit() else 0
        if count < 1:
            raise ParameterError(THREADS_ENV, value, "a positive integer", f"e.g. {THREADS_ENV}=1, or unset it")
        return count
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class _Preconditioner:
    """One multiplicative cycle sweep -> angular lines -> sweep -> coarse angular-mode correction, for one matrix.

    Applied to vectors in the caller's cell order; the cycle runs in the solver's
    angle-major order (each angle slice contiguous, so one slice's sweep touches
    one block of memory), the vector is reordered on the way in and out.  The
    cycle never multiplies by the whole matrix: with A = D + S_L + G + E (the
    diagonal, the sweep's strict lower part, the angular couplings of the lines,
    and the rest -- the couplings the sweep drops and those in neither an angle
    slice nor a line), the residual after an exact sweep (D + S_L) x = r is
    -(G + E) x, and after an exact line solve (D + G) d = t it is -(S_L + E) d.
    So the matrix itself is only read by :meth:`product` (GMRES), in the caller's
    order, and the solver holds no reordered copy of it.
    """

    def __init__(self, matrix: sp.spmatrix, layout: KineticLayout, order: IntArray, permutation: IntArray, *,
                 kernels: tuple[Any, ...] | None, block: tuple[int, int] | None, threads: int = 1) -> None:
        self.matrix = matrix
        self.kernels = kernels
        self.threads = threads
        self.permutation = permutation
        self.block = block
        inverse = _inverse(permutation)
        self.work: tuple[FloatArray, FloatArray, FloatArray] | None = None
        n = matrix.shape[0]
        coo = _angle_major_entries(matrix, inverse)
        self.order = order
        same_angle = layout.angle[coo.row] == layout.angle[coo.col]
        rest = self._build_sweep(coo, same_angle)
        same_space = ~same_angle
        same_space &= layout.space[coo.row] == layout.space[coo.col]
        # The rest E: the dropped (upper) sweep couplings and what is in neither a slice nor a line.
        rest |= ~same_angle & ~same_space
        del same_angle
        self.rest = _negated_part(coo, rest)
        del rest
        bands = _periodic_lines(coo, layout)
        self.line_factors = None
        self.lines = None
        self.angular = None
        if bands is None:
            # Incomplete or non-tridiagonal lines: factorise them, each line contiguous.
            self.line_order = np.lexsort((layout.angle, layout.space))
            self.line_inverse = np.empty(n, dtype=np.int64)
            self.line_inverse[self.line_order] = np.arange(n)
            self.angular = _negated_part(coo, same_space)
            same_space |= coo.row == coo.col
            rows, cols = self.line_inverse[coo.row[same_space]], self.line_inverse[coo.col[same_space]]
            lines = sp.csc_matrix((coo.data[same_space], (rows, cols)), shape=(n, n))
            self.lines = _factor(lines, natural=True, what="angular lines")
            del rows, cols, lines
        del coo, same_space  # the row and column arrays: released before the line factors are computed
        if bands is not None:
            self.line_factors = _line_factors(bands)
            self.upper_band = bands[2].astype(_PRECONDITIONER_DTYPE)
        del bands
        self._build_coarse(layout, inverse)
        del inverse
        self._build_chunks(layout)

    def _build_chunks(self, layout: KineticLayout) -> None:
        """Split the sweeps at angle-slice boundaries and the lines into ``threads`` parts of similar work.

        The slices of a sweep are independent (its couplings stay in a slice) and so are the
        angular lines: the compiled kernels release the GIL, so the parts run in parallel
        threads and the result is the same, bit for bit, as one pass.
        """
        self.sweep_chunks: list[tuple[int, int]] = [(0, self.order.size)]
        self.line_chunks: list[tuple[int, int]] = []
        if self.kernels is None or self.threads < 2:
            return
        slice_of = layout.angle[self.order]
        boundaries = np.flatnonzero(slice_of[1:] != slice_of[:-1]) + 1
        if boundaries.size + 1 != np.unique(slice_of).size:
            return  # a given order that interleaves the slices: parts could sweep one slice at once
        work = self.sweep[0].indptr.astype(np.int64) + np.arange(self.order.size + 1)  # entries + diagonal
        targets = work[-1] * np.arange(1, self.threads) / self.threads
        cuts = np.unique(boundaries[np.clip(np.searchsorted(work[boundaries], targets), 0, boundaries.size - 1)]) \
            if boundaries.size else np.empty(0, dtype=np.int64)
        edges = [0, *(int(c) for c in cuts), self.order.size]
        self.sweep_chunks = [(a, b) for a, b in itertools.pairwise(edges) if b > a]
        if self.line_factors is not None:
            lines = self.line_factors[0].shape[1]
            edges = np.linspace(0, lines, min(self.threads, lines) + 1).astype(int)
            self.line_chunks = [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]

    def _sweep_calls(self, kernel: Any, *vectors: Any) -> list[Any]:
        """One call of a compiled sweep ``kernel`` per part: its rows of the lower triangle, then ``vectors``."""
        lower, diagonal = self.sweep
        return [functools.partial(kernel, lower.indptr[a:b + 1], lower.indices, lower.data, diagonal[a:b],
                                  self.order[a:b], *vectors) for a, b in self.sweep_chunks]

    def _in_parallel(self, calls: list[Any]) -> None:
        """Run the zero-argument ``calls`` on the solver's thread pool (the first in this thread)."""
        if len(calls) == 1:
            calls[0]()
            return
        pool = _thread_pool(self.threads)
        futures = [pool.submit(call) for call in calls[1:]]
        calls[0]()
        for future in futures:
            future.result()

    def _build_coarse(self, layout: KineticLayout, inverse: IntArray) -> None:
        """The Galerkin operator P^T A P on (1, cos k phi, sin k phi, k <= K) of every aggregate, factorised.

        The transfers run by np.bincount / gathers on the aggregate labels (no
        stored n x 3m matrix).  P^T A P is built block by block (mode q' of the
        columns, then mode q of the rows) with the caller-ordered matrix and the
        labels and modes in its order: the transient is one n x n_aggregates
        product and one prolongation block at a time.
        """
        m = layout.n_aggregates
        self.aggregate = layout.aggregate
        self.n_aggregates = m
        # The modes in the preconditioner's precision; P^T A P below is built from the same values, so
        # the coarse operator stays the Galerkin operator of the transfers that are applied.
        self.modes = _fourier_modes(layout.phase, layout.angular_modes)
        labels = self.aggregate[inverse]
        count = 1 + self.modes.shape[1]

        def prolongation(q: int) -> sp.csr_matrix:
            values = np.ones(labels.size) if q == 0 else self.modes[inverse, q - 1].astype(float)
            return sp.csr_matrix((values, labels, np.arange(labels.size + 1, dtype=labels.dtype)),
                                 shape=(labels.size, m))

        rows = [prolongation(q).T.tocsr() for q in range(count)]
        blocks: list[list[Any]] = [[None] * count for _ in range(count)]
        for q_col in range(count):
            product = (self.matrix @ prolongation(q_col)).tocsr()
            for q_row in range(count):
                blocks[q_row][q_col] = rows[q_row] @ product
            del product
        del rows
        coarse = sp.bmat(blocks, format="csc")
        del blocks
        self.coarse = _factor(coarse, natural=False, what="coarse angular-moment operator")
        self.coarse_size = coarse.shape[0]

    def _build_sweep(self, coo: sp.coo_matrix, same_angle: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """The slice blocks' lower triangle in sweep order (the whole block when D_T = 0) and its diagonal.

        Returns the mask of the entries the sweep drops (in a slice, above the diagonal in sweep order).
        """
        n = coo.shape[0]
        order = self.order
        small = np.int32 if n < np.iinfo(np.int32).max else np.int64
        position = np.empty(n, dtype=small)
        position[order] = np.arange(n, dtype=small)
        rows, cols, vals = position[coo.row[same_angle]], position[coo.col[same_angle]], coo.data[same_angle]
        above = rows < cols
        dropped = same_angle.copy()
        dropped[same_angle] = above
        self.upper_fraction = _abs_sum(vals[above]) / max(_abs_sum(vals), 1e-300)
        del above
        # Stored in sweep order so the substitution streams through it (reading the rows in
        # place, in sweep order, was 5x slower at 1e6 cells: cache misses).
        if self.kernels is None:
            lower = rows >= cols
            # SuperLU with the natural order and no pivoting factorises a triangular matrix
            # without fill: a compiled triangular solve.
            self.inverse = position
            self.sweep = _factor(sp.csc_matrix((vals[lower], (rows[lower], cols[lower])), shape=(n, n)),
                                 natural=True, what="transport sweep")
            strict = same_angle & ~dropped
            strict &= coo.row != coo.col
            self.plane = _negated_part(coo, strict)
            return dropped
        on = rows == cols
        diagonal = np.bincount(rows[on], weights=vals[on], minlength=n)
        del on
        if np.any(diagonal == 0.0):
            raise ConvergenceError("a cell of the transport sweep has no outflow (zero diagonal); "
                                   "every cell must be able to reach a sink -- try method='amg'")
        # Rows by sweep position, columns by cell: the kernel reads and writes in cell order.  The
        # coefficients are held in the preconditioner's precision (the sweep only preconditions, the
        # residual GMRES checks is that of the float64 matrix), the substitution runs in float64.
        # Each full-length array is released as soon as its strictly lower part is taken.
        strict = rows > cols
        rows = rows[strict]
        cols = order[cols[strict]]
        vals = vals[strict].astype(_PRECONDITIONER_DTYPE)
        del strict
        lower = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
        del rows, cols, vals
        self.sweep = (lower, diagonal.astype(_PRECONDITIONER_DTYPE))
        self.plane = None
        return dropped

    def __call__(self, r: FloatArray, out: FloatArray) -> FloatArray:
        """out = M r (``out`` must not share memory with r)."""
        d, x, t = self._workspace()
        self._to_angle_major(r, d)
        self.transport_sweep(d, x)
        self._after_sweep(x, t)
        x += self.angular_lines(t, d)
        x += self._second_sweep(d, t)
        self._after_sweep(t, d)
        self.prolong(self.coarse.solve(self.restrict(d, t)), x, t)
        return self._to_caller_order(x, out)

    def _workspace(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        # Kept between applications: a fresh 8 n-byte array costs its page faults at every use
        # (measured at 1e7 cells: 87 s of system time in one solve that allocated its temporaries).
        if self.work is None:
            n = self.matrix.shape[0]
            self.work = (np.empty(n), np.empty(n), np.empty(n))
        return self.work

    def _to_angle_major(self, r: FloatArray, out: FloatArray) -> FloatArray:
        if self.block is None:
            return np.take(r, self.permutation, out=out)
        lines, m = self.block
        self._transpose(r.reshape(lines, m), out.reshape(m, lines))
        return out

    def _to_caller_order(self, x: FloatArray, out: FloatArray) -> FloatArray:
        if self.block is None:
            out[self.permutation] = x
            return out
        lines, m = self.block
        self._transpose(x.reshape(m, lines), out.reshape(lines, m))
        return out

    def _transpose(self, source: FloatArray, out: FloatArray) -> None:
        if self.kernels is None:
            np.copyto(out, source.T)
        else:
            self.kernels[6](source, out)

    def _after_sweep(self, x: FloatArray, out: FloatArray) -> FloatArray:
        """out = -(G + E) x: the residual left by an exact sweep that produced x."""
        if self.angular is not None:
            out.fill(0.0)
            _accumulate(self.angular, x, out)
        else:
            lower, upper = self.line_factors[0], self.upper_band
            shape = lower.shape
            kernel = _band_product if self.kernels is None else self.kernels[5]
            kernel(lower, upper, x.reshape(shape), out.reshape(shape))
        return _accumulate(self.rest, x, out)

    def _second_sweep(self, d: FloatArray, out: FloatArray) -> FloatArray:
        """out = the sweep of -(S_L + E) d, the residual left by an exact line solve that produced d."""
        if self.kernels is None:
            out.fill(0.0)
            _accumulate(self.plane, d, out)
            _accumulate(self.rest, d, out)
            return self.transport_sweep(out.copy(), out)
        if self.rest is not None:
            out.fill(0.0)
            _accumulate(self.rest, d, out)
        self._in_parallel(self._sweep_calls(self.kernels[4], d, out, self.rest is not None, out))
        return out

    def product(self, x: FloatArray, out: FloatArray) -> FloatArray:
        """out = A x (caller's order)."""
        a = self.matrix
        out.fill(0.0)
        # scipy's own kernels accumulate into a given array (a @ x would allocate its result).
        kernel = _sparsetools.csc_matvec if isinstance(a, sp.csc_matrix) else _sparsetools.csr_matvec
        kernel(a.shape[0], a.shape[1], a.indptr, a.indices, a.data, x, out)
        return out

    def residual(self, r: FloatArray, x: FloatArray, out: FloatArray) -> FloatArray:
        """out = r - A x (caller's order)."""
        self.product(x, out)
        np.subtract(r, out, out=out)
        return out

    def restrict(self, r: FloatArray, scratch: FloatArray) -> FloatArray:
        """The (1, cos k phi, sin k phi) moments of ``r`` on every aggregate, shape ((1 + 2 K) n_aggregates,)."""
        m, labels = self.n_aggregates, self.aggregate
        if self.kernels is not None:
            out = np.empty((m, 1 + self.modes.shape[1]))
            self.kernels[2](labels, self.modes, r, out)
            return out.T.ravel()  # mode-major, the coarse operator's order
        moments = [np.bincount(labels, r, m)]
        moments += [np.bincount(labels, np.multiply(r, mode, out=scratch), m) for mode in self.modes.T]
        return np.concatenate(moments)

    def prolong(self, c: FloatArray, x: FloatArray, scratch: FloatArray) -> FloatArray:
        """x += the cell values of the aggregate moments ``c`` (the transpose of :meth:`restrict`)."""
        m, labels = self.n_aggregates, self.aggregate
        if self.kernels is not None:
            self.kernels[3](labels, self.modes, np.ascontiguousarray(c.reshape(-1, m).T), x)
            return x
        for q in range(1 + self.modes.shape[1]):
            np.take(c[q * m:(q + 1) * m], labels, out=scratch)
            if q:
                scratch *= self.modes[:, q - 1]
            x += scratch
        return x

    def transport_sweep(self, r: FloatArray, out: FloatArray) -> FloatArray:
        """One sweep of every angle slice in downwind order (exact inverse of the slice blocks if acyclic)."""
        if self.kernels is None:
            out[:] = self.sweep.solve(r[self.order])[self.inverse]
            return out
        self._in_parallel(self._sweep_calls(self.kernels[0], r, out))
        return out

    def angular_lines(self, r: FloatArray, out: FloatArray) -> FloatArray:
        """Exact solve of the angular coupling of every spatial cell."""
        if self.lines is not None:
            out[:] = self.lines.solve(r[self.line_order])[self.line_inverse]
            return out
        assert self.line_factors is not None
        shape = self.line_factors[0].shape
        if self.kernels is None:
            out[:] = _cyclic_solve(*self.line_factors, r.reshape(shape)).reshape(-1)
        elif len(self.line_chunks) < 2:
            self.kernels[1](*self.line_factors, r.reshape(shape), out.reshape(shape))
        else:
            rhs, result, kernel = r.reshape(shape), out.reshape(shape), self.kernels[1]
            self._in_parallel([functools.partial(kernel, *(f[..., a:b] for f in self.line_factors), rhs[:, a:b],
                                                 result[:, a:b]) for a, b in self.line_chunks])
        return out


def _periodic_lines(coo: sp.coo_matrix, layout: KineticLayout) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """(lower, diagonal, upper) bands, shape (n_angle, lines), of complete periodic tridiagonal lines, or None.

    Needs the angle-major order: cell k * lines + s is angle k of spatial cell s,
    so an entry of the same spatial cell lies a multiple of ``lines`` away from
    the diagonal, and band position (k, s) is the flat row index.
    """
    m = layout.n_angle
    n = layout.angle.size
    if m < 3 or n % m:
        return None
    lines = n // m
    shape = (m, lines)
    if np.any(layout.angle.reshape(shape) != np.arange(m)[:, None]) or np.any(
            layout.space.reshape(shape) != layout.space[:lines][None, :]):
        return None
    offset = coo.col - coo.row  # |offset| < n: fits the index type
    same_space = int(np.count_nonzero(np.remainder(offset, lines, out=offset) == 0))
    offset = coo.col - coo.row
    bands, matched = [], 0
    for shifts in ((-lines, (m - 1) * lines), (0,), (lines, -(m - 1) * lines)):
        mask = offset == shifts[0]
        for shift in shifts[1:]:
            mask |= offset == shift
        matched += int(np.count_nonzero(mask))
        band = np.zeros(n)
        band[coo.row[mask]] = coo.data[mask]  # canonical CSR: one entry per position
        del mask
        bands.append(band.reshape(shape))
    if matched != same_space:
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


def _arnoldi_cycle(product: Any, precondition: Any, r: FloatArray, basis: FloatArray, target: float,
                   scratch: FloatArray) -> tuple[FloatArray, float, int]:
    """One restart cycle of right-preconditioned GMRES from the residual r; returns (dx, estimate, steps).

    ``product(x, out)`` writes A x and ``precondition(r, out)`` writes M r into
    out.  Arnoldi on A M with classical Gram--Schmidt by matrix--vector products
    over the stored ``basis`` (shape (restart + 1, n)), repeated once when a
    vector loses more than 1/sqrt(2) of its norm (the DGKS criterion), and
    Givens rotations on the Hessenberg matrix.  The estimate is the residual
    norm |r - A dx| in exact arithmetic; the cycle stops when it reaches
    ``target``.  ``dx`` is returned in ``scratch``; ``r`` is overwritten.
    """
    restart = basis.shape[0] - 1
    hessenberg = np.zeros((restart + 1, restart))
    rotations = np.zeros((restart, 2))
    beta = float(np.linalg.norm(r))
    g = np.zeros(restart + 1)
    g[0] = beta
    np.divide(r, beta, out=basis[0])
    steps, estimate = 0, beta
    for j in range(restart):
        w = basis[j + 1]  # A M v_j is orthogonalised in place, in the next basis row
        product(precondition(basis[j], scratch), w)
        h = basis[: j + 1] @ w
        w -= np.matmul(h, basis[: j + 1], out=scratch)
        norm = float(np.linalg.norm(w))
        if norm < float(np.linalg.norm(h)):  # lost more than 1/sqrt(2) of its norm
            correction = basis[: j + 1] @ w
            w -= np.matmul(correction, basis[: j + 1], out=scratch)
            h += correction
            norm = float(np.linalg.norm(w))
        column = np.append(h, norm)
        for i in range(j):
            c, s = rotations[i]
            column[i], column[i + 1] = c * column[i] + s * column[i + 1], -s * column[i] + c * column[i + 1]
        radius = float(np.hypot(column[j], column[j + 1]))
        c, s = (1.0, 0.0) if radius == 0.0 else (column[j] / radius, column[j + 1] / radius)
        rotations[j] = c, s
        column[j], column[j + 1] = radius, 0.0
        hessenberg[: j + 2, j] = column
        g[j], g[j + 1] = c * g[j], -s * g[j]
        steps, estimate = j + 1, abs(float(g[j + 1]))
        if estimate <= target or norm == 0.0:
            break
        w /= norm
    y = np.zeros(steps)
    for i in range(steps - 1, -1, -1):
        y[i] = (g[i] - hessenberg[i, i + 1: steps] @ y[i + 1:]) / hessenberg[i, i]
    return precondition(np.matmul(y, basis[:steps], out=r), scratch), estimate, steps


class KineticSolver:
    """Right-preconditioned GMRES with the transport-sweep preconditioner (see module docstring).

    Every restart cycle ends with the true residual ||b - A x||, which decides
    whether the solve goes on; the solve fails with :class:`ConvergenceError`
    if it is still above ``rtol`` after ``maxiter`` cycles.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The matrix A (the generator Q, or c I - h Q for implicit steps).  A CSR matrix in
        canonical format is used as it is, not copied (``self.matrix`` is the caller's, in the
        caller's cell order): changing it in place afterwards leaves the preconditioner built
        for the old values, so build a new solver for a new matrix.
    layout : KineticLayout
        Cell structure from :func:`kinetic_layout`.
    rtol : float
        Required true relative residual ||A x - b||_2 / ||b||_2.
    restart : int
        GMRES restart length: the Krylov basis holds restart + 1 vectors of n
        (at 1e6 cells, restart 5 / 10 / 20 took 49 / 46 / 45 iterations).
    maxiter : int
        Limit on the number of restart cycles.
    order : ndarray of int, optional
        Sweep order of the cells in the solver's angle-major numbering
        (``sweep_order`` of another solver for a matrix of the same sparsity pattern
        and dominance, e.g. c I - h Q for another h); computed if None.
    backend : {"auto", "numba", "scipy"}
        Sweep and line kernels: compiled loops (numba, if installed: "auto"),
        or a SuperLU triangular solve and numpy-vectorised lines.
    threads : int, optional
        Threads for the compiled sweeps and lines (default: ``$FPE_SOLVER_THREADS`` if set,
        else the CPUs of the process's affinity mask; ``fpe sweep`` workers set it to 1).
        The angle slices of a sweep and the angular lines are independent, so the parts
        run side by side and the result does not depend on the count, bit for bit; the
        matrix products and GMRES itself stay serial.  A given ``order`` whose slices
        interleave is swept in one part.
    """

    kind = "iterative"

    def __init__(self, matrix: sp.spmatrix, layout: KineticLayout, *, rtol: float = 1e-10, restart: int = 5,
                 maxiter: int = 40, order: IntArray | None = None, backend: str = "auto",
                 threads: int | None = None) -> None:
        matrix = sp.csr_matrix(matrix)
        if matrix.shape[0] != layout.angle.size:
            raise ParameterError("layout", f"{layout.angle.size} cells", f"{matrix.shape[0]} cells (the matrix)")
        if not (0.0 < rtol < 1.0):
            raise ParameterError("rtol", rtol, "in (0, 1)", "e.g. 1e-10")
        self.rtol = float(rtol)
        self.restart = require_positive_int("restart", restart)
        self.maxiter = require_positive_int("maxiter", maxiter)
        self.threads = available_threads() if threads is None else require_positive_int("threads", threads)
        require_choice("backend", backend, BACKENDS)
        self.kernels = None if backend == "scipy" else _compiled_kernels()
        if backend == "numba" and self.kernels is None:
            raise ParameterError("backend", backend, "'auto' or 'scipy' (numba is not installed)",
                                 "pip install numba")
        self.backend = "numba" if self.kernels is not None else "scipy"
        if not matrix.has_canonical_format:
            matrix = matrix.copy()
            matrix.sum_duplicates()
        # The caller's matrix, not a reordered copy: GMRES works in the caller's cell order.
        self.matrix = matrix
        # The preconditioner works angle-major, each slice contiguous in memory (measured at 1e6
        # cells: the compiled sweep over the C-order cells, angle fastest, took 0.4-0.9 s against 0.05 s).
        small = np.int32 if layout.angle.size < np.iinfo(np.int32).max else np.int64
        self.permutation = np.lexsort((layout.space, layout.angle)).astype(small)
        p = self.permutation
        self.layout = KineticLayout(angle=layout.angle[p], space=layout.space[p], aggregate=layout.aggregate[p],
                                    phase=layout.phase[p], n_angle=layout.n_angle,
                                    angular_modes=layout.angular_modes, n_aggregates=layout.n_aggregates,
                                    aggregation=layout.aggregation, angle_axis=layout.angle_axis)
        # Complete angle lines in the caller's order, angle fastest (the C order of an (x, y, phi)
        # grid): the reordering is the transpose of an (n / n_angle, n_angle) array.
        lines = p.size // layout.n_angle
        block = np.arange(p.size, dtype=p.dtype).reshape(lines, layout.n_angle).T.ravel() if not p.size % \
            layout.n_angle else None
        self._block = (lines, layout.n_angle) if block is not None and np.array_equal(block, p) else None
        del block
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
            angle = self.layout.angle
            coo = _angle_major_entries(self.matrix, _inverse(self.permutation))
            keep = angle[coo.row] == angle[coo.col]
            block = sp.csr_matrix((coo.data[keep], (coo.row[keep], coo.col[keep])), shape=coo.shape)
            del coo, keep
            order = downwind_order(block, angle)
            self._order = order.astype(self.permutation.dtype)  # int32 below 2^31 cells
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
            a = self.matrix.T if transpose else self.matrix  # the transpose as a CSC view, not a copy
            self._preconditioners[transpose] = _Preconditioner(a, self.layout, order, self.permutation,
                                                               kernels=self.kernels, block=self._block,
                                                               threads=self.threads)
            self.factor_seconds += time.perf_counter() - start
        return self._preconditioners[transpose]

    def prepare(self, *, transpose: bool = False) -> None:
        """Build the preconditioner of A (or A^T) now, not at the first solve (its time goes to factor_seconds)."""
        self._preconditioner(transpose)

    def solve(self, b: Any, *, transpose: bool = False) -> FloatArray:
        """Solve A x = b (or A^T x = b); raise ConvergenceError if the true residual exceeds rtol."""
        b = np.asarray(b, dtype=float)
        pre = self._preconditioner(transpose)
        a = pre.matrix
        n = a.shape[0]
        norm_b = max(float(np.linalg.norm(b)), 1e-300)
        basis = np.empty((self.restart + 1, n))
        scratch = np.empty(n)
        x = np.zeros(n)
        r = b.copy()
        residual, iterations = float(np.linalg.norm(r)) / norm_b, 0
        # Right preconditioning: the Arnoldi estimate is the true residual up to rounding; each
        # cycle ends with the true residual, which decides whether to go on.
        for _ in range(self.maxiter):
            if residual <= self.rtol:
                break
            dx, _, steps = _arnoldi_cycle(pre.product, pre, r, basis, 0.5 * self.rtol * norm_b, scratch)
            x += dx
            iterations += steps
            if not np.all(np.isfinite(x)):
                raise NonFiniteError("kinetic GMRES returned NaN/inf")
            pre.residual(b, x, r)
            with np.errstate(under="ignore"):
                residual = float(np.linalg.norm(r)) / norm_b
        del basis, scratch
        pre.work = None
        self.solves += 1
        self.iterations.append(iterations)
        self.max_residual = max(self.max_residual, residual)
        if residual > self.rtol:
            raise ConvergenceError(
                f"kinetic GMRES did not converge: relative residual {residual:.2e} > rtol {self.rtol:.1e} "
                f"after {iterations} iterations; try a larger maxiter, method='amg' or method='direct'")
        return x

    def info(self) -> dict[str, Any]:
        """Diagnostics of the preconditioners and the solves."""
        pre = next(iter(self._preconditioners.values()), None)
        return {"solver": "iterative (GMRES + transport sweeps, angular lines, angular-mode coarse correction)",
                "factor_seconds": self.factor_seconds, "solves": self.solves, "iterations": self.iterations,
                "max_relative_residual": self.max_residual, "restart": self.restart, "backend": self.backend,
                "threads": self.threads if self.kernels is not None else 1,
                "coarse_size": pre.coarse_size if pre else 0, "aggregation": self.layout.aggregation,
                "sweep_upper_fraction": pre.upper_fraction if pre else float("nan")}
