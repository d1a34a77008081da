"""The configuration of ``skyrelay demos`` (``configs/demos.yaml``, ``configs/demos_tiny.yaml``).

A YAML file validated into :class:`DemosConfig`::

    scenarios:
      sampled:                      # seeded draws of envs.scenario.sampler.ScenarioSampler
        - name: mixed               # key prefix: episodes are keyed mixed-000000, mixed-000001, ...
          seeds: {start: 0, stop: 300}   # or a list: [0, 3, 7]
          template: paper.yaml      # scenario the draws copy everything else from (default: the paper's)
          overrides: {time: {horizon_s: 60.0}}   # deep-merged into the template before sampling
          sampler: {n_uavs: [2, 4], n_no_fly: [0, 3]}   # SamplerConfig fields (ranges as [lo, hi])
      files:                        # explicit scenario files
        - path: paper.yaml
          name: paper               # key (default: the file's stem)
          seed: 0                   # the environment's reset seed (default 0)
          overrides: {}             # deep-merged into the file's scenario
    expert: {kind: receding_horizon, horizon_steps: 10, execute_steps: 1, planner: planner.yaml,
             planner_overrides: {time_limit_s: 10}}
    env: {link_mode: itm}
    workers: 1                      # process pool size (--workers)
    backend: process                # or ray (--backend)
    ray: {address: null, max_retries: 3, num_cpus_per_task: null}

Relative paths (``template``, ``path``, ``expert.planner``) are relative to the config file's
folder. :meth:`DemosConfig.tasks` lists the scenarios as :class:`ScenarioTask` s (plain data: a
worker process or a Ray task builds the scenario from it with :func:`build_scenario`), and
:meth:`DemosConfig.digest` identifies what the dataset depends on (everything but the seed lists,
the workers and the backend), so that a rerun into the same folder can tell a different config.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from agents.experts import ExpertConfig
from envs.core.fileio import read_yaml, validation_message

__all__ = [
    "DemosConfigError",
    "SeedRange",
    "SampledScenarios",
    "ScenarioFile",
    "ScenarioSources",
    "EnvSettings",
    "RaySettings",
    "DemosConfig",
    "ScenarioTask",
    "load_demos_config",
    "build_scenario",
    "deep_merge",
]


class DemosConfigError(ValueError):
    """An invalid demonstrations config; the message names the file, the field and the reason."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SeedRange(_Model):
    """Seeds ``start, start + 1, ..., stop - 1``."""

    start: int = Field(0, ge=0)
    stop: int = Field(..., ge=1)

    @model_validator(mode="after")
    def _order(self) -> "SeedRange":
        if self.stop <= self.start:
            raise ValueError(f"seed range: stop ({self.stop}) must be above start ({self.start})")
        return self


class SampledScenarios(_Model):
    """A block of sampled scenarios (see the module docstring)."""

    name: str = Field("sampled", pattern=r"^[A-Za-z0-9_.]+$")
    seeds: list[int] | SeedRange
    template: str | None = None
    overrides: dict[str, Any] = Field(default_factory=dict)
    sampler: dict[str, Any] = Field(default_factory=dict)

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v: list[int] | SeedRange) -> list[int] | SeedRange:
        if isinstance(v, list):
            if not v:
                raise ValueError("seeds: the list is empty")
            if any(s < 0 for s in v) or len(set(v)) != len(v):
                raise ValueError("seeds: need distinct integers >= 0")
        return v

    @field_validator("sampler")
    @classmethod
    def _sampler(cls, v: dict[str, Any]) -> dict[str, Any]:
        sampler_config(v)  # raises ValueError naming the problem
        return v

    def seed_list(self) -> list[int]:
        if isinstance(self.seeds, SeedRange):
            return list(range(self.seeds.start, self.seeds.stop))
        return list(self.seeds)


class ScenarioFile(_Model):
    """An explicit scenario file."""

    path: str
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$")
    seed: int = Field(0, ge=0)
    overrides: dict[str, Any] = Field(default_factory=dict)


