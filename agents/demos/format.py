"""The on-disk layout of a demonstrations dataset (format ``skyrelay-demos``, version 2; version 1
is still read).

A dataset folder holds::

    dataset.json          header: format, format version, the config and its digest
    manifest.jsonl        one JSON line per finished scenario (ok or failed), appended in order
    episodes/<key>.npz    one shard per successful episode
    .lock                 held (flock) by the generating process

A shard is a deflate-compressed ``.npz`` (``np.savez_compressed``; uncompressed shards read the
same; NumPy arrays, read with ``allow_pickle=False``) plus one 0-d string array ``meta`` holding the episode's JSON metadata; every column, shape and unit is
listed in ``docs/dataset.md``. Safety: a shard is written to a temporary name in ``episodes/``,
flushed to disk and renamed; only then is its manifest line appended (one ``write`` on an
``O_APPEND`` descriptor, then ``fsync``). A line cut off by a crash is dropped when the
manifest is next opened for writing (:func:`repair_manifest`); a shard without a manifest line is
ignored and regenerated. :meth:`EpisodeData.digest` (sha256 of every array and of the metadata
without its ``timings``) is recorded in the manifest, so a reader can check that a shard is the
one the manifest describes, and two generations can be compared.

Trust: a manifest line is a copy of facts its shard holds (:func:`entry_fields`), so it is checked
against the shard rather than believed. :func:`check_entry` compares the line with the shard's
metadata (key, fleet size, scenario fingerprint, scores, the config digest, ...; cheap: only the
``meta`` member is read, :func:`read_shard_meta`), the shard's digest is compared on every full read.
A resumed generation generates a shard that fails either check again; a reader refuses it, naming it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from envs.core.fileio import read_json, write_atomic

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "READ_VERSIONS",
    "obs_version_of",
    "HEADER",
    "DATASET_MANIFEST",
    "EPISODES",
    "DatasetError",
    "EpisodeData",
    "write_shard",
    "read_shard",
    "write_header",
    "read_header",
    "read_manifest",
    "repair_manifest",
    "append_manifest",
    "canonical_json",
    "entry_fields",
    "read_shard_meta",
    "check_entry",
]

FORMAT = "skyrelay-demos"
FORMAT_VERSION = 2
"""Written by this code. Version 2 records the observation layout of the stored ``obs``
(``meta.obs_version``, ``meta.terrain_lookahead_s``; the config's ``env.obs_version``); version 1
shards have the version-1 observation and lack those keys."""
READ_VERSIONS = (1, 2)
"""Format versions the reader accepts (a folder may hold both after a resumed generation)."""
HEADER = "dataset.json"
DATASET_MANIFEST = "manifest.jsonl"
EPISODES = "episodes"
NONDETERMINISTIC_META = ("timings",)
"""Metadata keys left out of the digest: wall times differ between runs of the same config."""


class DatasetError(ValueError):
    """A dataset folder, manifest or shard that cannot be read as this format; the message names
    the file and the reason."""


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no spaces (floats as Python's shortest round-trip repr)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


@dataclass(eq=False)
class EpisodeData:
    """One episode in memory: named arrays and JSON-ready metadata (see ``docs/dataset.md``)."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]

    def digest(self) -> str:
        """sha256 over every array (name, dtype, shape, bytes; sorted by name) and the metadata
        without :data:`NONDETERMINISTIC_META`."""
        h = hashlib.sha256()
        for name in sorted(self.arrays):
            a = np.ascontiguousarray(self.arrays[name])
            h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
            h.update(a.tobytes())
        meta = {k: v for k, v in self.meta.items() if k not in NONDETERMINISTIC_META}
        h.update(canonical_json(meta).encode("utf-8"))
        return h.hexdigest()


def _fsync_writer(payload: bytes):
    def write(fh) -> None:
        fh.write(payload)
        fh.flush()
        os.fsync(fh.fileno())

    return write


def write_shard(path: str | Path, data: EpisodeData) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    if "meta" in data.arrays:
        raise ValueError("an array may not be called 'meta'")
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(data.meta, allow_nan=True)), **data.arrays)
    out = write_atomic(path, _fsync_writer(buf.getvalue()))
    os.chmod(out, 0o644)  # mkstemp's 0600 would hide the shard from other users of the dataset
    return out


