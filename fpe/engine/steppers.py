r"""Time steppers of dP/dt = Q P with the absorbed mass dA_k/dt = s_k . P, and their dense output.

Every stepper follows one contract (:class:`Stepper`): it holds the accepted
states (t, P, A) it needs, proposes the next one with :meth:`Stepper.step`
for a step size h, may estimate the trial's local error
(:meth:`Stepper.local_error`, the Milne device of the adaptive driver in
:func:`fpe.engine.forward.propagate`), and keeps it with :meth:`Stepper.accept`.
The absorbed mass is advanced with the same formula as P, so
sum P + sum A = 1 holds to round-off.

* :class:`ExplicitEuler` -- P + h Q P (stable and positive for h max|Q_cc| <= 1).
* :class:`ImplicitEuler` -- solves (I - h Q) P_new = P; first order, positive
  for an M-matrix Q.
* :class:`BDF2` -- variable-step BDF2,
  (c0 I - h Q) P_new = c1 P_n - c2 P_{n-1} with w = h / h_prev,
  c0 = (1 + 2w)/(1 + w), c1 = 1 + w, c2 = w^2/(1 + w); its first two steps
  are implicit Euler.

The implicit steppers share a :class:`FactorCache` of the linear solvers of
(c I - h Q), so a step size is factorised once and reused.  The cubic
Hermite basis of the dense output (snapshots, output times) is
:func:`hermite_combine`.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import Any, NamedTuple, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from fpe.engine.kinetic_solver import KineticSolver
from fpe.engine.linalg import DirectSolver

__all__ = ["BDF2", "ExplicitEuler", "FactorCache", "ImplicitEuler", "State", "Stepper", "hermite_combine",
           "hermite_interpolate"]

FloatArray = NDArray[np.float64]

# Flush far-field probabilities below 1e-280 to zero: subnormal floats make
# every later vector operation ~100x slower (measured: 60 s instead of 2 s for
# a 3e4-cell run), and the mass involved (< n * 1e-280) is far below round-off.
_FLUSH = 1e-280


def hermite_combine(x: Any, h: Any, y0: Any, dy0: Any, y1: Any, dy1: Any) -> Any:
    """Cubic Hermite interpolant at the fraction ``x`` of a step of length ``h``.

    ``y0, dy0`` are the value and its time derivative at the start, ``y1, dy1``
    at the end; all arguments broadcast (a scalar ``x`` with state vectors, or
    arrays of output times with per-step values).
    """
    h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x
    h01, h11 = -2 * x**3 + 3 * x**2, x**3 - x**2
    return h00 * y0 + h10 * h * dy0 + h01 * y1 + h11 * h * dy1


def hermite_interpolate(t: FloatArray, y: FloatArray, dy: FloatArray, te: FloatArray) -> FloatArray:
    """Piecewise cubic Hermite interpolation of (t, y, dy/dt) at times ``te`` inside [t0, t_end]."""
    i = np.clip(np.searchsorted(t, te, side="right") - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    return hermite_combine((te - t[i]) / h, h, y[i], dy[i], y[i + 1], dy[i + 1])


class State(NamedTuple):
    """An accepted (or trial) state: time t, cell probabilities p (n,), absorbed mass a per sink (k,)."""

    t: float
    p: FloatArray
    a: FloatArray


class Stepper(Protocol):
    """The contract of a time stepper (see the module docstring)."""

    method: str
    history: list[State]

    def step(self, h: float) -> State:
        """The trial state one step of size ``h`` after ``history[-1]`` (nothing is kept)."""
        ...

    def local_error(self, trial: State, h: float) -> float | None:
        """Estimated L1 local error of ``trial``, or None where the history is too short."""
        ...

    def accept(self, trial: State) -> None:
        """Keep ``trial`` as the newest state."""
        ...


class FactorCache:
    """LRU cache of linear solvers of (c I - h Q), keyed by (c, h).

    ``linear_solver="direct"`` factorises each with SuperLU;
    ``"kinetic"`` derives a :class:`~fpe.engine.kinetic_solver.KineticSolver` per key
    from one built for Q (:meth:`~fpe.engine.kinetic_solver.KineticSolver.shifted`: the
    cell order, layout and sweep order are shared, since c I - h Q has the
    pattern and the downwind dominance of Q for every h), so only the triangular
    blocks, the angular lines and the coarse operator are rebuilt.
    """

    def __init__(self, matrix: sp.csr_matrix, capacity: int = 6, *, linear_solver: str = "direct",
                 layout: Any = None, rtol: float = 1e-12) -> None:
        self.matrix = matrix.tocsc() if linear_solver == "direct" else matrix.tocsr()
        self.eye = sp.identity(matrix.shape[0], format=self.matrix.format)
        self.capacity = capacity
        self.linear_solver, self.layout, self.rtol = linear_solver, layout, rtol
        self.cache: OrderedDict[tuple[float, float], Any] = OrderedDict()
        self.factorisations = 0
        self.factor_seconds = 0.0
        self._base: Any = None

    def solver(self, c: float, h: float) -> Any:
        """The solver of (c I - h Q) x = b (built on first use, then reused)."""
        key = (round(c, 12), h)
        if key in self.cache:
            self.cache.move_to_end(key)
            return self.cache[key]
        start = time.perf_counter()
        if self.linear_solver == "kinetic":
            if self._base is None:
                self._base = KineticSolver(self.matrix, self.layout, rtol=self.rtol)
            solver: Any = self._base.shifted(c, h)
            # build the preconditioner inside the timed section: the set-up is the factorisation's analogue
            solver.prepare()
        else:
            solver = DirectSolver(c * self.eye - h * self.matrix)
        self.factorisations += 1
        self.factor_seconds += time.perf_counter() - start
        self.cache[key] = solver
        if len(self.cache) > self.capacity:
            self.cache.popitem(last=False)
        return solver


class _History:
    """The last ``depth`` accepted states and the count of accepted steps."""

    depth = 3

    def __init__(self, start: State) -> None:
        self.history: list[State] = [start]
        self.accepted = 0

    def accept(self, trial: State) -> None:
        self.history.append(trial)
        if len(self.history) > self.depth:
            self.history.pop(0)
        self.accepted += 1

    def local_error(self, trial: State, h: float) -> float | None:
        return None


class ExplicitEuler(_History):
    """P_new = P + h Q P and A_new = A + h s . P (no error estimate: fixed steps only).

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The generator Q.
    rates : ndarray, shape (k, n)
        Sink rates s_k.
    start : State
        The state at t = 0.
    """

    method = "explicit-euler"

    def __init__(self, matrix: sp.spmatrix, rates: FloatArray, start: State) -> None:
        super().__init__(start)
        self.matrix, self.rates = matrix, rates

    def step(self, h: float) -> State:
        t, p, a = self.history[-1]
        return State(t + h, p + h * (self.matrix @ p), a + h * (self.rates @ p))


class ImplicitEuler(_History):
    """(I - h Q) P_new = P, A_new = A + h s . P_new; error estimate from a linear predictor.

    Parameters
    ----------
    cache : FactorCache
        Solvers of (c I - h Q), shared by all steps of one run.
    rates : ndarray, shape (k, n)
        Sink rates s_k.
    start : State
        The state at t = 0.
    """

    method = "implicit-euler"
    #: accepted steps before the local error is estimated (the predictor needs that history)
    startup = 0

    def __init__(self, cache: FactorCache, rates: FloatArray, start: State) -> None:
        super().__init__(start)
        self.cache, self.rates = cache, rates

    def _coefficients(self, h: float) -> tuple[float, FloatArray, FloatArray]:
        """(c0, right-hand side for P, right-hand side for A) of (c0 I - h Q) P_new = rhs."""
        _, p, a = self.history[-1]
        return 1.0, p, a

    def step(self, h: float) -> State:
        c0, rhs_p, rhs_a = self._coefficients(h)
        p_new = self.cache.solver(c0, h).solve(rhs_p)
        p_new[np.abs(p_new) < _FLUSH] = 0.0
        a_new = (rhs_a + h * (self.rates @ p_new)) / c0
        return State(self.history[-1].t + h, p_new, a_new)

    def _predictor(self, trial: State, h: float) -> tuple[FloatArray, float]:
        """Linear extrapolation of the last two states; the local error is ~ 1/2 of |corrector - predictor|."""
        (t1, p1, _), (t2, p2, _) = self.history[-2:]
        return p2 + (h / (t2 - t1)) * (p2 - p1), 0.5

    def local_error(self, trial: State, h: float) -> float | None:
        """Milne's estimate factor * ||P_trial - predictor||_1 once three states are known."""
        if len(self.history) < 3 or self.accepted < self.startup + 1:
            return None
        prediction, factor = self._predictor(trial, h)
        return factor * float(np.abs(trial.p - prediction).sum())


