r"""Photon nudging with the true orientation as Fokker--Planck problems.

The motility of eq. ``velot`` with the true heading e = (cos phi, sin phi) is
v(alpha) = v0 (1 + f0 (alpha0 - alpha)/alpha0) for alpha < alpha0 and v0
otherwise, alpha the angle between e and the direction to the target
B = (L, 0).  v is *continuous* at alpha0 (the jump of f is multiplied by
alpha0 - alpha = 0); only its slope jumps, and the upwind/Scharfetter--Gummel
fluxes are monotone, so the kink cannot create oscillations.

Exact reduction to (rho, chi)
-----------------------------
With rho = |B - r| and theta_T the angle of B - r, chi = phi - theta_T is the
heading relative to the target direction (alpha = |chi|).  From r' = v e +
sqrt(2 D_T) xi and Ito's formula in polar coordinates centred on B,

.. math::

    d\rho &= \Big(-v(|\chi|)\cos\chi + \frac{D_T}{\rho}\Big)dt + \sqrt{2D_T}\,dW_\parallel,\\
    d\chi &= \frac{v(|\chi|)\sin\chi}{\rho}\,dt + \sqrt{2D_R}\,dW_R - \frac{\sqrt{2D_T}}{\rho}\,dW_\perp,

(the target direction turns at rate -v sin(chi)/rho as the particle moves,
which drives chi).  So D_rho_rho = D_T, D_chi_chi = D_R + D_T/rho^2, no cross
term, and nothing depends on the absolute angle: the arrival problem is
two-dimensional.  Domain: rho in [R_c, R_out], absorbing at R_c ("target"),
reflecting at the outer radius R_out; chi periodic.  The (x, y, phi) solve uses
a capture-disk absorbing region and a circular reflecting wall made of inactive
cells, so the two describe the same physics.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fpe.engine.assembly import Generator, assemble_generator
from fpe.engine.backward import mean_first_passage_time
from fpe.engine.boundary import Absorbing, Reflecting
from fpe.engine.checks import require_choice
from fpe.engine.drift_diffusion import DriftDiffusionModel
from fpe.engine.errors import BoundaryError, ConvergenceError, ParameterError
from fpe.engine.forward import arrival_time_distribution
from fpe.engine.geometry import Geometry
from fpe.engine.grid import Axis, Grid, stretched_axis, uniform_axis
from fpe.engine.lattice import lattice_direction_axis
from fpe.engine.results import ArrivalTimeDistribution
from fpe.models.dynamics import photon_nudging_sde
from fpe.models.parameters import PhotonNudgingParameters
from fpe.models.solve import (
    ModelMFPT,
    refined_mfpt,
    refuse_large_forward_preset,
    refuse_large_preset,
)
from fpe.models.validity import nudging_validity_note

__all__ = [
    "NUDGING_RESOLUTIONS",
    "XYPHI_NUDGING_CELL_LIMIT",
    "XYPHI_NUDGING_RESOLUTIONS",
    "XYPHI_OBSTACLE_RESOLUTIONS",
    "XYPHI_RAY_RESOLUTIONS",
    "NudgingResolution",
    "photon_nudging_arrival",
    "photon_nudging_generator",
    "photon_nudging_mfpt",
    "photon_nudging_model",
]

COORDS = ("rho,chi", "x,y,phi")


@dataclass(frozen=True)
class NudgingResolution:
    """Grid sizes for photon nudging.

    Attributes
    ----------
    n_rho : int
        Cells along rho in (rho, chi).
    n_angle : int
        Cells along chi or phi.
    n_xy : int
        Cells along each of x and y in (x, y, phi), clustered at the target.
    """

    n_rho: int
    n_angle: int
    n_xy: int

    @property
    def xyphi_shape(self) -> tuple[int, int, int]:
        """Grid shape (n_xy, n_xy, n_angle) on (x, y, phi), before inactive cells are removed."""
        return (self.n_xy, self.n_xy, self.n_angle)

    def coarsened(self, factor: int) -> NudgingResolution:
        """Fewer rho (and x, y) cells by ``factor``, same angular resolution."""
        return NudgingResolution(max(8, self.n_rho // factor), self.n_angle, max(16, self.n_xy // factor))


NUDGING_RESOLUTIONS = {
    "coarse": NudgingResolution(n_rho=128, n_angle=64, n_xy=64),
    "default": NudgingResolution(n_rho=256, n_angle=128, n_xy=96),
    "fine": NudgingResolution(n_rho=512, n_angle=256, n_xy=160),
}


#: Heading cells of every named (x, y, phi) preset.
_PRESET_ANGLES = 32


def _xyphi_presets(coarse: int, default: int, fine: int) -> dict[str, NudgingResolution]:
    """Named (x, y, phi) grids: n_xy^2 plane cells and :data:`_PRESET_ANGLES` angles (n_rho is unused there)."""
    return {name: NudgingResolution(n_rho=16, n_angle=_PRESET_ANGLES, n_xy=n)
            for name, n in (("coarse", coarse), ("default", default), ("fine", fine))}


#: Presets on (x, y, phi) with face fluxes or the bracketing lattice: 32 angles (64 moved the MFPT by
#: -0.1 to -0.2 %, docs/models.md); the finest grid and one with n/2 cells per plane axis are solved
#: (:func:`photon_nudging_mfpt`).  Measured at alpha0 = 30 deg, L = 20, absorbing R_out = 25 against
#: (rho, chi): "default" (256^2, 1.6e6 active cells) -0.84 % at D_T = 0.005 (faces), -1.49 % at D_T = 0
#: (lattice, where the rays below do not apply); "fine" (4.7e6 grid cells) is above
#: :data:`XYPHI_NUDGING_CELL_LIMIT` and refused (minutes).
XYPHI_NUDGING_RESOLUTIONS = _xyphi_presets(128, 256, 384)

#: Presets on (x, y, phi) with the rays (D_T = 0, absorbing outer circle, no obstacles): one jump and
#: two angular neighbours a cell, so more cells in the same time.  Measured as above: "default" (320^2,
#: 2.6e6 active cells) -0.84 % at D_T = 0; "fine" (6.4e6 grid cells) is refused.
XYPHI_RAY_RESOLUTIONS = _xyphi_presets(160, 320, 448)

#: Presets on (x, y, phi) with reflecting obstacles: fewer plane cells, because the sliding
#: lattice plus D_T faces has 8 entries a row and needs ~1.5x the iterations (256^2 with a disk:
#: 65 + 50 GMRES iterations, 48 s CPU for the solves against 30 s without); "fine" is refused.
XYPHI_OBSTACLE_RESOLUTIONS = _xyphi_presets(96, 192, 352)

#: Largest finest (x, y, phi) grid (n_xy^2 n_angle cells, checked before assembly) a named nudging
#: preset may solve: three kinetic adjoint solves on it (two moments, one splitting field) and two
#: on the n/2 grid; the rays' "default" (3.3e6 grid cells, 2.6e6 active) took 42 s whole process on
#: the 2-core reference machine (docs/models.md), the faces' "fine" (4.7e6) would take minutes.
XYPHI_NUDGING_CELL_LIMIT = 3_500_000


def _resolve(resolution: str | NudgingResolution, coords: str = "rho,chi", geometry: Geometry | None = None,
             params: PhotonNudgingParameters | None = None, plane_transport: str = "auto") -> NudgingResolution:
    """The grid of a preset name: its table follows the coordinates, obstacles and the plane transport."""
    if isinstance(resolution, NudgingResolution):
        return resolution
    presets = NUDGING_RESOLUTIONS
    if coords == "x,y,phi":
        obstacles = geometry is not None and bool(geometry.obstacles)
        if plane_transport == "auto" and params is not None:
            plane_transport = _auto_plane_transport(params, coords, obstacles, _PRESET_ANGLES)
        presets = (XYPHI_OBSTACLE_RESOLUTIONS if obstacles else
                   XYPHI_RAY_RESOLUTIONS if plane_transport == "rays" else XYPHI_NUDGING_RESOLUTIONS)
    return presets[require_choice("resolution", resolution, tuple(presets))]


def photon_nudging_model(params: PhotonNudgingParameters, *, coords: str = "rho,chi",
                         orientation: str = "true") -> DriftDiffusionModel:
    """Ito model of nudging on ``coords`` ("rho,chi" or "x,y,phi").

    ``orientation="true"``: the controller reads the true heading e; ``"estimated"``: the
    lag-averaged closure of the paper's delayed estimate p = r(t) - r(t - delta)
    (:mod:`fpe.models.estimated_heading`).

    Derived from the one SDE of the model (:func:`fpe.models.dynamics.photon_nudging_sde`,
    which the Monte Carlo with ``orientation="true"`` integrates too): (x, y, phi) is its
    full state, (rho, chi) follows by Ito's formula (:meth:`~fpe.models.dynamics.ParticleSDE.polar`).
    """
    require_choice("coords", coords, COORDS)
    sde = photon_nudging_sde(params, orientation)
    described = {**sde.parameters, "coords": coords}
    name = f"photon-nudging/{orientation}"
    if coords == "rho,chi":
        return sde.polar(params.L, name=name, described=described)
    return sde.reduced(coords, name=name, described=described)


def _clustered_axis(name: str, lower: float, upper: float, center: float, n: int, ratio: float) -> Axis:
    """Cells shrinking towards an interior point ``center`` (two stretched halves)."""
    n_low = max(4, round(n * (center - lower) / (upper - lower)))
    low = stretched_axis(name, lower, center, n_low, refine="upper", ratio=ratio)
    high = stretched_axis(name, center, upper, max(4, n - n_low), refine="lower", ratio=ratio)
    return Axis(name, np.concatenate([low.edges, high.edges[1:]]))


#: Ratio of the largest to the smallest rho cell on [R_c, R_near] (cells shrink towards the capture disk).
RHO_STRETCH = 16.0
#: The open plane's R_out - L grows by OPEN_PLANE_GROWTH per step until T changes by less than this fraction.
OPEN_PLANE_TOLERANCE = 1e-3
#: Growth of R_out - L per step: the last step overshoots the needed radius by at most this factor.
OPEN_PLANE_GROWTH = 1.5
#: At most this many steps (R_out - L up to 1.5^16 ~ 660 times R_near - L) before giving up.
OPEN_PLANE_MAX_STEPS = 16
#: Far cells (beyond R_near) grow from the last near cell's width by e^(FAR_GROWTH/n_rho) per cell up to
#: FAR_WIDTH_CAP times that width: wider far cells make the upwind numerical diffusion compete with the
#: physical spreading (measured at L = 20, R_out = 260, finest grid of the default preset: far cells growing
#: geometrically to 11 sigma gave T = 2036, these (<= 0.81 sigma) 2017; the presets' Richardson limit is ~2001).
FAR_GROWTH = 2.0
FAR_WIDTH_CAP = 2.0


def near_radius(params: PhotonNudgingParameters) -> float:
    """R_near = 2 L + 10 R_c: the bounded preset's outer radius, and the inner part of the open-plane grid."""
    return 2.0 * params.L + 10.0 * params.capture_radius


