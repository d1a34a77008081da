"""Cost of the safety shield and of acting in NumPy (the compute per decision of the held-out table).

    python bench/bench_shield.py [--out bench/results/shield.md]

On sampled scenarios with 2, 3 and 4 UAVs (held-out seeds 1000, 1008, 1016; the terrain the sampler
draws): ``SafetyShield.filter`` with level actions at the start (every action kept: the
fast path) and with dives from 1 m above the terrain for every UAV (every action replaced), and
``PolicyAgent.act_batch`` of the shipped ``bc_s0`` in NumPy against SB3's ``predict``, one batch of
``n_p`` observations, torch on one thread. Medians of repeated calls, microseconds; the load average
is printed (run it alone).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _median_us(f, repeats: int = 7, calls: int = 200) -> float:
    f()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            f()
        runs.append((time.perf_counter() - t0) / calls * 1e6)
    return float(np.median(runs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "shield.md"))
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from agents.learn.policy_io import PolicyAgent
    from envs.relay_env import parallel_env
    from envs.safety import SafetyShield
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    agent = PolicyAgent.load(ROOT / "agents" / "data" / "checkpoints" / "bc_s0")
    load0 = os.getloadavg()[0]
    lines = ["| UAVs | terrain | filter, every action kept [µs] | filter, every action replaced [µs] | replaced [µs / UAV] "
             "| bc act, NumPy [µs] | bc act, predict [µs] |", "|---:|---|---:|---:|---:|---:|---:|"]
    for n, seed in ((2, 1000), (3, 1008), (4, 1016)):
        sc = ScenarioSampler(SamplerConfig(n_uavs=n)).sample(seed)
        env = parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False)
        obs, infos = env.reset(seed=0)
        sh = SafetyShield.for_env(env)
        p = np.array(infos["uav_0"]["positions_m"])
        v0 = np.zeros((n, 3))
        level = np.tile([0.3, 0.0, 0.0], (n, 1))
        assert not sh.filter(p, v0, level, first_step=True).changed.any()
        low = p.copy()
        low[:, 2] = env.unwrapped.world.terrain.height(p[:, 0], p[:, 1]) + 1.0
        dive = np.tile([0.0, 0.0, -1.0], (n, 1))
        assert sh.filter(low, v0, dive, first_step=True).changed.all()
        kept = _median_us(lambda: sh.filter(p, v0, level, first_step=True))
        replaced = _median_us(lambda: sh.filter(low, v0, dive, first_step=True), calls=50)
        o = np.stack([obs[k] for k in env.possible_agents])
        fast = _median_us(lambda: agent.act_batch(o))
        slow = _median_us(lambda: agent.model.predict(o, deterministic=True), calls=50)
        terrain = sc.terrain.dem.split(":", 1)[-1] if isinstance(sc.terrain.dem, str) else "?"
        lines.append(f"| {n} | {terrain} | {kept:.0f} | {replaced:.0f} | {(replaced - kept) / n:.0f} | {fast:.0f} | {slow:.0f} |")
    text = "\n".join([f"# Shield and NumPy acting (bench/bench_shield.py), load {load0:.2f} -> {os.getloadavg()[0]:.2f}",
                      "", *lines, ""])
    Path(a.out).write_text(text, encoding="utf-8")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
