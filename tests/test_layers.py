"""The import order of the layers (README, "What is where"): no module imports from a layer above
its own. Every import is checked, function-local and ``TYPE_CHECKING`` ones included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

LAYERS: tuple[tuple[str, ...], ...] = (
    ("envs.core", "envs.data"),
    ("envs.terrain",),
    ("envs.radio",),
    ("envs.scenario",),
    ("envs.mission",),
    ("envs.scenario.sampler",),
    ("envs.safety",),
    ("envs.rendering",),
    ("envs.observation",),
    ("envs.relay_env",),
    ("envs.wrappers",),
    ("baselines.milp",),
    ("baselines",),
    ("agents.suites", "agents.resumable", "agents.scaleout", "agents.data", "agents.warmup"),
    ("agents.demos",),
    ("agents.learn",),
    ("agents.evaluate",),
    ("agents.cli",),
)
"""Bottom to top; a module may import its own layer and those below it. ``baselines.experts`` (the
planner-backed experts) is in the ``baselines`` layer. Within ``agents``: the scenario suite and the
resumable run folder, then demonstrations, then training (it generates demonstrations), then the
held-out evaluation (it flies saved policies), then the command line."""


TOP_PACKAGES = {"envs": 0, "baselines": LAYERS.index(("baselines",)), "agents": LAYERS.index(("agents.suites", "agents.resumable", "agents.scaleout", "agents.data", "agents.warmup"))}
"""The top-level packages' own ``__init__`` (docstrings only) sit at the bottom of their tree."""


def layer_of(module: str) -> int | None:
    """Index in :data:`LAYERS` of a project module (the longest matching prefix), else None."""
    if module in TOP_PACKAGES:
        return TOP_PACKAGES[module]
    best: tuple[int, int] | None = None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if module == p or module.startswith(p + "."):
                if best is None or len(p) > best[1]:
                    best = (i, len(p))
    return None if best is None else best[0]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, me: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in ``path`` (module ``me``, default from the path);
    relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = me or module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if layer_of(f"{mod}.{a.name}") is not None]
    return out


def project_files() -> list[Path]:
    return sorted(p for pkg in ("envs", "baselines", "agents") for p in (ROOT / pkg).rglob("*.py"))


def test_layer_table_covers_every_module():
    missing = [module_name(p) for p in project_files() if layer_of(module_name(p)) is None]
    assert not missing, f"modules in no layer: {missing}"


@pytest.mark.parametrize("path", project_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_import_from_a_layer_above(path):
    mine = layer_of(module_name(path))
    bad = []
    for line, mod in imported_modules(path):
        theirs = layer_of(mod)
        if theirs is not None and theirs > mine:
            bad.append(f"line {line}: {mod} ({LAYERS[theirs][0]}) above {LAYERS[mine][0]}")
    assert not bad, "\n".join(bad)


def test_the_check_catches_an_upward_import(tmp_path):
    # a module of the terrain layer that imports the environment (in a function) is reported,
    # and a relative import inside baselines.milp resolves to baselines.milp
    fake = tmp_path / "probe.py"
    fake.write_text("def f():\n    from envs.relay_env import parallel_env\nfrom .model import build_model\n")
    mods = [m for _, m in imported_modules(fake, "envs.terrain.probe")]
    assert max(layer_of(m) for m in mods if layer_of(m) is not None) > layer_of("envs.terrain.probe")
    assert "baselines.milp.model" in [m for _, m in imported_modules(fake, "baselines.milp.probe")]


def test_the_agents_sub_layers_are_ordered(tmp_path):
    # demonstrations may not import training, training not the evaluation, nothing below the
    # command line imports it; the experts sit in baselines, below every agents layer
    order = ["agents.suites", "agents.demos.config", "agents.learn.policy_io", "agents.evaluate.methods",
             "agents.cli.train"]
    assert [layer_of(m) for m in order] == sorted({layer_of(m) for m in order})
    assert layer_of("baselines.experts") == layer_of("baselines.planner") < layer_of("agents.suites")
    fake = tmp_path / "probe.py"
    fake.write_text("from agents.learn.policy_io import PolicyAgent\nfrom agents.cli import main\n")
    mods = [layer_of(m) for _, m in imported_modules(fake, "agents.demos.probe")]
    assert max(m for m in mods if m is not None) > layer_of("agents.demos.probe")


TRAINING_ONLY = ("stable_baselines3", "torch", "supersuit")
"""Third-party packages that only the training code (``agents``) may import."""


@pytest.mark.parametrize("path", sorted((ROOT / "envs").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_environment_does_not_import_training_libraries(path):
    bad = [f"line {line}: {mod}" for line, mod in imported_modules(path) if mod.split(".")[0] in TRAINING_ONLY]
    assert not bad, "\n".join(bad)


def test_the_training_library_check_catches_an_import(tmp_path):
    fake = tmp_path / "probe.py"
    fake.write_text("def f():\n    from stable_baselines3.common.vec_env import VecEnv\n")
    assert any(m.split(".")[0] in TRAINING_ONLY for _, m in imported_modules(fake, "envs.probe"))
