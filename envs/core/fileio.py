"""Reading configuration files and writing result files safely; shared by every package.

- :func:`read_yaml`: a YAML file's data, or an error of the caller's class that names the file and
  what went wrong (unreadable, malformed); never a raw ``OSError`` / ``YAMLError`` traceback.
- :func:`validation_message`: a pydantic ``ValidationError`` as one message listing every field
  that failed (dotted path) and why.
- :func:`read_package_yaml`: a YAML file shipped as package data (read with ``importlib.resources``,
  so an installed wheel behaves like a checkout); a missing file is an error, never a silent fallback.
- :func:`with_defaults`: a mapping of settings completed, key by key and nested mapping by nested
  mapping, from a mapping of defaults.
- :func:`write_atomic`: write to a temporary file in the target's folder, then rename it over the
  target: a failure part-way leaves the previous file (if any) untouched and no partial file behind.
"""

from __future__ import annotations

import importlib.resources
import os
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable

import yaml
from pydantic import ValidationError

__all__ = ["read_package_yaml", "read_yaml", "validation_message", "with_defaults", "write_atomic"]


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
