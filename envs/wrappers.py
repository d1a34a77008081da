"""The single-agent Gymnasium view of :class:`envs.relay_env.RelayEnv`, built on its ParallelEnv
(``envs.relay_env.parallel_env``) and nothing else:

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

The shared-parameter Stable-Baselines3 vec envs used for training live in :mod:`agents.learn.vec_env`
(the environment package does not import Stable-Baselines3, torch or SuperSuit).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from envs.core.command import actions_from_velocities
from envs.relay_env import RelayEnv, parallel_env

__all__ = ["CentralisedRelayEnv", "GYM_ID"]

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
