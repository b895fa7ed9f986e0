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
* ``"sg-upwind3"`` -- Scharfetter--Gummel wherever D > 0 on the face; on
  pure-advection faces (D = 0, e.g. x and y with D_T = 0) the upwind value is
  replaced by the kappa = 1/3 upwind-biased reconstruction

  .. math::  \psi_f = \psi_U + (q_f - q_U)\Big[\tfrac{1-\kappa}{2}\,
             \frac{\psi_U - \psi_{UU}}{q_U - q_{UU}}
             + \tfrac{1+\kappa}{2}\,\frac{\psi_D - \psi_U}{q_D - q_U}\Big]

  (U upwind, UU the next upwind, D downwind; third-order flux on uniform
  cells, second order on stretched ones).  It is linear, so the generator is
  still one sparse matrix, but it has negative off-diagonal entries: it is
  *not* an M-matrix, transients can undershoot at steep fronts, and the
  forward solvers' negativity check applies.  Meant for steady (MFPT,
  splitting) solves of D_T = 0 transport, where first-order upwinding adds a
  numerical diffusion |V| dq / 2 comparable with the physical one.  Where the
  far-upwind cell is missing (a wall behind the upwind cell) kappa = 1
  (interpolation) is used, into an absorbing cell kappa = -1 (extrapolation),
  and faces towards inactive cells keep the first-order flux.  The adjoint
  weights at those cells do not sum to zero, so MFPTs are first order next
  to walls and crossing faces (measured: 1-D transport into a crossing
  region, error 5e-2 ... 3e-3 at n = 20 ... 320); only with absorbing domain
  ends is the interior order reached.  Sink rates can be negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fpe.engine.checks import require_choice

__all__ = ["SCHEMES", "SCHEME_TABLE", "UPWIND3_KAPPA", "Scheme", "bernoulli", "face_weights", "scheme_spec",
           "upwind3_weights"]


@dataclass(frozen=True)
class Scheme:
    """What a face-flux scheme name means to the assembly (the one place a name is interpreted).

    Attributes
    ----------
    name : str
        The public name (``scheme=`` of :func:`fpe.assemble_generator`).
    two_point : {"sg", "upwind", "central"}
        The two-point weights (alpha, gamma) on every face.
    upwind3 : bool
        Whether the kappa reconstruction corrects the pure-advection (D = 0) faces.
    fitted_cut_faces : bool
        Whether diffusive faces into a callable region get the exponentially
        fitted Shortley--Weller rates of :mod:`fpe.engine.cutfaces` with
        ``region_boundary="crossing"`` (they are Scharfetter--Gummel's, so only
        for the SG family).
    """

    name: str
    two_point: str
    upwind3: bool = False
    fitted_cut_faces: bool = False


#: Every scheme by name; :data:`SCHEMES` lists the names in documentation order.
SCHEME_TABLE: dict[str, Scheme] = {
    "sg": Scheme("sg", "sg", fitted_cut_faces=True),
    "upwind": Scheme("upwind", "upwind"),
    "central": Scheme("central", "central"),
    "sg-upwind3": Scheme("sg-upwind3", "sg", upwind3=True, fitted_cut_faces=True),
}

SCHEMES = tuple(SCHEME_TABLE)

#: kappa of the upwind-biased reconstruction used by ``"sg-upwind3"``.
UPWIND3_KAPPA = 1.0 / 3.0

FloatArray = NDArray[np.float64]


def scheme_spec(scheme: str) -> Scheme:
    """The :class:`Scheme` of a name; raises ParameterError (with a suggestion) for an unknown one."""
    require_choice("scheme", scheme, SCHEMES)
    return SCHEME_TABLE[scheme]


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
    scheme : {"sg", "upwind", "central", "sg-upwind3"}
        The flux approximation: the two-point weights of its :class:`Scheme`
        (``"sg-upwind3"`` returns the Scharfetter--Gummel weights; its
        three-point correction is assembled separately).
    """
    scheme = scheme_spec(scheme).two_point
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


def upwind3_weights(q_far: FloatArray, q_up: FloatArray, q_down: FloatArray, q_face: FloatArray,
                    kappa: float | FloatArray = UPWIND3_KAPPA) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Weights (w_far, w_up, w_down) of psi_f - psi_U = sum_j w_j psi_j for the kappa reconstruction.

    Parameters
    ----------
    q_far, q_up, q_down : ndarray
        Centre coordinates of the far-upwind, upwind and downwind cells
        (already unwrapped across a periodic seam), broadcastable.
    q_face : ndarray
        Coordinate of the face.
    kappa : float or ndarray
        1/3 in the interior; 1 (linear interpolation, no far-upwind cell
        needed) next to an inflow wall; -1 (linear extrapolation, no downwind
        cell needed) at an outflow into a sink.

    Returns
    -------
    w_far, w_up, w_down : ndarray
        They sum to zero (a constant psi is reproduced exactly) and are exact
        for linear psi on any spacing.
    """
    kappa = np.asarray(kappa, dtype=float)
    h = q_face - q_up
    with np.errstate(divide="ignore", invalid="ignore"):  # the unused side may coincide (its weight is 0)
        c_up = np.where(kappa < 1.0, 0.5 * (1.0 - kappa) * h / (q_up - q_far), 0.0)
        c_down = np.where(kappa > -1.0, 0.5 * (1.0 + kappa) * h / (q_down - q_up), 0.0)
    return -c_up, c_up - c_down, c_down