def is_open_plane(params: PhotonNudgingParameters) -> bool:
    """Whether ``params`` asks for the paper's open plane (no outer radius given, reflecting outer side)."""
    return params.outer_radius is None and params.outer_boundary == "reflecting"


def _far_edges(r_near: float, r_out: float, slope: float, n_rho: int, cap: float = FAR_WIDTH_CAP) -> np.ndarray:
    """Edges on [r_near, r_out] that continue the near map r(s), s in [0, 1] over n_rho cells, beyond s = 1.

    dr/ds = slope * min(e^(FAR_GROWTH (s - 1)), cap) for s > 1, sampled with about
    n_rho cells per unit of s: the map does not depend on the cell count, so a
    coarsened grid samples the same map (the Richardson extrapolation in the rho
    spacing stays consistent), and the first far cell is as wide as the last near one.
    """
    lam, span = FAR_GROWTH, (r_out - r_near) / slope
    u_cap = np.log(cap) / lam  # s - 1 where the widths reach the cap
    grown = (cap - 1.0) / lam  # (r - r_near)/slope covered while growing
    total = np.log1p(lam * span) / lam if span <= grown else u_cap + (span - grown) / cap
    u = np.linspace(0.0, total, max(1, int(np.ceil(n_rho * total))) + 1)
    edges = r_near + slope * np.where(u <= u_cap, np.expm1(lam * np.minimum(u, u_cap)) / lam,
                                      grown + cap * (u - u_cap))
    edges[-1] = r_out
    return edges


