"""One source of defaults: the planner's and the PPO trainer's defaults ship as package
data; ``PlannerSettings()``, ``plan(scenario)`` and ``skyrelay plan`` resolve the same settings, and a
missing data file is an error, never a silent fallback."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import pytest
import yaml

import baselines.planner as planner
import baselines.planner.loop as planner_loop
import baselines.planner.settings as planner_settings
from baselines.planner import PlannerDefaultsError, PlannerSettings, load_planner_settings, shipped_defaults

ROOT = Path(__file__).resolve().parents[1]


class _Captured(Exception):
    """Raised by the stand-ins below to stop a run once the settings are known."""


def test_planner_settings_default_to_the_shipped_file():
    shipped = importlib.resources.files("baselines.data").joinpath("planner.yaml")
    data = yaml.safe_load(shipped.read_text(encoding="utf-8"))
    s = PlannerSettings()
    assert s.model_dump() == {**data, "adaptive": {**data["adaptive"]}}
    assert s == load_planner_settings(None) == load_planner_settings(ROOT / "configs" / "planner.yaml")
    # configs/planner.yaml is the shipped file itself, not a copy that could drift
    assert (ROOT / "configs" / "planner.yaml").resolve() == (ROOT / "baselines" / "data" / "planner.yaml").resolve()
    # a partial file or dict takes the rest from the shipped defaults, nested sections included
    part = PlannerSettings(rule="adaptive", adaptive={"margin_db": 0.5})
    assert part.rule == "adaptive" and part.time_limit_s == data["time_limit_s"]
    assert part.adaptive.margin_db == 0.5 and part.adaptive.neighbour_steps == data["adaptive"]["neighbour_steps"]


def test_missing_planner_defaults_fail_loudly(monkeypatch):
    monkeypatch.setattr(planner_settings, "DEFAULTS_FILE", "no_such_planner.yaml")
    with pytest.raises(PlannerDefaultsError, match="no_such_planner.yaml.*missing"):
        PlannerSettings()
    with pytest.raises(PlannerDefaultsError, match="missing"):
        load_planner_settings(None)
    with pytest.raises(PlannerDefaultsError, match="missing"):
        planner.settings_from_dict({"rule": "fixed"})
    with pytest.raises(PlannerDefaultsError, match="missing"):
        shipped_defaults()


def test_plan_and_the_command_resolve_the_same_settings(tmp_path, monkeypatch):
    from agents.cli import main
    from envs.scenario.model import default_scenario

    seen: dict[str, PlannerSettings] = {}
    real_setup = planner_loop.setup

    def setup(scenario, settings, *args):
        problem, _ = real_setup(scenario, settings, *args)
        seen["plan"] = problem.settings
        raise _Captured

    monkeypatch.setattr(planner_loop, "setup", setup)
    with pytest.raises(_Captured):
        planner.plan(default_scenario())

    def fake_plan(world, settings, **kwargs):
        seen["cli"] = settings
        raise planner.NoPlanError("captured", [])

    monkeypatch.setattr(planner, "plan", fake_plan)
    assert main(["plan", str(ROOT / "configs" / "paper.yaml"), "--out", str(tmp_path / "run")]) == 1
    assert seen["cli"] == seen["plan"] == PlannerSettings()
    assert seen["plan"].total_time_limit_s is not None  # the budget that keeps `plan(sc)` to minutes


def test_ppo_config_defaults_to_the_shipped_file(monkeypatch):
    learn = pytest.importorskip("agents.learn.config")
    from agents.learn.ppo import PPOHyperparameters

    shipped = importlib.resources.files("agents.data").joinpath("ppo.yaml")
    data = yaml.safe_load(shipped.read_text(encoding="utf-8"))
    cfg = learn.load_learn_config(None)
    assert cfg.algo == "ppo"
    assert cfg.model_dump(exclude={"source_dir"}) == learn.LearnConfig.model_validate(data).model_dump(exclude={"source_dir"})
    assert cfg.digest() == learn.load_learn_config(ROOT / "configs" / "ppo.yaml").digest()
    # the file spells out every PPO hyperparameter, at the class's own defaults (a field added to
    # one only fails here)
    assert set(data["ppo"]) == set(PPOHyperparameters.model_fields) and cfg.ppo == PPOHyperparameters()
    monkeypatch.setattr(learn, "DEFAULT_CONFIG_FILE", "no_such_ppo.yaml")
    with pytest.raises(learn.LearnConfigError, match="no_such_ppo.yaml.*missing"):
        learn.load_learn_config(None)


def test_shipped_data_is_declared_as_package_data():
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["package-data"]
    assert "*.yaml" in data["baselines.data"] and "*.yaml" in data["agents.data"]
    # the headline checkpoints ship too (skyrelay evaluate configs/heldout.yaml needs them)
    assert {"checkpoints/*/policy.zip", "checkpoints/*/policy.json"} <= set(data["agents.data"])
