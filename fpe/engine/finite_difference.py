r"""High-order finite differences of the backward equation: an independent check of the FV generator.

For an Ito model dq = A dt + sigma dW with D = sigma sigma^T / 2 (see :mod:`fpe.engine.drift_diffusion`),
the raw first-passage moments T_n(q) = E_q[tau^n] solve the backward (Kolmogorov)
equations

.. math::  \mathcal L T_n = -n\,T_{n-1},\qquad T_0 = 1,\qquad
           \mathcal L = A_i\,\partial_i + D_{ij}\,\partial_i\partial_j,

with T_n = 0 on absorbing boundaries and the conormal condition D_kj d_j T_n = 0 on a
reflecting side of axis k (the adjoint of the zero-flux condition).  Splitting
probabilities solve L pi_s = 0 with pi_s = 1 on the sides absorbing into sink ``s``
and 0 on the other absorbing sides.

This module discretises L *pointwise* on the nodes of the same :class:`fpe.engine.grid.Grid`
the finite-volume generator uses (the cell edges of a bounded axis, including both
ends; the left edges of a periodic axis), with findiff's stencils of accuracy order
``acc`` (non-uniform nodes on stretched axes, one-sided stencils at the ends).  It
shares no code with :func:`fpe.assemble_generator`: where both converge to the same
value, neither carries a discretisation bug the other lacks.  It is meant for smooth
problems -- every diagonal D_kk > 0 on the whole grid -- where it converges at order
``acc``; degenerate (D = 0) directions need the upwinded FV generator and are refused.

findiff imports sympy, so this module is imported only when used.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.interpolate import make_interp_spline

from fpe.engine.boundary import Absorbing, Reflecting, resolve_boundaries
from fpe.engine.checks import require_positive_int
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import NonFiniteError, ParameterError
from fpe.engine.grid import Grid
from fpe.engine.results import Provenance, ResultBase

__all__ = ["FiniteDifferenceMFPT", "backward_operator", "finite_difference_mfpt"]

FloatArray = NDArray[np.float64]
_ACCURACIES = (2, 4, 6)


@dataclass(frozen=True)
class FiniteDifferenceMFPT(ResultBase):
    """First-passage moments from the finite-difference backward equation.

    Attributes
    ----------
    mfpt : float
        Mean first-passage time from ``initial`` (model time units).
    moments : tuple of float
        Raw moments <tau^n>, n = 1..len(moments) (time^n).
    splitting : dict of str to float
        Probability of leaving through each sink label.
    field : ndarray, shape = node shape
        T_1 on the nodes (the MFPT as a function of the start point).
    nodes : tuple of ndarray
        Node coordinates per axis (cell edges; the left edges on a periodic axis).
    residual : float
        Largest relative residual ||L T - b|| / ||b|| of the solves.
    status : int
        0 if every solve met ``rtol`` and the splitting probabilities sum to 1, else 1.
    message : str
        Human-readable status.
    diagnostics : dict
        Node count, non-zeros, wall time (s).
    provenance : Provenance
        Model parameters, grid, scheme (``finite-difference``, ``acc``), versions.
    """

    mfpt: float
    moments: tuple[float, ...]
    splitting: dict[str, float]
    field: FloatArray
    nodes: tuple[FloatArray, ...]
    residual: float
    status: int
    message: str
    diagnostics: dict[str, Any]
    provenance: Provenance

    @property
    def wall_s(self) -> float:
        """Wall time of the solve (s), NaN if not recorded."""
        return float(self.diagnostics.get("wall_seconds", float("nan")))


def _axis_nodes(grid: Grid) -> tuple[FloatArray, ...]:
    nodes = []
    for axis in grid.axes:
        if axis.periodic:
            widths = axis.widths
            if not np.allclose(widths, widths[0], rtol=1e-12, atol=0.0):
                raise ParameterError(f"{axis.name}.edges", "non-uniform periodic axis", "uniform spacing",
                                     "findiff's periodic stencils need equal spacing")
            nodes.append(np.array(axis.edges[:-1]))
        else:
            nodes.append(np.array(axis.edges))
    return tuple(nodes)


def _derivative_matrices(grid: Grid, nodes: tuple[FloatArray, ...],
                         acc: int) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix]]:
    """First and second derivative matrices of each axis, lifted to the full node grid (C order)."""
    from findiff import Diff  # sympy-backed: imported on use only

    sizes = [q.size for q in nodes]
    first, second = [], []
    for k, axis in enumerate(grid.axes):
        q = nodes[k]
        if axis.periodic:
            d = Diff(0, float(q[1] - q[0]), acc=acc, periodic=True)
        elif np.allclose(np.diff(q), q[1] - q[0], rtol=1e-12, atol=0.0):
            d = Diff(0, float(q[1] - q[0]), acc=acc)
        else:
            d = Diff(0, q, acc=acc)
        one = sp.csr_matrix(d.matrix((q.size,)))
        two = sp.csr_matrix((d**2).matrix((q.size,)))
        left = sp.identity(int(np.prod(sizes[:k], dtype=int)), format="csr")
        right = sp.identity(int(np.prod(sizes[k + 1:], dtype=int)), format="csr")
        first.append(sp.kron(sp.kron(left, one), right, format="csr"))
        second.append(sp.kron(sp.kron(left, two), right, format="csr"))
    return first, second


def backward_operator(grid: Grid, model: DriftDiffusionModel, boundaries: Mapping[str, Any] | None = None, *,
                      acc: int = 4) -> tuple[sp.csr_matrix, dict[str, NDArray[np.bool_]], NDArray[np.bool_]]:
    """Assemble L = A.grad + D:grad grad on the grid's nodes, with boundary rows replaced.

    Parameters
    ----------
    grid : Grid
        1--3 axes; the nodes are the cell edges (left edges on periodic axes, which must be uniform).
    model : DriftDiffusionModel
        Ito drift A (length/time) and diffusion D (length^2/time); every D_kk must be > 0.
    boundaries : mapping, optional
        As for :func:`fpe.assemble_generator` (Reflecting / Absorbing per side; periodic axes wrap).
    acc : {2, 4, 6}
        Accuracy order of the stencils.

    Returns
    -------
    matrix : scipy.sparse.csr_matrix, shape (N, N)
        L on interior nodes; identity rows on absorbing nodes; conormal-derivative rows on
        reflecting nodes (N = number of nodes).
    absorbing : dict of str to ndarray of bool, shape (N,)
        Nodes on the sides absorbing into each sink label.
    interior : ndarray of bool, shape (N,)
        Nodes whose row is the differential equation.
    """
    if isinstance(acc, bool) or acc not in _ACCURACIES:
        raise ParameterError("acc", acc, "one of 2, 4, 6", "the accuracy order of findiff's stencils is even")
    acc = int(acc)
    if not isinstance(model, DriftDiffusionModel):
        raise ParameterError("model", type(model).__name__, "a DriftDiffusionModel")
    if tuple(model.coordinates) != tuple(grid.names):
        raise ParameterError("model.coordinates", model.coordinates, f"the grid's axes {grid.names}")
    sides = resolve_boundaries(grid, boundaries)
    nodes = _axis_nodes(grid)
    shape = tuple(q.size for q in nodes)
    coords = np.meshgrid(*nodes, indexing="ij")
    drift = [model.drift_component(k, coords, shape).ravel() for k in range(grid.ndim)]
    diffusion = model.diffusion_entries(coords, shape)
    for k, axis in enumerate(grid.axes):
        dkk = diffusion.get((k, k))
        if dkk is None or np.any(dkk <= 0.0):
            raise ParameterError(f"diffusion D[{axis.name},{axis.name}]", 0.0 if dkk is None else float(dkk.min()),
                                 "> 0 on every node",
                                 "finite differences need a non-degenerate diffusion; use the FV generator")
    first, second = _derivative_matrices(grid, nodes, acc)
    operator = sp.csr_matrix((grid_size := int(np.prod(shape)), grid_size))
    for k in range(grid.ndim):
        operator = operator + sp.diags(drift[k]) @ first[k] + sp.diags(diffusion[(k, k)].ravel()) @ second[k]
    for (i, j), dij in diffusion.items():
        if i != j:
            # D_ij d_i d_j + D_ji d_j d_i with D symmetric: twice the upper entry.
            operator = operator + sp.diags(2.0 * dij.ravel()) @ (first[i] @ first[j])
    index = np.arange(grid_size).reshape(shape)
    absorbing: dict[str, NDArray[np.bool_]] = {}
    reflecting = np.full(grid_size, -1)  # axis whose conormal condition a reflecting node carries
    for k, pair in enumerate(sides):
        for side, cond in zip((0, -1), pair, strict=True):
            rows = np.take(index, side, axis=k).ravel()
            if isinstance(cond, Absorbing):
                # a corner of two absorbing sides belongs to the first, so the splitting
                # probabilities sum to 1 on every Dirichlet node and hence everywhere
                taken = np.zeros(grid_size, dtype=bool)
                for mask in absorbing.values():
                    taken |= mask
                absorbing.setdefault(cond.sink, np.zeros(grid_size, dtype=bool))[rows[~taken[rows]]] = True
            elif isinstance(cond, Reflecting):
                # a node on two reflecting sides (a corner) keeps the first axis's condition
                free = rows[reflecting[rows] < 0]
                reflecting[free] = k
    dirichlet = np.zeros(grid_size, dtype=bool)
    for mask in absorbing.values():
        dirichlet |= mask
    # A corner shared with an absorbing side takes the Dirichlet value.
    reflecting[dirichlet] = -1
    interior = ~dirichlet & (reflecting < 0)
    rows = sp.diags(interior.astype(float)) @ operator + sp.diags(dirichlet.astype(float))
    for k in range(grid.ndim):
        if not np.any(reflecting == k):
            continue
        conormal = sp.csr_matrix((grid_size, grid_size))
        for (i, j), dij in diffusion.items():
            if k in (i, j):
                conormal = conormal + sp.diags(dij.ravel()) @ first[j if i == k else i]
        rows = rows + sp.diags((reflecting == k).astype(float)) @ conormal
    operator = rows
    return sp.csr_matrix(operator), absorbing, interior


def _value_at(field: FloatArray, grid: Grid, nodes: tuple[FloatArray, ...], initial: Mapping[str, float]) -> float:
    """Evaluate ``field`` at the start coordinates; axes not named are averaged with their measure.

    Named axes are interpolated one at a time with an interpolating cubic spline (periodic on a
    periodic axis), which is exact at the nodes and fourth-order accurate between them.
    """
    unknown = set(initial) - set(grid.names)
    if unknown:
        raise ParameterError("initial", sorted(unknown)[0], "axis names " + ", ".join(grid.names))
    values = field
    for k in reversed(range(grid.ndim)):
        axis, q = grid.axes[k], nodes[k]
        if axis.periodic:
            # close the period so the spline and the average wrap
            q = np.append(q, axis.upper)
            values = np.concatenate([values, np.take(values, [0], axis=k)], axis=k)
        if axis.name not in initial:
            weights = np.asarray(axis.measure_at(q), dtype=float)
            shape = [1] * values.ndim
            shape[k] = q.size
            values = np.trapezoid(values * weights.reshape(shape), q, axis=k) / np.trapezoid(weights, q)
            continue
        value = float(initial[axis.name])
        if not q[0] <= value <= q[-1]:
            raise ParameterError(f"initial[{axis.name!r}]", value, f"[{q[0]}, {q[-1]}]", "start inside the domain")
        spline = make_interp_spline(q, values, k=min(3, q.size - 1), axis=k,
                                    bc_type="periodic" if axis.periodic else None)
        values = spline(value)
    return float(values)


def finite_difference_mfpt(grid: Grid, model: DriftDiffusionModel, boundaries: Mapping[str, Any] | None = None, *,
                           initial: Mapping[str, float], moments: int = 1, acc: int = 4,
                           rtol: float = 1e-10) -> FiniteDifferenceMFPT:
    """MFPT, raw moments and splitting probabilities from the finite-difference backward equation.

    Parameters
    ----------
    grid, model, boundaries
        As for :func:`backward_operator`; at least one side must be absorbing.
    initial : mapping of str to float
        Start coordinates, e.g. ``{"x": 0.0}``; axes not named are averaged with their measure.
    moments : int
        Number of raw moments (>= 1), from one LU factorisation.
    acc : {2, 4, 6}
        Accuracy order of the stencils.
    rtol : float
        Required relative residual of every solve (status 1 otherwise).

    Returns
    -------
    FiniteDifferenceMFPT
    """
    start = time.perf_counter()
    moments = require_positive_int("moments", moments)
    if not isinstance(initial, Mapping):
        raise ParameterError("initial", initial, "a mapping of axis names to coordinates", "e.g. {'x': 0.0}")
    matrix, absorbing, interior = backward_operator(grid, model, boundaries, acc=acc)
    if not absorbing:
        raise ParameterError("boundaries", "no absorbing side", "at least one Absorbing side",
                             "the mean first-passage time is infinite without a sink")
    nodes = _axis_nodes(grid)
    shape = tuple(q.size for q in nodes)
    lu = spla.splu(sp.csc_matrix(matrix))
    residual = 0.0

    def solve(rhs: FloatArray) -> FloatArray:
        nonlocal residual
        x = lu.solve(rhs)
        if not np.all(np.isfinite(x)):
            raise NonFiniteError("the finite-difference backward solve produced NaN/inf")
        scale = max(float(np.linalg.norm(rhs)), np.finfo(float).tiny)
        residual = max(residual, float(np.linalg.norm(matrix @ x - rhs)) / scale)
        return x

    fields_, previous = [], np.ones(matrix.shape[0])
    for order in range(1, moments + 1):
        fields_.append(solve(np.where(interior, -order * previous, 0.0)))
        previous = fields_[-1]
    values = tuple(_value_at(f.reshape(shape), grid, nodes, initial) for f in fields_)
    splitting = {}
    for label, mask in absorbing.items():
        pi = np.ones(matrix.shape[0]) if len(absorbing) == 1 else solve(mask.astype(float))
        splitting[label] = _value_at(pi.reshape(shape), grid, nodes, initial)
    status, message = 0, "converged"
    if residual > rtol:
        status, message = 1, f"relative residual {residual:.2e} above rtol {rtol:.1e}"
    elif abs(sum(splitting.values()) - 1.0) > 1e-6:
        status, message = 1, f"splitting probabilities sum to {sum(splitting.values()):.8f}, not 1"
    provenance = Provenance(parameters={**dict(model.parameters), "model_name": model.name},
                            grid=grid.describe(),
                            scheme={"backward": "finite-difference (findiff)", "acc": acc, "nodes": "cell edges",
                                    "rtol": rtol, "moments": moments})
    return FiniteDifferenceMFPT(
        mfpt=values[0], moments=values, splitting=splitting, field=fields_[0].reshape(shape), nodes=nodes,
        residual=residual, status=status, message=message,
        diagnostics={"nodes": int(matrix.shape[0]), "nnz": int(matrix.nnz),
                     "wall_seconds": time.perf_counter() - start},
        provenance=provenance)
