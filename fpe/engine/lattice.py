r"""Lattice-jump transport: pure advection in the plane of the first two axes with little crosswind diffusion.

Used by :func:`fpe.assemble_generator` with ``plane_transport="lattice"``.  With
D = 0 on axes 0 and 1, first-order upwinding through the faces moves
probability along the two axes separately; for a velocity V at angle theta to
the grid its numerical diffusion *across* the flow is
h |V| sin(2 theta)(|cos theta| + |sin theta|)/4.  Where the physics has
kinetic boundary layers (grazing headings at an absorbing curve, as in photon
nudging) that crosswind diffusion is what spoils the mean first-passage time.

Here each cell instead jumps to the two lattice neighbours (among the eight
nearest, offsets (p, q) with |p|, |q| <= 1) whose displacements E1, E2 bracket
V, at rates a, b >= 0 with a E1 + b E2 = V: the drift is exact and the
generator is an M-matrix.  On square cells the crosswind diffusion becomes
h |V| sin(2 theta) ||cos theta| - |sin theta||/4: zero along the axes and the
diagonals, and at most 0.096 h |V| against 0.354 h |V| for the faces (at 45
degrees).  The streamwise diffusion grows instead, which matters less where
the layers are set by grazing paths.  (Reach 2, sixteen directions, was
measured worse on photon nudging: longer jumps add streamwise diffusion and
cut the curves more coarsely.)

Jumps that end in a callable absorbing region, or whose segment enters one
(ten samples along it, then bisection), go to that region's sink at rate
rate/lambda, lambda the fraction of the segment before the curve: on a
straight path the time to the curve is then exact, as for
``region_boundary="crossing"``.  Jumps leaving the grid through an absorbing
face go to its sink the same way (lambda exact).  Jumps into a masked (array)
region's cell are absorbed at the full rate.  Callable regions always get the
crossing rule, whatever ``region_boundary`` says; a region thinner than a tenth
of a jump can slip between the samples.

``reach`` R > 1 (the offsets (p, q) with max(|p|, |q|) <= R and gcd(p, q) = 1:
8, 16, 32, 48, 80 directions for R = 1 ... 5, :func:`lattice_offsets`) is for
headings *on* those directions (a heading axis built by :func:`lattice_direction_axis`):
each cell then jumps along its own velocity, a single offset, with no
crosswind diffusion at all; the jump time is the only error (streamwise
diffusion h |E| |V| / 2 along the instantaneous heading).  Long jumps skip the
cells between their ends, so reach > 1 refuses walls: reflecting faces and
inactive cells (:class:`~fpe.engine.errors.ParameterError`).

A jump into an inactive cell, through a reflecting face, or diagonally through
the corner between two inactive cells is blocked.  A blocked diagonal slides
along the wall instead: it becomes its two axis components at the same rate
(their drift is the diagonal's), and a component that is blocked too (the
wall's normal reaction) is dropped.  Next to a straight wall the sliding speed
is then the tangential velocity; a curved wall of inactive cells is still a
staircase.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.advection import entry_fraction
from fpe.engine.boundary import Absorbing, Periodic
from fpe.engine.errors import ParameterError
from fpe.engine.grid import Axis, nodal_axis
from fpe.engine.operators import TripletStore

__all__ = ["LATTICE_OFFSETS", "add_lattice_jumps", "check_lattice_plane", "lattice_direction_axis", "lattice_offsets"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


_SAMPLES = np.linspace(0.1, 1.0, 10)  # points tested along a jump for entering a region

#: Largest accepted reach (80 directions): longer jumps cut the curves too coarsely to be useful.
MAX_REACH = 5

# A bracketing rate below this fraction of the pair's sum is rounding of a velocity on one offset.
_ON_OFFSET = 1e-12


def lattice_offsets(reach: int = 1) -> IntArray:
    """The lattice offsets (p, q), max(|p|, |q|) <= reach, gcd = 1, counter-clockwise from +axis 0.

    Shape (m, 2) with m = 8, 16, 32, 48, 80 for reach 1 ... 5; reach 1 is :data:`LATTICE_OFFSETS`.

    Raises
    ------
    ParameterError
        If ``reach`` is not an integer in [1, MAX_REACH].
    """
    if isinstance(reach, bool) or not isinstance(reach, (int, np.integer)) or not 1 <= reach <= MAX_REACH:
        raise ParameterError("lattice_reach", reach, f"an integer in [1, {MAX_REACH}]",
                             "1: the eight nearest neighbours; 3: 32 directions "
                             "(headings on lattice_direction_axis(3))")
    pairs = [(p, q) for p in range(-reach, reach + 1) for q in range(-reach, reach + 1)
             if (p, q) != (0, 0) and math.gcd(p, q) == 1]
    pairs.sort(key=lambda t: math.atan2(t[1], t[0]) % (2 * math.pi))
    return np.array(pairs, dtype=np.int64)


#: The eight nearest-neighbour offsets, counter-clockwise from +axis 0.
LATTICE_OFFSETS = lattice_offsets(1)


def lattice_direction_axis(name: str, reach: int) -> Axis:
    """A periodic heading axis on [0, 2 pi) whose nodes are the directions of :func:`lattice_offsets`.

    On square plane cells every heading then moves along one lattice offset
    (exactly, up to rounding): with ``lattice_reach=reach`` the plane transport has
    no crosswind diffusion.  The nodes are not equally spaced (reach 3: gaps of
    18.4, 8.1, 7.1 and 11.3 degrees, mirrored per octant); the cells reach halfway
    to the neighbours, so a uniform heading weighs each node by its cell.
    """
    offsets = lattice_offsets(reach)
    return nodal_axis(name, np.arctan2(offsets[:, 1], offsets[:, 0]) % (2 * np.pi), period=2 * np.pi)


def _extended_centres(centres: FloatArray, index: IntArray) -> FloatArray:
    """Centre coordinates for indices, continued by the end widths beyond the grid (for jumps leaving it)."""
    h_low, h_high = centres[1] - centres[0], centres[-1] - centres[-2]
    n = centres.size
    inside = centres[np.clip(index, 0, n - 1)]
    return np.where(index < 0, centres[0] + index * h_low, np.where(index >= n, centres[-1] + (index - n + 1) * h_high,
                                                                      inside))


def _flat_neighbour(shape: tuple[int, ...], index: tuple[IntArray, ...], cells: IntArray, p: int, q: int) -> IntArray:
    """Flat index of the cell offset by (p, q) in the plane from each of ``cells``, -1 outside the grid."""
    t0, t1 = index[0][cells] + p, index[1][cells] + q
    inside = (t0 >= 0) & (t0 < shape[0]) & (t1 >= 0) & (t1 < shape[1])
    out = np.full(cells.size, -1)
    if inside.any():
        out[inside] = np.ravel_multi_index((t0[inside], t1[inside], *(ix[cells][inside] for ix in index[2:])), shape)
    return out


def _bracketing_rates(u: FloatArray, w: FloatArray, index: tuple[IntArray, IntArray],
                      steps: list[dict[int, FloatArray]],
                      offsets: IntArray) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
    """The two offsets bracketing (u, w) per cell and their rates a, b >= 0 with a E1 + b E2 = (u, w).

    ``index`` holds each cell's indices along axes 0 and 1; ``steps[k][s]`` is the displacement
    along axis k of the shift s in {-R, ..., R} from each index of that axis, so the jump of offset
    (p, q) from a cell is (steps[0][p][i], steps[1][q][j]).  The offsets' directions are evaluated
    on the (n0, n1) plane and gathered per cell.  A velocity on one offset (to rounding) gets that
    offset alone: the other rate, below 1e-12 of the pair's, is set to 0.
    """
    n_dir, reach = len(offsets), int(np.abs(offsets).max())
    i, j = index
    theta = np.arctan2(w, u) % (2 * np.pi)
    count = np.zeros(u.size, dtype=np.int64)
    for p, q in offsets:
        direction = np.arctan2(steps[1][q][None, :], steps[0][p][:, None]) % (2 * np.pi)
        count += direction[i, j] <= theta  # the angles increase with the offset order
    first = (count - 1) % n_dir
    second = (first + 1) % n_dir
    shifts = range(-reach, reach + 1)
    along_0 = np.stack([steps[0][shift] for shift in shifts])  # row shift + reach
    along_1 = np.stack([steps[1][shift] for shift in shifts])
    e1x, e1y = along_0[offsets[first, 0] + reach, i], along_1[offsets[first, 1] + reach, j]
    e2x, e2y = along_0[offsets[second, 0] + reach, i], along_1[offsets[second, 1] + reach, j]
    det = e1x * e2y - e1y * e2x
    a = np.maximum((u * e2y - w * e2x) / det, 0.0)
    b = np.maximum((e1x * w - e1y * u) / det, 0.0)
    total = a + b
    a = np.where(a <= _ON_OFFSET * total, 0.0, a)
    b = np.where(b <= _ON_OFFSET * total, 0.0, b)
    return first, second, a, b


def check_lattice_plane(grid: Any, boundaries: tuple[Any, ...], diffusion: Mapping[tuple[int, int], Any],
                        reach: int = 1) -> None:
    """Refuse a plane the jumps cannot carry: axes 0 and 1 need >= 2 uniform cells, no period and D = 0.

    ``diffusion`` holds the model's entries D_kl at the cell centres; ``reach`` > 1 also
    needs absorbing (not reflecting) faces on the plane's axes.

    Raises
    ------
    ParameterError
        Naming ``plane_transport`` and what the plane lacks.
    """
    for k in (0, 1):
        axis = grid.axes[k]
        if axis.n < 2 or axis.measure != "uniform":
            raise ParameterError("plane_transport", "lattice",
                                 f"at least 2 cells and the uniform measure along {axis.name!r}",
                                 f"{axis.name!r} has {axis.n} cell(s) and measure {axis.measure!r}")
        if any(isinstance(c, Periodic) for c in boundaries[k]):
            raise ParameterError("plane_transport", "lattice", "non-periodic axes 0 and 1",
                                 "the lattice jumps need walls or absorbing faces on the plane's axes")
        if reach > 1 and not all(isinstance(c, Absorbing) for c in boundaries[k]):
            raise ParameterError("lattice_reach", reach, "1 when a face of the plane reflects",
                                 f"long jumps have no sliding rule at a wall; {axis.name!r} has a reflecting face")
    for key in ((0, 0), (0, 1), (1, 1)):
        if key in diffusion and np.any(diffusion[key] != 0.0):
            raise ParameterError("plane_transport", "lattice", "D = 0 on the plane (axes 0 and 1)",
                                 "use the face fluxes (plane_transport='faces') with translational diffusion")


class _LatticeJumps:
    """The jump geometry of the active cells: offsets, bracketing rates, and where each jump ends.

    Cells are numbered by their position in ``active`` (the generator's order);
    :meth:`emit` writes to the store in flat grid indices.
    """

    def __init__(self, grid: Any, model: Any, boundaries: tuple[Any, ...], active: IntArray,
                 region_masks: Mapping[str, NDArray], region_callables: Mapping[str, Callable[..., Any]],
                 reach: int = 1) -> None:
        shape = grid.shape
        self.offsets = lattice_offsets(reach)
        centres = grid.center_coordinates()
        self.grid, self.shape, self.boundaries, self.active = grid, shape, boundaries, active
        self.coords = [np.broadcast_to(c, shape).ravel()[active] for c in centres]
        u = np.broadcast_to(model.drift_component(0, centres, shape), shape).ravel()[active]
        w = np.broadcast_to(model.drift_component(1, centres, shape), shape).ravel()[active]
        self.index = np.unravel_index(active, shape)
        # Jump displacements depend on a cell's index along one axis only: tabulated per axis and
        # shift (n values each) and gathered, rather than evaluated on every cell for every offset.
        self._steps = [{shift: _extended_centres(axis.centers, np.arange(axis.n) + shift) - axis.centers
                        for shift in range(-reach, reach + 1)} for axis in grid.axes[:2]]
        self.first, self.second, self.a, self.b = _bracketing_rates(u, w, self.index[:2], self._steps, self.offsets)
        self.position = -np.ones(grid.size, dtype=np.int64)
        self.position[active] = np.arange(active.size)
        self.labels = list(region_masks)
        self.region_of = -np.ones(grid.size, dtype=np.int64)
        for r, label in enumerate(self.labels):
            self.region_of[np.asarray(region_masks[label]).ravel()] = r
        self.callables = [region_callables.get(label) for label in self.labels]

    def offset(self, d: int, cells: Any = slice(None)) -> tuple[FloatArray, FloatArray]:
        """Displacement (E_x, E_y) of the jump with offset d from ``cells`` (centres continued beyond the grid)."""
        p, q = self.offsets[d]
        return self._steps[0][p][self.index[0][cells]], self._steps[1][q][self.index[1][cells]]

    def rate(self, d: int) -> FloatArray:
        """Rate of the jump with offset d from every active cell (0 where it does not bracket V)."""
        return np.where(self.first == d, self.a, 0.0) + np.where(self.second == d, self.b, 0.0)

    def _face_exit(self, cells: IntArray, d: int, point: list[FloatArray], dx: FloatArray,
                   dy: FloatArray) -> tuple[FloatArray, IntArray, list[Any]]:
        """Fraction of each jump before it leaves the grid through a face (inf if it does not), and that face."""
        p, q = self.offsets[d]
        axes = self.grid.axes
        lam_face = np.full(cells.size, np.inf)
        face_sink = np.full(cells.size, -1)
        face_labels: list[Any] = []
        for axis, (target, low, high, step) in enumerate(
                ((self.index[0][cells] + p, axes[0].faces[0], axes[0].faces[-1], dx),
                 (self.index[1][cells] + q, axes[1].faces[0], axes[1].faces[-1], dy))):
            for side, beyond, wall in ((0, target < 0, low), (1, target >= self.shape[axis], high)):
                sel = beyond & (step != 0.0)
                if not sel.any():
                    continue
                frac = (wall - point[axis][sel]) / step[sel]
                closer = frac < lam_face[sel]
                idx = np.flatnonzero(sel)[closer]
                lam_face[idx] = frac[closer]
                face_labels.append(self.boundaries[axis][side])
                face_sink[idx] = len(face_labels) - 1
        return lam_face, face_sink, face_labels

    def _region_entry(self, cells: IntArray, point: list[FloatArray], dx: FloatArray, dy: FloatArray,
                      lam_face: FloatArray) -> tuple[IntArray, FloatArray]:
        """The first callable region met along each jump before any face (sampled, then bisected), and where."""
        lam_region = np.full(cells.size, np.inf)
        region_hit = np.full(cells.size, -1)
        for f in _SAMPLES:
            pending = region_hit < 0
            if not pending.any():
                break
            probe = list(point)
            probe[0] = point[0] + f * dx
            probe[1] = point[1] + f * dy
            for r, region in enumerate(self.callables):
                if region is None:
                    continue
                hit = pending & (f < lam_face) & np.broadcast_to(region(*probe), (cells.size,)).astype(bool)
                region_hit[hit] = r
                lam_region[hit] = f
                pending &= ~hit
        bisect = np.flatnonzero(region_hit >= 0)
        if bisect.size:
            step = [np.zeros(bisect.size) for _ in point]
            step[0], step[1] = dx[bisect], dy[bisect]
            lam_region[bisect] = entry_fraction(
                self.callables, region_hit[bisect], [c[bisect] for c in point], step,
                np.maximum(lam_region[bisect] - (_SAMPLES[1] - _SAMPLES[0]), 0.0), lam_region[bisect])
        return region_hit, lam_region

    def _corner(self, cells: IntArray, d: int, dest: IntArray, inside: NDArray[np.bool_], to_region: NDArray[np.bool_],
                masked: NDArray[np.bool_]) -> tuple[IntArray, NDArray[np.bool_], NDArray[np.bool_]]:
        """A diagonal jump through the corner shared by two blocked (or two absorbing) side cells.

        Returns the destinations (the first side cell where both are absorbing), the
        updated ``masked`` and the jumps blocked by the corner of a wall.
        """
        p, q = self.offsets[d]
        if abs(p) != 1 or abs(q) != 1:  # only a unit diagonal passes between two side cells
            return dest, masked, np.zeros(cells.size, dtype=bool)
        side_a = _flat_neighbour(self.shape, self.index, cells, p, 0)
        side_b = _flat_neighbour(self.shape, self.index, cells, 0, q)
        thin = ~to_region & ~masked & inside & (side_a >= 0) & (side_b >= 0)
        region_of, position = self.region_of, self.position
        both_region = thin & (region_of[np.maximum(side_a, 0)] >= 0) & (region_of[np.maximum(side_b, 0)] >= 0)
        dest = np.where(both_region, side_a, dest)
        wall = thin & ~both_region & (position[np.maximum(side_a, 0)] < 0) & (position[np.maximum(side_b, 0)] < 0)
        return dest, masked | both_region, wall

    def emit(self, store: TripletStore, d: int, cells: IntArray, rate: FloatArray) -> NDArray[np.bool_]:
        """Add the jumps of offset d from ``cells`` at ``rate`` to the store; returns which were blocked."""
        p, q = self.offsets[d]
        point = [c[cells] for c in self.coords]
        dx, dy = self.offset(d, cells)
        lam_face, face_sink, face_labels = self._face_exit(cells, d, point, dx, dy)
        dest = _flat_neighbour(self.shape, self.index, cells, p, q)
        inside = dest >= 0
        region_hit, lam_region = self._region_entry(cells, point, dx, dy, lam_face)
        region_of, position = self.region_of, self.position
        to_region = region_hit >= 0
        masked = ~to_region & inside & (region_of[np.maximum(dest, 0)] >= 0)
        leaves = ~to_region & ~inside
        dest, masked, wall = self._corner(cells, d, dest, inside, to_region, masked)
        blocked = ~to_region & inside & ~masked & ((position[np.maximum(dest, 0)] < 0) | wall)
        moving = ~to_region & inside & ~masked & ~blocked
        blocked |= leaves & ~np.isin(face_sink, [j for j, c in enumerate(face_labels) if isinstance(c, Absorbing)])
        src = self.active[cells]  # flat grid indices of the jumping cells
        store.add(dest[moving], src[moving], rate[moving])
        out_rate = np.zeros(cells.size)
        for r, label in enumerate(self.labels):
            sel = (to_region & (region_hit == r)) | (masked & (region_of[np.maximum(dest, 0)] == r))
            if sel.any():
                out_rate[sel] = rate[sel] / np.where(to_region[sel], lam_region[sel], 1.0)
                np.add.at(store.sink(label), src[sel], out_rate[sel])
        for j, cond in enumerate(face_labels):
            sel = leaves & (face_sink == j)
            if sel.any() and isinstance(cond, Absorbing):
                out_rate[sel] = rate[sel] / np.maximum(lam_face[sel], 1e-3)
                np.add.at(store.sink(cond.sink), src[sel], out_rate[sel])
        # the diagonal loses everything that left (moved or absorbed); blocked jumps never happen
        store.add(src, src, -(np.where(moving, rate, 0.0) + out_rate))
        return blocked


def add_lattice_jumps(
    store: TripletStore, grid: Any, model: Any, boundaries: tuple[Any, ...], *, active: IntArray,
    region_masks: Mapping[str, NDArray], region_callables: Mapping[str, Callable[..., Any]], reach: int = 1,
) -> None:
    """Add the plane-transport jumps of the active cells, and their sink rates, to the store.

    Parameters
    ----------
    store : TripletStore
        The generator's triplets on the full grid (flat C-order indices).
    grid : Grid
        The grid; axes 0 and 1 span the plane (checked by :func:`check_lattice_plane`).
    model : DriftDiffusionModel
        Its drift components 0 and 1 at the cell centres are transported; D must vanish on the plane.
    boundaries : tuple
        Resolved (lower, upper) conditions per axis (Absorbing or Reflecting on axes 0 and 1).
    active : ndarray of int
        Flat indices of the active cells.
    region_masks, region_callables : mapping
        Absorbing regions by sink label: every region's cell mask, and the callables of those given as functions.
        Cells that are neither active nor in a region are inactive: jumps into them are blocked.
    reach : int
        Longest offset component (:func:`lattice_offsets`); 1 is the eight nearest neighbours.

    Each column of the added jumps sums to minus its added sink rates.  Diagonal
    jumps go first: a blocked diagonal (a wall, a reflecting face) slides
    along the wall instead, as its two axis components at the same rate (their
    sum is the diagonal's drift); a component that is blocked too is the
    wall's normal reaction and is dropped.

    Raises
    ------
    ParameterError
        ``reach`` > 1 with a jump into an inactive cell: long jumps have no sliding rule.
    """
    jumps = _LatticeJumps(grid, model, boundaries, active, region_masks, region_callables, reach)
    offsets = jumps.offsets
    if reach > 1:
        for d in range(len(offsets)):
            rate = jumps.rate(d)
            cells = np.flatnonzero(rate > 0.0)
            if cells.size and jumps.emit(store, d, cells, rate[cells]).any():
                raise ParameterError("lattice_reach", reach, "1 on a plane with walls (inactive cells)",
                                     "long jumps skip cells and have no sliding rule; use lattice_reach=1")
        return
    extra: dict[int, list[tuple[IntArray, FloatArray]]] = {d: [] for d in range(len(offsets))}
    axis_of = {(int(p), int(q)): d for d, (p, q) in enumerate(offsets)}
    for d, (p, q) in enumerate(offsets):
        if p == 0 or q == 0:
            continue
        rate = jumps.rate(d)
        cells = np.flatnonzero(rate > 0.0)
        if cells.size == 0:
            continue
        blocked = jumps.emit(store, d, cells, rate[cells])
        for component in ((int(p), 0), (0, int(q))):
            extra[axis_of[component]].append((cells[blocked], rate[cells][blocked]))
    for d, (p, q) in enumerate(offsets):
        if p != 0 and q != 0:
            continue
        rate = jumps.rate(d)
        for cells_x, rate_x in extra[d]:
            np.add.at(rate, cells_x, rate_x)
        cells = np.flatnonzero(rate > 0.0)
        if cells.size:
            jumps.emit(store, d, cells, rate[cells])
