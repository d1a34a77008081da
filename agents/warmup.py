"""Compile the numba kernels into their on-disk cache: ``python -m agents.warmup``.

The kernels (ITM, terrain profiles and heights, the TIN, the polyhedral norms, the environment's
rules and observations, the safety shield) are compiled with ``cache=True`` on their first call and
loaded from the cache afterwards. A fresh checkout has no cache, so its first run pays about a
minute of compilation on 2 cores (35 s of the README's main command's first run, the rest in
whichever command meets a kernel first); ``setup.sh`` runs this once after installing, so that
neither the README's main command nor each test worker pays it. Nothing is written but numba's
cache and HiGHS's banner on standard output.
"""

from __future__ import annotations

import sys
import time

import numpy as np

__all__ = ["main", "warm_kernels"]


def warm_kernels(seed: int = 0) -> float:
    """One episode of the paper scenario with ITM links on every hop and uniform random actions,
    the safety shield built for it, and one short planner run (the paper scenario cut to 4 steps,
    one solve: the TIN, the planner's ITM check and the replay in the environment). Returns the time
    it took (s)."""
    from baselines.planner import PlannerSettings, plan
    from envs.relay_env import parallel_env
    from envs.safety import SafetyShield
    from envs.scenario.model import default_scenario, scenario_from_dict

    t0 = time.perf_counter()
    env = parallel_env()
    env.reset(seed=seed)
    SafetyShield.for_env(env)  # compiles (or loads) the shield's kernels on construction
    rng = np.random.default_rng(seed)
    while env.agents:
        env.step({a: rng.uniform(-1.0, 1.0, 3) for a in env.agents})
    base = default_scenario()
    d = base.to_dict()
    d["time"]["horizon_s"] = 4 * float(d["time"]["dt_s"])
    short = scenario_from_dict(d, source_dir=base.source_dir)
    plan(short, PlannerSettings(max_iterations=1, time_limit_s=5.0, total_time_limit_s=20.0))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    if argv:
        print("usage: python -m agents.warmup  (no arguments)", file=sys.stderr)
        return 2
    print(f"numba kernels compiled or loaded from their cache in {warm_kernels():.1f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
