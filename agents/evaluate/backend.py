"""The costly part of ``skyrelay evaluate`` in parallel: ``--backend process|ray`` with ``--workers N``.

The planner (a minute a scenario) and the receding-horizon expert (minutes) are the only methods
whose cost matters; their results are cache entries (:mod:`agents.evaluate.methods`). Before the
flights, :func:`fill_cache` lists the entries the suite needs and the cache lacks
(:func:`cache_jobs`), computes them on the backend and writes each into the cache as it arrives
(the driver writes; a worker only computes, so on a cluster the cache folder need only exist where
``skyrelay evaluate`` runs). The flights then find every entry in the cache, replay it as they
would any cache hit, and fly the cheap methods in this process. Killed part-way, a run keeps the
entries written so far, and the same command continues from them: the cache is what makes the
backend resumable.

Backends: ``process`` with ``workers > 1`` (a spawn process pool, :func:`agents.scaleout.pool_map`),
``ray`` (:func:`agents.scaleout.ray_map`: ``RAY_ADDRESS`` names a cluster, else a local Ray
instance with ``workers`` CPUs; each task reserves the planner's ``threads`` CPUs). ``process``
with one worker computes nothing in advance: each entry is computed when its scenario is flown.

A scenario whose planner (or expert) finds no plan is a failed run with the reason, as without a
backend; it is not cached, so the next run tries it again. A worker that dies ``max_retries + 1``
times makes the entry a failed run too (``worker lost``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from agents.evaluate.config import EvaluationError, HeldoutConfig, MethodSpec
from agents.evaluate.methods import (
    planner_cache_key,
    receding_cache_key,
    receding_episode,
    store_plan,
    store_receding,
)
from agents.scaleout import Lost, import_ray, pool_map, ray_map
from agents.suites import ScenarioTask
from baselines.plan import PLAN_JSON
from envs.mission.world import World
from envs.scenario.model import Scenario, ScenarioError

__all__ = ["BACKENDS", "CacheJob", "CacheResult", "cache_jobs", "check_backend", "compute_entry", "fill_cache"]

Backend = Literal["process", "ray"]
BACKENDS: tuple[str, ...] = ("process", "ray")
MAX_RETRIES = 2
"""New attempts at an entry whose worker process died."""


@dataclass(frozen=True)
class CacheJob:
    """One cache entry to compute: ``kind`` (``planner`` or ``receding``) on ``task``'s scenario
    (``scenario``: the one already built, sent to the worker so that it is not sampled again; a
    relay-task draw takes seconds)."""

    task: ScenarioTask
    kind: Literal["planner", "receding"]
    scenario: Scenario | None = None

    @property
    def name(self) -> str:
        return f"{self.task.key}/{self.kind}"


@dataclass
class CacheResult:
    """What a worker computed: the plan (``planner``) or the rollout dict (``receding``), or
    ``failure`` (why there is none); ``seconds``: the worker's wall time."""

    job: CacheJob
    plan: Any = None
    rollout: dict[str, Any] | None = None
    failure: str | None = None
    seconds: float = 0.0


def _entry_exists(kind: str, world: World, cfg: HeldoutConfig, cache: Path, settings: Any) -> bool:
    if kind == "planner":
        return (cache / planner_cache_key(world, settings) / PLAN_JSON).is_file()
    return (cache / (receding_cache_key(world, cfg) + ".npz")).is_file()


def cache_jobs(cfg: HeldoutConfig, specs: list[MethodSpec], tasks: list[ScenarioTask],
               scenarios: dict[str, Scenario | ScenarioError], cache: Path) -> list[CacheJob]:
    """The entries the selected methods need that ``cache`` does not hold (scenarios that could not
    be built are left to the flights, which report them). An entry that exists but is damaged is
    not listed: the flights replace it (one warning)."""
    kinds = [k for k in ("planner", "receding") if any(m.kind == k for m in specs)]
    if not kinds:
        return []
    settings = cfg.planner.planner_settings(cfg.source_dir)
    jobs = []
    for task in tasks:
        sc = scenarios.get(task.key)
        if not isinstance(sc, Scenario):
            continue
        world = World(sc)
        jobs += [CacheJob(task, k, sc) for k in kinds if not _entry_exists(k, world, cfg, cache, settings)]
    return jobs


