"""Expert demonstrations: run the expert on every scenario of a config, replay its plan in the
environment, write one shard per episode and a manifest (``skyrelay demos``).

Per scenario (:func:`record_episode`, a pure function of a :class:`~agents.suites.ScenarioTask`
and a :class:`GenerationSpec`, so it runs the same in this process, a pool worker or a Ray task):
build the scenario and its :class:`~envs.mission.world.World`, :func:`baselines.experts.rollout` the
expert, replay the rollout's actions in :class:`envs.relay_env.RelayEnv` (the chain judged by
``env.link_mode``, ITM by default, the proxy radii those the expert planned each step with), and
collect per agent and step the observation, action, reward, termination, truncation, the infos
needed to score, the global state, and per episode the scenario YAML, seed, expert status, J and
its terms, the plan and the timings (columns in ``docs/dataset.md``). The replay must reproduce
the rollout's positions (to 1e-6 m), else the episode fails at stage ``replay``.

:func:`generate` is the driver: it checks every input before it creates anything (the overrides,
the extras, the folder: empty, or a dataset of this config, :func:`check_folder`), lists the
config's scenarios, skips those the manifest already records (``ok`` with a shard that passes
verification, :func:`shard_problem`; ``failed`` unless ``retry_failed``), hands the rest to a
backend in round-robin order over the config's blocks (:func:`interleave_blocks`) and writes each result as it arrives, the shard first (atomic rename), then its manifest line, so that a run
killed at any point (SIGKILL included) is resumed by running it again with the same arguments.
Backends: ``process`` (``workers = 1``: in this process; more: a ``spawn`` process pool; a pool
broken by a dying worker is rebuilt and its unfinished tasks resubmitted up to ``max_retries``
times) and ``ray`` (:mod:`agents.demos.ray_backend`). Results are written by this driver only, under an
exclusive lock on the folder.

Determinism: the same config and seeds give the same shards (every array and all metadata but the
``timings``; equal :meth:`~agents.demos.format.EpisodeData.digest` s) and the same manifest lines,
on any backend and worker count, *provided every MILP solve ends by its gap* (``optimal``). A solve
that stops at its time limit (``time_limit_hit`` in the expert status), or a planner stopped by
``total_time_limit_s``, returns whatever the solver had at that moment, which depends on the load
of the machine: those episodes can differ between runs (recorded per label and episode).
"""

from __future__ import annotations

import hashlib
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from agents.demos.config import DemosConfig, DemosConfigError
from agents.demos.format import (
    DATASET_MANIFEST,
    EPISODES,
    FORMAT,
    FORMAT_VERSION,
    HEADER,
    DatasetError,
    EpisodeData,
    append_manifest,
    canonical_json,
    check_entry,
    entry_fields,
    obs_version_of,
    read_header,
    read_manifest,
    read_shard,
    read_shard_meta,
    repair_manifest,
    write_header,
    write_shard,
)
from agents.resumable import LOCK_FILE, ResumableFolder
from agents.scaleout import Lost, pool_map
from agents.suites import ScenarioTask, build_scenario
from baselines.experts import ExpertConfig, ExpertRollout, make_expert
from baselines.planner import PlannerSettings

__all__ = [
    "GenerationSpec",
    "TaskResult",
    "GenerationSummary",
    "ReplayError",
    "record_episode",
    "run_task",
    "generate",
    "check_folder",
    "shard_problem",
    "failed_entry",
    "COST_TERMS",
    "REPLAY_TOL_M",
]

COST_TERMS = ("drag", "acceleration", "gravity", "chain", "total")
"""Column order of the ``costs`` array."""
REPLAY_TOL_M = 1e-6
"""Largest allowed difference between replayed and planned positions, metres."""


class ReplayError(RuntimeError):
    """The environment did not reproduce the expert's plan."""


