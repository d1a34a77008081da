"""Reading configuration files and writing result files safely; shared by every package.

- :func:`read_yaml`: a YAML file's data, or an error of the caller's class that names the file and
  what went wrong (unreadable, malformed, a key given twice); never a raw ``OSError`` /
  ``YAMLError`` traceback.
- :func:`validation_message`: a pydantic ``ValidationError`` as one message listing every field
  that failed (dotted path) and why.
- :func:`validate_spec` / :func:`load_spec`: plain data (or a YAML file) validated into a model,
  every failure raised as the caller's error class with that message: the one way every
  YAML-backed config of the project is loaded.
- :func:`read_package_yaml`: a YAML file shipped as package data (read with ``importlib.resources``,
  so an installed wheel behaves like a checkout); a missing file is an error, never a silent fallback.
- :func:`with_defaults`: a mapping of settings completed, key by key and nested mapping by nested
  mapping, from a mapping of defaults.
- :func:`write_temp` / :func:`write_atomic`: write to a temporary file in the target's folder
  (then rename it over the target): a failure part-way leaves the previous file (if any)
  untouched and no partial file behind. Files get the permissions the process umask gives a new
  file (``0o666 & ~umask``), not ``mkstemp``'s ``0o600``.
- :class:`RunFolder`: a folder of results written as one unit: everything goes into a hidden
  staging folder beside the target, a manifest naming the files is written last, and the staging
  folder is renamed into place, so a reader sees the previous run or the new one, never a mix.
  It holds a :class:`FolderLock` beside the target while it runs, so a second run into the same
  target is refused, and removes the staging folders that a killed run of the same target left.
- :class:`FolderLock`: an exclusive ``flock`` on a lock file, naming the holder's pid, released by
  the kernel when the process dies.
- :func:`check_output_folder`: whether a folder can be created and written, before any work.
"""

from __future__ import annotations

import errno
import fcntl
import importlib.resources
import json
import os
import shutil
import tempfile
import uuid
from glob import escape as glob_escape
from pathlib import Path
from typing import Any, BinaryIO, Callable, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

__all__ = [
    "OutputError",
    "read_yaml",
    "read_package_yaml",
    "read_json",
    "with_defaults",
    "validation_message",
    "validate_spec",
    "load_spec",
    "current_umask",
    "new_file_mode",
    "write_temp",
    "write_atomic",
    "check_output_folder",
    "RunFolder",
    "FolderLock",
    "MANIFEST",
]

MANIFEST = "manifest.json"
"""File name of a :class:`RunFolder`'s manifest (written last)."""


class OutputError(ValueError):
    """An output location that cannot be used; the message names the path and the reason."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a mapping that gives one key twice."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} appears twice (lines {seen[key]} and {line})", key_node.start_mark
            )
        seen[key] = line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def read_yaml(path: str | Path, *, what: str, error: type[Exception] = ValueError) -> Any:
    """The data of the YAML file ``path`` (``what`` names it in messages, e.g. "scenario file").

    Raises:
        error: the file cannot be read, is not valid YAML or gives a key twice in one mapping;
            the message starts with the path.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{p}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise error(f"{p}: malformed YAML: {exc}") from None


def read_json(path: str | Path, *, error: type[Exception] = ValueError, missing: str | None = None,
              unreadable: str = "unreadable") -> Any:
    """The data of the JSON file ``path``.

    Raises:
        error: ``"<path>: missing (<missing>)"`` when the file does not exist and ``missing`` is
            given; else ``"<path>: <unreadable> (<reason>)"`` when it cannot be read, is not UTF-8
            or not JSON.
    """
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        if missing is None:
            raise error(f"{p}: {unreadable} ({exc})") from None
        raise error(f"{p}: missing ({missing})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{p}: {unreadable} ({exc})") from None


def read_package_yaml(package: str, name: str, *, what: str, error: type[Exception] = ValueError) -> Any:
    """The data of the YAML file ``name`` shipped in the package ``package`` (e.g. ``"baselines.data"``).

    Raises:
        error: the file is not in the installed package (a broken install), cannot be read or is
            not valid YAML; the message names the package and the file.
    """
    try:
        res = importlib.resources.files(package).joinpath(name)
    except ModuleNotFoundError as exc:
        raise error(f"{package}: package of the {what} is not installed ({exc})") from None
    if not res.is_file():
        raise error(f"{package}/{name}: {what} missing from the installed package (reinstall skyrelay)")
    with importlib.resources.as_file(res) as path:
        return read_yaml(path, what=what, error=error)


