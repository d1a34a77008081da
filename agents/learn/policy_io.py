"""Saved relay policies: one folder per policy, whatever trained it (BC, DAgger, PPO, BC + PPO).

Checkpoint format 1 (``<dir>`` is any folder)::

    <dir>/policy.zip    stable_baselines3 PPO.save of the model (for BC / DAgger: a PPO model
                        whose ActorCriticPolicy holds the cloned weights)
    <dir>/policy.json   {"format": 1, "algo": "bc" | "dagger" | "ppo" | "bc_ppo",
                         "obs_version": 1 | 2,
                         "env": {RelayEnv keyword arguments the policy expects, e.g.
                                 "terrain_lookahead_s": [3, 9, 27], "link_mode": "itm"},
                         "config": {the training config}, "train_scenarios": [...]}

``train_scenarios`` (written by :mod:`agents.learn.runner`): one object per training scenario; from
demonstrations ``{"key", "scenario_name", "source" ("sampled" | "file"), "seed" (the sampler seed
of a sampled scenario), "scenario_sha256", "n_uavs", "terrain"}``, for PPO on scenario files
``{"scenario_name", "source": "file", "path"}``. A held-out suite is disjoint when no sampled seed
(and no ``scenario_sha256``) of it appears here.

``obs_version`` and ``env`` are what is needed to build an environment whose observations the
network understands: ``envs.relay_env.parallel_env(scenario=..., **env_kwargs(meta))``. Both files are
written atomically (a temporary name, then a rename), ``policy.zip`` first, so a folder whose
``policy.json`` exists holds a complete policy.

::

    from agents.learn.policy_io import load_policy, PolicyAgent
    model, meta = load_policy("runs/bc")
    agent = PolicyAgent(model, meta)               # or PolicyAgent.load("runs/bc")
    env = parallel_env(scenario=sc, **agent.env_kwargs)
    obs, infos = env.reset(seed=0); agent.reset(env)
    actions = agent.act(obs, infos)                # {agent: (3,) float64}
    batch = agent.act_batch(obs_matrix)            # (M, D) -> (M, 3)

:class:`PolicyAgent` follows the policy protocol of :func:`baselines.heuristics.run_episode`
(``reset(env)``, ``act(observations, infos)``), so the one evaluator scores learned policies
exactly as plans and heuristics.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from envs.core.fileio import read_json, write_atomic

__all__ = [
    "ALGOS",
    "POLICY_FORMAT",
    "POLICY_JSON",
    "POLICY_ZIP",
    "PolicyAgent",
    "PolicyFormatError",
    "check_observation_size",
    "env_kwargs",
    "load_policy",
    "read_policy_meta",
    "save_policy",
]

POLICY_FORMAT = 1
POLICY_ZIP = "policy.zip"
POLICY_JSON = "policy.json"
ALGOS = ("bc", "dagger", "ppo", "bc_ppo")
_REQUIRED = ("algo", "obs_version", "env", "config", "train_scenarios")
_ENV_KEYS = ("terrain_lookahead_s", "link_mode", "obs_version", "max_accel_mps2", "terminate_on", "itm_diagnostics")
"""RelayEnv keyword arguments a checkpoint may carry in ``env`` (what changes what the policy sees)."""


class PolicyFormatError(ValueError):
    """A policy folder that cannot be read or a metadata dict that cannot be saved; names the file
    and the reason."""


def _check_meta(meta: dict[str, Any]) -> dict[str, Any]:
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise PolicyFormatError(f"policy metadata lacks {missing}")
    if meta["algo"] not in ALGOS:
        raise PolicyFormatError(f"policy metadata: algo must be one of {ALGOS}, got {meta['algo']!r}")
    if meta["obs_version"] not in (1, 2):
        raise PolicyFormatError(f"policy metadata: obs_version must be 1 or 2, got {meta['obs_version']!r}")
    if not isinstance(meta["env"], dict):
        raise PolicyFormatError("policy metadata: env must be a mapping of RelayEnv keyword arguments")
    unknown = sorted(set(meta["env"]) - set(_ENV_KEYS))
    if unknown:
        raise PolicyFormatError(f"policy metadata: env has unknown RelayEnv argument(s) {unknown}; allowed {_ENV_KEYS}")
    if not isinstance(meta["train_scenarios"], list):
        raise PolicyFormatError("policy metadata: train_scenarios must be a list")
    return meta


def save_policy(model: Any, directory: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``model`` (an SB3 PPO) and ``meta`` as a checkpoint in ``directory`` (created).

    Args:
        model: ``stable_baselines3.PPO`` (anything with ``save(path)``).
        directory: the folder.
        meta: ``algo``, ``obs_version``, ``env``, ``config``, ``train_scenarios`` (``format`` is
            added); anything else is kept as is. Must be JSON-serialisable.

    Returns:
        The folder.

    Raises:
        PolicyFormatError: a required key is missing or invalid.
    """
    out = Path(directory)
    data = {"format": POLICY_FORMAT, **_check_meta(dict(meta))}
    data["format"] = POLICY_FORMAT
    text = json.dumps(data, indent=1, sort_keys=True, allow_nan=True).encode("utf-8")  # fails before any write
    out.mkdir(parents=True, exist_ok=True)
    tmp_zip = out / f".{POLICY_ZIP}.partial.zip"
    try:
        model.save(tmp_zip)
        tmp_zip.replace(out / POLICY_ZIP)
    finally:
        tmp_zip.unlink(missing_ok=True)
    write_atomic(out / POLICY_JSON, lambda fh: fh.write(text))
    return out


