"""Compiled (numba) time loops: the same physics and slot rules as the numpy backend, per particle.

Each ``*_kernel`` function below is plain Python: loops over the steps of one
block and, inside, over the working-set slots in ascending order, calling the
formulas of :mod:`langevin_check.physics` per particle and applying the slot
rules of :mod:`langevin_check.engine` (arrival, censoring, refill from the
chunk's queue, per-chunk counters).  :func:`compiled` compiles these functions
and the physics formulas with ``numba.njit``; nothing here is a second copy
of an equation.

numba is an optional dependency (``pip install "fpe-arrival[fast]"``).  It is
imported only inside :func:`compiled` because importing it costs ~0.5 s, which
every ``fpe`` command would otherwise pay.

Kernel contract: ``kernel(..., k0, k1, max_steps)`` runs steps k0 .. k1-1 (one
block of normals ``z`` of shape (k1 - k0, rows, W)) and returns
``(k_end, status, finished)``: the first step not run, a status code of
:mod:`langevin_check.engine` and the number of particles that finished.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np

from fpe.engine.errors import ParameterError
from fpe.models import kinematics

from . import physics

__all__ = ["BACKENDS", "compiled", "numba_available", "resolve_backend", "use_backend"]

#: Accepted values of the ``backend`` keyword.
BACKENDS = ("auto", "numpy", "numba")
_DEFAULT_BACKEND: ContextVar[str] = ContextVar("langevin_check_backend", default="auto")

# Plain-Python bindings of the formulas; compiled() rebinds them to njit dispatchers
# before compiling the kernels, which resolve these globals at compile time.
_trap_intensity = physics.trap_intensity
_delayed_trap_move = physics.delayed_trap_move
_coarse_grained_move = physics.coarse_grained_move
_free_abp_move = physics.free_abp_move
_rotate_disk = physics.rotate_disk
_rotate_sphere = physics.rotate_sphere
_wall_mirror = physics.wall_mirror
_wall_stop = physics.wall_stop
_line_fraction = physics.line_fraction
_bridge_probability = physics.bridge_probability
_bridge_uniform = physics.bridge_uniform
_heading_angle = physics.heading_angle
_nudging_motility = physics.nudging_motility
_disk_entry = physics.disk_entry
_outer_wall_radius = physics.outer_wall_radius
_FORMULAS = ("trap_intensity", "delayed_trap_move", "coarse_grained_move", "free_abp_move", "rotate_disk",
             "rotate_sphere", "wall_mirror", "wall_stop", "line_fraction", "bridge_probability", "bridge_uniform",
             "heading_angle", "nudging_motility", "disk_entry", "outer_wall_radius")

_BOUND = 1e12
_REACH = physics.BRIDGE_REACH
_RESYNC = 256
_OK, _BLOW_UP, _NEGATIVE = 0, 1, 2


def numba_available() -> bool:
    """True if numba can be imported."""
    try:
        import numba  # noqa: F401  lazy: probe whether the optional extra is installed
    except ImportError:
        return False
    return True


@contextmanager
def use_backend(backend: str) -> Iterator[None]:
    """Within this context, ``backend="auto"`` means ``backend`` (for applications such as ``fpe mc --backend``)."""

    if backend not in BACKENDS:
        raise ParameterError("backend", backend, f"one of {BACKENDS}")
    token = _DEFAULT_BACKEND.set(backend)
    try:
        yield
    finally:
        _DEFAULT_BACKEND.reset(token)


def resolve_backend(backend: str, *, dynamics_supported: bool = True) -> str:
    """``"numba"`` or ``"numpy"`` for the requested backend.

    ``"auto"`` picks numba when it is installed and the dynamics has a kernel
    (or the backend set by :func:`use_backend`); ``"numba"`` raises
    :class:`~fpe.engine.errors.ParameterError` if numba is not installed, and a
    dynamics without a kernel (the Markov closures) then runs on numpy.
    """

    if backend not in BACKENDS:
        raise ParameterError("backend", backend, f"one of {BACKENDS}", 'use "auto", "numpy" or "numba"')
    if backend == "auto":
        backend = _DEFAULT_BACKEND.get()
    if backend == "numpy":
        return "numpy"
    if not numba_available():
        if backend == "numba":
            raise ParameterError("backend", backend, "'auto' or 'numpy'",
                                 'numba is not installed: pip install "fpe-arrival[fast]"')
        return "numpy"
    return "numba" if dynamics_supported else "numpy"


def _count_steps(counts, active_count):
    """Add this step's particle-steps (one per active slot) to each chunk's count; return the active total."""
    remaining = 0
    for c in range(active_count.shape[0]):
        counts[c, 0] += active_count[c]
        remaining += active_count[c]
    return remaining


def _free_slot(j, k, c, pid, chunk, birth, active, next_pid, end_pid, active_count):
    """Refill slot j after step k from chunk c's queue; True if a new particle entered."""
    if next_pid[c] < end_pid[c]:
        pid[j] = next_pid[c]
        next_pid[c] += 1
        birth[j] = k + 1
        return True
    active[j] = False
    active_count[c] -= 1
    return False


