"""Single-agent and vectorised views of :class:`envs.relay_env.RelayEnv` for standard RL libraries.

Two views, both built on the ParallelEnv (``envs.relay_env.parallel_env``) and nothing else:

:class:`CentralisedRelayEnv` (``gymnasium.Env``)
    One centralised controller flies every UAV. Action ``Box(-1, 1, (3 n_p,), float32)``: the
    per-agent actions of ``uav_0, uav_1, ...`` concatenated (``a.reshape(n_p, 3)[k]`` goes to
    ``uav_k``; the same ``v / V_max`` semantics and projection onto the MILP's speed set as the
    parallel env). Observation, chosen by ``observation=``:

    * ``"concat"`` (default): the per-agent observations of ``uav_0 .. uav_{n_p-1}`` concatenated,
      ``(n_p * obs_dim,)`` with the per-agent bounds tiled. This is a superset of ``state()``: it
      holds every UAV's position, velocity and height, every hop's margin (agent ``k`` sees hops
      ``2k .. 2k+3``, together all ``2 (n_p + 1)``), the stations (through ``to_prev`` of ``uav_0``
      and ``to_next`` of the last UAV), ``chain_up`` and ``time_left`` -- and also the terrain
      look-ahead, which ``state()`` lacks and a controller needs to avoid the ground.
    * ``"state"``: the env's global :meth:`RelayEnv.state` (``state_space``), shorter.

    Reward: the team reward, once (not summed over agents), so an episode's return equals
    ``score.episode_return(link_mode)`` of :func:`envs.mission.evaluate.score`. ``terminated`` /
    ``truncated``: whether any agent was terminated / truncated (they end together; both can be
    True when a crash happens on the last step). ``info``: the per-step info the parallel env gives
    every agent (``positions_m``, ``costs``, ``violations``, ``chain_up``, ...), without the
    per-agent ``agent`` / ``agent_index`` keys. ``reset(seed=...)`` calls ``super().reset(seed)`` (so
    ``np_random`` is seeded, as the gymnasium checker wants) and passes the seed to the parallel env.
    Registered as :data:`GYM_ID` (``gymnasium.make("skyrelay/CentralisedRelay-v0", link_mode=...)``).
    ``gymnasium.utils.env_checker.check_env(gymnasium.make(GYM_ID).unwrapped)`` passes with no
    warning but one that cannot be avoided on a headless machine: RelayEnv's ``human`` mode says
    there is no display (tests/test_wrappers.py; without the registered spec the checker also
    warns that it cannot try the other render modes).

:func:`sb3_vec_env` (a Stable-Baselines3 ``VecEnv``)
    Shared-parameter training: every agent of every parallel env is one SB3 env slot (slot
    ``j`` = agent ``j % n_p`` of copy ``j // n_p``), so one policy network is trained on all UAVs'
    experience; agents tell themselves apart by the ``chain_index`` feature of their observation.
    The team reward is the same number in every slot of one copy (do not add the slots up: a
    copy's return is any one slot's return). Two back ends, same seeding convention, and (tested)
    the same observations for the same seed:

    * ``backend="native"`` (the default): :class:`RelayVecEnv`, about 150 lines here. Auto-reset
      after the episode's last step, ``terminal_observation`` in that step's info of every slot,
      ``reset_infos``, a working ``seed(s)`` (copy ``e`` is reset with ``s + e``; SB3's
      ``PPO(seed=...)`` calls it), ``set_options``, ``get_attr`` / ``set_attr`` / ``env_method``
      (per slot, forwarded to the slot's copy), black death for agents that would leave before
      the others (zero observation, reward 0; RelayEnv ends all agents together, so this never
      fires there). Copies share one immutable ``Scenario`` (and so the terrain, ITM link model
      and cached arrays) when built from the same scenario object.
    * ``backend="supersuit"``: the standard route, ``pettingzoo_env_to_vec_env_v1`` ->
      ``concat_vec_envs_v1(..., base_class="stable_baselines3")``, wrapped by
      :class:`SeededSB3VecEnv`, because with SuperSuit 3.11 + SB3 2.9 the concatenated vec env has
      no ``seed`` (``PPO(seed=0)`` raises ``AttributeError: 'ConcatVecEnv' object has no attribute
      'seed'``) and no working ``get_attr`` / ``env_method`` / ``set_options``. The wrapper stores
      the seed and hands it to the next ``ConcatVecEnv.reset(seed=...)``, which resets copy ``e``
      with ``seed + e`` (the native convention too). ``black_death_v3`` is *not* used: in 3.11 it
      computes ``env_is_done = (terminations & truncations).all()`` (AND, fixed upstream by
      SuperSuit PR #265), so an episode that ends by truncation never ends and the next step hits a
      finished RelayEnv (``RuntimeError``). It is not needed: RelayEnv ends all agents together.

    Why native by default (measured by ``bench/bench_env.py``: paper scenario, 4 copies = 8
    slots, random actions, 2-core Xeon): (1) it is faster, 10.8k agent-steps/s with ITM and
    27.8k in proxy mode without ITM, against SuperSuit's 7.9k and 16.4k (SuperSuit's per-step
    ``concatenate`` / ``iterate`` over spaces and dict rebuilding cost more than the env does in
    proxy mode); (2) it works with SB3 as is, without patching around missing methods; (3) its
    copies share one immutable ``Scenario`` (terrain, link model, cached arrays), while
    ``concat_vec_envs_v1`` deep-copies the env with cloudpickle (8 copies: +75 MB against +83 MB;
    the first environment's ~75 MB are mostly compiled kernels, shared either way). The SuperSuit
    route stays available, tested to give the same observations, rewards and dones.

    Episode ends: ``dones[j] = terminated or truncated``. At the horizon ``N`` the episode is over
    for good (the task -- the paper's objective -- is defined over exactly N steps, and
    ``time_left`` is observed), so by default no ``TimeLimit.truncated`` is set and SB3 does not
    bootstrap past the horizon. ``truncation_bootstrap=True`` sets ``TimeLimit.truncated`` on
    truncation (not termination) for the usual infinite-horizon reading. SuperSuit never sets it.

Stable-Baselines3 (and so torch, ~3 s to import) and SuperSuit are imported only when a vec env is
first built (or ``RelayVecEnv`` / ``SeededSB3VecEnv`` is first accessed as a module attribute), so
``from envs.wrappers import CentralisedRelayEnv`` stays light. ``envs`` does not import
``baselines`` or ``agents``.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces

from envs.core.command import actions_from_velocities
from envs.relay_env import RelayEnv, parallel_env

__all__ = ["CentralisedRelayEnv", "RelayVecEnv", "SeededSB3VecEnv", "sb3_vec_env", "VEC_BACKENDS", "GYM_ID"]

VEC_BACKENDS = ("native", "supersuit")
_AGENT_KEYS = ("agent", "agent_index")

GYM_ID = "skyrelay/CentralisedRelay-v0"
"""Gymnasium id of :class:`CentralisedRelayEnv`: ``gymnasium.make(GYM_ID, link_mode="proxy")``
(keyword arguments as :class:`CentralisedRelayEnv`). The env ends itself at the horizon, so no
``max_episode_steps`` is registered."""


def _make_parallel(env_kwargs: dict[str, Any]) -> RelayEnv:
    return parallel_env(**env_kwargs)


# ============================================================================================
# Single-agent, centralised view
# ============================================================================================


class CentralisedRelayEnv(gymnasium.Env):
    """One controller for all UAVs (see the module docstring).

    Args:
        par_env: an existing :class:`RelayEnv` to wrap; if None one is built from ``env_kwargs``.
        observation: ``"concat"`` (per-agent observations concatenated; default) or ``"state"``.
        **env_kwargs: keyword arguments of :class:`RelayEnv` (``scenario``, ``link_mode``,
            ``render_mode``, ``randomize_starts``, ...), when ``par_env`` is None.
    """

    metadata = {"render_modes": list(RelayEnv.metadata["render_modes"]), "render_fps": RelayEnv.metadata["render_fps"]}

    def __init__(self, par_env: RelayEnv | None = None, *, observation: str = "concat", **env_kwargs: Any) -> None:
        if observation not in ("concat", "state"):
            raise ValueError(f"observation must be 'concat' or 'state', got {observation!r}")
        if par_env is not None and env_kwargs:
            raise ValueError("pass either par_env or RelayEnv keyword arguments, not both")
        self.par_env: RelayEnv = par_env if par_env is not None else _make_parallel(env_kwargs)
        self.observation_mode = observation
        self.render_mode = self.par_env.render_mode
        self.agents_order: list[str] = list(self.par_env.possible_agents)
        n = len(self.agents_order)
        self.n_uavs = n
        if observation == "concat":
            boxes = [self.par_env.observation_space(a) for a in self.agents_order]
            low = np.concatenate([b.low for b in boxes]).astype(np.float32)
            high = np.concatenate([b.high for b in boxes]).astype(np.float32)
            self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        else:
            s = self.par_env.state_space
            self.observation_space = spaces.Box(low=s.low.copy(), high=s.high.copy(), dtype=np.float32)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(3 * n,), dtype=np.float32)

    # ---- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.par_env.reset(seed=seed, options=options)
        return self._observe(obs), self._info(infos)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.size != 3 * self.n_uavs:
            raise ValueError(f"action must have 3 n_p = {3 * self.n_uavs} values, got shape {a.shape}")
        a = a.reshape(self.n_uavs, 3)
        actions = {agent: a[k] for k, agent in enumerate(self.agents_order)}
        obs, rewards, terms, truncs, infos = self.par_env.step(actions)
        first = self.agents_order[0]
        reward = float(rewards[first])
        terminated = bool(any(terms.values()))
        truncated = bool(any(truncs.values()))
        return self._observe(obs), reward, terminated, truncated, self._info(infos)

    def render(self):
        return self.par_env.render()

    def close(self) -> None:
        self.par_env.close()

    # ---- helpers ---------------------------------------------------------------------------
    @property
    def scenario(self):
        """The scenario in use (may change at reset with a sampler)."""
        return self.par_env.scenario

    def actions_for_velocities(self, velocities_mps: np.ndarray) -> np.ndarray:
        """Float64 flat action ``(3 n_p,)`` that commands velocities ``(n_p, 3)`` (e.g. a plan's)."""
        v = np.asarray(velocities_mps, dtype=np.float64).reshape(self.n_uavs, 3)
        return actions_from_velocities(v, self.par_env.world.arrays.v_max).reshape(-1)

    def _observe(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self.observation_mode == "state":
            return self.par_env.state()
        return np.concatenate([obs[a] for a in self.agents_order]).astype(np.float32, copy=False)

    def _info(self, infos: dict[str, dict]) -> dict[str, Any]:
        d = dict(infos[self.agents_order[0]])
        for k in _AGENT_KEYS:
            d.pop(k, None)
        return d


if GYM_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ID, entry_point=f"{__name__}:CentralisedRelayEnv")


# ============================================================================================
# Shared-parameter SB3 vec envs. Stable-Baselines3 (and so torch, ~3 s) is imported only when one
# of these is first used: ``from envs.wrappers import CentralisedRelayEnv`` stays light.
# ``RelayVecEnv`` and ``SeededSB3VecEnv`` are module attributes built on first access.
# ============================================================================================


def __getattr__(name: str):  # PEP 562: lazy classes
    if name == "RelayVecEnv":
        return _native_class()
    if name == "SeededSB3VecEnv":
        return _supersuit_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _slots(indices, num_envs: int) -> list[int]:
    if indices is None:
        return list(range(num_envs))
    if isinstance(indices, (int, np.integer)):
        return [int(indices)]
    return [int(i) for i in indices]


@functools.lru_cache(maxsize=1)
def _native_class() -> type:
    from stable_baselines3.common.vec_env import VecEnv

    class RelayVecEnv(VecEnv):
        """Every agent of every parallel env copy is one SB3 slot (see the module docstring).

        Args:
            env_fns: callables, each returning a fresh :class:`RelayEnv` (or any PettingZoo
                ParallelEnv whose agents all have the same Box spaces).
            truncation_bootstrap: set ``TimeLimit.truncated`` on truncation so that SB3 bootstraps.
        """

        def __init__(self, env_fns: Sequence[Callable[[], Any]], *, truncation_bootstrap: bool = False) -> None:
            if not env_fns:
                raise ValueError("need at least one environment")
            self.par_envs = [fn() for fn in env_fns]
            first = self.par_envs[0]
            self.possible_agents: list[str] = list(first.possible_agents)
            obs_space = first.observation_space(self.possible_agents[0])
            act_space = first.action_space(self.possible_agents[0])
            for e in self.par_envs:
                if list(e.possible_agents) != self.possible_agents:
                    raise ValueError("all environment copies must have the same agents")
                for a in e.possible_agents:
                    if e.observation_space(a) != obs_space or e.action_space(a) != act_space:
                        raise ValueError(
                            f"agent {a!r}: spaces differ from the first agent's; shared parameters need equal spaces"
                        )
            self.n_agents = len(self.possible_agents)
            self.n_copies = len(self.par_envs)
            self.truncation_bootstrap = bool(truncation_bootstrap)
            self._obs = np.zeros((self.n_copies * self.n_agents, *obs_space.shape), dtype=obs_space.dtype)
            self._actions: np.ndarray | None = None
            super().__init__(self.n_copies * self.n_agents, obs_space, act_space)

        # ---- VecEnv API --------------------------------------------------------------------
        def seed(self, seed: int | None = None) -> list[int | None]:
            """Copy ``e`` is reset with ``seed + e`` at the next :meth:`reset` (its slots report it)."""
            if seed is None:
                seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
            self._seeds = [int(seed) + j // self.n_agents for j in range(self.num_envs)]
            return list(self._seeds)

        def reset(self):
            for e, env in enumerate(self.par_envs):
                j0 = e * self.n_agents
                obs, infos = env.reset(seed=self._seeds[j0], options=self._options[j0] or None)
                self._store(e, obs, infos)
            self._reset_seeds()
            self._reset_options()
            return self._obs.copy()

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self):
            if self._actions is None:
                raise RuntimeError("step_wait() without step_async()")
            acts = self._actions.reshape(self.num_envs, *self.action_space.shape)
            self._actions = None
            rewards = np.zeros(self.num_envs, dtype=np.float32)
            dones = np.zeros(self.num_envs, dtype=bool)
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            for e, env in enumerate(self.par_envs):
                j0 = e * self.n_agents
                live = set(env.agents)
                act = {a: acts[j0 + k] for k, a in enumerate(self.possible_agents) if a in live}
                obs, rews, terms, truncs, step_infos = env.step(act)
                for k, a in enumerate(self.possible_agents):
                    j = j0 + k
                    if a not in rews:  # black death: the agent left before the others
                        self._obs[j] = 0
                        continue
                    rewards[j] = rews[a]
                    term, trunc = bool(terms[a]), bool(truncs[a])
                    info = step_infos.get(a, {})  # a fresh dict per agent and step (RelayEnv)
                    self._obs[j] = obs[a]
                    if term or trunc:
                        dones[j] = True
                        info["terminal_observation"] = np.array(obs[a], copy=True)
                        if self.truncation_bootstrap:
                            info["TimeLimit.truncated"] = trunc and not term
                    infos[j] = info
                if not env.agents:  # the copy's episode is over: auto-reset, its seed stream continues
                    obs, reset_infos = env.reset(options=self._options[j0] or None)
                    self._store(e, obs, reset_infos)
            return self._obs.copy(), rewards, dones, infos

        def _store(self, e: int, obs: dict[str, np.ndarray], infos: dict[str, dict]) -> None:
            for k, a in enumerate(self.possible_agents):
                j = e * self.n_agents + k
                self._obs[j] = obs[a] if a in obs else 0
                self.reset_infos[j] = infos.get(a, {})

        def close(self) -> None:
            for env in self.par_envs:
                env.close()

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            return [getattr(self.par_envs[j // self.n_agents], attr_name) for j in _slots(indices, self.num_envs)]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            for e in sorted({j // self.n_agents for j in _slots(indices, self.num_envs)}):
                setattr(self.par_envs[e], attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
            """Calls the method once per copy; every requested slot of that copy gets the result."""
            done: dict[int, Any] = {}
            out = []
            for j in _slots(indices, self.num_envs):
                e = j // self.n_agents
                if e not in done:
                    done[e] = getattr(self.par_envs[e], method_name)(*method_args, **method_kwargs)
                out.append(done[e])
            return out

        def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
            return [isinstance(self.par_envs[j // self.n_agents], wrapper_class) for j in _slots(indices, self.num_envs)]

        def get_images(self) -> Sequence[np.ndarray | None]:
            return [env.render() for env in self.par_envs]

    RelayVecEnv.__module__, RelayVecEnv.__qualname__ = __name__, "RelayVecEnv"
    return RelayVecEnv


@functools.lru_cache(maxsize=1)
def _supersuit_class() -> type:
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededSB3VecEnv(SB3VecEnvWrapper):
        """SuperSuit's ``SB3VecEnvWrapper`` with a working ``seed`` / ``set_options`` / ``get_attr``
        / ``env_method``.

        ``seed(s)`` stores ``s``; the next ``reset()`` calls ``ConcatVecEnv.reset(seed=s)``, which
        resets copy ``e`` with ``s + e`` (SuperSuit's own convention, the same as the native one).
        """

        def __init__(self, venv, n_agents: int) -> None:
            super().__init__(venv)
            self.n_agents = int(n_agents)
            self._pending_seed: int | None = None
            self._pending_options: dict | None = None
            self.metadata = {"render_modes": [] if self.render_mode is None else [self.render_mode]}

        def seed(self, seed: int | None = None) -> list[int | None]:
            if seed is None:
                seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
            self._pending_seed = int(seed)
            return [int(seed) + j // self.n_agents for j in range(self.num_envs)]

        def set_options(self, options=None) -> None:
            if isinstance(options, (list, tuple)):
                options = options[0] if options else None
            self._pending_options = options or None

        def reset(self, seed=None, options=None):
            if seed is not None:
                self._pending_seed = int(seed)
            s, self._pending_seed = self._pending_seed, None
            o = options if options is not None else self._pending_options
            self._pending_options = None
            observations, self.reset_infos = self.venv.reset(seed=s, options=o)
            return observations

        def _par_env(self, j: int):
            return self.venv.vec_envs[j // self.n_agents].par_env.unwrapped

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            return [getattr(self._par_env(j), attr_name) for j in _slots(indices, self.num_envs)]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            for j in _slots(indices, self.num_envs):
                setattr(self._par_env(j), attr_name, value)

        def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
            return [getattr(self._par_env(j), method_name)(*args, **kwargs) for j in _slots(indices, self.num_envs)]

    SeededSB3VecEnv.__module__, SeededSB3VecEnv.__qualname__ = __name__, "SeededSB3VecEnv"
    return SeededSB3VecEnv


def _supersuit_vec_env(n_envs: int, env_kwargs: dict[str, Any]):
    import supersuit as ss

    par = _make_parallel(env_kwargs)
    n_agents = len(par.possible_agents)
    # No black_death_v3: in SuperSuit 3.11 it ANDs terminations with truncations
    # (``env_is_done = (terminations & truncations).all()``), so an episode that is only truncated
    # never ends and the next step hits a finished RelayEnv (fixed upstream, SuperSuit PR #265).
    # RelayEnv ends all agents together, which is what MarkovVectorEnv without black death needs.
    vec = ss.pettingzoo_env_to_vec_env_v1(par)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")
    return _supersuit_class()(vec.venv, n_agents)


# ============================================================================================
# Factory
# ============================================================================================


def sb3_vec_env(
    n_envs: int = 1,
    seed: int | None = None,
    *,
    backend: str = "native",
    truncation_bootstrap: bool = False,
    monitor: bool = False,
    **env_kwargs: Any,
):
    """A Stable-Baselines3 ``VecEnv`` for shared-parameter training on :class:`RelayEnv`.

    Args:
        n_envs: parallel env copies; the vec env has ``n_envs * n_p`` slots (one per agent).
        seed: if given, the first ``reset()`` resets copy ``e`` with ``seed + e`` (SB3's
            ``PPO(seed=...)`` re-seeds the same way through ``seed()``).
        backend: ``"native"`` (:class:`RelayVecEnv`, default) or ``"supersuit"``.
        truncation_bootstrap: native only; see the module docstring (default False: the horizon
            ends the task).
        monitor: wrap in SB3's ``VecMonitor`` (``info["episode"]`` with the return per slot).
        **env_kwargs: keyword arguments of :class:`RelayEnv` (``scenario``, ``link_mode``, ...).
            Pass a ``Scenario`` object rather than a path so that the copies share it.
    """
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if backend not in VEC_BACKENDS:
        raise ValueError(f"backend must be one of {VEC_BACKENDS}, got {backend!r}")
    if "scenario" in env_kwargs and env_kwargs["scenario"] is not None and not hasattr(env_kwargs["scenario"], "n_uavs"):
        from envs.scenario.model import load_scenario

        env_kwargs = {**env_kwargs, "scenario": load_scenario(env_kwargs["scenario"])}  # load once, share
    if backend == "native":
        vec = _native_class()([lambda: _make_parallel(env_kwargs)] * n_envs, truncation_bootstrap=truncation_bootstrap)
    else:
        if truncation_bootstrap:
            raise ValueError("truncation_bootstrap is only supported by the native backend")
        vec = _supersuit_vec_env(n_envs, env_kwargs)
    if monitor:
        from stable_baselines3.common.vec_env import VecMonitor

        vec = VecMonitor(vec)
    if seed is not None:
        vec.seed(int(seed))
    return vec
