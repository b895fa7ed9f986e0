r"""Backward (adjoint) solvers: MFPT field, higher moments, splitting probabilities.

With the generator Q (columns sum to minus the sink rates), the backward
Kolmogorov operator on functions of the start cell is Q^T, and

.. math::

    Q^T T_1 = -\mathbf 1,\qquad Q^T T_n = -n\,T_{n-1},\qquad Q^T \pi_k = -s_k,

give the raw moments <tau^n | start c> and the probability pi_k of ending in
sink k.  All of them reuse one factorisation of Q.  For a start distribution
P0 the mean is P0 . T_1 = 1^T (-Q)^{-1} P0 = integral of S(t) dt, which is the
forward solver's survival integral (the duality tested in the suite).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fpe.engine.assembly import Generator
from fpe.engine.boundary import Reflecting
from fpe.engine.checks import require_choice, require_positive_int
from fpe.engine.errors import ParameterError
from fpe.engine.kinetic_solver import kinetic_layout
from fpe.engine.linalg import SOLVER_METHODS, make_solver, single_threaded_blas
from fpe.engine.results import MFPTResult, make_provenance

__all__ = [
    "first_passage_moments",
    "mean_first_passage_time",
    "occupation_density",
    "resolve_initial",
    "splitting_probabilities",
]

FloatArray = NDArray[np.float64]


#: Above this many cells a generator coupling three axes is not factorised by SuperLU under
#: ``method="auto"``: its fill grows like n^(4/3) there (measured: photon nudging (x, y, phi)
#: 64^2 x 64 = 2.6e5 cells took > 5 min with SuperLU, AMG-BiCGSTAB seconds).
DIRECT_LIMIT_3D = 50_000

#: On (plane, plane, periodic angle) grids the transport-sweep solver takes over from SuperLU
#: already above this many cells (measured, photon nudging x,y,phi, one adjoint solve:
#: 1.0e4 cells 3.4 s vs 6.7 s, 3.1e4 cells 6.0 s vs 58.9 s, benchmarks/bench_kinetic.py).
KINETIC_LIMIT = 10_000


def _has_angle_axis(generator: Generator) -> bool:
    """(plane, plane, periodic angle): two bounded axes then a periodic one, each with more than one cell.

    This is the layout the kinetic solver's coarse modes (1, cos k phi, sin k phi of the last axis) are built
    for; other 3-axis grids with a periodic axis can still ask for ``method="kinetic"`` explicitly.
    """
    axes = generator.grid.axes
    return (len(axes) == 3 and all(axis.n > 1 for axis in axes) and axes[2].periodic
            and not axes[0].periodic and not axes[1].periodic)


def solver_method(generator: Generator, method: str) -> str:
    """``method`` with ``"auto"`` resolved for this generator.

    A generator on three axes, one a periodic angle, goes to the transport-sweep
    Krylov solver (``"kinetic"``) above :data:`KINETIC_LIMIT` cells; other 3-axis
    generators go to AMG above :data:`DIRECT_LIMIT_3D`; smaller and 1-2 axis
    problems keep the rule of :func:`fpe.engine.linalg.make_solver` (SuperLU up to 4e5 cells).
    """
    if method == "auto" and _has_angle_axis(generator) and generator.size > KINETIC_LIMIT:
        return "kinetic"
    if method == "auto" and sum(n > 1 for n in generator.grid.shape) >= 3 and generator.size > DIRECT_LIMIT_3D:
        return "amg"
    return method


def generator_solver(generator: Generator, method: str, rtol: float, **options: Any) -> Any:
    """The linear solver of :func:`fpe.engine.linalg.make_solver` for ``generator.matrix`` (``"auto"`` resolved)."""
    method = solver_method(generator, require_choice("method", method, SOLVER_METHODS))
    if method == "kinetic":
        layout_options = {k: options.pop(k) for k in ("coarse_cells", "angular_modes") if k in options}
        options["layout"] = kinetic_layout(generator, **layout_options)
    return make_solver(generator.matrix, method=method, rtol=rtol, **options)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far in MB (NaN where the platform does not report it)."""
    try:
        import resource
    except ImportError:  # not on Windows
        return float("nan")
    import sys

    # ru_maxrss is in kB on Linux and in bytes on macOS.
    scale = 1.0 / 1024**2 if sys.platform == "darwin" else 1.0 / 1024
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale)


def resolve_initial(generator: Generator, initial: Any) -> FloatArray:
    """Start probabilities from an array or a coordinate mapping such as ``{"x": 0.0}``."""
    if initial is None:
        raise ParameterError("initial", None, "cell probabilities or a coordinate mapping",
                             "e.g. initial={'x': 0.0} for x = 0 with the other axes uniform")
    if isinstance(initial, Mapping):
        return generator.initial_distribution(dict(initial))
    return generator.as_initial(initial)


