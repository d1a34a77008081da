"""Reading a demonstrations dataset (``skyrelay demos``): episodes, per-agent transitions, filters
and a train / validation split by scenario.

::

    from agents.demos.data import DemoDataset
    ds = DemoDataset.open("runs/demos")                      # header + manifest, checked against the shards' metadata
    ds = ds.filter(n_uavs=2, expert_status="converged")      # manifest attributes only
    train, val = ds.split(val_fraction=0.2, seed=0)          # by scenario, never by step
    tr = train.transitions()                                 # Transitions of NumPy arrays
    batch = tr.to_torch()                                    # the same as torch tensors

A transition is one agent's step: ``obs[t, k] -> action[t, k]``, ``reward[t, k]``,
``next_obs = obs[t + 1, k]``, ``terminated[t, k]``, ``truncated[t, k]`` (columns and units in
``docs/dataset.md``). Datasets of format 2 record the observation layout (``obs_version``, 2 by
default: ``48 + K`` values for every fleet size), so :meth:`DemoDataset.transitions` stacks
episodes of mixed fleets; in layout 1 (format-1 datasets, or ``env: {obs_version: 1}``) the length
depends on the fleet size (``20 + 3 (n - 1) + K``), so filter by ``n_uavs`` or use
:meth:`DemoDataset.iter_transitions` (one episode at a time). Episodes of different layouts are never
stacked together.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from agents.demos.format import (
    DatasetError,
    EpisodeData,
    check_entry,
    obs_version_of,
    read_header,
    read_manifest,
    read_shard,
    read_shard_meta,
)

REGENERATE_HINT = "; run skyrelay demos on this folder again to generate it anew"

__all__ = ["DemoDataset", "Transitions", "episode_transitions"]


@dataclass(frozen=True)
class Transitions:
    """Per-agent transitions (``M`` rows; ``D`` observation length).

    Attributes:
        obs, next_obs: ``(M, D)`` float32 observations before / after the step.
        action: ``(M, 3)`` float64 actions ``v / V_max`` in ``[-1, 1]``.
        reward: ``(M,)`` float64 team reward of the step (the same for every agent of a step).
        terminated, truncated: ``(M,)`` bool.
        agent: ``(M,)`` int64 agent index ``k`` (``uav_k``, chain order).
        step: ``(M,)`` int64 mission step ``t`` of ``obs``.
        episode: ``(M,)`` int64 index into ``keys``. keys: the episodes' keys.
        obs_version: the observation layout of ``obs`` (:class:`envs.relay_env.RelayEnv`).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    agent: np.ndarray
    step: np.ndarray
    episode: np.ndarray
    keys: tuple[str, ...]
    obs_version: int = 1

    _ARRAYS = ("obs", "action", "reward", "next_obs", "terminated", "truncated", "agent", "step", "episode")

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    def to_torch(self) -> dict[str, Any]:
        """The arrays as torch tensors (sharing memory; bool stays bool), plus ``keys``."""
        import torch

        out: dict[str, Any] = {k: torch.from_numpy(np.ascontiguousarray(getattr(self, k))) for k in self._ARRAYS}
        out["keys"] = self.keys
        out["obs_version"] = self.obs_version
        return out

    @classmethod
    def concatenate(cls, parts: list["Transitions"]) -> "Transitions":
        """Rows of several (episode indices renumbered)."""
        if not parts:
            raise DatasetError("no episodes to take transitions from")
        versions = sorted({p.obs_version for p in parts})
        if len(versions) > 1:
            raise DatasetError(f"episodes of observation layouts {versions}: use one (filter(obs_version=...))")
        dims = sorted({p.obs.shape[1] for p in parts})
        if len(dims) > 1:
            raise DatasetError(f"observation lengths {dims} differ (fleets of different sizes): filter by n_uavs, "
                               "or use iter_transitions()")
        keys: list[str] = []
        eps = []
        for p in parts:
            eps.append(p.episode + len(keys))
            keys += list(p.keys)
        cols = {k: np.concatenate([getattr(p, k) for p in parts]) for k in cls._ARRAYS if k != "episode"}
        return cls(**cols, episode=np.concatenate(eps), keys=tuple(keys), obs_version=versions[0])


def episode_transitions(data: EpisodeData) -> Transitions:
    """The per-agent transitions of one episode (rows ordered by step, then agent)."""
    a = data.arrays
    t, n = a["reward"].shape
    d = a["obs"].shape[-1]
    steps = np.repeat(np.arange(t, dtype=np.int64), n)
    return Transitions(
        obs=a["obs"][:-1].reshape(t * n, d),
        action=a["action"].reshape(t * n, 3),
        reward=a["reward"].reshape(t * n),
        next_obs=a["obs"][1:].reshape(t * n, d),
        terminated=a["terminated"].reshape(t * n),
        truncated=a["truncated"].reshape(t * n),
        agent=np.tile(np.arange(n, dtype=np.int64), t),
        step=steps,
        episode=np.zeros(t * n, dtype=np.int64),
        keys=(str(data.meta["key"]),),
        obs_version=obs_version_of(data.meta),
    )


def _check_line(root: Path, entry: dict[str, Any]) -> None:
    """One ``ok`` manifest line against its shard's metadata (DatasetError naming the shard)."""
    shard = entry.get("shard")
    if not isinstance(shard, str) or not shard:
        raise DatasetError(f"{root}: the manifest line of episode {entry.get('key')!r} names no shard")
    try:
        check_entry(entry, read_shard_meta(root / shard), root / shard)
    except DatasetError as exc:
        raise DatasetError(f"{exc}{REGENERATE_HINT}") from None


