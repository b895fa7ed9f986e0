r"""Rotational diffusion of the orientation vector e, in 2d (disk) and 3d (sphere).

Disk-like rotation (eq. ``1``): :math:`\dot\phi = \sqrt{2 D_R}\,\xi_R`, whose
Euler--Maruyama step is exact (additive noise); e = (cos phi, sin phi).

Spherical rotation (eqs. ``eq:3D``, ``bio1``):
:math:`\dot{\bf e} = \sqrt{2D_R}\,{\bf e}\times\xi_r`.
Each step rotates e by the random rotation vector
:math:`\omega = \sqrt{2 D_R\,dt}\,(\xi_1,\xi_2,\xi_3)` with Rodrigues' formula, which
keeps |e| = 1 to round-off and reproduces <e(t).e(0)> = exp(-2 D_R t) = exp(-t/tau_r).
Only e_x and e_y drive the in-plane motion.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DiskOrientation", "SphereOrientation", "make_orientation"]


class DiskOrientation:
    """In-plane angle phi with e = (cos phi, sin phi); consumes 1 normal per step.

    Parameters
    ----------
    phi : ndarray, shape (n,)
        Initial angles (rad).
    d_rot : float
        Rotational diffusion constant D_R (1/delta).
    dt : float
        Time step (delta).

    Notes
    -----
    phi is advanced exactly.  Instead of evaluating cos and sin of phi every
    step (the costliest part of a trap step), e is rotated by the increment
    a = sqrt(2 D_R dt) xi with cos a ~ 1 - a^2/2 + a^4/24 and sin a ~ a - a^3/6.
    The rotation angle then errs by O(a^5/120) per step (~1e-11 for the
    paper's D_R dt = 1.5e-4) and |e| drifts by O(a^6), so e is recomputed
    from phi every 256 steps.  For kick sizes sqrt(2 D_R dt) > 0.05 the exact
    cos/sin are used every step.
    """

    noise_rows = 1
    _RESYNC_EVERY = 256
    _FAST_KICK_LIMIT = 0.05

    def __init__(self, phi: np.ndarray, d_rot: float, dt: float) -> None:
        self.phi = np.array(phi, dtype=float)
        self.kick = float(np.sqrt(2.0 * d_rot * dt))
        self.fast = self.kick <= self._FAST_KICK_LIMIT
        self._steps = 0
        self._allocate(self.phi.size)
        self._resync()

    def _allocate(self, n: int) -> None:
        self.ex = np.empty(n)
        self.ey = np.empty(n)
        self._a = np.empty(n)
        self._a2 = np.empty(n)
        self._cos = np.empty(n)
        self._sin = np.empty(n)
        self._tmp = np.empty(n)

    def _resync(self) -> None:
        np.cos(self.phi, out=self.ex)
        np.sin(self.phi, out=self.ey)

    def advance(self, normals: np.ndarray) -> None:
        """Advance by one step with ``normals`` of shape (1, n)."""
        a, a2, c, s, tmp = self._a, self._a2, self._cos, self._sin, self._tmp
        np.multiply(normals[0], self.kick, out=a)
        self.phi += a
        self._steps += 1
        if not self.fast or self._steps % self._RESYNC_EVERY == 0:
            self._resync()
            return
        np.multiply(a, a, out=a2)
        np.multiply(a2, 1.0 / 24.0, out=c)
        c -= 0.5
        c *= a2
        c += 1.0
        np.multiply(a2, -1.0 / 6.0, out=s)
        s += 1.0
        s *= a
        ex, ey = self.ex, self.ey
        np.multiply(ey, s, out=tmp)
        ey *= c
        np.multiply(ex, s, out=a2)
        ey += a2
        ex *= c
        ex -= tmp

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """In-plane orientation angle (rad, unwrapped) of the given rows."""
        return self.phi[rows]

    def compact(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep`` (working-set compaction)."""
        self.phi = self.phi[keep]
        ex, ey = self.ex[keep], self.ey[keep]
        self._allocate(keep.size)
        self.ex[:], self.ey[:] = ex, ey


class SphereOrientation:
    """Unit 3-vector e on the sphere, rotated by Rodrigues' formula; 3 normals per step.

    Parameters
    ----------
    e : ndarray, shape (3, n)
        Initial unit vectors.
    d_rot : float
        Rotational diffusion constant D_R = 1/(2 tau_r) (1/delta).
    dt : float
        Time step (delta).
    """

    noise_rows = 3

    def __init__(self, e: np.ndarray, d_rot: float, dt: float) -> None:
        self.e = np.array(e, dtype=float)
        self.kick = np.sqrt(2.0 * d_rot * dt)

    @property
    def ex(self) -> np.ndarray:
        """x-component of e."""
        return self.e[0]

    @property
    def ey(self) -> np.ndarray:
        """y-component of e."""
        return self.e[1]

    def advance(self, normals: np.ndarray) -> None:
        """Rotate e by omega = kick * normals (shape (3, n))."""
        omega = normals * self.kick
        theta2 = np.einsum("ij,ij->j", omega, omega)
        theta = np.sqrt(theta2)
        cos_t = np.cos(theta)
        # theta > 0 with probability one; the floor only guards the division.
        safe = np.maximum(theta, 1e-300)
        sin_over = np.sin(theta) / safe
        one_minus_cos_over = (1.0 - cos_t) / np.maximum(theta2, 1e-300)
        e = self.e
        cross = np.cross(omega, e, axis=0)
        dot = np.einsum("ij,ij->j", omega, e)
        self.e = e * cos_t + cross * sin_over + omega * (dot * one_minus_cos_over)

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Azimuth atan2(e_y, e_x) of the given rows (rad)."""
        return np.arctan2(self.e[1, rows], self.e[0, rows])

    def compact(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep``."""
        self.e = self.e[:, keep]


def make_orientation(rng: np.random.Generator, n: int, rotation: str, d_rot: float, dt: float,
                     phi0: float | None):
    """Initial orientations: uniform on the circle/sphere, or pointing along angle ``phi0``.

    For 3d rotation ``phi0`` means e(0) = (cos phi0, sin phi0, 0), in the plane.
    """
    if rotation == "2d":
        phi = rng.uniform(0.0, 2.0 * np.pi, n) if phi0 is None else np.full(n, float(phi0))
        return DiskOrientation(phi, d_rot, dt)
    if phi0 is None:
        e = rng.standard_normal((3, n))
        e /= np.sqrt(np.einsum("ij,ij->j", e, e))
    else:
        e = np.zeros((3, n))
        e[0], e[1] = np.cos(phi0), np.sin(phi0)
    return SphereOrientation(e, d_rot, dt)
