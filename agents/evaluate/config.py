"""The held-out benchmark of ``skyrelay evaluate``: its configuration and the training-seed check.

A held-out suite config (``configs/heldout.yaml``; ``configs/heldout_tiny.yaml`` for the tests)
is validated into :class:`HeldoutConfig`::

    scenarios:                    # the scenario suite of agents.suites (as in a demonstrations config)
      sampled:
        - {name: k2_lothian, seeds: [1000, 1001], sampler: {n_uavs: 2, terrains: [N55W003_lothian]}}
      files:
        - {path: paper.yaml, name: paper}
    planner: {settings: planner.yaml, overrides: {}}     # the full-horizon planner (Algorithm 3)
    expert: {kind: receding_horizon, horizon_steps: 10, execute_steps: 5, planner: planner.yaml}
    methods:
      - {name: planner, kind: planner}                   # the reference
      - {name: receding, kind: receding}                 # the receding-horizon expert
      - {name: straight_line, kind: straight_line}       # baselines.heuristics
      - {name: hover, kind: hover}
      - {name: random, kind: random, seeds: [0, 1, 2]}   # seeded uniform actions
      - {name: bc, kind: policy, checkpoints: [runs/bc_s0, runs/bc_s1, runs/bc_s2]}   # one per training seed
    env: {link_mode: itm}
    stats: {confidence: 0.95, n_boot: 2000, seed: 0}
    trajectory_plots: 3           # traj_<scenario>.png for the first 3 scenarios
    chain_target: 0.9             # bars.png: the chain-up fraction of the planner's to reach (null: no line)
    plot_methods: null            # methods drawn beside the planner (null: the policies, else straight_line)
    training_configs: null        # the configs whose seeds must not be held out (null: DEFAULT_TRAINING_GLOBS)

Relative paths (scenario files, planner settings, checkpoints, training configs) are relative to
the config file's folder. Scenarios are listed and built by :mod:`agents.suites`
(:func:`agents.suites.suite_tasks`, :func:`agents.suites.build_scenario`), as the demonstrations'
are, so a held-out scenario is built exactly as a training scenario with the same block would be.

:func:`check_disjoint` compares the sampler seeds of the suite with every seed a training config
names (demonstration configs, the planner suite, and any config with ``seeds`` blocks or
references to such configs), and every held-out scenario with the scenarios each evaluated
checkpoint was trained on (the ``train_scenarios`` of its ``policy.json``, compared by the
scenario's SHA-256, :func:`scenario_sha256`); :class:`DisjointReport` lists what overlaps.
Scenario files shared with a training config are reported beside it, not counted as an overlap
of seeds (the file may be trained on with other overrides); a checkpoint trained on the very
scenario is an overlap.
"""

from __future__ import annotations

import glob
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from agents.suites import ScenarioSources, ScenarioTask, SeedRange, suite_tasks
from baselines.experts import ExpertConfig
from envs.core.fileio import load_spec, read_yaml, validate_spec
from envs.core.spec import SpecModel

__all__ = [
    "DEFAULT_TRAINING_GLOBS",
    "METHOD_KINDS",
    "DisjointReport",
    "EvalEnvSettings",
    "EvaluationError",
    "HeldoutConfig",
    "MethodKind",
    "MethodSpec",
    "PlannerRef",
    "StatsSettings",
    "TrainingSeeds",
    "check_disjoint",
    "checkpoint_overlaps",
    "scenario_sha256",
    "load_heldout_config",
    "training_config_dirs",
    "training_config_paths",
    "training_seeds",
]


class EvaluationError(ValueError):
    """Bad input to the evaluation (config, checkpoint, method selection); one line naming it."""


MethodKind = Literal["planner", "receding", "placement", "straight_line", "hover", "random", "policy"]
METHOD_KINDS: tuple[str, ...] = ("planner", "receding", "placement", "straight_line", "hover", "random", "policy")


