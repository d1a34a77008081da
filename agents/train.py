"""``skyrelay train CONFIG``: learned relay policies (behaviour cloning, DAgger, PPO, PPO from BC),
one typed config per run, read top to bottom (CleanRL style).

::

    skyrelay train configs/bc.yaml        # algo: bc      demonstrations -> behaviour cloning
    skyrelay train configs/dagger.yaml    # algo: dagger  BC, then rounds of policy rollouts labelled by the expert
    skyrelay train configs/bc_ppo.yaml    # algo: bc_ppo  BC, then PPO from the BC weights, anchored to the demos
    skyrelay train configs/ppo_v2.yaml    # algo: ppo     PPO from scratch (this runner: v2 observation, checkpoints)
    skyrelay train --config configs/ppo.yaml   # the original PPO script (agents/train_ppo.py), unchanged

What a run does (:func:`train`), in stages, each checkpointed in ``<output_dir>/checkpoint/`` so that a
killed run continues where it stopped when the same command is run again (a different config in
the same folder is refused):

1. **Demonstrations** (bc, dagger, bc_ppo): an existing dataset (``demos.path``) or one generated
   from a demonstrations config into ``<output_dir>/demos`` (``demos.config``; ``skyrelay demos``
   itself, resumable). Split by scenario (:meth:`agents.demos_data.DemoDataset.split`); the
   training part's scenarios are the run's training scenarios.
2. **BC** (:mod:`agents.bc`): the policy of a PPO model fitted to the expert's actions; checkpoint
   every epoch.
3. **DAgger** (:mod:`agents.dagger`): rounds of rollouts of the current policy on the training
   scenarios, labelled by the receding-horizon expert within ``dagger.expert_budget`` calls,
   aggregated, retrained; checkpoint every round.
4. **PPO** (ppo, bc_ppo): SB3 PPO with shared parameters through :class:`agents.vec_env.RelayVecEnv`
   (one slot per UAV; env copy ``e`` flies training scenario ``e mod S``; the copies must share a
   fleet size, so the scenarios of the most common size are used). For bc_ppo the PPO model's
   policy starts as the BC weights (``load_state_dict``: the same network), and two switches keep it
   from forgetting the expert early (``rl.anchor``): a **value warm-up** (the actor frozen for the
   first ``vf_warmup_timesteps``, so that the critic learns the BC policy's values before the
   actor moves) and a **BC term** (after every PPO update, ``bc_steps`` minibatch steps on the
   demonstrations' MSE loss with weight ``bc_coef * bc_decay^u`` at update ``u``; the weight scales
   the step size of its own Adam, which a loss factor alone would not change). Both off:
   ``bc_coef: 0, vf_warmup_timesteps: 0``. Checkpoint every ``rl.checkpoint_every`` timesteps
   (the model, the reward normaliser's statistics, the episode log); a resumed run continues the
   same number of timesteps, but not bit for bit (the env copies start new episodes).
5. **Evaluation**: the final policy on the training scenarios (at most ``eval.max_train_scenarios``)
   and ``eval.scenarios``, one episode per seed, scored by :func:`envs.mission.evaluate.score`
   through :func:`baselines.heuristics.run_episode` (the evaluator of plans and heuristics), beside
   a seeded uniform-random policy on the same episodes.

Output folder: ``policy.zip`` + ``policy.json`` (:mod:`agents.policy_io`, what ``skyrelay evaluate``
loads), ``learning_curve.png`` (BC / DAgger: the loss curves; PPO: episode returns),
``bc_curves.png`` (when BC ran), ``report.json`` (every stage's numbers and timings, the
evaluation), ``config.yaml`` (the resolved config), ``tb/`` (TensorBoard, with ``tensorboard:
true``; needs the ``tensorboard`` package), ``checkpoint/``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError, model_validator

from agents.bc import BCConfig
from agents.dagger import DAggerConfig
from agents.experts import ExpertConfig
from agents.train_ppo import PPOHyperparameters
from envs.core.fileio import read_yaml, validation_message, write_atomic
from envs.core.spec import SpecModel

__all__ = [
    "ALGOS",
    "AnchorConfig",
    "DemosSource",
    "EvalSettings",
    "LearnConfig",
    "LearnConfigError",
    "RLSettings",
    "RandomPolicy",
    "add_arguments",
    "is_learn_config",
    "load_learn_config",
    "main",
    "run",
    "train",
]

ALGOS = ("bc", "dagger", "ppo", "bc_ppo")
CHECKPOINT = "checkpoint"


# --------------------------------------------------------------------------------------------
# 1. Config: one typed object
# --------------------------------------------------------------------------------------------


class DemosSource(SpecModel):
    """Where the demonstrations come from: an existing dataset folder (``path``) or a
    demonstrations config generated into ``<output_dir>/demos`` (``config``). Relative paths are
    resolved against the train config's folder."""

    path: str | None = None
    config: str | None = None
    n_uavs: list[int] | None = Field(None, description="keep only these fleet sizes (None: all)")

    @model_validator(mode="after")
    def _one(self) -> DemosSource:
        if (self.path is None) == (self.config is None):
            raise ValueError("give exactly one of demos.path (a dataset folder) and demos.config (a demos YAML)")
        return self


