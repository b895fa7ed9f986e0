r"""Face-flux weights of the finite-volume schemes.

On a face between cells L and R at centre distance d, with conservative
velocity V = A - d_k D_kk and face diffusion D, every scheme writes the flux as

.. math::  J = \alpha\,\psi_L - \gamma\,\psi_R .

* ``"sg"`` -- Scharfetter--Gummel (exponential fitting): alpha = (D/d) B(-Pe),
  gamma = (D/d) B(Pe), Pe = V d / D, with the Bernoulli function
  B(z) = z / (e^z - 1).  Exact for the stationary zero-flux profile of a
  constant V/D between the two centres; reduces to first-order upwinding where
  D = 0 and to central differencing as Pe -> 0.  alpha, gamma >= 0, so the
  generator is an M-matrix.
* ``"upwind"`` -- alpha = max(V, 0) + D/d, gamma = max(-V, 0) + D/d (also an M-matrix,
  first order, more numerical diffusion).
* ``"central"`` -- alpha = V/2 + D/d, gamma = -V/2 + D/d: second order but not
  positive for |Pe| > 2; a reference for tests only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validation import require_choice

__all__ = ["SCHEMES", "bernoulli", "face_weights"]

SCHEMES = ("sg", "upwind", "central")

FloatArray = NDArray[np.float64]


def bernoulli(z: NDArray[np.float64]) -> FloatArray:
    """Overflow-safe Bernoulli function B(z) = z / (exp(z) - 1), with B(0) = 1.

    For z > 0 it is evaluated as z exp(-z) / (1 - exp(-z)) so that exp never
    overflows (exp(-z) underflowing to 0 gives the correct limit B -> 0); near
    0 the series 1 - z/2 + z^2/12 avoids 0/0.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    small = np.abs(z) < 1e-6
    pos = (z > 0) & ~small
    neg = (z < 0) & ~small
    zs = z[small]
    with np.errstate(under="ignore"):  # z^2 of a tiny |z| may underflow to 0: harmless
        out[small] = 1.0 - 0.5 * zs + zs * zs / 12.0
        zp = z[pos]
        emz = np.exp(-zp)
        out[pos] = zp * emz / (-np.expm1(-zp))
    zn = z[neg]
    out[neg] = zn / np.expm1(zn)
    return out


def face_weights(
    velocity: FloatArray, diffusion: FloatArray, distance: FloatArray, scheme: str
) -> tuple[FloatArray, FloatArray]:
    """Flux weights (alpha, gamma) with J = alpha psi_L - gamma psi_R on each face.

    Parameters
    ----------
    velocity : ndarray
        Conservative face velocity V (positive from L to R), any shape.
    diffusion : ndarray
        Face diffusion coefficient D >= 0, same shape.
    distance : ndarray
        Distance d > 0 between the two cell centres, broadcastable.
    scheme : {"sg", "upwind", "central"}
        The flux approximation.
    """
    require_choice("scheme", scheme, SCHEMES)
    v = np.asarray(velocity, dtype=float)
    dif = np.asarray(diffusion, dtype=float)
    d = np.broadcast_to(np.asarray(distance, dtype=float), v.shape)
    vpos, vneg = np.maximum(v, 0.0), np.maximum(-v, 0.0)
    if scheme == "upwind":
        return vpos + dif / d, vneg + dif / d
    if scheme == "central":
        return 0.5 * v + dif / d, -0.5 * v + dif / d
    alpha = np.array(vpos, dtype=float)  # not .copy(): 0-d inputs (1-D boundary) stay arrays
    gamma = np.array(vneg, dtype=float)
    diffusive = dif > 0.0
    if np.any(diffusive):
        dd = dif[diffusive] / d[diffusive]
        with np.errstate(under="ignore"):  # tiny Pe, (D/d) B(Pe ~ 700): harmless subnormals
            pe = v[diffusive] / dd
            alpha[diffusive] = dd * bernoulli(-pe)
            gamma[diffusive] = dd * bernoulli(pe)
    return alpha, gamma
