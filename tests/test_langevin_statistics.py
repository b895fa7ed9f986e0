"""Statistics helpers: SE, bootstrap, ECDF, censoring, KS comparison, weak order."""

from dataclasses import dataclass

import numpy as np
import pytest

from fpe.engine.errors import ParameterError
from langevin_check import (
    bootstrap_ci,
    censored_mean,
    compare_with_distribution,
    empirical_cdf,
    mean_and_sem,
    weak_order,
)
from langevin_check.first_passage import disk_crossings, line_crossings


@dataclass
class ExponentialReference:
    scale: float

    def __post_init__(self):
        self.t = np.linspace(0.0, 40.0 * self.scale, 20001)
        self.cdf = 1.0 - np.exp(-self.t / self.scale)
        self.mean = self.scale


def test_mean_sem_bootstrap_and_ecdf(rng):
    samples = rng.exponential(2.0, 5000)
    mean, sem = mean_and_sem(samples)
    assert abs(mean - 2.0) < 4 * sem
    low, high = bootstrap_ci(samples, seed=1)
    assert low < mean < high
    assert (low, high) == bootstrap_ci(samples, seed=1)
    t, f = empirical_cdf(samples[:10], n_total=20)
    assert np.all(np.diff(t) >= 0) and f[-1] == 0.5
    with pytest.raises(ParameterError):
        mean_and_sem([1.0, np.nan])


def test_censored_mean_brackets_and_extrapolates_an_exponential(rng):
    times = rng.exponential(3.0, 20000)
    t_max = 6.0
    summary = censored_mean(times[times <= t_max], censored=int(np.sum(times > t_max)),
                            t_max=t_max)
    assert summary.restricted_mean < 3.0
    exact_restricted = 3.0 * (1.0 - np.exp(-t_max / 3.0))
    assert abs(summary.restricted_mean - exact_restricted) < 4 * summary.restricted_sem
    assert abs(summary.extrapolated_mean - 3.0) < 4 * summary.extrapolated_sem
    assert summary.tail_rate == pytest.approx(1.0 / 3.0, rel=0.1)


def test_compare_with_distribution_accepts_a_matching_sample(rng):
    reference = ExponentialReference(2.0)
    good = compare_with_distribution(rng.exponential(2.0, 3000), reference)
    assert good.ks_pvalue > 1e-3 and abs(good.z_score) < 4
    bad = compare_with_distribution(rng.exponential(2.5, 3000), reference)
    assert bad.ks_pvalue < 1e-6 and bad.z_score > 4
    times = rng.exponential(2.0, 3000)
    censored = compare_with_distribution(times[times <= 3.0], reference,
                                         censored=int(np.sum(times > 3.0)), t_max=3.0)
    assert censored.conditional and censored.ks_pvalue > 1e-3 and abs(censored.z_score) < 4


@pytest.mark.parametrize("order", [0.5, 1.0, 2.0])
def test_weak_order_recovers_a_synthetic_power_law(order):
    dts = (0.04, 0.02, 0.01)
    means = [5.0 + 3.0 * h**order for h in dts]
    estimate = weak_order(dts, means, [1e-6] * 3)
    assert estimate.order == pytest.approx(order)
    assert estimate.richardson_mean == pytest.approx(5.0)
    assert estimate.order_sem < 0.01
    fixed = weak_order(dts, means, [0.01] * 3, assumed_order=1.0)
    assert fixed.extrapolation_order == 1.0 and fixed.richardson_sem > 0.01
    with pytest.raises(ParameterError):
        weak_order((0.04, 0.03, 0.01), means, [0.1] * 3)


def test_in_step_crossing_fractions():
    active = np.ones(2, dtype=bool)
    rows, s = line_crossings(np.array([9.0, 0.0]), np.array([11.0, 1.0]), 10.0, active)
    assert rows.tolist() == [0] and s.tolist() == [0.5]
    rows, s = disk_crossings(np.array([-3.0, -3.0]), np.array([0.0, 5.0]),
                             np.array([1.0, 1.0]), np.array([0.0, 5.0]), (0.0, 0.0), 1.0, active)
    assert rows.tolist() == [0] and s[0] == pytest.approx(0.5)
