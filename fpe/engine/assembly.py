r"""Assembly of the finite-volume generator Q on cell probabilities.

For cell probabilities P_c = integral of psi over cell c, the semi-discrete
Fokker--Planck equation is dP/dt = Q P, and probability leaving through an
absorbing face (or into an absorbing region) goes to sink k at rate
s_k . P.  By construction every column satisfies

.. math::  \sum_r Q_{rc} + \sum_k s_{k,c} = 0,

so the backward (adjoint) operator is exactly Q^T.

Fluxes (see :mod:`fpe.engine.schemes`): on a face normal to axis k the flux
J = A_k psi - sum_l d_l(D_kl psi) is split into the diagonal part, written as
(A_k - d_k D_kk) psi - D_kk d_k psi and discretised by Scharfetter--Gummel
(or upwind / central), and the cross terms l != k, discretised by central
differences of D_kl psi averaged over the two cells of the face.

Positivity: the diagonal part gives non-negative off-diagonal rates (an
M-matrix: exp(tQ) >= 0, implicit Euler preserves positivity).  Cross-diffusion
terms enter with both signs; Q is then an M-matrix only if the diagonal
conductances dominate them (|D_kl| small compared with D_kk d_l / d_k).
:attr:`Generator.is_m_matrix` reports what was assembled.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from fpe import __version__
from fpe.engine.advection import add_upwind3, add_upwind3_outflow, crossing_distances
from fpe.engine.advection import shape_along as _shape_along
from fpe.engine.boundary import Absorbing, resolve_boundaries
from fpe.engine.checks import require_choice
from fpe.engine.cutfaces import refit_diffusive_cut_faces
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import BoundaryError, GridError, NonFiniteError, ParameterError
from fpe.engine.grid import Grid
from fpe.engine.lattice import lattice_transport
from fpe.engine.schemes import SCHEMES, face_weights

__all__ = ["Generator", "assemble_generator"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
RegionMask = NDArray[np.bool_] | Callable[..., Any]


@dataclass(frozen=True, eq=False)
class Generator:
    """The assembled generator and its sinks.

    Attributes
    ----------
    matrix : scipy.sparse.csr_matrix, shape (n, n)
        Q acting on the probabilities of the n active (non-absorbing) cells.
    sinks : dict of str to ndarray, shape (n,)
        Absorption rate of each active cell into each named sink (1/time).
    grid : Grid
        The full grid.
    active : ndarray of int, shape (n,)
        Flat (C-order) grid index of each active cell.
    model : DriftDiffusionModel
        The model that was discretised.
    boundaries : tuple
        Resolved (lower, upper) boundary conditions per axis.
    scheme : str
        Face-flux scheme.
    has_cross_diffusion : bool
        Whether off-diagonal diffusion terms were assembled.
    assembly_seconds : float
        Wall time of the assembly.
    """

    matrix: sp.csr_matrix
    sinks: dict[str, FloatArray]
    grid: Grid
    active: IntArray
    model: DriftDiffusionModel
    boundaries: tuple[Any, ...]
    scheme: str
    has_cross_diffusion: bool
    assembly_seconds: float = 0.0
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def size(self) -> int:
        """Number of active cells n."""
        return int(self.active.size)

    @property
    def sink_labels(self) -> tuple[str, ...]:
        """Names of the sinks, in assembly order."""
        return tuple(self.sinks)

    @property
    def total_sink_rate(self) -> FloatArray:
        """Sum of all sink rates per active cell, shape (n,)."""
        total = np.zeros(self.size)
        for rates in self.sinks.values():
            total += rates
        return total

    def column_sum_residual(self) -> float:
        """max_c |sum_r Q_rc + sum_k s_kc|, relative to the largest diagonal entry."""
        col = np.asarray(self.matrix.sum(axis=0)).ravel() + self.total_sink_rate
        scale = max(float(np.abs(self.matrix.diagonal()).max(initial=0.0)), 1e-300)
        with np.errstate(under="ignore"):  # a residual of subnormal rates: 0 is the right answer
            return float(np.abs(col).max(initial=0.0) / scale)

    def min_off_diagonal(self) -> float:
        """Smallest off-diagonal entry of Q (>= 0 for an M-matrix)."""
        coo = self.matrix.tocoo()
        off = coo.data[coo.row != coo.col]
        return float(off.min(initial=0.0))

    @property
    def is_m_matrix(self) -> bool:
        """True if all off-diagonal rates are non-negative (positivity-preserving generator)."""
        return self.min_off_diagonal() >= 0.0

    def restrict(self, full: Any) -> FloatArray:
        """Active-cell part of a full-grid array (flattened in C order)."""
        return np.asarray(full, dtype=float).reshape(-1)[self.active]

    def expand(self, values: Any, fill: float = np.nan) -> FloatArray:
        """Full-grid array (grid shape) from active-cell ``values``; absorbing cells get ``fill``."""
        out = np.full(self.grid.size, fill, dtype=float)
        out[self.active] = np.asarray(values, dtype=float)
        return out.reshape(self.grid.shape)

    def initial_distribution(self, spec: Mapping[str, Any] | None = None, /, **coords: Any) -> FloatArray:
        """Active-cell start probabilities; see :meth:`Grid.initial_distribution`.

        Raises
        ------
        ParameterError
            If part of the start distribution lies inside an absorbing region.
        """
        full = self.grid.initial_distribution(spec, **coords)
        p = full[self.active]
        lost = 1.0 - p.sum()
        if lost > 1e-12:
            raise ParameterError("start", dict(spec or {}, **coords),
                                 "a start outside the absorbing regions",
                                 f"{lost:.3g} of the start mass lies in an absorbing region")
        return p / p.sum()

    def as_initial(self, initial: Any) -> FloatArray:
        """Validate a start vector: active-cell probabilities (shape (n,)) or full-grid ones."""
        p = np.asarray(initial, dtype=float)
        if p.size == self.grid.size and self.size != self.grid.size:
            p = self.restrict(p)
        p = p.reshape(-1)
        if p.shape != (self.size,):
            raise ParameterError("initial", f"shape {np.shape(initial)}",
                                 f"({self.size},) active cells or grid shape {self.grid.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0.0):
            raise ParameterError("initial", "array", "finite, non-negative probabilities")
        total = p.sum()
        if not 0.0 < total <= 1.0 + 1e-9:
            raise ParameterError("initial", f"total mass {total:g}", "in (0, 1]",
                                 "give cell probabilities, not densities")
        return p

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for provenance records."""
        return {
            "scheme": self.scheme,
            "grid": self.grid.describe(),
            "active_cells": self.size,
            "sinks": list(self.sinks),
            "boundaries": [[type(s).__name__ + (f"({s.sink})" if isinstance(s, Absorbing) else "")
                            for s in sides] for sides in self.boundaries],
            "cross_diffusion": self.has_cross_diffusion,
            "m_matrix": self.is_m_matrix,
            "nnz": int(self.matrix.nnz),
            "model": self.model.describe(),
            "version": __version__,
        }


