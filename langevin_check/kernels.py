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

Kernel contract: ``kernel(..., z, states, k0, k1, max_steps)`` runs steps
k0 .. k1-1 and returns ``(k_end, status, finished)``: the first step not run, a
status code of :mod:`langevin_check.engine` and the number of particles that
finished.  With an empty ``states``, ``z`` is the group's block of normals
(k1 - k0, rows, W) drawn by numpy; with the chunks' SFC64 states (G, 4), ``z``
is a scratch block into which the kernel draws each chunk's normals itself
(:func:`fill_normals`, numpy's ziggurat on numpy's SFC64, bit for bit), just
before running that chunk's steps.  The chunks of a group share no state, so
the kernels run them one after the other (the block of a chunk of 512 slots
stays in cache) and report a failure at the earliest step of any chunk.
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

# uint64 constants of the in-kernel SFC64 generator and ziggurat (typed, so that numba keeps uint64 arithmetic).
_U1, _U3, _U8, _U11, _U24, _U40 = (np.uint64(v) for v in (1, 3, 8, 11, 24, 40))
_U255 = np.uint64(0xFF)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
# numpy's ziggurat tables for float64 normals; compiled() binds them (numba carries numpy's tables).
_ZIG_K = np.zeros(256, dtype=np.uint64)
_ZIG_W = np.zeros(256)
_ZIG_F = np.zeros(256)
_ZIG_R = 3.6541528853610088
_ZIG_INV_R = 1.0 / _ZIG_R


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


def _free_slot(j, k, c, pid, birth, active, next_pid, end_pid, active_count):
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


def _sfc64_next(a, b, c, w):
    """One output of numpy's SFC64 bit generator and its next state (a, b, c, counter w)."""
    out = a + b + w
    return out, b ^ (b >> _U11), c + (c << _U3), ((c << _U24) | (c >> _U40)) + out, w + _U1


def _unit_double(r):
    """numpy's next_double: the top 53 bits of a 64-bit output as a double in [0, 1)."""
    return np.float64(np.int64(r >> _U11)) * (1.0 / 9007199254740992.0)


def _standard_normal(a, b, c, w):
    """numpy's ``Generator.standard_normal`` (256-level ziggurat) on the SFC64 state (a, b, c, w).

    The same operations, tables and order of 64-bit draws as numpy's
    ``random_standard_normal``, so the value and the new state are bit for bit
    those of numpy; returns (z, a, b, c, w).  The state lives in registers
    instead of behind numpy's per-draw function pointer.
    """
    while True:
        r, a, b, c, w = _sfc64_next(a, b, c, w)
        idx = np.intp(r & _U255)
        r >>= _U8
        rabs = (r >> _U1) & _MANTISSA
        x = np.float64(np.int64(rabs)) * _ZIG_W[idx]  # rabs < 2**52: the signed conversion is exact
        if r & _U1:
            x = -x
        if rabs < _ZIG_K[idx]:
            return x, a, b, c, w
        if idx == 0:
            while True:
                r1, a, b, c, w = _sfc64_next(a, b, c, w)
                r2, a, b, c, w = _sfc64_next(a, b, c, w)
                xx = -_ZIG_INV_R * np.log1p(-_unit_double(r1))
                yy = -np.log1p(-_unit_double(r2))
                if yy + yy > xx * xx:
                    return (-(_ZIG_R + xx) if (rabs >> _U8) & _U1 else _ZIG_R + xx), a, b, c, w
        else:
            r1, a, b, c, w = _sfc64_next(a, b, c, w)
            if (_ZIG_F[idx - 1] - _ZIG_F[idx]) * _unit_double(r1) + _ZIG_F[idx] < np.exp(-0.5 * x * x):
                return x, a, b, c, w


def fill_normals(states, c, out, steps, rows, width):
    """out[:steps, :rows, :width] = the next normals of stream ``c``, in C order.

    Exactly what ``Generator.standard_normal(out=block)`` gives for a C-ordered
    ``block`` of shape (steps, rows, width) on the SFC64 generator whose state is
    ``states[c]`` (updated in place).
    """
    a, b, s, w = states[c, 0], states[c, 1], states[c, 2], states[c, 3]
    for k in range(steps):
        for r in range(rows):
            for j in range(width):
                out[k, r, j], a, b, s, w = _standard_normal(a, b, s, w)
    states[c, 0], states[c, 1], states[c, 2], states[c, 3] = a, b, s, w


def _chunk_normals(z, states, c, start, steps, width):
    """Column of slot ``start`` in ``z`` for chunk c, drawing the chunk's block into ``z`` first if ``states`` is set.

    With ``states`` (shape (G, 4)), ``z`` is a scratch block that receives chunk c's
    (steps, rows, width) normals, so its slot ``start`` is column 0; with an empty
    ``states``, ``z`` is the group's block of normals drawn by numpy.
    """
    if states.shape[0] == 0:
        return 0
    fill_normals(states, c, z, steps, z.shape[1], width)
    return start