def nudging_rho_axis(params: PhotonNudgingParameters, n_rho: int, outer_radius: float | None = None) -> Axis:
    """The rho axis on [R_c, R_out].

    With an explicit ``params.outer_radius`` the n_rho cells span [R_c, R_out], shrinking
    RHO_STRETCH-fold towards R_c.  In the open plane (:func:`is_open_plane`) the same
    n_rho cells span [R_c, R_near] and cells growing slowly to FAR_WIDTH_CAP times the
    last near cell's width continue them to ``outer_radius`` (see :func:`open_plane_domain`).
    """
    r_c = params.capture_radius
    if not is_open_plane(params) or outer_radius is None:
        return stretched_axis("rho", r_c, params.effective_outer_radius, n_rho, refine="lower", ratio=RHO_STRETCH,
                              measure="radial")
    r_near = near_radius(params)
    near = stretched_axis("rho", r_c, r_near, n_rho, refine="lower", ratio=RHO_STRETCH, measure="radial")
    if outer_radius <= r_near:
        return near
    # dr/ds at s = 1 of stretched_axis's map r_c + (r_near - r_c) (1 + tanh(k (s - 1))/tanh(k)).
    k = float(np.arccosh(np.sqrt(RHO_STRETCH)))
    slope = (r_near - r_c) * k / np.tanh(k)
    # The far field's length scale is the persistence length with boost, l_p = v0 (1 + f0) tau_r, not the
    # near grid's: the widest far cell is FAR_WIDTH_CAP * max(slope, 2 l_p) / n_rho, i.e. 4 l_p / n_rho or
    # more (measured at the paper's L = 20, where slope = 2 l_p = 104 sigma; smaller L would otherwise get
    # needlessly fine far cells: L = 5 has slope 40 sigma).
    persistence = params.v0 * (1.0 + params.f0) * params.tau_r
    cap = FAR_WIDTH_CAP * max(1.0, 2.0 * persistence / slope)
    far = _far_edges(r_near, float(outer_radius), slope, n_rho, cap)
    return Axis("rho", np.concatenate([near.edges, far[1:]]), measure="radial")


@dataclass(frozen=True)
class OpenPlaneDomain:
    """The outer radius that stands in for the open plane, and the evidence.

    Attributes
    ----------
    outer_radius : float
        R_out (sigma) of the reflecting circle used for the open plane.
    domain_error_estimate : float
        |T(R_out) - T(R_prev)| (delta) of the last step of R_out - L, on the
        coarsest grid of the refinement, or, where the changes shrank by less than
        half over the last step, their geometric continuation: an estimate of the
        open-plane error of T(R_out) (the influence of a reflecting circle decays
        exponentially in R_out when there is a net drift towards the target).
    radii, values : tuple of float
        The sequence R_out and T (coarsest grid) that was measured.
    """

    outer_radius: float
    domain_error_estimate: float
    radii: tuple[float, ...]
    values: tuple[float, ...]


