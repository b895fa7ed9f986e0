r"""Rotational diffusion of the orientation vector e, in 2d (disk) and 3d (sphere).

Disk-like rotation (eq. ``1``): :math:`\dot\phi = \sqrt{2 D_R}\,\xi_R`, whose
Euler--Maruyama step is exact (additive noise); e = (cos phi, sin phi).

Spherical rotation (eqs. ``eq:3D``, ``bio1``):
:math:`\dot{\bf e} = \sqrt{2D_R}\,{\bf e}\times\xi_r`.
Each step rotates e by the random rotation vector
:math:`\omega = \sqrt{2 D_R\,dt}\,(\xi_1,\xi_2,\xi_3)` with Rodrigues' formula
(:func:`langevin_check.physics.rotate_sphere`), which keeps |e| = 1 to
round-off and reproduces <e(t).e(0)> = exp(-2 D_R t) = exp(-t/tau_r).
Only e_x and e_y drive the in-plane motion.

Initial orientations are drawn per particle when a chunk is created
(:func:`initial_orientations`), so a particle that enters a working-set slot
late starts from its own orientation whatever slot or step it gets.
"""

from __future__ import annotations

import functools

import numpy as np

from .physics import rotate_disk, rotate_sphere

__all__ = ["DiskOrientation", "SphereOrientation", "initial_orientations", "make_orientation"]

#: Disk rotation: e is recomputed from phi every this many steps (see DiskOrientation).
RESYNC_EVERY = 256
#: Disk rotation: kicks sqrt(2 D_R dt) above this use exact cos/sin every step.
FAST_KICK_LIMIT = 0.05
#: Disk rotation: a working set of at most this many rows may rotate e through a whole block of
#: steps in one call (see DiskOrientation.prepare); wider ones rotate step by step, which is faster there.
WHOLE_BLOCK_ROWS = 256


@functools.cache
def complex_rotation_exact() -> bool:
    """Whether numpy's complex ``multiply.accumulate`` along axis 0 is the rotation of :func:`rotate_disk`.

    The product (e_x + i e_y)(c + i s) is (e_x c - e_y s) + i (e_x s + e_y c), the
    operations of the rotation (``+`` and ``*`` commute exactly); a build whose complex
    loop fuses the products (FMA) or reorders them differs in the last bit on almost
    every element.  Checked once on random rotations of the shapes blocks use (33 rows of
    1 ... WHOLE_BLOCK_ROWS columns: numpy's inner loops may take other code paths for short,
    odd or SIMD-width rows).
    """
    rng = np.random.default_rng(12345)
    steps = 32
    for width in (1, 3, 8, 61, WHOLE_BLOCK_ROWS - 1, WHOLE_BLOCK_ROWS):
        c, s = 1.0 - 1e-4 * rng.random((steps, width)), 1e-2 * rng.standard_normal((steps, width))
        turns = np.empty((steps + 1, width), dtype=complex)
        turns.real[0], turns.imag[0] = np.cos(rng.uniform(0.0, 6.3, width)), np.sin(rng.uniform(0.0, 6.3, width))
        turns.real[1:], turns.imag[1:] = c, s
        headings = np.multiply.accumulate(turns, axis=0)
        ex, ey = turns.real[0].copy(), turns.imag[0].copy()
        for k in range(steps):
            ex, ey = ex * c[k] - ey * s[k], ey * c[k] + ex * s[k]
            if not (np.array_equal(headings.real[k + 1], ex) and np.array_equal(headings.imag[k + 1], ey)):
                return False
    return True


