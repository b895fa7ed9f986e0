"""Where the Markov models are valid: their measured error against the delayed model.

The data are the validity map of docs/validation.md: the delayed Monte Carlo of eq. ``bl``
(``langevin_check.simulate_first_passage(dynamics="delayed")``, N = 1e4 per point, dt = 0.02,
intensity clipped at 0) over beta sigma in {2.5, 5, 10, 15, 20} x delta/tau_R in {1/130, 1/65,
1/26, 1/13, 1/6.5}, at 2d rotation, L = 200 sigma, reflecting wall at x = -100 sigma, v0 = 1,
eta0 = 0.1, delta = 1, D_T = 0; and each closure's relative MFPT error T_FPE/T_MC - 1 there.

Made by (from the repository root, ``OMP_NUM_THREADS=1``)::

    python benchmarks/delayed_closure_map.py --out delayed-map --dt 0.02   # MC, self-consistent, delayed
    python benchmarks/validity_closures.py                                # linear, coarse-grained (same MC)

:func:`validity_note` turns them into the sentence every optical-trap MFPT / arrival result
carries: the closure's error at the nearest map point, or "outside the mapped range".

Photon nudging's FPE solves the true-orientation Markov model or the lag-averaged closure of
the paper's delayed *estimate* of the orientation.  :data:`NUDGING_CLOSURE_MC` and
:data:`NUDGING_CLOSURE_TAU_SCAN` hold the delayed Monte Carlo (1e4 particles per point) with both
FPE models' values; :data:`NUDGING_MC` holds the two Monte Carlo ensembles of Fig. ``6et``
(docs/figures.md: ``fpe figures --only 6et``, 1e3 particles per point, dt = 0.05, open plane, the
paper's v0 = 0.1, f0 = 7, D_T = 0, tau_R = 65).  :func:`nudging_validity_note` states the measured
error at the nearest closure point, or else the ratio of the two 6et ensembles.
"""

from __future__ import annotations

import math
from typing import Any

from fpe.models.parameters import OpticalTrapParameters, PhotonNudgingParameters

__all__ = ["MAP_BETAS", "MAP_DELAY_RATIOS", "MAP_MC", "MAP_RELATIVE_ERROR", "NUDGING_CLOSURE_MC",
           "NUDGING_CLOSURE_TAU_SCAN", "NUDGING_MC",
           "nearest_map_point",
           "nudging_validity_note", "validity_note"]

#: beta sigma of the map columns (beta delta v0 with delta = v0 = 1).
MAP_BETAS = (2.5, 5.0, 10.0, 15.0, 20.0)
#: delta / tau_R of the map rows.
MAP_DELAY_RATIOS = (1 / 130, 1 / 65, 1 / 26, 1 / 13, 1 / 6.5)

#: Delayed-model MFPT (delta) and its standard error at each (tau_R, beta sigma): docs/validation.md,
#: column "delayed MC, dt = 0.02".
MAP_MC: dict[tuple[float, float], tuple[float, float]] = {
    (130.0, 2.5): (362.9, 4.3), (130.0, 5.0): (285.9, 3.5), (130.0, 10.0): (252.8, 3.1),
    (130.0, 15.0): (242.6, 3.0), (130.0, 20.0): (233.6, 2.9),
    (65.0, 2.5): (251.3, 2.6), (65.0, 5.0): (192.0, 2.0), (65.0, 10.0): (171.4, 1.8),
    (65.0, 15.0): (162.7, 1.7), (65.0, 20.0): (160.9, 1.7),
    (26.0, 2.5): (183.6, 1.4), (26.0, 5.0): (135.6, 1.1), (26.0, 10.0): (116.0, 1.0),
    (26.0, 15.0): (111.5, 0.9), (26.0, 20.0): (108.2, 0.9),
    (13.0, 2.5): (165.0, 1.0), (13.0, 5.0): (117.4, 0.7), (13.0, 10.0): (99.4, 0.6),
    (13.0, 15.0): (95.6, 0.6), (13.0, 20.0): (93.5, 0.6),
    (6.5, 2.5): (161.3, 0.7), (6.5, 5.0): (112.8, 0.5), (6.5, 10.0): (95.4, 0.5),
    (6.5, 15.0): (90.5, 0.4), (6.5, 20.0): (88.9, 0.4),
}