class MethodSpec(SpecModel):
    """One method of the benchmark.

    Attributes:
        name: its name in the outputs (unique in the config).
        kind: ``planner`` (full-horizon Algorithm 3, cached), ``receding`` (the receding-horizon
            expert, cached), ``placement`` (the relay placement flight: fly to the placement the
            search of :func:`envs.mission.placement.relay_placement` found and hold it), ``straight_line``
            / ``hover`` (:mod:`baselines.heuristics`),
            ``random`` (seeded uniform actions), ``policy`` (learned, from checkpoints).
        checkpoint / checkpoints: ``policy`` only: one checkpoint folder, or one per training seed
            (each holds ``policy.zip`` and ``policy.json``).
        seeds: ``random`` only: the action seeds (one run each; default ``[0, 1, 2]``).
        deterministic: ``policy`` only: act with the policy's mean action (default) or sample.
        shield: ``policy``, ``placement``, ``straight_line``, ``hover`` and ``random`` only: pass the actions through
            the safety shield (:class:`envs.safety.ShieldedPolicy`, default settings); its cost is
            part of the compute per decision.
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", max_length=64)
    kind: MethodKind
    checkpoint: str | None = None
    checkpoints: list[str] | None = None
    seeds: list[int] | None = None
    deterministic: bool = True
    shield: bool = False

    @model_validator(mode="after")
    def _fields_of_kind(self) -> MethodSpec:
        if self.shield and self.kind in ("planner", "receding"):
            raise ValueError(f"method {self.name!r}: shield applies to policies, heuristics and random actions, "
                             f"not to a {self.kind} method (its plan is replayed as planned)")
        if self.kind == "policy":
            if (self.checkpoint is None) == (self.checkpoints is None):
                raise ValueError(f"method {self.name!r}: a policy needs exactly one of checkpoint or checkpoints")
            if self.checkpoints is not None and (not self.checkpoints or len(set(self.checkpoints)) != len(self.checkpoints)):
                raise ValueError(f"method {self.name!r}: checkpoints must be a non-empty list of distinct folders")
        elif self.checkpoint is not None or self.checkpoints is not None:
            raise ValueError(f"method {self.name!r}: only a policy method takes checkpoints")
        if self.seeds is not None:
            if self.kind != "random":
                raise ValueError(f"method {self.name!r}: only a random method takes seeds")
            if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
                raise ValueError(f"method {self.name!r}: seeds must be distinct integers >= 0")
        return self

    def checkpoint_list(self) -> list[str]:
        """The checkpoint folders (as written), one per training seed; empty for other kinds."""
        if self.checkpoints is not None:
            return list(self.checkpoints)
        return [self.checkpoint] if self.checkpoint is not None else []

    def seed_list(self) -> list[int]:
        """The seeds of a random method (default ``[0, 1, 2]``); ``[0]`` for the others."""
        if self.kind == "random":
            return list(self.seeds) if self.seeds is not None else [0, 1, 2]
        return [0]


class PlannerRef(SpecModel):
    """The full-horizon planner's settings: a settings YAML (None: the shipped defaults, what
    ``skyrelay plan`` uses) with some fields replaced."""

    settings: str | None = None
    overrides: dict[str, Any] = Field(default_factory=dict)

    def planner_settings(self, base_dir: str | Path) -> Any:
        """The :class:`baselines.planner.PlannerSettings` in force.

        Raises:
            baselines.planner.PlannerConfigError: unreadable file, unknown or invalid setting.
        """
        from baselines.planner import load_planner_settings

        path = None
        if self.settings is not None:
            path = Path(self.settings)
            if not path.is_absolute():
                path = Path(base_dir) / path
        return load_planner_settings(path).with_overrides(**self.overrides)


class StatsSettings(SpecModel):
    """The aggregates (:mod:`agents.evaluate.stats`): interval level, bootstrap replicates, seed."""

    confidence: float = Field(0.95, gt=0.0, lt=1.0)
    n_boot: int = Field(2000, ge=10, le=1_000_000)
    seed: int = Field(0, ge=0)


class EvalEnvSettings(SpecModel):
    """How the non-learned methods' environment judges links for its rewards (the scores carry
    ITM and proxy either way; learned policies get the env keywords of their ``policy.json``)."""

    link_mode: Literal["itm", "proxy"] = "itm"


class HeldoutConfig(SpecModel):
    """A validated held-out suite (see the module docstring).

    Attributes:
        source_dir: the config file's folder (relative paths are resolved against it).
    """

    scenarios: ScenarioSources
    planner: PlannerRef = PlannerRef()
    expert: ExpertConfig = ExpertConfig()
    methods: list[MethodSpec]
    env: EvalEnvSettings = EvalEnvSettings()
    stats: StatsSettings = StatsSettings()
    trajectory_plots: int = Field(3, ge=0, le=1000)
    chain_target: float | None = Field(0.9, gt=0.0, description="the chain-up steps, as a fraction of the "
                                       "planner's, a method should reach: a dashed line in bars.png (null: none)")
    plot_methods: list[str] | None = None
    training_configs: list[str] | None = None
    shared_scenarios: list[str] = []
    """Scenario keys (e.g. ``file-paper``) the suite shares with training on purpose: a checkpoint
    trained on one is evaluated there and its rows are marked, not refused."""
    source_dir: str = "."

    @field_validator("methods")
    @classmethod
    def _methods(cls, v: list[MethodSpec]) -> list[MethodSpec]:
        if not v:
            raise ValueError("methods: name at least one method")
        names = [m.name for m in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"methods: duplicate name(s) {dup}")
        return v

    @model_validator(mode="after")
    def _refs(self) -> HeldoutConfig:
        if self.expert.kind != "receding_horizon":
            raise ValueError("expert.kind: the receding method needs kind receding_horizon (the planner method is "
                             "the full-horizon one)")
        names = {m.name for m in self.methods}
        for n in self.plot_methods or []:
            if n not in names:
                raise ValueError(f"plot_methods: {n!r} is not a method of the config")
        return self

    def resolve(self, path: str) -> Path:
        """``path`` relative to the config's folder (absolute paths unchanged)."""
        p = Path(path)
        return p if p.is_absolute() else Path(self.source_dir) / p

    def tasks(self) -> list[ScenarioTask]:
        """Every scenario of the suite, in order (sampled blocks, then files), keyed as the
        demonstrations are (``<block>-<seed, 6 digits>``, ``file-<name>``).

        Raises:
            EvaluationError: duplicate keys, an unreadable scenario file.
        """
        return suite_tasks(self.scenarios, self.source_dir, error=EvaluationError)

    def sampled_seeds(self) -> set[int]:
        """Every sampler seed of the suite."""
        return {s for block in self.scenarios.sampled for s in block.seed_list()}

    def selected_methods(self, names: list[str] | None) -> list[MethodSpec]:
        """The methods named (in the config's order), or all of them for None.

        Raises:
            EvaluationError: an empty list, a name that is not a method of the config.
        """
        if names is None:
            return list(self.methods)
        known = [m.name for m in self.methods]
        if not names:
            raise EvaluationError(f"--methods names no method; known: {', '.join(known)}")
        bad = [n for n in names if n not in known]
        if bad:
            raise EvaluationError(f"--methods: unknown method(s) {', '.join(bad)}; known: {', '.join(known)}")
        return [m for m in self.methods if m.name in names]


