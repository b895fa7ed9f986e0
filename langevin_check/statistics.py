r"""Statistics of Monte Carlo first-passage samples and comparison with ``fpe``.

* :func:`mean_and_sem`, :func:`bootstrap_ci`, :func:`empirical_cdf`;
* :func:`censored_mean`: what to report when some particles had not arrived
  by t_max -- the restricted mean E[min(T, t_max)] (a strict lower bound of the
  MFPT) and, flagged as an extrapolation, that bound plus an exponential tail
  fitted to the late arrivals;
* :func:`compare_with_distribution`: Kolmogorov--Smirnov test and z-score of the
  mean against an ``fpe`` arrival-time distribution (any object with ``t``,
  ``cdf`` and ``mean``);
* :func:`weak_order`: observed weak order and Richardson extrapolation from
  runs at dt, dt/2, dt/4.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fpe.engine.errors import ParameterError

__all__ = [
    "TAIL_FIT_MAX_SURVIVAL",
    "CensoredMean",
    "DistributionComparison",
    "WeakOrderEstimate",
    "bootstrap_ci",
    "censored_mean",
    "compare_with_distribution",
    "empirical_cdf",
    "mean_and_sem",
    "weak_order",
]


def _samples(values) -> np.ndarray:
    array = np.asarray(values, dtype=float).ravel()
    if array.size == 0:
        raise ParameterError("samples", "[]", "at least one sample")
    if not np.all(np.isfinite(array)):
        raise ParameterError("samples", "non-finite values", "finite arrival times",
                             "drop censored (NaN) entries and pass their count separately")
    return array


def mean_and_sem(samples) -> tuple[float, float]:
    """Sample mean and its standard error s / sqrt(N) (NaN SE for a single sample)."""
    array = _samples(samples)
    sem = float(array.std(ddof=1) / math.sqrt(array.size)) if array.size > 1 else math.nan
    return float(array.mean()), sem


def bootstrap_ci(samples, statistic: Callable[[np.ndarray], float] = np.mean, *,
                 n_resamples: int = 2000, confidence: float = 0.95,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``statistic``.

    Parameters
    ----------
    samples : array_like
        Finite samples (e.g. arrival times, delta).
    statistic : callable
        Maps a 1-D array to a float; default the mean.
    n_resamples : int
        Number of bootstrap resamples.
    confidence : float
        Coverage in (0, 1).
    seed : int
        Seed of the resampling generator (fixed => reproducible interval).
    """
    array = _samples(samples)
    if not 0.0 < confidence < 1.0:
        raise ParameterError("confidence", confidence, "in (0, 1)")
    rng = np.random.default_rng(seed)
    values = np.array([statistic(array[rng.integers(0, array.size, array.size)])
                       for _ in range(int(n_resamples))])
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def empirical_cdf(times, *, n_total: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Empirical arrival-time CDF: sorted times and F at each of them.

    With ``n_total`` (arrived + censored) F is normalised by all particles, so it
    tops out at the arrived fraction instead of 1.
    """
    array = np.sort(_samples(times))
    total = array.size if n_total is None else int(n_total)
    if total < array.size:
        raise ParameterError("n_total", n_total, f">= number of times ({array.size})")
    return array, np.arange(1, array.size + 1) / total


#: Largest censored fraction S(t_max) for which :func:`censored_mean` extrapolates an exponential
#: tail.  Until the median arrival time has been observed the arrivals are the early, pre-asymptotic
#: ones (e.g. the ballistic front of an active particle), and a rate fitted to them says nothing about
#: the tail: ``fpe mc --L 20 --n 200 --t-max 3`` (79 % censored) extrapolated 5.8 +- 0.6 against an
#: uncensored MFPT of 84.5 +- 8.2 (``fpe mc --L 20 --n 200``).
TAIL_FIT_MAX_SURVIVAL = 0.5


@dataclass(frozen=True)
class CensoredMean:
    """MFPT estimates from a sample censored at t_max.

    Attributes
    ----------
    restricted_mean : float
        E[min(T, t_max)] (delta), a strict lower bound of the MFPT.
    restricted_sem : float
        Its standard error (delta).
    extrapolated_mean : float
        restricted_mean + S(t_max) / lambda, with lambda the exponential tail
        rate fitted to arrivals after the survival fell half-way to S(t_max);
        NaN if no arrivals are available for the fit, or if S(t_max) >
        :data:`TAIL_FIT_MAX_SURVIVAL` (fewer than half arrived: the arrivals seen
        are the early ones, not a tail).  An extrapolation.
    extrapolated_sem : float
        Delta-method standard error of ``extrapolated_mean`` (delta).
    tail_rate : float
        Fitted tail rate lambda (1/delta), NaN if not available.
    survival_at_t_max : float
        Censored fraction S(t_max).
    """

    restricted_mean: float
    restricted_sem: float
    extrapolated_mean: float
    extrapolated_sem: float
    tail_rate: float
    survival_at_t_max: float


def censored_mean(times, *, censored: int, t_max: float) -> CensoredMean:
    """Censoring-aware MFPT estimates (see :class:`CensoredMean`).

    Parameters
    ----------
    times : array_like
        Arrival times of the arrived particles (all <= t_max), delta.
    censored : int
        Number of particles still racing at t_max.
    t_max : float
        Censoring time (delta).
    """
    arrived = np.sort(np.asarray(times, dtype=float).ravel())
    total = arrived.size + int(censored)
    if total == 0:
        raise ParameterError("times", "[]", "at least one particle")
    capped = np.concatenate([arrived, np.full(int(censored), float(t_max))])
    restricted = float(capped.mean())
    restricted_sem = float(capped.std(ddof=1) / math.sqrt(total)) if total > 1 else math.nan
    survival = censored / total
    if censored == 0:
        return CensoredMean(restricted, restricted_sem, restricted, restricted_sem, math.nan, 0.0)
    if survival > TAIL_FIT_MAX_SURVIVAL:
        return CensoredMean(restricted, restricted_sem, math.nan, math.nan, math.nan, survival)
    # Tail window: from the time the survival fell half-way from 1 to S(t_max).
    half_way = 0.5 * (1.0 + survival)
    survival_curve = 1.0 - np.arange(1, arrived.size + 1) / total
    crossing = np.flatnonzero(survival_curve <= half_way)
    if crossing.size == 0:
        return CensoredMean(restricted, restricted_sem, math.nan, math.nan, math.nan, survival)
    start = arrived[crossing[0]]
    events = int(np.count_nonzero(arrived > start))
    exposure = float(np.sum(capped[capped > start] - start))
    if events == 0 or exposure <= 0.0:
        return CensoredMean(restricted, restricted_sem, math.nan, math.nan, math.nan, survival)
    rate = events / exposure
    tail = survival / rate
    sem = math.sqrt(restricted_sem**2 + tail**2 / events + survival * (1 - survival) / total
                    / rate**2)
    return CensoredMean(restricted, restricted_sem, restricted + tail, sem, rate, survival)


@dataclass(frozen=True)
class DistributionComparison:
    """Monte Carlo sample versus an ``fpe`` arrival-time distribution.

    Attributes
    ----------
    ks_statistic, ks_pvalue : float
        One-sample Kolmogorov--Smirnov test of the arrival times against the
        reference CDF (conditioned on T <= t_max when censored).
    z_score : float
        (mc_mean - reference_mean) / mc_sem.
    mc_mean, mc_sem : float
        Monte Carlo mean (delta) -- the restricted mean E[min(T, t_max)] when
        censored -- and its standard error.
    reference_mean : float
        The corresponding reference value: ``reference.mfpt`` (``reference.mean`` if it
        has none; NaN when the reference did not resolve its mean) or, when censored,
        the integral of 1 - F(t) from 0 to t_max.
    conditional : bool
        True when censoring forced the conditional/restricted comparison.
    """

    ks_statistic: float
    ks_pvalue: float
    z_score: float
    mc_mean: float
    mc_sem: float
    reference_mean: float
    conditional: bool


def compare_with_distribution(times, reference, *, censored: int = 0,
                              t_max: float | None = None) -> DistributionComparison:
    """KS test and z-score of the mean against ``reference`` (attributes t, cdf, mean).

    Parameters
    ----------
    times : array_like or MonteCarloResult
        Arrival times of arrived particles; a result object supplies its own
        ``times``, ``censored`` and ``t_max``.
    reference : object
        ``t`` (increasing times), ``cdf`` (same shape), ``mean`` (float).
    censored : int
        Particles censored at ``t_max``.
    t_max : float, optional
        Censoring time (required if ``censored`` > 0).
    """
    if hasattr(times, "times") and hasattr(times, "censored"):
        censored, t_max, times = times.censored, times.t_max, times.times
    from scipy import stats  # lazy: a ~1 s import that every Monte Carlo worker process would pay at start-up

    arrived = _samples(times)
    grid = np.asarray(reference.t, dtype=float)
    cdf = np.asarray(reference.cdf, dtype=float)
    if grid.ndim != 1 or grid.shape != cdf.shape or np.any(np.diff(grid) <= 0.0):
        raise ParameterError("reference", "t/cdf", "1-D increasing t and cdf of the same shape")

    def reference_cdf(t):
        return np.interp(t, grid, cdf, left=0.0)

    if censored:
        if t_max is None:
            raise ParameterError("t_max", t_max, "the censoring time when censored > 0")
        at_cut = float(reference_cdf(t_max))
        if at_cut <= 0.0:
            raise ParameterError("reference", "cdf(t_max) = 0", "> 0 at the censoring time")
        ks = stats.kstest(arrived, lambda t: np.minimum(reference_cdf(t) / at_cut, 1.0))
        summary = censored_mean(arrived, censored=censored, t_max=t_max)
        mc_mean, mc_sem = summary.restricted_mean, summary.restricted_sem
        fine = np.linspace(0.0, float(t_max), 4097)
        reference_mean = float(np.trapezoid(1.0 - reference_cdf(fine), fine))
    else:
        ks = stats.kstest(arrived, reference_cdf)
        mc_mean, mc_sem = mean_and_sem(arrived)
        # A distribution that did not resolve its mean (fpe's ``mfpt`` is NaN then) gives no z-score.
        reference_mean = float(getattr(reference, "mfpt", reference.mean))
    z = (mc_mean - reference_mean) / mc_sem if mc_sem > 0 else math.nan
    return DistributionComparison(float(ks.statistic), float(ks.pvalue), float(z), mc_mean,
                                  mc_sem, reference_mean, bool(censored))


@dataclass(frozen=True)
class WeakOrderEstimate:
    """Observed weak order and Richardson extrapolation from dt, dt/2, dt/4.

    Attributes
    ----------
    dts : tuple of float
        The three step sizes (delta).
    means, sems : tuple of float
        Mean (delta) and standard error at each step size.
    order : float
        Observed order p = log2(|m1 - m2| / |m2 - m3|) (NaN if undefined).
    order_sem : float
        Delta-method standard error of p (independent runs).
    extrapolation_order : float
        Order q used for the extrapolation (``assumed_order``, else p if
        positive and finite, else 1).
    richardson_mean, richardson_sem : float
        m3 + (m3 - m2) / (2^q - 1) and its standard error.
    """

    dts: tuple[float, float, float]
    means: tuple[float, float, float]
    sems: tuple[float, float, float]
    order: float
    order_sem: float
    extrapolation_order: float
    richardson_mean: float
    richardson_sem: float


def weak_order(dts: Sequence[float], means: Sequence[float], sems: Sequence[float], *,
               assumed_order: float | None = None) -> WeakOrderEstimate:
    """Observed weak order and Richardson-extrapolated mean (see :class:`WeakOrderEstimate`).

    ``dts`` must halve twice: (dt, dt/2, dt/4).
    """
    if len(dts) != 3 or len(means) != 3 or len(sems) != 3:
        raise ParameterError("dts", dts, "three step sizes (dt, dt/2, dt/4) with means and sems")
    d1, d2, d3 = map(float, dts)
    if not (math.isclose(d1, 2 * d2, rel_tol=1e-9) and math.isclose(d2, 2 * d3, rel_tol=1e-9)):
        raise ParameterError("dts", dts, "(dt, dt/2, dt/4)")
    m1, m2, m3 = map(float, means)
    s1, s2, s3 = map(float, sems)
    a, b = m1 - m2, m2 - m3
    if a != 0.0 and b != 0.0:
        order = math.log2(abs(a) / abs(b))
        var = (s1**2 + s2**2) / a**2 + (s2**2 + s3**2) / b**2 + 2.0 * s2**2 / (a * b)
        order_sem = math.sqrt(max(var, 0.0)) / math.log(2.0)
    else:
        order, order_sem = math.nan, math.nan
    if assumed_order is not None:
        q = float(assumed_order)
    else:
        q = order if math.isfinite(order) and order > 0.0 else 1.0
    ratio = 2.0**q
    richardson = m3 + (m3 - m2) / (ratio - 1.0)
    richardson_sem = math.sqrt((ratio * s3) ** 2 + s2**2) / (ratio - 1.0)
    return WeakOrderEstimate((d1, d2, d3), (m1, m2, m3), (s1, s2, s3), order, order_sem, q,
                             richardson, richardson_sem)