def read_policy_meta(directory: str | Path) -> dict[str, Any]:
    """``policy.json`` of a checkpoint folder, checked.

    Raises:
        PolicyFormatError: missing or unreadable file, another format, invalid fields, or no
            ``policy.zip`` beside it.
    """
    d = Path(directory)
    p = d / POLICY_JSON
    meta = read_json(p, error=PolicyFormatError, missing=f"{d} is not a policy checkpoint")
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise PolicyFormatError(f"{p}: policy format {got!r}, this code reads {POLICY_FORMAT}")
    try:
        _check_meta(meta)
    except PolicyFormatError as exc:
        raise PolicyFormatError(f"{p}: {exc}") from None
    if not (d / POLICY_ZIP).is_file():
        raise PolicyFormatError(f"{d / POLICY_ZIP}: missing")
    return meta


def load_policy(directory: str | Path, *, device: str = "cpu") -> tuple[Any, dict[str, Any]]:
    """``(model, meta)`` of a checkpoint: ``PPO.load(<dir>/policy.zip)`` and ``policy.json``,
    checked against each other (:func:`check_observation_size`).

    Raises:
        PolicyFormatError: see :func:`read_policy_meta`; ``policy.json``'s env settings give
            observations of another size than the network in ``policy.zip`` takes.
    """
    from stable_baselines3 import PPO

    meta = read_policy_meta(directory)
    model = PPO.load(Path(directory) / POLICY_ZIP, device=device)
    try:
        check_observation_size(meta, int(np.prod(model.observation_space.shape)))
    except PolicyFormatError as exc:
        raise PolicyFormatError(f"{Path(directory) / POLICY_JSON}: {exc}") from None
    return model, meta


