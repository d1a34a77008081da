"""The Ray backend of ``skyrelay demos`` (``--backend ray``; the ``ray`` extra:
``pip install -e ".[ray]"``).

One Ray task per scenario runs :func:`agents.demos.run_task` and returns its result (the episode's
arrays and metadata) to the driver, which writes the shard and the manifest line exactly as with
the process pool, in the order results arrive. Each task reserves ``num_cpus_per_task`` CPUs (by
default the planner's ``threads``, the CPUs a MILP solve uses), so Ray runs as many scenarios at
a time as the cluster has CPUs for. A task whose worker process or node dies is re-run by Ray up to
``max_retries`` times (``retry_exceptions`` stays off: a scenario that fails with an exception is
a recorded failure, not a retry); after that it is recorded as failed at stage ``worker``.

Where it runs: ``ray.address`` in the config, else the ``RAY_ADDRESS`` environment variable, else a
local Ray instance with ``--workers`` CPUs, started for the run and shut down after it. To use a
cluster, start it (``ray start --head --num-cpus 16`` on the head node, ``ray start --address
HEAD:6379`` on the others), install skyrelay with the ``ray`` extra on every node, and run
``RAY_ADDRESS=HEAD:6379 skyrelay demos CONFIG --out DIR --backend ray`` on the head (``DIR`` only
needs to exist where the driver runs: the driver writes every file).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:  # pragma: no cover
    from agents.demos.generate import GenerationSpec, TaskResult
    from agents.demos.config import RaySettings
    from agents.suites import ScenarioTask

__all__ = ["import_ray", "ray_results"]

INSTALL_HINT = 'the Ray backend needs the ray extra: pip install -e ".[ray]" (or pip install "ray[default]>=2.54")'


def import_ray() -> Any:
    """``import ray``, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    return ray


def ray_results(tasks: list["ScenarioTask"], spec: "GenerationSpec", settings: "RaySettings",
                workers: int) -> Iterator["TaskResult"]:
    """Run every task on Ray and yield the results as they complete (see the module docstring)."""
    from agents.demos.generate import TaskResult, failed_entry, run_task

    if not tasks:
        return
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        address = settings.address or os.environ.get("RAY_ADDRESS") or "local"
        if address == "local":  # a new local instance with --workers CPUs
            ray.init(address="local", num_cpus=max(int(workers), 1), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        cpus = settings.num_cpus_per_task if settings.num_cpus_per_task is not None else float(spec.planner.threads)
        remote = ray.remote(run_task).options(num_cpus=cpus, max_retries=settings.max_retries, retry_exceptions=False)
        spec_ref = ray.put(spec)
        pending = {remote.remote(t, spec_ref): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                task = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
                    yield TaskResult(task.key, failed_entry(task, spec, "worker", reason), None)
    finally:
        if started:
            ray.shutdown()
