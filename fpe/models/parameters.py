"""Parameter sets of the paper's models, validated once and shared by ``fpe`` and ``langevin_check``.

Units follow the paper: lengths in the particle size sigma, times in the delay
delta (so ``delay = 1`` by default).  Every class is a frozen, keyword-only
dataclass; construction validates every field and raises
:class:`~fpe.engine.errors.ParameterError` naming the offending one.

Rotational diffusion follows the paper's convention: ``tau_r`` is the
orientation relaxation time, so D_R = 1/tau_r for disk-like (2d) rotation and
D_R = 1/(2 tau_r) for spherical (3d) rotation (eq. ``eq:3D``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from fpe.engine.checks import (
    require_choice,
    require_nonnegative,
    require_positive,
    require_real,
)
from fpe.engine.errors import ParameterError
from fpe.models.kinematics import nudging_motility

__all__ = [
    "FreeABPParameters",
    "OpticalTrapParameters",
    "PhotonNudgingParameters",
    "rotational_diffusion",
]

Rotation = Literal["2d", "3d"]
ROTATIONS = ("2d", "3d")


def rotational_diffusion(tau_r: float, rotation: str) -> float:
    """Rotational diffusion constant D_R = 1/((d - 1) tau_r) for rotation dimension d.

    Parameters
    ----------
    tau_r : float
        Orientation relaxation time (units of delta), > 0.
    rotation : {"2d", "3d"}
        Disk-like (in-plane) or spherical rotation.
    """
    require_choice("rotation", rotation, ROTATIONS)
    return 1.0 / tau_r if rotation == "2d" else 1.0 / (2.0 * tau_r)


def _meta(unit: str, help: str, allowed: str, *, key: str | None = None,
          choices: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Field metadata read by the settings schema (:mod:`fpe.app.settings`).

    ``unit`` is the unit of the settings key (which is ``key`` when the key and
    the field name differ, e.g. ``alpha0`` for the field ``alpha0_deg``),
    ``allowed`` the admissible range as text, ``help`` one line for ``--help``
    and the docs.
    """
    meta: dict[str, Any] = {"unit": unit, "help": help, "allowed": allowed}
    if key is not None:
        meta["key"] = key
    if choices is not None:
        meta["choices"] = choices
    return meta


_V0 = _meta("sigma/delta", "motility (bare speed)", "> 0")
_TAU_R = _meta("delta", "rotational relaxation time tau_R", "> 0")
_DELAY = _meta("delta", "feedback delay delta", "> 0")
_D_TRANS = _meta("sigma^2/delta", "translational diffusion D_T", ">= 0")
_ROTATION = _meta("", "disk-like (2d) or spherical (3d) rotational noise", "2d, 3d", choices=ROTATIONS)
_L = _meta("sigma", "distance from the start to the target", "> 0")


def _common_checks(obj: Any) -> None:
    require_positive("v0", obj.v0, hint="the bare motility, in sigma/delta")
    require_positive("tau_r", obj.tau_r, hint="the rotational relaxation time, in delta")
    require_nonnegative("d_trans", obj.d_trans, hint="translational diffusion D_T, sigma^2/delta")
    require_choice("rotation", obj.rotation, ROTATIONS)


