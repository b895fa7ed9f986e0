r"""Arrival-time distributions of D = 0 transport by a conservative semi-Lagrangian split solver.

For the optical-trap reductions with D_T = 0 the first axis (x) is pure
advection whose velocity c depends only on the other axes (the orientation),

.. math::  \partial_t \psi = -c(\phi)\,\partial_x \psi + \mathcal{L}_\phi \psi ,

and first-order upwinding in x (the generator's scheme) smears the ballistic
arrival front: the CDF at the front converges only like dx^{1/2}.  This module
solves the *same* Markov model differently, by Strang splitting

.. math::  P(t + \Delta t) = e^{\Delta t Q_\phi / 2}\; X_{\Delta t}\; e^{\Delta t Q_\phi / 2} P(t),

* Q_phi: the assembled generator of the other axes (the full generator with
  the x-drift set to 0), applied exactly as a dense matrix exponential per
  x-cell block (non-negative);
* X_dt: the exact shift of every orientation column by c dt, in flux
  (remap) form: cell masses are differences of the cumulative mass M(y) of a
  piecewise-linear reconstruction with the monotonised-central limiter,
  evaluated at the faces moved back by c dt.  Any Courant number is allowed,
  probability is conserved to round-off, the limiter keeps every cell
  probability >= 0, and smooth profiles are transported to second order.
  A reflecting x-boundary keeps what would cross it in its cell (with D = 0 a
  particle pushed into a wall stays at the wall); an absorbing one sends it
  to its sink, and that outflow per step is the arrival-time histogram.

The arrival CDF is recorded at the step times; its error is O(dx^2) in smooth
parts, a fraction of a cell at the front, and O(dt^2) from the splitting.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.integrate import trapezoid

from fpe.engine.assembly import Generator, assemble_generator
from fpe.engine.backward import resolve_initial
from fpe.engine.boundary import Absorbing, Reflecting
from fpe.engine.checks import require_positive, require_positive_int
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import NonFiniteError, ParameterError
from fpe.engine.forward import output_times, step_quantiles, tail_continued_moments
from fpe.engine.results import ArrivalTimeDistribution, make_provenance

__all__ = ["split_arrival_time_distribution"]

FloatArray = NDArray[np.float64]


def _check_transport_axis(generator: Generator) -> tuple[FloatArray, float]:
    """Velocity c per column (shape (n_other,)) and the uniform cell width of axis 0; refuse other problems."""
    grid, model = generator.grid, generator.model
    axis = grid.axes[0]
    if axis.periodic or axis.measure != "uniform":
        raise ParameterError("generator", f"axis {axis.name!r}", "a bounded, uniform-measure first axis")
    widths = axis.widths
    if np.ptp(widths) > 1e-9 * widths.mean():
        raise ParameterError("generator", f"axis {axis.name!r} stretched", "uniform cells along the transport axis",
                             "build the grid with uniform_axis for the split solver")
    if generator.size != grid.size:
        raise ParameterError("generator", "absorbing regions / inactive cells", "a full tensor grid",
                             "the split solver handles absorbing boundaries of the first axis only")
    centers = grid.center_coordinates()
    diffusion = model.diffusion_entries(centers, grid.shape)
    if any(0 in key for key in diffusion):
        raise ParameterError("generator", f"diffusion along {axis.name!r}", "D = 0 along the transport axis",
                             "this model diffuses along the transport axis (translational noise D_T > 0, or an "
                             "effective diffusion such as the coarse-grained closure's); use the generator's "
                             "forward solve (fpe.arrival_time_distribution, fpe arrival --forward generator)")
    for other, sides in zip(grid.axes[1:], generator.boundaries[1:], strict=True):
        if any(isinstance(side, Absorbing) for side in sides):
            raise ParameterError("generator", f"absorbing boundary on {other.name!r}",
                                 "absorbing ends on the transport axis only",
                                 "the split solver would lose that sink's mass; use fpe.arrival_time_distribution")
    c = model.drift_component(0, centers, grid.shape).reshape(axis.n, -1)
    spread = np.abs(c - c[:1]).max(initial=0.0)
    if spread > 1e-12 * max(np.abs(c).max(initial=0.0), 1e-300):
        raise ParameterError("generator", f"drift along {axis.name!r} varies with {axis.name}",
                             f"a velocity that depends only on the other axes (spread {spread:.3g})")
    return np.ascontiguousarray(c[0]), float(widths[0])


def _other_axes_exponential(generator: Generator, dt: float) -> FloatArray:
    """exp(dt Q_phi) per x-cell block, shape (n_x, m, m) (m cells of the other axes), or (1, m, m) if equal."""
    grid, model = generator.grid, generator.model

    def drift(*q: Any) -> tuple[Any, ...]:
        values = model.drift(*q)
        return (0.0 * np.asarray(q[0]), *values[1:])

    frozen = DriftDiffusionModel(model.coordinates, drift, model.diffusion, name=model.name + "/no-x-drift",
                                 parameters=model.parameters)
    boundaries = {a.name: b for a, b in zip(grid.axes, generator.boundaries, strict=True)}
    boundaries[grid.axes[0].name] = (Reflecting(), Reflecting())
    # Always Scharfetter--Gummel: an M-matrix, so its exponential is a stochastic matrix
    # (a non-positive scheme's exponential has negative entries that clipping would not conserve).
    q = assemble_generator(grid, frozen, boundaries, scheme="sg").matrix
    n_x = grid.axes[0].n
    m = grid.size // n_x
    blocks = [q[i * m:(i + 1) * m, i * m:(i + 1) * m].toarray() for i in range(n_x)]
    if all(np.array_equal(blocks[0], b) for b in blocks[1:]):
        blocks = blocks[:1]
    # expm of an M-matrix block is entrywise >= 0; clip the round-off-level negatives.
    return np.maximum(np.stack([scipy.linalg.expm(dt * b) for b in blocks]), 0.0)


def _limited_slopes(p: FloatArray) -> FloatArray:
    """Monotonised-central slopes of cell masses along axis 0 (mass units), zero at the ends."""
    d = np.diff(p, axis=0)
    s = np.zeros_like(p)
    left, right = d[:-1], d[1:]
    same = (np.sign(left) == np.sign(right)) & (left != 0.0)
    mc = np.minimum(np.minimum(2.0 * np.abs(left), 2.0 * np.abs(right)), 0.5 * np.abs(left + right))
    s[1:-1] = np.where(same, np.sign(left) * mc, 0.0)
    return s


def _shift(p: FloatArray, shift_cells: FloatArray, lower_absorbing: bool,
           upper_absorbing: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Move every column j of cell masses p (n, m) by shift_cells[j] cells; return (p_new, out_lower, out_upper)."""
    n, m = p.shape
    slopes = _limited_slopes(p)
    cum = np.zeros((n + 1, m))
    np.cumsum(p, axis=0, out=cum[1:])
    y = np.clip(np.arange(n + 1)[:, None] - shift_cells[None, :], 0.0, float(n))
    cell = np.minimum(y.astype(np.int64), n - 1)
    xi = y - cell
    cols = np.broadcast_to(np.arange(m), (n + 1, m))
    mass = cum[cell, cols] + p[cell, cols] * xi + slopes[cell, cols] * 0.5 * xi * (xi - 1.0)
    total = cum[n]
    # mass[0] is what moved below the lower end: absorbed there, or kept in cell 0 by a wall.
    out_lower = mass[0].copy() if lower_absorbing else np.zeros(m)
    out_upper = total - mass[n] if upper_absorbing else np.zeros(m)
    if not lower_absorbing:
        mass[0] = 0.0
    if not upper_absorbing:
        mass[n] = total
    new = np.diff(mass, axis=0)
    return np.maximum(new, 0.0), out_lower, np.maximum(out_upper, 0.0)


