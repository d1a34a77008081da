"""The PPO stage of ``skyrelay train CONFIG`` (algo ppo and bc_ppo; :func:`ppo_stage`) and what keeps
PPO started from BC near the expert early on (the anchor, ``rl.anchor``).

SB3 PPO with shared parameters through :class:`agents.learn.vec_env.RelayVecEnv` (one slot per UAV; env
copy ``e`` flies scenario ``e mod S``; the copies must share a fleet size: :func:`ppo_scenarios`).
For bc_ppo the PPO model's policy starts as the BC weights (``load_state_dict``: the same network),
and two switches keep it from forgetting the expert early (:func:`anchor_callback_class`):

- a **value warm-up**: the actor frozen for the first ``vf_warmup_timesteps``, so that the critic
  learns the BC policy's values before the actor moves;
- a **BC term**: after every PPO update, ``bc_steps`` minibatch steps on the demonstrations' MSE
  loss with weight ``bc_coef * bc_decay^u`` at update ``u``; the weight scales the step size of its
  own Adam, which a loss factor alone would not change.

Both off: ``bc_coef: 0, vf_warmup_timesteps: 0``. A checkpoint every ``rl.checkpoint_every``
timesteps (the model, the reward normaliser's statistics, the episode log); a resumed run continues
the same number of timesteps, but not bit for bit (the env copies start new episodes).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from agents.learn.config import AnchorConfig, LearnConfig, LearnConfigError
from agents.learn.stages import TrainRun, error_reason, write_json

T = TypeVar("T")

__all__ = ["anchor_callback_class", "checkpoint_callback_class", "demo_mse", "ppo_scenarios", "ppo_stage",
           "ppo_vec_env", "read_ppo_checkpoint"]


def ppo_scenarios(cfg: LearnConfig, scenarios: list[Any]) -> list[Any]:
    """The scenarios PPO trains on: ``rl.scenarios`` for bc_ppo when given, else those of
    ``scenarios`` with the most common fleet size (ties: the smaller fleet)."""
    from envs.scenario.model import load_scenario

    if cfg.algo == "bc_ppo" and cfg.rl.scenarios:
        return [load_scenario(cfg.resolve(s)) for s in cfg.rl.scenarios]
    sizes = Counter(sc.n_uavs for sc in scenarios)
    n_common = max(sizes, key=lambda n: (sizes[n], -n))
    return [sc for sc in scenarios if sc.n_uavs == n_common]


def anchor_callback_class():
    """The SB3 callback class of the anchor (value warm-up, decaying BC term; see the module docstring)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Anchor(BaseCallback):
        """Value warm-up (the actor frozen) and the decaying BC term (see the module docstring)."""

        def __init__(self, cfg: AnchorConfig, demo_rows, learning_rate: float, seed: int, updates: int = 0) -> None:
            super().__init__()
            self.cfg = cfg
            self.demo = demo_rows
            self.lr = float(learning_rate)
            self.seed = int(seed)
            self.updates = int(updates)  # PPO updates done before this callback's first rollout
            self.bc_losses: list[dict[str, float]] = []
            self._opt = None
            self._frozen = False
            self._gen = None

        def _actor_params(self):
            p = self.model.policy
            return [*p.mlp_extractor.policy_net.parameters(), *p.action_net.parameters(), p.log_std]

        def _freeze(self, on: bool) -> None:
            for prm in self._actor_params():
                prm.requires_grad_(not on)
            self._frozen = on

        def _on_training_start(self) -> None:
            import torch

            if self.model.num_timesteps < self.cfg.vf_warmup_timesteps:
                self._freeze(True)
            if self.cfg.bc_coef > 0 and self.demo is not None:
                params = [*self.model.policy.mlp_extractor.policy_net.parameters(),
                          *self.model.policy.action_net.parameters()]
                self._opt = torch.optim.Adam(params, lr=self.lr)
                self._gen = torch.Generator().manual_seed(self.seed)
                self._obs = torch.as_tensor(self.demo[0], dtype=torch.float32)
                self._act = torch.as_tensor(self.demo[1], dtype=torch.float32)

        def _on_rollout_start(self) -> None:
            if self._frozen and self.model.num_timesteps >= self.cfg.vf_warmup_timesteps:
                self._freeze(False)
            if self.model.num_timesteps == 0 or self._opt is None or self._frozen:
                return
            # a PPO update of the (unfrozen) actor has just happened: this is the next rollout's start
            w = self.cfg.bc_coef * self.cfg.bc_decay ** self.updates
            self.updates += 1
            if w < 1e-3 * self.cfg.bc_coef:
                return
            for g in self._opt.param_groups:
                g["lr"] = self.lr * w
            mse = self._bc_steps()
            self.bc_losses.append({"timestep": int(self.model.num_timesteps), "weight": w, "bc_mse": mse})
            self.logger.record("anchor/bc_weight", w)
            self.logger.record("anchor/bc_mse", mse)

        def _bc_steps(self) -> float:
            """``bc_steps`` minibatch steps of the actor on the demonstrations' MSE; their mean loss."""
            import torch

            from agents.learn.bc import bc_loss

            pol = self.model.policy
            pol.set_training_mode(True)
            losses = []
            m = self._obs.shape[0]
            for _ in range(self.cfg.bc_steps):
                idx = torch.randint(0, m, (min(self.cfg.bc_batch_size, m),), generator=self._gen)
                loss = bc_loss(pol, self._obs[idx], self._act[idx], "mse")
                self._opt.zero_grad()
                loss.backward()
                self._opt.step()
                losses.append(float(loss.detach()))
            pol.set_training_mode(False)
            return float(np.mean(losses))

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            if self._frozen:
                self._freeze(False)

    return Anchor


