"""The stages of ``skyrelay train CONFIG`` before PPO, and the run folder they share: the inputs'
preflight, the demonstrations, behaviour cloning, DAgger (:func:`agents.learn.runner.train` calls them in
that order; PPO is in :mod:`agents.learn.rl`, the evaluation in :mod:`agents.learn.final_evaluation`).

Every stage is resumable: it checkpoints into ``<output_dir>/checkpoint/`` and records itself as
done in ``checkpoint/run.json`` (:class:`TrainRun`, on the resumable run folder of
:mod:`agents.resumable` that ``skyrelay demos`` uses too), so that rerunning the same command skips
or continues it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np
import yaml

from agents.learn.config import LearnConfig, LearnConfigError
from agents.resumable import ResumableFolder
from baselines.experts import ExpertConfig
from envs.core.fileio import write_atomic

__all__ = [
    "CHECKPOINT",
    "RUN_FILES",
    "TensorBoardLog",
    "TrainRun",
    "bc_stage",
    "dagger_expert",
    "dagger_stage",
    "demo_rows",
    "is_run_file",
    "load_checkpoint",
    "demonstrations",
    "error_reason",
    "preflight",
    "scenario_id",
    "scenario_of",
    "torch_load",
    "torch_save",
    "write_json",
]

CHECKPOINT = "checkpoint"
RUN_FILES = frozenset({"policy.zip", "policy.json", "learning_curve.png", "bc_curves.png", "report.json", "config.yaml",
                       "tb", CHECKPOINT, "demos", ".lock"})
"""What a ``skyrelay train`` run writes into its folder (besides hidden temporary files of these)."""

T = TypeVar("T")


# --------------------------------------------------------------------------------------------
# Small helpers: files, TensorBoard, scenarios
# --------------------------------------------------------------------------------------------


def write_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON at ``path``, atomically (NaN allowed, numpy scalars as floats)."""
    text = json.dumps(data, indent=1, allow_nan=True, default=float).encode("utf-8")
    write_atomic(path, lambda fh: fh.write(text))


def torch_save(path: Path, obj: Any) -> None:
    """``torch.save(obj)`` at ``path``, atomically."""
    import torch

    write_atomic(path, lambda fh: torch.save(obj, fh))


def torch_load(path: Path) -> Any:
    """What :func:`torch_save` wrote (on the CPU)."""
    import torch

    return torch.load(path, map_location="cpu", weights_only=False)


def load_checkpoint(path: Path, use: Callable[[Any], T], *, remedy: str) -> T:
    """``use(torch_load(path))``: a stage's checkpoint, read and applied (a state dict loaded into
    the network, a resume state checked).

    Raises:
        LearnConfigError: the file cannot be read (truncated, not a torch file) or does not fit
            (another network, missing keys); the message names the file, the reason and
            ``remedy`` (what deleting it does).
    """
    try:
        return use(torch_load(path))
    except Exception as exc:  # noqa: BLE001 - torch and pickle raise many kinds for a damaged file
        raise LearnConfigError(f"{path}: not a usable checkpoint ({error_reason(exc)}); {remedy}") from None


def error_reason(exc: BaseException) -> str:
    """The first line of an exception's message, at most 160 characters, with its type."""
    text = (str(exc).strip().splitlines() or [""])[0]
    text = text if len(text) <= 160 else text[:157] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class TensorBoardLog:
    """TensorBoard scalars (``torch.utils.tensorboard``), or nothing when ``logdir`` is None."""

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


def scenario_of(meta: dict[str, Any]) -> Any:
    """The scenario of a demonstrations shard (its full YAML is in the metadata)."""
    from envs.scenario.model import scenario_from_dict

    src = str(Path(meta["path"]).parent) if meta.get("path") else None
    return scenario_from_dict(yaml.safe_load(meta["scenario_yaml"]), source_dir=src)


def scenario_id(meta: dict[str, Any]) -> dict[str, Any]:
    """What identifies a demonstrations shard's scenario (for ``policy.json``'s ``train_scenarios``)."""
    return {k: meta.get(k) for k in ("key", "scenario_name", "source", "seed", "scenario_sha256", "n_uavs", "terrain")}


# --------------------------------------------------------------------------------------------
# The run folder: config, stage state, resume
# --------------------------------------------------------------------------------------------


def is_run_file(name: str) -> bool:
    """Whether a name in an output folder belongs to a ``skyrelay train`` run (:data:`RUN_FILES`,
    or a hidden temporary file of one of them)."""
    return name in RUN_FILES or (name.startswith(".") and any(name.startswith(f".{f}") for f in RUN_FILES))