def with_defaults(defaults: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with every key it lacks taken from ``defaults``; where both hold a mapping under
    one key, the two mappings are completed the same way (recursively). Neither input is changed."""
    out = dict(defaults)
    for key, value in data.items():
        base = defaults.get(key)
        out[key] = with_defaults(base, value) if isinstance(base, dict) and isinstance(value, dict) else value
    return out


def validation_message(exc: ValidationError, *, title: str, root: str = "(top level)") -> str:
    """``title`` followed by one indented line per failed field: ``  dotted.path: reason``."""
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or root
        lines.append(f"  {loc}: {err['msg'].removeprefix('Value error, ')}")
    return title + ":\n" + "\n".join(lines)


M = TypeVar("M", bound=BaseModel)


def validate_spec(model: type[M], data: Any, *, title: str, error: type[Exception] = ValueError,
                  root: str = "(top level)", one_line: bool = False) -> M:
    """``data`` validated into ``model``; a non-mapping or a failed validation raises ``error`` whose
    message starts with ``title`` and names every failed field (:func:`validation_message`;
    ``one_line``: the fields joined by ``; `` on one line)."""
    if not isinstance(data, dict):
        raise error(f"{title}: expected a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        msg = validation_message(exc, title=title, root=root)
        if one_line:
            msg = msg.replace(":\n  ", ": ", 1).replace("\n  ", "; ")
        raise error(msg) from None


def load_spec(path: str | Path, model: type[M], *, what: str, error: type[Exception] = ValueError,
              root: str = "(top level)", one_line: bool = False, extra: dict[str, Any] | None = None) -> M:
    """A YAML file validated into ``model``: :func:`read_yaml` then :func:`validate_spec`, every
    error naming the file (``what``: the kind of file, for the message). ``extra``: keys added to the
    file's mapping before validation (for example its folder); the file may not set them itself."""
    p = Path(path)
    data = read_yaml(p, what=what, error=error)
    if extra:
        if not isinstance(data, dict):
            raise error(f"{p}: a {what} holds a mapping, got {type(data).__name__}")
        given = sorted(set(extra) & set(data))
        if given:
            raise error(f"{p}: {', '.join(given)} is set from the file's location, not in the file")
        data = {**data, **extra}
    return validate_spec(model, data, title=f"{p}: invalid {what}", error=error, root=root, one_line=one_line)


def current_umask() -> int:
    """The process's file-mode creation mask (read from ``/proc`` where possible, else by setting
    and restoring it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def new_file_mode(base: int = 0o666) -> int:
    """The permission bits a newly created file (``0o666``) or folder (``0o777``) gets under the umask."""
    return base & ~current_umask()


def _unlink_quietly(path: str | Path | None) -> None:
    if path is not None:
        try:
            os.unlink(path)
        except OSError:
            pass


def write_temp(directory: str | Path, write: Callable[[BinaryIO], None], *, prefix: str, suffix: str = ".tmp") -> Path:
    """Call ``write(fh)`` on a new binary temporary file in ``directory``, flush it to disk and give
    it the umask's permissions; return its path. On any failure the file is removed."""
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=directory)
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
            os.fchmod(fh.fileno(), new_file_mode())
        done, tmp = Path(tmp), None
        return done
    finally:
        _unlink_quietly(tmp)


def write_atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fh)`` on a binary temporary file next to ``path``, then rename it to ``path``."""
    path = Path(path)
    tmp: Path | None = None
    try:
        tmp = write_temp(path.parent, write, prefix="." + path.name + "-")
        os.replace(tmp, path)
        tmp = None
    finally:
        _unlink_quietly(tmp)
    return path


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_folder(path: str | Path, *, what: str = "output folder") -> None:
    """Check that ``path`` is, or can be created as, a folder this process can write into.

    Raises:
        OutputError: ``path`` (or a parent of it) is a file, or the folder (or the nearest
            existing parent, where it would be created) is not writable.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p} exists and is not a folder")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise OutputError(f"{what} {p}: {base} is a file, so no folder can be made below it")
    if not os.access(base, os.W_OK | os.X_OK):
        where = "" if base == p.absolute() else f" (its parent {base}, where it would be created, is not)"
        raise OutputError(f"{what} {p} is not writable{where}")


