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

Q is assembled as a sum of operator contributions (face fluxes, cut faces,
absorbing walls, cross diffusion, lattice jumps), each adding conservative
triplets to one store (:mod:`fpe.engine.operators`), which becomes the CSR
matrix on the active cells once.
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
from fpe.engine.boundary import Absorbing, resolve_boundaries
from fpe.engine.checks import require_choice
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import BoundaryError, GridError, ParameterError
from fpe.engine.grid import Grid
from fpe.engine.lattice import add_lattice_jumps, check_lattice_plane, lattice_offsets
from fpe.engine.operators import (
    AssemblyContext,
    TripletStore,
    add_absorbing_walls,
    add_cross_diffusion,
    add_face_fluxes,
    axis_faces,
    index_dtype,
)
from fpe.engine.schemes import Scheme, scheme_spec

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
    lattice_reach: int = 1,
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
    lattice_reach : int
        Offsets of the lattice jumps up to this length per axis
        (:func:`fpe.engine.lattice.lattice_offsets`; 1: the eight nearest
        neighbours).  With headings on the offsets' directions
        (:func:`fpe.engine.lattice.lattice_direction_axis`) each cell jumps along
        its own velocity, without crosswind diffusion; > 1 needs absorbing plane
        faces and no inactive cells.  The ``scheme`` reads e.g. ``"sg+lattice3"``.

    Returns
    -------
    Generator
    """
    start = time.perf_counter()
    spec = scheme_spec(scheme)
    require_choice("region_boundary", region_boundary, ("staircase", "crossing"))
    require_choice("plane_transport", plane_transport, ("faces", "lattice"))
    lattice = plane_transport == "lattice"
    if lattice and (not isinstance(grid, Grid) or grid.ndim < 2):
        raise ParameterError("plane_transport", "lattice", "a grid with at least two axes",
                             "the lattice jumps live in the plane of axes 0 and 1")
    ctx, masks, outside = _assembly_context(grid, model, boundaries, absorbing_regions=absorbing_regions,
                                            inactive=inactive, scheme=spec, crossing=region_boundary == "crossing",
                                            lattice=lattice)
    active = np.flatnonzero(ctx.active_cells)
    if active.size == 0:
        raise BoundaryError("inactive", "mask", "a mask that leaves some cells active")
    lattice_offsets(lattice_reach)  # validates the reach before any work
    if lattice_reach != 1 and not lattice:
        raise ParameterError("lattice_reach", lattice_reach, "1 unless plane_transport='lattice'",
                             "the reach belongs to the lattice jumps")
    if lattice:
        check_lattice_plane(grid, ctx.boundaries, ctx.d_center, lattice_reach)
    store = TripletStore(grid.size)
    cross = False
    for k in range(grid.ndim):
        faces = axis_faces(ctx, k)
        add_face_fluxes(store, ctx, faces)
        add_absorbing_walls(store, ctx, faces)
        cross |= add_cross_diffusion(store, ctx, faces)
    del faces  # the last axis's face arrays are not needed for the sparse conversion
    for label in masks:
        store.sink(label)  # every region gets its sink, in the order given, even if nothing flows in
    if lattice:
        callables = {label: region for label, region in (absorbing_regions or {}).items() if callable(region)}
        add_lattice_jumps(store, grid, model, ctx.boundaries, active=active, region_masks=masks,
                          region_callables=callables, reach=lattice_reach)
    matrix, sinks = store.restrict(active, masks, outside)
    return Generator(
        matrix=matrix, sinks=sinks, grid=grid, active=active, model=model, boundaries=ctx.boundaries,
        scheme=(f"{scheme}+lattice" + (str(lattice_reach) if lattice_reach > 1 else "")) if lattice else scheme,
        has_cross_diffusion=cross,
        assembly_seconds=time.perf_counter() - start,
    )


def _assembly_context(grid: Grid, model: DriftDiffusionModel, boundaries: Mapping[str, Any] | None, *,
                      absorbing_regions: Mapping[str, RegionMask] | None, inactive: RegionMask | None,
                      scheme: Scheme, crossing: bool, lattice: bool,
                      ) -> tuple[AssemblyContext, dict[str, NDArray[np.bool_]], NDArray[np.bool_] | None]:
    """Check grid, model and regions; classify the cells.  Returns the context, region masks and inactive mask."""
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
    absorbed = np.zeros(grid.size, dtype=bool)
    for mask in masks.values():
        absorbed |= mask.ravel()
    active_cells = ~absorbed
    if outside is not None:
        active_cells &= ~outside.ravel()
    region_of = np.full(grid.size, -1)
    regions_callable: list[Callable[..., Any]] = []
    for label, mask in masks.items():
        region = (absorbing_regions or {}).get(label)
        if callable(region):
            region_of[mask.ravel()] = len(regions_callable)
            regions_callable.append(region)
    ctx = AssemblyContext(
        grid=grid, model=model, boundaries=bcs, scheme=scheme, crossing=crossing,
        face_drift_axes=tuple(range(2, grid.ndim) if lattice else range(grid.ndim)),
        idx=np.arange(grid.size, dtype=index_dtype(grid.size)).reshape(grid.shape),
        d_center=model.diffusion_entries(grid.center_coordinates(), grid.shape),
        active_cells=active_cells, absorbed=absorbed, region_of=region_of, regions=regions_callable)
    return ctx, masks, outside
