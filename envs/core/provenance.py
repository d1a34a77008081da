"""What a timed result needs beside it: the code that produced it and how loaded the machine was.

- :func:`load_average`: the 1/5/15-minute load averages as ``"0.52 1.06 1.63"`` (``"n/a"`` where
  the platform has none).
- :func:`code_version`: ``git describe --always --dirty`` of the checkout this package is imported
  from (``"1fc197e"``, ``"1fc197e-dirty"`` with uncommitted changes), else the installed
  distribution's version (``"skyrelay 0.1.0"``), else ``"unknown"``.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

__all__ = ["code_version", "load_average"]


def load_average() -> str:
    """The 1/5/15-minute load averages, e.g. ``"0.52 1.06 1.63"`` (``"n/a"`` where unavailable)."""
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except (OSError, AttributeError):
        return "n/a"


def code_version(root: str | Path | None = None) -> str:
    """The code's version (see the module docstring); ``root``: the checkout to describe (default:
    the one holding this package)."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    try:
        return subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=7"],
                              capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"skyrelay {version('skyrelay')}"
    except PackageNotFoundError:
        return "unknown"