@dataclass(frozen=True)
class GenerationSpec:
    """What every episode of a generation shares (picklable).

    Attributes:
        expert: the expert's config. planner: its planner settings, resolved (files read).
        link_mode: how the replay judges the chain (``itm`` or ``proxy``).
        obs_version: the observation layout recorded (:class:`envs.relay_env.RelayEnv`).
        config_digest: :meth:`DemosConfig.digest` of the config, recorded in every shard and
            manifest line (empty: not recorded), so that episodes tell which config made them.
    """

    expert: ExpertConfig
    planner: PlannerSettings
    link_mode: str = "itm"
    obs_version: int = 2
    config_digest: str = ""

    @classmethod
    def of(cls, config: DemosConfig) -> "GenerationSpec":
        return cls(config.expert, config.expert.planner_settings(config.source_dir), config.env.link_mode,
                   config.env.obs_version, config.digest())


@dataclass(eq=False)
class TaskResult:
    """The outcome of one task: a manifest entry and, when ``entry["status"] == "ok"``, the episode."""

    key: str
    entry: dict[str, Any]
    data: EpisodeData | None = None


def _terrain_name(sc: Any) -> str:
    dem = sc.terrain.dem
    if isinstance(dem, str) and dem.startswith("embedded:"):
        return dem.split(":", 1)[1]
    first = dem if isinstance(dem, str) else dem[0]
    return Path(first).stem


def _stack_infos(infos: list[dict[str, Any]], kinds: tuple[str, ...], link_mode: str) -> dict[str, np.ndarray]:
    """The per-step info columns (``infos[0]`` is the reset's): state-like ones ``(T+1, ...)``,
    step-like ones ``(T, ...)``."""
    state_keys = ("positions_m", "margin_db", "loss_db", "hop_up_itm", "hop_up_proxy", "chain_up_itm",
                  "chain_up_proxy", "proxy_norm_m", "r_con_m", "itm_warnings", "clearance_m")
    out: dict[str, np.ndarray] = {k: np.stack([np.asarray(i[k]) for i in infos]) for k in state_keys}
    out["violations"] = np.stack([np.stack([np.asarray(i["violations"][k], dtype=bool) for k in kinds], axis=-1)
                                  for i in infos])
    steps = infos[1:]
    for k in ("velocities_mps", "commanded_mps", "projected"):
        out[k] = np.stack([np.asarray(i[k]) for i in steps])
    out["costs"] = np.array([[float(i["costs"][k]) for k in COST_TERMS] for i in steps], dtype=np.float64)
    out["penalty_total"] = np.array([float(i["penalty_total"]) for i in steps], dtype=np.float64)
    out["chain_up_itm"] = out["chain_up_itm"].astype(bool)
    out["chain_up_proxy"] = out["chain_up_proxy"].astype(bool)
    return out


def _replay(world: Any, ro: ExpertRollout, seed: int, link_mode: str,
            obs_version: int = 2) -> tuple[dict[str, np.ndarray], Any]:
    """Replay the rollout's actions in the environment; the episode's columns and the env."""
    from envs.mission.rules import VIOLATIONS
    from envs.relay_env import RelayEnv

    env = RelayEnv(world, link_mode=link_mode, r_con_m=ro.r_con_m, obs_version=obs_version)
    agents = list(env.possible_agents)
    obs, infos = env.reset(seed=seed)
    o, s, inf = [np.stack([obs[a] for a in agents])], [env.state()], [infos[agents[0]]]
    act, rew, term, trunc = [], [], [], []
    for a in ro.actions:
        if not env.agents:
            break
        actions = {name: a[k].copy() for k, name in enumerate(agents)}
        obs, r, te, tr, infos = env.step(actions)
        o.append(np.stack([obs[x] for x in agents]))
        s.append(env.state())
        inf.append(infos[agents[0]])
        act.append(a.copy())
        rew.append([float(r[x]) for x in agents])
        term.append([bool(te[x]) for x in agents])
        trunc.append([bool(tr[x]) for x in agents])
    cols = {
        "obs": np.stack(o).astype(np.float32),
        "state": np.stack(s).astype(np.float32),
        "action": np.stack(act).astype(np.float64),
        "reward": np.array(rew, dtype=np.float64),
        "terminated": np.array(term, dtype=bool),
        "truncated": np.array(trunc, dtype=bool),
        **_stack_infos(inf, VIOLATIONS, link_mode),
    }
    t = cols["action"].shape[0]
    err = float(np.max(np.abs(cols["positions_m"] - ro.positions_m[: t + 1])))
    if not err <= REPLAY_TOL_M:
        raise ReplayError(f"the replay left the expert's plan by {err:.3g} m (tolerance {REPLAY_TOL_M:g} m)")
    return cols, env


