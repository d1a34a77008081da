"""Aggregate statistics of benchmark runs: interquartile mean and stratified bootstrap intervals.

A benchmark gives one number per *run* (a scenario flown by a method with one training seed).
Runs are grouped into *strata* (the scenarios): a scenario's runs differ only by the training
seed, while scenarios differ in everything. The statistics follow the method of Agarwal et al.,
"Deep reinforcement learning at the edge of the statistical precipice" (NeurIPS 2021), written
here in NumPy (the rliable package cannot be installed beside the project's pins):

- :func:`iqm`: the interquartile mean, the mean of the middle half of the runs (the
  ``floor(n / 4)`` smallest and largest values are dropped, as ``scipy.stats.trim_mean(x, 0.25)``
  does): robust to a few outlying runs, and less noisy than the median.
- :func:`stratified_bootstrap`: the statistic over bootstrap replicates in which the runs of each
  stratum are resampled with replacement within that stratum (each stratum keeps its size), so
  every replicate holds every scenario with as many runs as the data.
- :func:`confidence_interval`: the percentile interval of those replicates (95 % by default).
- :func:`aggregate`: mean, median and IQM with their intervals (:class:`Aggregate`).

What the stratified interval measures: the spread due to the runs *within* the strata (training
seeds). A method with one run per stratum (a deterministic planner or heuristic) gets an interval
of zero width. :func:`cluster_bootstrap` answers the other question, how much the statistic
depends on which strata (scenarios) were drawn: it resamples whole strata with replacement, each
with all its runs; :class:`Aggregate` carries its IQM interval as :attr:`Aggregate.iqm_ci_strata`.

Everything is seeded (``seed``) and deterministic for a seed. NaN values (a run whose metric is
undefined) are left out before anything is computed; :attr:`Aggregate.n` counts what was used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = [
    "STATISTIC_NAMES",
    "Aggregate",
    "StatisticName",
    "aggregate",
    "cluster_bootstrap",
    "confidence_interval",
    "iqm",
    "ratio_of_sums_interval",
    "statistic",
    "stratified_bootstrap",
    "trimmed_mean",
]

StatisticName = Literal["mean", "median", "iqm"]
STATISTIC_NAMES: tuple[str, ...] = ("mean", "median", "iqm")
"""The statistics :func:`statistic` knows."""


def trimmed_mean(x: np.ndarray, proportion: float, axis: int = -1) -> np.ndarray | float:
    """Mean of ``x`` along ``axis`` after dropping ``floor(proportion n)`` values at each end.

    Args:
        x: values; ``n`` of them along ``axis`` (``n >= 1``).
        proportion: the fraction cut from each end, in ``[0, 0.5)``.
        axis: the axis of the runs.

    Returns:
        The trimmed mean (a float for a 1-D ``x``, else an array without ``axis``).
    """
    if not 0.0 <= proportion < 0.5:
        raise ValueError(f"proportion must lie in [0, 0.5), got {proportion}")
    a = np.sort(np.asarray(x, dtype=np.float64), axis=axis)
    n = a.shape[axis]
    if n == 0:
        raise ValueError("trimmed_mean of no values")
    k = int(np.floor(proportion * n))
    kept = np.take(a, np.arange(k, n - k), axis=axis)
    out = np.mean(kept, axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: :func:`trimmed_mean` with a quarter cut from each end."""
    return trimmed_mean(x, 0.25, axis=axis)