def _line_arrival(x_old, x_new, target, variance, key, particle, age):
    """In-step fraction of an arrival at x = L, or -1.0 (same rules as LineTargetModel.hits)."""
    if x_new >= target:
        return _line_fraction(x_old, x_new, target)
    if variance > 0.0:
        reach = target - _REACH * np.sqrt(variance)
        if x_new > reach and x_old > reach:
            u = _bridge_uniform(key, np.uint64(particle), np.uint64(age))
            if u < _bridge_probability(x_old, x_new, target, variance):
                return 0.5
    return -1.0


def delayed_trap_kernel(x, y, history, o0, o1, o2, initial, sphere, fast, kick, beta, v0_dt, eta0_dt,
                        amplitude, noisy, target, x_min, has_wall, clip_raise, dt,
                        pid, chunk, birth, active, next_pid, end_pid, offset, active_count, counts, keys,
                        arrival, z, k0, k1, max_steps):
    """Steps k0 .. k1-1 of the delayed trap (eqs. ``bl``/``bio1``) for every slot.

    Orientation arrays: (phi, e_x, e_y) for disk rotation (``sphere`` False),
    (e_x, e_y, e_z) on the sphere; ``initial`` (1 or 3, P) per group particle.
    """
    m = history.shape[0]
    width = x.shape[0]
    rot = 3 if sphere else 1
    variance = amplitude * amplitude
    # Below this x no arrival (nor bridge crossing) is possible this step (see _line_arrival).
    reach = target - _REACH * np.sqrt(variance)
    finished = 0
    for k in range(k0, k1):
        if _count_steps(counts, active_count) == 0:
            return k, _OK, finished
        ring = history[k % m]
        zk = z[k - k0]
        resync = (not fast) or ((k + 1) % _RESYNC == 0)
        for j in range(width):
            if not active[j]:
                continue
            c = chunk[j]
            xo = x[j]
            yo = y[j]
            lag = xo - ring[j]
            ring[j] = xo
            intensity = _trap_intensity(lag, beta)
            if intensity < 0.0:
                if clip_raise:
                    return k, _NEGATIVE, finished
                counts[c, 1] += 1
            intensity = np.maximum(intensity, 0.0)
            if sphere:
                ex, ey = o0[j], o1[j]
            else:
                ex, ey = o1[j], o2[j]
            zx, zy = (zk[rot, j], zk[rot + 1, j]) if noisy else (0.0, 0.0)
            xn, yn = _delayed_trap_move(xo, yo, lag, intensity, ex, ey, zx, zy, v0_dt, eta0_dt, amplitude)
            if sphere:
                o0[j], o1[j], o2[j] = _rotate_sphere(o0[j], o1[j], o2[j], zk[0, j] * kick, zk[1, j] * kick,
                                                     zk[2, j] * kick)
            else:
                a = zk[0, j] * kick
                o0[j] += a
                if resync:
                    o1[j], o2[j] = np.cos(o0[j]), np.sin(o0[j])
                else:
                    o1[j], o2[j] = _rotate_disk(o1[j], o2[j], a)
            if has_wall:
                xn = _wall_mirror(xn, x_min) if noisy else _wall_stop(xn, x_min)
            x[j] = xn
            y[j] = yn
            if not (abs(xn) <= _BOUND and abs(yn) <= _BOUND):
                return k, _BLOW_UP, finished
            if xn < target and xn <= reach and max_steps <= 0:
                continue  # far from the line, no censoring: skip the slot bookkeeping's loads
            age = k - birth[j]
            fraction = _line_arrival(xo, xn, target, variance, keys[c], pid[j] - offset[c], age)
            if fraction >= 0.0:
                arrival[pid[j]] = (age + fraction) * dt
            elif not (max_steps > 0 and age + 1 >= max_steps):
                continue
            finished += 1
            if _free_slot(j, k, c, pid, chunk, birth, active, next_pid, end_pid, active_count):
                x[j] = 0.0
                y[j] = 0.0
                history[:, j] = 0.0
                if sphere:
                    o0[j], o1[j], o2[j] = initial[0, pid[j]], initial[1, pid[j]], initial[2, pid[j]]
                else:
                    o0[j] = initial[0, pid[j]]
                    o1[j], o2[j] = np.cos(o0[j]), np.sin(o0[j])
    return k1, _OK, finished