class BDF2(ImplicitEuler):
    """Variable-step BDF2 (see the module docstring), started by two implicit-Euler steps."""

    method = "bdf2"
    startup = 2

    def _coefficients(self, h: float) -> tuple[float, FloatArray, FloatArray]:
        if self.accepted < self.startup:
            return super()._coefficients(h)
        (t_m, p_m, a_m), (t_n, p_n, a_n) = self.history[-2:]
        w = h / (t_n - t_m)
        c0, c1, c2 = (1 + 2 * w) / (1 + w), 1 + w, w * w / (1 + w)
        return c0, c1 * p_n - c2 * p_m, c1 * a_n - c2 * a_m

    def _predictor(self, trial: State, h: float) -> tuple[FloatArray, float]:
        """Quadratic extrapolation of the last three states; the local error is ~ 2/11 of the difference."""
        (t0, p0, _), (t1, p1, _), (t2, p2, _) = self.history[-3:]
        tn = t2 + h
        l0 = (tn - t1) * (tn - t2) / ((t0 - t1) * (t0 - t2))
        l1 = (tn - t0) * (tn - t2) / ((t1 - t0) * (t1 - t2))
        l2 = (tn - t0) * (tn - t1) / ((t2 - t0) * (t2 - t1))
        return l0 * p0 + l1 * p1 + l2 * p2, 2.0 / 11.0