def _plain(x: Any) -> Any:
    """JSON-ready copy (numpy scalars and arrays to Python)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return x


def _score_facts(sc: Any) -> dict[str, Any]:
    return {
        "J_itm": sc.J_itm,
        "J_proxy": sc.J_proxy,
        "costs_itm": sc.costs_itm.as_dict(),
        "costs_proxy": sc.costs_proxy.as_dict(),
        "penalty_total": sc.penalty_total,
        "penalties": sc.penalties,
        "steps_chain_up_itm": sc.steps_chain_up_itm,
        "steps_chain_up_proxy": sc.steps_chain_up_proxy,
        "violation_counts": sc.violation_counts,
        "min_clearance_m": sc.min_clearance_m,
        "terminated_at": sc.terminated_at,
    }


def _plan_arrays(ro: ExpertRollout) -> dict[str, np.ndarray]:
    """The expert's trajectory and one row per label (``plan_*``, ``label_*`` columns)."""
    labels = ro.labels

    def col(name: str, dtype: Any) -> np.ndarray:
        return np.array([getattr(r, name) for r in labels], dtype=dtype)

    return {
        "plan_positions_m": ro.positions_m,
        "plan_velocities_mps": ro.velocities_mps,
        "plan_actions": ro.actions,
        "plan_r_con_m": ro.r_con_m,
        "plan_b_con": ro.b_con,
        "plan_b_chain": ro.b_chain,
        "plan_hop_up_itm": ro.hop_up_itm,
        "plan_margin_db": ro.margin_db,
        "label_step": col("step", np.int64),
        "label_n_steps": col("n_steps", np.int64),
        "label_window_steps": col("window_steps", np.int64),
        "label_iterations": col("iterations", np.int64),
        "label_converged": col("converged", bool),
        "label_gap": np.array([np.nan if r.gap is None else r.gap for r in labels], dtype=np.float64),
        "label_time_limit_hit": col("time_limit_hit", bool),
    }


