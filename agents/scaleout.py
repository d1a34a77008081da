"""Running one function over many independent items on a spawn process pool or on Ray, results in
the order they complete: the scale-out of ``skyrelay demos`` (one scenario's episode per item) and
of ``skyrelay evaluate`` (one planner or receding-horizon cache entry per item).

Both runners take ``fn(item, shared)``, a module-level function (it is pickled by reference), the
items and one ``shared`` object sent to every worker once, and yield ``(item, outcome)``: the
function's return value, or a :class:`Lost` when the worker running it died and the item was given
up after ``max_retries`` new attempts. An exception raised by ``fn`` is not caught: the function
records its own failures in what it returns, so a runner's only failures are lost workers.

- :func:`pool_map`: a ``spawn`` :class:`concurrent.futures.ProcessPoolExecutor` with ``workers``
  processes. A pool broken by a dying worker is rebuilt and the items it still held are submitted
  again, each at most ``max_retries`` times.
- :func:`ray_map`: one Ray task per item, reserving ``num_cpus`` CPUs each. It runs on
  ``address``, else ``RAY_ADDRESS``, else a local Ray instance with ``workers`` CPUs that is
  started for the run and shut down after it. Ray re-runs a task whose worker or node dies up to
  ``max_retries`` times (``retry_exceptions`` stays off). The ``ray`` extra is imported lazily
  (:func:`import_ray`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["INSTALL_HINT", "Lost", "import_ray", "pool_map", "ray_map"]

T = TypeVar("T")

INSTALL_HINT = 'the Ray backend needs the ray extra: pip install -e ".[ray]" (or pip install "ray[default]>=2.54")'


@dataclass(frozen=True)
class Lost:
    """An item whose worker died (``attempts`` times; ``why``: the last error's text)."""

    attempts: int
    why: str


def import_ray() -> Any:
    """``import ray``, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    return ray


def pool_map(fn: Callable[[T, Any], Any], items: Sequence[T], shared: Any, *, workers: int, max_retries: int,
             key: Callable[[T], str]) -> Iterator[tuple[T, Any]]:
    """``fn(item, shared)`` for every item on a spawn pool of ``workers`` processes (see the module
    docstring); ``key`` names an item (its retry count)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    queue = list(items)
    attempts: dict[str, int] = {}
    while queue:
        with ProcessPoolExecutor(max_workers=max(1, min(workers, len(queue))), mp_context=ctx) as pool:
            pending = {pool.submit(fn, it, shared): it for it in queue}
            queue = []
            broken = False
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in done:
                    item = pending.pop(fut)
                    try:
                        yield item, fut.result()
                    except BrokenProcessPool as exc:
                        broken = True
                        k = key(item)
                        attempts[k] = attempts.get(k, 0) + 1
                        if attempts[k] > max_retries:
                            yield item, Lost(attempts[k], str(exc) or "BrokenProcessPool")
                        else:
                            queue.append(item)
                if broken:
                    break
            if broken:
                queue += list(pending.values())
                pool.shutdown(wait=False, cancel_futures=True)


def ray_map(fn: Callable[[T, Any], Any], items: Sequence[T], shared: Any, *, address: str | None, workers: int,
            num_cpus: float, max_retries: int) -> Iterator[tuple[T, Any]]:
    """``fn(item, shared)`` for every item as Ray tasks (see the module docstring)."""
    if not items:
        return
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        where = address or os.environ.get("RAY_ADDRESS") or "local"
        if where == "local":  # a new local instance with `workers` CPUs
            ray.init(address="local", num_cpus=max(int(workers), 1), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=where, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(fn).options(num_cpus=num_cpus, max_retries=max_retries, retry_exceptions=False)
        shared_ref = ray.put(shared)
        pending = {remote.remote(it, shared_ref): it for it in items}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                item = pending.pop(ref)
                try:
                    yield item, ray.get(ref)
                except ray.exceptions.RayError as exc:
                    yield item, Lost(max_retries + 1, f"{type(exc).__name__}: {exc}".splitlines()[0])
    finally:
        if started:
            ray.shutdown()