def open_plane_domain(params: PhotonNudgingParameters, *, resolution: str | NudgingResolution = "default",
                      scheme: str = "sg", coarsening: int = 4, orientation: str = "true") -> OpenPlaneDomain:
    """Grow the reflecting circle until the MFPT no longer depends on it (open plane, (rho, chi)).

    R_out - L grows OPEN_PLANE_GROWTH-fold per step from R_near - L (R_near = 2 L + 10 R_c) on the grid
    ``resolution`` coarsened ``coarsening`` times in rho until T changes by less
    than OPEN_PLANE_TOLERANCE (relative).

    Raises
    ------
    ParameterError
        f0 = 0 (no drift towards the target: the open-plane MFPT is infinite).
    ConvergenceError
        No convergence within OPEN_PLANE_MAX_STEPS steps.
    """
    if params.f0 == 0.0:
        raise ParameterError("outer_radius", None, "a finite outer radius when f0 = 0",
                             "without a motility boost there is no drift towards the target and the mean capture "
                             "time in the open plane is infinite; pass --outer-radius for a bounded cell")
    coarse = _resolve(resolution).coarsened(coarsening)
    r_near, L = near_radius(params), params.L
    radii: list[float] = []
    values: list[float] = []
    for step in range(OPEN_PLANE_MAX_STEPS + 1):
        r_out = L + (r_near - L) * OPEN_PLANE_GROWTH**step
        gen = photon_nudging_generator(params, resolution=coarse, scheme=scheme, open_plane_radius=r_out,
                                       orientation=orientation)
        radii.append(r_out)
        values.append(mean_first_passage_time(gen, {"rho": L}, moments=1, wall_diagnostics=False).value)
        if len(values) >= 2 and abs(values[-1] - values[-2]) <= OPEN_PLANE_TOLERANCE * abs(values[-1]):
            change = abs(values[-1] - values[-2])
            # The remaining changes sum to change * q / (1 - q) if they shrink geometrically by q: the last
            # change bounds the rest when q <= 1/2, else that sum is the estimate.
            q = change / abs(values[-2] - values[-3]) if len(values) >= 3 and values[-2] != values[-3] else 0.0
            error = change if q <= 0.5 else (change * q / (1.0 - q) if q < 1.0 else float("inf"))
            if error <= OPEN_PLANE_TOLERANCE * abs(values[-1]):
                return OpenPlaneDomain(r_out, error, tuple(radii), tuple(values))
    raise ConvergenceError(
        f"the open-plane mean capture time did not converge in the outer radius: T = {values[-2]:.6g} at "
        f"R_out = {radii[-2]:.6g}, {values[-1]:.6g} at {radii[-1]:.6g} (relative tolerance {OPEN_PLANE_TOLERANCE}); "
        "the drift towards the target is too weak for a finite open-plane MFPT at these parameters; pass "
        "--outer-radius for a bounded cell")


