"""Independent random streams per chunk, and block-wise Gaussian noise.

Reproducibility does not depend on how chunks are distributed over workers:
chunk ``i`` always draws from ``SeedSequence(entropy=seed, spawn_key=(i,))``,
which is exactly the i-th child of ``SeedSequence(seed).spawn``, feeding an
SFC64 bit generator: first the initial orientations of all its particles, then
its blocks of normals.  The rare Brownian-bridge uniforms come from a
counter-based function of (chunk key, particle, age)
(:func:`langevin_check.physics.bridge_uniform`), with the key from the
grandchild ``spawn_key=(i, 1)``, so they do not depend on the order in which
a backend visits the particles.  Normals are generated in blocks with
``Generator.standard_normal(out=...)`` so the time loop does not allocate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NormalBlocks", "chunk_generator", "chunk_key", "restore_sfc64_states", "sfc64_states"]


def chunk_generator(seed: int, chunk_index: int) -> np.random.Generator:
    """The random generator of chunk ``chunk_index`` under root seed ``seed``.

    Parameters
    ----------
    seed : int
        Root seed of the run.
    chunk_index : int
        Index of the chunk (0-based); each index gets a statistically
        independent stream.
    """
    sequence = np.random.SeedSequence(entropy=seed, spawn_key=(chunk_index,))
    # SFC64 passes the usual statistical batteries and draws normals ~20 % faster
    # than PCG64, which matters because normals dominate the cost of a step.
    return np.random.Generator(np.random.SFC64(sequence))


def chunk_key(seed: int, chunk_index: int) -> int:
    """64-bit key of the counter-based bridge uniforms of chunk ``chunk_index``."""
    sequence = np.random.SeedSequence(entropy=seed, spawn_key=(chunk_index, 1))
    return int(sequence.generate_state(1, dtype=np.uint64)[0])


def sfc64_states(rngs: list[np.random.Generator]) -> np.ndarray | None:
    """The SFC64 states (a, b, c, counter) of ``rngs`` as a (G, 4) uint64 array, or None if one is not SFC64.

    The compiled kernels draw a chunk's normals from this state themselves, bit for bit
    as ``Generator.standard_normal`` would (:func:`langevin_check.kernels.fill_normals`);
    :func:`restore_sfc64_states` hands the advanced states back to the generators.
    """
    if not all(isinstance(rng.bit_generator, np.random.SFC64) for rng in rngs):
        return None
    states = [rng.bit_generator.state["state"]["state"] for rng in rngs]
    return np.array(states, dtype=np.uint64).reshape(len(rngs), 4)


def restore_sfc64_states(rngs: list[np.random.Generator], states: np.ndarray) -> None:
    """Set each generator of ``rngs`` to its row of ``states`` (see :func:`sfc64_states`)."""
    for rng, row in zip(rngs, states, strict=True):
        state = rng.bit_generator.state
        state["state"]["state"] = row.copy()
        rng.bit_generator.state = state


class NormalBlocks:
    """Pre-generated standard normals of shape (rows, n) per time step.

    Parameters
    ----------
    rng : numpy.random.Generator
        Stream to draw from.
    rows : int
        Independent normals per particle and step (e.g. 1 rotational + 2 translational).
    n : int
        Number of particles in the working set.
    block : int
        Steps per refill; larger blocks amortise the call overhead.
    """

    def __init__(self, rng: np.random.Generator, rows: int, n: int, block: int = 32) -> None:
        self.rng = rng
        self.rows = rows
        self.block = block
        self._buffer = np.empty((block, rows, n))
        self._next = block

    def resize(self, n: int) -> None:
        """Adapt to a compacted working set of ``n`` particles (unused normals are discarded)."""
        self._buffer = np.empty((self.block, self.rows, n))
        self._next = self.block

    def draw_block(self) -> np.ndarray:
        """A fresh block of normals, shape (block, rows, n), valid until the next call."""
        if self.rows and self._buffer.shape[2]:
            self.rng.standard_normal(out=self._buffer)
        self._next = self.block
        return self._buffer

    def draw(self) -> np.ndarray:
        """Normals of the next step, a view of shape (rows, n) valid until the next call."""
        if self._next == self.block:
            if self.rows and self._buffer.shape[2]:
                self.rng.standard_normal(out=self._buffer)
            self._next = 0
        view = self._buffer[self._next]
        self._next += 1
        return view
