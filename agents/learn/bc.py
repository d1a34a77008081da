"""Behaviour cloning of the expert into the policy of an SB3 PPO model (our own small torch code).

The network trained is the ``ActorCriticPolicy`` of a ``stable_baselines3.PPO`` model built with the
run's PPO hyperparameters (``net_arch``, ``log_std_init``), so a BC policy *is* a PPO model: saved
with ``PPO.save`` (:mod:`agents.learn.policy_io`), and PPO starts from it with no conversion
(:mod:`agents.learn.runner`, ``algo: bc_ppo``). The ``imitation`` library is not used: it pins gymnasium
0.29 and SB3 2.2, which cannot be installed beside our pins.

Loss. ``mse`` (default): the mean squared error between the Gaussian's mean and the expert's
action, ``mean_k ||mu(o_k) - a_k||^2 / 3``. ``nll``: minus the log-likelihood of the expert's action
under the policy's Gaussian (it also fits ``log_std``). We use the MSE on the mean because the
expert is deterministic: its actions have no spread to fit, and the likelihood drives ``log_std``
down to the residual error, so a PPO started from such a policy explores almost nothing and its
importance ratios explode at the first update; the MSE leaves ``log_std`` at the configured
``log_std_init``, which then sets PPO's exploration. Both are scale-free in the action units
(``v / V_max`` in [-1, 1]).

Procedure (:func:`train_bc`): Adam on minibatches of ``(obs, action)`` rows (one row per agent and
step), shuffled with a seeded torch generator; after every epoch the validation loss (the
validation part of :meth:`agents.demos.data.DemoDataset.split`, by scenario, never by step);
early stopping when it has not improved by ``min_delta`` for ``patience`` epochs, and the weights
of the best epoch are restored. Without validation rows (a dataset of one scenario) the training
loss plays its part. CPU, one thread (the caller sets ``torch.set_num_threads``).

Model selection (``select``). ``val_loss`` (default) keeps the epoch of the lowest validation
loss, as above. ``rollouts`` keeps the epoch whose policy flies best: every ``select_every`` epochs
(and at the last) the policy is flown on validation scenarios (:mod:`agents.learn.selection`:
deterministic, behind the safety shield by default, ITM links) and scored by the chain-up steps
it holds there; the best score wins, ties go to the lower validation loss, and ``patience``
counts epochs since the score last improved. A low imitation loss need not mean a policy that
flies to the relay points and holds them: one small error early in an episode compounds, and the
loss weighs every step alike.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from agents.learn.ppo import build_ppo
from envs.core.fileio import write_atomic
from envs.core.spec import SpecModel

__all__ = [
    "BCConfig",
    "BCHistory",
    "BC_RESUME_KEYS",
    "bc_loss",
    "check_bc_resume",
    "make_ppo_model",
    "plot_bc_curves",
    "policy_mean",
    "ppo_from_bc",
    "train_bc",
]


class BCConfig(SpecModel):
    """Behaviour-cloning settings (the ``bc:`` block of a ``skyrelay train`` config)."""

    loss: Literal["mse", "nll"] = Field("mse", description="mse on the Gaussian's mean, or nll of the expert action")
    epochs: int = Field(200, ge=1, description="at most this many passes over the training rows")
    batch_size: int = Field(256, ge=1)
    learning_rate: float = Field(1e-3, gt=0)
    weight_decay: float = Field(0.0, ge=0)
    val_fraction: float = Field(0.2, ge=0, lt=1, description="share of scenarios held out for validation")
    split_seed: int = 0
    patience: int = Field(20, ge=1, description="epochs without a validation improvement before stopping")
    min_delta: float = Field(0.0, ge=0)
    select: Literal["val_loss", "rollouts"] = Field(
        "val_loss", description="keep the epoch of the lowest validation loss, or of the most chain-up steps "
                                "when flown on validation scenarios")
    select_every: int = Field(10, ge=1, description="select: rollouts: epochs between two rollout checks")
    select_scenarios: int = Field(12, ge=1, description="select: rollouts: validation scenarios flown per check "
                                                       "(the first ones of the validation part)")
    select_shield: bool = Field(True, description="select: rollouts: fly behind the safety shield (as evaluated)")

    @model_validator(mode="after")
    def _patience_covers_a_check(self) -> BCConfig:
        if self.select == "rollouts" and self.patience < self.select_every:
            raise ValueError(f"patience ({self.patience}) must be at least select_every ({self.select_every}): "
                             "it counts epochs since the rollout score last improved")
        return self


@dataclass
class BCHistory:
    """What a BC run did, epoch by epoch.

    Attributes:
        epochs: one dict per epoch: ``epoch`` (1-based), ``train_loss`` (mean over minibatches),
            ``val_loss`` (the configured loss on the validation rows; training rows if none),
            ``val_mse``, ``seconds`` (wall, cumulative).
        initial_val_loss: the validation loss before the first update (the untrained network).
        best_epoch: the epoch whose weights were kept (0: none improved on the initial).
        stopped_early: stopped by patience before ``epochs``.
        n_train, n_val: rows.
        selection: with ``select: rollouts``, one dict per check: ``epoch`` (0: the untrained
            network), ``val_loss`` and the selector's result (``score``, ``chain_up_steps``, ...).
        best_score: the kept epoch's rollout score (``-inf`` without rollouts).
    """

    epochs: list[dict[str, float]] = field(default_factory=list)
    initial_val_loss: float = math.nan
    initial_val_mse: float = math.nan
    best_epoch: int = 0
    best_val_loss: float = math.inf
    stopped_early: bool = False
    n_train: int = 0
    n_val: int = 0
    selection: list[dict[str, float]] = field(default_factory=list)
    best_score: float = -math.inf

    def as_dict(self) -> dict[str, Any]:
        return {
            "epochs": self.epochs,
            "initial_val_loss": self.initial_val_loss,
            "initial_val_mse": self.initial_val_mse,
            "best_epoch": self.best_epoch,
            "best_val_loss": self.best_val_loss,
            "stopped_early": self.stopped_early,
            "n_train": self.n_train,
            "n_val": self.n_val,
            "selection": self.selection,
            "best_score": self.best_score,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BCHistory:
        return cls(**d)


# --------------------------------------------------------------------------------------------
# 1. The network: the policy of a PPO model
# --------------------------------------------------------------------------------------------


def _spaces_vec_env(observation_space: Any, action_space: Any):
    """A VecEnv that only carries the spaces (a PPO model needs one to be built; BC never steps it)."""
    import gymnasium
    from stable_baselines3.common.vec_env import DummyVecEnv

    class _Spaces(gymnasium.Env):
        def __init__(self) -> None:
            self.observation_space = observation_space
            self.action_space = action_space

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            raise RuntimeError("this env only carries spaces (behaviour cloning does not step an env)")

        def step(self, action):
            raise RuntimeError("this env only carries spaces (behaviour cloning does not step an env)")

    return DummyVecEnv([_Spaces])


def make_ppo_model(hyper: Any, seed: int, *, env: Any = None, observation_space: Any = None,
                   action_space: Any = None, tensorboard_log: str | None = None, device: str = "cpu"):
    """A ``stable_baselines3.PPO`` with the hyperparameters ``hyper``
    (:class:`agents.learn.ppo.PPOHyperparameters`), on ``env`` or, without one, on a spaces-only
    vec env of ``observation_space`` / ``action_space`` (for BC; :meth:`PPO.set_env` attaches a real
    one later)."""
    import warnings

    spaces_only = env is None
    if spaces_only:
        env = _spaces_vec_env(observation_space, action_space)
    with warnings.catch_warnings():
        if spaces_only:  # SB3's note that batch_size does not divide n_steps x 1 env: no rollout is ever made
            warnings.simplefilter("ignore", UserWarning)
        return build_ppo(env, hyper, seed, device=device, tensorboard_log=tensorboard_log)


def ppo_from_bc(bc_model: Any, hyper: Any, seed: int, env: Any, *, tensorboard_log: str | None = None):
    """A PPO model on ``env`` whose policy holds ``bc_model``'s weights (actor, critic, ``log_std``):
    the same network, so it acts exactly as the BC policy until its first update."""
    ppo = make_ppo_model(hyper, seed, env=env, tensorboard_log=tensorboard_log)
    ppo.policy.load_state_dict(bc_model.policy.state_dict())
    return ppo


def policy_mean(policy: Any, obs: Any) -> Any:
    """The Gaussian's mean ``(M, 3)`` of an SB3 ``ActorCriticPolicy`` for observations ``(M, D)`` (tensors)."""
    return policy.get_distribution(obs).distribution.mean