def _reflecting_layer_cells(generator: Generator) -> dict[str, NDArray[np.bool_]]:
    """Active-cell masks of the first cell layer along each reflecting side of a bounded axis."""
    grid = generator.grid
    layers: dict[str, NDArray[np.bool_]] = {}
    for k, (axis, sides) in enumerate(zip(grid.axes, generator.boundaries, strict=True)):
        if axis.periodic:
            continue
        for side, cond in zip(("lower", "upper"), sides, strict=True):
            if isinstance(cond, Reflecting):
                mask = np.zeros(grid.shape, dtype=bool)
                index = [slice(None)] * grid.ndim
                index[k] = 0 if side == "lower" else axis.n - 1
                mask[tuple(index)] = True
                layers[f"{axis.name}.{side}"] = mask.ravel()[generator.active]
    return layers


def _moment_fields(solver: Any, n: int, moments: int) -> list[FloatArray]:
    """T_k(x) = E_x[tau^k], k = 1..moments, from the recursion Q^T T_k = -k T_{k-1}, T_0 = 1."""
    fields_: list[FloatArray] = []
    previous = np.ones(n)
    for order in range(1, moments + 1):
        t_n = solver.solve(-order * previous, transpose=True)
        fields_.append(t_n)
        previous = t_n
    return fields_


#: A complemented splitting probability below max(this, 1e4 rtol) (from the start distribution) is
#: solved for instead: 1 - sum(others) carries their absolute error, about cond(Q) rtol each, which
#: would swamp a rare sink's probability.
COMPLEMENT_FLOOR = 1e-3

#: The complement needs Q^T 1 = -sum_k s_k (probability conserved up to the labelled sinks); it is used
#: only when the generator's column sums plus sink rates vanish to this (relative to the diagonal).
COMPLEMENT_CONSERVATION_TOL = 1e-12


def _splitting_fields(generator: Generator, solver: Any, p0: FloatArray,
                      rtol: float) -> tuple[dict[str, FloatArray], str | None]:
    """Splitting probabilities pi_k(x) of every sink (Q^T pi_k = -s_k) and the complemented sink, if any."""
    if len(generator.sinks) == 1:
        # With one sink, pi = 1 solves Q^T pi = -s exactly (the column sums of Q are -s),
        # so no solve is needed.
        return {label: np.ones(generator.size) for label in generator.sinks}, None
    if solver.kind == "direct" or generator.column_sum_residual() > COMPLEMENT_CONSERVATION_TOL:
        # Every field solved: cheap from a factorisation, and needed where probability leaks
        # other than into the labelled sinks (the sum-to-one check then reports the leak).
        return {label: solver.solve(-rates, transpose=True) for label, rates in generator.sinks.items()}, None
    # An iterative solve costs a whole Krylov run: the last field follows from the others by
    # linearity, Q^T (1 - sum_k pi_k) = -sum_all s + sum_k s_k = -s_last, so one solve fewer.
    *solved, last = generator.sinks
    fields_ = {label: solver.solve(-generator.sinks[label], transpose=True) for label in solved}
    fields_[last] = 1.0 - np.sum(list(fields_.values()), axis=0)
    if float(p0 @ fields_[last]) >= max(COMPLEMENT_FLOOR, 1e4 * rtol):
        return fields_, last
    fields_[last] = solver.solve(-generator.sinks[last], transpose=True)
    return fields_, None


def _wall_layer_diagnostics(generator: Generator, solver: Any, p0: FloatArray, mean: float) -> dict[str, Any]:
    """Expected time spent in the first cell layer of each reflecting wall, from Q G = -P0."""
    layers = _reflecting_layer_cells(generator)
    if not layers and solver.kind == "iterative":
        # No reflecting wall to report on: skip the extra Krylov solve (a direct
        # solver reuses its factorisation, so it still gives occupation_total).
        return {"wall_layer_time": {}, "wall_layer_fraction": {}}
    occupation = solver.solve(-p0, transpose=False)
    return {
        "wall_layer_time": {name: float(occupation[m].sum()) for name, m in layers.items()},
        "wall_layer_fraction": {name: float(occupation[m].sum() / mean) if mean > 0 else float("nan")
                                for name, m in layers.items()},
        "occupation_total": float(occupation.sum()),
    }