def record_episode(task: ScenarioTask, spec: GenerationSpec) -> EpisodeData:
    """Run the expert on one scenario and replay it (see the module docstring).

    Raises:
        whatever fails, tagged with the stage in ``exc.demos_stage`` (``scenario``, ``expert``,
        ``replay``).
    """
    from envs.mission.evaluate import score
    from envs.mission.world import World

    t0 = time.perf_counter()
    stage = "scenario"
    try:
        scen = build_scenario(task)
        world = World(scen)
        world.tin  # a TIN that cannot be built is the scenario's problem
        t_scen = time.perf_counter() - t0
        stage = "expert"
        expert = make_expert(spec.expert, settings=spec.planner)
        ro = expert.episode(world)
        stage = "replay"
        t1 = time.perf_counter()
        cols, env = _replay(world, ro, task.seed, spec.link_mode, spec.obs_version)
        plan_score = score(world, ro.positions_m, ro.velocities_mps, r_con_m=ro.r_con_m)
        flown = env.trajectory()
        flown_score = score(world, flown.positions_m, flown.velocities_mps, r_con_m=ro.r_con_m)
        t_replay = time.perf_counter() - t1
    except Exception as exc:
        exc.demos_stage = stage  # type: ignore[attr-defined]
        raise
    arrays = {**cols, **_plan_arrays(ro)}
    from envs.core.chain import directed_hops
    from envs.mission.rules import VIOLATIONS

    yaml_text = scen.to_yaml()
    ret = float(np.sum(cols["reward"][:, 0]))
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        **({"config_digest": spec.config_digest} if spec.config_digest else {}),
        "key": task.key,
        "source": task.source,
        "seed": task.seed,
        "path": task.path,
        "scenario_name": scen.name,
        "scenario_yaml": yaml_text,
        "scenario_sha256": hashlib.sha256(yaml_text.encode("utf-8")).hexdigest(),
        "terrain": _terrain_name(scen),
        "n_uavs": scen.n_uavs,
        "n_steps": scen.n_steps,
        "dt_s": float(scen.time.dt_s),
        "steps_flown": int(cols["action"].shape[0]),
        "link_mode": spec.link_mode,
        "agents": list(env.possible_agents),
        "obs_version": spec.obs_version,
        "terrain_lookahead_s": list(env.terrain_lookahead_s),
        "obs_layout": {k: [v.start, v.stop] for k, v in env.observation_layout.items()},
        "hops": [list(h) for h in directed_hops(scen.n_uavs)],
        "violation_kinds": list(VIOLATIONS),
        "cost_terms": list(COST_TERMS),
        "expert": {
            "kind": spec.expert.kind,
            "config": spec.expert.model_dump(mode="json"),
            "planner": spec.planner.identity(),
            **ro.status.as_dict(),
            "label_terminations": [r.termination for r in ro.labels],
        },
        "score": _plain(_score_facts(plan_score)),
        "return": ret,
        "return_residual": ret - flown_score.episode_return(spec.link_mode),
        "timings": {
            "scenario_s": t_scen,
            "expert_s": ro.seconds,
            "replay_s": t_replay,
            "total_s": time.perf_counter() - t0,
            "label_seconds": [r.seconds for r in ro.labels],
        },
    }
    return EpisodeData(arrays, _plain(meta))


def _ok_entry(data: EpisodeData) -> dict[str, Any]:
    return {**entry_fields(data.meta), "status": "ok", "digest": data.digest()}


def failed_entry(task: ScenarioTask, spec: GenerationSpec, stage: str, reason: str) -> dict[str, Any]:
    """The manifest line of a scenario that failed at ``stage`` (``scenario``, ``expert``,
    ``replay``, ``worker``) for ``reason``."""
    entry = {"key": task.key, "status": "failed", "source": task.source, "seed": task.seed, "stage": stage,
             "reason": reason}
    if spec.config_digest:
        entry["config_digest"] = spec.config_digest
    return entry


def run_task(task: ScenarioTask, spec: GenerationSpec) -> TaskResult:
    """:func:`record_episode`, with any failure turned into a ``failed`` manifest entry (stage and
    reason) instead of an exception; KeyboardInterrupt and SystemExit pass through."""
    try:
        data = record_episode(task, spec)
    except Exception as exc:  # noqa: BLE001 - every failure of one scenario is recorded, not fatal
        reason = f"{type(exc).__name__}: {exc}".strip()
        return TaskResult(task.key, failed_entry(task, spec, getattr(exc, "demos_stage", "unknown"), reason), None)
    return TaskResult(task.key, _ok_entry(data), data)


# --------------------------------------------------------------------------------------------
# Backends: iterables of TaskResult in completion order
# --------------------------------------------------------------------------------------------


def _inline(tasks: list[ScenarioTask], spec: GenerationSpec) -> Iterator[TaskResult]:
    for t in tasks:
        yield run_task(t, spec)


def _lost(task: ScenarioTask, spec: GenerationSpec, attempts: int, why: str) -> TaskResult:
    entry = failed_entry(task, spec, "worker", f"worker process lost {attempts} time(s): {why}")
    return TaskResult(task.key, entry, None)


