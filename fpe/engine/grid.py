"""Tensor-product finite-volume grids with per-axis measures.

A :class:`Grid` is an immutable product of 1--3 :class:`Axis` objects.  Each
axis is bounded or periodic, has arbitrary increasing cell edges (uniform or
stretched) and carries its *measure* m(q) -- the Jacobian that turns the
coordinate volume dq into physical volume, e.g. m(rho) = rho for a polar
radius.  The finite-volume generator itself is written for densities per unit
coordinate volume (the Ito Fokker--Planck equation in the coordinates q, see
:mod:`fpe.engine.assembly`); the measure enters where a *physical* density is meant:
uniform start distributions, conversion of cell probabilities to densities and
measure-weighted cell volumes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.checks import require_choice, require_positive, require_positive_int, require_real
from fpe.engine.errors import GridError, ParameterError

__all__ = ["MEASURES", "Axis", "Grid", "nodal_axis", "stretched_axis", "uniform_axis"]

FloatArray = NDArray[np.float64]
Measure = Callable[[FloatArray], FloatArray]

# Three-point Gauss--Legendre nodes/weights on [0, 1]: exact for measures that
# are polynomials of degree <= 5 on each cell (rho, sin-free u = cos(theta), ...).
_GL_NODES = 0.5 + 0.5 * np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_WEIGHTS = np.array([5.0, 8.0, 5.0]) / 18.0


def _uniform_measure(q: FloatArray) -> FloatArray:
    return np.ones_like(q)


def _radial_measure(q: FloatArray) -> FloatArray:
    return np.asarray(q, dtype=float)


MEASURES: dict[str, Measure] = {"uniform": _uniform_measure, "radial": _radial_measure}


@dataclass(frozen=True, eq=False)
class Axis:
    """One coordinate axis of a finite-volume grid.

    Parameters
    ----------
    name : str
        Coordinate name used by models and boundaries (e.g. ``"x"``, ``"phi"``).
    edges : array_like, shape (n + 1,)
        Strictly increasing cell edges.  For a periodic axis the last edge is
        identified with the first (period = edges[-1] - edges[0]).
    periodic : bool
        Whether the axis wraps around.
    measure : str or callable
        ``"uniform"`` (m = 1), ``"radial"`` (m = q, requires q >= 0) or a
        vectorised callable m(q) >= 0.
    nodes : array_like, shape (n,), optional
        Periodic axes only: the point of each cell where the model is evaluated and
        between which gradients are taken (default: the midpoints).  Each must lie
        strictly inside its cell.  A cell-vertex layout, e.g. headings at given angles
        with edges halfway between them (:func:`nodal_axis`): the two-point
        diffusion rates D / (w_i (q_{i+1} - q_i)) then move the node values with
        the exact first two moments, zero mean and 2 D variance per unit time.
    """

    name: str
    edges: FloatArray
    periodic: bool = False
    measure: str | Measure = "uniform"
    nodes: FloatArray | None = None
    _measure_fn: Measure = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise GridError("axis name", self.name, "a Python identifier such as 'x' or 'phi'")
        try:
            edges = np.array(self.edges, dtype=float)
        except (TypeError, ValueError):
            raise GridError(f"{self.name}.edges", self.edges, "a 1-D array of floats") from None
        if edges.ndim != 1 or edges.size < 2:
            raise GridError(f"{self.name}.edges", self.edges, "at least 2 edges (1 cell)",
                            "an empty axis has no cells")
        if not np.all(np.isfinite(edges)):
            raise GridError(f"{self.name}.edges", self.edges, "finite values")
        if np.any(np.diff(edges) <= 0.0):
            raise GridError(f"{self.name}.edges", self.edges, "strictly increasing values")
        if self.periodic and edges.size - 1 < 3:
            raise GridError(f"{self.name}.n", edges.size - 1, ">= 3 cells on a periodic axis")
        if isinstance(self.measure, str):
            require_choice(f"{self.name}.measure", self.measure, tuple(MEASURES), error=GridError)
            fn = MEASURES[self.measure]
        elif callable(self.measure):
            fn = self.measure
        else:
            raise GridError(f"{self.name}.measure", self.measure, "'uniform', 'radial' or a callable")
        weights = np.asarray(fn(self._quadrature_points(edges)), dtype=float)
        if weights.shape != (edges.size - 1, 3) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise GridError(f"{self.name}.measure", self.measure,
                            "a vectorised function, finite and >= 0 on the axis",
                            "a radial measure needs edges >= 0")
        edges.setflags(write=False)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "_measure_fn", fn)
        if self.nodes is not None:
            if not self.periodic:
                # The wall fluxes and the jumps beyond the grid measure from the midpoints.
                raise GridError(f"{self.name}.nodes", "given", "nodes on a periodic axis only",
                                "a bounded axis keeps its cell midpoints")
            try:
                nodes = np.array(self.nodes, dtype=float)
            except (TypeError, ValueError):
                raise GridError(f"{self.name}.nodes", self.nodes, "a 1-D array of floats") from None
            if nodes.shape != (edges.size - 1,) or not np.all((nodes > edges[:-1]) & (nodes < edges[1:])):
                raise GridError(f"{self.name}.nodes", self.nodes, "one point strictly inside each cell",
                                f"{edges.size - 1} cells between the edges {edges[0]:g} ... {edges[-1]:g}")
            nodes.setflags(write=False)
            object.__setattr__(self, "nodes", nodes)

    @staticmethod
    def _quadrature_points(edges: FloatArray) -> FloatArray:
        widths = np.diff(edges)
        return edges[:-1, None] + widths[:, None] * _GL_NODES[None, :]

    @property
    def n(self) -> int:
        """Number of cells."""
        return self.edges.size - 1

    @property
    def lower(self) -> float:
        """Lower end of the axis."""
        return float(self.edges[0])

    @property
    def upper(self) -> float:
        """Upper end of the axis."""
        return float(self.edges[-1])

    @property
    def length(self) -> float:
        """Axis length (the period for a periodic axis)."""
        return self.upper - self.lower

    @property
    def widths(self) -> FloatArray:
        """Cell widths, shape (n,)."""
        return np.diff(self.edges)

    @property
    def centers(self) -> FloatArray:
        """Cell centres, shape (n,): the ``nodes`` if given, else the midpoints."""
        if self.nodes is not None:
            return self.nodes
        return 0.5 * (self.edges[:-1] + self.edges[1:])

    @property
    def faces(self) -> FloatArray:
        """Positions of the faces carried by the generator: all edges if bounded, n edges if periodic."""
        return self.edges[:-1] if self.periodic else self.edges

    def measure_at(self, q: Any) -> FloatArray:
        """The measure m(q) evaluated at ``q``."""
        return np.asarray(self._measure_fn(np.asarray(q, dtype=float)), dtype=float)

    @property
    def measure_widths(self) -> FloatArray:
        """Measure-weighted cell widths: integral of m(q) dq over each cell, shape (n,)."""
        points = self._quadrature_points(self.edges)
        return self.widths * (self._measure_fn(points) @ _GL_WEIGHTS)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for provenance records."""
        widths = self.widths
        measure = self.measure if isinstance(self.measure, str) else getattr(self.measure, "__name__", "custom")
        return {
            "name": self.name, "n": self.n, "lower": self.lower, "upper": self.upper,
            "periodic": self.periodic, "measure": measure,
            "min_width": float(widths.min()), "max_width": float(widths.max()),
            "nodes": "midpoints" if self.nodes is None else [float(q) for q in self.nodes],
        }


