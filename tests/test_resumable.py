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
