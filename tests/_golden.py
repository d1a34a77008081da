"""Behaviour fingerprints of the environment, the heuristics and the planner (see test_golden.py).

``compute()`` runs fixed episodes and a short planner case and returns named arrays; the stored
copy ``tests/data/golden/behaviour.npz`` is the behaviour of the code as it stands, so a refactoring that changes no
rollout, score or plan passes. Regenerate it only
for a change that is meant to alter behaviour (``python tests/_golden.py``), and say why in the
commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).parent / "data" / "golden" / "behaviour.npz"
SAMPLED = ((2, 0), (2, 1), (3, 0), (3, 1), (4, 0), (4, 1))  # (n_uavs, sampler seed)


def _rollout(env, seed: int, tag: str, out: dict[str, np.ndarray]) -> None:
    """Uniform random actions from ``default_rng(seed)``; observations, rewards, hop margins."""
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    o, r, m = [], [], []
    a0 = env.possible_agents[0]
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 3) for a in env.agents}
        obs, rew, _, _, infos = env.step(acts)
        o.append(np.concatenate([obs[a] for a in env.agents] if env.agents else [np.zeros(1)]))
        r.append([rew[a] for a in rew])
        m.append(np.asarray(infos[a0].get("margin_db", [0.0]), float).ravel())
    out[f"{tag}_obs"] = np.concatenate(o)
    out[f"{tag}_rew"] = np.concatenate(r)
    out[f"{tag}_margin"] = np.concatenate(m)


def _episode(env, policy, tag: str, out: dict[str, np.ndarray]) -> None:
    from baselines.heuristics import run_episode

    res = run_episode(env, policy, seed=0)
    out[f"{tag}_pos"] = res.trajectory.positions_m
    out[f"{tag}_ret"] = np.array([res.total_reward, res.score.J_itm, res.score.J_proxy, res.score.penalty_total])


def compute(*, planner: bool = True) -> dict[str, np.ndarray]:
    """The fingerprints: paper-scenario rollouts (seeds 0, 1), both heuristics, straight-line
    episodes and random rollouts on sampled scenarios, and (``planner``) the short planner case."""
    from baselines.heuristics import HoverPolicy, StraightLineRelayPolicy
    from envs.relay_env import parallel_env
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    out: dict[str, np.ndarray] = {}
    v1 = {"obs_version": 1}  # the observations were fingerprinted in the version-1 layout (version 2 is the default)
    env = parallel_env(**v1)
    for s in (0, 1):
        _rollout(env, s, f"paper_s{s}", out)
    _episode(parallel_env(**v1), StraightLineRelayPolicy(), "line", out)
    _episode(parallel_env(**v1), HoverPolicy(), "hover", out)
    for k, seed in SAMPLED:
        sc = ScenarioSampler(SamplerConfig(n_uavs=k)).sample(seed)
        _rollout(parallel_env(scenario=sc, **v1), seed, f"samp{k}_{seed}", out)
        _episode(parallel_env(scenario=sc, **v1), StraightLineRelayPolicy(), f"samp{k}_{seed}_line", out)
    if planner:
        sys.path.insert(0, str(Path(__file__).parent))
        from test_planner import FAST, NO_STALL, _short_scenario

        from baselines.planner import PlannerSettings, plan

        # no stall stops: they are wall-clock limits, and a fingerprint must not depend on the machine's load
        p = plan(_short_scenario(), PlannerSettings(rule="fixed", solve_limits=NO_STALL, **FAST))
        out["short_plan_pos"] = p.positions_m
        out["short_plan_vel"] = p.velocities_mps
    return out


if __name__ == "__main__":  # pragma: no cover
    np.savez(GOLDEN, **compute())
    print(f"wrote {GOLDEN}")