def uniform_axis(
    name: str, lower: float, upper: float, n: int, *, periodic: bool = False,
    measure: str | Measure = "uniform",
) -> Axis:
    """An axis of ``n`` equal cells on ``[lower, upper]``."""
    lower = require_real(f"{name}.lower", lower, error=GridError)
    upper = require_real(f"{name}.upper", upper, error=GridError)
    n = require_positive_int(f"{name}.n", n, error=GridError)
    if upper <= lower:
        raise GridError(f"{name}.upper", upper, f"> lower = {lower}")
    return Axis(name, np.linspace(lower, upper, n + 1), periodic=periodic, measure=measure)


def nodal_axis(name: str, nodes: Any, *, period: float, measure: str | Measure = "uniform") -> Axis:
    """A periodic axis whose cells are centred on given ``nodes``: edges halfway between neighbours.

    Parameters
    ----------
    nodes : array_like, shape (n,)
        Strictly increasing points within one period (n >= 3), e.g. headings in radians.
    period : float
        The period (2 pi for an angle); the last node must lie below ``nodes[0] + period``.
    """
    period = require_positive(f"{name}.period", period, error=GridError)
    q = np.asarray(nodes, dtype=float)
    if q.ndim != 1 or q.size < 3 or not np.all(np.isfinite(q)) or np.any(np.diff(q) <= 0.0) \
            or q[-1] - q[0] >= period:
        raise GridError(f"{name}.nodes", nodes,
                        f"at least 3 finite, strictly increasing points within one period {period:g}")
    upper = 0.5 * (q + np.append(q[1:], q[0] + period))
    edges = np.concatenate([[upper[-1] - period], upper])
    return Axis(name, edges, periodic=True, measure=measure, nodes=q)