def _pool(tasks: list[ScenarioTask], spec: GenerationSpec, workers: int, max_retries: int) -> Iterator[TaskResult]:
    """A spawn process pool (:func:`agents.scaleout.pool_map`): a pool broken by a dying worker is
    rebuilt and the tasks it still held are resubmitted (each at most ``max_retries`` times)."""
    for task, out in pool_map(run_task, tasks, spec, workers=workers, max_retries=max_retries, key=lambda t: t.key):
        yield _lost(task, spec, out.attempts, out.why) if isinstance(out, Lost) else out


# --------------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------------


@dataclass
class GenerationSummary:
    """What a generation did.

    Attributes:
        n_tasks: scenarios in the config. skipped: already recorded before this run (ok, or failed
            and not retried). ok, failed: recorded by this run. transitions: agent-steps written by
            this run. seconds: wall time. out: the dataset folder.
        failures: ``(key, reason)`` of this run's failures. failed_before: ``(key, reason)`` of the
            scenarios recorded as failed by an earlier run and skipped (``retry_failed`` off).
        regenerated: ``(key, why)`` of the episodes recorded ``ok`` whose shard failed verification
            and were generated again (or are due, when ``limit`` stopped first).
    """

    n_tasks: int
    skipped: int = 0
    ok: int = 0
    failed: int = 0
    transitions: int = 0
    seconds: float = 0.0
    out: str = ""
    failures: list[tuple[str, str]] = field(default_factory=list)
    failed_before: list[tuple[str, str]] = field(default_factory=list)
    regenerated: list[tuple[str, str]] = field(default_factory=list)

    @property
    def any_failed(self) -> bool:
        """Whether a scenario of the config is recorded as failed (by this run or, skipped, an earlier one)."""
        return bool(self.failed or self.failed_before)

    def line(self) -> str:
        """The one-line summary printed at the end."""
        before = (f" ({len(self.failed_before)} of them failed earlier; --retry-failed runs them again)"
                  if self.failed_before else "")
        return (f"demos: {self.ok} ok, {self.failed} failed, {self.skipped} already done of {self.n_tasks} "
                f"scenarios{before}; {self.transitions} agent-steps written in {self.seconds:.1f} s -> {self.out}")


FOREIGN_HINT = ": use an empty folder or a new --out"
CONFIG_HINT = ": the expert, scenario sources or replay settings differ; use a new --out"


def _open_folder(root: Path, config: DemosConfig, digest: str, check: Callable[[Path], None]) -> ResumableFolder:
    """Create and lock the dataset folder, ``check`` it under the lock, then check or write its
    header (:class:`agents.resumable.ResumableFolder`, the header ``dataset.json`` as its state)
    and drop leftovers of a killed run."""
    folder = ResumableFolder(
        root, state_file=HEADER, digest=digest, digest_key="config_digest", what="dataset",
        command="skyrelay demos", error=DatasetError, read=read_header, write=write_header, hint=CONFIG_HINT,
    ).open({"config": config.model_dump(mode="json", exclude={"source_dir"}), "created_by": "skyrelay demos"},
           check=check)
    try:
        (root / EPISODES).mkdir(parents=True, exist_ok=True)
        repair_manifest(root)
        for tmp in (root / EPISODES).glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    except BaseException:
        folder.close()
        raise
    return folder


def _foreign_files(root: Path, names: list[str]) -> list[str]:
    """What in a header-less folder is not part of a dataset (a manifest, shards, temporary shards)."""
    foreign = [n for n in names if n not in (DATASET_MANIFEST, EPISODES)]
    ep = root / EPISODES
    if ep.is_dir():
        foreign += [f"{EPISODES}/{p.name}" for p in sorted(ep.iterdir())
                    if not (p.is_file() and (p.suffix == ".npz" or (p.name.startswith(".") and p.name.endswith(".tmp"))))]
    elif ep.exists():
        foreign.append(EPISODES)
    return foreign


