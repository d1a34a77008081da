"""The PPO pieces shared by every training path: the hyperparameters (:class:`PPOHyperparameters`,
the ``ppo:`` block of a train config), the one builder of ``stable_baselines3.PPO`` models
(:func:`build_ppo`), the episode log (:func:`episode_log_callback_class`) and its learning-curve
plot (:func:`plot_learning_curve`).

One policy network flies every UAV (shared parameters): each agent is one slot of the vec env
(:func:`agents.learn.vec_env.sb3_vec_env`), and tells itself apart by the ``chain_index`` feature
of its observation. The team reward is the same in every slot of an env copy. Counting: SB3's
timesteps count slot-steps (agent-steps), so SB3 timesteps = environment steps x ``n_p``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from envs.core.fileio import write_atomic
from envs.core.spec import SpecModel

__all__ = [
    "PPOHyperparameters",
    "build_ppo",
    "episode_log_callback_class",
    "plot_learning_curve",
]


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


def episode_log_callback_class():
    """The SB3 callback class that logs episodes (built on first use: SB3 is imported lazily)."""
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
    write_atomic(path, lambda fh: fig.savefig(fh, format="png"))
    return path


def build_ppo(env: Any, hyper: PPOHyperparameters, seed: int, *, device: str = "cpu",
              tensorboard_log: str | None = None) -> Any:
    """The ``stable_baselines3.PPO`` ("MlpPolicy", Gaussian actions) of ``hyper`` on ``env``: the one
    place every PPO model of the project is built (:func:`agents.learn.bc.make_ppo_model`)."""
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