class DiskOrientation:
    """In-plane angle phi with e = (cos phi, sin phi); consumes 1 normal per step.

    Parameters
    ----------
    width : int
        Number of working-set rows.
    d_rot : float
        Rotational diffusion constant D_R (1/delta).
    dt : float
        Time step (delta).

    Notes
    -----
    phi is advanced exactly.  Instead of evaluating cos and sin of phi every
    step (the costliest part of a trap step), e is rotated by the increment
    a = sqrt(2 D_R dt) xi with :func:`~langevin_check.physics.rotate_disk`.
    The rotation angle then errs by O(a^5/120) per step (~1e-11 for the
    paper's D_R dt = 1.5e-4) and |e| drifts by O(a^6), so e is recomputed
    from phi after every 256th step of the run (the same steps for every row
    and both backends).  For kicks sqrt(2 D_R dt) > 0.05 the exact cos/sin
    are used every step.
    """

    noise_rows = 1

    def __init__(self, width: int, d_rot: float, dt: float) -> None:
        self.kick = float(np.sqrt(2.0 * d_rot * dt))
        self.fast = self.kick <= FAST_KICK_LIMIT
        self.phi = np.zeros(width)
        # e = (e_x, e_y) stacked, so that a step's products are one numpy call for both rows;
        # a step writes the new e into the spare array and swaps (old references keep old values).
        self.e = np.zeros((2, width))
        self.e[0] = 1.0
        self._allocate(width)
        self._block: tuple[int, np.ndarray, np.ndarray | None, np.ndarray | None] | None = None
        # Row 0: phi at the block's start; rows 1..: a, cos and sin factors, a^2 of the block's steps.
        self._factors = np.empty((4, 0, 0))
        # A whole block's (first step, phi, e as e_x + i e_y) at the start of each of its steps and after the
        # last (see prepare); the turns (c + i s) of its steps; the block row phi currently is.
        self.whole: tuple[int, np.ndarray, np.ndarray] | None = None
        self._turns = np.empty((0, 0), dtype=complex)
        self._row = 0

    def _allocate(self, width: int) -> None:
        self._spare, self._product = np.empty((2, width)), np.empty((2, width))

    @property
    def ex(self) -> np.ndarray:
        """x-component of e (a view)."""
        return self.e[0]

    @property
    def ey(self) -> np.ndarray:
        """y-component of e (a view)."""
        return self.e[1]

    def prepare(self, pieces: list[tuple[int, np.ndarray]], step: int, whole: bool = False) -> None:
        """Precompute the increments a (and the rotation's cos/sin factors) of steps ``step`` ..

        ``pieces`` holds (first row, normals of shape (steps, width)) per chunk, together
        covering every row.  The per-step work of :meth:`advance` then shrinks to a few
        in-place products (numpy's per-call overhead dominates a narrow working set); the
        numbers are those of :func:`~langevin_check.physics.small_angle_cos_sin` and
        :func:`~langevin_check.physics.rotate_disk`, the same operations in the same order,
        here in place on arrays kept from block to block.

        With ``whole`` (nobody else changes phi or e during the block), a working set of at
        most :data:`WHOLE_BLOCK_ROWS` rows gets the block's whole trajectory at once
        (:attr:`whole`): phi by one ``add.accumulate`` and e by one complex
        ``multiply.accumulate`` of the turns c + i s (the same sums and products, in step
        order; only where :func:`complex_rotation_exact` holds).
        """
        steps, width = pieces[0][1].shape[0], self.phi.size
        self.whole = None
        if self._factors.shape != (4, steps + 1, width):
            self._factors = np.empty((4, steps + 1, width))
        a, c, s, a2 = self._factors[:, 1:]
        for start, normals in pieces:
            np.multiply(normals, self.kick, out=a[:, start:start + normals.shape[1]])
        if not self.fast:
            self._block = (step, a, None, None)
            return
        # small_angle_cos_sin: c = 1 + a2 (a2 / 24 - 1/2), s = a (1 - a2 / 6), with a2 = a a.
        np.multiply(a, a, out=a2)
        np.multiply(a2, 1.0 / 24.0, out=c)
        c -= 0.5
        c *= a2
        c += 1.0
        np.multiply(a2, 1.0 / 6.0, out=s)
        np.subtract(1.0, s, out=s)
        s *= a
        self._block = (step, a, c, s)
        # (A resynchronisation step can only be the block's last: cos/sin then replace its product.)
        resync_inside = RESYNC_EVERY - 1 - step % RESYNC_EVERY < steps - 1
        if whole and width <= WHOLE_BLOCK_ROWS and not resync_inside and complex_rotation_exact():
            self._whole_block(step, c, s)

    def _whole_block(self, step: int, c: np.ndarray, s: np.ndarray) -> None:
        """phi and e at every step of the block starting at ``step`` (see :meth:`prepare`)."""
        steps, width = c.shape
        increments = self._factors[0]
        increments[0] = self.phi
        if self._turns.shape != (steps + 1, width):
            self._turns = np.empty((steps + 1, width), dtype=complex)
            self._phis, self._headings = np.empty((steps + 1, width)), np.empty((steps + 1, width), dtype=complex)
        turns, phis, headings = self._turns, self._phis, self._headings
        np.add.accumulate(increments, axis=0, out=phis)
        turns.real[0], turns.imag[0] = self.e
        turns.real[1:], turns.imag[1:] = c, s
        np.multiply.accumulate(turns, axis=0, out=headings)
        if (step + steps) % RESYNC_EVERY == 0:  # the block's last step is a resynchronisation step
            np.cos(phis[steps], out=headings.real[steps])
            np.sin(phis[steps], out=headings.imag[steps])
        self.whole, self._row, self.phi = (step, phis, headings), 0, phis[0]

    def fresh(self, rows: np.ndarray, initial: np.ndarray) -> None:
        """Start rows ``rows`` from the initial angles ``initial`` (shape (1, k))."""
        self.phi[rows] = initial[0]
        self.e[0, rows] = np.cos(initial[0])
        self.e[1, rows] = np.sin(initial[0])
        whole, i = self.whole, self._row
        if whole is not None and i < whole[1].shape[0] - 1:
            # The rest of the block's trajectory of these rows, from their new start.
            step, phis, headings = whole
            increments = self._factors[0][i:, rows]
            increments[0] = initial[0]
            phis[i:, rows] = np.add.accumulate(increments, axis=0)
            turns = self._turns[i:, rows]
            turns.real[0], turns.imag[0] = self.e[0, rows], self.e[1, rows]
            headings[i:, rows] = np.multiply.accumulate(turns, axis=0)
            last = phis.shape[0] - 1
            if (step + last) % RESYNC_EVERY == 0:
                resync = np.empty(rows.size, dtype=complex)
                resync.real, resync.imag = np.cos(phis[last, rows]), np.sin(phis[last, rows])
                headings[last, rows] = resync

    def advance(self, normals: np.ndarray, step: int) -> None:
        """Advance step ``step`` (0-based) with ``normals`` of shape (1, n)."""
        whole = self.whole
        if whole is not None and 0 <= step - whole[0] < whole[1].shape[0] - 1:
            # The block's trajectory is known: phi moves one row on; e is copied out after the last step.
            self._row = i = step - whole[0] + 1
            self.phi = whole[1][i]
            if i == whole[1].shape[0] - 1:
                self.e[0], self.e[1] = whole[2].real[i], whole[2].imag[i]
            return
        block = self._block
        new = self._spare
        if block is not None and 0 <= step - block[0] < block[1].shape[0]:
            i = step - block[0]
            self.phi += block[1][i]
            if not self.fast or (step + 1) % RESYNC_EVERY == 0:
                np.cos(self.phi, out=new[0])
                np.sin(self.phi, out=new[1])
            else:
                # rotate_disk with the block's factors: e' = (e_x c - e_y s, e_y c + e_x s).
                product = self._product
                np.multiply(self.e, block[2][i], out=new)
                np.multiply(self.e[::-1], block[3][i], out=product)
                new[0] -= product[0]
                new[1] += product[1]
        else:
            a = normals[0] * self.kick
            self.phi += a
            if not self.fast or (step + 1) % RESYNC_EVERY == 0:
                new[0], new[1] = np.cos(self.phi), np.sin(self.phi)
            else:
                new[0], new[1] = rotate_disk(self.e[0], self.e[1], a)
        self._spare, self.e = self.e, new

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """In-plane orientation angle (rad, unwrapped) of the given rows."""
        return self.phi[rows]

    def compact(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep`` (working-set compaction)."""
        self.phi, self.e = self.phi[keep], np.take(self.e, keep, axis=1)
        self._allocate(keep.size)
        self._block = self.whole = None


class SphereOrientation:
    """Unit 3-vector e on the sphere, rotated by Rodrigues' formula; 3 normals per step.

    Parameters
    ----------
    width : int
        Number of working-set rows.
    d_rot : float
        Rotational diffusion constant D_R = 1/(2 tau_r) (1/delta).
    dt : float
        Time step (delta).
    """

    noise_rows = 3

    def __init__(self, width: int, d_rot: float, dt: float) -> None:
        self.kick = float(np.sqrt(2.0 * d_rot * dt))
        self.e = np.zeros((3, width))
        self.e[0] = 1.0

    @property
    def ex(self) -> np.ndarray:
        """x-component of e."""
        return self.e[0]

    @property
    def ey(self) -> np.ndarray:
        """y-component of e."""
        return self.e[1]

    def fresh(self, rows: np.ndarray, initial: np.ndarray) -> None:
        """Start rows ``rows`` from the unit vectors ``initial`` (shape (3, k))."""
        self.e[:, rows] = initial

    def advance(self, normals: np.ndarray, step: int) -> None:
        """Rotate e by omega = kick * normals (shape (3, n))."""
        k = self.kick
        e = self.e
        self.e = np.array(rotate_sphere(e[0], e[1], e[2], normals[0] * k, normals[1] * k, normals[2] * k))

    def angle(self, rows: np.ndarray) -> np.ndarray:
        """Azimuth atan2(e_y, e_x) of the given rows (rad)."""
        return np.arctan2(self.e[1, rows], self.e[0, rows])

    def compact(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep``."""
        self.e = np.take(self.e, keep, axis=1)


def initial_orientations(rng: np.random.Generator, count: int, rotation: str,
                         phi0: float | None) -> np.ndarray:
    """Initial orientations of ``count`` particles: angles (1, count) in 2d, unit vectors (3, count) in 3d.

    Uniform on the circle/sphere, or along angle ``phi0`` (in 3d: e(0) = (cos phi0, sin phi0, 0)).
    """
    if rotation == "2d":
        phi = rng.uniform(0.0, 2.0 * np.pi, count) if phi0 is None else np.full(count, float(phi0))
        return phi[np.newaxis, :]
    if phi0 is None:
        e = rng.standard_normal((3, count))
        e /= np.sqrt(np.einsum("ij,ij->j", e, e))
        return e
    e = np.zeros((3, count))
    e[0], e[1] = np.cos(phi0), np.sin(phi0)
    return e


def make_orientation(rotation: str, width: int, d_rot: float, dt: float):
    """The orientation process of ``width`` rows for ``rotation`` in {"2d", "3d"}."""
    if rotation == "2d":
        return DiskOrientation(width, d_rot, dt)
    return SphereOrientation(width, d_rot, dt)