def photon_nudging_generator(params: PhotonNudgingParameters, *, coords: str = "rho,chi",
                             resolution: str | NudgingResolution = "default", scheme: str = "sg",
                             region_boundary: str = "crossing", plane_transport: str = "auto",
                             geometry: Geometry | None = None, open_plane_radius: float | None = None,
                             orientation: str = "true") -> Generator:
    """Assemble the nudging generator on (rho, chi) or (x, y, phi).

    ``orientation`` selects the controller's heading (:func:`photon_nudging_model`).

    In the open plane (:func:`is_open_plane`: no ``outer_radius``, reflecting) the
    (rho, chi) grid reaches ``open_plane_radius`` (default: measured by
    :func:`open_plane_domain`) with geometrically growing far cells
    (:func:`nudging_rho_axis`); the (x, y, phi) grid stays a square around a
    reflecting circle at R_near = 2 L + 10 R_c (its open-plane error is reported by
    :func:`photon_nudging_mfpt`).

    On (x, y, phi) the capture disk (and an absorbing outer circle) are
    absorbing regions whose curved boundary enters the upwind fluxes at its
    exact crossing point (``region_boundary="crossing"``, see
    :func:`fpe.assemble_generator`); a reflecting outer circle is a staircase
    of inactive cells.  ``plane_transport="lattice"`` moves the (x, y) drift
    to lattice jumps with little crosswind diffusion (see :mod:`fpe.engine.lattice`);
    measured against (rho, chi) at D_T = 0 it cuts the error 2-3x at equal n
    and reaches -0.85 % at n = 500 (docs/models.md); D_T = 0 only, except
    with obstacles, where D_T is added by drift-free face fluxes.
    ``"rays"`` puts the headings on the lattice directions of :data:`RAY_REACH`
    (32: reach 3) and each cell jumps along its own heading, with no crosswind
    diffusion: -0.84 % at n = 320 (D_T = 0, an absorbing outer circle, no obstacles,
    the crossing disk only).  ``"auto"`` (default) is the rays where they apply with
    32 headings, the lattice on (x, y, phi) when there are obstacles or D_T = 0,
    else the faces; see :func:`_auto_plane_transport`.

    ``geometry`` (:class:`fpe.engine.geometry.Geometry`, (x, y, phi) only) adds
    reflecting obstacles (their cells inactive: a staircase no-flux wall; on
    the lattice the velocity next to them slides along the true surface, see
    :func:`_lattice_with_walls`) and extra absorbing target disks, each with
    its own sink label and the exact crossing point like the capture disk.
    """
    res = _resolve(resolution, coords, geometry, params, plane_transport)
    model = photon_nudging_model(params, coords=coords, orientation=orientation)
    r_c, r_out, L = params.capture_radius, params.effective_outer_radius, params.L
    require_choice("plane_transport", plane_transport, PLANE_TRANSPORTS)
    geometry = _checked_geometry(params, coords, geometry)
    check_orientation(params, orientation, geometry)
    obstacles = geometry is not None and bool(geometry.obstacles)
    if plane_transport == "auto":
        plane_transport = _auto_plane_transport(params, coords, obstacles, res.n_angle, region_boundary)
    if coords == "rho,chi" and plane_transport != "faces":
        raise ParameterError("plane_transport", plane_transport, "'faces' on (rho, chi)",
                             "the lattice jumps are for the (x, y) plane: coords='x,y,phi'")
    if plane_transport == "rays":
        _check_rays(params, res, obstacles, region_boundary)
    if coords == "rho,chi":
        # Cells shrink 16-fold towards the capture radius, where the 1/rho
        # turning of the target direction is fastest; measured: the rho-error
        # at n_rho = 256 drops from 0.5 % (uniform) to 0.02 %.
        if is_open_plane(params):
            if open_plane_radius is None:
                open_plane_radius = open_plane_domain(params, resolution=res, scheme=scheme,
                                                      orientation=orientation).outer_radius
            model = _with_outer_radius(model, open_plane_radius)
        grid = Grid((nudging_rho_axis(params, res.n_rho, open_plane_radius),
                     uniform_axis("chi", -np.pi, np.pi, res.n_angle, periodic=True)))
        outer = Absorbing("outer") if params.outer_boundary == "absorbing" else Reflecting()
        return assemble_generator(grid, model, {"rho": (Absorbing("target"), outer)}, scheme=scheme)
    # With the exact crossing point the disk needs no fine cells: measured at
    # R_out = 25 (absorbing), n_angle = 32, n = 100, clustering the cells at
    # the target (ratio 3 / 6 / 12) moves the MFPT only from 229.5 to
    # 231.1 / 231.5 / 231.0 with ~15 % more active cells, vs (rho, chi) 249.2;
    # the error is the upwind numerical diffusion everywhere (docs/models.md).
    # The staircase disk needs cells clustered at the target.
    ratio = 1.0 if region_boundary == "crossing" else max(1.0, min(20.0, r_out / (4 * r_c)))
    if is_open_plane(params):
        model = _with_outer_radius(model, r_out, domain="bounded circle 2L + 10 R_c (x, y, phi)")
    heading = (lattice_direction_axis("phi", RAY_REACH[res.n_angle]) if plane_transport == "rays"
               else uniform_axis("phi", 0.0, 2 * np.pi, res.n_angle, periodic=True))
    grid = Grid((_clustered_axis("x", L - r_out, L + r_out, L, res.n_xy, ratio),
                 _clustered_axis("y", -r_out, r_out, 0.0, res.n_xy, ratio), heading))

    def disk(x: Any, y: Any, phi: Any) -> Any:
        return (x - L) ** 2 + y**2 <= r_c**2 + 0 * phi

    def outside(x: Any, y: Any, phi: Any) -> Any:
        return (x - L) ** 2 + y**2 > r_out**2 + 0 * phi

    regions: dict[str, Any] = {"target": disk, **_target_regions(geometry)}
    solid = _solid_region(geometry)
    square: dict[str, Any] = {}
    inactive = solid
    if params.outer_boundary == "absorbing":
        # The circle touches the square at four points: the cells there have the
        # square's face between their centre and the circle, so those faces must
        # absorb too (reflecting, a D_T = 0 particle would stick there).
        square = {"x": (Absorbing("outer"), Absorbing("outer")), "y": (Absorbing("outer"), Absorbing("outer"))}
        if solid is None:
            regions["outer"] = outside
        else:
            # A wall reaching beyond the circle: its solid side stays solid (no flux), not absorbing.
            def outer_free(x: Any, y: Any, phi: Any) -> Any:
                return outside(x, y, phi) & ~solid(x, y, phi)

            regions["outer"] = outer_free
    else:
        def inactive(x: Any, y: Any, phi: Any) -> Any:
            return outside(x, y, phi) | (solid(x, y, phi) if solid is not None else False)

    def assemble(model_: DriftDiffusionModel, transport: str) -> Generator:
        reach = RAY_REACH[res.n_angle] if transport == "rays" else 1
        return assemble_generator(grid, model_, square, absorbing_regions=regions, inactive=inactive, scheme=scheme,
                                  region_boundary=region_boundary, plane_transport="faces" if transport == "faces"
                                  else "lattice", lattice_reach=reach)

    if plane_transport == "lattice" and solid is not None:
        return _lattice_with_walls(params, model, grid, geometry, assemble)
    return assemble(model, plane_transport)


#: Accepted ``plane_transport`` values of :func:`photon_nudging_generator`.
PLANE_TRANSPORTS = ("auto", "faces", "lattice", "rays")

#: Heading cells on (x, y, phi) with ``plane_transport="rays"`` -> lattice reach whose directions they are.
RAY_REACH = {8: 1, 16: 2, 32: 3, 48: 4, 80: 5}

