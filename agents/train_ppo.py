"""Shared-parameter PPO on the relay environment, with Stable-Baselines3 (CleanRL-style: one file,
read top to bottom).

One policy network flies every UAV: each agent is one slot of the vec env
(:func:`agents.vec_env.sb3_vec_env`), and tells itself apart by the ``chain_index`` feature of its
observation. The team reward is the same in every slot of an env copy.

Usage::

    python -m agents.train_ppo [--config configs/ppo.yaml] [--total-timesteps N] [--seed S]
                               [--link-mode itm|proxy] [--output-dir DIR] [--n-envs K]

``main(argv)`` is that command (the lead wires it as ``skyrelay train``). It writes into
``output_dir``:

* ``model.zip``: the SB3 PPO model (``PPO.load``);
* ``learning_curve.png``: episode return (team reward summed over the episode, raw, not
  normalised) against environment steps (one step of one env copy = ``n_p`` SB3 timesteps), with a
  moving average;
* ``returns.json``: the config, every finished training episode (SB3 timestep, env step, return,
  length), the training time, and the evaluation of the final policy on the scenario under ITM by
  :func:`envs.mission.evaluate.score` (:func:`evaluate_policy_on_scenario`, the same evaluator as the
  planner's and the heuristics');
* ``config.yaml``: the resolved config.

Counting: SB3's ``total_timesteps`` counts slot-steps (agent-steps), so ``total_timesteps`` =
``env_steps * n_p``.

Rewards are large (``gamma_chain = 60`` per step, penalties of 100); ``normalize_reward: true``
(default) trains on SB3 ``VecNormalize`` returns-scaled rewards (observations are already
normalised by the env and are not touched, so the saved model needs no statistics to run).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
import yaml
from pydantic import Field, ValidationError, field_validator

from envs.core.fileio import read_package_yaml, read_yaml, validation_message
from envs.core.spec import SpecModel

__all__ = [
    "PPOHyperparameters",
    "TrainConfig",
    "load_config",
    "make_vec_env",
    "SharedPolicy",
    "evaluate_policy_on_scenario",
    "train",
    "add_arguments",
    "build_parser",
    "main",
    "run",
    "build_ppo",
]

DEFAULT_CONFIG_PACKAGE = "agents.data"
DEFAULT_CONFIG_FILE = "ppo.yaml"
"""The default config ships as package data, ``agents/data/ppo.yaml`` (``configs/ppo.yaml`` links to
it), so an installed wheel trains as a checkout does."""


# --------------------------------------------------------------------------------------------
# 1. Config: one typed object, loadable from YAML
# --------------------------------------------------------------------------------------------


class PPOHyperparameters(SpecModel):
    """Arguments of ``stable_baselines3.PPO`` (same names and meaning)."""

    learning_rate: float = Field(3e-4, gt=0)
    n_steps: int = Field(256, ge=1, description="steps per slot per rollout")
    batch_size: int = Field(256, ge=2)
    n_epochs: int = Field(10, ge=1)
    gamma: float = Field(0.99, gt=0, le=1)
    gae_lambda: float = Field(0.95, ge=0, le=1)
    clip_range: float = Field(0.2, gt=0)
    ent_coef: float = Field(0.0, ge=0)
    vf_coef: float = Field(0.5, ge=0)
    max_grad_norm: float = Field(0.5, gt=0)
    target_kl: float | None = None
    net_arch: list[int] = Field(default_factory=lambda: [64, 64])
    log_std_init: float = 0.0


class TrainConfig(SpecModel):
    """Everything a training run needs (``configs/ppo.yaml``)."""

    total_timesteps: int = Field(200_000, ge=1, description="SB3 timesteps = env steps x n_p")
    n_envs: int = Field(4, ge=1, description="parallel env copies (slots = n_envs x n_p)")
    seed: int = 0
    link_mode: Literal["itm", "proxy"] = "proxy"
    scenario: str | None = Field(None, description="scenario YAML; None = the paper's (configs/paper.yaml)")
    itm_diagnostics: bool = Field(False, description="proxy mode: also run ITM for the infos (slower)")
    randomize_starts: float = Field(0.0, ge=0, description="radius (m) of seeded start perturbations")
    vec_backend: Literal["native", "supersuit"] = "native"
    normalize_reward: bool = True
    ppo: PPOHyperparameters = Field(default_factory=PPOHyperparameters)
    output_dir: str = "runs/ppo"
    eval_seeds: list[int] = Field(default_factory=lambda: [0, 1, 2])
    eval_link_mode: Literal["itm", "proxy"] = "itm"
    torch_threads: int = Field(1, ge=1)
    device: str = "cpu"
    progress: bool = True
    moving_average: int = Field(20, ge=1, description="episodes in the curve's moving average")

    @field_validator("scenario")
    @classmethod
    def _scenario_exists(cls, v: str | None) -> str | None:
        if v is not None and not Path(v).is_file():
            raise ValueError(f"scenario file not found: {v}")
        return v


class TrainConfigError(ValueError):
    """A PPO config that cannot be read or validated; the message names the file, field and reason."""


def load_config(path: str | Path | None = None, **overrides: Any) -> TrainConfig:
    """Read a YAML config (default: the shipped ``agents/data/ppo.yaml``); ``overrides`` (not None) win.

    Raises:
        TrainConfigError: the file cannot be read, is not YAML or not a mapping, or a key is
            unknown or invalid (every failed field is listed); the shipped default config is
            missing from the installed package.
    """
    if path is None:
        p = Path(f"{DEFAULT_CONFIG_PACKAGE}/{DEFAULT_CONFIG_FILE}")
        data = read_package_yaml(DEFAULT_CONFIG_PACKAGE, DEFAULT_CONFIG_FILE, what="PPO config", error=TrainConfigError)
    else:
        p = Path(path)
        data = read_yaml(p, what="PPO config", error=TrainConfigError)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise TrainConfigError(f"{p}: a PPO config must be a mapping, got {type(data).__name__}")
    if path is not None and data.get("scenario") is not None:
        s = Path(data["scenario"])
        if not s.is_absolute() and not s.is_file() and (p.parent / s).is_file():
            data["scenario"] = str(p.parent / s)
    ppo_over = overrides.pop("ppo", None) or {}
    data.update({k: v for k, v in overrides.items() if v is not None})
    if ppo_over:
        data["ppo"] = {**(data.get("ppo") or {}), **ppo_over}
    try:
        return TrainConfig.model_validate(data)
    except ValidationError as exc:
        raise TrainConfigError(validation_message(exc, title=f"{p}: invalid PPO config", root="(config)")) from None


# --------------------------------------------------------------------------------------------
# 2. Environment: the shared-parameter vec env (+ episode statistics, reward scaling)
# --------------------------------------------------------------------------------------------


def _scenario(cfg: TrainConfig):
    from envs.scenario.model import default_scenario, load_scenario

    return load_scenario(cfg.scenario) if cfg.scenario else default_scenario()


def make_vec_env(cfg: TrainConfig, scenario=None):
    """``VecMonitor(sb3_vec_env(...))`` for the config, seeded with ``cfg.seed``."""
    from agents.vec_env import sb3_vec_env

    sc = scenario if scenario is not None else _scenario(cfg)
    kw: dict[str, Any] = dict(scenario=sc, link_mode=cfg.link_mode, randomize_starts=cfg.randomize_starts)
    if cfg.link_mode == "proxy":
        kw["itm_diagnostics"] = cfg.itm_diagnostics
    return sb3_vec_env(n_envs=cfg.n_envs, seed=cfg.seed, backend=cfg.vec_backend, monitor=True, **kw)


# --------------------------------------------------------------------------------------------
# 3. Logging: episode returns (one per env copy, not per slot) and a progress bar
# --------------------------------------------------------------------------------------------


def _callback_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLog(BaseCallback):
        """Records every finished episode of slot 0 of each copy (the team return, raw) and
        drives a tqdm bar over SB3 timesteps."""

        def __init__(self, n_agents: int, total: int, progress: bool) -> None:
            super().__init__()
            self.n_agents = n_agents
            self.total = total
            self.progress = progress
            self.episodes: list[dict[str, float]] = []
            self._bar = None

        def _on_training_start(self) -> None:
            if self.progress:
                from tqdm.auto import tqdm

                self._bar = tqdm(total=self.total, unit="step", desc="PPO", dynamic_ncols=True, mininterval=0.5)

        def _on_step(self) -> bool:
            infos = self.locals.get("infos", [])
            dones = self.locals.get("dones", [])
            for j, done in enumerate(dones):
                if done and j % self.n_agents == 0 and "episode" in infos[j]:
                    ep = infos[j]["episode"]
                    self.episodes.append(
                        {
                            "timestep": int(self.num_timesteps),
                            "env_step": int(self.num_timesteps // self.n_agents),
                            "return": float(ep["r"]),
                            "length": int(ep["l"]),
                        }
                    )
            if self._bar is not None:
                self._bar.update(self.num_timesteps - self._bar.n)
                if self.episodes:
                    self._bar.set_postfix(ret=f"{self.episodes[-1]['return']:.0f}", refresh=False)
            return True

        def _on_training_end(self) -> None:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    return EpisodeLog


def plot_learning_curve(episodes: list[dict[str, float]], path: Path, *, window: int = 20, title: str = "") -> Path:
    """Episode return vs environment steps (raw points and a moving average) as a PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    if episodes:
        x = np.array([e["env_step"] for e in episodes], dtype=float)
        y = np.array([e["return"] for e in episodes], dtype=float)
        ax.plot(x, y, ".", ms=3, alpha=0.35, label="episode return")
        k = min(window, len(y))
        if k > 1:
            ma = np.convolve(y, np.ones(k) / k, mode="valid")
            ax.plot(x[k - 1 :], ma, "-", lw=2, label=f"moving average ({k})")
        ax.legend(loc="lower right")
    else:
        ax.text(0.5, 0.5, "no finished episode", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("environment steps (all copies; x n_p = SB3 timesteps)")
    ax.set_ylabel("episode return (team reward)")
    ax.set_title(title or "shared-parameter PPO")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


# --------------------------------------------------------------------------------------------
# 4. Evaluation: the learned policy through the same evaluator as plans and heuristics
# --------------------------------------------------------------------------------------------


class SharedPolicy:
    """A trained SB3 model as a :mod:`baselines.heuristics` policy (``reset(env)``, ``act``):
    every agent's observation through the one network."""

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = deterministic
        self._agents: list[str] = []

    def reset(self, env: Any) -> None:
        self._agents = list(env.unwrapped.possible_agents)

    def act(self, observations, infos) -> dict[str, np.ndarray]:
        obs = np.stack([observations[a] for a in self._agents])
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float64).reshape(len(self._agents), -1)
        return {a: actions[k] for k, a in enumerate(self._agents)}