def check_folder(root: Path, tasks: list[ScenarioTask], spec: GenerationSpec) -> None:
    """Refuse ``root`` as the dataset folder of this config, before anything is written to it.

    Accepted: no folder, an empty one (a ``.lock`` aside), a dataset of this config (its header's
    digest), and a dataset whose header is gone but whose episodes this config made
    (:func:`_check_adoption`). Refused: anything else (foreign files, a foreign or corrupt
    ``manifest.jsonl``, a dataset of another config).

    Raises:
        DatasetError: naming the folder and the reason.
    """
    if not root.exists():
        return
    if not root.is_dir():
        raise DatasetError(f"{root} exists and is not a folder")
    names = sorted(p.name for p in root.iterdir() if p.name != LOCK_FILE)
    if not names:
        return
    digest = spec.config_digest
    if (root / HEADER).exists():
        found = read_header(root).get("config_digest")
        if found != digest:
            raise DatasetError(f"{root} holds a dataset of another config (digest {str(found)[:12]}, "
                               f"this config {digest[:12]}){CONFIG_HINT}")
        read_manifest(root)  # a corrupt manifest is refused before anything is written
        return
    foreign = _foreign_files(root, names)
    if foreign:
        shown = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
        raise DatasetError(f"{root} holds files that are not a demonstrations dataset ({shown}){FOREIGN_HINT}")
    _check_adoption(root, read_manifest(root), tasks, spec)


def _check_adoption(root: Path, entries: list[dict[str, Any]], tasks: list[ScenarioTask],
                    spec: GenerationSpec) -> None:
    """A dataset folder without its header: its episodes must be this config's. Each manifest line
    records the digest of the config that made it; lines of older datasets, which do not, are
    judged by their shards' expert, planner and replay settings and, for the scenario files and the
    first sampled scenario, by a fresh build of the scenario."""
    digest = spec.config_digest
    hint = f": restore its {HEADER} or use a new --out"
    other = sorted({str(e["config_digest"]) for e in entries if "config_digest" in e} - {digest})
    if other:
        raise DatasetError(f"{root} has no {HEADER}, and its episodes were made by another config (digest "
                           f"{other[0][:12]}, this config {digest[:12]}){hint}")
    want = {"expert": canonical_json(spec.expert.model_dump(mode="json")),
            "planner": canonical_json(spec.planner.identity()),
            "link_mode": spec.link_mode, "obs_version": spec.obs_version}
    by_key = {t.key: t for t in tasks}
    sampled_seen = False
    for e in entries:
        if "config_digest" in e or e["status"] != "ok":
            continue
        try:
            meta = read_shard_meta(root / str(e.get("shard")))
        except DatasetError:
            continue  # an unreadable shard is generated again (verification on resume)
        expert = meta.get("expert") if isinstance(meta.get("expert"), dict) else {}
        got = {"expert": canonical_json(expert.get("config")), "planner": canonical_json(expert.get("planner")),
               "link_mode": meta.get("link_mode"), "obs_version": obs_version_of(meta)}
        diff = [k for k in want if got[k] != want[k]]
        if diff:
            raise DatasetError(f"{root} has no {HEADER}, and its episode {e['key']!r} was made by another config "
                               f"(its {', '.join(diff)} settings differ from this config's){hint}")
        task = by_key.get(e["key"])
        if task is None or (task.source == "sampled" and sampled_seen):
            continue
        sampled_seen = sampled_seen or task.source == "sampled"
        now = hashlib.sha256(build_scenario(task).to_yaml().encode("utf-8")).hexdigest()
        if now != meta.get("scenario_sha256"):
            raise DatasetError(f"{root} has no {HEADER}, and its episode {e['key']!r} was made from another scenario "
                               f"than this config gives it (the scenario sources differ){hint}")


