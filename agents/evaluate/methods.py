"""The methods of ``skyrelay evaluate``: each flies a scenario in the environment and returns runs
scored by :func:`envs.mission.evaluate.score` (through :func:`baselines.heuristics.run_episode`).

Registry (:data:`METHODS`, ``kind`` of :class:`agents.evaluate.config.MethodSpec` -> function):

- ``planner``: the full-horizon planner, :func:`baselines.planner.plan` with the config's
  settings. Plans take minutes, so each is cached as a plan folder (:meth:`baselines.plan.Plan.save`)
  in the cache folder, named by the scenario's fingerprint
  (:func:`envs.scenario.model.scenario_fingerprint`) and a digest of the settings
  (:func:`planner_cache_key`), and reused when the same scenario is evaluated with the same
  settings again. The plan is replayed in the environment (its radii as the proxy's); its compute
  per episode is the planner's wall time stored in the plan file.
- ``receding``: the receding-horizon expert (:class:`baselines.experts.RecedingHorizonExpert`),
  cached the same way (one ``.npz`` per scenario and settings), replayed; compute: the sum of its
  planner calls' wall times, one decision per call.
- ``placement``: :class:`baselines.heuristics.PlacementFlightPolicy` (the relay placement of
  :func:`envs.mission.placement.relay_placement`, flown to and held); its compute per episode
  includes the placement search's wall time (``RelayPlacement.seconds``).
- ``straight_line``, ``hover``: :class:`baselines.heuristics.StraightLineRelayPolicy`,
  :class:`baselines.heuristics.HoverPolicy`.
- ``random``: uniform actions in ``[-1, 1]^3`` per UAV and step from ``numpy.random.default_rng(seed)``.
- ``policy``: a learned shared-parameter policy from a checkpoint folder (``policy.zip``, an SB3
  ``PPO.save``, and ``policy.json``: ``format``, ``algo``, ``obs_version``, ``env``, ``config``,
  ``train_scenarios``), one run per checkpoint (one per training seed). The environment gets the
  ``env`` keywords of ``policy.json`` and its ``obs_version`` (:func:`make_env`, the one place that
  passes it).

A cache entry is trusted only when it is whole and replays: an entry that cannot be read (a
truncated or foreign file, arrays of the wrong shape) and an entry whose replay in the
environment misses its own positions by more than :data:`REPLAY_TOL_M` are misses, each with one
warning line, recomputed and replaced.

Compute per decision: ``time.perf_counter`` around each call of the policy's ``act`` (the whole
team's decision for one step: the ``n_p`` observations in one forward pass of the shared network,
one environment, no batching across scenarios; torch on one thread); the environment's step is
not counted.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
import warnings
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from agents.evaluate.config import EvaluationError, HeldoutConfig, MethodSpec
from baselines.experts import ExpertError, make_expert, rollout
from baselines.heuristics import (
    HoverPolicy,
    PlacementFlightPolicy,
    RandomPolicy,
    StraightLineRelayPolicy,
    run_episode,
)
from baselines.plan import PLAN_JSON, Plan, PlanError
from baselines.planner import NoPlanError, plan
from envs.core.command import actions_from_velocities
from envs.core.fileio import new_file_mode, write_atomic
from envs.mission.evaluate import Score
from envs.mission.world import World
from envs.relay_env import RelayEnv
from envs.safety import ShieldedPolicy
from envs.scenario.model import scenario_fingerprint

__all__ = [
    "METHODS",
    "POLICY_JSON",
    "POLICY_ZIP",
    "REPLAY_TOL_M",
    "Checkpoint",
    "MethodContext",
    "ReplayPolicy",
    "Run",
    "TimedPolicy",
    "cached_plan",
    "cached_receding",
    "env_obs_versions",
    "load_checkpoint",
    "make_env",
    "planner_cache_key",
    "receding_cache_key",
    "receding_episode",
    "run_method",
    "store_plan",
    "store_receding",
]

POLICY_ZIP = "policy.zip"
POLICY_JSON = "policy.json"


@dataclass
class Run:
    """One scenario flown by one method with one seed.

    Attributes:
        method, kind: the method's name and kind. seed: the random seed, the checkpoint's
            training seed, or 0.
        status: ``ok`` or ``failed`` (``reason`` says why; no score).
        score: the evaluator's score of the flown trajectory (ITM and proxy).
        positions_m: ``(T+1, n_p, 3)`` the flown positions, metres.
        decision_s: ``(K,)`` wall seconds of each decision (empty for the planner: one solve for
            the whole mission).
        episode_compute_s: wall seconds of computing the whole episode's actions.
        planner_wall_s: the planner's wall time from its plan file (planner runs only).
        meta: facts to report (cache hit, termination, checkpoint, replay error).
    """

    method: str
    kind: str
    seed: int
    status: str = "ok"
    reason: str = ""
    score: Score | None = None
    positions_m: np.ndarray | None = None
    decision_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    episode_compute_s: float = math.nan
    planner_wall_s: float = math.nan
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class Checkpoint:
    """A loaded learned policy: the SB3 model, its ``policy.json`` and folder."""

    path: Path
    model: Any
    meta: dict[str, Any]

    @property
    def obs_version(self) -> int:
        return int(self.meta["obs_version"])

    @property
    def training_seed(self) -> int | None:
        """``config.seed`` of ``policy.json`` when it is an int, else None."""
        cfg = self.meta.get("config")
        s = cfg.get("seed") if isinstance(cfg, dict) else None
        return s if isinstance(s, int) and not isinstance(s, bool) else None


@dataclass
class MethodContext:
    """What every method needs for one scenario.

    Attributes:
        config: the suite. world: the scenario's world (built once for all methods).
        reset_seed: the environment's reset seed (the task's). cache_dir: plans and rollouts.
        checkpoints: loaded checkpoints by folder (loaded once per evaluation, shared).
        failures: method kind (``planner``, ``receding``) -> why it already failed on this
            scenario (in :func:`agents.evaluate.backend.fill_cache`): a failed run, not run again.
    """

    config: HeldoutConfig
    world: World
    reset_seed: int
    cache_dir: Path
    checkpoints: dict[Path, Checkpoint] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# The environment (the one place that passes obs_version)
# --------------------------------------------------------------------------------------------


def env_obs_versions() -> tuple[int, ...]:
    """The observation versions :class:`envs.relay_env.RelayEnv` offers (``OBS_VERSIONS``)."""
    from envs.relay_env import OBS_VERSIONS

    return tuple(OBS_VERSIONS)


def make_env(world: World, *, link_mode: str = "itm", r_con_m: Any = None, obs_version: int | None = None,
             env_kwargs: Mapping[str, Any] | None = None) -> RelayEnv:
    """The evaluation environment of ``world``.

    Args:
        world: the scenario's world.
        link_mode: the env's link mode (``env_kwargs`` may set it instead).
        r_con_m: proxy radii (e.g. a plan's ``(n_hops, N)``); None: the scenario's.
        obs_version: the observation version a policy needs (None: the env's default).
        env_kwargs: more :class:`RelayEnv` keywords (a checkpoint's ``env``).

    Raises:
        EvaluationError: an ``obs_version`` the env lacks, or keywords it refuses.
    """
    kw: dict[str, Any] = {"link_mode": link_mode}
    kw.update({k: v for k, v in (env_kwargs or {}).items() if k not in ("scenario", "obs_version")})
    if r_con_m is not None:
        kw["r_con_m"] = r_con_m
    if obs_version is not None:
        versions = env_obs_versions()
        if obs_version not in versions:
            raise EvaluationError(f"obs_version {obs_version}: this environment offers observation version(s) "
                                  f"{list(versions)}")
        kw["obs_version"] = obs_version
    if isinstance(kw.get("terrain_lookahead_s"), list):
        kw["terrain_lookahead_s"] = tuple(kw["terrain_lookahead_s"])
    try:
        return RelayEnv(world, **kw)
    except (TypeError, ValueError) as exc:
        raise EvaluationError(f"environment keywords {sorted(kw)}: {exc}") from None


# --------------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------------


class ReplayPolicy:
    """Replays a list of per-step action dicts (a plan's :meth:`~baselines.plan.Plan.to_actions`)."""

    def __init__(self, actions: list[dict[str, np.ndarray]]) -> None:
        self.actions = actions
        self._i = 0

    def reset(self, env: Any) -> None:
        self._i = 0

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Any]) -> dict[str, np.ndarray]:
        a = self.actions[self._i]
        self._i += 1
        return a


class TimedPolicy:
    """Wraps a policy and records the wall seconds of each ``act`` call (``time.perf_counter``)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seconds: list[float] = []

    def reset(self, env: Any) -> None:
        self.seconds = []
        self.inner.reset(env)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Any]) -> dict[str, np.ndarray]:
        t0 = time.perf_counter()
        out = self.inner.act(observations, infos)
        self.seconds.append(time.perf_counter() - t0)
        return out


def _fly(ctx: MethodContext, spec: MethodSpec, seed: int, policy: Any, env: RelayEnv) -> Run:
    """Run one episode of ``policy`` (behind the safety shield when ``spec.shield``) and package it
    (compute = the act calls, the shield's included)."""
    shielded = ShieldedPolicy(policy) if spec.shield else None
    timed = TimedPolicy(shielded if shielded is not None else policy)
    try:
        res = run_episode(env, timed, seed=ctx.reset_seed)
    finally:
        env.close()
    t = np.asarray(timed.seconds, dtype=np.float64)
    return Run(method=spec.name, kind=spec.kind, seed=seed, score=res.score,
               positions_m=np.asarray(res.trajectory.positions_m), decision_s=t, episode_compute_s=float(t.sum()),
               meta={"n_projected": res.n_projected, **({"shield_changed": shielded.n_changed,
                     "shield_unsafe": shielded.n_unsafe} if shielded is not None else {})})


# --------------------------------------------------------------------------------------------
# Caches of the planner and the receding-horizon expert
# --------------------------------------------------------------------------------------------


def _digest(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def planner_cache_key(world: World, settings: Any) -> str:
    """``plan-<scenario fingerprint>-<settings digest>``: the cache folder of a plan."""
    return f"plan-{scenario_fingerprint(world.scenario)}-{_digest(settings.identity())}"


def receding_cache_key(world: World, cfg: HeldoutConfig) -> str:
    """``receding-<scenario fingerprint>-<expert digest>``: the cache file stem of a rollout."""
    s = cfg.expert.planner_settings(cfg.source_dir).identity()
    e = cfg.expert.model_dump(mode="json", exclude={"planner", "planner_overrides"})
    return f"receding-{scenario_fingerprint(world.scenario)}-{_digest({'expert': e, 'settings': s})}"


REPLAY_TOL_M = 1e-6
"""Largest replay error (m) of a cache hit: the most a position flown in the environment from a
cached entry's actions may differ from the entry's own positions. A genuine entry is replayed to
rounding (about 1e-13 m on 50-step missions: the environment integrates the velocities the
actions command, ``p_{i+1} = p_i + dt v_i``, exactly as the planner does); an entry whose replay
misses by more was not made from its velocities and is recomputed."""


def _damaged(entry: Path, why: str, what: str) -> None:
    """The one warning line of a cache entry that is not used."""
    warnings.warn(f"cache entry {entry} {why}: {what} again and replacing it", stacklevel=3)


def cached_plan(world: World, settings: Any, cache_dir: Path, *, refresh: bool = False) -> tuple[Plan, bool]:
    """The full-horizon plan of ``world`` under ``settings``, from the cache or solved (and cached).

    A damaged entry (a plan folder :meth:`baselines.plan.Plan.load` refuses, or one of another
    scenario) is a miss: one warning line, solved again, replaced. ``refresh`` solves and replaces
    without reading the entry (an entry whose replay did not match, :data:`REPLAY_TOL_M`).

    Returns:
        ``(plan, hit)``; ``hit`` is True when the plan came from the cache.

    Raises:
        baselines.planner.NoPlanError: the planner found no plan (nothing is cached).
    """
    d = Path(cache_dir) / planner_cache_key(world, settings)
    if not refresh and (d / PLAN_JSON).is_file():
        try:
            p = Plan.load(d)
            p.check_scenario(world.scenario)
            return p, True
        except PlanError as exc:
            _damaged(d, f"is damaged ({exc})", "solving")
    p = plan(world, settings)
    store_plan(world, settings, cache_dir, p)
    return p, False


def store_plan(world: World, settings: Any, cache_dir: Path, p: Plan) -> Path:
    """Write ``p`` as the cache entry of ``world`` under ``settings`` (staged beside it, then renamed
    into place, replacing an older entry); returns the entry's folder."""
    d = Path(cache_dir) / planner_cache_key(world, settings)
    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{d.name}.partial-", dir=cache_dir))
    try:
        p.save(staging)
        os.chmod(staging, new_file_mode(0o777))
        if d.exists():
            shutil.rmtree(d)
        os.rename(staging, d)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return d


_ROLLOUT_ARRAYS = ("velocities_mps", "positions_m", "r_con_m", "label_seconds")


def _read_receding(f: Path, world: World) -> dict[str, Any]:
    """A cached rollout (see :func:`cached_receding`).

    Raises:
        ValueError: the file cannot be read (truncated, not an ``.npz``, an array or the status
            missing) or its arrays do not fit ``world``'s scenario.
    """
    sc = world.scenario
    try:
        with open(f, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # the file closed on a bad zip too
            out: dict[str, Any] = {k: np.array(z[k]) for k in _ROLLOUT_ARRAYS}
            out["status"] = json.loads(str(z["status"]))
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise ValueError(f"is damaged ({type(exc).__name__}: {exc})") from None
    shapes = {"velocities_mps": (sc.n_steps, sc.n_uavs, 3), "positions_m": (sc.n_steps + 1, sc.n_uavs, 3)}
    for k, want in shapes.items():
        a = out[k]
        if a.shape != want or not np.issubdtype(a.dtype, np.floating) or not np.all(np.isfinite(a)):
            raise ValueError(f"is damaged ({k}: shape {a.shape}, dtype {a.dtype}; the scenario needs finite {want})")
    if not isinstance(out["status"], dict):
        raise ValueError("is damaged (status is not a JSON object)")
    return out


def cached_receding(world: World, cfg: HeldoutConfig, cache_dir: Path, *,
                    refresh: bool = False) -> tuple[dict[str, Any], bool]:
    """The receding-horizon expert's episode of ``world``, from the cache or run (and cached).

    A damaged entry (unreadable, truncated, arrays missing or of the wrong shape) is a miss: one
    warning line, run again, replaced. ``refresh`` runs and replaces without reading the entry.

    Returns:
        ``({"velocities_mps" (N, n_p, 3), "positions_m" (N+1, n_p, 3), "r_con_m" (n_hops, N),
        "label_seconds" (L,), "status" dict}, hit)``.

    Raises:
        baselines.experts.ExpertError: some window had no plan.
    """
    f = Path(cache_dir) / (receding_cache_key(world, cfg) + ".npz")
    if not refresh and f.is_file():
        try:
            return _read_receding(f, world), True
        except ValueError as exc:
            _damaged(f, str(exc), "running the expert")
    out = receding_episode(world, cfg)
    store_receding(world, cfg, cache_dir, out)
    return out, False


def receding_episode(world: World, cfg: HeldoutConfig) -> dict[str, Any]:
    """The receding-horizon expert's episode of ``world`` (the dict :func:`cached_receding` returns).

    Raises:
        baselines.experts.ExpertError: some window had no plan.
    """
    expert = make_expert(cfg.expert, cfg.source_dir)
    r = rollout(expert, world)
    return {"velocities_mps": r.velocities_mps, "positions_m": r.positions_m, "r_con_m": r.r_con_m,
            "label_seconds": np.array([rec.seconds for rec in r.labels]), "status": r.status.as_dict()}


def store_receding(world: World, cfg: HeldoutConfig, cache_dir: Path, out: dict[str, Any]) -> Path:
    """Write a :func:`receding_episode` as the cache entry of ``world`` (atomically); returns the file."""
    f = Path(cache_dir) / (receding_cache_key(world, cfg) + ".npz")
    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in out.items() if k != "status"}
    return write_atomic(f, lambda fh: np.savez(fh, status=np.array(json.dumps(out["status"])), **arrays))


def _replay_error(run: Run, positions: np.ndarray) -> float:
    """The largest difference (m) between the flown and the cached positions (inf when the
    episode ended early or the shapes differ)."""
    if run.positions_m is None or run.positions_m.shape != positions.shape:
        return math.inf
    return float(np.max(np.abs(run.positions_m - positions)))


def _replay_mismatch(entry: str, err: float) -> None:
    warnings.warn(f"cache entry {entry}: its replay misses its own positions by {err:.3g} m (more than "
                  f"{REPLAY_TOL_M:g} m): recomputing it and replacing it", stacklevel=3)


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load a learned policy's checkpoint folder (``policy.zip`` + ``policy.json``) with
    :func:`agents.learn.policy_io.load_policy`.

    Raises:
        EvaluationError: a missing folder or file, a ``policy.json`` that
            :func:`agents.learn.policy_io.read_policy_meta` rejects, an ``obs_version`` the environment
            lacks, a model that cannot be loaded.
    """
    from agents.learn.policy_io import PolicyFormatError, load_policy

    d = Path(path)
    if not d.is_dir():
        raise EvaluationError(f"checkpoint {d}: no such folder")
    for name in (POLICY_ZIP, POLICY_JSON):
        if not (d / name).is_file():
            raise EvaluationError(f"checkpoint {d}: {name} missing (a checkpoint holds {POLICY_ZIP} and {POLICY_JSON})")
    try:
        model, meta = load_policy(d)
    except PolicyFormatError as exc:
        raise EvaluationError(f"checkpoint {d}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a corrupt or foreign zip: SB3 raises many kinds
        raise EvaluationError(f"checkpoint {d}: cannot load {POLICY_ZIP} ({type(exc).__name__}: {exc})") from None
    ov = meta.get("obs_version")
    if ov not in env_obs_versions():
        raise EvaluationError(f"checkpoint {d}: obs_version {ov}: this environment offers observation version(s) "
                              f"{list(env_obs_versions())}")
    return Checkpoint(path=d, model=model, meta=dict(meta))


def _policy_agent(ck: Checkpoint, deterministic: bool) -> Any:
    """The acting adapter of a checkpoint (:class:`agents.learn.policy_io.PolicyAgent`)."""
    from agents.learn.policy_io import PolicyAgent

    return PolicyAgent(ck.model, ck.meta, deterministic=deterministic)


# --------------------------------------------------------------------------------------------
# The methods
# --------------------------------------------------------------------------------------------


def _planner(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    if spec.kind in ctx.failures:
        return [Run(spec.name, spec.kind, 0, status="failed", reason=ctx.failures[spec.kind])]
    settings = ctx.config.planner.planner_settings(ctx.config.source_dir)
    refresh = False
    while True:
        try:
            p, hit = cached_plan(ctx.world, settings, ctx.cache_dir, refresh=refresh)
        except NoPlanError as exc:
            return [Run(spec.name, spec.kind, 0, status="failed", reason=f"no plan: {exc}")]
        env = make_env(ctx.world, link_mode=ctx.config.env.link_mode, r_con_m=p.r_con_m)
        run = _fly(ctx, spec, 0, ReplayPolicy(p.to_actions(ctx.world.scenario)), env)
        err = _replay_error(run, p.positions_m)
        if not hit or err <= REPLAY_TOL_M:
            break
        _replay_mismatch(planner_cache_key(ctx.world, settings), err)
        refresh = True
    run.decision_s = np.zeros(0)
    run.episode_compute_s = run.planner_wall_s = float(p.total_time_s)
    run.meta.update(cache_hit=hit, termination=p.termination, converged=p.converged,
                    plan_J_itm=p.j_itm, plan_chain_steps_itm=p.itm_chain_steps, replay_error_m=err)
    return [run]


def _receding(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    if spec.kind in ctx.failures:
        return [Run(spec.name, spec.kind, 0, status="failed", reason=ctx.failures[spec.kind])]
    sc = ctx.world.scenario
    names = [f"uav_{k}" for k in range(sc.n_uavs)]
    refresh = False
    while True:
        try:
            r, hit = cached_receding(ctx.world, ctx.config, ctx.cache_dir, refresh=refresh)
        except ExpertError as exc:
            return [Run(spec.name, spec.kind, 0, status="failed", reason=f"no plan: {exc}")]
        a = actions_from_velocities(r["velocities_mps"], sc.uav_array("v_max_mps"))
        actions = [{names[k]: a[i, k].copy() for k in range(sc.n_uavs)} for i in range(a.shape[0])]
        env = make_env(ctx.world, link_mode=ctx.config.env.link_mode, r_con_m=r["r_con_m"])
        run = _fly(ctx, spec, 0, ReplayPolicy(actions), env)
        err = _replay_error(run, r["positions_m"])
        if not hit or err <= REPLAY_TOL_M:
            break
        _replay_mismatch(receding_cache_key(ctx.world, ctx.config) + ".npz", err)
        refresh = True
    run.decision_s = np.asarray(r["label_seconds"], dtype=np.float64)
    run.episode_compute_s = float(run.decision_s.sum())
    run.meta.update(cache_hit=hit, termination=r["status"].get("termination"), replay_error_m=err)
    return [run]


def _heuristic(make: Callable[[], Any]) -> Callable[[MethodSpec, MethodContext], list[Run]]:
    def method(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
        env = make_env(ctx.world, link_mode=ctx.config.env.link_mode)
        return [_fly(ctx, spec, 0, make(), env)]

    return method


def _placement(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    env = make_env(ctx.world, link_mode=ctx.config.env.link_mode)
    run = _fly(ctx, spec, 0, PlacementFlightPolicy(), env)
    pl = ctx.world.placement
    run.episode_compute_s += float(pl.seconds)  # the search is part of the method's work
    run.meta.update(placement_found=bool(pl.found), placement_search_s=float(pl.seconds))
    return [run]


def _random(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    return [_fly(ctx, spec, s, RandomPolicy(s), make_env(ctx.world, link_mode=ctx.config.env.link_mode))
            for s in spec.seed_list()]


def _policy(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    runs = []
    for i, raw in enumerate(spec.checkpoint_list()):
        path = ctx.config.resolve(raw).resolve()
        ck = ctx.checkpoints.get(path)
        if ck is None:
            ck = ctx.checkpoints[path] = load_checkpoint(path)
        seed = ck.training_seed if ck.training_seed is not None else i
        env = make_env(ctx.world, link_mode=ctx.config.env.link_mode, obs_version=ck.obs_version,
                       env_kwargs=ck.meta.get("env") or {})
        agent = env.possible_agents[0]
        want, got = tuple(ck.model.observation_space.shape), tuple(env.observation_space(agent).shape)
        if want != got:
            env.close()
            runs.append(Run(spec.name, spec.kind, seed, status="failed",
                            reason=f"checkpoint {path.name} expects observations of shape {want}, the env gives {got} "
                                   f"for {ctx.world.scenario.n_uavs} UAVs (obs_version {ck.obs_version})",
                            meta={"checkpoint": str(path)}))
            continue
        run = _fly(ctx, spec, seed, _policy_agent(ck, spec.deterministic), env)
        run.meta.update(checkpoint=str(path), obs_version=ck.obs_version, algo=ck.meta.get("algo"))
        runs.append(run)
    return runs


METHODS: Mapping[str, Callable[[MethodSpec, MethodContext], list[Run]]] = MappingProxyType({
    "planner": _planner,
    "receding": _receding,
    "placement": _placement,
    "straight_line": _heuristic(StraightLineRelayPolicy),
    "hover": _heuristic(HoverPolicy),
    "random": _random,
    "policy": _policy,
})
"""Method kind -> ``f(spec, ctx) -> list[Run]`` (read-only)."""


def run_method(spec: MethodSpec, ctx: MethodContext) -> list[Run]:
    """Fly ``ctx``'s scenario with ``spec``'s method: one :class:`Run` per seed / checkpoint.

    Raises:
        EvaluationError: a checkpoint that cannot be used (missing, bad ``policy.json``, an
            ``obs_version`` the env lacks); a scenario the planner finds no plan for is a failed
            run, not an error.
    """
    return METHODS[spec.kind](spec, ctx)