def check_observation_size(meta: dict[str, Any], obs_dim: int) -> None:
    """Check that the env settings of ``meta`` (``obs_version``, ``env.terrain_lookahead_s``)
    build observations of the network's length ``obs_dim``: ``48 + K`` values in version 2,
    ``20 + 3 (n_p - 1) + K`` for some fleet ``n_p >= 1`` in version 1 (``K`` look-ahead times).

    Raises:
        PolicyFormatError: a look-ahead that is not a list of positive times, or a size that does
            not fit; the message names the field and both sizes.
    """
    from envs.observation import DEFAULT_LOOKAHEAD_S, observation_size

    look = (meta.get("env") or {}).get("terrain_lookahead_s", DEFAULT_LOOKAHEAD_S)
    if not isinstance(look, (list, tuple)) or not all(
            isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0 for t in look):
        raise PolicyFormatError(f"env.terrain_lookahead_s must be a list of positive times in seconds, got {look!r}")
    k, version = len(look), int(meta["obs_version"])
    if version == 2 and observation_size(1, k, 2) != obs_dim:
        raise PolicyFormatError(
            f"env.terrain_lookahead_s has {k} time(s), so obs_version 2 observations have "
            f"{observation_size(1, k, 2)} values, but the network in {POLICY_ZIP} takes {obs_dim} "
            f"(it was trained with {obs_dim - observation_size(1, 0, 2)} look-ahead time(s)); the two files disagree")
    if version == 1 and (obs_dim - observation_size(1, k, 1) < 0 or (obs_dim - observation_size(1, k, 1)) % 3):
        raise PolicyFormatError(
            f"env.terrain_lookahead_s has {k} time(s), and no fleet gives obs_version 1 observations of the "
            f"{obs_dim} values the network in {POLICY_ZIP} takes (20 + 3 (n_p - 1) + {k}); the two files disagree")


def env_kwargs(meta: dict[str, Any]) -> dict[str, Any]:
    """RelayEnv keyword arguments of a checkpoint: its ``env`` block with ``obs_version`` set."""
    kw = dict(meta.get("env") or {})
    kw["obs_version"] = int(meta["obs_version"])
    if "terrain_lookahead_s" in kw:
        kw["terrain_lookahead_s"] = tuple(float(t) for t in kw["terrain_lookahead_s"])
    return kw


class PolicyAgent:
    """A shared-parameter policy flying every UAV of an env (the ``run_episode`` protocol).

    Args:
        model: the SB3 model (``model.policy`` an ``ActorCriticPolicy``).
        meta: its checkpoint metadata (optional; gives :attr:`env_kwargs`, checked against the
            network's observation size (:func:`check_observation_size`), and checks the env's
            observation size at :meth:`reset`).

    Raises:
        PolicyFormatError: ``meta``'s env settings do not fit the network.
        deterministic: act with the Gaussian's mean (default) or sample.

    Deterministic acting of a plain MLP actor runs in NumPy (:attr:`numpy_forward`) on a copy of
    the weights, taken again whenever a parameter changed in place since (torch's version counters).
    """

    def __init__(self, model: Any, meta: dict[str, Any] | None = None, *, deterministic: bool = True) -> None:
        self.model = model
        self.meta = dict(meta) if meta is not None else None
        if self.meta is not None:
            check_observation_size(self.meta, self.obs_dim)
        self.deterministic = bool(deterministic)
        self._agents: list[str] = []
        self._layers = _numpy_actor(model) if self.deterministic else None
        self._versions = _param_versions(model) if self._layers is not None else None

    @property
    def numpy_forward(self) -> bool:
        """Whether :meth:`act_batch` runs the actor in NumPy (deterministic acting with a plain
        MLP actor: :func:`_numpy_actor`) rather than through ``model.predict``."""
        return self._layers is not None

    @classmethod
    def load(cls, directory: str | Path, *, deterministic: bool = True, device: str = "cpu") -> PolicyAgent:
        """The agent of a checkpoint folder (:func:`load_policy`)."""
        model, meta = load_policy(directory, device=device)
        return cls(model, meta, deterministic=deterministic)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """RelayEnv keyword arguments the policy expects (empty without metadata)."""
        return env_kwargs(self.meta) if self.meta is not None else {}

    @property
    def obs_dim(self) -> int:
        """Length ``D`` of the observation the network takes."""
        return int(np.prod(self.model.observation_space.shape))

    def reset(self, env: Any) -> None:
        """Take the env's agents (chain order); refuse an env whose observation size differs.

        Raises:
            ValueError: the env's per-agent observation length is not the policy's.
        """
        u = env.unwrapped
        self._agents = list(u.possible_agents)
        d = int(np.prod(u.observation_space(self._agents[0]).shape))
        if d != self.obs_dim:
            want = f" (build it with {self.env_kwargs})" if self.meta is not None else ""
            raise ValueError(f"the env's observations have {d} values, the policy takes {self.obs_dim}{want}")

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(M, 3)`` float64 in [-1, 1] for observations ``(M, D)`` (one row per UAV)."""
        o = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        if self._layers is not None:
            if _param_versions(self.model) != self._versions:  # trained since: take the new weights
                self._layers = _numpy_actor(self.model)
                self._versions = _param_versions(self.model) if self._layers is not None else None
        if self._layers is not None:
            x = o
            for w, b, tanh in self._layers:
                x = x @ w + b
                if tanh:
                    np.tanh(x, out=x)
            return np.clip(x.astype(np.float64), -1.0, 1.0)
        a, _ = self.model.predict(o, deterministic=self.deterministic)
        return np.clip(np.asarray(a, dtype=np.float64).reshape(o.shape[0], -1), -1.0, 1.0)

    def act(self, observations: dict[str, np.ndarray], infos: dict[str, dict] | None = None) -> dict[str, np.ndarray]:
        """``{agent: (3,) action}`` for the live agents' observations."""
        agents = [a for a in self._agents if a in observations] or list(observations)
        acts = self.act_batch(np.stack([observations[a] for a in agents]))
        return {a: acts[k] for k, a in enumerate(agents)}


