"""Compact Langevin Monte Carlo that cross-checks the Fokker--Planck solvers of :mod:`fpe`.

Main entry points
-----------------
simulate_first_passage
    First-passage times of the delayed optical trap (eqs. ``bl``, ``bio1``), its
    Markov closures (``fl``, self-consistent), the coarse-grained model (``flf``)
    and photon nudging (``velot``, ``1p``), returning a :class:`MonteCarloResult`.
simulate_free_abp
    Mean position and MSD of the free ABP (eq. ``mean``).
record_trajectories
    A few trajectories at a stride, for figures.
dt_convergence, statistics
    Weak-order checks, bootstrap intervals, KS comparison with ``fpe`` distributions.
"""

from .config import CLIP_POLICIES, DYNAMICS, NO_WALL, NUDGING_ORIENTATIONS, steps_per_delay
from .free_abp import FreeABPMoments, simulate_free_abp
from .result import MonteCarloResult, Trajectories
from .runner import dt_convergence, record_trajectories, simulate_first_passage
from .statistics import (
    bootstrap_ci,
    censored_mean,
    compare_with_distribution,
    empirical_cdf,
    mean_and_sem,
    weak_order,
)

__all__ = [
    "CLIP_POLICIES",
    "DYNAMICS",
    "NO_WALL",
    "NUDGING_ORIENTATIONS",
    "FreeABPMoments",
    "MonteCarloResult",
    "Trajectories",
    "bootstrap_ci",
    "censored_mean",
    "compare_with_distribution",
    "dt_convergence",
    "empirical_cdf",
    "mean_and_sem",
    "record_trajectories",
    "simulate_first_passage",
    "simulate_free_abp",
    "steps_per_delay",
    "weak_order",
]
