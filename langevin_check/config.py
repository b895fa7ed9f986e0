"""Validated run configuration of a Monte Carlo first-passage simulation.

Every public entry point funnels its keyword arguments through
:func:`make_config`, so bad input is refused with a
:class:`~fpe.engine.errors.ParameterError` naming the argument before any particle moves.
The frozen :class:`SimulationConfig` is also what a checkpoint is tied to:
:meth:`SimulationConfig.fingerprint` hashes it, and a chunk file carrying a
different hash is refused instead of being mixed into the result.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

from fpe import __version__ as fpe_version
from fpe.engine.checks import (
    require_choice,
    require_positive,
    require_positive_int,
    require_real,
)
from fpe.engine.errors import ParameterError
from fpe.models.dynamics import DYNAMICS_ALIASES, canonical_dynamics
from fpe.models.parameters import (
    FreeABPParameters,
    OpticalTrapParameters,
    PhotonNudgingParameters,
)

__all__ = [
    "CLIP_POLICIES",
    "DEFAULT_CHUNK_SIZE",
    "DYNAMICS",
    "MAX_PARTICLES",
    "NO_WALL",
    "NUDGING_ORIENTATIONS",
    "SimulationConfig",
    "make_config",
    "steps_per_delay",
]

#: Dynamics names of :func:`langevin_check.simulate_first_passage`: the delayed equations, and the
#: Markov models of :mod:`fpe.models.dynamics` under their canonical (FPE closure) names.  The old
#: name ``"small-delay"`` (= ``"linear"``) is still accepted, with a DeprecationWarning.
DYNAMICS = ("delayed", "linear", "self-consistent", "coarse-grained", "nudging")
#: Intensity-positivity policies: clip 1 + beta*Dx at zero, or raise.
CLIP_POLICIES = ("zero", "raise")
#: Orientation used by the photon-nudging controller.
NUDGING_ORIENTATIONS = ("estimated", "true")
#: Closure law of :mod:`fpe.models.closures` behind each Markov closure dynamics (the same name).
CLOSURE_OF_DYNAMICS = {"linear": "linear", "self-consistent": "self-consistent"}
#: Largest ensemble of one run (its arrival times, 8 bytes each, are held in memory).
MAX_PARTICLES = 10**9

#: ``x_min=NO_WALL`` runs the trap dynamics without a wall (the default is the model's ``params.x_min``).
NO_WALL = -math.inf

#: Default particles per chunk: small enough that n = 1000 splits into 2 chunks (two workers) and
#: n = 1e4 into 20 that balance over 1, 2, 4 or 5 workers; a worker runs its chunks side by side.
DEFAULT_CHUNK_SIZE = 512

# Relative tolerance on delay/dt being an integer: generous enough for decimal
# step sizes such as 0.01 (1/0.01 = 100.00000000000001), far below one step.
_INTEGRAL_TOLERANCE = 1e-9
#: Largest delay/dt: the history buffer holds this many positions for every particle slot.
MAX_STEPS_PER_DELAY = 100_000


def steps_per_delay(delay: float, dt: float) -> int:
    """Number of time steps m = delay/dt of the exact history buffer.

    Parameters
    ----------
    delay : float
        Feedback delay delta (units of delta).
    dt : float
        Time step (units of delta), > 0.

    Returns
    -------
    int
        m >= 1 such that m * dt equals the delay within round-off.

    Raises
    ------
    ParameterError
        Naming ``dt`` when delay/dt is not an integer (the delayed position
        x(t - delta) would have to be interpolated, which the Euler--Maruyama
        scheme with an exact history buffer does not do).
    """
    dt = require_positive("dt", dt, hint="the time step, in delta")
    ratio = delay / dt
    if not ratio <= MAX_STEPS_PER_DELAY:  # also catches inf (dt = 1e-300)
        raise ParameterError("dt", dt, f">= delay/{MAX_STEPS_PER_DELAY:.0e} = {delay / MAX_STEPS_PER_DELAY:.3g}",
                             "the exact history buffer holds delay/dt positions per particle")
    m = round(ratio)
    if m < 1 or abs(ratio - m) > _INTEGRAL_TOLERANCE * max(1.0, ratio):
        raise ParameterError(
            "dt", dt,
            f"a divisor of the delay {delay:g} (delay/dt = {ratio:.6g} must be an integer)",
            f"use dt = {delay / max(1, math.ceil(ratio)):.6g}",
        )
    return int(m)


@dataclass(frozen=True, kw_only=True)
class SimulationConfig:
    """Everything that determines the numbers of a run (and nothing that does not).

    Attributes
    ----------
    params : OpticalTrapParameters or PhotonNudgingParameters
        Physical parameters (units: sigma, delta).
    dynamics : str
        One of :data:`DYNAMICS`.
    orientation : str or None
        ``"estimated"`` or ``"true"`` for nudging, ``None`` otherwise.
    clip : str
        Intensity policy, one of :data:`CLIP_POLICIES`.
    n : int
        Number of particles.
    dt : float
        Time step (delta).
    seed : int
        Root seed of all random streams.
    t_max : float or None
        Censoring time (delta); ``None`` runs until every particle arrived.
    x_min : float or None
        Reflecting wall position (sigma) of the trap dynamics, by default the
        model's ``params.x_min`` (the Fokker--Planck wall); ``None`` = no wall.
    chunk_size : int
        Particles per independent chunk (fixes the random streams).
    slots : int
        Working-set slots per chunk (<= chunk_size); arrived particles' slots are
        refilled from the chunk's queue.  Part of the streams' layout.
    phi0 : float or None
        Initial in-plane orientation angle (rad); ``None`` = uniform.
    record : int
        Number of particles (of chunk 0) whose trajectories are recorded.
    stride : int
        Recording stride in time steps.
    """

    params: OpticalTrapParameters | PhotonNudgingParameters
    dynamics: str
    orientation: str | None
    clip: str
    n: int
    dt: float
    seed: int
    t_max: float | None
    x_min: float | None
    chunk_size: int
    slots: int
    phi0: float | None
    record: int
    stride: int

    @property
    def n_chunks(self) -> int:
        """Number of chunks, fixed by n and chunk_size (never by the worker count)."""
        return -(-self.n // self.chunk_size)

    def chunk_bounds(self, index: int) -> tuple[int, int]:
        """First particle index and particle count of chunk ``index``."""
        start = index * self.chunk_size
        return start, min(self.chunk_size, self.n - start)

    def chunk_width(self, index: int) -> int:
        """Working-set slots of chunk ``index``: min(slots, its particle count)."""
        return min(self.slots, self.chunk_bounds(index)[1])

    @property
    def history_steps(self) -> int | None:
        """Steps m = delay/dt of the history buffer, or None for Markov dynamics."""
        if self.dynamics == "delayed" or (
            self.dynamics == "nudging" and self.orientation == "estimated"
        ):
            return steps_per_delay(self.params.delay, self.dt)
        return None

    def as_record(self) -> dict[str, Any]:
        """JSON-ready description (provenance and checkpoint fingerprint)."""
        record = asdict(self)
        record["params"] = self.params.to_dict()
        record["version"] = fpe_version
        return record

    def fingerprint(self) -> str:
        """SHA-256 of :meth:`as_record`; identifies the run a chunk file belongs to."""
        text = json.dumps(self.as_record(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _require_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", seed, "an integer >= 0", "give e.g. seed=12345")
    return seed


_INFINITE_HINT = (
    "beta = 0 gives no mean drift to the target and there is no wall (x_min = NO_WALL): the mean "
    "first-passage time is infinite and the run would not end; give t_max (a censored, restricted "
    "mean) or a finite x_min",
    "f0 = 0 without an outer circle is a free ABP in the open plane: the mean capture time is infinite "
    "and the run would not end; give t_max (a censored, restricted mean) or params.outer_radius",
)


def _wall(params: OpticalTrapParameters, x_min: float | None) -> tuple[OpticalTrapParameters, float | None]:
    """The trap's parameters and Monte Carlo wall: the model's x_min by default, NO_WALL -> None."""
    if x_min is None:
        return params, params.x_min
    if x_min == NO_WALL:
        return params, None
    x_min = require_real("x_min", x_min)
    if x_min >= 0.0:
        raise ParameterError("x_min", x_min, "< 0, None (the model's wall) or NO_WALL",
                             "the start x = 0 must lie inside the wall")
    return (params if x_min == params.x_min else params.replace(x_min=x_min)), x_min


def _mfpt_infinite(params: Any, dynamics: str, x_min: float | None) -> bool:
    """True where no particle is pushed to the target and nothing confines it: the MFPT is infinite.

    The trap without a wall at beta = 0 is an unbiased walk in x (every closure's mean x-velocity
    is 0), and nudging with f0 = 0 and no outer circle is a free ABP in the plane (recurrent, with
    an infinite mean return time).
    """
    if dynamics == "nudging":
        return params.f0 == 0.0 and params.outer_radius is None
    return x_min is None and params.beta == 0.0


def make_config(
    params: Any,
    *,
    dynamics: str,
    orientation: str | None = None,
    clip: str = "zero",
    n: int,
    dt: float,
    seed: int,
    t_max: float | None = None,
    x_min: float | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    slots: int | None = None,
    phi0: float | None = None,
    record: int = 0,
    stride: int = 1,
) -> SimulationConfig:
    """Validate the keyword configuration of a run (see ``simulate_first_passage``).

    ``x_min=None`` means the model's wall ``params.x_min`` (the one the
    Fokker--Planck solves use); another value replaces it in ``params`` too, so the
    run's parameters describe the problem solved; :data:`NO_WALL` removes the wall.
    A run whose MFPT is infinite (no wall and no drift to the target) needs a
    ``t_max`` and is refused without one.
    """
    require_choice("dynamics", dynamics, (*DYNAMICS, *DYNAMICS_ALIASES))
    dynamics = canonical_dynamics(dynamics)
    if dynamics == "nudging":
        if not isinstance(params, PhotonNudgingParameters):
            raise ParameterError("params", type(params).__name__, "PhotonNudgingParameters",
                                 "dynamics='nudging' needs the photon-nudging parameters")
        orientation = "estimated" if orientation is None else orientation
        require_choice("orientation", orientation, NUDGING_ORIENTATIONS)
        if x_min is not None:
            raise ParameterError("x_min", x_min, "None for nudging",
                                 "the nudging plane has no wall; the target is a disk")
    else:
        if isinstance(params, FreeABPParameters):
            raise ParameterError("params", "FreeABPParameters", "OpticalTrapParameters",
                                 "the free ABP has no target: use simulate_free_abp")
        if not isinstance(params, OpticalTrapParameters):
            raise ParameterError("params", type(params).__name__, "OpticalTrapParameters")
        if orientation is not None:
            raise ParameterError("orientation", orientation, "None for the optical trap",
                                 "the trap models use the true orientation; rotation is "
                                 "set by params.rotation")
    require_choice("clip", clip, CLIP_POLICIES)
    n = require_positive_int("n", n)
    if n > MAX_PARTICLES:
        raise ParameterError("n", n, f"<= {MAX_PARTICLES:.0e} particles per run",
                             "the arrival times alone take 8 bytes per particle; run several seeds and pool them")
    dt = require_positive("dt", dt, hint="the time step, in delta")
    seed = _require_seed(seed)
    if t_max is not None:
        t_max = require_positive("t_max", t_max, hint="censoring time in delta, or None")
    if dynamics != "nudging":
        params, x_min = _wall(params, x_min)
    chunk_size = require_positive_int("chunk_size", chunk_size)
    slots = chunk_size if slots is None else require_positive_int("slots", slots)
    if slots > chunk_size:
        raise ParameterError("slots", slots, f"<= chunk_size = {chunk_size}",
                             "a chunk cannot run more slots than it has particles")
    if phi0 is not None:
        phi0 = require_real("phi0", phi0)
    record = require_positive_int("record", record, minimum=0)
    if record > min(n, slots):
        raise ParameterError("record", record, f"<= min(n, slots) = {min(n, slots)}",
                             "trajectories are recorded from the first slots of the first chunk only")
    stride = require_positive_int("stride", stride)
    if t_max is None and _mfpt_infinite(params, dynamics, x_min):
        raise ParameterError("t_max", None, "a censoring time > 0 for this run",
                             _INFINITE_HINT[dynamics == "nudging"])
    config = SimulationConfig(
        params=params, dynamics=dynamics, orientation=orientation, clip=clip, n=n, dt=dt,
        seed=seed, t_max=t_max, x_min=x_min, chunk_size=chunk_size, slots=slots, phi0=phi0,
        record=record, stride=stride,
    )
    # Evaluated now so that a non-integral delay/dt fails before any work is scheduled.
    _ = config.history_steps
    return config