def load_heldout_config(path: str | Path) -> HeldoutConfig:
    """Read and validate a held-out suite config.

    Raises:
        EvaluationError: unreadable or malformed YAML, unknown keys, invalid values (every bad
            field named), unreadable scenario files, invalid planner settings.
    """
    from baselines.planner import PlannerConfigError

    p = Path(path)
    cfg = load_spec(p, HeldoutConfig, what="held-out suite config", error=EvaluationError, one_line=True,
                    extra={"source_dir": str(p.resolve().parent)})
    try:
        cfg.planner.planner_settings(cfg.source_dir)
        cfg.expert.planner_settings(cfg.source_dir)
    except PlannerConfigError as exc:
        raise EvaluationError(f"{p}: planner settings: {exc}") from None
    keys = {t.key for t in cfg.tasks()}
    unknown = sorted(set(cfg.shared_scenarios) - keys)
    if unknown:
        raise EvaluationError(f"{p}: shared_scenarios names no scenario of the suite: {', '.join(unknown)} "
                              f"(keys: {', '.join(sorted(keys))})")
    return cfg


# --------------------------------------------------------------------------------------------
# Training seeds and the disjointness check
# --------------------------------------------------------------------------------------------

DEFAULT_TRAINING_GLOBS: tuple[str, ...] = (
    "demos*.yaml",
    "*train*.yaml",
    "bc*.yaml",
    "dagger*.yaml",
    "ppo*.yaml",
    "planner_suite*.yaml",
)
"""Config files (in the held-out config's folder) whose seeds the suite must not use: the
demonstration sets, every training config, and the planner benchmark suite."""


