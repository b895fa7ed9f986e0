"""Sparse linear solves shared by the forward and backward solvers.

:class:`DirectSolver` factorises a matrix once with SuperLU and solves with it
or with its transpose, which is how the adjoint reuses the forward
factorisation.  :class:`IterativeSolver` is the path for large 3-axis grids:
GMRES (or BiCGSTAB) preconditioned by an incomplete LU factorisation, with the
true residual checked after every solve and :class:`~fpe.engine.errors.ConvergenceError`
raised when it is not met.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from fpe.engine.checks import require_choice
from fpe.engine.errors import ConvergenceError, NonFiniteError, ParameterError
from fpe.engine.kinetic_solver import KineticSolver

__all__ = ["SOLVER_METHODS", "DirectSolver", "IterativeSolver", "MultigridSolver", "make_solver",
           "single_threaded_blas"]

_F = TypeVar("_F", bound=Callable[..., Any])


def single_threaded_blas(func: _F) -> _F:
    """Decorator: run ``func`` with BLAS limited to one thread and underflow ignored.

    The sparse solves and vector operations here are memory-bound; on a busy
    2-core machine a multi-threaded OpenBLAS spin-waits and made a forward run
    4x slower (measured: 60 s vs 14 s for a 3e4-cell arrival-time run).
    Probabilities far from the start legitimately underflow to 0.
    """
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:

        with threadpool_limits(limits=1, user_api="blas"), np.errstate(under="ignore"):
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]

FloatArray = NDArray[np.float64]


def _relative_residual(matrix: sp.spmatrix, x: FloatArray, b: FloatArray) -> float:
    r = matrix @ x - b
    with np.errstate(under="ignore"):  # squares of tiny far-field entries underflow harmlessly
        return float(np.linalg.norm(r) / max(np.linalg.norm(b), 1e-300))


class DirectSolver:
    """SuperLU factorisation of ``matrix`` (CSC), usable for A x = b and A^T x = b.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The matrix to factorise.
    """

    kind = "direct"

    def __init__(self, matrix: sp.spmatrix) -> None:
        start = time.perf_counter()
        self.matrix = sp.csc_matrix(matrix)
        self._transpose = None
        try:
            self._lu = spla.splu(self.matrix)
        except RuntimeError as exc:
            raise ConvergenceError(f"sparse LU factorisation failed: {exc} (is the generator singular? "
                                   "every cell must be able to reach a sink)") from exc
        self.factor_seconds = time.perf_counter() - start
        self.solves = 0
        self.max_residual = 0.0

    def solve(self, b: Any, *, transpose: bool = False) -> FloatArray:
        """Solve A x = b (or A^T x = b) and record the relative residual."""
        b = np.asarray(b, dtype=float)
        x = self._lu.solve(b, trans="T" if transpose else "N")
        self.solves += 1
        if not np.all(np.isfinite(x)):
            raise NonFiniteError("the direct solve returned NaN/inf (singular generator?)")
        a = self.matrix.T if transpose else self.matrix
        self.max_residual = max(self.max_residual, _relative_residual(a, x, b))
        return x

    def info(self) -> dict[str, Any]:
        """Diagnostics of the factorisation."""
        return {"solver": "direct (SuperLU)", "factor_seconds": self.factor_seconds,
                "solves": self.solves, "max_relative_residual": self.max_residual,
                "fill_nnz": int(self._lu.L.nnz + self._lu.U.nnz)}


class IterativeSolver:
    """Preconditioned Krylov solves with a checked residual.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The matrix A.
    method : {"gmres", "bicgstab"}
        Krylov method.
    rtol : float
        Required relative residual ||A x - b|| / ||b||.
    drop_tol, fill_factor : float
        Incomplete-LU settings (scipy.sparse.linalg.spilu).
    maxiter : int
        Iteration limit (restart cycles for GMRES).
    """

    kind = "iterative"

    def __init__(self, matrix: sp.spmatrix, *, method: str = "gmres", rtol: float = 1e-10,
                 drop_tol: float = 1e-5, fill_factor: float = 20.0, maxiter: int = 2000,
                 restart: int = 50) -> None:
        require_choice("iterative method", method, ("gmres", "bicgstab"))
        start = time.perf_counter()
        self.matrix = sp.csc_matrix(matrix)
        self.method, self.rtol, self.maxiter, self.restart = method, rtol, maxiter, restart
        try:
            self._ilu = spla.spilu(self.matrix, drop_tol=drop_tol, fill_factor=fill_factor)
        except RuntimeError as exc:
            raise ConvergenceError(f"incomplete LU preconditioner failed: {exc}") from exc
        self.factor_seconds = time.perf_counter() - start
        self.solves = 0
        self.iterations: list[int] = []
        self.max_residual = 0.0

    def solve(self, b: Any, *, transpose: bool = False, x0: Any = None) -> FloatArray:
        """Solve A x = b (or A^T x = b); raise ConvergenceError if the residual is not met."""
        b = np.asarray(b, dtype=float)
        a = self.matrix.T.tocsr() if transpose else self.matrix.tocsr()
        trans = "T" if transpose else "N"
        n = a.shape[0]
        precond = spla.LinearOperator((n, n), matvec=lambda v: self._ilu.solve(v, trans=trans))
        count = [0]

        def callback(_: Any) -> None:
            count[0] += 1

        # The Krylov tolerance is set a bit below the target because GMRES
        # monitors the preconditioned residual, not the true one checked below.
        if self.method == "gmres":
            x, info = spla.gmres(a, b, x0=x0, M=precond, rtol=0.1 * self.rtol, atol=0.0,
                                 restart=self.restart, maxiter=self.maxiter, callback=callback,
                                 callback_type="pr_norm")
        else:
            x, info = spla.bicgstab(a, b, x0=x0, M=precond, rtol=0.1 * self.rtol, atol=0.0,
                                    maxiter=self.maxiter, callback=callback)
        self.solves += 1
        self.iterations.append(count[0])
        if not np.all(np.isfinite(x)):
            raise NonFiniteError(f"{self.method} returned NaN/inf")
        residual = _relative_residual(a, x, b)
        self.max_residual = max(self.max_residual, residual)
        if residual > self.rtol:
            raise ConvergenceError(
                f"{self.method} did not converge: relative residual {residual:.2e} > rtol {self.rtol:.1e} "
                f"after {count[0]} iterations (info={info}); try method='direct', a smaller drop_tol "
                "or a coarser grid")
        return x

    def info(self) -> dict[str, Any]:
        """Diagnostics of the preconditioner and the solves."""
        return {"solver": f"iterative ({self.method} + ILU)", "factor_seconds": self.factor_seconds,
                "solves": self.solves, "iterations": self.iterations,
                "max_relative_residual": self.max_residual, "ilu_nnz": int(self._ilu.L.nnz + self._ilu.U.nnz)}


class MultigridSolver:
    """BiCGSTAB preconditioned by aggregation algebraic multigrid (pyamg), residual checked.

    For the large 3-axis grids where SuperLU's fill explodes and ILU-GMRES
    needs hundreds of iterations.  One multigrid hierarchy is built for A and
    one (lazily) for A^T.

    Parameters
    ----------
    matrix : sparse matrix, shape (n, n)
        The matrix A.
    rtol : float
        Required relative residual ||A x - b||_2 / ||b||_2.
    maxiter : int
        Krylov iteration limit per attempt.

    Notes
    -----
    Measured on 1.02e6-cell (x, y, phi) adjoints (2 cores, one BLAS thread):
    BiCGSTAB reaches a true residual < 1e-9 in 21 s (optical trap) and 48 s
    (engine benchmark ABP), where GMRES needed 34 s and did not reach 1e-8 in
    193 iterations (114 s) respectively.
    """

    kind = "iterative"

    def __init__(self, matrix: sp.spmatrix, *, rtol: float = 1e-10, maxiter: int = 500, **_: Any) -> None:
        self.matrix = sp.csr_matrix(matrix)
        self.rtol, self.maxiter = rtol, maxiter
        self._hierarchies: dict[bool, Any] = {}
        self.factor_seconds = 0.0
        self.solves = 0
        self.iterations: list[int] = []
        self.max_residual = 0.0

    def _hierarchy(self, transpose: bool) -> Any:
        if transpose not in self._hierarchies:
            import pyamg  # lazy: only the AMG solver needs it, and it is slow to import

            start = time.perf_counter()
            a = self.matrix.T.tocsr() if transpose else self.matrix
            # Plain (unsmoothed) aggregation: measured on a 1.3e5-cell (x, y, phi) adjoint,
            # setup 0.08 s vs 11 s for the default smoothed prolongator, at 40 instead of
            # 17 GMRES iterations -- a 4x cheaper solve overall.
            self._hierarchies[transpose] = pyamg.smoothed_aggregation_solver(
                a, symmetry="nonsymmetric", smooth=None, improve_candidates=None)
            self.factor_seconds += time.perf_counter() - start
        return self._hierarchies[transpose]

    def solve(self, b: Any, *, transpose: bool = False) -> FloatArray:
        """Solve A x = b (or A^T x = b); raise ConvergenceError if the residual is not met."""
        b = np.asarray(b, dtype=float)
        ml = self._hierarchy(transpose)
        a = self.matrix.T if transpose else self.matrix
        history: list[float] = []
        x = None
        tol = 0.1 * self.rtol
        # pyamg's stopping test uses its own (preconditioned) residual, which can be
        # ~10x below the true one: restart from the last iterate with a tighter
        # tolerance until the true residual meets rtol.
        for _ in range(4):
            x = ml.solve(b, x0=x, tol=tol, accel="bicgstab", maxiter=self.maxiter, residuals=history)
            if not np.all(np.isfinite(x)):
                raise NonFiniteError("multigrid BiCGSTAB returned NaN/inf")
            residual = _relative_residual(a, x, b)
            if residual <= self.rtol:
                break
            tol *= 0.1
        self.solves += 1
        self.iterations.append(len(history))
        self.max_residual = max(self.max_residual, residual)
        if residual > self.rtol:
            raise ConvergenceError(f"AMG-BiCGSTAB did not converge: relative residual {residual:.2e} > rtol "
                                   f"{self.rtol:.1e} after {len(history)} iterations; "
                                   "try method='direct' or a coarser grid")
        return x

    def info(self) -> dict[str, Any]:
        """Diagnostics of the hierarchy and the solves."""
        return {"solver": "iterative (BiCGSTAB + aggregation AMG)", "factor_seconds": self.factor_seconds,
                "solves": self.solves, "iterations": self.iterations, "max_relative_residual": self.max_residual}


#: Linear-solver names accepted by :func:`make_solver` (and the adjoint solves' ``method``).
SOLVER_METHODS = ("auto", "direct", "iterative", "gmres", "bicgstab", "amg", "kinetic")


def make_solver(matrix: sp.spmatrix, *, method: str = "auto", rtol: float = 1e-10, layout: Any = None,
                **options: Any) -> Any:
    """A linear solver for ``matrix``.

    ``"auto"`` picks SuperLU up to 4e5 unknowns and AMG-preconditioned BiCGSTAB above;
    ``"iterative"``/``"gmres"``/``"bicgstab"`` use ILU-preconditioned Krylov
    methods, ``"amg"`` the multigrid one, ``"kinetic"`` GMRES with transport
    sweeps (:class:`fpe.engine.kinetic_solver.KineticSolver`; needs ``layout``, a
    :class:`~fpe.engine.kinetic_solver.KineticLayout`).
    """
    require_choice("method", method, SOLVER_METHODS)
    if method == "auto":
        method = "direct" if matrix.shape[0] <= 400_000 else "amg"
    if method == "direct":
        return DirectSolver(matrix)
    if method == "amg":
        return MultigridSolver(matrix, rtol=rtol, **options)
    if method == "kinetic":
        if layout is None:
            raise ParameterError("layout", None, "a KineticLayout for method='kinetic'",
                                 "build it with fpe.engine.kinetic_solver.kinetic_layout(generator)")
        return KineticSolver(matrix, layout, rtol=rtol, **options)
    krylov = "gmres" if method in ("iterative", "gmres") else "bicgstab"
    return IterativeSolver(matrix, method=krylov, rtol=rtol, **options)
