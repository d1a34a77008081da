"""envs.core.provenance: the code version and load average recorded beside timed results."""

from __future__ import annotations

import re
from pathlib import Path

from envs.core.provenance import code_version, load_average

ROOT = Path(__file__).resolve().parents[1]


def test_load_average_is_three_numbers():
    assert re.fullmatch(r"\d+\.\d\d \d+\.\d\d \d+\.\d\d", load_average())


def test_code_version_names_the_checkout_or_falls_back(tmp_path):
    v = code_version(ROOT)
    if (ROOT / ".git").exists():
        assert re.fullmatch(r"[0-9a-f]{7,}(-dirty)?|.+-g[0-9a-f]{7,}(-dirty)?", v)
    assert code_version(tmp_path) in {"unknown"} or code_version(tmp_path).startswith("skyrelay ")  # not a checkout