def read_shard(path: str | Path) -> EpisodeData:
    """Read a shard written by :func:`write_shard`.

    Raises:
        DatasetError: missing, truncated or not a shard of this format version.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DatasetError(f"{p}: shard missing") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise DatasetError(f"{p}: corrupt or truncated shard ({type(exc).__name__}: {exc})") from None
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except (KeyError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{p}: no readable metadata ({exc})") from None
    if meta.get("format") != FORMAT or meta.get("format_version") not in READ_VERSIONS:
        raise DatasetError(f"{p}: format {meta.get('format')!r} version {meta.get('format_version')!r}, "
                           f"expected {FORMAT!r} version {' or '.join(map(str, READ_VERSIONS))}")
    return EpisodeData(arrays, meta)


def read_shard_meta(path: str | Path) -> dict[str, Any]:
    """A shard's metadata alone (its ``meta`` member; the arrays are not read).

    Raises:
        DatasetError: missing, truncated (no readable zip directory), without readable metadata, or
            of another format.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            text = str(z["meta"])
    except FileNotFoundError:
        raise DatasetError(f"{p}: shard missing") from None
    except KeyError:
        raise DatasetError(f"{p}: no readable metadata (no 'meta' member)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise DatasetError(f"{p}: corrupt or truncated shard ({type(exc).__name__}: {exc})") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{p}: no readable metadata ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("format_version") not in READ_VERSIONS:
        got = meta if not isinstance(meta, dict) else f"{meta.get('format')!r} version {meta.get('format_version')!r}"
        raise DatasetError(f"{p}: format {got}, expected {FORMAT!r} version {' or '.join(map(str, READ_VERSIONS))}")
    return meta


EXPERT_ENTRY_KEYS = ("kind", "status", "termination", "iterations", "labels", "max_gap", "time_limit_hit",
                     "budget_hit")
"""The expert facts a manifest line copies from ``meta.expert``."""
FILTER_KEYS = ("key", "source", "scenario_sha256", "terrain", "n_uavs", "obs_version", "shard")
"""Fields that selection (:meth:`agents.demos.data.DemoDataset.filter`, ``split``) relies on: a
manifest line that lacks one the shard has is refused."""


def _entry_sources(m: dict[str, Any]) -> dict[str, Callable[[], Any]]:
    sc = lambda: m["score"]  # noqa: E731
    return {
        "key": lambda: m["key"],
        "source": lambda: m["source"],
        "seed": lambda: m["seed"],
        "scenario_name": lambda: m["scenario_name"],
        "scenario_sha256": lambda: m["scenario_sha256"],
        "terrain": lambda: m["terrain"],
        "n_uavs": lambda: m["n_uavs"],
        "n_steps": lambda: m["n_steps"],
        "steps_flown": lambda: m["steps_flown"],
        "obs_version": lambda: m["obs_version"],
        "config_digest": lambda: m["config_digest"],
        "expert": lambda: {k: m["expert"][k] for k in EXPERT_ENTRY_KEYS},
        "J_itm": lambda: sc()["J_itm"],
        "J_proxy": lambda: sc()["J_proxy"],
        "penalty_total": lambda: sc()["penalty_total"],
        "return": lambda: m["return"],
        "chain_steps_itm": lambda: sc()["steps_chain_up_itm"],
        "chain_steps_proxy": lambda: sc()["steps_chain_up_proxy"],
        "violations": lambda: sc()["violation_counts"],
        "shard": lambda: f"{EPISODES}/{m['key']}.npz",
    }


def entry_fields(meta: dict[str, Any], *, partial: bool = False) -> dict[str, Any]:
    """The fields of an ``ok`` manifest line that copy the shard's metadata ``meta`` (all but
    ``status`` and ``digest``). ``partial``: leave out those ``meta`` lacks (older or minimal
    shards) instead of raising KeyError."""
    out: dict[str, Any] = {}
    for name, get in _entry_sources(meta).items():
        try:
            out[name] = get()
        except (KeyError, TypeError):
            if not partial:
                raise
    return out


def _differs(mine: Any, theirs: Any) -> bool:
    if isinstance(mine, dict) and isinstance(theirs, dict):  # sub-facts both record (older lines have fewer)
        return any(canonical_json(mine[k]) != canonical_json(theirs[k]) for k in mine.keys() & theirs.keys())
    return canonical_json(mine) != canonical_json(theirs)


def check_entry(entry: dict[str, Any], meta: dict[str, Any], path: str | Path) -> None:
    """Check an ``ok`` manifest line against its shard's metadata (:func:`entry_fields`): every
    field both record must agree, and the line must have every :data:`FILTER_KEYS` field the shard has.

    Raises:
        DatasetError: naming the shard, the first fields that differ and both values.
    """
    facts = entry_fields(meta, partial=True)
    bad = [k for k in facts if (k in entry and _differs(entry[k], facts[k])) or (k not in entry and k in FILTER_KEYS)]
    if bad:
        shown = "; ".join(f"{k}: manifest {entry.get(k, '(missing)')!r}, shard {facts[k]!r}" for k in bad[:3])
        raise DatasetError(f"{path}: the manifest line of episode {entry.get('key')!r} does not match the shard "
                           f"({shown})")


def obs_version_of(meta: dict[str, Any]) -> int:
    """The observation layout of a shard's ``obs`` (1 for format-1 shards, which do not record it)."""
    return int(meta.get("obs_version", 1))


def write_header(root: Path, header: dict[str, Any]) -> None:
    """Write ``dataset.json`` atomically."""
    text = json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **header}, indent=1, sort_keys=True)
    os.chmod(write_atomic(root / HEADER, _fsync_writer(text.encode("utf-8"))), 0o644)


