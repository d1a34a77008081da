"""Model selection by rollouts (``bc.select: rollouts``): the policy flown on validation scenarios.

:class:`RolloutSelector` is the ``select`` callable of :func:`agents.learn.bc.train_bc`. Each call
flies the model's policy as it is at that moment (deterministic, the Gaussian's mean) for one
episode (reset seed 0) on each of its scenarios, behind the safety shield
(:class:`envs.safety.ShieldedPolicy`) unless ``shield=False``, with the run's env settings (ITM
links by default), and scores the episodes with the evaluator of ``skyrelay evaluate``
(:func:`baselines.heuristics.run_episode`). The score is the chain-up steps summed over the
scenarios: the quantity the held-out table ranks by. The scenarios are the validation part of the
demonstrations (split by scenario), never the held-out suite's.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

__all__ = ["RolloutSelector"]


class RolloutSelector:
    """Fly ``model``'s policy on ``scenarios`` and score it (see the module docstring).

    Args:
        model: the SB3 model being trained (its policy changes in place between calls).
        scenarios: :class:`envs.scenario.model.Scenario` objects (the validation scenarios).
        env_kwargs: the run's environment keywords (:meth:`agents.learn.config.LearnConfig.env_kwargs`).
        shield: fly behind the safety shield.

    Calling it returns ``score`` (summed chain-up steps under the env's link mode),
    ``chain_up_steps``, ``violations`` (UAV-steps, summed over every rule), ``J_itm`` (mean over
    the scenarios) and ``seconds`` (wall time of the call).
    """

    def __init__(self, model: Any, scenarios: Sequence[Any], env_kwargs: dict[str, Any], *, shield: bool = True) -> None:
        if not scenarios:
            raise ValueError("model selection by rollouts needs at least one validation scenario")
        self.model = model
        self.scenarios = list(scenarios)
        self.env_kwargs = dict(env_kwargs)
        self.shield = bool(shield)
        self._envs: list[Any] = []

    def _environments(self) -> list[Any]:
        if not self._envs:
            from envs.relay_env import parallel_env

            self._envs = [parallel_env(scenario=sc, **self.env_kwargs) for sc in self.scenarios]
        return self._envs

    def __call__(self) -> dict[str, float]:
        from agents.learn.policy_io import PolicyAgent
        from baselines.heuristics import run_episode
        from envs.safety import ShieldedPolicy

        t0 = time.perf_counter()
        chain = viol = 0
        j_sum = 0.0
        for env in self._environments():
            agent: Any = PolicyAgent(self.model, deterministic=True)
            if self.shield:
                agent = ShieldedPolicy(agent)
            score = run_episode(env, agent, seed=0).score
            d = score.to_dict()
            chain += int(d["steps_chain_up_itm"] if env.unwrapped.link_mode == "itm" else d["steps_chain_up_proxy"])
            viol += int(sum(int(v) for v in d["violation_counts"].values()))
            j_sum += float(d["J_itm"])
        return {"score": float(chain), "chain_up_steps": float(chain), "violations": float(viol),
                "J_itm": j_sum / len(self.scenarios), "seconds": time.perf_counter() - t0}

    def close(self) -> None:
        """Close the environments."""
        for env in self._envs:
            env.close()
        self._envs = []