def bc_loss(policy: Any, obs: Any, actions: Any, kind: str = "mse") -> Any:
    """The BC loss (a scalar tensor) of a batch: ``mse`` on the mean, or ``nll`` of ``actions``."""
    if kind == "mse":
        return ((policy_mean(policy, obs) - actions) ** 2).mean()
    if kind == "nll":
        _, log_prob, _ = policy.evaluate_actions(obs, actions)
        return -log_prob.mean()
    raise ValueError(f"loss must be 'mse' or 'nll', got {kind!r}")


def _evaluate(policy: Any, obs: Any, act: Any, kind: str, batch: int = 8192) -> tuple[float, float]:
    """(loss, mse) over all rows, without gradients."""
    import torch

    if obs.shape[0] == 0:
        return math.nan, math.nan
    tot, tot_mse = 0.0, 0.0
    with torch.no_grad():
        for i in range(0, obs.shape[0], batch):
            o, a = obs[i : i + batch], act[i : i + batch]
            w = o.shape[0]
            tot += float(bc_loss(policy, o, a, kind).detach()) * w
            tot_mse += float(bc_loss(policy, o, a, "mse").detach()) * w
    return tot / obs.shape[0], tot_mse / obs.shape[0]


# --------------------------------------------------------------------------------------------
# 2. Training
# --------------------------------------------------------------------------------------------