def _rotate(p: FloatArray, half: FloatArray) -> FloatArray:
    return np.einsum("xij,xj->xi", half, p) if half.shape[0] > 1 else p @ half[0].T


def _strang_step(p: FloatArray, half: FloatArray, shift_cells: FloatArray, lower_absorbing: bool,
                 upper_absorbing: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """exp(dt Q_phi / 2), exact shift by c dt, exp(dt Q_phi / 2); returns (p, outflow_lower, outflow_upper)."""
    p, out_lower, out_upper = _shift(_rotate(p, half), shift_cells, lower_absorbing, upper_absorbing)
    return _rotate(p, half), out_lower, out_upper


def split_arrival_time_distribution(
    generator: Generator,
    initial: Any,
    *,
    dt: float | None = None,
    courant: float = 4.0,
    t_max: float = np.inf,
    survival_tol: float = 1e-6,
    max_steps: int = 2_000_000,
    t_eval: Any = None,
    n_eval: int = 400,
    quantile_levels: Sequence[float] = (0.05, 0.25, 0.5, 0.75, 0.95),
) -> ArrivalTimeDistribution:
    """Arrival-time distribution of D = 0 transport along axis 0 by semi-Lagrangian Strang splitting.

    Parameters
    ----------
    generator : Generator
        Assembled generator (its grid, model and boundaries are used; the
        first axis must be uniform, bounded, with D = 0 and a velocity that
        does not depend on it; at least one of its ends absorbing).
    initial : array_like or mapping
        Start distribution (as for :func:`fpe.arrival_time_distribution`).
    dt : float, optional
        Time step (model time units); default ``courant * dx / max|c|``.
    courant : float
        Largest |c| dt / dx when ``dt`` is not given (ignored otherwise); the
        remap is exact in time for any value, the splitting error grows like dt^2.
    t_max : float
        Stop time; the rest is continued by the exponential tail (status 1).
    survival_tol : float
        Stop when the survival falls below this (status 0).
    max_steps : int
        Step limit (status 1 when reached).
    t_eval, n_eval, quantile_levels
        Output times and quantile levels, as for
        :func:`fpe.arrival_time_distribution`; values between steps are
        linear interpolations of the step-time CDF.

    Returns
    -------
    ArrivalTimeDistribution
        ``density`` is the step-averaged flux into the sinks; ``min_probability``
        is >= 0 by construction; ``diagnostics`` records dt, the Courant number
        and the step count.
    """
    start = time.perf_counter()
    velocity, dx = _check_transport_axis(generator)
    lower, upper = generator.boundaries[0]
    if not (isinstance(lower, Absorbing) or isinstance(upper, Absorbing)):
        raise ParameterError("generator", "no absorbing end on the first axis", "an Absorbing lower or upper end")
    labels = list(dict.fromkeys(b.sink for b in (lower, upper) if isinstance(b, Absorbing)))  # ends may share one
    vmax = float(np.abs(velocity).max(initial=0.0))
    if vmax == 0.0:
        raise ParameterError("generator", "velocity 0 everywhere", "some transport along the first axis")
    dt = require_positive("dt", require_positive("courant", courant) * dx / vmax if dt is None else dt)
    if not (isinstance(t_max, (int, float)) and t_max > 0):  # inf allowed, NaN and <= 0 not
        raise ParameterError("t_max", t_max, "> 0 (inf for no limit)")
    survival_tol = require_positive("survival_tol", survival_tol)
    max_steps = require_positive_int("max_steps", max_steps)
    n_x = generator.grid.axes[0].n
    p = resolve_initial(generator, initial).reshape(n_x, -1).copy()
    half = _other_axes_exponential(generator, 0.5 * dt)
    shift_cells = velocity * dt / dx
    times, survival = [0.0], [float(p.sum())]
    absorbed = {label: [0.0] for label in labels}
    t, status, message = 0.0, 1, "step limit reached"
    for _ in range(max_steps):
        with np.errstate(under="ignore"):  # probabilities below 1e-308 flush to 0: harmless
            p, out_lo, out_up = _strang_step(p, half, shift_cells, isinstance(lower, Absorbing),
                                             isinstance(upper, Absorbing))
        t += dt
        outs = {}
        if isinstance(lower, Absorbing):
            outs[lower.sink] = float(out_lo.sum())
        if isinstance(upper, Absorbing):
            outs[upper.sink] = outs.get(upper.sink, 0.0) + float(out_up.sum())
        for label in labels:
            absorbed[label].append(absorbed[label][-1] + outs.get(label, 0.0))
        times.append(t)
        survival.append(float(p.sum()))
        if not np.isfinite(survival[-1]):
            raise NonFiniteError(f"split solver: probabilities became non-finite at t = {t:g}")
        if survival[-1] < survival_tol:
            status, message = 0, f"survival {survival[-1]:.2e} < survival_tol"
            break
        if t >= t_max * (1.0 - 1e-12):  # round-off of the accumulated t must not add a step
            message = f"stopped at t_max = {t_max:g} with survival {survival[-1]:.2e}"
            break
    return _distribution(generator, np.array(times), np.array(survival),
                         {k: np.array(v) for k, v in absorbed.items()}, status, message, t_eval, n_eval,
                         quantile_levels, {"method": "split-semi-lagrangian", "dt": dt, "courant": vmax * dt / dx,
                                           "steps": len(times) - 1, "survival_tol": survival_tol,
                                           "wall_seconds": time.perf_counter() - start})


def _distribution(generator: Generator, t: FloatArray, s: FloatArray, absorbed: dict[str, FloatArray], status: int,
                  message: str, t_eval: Any, n_eval: int, quantile_levels: Sequence[float],
                  diagnostics: dict[str, Any]) -> ArrivalTimeDistribution:
    """Moments, tail continuation and output sampling of step-time survival/absorption records."""
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    a = sum(absorbed.values())
    flux_k = {k: np.diff(v, prepend=0.0) / dt for k, v in absorbed.items()}
    flux = np.diff(a, prepend=0.0) / dt
    mean_trunc = float(trapezoid(s, t))
    second_trunc = float(2.0 * trapezoid(t * s, t))
    s_end, t_end = float(s[-1]), float(t[-1])
    # exact for an exponential tail (the step-averaged flux / S would overestimate the rate)
    tail_rate = (float(np.log(s[-2] / s[-1]) / dt) if t.size > 2 and s_end > 0 and s[-2] > s[-1] and flux[-1] > 0
                 else float("nan"))
    mean, second = tail_continued_moments(mean_trunc, second_trunc, s_end, t_end, tail_rate)
    tailed = s_end > 0 and np.isfinite(tail_rate)
    shares = {k: float(flux_k[k][-1] / flux[-1]) if tailed else 0.0 for k in absorbed}
    variance = second - mean**2
    te = output_times(t_eval, t, n_eval)
    beyond = te > t_end
    with np.errstate(under="ignore"):
        decay = np.exp(-tail_rate * np.maximum(te - t_end, 0.0)) if np.isfinite(tail_rate) else np.zeros(te.size)
    surv = np.where(beyond, s_end * decay, np.interp(te, t, s))
    sink_absorbed = {k: np.where(beyond, v[-1] + shares[k] * (s_end - surv), np.interp(te, t, v))
                     for k, v in absorbed.items()}
    # step-averaged flux, attributed to the step's midpoint
    mid = np.concatenate([[0.0], 0.5 * (t[1:] + t[:-1])])
    sink_density = {k: np.where(beyond, flux_k[k][-1] * decay, np.interp(te, mid, flux_k[k]))
                    for k in absorbed}
    cdf = sum(sink_absorbed.values())
    quantiles = step_quantiles(quantile_levels, a, t)
    diagnostics = {**diagnostics, "extrapolated_points": int(beyond.sum()), "t_end": t_end,
                   "steps_output": int(t.size)}
    return ArrivalTimeDistribution(
        t=te, density=sum(sink_density.values()), survival=surv, cdf=cdf, sink_density=sink_density,
        sink_absorbed=sink_absorbed, splitting={k: float(v[-1] + shares[k] * s_end) for k, v in absorbed.items()},
        mean=float(mean), variance=float(variance), std=float(np.sqrt(variance)) if variance >= 0 else float("nan"),
        mean_truncated=mean_trunc, quantiles=quantiles, survival_end=s_end, tail_rate=tail_rate,
        mass_balance=float(np.abs(s + a - s[0]).max()), min_probability=0.0, status=status, message=message,
        diagnostics=diagnostics,
        provenance=make_provenance(generator, {"forward": "split-semi-lagrangian", "dt": diagnostics["dt"],
                                               "survival_tol": diagnostics["survival_tol"]}),
    )