def check_run_folder(out: Path) -> None:
    """Refuse an output folder that holds anything but a train run's files (as ``skyrelay plan``
    does): a new or empty folder, or one of a previous run.

    Raises:
        LearnConfigError: foreign files (the first five named), or ``out`` is a file.
    """
    if not out.exists():
        return
    if not out.is_dir():
        raise LearnConfigError(f"output_dir {out} exists and is not a folder")
    try:
        foreign = sorted(e.name for e in out.iterdir() if not is_run_file(e.name))
    except OSError as exc:
        raise LearnConfigError(f"output_dir {out}: cannot list it ({exc.strerror or exc})") from None
    if foreign:
        more = ", ..." if len(foreign) > 5 else ""
        raise LearnConfigError(f"output_dir {out} holds files that are not a train run's ({', '.join(foreign[:5])}"
                               f"{more}); choose a new or empty folder")


class TrainRun:
    """``<output_dir>`` of a training run: a :class:`agents.resumable.ResumableFolder` whose state,
    ``checkpoint/run.json``, holds the config digest and the finished stages; ``config.yaml`` the
    resolved config. Locked while the run writes (:meth:`close` releases it).

    The folder must be new, empty, or hold only a train run's files (:func:`check_run_folder`). A
    state of another config is taken over when that run left nothing to resume (no finished stage,
    no checkpoint but ``run.json``: e.g. it failed on its input), else refused.

    Raises:
        LearnConfigError: foreign files in the folder; the folder holds a run of another config
            with something to resume, or another run writes it; ``run.json`` is not a run state,
            or checkpoints lie there without one.
    """

    def __init__(self, cfg: LearnConfig) -> None:
        self.cfg = cfg
        self.out = Path(cfg.output_dir)
        self.ckpt = self.out / CHECKPOINT
        check_run_folder(self.out)
        orphans = sorted(e.name for e in self.ckpt.iterdir()) if self.ckpt.is_dir() else []
        if orphans and "run.json" not in orphans:
            raise LearnConfigError(f"{self.ckpt} holds checkpoints ({', '.join(orphans[:3])}) but no run.json, so "
                                   f"no config can be matched to them; delete {self.ckpt} to start the run over")
        self.taken_over = False
        self.folder = ResumableFolder(
            self.out, state_file=f"{CHECKPOINT}/run.json", digest=cfg.digest(), what="run", command="skyrelay train",
            error=LearnConfigError, hint=f"; use another output_dir or delete {self.ckpt} to start over",
            read=self._read_state,
        ).open({"algo": cfg.algo, "done": {}})
        self.state = self.folder.state
        self.resumed = self.folder.resumed and not self.taken_over
        if self.taken_over:
            self.save()
        cfg_text = yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode()
        write_atomic(self.out / "config.yaml", lambda fh: fh.write(cfg_text))

    def _read_state(self, root: Path) -> dict[str, Any]:
        """``checkpoint/run.json``, checked (called under the folder's lock); a state of another
        config with nothing to resume comes back as a new state of this one."""
        path = self.ckpt / "run.json"
        fix = f"delete {self.ckpt} to start the run over"
        try:
            state = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise LearnConfigError(f"{path}: not a train run state ({error_reason(exc)}); {fix}") from None
        problem = _state_problem(state)
        if problem:
            raise LearnConfigError(f"{path}: not a train run state ({problem}); {fix}")
        digest = self.cfg.digest()
        leftovers = [e.name for e in self.ckpt.iterdir() if e.name != "run.json"]
        if state["digest"] != digest and not state["done"] and not leftovers:
            self.taken_over = True
            return {"digest": digest, "algo": self.cfg.algo, "done": {}}
        return state

    def save(self) -> None:
        self.folder.save()

    def done(self, stage: str) -> dict[str, Any] | None:
        """The record of a finished stage, None if it has not finished."""
        return self.state["done"].get(stage)

    def finish(self, stage: str, record: dict[str, Any]) -> None:
        self.state["done"][stage] = record
        self.save()

    def close(self) -> None:
        """Release the folder's lock."""
        self.folder.close()


def _state_problem(state: Any) -> str | None:
    """What makes ``state`` no train run state (None: it is one)."""
    if not isinstance(state, dict):
        return f"a JSON {type(state).__name__}, not an object"
    if not isinstance(state.get("digest"), str):
        return "no config digest"
    done = state.get("done")
    if not isinstance(done, dict) or not all(isinstance(v, dict) for v in done.values()):
        return "'done' is not a mapping of stage records"
    unknown = sorted(set(done) - {"bc", "dagger", "ppo", "evaluation"})
    if unknown:
        return f"unknown stage(s) {unknown} in 'done'"
    return None


# --------------------------------------------------------------------------------------------
# Inputs: preflight, demonstrations
# --------------------------------------------------------------------------------------------