class ScenarioSources(_Model):
    sampled: list[SampledScenarios] = Field(default_factory=list)
    files: list[ScenarioFile] = Field(default_factory=list)

    @model_validator(mode="after")
    def _some(self) -> "ScenarioSources":
        if not self.sampled and not self.files:
            raise ValueError("scenarios: name at least one sampled block or scenario file")
        return self


class EnvSettings(_Model):
    """How the expert's plan is replayed: ``link_mode`` and ``obs_version`` (the observation layout
    stored, 2 by default; 1 for models trained on the old layout) of :class:`envs.relay_env.RelayEnv`."""

    link_mode: Literal["itm", "proxy"] = "itm"
    obs_version: Literal[1, 2] = 2


class RaySettings(_Model):
    """The Ray backend (``--backend ray``).

    Attributes:
        address: the cluster to join (``HOST:6379``, ``ray://HOST:10001`` or ``auto``), or
            ``local`` (a new local instance with ``workers`` CPUs); None: ``RAY_ADDRESS`` if set,
            else ``local``.
        max_retries: times Ray re-runs a task whose worker died.
        num_cpus_per_task: CPUs reserved per task; None: the planner's ``threads``.
    """

    address: str | None = None
    max_retries: int = Field(3, ge=0, le=100)
    num_cpus_per_task: float | None = Field(None, gt=0)


