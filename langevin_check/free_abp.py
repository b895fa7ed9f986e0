r"""Free active Brownian particle (paper eqs. ``1``, ``mean``): mean position and MSD.

.. math:: \dot{\bf r} = v_0\,\hat{\bf e} + \sqrt{2 D_T}\,\xi_T, \qquad
          \dot\phi = \sqrt{2 D_R}\,\xi_R \ \text{(2d)}, \quad
          \dot{\bf e} = \sqrt{2D_R}\,{\bf e}\times\xi_r \ \text{(3d)}.

No target: the run records <x(t)>, <y(t)> and the MSD <|r(t)|^2> (with standard
errors) every ``stride`` steps, for checking eq. ``mean``:
<x(t)> = v0 tau_r (1 - exp(-t/tau_r)) from phi(0) = 0 (both 2d and 3d, since
<e(t).e(0)> = exp(-t/tau_r) by the definition of tau_r).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fpe.engine.checks import require_positive, require_positive_int, require_real
from fpe.engine.errors import ParameterError
from fpe.engine.geometry import Geometry
from fpe.engine.results import Provenance, ResultBase
from fpe.models.parameters import FreeABPParameters

from .engine import BLOCK
from .kernels import compiled, resolve_backend
from .obstacles import reflect_into_free_space
from .orientation import initial_orientations, make_orientation
from .physics import free_abp_move
from .streams import NormalBlocks, chunk_generator

__all__ = ["FreeABPMoments", "simulate_free_abp"]


@dataclass(frozen=True)
class FreeABPMoments(ResultBase):
    """Ensemble moments of the free ABP.

    ``status`` is 0 when every moment is finite (a blown-up run has status 1).

    Attributes
    ----------
    t : ndarray, shape (k,)
        Times (delta), from 0 every ``stride`` steps.
    mean_x, mean_y : ndarray
        <x(t)>, <y(t)> (sigma).
    sem_x, sem_y : ndarray
        Their standard errors (sigma).
    msd, sem_msd : ndarray
        <x^2 + y^2> (sigma^2) and its standard error.
    n : int
        Number of particles.
    params : dict
        ``params.to_dict()`` of the simulated parameters.
    dt : float
        Time step (delta).
    seed : int or None
        Root seed.
    wall_s : float
        Wall time of the run (s).
    """

    t: np.ndarray
    mean_x: np.ndarray
    mean_y: np.ndarray
    sem_x: np.ndarray
    sem_y: np.ndarray
    msd: np.ndarray
    sem_msd: np.ndarray
    n: int
    params: dict[str, Any] = field(default_factory=dict)
    dt: float = float("nan")
    seed: int | None = None
    wall_s: float = float("nan")

    @property
    def status(self) -> int:
        """0 if every moment is finite, else 1."""
        arrays = (self.mean_x, self.mean_y, self.msd)
        return 0 if all(bool(np.all(np.isfinite(a))) for a in arrays) else 1

    @property
    def message(self) -> str:
        """Human-readable status."""
        return f"moments of {self.n} particles" if self.status == 0 else "a moment is not finite"

    @property
    def provenance(self) -> Provenance:
        """Parameters, time step and seed of the run."""
        return Provenance(parameters=dict(self.params), grid={}, scheme={"n": self.n, "dt": self.dt},
                          seed=self.seed)


def _chunk_sums(params: FreeABPParameters, size: int, dt: float, steps: int, stride: int,
                rng: np.random.Generator, phi0: float | None, backend: str,
                geometry: Geometry | None = None) -> np.ndarray:
    orientation = make_orientation(params.rotation, size, params.d_rot, dt)
    orientation.fresh(np.arange(size), initial_orientations(rng, size, params.rotation, phi0))
    noisy = params.d_trans > 0.0
    rows = orientation.noise_rows
    noise = NormalBlocks(rng, rows + (2 if noisy else 0), size, block=BLOCK)
    amplitude = float(np.sqrt(2.0 * params.d_trans * dt))
    v0_dt = params.v0 * dt
    x, y = np.zeros(size), np.zeros(size)
    sums = np.zeros((steps // stride + 1, 6))  # sum x, x^2, y, y^2, r^2, r^4
    if backend == "numba":

        kernel = compiled()["free-abp"]
        sphere = rows == 3
        state = (orientation.e[0], orientation.e[1], orientation.e[2]) if sphere else (
            orientation.phi, orientation.ex, orientation.ey)
        for k0 in range(0, steps, BLOCK):
            block = noise.draw_block()
            kernel(x, y, *state, sphere, True if sphere else orientation.fast, orientation.kick, v0_dt, amplitude,
                   noisy, sums, stride, block, k0, min(steps, k0 + BLOCK))
        return sums

    def accumulate(level: int) -> None:
        r2 = x * x + y * y
        sums[level] = (x.sum(), (x * x).sum(), y.sum(), (y * y).sum(), r2.sum(), (r2 * r2).sum())

    accumulate(0)
    for step in range(steps):
        z = noise.draw()
        zx, zy = (z[rows], z[rows + 1]) if noisy else (0.0, 0.0)
        x, y = free_abp_move(x, y, orientation.ex, orientation.ey, zx, zy, v0_dt, amplitude)
        reflect_into_free_space(geometry, x, y, noisy=noisy)
        orientation.advance(z[:rows], step)
        if (step + 1) % stride == 0:
            accumulate((step + 1) // stride)
    return sums


def simulate_free_abp(params: FreeABPParameters, *, n: int, dt: float, t_max: float, seed: int,
                      stride: int = 1, phi0: float | None = 0.0,
                      chunk_size: int = 4096, backend: str = "auto",
                      geometry: Geometry | None = None) -> FreeABPMoments:
    """Mean position and MSD of free ABPs started at the origin.

    Parameters
    ----------
    params : FreeABPParameters
        v0 (sigma/delta), tau_r (delta), d_trans (sigma^2/delta), rotation.
    n : int
        Number of particles.
    dt : float
        Time step (delta).
    t_max : float
        Final time (delta).
    seed : int
        Root seed (chunk streams as in :func:`simulate_first_passage`).
    stride : int
        Record every ``stride`` steps.
    phi0 : float or None
        Initial angle (rad); default 0 (the setting of eq. ``mean``); None = uniform.
    chunk_size : int
        Particles per independent stream.
    backend : {"auto", "numpy", "numba"}
        Time loop (see :func:`~langevin_check.simulate_first_passage`); the
        moments agree to round-off (the sums are accumulated in a different order).
    geometry : fpe.engine.geometry.Geometry, optional
        Reflecting obstacles in the (x, y) plane (e.g. a channel), applied
        after every step by :func:`langevin_check.obstacles.reflect_into_free_space`;
        they run on the numpy backend (the compiled kernel has no shapes).
    """
    started = time.perf_counter()
    if not isinstance(params, FreeABPParameters):
        raise ParameterError("params", type(params).__name__, "FreeABPParameters")
    n = require_positive_int("n", n)
    dt = require_positive("dt", dt)
    t_max = require_positive("t_max", t_max)
    stride = require_positive_int("stride", stride)
    chunk_size = require_positive_int("chunk_size", chunk_size)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", seed, "an integer >= 0")
    if phi0 is not None:
        phi0 = require_real("phi0", phi0)
    backend = resolve_backend(backend)
    if geometry is not None and geometry.obstacles:
        geometry.validate(start=(0.0, 0.0))
        backend = "numpy"
    steps = int(np.floor(t_max / dt + 1e-9))
    total = None
    for index, start in enumerate(range(0, n, chunk_size)):
        size = min(chunk_size, n - start)
        sums = _chunk_sums(params, size, dt, steps, stride, chunk_generator(seed, index), phi0,
                           backend, geometry)
        total = sums if total is None else total + sums
    mean = total / n
    denominator = max(n - 1, 1)

    def sem(first: int) -> np.ndarray:
        variance = np.maximum(total[:, first + 1] - n * mean[:, first] ** 2, 0.0) / denominator
        return np.sqrt(variance / n)

    t = np.arange(total.shape[0]) * stride * dt
    return FreeABPMoments(t, mean[:, 0], mean[:, 2], sem(0), sem(2), mean[:, 4], sem(4), n,
                          params=params.to_dict(), dt=dt, seed=seed, wall_s=time.perf_counter() - started)