def _demos_config(cfg: LearnConfig) -> Any:
    """The demonstrations config of ``cfg.demos.config``, checked against the run's obs_version."""
    from agents.demos.config import load_demos_config

    assert cfg.demos is not None and cfg.demos.config is not None
    dcfg = load_demos_config(cfg.resolve(cfg.demos.config))
    if dcfg.env.obs_version != cfg.obs_version:
        raise LearnConfigError(f"{cfg.demos.config}: its env.obs_version is {dcfg.env.obs_version}, the run's "
                               f"obs_version is {cfg.obs_version}")
    return dcfg


def preflight(cfg: LearnConfig) -> None:
    """Check every input before anything is written: the demonstrations source, the scenario files,
    TensorBoard. Raises the loaders' errors (one line each)."""
    from envs.scenario.model import load_scenario

    if cfg.tensorboard:
        _require_tensorboard()
    if cfg.demos is not None and cfg.demos.path is not None:
        from agents.demos.format import read_header

        read_header(cfg.resolve(cfg.demos.path))
    if cfg.demos is not None and cfg.demos.config is not None:
        _demos_config(cfg)
    for f in [*(cfg.rl.scenarios or []), *cfg.eval.scenarios]:
        load_scenario(cfg.resolve(f), check_terrain=False)


def demonstrations(cfg: LearnConfig, run: TrainRun) -> tuple[Any, Any, dict[str, Any]]:
    """(train part, validation part, facts) of the run's demonstrations (generated if asked), split
    by scenario (:meth:`agents.demos.data.DemoDataset.split`)."""
    from agents.demos.data import DemoDataset

    src = cfg.demos
    assert src is not None
    t0 = time.perf_counter()
    if src.config is not None:
        from agents.demos.generate import generate

        dcfg = _demos_config(cfg)
        root = run.out / "demos"
        summary = generate(dcfg, root, progress=cfg.progress)
        gen = {"generated": summary.line()}
    else:
        root = cfg.resolve(src.path)
        gen = {}
    ds = DemoDataset.open(root)
    if src.n_uavs is not None:
        ds = ds.filter(n_uavs=src.n_uavs)
    if src.terrains is not None:
        have = sorted({e["terrain"] for e in ds.episodes})
        unknown = [t for t in src.terrains if t not in have]
        if unknown:
            raise LearnConfigError(f"{root}: demos.terrains names {unknown}, which no episode flies over "
                                   f"(the dataset's terrains: {have})")
        ds = ds.filter(terrain=src.terrains)
    if not len(ds):
        raise LearnConfigError(f"{root}: no successful demonstration episodes (after the n_uavs and terrains filters)")
    versions = {e.get("obs_version", 1) for e in ds.episodes}
    if versions != {cfg.obs_version}:
        raise LearnConfigError(f"{root}: episodes of observation layout(s) {sorted(versions)}, the run's obs_version "
                               f"is {cfg.obs_version}")
    train_ds, val_ds = ds.split(cfg.bc.val_fraction, cfg.bc.split_seed)
    facts = {"root": str(root), "episodes": len(ds), "train_episodes": len(train_ds), "val_episodes": len(val_ds),
             "seconds": time.perf_counter() - t0, **gen}
    return train_ds, val_ds, facts


