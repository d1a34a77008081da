"""DAgger: fly the current policy, let the receding-horizon expert label the states it visits,
aggregate with the demonstrations, retrain (behaviour cloning, :mod:`agents.learn.bc`).

One round (:func:`dagger_round`): for each rollout, a training scenario (cycled in order) is flown
by the current policy (deterministic: the Gaussian's mean) in a :class:`envs.relay_env.RelayEnv`
with the run's observation layout and link mode (ITM by default); at every ``label_every``-th
visited state, while the budget lasts, :meth:`baselines.experts.RecedingHorizonExpert.label` plans
from that state (positions, the velocity flown into them, the mission step:
:meth:`baselines.experts.ExpertState.from_info`) and the first action of its plan becomes the label of
every agent's observation of that state. The episode goes on with the *policy's* action (the
states are the learner's, not the expert's: that is DAgger's point). A state the planner finds no
plan from is counted (``failed``); if some UAV is then below ``d_TIN + recovery_margin_m`` over the
real terrain (``recovery_labels``), the state is labelled with the recovery the planner's own
model implies: those UAVs climb at full vertical speed (action ``(0, 0, 1)``), the others hold the
velocity they flew into the state. The planner cannot plan from such a state (its terrain rows
(41) fail at the first step), and these are exactly the states where a cloned policy drifts into
the ground; without them its crashes are never labelled (a run's ``report.json`` counts them:
``dagger.failed`` and ``dagger.recovery_labels``). Then the policy is trained again on the
demonstrations plus every label so far (:func:`agents.learn.bc.train_bc`, warm start from the
current weights); the validation rows are the demonstrations' validation scenarios plus the labels
of every ``val_every_scenario``-th training scenario, and the best epoch of the retraining is kept
even when the weights it started from scored better (``keep_initial=False``: with the starting
weights competing, early stopping tends to keep the policy from before the round, and the round
then changes nothing).

With ``shield: true`` the rollouts are flown behind the safety shield (:class:`envs.safety.ShieldedPolicy`,
its default settings): the episodes run to their end instead of stopping at the policy's first crash,
and the states labelled are the ones the shielded policy visits, the distribution the ``*_shield``
rows of ``skyrelay evaluate`` fly. The labels stay the expert's (never the shield's replacement),
and the policy trained is the unshielded one. The round's record counts the UAV-steps the shield
replaced (``shield_changed``).

Budget: ``expert_budget`` expert calls over the whole run (failed calls count); the report
(:class:`DAggerReport`) gives the calls made, the failed ones, the labelled rows and the wall
seconds per label (mean, median, max), per round and in total.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import Field

from envs.core.command import actions_from_velocities
from envs.core.spec import SpecModel

__all__ = ["Aggregate", "DAggerConfig", "DAggerReport", "budget_exhausted", "dagger_round"]


class DAggerConfig(SpecModel):
    """DAgger settings (the ``dagger:`` block of a ``skyrelay train`` config)."""

    rounds: int = Field(3, ge=1, description="rollout-label-retrain rounds")
    rollouts_per_round: int = Field(2, ge=1, description="episodes of the current policy per round")
    label_every: int = Field(1, ge=1, description="label every k-th visited state of a rollout")
    expert_budget: int = Field(100, ge=1, description="expert (planner) calls over the whole run, failed ones included")
    retrain_epochs: int = Field(50, ge=1, description="BC epochs per retraining (early stopping still applies)")
    label_weight: int = Field(1, ge=1, description="each labelled row counts this many times in the retraining")
    recovery_labels: bool = Field(True, description="label a state the planner finds no plan from, with a UAV "
                                  "below d_TIN + recovery_margin_m over the real terrain, with a climb (see module docstring)")
    recovery_margin_m: float = Field(50.0, ge=0.0, allow_inf_nan=False)
    val_every_scenario: int = Field(5, ge=2, description="labels of every k-th training scenario (index 0, k, 2k, ...) "
                                    "validate the retraining, beside the demonstrations' validation rows")
    shield: bool = Field(False, description="fly the rollouts behind the safety shield (envs.safety.ShieldedPolicy): "
                         "the states labelled are those the shielded policy visits (see module docstring)")


@dataclass
class Aggregate:
    """The labelled states so far: ``obs (M, D)`` float32, ``action (M, 3)`` float64, and per row
    the ``round`` and ``scenario`` index."""

    obs: np.ndarray
    action: np.ndarray
    round: np.ndarray
    scenario: np.ndarray

    @classmethod
    def empty(cls, obs_dim: int) -> Aggregate:
        return cls(np.zeros((0, obs_dim), np.float32), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def add(self, obs: np.ndarray, action: np.ndarray, rnd: int, scenario: int) -> None:
        m = obs.shape[0]
        self.obs = np.concatenate([self.obs, obs.astype(np.float32)])
        self.action = np.concatenate([self.action, action.astype(np.float64)])
        self.round = np.concatenate([self.round, np.full(m, rnd, np.int64)])
        self.scenario = np.concatenate([self.scenario, np.full(m, scenario, np.int64)])

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"obs": self.obs, "action": self.action, "round": self.round, "scenario": self.scenario}


@dataclass
class DAggerReport:
    """Expert calls and their cost.

    Attributes:
        budget: the configured ``expert_budget``. calls: expert calls made (``failed`` of them
            without a plan; ``recovery`` of those labelled with the recovery climb). label_seconds: wall seconds of every call, in order.
        rounds: per round: ``round``, ``calls``, ``failed``, ``rows`` (labelled observation rows),
            ``episodes``, ``mean_return`` (the policy's own rollouts, team reward),
            ``mean_chain_up_steps`` (judged in the env's link mode), and after retraining
            ``val_loss``.
        label_chain_steps, label_window_steps: over the calls with a plan, the ITM-verified
            chain-up steps of the window plans the labels come from, and the steps those windows
            cover: how often the labeller itself holds the chain (``label_chain_fraction`` of
            :meth:`summary`).
    """

    budget: int
    calls: int = 0
    failed: int = 0
    recovery: int = 0
    label_seconds: list[float] = field(default_factory=list)
    rounds: list[dict[str, Any]] = field(default_factory=list)
    label_chain_steps: int = 0
    label_window_steps: int = 0

    @property
    def left(self) -> int:
        return self.budget - self.calls

    def summary(self) -> dict[str, Any]:
        s = np.asarray(self.label_seconds, dtype=float)
        return {
            "budget": self.budget,
            "calls": self.calls,
            "failed": self.failed,
            "recovery_labels": self.recovery,
            "label_chain_steps": self.label_chain_steps,
            "label_window_steps": self.label_window_steps,
            "label_chain_fraction": (self.label_chain_steps / self.label_window_steps
                                     if self.label_window_steps else None),
            "seconds_per_label": {
                "mean": float(s.mean()) if s.size else None,
                "median": float(np.median(s)) if s.size else None,
                "max": float(s.max()) if s.size else None,
                "total": float(s.sum()),
            },
            "rounds": self.rounds,
        }

    def as_dict(self) -> dict[str, Any]:
        return {"budget": self.budget, "calls": self.calls, "failed": self.failed, "recovery": self.recovery,
                "label_seconds": list(self.label_seconds), "rounds": list(self.rounds),
                "label_chain_steps": self.label_chain_steps, "label_window_steps": self.label_window_steps}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DAggerReport:
        return cls(**d)


def dagger_round(
    rnd: int,
    agent: Any,
    scenarios: list[Any],
    expert: Any,
    cfg: DAggerConfig,
    aggregate: Aggregate,
    report: DAggerReport,
    *,
    env_kwargs: dict[str, Any],
    first_rollout: int = 0,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Fly ``cfg.rollouts_per_round`` episodes with ``agent`` and label their states (see the
    module docstring); ``aggregate`` and ``report`` are extended in place.

    Args:
        rnd: the round number (recorded per row). agent: a :class:`agents.learn.policy_io.PolicyAgent`.
        scenarios: the training scenarios (``Scenario`` objects); rollout ``j`` of the run flies
            ``scenarios[j % len(scenarios)]``. expert: anything with ``label(world, state)``.
        env_kwargs: :class:`envs.relay_env.RelayEnv` arguments (``obs_version``, ``link_mode``, ...).
        first_rollout: index of this round's first rollout in the run (cycles the scenarios).
        seed: reset seed of the rollouts (+ rollout index).

    Returns:
        The round's record (also appended to ``report.rounds``).
    """
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=min(report.left, 10**9), unit="label", desc=f"DAgger round {rnd}", dynamic_ncols=True,
                   mininterval=0.5)
    calls0, failed0, rec0, rows0 = report.calls, report.failed, report.recovery, len(aggregate)
    returns, chain = [], []
    pilot = agent
    if cfg.shield:
        from envs.safety import ShieldedPolicy

        pilot = ShieldedPolicy(agent)
    shield_changed = 0
    for j in range(first_rollout, first_rollout + cfg.rollouts_per_round):
        ret, up = _labelled_rollout(rnd, j, pilot, scenarios, expert, cfg, aggregate, report, bar,
                                    env_kwargs=env_kwargs, seed=seed)
        returns.append(ret)
        chain.append(up)
        shield_changed += int(getattr(pilot, "n_changed", 0))
    if bar is not None:
        bar.close()
    rec = {
        "round": rnd,
        "calls": report.calls - calls0,
        "failed": report.failed - failed0,
        "recovery_labels": report.recovery - rec0,
        "rows": len(aggregate) - rows0,
        "episodes": cfg.rollouts_per_round,
        "mean_return": float(np.mean(returns)),
        "mean_chain_up_steps": float(np.mean(chain)),
        "shielded": bool(cfg.shield),
        "shield_changed": shield_changed,
    }
    report.rounds.append(rec)
    return rec


def _labelled_rollout(rnd: int, j: int, pilot: Any, scenarios: list[Any], expert: Any, cfg: DAggerConfig,
                      aggregate: Aggregate, report: DAggerReport, bar: Any, *, env_kwargs: dict[str, Any],
                      seed: int) -> tuple[float, int]:
    """Rollout ``j`` of the run flown by ``pilot``, every ``label_every``-th state labelled while the
    budget lasts; returns the episode's team return and its chain-up steps."""
    from envs.relay_env import parallel_env

    si = j % len(scenarios)
    env = parallel_env(scenario=scenarios[si], **env_kwargs)
    world = env.world
    obs, infos = env.reset(seed=seed + j)
    pilot.reset(env)
    agents = list(env.possible_agents)
    ret, up = 0.0, 0
    while env.agents:
        info = infos[agents[0]]
        if report.left > 0 and int(info["step"]) % cfg.label_every == 0:
            act = _label(world, info, expert, cfg, report)
            if act is not None:
                o = np.stack([obs[a] for a in agents])
                for _ in range(cfg.label_weight):
                    aggregate.add(o, act, rnd, si)
            if bar is not None:
                bar.update(1)
        actions = pilot.act(obs, infos)
        obs, rew, _, _, infos = env.step(actions)
        ret += float(rew[agents[0]])
        up += int(bool(infos[agents[0]]["chain_up"]))
    env.close()
    return ret, up


def _label(world: Any, info: dict[str, Any], expert: Any, cfg: DAggerConfig, report: DAggerReport) -> np.ndarray | None:
    """One expert call from the state of ``info`` (counted in ``report``, timed): the first action of
    its plan, ``(n_p, 3)``; where it finds no plan, the recovery label (if enabled and it applies),
    else None."""
    from baselines.experts import ExpertError, ExpertState

    t0 = time.perf_counter()
    try:
        lab = expert.label(world, ExpertState.from_info(info))
        act = np.asarray(lab.action, dtype=np.float64)
        if getattr(lab, "plan", None) is not None:  # the window plan the label is the first action of
            report.label_chain_steps += int(lab.plan.itm_chain_steps)
            report.label_window_steps += int(lab.record.window_steps)
    except ExpertError:
        act = None
    report.label_seconds.append(time.perf_counter() - t0)
    report.calls += 1
    if act is None:
        report.failed += 1
        act = recovery_label(world, info, cfg.recovery_margin_m) if cfg.recovery_labels else None
        if act is not None:
            report.recovery += 1
    return act


def recovery_label(world: Any, info: dict[str, Any], margin_m: float) -> np.ndarray | None:
    """The recovery label of a state the planner has no plan from (module docstring), ``(n_p, 3)``
    actions, or None when no UAV is below ``d_TIN + margin_m`` over the real terrain.

    Args:
        world: the scenario's :class:`envs.mission.world.World`.
        info: an agent's info at the state (``clearance_m (n_p,)``, ``velocities_mps (n_p, 3)``).
    """
    sc = world.scenario
    low = np.asarray(info["clearance_m"], dtype=float) < float(sc.safety.d_tin_m) + float(margin_m)
    if not low.any():
        return None
    v_max = np.array([float(u.v_max_mps) for u in sc.uavs])
    act = actions_from_velocities(info["velocities_mps"], v_max)
    act[low] = (0.0, 0.0, 1.0)
    return act


def budget_exhausted(report: DAggerReport) -> bool:
    """No expert call left."""
    return report.left <= 0