class FolderLock:
    """An exclusive lock on the file ``path`` (``flock``; the kernel releases it when the process
    dies, so a killed holder never leaves a stale lock). The holder writes its pid into the file,
    so that a refused run can name it.

    Args:
        path: the lock file (created, with its parents and the umask's permissions).
        what: what the lock guards, for the message (e.g. ``"--out /runs/a"``).
        error: the class of the error raised when another process holds the lock.
        message: the whole refusal instead (``"<message> (pid N)"``), e.g. ``"<folder>: another
            skyrelay train run is writing this folder"``.
        remove: delete the lock file on :meth:`release` (default). A lock file inside the folder
            it guards (``<folder>/.lock``) is kept instead.
    """

    def __init__(self, path: str | Path, *, what: str = "", error: type[Exception] = OutputError,
                 message: str | None = None, remove: bool = True) -> None:
        if not what and message is None:
            raise ValueError("FolderLock needs what= or message=")
        self.path = Path(path)
        self.what = what
        self.error = error
        self.message = message
        self.remove = remove
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "FolderLock":
        """Take the lock without waiting.

        Raises:
            error: another process holds it (the message names ``what`` and the holder's pid).
        """
        if self._fd is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, new_file_mode())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                pid = _read_pid(fd)
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise
                if self.message is not None:
                    raise self.error(self.message + (f" (pid {pid})" if pid is not None else "")) from None
                holder = f"pid {pid}" if pid is not None else "another process"
                raise self.error(f"{self.what}: another run ({holder}) is writing it; wait for it to end "
                                 f"or choose another folder") from None
            # a holder that released may have removed the file meanwhile: lock the file the path names
            try:
                same = os.path.samestat(os.stat(self.path), os.fstat(fd))
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
                self._fd = fd
                return self
            os.close(fd)
        raise self.error(f"{self.what}: cannot take the lock {self.path} (it keeps being replaced)")

    def release(self, *, remove: bool | None = None) -> None:
        """Release the lock; ``remove`` (default: the constructor's): delete the lock file first
        (while still holding it)."""
        if self._fd is None:
            return
        if self.remove if remove is None else remove:
            _unlink_quietly(self.path)
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii").strip()
        return int(text) if text else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None