def _median(x: np.ndarray, axis: int = -1) -> np.ndarray | float:
    out = np.median(np.asarray(x, dtype=np.float64), axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray | float:
    out = np.mean(np.asarray(x, dtype=np.float64), axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def statistic(name: str) -> Callable[..., np.ndarray | float]:
    """The function ``f(x, axis=-1)`` of a statistic named in :data:`STATISTIC_NAMES`."""
    if name == "mean":
        return _mean
    if name == "median":
        return _median
    if name == "iqm":
        return iqm
    raise ValueError(f"unknown statistic {name!r}; choose from {STATISTIC_NAMES}")


def _clean(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    s = np.zeros(v.shape[0], dtype=np.int64) if strata is None else np.asarray(strata, dtype=object).reshape(-1)
    if s.shape[0] != v.shape[0]:
        raise ValueError(f"values ({v.shape[0]}) and strata ({s.shape[0]}) differ in length")
    keep = ~np.isnan(v)
    return v[keep], s[keep]


def _bootstrap_input(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None,
                     stat: str | Callable[..., np.ndarray | float], n_boot: int):
    """``(f, v, s)``: the statistic's function, the non-NaN values ``(m,)`` and their strata ``(m,)``
    of a bootstrap's arguments, checked (``n_boot >= 1``, a known statistic, some values)."""
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    f = statistic(stat) if isinstance(stat, str) else stat
    v, s = _clean(values, strata)
    if v.size == 0:
        raise ValueError("no (non-NaN) values to bootstrap")
    return f, v, s


def stratified_bootstrap(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None,
                         stat: str | Callable[..., np.ndarray | float] = "iqm", *, n_boot: int = 2000,
                         seed: int = 0) -> np.ndarray:
    """The statistic over ``n_boot`` stratified bootstrap replicates (see the module docstring).

    Args:
        values: ``(n,)`` one value per run (NaN runs are left out).
        strata: ``(n,)`` the stratum (e.g. scenario key) of each run; None: one stratum.
        stat: a name of :data:`STATISTIC_NAMES` or ``f(x (B, n), axis=-1) -> (B,)``.
        n_boot: replicates.
        seed: seed of the resampling (same seed, same replicates).

    Returns:
        ``(n_boot,)`` the statistic of each replicate.
    """
    f, v, s = _bootstrap_input(values, strata, stat, n_boot)
    rng = np.random.default_rng(seed)
    groups: dict[object, list[int]] = {}
    for i, key in enumerate(s.tolist()):
        groups.setdefault(key, []).append(i)
    parts = []
    for key in sorted(groups, key=str):  # a fixed order: the result does not depend on the input's order of strata
        idx = np.asarray(groups[key])
        parts.append(v[idx][rng.integers(0, idx.size, size=(n_boot, idx.size))])
    sample = np.concatenate(parts, axis=1)  # (n_boot, n): every replicate holds every stratum at its size
    return np.asarray(f(sample, axis=-1), dtype=np.float64).reshape(n_boot)


def cluster_bootstrap(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None,
                      stat: str | Callable[..., np.ndarray | float] = "iqm", *, n_boot: int = 2000,
                      seed: int = 0) -> np.ndarray:
    """The statistic over ``n_boot`` replicates that resample whole strata with replacement (as
    many strata as the data has, each drawn with all its runs; see the module docstring).

    Args and returns: as :func:`stratified_bootstrap` (``stat`` is applied to each replicate's
    pooled runs, ``f(x (m,), axis=-1)``).
    """
    f, v, s = _bootstrap_input(values, strata, stat, n_boot)
    keys = sorted(set(s.tolist()), key=str)
    groups = [v[np.asarray([x == k for x in s.tolist()])] for k in keys]
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(groups), size=(n_boot, len(groups)))
    return np.array([float(f(np.concatenate([groups[g] for g in row]), axis=-1)) for row in picks])


def _percentile_interval(reps: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(reps, [tail, 100.0 - tail])
    return float(lo), float(hi)


def confidence_interval(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None,
                        stat: str | Callable[..., np.ndarray | float] = "iqm", *, confidence: float = 0.95,
                        n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """The percentile interval ``(lo, hi)`` of :func:`stratified_bootstrap` at ``confidence``."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    return _percentile_interval(stratified_bootstrap(values, strata, stat, n_boot=n_boot, seed=seed), confidence)


def ratio_of_sums_interval(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray, *,
                           confidence: float = 0.95, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile interval of ``sum(num) / sum(den)`` when whole strata are resampled with
    replacement: ``num``, ``den`` ``(k,)`` hold one value per stratum (for example a method's and
    the planner's chain-up steps per scenario). Replicates whose ``sum(den)`` is 0 have no ratio and
    are left out (the interval is conditional on the denominator being positive); ``(nan, nan)``
    when none is left.

    Raises:
        ValueError: shapes differ, or ``confidence`` is outside (0, 1).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    a = np.asarray(num, dtype=np.float64).reshape(-1)
    b = np.asarray(den, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"num and den must have one value per stratum each, got {a.shape} and {b.shape}")
    if a.size == 0:
        return (float("nan"), float("nan"))
    picks = np.random.default_rng(seed).integers(0, a.size, size=(n_boot, a.size))
    top, bottom = a[picks].sum(axis=1), b[picks].sum(axis=1)
    ok = bottom > 0
    if not ok.any():
        return (float("nan"), float("nan"))
    return _percentile_interval(top[ok] / bottom[ok], confidence)


@dataclass(frozen=True)
class Aggregate:
    """Point estimates and stratified bootstrap intervals of one metric over runs.

    Attributes:
        n: runs used (non-NaN). n_strata: strata among them.
        mean, median, iqm: point estimates (NaN when ``n == 0``).
        mean_ci, median_ci, iqm_ci: ``(lo, hi)`` stratified intervals at :attr:`confidence`.
        iqm_ci_strata: the IQM's interval when whole strata are resampled (:func:`cluster_bootstrap`).
        confidence: the intervals' level; n_boot, seed: the bootstrap's.
    """

    n: int
    n_strata: int
    mean: float
    median: float
    iqm: float
    mean_ci: tuple[float, float]
    median_ci: tuple[float, float]
    iqm_ci: tuple[float, float]
    iqm_ci_strata: tuple[float, float]
    confidence: float
    n_boot: int
    seed: int

    def as_dict(self) -> dict[str, float | int]:
        """Flat plain data (``iqm_lo``, ``iqm_hi``, ...) for a CSV row."""
        d: dict[str, float | int] = {"n": self.n, "n_strata": self.n_strata}
        for name in STATISTIC_NAMES:
            d[name] = getattr(self, name)
            lo, hi = getattr(self, f"{name}_ci")
            d[f"{name}_lo"], d[f"{name}_hi"] = lo, hi
        d["iqm_strata_lo"], d["iqm_strata_hi"] = self.iqm_ci_strata
        return d


def aggregate(values: Sequence[float] | np.ndarray, strata: Sequence[object] | np.ndarray | None = None, *,
              confidence: float = 0.95, n_boot: int = 2000, seed: int = 0) -> Aggregate:
    """Mean, median and IQM of ``values`` with their stratified bootstrap intervals.

    Args:
        values: ``(n,)`` one value per run; NaN runs are left out.
        strata: ``(n,)`` the stratum of each run (None: one stratum).
        confidence, n_boot, seed: as in :func:`confidence_interval` (one seed for the three
            statistics, so each sees the same replicates).
    """
    v, s = _clean(values, strata)
    nan = float("nan")
    if v.size == 0:
        return Aggregate(0, 0, nan, nan, nan, (nan, nan), (nan, nan), (nan, nan), (nan, nan), confidence, n_boot, seed)
    est = {name: float(statistic(name)(v)) for name in STATISTIC_NAMES}
    ci = {name: confidence_interval(v, s, name, confidence=confidence, n_boot=n_boot, seed=seed)
          for name in STATISTIC_NAMES}
    return Aggregate(
        n=int(v.size), n_strata=len(set(s.tolist())), mean=est["mean"], median=est["median"], iqm=est["iqm"],
        mean_ci=ci["mean"], median_ci=ci["median"], iqm_ci=ci["iqm"],
        iqm_ci_strata=_percentile_interval(cluster_bootstrap(v, s, "iqm", n_boot=n_boot, seed=seed), confidence),
        confidence=confidence, n_boot=n_boot, seed=seed,
    )