def _numpy_actor(model: Any) -> list[tuple[np.ndarray, np.ndarray, bool]] | None:
    """The deterministic actor of an SB3 ``ActorCriticPolicy`` as float32 NumPy layers ``(W (in, out),
    b (out,), tanh after)``: the flat observation through ``mlp_extractor.policy_net`` (Linear layers,
    each followed by Tanh or not) and ``action_net``, i.e. the Gaussian's mean, which is what
    ``model.predict(obs, deterministic=True)`` returns before its clip to the action box. The same
    float32 arithmetic without torch's per-call overhead (a few hundred microseconds a call here);
    tests/test_learning.py checks it against ``predict``. None for any other structure (an
    observation that is not flat, a non-flatten or shared extractor, gSDE, squashed output, another
    activation): such policies act through ``predict``."""
    try:
        import torch.nn as nn
        from stable_baselines3.common.torch_layers import FlattenExtractor

        pol = model.policy
        plain = (type(pol).__name__ == "ActorCriticPolicy" and not pol.squash_output
                 and not getattr(pol, "use_sde", False)
                 and isinstance(getattr(pol, "pi_features_extractor", None), FlattenExtractor)
                 and len(model.observation_space.shape) == 1
                 and not list(getattr(pol.mlp_extractor, "shared_net", [])))
        if not plain:
            return None
        layers: list[tuple[np.ndarray, np.ndarray, bool]] = []
        for m in list(pol.mlp_extractor.policy_net) + [pol.action_net]:
            if isinstance(m, nn.Linear):
                layers.append((m.weight.detach().cpu().numpy().astype(np.float32).T.copy(),
                               m.bias.detach().cpu().numpy().astype(np.float32).copy(), False))
            elif isinstance(m, nn.Tanh) and layers and not layers[-1][2]:
                layers[-1] = (layers[-1][0], layers[-1][1], True)
            else:
                return None
        return layers
    except Exception:  # noqa: BLE001 - any surprise: act through predict
        return None


def _param_versions(model: Any) -> tuple[int, ...]:
    """Torch's in-place version counter of every parameter of the policy (changes when it trains)."""
    return tuple(int(t._version) for t in model.policy.parameters())

