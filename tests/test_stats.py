"""agents.evaluate.stats: the interquartile mean and stratified bootstrap intervals, against hand-computed
cases and their defining properties."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

from agents.evaluate.stats import (
    STATISTIC_NAMES,
    aggregate,
    cluster_bootstrap,
    confidence_interval,
    iqm,
    ratio_of_sums_interval,
    statistic,
    stratified_bootstrap,
    trimmed_mean,
)


@pytest.mark.parametrize(
    "values, expected",
    [
        ([1, 2, 3, 4, 5, 6, 7, 8], 4.5),        # drop 2 at each end: mean(3, 4, 5, 6)
        ([1, 2, 3, 100], 2.5),                  # drop 1 at each end: mean(2, 3)
        ([1000, 2, 4, 1, 3], 3.0),              # n = 5: floor(1.25) = 1 dropped at each end: mean(2, 3, 4)
        ([7.0], 7.0),
        ([1, 3, 2], 2.0),                       # n = 3: nothing dropped
    ],
)
def test_iqm_hand_computed(values, expected):
    assert iqm(np.array(values, dtype=float)) == pytest.approx(expected)


def test_iqm_matches_scipy_trim_mean_and_works_along_an_axis():
    rng = np.random.default_rng(3)
    for n in range(1, 30):
        x = rng.normal(size=n) ** 3
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    m = rng.normal(size=(4, 11))
    np.testing.assert_allclose(iqm(m, axis=-1), trim_mean(m, 0.25, axis=-1))
    assert trimmed_mean(np.arange(10.0), 0.0) == pytest.approx(4.5)
    with pytest.raises(ValueError):
        trimmed_mean(np.arange(3.0), 0.5)
    with pytest.raises(ValueError):
        iqm(np.array([]))


def test_iqm_of_a_constant_and_its_interval():
    x = np.full(13, 2.75)
    agg = aggregate(x, strata=np.arange(13) % 3, n_boot=200, seed=1)
    assert agg.iqm == agg.mean == agg.median == 2.75
    for name in STATISTIC_NAMES:
        assert getattr(agg, f"{name}_ci") == (2.75, 2.75)


def test_bootstrap_of_two_values_hand_computed():
    # the mean of two draws from {0, 1} is 0 (1/4), 0.5 (1/2) or 1 (1/4): the 95 % interval is [0, 1]
    reps = stratified_bootstrap([0.0, 1.0], None, "mean", n_boot=4000, seed=0)
    assert set(np.unique(reps)) == {0.0, 0.5, 1.0}
    assert np.mean(reps == 0.5) == pytest.approx(0.5, abs=0.03)
    assert confidence_interval([0.0, 1.0], None, "mean", n_boot=4000, seed=0) == (0.0, 1.0)


def test_interval_contains_the_point_estimate():
    rng = np.random.default_rng(7)
    for trial in range(5):
        v = rng.gamma(2.0, size=24)
        strata = np.repeat(np.arange(8), 3)
        agg = aggregate(v, strata, n_boot=500, seed=trial)
        for name in STATISTIC_NAMES:
            lo, hi = getattr(agg, f"{name}_ci")
            assert lo <= getattr(agg, name) <= hi
            assert lo < hi


def test_reproducible_by_seed():
    v = np.linspace(0.0, 1.0, 12) ** 2
    s = np.repeat(["a", "b", "c"], 4)
    a = stratified_bootstrap(v, s, "iqm", n_boot=300, seed=5)
    b = stratified_bootstrap(v, s, "iqm", n_boot=300, seed=5)
    c = stratified_bootstrap(v, s, "iqm", n_boot=300, seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_stratification_keeps_every_stratum_at_its_size():
    # stratum A: three runs of 0, B: one run of 10. A stratified replicate always holds 3 A and 1 B,
    # so its mean is exactly 2.5; resampling the pooled runs would give 0, 2.5, 5, 7.5 or 10.
    v = [0.0, 0.0, 0.0, 10.0]
    s = ["A", "A", "A", "B"]
    reps = stratified_bootstrap(v, s, "mean", n_boot=500, seed=0)
    np.testing.assert_array_equal(reps, np.full(500, 2.5))
    pooled = stratified_bootstrap(v, None, "mean", n_boot=500, seed=0)
    assert len(np.unique(pooled)) > 1
    # two runs per stratum with spread: every replicate mean lies within the strata's means' range
    reps = stratified_bootstrap([0.0, 1.0, 100.0, 101.0], ["A", "A", "B", "B"], "mean", n_boot=500, seed=2)
    assert np.all((reps >= 50.0) & (reps <= 51.0))


def test_nan_runs_are_left_out_and_errors():
    agg = aggregate([1.0, np.nan, 3.0], ["a", "b", "c"], n_boot=100)
    assert agg.n == 2 and agg.n_strata == 2 and agg.mean == 2.0
    empty = aggregate([np.nan], n_boot=10)
    assert empty.n == 0 and np.isnan(empty.iqm)
    assert set(agg.as_dict()) >= {"n", "iqm", "iqm_lo", "iqm_hi", "mean_lo", "median_hi"}
    with pytest.raises(ValueError):
        stratified_bootstrap([1.0, 2.0], ["a"], n_boot=10)
    with pytest.raises(ValueError):
        stratified_bootstrap([1.0], None, n_boot=0)
    with pytest.raises(ValueError):
        statistic("max")
    with pytest.raises(ValueError):
        confidence_interval([1.0, 2.0], None, confidence=1.0)


def test_cluster_bootstrap_resamples_whole_strata():
    # one run per stratum: the stratified interval has zero width, the one over strata does not
    v = [0.0, 1.0, 2.0, 3.0]
    s = ["a", "b", "c", "d"]
    agg = aggregate(v, s, n_boot=500, seed=0)
    assert agg.mean_ci == (1.5, 1.5) and agg.iqm_ci == (1.5, 1.5)
    lo, hi = agg.iqm_ci_strata
    assert lo < 1.5 < hi and 0.0 <= lo and hi <= 3.0
    # a replicate keeps the runs of a stratum together: strata {0, 0} and {10, 10} give means 0, 5 or 10
    reps = cluster_bootstrap([0.0, 0.0, 10.0, 10.0], ["a", "a", "b", "b"], "mean", n_boot=400, seed=1)
    assert set(np.unique(reps)) == {0.0, 5.0, 10.0}
    np.testing.assert_array_equal(reps, cluster_bootstrap([0.0, 0.0, 10.0, 10.0], ["a", "a", "b", "b"], "mean",
                                                          n_boot=400, seed=1))


def test_ratio_of_sums_interval_resamples_whole_strata():
    # the same steps as the reference on every stratum: every replicate's ratio is 1
    assert ratio_of_sums_interval([5, 0, 7], [5, 0, 7]) == (1.0, 1.0)
    # two strata, (num, den) = (1, 2) and (3, 2): replicates {a, a} 0.5, {a, b} or {b, a} 1.0, {b, b} 1.5
    assert ratio_of_sums_interval([1, 3], [2, 2], confidence=0.4, n_boot=4000, seed=0) == (1.0, 1.0)  # the middle half
    reps = []
    for seed in range(3):
        reps.append(ratio_of_sums_interval([1, 3], [2, 2], confidence=0.9, n_boot=4000, seed=seed))
    assert all(r == (0.5, 1.5) for r in reps)   # a quarter of the draws at each end
    # replicates without any reference step have no ratio: left out; none left: nan
    lo, hi = ratio_of_sums_interval([4, 1], [0, 2], confidence=0.9, n_boot=4000, seed=0)
    assert lo == 0.5 and hi == 2.5                # {b, b}: 2/4; {a, b}: 5/2; {a, a} left out
    assert all(np.isnan(ratio_of_sums_interval([1, 2], [0, 0])))
    assert all(np.isnan(ratio_of_sums_interval([], [])))
    with pytest.raises(ValueError, match="one value per stratum"):
        ratio_of_sums_interval([1, 2], [1])
    with pytest.raises(ValueError, match="confidence"):
        ratio_of_sums_interval([1], [1], confidence=1.0)
