"""The scenario suite of a config: which scenarios a demonstrations config
(:mod:`agents.demos.config`) records and a held-out suite (:mod:`agents.evaluate.config`) evaluates.

The ``scenarios`` block of both configs::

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

Relative paths (``template``, ``path``) are relative to the config file's folder.
:func:`suite_tasks` lists the scenarios as :class:`ScenarioTask` s (plain data: a worker process
or a Ray task builds the scenario from it with :func:`build_scenario`), so a held-out scenario is
built exactly as a training scenario with the same block would be.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from envs.core.fileio import read_yaml
from envs.core.spec import SpecModel

__all__ = [
    "SeedRange",
    "SampledScenarios",
    "ScenarioFile",
    "ScenarioSources",
    "ScenarioTask",
    "suite_tasks",
    "resolve",
    "scenario_data",
    "build_scenario",
    "deep_merge",
    "sampler_config",
]


class SeedRange(SpecModel):
    """Seeds ``start, start + 1, ..., stop - 1``."""

    start: int = Field(0, ge=0)
    stop: int = Field(..., ge=1)

    @model_validator(mode="after")
    def _order(self) -> "SeedRange":
        if self.stop <= self.start:
            raise ValueError(f"seed range: stop ({self.stop}) must be above start ({self.start})")
        return self


class SampledScenarios(SpecModel):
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


class ScenarioFile(SpecModel):
    """An explicit scenario file."""

    path: str
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$")
    seed: int = Field(0, ge=0)
    overrides: dict[str, Any] = Field(default_factory=dict)


class ScenarioSources(SpecModel):
    """The ``scenarios`` block: sampled blocks and explicit scenario files (at least one of either)."""

    sampled: list[SampledScenarios] = Field(default_factory=list)
    files: list[ScenarioFile] = Field(default_factory=list)

    @model_validator(mode="after")
    def _some(self) -> "ScenarioSources":
        if not self.sampled and not self.files:
            raise ValueError("scenarios: name at least one sampled block or scenario file")
        return self


def resolve(source_dir: str | Path, path: str) -> Path:
    """``path`` as given when absolute, else relative to ``source_dir``."""
    p = Path(path)
    return p if p.is_absolute() else Path(source_dir) / p


def scenario_data(path: str, overrides: dict[str, Any], source_dir: str | Path, *,
                  error: type[Exception] = ValueError) -> dict[str, Any]:
    """The data of the scenario file ``path`` (relative to ``source_dir``) with ``overrides``
    deep-merged in; ``_source_dir`` holds the file's folder.

    Raises:
        error: the file cannot be read, is not YAML or not a mapping.
    """
    p = resolve(source_dir, path)
    data = read_yaml(p, what="scenario file", error=error)
    if not isinstance(data, dict):
        raise error(f"{p}: a scenario file holds a mapping")
    data = deep_merge(data, overrides)
    data["_source_dir"] = str(p.parent.resolve())
    return data


def suite_tasks(scenarios: ScenarioSources, source_dir: str | Path, *,
                error: type[Exception] = ValueError) -> list["ScenarioTask"]:
    """Every scenario of ``scenarios``, in order (sampled blocks, then files), keyed
    ``<block>-<seed, 6 digits>`` and ``file-<name>``.

    Raises:
        error: two scenarios with the same key, an unreadable scenario file.
    """
    out: list[ScenarioTask] = []
    for block in scenarios.sampled:
        template = None
        if block.template is not None:
            template = scenario_data(block.template, {}, source_dir, error=error)
        for seed in block.seed_list():
            out.append(ScenarioTask(key=f"{block.name}-{seed:06d}", source="sampled", seed=seed,
                                    scenario=template, overrides=block.overrides, sampler=block.sampler))
    for f in scenarios.files:
        name = f.name or Path(f.path).stem
        out.append(ScenarioTask(key=f"file-{name}", source="file", seed=f.seed,
                                scenario=scenario_data(f.path, f.overrides, source_dir, error=error), overrides={},
                                sampler=None, path=str(resolve(source_dir, f.path))))
    keys = [t.key for t in out]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise error(f"scenarios: duplicate episode key(s) {dup}; give the blocks or files distinct names")
    return out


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
