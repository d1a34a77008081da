"""The run of ``skyrelay train CONFIG``: learned relay policies (behaviour cloning, DAgger, PPO, PPO
from BC), one typed config per run, read top to bottom (CleanRL style).

::

    skyrelay train configs/bc.yaml        # algo: bc      demonstrations -> behaviour cloning
    skyrelay train configs/dagger.yaml    # algo: dagger  BC, then rounds of policy rollouts labelled by the expert
    skyrelay train configs/bc_ppo.yaml    # algo: bc_ppo  BC, then PPO from the BC weights, anchored to the demos
    skyrelay train configs/ppo.yaml       # algo: ppo     PPO from scratch (also: skyrelay train, no CONFIG)

The config is one typed object (:class:`LearnConfig`, in :mod:`agents.learn.config`). What a run
does (:func:`train`, below, read top to bottom), in stages, each checkpointed in
``<output_dir>/checkpoint/`` so that a killed run continues where it stopped when the same command
is run again (the folder must be new, empty or a train run's; a different config in the same
folder is refused, unless the run there failed before it checkpointed anything:
:class:`agents.learn.stages.TrainRun`):

1. **Demonstrations** (bc, dagger, bc_ppo; :mod:`agents.learn.stages`): an existing dataset
   (``demos.path``) or one generated from a demonstrations config into ``<output_dir>/demos``
   (``demos.config``; ``skyrelay demos`` itself, resumable). Split by scenario
   (:meth:`agents.demos.data.DemoDataset.split`); the training part's scenarios are the run's
   training scenarios.
2. **BC** (:mod:`agents.learn.bc`, :func:`agents.learn.stages.bc_stage`): the policy of a PPO model
   fitted to the expert's actions; checkpoint every epoch. The epoch kept: the lowest validation
   loss, or (``bc.select: rollouts``) the most chain-up steps when flown on the validation part's
   scenarios (:mod:`agents.learn.selection`).
3. **DAgger** (:mod:`agents.learn.dagger`, :func:`agents.learn.stages.dagger_stage`): rounds of rollouts
   of the current policy on the training scenarios, labelled by the receding-horizon expert within
   ``dagger.expert_budget`` calls, aggregated, retrained; checkpoint every round.
4. **PPO** (ppo, bc_ppo; :mod:`agents.learn.rl`): SB3 PPO with shared parameters through
   :class:`agents.learn.vec_env.RelayVecEnv` (one slot per UAV; env copy ``e`` flies training scenario
   ``e mod S``; the copies must share a fleet size, so the scenarios of the most common size are
   used). For bc_ppo the PPO model's policy starts as the BC weights (``load_state_dict``: the same
   network), and two switches keep it from forgetting the expert early (``rl.anchor``): a **value
   warm-up** (the actor frozen for the first ``vf_warmup_timesteps``, so that the critic learns the
   BC policy's values before the actor moves) and a **BC term** (after every PPO update,
   ``bc_steps`` minibatch steps on the demonstrations' MSE loss with weight
   ``bc_coef * bc_decay^u`` at update ``u``; the weight scales the step size of its own Adam,
   which a loss factor alone would not change). Both off: ``bc_coef: 0, vf_warmup_timesteps: 0``.
   Checkpoint every ``rl.checkpoint_every`` timesteps (the model, the reward normaliser's
   statistics, the episode log); a resumed run continues the same number of timesteps, but not bit
   for bit (the env copies start new episodes).
5. **Evaluation** (:mod:`agents.learn.final_evaluation`): the final policy on the training scenarios (at most
   ``eval.max_train_scenarios``) and ``eval.scenarios``, one episode per seed, scored by
   :func:`envs.mission.evaluate.score` through :func:`baselines.heuristics.run_episode` (the
   evaluator of plans and heuristics), beside a seeded uniform-random policy on the same episodes.

Output folder: ``policy.zip`` + ``policy.json`` (:mod:`agents.learn.policy_io`, what ``skyrelay evaluate``
loads), ``learning_curve.png`` (BC / DAgger: the loss curves; PPO: episode returns),
``bc_curves.png`` (when BC ran), ``report.json`` (every stage's numbers and timings, the
evaluation), ``config.yaml`` (the resolved config), ``tb/`` (TensorBoard, with ``tensorboard:
true``; needs the ``tensorboard`` package), ``checkpoint/``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from agents.learn.config import LearnConfig, LearnConfigError, load_learn_config
from agents.learn.final_evaluation import evaluate, plot_curves
from agents.learn.rl import ppo_scenarios, ppo_stage
from agents.learn.stages import (
    TensorBoardLog,
    TrainRun,
    bc_stage,
    dagger_expert,
    dagger_stage,
    demo_rows,
    demonstrations,
    preflight,
    scenario_id,
    scenario_of,
    write_json,
)

__all__ = ["train"]


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


def train(cfg: LearnConfig) -> dict[str, Any]:
    """Run every stage of ``cfg.algo`` (resuming finished ones), save the policy, evaluate; the report."""
    import torch

    from agents.learn.bc import make_ppo_model
    from agents.learn.policy_io import PolicyAgent, save_policy
    from envs.relay_env import parallel_env
    from envs.scenario.model import default_scenario, load_scenario

    torch.set_num_threads(cfg.torch_threads)
    preflight(cfg)
    run = TrainRun(cfg)
    tb_dir = run.out / "tb" if cfg.tensorboard else None
    tb = TensorBoardLog(tb_dir)
    report: dict[str, Any] = {"algo": cfg.algo, "seed": cfg.seed, "resumed": run.resumed}
    t_start = time.perf_counter()
    try:
        # ---- demonstrations and training scenarios
        train_rows = val_rows = None
        val_scenarios: list[Any] = []
        if cfg.demos is not None:
            train_ds, val_ds, report["demos"] = demonstrations(cfg, run)
            train_rows, val_rows = demo_rows(train_ds), demo_rows(val_ds)
            if not len(val_ds):
                val_rows = None
            metas = [train_ds.load(k).meta for k in train_ds.keys]
            scenarios = [scenario_of(m) for m in metas]
            train_ids = [scenario_id(m) for m in metas]
            val_scenarios = [scenario_of(val_ds.load(k).meta) for k in val_ds.keys]
        else:
            files = [cfg.resolve(s) for s in (cfg.rl.scenarios or [])]
            scenarios = [load_scenario(f) for f in files] or [default_scenario()]
            train_ids = [{"scenario_name": sc.name, "source": "file", "path": None if f is None else str(f)}
                         for sc, f in zip(scenarios, files or [None])]
        # ---- the network: the policy of a PPO model
        probe = parallel_env(scenario=scenarios[0], **cfg.env_kwargs())
        obs_space, act_space = probe.observation_space(probe.possible_agents[0]), probe.action_space("uav_0")
        probe.close()
        model = make_ppo_model(cfg.ppo, cfg.seed, observation_space=obs_space, action_space=act_space)
        if train_rows is not None and train_rows[0].shape[1] != obs_space.shape[0]:
            raise LearnConfigError(f"the demonstrations' observations have {train_rows[0].shape[1]} values, the "
                                   f"env's {obs_space.shape[0]} (terrain_lookahead_s differs?)")
        # ---- stages
        if cfg.algo in ("bc", "dagger", "bc_ppo"):
            report["bc"] = bc_stage(cfg, run, model, train_rows, val_rows, tb, val_scenarios)
        if cfg.algo == "dagger":
            report["dagger"] = dagger_stage(cfg, run, model, train_rows, val_rows, scenarios, dagger_expert(cfg), tb)
        if cfg.algo in ("ppo", "bc_ppo"):
            model, report["ppo"] = ppo_stage(cfg, run, model, ppo_scenarios(cfg, scenarios), train_rows, tb_dir,
                                             from_bc=cfg.algo == "bc_ppo")
        # ---- the policy
        meta = {"algo": cfg.algo, "obs_version": cfg.obs_version,
                "env": {"terrain_lookahead_s": list(cfg.terrain_lookahead_s), "link_mode": cfg.link_mode},
                "config": cfg.model_dump(mode="json"), "train_scenarios": train_ids}
        save_policy(model, run.out, meta)
        # ---- evaluation
        ev_sc = [(sc.name, sc) for sc in scenarios[: cfg.eval.max_train_scenarios]]
        ev_sc += [(Path(s).stem, load_scenario(cfg.resolve(s))) for s in cfg.eval.scenarios]
        agent = PolicyAgent(model, meta)
        report["evaluation"] = evaluate(cfg, agent, ev_sc)
        report["seconds"] = time.perf_counter() - t_start
        plot_curves(cfg, report, run.out / "learning_curve.png")
        write_json(run.out / "report.json", report)
        run.finish("evaluation", {"seconds": report["evaluation"]["seconds"]})
    finally:
        tb.close()
        run.close()
    return report
