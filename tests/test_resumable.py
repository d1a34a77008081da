"""agents.resumable: the resumable run folder of ``skyrelay demos`` and ``skyrelay train``."""

from __future__ import annotations

import json

import pytest

from agents.resumable import LOCK_FILE, ResumableFolder


class _Err(ValueError):
    pass


def _folder(root, digest="a" * 64, **kw):
    return ResumableFolder(root, state_file="checkpoint/run.json", digest=digest, what="run", error=_Err,
                           command="skyrelay train", hint="; use another folder", **kw)


def test_a_new_folder_starts_and_the_same_digest_resumes(tmp_path):
    root = tmp_path / "a" / "run"
    with _folder(root).open({"done": {}}) as f:
        assert not f.resumed and f.state == {"digest": "a" * 64, "done": {}}
        f.state["done"]["bc"] = {"epochs": 3}
        f.save()
    assert json.loads((root / "checkpoint" / "run.json").read_text())["done"] == {"bc": {"epochs": 3}}
    with _folder(root).open({"done": {}}) as f:
        assert f.resumed and f.state["done"] == {"bc": {"epochs": 3}}


def test_another_digest_and_a_second_writer_are_refused(tmp_path):
    root = tmp_path / "run"
    first = _folder(root).open({})
    with pytest.raises(_Err, match=r"run: another skyrelay train run is writing this folder"):
        _folder(root).open({})
    first.close()
    with pytest.raises(_Err, match=r"holds a run of another config \(digest aaaaaaaaaaaa, this config "
                                   r"bbbbbbbbbbbb\); use another folder"):
        _folder(root, digest="b" * 64).open({})
    _folder(root).open({}).close()  # the refused attempts released the lock
    assert (root / LOCK_FILE).exists()
    (root / "checkpoint" / "run.json").write_text("[1, 2]")
    with pytest.raises(_Err, match="not a run state"):
        _folder(root).open({})


def test_a_refusing_check_runs_under_the_lock_and_writes_no_state(tmp_path):
    root = tmp_path / "run"
    seen = []

    def refuse(folder):
        seen.append(folder)
        with pytest.raises(_Err, match="another skyrelay train run"):  # the lock is held while it runs
            _folder(root).open({})
        raise _Err(f"{folder}: not mine")

    with pytest.raises(_Err, match="run: not mine"):
        _folder(root).open({"done": {}}, check=refuse)
    assert seen == [root] and not (root / "checkpoint" / "run.json").exists()
    with _folder(root).open({}, check=lambda folder: None) as f:  # the lock was released
        assert not f.resumed and (root / "checkpoint" / "run.json").exists()