def _training_patterns(cfg: HeldoutConfig) -> list[str]:
    return list(cfg.training_configs) if cfg.training_configs is not None else list(DEFAULT_TRAINING_GLOBS)


def training_config_dirs(cfg: HeldoutConfig) -> list[Path]:
    """The folders :func:`training_config_paths` searches (the folders of its patterns, resolved)."""
    return sorted({cfg.resolve(pat).parent.resolve() for pat in _training_patterns(cfg)})


def training_config_paths(cfg: HeldoutConfig) -> list[Path]:
    """The training configs of ``cfg``: its ``training_configs`` (globs relative to its folder),
    else :data:`DEFAULT_TRAINING_GLOBS` in its folder; sorted, without duplicates."""
    out: set[Path] = set()
    for pat in _training_patterns(cfg):
        full = str(cfg.resolve(pat))
        hits = glob.glob(full)
        if not hits and not glob.has_magic(pat):
            raise EvaluationError(f"training_configs: {full} does not exist")
        out |= {Path(h).resolve() for h in hits}
    return sorted(out)


@dataclass
class TrainingSeeds:
    """What one training config names: sampler seeds and scenario files.

    Attributes:
        path: the config. seeds: sampler seeds, each with where it was found (a dotted key).
        files: scenario files (resolved) it trains on or refers to.
        notes: what could not be read (a referenced file missing, an unreadable file).
    """

    path: Path
    seeds: dict[int, str] = field(default_factory=dict)
    files: set[Path] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)


def _seed_values(v: Any) -> list[int] | None:
    """The seeds of a ``seeds`` value (a list of ints or ``{start, stop}``), None if it is neither."""
    if isinstance(v, list) and all(isinstance(s, int) and not isinstance(s, bool) for s in v):
        return list(v)
    if isinstance(v, dict) and set(v) <= {"start", "stop"} and "stop" in v:
        try:
            r = validate_spec(SeedRange, v, title="seeds")
        except ValueError:
            return None
        return list(range(r.start, r.stop))
    return None


def _find_file(p: Path, here: Path) -> Path | None:
    """``p`` resolved against ``here`` or, for a path written from the repository root (e.g. the
    planner suite's ``configs/paper.yaml``), against a parent of ``here``; None if none exists."""
    if p.is_absolute():
        return p.resolve() if p.is_file() else None
    for base in (here, *list(here.parents)[:2]):
        if (base / p).is_file():
            return (base / p).resolve()
    return None


