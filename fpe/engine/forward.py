r"""Forward propagation of cell probabilities and arrival-time distributions.

dP/dt = Q P is stepped with an implicit linear multistep method that
factorises (c I - h Q) once per step size h:

* ``"bdf2"`` (default) -- variable-step BDF2, started by implicit-Euler steps,
  with step sizes on the ladder h0 * 2^j chosen by a Milne error estimate
  (quadratic predictor vs corrector) in the L1 norm, relative to the survival.
  Each rung needs at most three factorisations, kept in a small LRU cache.
* ``"implicit-euler"`` -- first order, unconditionally positive (Q an M-matrix);
  with a fixed step the trapezoid sum of S equals the adjoint MFPT + h/2 exactly.
* ``"explicit-euler"`` -- fixed step only, checked against the positivity /
  stability limit h * max|Q_cc| <= 1 (:class:`~fpe.engine.errors.StabilityLimitError`).
* ``"expm"`` -- :func:`scipy.sparse.linalg.expm_multiply` on a uniform grid
  (exact in time; cost grows with ||Q|| t, so only for small problems).

The three steppers are the objects of :mod:`fpe.engine.steppers` (one
contract: propose a step, estimate its local error, accept it);
:func:`propagate` checks the options, builds one and drives it with a single
loop (stop rule, step-size control), and records every accepted state.

The absorbed probability A_k of each sink is advanced with the *same*
multistep formula as P, so sum P + sum A = 1 holds to round-off
(``mass_balance``), and the arrival-time density is the boundary flux
f_k = s_k . P, never a difference quotient of S.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import expm_multiply

from fpe.engine.assembly import Generator
from fpe.engine.backward import peak_rss_mb, resolve_initial, solver_method
from fpe.engine.checks import require_choice, require_in_range, require_positive, require_positive_int
from fpe.engine.errors import (
    MassBalanceError,
    NegativeProbabilityError,
    NonFiniteError,
    ParameterError,
    StabilityLimitError,
)
from fpe.engine.kinetic_solver import kinetic_layout
from fpe.engine.linalg import single_threaded_blas
from fpe.engine.results import ArrivalTimeDistribution, Provenance, ResultBase, make_provenance
from fpe.engine.steppers import (
    BDF2,
    ExplicitEuler,
    FactorCache,
    ImplicitEuler,
    State,
    Stepper,
    hermite_combine,
    hermite_interpolate,
)

__all__ = ["LINEAR_SOLVERS", "METHODS", "ForwardSolution", "arrival_time_distribution", "propagate"]

FloatArray = NDArray[np.float64]
METHODS = ("bdf2", "implicit-euler", "explicit-euler", "expm")
LINEAR_SOLVERS = ("auto", "direct", "kinetic")

# Gauss--Legendre 3 on [0, 1] integrates the cubic Hermite interpolant times t^2 exactly.
_GL_X = 0.5 + 0.5 * np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_W = np.array([5.0, 8.0, 5.0]) / 18.0


@dataclass(frozen=True)
class ForwardSolution(ResultBase):
    """Raw output of :func:`propagate` on the accepted step grid (a :class:`~fpe.engine.results.Result`).

    Attributes
    ----------
    t : ndarray, shape (m,)
        Step times, starting at 0.
    survival : ndarray, shape (m,)
        S(t) = sum P.
    flux : dict of str to ndarray, shape (m,)
        Flux s_k . P into each sink.
    flux_rate : dict of str to ndarray, shape (m,)
        Its time derivative s_k . Q P (for cubic Hermite dense output).
    absorbed : dict of str to ndarray, shape (m,)
        Cumulative absorbed probability per sink.
    snapshots : dict of float to ndarray
        States P(t) at the requested snapshot times (cubic Hermite in time).
    final_state : ndarray, shape (n,)
        P at the last time.
    mass_balance : float
        max |sum P + sum A - 1| over the run.
    min_probability : float
        Most negative cell probability seen.
    status : int
        0 if S < survival_tol was reached, 1 otherwise.
    message : str
        Why the run stopped.
    diagnostics : dict
        Steps, rejections, factorisations, timings.
    provenance : Provenance
        Generator (grid, scheme, parameters) and integrator of the run.
    """

    t: FloatArray
    survival: FloatArray
    flux: dict[str, FloatArray]
    flux_rate: dict[str, FloatArray]
    absorbed: dict[str, FloatArray]
    snapshots: dict[float, FloatArray]
    final_state: FloatArray
    mass_balance: float
    min_probability: float
    status: int
    message: str
    diagnostics: dict[str, Any] = field(default_factory=dict)
    provenance: Provenance | None = None

    @property
    def wall_s(self) -> float:
        """Wall time of the run (s)."""
        return float(self.diagnostics.get("wall_seconds", float("nan")))


class _Recorder:
    """Collects S, sink fluxes and absorbed mass per accepted step, and checks the state."""

    def __init__(self, gen: Generator, p0: FloatArray, snapshot_times: Sequence[float],
                 negative_tol: float, mass_tol: float) -> None:
        self.gen = gen
        self.labels = gen.sink_labels
        self.rates = np.stack([gen.sinks[k] for k in self.labels]) if self.labels else np.zeros((0, gen.size))
        self.q = gen.matrix
        self.initial_mass = float(p0.sum())
        self.t: list[float] = []
        self.s: list[float] = []
        self.f: list[FloatArray] = []
        self.fr: list[FloatArray] = []
        self.a: list[FloatArray] = []
        self.mass_balance = 0.0
        self.min_p = 0.0
        self.negative_tol, self.mass_tol = negative_tol, mass_tol
        self.pending = sorted(float(t) for t in snapshot_times)
        self.snapshots: dict[float, FloatArray] = {}
        self._last: tuple[float, FloatArray, FloatArray] | None = None

    def record(self, t: float, p: FloatArray, absorbed: FloatArray) -> None:
        if not np.all(np.isfinite(p)):
            raise NonFiniteError(f"the probability vector became non-finite at t = {t:g}")
        qp = self.q @ p
        s = float(p.sum())
        self.t.append(t)
        self.s.append(s)
        self.f.append(self.rates @ p)
        self.fr.append(self.rates @ qp)
        self.a.append(absorbed.copy())
        balance = abs(s + float(absorbed.sum()) - self.initial_mass)
        self.mass_balance = max(self.mass_balance, balance)
        pmin = float(p.min(initial=0.0))
        self.min_p = min(self.min_p, pmin)
        if balance > self.mass_tol:
            raise MassBalanceError(f"sum P + absorbed - 1 = {balance:.3e} at t = {t:g} exceeds {self.mass_tol:g}")
        if pmin < -self.negative_tol:
            raise NegativeProbabilityError(
                f"cell probability {pmin:.3e} < -{self.negative_tol:g} at t = {t:g}; use "
                "method='implicit-euler' (positivity-preserving) or a tighter rtol")
        self._snapshots(t, p, qp)
        self._last = (t, p.copy(), qp) if self.pending else (t, p, qp)

    def _snapshots(self, t: float, p: FloatArray, qp: FloatArray) -> None:
        """States at the pending snapshot times <= t: cubic Hermite in time over the last step (dP/dt = Q P)."""
        if self._last is None:
            while self.pending and self.pending[0] <= t:
                self.snapshots[self.pending.pop(0)] = p.copy()
            return
        t0, p_prev, qp_prev = self._last
        while self.pending and self.pending[0] <= t:
            ts = self.pending.pop(0)
            h = t - t0
            x = (ts - t0) / h if h > 0 else 1.0
            self.snapshots[ts] = hermite_combine(x, h, p_prev, qp_prev, p, qp)

    def solution(self, p: FloatArray, status: int, message: str, diagnostics: dict[str, Any]) -> ForwardSolution:
        f = np.array(self.f).reshape(len(self.t), -1)
        fr = np.array(self.fr).reshape(len(self.t), -1)
        a = np.array(self.a).reshape(len(self.t), -1)
        return ForwardSolution(
            t=np.array(self.t), survival=np.array(self.s),
            flux={k: f[:, i] for i, k in enumerate(self.labels)},
            flux_rate={k: fr[:, i] for i, k in enumerate(self.labels)},
            absorbed={k: a[:, i] for i, k in enumerate(self.labels)},
            snapshots=self.snapshots, final_state=p, mass_balance=self.mass_balance,
            min_probability=self.min_p, status=status, message=message, diagnostics=diagnostics,
            provenance=make_provenance(self.gen, {"forward": diagnostics.get("method")}),
        )


@dataclass(frozen=True)
class _StepControl:
    """When a run stops and how its step size moves.

    ``adaptive``: halve on a rejected step (local error above rtol * S + atol),
    double after three calm steps (error below a tenth of it), up to
    ``max_step``.  Fixed or adaptive, a step that would pass ``t_max`` is
    shortened to end on it.
    """

    survival_tol: float
    t_max: float
    max_steps: int
    adaptive: bool = False
    rtol: float = 1e-4
    atol: float = 1e-10
    max_step: float = np.inf

    def stop(self, s: float, t: float) -> tuple[int, str] | None:
        """(status, message) once S < survival_tol or t reaches t_max, else None."""
        if s < self.survival_tol:
            return 0, f"survival {s:.3e} < survival_tol {self.survival_tol:g}"
        if t >= self.t_max * (1.0 - 1e-12):  # t += dt round-off must not add a 1e-16 sliver step
            return 1, f"reached t_max = {self.t_max:g} with survival {s:.3e}"
        return None


def _march(stepper: Stepper, rec: _Recorder, h: float,
           control: _StepControl) -> tuple[tuple[int, str], int, int, float]:
    """Step until the control says stop; returns ((status, message), accepted, rejected, last step size).

    Every accepted state is recorded (and checked) by ``rec``.
    """
    steps = rejected = calm = 0
    while (stop := control.stop(float(stepper.history[-1].p.sum()), stepper.history[-1].t)) is None:
        if steps >= control.max_steps:
            return (1, f"max_steps = {control.max_steps} reached"), steps, rejected, h
        t = stepper.history[-1].t
        if t + h > control.t_max:  # never step past t_max: the state at t_max is what is reported
            h = control.t_max - t
        trial = stepper.step(h)
        err = stepper.local_error(trial, h) if control.adaptive else None
        if err is not None:
            tol = control.rtol * float(stepper.history[-1].p.sum()) + control.atol
            if err > tol and h > 1e-12 * max(t, 1.0):
                h *= 0.5
                rejected += 1
                calm = 0
                continue
            calm = calm + 1 if err < tol / 10.0 else 0
        stepper.accept(trial)
        rec.record(trial.t, trial.p, trial.a)
        steps += 1
        t = trial.t
        if control.adaptive and calm >= 3 and 2 * h <= control.max_step:
            h *= 2.0
            calm = 0
    return stop, steps, rejected, h


def _kinetic_or_direct(generator: Generator, linear_solver: str) -> tuple[str, Any]:
    """The linear solver of the implicit steps ("auto" resolved) and, for "kinetic", its cell layout."""
    if linear_solver == "auto":
        linear_solver = "kinetic" if solver_method(generator, "auto") == "kinetic" else "direct"
    if linear_solver != "kinetic":
        return linear_solver, None
    try:
        return linear_solver, kinetic_layout(generator)
    except ParameterError:
        raise ParameterError("linear_solver", "kinetic", "a generator on (plane, plane, periodic angle) axes",
                             f"this grid has axes {generator.grid.names} with shape {generator.grid.shape}; "
                             "use linear_solver='direct'") from None


def _propagate_expm(generator: Generator, rec: _Recorder, origin: State, dt: float,
                    control: _StepControl) -> tuple[FloatArray, tuple[int, str]]:
    """``method="expm"``: exp(t Q) on the uniform output grid t = i dt; returns (final P, (status, message))."""
    n_sinks = len(generator.sinks)
    # Augment with the sinks so absorbed mass comes out of the same exponential.
    q_aug = sp.bmat([[generator.matrix, None], [sp.csr_matrix(rec.rates), None]], format="csr")
    q_aug.resize((generator.size + n_sinks, generator.size + n_sinks))
    t_end = control.t_max if np.isfinite(control.t_max) else dt * control.max_steps
    num = int(np.floor(t_end / dt + 1e-9)) + 1
    states = expm_multiply(q_aug, np.concatenate([origin.p, origin.a]), start=0.0, stop=dt * (num - 1),
                           num=num, endpoint=True)
    p = origin.p
    status = (1, f"reached t = {dt * (num - 1):g}")
    for i in range(1, num):
        p, absorbed = states[i, : generator.size], states[i, generator.size:]
        rec.record(i * dt, p, absorbed)
        if p.sum() < control.survival_tol:
            status = (0, f"survival < survival_tol {control.survival_tol:g}")
            break
    return p, status


@single_threaded_blas
def propagate(
    generator: Generator,
    initial: Any,
    *,
    method: str = "bdf2",
    dt: float | None = None,
    t_max: float = np.inf,
    survival_tol: float = 1e-6,
    rtol: float = 1e-4,
    atol: float = 1e-10,
    first_step: float | None = None,
    max_step: float = np.inf,
    max_steps: int = 200_000,
    snapshots: Sequence[float] = (),
    negative_tol: float = 1e-9,
    mass_tol: float = 1e-8,
    linear_solver: str = "auto",
) -> ForwardSolution:
    """Propagate a start distribution until S < ``survival_tol`` or ``t_max``.

    Parameters
    ----------
    generator : Generator
        Assembled generator.
    initial : array_like or mapping
        Start cell probabilities or coordinates (``{"x": 0.0}``; other axes uniform).
    method : {"bdf2", "implicit-euler", "explicit-euler", "expm"}
        Time stepper (see module docstring).
    dt : float, optional
        Fixed step; required for ``"explicit-euler"`` and ``"expm"`` (output
        spacing).  Without it, BDF2 / implicit Euler adapt the step.
    t_max : float
        Latest time (inf: run until the survival tolerance).
    survival_tol : float
        Stop once S(t) < survival_tol.
    rtol, atol : float
        Local error target per adaptive step: ||LTE||_1 <= rtol * S + atol.
    first_step : float, optional
        Initial (smallest) step; default 0.05 / max|Q_cc|.
    max_step : float
        Upper limit of the adaptive step.
    max_steps : int
        Safety limit on the number of steps.
    snapshots : sequence of float
        Times at which to keep the full state P(t).
    negative_tol, mass_tol : float
        A cell probability below -negative_tol raises NegativeProbabilityError;
        a mass-balance error above mass_tol raises MassBalanceError.
    linear_solver : {"auto", "direct", "kinetic"}
        Solver of the implicit steps (c I - h Q) P = rhs: SuperLU, or the
        transport-sweep GMRES of :mod:`fpe.engine.kinetic_solver` (relative residual
        1e-12 per step, checked).  ``"auto"`` takes ``"kinetic"`` on
        (plane, plane, periodic angle) grids above
        :data:`fpe.engine.backward.KINETIC_LIMIT` cells, as the adjoint solves do.

    Returns
    -------
    ForwardSolution
    """
    start = time.perf_counter()
    require_choice("method", method, METHODS)
    require_choice("linear_solver", linear_solver, LINEAR_SOLVERS)
    survival_tol = require_in_range("survival_tol", survival_tol, 0.0, 1.0, closed=(False, False),
                                    hint="the survival probability at which to stop, e.g. 1e-6")
    if not (t_max > 0):
        raise ParameterError("t_max", t_max, "> 0")
    if not np.isfinite(t_max) and not generator.sinks:
        raise ParameterError("t_max", t_max, "a finite time for a generator without sinks",
                             "without absorption the survival never decays")
    rtol = require_positive("rtol", rtol)
    max_steps = require_positive_int("max_steps", max_steps)
    p = resolve_initial(generator, initial).astype(float)
    rate_max = float(np.abs(generator.matrix.diagonal()).max(initial=0.0)) or 1.0
    rec = _Recorder(generator, p, snapshots, negative_tol, mass_tol)
    origin = State(0.0, p, np.zeros(len(generator.sinks)))
    rec.record(0.0, origin.p, origin.a)
    if dt is not None:
        dt = require_positive("dt", dt)
    elif method in ("explicit-euler", "expm"):
        raise ParameterError("dt", None, f"a fixed step > 0 for method={method!r}")
    control = _StepControl(survival_tol=survival_tol, t_max=t_max, max_steps=max_steps)

    if method == "expm":
        p, status = _propagate_expm(generator, rec, origin, dt, control)
        return rec.solution(p, *status, {"method": method, "dt": dt, "wall_seconds": time.perf_counter() - start})
    if method == "explicit-euler":
        if dt > 1.0 / rate_max:
            raise StabilityLimitError("dt", dt, f"<= 1/max|Q_cc| = {1.0 / rate_max:.4g} for explicit Euler",
                                      "use a smaller dt or method='bdf2'")
        stepper: Stepper = ExplicitEuler(generator.matrix, rec.rates, origin)
        stop, steps, _, _ = _march(stepper, rec, dt, control)
        return rec.solution(stepper.history[-1].p, *stop, {"method": method, "steps": steps, "dt": dt,
                                                           "wall_seconds": time.perf_counter() - start})

    linear_solver, layout = _kinetic_or_direct(generator, linear_solver)
    cache = FactorCache(generator.matrix, linear_solver=linear_solver, layout=layout)
    stepper = (BDF2 if method == "bdf2" else ImplicitEuler)(cache, rec.rates, origin)
    adaptive = dt is None
    h = min(dt if dt is not None else (first_step or 0.05 / rate_max), max_step)
    control = replace(control, adaptive=adaptive, rtol=rtol, atol=atol, max_step=max_step)
    stop, steps, rejected, h = _march(stepper, rec, h, control)
    return rec.solution(stepper.history[-1].p, *stop, {
        "method": method, "adaptive": adaptive, "steps": steps, "rejected": rejected,
        "factorisations": cache.factorisations, "factor_seconds": cache.factor_seconds,
        "linear_solver": linear_solver, "peak_rss_mb": peak_rss_mb(),
        "first_step": float(first_step or (dt if dt else 0.05 / rate_max)), "last_step": h,
        "rtol": rtol, "atol": atol, "wall_seconds": time.perf_counter() - start,
    })


def _moments_of_survival(t: FloatArray, s: FloatArray, ds: FloatArray) -> tuple[float, float]:
    """Exact integrals of S and 2 t S for the cubic Hermite interpolant of S."""
    h = np.diff(t)
    first = float(np.sum(h * (s[:-1] + s[1:]) / 2 + h**2 * (ds[:-1] - ds[1:]) / 12))
    tq = t[:-1, None] + h[:, None] * _GL_X[None, :]
    sq = hermite_interpolate(t, s, ds, tq.ravel()).reshape(tq.shape)
    second = float(np.sum(h * ((2 * tq * sq) @ _GL_W)))
    return first, second


def tail_continued_moments(mean_trunc: float, second_trunc: float, s_end: float, t_end: float,
                           tail_rate: float) -> tuple[float, float]:
    """First two moments with the unresolved mass S(t_end) continued by an exponential tail exp(-rate t)."""
    if s_end > 0 and np.isfinite(tail_rate):
        return (mean_trunc + s_end / tail_rate,
                second_trunc + 2 * s_end * (t_end / tail_rate + 1 / tail_rate**2))
    return mean_trunc, second_trunc


def output_times(t_eval: Any, t: FloatArray, n_eval: int) -> FloatArray:
    """Validated output times: ``t_eval``, or t = 0 and ``n_eval`` log-spaced times over the steps ``t``.

    Runs of one step or none return the step times themselves.
    """
    if t_eval is None:
        if t.size <= 2:
            return np.asarray(t, dtype=float).copy()
        return np.concatenate([[0.0], np.geomspace(t[1], t[-1], require_positive_int("n_eval", n_eval))])
    te = np.asarray(t_eval, dtype=float).ravel()
    if te.size == 0 or np.any(te < 0) or np.any(np.diff(te) <= 0) or not np.all(np.isfinite(te)):
        raise ParameterError("t_eval", "array", "finite, non-negative, strictly increasing times")
    return te


def step_quantiles(levels: Sequence[float], cdf_steps: FloatArray, t: FloatArray) -> dict[float, float]:
    """Quantiles t_q of a non-decreasing step-time CDF (NaN where it does not reach q)."""
    return {float(q): float(np.interp(q, cdf_steps, t)) if cdf_steps[-1] >= q else float("nan") for q in levels}


def arrival_time_distribution(
    generator: Generator,
    initial: Any,
    *,
    t_eval: Any = None,
    n_eval: int = 400,
    quantile_levels: Sequence[float] = (0.05, 0.25, 0.5, 0.75, 0.95),
    **options: Any,
) -> ArrivalTimeDistribution:
    """Arrival-time distribution from a forward solve (see :func:`propagate` for ``options``).

    Parameters
    ----------
    generator : Generator
        Assembled generator with at least one sink.
    initial : array_like or mapping
        Start distribution.
    t_eval : array_like, optional
        Output times (non-negative, increasing).  Default: t = 0 and ``n_eval``
        log-spaced times from the first step to the last.  Values are
        obtained by cubic Hermite interpolation between steps (using
        dS/dt = -f and df/dt = s . Q P); times beyond the last step are
        continued by the exponential tail and flagged in ``diagnostics``.
    n_eval : int
        Number of default output times.
    quantile_levels : sequence of float
        Levels for the ``quantiles`` field.

    Returns
    -------
    ArrivalTimeDistribution
    """
    if not generator.sinks:
        raise ParameterError("generator", "no sinks", "a generator with an absorbing boundary or region")
    sol = propagate(generator, initial, **options)
    labels = generator.sink_labels
    t, s = sol.t, sol.survival
    f_k = np.stack([sol.flux[k] for k in labels])
    fr_k = np.stack([sol.flux_rate[k] for k in labels])
    a_k = np.stack([sol.absorbed[k] for k in labels])
    f = f_k.sum(axis=0)
    mean_trunc, second_trunc = _moments_of_survival(t, s, -f)
    s_end, f_end, t_end = float(s[-1]), float(f[-1]), float(t[-1])
    tail_rate = f_end / s_end if s_end > 0 and f_end > 0 else float("nan")
    mean, second = tail_continued_moments(mean_trunc, second_trunc, s_end, t_end, tail_rate)
    shares = f_k[:, -1] / f_end if s_end > 0 and np.isfinite(tail_rate) else np.zeros(len(labels))
    variance = second - mean**2
    te = output_times(t_eval, t, n_eval)
    inside = te <= t_end
    beyond = ~inside
    dens_k = np.empty((len(labels), te.size))
    absb_k = np.empty((len(labels), te.size))
    for i in range(len(labels)):
        dens_k[i, inside] = hermite_interpolate(t, f_k[i], fr_k[i], te[inside])
        absb_k[i, inside] = hermite_interpolate(t, a_k[i], f_k[i], te[inside])
    surv = np.empty(te.size)
    surv[inside] = hermite_interpolate(t, s, -f, te[inside])
    if np.any(beyond):
        with np.errstate(under="ignore"):
            decay = np.exp(-tail_rate * (te[beyond] - t_end)) if np.isfinite(tail_rate) else 0.0
        surv[beyond] = s_end * decay
        for i in range(len(labels)):
            dens_k[i, beyond] = f_k[i, -1] * decay
            absb_k[i, beyond] = a_k[i, -1] + shares[i] * (s_end - surv[beyond])
    density = dens_k.sum(axis=0)
    cdf = absb_k.sum(axis=0)
    quantiles = step_quantiles(quantile_levels, np.maximum.accumulate(a_k.sum(axis=0)), t)
    splitting = {k: float(a_k[i, -1] + shares[i] * s_end) for i, k in enumerate(labels)}
    diagnostics = dict(sol.diagnostics)
    diagnostics.update({"extrapolated_points": int(beyond.sum()), "t_end": t_end, "steps_output": int(t.size)})
    provenance = make_provenance(generator, {"forward": sol.diagnostics.get("method"),
                                             "survival_tol": options.get("survival_tol", 1e-6),
                                             "rtol": options.get("rtol", 1e-4)})
    return ArrivalTimeDistribution(
        t=te, density=density, survival=surv, cdf=cdf,
        sink_density={k: dens_k[i] for i, k in enumerate(labels)},
        sink_absorbed={k: absb_k[i] for i, k in enumerate(labels)},
        splitting=splitting, mean=float(mean), variance=float(variance),
        std=float(np.sqrt(variance)) if variance >= 0 else float("nan"),
        mean_truncated=float(mean_trunc), quantiles=quantiles, survival_end=s_end,
        tail_rate=float(tail_rate), mass_balance=sol.mass_balance, min_probability=sol.min_probability,
        status=sol.status, message=sol.message, diagnostics=diagnostics, provenance=provenance,
    )