def _check_same_scenarios(root: Path, tasks: list[ScenarioTask], verified: set[str]) -> None:
    """Refuse to extend a dataset whose scenarios this code would not draw again.

    The config digest covers the scenario sources, not the code that turns a sampler seed into a
    scenario (the sampler, the terrain model the starts are placed over): after a change there,
    resuming would mix episodes of two scenario distributions under one config. The first verified
    sampled episode's stored scenario (``scenario_sha256``) is compared with a fresh draw of its key
    (one sample, about a second).

    Raises:
        DatasetError: the fresh draw differs; the message names the key and what to do.
    """
    by_key = {t.key: t for t in tasks if t.source == "sampled"}
    done = [e for e in read_manifest(root) if e.get("status") == "ok" and e.get("key") in by_key
            and e["key"] in verified]
    if not done or "scenario_sha256" not in done[0]:
        return
    entry = done[0]
    now = hashlib.sha256(build_scenario(by_key[entry["key"]]).to_yaml().encode("utf-8")).hexdigest()
    if now != entry["scenario_sha256"]:
        raise DatasetError(
            f"{root}: episode {entry['key']!r} was generated from another scenario than this version of the code "
            f"samples for it (scenario sha256 {str(entry['scenario_sha256'])[:12]}, now {now[:12]}): the sampler or "
            f"the terrain model changed "
            f"since; generate into a new --out instead of extending this dataset"
        )


def shard_problem(root: Path, entry: dict[str, Any], digest: str) -> str | None:
    """Why the shard of an ``ok`` manifest line cannot be trusted, or None: missing, unreadable,
    its content unlike the line's digest, the line's fields unlike the shard's metadata
    (:func:`agents.demos.format.check_entry`), or made by a config of another digest."""
    shard = entry.get("shard")
    if not isinstance(shard, str) or not shard:
        return f"{root}: the manifest line of episode {entry['key']!r} names no shard"
    path = root / shard
    try:
        data = read_shard(path)
        if data.digest() != entry.get("digest"):
            return f"{path}: content differs from the manifest's digest"
        check_entry(entry, data.meta, path)
    except DatasetError as exc:
        return str(exc)
    made = data.meta.get("config_digest")
    if made is not None and made != digest:
        return f"{path}: made by another config (digest {str(made)[:12]}, this config {digest[:12]})"
    return None


def _todo(root: Path, tasks: list[ScenarioTask], retry_failed: bool, digest: str,
          summary: GenerationSummary) -> tuple[list[ScenarioTask], set[str]]:
    """The tasks to run and the keys of the verified episodes; notes regenerated and skipped failed
    scenarios in ``summary`` (one warning per regenerated episode)."""
    last = {e["key"]: e for e in read_manifest(root)}
    out, verified = [], set()
    for t in tasks:
        e = last.get(t.key)
        if e is None:
            out.append(t)
        elif e["status"] == "ok":
            why = shard_problem(root, e, digest)
            if why is None:
                verified.add(t.key)
                continue
            out.append(t)
            summary.regenerated.append((t.key, why))
            warnings.warn(f"{why}; generating episode {t.key} again", stacklevel=3)
        elif retry_failed:
            out.append(t)
        else:
            summary.failed_before.append((t.key, str(e.get("reason"))))
    return out, verified


def interleave_blocks(tasks: list[ScenarioTask]) -> list[ScenarioTask]:
    """``tasks`` in round-robin order over their blocks (the key before its last ``-``; files are
    one block each), keeping each block's own order: a run stopped part-way (or ``--limit``) has
    covered every block alike, not the first blocks only."""
    blocks: dict[str, list[ScenarioTask]] = {}
    for t in tasks:
        blocks.setdefault(t.key if t.source == "file" else t.key.rsplit("-", 1)[0], []).append(t)
    queues = list(blocks.values())
    out: list[ScenarioTask] = []
    for i in range(max((len(q) for q in queues), default=0)):
        out += [q[i] for q in queues if i < len(q)]
    return out