def stretched_axis(
    name: str, lower: float, upper: float, n: int, *, refine: str = "upper",
    ratio: float = 4.0, measure: str | Measure = "uniform",
) -> Axis:
    """An axis whose cells shrink smoothly towards one or both ends.

    The edges are q(s) = lower + (upper - lower) g(s) for uniform s in [0, 1]
    with a tanh map g, tuned so that the largest cell is about ``ratio`` times
    the smallest one.  Use it to resolve the boundary layer at an absorbing
    boundary.

    Parameters
    ----------
    refine : {"upper", "lower", "both"}
        Where the small cells go.
    ratio : float
        Approximate ratio of the largest to the smallest cell, >= 1.
    """
    base = uniform_axis(name, lower, upper, n)
    require_choice("refine", refine, ("upper", "lower", "both"), error=GridError)
    ratio = require_positive("ratio", ratio, error=GridError)
    if ratio < 1.0:
        raise GridError("ratio", ratio, ">= 1")
    if np.sqrt(ratio) == 1.0:  # ratio within an ulp of 1: k = arccosh(1) = 0 would give 0/0
        return Axis(name, base.edges, measure=measure)
    # For g(s) = 1 + tanh(k (s - 1))/tanh(k) the width ratio between s = 0 and
    # s = 1 is cosh(k)^2; invert it.
    k = float(np.arccosh(np.sqrt(ratio)))
    s = np.linspace(0.0, 1.0, n + 1)
    # g' is largest where tanh's argument is 0, so that end gets the *large* cells.
    if refine == "lower":
        g = 1.0 + np.tanh(k * (s - 1.0)) / np.tanh(k)
    elif refine == "upper":
        g = np.tanh(k * s) / np.tanh(k)
    else:
        g = 0.5 + 0.5 * np.tanh(k * (2.0 * s - 1.0)) / np.tanh(k)
    g[0], g[-1] = 0.0, 1.0
    return Axis(name, lower + (upper - lower) * g, measure=measure)