#: Relative error T_FPE/T_MC - 1 of each closure at each (tau_R, beta sigma), FPE on the default grids.
#: self-consistent and delayed (one memory state plus the window correction): docs/validation.md; linear
#: and coarse-grained:
#: ``python benchmarks/validity_closures.py`` against the same MC means.
MAP_RELATIVE_ERROR: dict[str, dict[tuple[float, float], float]] = {
    "self-consistent": {
        (130.0, 2.5): -0.025, (130.0, 5.0): -0.011, (130.0, 10.0): -0.017, (130.0, 15.0): -0.024,
        (130.0, 20.0): -0.011,
        (65.0, 2.5): -0.024, (65.0, 5.0): -0.014, (65.0, 10.0): -0.031, (65.0, 15.0): -0.024, (65.0, 20.0): -0.036,
        (26.0, 2.5): -0.037, (26.0, 5.0): -0.044, (26.0, 10.0): -0.037, (26.0, 15.0): -0.045, (26.0, 20.0): -0.040,
        (13.0, 2.5): -0.068, (13.0, 5.0): -0.067, (13.0, 10.0): -0.061, (13.0, 15.0): -0.074, (13.0, 20.0): -0.078,
        (6.5, 2.5): -0.118, (6.5, 5.0): -0.118, (6.5, 10.0): -0.119, (6.5, 15.0): -0.122, (6.5, 20.0): -0.130,
    },
    "delayed": {
        (130.0, 2.5): -0.019, (130.0, 5.0): 0.001, (130.0, 10.0): -0.003, (130.0, 15.0): -0.006, (130.0, 20.0): 0.009,
        (65.0, 2.5): -0.011, (65.0, 5.0): 0.005, (65.0, 10.0): -0.009, (65.0, 15.0): 0.001, (65.0, 20.0): -0.009,
        (26.0, 2.5): -0.005, (26.0, 5.0): -0.007, (26.0, 10.0): 0.006, (26.0, 15.0): -0.001, (26.0, 20.0): 0.008,
        (13.0, 2.5): -0.006, (13.0, 5.0): -0.001, (13.0, 10.0): 0.010, (13.0, 15.0): -0.002, (13.0, 20.0): 0.001,
        (6.5, 2.5): 0.001, (6.5, 5.0): 0.001, (6.5, 10.0): 0.004, (6.5, 15.0): 0.002, (6.5, 20.0): 0.006,
    },
    "linear": {
        (130.0, 2.5): -0.456, (130.0, 5.0): -0.654, (130.0, 10.0): -0.783, (130.0, 15.0): -0.836, (130.0, 20.0): -0.864,
        (65.0, 2.5): -0.273, (65.0, 5.0): -0.528, (65.0, 10.0): -0.718, (65.0, 15.0): -0.788, (65.0, 20.0): -0.830,
        (26.0, 2.5): -0.074, (26.0, 5.0): -0.375, (26.0, 10.0): -0.625, (26.0, 15.0): -0.731, (26.0, 20.0): -0.785,
        (13.0, 2.5): 0.000, (13.0, 5.0): -0.298, (13.0, 10.0): -0.579, (13.0, 15.0): -0.703, (13.0, 20.0): -0.768,
        (6.5, 2.5): 0.007, (6.5, 5.0): -0.280, (6.5, 10.0): -0.571, (6.5, 15.0): -0.696, (6.5, 20.0): -0.766,
    },
    "coarse-grained": {
        (130.0, 2.5): -0.576, (130.0, 5.0): -0.721, (130.0, 10.0): -0.842, (130.0, 15.0): -0.890, (130.0, 20.0): -0.914,
        (65.0, 2.5): -0.365, (65.0, 5.0): -0.583, (65.0, 10.0): -0.767, (65.0, 15.0): -0.836, (65.0, 20.0): -0.876,
        (26.0, 2.5): -0.129, (26.0, 5.0): -0.410, (26.0, 10.0): -0.655, (26.0, 15.0): -0.761, (26.0, 20.0): -0.815,
        (13.0, 2.5): -0.030, (13.0, 5.0): -0.319, (13.0, 10.0): -0.598, (13.0, 15.0): -0.721, (13.0, 20.0): -0.786,
        (6.5, 2.5): -0.008, (6.5, 5.0): -0.291, (6.5, 10.0): -0.581, (6.5, 15.0): -0.705, (6.5, 20.0): -0.775,
    },
}