@single_threaded_blas
def mean_first_passage_time(
    generator: Generator,
    initial: Any,
    *,
    moments: int = 3,
    method: str = "auto",
    rtol: float = 1e-10,
    wall_diagnostics: bool = True,
    **solver_options: Any,
) -> MFPTResult:
    """MFPT, raw moments and splitting probabilities from one factorisation of Q.

    Parameters
    ----------
    generator : Generator
        Assembled generator with at least one sink.
    initial : array_like or mapping
        Start cell probabilities (active cells or full grid) or coordinates,
        e.g. ``{"x": 0.0}`` (axes not given are uniform).
    moments : int
        Number of raw moments <tau^n>, n = 1..moments (>= 1).
    method : {"auto", "direct", "iterative", "gmres", "bicgstab", "amg", "kinetic"}
        Linear solver; ``"auto"`` is the transport-sweep GMRES ``"kinetic"``
        (:mod:`fpe.engine.kinetic_solver`) on (plane, plane, periodic angle) grids above
        1e4 cells, otherwise SuperLU up to 4e5 cells (5e4 when three axes are
        coupled) and AMG-preconditioned BiCGSTAB above;
        ``"iterative"``/``"gmres"``/``"bicgstab"`` use an ILU preconditioner.
    rtol : float
        Required relative residual of every solve (checked; ConvergenceError otherwise).
    wall_diagnostics : bool
        Also solve Q G = -P0 for the occupation density and report the expected
        time spent in the first cell layer of each reflecting wall (with an
        iterative solver and no reflecting wall this solve is skipped).
    **solver_options
        Passed to the solver: :class:`~fpe.engine.linalg.IterativeSolver` (drop_tol, fill_factor,
        maxiter, restart), :class:`~fpe.engine.kinetic_solver.KineticSolver` (restart, maxiter,
        backend) and :func:`~fpe.engine.kinetic_solver.kinetic_layout` (coarse_cells, angular_modes).

    Returns
    -------
    MFPTResult
        With several sinks and an iterative solver, the last sink's splitting field is
        1 minus the others' (exact by linearity; ``diagnostics["splitting_complement"]``
        names it), which saves one Krylov solve; the sum-to-one check is then
        satisfied by construction and each solve's residual check is what guards it.
        Its field can be slightly negative (about cond(Q) rtol) where the probability is ~0.
        It is solved for instead if that probability is below max(``COMPLEMENT_FLOOR``,
        1e4 rtol) = max(1e-3, 1e4 rtol), or if the generator does not conserve probability
        up to its sinks (``COMPLEMENT_CONSERVATION_TOL``).
    """
    start = time.perf_counter()
    moments = require_positive_int("moments", moments)
    if not generator.sinks:
        raise ParameterError("generator", "no sinks", "a generator with an absorbing boundary or region",
                             "the mean first-passage time is infinite without a sink")
    p0 = resolve_initial(generator, initial)
    solver = generator_solver(generator, method, rtol, **solver_options)
    fields_ = _moment_fields(solver, generator.size, moments)
    values = tuple(float(p0 @ f) for f in fields_)
    split_fields, complement = _splitting_fields(generator, solver, p0, rtol)
    splitting = {label: float(p0 @ f) for label, f in split_fields.items()}
    diagnostics: dict[str, Any] = dict(solver.info())
    # The sink whose splitting field is 1 - (the others) rather than its own solve (iterative solvers).
    diagnostics["splitting_complement"] = complement
    if wall_diagnostics:
        diagnostics.update(_wall_layer_diagnostics(generator, solver, p0, values[0]))
    diagnostics["wall_seconds"] = time.perf_counter() - start
    diagnostics["assembly_seconds"] = generator.assembly_seconds
    diagnostics["peak_rss_mb"] = peak_rss_mb()
    mean = values[0]
    variance = values[1] - mean**2 if moments >= 2 else float("nan")
    total_split = sum(splitting.values())
    status, message = 0, "converged"
    if abs(total_split - 1.0) > 1e-6:
        status, message = 1, f"splitting probabilities sum to {total_split:.8f}, not 1"
    provenance = make_provenance(generator, {"backward": solver.kind, "rtol": rtol, "moments": moments})
    return MFPTResult(
        mfpt=mean,
        field=generator.expand(fields_[0]),
        moments=values,
        moment_fields=np.stack([generator.expand(f) for f in fields_]),
        variance=float(variance),
        std=float(np.sqrt(variance)) if variance >= 0 else float("nan"),
        splitting=splitting,
        splitting_fields={k: generator.expand(v) for k, v in split_fields.items()},
        residual=solver.max_residual,
        solver=solver.kind,
        status=status,
        message=message,
        diagnostics=diagnostics,
        provenance=provenance,
    )


def first_passage_moments(generator: Generator, initial: Any, *, order: int = 3, **options: Any) -> tuple[float, ...]:
    """Raw moments <tau^n>, n = 1..order, from the start distribution (see :func:`mean_first_passage_time`)."""
    return mean_first_passage_time(generator, initial, moments=order, wall_diagnostics=False, **options).moments


def splitting_probabilities(generator: Generator, initial: Any, **options: Any) -> dict[str, float]:
    """Probability of ending in each sink from the start distribution."""
    return mean_first_passage_time(generator, initial, moments=1, wall_diagnostics=False, **options).splitting


def occupation_density(generator: Generator, initial: Any, *, method: str = "auto", rtol: float = 1e-10) -> FloatArray:
    """Expected time spent in each cell before absorption, G = -Q^{-1} P0 (grid shape; NaN in absorbing regions)."""
    p0 = resolve_initial(generator, initial)
    solver = generator_solver(generator, method, rtol)
    return generator.expand(solver.solve(-p0))