class RunFolder:
    """The outputs of one run, made visible at ``target`` all at once.

    :meth:`open` takes the run's lock (:class:`FolderLock` on ``.<name>.lock`` beside the target: a
    second run into the same target is refused, naming the holder's pid), removes the staging
    folders and moved-aside runs that a killed run of the same target left beside it, checks the
    target (a folder that does not exist, is empty, or holds only files ``is_run_file`` accepts: a
    previous run's) and creates a hidden staging folder beside it; write the run's files into
    :attr:`staging`; :meth:`commit` writes the manifest (:data:`MANIFEST`: every file's name and
    size, plus ``meta``) last and renames the staging folder to ``target`` (a previous run there is
    moved aside first and then deleted, file by file, so nothing that is not a run file is ever
    deleted). :meth:`discard` (also on leaving a ``with`` block without a commit) removes the
    staging folder and any parent folders :meth:`open` created. The lock is released on leaving
    the ``with`` block (or by :meth:`close`) and its file removed.
    """

    def __init__(self, target: str | Path, is_run_file: Callable[[str], bool], *, what: str = "output folder") -> None:
        self.target = Path(target)
        self.what = what
        self._is_run_file = is_run_file
        self.staging: Path | None = None
        self._made_parents: list[Path] = []
        self._locks: list[FolderLock] = []
        self.committed = False

    @property
    def lock_path(self) -> Path:
        """The lock file, beside the target: ``.<name>.lock``."""
        return self.target.absolute().parent / f".{self.target.name}.lock"

    def open(self) -> Path:
        """Lock, clean up after killed runs, check the target and create the staging folder;
        returns the staging folder's path.

        Raises:
            OutputError: another run holds the lock, the target cannot be written, or it holds
                files that are not a run's.
        """
        check_output_folder(self.target, what=self.what)
        parent = self.target.absolute().parent
        missing = []
        p = parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        try:
            for m in reversed(missing):
                m.mkdir()
                self._made_parents.append(m)
            self._locks.append(FolderLock(self.lock_path, what=f"{self.what} {self.target}").acquire())
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.what} {self.target}: cannot create a folder there ({exc.strerror or exc})") from None
        except BaseException:
            self.discard()
            raise
        try:
            self._remove_stale()
            self._check_target()
            self.staging = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.partial-", dir=parent))
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.what} {self.target}: cannot create a folder there ({exc.strerror or exc})") from None
        except BaseException:
            self.discard()
            raise
        return self.staging

    def retarget(self, target: str | Path) -> None:
        """Commit to ``target`` instead of the folder given at construction: a folder beside it
        (same parent, so the staging folder is renamed there as well). Its lock is taken, what
        killed runs left beside it is removed and it is checked as :meth:`open` checks; the first
        target stays locked until the run ends.

        Raises:
            OutputError: ``target`` has another parent, is locked by another run or holds files
                that are not a run's.
        """
        new = Path(target)
        if new.absolute() == self.target.absolute():
            return
        if new.absolute().parent != self.target.absolute().parent:
            raise OutputError(f"{self.what} {new}: a run can only be moved to a folder beside {self.target}")
        check_output_folder(new, what=self.what)
        lock = FolderLock(new.absolute().parent / f".{new.name}.lock", what=f"{self.what} {new}").acquire()
        self._locks.append(lock)
        self.target = new
        self._remove_stale()
        self._check_target()

    def _check_target(self) -> None:
        if not self.target.is_dir():
            return
        try:
            foreign = sorted(e.name for e in self.target.iterdir() if not self._is_run_file(e.name))
        except OSError as exc:
            raise OutputError(f"{self.what} {self.target}: cannot list it ({exc.strerror or exc})") from None
        if foreign:
            raise OutputError(
                f"{self.what} {self.target} holds files that are not a previous run's ({', '.join(foreign[:5])}"
                f"{', ...' if len(foreign) > 5 else ''}); choose a new or empty folder"
            )

    def _remove_stale(self) -> None:
        """Remove what killed runs of this target left beside it: staging folders
        (``.<name>.partial-*``) and moved-aside previous runs (``.<name>.old-*``). Called with the
        lock held, so no live run of this target owns them; only run files are deleted. A run
        killed between moving the previous run aside and renaming its own into place left no
        target: the previous run is then moved back instead."""
        parent = self.target.absolute().parent
        name = glob_escape(self.target.name)
        for pattern in (f".{name}.partial-*", f".{name}.old-*"):
            stale = [e for e in parent.glob(pattern) if e.is_dir() and not e.is_symlink()]
            if ".old-" in pattern and stale and not self.target.exists():
                newest = max(stale, key=lambda e: e.stat().st_mtime)
                os.rename(newest, self.target)
                stale.remove(newest)
            for e in stale:
                self._remove_old_run(e)

    def commit(self, meta: dict[str, Any] | None = None, *, before_rename: Callable[[], None] | None = None) -> Path:
        """Write the manifest and move the staging folder to the target; returns the target.

        ``before_rename``: called just before the target is touched; an exception it raises
        leaves the target as it was (the staging folder is then removed on leaving the ``with``
        block, or by :meth:`discard`)."""
        if self.staging is None:
            raise RuntimeError("RunFolder.commit before open")
        files = sorted(
            (e for e in self.staging.iterdir() if e.is_file() and e.name != MANIFEST and not e.name.startswith(".")),
            key=lambda e: e.name,
        )
        manifest = {"files": {e.name: e.stat().st_size for e in files}, **(meta or {})}
        text = json.dumps(manifest, indent=1).encode("utf-8")
        write_atomic(self.staging / MANIFEST, lambda fh: fh.write(text))
        os.chmod(self.staging, new_file_mode(0o777))
        if before_rename is not None:
            before_rename()
        old: Path | None = None
        if self.target.exists():
            old = self.target.with_name(f".{self.target.name}.old-{uuid.uuid4().hex[:12]}")
            os.rename(self.target, old)
        try:
            os.rename(self.staging, self.target)
        except BaseException:
            if old is not None:
                os.rename(old, self.target)
            raise
        self.staging, self.committed = None, True
        if old is not None:
            self._remove_old_run(old)
        return self.target

    def _remove_old_run(self, old: Path) -> None:
        for e in old.iterdir():
            if self._is_run_file(e.name) and e.is_file():
                _unlink_quietly(e)
        try:
            old.rmdir()
        except OSError:
            pass  # something that is not a run file appeared there meanwhile: keep it

    def discard(self) -> None:
        """Remove the staging folder (if any), release the lock and remove the parent folders
        :meth:`open` created."""
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self.close()
        for m in reversed(self._made_parents):
            try:
                m.rmdir()
            except OSError:
                break
        self._made_parents = []

    def close(self) -> None:
        """Release the lock (and remove its file)."""
        while self._locks:
            self._locks.pop().release()

    def __enter__(self) -> "RunFolder":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        if not self.committed:
            self.discard()
        self.close()
