"""``skyrelay demos`` under corrupt data, deleted headers, foreign folders, bad options and partial
failures: what is verified, what is refused before anything is written, and the exit codes.

One real generation of ``configs/demos_tiny.yaml`` (two episodes) is made per module; the tests
work on copies of it. Where a test only needs the driver to produce results, ``run_task`` is
replaced by one that returns the stored episodes (or fails), so no planner runs.
"""

from __future__ import annotations

import json
import shutil
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

import agents.demos.generate as gen
from agents.cli import main
from agents.demos.config import DemosConfigError, load_demos_config
from agents.demos.data import DemoDataset
from agents.demos.format import DATASET_MANIFEST, HEADER, DatasetError, read_shard, write_shard
from agents.resumable import LOCK_FILE

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "demos_tiny.yaml"


@pytest.fixture(scope="module")
def tiny_cfg():
    return load_demos_config(TINY)


@pytest.fixture(scope="module")
def made(tiny_cfg, tmp_path_factory):
    """A generated tiny dataset and its episodes by key."""
    out = tmp_path_factory.mktemp("rel") / "tiny"
    s = gen.generate(tiny_cfg, out, progress=False)
    assert (s.ok, s.failed) == (2, 0)
    episodes = {e["key"]: read_shard(out / e["shard"]) for e in DemoDataset.open(out).episodes}
    return out, episodes