class _Triplets:
    """Accumulates conservative COO triplets: every rate is added to its target row and removed from its column."""

    def __init__(self) -> None:
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.vals: list[FloatArray] = []

    def transfer(self, to: IntArray, frm: IntArray, col: IntArray, rate: FloatArray) -> None:
        """Add ``rate * P[col]`` to d/dt P[to] and subtract it from d/dt P[frm]."""
        self.rows += [to, frm]
        self.cols += [col, col]
        self.vals += [rate, -rate]

    def add(self, row: IntArray, col: IntArray, val: FloatArray) -> None:
        self.rows.append(row)
        self.cols.append(col)
        self.vals.append(val)

    def matrix(self, n: int) -> sp.csr_matrix:
        if not self.rows:
            return sp.csr_matrix((n, n))
        rows = np.concatenate(self.rows)
        cols = np.concatenate(self.cols)
        vals = np.concatenate(self.vals)
        return sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()


def _axis_neighbours(grid: Grid, l: int) -> tuple[IntArray, IntArray, FloatArray]:
    """Flat indices of the +/- neighbours along axis l and 1/(q+ - q-) for central differences."""
    axis = grid.axes[l]
    n = axis.n
    j = np.arange(n)
    centers = axis.centers
    if axis.periodic:
        jp, jm = (j + 1) % n, (j - 1) % n
        span = np.empty(n)
        span[1:-1] = centers[2:] - centers[:-2]
        span[0] = centers[1] - (centers[-1] - axis.length)
        span[-1] = centers[0] + axis.length - centers[-2]
    else:
        jp, jm = np.minimum(j + 1, n - 1), np.maximum(j - 1, 0)
        span = centers[jp] - centers[jm]
    idx = np.arange(grid.size).reshape(grid.shape)
    plus = np.take(idx, jp, axis=l).ravel()
    minus = np.take(idx, jm, axis=l).ravel()
    inv = np.broadcast_to(_shape_along(l, grid.ndim, 1.0 / span), grid.shape).ravel()
    return plus, minus, inv