#: The heading count at which ``"auto"`` takes the rays: the one measured better than the bracketing
#: lattice (reach 4, 48 headings, was worse at equal n; docs/models.md).  Other counts can ask for them.
AUTO_RAY_ANGLES = 32


def _auto_plane_transport(params: PhotonNudgingParameters, coords: str, obstacles: bool, n_angle: int,
                          region_boundary: str = "crossing") -> str:
    """The plane transport ``"auto"`` picks, from the measurements against (rho, chi) in docs/models.md.

    D_T = 0 in an absorbing outer circle, with 32 headings: the rays (headings on the reach-3
    lattice directions, no crosswind diffusion; -1.38 % at n = 256 and -0.84 % at 320, against
    -1.49 % at 256 and -1.29 % at 300 for the bracketing lattice, and monotone in n).  D_T = 0
    otherwise (obstacles, a reflecting circle, other heading counts, the staircase disk): the bracketing lattice,
    which slides along walls.  D_T > 0 without obstacles: the face fluxes.
    """
    if coords != "x,y,phi":
        return "faces"
    if (params.d_trans == 0 and not obstacles and params.outer_boundary == "absorbing"
            and n_angle == AUTO_RAY_ANGLES and region_boundary == "crossing"):
        return "rays"
    return "lattice" if obstacles or params.d_trans == 0 else "faces"


def _check_rays(params: PhotonNudgingParameters, res: NudgingResolution, obstacles: bool,
                region_boundary: str) -> None:
    """Refuse ``plane_transport="rays"`` where it cannot work: walls, D_T > 0, other angle counts, staircase.

    The staircase disk clusters the plane cells at the target, and on cells that are not square the
    headings are no lattice directions any more.
    """
    if region_boundary != "crossing":
        raise ParameterError("region_boundary", region_boundary, "'crossing' with plane_transport='rays'",
                             "the rays need square plane cells; the staircase disk clusters them")
    if res.n_angle not in RAY_REACH:
        raise ParameterError("n_angle", res.n_angle, f"one of {sorted(RAY_REACH)} with plane_transport='rays'",
                             "the headings are the directions of the lattice offsets up to a reach (32: reach 3)")
    if obstacles or params.outer_boundary != "absorbing":
        raise ParameterError("plane_transport", "rays", "an absorbing outer circle and no reflecting obstacles",
                             "long jumps have no sliding rule at a wall; use plane_transport='lattice'")
    if params.d_trans != 0:
        raise ParameterError("plane_transport", "rays", "D_T = 0",
                             "with translational noise use plane_transport='faces'")


def check_orientation(params: PhotonNudgingParameters, orientation: str, geometry: Geometry | None = None) -> None:
    """Refuse ``orientation="estimated"`` next to reflecting obstacles, before any solve.

    The closure models only the rotational lag of p = r(t) - r(t - delta) behind e(t); next to a
    reflecting obstacle a D_T = 0 particle slides, so p points along the wall, not along e.  (Its
    other premise, D_T = 0, is a property of the model and is checked where the model is built,
    :func:`fpe.models.dynamics.photon_nudging_sde`, which every solve builds before it solves.)

    Raises
    ------
    ParameterError
        Unknown orientation, or reflecting obstacles with ``"estimated"``.
    """
    require_choice("orientation", orientation, ("true", "estimated"))
    if orientation == "estimated" and geometry is not None and not geometry.empty and geometry.obstacles:
        raise ParameterError("orientation", orientation, "'true' with reflecting obstacles or walls",
                             "the lag-averaged closure assumes that the displacement follows the heading, which "
                             "fails where D_T = 0 particles slide along a wall; fpe mc simulates the estimated "
                             "orientation with shapes")


def _with_outer_radius(model: DriftDiffusionModel, r_out: float, domain: str = "open plane") -> DriftDiffusionModel:
    """``model`` whose provenance parameters record the outer radius actually used for a default domain."""
    described = {**model.parameters, "outer_radius_used": float(r_out), "domain": domain}
    return DriftDiffusionModel(model.coordinates, model.drift, model.diffusion, name=model.name,
                               parameters=described)


