"""Export a demonstrations dataset's single-agent (centralised) view as a Minari dataset.

The view is :class:`envs.wrappers.CentralisedRelayEnv` with ``observation="concat"``: one
controller, observation ``(n_p D,)`` float32 (the agents' observations in chain order,
concatenated), action ``(3 n_p,)`` float32 (``uav_k``'s action at ``3k .. 3k+2``), the team reward
once per step, ``terminated`` / ``truncated`` of any agent. Minari has no multi-agent format, and
one Minari dataset has one observation space, so the episodes exported must share a fleet size
(filter by ``n_uavs`` first). Per step the infos ``positions_m`` ``(n_p, 3)``, ``margin_db``
``(H,)`` and ``chain_up_itm`` come along (``T + 1`` rows, the reset's first). Actions are stored as
float32 (the view's action space; the shards keep float64, which replays plans exactly).

Needs the ``demos`` extra (``pip install -e ".[demos]"``: minari 0.5.4 with h5py for its storage);
without it :func:`export_minari` raises an ImportError saying so. The dataset goes where Minari
keeps datasets (``MINARI_DATASETS_PATH``, default ``~/.minari/datasets``) and is read back with
``minari.load_dataset(dataset_id)``.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from agents.demos.data import DemoDataset

__all__ = ["import_minari", "export_minari", "INFO_KEYS"]

INSTALL_HINT = 'the Minari export needs the demos extra: pip install -e ".[demos]" (minari 0.5.4 with h5py)'
INFO_KEYS = ("positions_m", "margin_db", "chain_up_itm")


def import_minari() -> Any:
    """``import minari`` (and its HDF5 storage), or an ImportError that says how to install them."""
    try:
        import h5py  # noqa: F401 - Minari's default storage
        import minari
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    return minari


def _spaces(meta: dict[str, Any]) -> tuple[Any, Any]:
    """The centralised view's observation and action spaces for an episode's scenario."""
    from pathlib import Path

    import yaml

    from agents.demos.format import obs_version_of
    from envs.scenario.model import scenario_from_dict
    from envs.wrappers import CentralisedRelayEnv

    src = str(Path(meta["path"]).parent) if meta.get("path") else None
    sc = scenario_from_dict(yaml.safe_load(meta["scenario_yaml"]), source_dir=src)
    look = meta.get("terrain_lookahead_s")
    extra = {"terrain_lookahead_s": tuple(look)} if look else {}
    env = CentralisedRelayEnv(scenario=sc, link_mode=meta["link_mode"], obs_version=obs_version_of(meta), **extra)
    return env.observation_space, env.action_space


def export_minari(dataset: "DemoDataset", dataset_id: str, *, overwrite: bool = False,
                  description: str | None = None) -> Any:
    """Write the successful episodes of ``dataset`` as Minari dataset ``dataset_id``.

    Args:
        dataset_id: Minari's ``namespace/name-v0`` form, e.g. ``skyrelay/relay-demos-v0``.
        overwrite: delete an existing local Minari dataset of that id first.

    Returns:
        The ``minari.MinariDataset``.

    Raises:
        ImportError: minari (or h5py) is not installed.
        ValueError: no episodes, or episodes of several fleet sizes.
    """
    minari = import_minari()
    from minari.data_collector import EpisodeBuffer

    eps = dataset.episodes
    if not eps:
        raise ValueError(f"{dataset.root}: no successful episodes to export")
    layouts = sorted({e.get("obs_version", 1) for e in eps})
    if len(layouts) > 1:
        raise ValueError(f"episodes of observation layouts {layouts}: export each separately "
                         "(dataset.filter(obs_version=...))")
    sizes = sorted({e["n_uavs"] for e in eps})
    if len(sizes) > 1:
        raise ValueError(f"episodes with {sizes} UAVs: a Minari dataset has one observation space; "
                         "export each fleet size separately (dataset.filter(n_uavs=...))")
    buffers = []
    obs_space = act_space = None
    for idx, data in enumerate(dataset):
        a, m = data.arrays, data.meta
        if obs_space is None:
            obs_space, act_space = _spaces(m)
        t1, n, d = a["obs"].shape
        buffers.append(EpisodeBuffer(
            id=idx,
            seed=int(m["seed"]),
            observations=a["obs"].reshape(t1, n * d).astype(np.float32),
            actions=a["action"].reshape(t1 - 1, 3 * n).astype(np.float32),
            rewards=a["reward"][:, 0].astype(np.float64),
            terminations=np.any(a["terminated"], axis=1),
            truncations=np.any(a["truncated"], axis=1),
            infos={k: a[k] for k in INFO_KEYS},
        ))
    if overwrite:
        from minari.storage import get_dataset_path

        if get_dataset_path(dataset_id).exists():
            minari.delete_dataset(dataset_id)
    with warnings.catch_warnings():
        # Minari warns about every metadata field left empty (author, e-mail, code link, env spec):
        # the scenarios differ per episode, so there is no single env spec to give
        warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
        return _create(minari, dataset_id, buffers, obs_space, act_space, eps[0]["expert"]["kind"],
                       description or f"skyrelay demonstrations from {dataset.root} (centralised view)")


def _create(minari: Any, dataset_id: str, buffers: list[Any], obs_space: Any, act_space: Any, kind: str,
            description: str) -> Any:
    return minari.create_dataset_from_buffers(
        dataset_id=dataset_id,
        buffer=buffers,
        env=None,
        observation_space=obs_space,
        action_space=act_space,
        algorithm_name=f"skyrelay expert ({kind})",
        author="skyrelay demos",
        description=description,
    )