def _walk(data: Any, where: str, here: Path, out: TrainingSeeds, seen: set[Path]) -> None:
    """Collect seeds and scenario files from plain config data (see :func:`training_seeds`)."""
    if isinstance(data, dict):
        if isinstance(data.get("cases"), list):  # the planner suite: {name, n_uavs, seed} / {name, scenario}
            for i, case in enumerate(data["cases"]):
                if isinstance(case, dict) and "n_uavs" in case and isinstance(case.get("seed"), int):
                    out.seeds.setdefault(case["seed"], f"{where}cases[{i}]")
        for key, value in data.items():
            sub = f"{where}{key}"
            if key == "seeds":
                seeds = _seed_values(value)
                if seeds is not None:
                    for s in seeds:
                        out.seeds.setdefault(s, sub)
                    continue
            if key == "train_scenarios" and isinstance(value, list):
                for i, item in enumerate(value):
                    if isinstance(item, int) and not isinstance(item, bool):
                        out.seeds.setdefault(item, f"{sub}[{i}]")
            _walk(value, sub + ".", here, out, seen)
    elif isinstance(data, list):
        for i, item in enumerate(data):
            _walk(item, f"{where.rstrip('.')}[{i}].", here, out, seen)
    elif isinstance(data, str) and data.endswith((".yaml", ".yml")):
        found = _find_file(Path(data), here)
        if found is None:
            out.notes.append(f"{where.rstrip('.')}: {data} not found")
            return
        p = found
        if p in seen:
            return
        seen.add(p)
        try:
            ref = read_yaml(p, what="config", error=ValueError)
        except ValueError as exc:
            out.notes.append(str(exc))
            return
        if isinstance(ref, dict) and {"uavs", "base", "target"} <= set(ref):
            out.files.add(p)  # a scenario file
        else:
            _walk(ref, f"{p.name}:", p.parent, out, seen)  # a config it builds on (e.g. a demonstrations config)


def training_seeds(path: str | Path) -> TrainingSeeds:
    """The sampler seeds and scenario files a training config names.

    Read generically, so that any training config format is covered: every ``seeds`` value (a
    list of ints or ``{start, stop}``, as in demonstration configs), integer ``train_scenarios``
    entries, the planner suite's sampled ``cases``, and every YAML file the config refers to:
    scenario files are listed, other configs (e.g. the demonstrations a BC config trains on) are
    read the same way. A training RNG ``seed`` (a single int) is not a scenario seed and is not
    collected.

    Raises:
        EvaluationError: the config cannot be read.
    """
    p = Path(path).resolve()
    data = read_yaml(p, what="training config", error=EvaluationError)
    out = TrainingSeeds(path=p)
    _walk(data, "", p.parent, out, {p})
    return out


def scenario_sha256(scenario: Any) -> str:
    """The SHA-256 (64 hex digits) of a scenario's YAML (:meth:`envs.scenario.model.Scenario.to_yaml`):
    what a demonstration shard and the ``train_scenarios`` of a ``policy.json`` store as
    ``scenario_sha256``."""
    return hashlib.sha256(scenario.to_yaml().encode("utf-8")).hexdigest()


def _trained_file_sha(path: str, checkpoint: Path) -> str | None:
    """The :func:`scenario_sha256` of a scenario file a checkpoint names in ``train_scenarios``
    (a path as the training run wrote it: absolute, or relative to the folder it ran in, looked
    for in the current folder and in the checkpoint's folder and its parents); None when not found
    or unreadable."""
    from envs.scenario.model import ScenarioError, load_scenario

    p = Path(path)
    bases = [Path.cwd(), checkpoint, *checkpoint.parents] if not p.is_absolute() else [Path("/")]
    for base in bases:
        f = base / p
        if f.is_file():
            try:
                return scenario_sha256(load_scenario(f))
            except (ScenarioError, ValueError, OSError):
                return None
    return None


def checkpoint_overlaps(scenarios: dict[str, Any], checkpoints: dict[Path, dict[str, Any]]
                        ) -> tuple[list[tuple[str, Path, str]], list[str]]:
    """The held-out scenarios each checkpoint was trained on.

    Args:
        scenarios: held-out scenario key -> its :class:`envs.scenario.model.Scenario` (or None
            when it could not be built; not compared).
        checkpoints: checkpoint folder -> its ``policy.json`` data.

    Returns:
        ``(overlaps, notes)``: ``(scenario key, checkpoint, what matched)`` for every held-out
        scenario whose SHA-256 is a ``scenario_sha256`` of the checkpoint's ``train_scenarios``
        (or of a scenario file an entry names by ``path``); notes for entries that could not be
        compared.
    """
    by_sha: dict[str, str] = {}
    for key, sc in scenarios.items():
        if sc is not None:
            by_sha.setdefault(scenario_sha256(sc), key)
    overlaps: list[tuple[str, Path, str]] = []
    notes: list[str] = []
    for ck, meta in checkpoints.items():
        entries = meta.get("train_scenarios") if isinstance(meta.get("train_scenarios"), list) else []
        found: dict[str, str] = {}
        for i, e in enumerate(entries):
            if not isinstance(e, dict):
                continue
            sha = e.get("scenario_sha256")
            if not isinstance(sha, str) and isinstance(e.get("path"), str):
                sha = _trained_file_sha(e["path"], ck)
                if sha is None:
                    notes.append(f"checkpoint {ck.name}: train_scenarios[{i}]: scenario file {e['path']} not found "
                                 f"or unreadable, not compared")
                    continue
            if isinstance(sha, str) and sha in by_sha:
                label = e.get("key") or e.get("path") or e.get("scenario_name") or "?"
                found.setdefault(by_sha[sha], f"sha256 {sha[:12]}, train_scenarios[{i}] {label}")
        overlaps += [(key, ck, why) for key, why in found.items()]
    return overlaps, notes


