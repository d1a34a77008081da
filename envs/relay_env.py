"""The skyrelay PettingZoo environment: UAVs forming a radio relay chain over real terrain.

``parallel_env(**kwargs)`` (a :class:`RelayEnv`) and ``env(**kwargs)`` (its AEC form) build it; the
``_v1`` / ``_v2`` constructors fix the observation layout (:mod:`envs.observation`). Agents
``uav_0 .. uav_{n_p-1}`` in chain order (``uav_0`` next to the base station).

* **Actions**: ``Box(-1, 1, (3,), float32)`` per agent, the commanded velocity ``a V_max`` (m/s),
  projected onto the MILP's speed set (:mod:`envs.core.command`); ``p_{i+1} = p_i + dt v_i``.
  Finite values outside ``[-1, 1]`` are clipped and reported (``infos[a]["clipped"]``,
  ``clipped_steps``).
* **Observations**: float32 ``Box`` per agent, ``48 + K`` values in version 2 (any fleet),
  ``20 + 3 (n_p - 1) + K`` in version 1; :attr:`RelayEnv.observation_layout` names the slices.
  ``state()`` is the global state (``state_space``).
* **Reward**: one team reward per step, ``-(J_i + P_i)``: step ``i``'s share of the paper's
  objective (45) and the penalties of the rules (:mod:`envs.mission.charges`,
  :mod:`envs.mission.rules`); one agent's rewards summed over an episode equal
  ``score.episode_return(link_mode)`` of :func:`envs.mission.evaluate.score` on :meth:`RelayEnv.trajectory`.
* **Termination**: every agent is truncated after ``N`` steps; a ``terminate_on`` violation
  (default ``crash``) terminates every agent, and is charged the chain cost of the steps left.
* ``reset(seed=...)`` is deterministic from the seed and seeds every agent's action and observation
  space; an unknown ``options`` key is named in a :class:`ResetOptionWarning`; a step that raises
  leaves the episode unchanged.
* **Fleets**: the version-2 observation observes 1 to :data:`MAX_FLEET` UAVs (more are refused).

Keyword arguments, options, infos and every observation field: ``docs/environment.md``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from gymnasium import logger as gym_logger
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from envs.core.command import actions_from_velocities, command_step
from envs.mission.actions import validate_actions
from envs.mission.charges import step_charges
from envs.mission.rules import (
    MARGIN_CLIP_DB,
    PENALISED_VIOLATIONS,
    VIOLATIONS,
    ScenarioArrays,
    chain_rules,
    pair_collision_depth,
    resolve_r_con,
)
from envs.mission.trajectory import Trajectory
from envs.mission.world import World, as_world
from envs.observation import (
    DEFAULT_LOOKAHEAD_S,
    GEOM_CLIP,
    MAX_FLEET,
    NEIGHBOURS,
    OBS_VERSIONS,
    ObservationLayout,
    observation_size,
    observe,
    state_bounds,
)
from envs.scenario.model import Scenario, load_scenario

SAMPLER_TASKS = ("relay", "any")
"""The ``sampler`` strings: a scenario sampler of the env's fleet size posing the relay task, or any draw."""

__all__ = [
    "GEOM_CLIP",
    "MAX_FLEET",
    "NEIGHBOURS",
    "OBS_VERSIONS",
    "RelayEnv",
    "ResetOptionWarning",
    "env",
    "env_v1",
    "env_v2",
    "observation_size",
    "parallel_env",
    "parallel_env_v1",
    "parallel_env_v2",
]

class ResetOptionWarning(UserWarning):
    """A ``reset(options=...)`` key the environment does not know (ignored; see ``RelayEnv.RESET_OPTIONS``)."""


def _default_scenario() -> Scenario:
    """The paper scenario (loaded for each environment: no state is shared between instances)."""
    from envs.scenario.model import default_scenario

    return default_scenario()


