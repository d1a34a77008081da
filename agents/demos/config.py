"""The configuration of ``skyrelay demos`` (``configs/demos.yaml``, ``configs/demos_tiny.yaml``).

A YAML file validated into :class:`DemosConfig`::

    scenarios: {...}                # the scenario suite: see agents.suites
    expert: {kind: receding_horizon, horizon_steps: 10, execute_steps: 1, planner: planner.yaml,
             planner_overrides: {time_limit_s: 10}}
    env: {link_mode: itm}
    workers: 1                      # process pool size (--workers)
    backend: process                # or ray (--backend)
    ray: {address: null, max_retries: 3, num_cpus_per_task: null}

The ``scenarios`` block is the scenario suite of :mod:`agents.suites`. Relative paths
(``template``, ``path``, ``expert.planner``) are relative to the config file's folder.
:meth:`DemosConfig.tasks` lists the scenarios as :class:`agents.suites.ScenarioTask` s, and
:meth:`DemosConfig.digest` identifies what the dataset depends on (everything but the seed lists,
the workers and the backend), so that a rerun into the same folder can tell a different config.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from agents.suites import ScenarioSources, ScenarioTask, resolve, scenario_data, suite_tasks
from baselines.experts import ExpertConfig
from baselines.planner.settings import neutral_overrides
from envs.core.fileio import load_spec
from envs.core.spec import SpecModel

__all__ = [
    "DemosConfigError",
    "EnvSettings",
    "RaySettings",
    "DemosConfig",
    "load_demos_config",
]


class DemosConfigError(ValueError):
    """An invalid demonstrations config; the message names the file, the field and the reason."""


class EnvSettings(SpecModel):
    """How the expert's plan is replayed: ``link_mode`` and ``obs_version`` (the observation layout
    stored, 2 by default; 1 for models trained on layout 1) of :class:`envs.relay_env.RelayEnv`."""

    link_mode: Literal["itm", "proxy"] = "itm"
    obs_version: Literal[1, 2] = 2


class RaySettings(SpecModel):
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


class DemosConfig(SpecModel):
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

    def with_overrides(self, **overrides: Any) -> "DemosConfig":
        """This config with the given fields replaced (None: kept), validated by the same rules as
        the file (``workers=100000`` is refused as in the YAML).

        Raises:
            DemosConfigError: an invalid value, naming the field (as the command line's ``--FIELD``).
        """
        given = {k: v for k, v in overrides.items() if v is not None}
        if not given:
            return self
        unknown = sorted(set(given) - set(type(self).model_fields))
        if unknown:
            raise DemosConfigError(f"no such demonstrations config field: {', '.join(unknown)}")
        data = {**{k: getattr(self, k) for k in type(self).model_fields}, **given}
        try:
            return type(self).model_validate(data)
        except ValueError as exc:  # pydantic's ValidationError
            errors = getattr(exc, "errors", lambda: [])()
            why = "; ".join(_override_problem(e, given) for e in errors) or str(exc)
            raise DemosConfigError(f"invalid option: {why}") from None

    def resolve(self, path: str) -> Path:
        """``path`` as given when absolute, else relative to the config file's folder."""
        return resolve(self.source_dir, path)

    def tasks(self) -> list[ScenarioTask]:
        """Every scenario of the config, in order (sampled blocks, then files;
        :func:`agents.suites.suite_tasks`).

        Raises:
            DemosConfigError: two scenarios with the same key, an unreadable scenario file.
        """
        return suite_tasks(self.scenarios, self.source_dir, error=DemosConfigError)

    def _scenario_data(self, path: str, overrides: dict[str, Any]) -> dict[str, Any]:
        return scenario_data(path, overrides, self.source_dir, error=DemosConfigError)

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
        data["expert"]["planner_settings"] = self.expert.planner_settings(self.source_dir).identity()
        data["expert"]["planner_overrides"] = neutral_overrides(data["expert"]["planner_overrides"])
        if data["env"].get("obs_version") == 1:
            data["env"].pop("obs_version")  # obs_version 1 is not in the digest: a dataset recorded without the key resumes
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _override_problem(err: dict[str, Any], given: dict[str, Any]) -> str:
    """One pydantic error of :meth:`DemosConfig.with_overrides` as ``--field VALUE: reason``."""
    msg = str(err.get("msg", "")).removeprefix("Value error, ")
    loc = [str(p) for p in err.get("loc", ())]
    if not loc:  # a model-level check (strict types) names the field in its message: "workers: ..."
        return "; ".join(f"--{part.strip()}" for part in msg.split("; "))
    return f"--{'.'.join(loc)} {given.get(loc[0])!r}: {msg}"


def load_demos_config(path: str | Path) -> DemosConfig:
    """Read and validate a demonstrations config.

    Raises:
        DemosConfigError: unreadable or malformed YAML, unknown keys, invalid values (every bad
            field named), scenario files that cannot be read, invalid planner settings.
    """
    from baselines.planner import PlannerConfigError

    p = Path(path)
    cfg = load_spec(p, DemosConfig, what="demonstrations config", error=DemosConfigError,
                    extra={"source_dir": str(p.resolve().parent)})
    try:
        cfg.expert.planner_settings(cfg.source_dir)
    except PlannerConfigError as exc:
        raise DemosConfigError(f"{p}: expert.planner: {exc}") from None
    cfg.tasks()  # scenario files readable, keys distinct
    return cfg
