"""Benchmark of the relay environment (envs/relay_env.py) on the paper scenario, one process.

Measures
  1. ParallelEnv steps/s, uniform random actions (episodes that crash are reset; resets are
     timed too), ITM on every directed hop, rendering off.
  2. The same with ``render_mode="rgb_array"`` and ``render()`` after every step (fewer steps).
  3. Proxy mode, with and without ITM diagnostics (``itm_diagnostics=True`` is the default and
     still runs ITM every step for the infos).
  4. Agent-steps/s (SB3 timesteps) through the SB3 vec-env path, ``agents.learn.vec_env.sb3_vec_env``
     with both back ends (native ``RelayVecEnv`` and SuperSuit), 4 env copies, random actions.
  5. Resident memory of one environment (VmRSS of a fresh process after importing the modules,
     then after constructing the env + ``reset`` + one step, terrain and link model included),
     and of 8 vec-env copies per back end.
  6. A cProfile of the ITM steps: where the time of ``RelayEnv.step`` goes.

Wall-clock rates depend on what else runs on the machine, so the env rows also give steps per
CPU-second of this process (``time.process_time``), which is what an otherwise idle core delivers;
the load average is printed with the machine. Prints Markdown tables. Run from the repository root:

    python bench/bench_env.py [--steps N] [--repeats R] [--no-profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model, loadavg  # noqa: E402

TARGET_STEPS_PER_S = 5000.0
TARGET_MEMORY_MB = 100.0


def vm_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


# ------------------------------------------------------------------------------ env stepping


def _random_actions(rng: np.random.Generator, n: int, n_agents: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, n_agents, 3)).astype(np.float32)


def run_steps(env, actions: np.ndarray, n_steps: int, render: bool = False, seed: int = 0,
              cpu: bool = False) -> tuple[float, int]:
    """Seconds (wall, or this process's CPU time if ``cpu``) for ``n_steps`` env steps (resets
    included) and the number of resets."""
    clock = time.process_time if cpu else time.perf_counter
    agents = list(env.possible_agents)
    env.reset(seed=seed)
    resets = 0
    t0 = clock()
    for j in range(n_steps):
        if not env.agents:
            env.reset()
            resets += 1
        a = actions[j % actions.shape[0]]
        env.step({ag: a[k] for k, ag in enumerate(agents)})
        if render:
            env.render()
    return clock() - t0, resets


def bench_env(kwargs: dict, n_steps: int, repeats: int, render: bool = False) -> tuple[float, float, float, int]:
    """(median wall steps/s, best wall steps/s, median steps per CPU second, resets per repeat)."""
    from envs.relay_env import parallel_env

    env = parallel_env(**kwargs)
    rng = np.random.default_rng(0)
    acts = _random_actions(rng, 4096, len(env.possible_agents))
    run_steps(env, acts, min(200, n_steps), render)  # warm up (JIT, caches, figure)
    rates, cpu_rates, resets = [], [], 0
    for r in range(repeats):
        dt, resets = run_steps(env, acts, n_steps, render, seed=r)
        rates.append(n_steps / dt)
        dt, _ = run_steps(env, acts, n_steps, render, seed=r, cpu=True)
        cpu_rates.append(n_steps / dt)
    env.close()
    return statistics.median(rates), max(rates), statistics.median(cpu_rates), resets


def bench_vec(backend: str, kwargs: dict, n_envs: int, n_steps: int, repeats: int) -> tuple[float, float, int]:
    """SB3 timesteps (agent-steps) per second through ``sb3_vec_env``."""
    from agents.learn.vec_env import sb3_vec_env

    vec = sb3_vec_env(n_envs=n_envs, seed=0, backend=backend, **kwargs)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (1024, vec.num_envs, 3)).astype(np.float32)
    vec.reset()
    for j in range(100):
        vec.step(acts[j])
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for j in range(n_steps):
            vec.step(acts[j % 1024])
        rates.append(n_steps * vec.num_envs / (time.perf_counter() - t0))
    slots = vec.num_envs
    vec.close()
    return statistics.median(rates), max(rates), slots


# ------------------------------------------------------------------------------ memory (child)


def _memory_child(what: str) -> dict:
    import numpy  # noqa: F401

    import envs.relay_env  # noqa: F401  (all modules loaded before the baseline)
    from envs.relay_env import parallel_env

    if what != "env":
        import agents.learn.vec_env  # noqa: F401
        import stable_baselines3  # noqa: F401
        import supersuit  # noqa: F401
    before = vm_rss_mb()
    stages = {}
    if what == "env":
        env = parallel_env()  # paper scenario, ITM: terrain, link model, cached arrays
        stages["construct_mb"] = vm_rss_mb() - before
        env.reset(seed=0)  # first ITM call: numba kernels loaded from the on-disk cache
        stages["reset_mb"] = vm_rss_mb() - before
        env.step({a: np.zeros(3, dtype=np.float32) for a in env.possible_agents})
        one = vm_rss_mb()
        # A second instance from a fresh scenario object (own terrain, link model): its marginal cost.
        from envs.scenario.model import default_scenario_path, load_scenario

        env2 = parallel_env(scenario=load_scenario(default_scenario_path()))
        env2.reset(seed=1)
        env2.step({a: np.zeros(3, dtype=np.float32) for a in env2.possible_agents})
        stages["second_env_mb"] = vm_rss_mb() - one
        after = one
        return {"before_mb": before, "after_mb": after, "delta_mb": after - before, **stages}
    else:
        from agents.learn.vec_env import sb3_vec_env

        vec = sb3_vec_env(n_envs=8, seed=0, backend=what)
        vec.reset()
        vec.step(np.zeros((vec.num_envs, 3), dtype=np.float32))
    after = vm_rss_mb()
    return {"before_mb": before, "after_mb": after, "delta_mb": after - before, **stages}


def memory(what: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--_memory-child", what],
        capture_output=True, text=True, cwd=str(ROOT), check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------ profile

def _callee_tree(st: pstats.Stats, root: tuple, n_steps: int, total: float, depth: int, min_share: float,
                 indent: int = 0, seen: frozenset = frozenset()) -> list[str]:
    """Rows ``| function | calls | us/step | share |`` of the callees of ``root`` (time spent in
    each when called from ``root``), recursively for those above ``min_share`` of the step."""
    rows = []
    kids = []
    for func, (_cc, _nc, _tt, _ct, callers) in st.stats.items():
        if root in callers:
            c = callers[root]  # (primitive calls, calls, own time, cumulative time) from root
            kids.append((c[3], c[1], func))
    kids.sort(reverse=True)
    for ct, nc, func in kids:
        share = ct / total
        if share < 0.01:
            continue
        file, line, name = func
        label = f"{Path(file).name}:{line} {name}" if file != "~" else name
        rows.append(f"| {'&nbsp;' * 4 * indent}{label} | {nc} | {ct / n_steps * 1e6:.1f} | {100 * share:.0f} % |")
        if depth > 1 and share >= min_share and func not in seen:
            rows += _callee_tree(st, func, n_steps, total, depth - 1, min_share, indent + 1, seen | {root})
    return rows


def profile_itm(n_steps: int) -> tuple[str, str]:
    """cProfile of ITM steps: a callee tree under ``RelayEnv.step`` and the top functions."""
    from envs.relay_env import parallel_env

    env = parallel_env()
    acts = _random_actions(np.random.default_rng(0), 4096, len(env.possible_agents))
    run_steps(env, acts, 200)
    t0 = time.perf_counter()
    run_steps(env, acts, n_steps)
    plain = time.perf_counter() - t0
    prof = cProfile.Profile()
    prof.enable()
    run_steps(env, acts, n_steps)
    prof.disable()
    st = pstats.Stats(prof)
    roots = [f for f in st.stats if Path(f[0]).name == "relay_env.py" and f[2] in ("step", "reset")]
    rows = []
    step_total = sum(st.stats[f][3] for f in roots if f[2] == "step") or 1.0
    for root in sorted(roots, key=lambda f: f[2] != "step"):
        cc, nc, tt, ct, _ = st.stats[root]
        rows.append(f"| **RelayEnv.{root[2]}** (own time {tt / n_steps * 1e6:.1f} us/step) | {nc} | "
                    f"{ct / n_steps * 1e6:.1f} | {100 * ct / step_total:.0f} % |")
        rows += _callee_tree(st, root, n_steps, step_total, depth=7, min_share=0.04, indent=1)
    table = (
        f"cProfile, {n_steps} ITM steps, random actions (unprofiled: {n_steps / plain:.0f} steps/s = "
        f"{plain / n_steps * 1e6:.0f} us/step; profiling inflates small Python functions, so read the "
        f"shares, not the absolute times). Time in each callee when called from its parent; shares of "
        f"RelayEnv.step's cumulative time; callees under 1 % omitted.\n\n"
        "| function | calls | us/step (profiled) | share of step |\n|---|---:|---:|---:|\n" + "\n".join(rows)
    )
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(20)
    top = "\n".join(line for line in s.getvalue().splitlines() if line.strip())
    return table, top


# ------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="env steps per repeat (render: steps / 30)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--_memory-child", dest="memory_child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        print(json.dumps(_memory_child(args.memory_child)))
        return 0

    import torch

    torch.set_num_threads(1)
    load0 = loadavg()
    from envs.scenario.model import default_scenario

    sc = default_scenario()
    n_p = sc.n_uavs
    print(f"# bench_env: paper scenario ({n_p} UAVs, {2 * (n_p + 1)} directed hops, N = {sc.n_steps}), "
          f"random actions, one process\n")
    print("| what | steps/s wall (median) | best wall | steps per CPU-second (median) | resets in a repeat | target |")
    print("|---|---:|---:|---:|---:|---|")
    s = args.steps
    rows = [
        ("ParallelEnv, ITM, render off", dict(link_mode="itm"), s, False, f">= {TARGET_STEPS_PER_S:.0f}"),
        ("ParallelEnv, ITM, rgb_array render every step", dict(link_mode="itm", render_mode="rgb_array"),
         max(20, s // 30), True, ""),
        ("ParallelEnv, proxy (itm_diagnostics=True, default)", dict(link_mode="proxy"), s, False, ""),
        ("ParallelEnv, proxy, itm_diagnostics=False", dict(link_mode="proxy", itm_diagnostics=False), s, False, ""),
    ]
    results = {}
    for label, kw, n, render, target in rows:
        med, best, cpu_med, resets = bench_env(kw, n, args.repeats, render)
        results[label] = med
        ok = "" if not target else (
            f" (wall: {'met' if med >= TARGET_STEPS_PER_S else 'NOT met'}; CPU: "
            f"{'met' if cpu_med >= TARGET_STEPS_PER_S else 'NOT met'})")
        print(f"| {label} | {med:.0f} | {best:.0f} | {cpu_med:.0f} | {resets} | {target}{ok} |")

    print("\n| SB3 vec-env path (4 copies) | agent-steps/s (median) | best | slots | env steps/s |")
    print("|---|---:|---:|---:|---:|")
    for backend in ("native", "supersuit"):
        for label, kw in (("ITM", dict(link_mode="itm")), ("proxy, no ITM", dict(link_mode="proxy", itm_diagnostics=False))):
            med, best, slots = bench_vec(backend, kw, 4, max(100, s // 4), args.repeats)
            print(f"| {backend}, {label} | {med:.0f} | {best:.0f} | {slots} | {med / n_p:.0f} |")

    print("\n| memory (VmRSS, fresh process, modules imported first) | before MB | after MB | delta MB | target |")
    print("|---|---:|---:|---:|---|")
    m = memory("env")
    ok = "met" if m["delta_mb"] < TARGET_MEMORY_MB else "NOT met"
    print(f"| one RelayEnv (paper, ITM): construct + reset + step | {m['before_mb']:.1f} | {m['after_mb']:.1f} | "
          f"{m['delta_mb']:.1f} | < {TARGET_MEMORY_MB:.0f} MB delta ({ok}) |")
    print(f"| &nbsp;&nbsp;of which: construct (scenario, terrain, link model) | | | {m['construct_mb']:.1f} | |")
    print(f"| &nbsp;&nbsp;construct + first reset (numba kernels loaded from cache) | | | {m['reset_mb']:.1f} | |")
    print(f"| a second RelayEnv, own scenario object (marginal) | | | {m['second_env_mb']:.1f} | |")
    for backend in ("native", "supersuit"):
        m = memory(backend)
        print(f"| sb3_vec_env(n_envs=8, backend={backend}) + reset + step | {m['before_mb']:.1f} | "
              f"{m['after_mb']:.1f} | {m['delta_mb']:.1f} | |")

    if not args.no_profile:
        table, top = profile_itm(min(s, 2000))
        print("\n" + table)
        print("\n<details><summary>cProfile, top functions by own time</summary>\n\n```")
        print(top)
        print("```\n</details>")

    import numba
    import stable_baselines3
    import supersuit

    print(
        f"\nMachine: {platform.system()} {platform.machine()}, nproc = {os.cpu_count()}, CPU: {cpu_model()}, "
        f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__} "
        f"(threads {numba.get_num_threads()}), torch {torch.__version__} (1 thread), SB3 {stable_baselines3.__version__}, "
        f"SuperSuit {getattr(supersuit, '__version__', '?')}; load average before/after {load0} / {loadavg()}. "
        f"Medians over {args.repeats} repeats."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