@dataclass(frozen=True, kw_only=True)
class OpticalTrapParameters:
    """Co-moving optical trap with delayed intensity feedback (paper eqs. ``bl``, ``bio1``).

    Attributes
    ----------
    beta : float
        Feedback strength beta (1/sigma), >= 0.  Intensity factor 1 + beta (x(t) - x(t - delta)).
    v0 : float
        Bare motility (sigma/delta), > 0.
    eta0 : float
        Bare trap stiffness (1/delta in the overdamped units of eq. ``amu``), >= 0.
    tau_r : float
        Rotational relaxation time (delta), > 0.
    delay : float
        Feedback delay delta (delta), > 0.
    d_trans : float
        Translational diffusion constant D_T (sigma^2/delta), >= 0.
    L : float
        Distance from the start x = 0 to the target line x = L (sigma), > 0.
    x_min : float
        Position of the reflecting wall that closes the x-domain of the
        Fokker--Planck solves (sigma), < 0.  The delayed model has no wall; its
        influence is reported by the solvers (time spent near it).
    rotation : {"2d", "3d"}
        Disk-like or spherical rotational noise.
    """

    beta: float = field(default=10.0, metadata=_meta("1/sigma", "feedback strength beta", ">= 0"))
    v0: float = field(default=1.0, metadata=_V0)
    eta0: float = field(default=0.1, metadata=_meta("1/delta", "bare trap stiffness eta0", ">= 0"))
    tau_r: float = field(default=65.0, metadata=_TAU_R)
    delay: float = field(default=1.0, metadata=_DELAY)
    d_trans: float = field(default=0.0, metadata=_D_TRANS)
    L: float = field(default=1000.0, metadata=_L)
    x_min: float = field(default=-100.0, metadata=_meta("sigma", "reflecting wall behind the start", "< 0"))
    rotation: Rotation = field(default="2d", metadata=_ROTATION)

    def __post_init__(self) -> None:
        _common_checks(self)
        require_nonnegative("beta", self.beta, hint="feedback strength in 1/sigma")
        require_nonnegative("eta0", self.eta0, hint="trap stiffness in 1/delta")
        require_positive("delay", self.delay, hint="the feedback delay, in delta")
        require_positive("L", self.L, hint="distance to the target, in sigma")
        x_min = require_real("x_min", self.x_min)
        if x_min >= 0.0:
            raise ParameterError("x_min", self.x_min, "< 0 (the start x = 0 must lie inside)",
                                 "place the reflecting wall behind the start, e.g. -100")

    @property
    def d_rot(self) -> float:
        """Rotational diffusion constant D_R (1/delta)."""
        return rotational_diffusion(self.tau_r, self.rotation)

    @property
    def feedback_number(self) -> float:
        """The small-delay expansion parameter beta * delta * v0 (dimensionless)."""
        return self.beta * self.delay * self.v0

    def replace(self, **changes: Any) -> OpticalTrapParameters:
        """A validated copy with some fields changed."""
        return type(self)(**{**asdict(self), **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form for provenance records."""
        return {"model": "optical-trap", **asdict(self), "d_rot": self.d_rot}


@dataclass(frozen=True, kw_only=True)
class PhotonNudgingParameters:
    """Photon nudging with a cut-off angle (paper eqs. ``alpa``, ``hvectors``, ``velot``, ``1p``).

    Attributes
    ----------
    v0 : float
        Base motility (sigma/delta), > 0.
    f0 : float
        Motility boost f0 >= 0: v = v0 (1 + f0 (alpha0 - alpha)/alpha0) for alpha < alpha0.
    alpha0_deg : float
        Cut-off angle alpha0 in degrees, in (0, 180] (settings key ``alpha0``; radians: :attr:`alpha0_rad`).
    tau_r : float
        Rotational relaxation time (delta), > 0.
    delay : float
        Delay of the estimated orientation p = r(t) - r(t - delta) (delta), > 0.
    d_trans : float
        Translational diffusion D_T (sigma^2/delta), >= 0.
    L : float
        Distance from the start (0, 0) to the target B = (L, 0) (sigma), > capture_radius.
    capture_radius : float
        Radius R_c of the absorbing disk around the target (sigma), > 0.
    outer_radius : float or None
        Distance from the target of the outer boundary used by the
        Fokker--Planck solves and the Monte Carlo (sigma).  ``None`` with a
        reflecting boundary is the open plane: no circle in the Monte Carlo, a
        circle grown until the MFPT no longer depends on it in the (rho, chi)
        solves (:func:`fpe.models.photon_nudging.open_plane_domain`), and one at
        2 L + 10 capture radii on (x, y, phi) (its open-plane error reported);
        ``None`` with an absorbing boundary means 2 L + 10 capture radii.
    outer_boundary : {"reflecting", "absorbing"}
        What the outer circle does: reflect (default, the physical set-up of
        a bounded sample cell) or absorb into a second sink ``"outer"`` (then
        the MFPT is the mean exit time through either circle, and the
        splitting probability of ``"target"`` is the capture probability).
    rotation : {"2d"}
        Only disk-like rotation is modelled for nudging.
    """

    v0: float = field(default=0.1, metadata=_V0)
    f0: float = field(default=7.0, metadata=_meta("1", "motility boost f0 below the cut-off angle", ">= 0"))
    alpha0_deg: float = field(default=30.0, metadata=_meta("degrees", "cut-off angle alpha0", "(0, 180]",
                                                           key="alpha0"))
    tau_r: float = field(default=65.0, metadata=_TAU_R)
    delay: float = field(default=1.0, metadata=_DELAY)
    d_trans: float = field(default=0.0, metadata=_D_TRANS)
    L: float = field(default=20.0, metadata=_L)
    capture_radius: float = field(default=1.0, metadata=_meta("sigma", "radius R_c of the absorbing target disk",
                                                              "> 0, < L"))
    outer_radius: float | None = field(default=None, metadata=_meta(
        "sigma", "distance of the outer circle from the target (unset: the solver's default domain)", "> L"))
    outer_boundary: str = field(default="reflecting", metadata=_meta(
        "", "what the outer circle does: reflect, or absorb into a second sink 'outer'", "reflecting, absorbing",
        choices=("reflecting", "absorbing")))
    rotation: Rotation = field(default="2d", metadata=_ROTATION)

    def __post_init__(self) -> None:
        _common_checks(self)
        require_choice("outer_boundary", self.outer_boundary, ("reflecting", "absorbing"))
        require_nonnegative("f0", self.f0, hint="motility boost factor")
        # Named by its settings key (the CLI flag --alpha0, the TOML key alpha0), in degrees.
        alpha = require_real("alpha0", self.alpha0_deg)
        if not 0.0 < alpha <= 180.0:
            raise ParameterError("alpha0", self.alpha0_deg, "in (0, 180] degrees",
                                 "the cut-off angle is in degrees (the field is alpha0_deg)")
        require_positive("delay", self.delay)
        require_positive("capture_radius", self.capture_radius)
        if require_positive("L", self.L) <= self.capture_radius:
            raise ParameterError("L", self.L, f"> capture_radius = {self.capture_radius}",
                                 "the start must lie outside the capture disk")
        if self.outer_radius is not None and require_real("outer_radius", self.outer_radius) <= self.L:
            raise ParameterError("outer_radius", self.outer_radius, f"> L = {self.L}",
                                 "the start must lie inside the outer boundary")
        if self.rotation != "2d":
            raise ParameterError("rotation", self.rotation, "'2d' for photon nudging")

    @property
    def d_rot(self) -> float:
        """Rotational diffusion constant D_R = 1/tau_r (1/delta)."""
        return 1.0 / self.tau_r

    @property
    def alpha0_rad(self) -> float:
        """Cut-off angle alpha0 in radians (the field ``alpha0_deg`` and the settings key ``alpha0`` are degrees)."""
        return math.radians(self.alpha0_deg)

    @property
    def alpha0(self) -> float:
        """Cut-off angle in radians; the same as :attr:`alpha0_rad` (prefer that name, it says the unit)."""
        return self.alpha0_rad

    @property
    def effective_outer_radius(self) -> float:
        """``outer_radius``, or 2 L + 10 R_c where none is given (the bounded circle of the (x, y, phi) grid)."""
        if self.outer_radius is None:
            return 2.0 * self.L + 10.0 * self.capture_radius
        return float(self.outer_radius)

    def motility(self, alpha: Any) -> Any:
        """Motility v(alpha) of eq. ``velot`` (vectorised; alpha in radians in [0, pi]).

        The formula is :func:`fpe.models.kinematics.nudging_motility`, which the Monte Carlo kernels compile.
        """
        return nudging_motility(np.asarray(alpha, dtype=float), self.v0, self.f0, self.alpha0_rad)

    def replace(self, **changes: Any) -> PhotonNudgingParameters:
        """A validated copy with some fields changed."""
        return type(self)(**{**asdict(self), **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form for provenance records."""
        # The open plane's circle (if any) is the solver's choice: the FPE records the radius it solved.
        open_plane = self.outer_radius is None and self.outer_boundary == "reflecting"
        return {"model": "photon-nudging", **asdict(self), "d_rot": self.d_rot,
                "outer_radius_used": None if open_plane else self.effective_outer_radius}


@dataclass(frozen=True, kw_only=True)
class FreeABPParameters:
    """Free active Brownian particle (paper eqs. ``1``, ``fokki``, ``mean``).

    Attributes
    ----------
    v0 : float
        Motility (sigma/delta), > 0.
    tau_r : float
        Rotational relaxation time (delta), > 0.
    d_trans : float
        Translational diffusion (sigma^2/delta), >= 0.
    rotation : {"2d", "3d"}
        Disk-like or spherical rotation.
    """

    v0: float = field(default=1.0, metadata=_V0)
    tau_r: float = field(default=65.0, metadata=_TAU_R)
    d_trans: float = field(default=0.0, metadata=_D_TRANS)
    rotation: Rotation = field(default="2d", metadata=_ROTATION)

    def __post_init__(self) -> None:
        _common_checks(self)

    @property
    def d_rot(self) -> float:
        """Rotational diffusion constant D_R (1/delta)."""
        return rotational_diffusion(self.tau_r, self.rotation)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form for provenance records."""
        return {"model": "free-abp", **asdict(self), "d_rot": self.d_rot}