class AnchorConfig(SpecModel):
    """What keeps PPO started from BC near the expert early on (both 0: off)."""

    bc_coef: float = Field(1.0, ge=0, description="weight of the BC term at the first update (0: no BC term)")
    bc_decay: float = Field(0.9, gt=0, le=1, description="the weight's factor per PPO update")
    bc_steps: int = Field(8, ge=1, description="BC minibatch steps after every PPO update")
    bc_batch_size: int = Field(256, ge=1)
    vf_warmup_timesteps: int = Field(0, ge=0, description="SB3 timesteps with the actor frozen (value warm-up)")


class RLSettings(SpecModel):
    """The PPO stage (algo ppo and bc_ppo)."""

    total_timesteps: int = Field(100_000, ge=1, description="SB3 timesteps = env steps x n_p")
    n_envs: int = Field(4, ge=1, description="env copies; copy e flies training scenario e mod S")
    normalize_reward: bool = True
    anchor: AnchorConfig = Field(default_factory=AnchorConfig)
    scenarios: list[str] | None = Field(None, description="algo ppo: scenario YAMLs (None: the paper's); "
                                                          "bc_ppo: None = the demonstrations' training scenarios")
    checkpoint_every: int = Field(10_000, ge=1, description="SB3 timesteps between checkpoints")


class EvalSettings(SpecModel):
    """The final evaluation."""

    seeds: list[int] = Field(default_factory=lambda: [0])
    max_train_scenarios: int = Field(4, ge=0, description="training scenarios evaluated (the first ones)")
    scenarios: list[str] = Field(default_factory=list, description="more scenario YAMLs to evaluate on")
    random_baseline: bool = True