def _resolve_regions(grid: Grid, regions: Mapping[str, RegionMask] | None) -> dict[str, NDArray[np.bool_]]:
    masks: dict[str, NDArray[np.bool_]] = {}
    if not regions:
        return masks
    centers = grid.center_coordinates()
    taken = np.zeros(grid.shape, dtype=bool)
    for label, region in regions.items():
        mask = region(*centers) if callable(region) else region
        mask = np.broadcast_to(np.asarray(mask, dtype=bool), grid.shape)
        if np.any(mask & taken):
            raise BoundaryError("absorbing_regions", label, "non-overlapping regions")
        taken |= mask
        masks[label] = mask.copy()
    if taken.all():
        raise BoundaryError("absorbing_regions", list(regions), "regions that leave some cells active")
    return masks


def assemble_generator(
    grid: Grid,
    model: DriftDiffusionModel,
    boundaries: Mapping[str, Any] | None = None,
    *,
    absorbing_regions: Mapping[str, RegionMask] | None = None,
    inactive: RegionMask | None = None,
    scheme: str = "sg",
    region_boundary: str = "staircase",
    plane_transport: str = "faces",
) -> Generator:
    """Assemble the finite-volume generator Q and its sink rates.

    Parameters
    ----------
    grid : Grid
        Tensor-product grid whose axis names equal ``model.coordinates``.
    model : DriftDiffusionModel
        Ito drift and diffusion.
    boundaries : mapping, optional
        ``{axis: condition}`` or ``{axis: (lower, upper)}`` with
        :class:`~fpe.Reflecting`, :class:`~fpe.Absorbing` or :class:`~fpe.Periodic`.
    absorbing_regions : mapping, optional
        ``{sink_label: mask}``; a mask is a boolean array of the grid's shape or
        a callable of the cell-centre coordinates.  Masked cells are removed
        and the probability flowing into them is absorbed into that sink.
    inactive : mask, optional
        Cells outside the physical domain (e.g. beyond a circular outer wall).
        They are removed and every flux into them is cancelled, so their
        boundary acts as a reflecting (staircase) wall.
    scheme : {"sg", "upwind", "central", "sg-upwind3"}
        Face-flux scheme; ``"sg"`` (Scharfetter--Gummel, upwind where D = 0) is
        the default.  ``"sg-upwind3"`` adds a kappa = 1/3 reconstruction on
        pure-advection faces (second/third order, not an M-matrix; see
        :mod:`fpe.engine.schemes`).
    region_boundary : {"staircase", "crossing"}
        How fluxes enter an absorbing region.  ``"staircase"``: the two-point
        rate of the face between the cells, as if the region began at the
        absorbing cell.  ``"crossing"`` (Shortley--Weller): the region's
        boundary is located by bisection of its callable between the two
        centres, at distance s from the active centre (bounded below by 1e-3
        of the centre distance).  On pure-advection faces (D = 0) the
        absorption rate becomes |V|/s, which on uniform cells makes the
        backward solution exact for T linear along the axis with T = 0 on the
        curved boundary.  On diffusive faces (schemes "sg", "sg-upwind3") the
        cell's two rates along that axis become the exponentially fitted
        three-point stencil of :mod:`fpe.engine.cutfaces` (Shortley--Weller for
        V = 0: exact for quadratic T).  The generator stays an M-matrix.  Mask
        (array) regions and periodic axes keep the staircase.
    plane_transport : {"faces", "lattice"}
        How the drift along axes 0 and 1 is transported.  ``"faces"``: the
        face fluxes of ``scheme``.  ``"lattice"`` (D = 0 on both axes):
        jumps to the two of the eight nearest neighbours that bracket the
        velocity, which removes most of the crosswind numerical diffusion
        (see :mod:`fpe.engine.lattice`); the other axes keep their face fluxes.
        The generator's ``scheme`` then reads e.g. ``"sg+lattice"``.

    Returns
    -------
    Generator
    """
    start = time.perf_counter()
    require_choice("scheme", scheme, SCHEMES)
    require_choice("region_boundary", region_boundary, ("staircase", "crossing"))
    require_choice("plane_transport", plane_transport, ("faces", "lattice"))
    if plane_transport == "lattice":
        return _with_lattice_plane(grid, model, boundaries, absorbing_regions=absorbing_regions, inactive=inactive,
                                   scheme=scheme, region_boundary=region_boundary, started=start)
    if not isinstance(grid, Grid):
        raise GridError("grid", type(grid).__name__, "an fpe.Grid")
    if tuple(model.coordinates) != grid.names:
        raise GridError("grid axes", grid.names, f"the model's coordinates {model.coordinates}",
                        "build the grid with the axes in the model's order")
    bcs = resolve_boundaries(grid, boundaries)
    masks = _resolve_regions(grid, absorbing_regions)
    outside = _resolve_regions(grid, {"inactive": inactive})["inactive"] if inactive is not None else None
    if outside is not None and any(np.any(m & outside) for m in masks.values()):
        raise BoundaryError("inactive", "mask", "cells disjoint from the absorbing regions")
    shape, ndim, size = grid.shape, grid.ndim, grid.size
    idx = np.arange(size).reshape(shape)
    volumes = grid.coordinate_volumes
    centers = grid.center_coordinates()
    d_center = model.diffusion_entries(centers, shape)
    absorbed = np.zeros(size, dtype=bool)
    for mask in masks.values():
        absorbed |= mask.ravel()
    active_cells = ~absorbed
    if outside is not None:
        active_cells &= ~outside.ravel()
    crossing = region_boundary == "crossing"
    region_of = np.full(size, -1)
    regions_callable: list[Callable[..., Any]] = []
    for label, mask in masks.items():
        region = (absorbing_regions or {}).get(label)
        if callable(region):
            region_of[mask.ravel()] = len(regions_callable)
            regions_callable.append(region)
    triplets = _Triplets()
    sink_rates: dict[str, FloatArray] = {}
    cross = False

    for k, axis in enumerate(grid.axes):
        n = axis.n
        face_shape = list(shape)
        face_shape[k] = axis.faces.size
        face_shape = tuple(face_shape)
        fcoords = grid.face_coordinates(k)
        a_face = model.drift_component(k, fcoords, face_shape)
        d_face_all = model.diffusion_entries(fcoords, face_shape)
        d_face = d_face_all.get((k, k), np.zeros(face_shape))
        d_kk = d_center.get((k, k), np.zeros(shape))
        widths, cc = axis.widths, axis.centers

        if axis.periodic:
            f = np.arange(n)
            left, right = (f - 1) % n, f
            dist = cc[right] - cc[left]
            dist[0] += axis.length
        else:
            f = np.arange(1, n)
            left, right = f - 1, f
            dist = cc[right] - cc[left]
        if f.size:
            a_int = np.take(a_face, f, axis=k)
            dif_int = np.take(d_face, f, axis=k)
            d_left = np.take(d_kk, left, axis=k)
            d_right = np.take(d_kk, right, axis=k)
            dist_b = _shape_along(k, ndim, dist)
            velocity = a_int - (d_right - d_left) / dist_b
            alpha, gamma = face_weights(velocity, dif_int, dist_b, scheme)
            lcell = np.take(idx, left, axis=k).ravel()
            rcell = np.take(idx, right, axis=k).ravel()
            with np.errstate(under="ignore"):  # a subnormal SG weight over a width: harmless
                rate_lr = (alpha / _shape_along(k, ndim, widths[left])).ravel()
                rate_rl = (gamma / _shape_along(k, ndim, widths[right])).ravel()
            if crossing and not axis.periodic:
                pure_face = np.broadcast_to(dif_int == 0.0, alpha.shape).ravel()
                v_flat = np.broadcast_to(velocity, alpha.shape).ravel()
                for rate, up, down, sign in ((rate_lr, lcell, rcell, 1.0), (rate_rl, rcell, lcell, -1.0)):
                    cut = pure_face & (sign * v_flat > 0.0) & active_cells[up] & (region_of[down] >= 0)
                    if cut.any():
                        dist = crossing_distances(grid, k, regions_callable, region_of, up[cut], down[cut])
                        rate[cut] = np.abs(v_flat[cut]) / dist
                if scheme in ("sg", "sg-upwind3"):
                    refit_diffusive_cut_faces(
                        grid, k, rate_lr=rate_lr, rate_rl=rate_rl, lcell=lcell, rcell=rcell, velocity=v_flat,
                        diffusion=np.broadcast_to(dif_int, alpha.shape).ravel(),
                        centre_distance=np.broadcast_to(dist_b, alpha.shape).ravel(),
                        regions=regions_callable, region_of=region_of, active_cells=active_cells)
            triplets.transfer(rcell, lcell, lcell, rate_lr)
            triplets.transfer(lcell, rcell, rcell, rate_rl)
            if scheme == "sg-upwind3":
                add_upwind3(triplets, axis, k, idx, f, velocity, dif_int, active_cells,
                             absorbed & (region_of < 0) if crossing else absorbed)

        if not axis.periodic:
            for side, cond in zip((0, 1), bcs[k], strict=True):
                if not isinstance(cond, Absorbing):
                    continue
                face_i, cell_i = (0, 0) if side == 0 else (n, n - 1)
                half = 0.5 * widths[cell_i]
                a_b = np.take(a_face, face_i, axis=k)
                dif_b = np.take(d_face, face_i, axis=k)
                d_c = np.take(d_kk, cell_i, axis=k)
                grad_d = (d_c - dif_b) / half if side == 0 else (dif_b - d_c) / half
                outward = -(a_b - grad_d) if side == 0 else (a_b - grad_d)
                alpha, _ = face_weights(outward, dif_b, np.asarray(half), scheme)
                cells = np.take(idx, cell_i, axis=k).ravel()
                rates = np.zeros(size)
                np.add.at(rates, cells, (alpha / widths[cell_i]).ravel())
                if scheme == "sg-upwind3":
                    add_upwind3_outflow(triplets, rates, axis, k, idx, side, outward, dif_b, active_cells)
                sink_rates[cond.sink] = sink_rates.get(cond.sink, np.zeros(size)) + rates
                triplets.add(cells, cells, -(alpha / widths[cell_i]).ravel())

        # Cross-diffusion: J_k -= d_l (D_kl psi), central in l, averaged over the face's two cells.
        if f.size:
            for l in range(ndim):
                if l == k:
                    continue
                d_kl = d_center.get((min(k, l), max(k, l)))
                if d_kl is None:
                    continue
                cross = True
                d_kl = d_kl.ravel()
                plus, minus, inv = _axis_neighbours(grid, l)
                area_left = volumes[lcell] / np.broadcast_to(
                    _shape_along(k, ndim, widths[left]), np.take(idx, left, axis=k).shape).ravel()
                for base in (lcell, rcell):
                    for nb, sign in ((plus[base], 1.0), (minus[base], -1.0)):
                        coef = -0.5 * sign * inv[base] * d_kl[nb] / volumes[nb] * area_left
                        triplets.transfer(rcell, lcell, nb, coef)

    full = triplets.matrix(size)
    if not np.all(np.isfinite(full.data)):
        raise NonFiniteError("the assembled generator contains NaN or infinity")
    active = np.flatnonzero(active_cells)
    if active.size == 0:
        raise BoundaryError("inactive", "mask", "a mask that leaves some cells active")
    sinks: dict[str, FloatArray] = {label: rates[active] for label, rates in sink_rates.items()}
    if masks or outside is not None:
        csc = full.tocsc()
        for label, mask in masks.items():
            inflow = np.asarray(csc[mask.ravel()][:, active].sum(axis=0)).ravel()
            sinks[label] = sinks.get(label, np.zeros(active.size)) + inflow
        matrix = csc[active][:, active].tocsr()
        if outside is not None:
            # Cancel the loss towards inactive cells: the diagonal gets back what flowed out.
            leak = np.asarray(csc[outside.ravel()][:, active].sum(axis=0)).ravel()
            matrix = (matrix + sp.diags(leak)).tocsr()
    else:
        matrix = full
    matrix.sum_duplicates()
    matrix.eliminate_zeros()
    if not sinks:
        sinks = {}
    return Generator(
        matrix=matrix, sinks=sinks, grid=grid, active=active, model=model, boundaries=bcs,
        scheme=scheme, has_cross_diffusion=cross, assembly_seconds=time.perf_counter() - start,
    )