def demo_rows(ds: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(obs (m, D) float32, action (m, 3))`` of every transition of a demonstrations part
    (``m = 0`` rows for an empty one)."""
    if not len(ds):
        return np.zeros((0, 1), np.float32), np.zeros((0, 3))
    tr = ds.transitions()
    return tr.obs, tr.action


# --------------------------------------------------------------------------------------------
# Stages: BC, DAgger
# --------------------------------------------------------------------------------------------


def bc_stage(cfg: LearnConfig, run: TrainRun, model: Any, train_rows, val_rows, tb: TensorBoardLog,
             val_scenarios: list[Any] | None = None) -> dict[str, Any]:
    """Behaviour cloning of ``model.policy`` (:func:`agents.learn.bc.train_bc`), resumable per epoch;
    writes ``bc_curves.png``; returns the stage's record. With ``bc.select: rollouts`` the epoch
    kept is chosen by flying the first ``bc.select_scenarios`` of ``val_scenarios`` (the
    validation part's scenarios; :class:`agents.learn.selection.RolloutSelector`).

    Raises:
        LearnConfigError: ``bc.select: rollouts`` without validation scenarios.
    """
    from agents.learn.bc import BCHistory, check_bc_resume, plot_bc_curves, train_bc
    from agents.learn.selection import RolloutSelector

    final = run.ckpt / "bc_final.pt"
    path = run.ckpt / "bc.pt"
    rec = run.done("bc")
    if rec is not None and final.exists():
        load_checkpoint(final, model.policy.load_state_dict,
                        remedy=f"delete it to redo behaviour cloning's end from {path.name}")
        return rec
    resume = load_checkpoint(path, lambda st: check_bc_resume(model.policy, st),
                             remedy="delete it to restart behaviour cloning from epoch 0") if path.exists() else None
    selector = None
    if cfg.bc.select == "rollouts":
        if not val_scenarios:
            raise LearnConfigError("bc.select: rollouts needs validation scenarios (bc.val_fraction > 0 and a "
                                   "dataset of more than one scenario)")
        selector = RolloutSelector(model, val_scenarios[: cfg.bc.select_scenarios], cfg.env_kwargs(),
                                   shield=cfg.bc.select_shield)
    t0 = time.perf_counter()
    try:
        hist: BCHistory = train_bc(model.policy, train_rows, val_rows, cfg.bc, seed=cfg.seed, progress=cfg.progress,
                                   resume=resume, on_epoch=lambda st: torch_save(path, st), log=tb, select=selector)
    finally:
        if selector is not None:
            selector.close()
    torch_save(final, model.policy.state_dict())
    plot_bc_curves(hist, run.out / "bc_curves.png", title=f"behaviour cloning ({cfg.bc.loss}), seed {cfg.seed}")
    rec = {**hist.as_dict(), "resumed_from_epoch": int(resume["epoch"]) if resume else 0,
           "seconds": time.perf_counter() - t0}
    run.finish("bc", rec)
    return rec


def dagger_expert(cfg: LearnConfig) -> Any:
    """DAgger's labeller: ``cfg.expert``, else the demonstrations config's expert, else the default;
    it must be the receding-horizon expert."""
    from baselines.experts import make_expert

    ecfg = cfg.expert
    base = cfg.source_dir
    if ecfg is None and cfg.demos is not None and cfg.demos.config is not None:
        dcfg = _demos_config(cfg)
        ecfg, base = dcfg.expert, dcfg.source_dir
    if ecfg is None:
        ecfg = ExpertConfig()
    if ecfg.kind != "receding_horizon":
        raise LearnConfigError(f"DAgger labels with the receding-horizon expert; expert.kind is {ecfg.kind}")
    return make_expert(ecfg, base_dir=base)


def dagger_stage(cfg: LearnConfig, run: TrainRun, model: Any, demo_rows, val_rows, scenarios: list[Any],
                 expert: Any, tb: TensorBoardLog) -> dict[str, Any]:
    """DAgger rounds after BC (:func:`agents.learn.dagger.dagger_round`, then BC on the demonstrations plus
    everything aggregated), resumable per round; returns the stage's record."""
    from agents.learn.bc import train_bc
    from agents.learn.dagger import Aggregate, DAggerReport, dagger_round
    from agents.learn.policy_io import PolicyAgent

    rec = run.done("dagger")
    final = run.ckpt / "dagger_final.pt"
    path = run.ckpt / "dagger.pt"
    if rec is not None and final.exists():
        load_checkpoint(final, model.policy.load_state_dict,
                        remedy=f"delete it to redo DAgger's end from {path.name}")
        return rec
    d = cfg.dagger
    if path.exists():
        def resume(st: Any) -> tuple[Aggregate, DAggerReport, int]:
            model.policy.load_state_dict(st["policy"])
            return Aggregate(**st["aggregate"]), DAggerReport.from_dict(st["report"]), int(st["round"])

        agg, report, start = load_checkpoint(path, resume, remedy="delete it to restart DAgger from its first round")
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
        # labels of every k-th training scenario validate (with the demonstrations' validation rows)
        held = agg.scenario % d.val_every_scenario == 0
        rows = (np.concatenate([demo_rows[0], agg.obs[~held]]), np.concatenate([demo_rows[1], agg.action[~held]]))
        val = (np.concatenate([val_rows[0], agg.obs[held]]), np.concatenate([val_rows[1], agg.action[held]])) \
            if val_rows is not None and len(val_rows[0]) else (agg.obs[held], agg.action[held])
        hist = train_bc(model.policy, rows, val, retrain, seed=cfg.seed + rnd, keep_initial=False)
        r["val_loss"] = hist.best_val_loss
        r["train_rows"] = int(rows[0].shape[0])
        for k in ("calls", "rows", "mean_return", "mean_chain_up_steps", "val_loss"):
            tb(f"dagger/{k}", r[k], rnd)
        torch_save(path, {"round": rnd, "policy": model.policy.state_dict(), "aggregate": agg.as_dict(),
                          "report": report.as_dict()})
    torch_save(final, model.policy.state_dict())
    rec = {**report.summary(), "aggregated_rows": len(agg), "seconds": time.perf_counter() - t0}
    run.finish("dagger", rec)
    return rec
