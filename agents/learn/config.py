"""The typed config of ``skyrelay train CONFIG`` (:class:`LearnConfig`, ``configs/bc.yaml`` and
friends) and its loader: every key of a run in one validated object (what each stage reads is
described in :mod:`agents.learn.runner`). Without a CONFIG, ``skyrelay train`` runs the shipped
PPO config (package data ``agents/data/ppo.yaml``, linked as ``configs/ppo.yaml``)."""

from __future__ import annotations

import contextlib
import hashlib
import importlib.resources
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from agents.learn.bc import BCConfig
from agents.learn.dagger import DAggerConfig
from baselines.experts import ExpertConfig
from agents.learn.ppo import PPOHyperparameters
from envs.core.fileio import read_yaml, validate_spec
from envs.core.spec import SpecModel

__all__ = [
    "ALGOS",
    "DEFAULT_CONFIG_FILE",
    "DEFAULT_CONFIG_PACKAGE",
    "AnchorConfig",
    "DemosSource",
    "EvalSettings",
    "LearnConfig",
    "LearnConfigError",
    "RLSettings",
    "SEED_LIMIT",
    "load_learn_config",
    "parse_seed",
]

ALGOS = ("bc", "dagger", "ppo", "bc_ppo")
SEED_LIMIT = 2**32
"""A run's seed is below this (numpy's legacy seeding, which SB3 uses, takes 32-bit seeds)."""
DEFAULT_CONFIG_PACKAGE = "agents.data"
DEFAULT_CONFIG_FILE = "ppo.yaml"
"""The config ``skyrelay train`` runs without a CONFIG ships as package data, so an installed wheel
trains as a checkout does."""


class DemosSource(SpecModel):
    """Where the demonstrations come from: an existing dataset folder (``path``) or a
    demonstrations config generated into ``<output_dir>/demos`` (``config``). Relative paths are
    resolved against the train config's folder."""

    path: str | None = None
    config: str | None = None
    n_uavs: list[int] | None = Field(None, description="keep only these fleet sizes (None: all)")
    terrains: list[str] | None = Field(None, description="keep only the episodes on these terrains (None: all); "
                                                         "the unseen-terrain split trains on three of the four")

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
    seed: int = Field(0, ge=0, lt=SEED_LIMIT, description="the run's seed: numpy, torch and SB3 (0 <= seed < 2**32)")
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
        """``path`` as given when absolute, else relative to the config file's folder."""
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


def parse_seed(text: str) -> int:
    """A run's seed from the command line: an integer with ``0 <= seed < 2**32``.

    Raises:
        ValueError: anything else (the message names the value and the range).
    """
    try:
        seed = int(text, 10)
    except (TypeError, ValueError):
        seed = None
    if seed is None or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"the seed must be an integer with 0 <= seed < 2**32, got {text!r}")
    return seed


def load_learn_config(path: str | Path | None = None, **overrides: Any) -> LearnConfig:
    """Read and validate a train config (None: the shipped :data:`DEFAULT_CONFIG_FILE`);
    ``overrides`` (not None) replace top-level keys.

    Raises:
        LearnConfigError: unreadable, not YAML, not a mapping, or invalid (every failed field
            listed); the shipped default config missing from the installed package.
    """
    with contextlib.ExitStack() as stack:
        if path is None:
            res = importlib.resources.files(DEFAULT_CONFIG_PACKAGE).joinpath(DEFAULT_CONFIG_FILE)
            if not res.is_file():
                raise LearnConfigError(f"{DEFAULT_CONFIG_PACKAGE}/{DEFAULT_CONFIG_FILE}: default train config missing "
                                       "from the installed package (reinstall skyrelay)")
            path = stack.enter_context(importlib.resources.as_file(res))
        p = Path(path)
        data = read_yaml(p, what="train config", error=LearnConfigError)
        if isinstance(data, dict):
            data.update({k: v for k, v in overrides.items() if v is not None})
            data.setdefault("source_dir", str(p.parent))
        return validate_spec(LearnConfig, data, title=f"{p}: invalid train config", error=LearnConfigError,
                             root="(config)")