def _with_lattice_plane(grid: Grid, model: DriftDiffusionModel, boundaries: Mapping[str, Any] | None, *,
                        absorbing_regions: Mapping[str, RegionMask] | None, inactive: RegionMask | None,
                        scheme: str, region_boundary: str, started: float) -> Generator:
    """``plane_transport="lattice"``: the face assembly without the plane's drift, plus the lattice jumps."""
    if not isinstance(grid, Grid) or grid.ndim < 2:
        raise ParameterError("plane_transport", "lattice", "a grid with at least two axes",
                             "the lattice jumps live in the plane of axes 0 and 1")
    drift = model.drift

    def drift_off_plane(*q: Any) -> tuple[Any, ...]:
        values = tuple(drift(*q))
        return (0.0, 0.0, *values[2:])

    off_plane = DriftDiffusionModel(model.coordinates, drift_off_plane, model.diffusion, name=model.name,
                                    parameters=model.parameters)
    base = assemble_generator(grid, off_plane, boundaries, absorbing_regions=absorbing_regions, inactive=inactive,
                              scheme=scheme, region_boundary=region_boundary)
    masks = _resolve_regions(grid, absorbing_regions)
    callables = {label: region for label, region in (absorbing_regions or {}).items() if callable(region)}
    jumps, jump_sinks = lattice_transport(grid, model, base.boundaries, active=base.active, region_masks=masks,
                                          region_callables=callables)
    # The face assembly already has a sink for every region and absorbing face, the jumps' only targets.
    sinks = {label: rates + jump_sinks.get(label, 0.0) for label, rates in base.sinks.items()}
    matrix = (base.matrix + jumps).tocsr()
    matrix.sum_duplicates()
    matrix.eliminate_zeros()
    if not np.all(np.isfinite(matrix.data)):
        raise NonFiniteError("the assembled generator contains NaN or infinity")
    return Generator(matrix=matrix, sinks=sinks, grid=grid, active=base.active, model=model,
                     boundaries=base.boundaries, scheme=f"{scheme}+lattice",
                     has_cross_diffusion=base.has_cross_diffusion, assembly_seconds=time.perf_counter() - started)