def evaluate_policy_on_scenario(model: Any, scenario: Any, seeds: Sequence[int], *, link_mode: str = "itm",
                                deterministic: bool = True, **env_kwargs: Any) -> list:
    """Fly ``model`` (SB3, shared parameters) one episode per seed and score each with
    :func:`envs.mission.evaluate.score` (via :func:`baselines.heuristics.run_episode`).

    Args:
        model: anything with ``predict(obs (n_p, d), deterministic) -> (actions, state)``.
        scenario: a :class:`envs.scenario.model.Scenario`, a YAML path, or None (the paper's).
        seeds: reset seeds (they matter with ``randomize_starts`` or a sampler).
        link_mode: the env's link mode (the score has both ITM and proxy numbers anyway).
        **env_kwargs: more :class:`envs.relay_env.RelayEnv` arguments.

    Returns:
        One :class:`envs.mission.evaluate.Score` per seed.
    """
    from baselines.heuristics import run_episode
    from envs.relay_env import parallel_env

    env = parallel_env(scenario=scenario, link_mode=link_mode, **env_kwargs)
    policy = SharedPolicy(model, deterministic=deterministic)
    try:
        return [run_episode(env, policy, seed=int(s)).score for s in seeds]
    finally:
        env.close()


def _score_summary(s) -> dict[str, Any]:
    d = s.to_dict()
    keep = ("J_itm", "J_proxy", "steps_chain_up_itm", "steps_chain_up_proxy", "n_steps", "complete",
            "violation_counts", "penalty_total", "return_itm", "return_proxy", "terminated_at", "min_clearance_m")
    return {k: d[k] for k in keep}