def _train_epoch(policy: Any, opt: Any, obs: Any, act: Any, gen: Any, cfg: BCConfig) -> float:
    """One pass over the training rows ``obs (M, D)``, ``act (M, 3)`` (tensors) in minibatches of
    ``cfg.batch_size``, shuffled by ``gen``; the mean minibatch loss."""
    import torch

    policy.set_training_mode(True)
    perm = torch.randperm(obs.shape[0], generator=gen)
    losses = []
    for i in range(0, obs.shape[0], cfg.batch_size):
        idx = perm[i : i + cfg.batch_size]
        loss = bc_loss(policy, obs[idx], act[idx], cfg.loss)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    policy.set_training_mode(False)
    return float(np.mean(losses))


BC_RESUME_KEYS = ("epoch", "policy", "optimizer", "best", "history", "generator")
"""The keys of the resumable state :func:`train_bc` gives ``on_epoch`` and takes as ``resume``."""


def check_bc_resume(policy: Any, state: Any) -> dict[str, Any]:
    """``state`` if :func:`train_bc` can resume ``policy`` from it: a dict with every
    :data:`BC_RESUME_KEYS`, whose weights (``policy``, ``best``) fit the network, whose optimizer
    state has Adam's parameter groups and whose generator state and history are readable. Loads
    the weights into ``policy`` on the way (train_bc loads them again).

    Raises:
        ValueError: the first thing that does not fit (named).
    """
    import torch

    if not isinstance(state, dict):
        raise ValueError(f"a {type(state).__name__}, not a behaviour-cloning state")
    missing = [k for k in BC_RESUME_KEYS if k not in state]
    if missing:
        raise ValueError(f"a behaviour-cloning state lacks {missing}")
    policy.load_state_dict(state["best"])
    policy.load_state_dict(state["policy"])
    opt = state["optimizer"]
    if not (isinstance(opt, dict) and isinstance(opt.get("param_groups"), list) and isinstance(opt.get("state"), dict)):
        raise ValueError("its optimizer state is not an Adam state dict")
    torch.Generator().set_state(state["generator"])
    BCHistory.from_dict(state["history"])
    if int(state["epoch"]) < 0:
        raise ValueError(f"epoch {state['epoch']} < 0")
    return state