# The delayed, coarse-grained and nudging kernels repeat the same chunk loop around their own
# _*_chunk function: one shared driver would take the chunk function as an argument, and numba
# does not cache a function with first-class function arguments on disk (each process would
# recompile it).
def delayed_trap_kernel(x, y, history, o0, o1, o2, initial, sphere, fast, kick, beta, v0_dt, eta0_dt,
                        amplitude, noisy, target, x_min, has_wall, clip_raise, dt,
                        pid, birth, active, next_pid, end_pid, offset, active_count, counts, keys, widths,
                        arrival, z, states, k0, k1, max_steps):
    """Steps k0 .. k1-1 of the delayed trap (eqs. ``bl``/``bio1``) for every slot, chunk by chunk.

    Orientation arrays: (phi, e_x, e_y) for disk rotation (``sphere`` False),
    (e_x, e_y, e_z) on the sphere; ``initial`` (1 or 3, P) per group particle.
    Chunks share nothing but the arrays they index, so each runs its steps in
    turn; a failure reports the earliest (step, slot) as a step-by-step loop would.
    """
    k_end, limit, status, finished, start = k0, k1, _OK, 0, 0
    for c in range(widths.shape[0]):
        stop = start + widths[c]
        if active_count[c] > 0:
            col = _chunk_normals(z, states, c, start, k1 - k0, widths[c])
            k, code, done = _delayed_trap_chunk(
                x, y, history, o0, o1, o2, initial, sphere, fast, kick, beta, v0_dt, eta0_dt, amplitude, noisy,
                target, x_min, has_wall, clip_raise, dt, pid, birth, active, next_pid, end_pid, offset,
                active_count, counts, keys, arrival, z, col, c, start, stop, k0, limit, max_steps)
            finished += done
            k_end = max(k_end, k)
            if code != _OK:
                status, limit = code, k
        start = stop
    return (limit if status != _OK else k_end), status, finished


def _delayed_trap_chunk(x, y, history, o0, o1, o2, initial, sphere, fast, kick, beta, v0_dt, eta0_dt,
                        amplitude, noisy, target, x_min, has_wall, clip_raise, dt,
                        pid, birth, active, next_pid, end_pid, offset, active_count, counts, keys,
                        arrival, z, col, c, start, stop, k0, k1, max_steps):
    """Steps k0 .. k1-1 of chunk c (slots start .. stop-1; slot j reads the normals z[:, :, j - col])."""
    m = history.shape[0]
    rot = 3 if sphere else 1
    variance = amplitude * amplitude
    # Below this x no arrival (nor bridge crossing) is possible this step (see _line_arrival).
    reach = target - _REACH * np.sqrt(variance)
    finished = 0
    for k in range(k0, k1):
        if active_count[c] == 0:
            return k, _OK, finished
        counts[c, 0] += active_count[c]
        ring = history[k % m]
        zk = z[k - k0]
        resync = (not fast) or ((k + 1) % _RESYNC == 0)
        for j in range(start, stop):
            if not active[j]:
                continue
            i = j - col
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
            zx, zy = (zk[rot, i], zk[rot + 1, i]) if noisy else (0.0, 0.0)
            xn, yn = _delayed_trap_move(xo, yo, lag, intensity, ex, ey, zx, zy, v0_dt, eta0_dt, amplitude)
            if sphere:
                o0[j], o1[j], o2[j] = _rotate_sphere(o0[j], o1[j], o2[j], zk[0, i] * kick, zk[1, i] * kick,
                                                     zk[2, i] * kick)
            else:
                a = zk[0, i] * kick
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
            if _free_slot(j, k, c, pid, birth, active, next_pid, end_pid, active_count):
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
                          pid, birth, active, next_pid, end_pid, offset, active_count, counts, keys, widths,
                          arrival, z, states, k0, k1, max_steps):
    """Steps k0 .. k1-1 of the coarse-grained model (eq. ``flf``) for every slot, chunk by chunk."""
    k_end, limit, status, finished, start = k0, k1, _OK, 0, 0
    for c in range(widths.shape[0]):
        stop = start + widths[c]
        if active_count[c] > 0:
            col = _chunk_normals(z, states, c, start, k1 - k0, widths[c])
            k, code, done = _coarse_grained_chunk(
                x, y, drift_dt, eta0_dt, amplitude, target, x_min, has_wall, dt, pid, birth, active, next_pid,
                end_pid, offset, active_count, counts, keys, arrival, z, col, c, start, stop, k0, limit, max_steps)
            finished += done
            k_end = max(k_end, k)
            if code != _OK:
                status, limit = code, k
        start = stop
    return (limit if status != _OK else k_end), status, finished