def generate(
    config: DemosConfig,
    out: str | Path,
    *,
    workers: int | None = None,
    backend: str | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    limit: int | None = None,
    on_result: Callable[[TaskResult], None] | None = None,
) -> GenerationSummary:
    """Generate (or resume) the dataset of ``config`` in ``out`` (see the module docstring).

    Every input is checked before anything is created: the overrides (by the config's rules), the
    ``ray`` extra for ``backend="ray"``, and the folder (:func:`check_folder`). On resume, every
    episode recorded ``ok`` is verified (:func:`shard_problem`) and generated again if it fails,
    with a warning naming it.

    Args:
        workers, backend: override the config's. retry_failed: run again the scenarios the
        manifest records as failed. progress: show a tqdm bar on stderr. limit: stop after this
        many new results (0: check and verify only). on_result: called after each result is written.

    Raises:
        DemosConfigError: an invalid override or limit.
        DatasetError: ``out`` is not an empty folder or a dataset of this config, or another run
            holds its lock.
        ImportError: ``backend="ray"`` without the ``ray`` extra (the message says how to install it).
    """
    t0 = time.perf_counter()
    root = Path(out)
    config = config.with_overrides(workers=workers, backend=backend)
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise DemosConfigError(f"limit must be a whole number >= 0, got {limit!r}")
    if config.backend == "ray":
        from agents.demos.ray_backend import import_ray

        import_ray()
    tasks = config.tasks()
    spec = GenerationSpec.of(config)
    summary = GenerationSummary(n_tasks=len(tasks), out=str(root))
    check_folder(root, tasks, spec)
    with _open_folder(root, config, spec.config_digest, lambda r: check_folder(r, tasks, spec)):
        todo, verified = _todo(root, tasks, retry_failed, spec.config_digest, summary)
        if todo:
            _check_same_scenarios(root, tasks, verified)
        summary.skipped = len(tasks) - len(todo)
        todo = interleave_blocks(todo)
        if limit is not None:
            todo = todo[:limit]
        _run(root, todo, spec, config, summary, progress, on_result)
    summary.seconds = time.perf_counter() - t0
    return summary


def _run(root: Path, todo: list[ScenarioTask], spec: GenerationSpec, config: DemosConfig,
         summary: GenerationSummary, progress: bool, on_result: Callable[[TaskResult], None] | None) -> None:
    """Hand ``todo`` to the backend and write each result as it arrives."""
    results = _backend(todo, spec, config, config.workers, config.backend)
    bar = _bar(len(todo), progress)
    if bar is not None and summary.skipped:
        bar.set_postfix(ok=0, failed=0, skipped=summary.skipped)
    try:
        for res in results:
            _write(root, res, summary)
            if on_result is not None:
                on_result(res)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(ok=summary.ok, failed=summary.failed, skipped=summary.skipped, refresh=False)
    finally:
        if bar is not None:
            bar.close()
        close = getattr(results, "close", None)
        if close is not None:
            close()


def _backend(todo: list[ScenarioTask], spec: GenerationSpec, config: DemosConfig, workers: int,
             backend: str) -> Iterable[TaskResult]:
    if backend == "ray":
        from agents.demos.ray_backend import ray_results

        return ray_results(todo, spec, config.ray, workers)
    if backend != "process":
        raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")
    if workers <= 1 or len(todo) <= 1:
        return _inline(todo, spec)
    return _pool(todo, spec, min(workers, len(todo)), config.ray.max_retries)


def _bar(total: int, show: bool) -> Any:
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="demos", unit="scenario", file=sys.stderr, dynamic_ncols=True)


def _write(root: Path, res: TaskResult, summary: GenerationSummary) -> None:
    """Shard first (atomic), then the manifest line."""
    if res.data is not None:
        write_shard(root / res.entry["shard"], res.data)
        summary.ok += 1
        summary.transitions += int(res.data.meta["steps_flown"]) * int(res.data.meta["n_uavs"])
    else:
        summary.failed += 1
        summary.failures.append((res.key, str(res.entry.get("reason"))))
    append_manifest(root, res.entry)