def train_bc(
    policy: Any,
    train: tuple[np.ndarray, np.ndarray],
    val: tuple[np.ndarray, np.ndarray] | None,
    cfg: BCConfig,
    *,
    seed: int = 0,
    progress: bool = False,
    resume: dict[str, Any] | None = None,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
    log: Callable[[str, float, int], None] | None = None,
    keep_initial: bool = True,
    select: Callable[[], dict[str, float]] | None = None,
) -> BCHistory:
    """Fit ``policy`` (an SB3 ``ActorCriticPolicy``, changed in place) to the expert's actions.

    Args:
        train, val: ``(obs (M, D) float32, actions (M, 3))`` rows; ``val`` None or empty: the
            training rows are used for early stopping.
        cfg: the settings. seed: the shuffling generator's seed.
        progress: a tqdm bar over epochs.
        resume: a state given to ``on_epoch`` before: training continues after its epoch.
        on_epoch: called after every epoch with the resumable state (``epoch``, ``policy``,
            ``optimizer``, ``best``, ``history``, ``generator``: state dicts and a dict).
        log: ``log(tag, value, epoch)`` for scalars (TensorBoard).
        keep_initial: the weights before the first update compete with the epochs' (True: an
            untrained network that no epoch beats is kept). DAgger's retraining passes False: its
            starting weights are the previous round's policy, whose rows did not include the new
            labels, so the best epoch of the retraining is kept even if it is worse on the
            validation rows than the policy it started from.
        select: with ``cfg.select == "rollouts"``, the rollout check: flies the policy as it is now
            and returns a dict with ``score`` (higher is better; see the module docstring). None:
            selection by the validation loss whatever ``cfg.select`` says.

    Returns:
        The history; ``policy`` holds the weights of the best epoch.
    """
    import torch

    rollouts = select is not None and cfg.select == "rollouts"
    dev = policy.device
    to = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32), device=dev)
    o_tr, a_tr = to(train[0]), to(train[1])
    has_val = val is not None and len(val[0]) > 0
    o_va, a_va = (to(val[0]), to(val[1])) if has_val else (o_tr, a_tr)
    if o_tr.shape[0] == 0:
        raise ValueError("behaviour cloning needs at least one training row")
    params = [p for n, p in policy.named_parameters() if cfg.loss == "nll" or n != "log_std"]
    opt = torch.optim.Adam(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(int(seed))
    if resume is not None:
        policy.load_state_dict(resume["policy"])
        opt.load_state_dict(resume["optimizer"])
        gen.set_state(resume["generator"])
        hist = BCHistory.from_dict(resume["history"])
        best_state, start = resume["best"], int(resume["epoch"])
    else:
        hist = BCHistory(n_train=int(o_tr.shape[0]), n_val=int(o_va.shape[0]) if has_val else 0)
        hist.initial_val_loss, hist.initial_val_mse = _evaluate(policy, o_va, a_va, cfg.loss)
        hist.best_val_loss = hist.initial_val_loss if keep_initial else math.inf
        if rollouts and keep_initial:
            check = {"epoch": 0, "val_loss": hist.initial_val_loss, **select()}
            hist.selection.append(check)
            hist.best_score = float(check["score"])
        best_state, start = copy.deepcopy(policy.state_dict()), 0
    t0 = time.perf_counter() - (hist.epochs[-1]["seconds"] if hist.epochs else 0.0)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.epochs, initial=start, unit="epoch", desc="BC", dynamic_ncols=True, mininterval=0.5)
    since_best = start - hist.best_epoch
    for epoch in range(start + 1, cfg.epochs + 1):
        if since_best >= cfg.patience:
            hist.stopped_early = True
            break
        train_loss = _train_epoch(policy, opt, o_tr, a_tr, gen, cfg)
        v_loss, v_mse = _evaluate(policy, o_va, a_va, cfg.loss)
        row = {"epoch": epoch, "train_loss": train_loss, "val_loss": v_loss, "val_mse": v_mse,
               "seconds": time.perf_counter() - t0}
        hist.epochs.append(row)
        improved = False
        if not rollouts:
            improved = v_loss < hist.best_val_loss - cfg.min_delta
            if improved:
                hist.best_val_loss = v_loss
        elif epoch % cfg.select_every == 0 or epoch == cfg.epochs:
            check = {"epoch": epoch, "val_loss": v_loss, **select()}
            hist.selection.append(check)
            row["select_score"] = float(check["score"])
            improved = (float(check["score"]), -v_loss) > (hist.best_score, -hist.best_val_loss)
            if improved:
                hist.best_score, hist.best_val_loss = float(check["score"]), v_loss
        if improved:
            hist.best_epoch = epoch
            best_state = copy.deepcopy(policy.state_dict())
            since_best = 0
        else:
            since_best += 1
        if log is not None:
            for k in ("train_loss", "val_loss", "val_mse", "select_score"):
                if k in row:
                    log(f"bc/{k}", row[k], epoch)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(train=f"{row['train_loss']:.4f}", val=f"{v_loss:.4f}", refresh=False)
        if on_epoch is not None:
            on_epoch({"epoch": epoch, "policy": policy.state_dict(), "optimizer": opt.state_dict(),
                      "best": best_state, "history": hist.as_dict(), "generator": gen.get_state()})
    if bar is not None:
        bar.close()
    policy.load_state_dict(best_state)
    return hist


def plot_bc_curves(history: BCHistory, path: str | Path, *, title: str = "behaviour cloning") -> Path:
    """Training and validation loss per epoch (log scale), the untrained loss and the kept epoch, as a PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ep = [r["epoch"] for r in history.epochs]
    if ep:
        ax.plot(ep, [r["train_loss"] for r in history.epochs], "-", label="training loss")
        ax.plot(ep, [r["val_loss"] for r in history.epochs], "-", label="validation loss" if history.n_val
                else "loss on the training rows (no validation scenarios)")
        if history.best_epoch:
            ax.axvline(history.best_epoch, color="0.5", ls=":", label=f"kept: epoch {history.best_epoch}")
    if math.isfinite(history.initial_val_loss):
        ax.axhline(history.initial_val_loss, color="r", ls="--", lw=1, label="untrained network")
    if ep and all(r["train_loss"] > 0 for r in history.epochs):
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    if history.selection:  # model selection by rollouts: the score of every check
        ax2 = ax.twinx()
        ax2.plot([c["epoch"] for c in history.selection], [c["score"] for c in history.selection], "o-", color="C2",
                 ms=3, label="rollouts on validation scenarios: chain-up steps")
        ax2.set_ylabel("chain-up steps (rollouts)")
        ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(p, lambda fh: fig.savefig(fh, format="png"))
