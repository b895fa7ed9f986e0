r"""Curved absorbing boundaries on diffusive faces: exponentially fitted Shortley--Weller rates.

Used by :func:`fpe.assemble_generator` with ``region_boundary="crossing"`` on
faces with D > 0 (the D = 0 faces get the rate |V|/s directly).  A cell i whose
face along axis k leads into a callable absorbing region has the region's
boundary at distance s from its centre (found by bisection) and its other
neighbour w along k at centre distance h.  Along that axis the backward
operator at i becomes the three-point exponentially fitted difference

.. math::

    (L T)_i = \frac{1}{m}\Big[\frac{D}{s}B\big(-\tfrac{Vs}{D}\big)(0 - T_i)
              + \frac{D}{h}B\big(\tfrac{Vh}{D}\big)(T_w - T_i)\Big],\qquad
    m = s + \frac{D}{V}\Big[B\big(\tfrac{Vs}{D}\big) - B\big(\tfrac{Vh}{D}\big)\Big],

with V the velocity towards the boundary and B the Bernoulli function.  The
half-width m makes the stencil exact for T linear (drift consistency); it tends
to (s + h)/2 for V -> 0, where the rates become Shortley--Weller's
2D/(s(s + h)) and 2D/(h(s + h)) (exact for quadratic T), and to s for D -> 0
with V > 0, the D = 0 crossing rate |V|/s.  On s = h the rates are the
ordinary Scharfetter--Gummel ones over the cell width.  Both rates stay
non-negative, so the generator is still an M-matrix, and only rates out of
cell i change, so column sums plus sinks stay zero.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.advection import crossing_distances
from fpe.engine.grid import Grid
from fpe.engine.schemes import bernoulli, face_weights

__all__ = ["fitted_half_width", "refit_diffusive_cut_faces"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def fitted_half_width(velocity: FloatArray, diffusion: FloatArray, s: FloatArray, h: FloatArray) -> FloatArray:
    """The half-width m of the fitted three-point stencil (see the module docstring); D > 0.

    ``velocity`` points from the cell towards the boundary at distance ``s``;
    ``h`` is the distance to the neighbour on the other side.
    """
    v, d = np.asarray(velocity, dtype=float), np.asarray(diffusion, dtype=float)
    s, h = np.asarray(s, dtype=float), np.asarray(h, dtype=float)
    zs, zh = v * s / d, v * h / d
    out = 0.5 * (s + h) + v * (s * s - h * h) / (12.0 * d)  # series: the difference of B's cancels for small V
    big = np.maximum(np.abs(zs), np.abs(zh)) > 1e-4
    with np.errstate(under="ignore"):
        out[big] = s[big] + d[big] * (bernoulli(zs[big]) - bernoulli(zh[big])) / v[big]
    return out


def refit_diffusive_cut_faces(
    grid: Grid, k: int, *, rate_lr: FloatArray, rate_rl: FloatArray, lcell: IntArray, rcell: IntArray,
    velocity: FloatArray, diffusion: FloatArray, centre_distance: FloatArray,
    regions: list[Callable[..., Any]], region_of: IntArray, active_cells: NDArray[np.bool_],
) -> None:
    """Rescale, in place, the rates of cells whose D > 0 face along axis k leads into a callable region.

    ``rate_lr``/``rate_rl`` are the flattened interior-face rates (left -> right
    and right -> left, already divided by the upwind cell's width) in the face
    array's C order; ``lcell``/``rcell`` the flat cell indices on each face;
    ``velocity``/``diffusion`` the face values (flattened); ``centre_distance``
    the centre spacing of each face (flattened).  The two-point weights are
    Scharfetter--Gummel's.  Cells cut on both sides along k, or whose other
    neighbour is absorbing or inactive, keep the staircase rates.
    """
    n = grid.axes[k].n
    if n < 3:
        return
    stride = int(np.prod([grid.shape[j] for j in range(k + 1, grid.ndim)], dtype=np.int64))
    position = np.arange(rate_lr.size)
    k_index = (position // stride) % (n - 1)
    usable = active_cells & (region_of < 0)
    for rate, other, up, down, sign in ((rate_lr, rate_rl, lcell, rcell, 1), (rate_rl, rate_lr, rcell, lcell, -1)):
        cut = (diffusion > 0.0) & active_cells[up] & (region_of[down] >= 0)
        # The opposite face of the up cell: one face back (up = left cell) or forward (up = right cell).
        has_opposite = (k_index >= 1) if sign == 1 else (k_index <= n - 3)
        cut &= has_opposite
        if not cut.any():
            continue
        faces = np.flatnonzero(cut)
        opposite = faces - sign * stride
        neighbour = lcell[opposite] if sign == 1 else rcell[opposite]
        keep = usable[neighbour]
        faces, opposite = faces[keep], opposite[keep]
        if faces.size == 0:
            continue
        s = crossing_distances(grid, k, regions, region_of, up[faces], down[faces])
        h = centre_distance[opposite]
        v_towards = sign * velocity[faces]
        d = diffusion[faces]
        m = fitted_half_width(v_towards, d, s, h)
        alpha, _ = face_weights(v_towards, d, s, "sg")
        w = grid.axes[k].widths[np.unravel_index(up[faces], grid.shape)[k]]
        rate[faces] = alpha / m
        other[opposite] *= w / m