def coarse_grained_kernel(x, y, drift_dt, eta0_dt, amplitude, target, x_min, has_wall, dt,
                          pid, chunk, birth, active, next_pid, end_pid, offset, active_count, counts, keys,
                          arrival, z, k0, k1, max_steps):
    """Steps k0 .. k1-1 of the coarse-grained model (eq. ``flf``) for every slot."""
    width = x.shape[0]
    variance = amplitude * amplitude
    finished = 0
    for k in range(k0, k1):
        if _count_steps(counts, active_count) == 0:
            return k, _OK, finished
        zk = z[k - k0]
        for j in range(width):
            if not active[j]:
                continue
            c = chunk[j]
            xo = x[j]
            xn, yn = _coarse_grained_move(xo, y[j], zk[0, j], zk[1, j], drift_dt, eta0_dt, amplitude)
            if has_wall:
                xn = _wall_mirror(xn, x_min) if amplitude > 0.0 else _wall_stop(xn, x_min)
            x[j] = xn
            y[j] = yn
            if not (abs(xn) <= _BOUND and abs(yn) <= _BOUND):
                return k, _BLOW_UP, finished
            age = k - birth[j]
            fraction = _line_arrival(xo, xn, target, variance, keys[c], pid[j] - offset[c], age)
            if fraction >= 0.0:
                arrival[pid[j]] = (age + fraction) * dt
            elif not (max_steps > 0 and age + 1 >= max_steps):
                continue
            finished += 1
            if _free_slot(j, k, c, pid, chunk, birth, active, next_pid, end_pid, active_count):
                x[j] = 0.0
                y[j] = 0.0
    return k1, _OK, finished


def nudging_kernel(x, y, history_x, history_y, phi, ex, ey, initial, fast, kick, estimated, target_x, v0, f0,
                   alpha0, capture_radius, outer_radius, amplitude, noisy, dt,
                   pid, chunk, birth, active, next_pid, end_pid, active_count, counts, arrival,
                   z, k0, k1, max_steps):
    """Steps k0 .. k1-1 of photon nudging (eq. ``1p``) for every slot; ``outer_radius`` < 0: no wall."""
    m = history_x.shape[0]
    width = x.shape[0]
    finished = 0
    for k in range(k0, k1):
        if _count_steps(counts, active_count) == 0:
            return k, _OK, finished
        ring_x = history_x[k % m]
        ring_y = history_y[k % m]
        zk = z[k - k0]
        resync = (not fast) or ((k + 1) % _RESYNC == 0)
        for j in range(width):
            if not active[j]:
                continue
            c = chunk[j]
            xo = x[j]
            yo = y[j]
            if estimated:
                hx = xo - ring_x[j]
                hy = yo - ring_y[j]
                ring_x[j] = xo
                ring_y[j] = yo
            else:
                hx = ex[j]
                hy = ey[j]
            speed = _nudging_motility(_heading_angle(hx, hy, xo, yo, target_x), v0, f0, alpha0) * dt
            zx, zy = (zk[1, j], zk[2, j]) if noisy else (0.0, 0.0)
            xn, yn = _free_abp_move(xo, yo, ex[j], ey[j], zx, zy, speed, amplitude)
            a = zk[0, j] * kick
            phi[j] += a
            if resync:
                ex[j], ey[j] = np.cos(phi[j]), np.sin(phi[j])
            else:
                ex[j], ey[j] = _rotate_disk(ex[j], ey[j], a)
            if outer_radius >= 0.0:
                dxw = xn - target_x
                rho = np.sqrt(dxw * dxw + yn * yn)
                if rho > outer_radius:
                    scale = _outer_wall_radius(rho, outer_radius, noisy) / rho
                    xn = target_x + dxw * scale
                    yn = yn * scale
            x[j] = xn
            y[j] = yn
            if not (abs(xn) <= _BOUND and abs(yn) <= _BOUND):
                return k, _BLOW_UP, finished
            age = k - birth[j]
            inside, s = _disk_entry(xo, yo, xn, yn, target_x, 0.0, capture_radius)
            if inside or (s >= 0.0 and s <= 1.0):
                arrival[pid[j]] = (age + (0.0 if inside else s)) * dt
            elif not (max_steps > 0 and age + 1 >= max_steps):
                continue
            finished += 1
            if _free_slot(j, k, c, pid, chunk, birth, active, next_pid, end_pid, active_count):
                x[j] = 0.0
                y[j] = 0.0
                history_x[:, j] = 0.0
                history_y[:, j] = 0.0
                phi[j] = initial[0, pid[j]]
                ex[j], ey[j] = np.cos(phi[j]), np.sin(phi[j])
    return k1, _OK, finished