def _as_world(s: World | Scenario | str | Path | None) -> World:
    """The world of a scenario given as a :class:`World`, a :class:`Scenario`, a YAML path or None
    (the paper's scenario)."""
    if s is None:
        return World(_default_scenario())
    if isinstance(s, (World, Scenario)):
        return as_world(s)
    if isinstance(s, (str, Path)):
        return World(load_scenario(s, check_terrain=False))
    raise TypeError(f"scenario must be a World, a Scenario or a path, got {type(s).__name__}")


class RelayEnv(ParallelEnv):
    """The relay-chain ParallelEnv (module docstring; every argument, option, info key and observation
    field in ``docs/environment.md``)."""

    metadata = {
        "render_modes": ["rgb_array", "human"],
        "name": "skyrelay_relay_v0",
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: World | Scenario | str | Path | None = None,
        *,
        link_mode: str = "itm",
        render_mode: str | None = None,
        r_con_m: Any = None,
        max_accel_mps2: float | Sequence[float] | None = None,
        terrain_lookahead_s: Sequence[float] = DEFAULT_LOOKAHEAD_S,
        terminate_on: Sequence[str] | None = None,
        randomize_starts: float = 0.0,
        sampler: Any = None,
        speed_tolerance: float = 0.0,
        itm_diagnostics: bool = True,
        link_model_factory: Callable[[Scenario], Any] | None = None,
        obs_version: int = 2,
    ) -> None:
        look = self._check_arguments(obs_version, link_mode, render_mode, terrain_lookahead_s, terminate_on,
                                     randomize_starts, speed_tolerance, sampler)
        self.link_mode = link_mode
        self.render_mode = render_mode
        self.obs_version = int(obs_version)
        self._r_con_arg = r_con_m
        self._terminate_arg = None if terminate_on is None else tuple(terminate_on)
        self._lookahead = look
        self._randomize = float(randomize_starts)
        self._sampler = sampler
        self._speed_tol = float(speed_tolerance)
        self._use_itm = link_mode == "itm" or bool(itm_diagnostics)
        self._link_factory = link_model_factory
        self._link_cache: dict[int, tuple[Scenario, Any]] = {}

        world = _as_world(scenario)
        self._n = world.scenario.n_uavs
        self._check_fleet(world.scenario, self.obs_version)
        self._accel_arg = max_accel_mps2
        self.possible_agents = [f"uav_{k}" for k in range(self._n)]
        self.agents: list[str] = []
        self._load(world)
        self._declare_spaces()

        n = self._n
        self._chain_index = np.arange(n) / (n - 1) if n > 1 else np.zeros(n)
        self._rng: np.random.Generator | None = None
        self._renderer = None
        self._t = 0
        self._started = False

    @classmethod
    def _check_arguments(cls, obs_version: int, link_mode: str, render_mode: str | None,
                         terrain_lookahead_s: Sequence[float], terminate_on: Sequence[str] | None,
                         randomize_starts: float, speed_tolerance: float, sampler: Any) -> np.ndarray:
        """Every constructor argument that can be wrong, checked before anything is built; returns the
        look-ahead times ``(K,)``, s.

        Raises:
            ValueError: a bad value (named). TypeError: a sampler without ``sample(seed)``.
        """
        if obs_version not in OBS_VERSIONS or isinstance(obs_version, bool):
            raise ValueError(f"obs_version must be one of {OBS_VERSIONS}, got {obs_version!r}")
        if link_mode not in ("itm", "proxy"):
            raise ValueError(f"link_mode must be 'itm' or 'proxy', got {link_mode!r}")
        if render_mode is not None and render_mode not in cls.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {cls.metadata['render_modes']}, got {render_mode!r}")
        look = np.asarray(terrain_lookahead_s, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(look)) or np.any(look <= 0):
            raise ValueError(f"terrain_lookahead_s must be positive times in seconds, got {terrain_lookahead_s}")
        if terminate_on is not None:
            bad = set(terminate_on) - set(VIOLATIONS)
            if bad:
                raise ValueError(f"terminate_on: unknown kind(s) {sorted(bad)}; choose from {VIOLATIONS}")
        if not (randomize_starts >= 0 and math.isfinite(randomize_starts)):
            raise ValueError(f"randomize_starts must be a radius >= 0 in metres, got {randomize_starts}")
        if not (speed_tolerance >= 0):
            raise ValueError(f"speed_tolerance must be >= 0, got {speed_tolerance}")
        if isinstance(sampler, str):
            if sampler not in SAMPLER_TASKS:
                raise ValueError(f"sampler must be one of {SAMPLER_TASKS} or an object with sample(seed), got {sampler!r}")
        elif sampler is not None and not callable(getattr(sampler, "sample", None)):
            raise TypeError("sampler must have a sample(seed) -> Scenario method")
        return look

    @staticmethod
    def _check_fleet(sc: Scenario, obs_version: int) -> None:
        """Refuse a fleet the observation cannot tell apart: version 2 encodes ``fleet_size = n_p /
        MAX_FLEET``, so it observes fleets of 1 to :data:`MAX_FLEET` UAVs.

        Raises:
            ValueError: ``obs_version`` 2 and more than :data:`MAX_FLEET` UAVs.
        """
        if obs_version == 2 and sc.n_uavs > MAX_FLEET:
            raise ValueError(f"scenario {sc.name!r} has {sc.n_uavs} UAVs; the version-2 observation "
                             f"(fleet_size = n_p / {MAX_FLEET}) observes fleets of 1 to {MAX_FLEET} UAVs: use fewer "
                             "UAVs or obs_version=1")

    def _declare_spaces(self) -> None:
        """The observation, action and state spaces: declared once, one object per agent (a
        scenario swapped in at reset has the same UAV count, so the spaces hold)."""
        layout = ObservationLayout.build(self.obs_version, self._n, self._lookahead.size)
        self._layout = layout
        self._obs_dim = layout.size
        self.observation_layout: dict[str, slice] = dict(layout.slices)
        self._obs_low, self._obs_high = layout.low, layout.high
        self._observation_spaces = {
            a: spaces.Box(low=layout.low.copy(), high=layout.high.copy(), dtype=np.float32) for a in self.possible_agents
        }
        self._action_spaces = {
            a: spaces.Box(low=-1.0, high=1.0, shape=(3,), dtype=np.float32) for a in self.possible_agents
        }
        # The same objects as dicts, for wrappers that read these attributes.
        self.observation_spaces = dict(self._observation_spaces)
        self.action_spaces = dict(self._action_spaces)
        self._state_low, self._state_high = state_bounds(self._n)
        self.state_space = spaces.Box(low=self._state_low, high=self._state_high, dtype=np.float32)

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    @property
    def scenario(self) -> Scenario:
        """The scenario in use (it may change at reset with a sampler or a ``scenario`` option)."""
        return self._sc

    @property
    def world(self) -> World:
        """The derived objects of the scenario in use (terrain, TIN, arrays, link model)."""
        return self._world

    @property
    def terrain_lookahead_s(self) -> tuple[float, ...]:
        """The look-ahead times (s) of the observation's ``lookahead`` field."""
        return tuple(float(t) for t in self._lookahead)

    @property
    def n_steps(self) -> int:
        """The horizon ``N`` of the scenario in use."""
        return self._N

    @property
    def speed_change_limit_mps(self) -> np.ndarray:
        """``(n_p,)`` the largest change per axis and step of the applied velocity (``max_accel_mps2``
        times ``dt``), m/s; negative: no limit. Not applied at step 0. A copy."""
        return self._accel_lim.copy()

    @property
    def speed_tolerance(self) -> float:
        """The ``speed_tolerance`` of the command pipeline (see the constructor's arguments)."""
        return self._speed_tol

    @property
    def step_index(self) -> int:
        """Steps taken in the current episode (time index ``i`` of the current positions)."""
        return self._t

    RESET_OPTIONS = ("scenario", "sampler", "randomize_starts")

    def _resolve_sampler(self, sampler: Any) -> Any:
        """``"relay"`` / ``"any"``: a :class:`~envs.scenario.sampler.ScenarioSampler` of this env's
        fleet size with that task (built once per task); anything else as it is."""
        if not isinstance(sampler, str):
            return sampler
        if sampler not in SAMPLER_TASKS:
            raise ValueError(f"options['sampler'] must be one of {SAMPLER_TASKS} or an object with sample(seed), "
                             f"got {sampler!r}")
        cache = self.__dict__.setdefault("_task_samplers", {})
        if sampler not in cache:
            from envs.scenario.sampler import SamplerConfig, ScenarioSampler

            cache[sampler] = ScenarioSampler(SamplerConfig(n_uavs=self._n, task=sampler))
        return cache[sampler]
    """The keys ``reset(options=...)`` accepts (``docs/environment.md``, *Episode*)."""

    def reset(self, seed: int | None = None, options: dict | None = None):
        options = self._check_options(options)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._seed_spaces(seed)
        elif self._rng is None:
            self._rng = np.random.default_rng()
        new_sc = None
        sampler = self._resolve_sampler(options.get("sampler", self._sampler))
        if "scenario" in options and options["scenario"] is not None:
            new_sc = options["scenario"]
            if not isinstance(new_sc, World) and new_sc is self._sc:
                new_sc = None  # the scenario in use: keep its world
        elif sampler is not None:
            if not callable(getattr(sampler, "sample", None)):
                raise TypeError("options['sampler'] must have a sample(seed) -> Scenario method")
            s = int(seed) if seed is not None else int(self._rng.integers(0, 2**63 - 1))
            new_sc = sampler.sample(s)
            if not isinstance(new_sc, Scenario):
                raise TypeError(f"sampler.sample returned {type(new_sc).__name__}, not a Scenario")
        if new_sc is not None and new_sc is not self._sc and new_sc is not self._world:
            new_world = _as_world(new_sc)
            if new_world.scenario.n_uavs != self._n:
                raise ValueError(
                    f"this environment has {self._n} UAV(s) (its spaces are fixed); the new scenario "
                    f"{new_world.scenario.name!r} has {new_world.scenario.n_uavs}. Make a new environment for a "
                    "different UAV count."
                )
            self._load(new_world)
        radius = float(options.get("randomize_starts", self._randomize))
        if not (radius >= 0 and math.isfinite(radius)):
            raise ValueError(f"randomize_starts must be a radius >= 0 in metres, got {radius}")

        n = self._n
        starts = self._w.starts.copy() if radius == 0 else self._perturbed_starts(radius)
        zeros = np.zeros((n, 3))
        self._pos[0] = starts
        self._P = self._pos[0]
        self._V = zeros
        self._t = 0
        self._clipped_steps = np.zeros(n, dtype=np.int64)
        obs, link, rules = self._evaluate_state(starts, zeros, 0)
        self._commit_link(0, link, rules)
        costs = {"drag": 0.0, "acceleration": 0.0, "gravity": 0.0, "chain": 0.0, "total": 0.0}
        pens = dict.fromkeys(PENALISED_VIOLATIONS, 0.0)
        infos = self._infos(0, starts, zeros, zeros.copy(), np.zeros(n, dtype=bool), link, rules, costs, pens,
                            0.0, 0.0, (), np.zeros(n, dtype=bool))
        self.agents = self.possible_agents[:]
        self._started = True
        return {a: obs[k] for k, a in enumerate(self.possible_agents)}, infos

    def _check_options(self, options: Any) -> dict[str, Any]:
        """The reset options as a dict; an unknown key is named in a :class:`ResetOptionWarning`
        (with the known ones) and ignored. A warning, not an error, because PettingZoo's own API
        tests (``parallel_api_test``, ``api_test``) reset with ``options={"options": 1}``; make it an
        error with ``warnings.simplefilter("error", ResetOptionWarning)``.

        Raises:
            TypeError: not a mapping.
        """
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise TypeError(f"reset(): options must be a dict with keys from {self.RESET_OPTIONS}, "
                            f"got {type(options).__name__}")
        unknown = sorted(str(k) for k in options if k not in self.RESET_OPTIONS)
        if unknown:
            warnings.warn(f"reset(): unknown option(s) {unknown} ignored; known options: "
                          f"{', '.join(self.RESET_OPTIONS)}", ResetOptionWarning, stacklevel=3)
        return {k: v for k, v in options.items() if k in self.RESET_OPTIONS}

    def _seed_spaces(self, seed: int) -> None:
        """Seed every agent's action and observation space from the reset seed, so that
        ``action_space(a).sample()`` after ``reset(seed=s)`` is the same in every process. The seeds
        come from ``SeedSequence(s).spawn``: streams independent of the episode's own generator."""
        children = np.random.SeedSequence(seed).spawn(2 * len(self.possible_agents))
        for k, a in enumerate(self.possible_agents):
            self._action_spaces[a].seed(int(children[2 * k].generate_state(1, np.uint64)[0]))
            self._observation_spaces[a].seed(int(children[2 * k + 1].generate_state(1, np.uint64)[0]))

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
        n, w, i = self._n, self._w, self._t
        agents = self.possible_agents

        # 1. Validate every action before touching any state.
        a_all = validate_actions(actions, agents)

        # 2. The command pipeline (envs.core.command), then eq. (2).
        cmd = np.empty((n, 3))
        v = np.empty((n, 3))
        projected = np.empty(n, dtype=np.bool_)
        bad = command_step(a_all, self._V, w.v_min, w.v_max, w.alpha_vel, w.vel_dirs,
                           self._accel_lim if i > 0 else self._no_accel_lim, self._speed_tol, cmd, v, projected)
        if bad >= 0:
            bad_agents = [agents[k] for k in range(n) if not np.all(np.isfinite(a_all[k]))]
            raise ValueError(f"step(): non-finite action (NaN or inf) for agent(s) {bad_agents}; the state is unchanged")
        clipped = np.any(np.abs(a_all) > 1.0, axis=1)  # finite values outside [-1, 1], clipped by command_step
        p_new = self._P + w.dt_s * v
        # Staged in the history slots after the current step: not part of the state until the commit.
        self._pos[i + 1] = p_new
        self._vel[i] = v

        # 3. Links, terrain, rules (envs.mission.rules), the step's charges (envs.mission.charges), observation.
        obs, link, rules = self._evaluate_state(p_new, v, i + 1)
        charges = step_charges(w, self._pos[i : i + 2], self._vel[i : i + 1], np.array([link["chain_up"]]),
                               rules["violation_flags"], step_offset=i,
                               v_prev_mps=self._vel[i - 1] if i > 0 else None, terminate_on=self._terminate_on)
        costs = charges.cost_terms.as_dict()
        pens, pen_total = charges.penalties, charges.penalty_total
        reward = -(costs["total"] + pen_total)
        ended_by = charges.terminated_by
        terminated = bool(ended_by)
        truncated = i + 1 >= self._N

        # 4. Commit.
        self._t = i + 1
        self._P = self._pos[i + 1]
        self._V = self._vel[i]
        self._commit_link(i + 1, link, rules)
        self._clipped_steps += clipped
        infos = self._infos(i + 1, p_new, v, cmd, projected, link, rules, costs, pens, pen_total, reward, ended_by,
                            clipped)
        observations = {a: obs[k] for k, a in enumerate(agents)}
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state vector, float32 within ``state_space`` (:func:`envs.observation.state_bounds`)."""
        if not self._started:
            raise RuntimeError("call reset() before state()")
        w = self._w
        p, v = self._P, self._V
        parts = (
            (2.0 * (p - w.area_lo) / self._extent - 1.0).ravel(),
            (v / w.v_max[:, None]).ravel(),
            (2.0 * (w.stations - w.area_lo) / self._extent - 1.0).ravel(),
            self._last_margins_obs,
            self._last_clearance / self._extent[2],
            [1.0 if self._last_chain else 0.0, (self._N - self._t) / self._N],
        )
        s = np.concatenate(parts).astype(np.float32)
        return np.clip(s, self._state_low, self._state_high, out=s)

    def render(self):
        if self.render_mode is None:
            gym_logger.warn(
                "You are calling render method without specifying any render mode. "
                "Pass render_mode='rgb_array' or 'human' to the constructor."
            )
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from envs.rendering.render import RelayRenderer

            self._renderer = RelayRenderer(self.render_mode)
        return self._renderer.render(self.render_data, fps=float(self.metadata.get("render_fps", 10)))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ public helpers
    def trajectory(self) -> Trajectory:
        """The episode so far: positions ``p_0..p_t`` and velocities ``v_0..v_{t-1}`` (copies)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        t = self._t
        return Trajectory(self._pos[: t + 1], self._vel[:t], self._w.dt_s)

    def actions_for_velocities(self, velocities_mps: np.ndarray) -> dict[str, np.ndarray]:
        """Float64 actions ``v / V_max`` that command the velocities ``(n_p, 3)`` (e.g. a MILP plan's ``v_i``)."""
        a = actions_from_velocities(np.asarray(velocities_mps, dtype=np.float64).reshape(self._n, 3), self._w.v_max)
        return {agent: a[k] for k, agent in enumerate(self.possible_agents)}

    @property
    def render_data(self) -> dict[str, Any]:
        """What the renderer draws (read-only views of the episode so far)."""
        t = self._t
        return {
            "scenario": self._sc,
            "arrays": self._w,
            "positions_m": self._pos[: t + 1],
            "margin_db": self._margin_hist[: t + 1],
            "chain_up": self._chain_hist[: t + 1],
            "clearance_m": self._clear_hist[: t + 1],
            "step": t,
            "n_steps": self._N,
            "link_mode": self.link_mode,
            "agents": self.possible_agents,
        }

    # ------------------------------------------------------------------ internals
    def _load(self, world: World) -> None:
        """Take the world's arrays (no pydantic access after this)."""
        # Everything that can fail comes first, so that a failed swap leaves the env as it was.
        sc = world.scenario
        w: ScenarioArrays = world.arrays
        r_con = resolve_r_con(self._r_con_arg, w.n_hops, w.n_steps, w.r_con_default)
        no_lim = np.full(self._n, -1.0)
        if self._accel_arg is None:
            lim = no_lim
        else:
            a = np.broadcast_to(np.asarray(self._accel_arg, dtype=np.float64), (self._n,))
            if not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise ValueError(f"max_accel_mps2 must be positive, got {self._accel_arg}")
            lim = np.ascontiguousarray(a * w.dt_s)
        link = self._link_model(world) if self._use_itm else None
        self._world = world
        self._sc = sc
        self._w = w
        self._N = w.n_steps
        self._n_hops = w.n_hops
        self._r_con = r_con
        self._r_con_t = np.ascontiguousarray(r_con.T)  # (N, n_hops): row i - 1 is step i
        self._terminate_on = self._terminate_arg if self._terminate_arg is not None else w.terminate_on
        self._extent = w.area_hi - w.area_lo
        self._no_accel_lim, self._accel_lim = no_lim, lim
        self._link = link
        if link is not None:
            self._l_max = np.array(link.l_max_db, dtype=np.float64).reshape(w.n_hops)
            self._l_max.flags.writeable = False
        big_n = w.n_steps
        self._pos = np.zeros((big_n + 1, self._n, 3))
        self._vel = np.zeros((big_n, self._n, 3))
        self._margin_hist = np.zeros((big_n + 1, w.n_hops))
        self._chain_hist = np.zeros(big_n + 1, dtype=bool)
        self._clear_hist = np.zeros((big_n + 1, self._n))
        self._look_pts = np.zeros((self._n * (1 + self._lookahead.size), 2))
        self._nodes = w.nodes(np.zeros((self._n, 3))).copy()  # rows 0 and -1: the stations
        self._P = self._pos[0]
        self._V = np.zeros((self._n, 3))

    def _link_model(self, world: World):
        if self._link_factory is None:
            return world.link_model
        sc = world.scenario
        hit = self._link_cache.get(id(sc))
        if hit is None or hit[0] is not sc:
            if len(self._link_cache) >= 8:
                self._link_cache.clear()
            hit = (sc, self._link_factory(sc))
            self._link_cache[id(sc)] = hit
        return hit[1]

    def _evaluate_state(self, p: np.ndarray, v: np.ndarray, t: int):
        """Links (one LinkModel call for every hop), terrain, rules and observation at positions
        ``p`` reached at time ``t`` with last velocity ``v``. Touches no state."""
        w, n = self._w, self._n
        # Ground under the UAVs and at the look-ahead points: one terrain call.
        pts = self._look_pts
        pts[:n] = p[:, :2]
        pts[n:] = (p[:, None, :2] + self._lookahead[None, :, None] * v[:, None, :2]).reshape(-1, 2)
        heights = w.terrain.height(pts[:, 0], pts[:, 1])
        # The rules of envs.mission.rules, for this one step.
        row = max(t, 1) - 1  # R_pqi is defined for i = 1..N; at reset the proxy uses step 1's radii
        r = self._r_con_t[row : row + 1]
        found = chain_rules(p.reshape(1, n, 3), heights[:n].reshape(1, n), w, r)
        rules = {
            "violation_flags": found["violation_flags"],
            "violations": dict(zip(VIOLATIONS, found["violation_flags"][:, 0])),
            "clearance_m": found["clearance_m"][0],
            "proxy_norm_m": found["proxy_norm_m"][0],
            "hop_up_proxy": found["hop_up_proxy"][0],
            "proxy_margin_db": found["proxy_margin_db"][0],
            "chain_up_proxy": bool(found["chain_up_proxy"][0]),
            "r_con_m": r[0].copy(),
        }
        link: dict[str, Any] = {}
        if self._link is not None:
            nodes = self._nodes
            nodes[1:-1] = p
            rep = self._link.evaluate(nodes)
            link["loss_db"] = rep.loss_db[0]
            link["l_max_db"] = self._l_max
            link["margin_db"] = rep.margin_db[0]
            link["itm_warnings"] = rep.warnings[0]
            link["hop_up_itm"] = rep.hop_up[0]
            link["chain_up_itm"] = bool(rep.chain_up[0])
        if self.link_mode == "itm":
            m, link["chain_up"] = link["margin_db"], link["chain_up_itm"]
        else:
            m, link["chain_up"] = rules["proxy_margin_db"], rules["chain_up_proxy"]
        link["margin_judged_db"] = m
        margins_obs = np.minimum(np.maximum(m, -MARGIN_CLIP_DB), MARGIN_CLIP_DB) / MARGIN_CLIP_DB  # np.clip, faster
        link["margins_obs"] = margins_obs
        obs = observe(self._layout, p, v, w.v_max, w.stations, w.area_lo, self._extent, heights, margins_obs,
                      link["chain_up"], (self._N - t) / self._N, self._chain_index,
                      np.empty((n, self._obs_dim), dtype=np.float32))
        return obs, link, rules

    def _commit_link(self, t: int, link: dict[str, Any], rules: dict[str, Any]) -> None:
        self._last_margins_obs = link["margins_obs"]
        self._last_chain = link["chain_up"]
        self._last_clearance = rules["clearance_m"]
        self._margin_hist[t] = link["margin_judged_db"]
        self._chain_hist[t] = link["chain_up"]
        self._clear_hist[t] = rules["clearance_m"]

    _ITM_KEYS = ("chain_up_itm", "hop_up_itm", "loss_db", "l_max_db", "margin_db", "itm_warnings")

    def _infos(self, t, p, v, cmd, projected, link, rules, costs, pens, pen_total, reward, ended_by, clipped):
        common = {
            "step": t,
            "positions_m": p.copy(),
            "velocities_mps": v.copy(),
            "commanded_mps": cmd,
            "projected": projected,
            "clipped": clipped,
            "clipped_steps": self._clipped_steps.copy(),
            "chain_up": link["chain_up"],
            "chain_up_proxy": rules["chain_up_proxy"],
            "hop_up_proxy": rules["hop_up_proxy"],
            "proxy_norm_m": rules["proxy_norm_m"],
            "r_con_m": rules["r_con_m"],
            "proxy_margin_db": rules["proxy_margin_db"],
            "costs": costs,
            "violations": rules["violations"],
            "clearance_m": rules["clearance_m"],
            "penalties": pens,
            "penalty_total": pen_total,
            "reward": reward,
            "terminated_by": ended_by,
        }
        if self._link is not None:
            for key in self._ITM_KEYS:
                common[key] = link[key]
        infos = {}
        for k, agent in enumerate(self.possible_agents):
            d = dict(common)
            d["agent"] = agent
            d["agent_index"] = k
            infos[agent] = d
        return infos

    def _perturbed_starts(self, radius: float) -> np.ndarray:
        """Starts moved by a seeded uniform offset in a ball of ``radius``; each stays valid (inside
        the area, outside no-fly boxes, ``d_TIN`` above the real terrain, clear of the UAVs placed
        before it), else after 100 tries it keeps its nominal start."""
        w, rng = self._w, self._rng
        out = w.starts.copy()
        r = self._r_con[:, :1].T
        for k in range(self._n):
            for _ in range(100):
                d = rng.normal(size=3)
                d *= radius * rng.random() ** (1.0 / 3.0) / max(float(np.linalg.norm(d)), 1e-300)
                c = w.starts[k] + d
                trial = out.copy()
                trial[k] = c
                ground = w.terrain.height(trial[:, 0], trial[:, 1])
                f = chain_rules(trial[None], ground[None], w, r)["violations"]
                clash = bool(np.any(pair_collision_depth(out[:k], c, w.collision_box) > 0.0))  # UAVs placed so far
                if not (f["area"][0, k] or f["no_fly"][0, k] or f["ground"][0, k] or clash):
                    out[k] = c
                    break
        return out


def parallel_env(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv (paper scenario, ITM on, no rendering by default); kwargs as :class:`RelayEnv`."""
    return RelayEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC version: ``parallel_to_aec(parallel_env(**kwargs))`` (includes ``OrderEnforcingWrapper``)."""
    return parallel_to_aec(parallel_env(**kwargs))


def _versioned(kwargs: dict[str, Any], version: int) -> dict[str, Any]:
    if kwargs.get("obs_version", version) != version:
        raise ValueError(f"this constructor builds obs_version={version}, got obs_version={kwargs['obs_version']}")
    return {**kwargs, "obs_version": version}


def parallel_env_v2(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv with the version-2 observation (fixed size for any fleet; the default)."""
    return RelayEnv(**_versioned(kwargs, 2))


def parallel_env_v1(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv with the version-1 observation (its size depends on ``n_p``; for models trained on it)."""
    return RelayEnv(**_versioned(kwargs, 1))


def env_v2(**kwargs: Any):
    """The AEC version of :func:`parallel_env_v2`."""
    return parallel_to_aec(parallel_env_v2(**kwargs))


def env_v1(**kwargs: Any):
    """The AEC version of :func:`parallel_env_v1`."""
    return parallel_to_aec(parallel_env_v1(**kwargs))