#: A parameter set is "at" a map point when log(beta sigma) and log(delta/tau_R) are each within this
#: factor of the point's (the map's steps are factors 1.3-2.5); farther away it is outside the mapped range.
NEAREST_FACTOR = 1.5

#: Fixed settings of the map (the note says which of them a run departs from).
MAP_SETTINGS = {"L": 200.0, "x_min": -100.0, "v0": 1.0, "eta0": 0.1, "delay": 1.0, "d_trans": 0.0,
                "rotation": "2d"}


def nearest_map_point(params: OpticalTrapParameters) -> tuple[float, float] | None:
    """The (tau_R, beta sigma) map point nearest to ``params`` in log(beta delta v0), log(delta/tau_R).

    None if beta delta v0 or delta/tau_R is farther than NEAREST_FACTOR from every map point
    (or beta = 0).
    """
    beta = _nearest_level(params.beta * params.delay * params.v0, MAP_BETAS)
    row = _nearest_level(params.delay / params.tau_r, MAP_DELAY_RATIOS)
    if beta is None or row is None:
        return None
    return (round(1.0 / row, 6), beta)


def _nearest_level(value: float, levels: tuple[float, ...]) -> float | None:
    """The level nearest to ``value`` in log space, or None beyond NEAREST_FACTOR (or value <= 0)."""
    if not (math.isfinite(value) and value > 0.0):
        return None
    level = min(levels, key=lambda v: abs(math.log(value / v)))
    return level if abs(math.log(value / level)) <= math.log(NEAREST_FACTOR) else None


def _fmt(value: Any) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def _departure_text(params: Any, settings: dict[str, Any]) -> str:
    """"; measured at k = map value, ..., this run has k = value, ..." for the fixed settings ``params`` changes."""
    changed = [(k, v, getattr(params, k)) for k, v in settings.items() if getattr(params, k) != v]
    if not changed:
        return ""
    return ("; measured at " + ", ".join(f"{k} = {_fmt(m)}" for k, m, _ in changed) + ", this run has "
            + ", ".join(f"{k} = {_fmt(r)}" for k, _, r in changed))


def validity_note(params: OpticalTrapParameters, closure: str) -> str:
    """One sentence on how well ``closure`` predicts the delayed model at ``params``.

    The closure's measured relative error at the nearest validity-map point (with the MC's
    standard error), or "outside the mapped range" with the ranges; the map's fixed settings
    that ``params`` departs from are named (the error was measured at those).
    """
    feedback, ratio = params.beta * params.delay * params.v0, params.delay / params.tau_r
    errors = MAP_RELATIVE_ERROR.get(closure)
    point = nearest_map_point(params)
    where = f"beta delta v0 = {feedback:.3g}, delta/tau_R = {ratio:.3g}"
    if point is None:
        return (f"validity: outside the mapped range ({where}; the map covers beta delta v0 = "
                f"{MAP_BETAS[0]:g}-{MAP_BETAS[-1]:g}, delta/tau_R = 1/130-1/6.5): the closure's error against "
                "the delayed model was not measured here")
    if errors is None:
        return f"validity: closure {closure!r} has no measured error on the validity map"
    tau, beta = point
    mean, sem = MAP_MC[point]
    text = (f"validity: at the nearest validity-map point (beta delta v0 = {beta:g}, delta/tau_R = 1/{tau:g}) "
            f"closure {closure!r} was {100 * errors[point]:+.1f} % off the delayed model "
            f"(MC SE {100 * sem / mean:.1f} %)")
    return text + _departure_text(params, MAP_SETTINGS)