def build_ppo(env: Any, hyper: PPOHyperparameters, seed: int, *, device: str = "cpu",
              tensorboard_log: str | None = None) -> Any:
    """The ``stable_baselines3.PPO`` ("MlpPolicy", Gaussian actions) of ``hyper`` on ``env``: the one
    place every PPO model of the project is built (this script, :func:`agents.bc.make_ppo_model`)."""
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy",
        env,
        learning_rate=hyper.learning_rate,
        n_steps=hyper.n_steps,
        batch_size=hyper.batch_size,
        n_epochs=hyper.n_epochs,
        gamma=hyper.gamma,
        gae_lambda=hyper.gae_lambda,
        clip_range=hyper.clip_range,
        ent_coef=hyper.ent_coef,
        vf_coef=hyper.vf_coef,
        max_grad_norm=hyper.max_grad_norm,
        target_kl=hyper.target_kl,
        policy_kwargs={"net_arch": list(hyper.net_arch), "log_std_init": hyper.log_std_init},
        seed=seed,
        device=device,
        tensorboard_log=tensorboard_log,
        verbose=0,
    )


# --------------------------------------------------------------------------------------------
# 5. Training
# --------------------------------------------------------------------------------------------


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train, save model / curve / JSON into ``cfg.output_dir``, evaluate; returns the JSON data."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = _scenario(cfg)

    env = make_vec_env(cfg, sc)
    n_agents = sc.n_uavs
    slots = env.num_envs
    h = cfg.ppo
    rollout = h.n_steps * slots
    if h.batch_size > rollout:
        raise ValueError(f"ppo.batch_size ({h.batch_size}) exceeds the rollout size n_steps x slots = {rollout}")
    train_env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=h.gamma) if cfg.normalize_reward else env

    model = build_ppo(train_env, h, cfg.seed, device=cfg.device)
    log = _callback_class()(n_agents, cfg.total_timesteps, cfg.progress)
    t0 = time.perf_counter()
    model.learn(total_timesteps=cfg.total_timesteps, callback=log)
    train_s = time.perf_counter() - t0
    model.save(out / "model.zip")
    train_env.close()

    plot_learning_curve(log.episodes, out / "learning_curve.png", window=cfg.moving_average,
                        title=f"PPO (shared), {sc.name}, link_mode={cfg.link_mode}, seed={cfg.seed}")
    t1 = time.perf_counter()
    scores = evaluate_policy_on_scenario(model, sc, cfg.eval_seeds, link_mode=cfg.eval_link_mode,
                                         randomize_starts=cfg.randomize_starts) if cfg.eval_seeds else []
    eval_s = time.perf_counter() - t1

    rets = [e["return"] for e in log.episodes]
    data: dict[str, Any] = {
        "config": cfg.model_dump(mode="json"),
        "scenario": sc.name,
        "n_agents": n_agents,
        "slots": slots,
        "sb3_timesteps": int(model.num_timesteps),
        "env_steps": int(model.num_timesteps // n_agents),
        "train_seconds": train_s,
        "env_steps_per_second": (model.num_timesteps / n_agents) / train_s if train_s > 0 else math.nan,
        "episodes": log.episodes,
        "n_episodes": len(rets),
        "mean_return_last": float(np.mean(rets[-cfg.moving_average:])) if rets else None,
        "evaluation": {
            "link_mode": cfg.eval_link_mode,
            "seeds": list(cfg.eval_seeds),
            "seconds": eval_s,
            "scores": [_score_summary(s) for s in scores],
        },
        "files": {"model": "model.zip", "curve": "learning_curve.png", "config": "config.yaml"},
    }
    (out / "returns.json").write_text(json.dumps(data, indent=2, allow_nan=True))
    (out / "config.yaml").write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
    return data


# --------------------------------------------------------------------------------------------
# 6. Command line
# --------------------------------------------------------------------------------------------


DESCRIPTION = "Shared-parameter PPO on the relay environment."


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``skyrelay train`` options to ``p`` (the ``skyrelay`` sub-parser, or a parser of its own)."""
    p.add_argument("--config", default=None, help="YAML config (default: the shipped configs/ppo.yaml)")
    p.add_argument("--total-timesteps", type=int, default=None, help="SB3 timesteps (env steps x n_p)")
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--link-mode", choices=("itm", "proxy"), default=None)
    p.add_argument("--scenario", default=None, help="scenario YAML (default: the paper's)")
    p.add_argument("--output-dir", default=None)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m agents.train_ppo`` (the same options as ``skyrelay train``)."""
    return add_arguments(argparse.ArgumentParser(prog="skyrelay train", description=DESCRIPTION))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.train_ppo [options]``: :func:`run` on the parsed options."""
    return run(build_parser().parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """``skyrelay train``: a bad config or scenario is reported in one line (exit status 2)."""
    from envs.scenario.model import ScenarioError

    try:
        cfg = load_config(
            args.config,
            total_timesteps=args.total_timesteps,
            n_envs=args.n_envs,
            seed=args.seed,
            link_mode=args.link_mode,
            scenario=args.scenario,
            output_dir=args.output_dir,
            progress=False if args.no_progress else None,
        )
        data = train(cfg)
    except (TrainConfigError, ScenarioError) as exc:
        print(f"skyrelay train: error: {exc}", file=sys.stderr)
        return 2
    ev = data["evaluation"]["scores"]
    print(f"trained {data['sb3_timesteps']} SB3 timesteps ({data['env_steps']} env steps) in {data['train_seconds']:.1f} s; "
          f"{data['n_episodes']} episodes, mean return of the last {cfg.moving_average}: {data['mean_return_last']}")
    for s, seed in zip(ev, cfg.eval_seeds):
        print(f"eval seed {seed}: J_itm={s['J_itm']:.1f} chain_up_itm={s['steps_chain_up_itm']}/{s['n_steps']} "
              f"violations={s['violation_counts']} return_itm={s['return_itm']:.1f}")
    print(f"wrote {Path(cfg.output_dir) / 'model.zip'}, learning_curve.png, returns.json")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