def _lattice_with_walls(params: PhotonNudgingParameters, model: DriftDiffusionModel, grid: Grid,
                        geometry: Geometry | None, assemble: Any) -> Generator:
    """Lattice jumps for the (x, y) drift, sliding at obstacles, plus face fluxes for D_T and the angle.

    Q = Q_jumps + Q_D: the drift by lattice jumps (with phi diffusion on its
    faces) and the translational diffusion D_T by plane face fluxes without
    drift (Scharfetter--Gummel at V = 0: central differences; Shortley--Weller
    at the curved absorbing boundaries).  Both are M-matrices on the same
    active cells with the same sinks, so their sum is too.  Within one cell
    diagonal of an obstacle (the cells next to its staircase) the jumps use
    the velocity with its component into the obstacle removed
    (:meth:`fpe.engine.geometry.Geometry.slide`): a staircase alone blocks the
    normal part *and* the tangential part that points into a step, which
    makes D_T -> 0 particles stick to an oblique wall instead of sliding.
    """
    h = max(float(grid.axes[k].widths.max()) for k in (0, 1))
    drift, diffusion = model.drift, model.diffusion

    def sliding_drift(x: Any, y: Any, phi: Any) -> tuple[Any, Any, Any]:
        vx, vy, vphi = drift(x, y, phi)
        if geometry is not None and geometry.obstacles:
            vx, vy = geometry.slide(vx, vy, x, y, band=np.sqrt(2.0) * h)
        return vx, vy, vphi

    def angle_diffusion(x: Any, y: Any, phi: Any) -> dict[tuple[int, int], Any]:
        return {(2, 2): diffusion(x, y, phi)[(2, 2)]}

    def plane_diffusion(x: Any, y: Any, phi: Any) -> dict[tuple[int, int], Any]:
        full = diffusion(x, y, phi)
        return {key: full[key] for key in ((0, 0), (1, 1)) if key in full}

    def no_drift(x: Any, y: Any, phi: Any) -> tuple[float, float, float]:
        return 0.0, 0.0, 0.0

    jumps = assemble(DriftDiffusionModel(model.coordinates, sliding_drift, angle_diffusion, name=model.name,
                                         parameters=model.parameters), "lattice")
    if params.d_trans == 0:
        return jumps
    spread = assemble(DriftDiffusionModel(model.coordinates, no_drift, plane_diffusion, name=model.name,
                                          parameters=model.parameters), "faces")
    if not np.array_equal(jumps.active, spread.active) or set(jumps.sinks) != set(spread.sinks):
        raise BoundaryError("geometry", "cells", "the same active cells and sinks in both parts of the generator")
    matrix = (jumps.matrix + spread.matrix).tocsr()
    sinks = {label: jumps.sinks[label] + spread.sinks[label] for label in jumps.sinks}
    return Generator(matrix=matrix, sinks=sinks, grid=grid, active=jumps.active, model=model,
                     boundaries=jumps.boundaries, scheme=jumps.scheme, has_cross_diffusion=False,
                     assembly_seconds=jumps.assembly_seconds + spread.assembly_seconds)


def _checked_geometry(params: PhotonNudgingParameters, coords: str, geometry: Geometry | None) -> Geometry | None:
    """``geometry`` validated against the start, the capture disk and the outer circle; None if empty."""
    if geometry is None:
        return None
    if not isinstance(geometry, Geometry):
        raise ParameterError("geometry", type(geometry).__name__, "an fpe.engine.geometry.Geometry")
    if geometry.empty:
        return None
    if coords != "x,y,phi":
        raise ParameterError("geometry", "obstacles/targets", "coords='x,y,phi'",
                             "(rho, chi) assumes rotational symmetry about the target")
    L, r_out = params.L, params.effective_outer_radius
    return geometry.validate(start=(0.0, 0.0), target=(L, 0.0, params.capture_radius), outer=(L, 0.0, r_out))


def _target_regions(geometry: Geometry | None) -> dict[str, Any]:
    """Absorbing-region callables of the extra targets, by label (closed disks, like the capture disk)."""
    if geometry is None:
        return {}

    def region(t: Any) -> Any:
        return lambda x, y, phi: t.signed_distance(x, y) + 0 * phi <= 0.0

    return {t.label: region(t) for t in geometry.targets}


def _solid_region(geometry: Geometry | None) -> Any:
    """Callable of the obstacles' inside (inactive cells), or None."""
    if geometry is None or not geometry.obstacles:
        return None
    return lambda x, y, phi: geometry.solid(x, y) | (0 * phi != 0)


def _start(coords: str, params: PhotonNudgingParameters) -> dict[str, float]:
    return {"rho": params.L} if coords == "rho,chi" else {"x": 0.0, "y": 0.0}


