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

from typing import TYPE_CHECKING, Iterator

from agents.scaleout import INSTALL_HINT, Lost, import_ray, ray_map

if TYPE_CHECKING:  # pragma: no cover
    from agents.demos.generate import GenerationSpec, TaskResult
    from agents.demos.config import RaySettings
    from agents.suites import ScenarioTask

__all__ = ["INSTALL_HINT", "import_ray", "ray_results"]


def ray_results(tasks: list["ScenarioTask"], spec: "GenerationSpec", settings: "RaySettings",
                workers: int) -> Iterator["TaskResult"]:
    """Run every task on Ray and yield the results as they complete (see the module docstring;
    :func:`agents.scaleout.ray_map`)."""
    from agents.demos.generate import TaskResult, failed_entry, run_task

    cpus = settings.num_cpus_per_task if settings.num_cpus_per_task is not None else float(spec.planner.threads)
    for task, out in ray_map(run_task, tasks, spec, address=settings.address, workers=workers, num_cpus=cpus,
                             max_retries=settings.max_retries):
        if isinstance(out, Lost):
            yield TaskResult(task.key, failed_entry(task, spec, "worker", out.why), None)
        else:
            yield out