#: Photon nudging, Fig. 6et: (alpha0 in degrees, L in sigma) -> (estimated-orientation MC mean, its SE,
#: true-orientation MC mean, its SE), capture times in delta.
NUDGING_MC: dict[tuple[float, float], tuple[float, float, float, float]] = {
    (15.0, 5.0): (3509, 146, 3605, 149), (15.0, 10.0): (4071, 157, 3535, 142),
    (15.0, 20.0): (4623, 158, 4180, 149), (15.0, 30.0): (4884, 158, 4986, 159),
    (30.0, 5.0): (1724, 72, 1689, 75), (30.0, 10.0): (1838, 72, 1768, 71),
    (30.0, 20.0): (2231, 81, 2000, 74), (30.0, 30.0): (2322, 78, 2201, 71),
    (45.0, 5.0): (1621, 67, 1435, 58), (45.0, 10.0): (1634, 65, 1540, 58),
    (45.0, 20.0): (1872, 63, 1739, 59), (45.0, 30.0): (1884, 60, 1910, 64),
}
#: The fixed settings of the nudging ensembles.
NUDGING_SETTINGS = {"v0": 0.1, "f0": 7.0, "tau_r": 65.0, "d_trans": 0.0, "delay": 1.0}


#: The alpha0 (degrees) and L (sigma) levels of :data:`NUDGING_MC` (a full product grid).
NUDGING_ALPHAS = (15.0, 30.0, 45.0)
NUDGING_DISTANCES = (5.0, 10.0, 20.0, 30.0)


def _nearest_nudging_point(params: PhotonNudgingParameters) -> tuple[float, float] | None:
    """The (alpha0, L) point of :data:`NUDGING_MC` nearest in log space, or None beyond NEAREST_FACTOR."""
    alpha = _nearest_level(params.alpha0_deg, NUDGING_ALPHAS)
    distance = _nearest_level(params.L, NUDGING_DISTANCES)
    return None if alpha is None or distance is None else (alpha, distance)


#: Photon nudging with the estimated orientation, the paper's delayed model, against both FPE models:
#: (alpha0 in degrees, L in sigma) -> (delayed MC mean, its SE, FPE lag-averaged closure, FPE true
#: orientation), capture times in delta.  MC: ``fpe mc --model photon-nudging --orientation estimated
#: --alpha0 A --L L --n 10000 --dt 0.05 --seed 7`` (open plane, no censoring); FPE: ``fpe mfpt --model
#: photon-nudging --alpha0 A --L L [--orientation estimated]`` (open-plane (rho, chi), default grid).
#: docs/validation.md#photon-nudging-with-the-estimated-orientation.
NUDGING_CLOSURE_MC: dict[tuple[float, float], tuple[float, float, float, float]] = {
    (15.0, 10.0): (3835.6, 52.7, 3814.9, 3646.6), (15.0, 20.0): (4417.1, 55.6, 4399.2, 4218.3),
    (30.0, 10.0): (1895.5, 24.7, 1836.3, 1763.1), (30.0, 20.0): (2113.7, 24.5, 2083.2, 2004.8),
    (45.0, 10.0): (1643.7, 19.5, 1642.6, 1576.4), (45.0, 20.0): (1823.8, 20.7, 1807.9, 1738.9),
}
#: The fixed settings of :data:`NUDGING_CLOSURE_MC` (outer_radius None: the open plane).
NUDGING_CLOSURE_SETTINGS = {**NUDGING_SETTINGS, "outer_radius": None, "outer_boundary": "reflecting"}
NUDGING_CLOSURE_DISTANCES = (10.0, 20.0)
#: The same at alpha0 = 30 degrees, L = 20 over the rotation time: tau_R (delta) -> (delayed MC mean, SE,
#: closure, true orientation); the same commands with ``--tau-r``.
NUDGING_CLOSURE_TAU_SCAN: dict[float, tuple[float, float, float, float]] = {
    130.0: (5151.7, 62.6, 5151.4, 4988.7), 65.0: NUDGING_CLOSURE_MC[(30.0, 20.0)],
    26.0: (888.1, 8.6, 866.5, 830.5), 13.0: (606.8, 4.6, 580.8, 553.0), 6.5: (501.6, 2.7, 467.8, 436.5),
}
NUDGING_CLOSURE_TAUS = tuple(NUDGING_CLOSURE_TAU_SCAN)