def _coarse_grained_chunk(x, y, drift_dt, eta0_dt, amplitude, target, x_min, has_wall, dt,
                          pid, birth, active, next_pid, end_pid, offset, active_count, counts, keys,
                          arrival, z, col, c, start, stop, k0, k1, max_steps):
    """Steps k0 .. k1-1 of chunk c of the coarse-grained model (see _delayed_trap_chunk)."""
    variance = amplitude * amplitude
    finished = 0
    for k in range(k0, k1):
        if active_count[c] == 0:
            return k, _OK, finished
        counts[c, 0] += active_count[c]
        zk = z[k - k0]
        for j in range(start, stop):
            if not active[j]:
                continue
            i = j - col
            xo = x[j]
            xn, yn = _coarse_grained_move(xo, y[j], zk[0, i], zk[1, i], drift_dt, eta0_dt, amplitude)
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
            if _free_slot(j, k, c, pid, birth, active, next_pid, end_pid, active_count):
                x[j] = 0.0
                y[j] = 0.0
    return k1, _OK, finished


def nudging_kernel(x, y, history_x, history_y, phi, ex, ey, initial, fast, kick, estimated, target_x, v0, f0,
                   alpha0, capture_radius, outer_radius, amplitude, noisy, dt,
                   pid, birth, active, next_pid, end_pid, active_count, counts, widths, arrival,
                   z, states, k0, k1, max_steps):
    """Steps k0 .. k1-1 of photon nudging (eq. ``1p``) for every slot, chunk by chunk; ``outer_radius`` < 0: no wall."""
    k_end, limit, status, finished, start = k0, k1, _OK, 0, 0
    for c in range(widths.shape[0]):
        stop = start + widths[c]
        if active_count[c] > 0:
            col = _chunk_normals(z, states, c, start, k1 - k0, widths[c])
            k, code, done = _nudging_chunk(
                x, y, history_x, history_y, phi, ex, ey, initial, fast, kick, estimated, target_x, v0, f0, alpha0,
                capture_radius, outer_radius, amplitude, noisy, dt, pid, birth, active, next_pid, end_pid,
                active_count, counts, arrival, z, col, c, start, stop, k0, limit, max_steps)
            finished += done
            k_end = max(k_end, k)
            if code != _OK:
                status, limit = code, k
        start = stop
    return (limit if status != _OK else k_end), status, finished


def _nudging_chunk(x, y, history_x, history_y, phi, ex, ey, initial, fast, kick, estimated, target_x, v0, f0,
                   alpha0, capture_radius, outer_radius, amplitude, noisy, dt,
                   pid, birth, active, next_pid, end_pid, active_count, counts, arrival,
                   z, col, c, start, stop, k0, k1, max_steps):
    """Steps k0 .. k1-1 of chunk c of photon nudging (see _delayed_trap_chunk)."""
    m = history_x.shape[0]
    finished = 0
    for k in range(k0, k1):
        if active_count[c] == 0:
            return k, _OK, finished
        counts[c, 0] += active_count[c]
        ring_x = history_x[k % m]
        ring_y = history_y[k % m]
        zk = z[k - k0]
        resync = (not fast) or ((k + 1) % _RESYNC == 0)
        for j in range(start, stop):
            if not active[j]:
                continue
            i = j - col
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
            zx, zy = (zk[1, i], zk[2, i]) if noisy else (0.0, 0.0)
            xn, yn = _free_abp_move(xo, yo, ex[j], ey[j], zx, zy, speed, amplitude)
            a = zk[0, i] * kick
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
            if _free_slot(j, k, c, pid, birth, active, next_pid, end_pid, active_count):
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
    try:
        # lazy: numpy's ziggurat tables as numba's Generator support carries them (a private module).
        from numba.np.random import _constants as tables
    except ImportError:
        normals = False
    else:
        namespace.update(_ZIG_K=tables.ki_double, _ZIG_W=tables.wi_double, _ZIG_F=tables.fi_double,
                         _ZIG_R=float(tables.ziggurat_nor_r), _ZIG_INV_R=float(tables.ziggurat_nor_inv_r))
        normals = True
    for name in _FORMULAS:
        namespace[f"_{name}"] = numba.njit(cache=cache)(getattr(physics, name))
    for name in ("_free_slot", "_line_arrival", "_sfc64_next", "_unit_double", "_standard_normal"):
        namespace[name] = numba.njit(cache=cache)(namespace[name])
    for name in ("fill_normals", "_chunk_normals", "_delayed_trap_chunk", "_coarse_grained_chunk", "_nudging_chunk"):
        namespace[name] = numba.njit(cache=cache)(namespace[name])
    return {
        "delayed": numba.njit(cache=cache)(delayed_trap_kernel),
        "coarse-grained": numba.njit(cache=cache)(coarse_grained_kernel),
        "nudging": numba.njit(cache=cache)(nudging_kernel),
        "free-abp": numba.njit(cache=cache)(free_abp_kernel),
        "fill_normals": fill_normals,
        # True: the kernels can draw their normals themselves (SFC64 streams, bit for bit numpy's).
        "in_kernel_normals": normals,
    }
