"""Demonstrations format 2: the observation layout is recorded; format-1 folders and
shards are still read (as layout 1); layout-2 episodes of different fleet sizes stack, layouts
never mix."""

from __future__ import annotations

import numpy as np
import pytest

from agents.demos.config import DemosConfig
from agents.demos.data import DemoDataset
from agents.demos.format import (
    FORMAT,
    FORMAT_VERSION,
    DatasetError,
    EpisodeData,
    append_manifest,
    obs_version_of,
    read_shard,
    write_header,
    write_shard,
)
from envs.relay_env import observation_size


def _episode(key: str, n: int, t: int, version: int | None, fmt: int) -> EpisodeData:
    d = observation_size(n, 3, version or 1)
    rng = np.random.default_rng(len(key) + n)
    arrays = {
        "obs": rng.normal(size=(t + 1, n, d)).astype(np.float32),
        "action": rng.uniform(-1, 1, (t, n, 3)),
        "reward": np.repeat(rng.normal(size=(t, 1)), n, axis=1),
        "terminated": np.zeros((t, n), bool),
        "truncated": np.zeros((t, n), bool),
    }
    meta = {"format": FORMAT, "format_version": fmt, "key": key}
    if version is not None:
        meta["obs_version"] = version
    return EpisodeData(arrays, meta)


def _folder(root, episodes, header_version):
    root.mkdir()
    (root / "episodes").mkdir()
    write_header(root, {"config_digest": "x"})
    if header_version != FORMAT_VERSION:  # a folder written in format 1
        import json

        h = json.loads((root / "dataset.json").read_text())
        h["format_version"] = header_version
        (root / "dataset.json").write_text(json.dumps(h))
    for i, (data, n) in enumerate(episodes):
        write_shard(root / "episodes" / f"{data.meta['key']}.npz", data)
        entry = {"key": data.meta["key"], "status": "ok", "shard": f"episodes/{data.meta['key']}.npz",
                 "digest": data.digest(), "scenario_sha256": f"s{i}", "n_uavs": n, "terrain": "t",
                 "source": "sampled", "expert": {"status": "converged"}}
        if "obs_version" in data.meta:
            entry["obs_version"] = data.meta["obs_version"]
        append_manifest(root, entry)
    return DemoDataset.open(root)


def test_format_1_folders_read_as_layout_1(tmp_path):
    ds = _folder(tmp_path / "old", [(_episode("a", 2, 4, None, 1), 2), (_episode("b", 2, 3, None, 1), 2)], 1)
    assert FORMAT_VERSION == 2 and obs_version_of(ds.load("a").meta) == 1
    tr = ds.transitions()
    assert tr.obs_version == 1 and tr.obs.shape == (2 * 4 + 2 * 3, 26)
    assert len(ds.filter(obs_version=1)) == 2 and len(ds.filter(obs_version=2)) == 0


def test_layout_2_stacks_mixed_fleets_and_layouts_never_mix(tmp_path):
    eps = [(_episode("a", 2, 4, 2, 2), 2), (_episode("b", 4, 3, 2, 2), 4), (_episode("c", 6, 2, 2, 2), 6)]
    ds = _folder(tmp_path / "new", eps, 2)
    tr = ds.transitions()
    assert tr.obs_version == 2 and tr.obs.shape == (2 * 4 + 4 * 3 + 6 * 2, 51)
    assert tr.agent.max() == 5 and tr.to_torch()["obs_version"] == 2
    np.testing.assert_array_equal(tr.obs[8:20], eps[1][0].arrays["obs"][:-1].reshape(12, 51))
    # a folder that holds both layouts (a format-1 folder resumed by the new code)
    mixed = _folder(tmp_path / "mixed", [(_episode("a", 2, 4, None, 1), 2), (_episode("b", 2, 4, 2, 2), 2)], 1)
    with pytest.raises(DatasetError, match="observation layouts"):
        mixed.transitions()
    assert mixed.filter(obs_version=2).transitions().obs.shape == (8, 51)
    bad = _episode("z", 2, 1, 2, 7)
    write_shard(tmp_path / "z.npz", bad)
    with pytest.raises(DatasetError, match="version 7"):
        read_shard(tmp_path / "z.npz")


def test_obs_version_in_the_config_and_its_digest():
    base = {"scenarios": {"files": [{"path": "paper.yaml"}]}, "source_dir": "configs"}
    v2 = DemosConfig.model_validate(base)
    v1 = DemosConfig.model_validate({**base, "env": {"obs_version": 1}})
    assert v2.env.obs_version == 2 and v1.env.obs_version == 1 and v1.digest() != v2.digest()
    with pytest.raises(ValueError, match="obs_version"):
        DemosConfig.model_validate({**base, "env": {"obs_version": 3}})