def checkpoint_callback_class():
    """The SB3 callback class that calls ``save()`` every ``every`` timesteps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        """Saves the model, the reward normaliser and the episode log every ``every`` timesteps."""

        def __init__(self, every: int, save) -> None:
            super().__init__()
            self.every = int(every)
            self.save = save
            self._next = None

        def _on_training_start(self) -> None:
            self._next = (self.model.num_timesteps // self.every + 1) * self.every

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self._next:
                self.save()
                self._next += self.every
            return True

    return Checkpoint


def demo_mse(policy: Any, rows) -> float | None:
    """MSE between the policy's mean action and the demonstrations' (how far it is from the expert)."""
    import torch

    from agents.learn.bc import bc_loss

    if rows is None or len(rows[0]) == 0:
        return None
    with torch.no_grad():
        o = torch.as_tensor(rows[0], dtype=torch.float32)
        a = torch.as_tensor(rows[1], dtype=torch.float32)
        return float(bc_loss(policy, o, a, "mse"))


def ppo_vec_env(cfg: LearnConfig, scenarios: list[Any]):
    """The shared-parameter vec env: copy ``e`` flies ``scenarios[e % S]`` (one fleet size)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.learn.vec_env import RelayVecEnv
    from envs.relay_env import parallel_env

    kw = cfg.env_kwargs()
    if cfg.link_mode == "proxy":
        kw["itm_diagnostics"] = False

    def maker(sc: Any):
        return lambda: parallel_env(scenario=sc, **kw)

    fns = [maker(scenarios[e % len(scenarios)]) for e in range(cfg.rl.n_envs)]
    vec = VecMonitor(RelayVecEnv(fns))
    vec.seed(cfg.seed)
    return vec


def _ppo_model(cfg: LearnConfig, run: TrainRun, model: Any, env: Any, tb_dir: Path | None, *, from_bc: bool,
               resumed: bool) -> tuple[Any, Any, dict[str, Any]]:
    """(PPO model, its training env, the episode log state): from the checkpoint when ``resumed``
    (the reward normaliser's statistics too), else new, from scratch or from ``model``'s BC weights."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.learn.bc import make_ppo_model, ppo_from_bc

    rl, h = cfg.rl, cfg.ppo
    ck_model, ck_norm, ck_state = run.ckpt / "ppo.zip", run.ckpt / "ppo_vecnormalize.pkl", run.ckpt / "ppo.json"
    remedy = f"delete {ck_model.name}, {ck_norm.name} and {ck_state.name} to restart PPO from its first timestep"
    if resumed and rl.normalize_reward and ck_norm.exists():
        train_env = read_ppo_checkpoint(ck_norm, lambda p: VecNormalize.load(str(p), env), remedy)
    elif rl.normalize_reward:
        train_env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=h.gamma)
    else:
        train_env = env
    tb_log = str(tb_dir) if tb_dir is not None else None
    if resumed:
        st = read_ppo_checkpoint(ck_state, _episode_log_state, remedy)
        ppo = read_ppo_checkpoint(ck_model, lambda p: PPO.load(p, env=train_env, device="cpu", tensorboard_log=tb_log),
                                  remedy)
        return ppo, train_env, st
    if from_bc:  # the same network: the BC weights, as they are
        ppo = ppo_from_bc(model, h, cfg.seed, train_env, tensorboard_log=tb_log)
    else:
        ppo = make_ppo_model(h, cfg.seed, env=train_env, tensorboard_log=tb_log)
    return ppo, train_env, {"episodes": [], "bc_losses": [], "updates": 0}


def read_ppo_checkpoint(path: Path, read: Callable[[Path], T], remedy: str) -> T:
    """``read(path)`` for a PPO checkpoint file (the model, the reward normaliser, the episode log).

    Raises:
        LearnConfigError: it cannot be read or does not fit the run (named, with ``remedy``).
    """
    try:
        return read(path)
    except Exception as exc:  # noqa: BLE001 - zip, pickle, torch and SB3 raise many kinds for a damaged file
        raise LearnConfigError(f"{path}: not a usable checkpoint ({error_reason(exc)}); {remedy}") from None


def _episode_log_state(path: Path) -> dict[str, Any]:
    """``ppo.json``: the episode log, the anchor's losses and its update count."""
    st = json.loads(path.read_text(encoding="utf-8"))
    if not (isinstance(st, dict) and isinstance(st.get("episodes"), list) and isinstance(st.get("bc_losses"), list)
            and isinstance(st.get("updates"), int)):
        raise ValueError("not an object with the lists 'episodes', 'bc_losses' and the integer 'updates'")
    return st


