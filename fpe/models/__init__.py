"""The paper's physical models: parameters, closures and Fokker--Planck problem builders."""

from fpe.models.closures import CLOSURES, closure_law, coarse_grained_diffusion, coarse_grained_drift
from fpe.models.parameters import FreeABPParameters, OpticalTrapParameters, PhotonNudgingParameters

__all__ = [
    "CLOSURES",
    "FreeABPParameters",
    "OpticalTrapParameters",
    "PhotonNudgingParameters",
    "closure_law",
    "coarse_grained_diffusion",
    "coarse_grained_drift",
]
