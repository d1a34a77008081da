"""Reading configuration files and writing result files safely; shared by every package.

- :func:`read_yaml`: a YAML file's data, or an error of the caller's class that names the file and
  what went wrong (unreadable, malformed); never a raw ``OSError`` / ``YAMLError`` traceback.
- :func:`validation_message`: a pydantic ``ValidationError`` as one message listing every field
  that failed (dotted path) and why.
- :func:`write_atomic`: write to a temporary file in the target's folder, then rename it over the
  target: a failure part-way leaves the previous file (if any) untouched and no partial file behind.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable

import yaml
from pydantic import ValidationError

__all__ = ["read_yaml", "validation_message", "write_atomic"]


def read_yaml(path: str | Path, *, what: str, error: type[Exception] = ValueError) -> Any:
    """The data of the YAML file ``path`` (``what`` names it in messages, e.g. "scenario file").

    Raises:
        error: the file cannot be read or is not valid YAML; the message starts with the path.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{p}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{p}: malformed YAML: {exc}") from None


def validation_message(exc: ValidationError, *, title: str, root: str = "(top level)") -> str:
    """``title`` followed by one indented line per failed field: ``  dotted.path: reason``."""
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or root
        lines.append(f"  {loc}: {err['msg'].removeprefix('Value error, ')}")
    return title + ":\n" + "\n".join(lines)


def write_atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fh)`` on a binary temporary file next to ``path``, then rename it to ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + "-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
        tmp = None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return path