@dataclass
class DisjointReport:
    """The outcome of :func:`check_disjoint`.

    Attributes:
        heldout_seeds: the suite's sampler seeds. checked: the training configs read.
        overlaps: ``(training config, seed, where)`` for each held-out seed a training config names.
        shared_files: ``(training config, scenario file)`` held-out scenario files a training config
            also uses (reported, not an overlap of seeds).
        notes: what could not be read.
        searched: the folders the training configs were looked for in (empty: given by name).
        patterns: the patterns looked for there.
        seed_keys: held-out sampler seed -> the scenario keys drawn with it.
        checkpoints: the checkpoints compared (None: none were).
        checkpoint_overlaps: ``(scenario key, checkpoint, what matched)`` for each held-out scenario a
            checkpoint was trained on (:func:`checkpoint_overlaps`).
        allowed: the overlaps were allowed (``--allow-overlap``): evaluated, their rows marked.
    """

    heldout_seeds: set[int]
    checked: list[Path]
    overlaps: list[tuple[Path, int, str]]
    shared_files: list[tuple[Path, Path]]
    notes: list[str]
    searched: list[Path] = field(default_factory=list)
    patterns: list[str] = field(default_factory=list)
    seed_keys: dict[int, list[str]] = field(default_factory=dict)
    checkpoints: list[Path] | None = None
    checkpoint_overlaps: list[tuple[str, Path, str]] = field(default_factory=list)
    allowed: bool = False
    shared: tuple[str, ...] = ()
    """Scenario keys the held-out config declares shared with training (``shared_scenarios``):
    their checkpoint overlaps are marked, never refused."""

    @property
    def ok(self) -> bool:
        """No held-out sampler seed is a training seed, and no checkpoint was trained on a held-out
        scenario other than the declared shared ones."""
        return not self.overlaps and not [o for o in self.checkpoint_overlaps if o[0] not in self.shared]

    def marks(self) -> dict[tuple[str, str | None], list[str]]:
        """What to mark on the rows of learned methods: ``(scenario key, checkpoint path or None
        for every checkpoint)`` -> why."""
        out: dict[tuple[str, str | None], list[str]] = {}
        for path, seed, _ in self.overlaps:
            for key in self.seed_keys.get(seed, []):
                out.setdefault((key, None), []).append(f"seed {seed} in {path.name}")
        for key, ck, _ in self.checkpoint_overlaps:
            out.setdefault((key, str(ck)), []).append(f"trained on by {ck.name}")
        return out

    def refusal(self) -> str:
        """The one-line error of an overlap that is not allowed (naming the first one)."""
        if self.checkpoint_overlaps:
            key, ck, why = self.checkpoint_overlaps[0]
            first = f"held-out scenario {key} is one checkpoint {ck} was trained on ({why})"
        else:
            path, seed, where = self.overlaps[0]
            keys = ", ".join(self.seed_keys.get(seed, [])) or f"seed {seed}"
            first = f"held-out scenario {keys} uses sampler seed {seed}, which training config {path} names ({where})"
        n = len(self.overlaps) + len(self.checkpoint_overlaps)
        more = f" (and {n - 1} more overlap(s))" if n > 1 else ""
        return (f"{first}{more}: the suite is not held out; leave it out of the suite, or pass --allow-overlap to evaluate "
                f"anyway (those rows are marked in table.md)")

    def lines(self) -> list[str]:
        """The report in a few lines (what the CLI prints and ``table.md`` carries)."""
        lo, hi = (min(self.heldout_seeds), max(self.heldout_seeds)) if self.heldout_seeds else (None, None)
        names = ", ".join(p.name for p in self.checked) or "none"
        where = f" found in {', '.join(map(str, self.searched))}" if self.searched else ""
        allowed = " (allowed by --allow-overlap; their rows are marked)" if self.allowed else ""
        head = (f"held-out seeds ({len(self.heldout_seeds)}, {lo}..{hi}) against {len(self.checked)} training "
                f"config(s){where} ({names}): ")
        out = [head + ("disjoint" if not self.overlaps else f"{len(self.overlaps)} overlap(s){allowed}")]
        if self.searched and not self.checked:
            out.append(f"  note: no training config in {', '.join(map(str, self.searched))} matches "
                       f"{', '.join(self.patterns)}; name them with training_configs")
        for path, seed, where_ in self.overlaps[:20]:
            out.append(f"  overlap: seed {seed} is also in {path.name} ({where_})")
        for path, f in self.shared_files:
            out.append(f"  shared scenario file: {f.name} is also used by {path.name}")
        if self.checkpoints is not None:
            n_ov = len(self.checkpoint_overlaps)
            out.append(f"held-out scenarios against the train_scenarios of {len(self.checkpoints)} checkpoint(s): "
                       + ("disjoint" if not n_ov else f"{n_ov} overlap(s){allowed}"))
            for key, ck, why in self.checkpoint_overlaps[:20]:
                out.append(f"  overlap: scenario {key} was trained on by checkpoint {ck.name} ({why})")
        for n in self.notes:
            out.append(f"  note: {n}")
        return out