def ppo_stage(cfg: LearnConfig, run: TrainRun, model: Any, scenarios: list[Any], demo_rows, tb_dir: Path | None,
              from_bc: bool) -> tuple[Any, dict[str, Any]]:
    """PPO (from scratch or from ``model``'s BC weights), checkpointed; returns the trained model."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.learn.ppo import episode_log_callback_class

    rl, h = cfg.rl, cfg.ppo
    rec = run.done("ppo")
    final = run.ckpt / "ppo_final.zip"
    if rec is not None and final.exists():
        return read_ppo_checkpoint(final, lambda p: PPO.load(p, device="cpu"),
                                   f"delete it to redo PPO's end from {run.ckpt / 'ppo.zip'}"), rec
    n_agents = scenarios[0].n_uavs
    env = ppo_vec_env(cfg, scenarios)
    slots = env.num_envs
    if h.batch_size > h.n_steps * slots:
        raise LearnConfigError(f"ppo.batch_size ({h.batch_size}) exceeds the rollout size n_steps x slots = "
                               f"{h.n_steps * slots}")
    ck_model, ck_norm, ck_state = run.ckpt / "ppo.zip", run.ckpt / "ppo_vecnormalize.pkl", run.ckpt / "ppo.json"
    resumed = ck_model.exists() and ck_state.exists()
    ppo, train_env, st = _ppo_model(cfg, run, model, env, tb_dir, from_bc=from_bc, resumed=resumed)
    log = episode_log_callback_class()(n_agents, rl.total_timesteps, cfg.progress)
    log.episodes = list(st["episodes"])
    anchor = None
    callbacks = [log]
    if from_bc and (rl.anchor.bc_coef > 0 or rl.anchor.vf_warmup_timesteps > 0):
        anchor = anchor_callback_class()(rl.anchor, demo_rows, h.learning_rate, cfg.seed, updates=st["updates"])
        anchor.bc_losses = list(st["bc_losses"])
        callbacks.append(anchor)

    def save_checkpoint() -> None:
        tmp = run.ckpt / ".ppo.partial.zip"
        ppo.save(tmp)
        tmp.replace(ck_model)
        if isinstance(train_env, VecNormalize):
            tmpn = run.ckpt / ".ppo_vecnormalize.partial.pkl"
            train_env.save(str(tmpn))
            tmpn.replace(ck_norm)
        write_json(ck_state, {"timesteps": int(ppo.num_timesteps), "episodes": log.episodes,
                               "bc_losses": anchor.bc_losses if anchor else [],
                               "updates": anchor.updates if anchor else 0})

    callbacks.append(checkpoint_callback_class()(rl.checkpoint_every, save_checkpoint))
    done_before = int(ppo.num_timesteps)
    left = rl.total_timesteps - done_before
    t0 = time.perf_counter()
    if left > 0:
        ppo.learn(total_timesteps=left, callback=callbacks, reset_num_timesteps=not resumed, tb_log_name="ppo",
                  progress_bar=False)
    train_s = time.perf_counter() - t0
    save_checkpoint()
    tmp = run.ckpt / ".ppo_final.partial.zip"
    ppo.save(tmp)
    tmp.replace(final)
    train_env.close()
    rets = [e["return"] for e in log.episodes]
    rec = {
        "from_bc": from_bc,
        "demo_mse_before": demo_mse(model.policy, demo_rows) if from_bc else None,
        "demo_mse_after": demo_mse(ppo.policy, demo_rows),
        "anchor": rl.anchor.model_dump() if from_bc else None,
        "sb3_timesteps": int(ppo.num_timesteps),
        "resumed_at_timestep": done_before if resumed else None,
        "slots": slots,
        "n_agents": n_agents,
        "scenarios": [sc.name for sc in scenarios],
        "train_seconds": train_s,
        "episodes": log.episodes,
        "n_episodes": len(rets),
        "mean_return_last_20": float(np.mean(rets[-20:])) if rets else None,
        "bc_losses": anchor.bc_losses if anchor else [],
    }
    run.finish("ppo", rec)
    return ppo, rec