class LearnConfig(SpecModel):
    """Everything a ``skyrelay train CONFIG`` run needs (``configs/bc.yaml`` and friends)."""

    algo: Literal["bc", "dagger", "ppo", "bc_ppo"]
    seed: int = 0
    output_dir: str = "runs/learn"
    obs_version: Literal[1, 2] = 2
    terrain_lookahead_s: list[float] = Field(default_factory=lambda: [3.0, 9.0, 27.0])
    link_mode: Literal["itm", "proxy"] = Field("itm", description="the env's chain judge: DAgger, PPO, evaluation")
    demos: DemosSource | None = None
    expert: ExpertConfig | None = Field(None, description="DAgger's labeller; None: the demos config's expert")
    ppo: PPOHyperparameters = Field(default_factory=PPOHyperparameters)
    bc: BCConfig = Field(default_factory=BCConfig)
    dagger: DAggerConfig = Field(default_factory=DAggerConfig)
    rl: RLSettings = Field(default_factory=RLSettings)
    eval: EvalSettings = Field(default_factory=EvalSettings)
    tensorboard: bool = False
    torch_threads: int = Field(1, ge=1)
    progress: bool = True
    source_dir: str = Field(".", description="the config file's folder (set by the loader)")

    @model_validator(mode="after")
    def _needs_demos(self) -> LearnConfig:
        if self.algo in ("bc", "dagger", "bc_ppo") and self.demos is None:
            raise ValueError(f"algo {self.algo} needs demonstrations: set demos.path or demos.config")
        return self

    def resolve(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else Path(self.source_dir) / p

    def digest(self) -> str:
        """sha256 of what the run's results depend on (not the output folder, progress, threads)."""
        d = self.model_dump(mode="json", exclude={"output_dir", "progress", "torch_threads", "source_dir"})
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()

    def env_kwargs(self) -> dict[str, Any]:
        """The RelayEnv arguments of every env of the run (and of the saved policy)."""
        return {"obs_version": self.obs_version, "terrain_lookahead_s": tuple(self.terrain_lookahead_s),
                "link_mode": self.link_mode}


class LearnConfigError(ValueError):
    """A train config that cannot be read or validated, or a run folder that cannot take it."""


def is_learn_config(path: str | Path) -> bool:
    """Whether a YAML file is a ``skyrelay train CONFIG`` config (a mapping with an ``algo`` key)."""
    try:
        data = read_yaml(Path(path), what="train config", error=LearnConfigError)
    except LearnConfigError:
        return False
    return isinstance(data, dict) and "algo" in data


def load_learn_config(path: str | Path, **overrides: Any) -> LearnConfig:
    """Read and validate a train config; ``overrides`` (not None) replace top-level keys.

    Raises:
        LearnConfigError: unreadable, not YAML, not a mapping, or invalid (every failed field listed).
    """
    p = Path(path)
    data = read_yaml(p, what="train config", error=LearnConfigError)
    if not isinstance(data, dict):
        raise LearnConfigError(f"{p}: a train config must be a mapping, got {type(data).__name__}")
    data.update({k: v for k, v in overrides.items() if v is not None})
    data.setdefault("source_dir", str(p.parent))
    try:
        return LearnConfig.model_validate(data)
    except ValidationError as exc:
        raise LearnConfigError(validation_message(exc, title=f"{p}: invalid train config", root="(config)")) from None


# --------------------------------------------------------------------------------------------
# 2. Small helpers: files, TensorBoard, scenarios, a random policy
# --------------------------------------------------------------------------------------------


def _write_json(path: Path, data: Any) -> None:
    text = json.dumps(data, indent=1, allow_nan=True, default=float).encode("utf-8")
    write_atomic(path, lambda fh: fh.write(text))


def _torch_save(path: Path, obj: Any) -> None:
    import torch

    write_atomic(path, lambda fh: torch.save(obj, fh))


def _torch_load(path: Path) -> Any:
    import torch

    return torch.load(path, map_location="cpu", weights_only=False)


class _TB:
    """TensorBoard scalars (``torch.utils.tensorboard``), or nothing when off."""

    def __init__(self, logdir: Path | None) -> None:
        self.writer = None
        if logdir is not None:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(logdir))

    def __call__(self, tag: str, value: float, step: int) -> None:
        if self.writer is not None and value is not None and math.isfinite(value):
            self.writer.add_scalar(tag, value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _require_tensorboard() -> None:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise LearnConfigError("tensorboard: true needs the tensorboard package (pip install tensorboard); "
                               "or set tensorboard: false") from None


def _scenario_of(meta: dict[str, Any]) -> Any:
    """The scenario of a demonstrations shard (its full YAML is in the metadata)."""
    from envs.scenario.model import scenario_from_dict

    src = str(Path(meta["path"]).parent) if meta.get("path") else None
    return scenario_from_dict(yaml.safe_load(meta["scenario_yaml"]), source_dir=src)


def _scenario_id(meta: dict[str, Any]) -> dict[str, Any]:
    return {k: meta.get(k) for k in ("key", "scenario_name", "source", "seed", "scenario_sha256", "n_uavs", "terrain")}


class RandomPolicy:
    """Uniform random actions in [-1, 1], seeded at every :meth:`reset` (the evaluation's floor)."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, env: Any) -> None:
        self._rng = np.random.default_rng(self.seed)

    def act(self, observations: dict[str, np.ndarray], infos: Any = None) -> dict[str, np.ndarray]:
        return {a: self._rng.uniform(-1.0, 1.0, 3) for a in observations}


# --------------------------------------------------------------------------------------------
# 3. The run folder: config, stage state, resume
# --------------------------------------------------------------------------------------------


class _Run:
    """``<output_dir>``: the config digest and the finished stages in ``checkpoint/run.json``."""

    def __init__(self, cfg: LearnConfig) -> None:
        self.cfg = cfg
        self.out = Path(cfg.output_dir)
        self.ckpt = self.out / CHECKPOINT
        self.ckpt.mkdir(parents=True, exist_ok=True)
        state_path = self.ckpt / "run.json"
        digest = cfg.digest()
        if state_path.exists():
            self.state = json.loads(state_path.read_text())
            if self.state.get("digest") != digest:
                raise LearnConfigError(
                    f"{self.out} holds a run of another config (digest {str(self.state.get('digest'))[:12]}, this "
                    f"config {digest[:12]}); use another output_dir or delete {self.ckpt}")
            self.resumed = True
        else:
            self.state = {"digest": digest, "algo": cfg.algo, "done": {}}
            self.resumed = False
            self.save()
        cfg_text = yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode()
        write_atomic(self.out / "config.yaml", lambda fh: fh.write(cfg_text))

    def save(self) -> None:
        _write_json(self.ckpt / "run.json", self.state)

    def done(self, stage: str) -> dict[str, Any] | None:
        return self.state["done"].get(stage)

    def finish(self, stage: str, record: dict[str, Any]) -> None:
        self.state["done"][stage] = record
        self.save()


# --------------------------------------------------------------------------------------------
# 4. Stages
# --------------------------------------------------------------------------------------------


def _demonstrations(cfg: LearnConfig, run: _Run) -> tuple[Any, Any, dict[str, Any]]:
    """(train part, validation part, facts) of the run's demonstrations (generated if asked)."""
    from agents.demos_data import DemoDataset

    src = cfg.demos
    assert src is not None
    t0 = time.perf_counter()
    if src.config is not None:
        from agents.demos import generate
        from agents.demos_config import load_demos_config

        dcfg = load_demos_config(cfg.resolve(src.config))
        if dcfg.env.obs_version != cfg.obs_version:
            raise LearnConfigError(f"{src.config}: its env.obs_version is {dcfg.env.obs_version}, the run's "
                                   f"obs_version is {cfg.obs_version}")
        root = run.out / "demos"
        summary = generate(dcfg, root, progress=cfg.progress)
        gen = {"generated": summary.line()}
    else:
        root = cfg.resolve(src.path)
        gen = {}
    ds = DemoDataset.open(root)
    if src.n_uavs is not None:
        ds = ds.filter(n_uavs=src.n_uavs)
    if not len(ds):
        raise LearnConfigError(f"{root}: no successful demonstration episodes (after the n_uavs filter)")
    versions = {e.get("obs_version", 1) for e in ds.episodes}
    if versions != {cfg.obs_version}:
        raise LearnConfigError(f"{root}: episodes of observation layout(s) {sorted(versions)}, the run's obs_version "
                               f"is {cfg.obs_version}")
    train_ds, val_ds = ds.split(cfg.bc.val_fraction, cfg.bc.split_seed)
    facts = {"root": str(root), "episodes": len(ds), "train_episodes": len(train_ds), "val_episodes": len(val_ds),
             "seconds": time.perf_counter() - t0, **gen}
    return train_ds, val_ds, facts


def _preflight(cfg: LearnConfig) -> None:
    """Check every input before anything is written: the demonstrations source, the scenario files,
    TensorBoard. Raises the loaders' errors (one line each)."""
    from envs.scenario.model import load_scenario

    if cfg.tensorboard:
        _require_tensorboard()
    if cfg.demos is not None and cfg.demos.path is not None:
        from agents.demos_format import read_header

        read_header(cfg.resolve(cfg.demos.path))
    if cfg.demos is not None and cfg.demos.config is not None:
        from agents.demos_config import load_demos_config

        dcfg = load_demos_config(cfg.resolve(cfg.demos.config))
        if dcfg.env.obs_version != cfg.obs_version:
            raise LearnConfigError(f"{cfg.demos.config}: its env.obs_version is {dcfg.env.obs_version}, the run's "
                                   f"obs_version is {cfg.obs_version}")
    for f in [*(cfg.rl.scenarios or []), *cfg.eval.scenarios]:
        load_scenario(cfg.resolve(f), check_terrain=False)


def _rows(ds: Any) -> tuple[np.ndarray, np.ndarray]:
    if not len(ds):
        return np.zeros((0, 1), np.float32), np.zeros((0, 3))
    tr = ds.transitions()
    return tr.obs, tr.action


def _bc_stage(cfg: LearnConfig, run: _Run, model: Any, train_rows, val_rows, tb: _TB) -> dict[str, Any]:
    """Behaviour cloning of ``model.policy``, resumable per epoch."""
    from agents.bc import BCHistory, plot_bc_curves, train_bc

    final = run.ckpt / "bc_final.pt"
    rec = run.done("bc")
    if rec is not None and final.exists():
        model.policy.load_state_dict(_torch_load(final))
        return rec
    path = run.ckpt / "bc.pt"
    resume = _torch_load(path) if path.exists() else None
    t0 = time.perf_counter()
    hist: BCHistory = train_bc(model.policy, train_rows, val_rows, cfg.bc, seed=cfg.seed, progress=cfg.progress,
                               resume=resume, on_epoch=lambda st: _torch_save(path, st), log=tb)
    _torch_save(final, model.policy.state_dict())
    plot_bc_curves(hist, run.out / "bc_curves.png", title=f"behaviour cloning ({cfg.bc.loss}), seed {cfg.seed}")
    rec = {**hist.as_dict(), "resumed_from_epoch": int(resume["epoch"]) if resume else 0,
           "seconds": time.perf_counter() - t0}
    run.finish("bc", rec)
    return rec


def _dagger_stage(cfg: LearnConfig, run: _Run, model: Any, demo_rows, val_rows, scenarios: list[Any],
                  expert: Any, tb: _TB) -> dict[str, Any]:
    """DAgger rounds after BC, resumable per round."""
    from agents.bc import train_bc
    from agents.dagger import Aggregate, DAggerReport, dagger_round
    from agents.policy_io import PolicyAgent

    rec = run.done("dagger")
    final = run.ckpt / "dagger_final.pt"
    if rec is not None and final.exists():
        model.policy.load_state_dict(_torch_load(final))
        return rec
    path = run.ckpt / "dagger.pt"
    d = cfg.dagger
    if path.exists():
        st = _torch_load(path)
        model.policy.load_state_dict(st["policy"])
        agg = Aggregate(**st["aggregate"])
        report = DAggerReport.from_dict(st["report"])
        start = int(st["round"])
    else:
        agg = Aggregate.empty(demo_rows[0].shape[1])
        report = DAggerReport(budget=d.expert_budget)
        start = 0
    retrain = cfg.bc.model_copy(update={"epochs": d.retrain_epochs})
    t0 = time.perf_counter()
    for rnd in range(start + 1, d.rounds + 1):
        if report.left <= 0:
            break
        agent = PolicyAgent(model, deterministic=True)
        r = dagger_round(rnd, agent, scenarios, expert, d, agg, report, env_kwargs=cfg.env_kwargs(),
                         first_rollout=(rnd - 1) * d.rollouts_per_round, seed=cfg.seed + 1000,
                         progress=cfg.progress)
        rows = (np.concatenate([demo_rows[0], agg.obs]), np.concatenate([demo_rows[1], agg.action]))
        hist = train_bc(model.policy, rows, val_rows, retrain, seed=cfg.seed + rnd)
        r["val_loss"] = hist.best_val_loss
        r["train_rows"] = int(rows[0].shape[0])
        for k in ("calls", "rows", "mean_return", "mean_chain_up_steps", "val_loss"):
            tb(f"dagger/{k}", r[k], rnd)
        _torch_save(path, {"round": rnd, "policy": model.policy.state_dict(), "aggregate": agg.as_dict(),
                           "report": report.as_dict()})
    _torch_save(final, model.policy.state_dict())
    rec = {**report.summary(), "aggregated_rows": len(agg), "seconds": time.perf_counter() - t0}
    run.finish("dagger", rec)
    return rec


def _anchor_callback_class():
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
            import torch

            from agents.bc import bc_loss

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
            self.bc_losses.append({"timestep": int(self.model.num_timesteps), "weight": w,
                                   "bc_mse": float(np.mean(losses))})
            self.logger.record("anchor/bc_weight", w)
            self.logger.record("anchor/bc_mse", float(np.mean(losses)))

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            if self._frozen:
                self._freeze(False)

    return Anchor


def _checkpoint_callback_class():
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


def _demo_mse(policy: Any, rows) -> float | None:
    """MSE between the policy's mean action and the demonstrations' (how far it is from the expert)."""
    import torch

    from agents.bc import bc_loss

    if rows is None or len(rows[0]) == 0:
        return None
    with torch.no_grad():
        o = torch.as_tensor(rows[0], dtype=torch.float32)
        a = torch.as_tensor(rows[1], dtype=torch.float32)
        return float(bc_loss(policy, o, a, "mse"))


def _ppo_vec_env(cfg: LearnConfig, scenarios: list[Any]):
    """The shared-parameter vec env: copy ``e`` flies ``scenarios[e % S]`` (one fleet size)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.vec_env import RelayVecEnv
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


def _ppo_stage(cfg: LearnConfig, run: _Run, model: Any, scenarios: list[Any], demo_rows, tb_dir: Path | None,
               from_bc: bool) -> tuple[Any, dict[str, Any]]:
    """PPO (from scratch or from ``model``'s BC weights), checkpointed; returns the trained model."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.bc import make_ppo_model, ppo_from_bc
    from agents.train_ppo import _callback_class

    rl, h = cfg.rl, cfg.ppo
    rec = run.done("ppo")
    final = run.ckpt / "ppo_final.zip"
    if rec is not None and final.exists():
        return PPO.load(final, device="cpu"), rec
    n_agents = scenarios[0].n_uavs
    env = _ppo_vec_env(cfg, scenarios)
    slots = env.num_envs
    if h.batch_size > h.n_steps * slots:
        raise LearnConfigError(f"ppo.batch_size ({h.batch_size}) exceeds the rollout size n_steps x slots = "
                               f"{h.n_steps * slots}")
    ck_model, ck_norm, ck_state = run.ckpt / "ppo.zip", run.ckpt / "ppo_vecnormalize.pkl", run.ckpt / "ppo.json"
    resumed = ck_model.exists() and ck_state.exists()
    if resumed and rl.normalize_reward and ck_norm.exists():
        train_env = VecNormalize.load(str(ck_norm), env)
    elif rl.normalize_reward:
        train_env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=h.gamma)
    else:
        train_env = env
    tb_log = str(tb_dir) if tb_dir is not None else None
    if resumed:
        ppo = PPO.load(ck_model, env=train_env, device="cpu", tensorboard_log=tb_log)
        st = json.loads(ck_state.read_text())
    else:
        if from_bc:  # the same network: the BC weights, as they are
            ppo = ppo_from_bc(model, h, cfg.seed, train_env, tensorboard_log=tb_log)
        else:
            ppo = make_ppo_model(h, cfg.seed, env=train_env, tensorboard_log=tb_log)
        st = {"episodes": [], "bc_losses": [], "updates": 0}
    log = _callback_class()(n_agents, rl.total_timesteps, cfg.progress)
    log.episodes = list(st["episodes"])
    anchor = None
    callbacks = [log]
    if from_bc and (rl.anchor.bc_coef > 0 or rl.anchor.vf_warmup_timesteps > 0):
        anchor = _anchor_callback_class()(rl.anchor, demo_rows, h.learning_rate, cfg.seed, updates=st["updates"])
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
        _write_json(ck_state, {"timesteps": int(ppo.num_timesteps), "episodes": log.episodes,
                               "bc_losses": anchor.bc_losses if anchor else [],
                               "updates": anchor.updates if anchor else 0})

    callbacks.append(_checkpoint_callback_class()(rl.checkpoint_every, save_checkpoint))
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
        "demo_mse_before": _demo_mse(model.policy, demo_rows) if from_bc else None,
        "demo_mse_after": _demo_mse(ppo.policy, demo_rows),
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


def _evaluate(cfg: LearnConfig, agent: Any, scenarios: list[tuple[str, Any]]) -> dict[str, Any]:
    """The policy (and a random policy) on each scenario and seed, scored by the one evaluator."""
    from baselines.heuristics import run_episode
    from envs.relay_env import parallel_env

    def summary(s) -> dict[str, Any]:
        d = s.to_dict()
        keep = ("J_itm", "J_proxy", "steps_chain_up_itm", "steps_chain_up_proxy", "n_steps", "violation_counts",
                "penalty_total", "return_itm", "return_proxy", "terminated_at")
        return {k: d[k] for k in keep}

    rows = []
    t0 = time.perf_counter()
    for name, sc in scenarios:
        env = parallel_env(scenario=sc, **cfg.env_kwargs())
        for seed in cfg.eval.seeds:
            row = {"scenario": name, "n_uavs": sc.n_uavs, "seed": int(seed),
                   "policy": summary(run_episode(env, agent, seed=int(seed)).score)}
            if cfg.eval.random_baseline:
                row["random"] = summary(run_episode(env, RandomPolicy(int(seed)), seed=int(seed)).score)
            rows.append(row)
        env.close()

    def mean(who: str, key: str) -> float | None:
        vals = [r[who][key] for r in rows if who in r]
        return float(np.mean(vals)) if vals else None

    agg = {who: {k: mean(who, k) for k in ("J_itm", "steps_chain_up_itm", "return_itm")}
           for who in ("policy", "random") if any(who in r for r in rows)}
    return {"link_mode": cfg.link_mode, "seeds": list(cfg.eval.seeds), "rows": rows, "mean": agg,
            "seconds": time.perf_counter() - t0}


def _plot_curve(cfg: LearnConfig, report: dict[str, Any], path: Path) -> None:
    """``learning_curve.png``: PPO episode returns; else the DAgger rounds or the BC losses."""
    from matplotlib.figure import Figure

    from agents.train_ppo import plot_learning_curve

    if "ppo" in report:
        plot_learning_curve(report["ppo"]["episodes"], path,
                            title=f"{cfg.algo}: PPO episode returns ({cfg.link_mode}), seed {cfg.seed}")
        return
    fig = Figure(figsize=(7, 4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    bc = report["bc"]
    ep = [r["epoch"] for r in bc["epochs"]]
    ax.plot(ep, [r["train_loss"] for r in bc["epochs"]], label="BC training loss")
    ax.plot(ep, [r["val_loss"] for r in bc["epochs"]], label="BC validation loss")
    ax.axhline(bc["initial_val_loss"], color="r", ls="--", lw=1, label="untrained network")
    if "dagger" in report and report["dagger"]["rounds"]:
        x0 = ep[-1] if ep else 0
        rr = report["dagger"]["rounds"]
        ax.plot([x0 + k for k in range(1, len(rr) + 1)], [r["val_loss"] for r in rr], "o-",
                label="after each DAgger round (x: round after BC)")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"loss ({cfg.bc.loss})")
    ax.set_title(f"{cfg.algo}, seed {cfg.seed}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    write_atomic(path, lambda fh: fig.savefig(fh, format="png"))


# --------------------------------------------------------------------------------------------
# 5. The run
# --------------------------------------------------------------------------------------------


def train(cfg: LearnConfig) -> dict[str, Any]:
    """Run every stage of ``cfg.algo`` (resuming finished ones), save the policy, evaluate; the report."""
    import torch

    from agents.bc import make_ppo_model
    from agents.policy_io import PolicyAgent, save_policy
    from envs.relay_env import parallel_env
    from envs.scenario.model import default_scenario, load_scenario

    torch.set_num_threads(cfg.torch_threads)
    _preflight(cfg)
    run = _Run(cfg)
    tb_dir = run.out / "tb" if cfg.tensorboard else None
    tb = _TB(tb_dir)
    report: dict[str, Any] = {"algo": cfg.algo, "seed": cfg.seed, "resumed": run.resumed}
    t_start = time.perf_counter()
    try:
        # ---- demonstrations and training scenarios
        demo_rows = val_rows = None
        if cfg.demos is not None:
            train_ds, val_ds, report["demos"] = _demonstrations(cfg, run)
            demo_rows, val_rows = _rows(train_ds), _rows(val_ds)
            if not len(val_ds):
                val_rows = None
            metas = [train_ds.load(k).meta for k in train_ds.keys]
            scenarios = [_scenario_of(m) for m in metas]
            train_ids = [_scenario_id(m) for m in metas]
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
        if demo_rows is not None and demo_rows[0].shape[1] != obs_space.shape[0]:
            raise LearnConfigError(f"the demonstrations' observations have {demo_rows[0].shape[1]} values, the env's "
                                   f"{obs_space.shape[0]} (terrain_lookahead_s differs?)")
        # ---- stages
        if cfg.algo in ("bc", "dagger", "bc_ppo"):
            report["bc"] = _bc_stage(cfg, run, model, demo_rows, val_rows, tb)
        if cfg.algo == "dagger":
            from agents.experts import make_expert

            ecfg = cfg.expert
            base = cfg.source_dir
            if ecfg is None and cfg.demos is not None and cfg.demos.config is not None:
                from agents.demos_config import load_demos_config

                dcfg = load_demos_config(cfg.resolve(cfg.demos.config))
                ecfg, base = dcfg.expert, dcfg.source_dir
            if ecfg is None:
                ecfg = ExpertConfig()
            if ecfg.kind != "receding_horizon":
                raise LearnConfigError(f"DAgger labels with the receding-horizon expert; expert.kind is {ecfg.kind}")
            expert = make_expert(ecfg, base_dir=base)
            report["dagger"] = _dagger_stage(cfg, run, model, demo_rows, val_rows, scenarios, expert, tb)
        if cfg.algo in ("ppo", "bc_ppo"):
            sizes = Counter(sc.n_uavs for sc in scenarios)
            n_common = max(sizes, key=lambda n: (sizes[n], -n))
            ppo_sc = [sc for sc in scenarios if sc.n_uavs == n_common]
            if cfg.algo == "bc_ppo" and cfg.rl.scenarios:
                ppo_sc = [load_scenario(cfg.resolve(s)) for s in cfg.rl.scenarios]
            model, report["ppo"] = _ppo_stage(cfg, run, model, ppo_sc, demo_rows, tb_dir, from_bc=cfg.algo == "bc_ppo")
        # ---- the policy
        meta = {"algo": cfg.algo, "obs_version": cfg.obs_version,
                "env": {"terrain_lookahead_s": list(cfg.terrain_lookahead_s), "link_mode": cfg.link_mode},
                "config": cfg.model_dump(mode="json"), "train_scenarios": train_ids}
        save_policy(model, run.out, meta)
        # ---- evaluation
        ev_sc = [(sc.name, sc) for sc in scenarios[: cfg.eval.max_train_scenarios]]
        ev_sc += [(Path(s).stem, load_scenario(cfg.resolve(s))) for s in cfg.eval.scenarios]
        agent = PolicyAgent(model, meta)
        report["evaluation"] = _evaluate(cfg, agent, ev_sc)
        report["seconds"] = time.perf_counter() - t_start
        _plot_curve(cfg, report, run.out / "learning_curve.png")
        _write_json(run.out / "report.json", report)
        run.finish("evaluation", {"seconds": report["evaluation"]["seconds"]})
    finally:
        tb.close()
    return report


# --------------------------------------------------------------------------------------------
# 6. Command line
# --------------------------------------------------------------------------------------------


DESCRIPTION = "Train a relay policy: algo bc | dagger | ppo | bc_ppo (one YAML config per run)."


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``skyrelay train CONFIG``."""
    p.add_argument("config", help="train YAML with an algo key (configs/bc.yaml, dagger.yaml, bc_ppo.yaml)")
    p.add_argument("--output-dir", default=None, help="override output_dir")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    """``skyrelay train CONFIG``: exit 0 done, 2 bad input (one line on stderr)."""
    from agents.demos_config import DemosConfigError
    from agents.demos_format import DatasetError
    from agents.policy_io import PolicyFormatError
    from baselines.planner import PlannerConfigError
    from envs.scenario.model import ScenarioError

    try:
        cfg = load_learn_config(args.config, output_dir=args.output_dir, seed=args.seed,
                                progress=False if args.no_progress else None)
        report = train(cfg)
    except (LearnConfigError, DemosConfigError, DatasetError, ScenarioError, PlannerConfigError,
            PolicyFormatError) as exc:
        print(f"skyrelay train: error: {exc}", file=sys.stderr)
        return 2
    out = Path(cfg.output_dir)
    ev = report["evaluation"]["mean"]
    line = f"{cfg.algo}: policy in {out / 'policy.zip'}"
    with contextlib.suppress(KeyError, TypeError):
        line += (f"; evaluation ({cfg.link_mode}): chain up {ev['policy']['steps_chain_up_itm']:.1f} steps, "
                 f"J_itm {ev['policy']['J_itm']:.1f}")
        if "random" in ev:
            line += (f" (random: chain up {ev['random']['steps_chain_up_itm']:.1f}, "
                     f"J_itm {ev['random']['J_itm']:.1f})")
    print(line)
    print(f"wrote {out / 'report.json'}, {out / 'learning_curve.png'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.train CONFIG [options]``."""
    return run(add_arguments(argparse.ArgumentParser(prog="skyrelay train", description=DESCRIPTION)).parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