def check_disjoint(heldout: HeldoutConfig, training_configs: list[str | Path] | None = None, *,
                   scenarios: dict[str, Any] | None = None,
                   checkpoints: dict[Path, dict[str, Any]] | None = None) -> DisjointReport:
    """Compare the held-out suite's sampler seeds with every training config's, and its scenarios
    with every checkpoint's training scenarios.

    Args:
        heldout: the suite.
        training_configs: config files to check against; None: :func:`training_config_paths`.
        scenarios: held-out scenario key -> scenario (None: an unbuilt one), for ``checkpoints``.
        checkpoints: checkpoint folder -> its ``policy.json`` data (None: not compared).
    """
    if training_configs is not None:
        paths, searched, patterns = [Path(p).resolve() for p in training_configs], [], []
    else:
        paths, searched, patterns = training_config_paths(heldout), training_config_dirs(heldout), _training_patterns(heldout)
    mine = heldout.sampled_seeds()
    tasks = heldout.tasks()
    my_files = {Path(t.path).resolve() for t in tasks if t.path is not None}
    seed_keys: dict[int, list[str]] = {}
    for t in tasks:
        if t.source == "sampled":
            seed_keys.setdefault(t.seed, []).append(t.key)
    overlaps: list[tuple[Path, int, str]] = []
    shared: list[tuple[Path, Path]] = []
    notes: list[str] = []
    for p in paths:
        ts = training_seeds(p)
        overlaps += [(p, s, ts.seeds[s]) for s in sorted(mine & set(ts.seeds))]
        shared += [(p, f) for f in sorted(my_files & ts.files)]
        notes += [f"{p.name}: {n}" for n in ts.notes]
    ck_overlaps: list[tuple[str, Path, str]] = []
    if checkpoints is not None:
        ck_overlaps, ck_notes = checkpoint_overlaps(scenarios or {}, checkpoints)
        notes += ck_notes
    return DisjointReport(heldout_seeds=mine, checked=paths, overlaps=overlaps, shared_files=shared, notes=notes,
                          searched=searched, patterns=patterns, seed_keys=seed_keys,
                          checkpoints=None if checkpoints is None else list(checkpoints),
                          checkpoint_overlaps=ck_overlaps)