def compute_entry(job: CacheJob, cfg: HeldoutConfig) -> CacheResult:
    """Compute one entry (in a worker): the scenario (the job's, else built from its task), then the
    planner or the expert. A scenario with no plan is a ``failure``, not an exception."""
    from agents.suites import build_scenario
    from baselines.experts import ExpertError
    from baselines.planner import NoPlanError, plan

    t0 = time.perf_counter()
    world = World(job.scenario if job.scenario is not None else build_scenario(job.task))
    out = CacheResult(job)
    try:
        if job.kind == "planner":
            out.plan = plan(world, cfg.planner.planner_settings(cfg.source_dir))
        else:
            out.rollout = receding_episode(world, cfg)
    except (NoPlanError, ExpertError) as exc:
        out.failure = f"no plan: {exc}"
    out.seconds = time.perf_counter() - t0
    return out


def _results(jobs: list[CacheJob], cfg: HeldoutConfig, backend: str, workers: int) -> Iterator[CacheResult]:
    if backend == "ray":
        cpus = float(cfg.planner.planner_settings(cfg.source_dir).threads)
        stream = ray_map(compute_entry, jobs, cfg, address=None, workers=workers, num_cpus=cpus,
                         max_retries=MAX_RETRIES)
    else:
        stream = pool_map(compute_entry, jobs, cfg, workers=workers, max_retries=MAX_RETRIES, key=lambda j: j.name)
    for job, out in stream:
        yield CacheResult(job, failure=f"worker lost {out.attempts} time(s): {out.why}") if isinstance(out, Lost) else out


def check_backend(backend: str, workers: int) -> None:
    """Refuse a backend :func:`fill_cache` cannot use, before anything is written.

    Raises:
        EvaluationError: an unknown backend or ``workers < 1``.
        ImportError: ``backend="ray"`` without the ``ray`` extra (the message says how to install it).
    """
    if backend not in BACKENDS:
        raise EvaluationError(f"--backend must be one of {list(BACKENDS)}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise EvaluationError(f"--workers must be a whole number >= 1, got {workers!r}")
    if backend == "ray":
        import_ray()


def fill_cache(cfg: HeldoutConfig, specs: list[MethodSpec], tasks: list[ScenarioTask],
               scenarios: dict[str, Scenario | ScenarioError], cache: Path, *, backend: str, workers: int,
               progress: bool = True) -> dict[str, dict[str, str]]:
    """Compute every missing planner and receding entry on ``backend`` and write each into ``cache``
    as it arrives (see the module docstring).

    Returns:
        scenario key -> {kind: reason} of the entries that failed (the flights report them as
        failed runs without computing them again).

    Raises:
        EvaluationError: an unknown backend or ``workers < 1``.
        ImportError: ``backend="ray"`` without the ``ray`` extra (the message says how to install it).
    """
    check_backend(backend, workers)
    if backend == "process" and workers == 1:
        return {}
    jobs = cache_jobs(cfg, specs, tasks, scenarios, cache)
    failures: dict[str, dict[str, str]] = {}
    if not jobs:
        return failures
    from tqdm import tqdm

    settings = cfg.planner.planner_settings(cfg.source_dir)
    with tqdm(total=len(jobs), desc=f"cache ({backend})", unit="entry", file=sys.stderr, dynamic_ncols=True,
              disable=not progress) as bar:
        for res in _results(jobs, cfg, backend, workers):
            key = res.job.task.key
            if res.failure is not None:
                failures.setdefault(key, {})[res.job.kind] = res.failure
            else:
                sc = scenarios[key]
                assert isinstance(sc, Scenario)
                world = World(sc)
                if res.plan is not None:
                    store_plan(world, settings, cache, res.plan)
                else:
                    assert res.rollout is not None
                    store_receding(world, cfg, cache, res.rollout)
            bar.update(1)
            bar.set_postfix_str(f"{res.job.name} {res.seconds:.0f} s", refresh=False)
    return failures
