"""Pure-advection (D = 0) face treatments used by :func:`fpe.assemble_generator`.

* :func:`add_upwind3` / :func:`add_upwind3_outflow` -- the kappa reconstruction of
  ``scheme="sg-upwind3"`` on interior faces and absorbing domain faces;
* :func:`crossing_distances` -- the distance from an upwind cell centre to the
  curved boundary of a callable absorbing region, for ``region_boundary="crossing"``;
* :func:`entry_fraction` -- the bisection behind it, on any segment (also used by
  :mod:`fpe.engine.lattice`).

Both only *add to* or *rescale* the conservative two-point transfers of the
assembly, so column sums plus sinks stay zero (see :mod:`fpe.engine.assembly`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.grid import Grid
from fpe.engine.schemes import upwind3_weights

__all__ = ["add_upwind3", "add_upwind3_outflow", "crossing_distances", "entry_fraction", "shape_along"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def shape_along(k: int, ndim: int, values: FloatArray) -> FloatArray:
    """``values`` (1-D) reshaped to broadcast along axis k of an ndim-dimensional array."""
    shape = [1] * ndim
    shape[k] = values.size
    return values.reshape(shape)


def add_upwind3(triplets: Any, axis: Any, k: int, idx: IntArray, f: IntArray, velocity: FloatArray,
                 diffusion: FloatArray, active_cells: NDArray[np.bool_], absorbed: NDArray[np.bool_]) -> None:
    """Add the kappa reconstruction to the upwind flux of the pure-advection interior faces along axis k.

    The face between ``left = f - 1`` and ``right = f`` carries the extra flux
    V (psi_f - psi_U) = V sum_j w_j psi_j over the far-upwind, upwind and
    downwind cells (see :func:`fpe.engine.schemes.upwind3_weights`); psi_j times the
    transverse cell size is P_j / width_j.  kappa = 1/3 where all three cells
    are active; 1 (interpolation) where the far-upwind cell is missing (a wall
    behind the upwind cell); -1 (extrapolation) where the downwind cell is an
    absorbing one.  Faces towards inactive cells carry no flux at all and are
    left alone, as are faces with neither neighbour usable.
    """
    n, ndim = axis.n, idx.ndim
    cc, widths = axis.centers, axis.widths

    def center(j: IntArray) -> FloatArray:
        # Unwrapped coordinate of cell j (j may leave [0, n) on a periodic axis).
        return cc[j % n] + axis.length * (j // n)

    q_face = axis.faces[f]
    pure = diffusion == 0.0
    lcell = np.take(idx, (f - 1) % n, axis=k)
    rcell = np.take(idx, f % n, axis=k)
    for sign, up, far, down in ((1.0, f - 1, f - 2, f), (-1.0, f, f + 1, f - 1)):
        exists = shape_along(k, ndim, np.ones(f.size, dtype=bool) if axis.periodic else (far >= 0) & (far <= n - 1))
        cells = {name: np.take(idx, j % n, axis=k) for name, j in (("far", far), ("up", up), ("down", down))}
        base = pure & (sign * velocity > 0.0) & active_cells[cells["up"]]
        far_ok = exists & active_cells[cells["far"]]
        interior = base & far_ok & active_cells[cells["down"]]
        inflow_wall = base & ~far_ok & active_cells[cells["down"]]
        into_sink = base & far_ok & absorbed[cells["down"]]
        use = interior | inflow_wall | into_sink
        if not use.any():
            continue
        kappa = np.where(interior, 1.0 / 3.0, np.where(inflow_wall, 1.0, -1.0))[use]
        q = {name: np.broadcast_to(shape_along(k, ndim, center(j)), use.shape)[use]
             for name, j in (("far", far), ("up", up), ("down", down))}
        weights = upwind3_weights(q["far"], q["up"], q["down"],
                                  np.broadcast_to(shape_along(k, ndim, q_face), use.shape)[use], kappa)
        v = velocity[use]
        for name, w, j in zip(("far", "up", "down"), weights, (far, up, down), strict=True):
            width = np.broadcast_to(shape_along(k, ndim, widths[j % n]), use.shape)[use]
            nonzero = w != 0.0
            triplets.transfer(rcell[use][nonzero], lcell[use][nonzero], cells[name][use][nonzero],
                              (v * w / width)[nonzero])


def add_upwind3_outflow(triplets: Any, sink: FloatArray, axis: Any, k: int, idx: IntArray, side: int,
                         outward: FloatArray, diffusion: FloatArray, active_cells: NDArray[np.bool_]) -> None:
    """Second-order outflow through an absorbing domain face: psi_f extrapolated from the last two cells."""
    n = axis.n
    if n < 2:
        return
    cc, widths = axis.centers, axis.widths
    up, far, q_face = (0, 1, axis.faces[0]) if side == 0 else (n - 1, n - 2, axis.faces[n])
    cells_up = np.take(idx, up, axis=k)
    cells_far = np.take(idx, far, axis=k)
    use = (diffusion == 0.0) & (outward > 0.0) & active_cells[cells_up] & active_cells[cells_far]
    if not use.any():
        return
    w_far, w_up, _ = upwind3_weights(np.asarray(cc[far]), np.asarray(cc[up]), np.asarray(cc[up]),
                                     np.asarray(q_face), -1.0)
    v = np.broadcast_to(outward, use.shape)[use]
    for cells, w, width in ((cells_up[use], w_up, widths[up]), (cells_far[use], w_far, widths[far])):
        rate = v * float(w) / width
        np.add.at(sink, cells, rate)
        triplets.add(cells_up[use], cells, -rate)


def entry_fraction(regions: list[Callable[..., Any] | None], label: IntArray, start: list[FloatArray],
                   step: list[FloatArray], lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Fraction along ``start + f * step`` where each point enters region ``regions[label]`` (40 bisections).

    ``start``/``step`` hold one array per grid axis (zeros where the segment does not move); the entry
    must lie in (lo, hi], with ``hi`` inside the region.  Returns the upper bracket, bounded below by 1e-3.
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        point = [q + mid * dq for q, dq in zip(start, step, strict=True)]
        inside = np.zeros(label.size, dtype=bool)
        for i, region in enumerate(regions):
            sel = label == i
            if region is not None and sel.any():
                inside[sel] = np.broadcast_to(region(*[c[sel] for c in point]), (int(sel.sum()),))
        hi = np.where(inside, mid, hi)
        lo = np.where(inside, lo, mid)
    return np.maximum(hi, 1e-3)


def crossing_distances(grid: Grid, k: int, regions: list[Callable[..., Any]], region_of: IntArray,
                        up: IntArray, down: IntArray) -> FloatArray:
    """Distance along axis k from each upwind centre to the boundary of the downwind cell's region.

    Bisection of the region's callable on the segment between the two cell
    centres, which are outside (up) and inside (down) the region.
    """
    axis = grid.axes[k]
    up_index = np.unravel_index(up, grid.shape)
    start = [grid.axes[l].centers[up_index[l]] for l in range(grid.ndim)]
    span = axis.centers[np.unravel_index(down, grid.shape)[k]] - start[k]
    step = [span if l == k else np.zeros(up.size) for l in range(grid.ndim)]
    fraction = entry_fraction(regions, region_of[down], start, step, np.zeros(up.size), np.ones(up.size))
    return fraction * np.abs(span)