class DemosConfig(_Model):
    """A validated demonstrations config (see the module docstring).

    Attributes:
        source_dir: the config file's folder (relative paths are resolved against it).
    """

    scenarios: ScenarioSources
    expert: ExpertConfig = ExpertConfig()
    env: EnvSettings = EnvSettings()
    workers: int = Field(1, ge=1, le=1024)
    backend: Literal["process", "ray"] = "process"
    ray: RaySettings = RaySettings()
    source_dir: str = "."

    def resolve(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else Path(self.source_dir) / p

    def tasks(self) -> list["ScenarioTask"]:
        """Every scenario of the config, in order (sampled blocks, then files).

        Raises:
            DemosConfigError: two scenarios with the same key, an unreadable scenario file.
        """
        out: list[ScenarioTask] = []
        for block in self.scenarios.sampled:
            template = None
            if block.template is not None:
                template = self._scenario_data(block.template, {})
            for seed in block.seed_list():
                out.append(ScenarioTask(key=f"{block.name}-{seed:06d}", source="sampled", seed=seed,
                                        scenario=template, overrides=block.overrides, sampler=block.sampler))
        for f in self.scenarios.files:
            name = f.name or Path(f.path).stem
            out.append(ScenarioTask(key=f"file-{name}", source="file", seed=f.seed,
                                    scenario=self._scenario_data(f.path, f.overrides), overrides={}, sampler=None,
                                    path=str(self.resolve(f.path))))
        keys = [t.key for t in out]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise DemosConfigError(f"scenarios: duplicate episode key(s) {dup}; give the blocks or files distinct names")
        return out

    def _scenario_data(self, path: str, overrides: dict[str, Any]) -> dict[str, Any]:
        p = self.resolve(path)
        data = read_yaml(p, what="scenario file", error=DemosConfigError)
        if not isinstance(data, dict):
            raise DemosConfigError(f"{p}: a scenario file holds a mapping")
        data = deep_merge(data, overrides)
        data["_source_dir"] = str(p.parent.resolve())
        return data

    def digest(self) -> str:
        """sha256 of what the dataset depends on: scenario sources (file contents, templates,
        overrides, sampler ranges; not the seed lists), the expert with its resolved planner
        settings, the replay settings."""
        data = self.model_dump(mode="json", exclude={"workers", "backend", "ray", "source_dir"})
        for block in data["scenarios"]["sampled"]:
            block.pop("seeds")
            if block.get("template"):
                block["template"] = self._scenario_data(block["template"], {})
        for f in data["scenarios"]["files"]:
            f["content"] = self._scenario_data(f["path"], f["overrides"])
            f.pop("path")
        for item in data["scenarios"]["sampled"] + data["scenarios"]["files"]:
            for d in (item.get("template"), item.get("content")):
                if isinstance(d, dict):
                    d.pop("_source_dir", None)
        data["expert"]["planner_settings"] = self.expert.planner_settings(self.source_dir).model_dump(mode="json")
        if data["env"].get("obs_version") == 1:
            data["env"].pop("obs_version")  # the digest of a config from before obs_version existed: resumable
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class ScenarioTask:
    """One scenario to generate (plain, picklable data).

    Attributes:
        key: the episode's key (shard name, manifest key). source: ``sampled`` or ``file``.
        seed: the sampler seed (sampled) and the environment's reset seed.
        scenario: the scenario data of a file (overrides merged), or a sampled block's template
            data (None: the paper scenario); ``_source_dir`` holds its folder.
        overrides: deep-merged into the template before sampling (sampled only).
        sampler: :class:`envs.scenario.sampler.SamplerConfig` fields (sampled only).
        path: the scenario file (files only).
    """

    key: str
    source: Literal["sampled", "file"]
    seed: int
    scenario: dict[str, Any] | None
    overrides: dict[str, Any]
    sampler: dict[str, Any] | None
    path: str | None = None


def deep_merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``changes`` merged in (mappings recursively, anything else replaced)."""
    out = copy.deepcopy(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def sampler_config(fields: dict[str, Any]) -> Any:
    """:class:`envs.scenario.sampler.SamplerConfig` from YAML data (lists become tuples).

    Raises:
        ValueError: an unknown field or a value the sampler rejects.
    """
    from envs.scenario.sampler import SamplerConfig

    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    try:
        return SamplerConfig(**kw)
    except TypeError as exc:
        raise ValueError(f"sampler: {exc}") from None


def build_scenario(task: ScenarioTask) -> Any:
    """The :class:`envs.scenario.model.Scenario` of a task.

    Raises:
        envs.scenario.model.ScenarioError: an invalid scenario, or no valid draw for the seed.
    """
    from envs.scenario.model import default_scenario, scenario_from_dict
    from envs.scenario.sampler import ScenarioSampler

    def from_data(data: dict[str, Any]) -> Any:
        d = dict(data)
        src = d.pop("_source_dir", None)
        return scenario_from_dict(d, source_dir=src)

    if task.source == "file":
        assert task.scenario is not None
        return from_data(task.scenario)
    if task.scenario is not None:
        tpl_data = deep_merge(task.scenario, task.overrides)
    else:
        base = default_scenario()
        tpl_data = deep_merge(base.to_dict(), task.overrides)
        tpl_data["_source_dir"] = str(base.source_dir) if base.source_dir is not None else None
    template = from_data(tpl_data)
    return ScenarioSampler(sampler_config(task.sampler or {}), template=template).sample(task.seed)


def load_demos_config(path: str | Path) -> DemosConfig:
    """Read and validate a demonstrations config.

    Raises:
        DemosConfigError: unreadable or malformed YAML, unknown keys, invalid values (every bad
            field named), scenario files that cannot be read, invalid planner settings.
    """
    p = Path(path)
    data = read_yaml(p, what="demonstrations config", error=DemosConfigError)
    if not isinstance(data, dict):
        raise DemosConfigError(f"{p}: a demonstrations config holds a mapping")
    data = {**data, "source_dir": str(p.resolve().parent)}
    try:
        cfg = DemosConfig.model_validate(data)
    except ValidationError as exc:
        raise DemosConfigError(validation_message(exc, title=f"{p}: invalid demonstrations config")) from None
    from baselines.planner import PlannerConfigError

    try:
        cfg.expert.planner_settings(cfg.source_dir)
    except PlannerConfigError as exc:
        raise DemosConfigError(f"{p}: expert.planner: {exc}") from None
    cfg.tasks()  # scenario files readable, keys distinct
    return cfg