def read_header(root: str | Path) -> dict[str, Any]:
    """``dataset.json`` of a dataset folder.

    Raises:
        DatasetError: missing, unreadable or of another format / version.
    """
    p = Path(root) / HEADER
    h = read_json(p, error=DatasetError, missing=f"{Path(root)} is not a demonstrations dataset")
    if not isinstance(h, dict) or h.get("format") != FORMAT:
        raise DatasetError(f"{p}: not a {FORMAT} dataset")
    if h.get("format_version") not in READ_VERSIONS:
        raise DatasetError(f"{p}: format version {h.get('format_version')!r}, this code reads "
                           f"{' and '.join(map(str, READ_VERSIONS))}")
    return h


def read_manifest(root: str | Path) -> list[dict[str, Any]]:
    """Every complete manifest line, in file order (a last line without its newline, cut off by
    a crash, is not complete and left out).

    Raises:
        DatasetError: a complete line that is not a JSON object with a ``key`` and a ``status``.
    """
    p = Path(root) / DATASET_MANIFEST
    if not p.exists():
        return []
    raw = p.read_bytes()
    lines = raw.split(b"\n")[:-1]  # the part after the last newline is incomplete (or empty)
    out = []
    for n, line in enumerate(lines, 1):
        try:
            e = json.loads(line)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{p}:{n}: not a JSON line ({exc})") from None
        if not isinstance(e, dict) or "key" not in e or e.get("status") not in ("ok", "failed"):
            raise DatasetError(f"{p}:{n}: not a manifest entry")
        out.append(e)
    return out


def repair_manifest(root: Path) -> bool:
    """Cut a last line that a crash left without its newline; returns whether anything was cut."""
    p = root / DATASET_MANIFEST
    if not p.exists():
        return False
    raw = p.read_bytes()
    if not raw or raw.endswith(b"\n"):
        return False
    with open(p, "r+b") as fh:
        fh.truncate(raw.rfind(b"\n") + 1)
        fh.flush()
        os.fsync(fh.fileno())
    return True


def append_manifest(root: Path, entry: dict[str, Any]) -> None:
    """Append one entry as a JSON line (one write on an O_APPEND descriptor, then fsync)."""
    line = (canonical_json(entry) + "\n").encode("utf-8")
    fd = os.open(root / DATASET_MANIFEST, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)