@dataclass(frozen=True, eq=False)
class Grid:
    """Tensor product of 1--3 axes; cells are numbered in C (row-major) order.

    Parameters
    ----------
    axes : sequence of Axis
        The axes, in the order the model's coordinates are given.
    """

    axes: tuple[Axis, ...]

    def __post_init__(self) -> None:
        axes = tuple(self.axes)
        if not 1 <= len(axes) <= 3:
            raise GridError("axes", len(axes), "1 to 3 axes")
        if not all(isinstance(a, Axis) for a in axes):
            raise GridError("axes", axes, "a sequence of fpe.Axis objects")
        names = [a.name for a in axes]
        if len(set(names)) != len(names):
            raise GridError("axes", names, "distinct axis names")
        object.__setattr__(self, "axes", axes)

    @property
    def names(self) -> tuple[str, ...]:
        """Axis names in order."""
        return tuple(a.name for a in self.axes)

    @property
    def ndim(self) -> int:
        """Number of axes."""
        return len(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis."""
        return tuple(a.n for a in self.axes)

    @property
    def size(self) -> int:
        """Total number of cells."""
        return int(np.prod(self.shape))

    def axis(self, name: str) -> Axis:
        """The axis called ``name``."""
        require_choice("axis", name, self.names, error=GridError)
        return self.axes[self.names.index(name)]

    def index_of(self, name: str) -> int:
        """Position of axis ``name``."""
        require_choice("axis", name, self.names, error=GridError)
        return self.names.index(name)

    def _broadcast(self, per_axis: Sequence[FloatArray]) -> tuple[FloatArray, ...]:
        out = []
        for k, values in enumerate(per_axis):
            shape = [1] * self.ndim
            shape[k] = values.size
            out.append(values.reshape(shape))
        return tuple(out)

    def center_coordinates(self) -> tuple[FloatArray, ...]:
        """Cell-centre coordinates as broadcastable arrays (one per axis)."""
        return self._broadcast([a.centers for a in self.axes])

    def face_coordinates(self, k: int) -> tuple[FloatArray, ...]:
        """Coordinates of the faces normal to axis ``k`` (other axes at centres)."""
        per_axis = [a.centers for a in self.axes]
        per_axis[k] = self.axes[k].faces
        return self._broadcast(per_axis)

    @property
    def coordinate_volumes(self) -> FloatArray:
        """Coordinate volumes prod(widths) of the cells, flattened, shape (size,)."""
        vol = np.ones(())
        for w in self._broadcast([a.widths for a in self.axes]):
            vol = vol * w
        return np.broadcast_to(vol, self.shape).ravel().copy()

    @property
    def cell_volumes(self) -> FloatArray:
        """Measure-weighted (physical) cell volumes, flattened, shape (size,)."""
        vol = np.ones(())
        for w in self._broadcast([a.measure_widths for a in self.axes]):
            vol = vol * w
        return np.broadcast_to(vol, self.shape).ravel().copy()

    def density(self, probabilities: Any) -> FloatArray:
        """Physical density (per measure volume) of a cell-probability vector, shaped like the grid."""
        p = np.asarray(probabilities, dtype=float).reshape(self.shape)
        return p / self.cell_volumes.reshape(self.shape)

    def _axis_weights(self, axis: Axis, spec: Any) -> FloatArray:
        if spec is None or (isinstance(spec, str) and spec == "uniform"):
            weights = axis.measure_widths.copy()
            if weights.sum() <= 0:
                raise ParameterError(axis.name, spec, "an axis with positive measure")
            return weights / weights.sum()
        if np.ndim(spec) == 1:
            weights = np.asarray(spec, dtype=float)
            if weights.shape != (axis.n,) or np.any(weights < 0) or not np.all(np.isfinite(weights)) \
                    or weights.sum() <= 0:
                raise ParameterError(axis.name, "array", f"{axis.n} finite non-negative cell weights")
            return weights / weights.sum()
        q = require_real(axis.name, spec)
        if axis.periodic:
            q = axis.lower + np.mod(q - axis.lower, axis.length)
        elif not axis.lower <= q <= axis.upper:
            raise ParameterError(axis.name, spec, f"in [{axis.lower:g}, {axis.upper:g}]",
                                 "the start must lie inside the domain")
        # Linear (cloud-in-cell) weights between the two nearest centres make
        # the start second-order accurate for smooth solutions.
        centers = axis.centers
        weights = np.zeros(axis.n)
        if axis.periodic:
            ext = np.concatenate([[centers[-1] - axis.length], centers, [centers[0] + axis.length]])
            j = int(np.clip(np.searchsorted(ext, q) - 1, 0, axis.n))
            w = (q - ext[j]) / (ext[j + 1] - ext[j])
            weights[(j - 1) % axis.n] += 1.0 - w
            weights[j % axis.n] += w
            return weights
        if q <= centers[0]:
            weights[0] = 1.0
        elif q >= centers[-1]:
            weights[-1] = 1.0
        else:
            j = int(np.searchsorted(centers, q) - 1)
            w = (q - centers[j]) / (centers[j + 1] - centers[j])
            weights[j], weights[j + 1] = 1.0 - w, w
        return weights

    def initial_distribution(self, spec: Mapping[str, Any] | None = None, /, **coords: Any) -> FloatArray:
        """Cell probabilities (summing to 1) of a product start distribution.

        Each axis is given as a number (a point: linear weights between the
        two nearest cell centres), ``None`` / ``"uniform"`` (uniform in the
        axis measure) or an array of per-cell weights.  Axes not mentioned are
        uniform.

        Examples
        --------
        >>> grid.initial_distribution(x=0.0)              # x = 0, phi uniform
        >>> grid.initial_distribution(x=0.0, phi=0.0)     # point orientation
        """
        given = dict(spec or {}, **coords)
        unknown = set(given) - set(self.names)
        if unknown:
            name = sorted(unknown)[0]
            require_choice("start coordinate", name, self.names)
        p = np.ones(())
        for w in self._broadcast([self._axis_weights(a, given.get(a.name)) for a in self.axes]):
            p = p * w
        return np.broadcast_to(p, self.shape).ravel().copy()

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for provenance records."""
        return {"shape": list(self.shape), "size": self.size, "axes": [a.describe() for a in self.axes]}