def photon_nudging_mfpt(params: PhotonNudgingParameters, *, coords: str = "rho,chi",
                        resolution: str | NudgingResolution = "default", extrapolate: bool = True,
                        method: str = "auto", moments: int = 2, scheme: str = "sg",
                        plane_transport: str = "auto", geometry: Geometry | None = None,
                        orientation: str = "true", closure_error: bool = True) -> ModelMFPT:
    """Mean capture time of nudging, start (0, 0) with uniform heading.

    ``orientation``: ``"true"`` (the controller reads e) or ``"estimated"`` (the
    lag-averaged closure of the paper's delayed estimate, :mod:`fpe.models.estimated_heading`);
    the latter also solves the true-orientation model on the same grids for
    ``closure_error_estimate`` unless ``closure_error=False`` (then NaN).

    On (rho, chi) three rho-spacings give a Richardson extrapolation (upwind
    in rho when D_T = 0), and one more solve with half the chi cells gives the
    angular error (second order), added to ``grid_error_estimate``; on
    (x, y, phi) the preset's grid and one with n/2 cells per plane axis are
    solved, and ``grid_error_estimate`` is their difference (not
    extrapolated, see :func:`_refinement_factors`; ``plane_transport`` as in
    :func:`photon_nudging_generator`).  ``extrapolate=False``: the finest grid only.
    """
    start = time.perf_counter()
    check_orientation(params, orientation, geometry)
    res = _resolve(resolution, coords, geometry, params, plane_transport)
    if coords == "x,y,phi":
        refuse_large_preset(math.prod(res.xyphi_shape), res.xyphi_shape,
                            resolution if isinstance(resolution, str) else "custom", XYPHI_NUDGING_CELL_LIMIT,
                            counted="grid cells")
    domain = _domain_evidence(params, coords, resolution, scheme, geometry, orientation)
    r_open = domain.outer_radius if coords == "rho,chi" and domain is not None else None
    half_angles = None
    if extrapolate and coords == "rho,chi" and res.n_angle >= 8:
        half = NudgingResolution(res.n_rho, res.n_angle // 2, res.n_xy)

        def half_angles() -> Generator:
            return photon_nudging_generator(params, coords=coords, resolution=half, scheme=scheme,
                                            open_plane_radius=r_open, orientation=orientation)

    result = refined_mfpt(
        lambda factor: photon_nudging_generator(params, coords=coords, resolution=res.coarsened(factor),
                                                scheme=scheme, plane_transport=plane_transport,
                                                geometry=geometry, open_plane_radius=r_open,
                                                orientation=orientation),
        _start(coords, params), factors=_refinement_factors(coords, extrapolate),
        moments=moments, method=method, paper_formula=float("nan"), closure=f"{orientation}-orientation",
        coords=coords, resolution=resolution if isinstance(resolution, str) else "custom", started=start,
        build_half_angles=half_angles, cell_limit=XYPHI_NUDGING_CELL_LIMIT)
    result = replace(result, validity=nudging_validity_note(params, orientation))
    if orientation == "estimated" and closure_error:
        result = _with_closure_error(result, photon_nudging_mfpt(
            params, coords=coords, resolution=resolution, extrapolate=extrapolate, method=method, moments=1,
            scheme=scheme, plane_transport=plane_transport, geometry=geometry, orientation="true"), start)
    if domain is None:
        return result
    # ``start`` went to refined_mfpt, so the wall time already includes the domain's solves.
    return replace(result, domain_error_estimate=domain.domain_error_estimate)


def _refinement_factors(coords: str, extrapolate: bool) -> list[int]:
    """Grids solved by :func:`photon_nudging_mfpt`, as coarsening factors, coarsest first.

    On (x, y, phi) the n/2 grid gives the error estimate but no extrapolation: the presets'
    grids are not in the asymptotic range (measured on n = 64 / 128 / 256: the differences grow,
    2.70 then 4.87, at D_T = 0.005; at D_T = 0 the MFPT is not monotone in n; docs/models.md).
    """
    if not extrapolate:
        return [1]
    return [4, 2, 1] if coords == "rho,chi" else [2, 1]


def _with_closure_error(result: ModelMFPT, lower: ModelMFPT, start: float) -> ModelMFPT:
    """``result`` of the lag-averaged closure with |T_estimated - T_true| as its closure error estimate.

    The level below the closure is the true-orientation model (no heading lag); the spread is the
    size of the lag correction, not a bound (measured against the delayed Monte Carlo in
    docs/validation.md, the closure's error is 0-3 % where the spread is 4-5 %).  Both solves
    are on the same grids, so on coarse grids the spread also carries the difference of their
    grid errors (the true model's sharper motility kink converges more slowly in chi).
    """
    if lower.status != 0:
        result = replace(result, status=1, message=f"{result.message}; the true-orientation solve behind the "
                         f"closure error estimate failed: {lower.message}".removeprefix("converged; "))
    return replace(result, closure_error_estimate=abs(result.mfpt - lower.mfpt), wall_s=time.perf_counter() - start)


def _domain_evidence(params: PhotonNudgingParameters, coords: str, resolution: str | NudgingResolution,
                     scheme: str, geometry: Geometry | None, orientation: str = "true") -> OpenPlaneDomain | None:
    """The open-plane domain of a default-domain solve, or None (explicit outer radius, absorbing circle).

    On (rho, chi) this is the domain that is solved.  On (x, y, phi) the grid keeps the
    reflecting circle at R_near; its open-plane error |T(R_open) - T(R_near)| is measured
    on (rho, chi) (without obstacles, which (rho, chi) cannot hold) and returned as the
    domain error estimate.
    """
    if not is_open_plane(params):
        return None
    if coords == "rho,chi":
        return open_plane_domain(params, resolution=resolution, scheme=scheme, orientation=orientation)
    domain = open_plane_domain(params, resolution="default", scheme=scheme, orientation=orientation)
    near_error = abs(domain.values[-1] - domain.values[0])
    return OpenPlaneDomain(near_radius(params), near_error, domain.radii, domain.values)


def photon_nudging_arrival(params: PhotonNudgingParameters, *, coords: str = "rho,chi",
                           resolution: str | NudgingResolution = "default", geometry: Geometry | None = None,
                           orientation: str = "true", **options: Any) -> ArrivalTimeDistribution:
    """Capture-time distribution of nudging (``geometry``: x, y, phi only; ``orientation`` as in
    :func:`photon_nudging_mfpt`)."""
    check_orientation(params, orientation, geometry)
    if coords == "x,y,phi":
        # Refused on the grid's cell count before the (seconds-long) assembly; (rho, chi) has two axes
        # and is never refused.
        shape = _resolve(resolution, coords, geometry, params).xyphi_shape
        refuse_large_forward_preset(math.prod(shape), shape, resolution)
    gen = photon_nudging_generator(params, coords=coords, resolution=resolution, geometry=geometry,
                                   orientation=orientation)
    dist = arrival_time_distribution(gen, _start(coords, params), **options)
    return replace(dist, diagnostics={**dist.diagnostics, "validity": nudging_validity_note(params, orientation)})