class DemoDataset:
    """A dataset folder, or a filtered part of one (see the module docstring).

    Attributes:
        root: the folder. header: ``dataset.json``. entries: the latest manifest entry of every
            scenario, ok and failed, sorted by key.
    """

    def __init__(self, root: str | Path, header: dict[str, Any], entries: list[dict[str, Any]]) -> None:
        self.root = Path(root)
        self.header = header
        self.entries = entries

    @classmethod
    def open(cls, root: str | Path, *, verify: bool = True) -> "DemoDataset":
        """Read the header and the manifest (the latest line per key wins) and, if ``verify``,
        check every successful episode's manifest line against its shard's metadata
        (:func:`agents.demos.format.check_entry`; only the small ``meta`` member of each shard is
        read), so that :meth:`filter` and :meth:`split` select on what the shards hold. The
        shards' arrays are checked against the manifest's digest by :meth:`load`.

        Raises:
            DatasetError: not a dataset folder of this format, a corrupt manifest, or (``verify``)
                a shard missing, unreadable or unlike its manifest line (the message names it).
        """
        header = read_header(root)
        latest: dict[str, dict[str, Any]] = {}
        for e in read_manifest(root):
            latest[e["key"]] = e
        entries = [latest[k] for k in sorted(latest)]
        if verify:
            for e in entries:
                if e["status"] == "ok":
                    _check_line(Path(root), e)
        return cls(root, header, entries)

    # ---------------------------------------------------------------- selection
    def _with(self, entries: list[dict[str, Any]]) -> "DemoDataset":
        return DemoDataset(self.root, self.header, entries)

    @property
    def episodes(self) -> list[dict[str, Any]]:
        """The successful episodes' entries."""
        return [e for e in self.entries if e["status"] == "ok"]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The failed scenarios' entries (``stage``, ``reason``)."""
        return [e for e in self.entries if e["status"] == "failed"]

    @property
    def keys(self) -> list[str]:
        return [e["key"] for e in self.episodes]

    def __len__(self) -> int:
        return len(self.episodes)

    def filter(
        self,
        *,
        terrain: str | list[str] | None = None,
        n_uavs: int | list[int] | None = None,
        expert_status: str | list[str] | None = None,
        source: str | None = None,
        obs_version: int | None = None,
        where: Callable[[dict[str, Any]], bool] | None = None,
    ) -> "DemoDataset":
        """The successful episodes whose manifest attributes match (a list: any of its values).

        Args:
            terrain: terrain name (``N55W003_lothian``, ...). n_uavs: fleet size.
            expert_status: ``converged`` / ``not_converged``. source: ``sampled`` / ``file``.
            obs_version: the observation layout stored (1 for format-1 episodes).
            where: any predicate of the manifest entry.
        """

        def ok(value: Any, want: Any) -> bool:
            return want is None or value in (want if isinstance(want, (list, tuple, set)) else [want])

        keep = [
            e for e in self.episodes
            if ok(e["terrain"], terrain) and ok(e["n_uavs"], n_uavs) and ok(e["expert"]["status"], expert_status)
            and ok(e["source"], source) and ok(e.get("obs_version", 1), obs_version) and (where is None or where(e))
        ]
        return self._with(keep)

    def split(self, val_fraction: float = 0.2, seed: int = 0) -> tuple["DemoDataset", "DemoDataset"]:
        """Train and validation parts by scenario: every episode of a scenario (same scenario YAML)
        goes to the same part. Scenarios are ordered by a seeded hash of their sha256 and the first
        ``round(val_fraction * n)`` (at least one when ``0 < val_fraction`` and ``n >= 2``) go to
        validation, so the split does not depend on the order of the manifest.
        """
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must lie in [0, 1), got {val_fraction}")
        scen = sorted({e["scenario_sha256"] for e in self.episodes},
                      key=lambda s: hashlib.sha256(f"{seed}:{s}".encode()).hexdigest())
        n_val = int(round(val_fraction * len(scen)))
        if val_fraction > 0 and n_val == 0 and len(scen) >= 2:
            n_val = 1
        val = set(scen[:n_val])
        return (self._with([e for e in self.episodes if e["scenario_sha256"] not in val]),
                self._with([e for e in self.episodes if e["scenario_sha256"] in val]))

    # ---------------------------------------------------------------- reading
    def load(self, key: str, *, verify: bool = True) -> EpisodeData:
        """One episode's arrays and metadata.

        Raises:
            KeyError: no successful episode with this key.
            DatasetError: a missing or corrupt shard, or (``verify``) one whose digest is not the
                manifest's.
        """
        entry = next((e for e in self.episodes if e["key"] == key), None)
        if entry is None:
            raise KeyError(f"no successful episode {key!r} in {self.root}")
        path = self.root / str(entry.get("shard"))
        try:
            data = read_shard(path)
            if verify:
                if data.digest() != entry.get("digest"):
                    raise DatasetError(f"{path}: content differs from the manifest's digest")
                check_entry(entry, data.meta, path)
        except DatasetError as exc:
            raise DatasetError(f"{exc}{REGENERATE_HINT}") from None
        return data

    def __iter__(self) -> Iterator[EpisodeData]:
        for key in self.keys:
            yield self.load(key)

    def iter_transitions(self, *, torch: bool = False) -> Iterator[Transitions | dict[str, Any]]:
        """One episode's transitions at a time (as torch tensors if ``torch``)."""
        for data in self:
            tr = episode_transitions(data)
            yield tr.to_torch() if torch else tr

    def transitions(self, *, torch: bool = False) -> Transitions | dict[str, Any]:
        """Every episode's transitions in one block (any fleet sizes in layout 2; one size in layout 1).

        Raises:
            DatasetError: no episodes, observation layouts or lengths that differ.
        """
        tr = Transitions.concatenate([episode_transitions(d) for d in self])
        return tr.to_torch() if torch else tr