def free_abp_kernel(x, y, o0, o1, o2, sphere, fast, kick, v0_dt, amplitude, noisy, sums, stride, z, k0, k1):
    """Steps k0 .. k1-1 of the free ABP (eq. ``1``), adding the moments of every ``stride``-th step to ``sums``."""
    width = x.shape[0]
    rot = 3 if sphere else 1
    if k0 == 0:
        for j in range(width):
            r2 = x[j] * x[j] + y[j] * y[j]
            sums[0, 0] += x[j]
            sums[0, 1] += x[j] * x[j]
            sums[0, 2] += y[j]
            sums[0, 3] += y[j] * y[j]
            sums[0, 4] += r2
            sums[0, 5] += r2 * r2
    for k in range(k0, k1):
        zk = z[k - k0]
        resync = (not fast) or ((k + 1) % _RESYNC == 0)
        record = (k + 1) % stride == 0
        level = (k + 1) // stride
        for j in range(width):
            if sphere:
                ex, ey = o0[j], o1[j]
            else:
                ex, ey = o1[j], o2[j]
            zx, zy = (zk[rot, j], zk[rot + 1, j]) if noisy else (0.0, 0.0)
            xn, yn = _free_abp_move(x[j], y[j], ex, ey, zx, zy, v0_dt, amplitude)
            if sphere:
                o0[j], o1[j], o2[j] = _rotate_sphere(o0[j], o1[j], o2[j], zk[0, j] * kick, zk[1, j] * kick,
                                                     zk[2, j] * kick)
            else:
                a = zk[0, j] * kick
                o0[j] += a
                if resync:
                    o1[j], o2[j] = np.cos(o0[j]), np.sin(o0[j])
                else:
                    o1[j], o2[j] = _rotate_disk(o1[j], o2[j], a)
            x[j] = xn
            y[j] = yn
            if record:
                r2 = xn * xn + yn * yn
                sums[level, 0] += xn
                sums[level, 1] += xn * xn
                sums[level, 2] += yn
                sums[level, 3] += yn * yn
                sums[level, 4] += r2
                sums[level, 5] += r2 * r2


@functools.cache
def compiled() -> dict:
    """The njit-compiled kernels by name (imports numba; compiled on first call per process)."""
    import numba  # lazy: optional extra, and compiling takes seconds: only when a compiled run starts

    # numba's on-disk cache checks only the file of the cached function, not the
    # formulas it inlines from physics.py and fpe.models.kinematics; skip the cache while either is newer
    # (by more than the few seconds an installer takes to write both files).
    here = Path(__file__)
    sources = (here.parent / "physics.py", Path(kinematics.__file__))
    cache = max(p.stat().st_mtime for p in sources) <= here.stat().st_mtime + 5.0
    namespace = globals()
    for name in _FORMULAS:
        namespace[f"_{name}"] = numba.njit(cache=cache)(getattr(physics, name))
    for name in ("_count_steps", "_free_slot", "_line_arrival"):
        namespace[name] = numba.njit(cache=cache)(namespace[name])
    return {
        "delayed": numba.njit(cache=cache)(delayed_trap_kernel),
        "coarse-grained": numba.njit(cache=cache)(coarse_grained_kernel),
        "nudging": numba.njit(cache=cache)(nudging_kernel),
        "free-abp": numba.njit(cache=cache)(free_abp_kernel),
    }
