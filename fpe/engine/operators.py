r"""Operator contributions to the finite-volume generator, collected in one triplet store.

:func:`fpe.assemble_generator` writes Q as a sum of contributions.  Each one
is a function ``add_...(store, ctx, faces)`` with one contract: it only adds
triplets to a :class:`TripletStore`, either as a conservative transfer (a rate
added to its target row and removed from its column) or as a diagonal loss
together with the same rate in a sink, so every contribution keeps

.. math::  \sum_r Q_{rc} + \sum_k s_{k,c} = 0

on its own.  The store is indexed by flat (C-order) grid cells, including the
absorbing and inactive ones; :meth:`TripletStore.restrict` turns it into the
generator on the active cells once, at the end (COO -> CSR once).

The contributions, per axis k (see :mod:`fpe.engine.assembly` for the fluxes):

* :func:`add_face_fluxes` -- advection and diagonal diffusion through the
  interior faces, by the two-point weights of the scheme
  (:mod:`fpe.engine.schemes`), with the cut-face rates of
  ``region_boundary="crossing"`` (:func:`cut_face_rates`, :mod:`fpe.engine.cutfaces`)
  and the kappa reconstruction of ``"sg-upwind3"`` (:mod:`fpe.engine.advection`);
* :func:`add_absorbing_walls` -- the sink rates of absorbing domain faces;
* :func:`add_cross_diffusion` -- the off-diagonal diffusion terms D_kl.

The lattice jumps of ``plane_transport="lattice"`` (:mod:`fpe.engine.lattice`)
write into the same store.  Which scheme name means what is read from one
table, :data:`fpe.engine.schemes.SCHEME_TABLE`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from fpe.engine.advection import add_upwind3, add_upwind3_outflow, crossing_distances
from fpe.engine.advection import shape_along as _shape_along
from fpe.engine.boundary import Absorbing
from fpe.engine.cutfaces import refit_diffusive_cut_faces
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import NonFiniteError
from fpe.engine.grid import Grid
from fpe.engine.schemes import Scheme, face_weights

__all__ = ["AssemblyContext", "AxisFaces", "TripletStore", "add_absorbing_walls", "add_cross_diffusion",
           "add_face_fluxes", "axis_faces", "cut_face_rates", "index_dtype"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def index_dtype(size: int) -> np.dtype:
    """The integer type of flat cell indices on a grid of ``size`` cells: int32 where it fits."""
    return np.dtype(np.int32 if size < np.iinfo(np.int32).max else np.int64)


class TripletStore:
    """COO triplets of Q on the full grid, and the sink rates per label (each of shape (grid.size,)).

    Row and column indices are kept as :attr:`index_dtype` (int32 below 2^31
    cells: a third less memory per triplet than int64), and the two halves of
    a transfer share their column and rate arrays (the loss is negated on
    conversion); :meth:`matrix` consumes the triplets piece by piece.

    Parameters
    ----------
    size : int
        Number of grid cells (the store's row and column range).
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self.index_dtype = index_dtype(size)
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.vals: list[FloatArray] = []
        self.negated: list[bool] = []
        self.sinks: dict[str, FloatArray] = {}

    #: Triplets per slab of rows in :meth:`matrix` (a slab's COO and CSR copies are the transient).
    slab_triplets = 1 << 24

    def index(self, cells: Any) -> IntArray:
        """``cells`` as an index array of :attr:`index_dtype` (no copy if it already is one)."""
        return np.asarray(cells, dtype=self.index_dtype)

    def transfer(self, to: IntArray, frm: IntArray, col: IntArray, rate: FloatArray) -> None:
        """Add ``rate * P[col]`` to d/dt P[to] and subtract it from d/dt P[frm]."""
        col = self.index(col)
        self.rows += [self.index(to), col if frm is col else self.index(frm)]
        self.cols += [col, col]
        self.vals += [rate, rate]  # the same array twice: the second is negated when it is converted
        self.negated += [False, True]

    def add(self, row: IntArray, col: IntArray, val: FloatArray) -> None:
        """Add raw entries Q[row, col] += val (a caller that loses mass puts it in a sink)."""
        col = self.index(col)
        self.rows.append(col if row is col else self.index(row))
        self.cols.append(col)
        self.vals.append(val)
        self.negated.append(False)

    def sink(self, label: str) -> FloatArray:
        """The (mutable) sink-rate array of ``label``, created as zeros on first use."""
        if label not in self.sinks:
            self.sinks[label] = np.zeros(self.size)
        return self.sinks[label]

    def add_sink(self, label: str, rates: FloatArray) -> None:
        """Add a full-grid array of rates to the sink ``label``."""
        self.sinks[label] = self.sinks.get(label, np.zeros(self.size)) + rates

    def matrix(self) -> sp.csr_matrix:
        """All triplets summed into one CSR matrix of shape (size, size); the store's triplets are consumed.

        Exact zeros (the downwind half of the plane rates of pure advection) are
        left out, which changes no sum.  Above :attr:`slab_triplets` triplets the
        rows are converted in slabs, each from the triplets of its rows in their
        order of arrival (so every entry sums its duplicates in the same order as
        one conversion of all rows would): the transient beyond the triplets
        themselves is one slab's COO and CSR copies.
        """
        n = self.size
        pieces = list(zip(self.rows, self.cols, self.vals, self.negated, strict=True))
        self.rows, self.cols, self.vals, self.negated = [], [], [], []
        total = sum(piece[2].size for piece in pieces)
        if not total:
            return sp.csr_matrix((n, n))
        slabs = min(-(-total // self.slab_triplets), n)
        step = -(-n // slabs)  # rows per slab
        pointer = np.dtype(np.int64) if total >= np.iinfo(np.int32).max else self.index_dtype
        indptr, indices, data = [np.zeros(1, dtype=pointer)], [], []
        for start in range(0, n, step):
            stop = min(n, start + step)
            masks = []
            for piece_rows, _, piece_vals, _ in pieces:
                keep = piece_vals != 0.0
                if slabs > 1:
                    keep &= (piece_rows >= start) & (piece_rows < stop)
                masks.append(None if keep.all() else keep)
            size = sum(piece[2].size if keep is None else int(np.count_nonzero(keep))
                       for piece, keep in zip(pieces, masks, strict=True))
            # The slab's COO arrays, filled piece by piece in order of arrival (no list of copies).
            rows = np.empty(size, dtype=self.index_dtype)
            cols = np.empty(size, dtype=self.index_dtype)
            vals = np.empty(size)
            at = 0
            for (piece_rows, piece_cols, piece_vals, negated), keep in zip(pieces, masks, strict=True):
                if keep is not None:
                    piece_rows, piece_cols, piece_vals = piece_rows[keep], piece_cols[keep], piece_vals[keep]
                span = slice(at, at + piece_vals.size)
                rows[span], cols[span] = piece_rows, piece_cols
                if negated:
                    np.negative(piece_vals, out=vals[span])
                else:
                    vals[span] = piece_vals
                at += piece_vals.size
            del masks, piece_rows, piece_cols, piece_vals
            if stop == n:
                pieces.clear()  # the last slab: the triplets are not needed for its conversion
            if start:
                rows -= start
            slab = sp.coo_matrix((vals, (rows, cols)), shape=(stop - start, n)).tocsr()
            del rows, cols, vals
            indptr.append(slab.indptr[1:].astype(pointer) + indptr[-1][-1])
            indices.append(slab.indices)
            data.append(slab.data)
            del slab
        del pieces
        # One component at a time, each slab list freed once joined.
        arrays = []
        for pieces_of_slabs in (data, indices, indptr):
            arrays.append(np.concatenate(pieces_of_slabs))
            pieces_of_slabs.clear()
        return sp.csr_matrix(tuple(arrays), shape=(n, n))

    def restrict(self, active: IntArray, masks: Mapping[str, BoolArray],
                 outside: BoolArray | None) -> tuple[sp.csr_matrix, dict[str, FloatArray]]:
        """Q on the ``active`` cells and the sink rates there, shape (n, n) and (n,).

        Probability flowing into a cell of an absorbing region's ``mask`` is
        added to that region's sink; the loss towards ``outside`` (inactive)
        cells is given back to the diagonal, so their faces reflect.

        Raises
        ------
        NonFiniteError
            If an assembled rate is NaN or infinite.
        """
        full = self.matrix()
        if not np.all(np.isfinite(full.data)):
            raise NonFiniteError("the assembled generator contains NaN or infinity")
        sinks = {label: rates[active] for label, rates in self.sinks.items()}
        if masks or outside is not None:
            # Column sums over the rows of a cell set: (1_set)^T Q, by a transposed product (no CSC copy).
            transposed = full.T
            for label, mask in masks.items():
                inflow = (transposed @ mask.ravel().astype(float))[active]
                sinks[label] = sinks.get(label, np.zeros(active.size)) + inflow
            # The loss towards inactive cells, cancelled below: the diagonal gets back what flowed out.
            leak = None if outside is None else (transposed @ outside.ravel().astype(float))[active]
            del transposed
            matrix = full[active]
            del full  # one full-grid copy at a time
            matrix = matrix[:, active]
            if leak is not None:
                matrix = (matrix + sp.diags(leak)).tocsr()
        else:
            matrix = full
        matrix.sum_duplicates()
        matrix.eliminate_zeros()
        return matrix, sinks


@dataclass(frozen=True, eq=False)
class AssemblyContext:
    """What every contribution reads: the grid, the model at the cell centres and the cell classes.

    Attributes
    ----------
    grid : Grid
    model : DriftDiffusionModel
    boundaries : tuple
        Resolved (lower, upper) conditions per axis.
    scheme : Scheme
        The face-flux scheme's table entry.
    crossing : bool
        ``region_boundary == "crossing"``.
    face_drift_axes : tuple of int
        Axes whose drift is carried by face fluxes (all but the lattice plane).
    idx : ndarray of int, grid shape
        Flat index of every cell (of the store's index dtype).
    d_center : dict
        Diffusion entries D_kl at the cell centres (grid shape each).
    active_cells, absorbed : ndarray of bool, shape (grid.size,)
        Cells kept in the generator, and cells of an absorbing region.
    region_of : ndarray of int, shape (grid.size,)
        Index into ``regions`` of the callable region a cell belongs to, -1 elsewhere.
    regions : list of callable
        The callable absorbing regions (bisected by the crossing rules).
    """

    grid: Grid
    model: DriftDiffusionModel
    boundaries: tuple[Any, ...]
    scheme: Scheme
    crossing: bool
    face_drift_axes: tuple[int, ...]
    idx: IntArray
    d_center: dict[tuple[int, int], FloatArray]
    active_cells: BoolArray
    absorbed: BoolArray
    region_of: IntArray
    regions: list[Callable[..., Any]]


@dataclass(frozen=True, eq=False)
class AxisFaces:
    """The faces normal to one axis k: values on all faces, and the interior faces' cells.

    Face arrays have the grid shape with ``n_k + 1`` entries along k; the
    interior arrays (``velocity``, ``diffusion``) have ``f.size`` entries along k.
    ``lcell``/``rcell`` are flat indices (C order of the interior face array).
    """

    k: int
    drift: FloatArray
    diffusion_all: FloatArray
    d_kk: FloatArray
    f: IntArray
    left: IntArray
    right: IntArray
    distance: FloatArray
    velocity: FloatArray
    diffusion: FloatArray
    lcell: IntArray
    rcell: IntArray


def axis_faces(ctx: AssemblyContext, k: int) -> AxisFaces:
    """Drift, diffusion and the conservative velocity V = A_k - d_k D_kk on the faces normal to axis k."""
    grid, model = ctx.grid, ctx.model
    axis, shape, ndim = grid.axes[k], grid.shape, grid.ndim
    n = axis.n
    face_shape = list(shape)
    face_shape[k] = axis.faces.size
    face_shape = tuple(face_shape)
    fcoords = grid.face_coordinates(k)
    if k in ctx.face_drift_axes:
        a_face = model.drift_component(k, fcoords, face_shape)
    else:
        a_face = np.zeros(face_shape)  # carried by the lattice jumps instead
    d_face = model.diffusion_entries(fcoords, face_shape).get((k, k), np.zeros(face_shape))
    d_kk = ctx.d_center.get((k, k), np.zeros(shape))
    cc = axis.centers
    if axis.periodic:
        f = np.arange(n)
        left, right = (f - 1) % n, f
        dist = cc[right] - cc[left]
        dist[0] += axis.length
    else:
        f = np.arange(1, n)
        left, right = f - 1, f
        dist = cc[right] - cc[left]
    dist_b = _shape_along(k, ndim, dist)
    a_int = np.take(a_face, f, axis=k)
    dif_int = np.take(d_face, f, axis=k)
    velocity = a_int - (np.take(d_kk, right, axis=k) - np.take(d_kk, left, axis=k)) / dist_b
    return AxisFaces(k=k, drift=a_face, diffusion_all=d_face, d_kk=d_kk, f=f, left=left, right=right,
                     distance=dist_b, velocity=velocity, diffusion=dif_int,
                     lcell=np.take(ctx.idx, left, axis=k).ravel(), rcell=np.take(ctx.idx, right, axis=k).ravel())


def add_face_fluxes(store: TripletStore, ctx: AssemblyContext, faces: AxisFaces) -> None:
    """Two-point fluxes J = alpha psi_L - gamma psi_R through the interior faces normal to axis k.

    The rates are the scheme's weights over the upwind cell's width; with
    ``region_boundary="crossing"`` those into a callable region are replaced by
    the cut-face rates (:func:`cut_face_rates`) before they are stored, and a
    scheme with ``upwind3`` adds its kappa reconstruction on D = 0 faces.
    """
    if not faces.f.size:
        return
    k = faces.k
    axis, ndim = ctx.grid.axes[k], ctx.grid.ndim
    alpha, gamma = face_weights(faces.velocity, faces.diffusion, faces.distance, ctx.scheme.name)
    widths = axis.widths
    with np.errstate(under="ignore"):  # a subnormal SG weight over a width: harmless
        rate_lr = (alpha / _shape_along(k, ndim, widths[faces.left])).ravel()
        rate_rl = (gamma / _shape_along(k, ndim, widths[faces.right])).ravel()
    if ctx.crossing and not axis.periodic:
        cut_face_rates(ctx, faces, alpha.shape, rate_lr, rate_rl)
    store.transfer(faces.rcell, faces.lcell, faces.lcell, rate_lr)
    store.transfer(faces.lcell, faces.rcell, faces.rcell, rate_rl)
    if ctx.scheme.upwind3:
        absorbed = ctx.absorbed & (ctx.region_of < 0) if ctx.crossing else ctx.absorbed
        add_upwind3(store, axis, k, ctx.idx, faces.f, faces.velocity, faces.diffusion, ctx.active_cells, absorbed)


def cut_face_rates(ctx: AssemblyContext, faces: AxisFaces, face_shape: tuple[int, ...],
                   rate_lr: FloatArray, rate_rl: FloatArray) -> None:
    """Replace, in place, the interior rates into callable regions by their crossing rates.

    Pure-advection faces (D = 0) get |V|/s with s the distance from the
    upwind centre to the region's boundary; diffusive faces get the fitted
    Shortley--Weller stencil of :mod:`fpe.engine.cutfaces` if the scheme has
    ``fitted_cut_faces``.  ``face_shape`` is the shape of the interior face array.
    """
    k = faces.k
    pure_face = np.broadcast_to(faces.diffusion == 0.0, face_shape).ravel()
    v_flat = np.broadcast_to(faces.velocity, face_shape).ravel()
    for rate, up, down, sign in ((rate_lr, faces.lcell, faces.rcell, 1.0), (rate_rl, faces.rcell, faces.lcell, -1.0)):
        cut = pure_face & (sign * v_flat > 0.0) & ctx.active_cells[up] & (ctx.region_of[down] >= 0)
        if cut.any():
            dist = crossing_distances(ctx.grid, k, ctx.regions, ctx.region_of, up[cut], down[cut])
            rate[cut] = np.abs(v_flat[cut]) / dist
    if ctx.scheme.fitted_cut_faces:
        refit_diffusive_cut_faces(
            ctx.grid, k, rate_lr=rate_lr, rate_rl=rate_rl, lcell=faces.lcell, rcell=faces.rcell, velocity=v_flat,
            diffusion=np.broadcast_to(faces.diffusion, face_shape).ravel(),
            centre_distance=np.broadcast_to(faces.distance, face_shape).ravel(),
            regions=ctx.regions, region_of=ctx.region_of, active_cells=ctx.active_cells)


def add_absorbing_walls(store: TripletStore, ctx: AssemblyContext, faces: AxisFaces) -> None:
    """Outflow through the absorbing domain faces normal to axis k, into their sinks.

    The half cell between the last centre and the face carries the scheme's
    outward weight; a scheme with ``upwind3`` extrapolates psi_f from the
    last two cells on D = 0 faces.
    """
    k = faces.k
    axis = ctx.grid.axes[k]
    if axis.periodic:
        return
    n, widths = axis.n, axis.widths
    for side, cond in zip((0, 1), ctx.boundaries[k], strict=True):
        if not isinstance(cond, Absorbing):
            continue
        face_i, cell_i = (0, 0) if side == 0 else (n, n - 1)
        half = 0.5 * widths[cell_i]
        a_b = np.take(faces.drift, face_i, axis=k)
        dif_b = np.take(faces.diffusion_all, face_i, axis=k)
        d_c = np.take(faces.d_kk, cell_i, axis=k)
        grad_d = (d_c - dif_b) / half if side == 0 else (dif_b - d_c) / half
        outward = -(a_b - grad_d) if side == 0 else (a_b - grad_d)
        alpha, _ = face_weights(outward, dif_b, np.asarray(half), ctx.scheme.name)
        cells = np.take(ctx.idx, cell_i, axis=k).ravel()
        rates = np.zeros(ctx.grid.size)
        np.add.at(rates, cells, (alpha / widths[cell_i]).ravel())
        if ctx.scheme.upwind3:
            add_upwind3_outflow(store, rates, axis, k, ctx.idx, side, outward, dif_b, ctx.active_cells)
        store.add_sink(cond.sink, rates)
        store.add(cells, cells, -(alpha / widths[cell_i]).ravel())


def _axis_neighbours(grid: Grid, idx: IntArray, l: int) -> tuple[IntArray, IntArray, FloatArray]:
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
    plus = np.take(idx, jp, axis=l).ravel()
    minus = np.take(idx, jm, axis=l).ravel()
    inv = np.broadcast_to(_shape_along(l, grid.ndim, 1.0 / span), grid.shape).ravel()
    return plus, minus, inv


def add_cross_diffusion(store: TripletStore, ctx: AssemblyContext, faces: AxisFaces) -> bool:
    """Cross terms J_k -= d_l (D_kl psi) on the interior faces normal to axis k; True if any was added.

    Central in l, averaged over the face's two cells; these enter with both
    signs, so Q stays an M-matrix only where D_kk dominates.
    """
    if not faces.f.size:
        return False
    grid, k = ctx.grid, faces.k
    ndim, volumes, widths = grid.ndim, grid.coordinate_volumes, grid.axes[k].widths
    lcell, rcell = faces.lcell, faces.rcell
    added = False
    for l in range(ndim):
        if l == k:
            continue
        d_kl = ctx.d_center.get((min(k, l), max(k, l)))
        if d_kl is None:
            continue
        added = True
        d_kl = d_kl.ravel()
        plus, minus, inv = _axis_neighbours(grid, ctx.idx, l)
        area_left = volumes[lcell] / np.broadcast_to(
            _shape_along(k, ndim, widths[faces.left]), np.take(ctx.idx, faces.left, axis=k).shape).ravel()
        for base in (lcell, rcell):
            for nb, sign in ((plus[base], 1.0), (minus[base], -1.0)):
                coef = -0.5 * sign * inv[base] * d_kl[nb] / volumes[nb] * area_left
                store.transfer(rcell, lcell, nb, coef)
    return added
