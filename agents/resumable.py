"""A run folder written in place and continued by a rerun of the same command: the resumable
counterpart of :class:`envs.core.fileio.RunFolder`, shared by ``skyrelay demos`` (a dataset, one
shard per scenario) and ``skyrelay train`` (checkpoints per stage).

:class:`~envs.core.fileio.RunFolder` stages a whole run beside the target and renames it into
place at the end, so a killed run leaves nothing behind: right for ``plan`` and ``evaluate``,
which are redone in minutes. Demonstrations and training take hours; a killed run must keep what
it finished and the next run continue from there, so they write into the folder itself, every
file atomically (:func:`envs.core.fileio.write_atomic`), and :class:`ResumableFolder` guards it:

- a state file (JSON) names the digest of the config that made the folder: opening the folder
  with the same digest continues it (:attr:`ResumableFolder.resumed`), with another is refused
  (the caller's error class, naming both digests), so two configs never mix in one folder;
- an exclusive lock (:class:`envs.core.fileio.FolderLock` on ``<folder>/.lock``, released by the
  kernel when the process dies) keeps a second run out while one writes;
- an optional check of the folder's content runs under the lock, before the state is read or
  written (``check``), so that a folder the caller refuses gets no state file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

from envs.core.fileio import FolderLock, read_json, write_atomic

__all__ = ["LOCK_FILE", "FolderLock", "ResumableFolder"]

LOCK_FILE = ".lock"


def _read_state(path: Path, error: type[Exception]) -> dict[str, Any]:
    data = read_json(path, error=error)
    if not isinstance(data, dict):
        raise error(f"{path}: not a run state (a JSON object)")
    return data


def _write_state(path: Path, state: dict[str, Any]) -> None:
    text = json.dumps(state, indent=1, allow_nan=True, default=float).encode("utf-8")
    write_atomic(path, lambda fh: fh.write(text))




class ResumableFolder:
    """The folder ``root`` of a resumable run (see the module docstring).

    Args:
        root: the folder (created with its parents).
        state_file: the state file's path inside ``root`` (e.g. ``"checkpoint/run.json"``).
        digest: the config's digest. digest_key: its key in the state.
        what: what the folder holds, for messages ("run", "dataset"). command: who writes it
            (for the lock's message). hint: appended to the digest-mismatch message.
        error: the class of the errors raised.
        read, write: read / write the state of ``root`` (default: the JSON file ``state_file``).
    """

    def __init__(self, root: str | Path, *, state_file: str, digest: str, digest_key: str = "digest",
                 what: str = "run", command: str = "skyrelay", hint: str = "", error: type[Exception] = ValueError,
                 read: Callable[[Path], dict[str, Any]] | None = None,
                 write: Callable[[Path, dict[str, Any]], None] | None = None) -> None:
        self.root = Path(root)
        self.state_path = self.root / state_file
        self.digest, self.digest_key = digest, digest_key
        self.what, self.command, self.hint, self.error = what, command, hint, error
        self._read = read or (lambda root: _read_state(self.state_path, self.error))
        self._write = write or (lambda root, state: _write_state(self.state_path, state))
        self.state: dict[str, Any] = {}
        self.resumed = False
        self._lock: Any = None

    def open(self, initial: dict[str, Any], *, check: Callable[[Path], None] | None = None) -> ResumableFolder:
        """Create and lock the folder, run ``check(root)`` (under the lock; it raises to refuse the
        folder), then continue its state (same digest) or start it as ``{digest_key: digest, **initial}``.

        Raises:
            error: another run holds the lock; the folder holds a run of another config.
            whatever ``check`` raises (the state is neither read nor written).
        """
        self.root.mkdir(parents=True, exist_ok=True)
        self._acquire()
        try:
            if check is not None:
                check(self.root)
            if self.state_path.exists():
                self.state = self._read(self.root)
                found = self.state.get(self.digest_key)
                if found != self.digest:
                    raise self.error(f"{self.root} holds a {self.what} of another config (digest {str(found)[:12]}, "
                                     f"this config {self.digest[:12]}){self.hint}")
                self.resumed = True
            else:
                self.state = {self.digest_key: self.digest, **initial}
                self.state_path.parent.mkdir(parents=True, exist_ok=True)
                self.save()
        except BaseException:
            self.close()
            raise
        return self

    def save(self) -> None:
        """Write the state (atomically)."""
        self._write(self.root, self.state)

    def _acquire(self) -> None:
        self._lock = FolderLock(self.root / LOCK_FILE, error=self.error, remove=False,
                                message=f"{self.root}: another {self.command} run is writing this folder").acquire()

    def close(self) -> None:
        """Release the lock (the folder and its state stay)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> ResumableFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