@pytest.fixture
def copy(made, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(made[0], root)
    return root


@pytest.fixture
def stored(made, monkeypatch):
    """``run_task`` replaced by the stored episodes (``fail``: keys that fail at stage ``expert``);
    the keys it was called with are in ``calls``."""
    calls: list[str] = []
    fail: set[str] = set()

    def fake(task, spec):
        calls.append(task.key)
        if task.key in fail:
            return gen.TaskResult(task.key, gen.failed_entry(task, spec, "expert", "ExpertError: no plan"), None)
        data = made[1][task.key]
        return gen.TaskResult(task.key, gen._ok_entry(data), data)

    monkeypatch.setattr(gen, "run_task", fake)
    return calls, fail


def _lines(root: Path) -> list[dict]:
    return [json.loads(x) for x in (root / DATASET_MANIFEST).read_text().splitlines()]


def _write_lines(root: Path, lines: list[dict]) -> None:
    (root / DATASET_MANIFEST).write_text("".join(json.dumps(e) + "\n" for e in lines))


def _latest(root: Path) -> dict[str, dict]:
    return {e["key"]: e for e in _lines(root)}


@pytest.fixture
def variant(tmp_path):
    """``variant(name, **changes)``: demos_tiny.yaml with ``changes``, written beside it (so that
    its relative paths, and with them the config digest, stay those of demos_tiny.yaml); removed
    after the test."""
    made: list[Path] = []

    def write(name: str, *, time_limit_s: float | None = None, horizon_s: float | None = None,
              seeds: list[int] | None = None) -> Path:
        data = yaml.safe_load(TINY.read_text())
        for item in data["scenarios"]["files"] + data["scenarios"]["sampled"]:
            if horizon_s is not None:
                item["overrides"]["time"] = {"horizon_s": horizon_s}
        for b in data["scenarios"]["sampled"]:
            if seeds is not None:
                b["seeds"] = seeds
        if time_limit_s is not None:
            data["expert"]["planner_overrides"]["time_limit_s"] = time_limit_s
        p = TINY.parent / f".test_reliability_{tmp_path.name}_{name}"
        p.write_text(yaml.safe_dump(data))
        made.append(p)
        return p

    yield write
    for p in made:
        p.unlink(missing_ok=True)


def _flip(path: Path, member: str = "obs.npy") -> None:
    """Flip one byte inside the data of a shard's array ``member`` (its zip entry, past the header)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + 400
    assert at < info.header_offset + info.compress_size
    raw = bytearray(path.read_bytes())
    raw[at] ^= 0xFF
    path.write_bytes(bytes(raw))


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------ resume verification


def test_resume_generates_truncated_and_byte_flipped_shards_again(copy, tiny_cfg, stored, made):
    calls, _ = stored
    lines = _latest(copy)
    truncated, flipped = sorted(lines)
    p = copy / lines[truncated]["shard"]
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    _flip(copy / lines[flipped]["shard"])
    with pytest.warns(UserWarning) as rec:
        s = gen.generate(tiny_cfg, copy, progress=False)
    msgs = [str(w.message) for w in rec]
    assert any(f"{truncated}.npz" in m and f"generating episode {truncated} again" in m for m in msgs), msgs
    assert any(f"{flipped}.npz" in m and f"generating episode {flipped} again" in m for m in msgs), msgs
    assert (s.ok, s.skipped) == (2, 0) and sorted(calls) == sorted(lines)
    assert sorted(k for k, _ in s.regenerated) == sorted(lines)
    ds = DemoDataset.open(copy)
    assert all(ds.load(k).digest() == made[1][k].digest() for k in ds.keys)
    # verified shards are skipped the next time
    again = gen.generate(tiny_cfg, copy, progress=False)
    assert (again.ok, again.skipped, again.regenerated) == (0, 2, [])


def test_resume_distrusts_an_edited_manifest_line(copy, tiny_cfg, stored):
    calls, _ = stored
    lines = _lines(copy)
    lines[0]["digest"] = "0" * 64  # the digest edited
    lines[1]["n_uavs"] = 3  # a fact edited
    _write_lines(copy, lines)
    with pytest.warns(UserWarning, match="does not match the shard .*n_uavs: manifest 3, shard 2"):
        s = gen.generate(tiny_cfg, copy, progress=False)
    assert s.ok == 2 and sorted(calls) == sorted(e["key"] for e in lines)
    ds = DemoDataset.open(copy)
    assert len(ds.filter(n_uavs=3)) == 0 and len(ds.filter(n_uavs=2)) == 2


def test_a_shard_from_another_config_is_generated_again(copy, tiny_cfg, stored, made):
    calls, _ = stored
    key = sorted(made[1])[0]
    data = made[1][key]
    forged = type(data)(data.arrays, {**data.meta, "config_digest": "f" * 64})
    write_shard(copy / f"episodes/{key}.npz", forged)
    lines = _lines(copy)
    for e in lines:
        if e["key"] == key:
            e["digest"], e["config_digest"] = forged.digest(), "f" * 64
    _write_lines(copy, lines)
    with pytest.warns(UserWarning, match="made by another config"):
        s = gen.generate(tiny_cfg, copy, progress=False)
    assert s.ok == 1 and calls == [key]


# ------------------------------------------------------------------------------ verification on load


def test_open_refuses_a_manifest_line_unlike_its_shard(copy):
    lines = _lines(copy)
    lines[0]["n_uavs"] = 3
    _write_lines(copy, lines)
    with pytest.raises(DatasetError, match=rf"{lines[0]['key']}\.npz: the manifest line .*n_uavs: manifest 3, "
                                           r"shard 2.*run skyrelay demos on this folder again"):
        DemoDataset.open(copy)
    lines[0]["n_uavs"] = 2
    del lines[0]["scenario_sha256"]  # a field that selection uses, removed
    _write_lines(copy, lines)
    with pytest.raises(DatasetError, match="scenario_sha256: manifest '\\(missing\\)'"):
        DemoDataset.open(copy)


def test_open_and_load_name_a_truncated_or_flipped_shard(copy):
    ds = DemoDataset.open(copy)
    first, second = ds.episodes
    _flip(copy / first["shard"])
    ds = DemoDataset.open(copy)  # the metadata is intact: the flip shows when the arrays are read
    with pytest.raises(DatasetError, match=rf"{first['key']}\.npz: .*run skyrelay demos on this folder again"):
        ds.load(first["key"])
    q = copy / second["shard"]
    q.write_bytes(q.read_bytes()[:1000])
    with pytest.raises(DatasetError, match=rf"{second['key']}\.npz: corrupt or truncated shard"):
        DemoDataset.open(copy)


# ------------------------------------------------------------------------------ a deleted header


@pytest.mark.parametrize("change", [{"time_limit_s": 9.0}, {"horizon_s": 9.0, "seeds": [0, 1]}],
                         ids=["time_limit", "horizon_and_a_seed"])
def test_without_its_header_another_config_is_refused_before_anything_is_written(copy, variant, tiny_cfg,
                                                                                  stored, change):
    calls, _ = stored
    (copy / HEADER).unlink()
    before = _snapshot(copy)
    other = load_demos_config(variant("other.yaml", **change))
    assert other.digest() != tiny_cfg.digest()
    with pytest.raises(DatasetError, match=rf"has no {HEADER}, and its episodes were made by another config"):
        gen.generate(other, copy, progress=False)
    assert _snapshot(copy) == before and calls == []
    # the config that made it adopts it again, under a header of its own digest
    s = gen.generate(tiny_cfg, copy, progress=False)
    assert (s.ok, s.skipped) == (0, 2)
    assert json.loads((copy / HEADER).read_text())["config_digest"] == tiny_cfg.digest()


def _strip_config_digests(root: Path) -> None:
    """Make ``root`` look like a dataset of the code that recorded no config digest per episode."""
    lines = _lines(root)
    for e in lines:
        e.pop("config_digest", None)
        if e["status"] == "ok":
            data = read_shard(root / e["shard"])
            data.meta.pop("config_digest", None)
            write_shard(root / e["shard"], data)
            e["digest"] = data.digest()
    _write_lines(root, lines)


@pytest.mark.parametrize("change, why", [({"time_limit_s": 9.0}, "planner settings differ"),
                                         ({"horizon_s": 9.0}, "made from another scenario")],
                         ids=["time_limit", "horizon"])
def test_without_its_header_an_older_dataset_is_judged_by_its_shards(copy, variant, tiny_cfg, stored, change,
                                                                     why):
    _strip_config_digests(copy)
    (copy / HEADER).unlink()
    before = _snapshot(copy)
    other = load_demos_config(variant("other.yaml", **change))
    with pytest.raises(DatasetError, match=why):
        gen.generate(other, copy, progress=False)
    assert _snapshot(copy) == before
    s = gen.generate(tiny_cfg, copy, progress=False)
    assert (s.ok, s.skipped) == (0, 2)


# ------------------------------------------------------------------------------ the folder and the extras


def test_a_folder_of_foreign_files_is_refused_untouched(tmp_path, tiny_cfg, stored, capsys):
    calls, _ = stored
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(DatasetError, match=r"holds files that are not a demonstrations dataset \(notes.txt\)"):
        gen.generate(tiny_cfg, out, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    (out / "notes.txt").unlink()
    (out / DATASET_MANIFEST).write_text("not a manifest\n")
    assert main(["demos", str(TINY), "--out", str(out), "--no-progress"]) == 2
    assert f"{DATASET_MANIFEST}:1: not a JSON line" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [DATASET_MANIFEST] and calls == []
    # a JSON manifest of something else is refused as well, nothing added
    out2 = tmp_path / "other"
    out2.mkdir()
    (out2 / DATASET_MANIFEST).write_text('{"key": "x"}\n')
    assert main(["demos", str(TINY), "--out", str(out2), "--no-progress"]) == 2
    assert "not a manifest entry" in capsys.readouterr().err and sorted(p.name for p in out2.iterdir()) == [
        DATASET_MANIFEST]


def test_an_empty_folder_and_a_lock_alone_are_accepted(tmp_path, tiny_cfg, stored):
    out = tmp_path / "empty"
    out.mkdir()
    (out / LOCK_FILE).touch()
    s = gen.generate(tiny_cfg, out, progress=False)
    assert s.ok == 2 and (out / HEADER).is_file()


def test_missing_extras_are_refused_before_anything_is_created(tmp_path, stored, monkeypatch, capsys):
    calls, _ = stored
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    monkeypatch.setitem(sys.modules, "minari", None)
    out = tmp_path / "new"
    assert main(["demos", str(TINY), "--out", str(out), "--backend", "ray", "--no-progress"]) == 2
    assert "needs the ray extra" in capsys.readouterr().err and not out.exists()
    assert main(["demos", str(TINY), "--out", str(out), "--minari", "x/y-v0", "--no-progress"]) == 2
    assert "needs the demos extra" in capsys.readouterr().err and not out.exists() and calls == []
    with pytest.raises(ImportError, match="ray extra"):
        gen.generate(load_demos_config(TINY), out, backend="ray", progress=False)
    assert not out.exists()


# ------------------------------------------------------------------------------ options


@pytest.mark.parametrize("argv, needle", [(["--workers", "100000"], "--workers 100000: Input should be less than "
                                                                     "or equal to 1024"),
                                          (["--workers", "0"], "--workers 0: Input should be greater than")])
def test_cli_overrides_follow_the_config_rules(tmp_path, argv, needle, capsys):
    out = tmp_path / "o"
    assert main(["demos", str(TINY), "--out", str(out), "--no-progress", *argv]) == 2
    assert needle in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("value", ["-1", "0", "x"])
def test_cli_limit_must_be_at_least_one(tmp_path, value, capsys):
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as ei:
        main(["demos", str(TINY), "--out", str(out), "--limit", value])
    assert ei.value.code == 2 and "--limit" in capsys.readouterr().err and not out.exists()


def test_api_overrides_and_limit_are_checked(tmp_path, tiny_cfg):
    out = tmp_path / "o"
    with pytest.raises(DemosConfigError, match="--workers 2000"):
        gen.generate(tiny_cfg, out, workers=2000, progress=False)
    with pytest.raises(DemosConfigError, match="limit must be a whole number >= 0, got -1"):
        gen.generate(tiny_cfg, out, limit=-1, progress=False)
    assert not out.exists()


# ------------------------------------------------------------------------------ exit codes


def test_exit_code_of_a_partial_failure_is_one_everywhere(tmp_path, stored, capsys):
    calls, fail = stored
    fail.add("tiny-000000")
    out = tmp_path / "part"
    argv = ["demos", str(TINY), "--out", str(out), "--no-progress"]
    assert main(argv) == 1  # one failure beside a success
    err = capsys.readouterr().err
    assert "failed: tiny-000000: ExpertError: no plan" in err
    assert main(argv) == 1  # the failure skipped, still recorded
    cap = capsys.readouterr()
    assert "failed earlier: tiny-000000" in cap.err and "1 of them failed earlier" in cap.out
    assert main([*argv, "--retry-failed"]) == 1  # retried, fails again
    fail.clear()
    assert main([*argv, "--retry-failed"]) == 0  # retried, done
    assert calls == ["tiny-000000", "file-paper_short", "tiny-000000", "tiny-000000"]
    assert main(argv) == 0 and "2 already done of 2" in capsys.readouterr().out
    # --limit that stops before the failing one (the second): nothing recorded as failed
    fail.add("file-paper_short")
    assert main(["demos", str(TINY), "--out", str(tmp_path / "lim"), "--no-progress", "--limit", "1"]) == 0
