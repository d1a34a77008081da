"""Shared-parameter Stable-Baselines3 vec envs over :class:`envs.relay_env.RelayEnv` (training only).

:func:`sb3_vec_env` builds a Stable-Baselines3 ``VecEnv`` in which every agent of every parallel
env copy is one SB3 env slot (slot ``j`` = agent ``j % n_p`` of copy ``j // n_p``), so one policy
network is trained on all UAVs' experience; agents tell themselves apart by the ``chain_index``
feature of their observation. The team reward is the same number in every slot of one copy (do not
add the slots up: a copy's return is any one slot's return). Two back ends, same seeding
convention, and (tested) the same observations for the same seed:

* ``backend="native"`` (the default): :class:`RelayVecEnv`. Auto-reset after the episode's last
  step, ``terminal_observation`` in that step's info of every slot, ``reset_infos``, a working
  ``seed(s)`` (copy ``e`` is reset with ``s + e``; SB3's ``PPO(seed=...)`` calls it),
  ``set_options``, ``get_attr`` / ``set_attr`` / ``env_method`` (per slot, forwarded to the slot's
  copy), black death for agents that would leave before the others (zero observation, reward 0;
  RelayEnv ends all agents together, so this never fires there). Copies share one immutable
  ``Scenario`` (and so the terrain, ITM link model and cached arrays) when built from the same
  scenario object.
* ``backend="supersuit"``: the standard route, ``pettingzoo_env_to_vec_env_v1`` ->
  ``concat_vec_envs_v1(..., base_class="stable_baselines3")``, wrapped by
  :class:`SeededSB3VecEnv`, because with SuperSuit 3.11 + SB3 2.9 the concatenated vec env has
  no ``seed`` (``PPO(seed=0)`` raises ``AttributeError: 'ConcatVecEnv' object has no attribute
  'seed'``) and no working ``get_attr`` / ``env_method`` / ``set_options``. The wrapper stores
  the seed and hands it to the next ``ConcatVecEnv.reset(seed=...)``, which resets copy ``e``
  with ``seed + e`` (the native convention too). ``black_death_v3`` is *not* used: in 3.11 it
  computes ``env_is_done = (terminations & truncations).all()`` (AND, fixed in SuperSuit
  after 3.11), so an episode that ends by truncation never ends and the next step hits a
  finished RelayEnv (``RuntimeError``). It is not needed: RelayEnv ends all agents together.

Why native by default: it is faster (``bench/bench_env.py``, figures in the README), it works
with SB3 as is, without patching around missing methods, and its copies share one immutable
``Scenario`` while ``concat_vec_envs_v1`` deep-copies the env with cloudpickle. The SuperSuit
route stays available, tested to give the same observations, rewards and dones.

Episode ends: ``dones[j] = terminated or truncated``. At the horizon ``N`` the episode is over
for good (the task -- the paper's objective -- is defined over exactly N steps, and
``time_left`` is observed), so by default no ``TimeLimit.truncated`` is set and SB3 does not
bootstrap past the horizon. ``truncation_bootstrap=True`` sets ``TimeLimit.truncated`` on
truncation (not termination) for the usual infinite-horizon reading. SuperSuit never sets it.

This module imports Stable-Baselines3 (and so torch) and SuperSuit; the environment package
``envs`` imports neither.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import supersuit as ss
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from envs.relay_env import RelayEnv, parallel_env

__all__ = ["RelayVecEnv", "SeededSB3VecEnv", "sb3_vec_env", "VEC_BACKENDS"]

VEC_BACKENDS = ("native", "supersuit")


def _make_parallel(env_kwargs: dict[str, Any]) -> RelayEnv:
    return parallel_env(**env_kwargs)


def _slots(indices, num_envs: int) -> list[int]:
    if indices is None:
        return list(range(num_envs))
    if isinstance(indices, (int, np.integer)):
        return [int(indices)]
    return [int(i) for i in indices]



class RelayVecEnv(VecEnv):
    """Every agent of every parallel env copy is one SB3 slot (see the module docstring of :mod:`agents.learn.vec_env`).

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


def _supersuit_vec_env(n_envs: int, env_kwargs: dict[str, Any]):
    par = _make_parallel(env_kwargs)
    n_agents = len(par.possible_agents)
    # No black_death_v3: in SuperSuit 3.11 it ANDs terminations with truncations
    # (``env_is_done = (terminations & truncations).all()``), so an episode that is only truncated
    # never ends and the next step hits a finished RelayEnv (fixed in SuperSuit after 3.11).
    # RelayEnv ends all agents together, which is what MarkovVectorEnv without black death needs.
    vec = ss.pettingzoo_env_to_vec_env_v1(par)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")
    return SeededSB3VecEnv(vec.venv, n_agents)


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
        vec = RelayVecEnv([lambda: _make_parallel(env_kwargs)] * n_envs, truncation_bootstrap=truncation_bootstrap)
    else:
        if truncation_bootstrap:
            raise ValueError("truncation_bootstrap is only supported by the native backend")
        vec = _supersuit_vec_env(n_envs, env_kwargs)
    if monitor:
        vec = VecMonitor(vec)
    if seed is not None:
        vec.seed(int(seed))
    return vec