def _closure_point(params: PhotonNudgingParameters) -> tuple[str, tuple[float, ...], dict[str, Any]] | None:
    """(description, (MC, SE, closure, true), fixed settings) of the nearest closure measurement, or None.

    At tau_R nearest to 65 the (alpha0, L) table; at another tau_R level the tau_R scan at
    alpha0 = 30 degrees, L = 20.  The distance level is the nearest of either table's: a point
    nearer to the Fig. 6et levels L = 5 or 30 is not described by L = 10 or 20.
    """
    tau = _nearest_level(params.tau_r, NUDGING_CLOSURE_TAUS)
    alpha = _nearest_level(params.alpha0_deg, NUDGING_ALPHAS)
    distance = _nearest_level(params.L, NUDGING_DISTANCES)
    if tau is None:
        return None
    if tau != 65.0:
        fixed = {**NUDGING_CLOSURE_SETTINGS, "alpha0_deg": 30.0, "L": 20.0, "tau_r": tau}
        return f"alpha0 = 30 degrees, L = 20, tau_R = {tau:g}", NUDGING_CLOSURE_TAU_SCAN[tau], fixed
    if alpha is None or distance not in NUDGING_CLOSURE_DISTANCES:
        return None
    return f"alpha0 = {alpha:g} degrees, L = {distance:g}", NUDGING_CLOSURE_MC[(alpha, distance)], \
        NUDGING_CLOSURE_SETTINGS


def _closure_text(params: PhotonNudgingParameters, orientation: str) -> str | None:
    """The measured error of the FPE model ``orientation`` against the delayed MC at the nearest point, or None."""
    point = _closure_point(params)
    if point is None:
        return None
    where, (mc, sem, lagged, true), fixed = point
    error = (lagged if orientation == "estimated" else true) / mc - 1.0
    model = "the lag-averaged closure" if orientation == "estimated" else "this true-orientation FPE"
    text = (f"validity: at the nearest measured point ({where}, open plane) {model} was {100 * error:+.1f} % off "
            f"the paper's delayed estimated-orientation model (Monte Carlo, N = 1e4, SE {100 * sem / mc:.1f} %)")
    if orientation != "estimated":
        text += "; --orientation estimated solves the lag-averaged closure"
    return text + _departure_text(params, fixed)


def nudging_validity_note(params: PhotonNudgingParameters, orientation: str = "true") -> str:
    """One sentence on the FPE's nudging model against the paper's delayed estimated-orientation model.

    ``orientation="estimated"``: the lag-averaged closure's measured error at the nearest point of
    :data:`NUDGING_CLOSURE_MC`.  ``"true"``: the true-orientation model's error there, or beyond those
    distances the ratio of the two Monte Carlo means (estimated / true) at the nearest Fig. ``6et``
    point; "outside the mapped range" beyond both.
    """
    closure = _closure_text(params, orientation)
    if closure is not None:
        return closure
    if orientation == "estimated":
        return ("validity: outside the mapped range (alpha0 = 15-45 degrees, L = 10-20 sigma at tau_R = 65; "
                "tau_R = 6.5-130 at alpha0 = 30 degrees, L = 20): the lag-averaged closure's error against the "
                "delayed model was not measured here")
    point = _nearest_nudging_point(params)
    ratios = [est / true for est, _, true, _ in NUDGING_MC.values()]
    span = f"{min(ratios):.2f}-{max(ratios):.2f} over the map, mean {sum(ratios) / len(ratios):.2f}"
    if point is None:
        return ("validity: outside the mapped range (alpha0 = 15-45 degrees, L = 5-30 sigma): this FPE solves "
                "the true-orientation model; the Monte Carlo capture-time ratio of the paper's "
                f"estimated-orientation model to it was {span}")
    est, est_se, true, true_se = NUDGING_MC[point]
    ratio = est / true
    se = ratio * math.hypot(est_se / est, true_se / true)
    text = (f"validity: this FPE solves the true-orientation model; at the nearest measured point (alpha0 = "
            f"{point[0]:g} degrees, L = {point[1]:g}) the Monte Carlo capture-time ratio of the paper's "
            f"estimated-orientation model to it was {ratio:.2f} +- {se:.2f} ({span})")
    return text + _departure_text(params, NUDGING_SETTINGS)

