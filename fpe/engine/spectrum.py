"""Spectral quantities of the generator: slowest relaxation rate and stationary distributions."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from fpe.engine.assembly import Generator
from fpe.engine.checks import require_positive_int
from fpe.engine.errors import ConvergenceError, NegativeProbabilityError, ParameterError
from fpe.engine.linalg import DirectSolver

__all__ = ["slowest_relaxation_rate", "stationary_distribution"]

FloatArray = NDArray[np.float64]


def slowest_relaxation_rate(generator: Generator, *, k: int = 1, tol: float = 1e-10) -> FloatArray | float:
    """The k slowest decay rates -Re(mu) of Q (1/time), by shift-invert Arnoldi about 0.

    For an absorbing problem the smallest rate lambda_1 > 0 sets the tail of the
    arrival-time density, f(t) ~ exp(-lambda_1 t), which is how densities are
    continued past t_max.  Returns a float for ``k == 1``, else an array sorted ascending.
    """
    k = require_positive_int("k", k)
    n = generator.size
    if n < 3:
        rates = np.sort(-np.linalg.eigvals(generator.matrix.toarray()).real)
        return float(rates[0]) if k == 1 else rates[:k]
    if k >= n - 1:
        raise ParameterError("k", k, f"< {n - 1} (number of active cells - 1)")
    try:
        mu = spla.eigs(generator.matrix.tocsc(), k=k, sigma=0.0, which="LM", tol=tol,
                       return_eigenvectors=False)
    except (spla.ArpackNoConvergence, RuntimeError) as exc:
        raise ConvergenceError(f"shift-invert eigs did not converge: {exc}") from exc
    rates = np.sort(-mu.real)
    return float(rates[0]) if k == 1 else rates


def stationary_distribution(generator: Generator) -> FloatArray:
    """Stationary cell probabilities of a closed generator (no sinks): Q p = 0, sum p = 1.

    Solved directly: one balance equation is redundant (the columns of Q sum
    to zero), so one probability is fixed, the reduced system solved, and the
    result normalised.
    Returns the grid-shaped probabilities.

    Raises
    ------
    ParameterError
        If the generator has sinks (its only stationary state is empty).
    NegativeProbabilityError
        If the solution has significantly negative entries (non-M-matrix discretisations).
    """
    if generator.sinks and any(np.any(r > 0) for r in generator.sinks.values()):
        raise ParameterError("generator", "has sinks", "a closed generator (reflecting/periodic only)",
                             "use mean_first_passage_time or propagate for absorbing problems")
    # Fix p_r = 1 in the most strongly coupled cell r and solve the remaining
    # balance equations, Q' p' = -Q[:, r] (Q' = Q without row and column r);
    # unlike bordering with a dense row of ones this keeps SuperLU's fill low.
    q = generator.matrix.tocsc()
    n = generator.size
    row = int(np.argmax(np.abs(q.diagonal())))
    keep = np.concatenate([np.arange(row), np.arange(row + 1, n)])
    reduced = q[keep][:, keep]
    rhs = -np.asarray(q[keep][:, [row]].toarray()).ravel()
    p = np.empty(n)
    p[row] = 1.0
    p[keep] = DirectSolver(sp.csc_matrix(reduced)).solve(rhs)
    p /= p.sum()
    residual = float(np.abs(generator.matrix @ p).max() / max(np.abs(generator.matrix.diagonal()).max(), 1e-300))
    if residual > 1e-8:
        raise ConvergenceError(f"stationary solve residual {residual:.2e} (is the chain reducible?)")
    if p.min() < -1e-10 * p.max():
        raise NegativeProbabilityError(f"stationary distribution has negative entries (min {p.min():.3e})")
    return generator.expand(np.maximum(p, 0.0) / np.maximum(p, 0.0).sum(), fill=0.0)
