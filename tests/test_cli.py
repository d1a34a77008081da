"""The ``skyrelay`` command line: scenario show, terrain info, and clear errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _write_hgt(path: Path, n: int = 1201, void_at: tuple[int, int] | None = None) -> None:
    z = (np.add.outer(np.arange(n), np.arange(n)) % 500).astype(">i2")
    if void_at is not None:
        z[void_at] = -32768
    z.tofile(path)


def test_scenario_show_prints_and_writes_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "maps" / "paper.png"
    assert main(["scenario", "show", str(ROOT / "configs" / "paper.yaml"), "--map", str(out)]) == 0
    text = capsys.readouterr().out
    assert "name: paper" in text and "terrain:" in text and "max_m" in text and "N = 50" in text
    assert "direct link (base <-> target)" in text and text.rstrip().count("DOWN") == 1
    assert "class: needs relays, and a placement closes the chain (needs_relays)" in text
    assert "relay placement: needs_relays: placement held from step" in text
    assert "uav_1: (" in text and "loiter radius" in text
    assert "chain-up bound: at most" in text and "proved for median quantiles" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.parent.glob("*.tmp")), "no temporary file is left behind"


def test_scenario_show_bad_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    assert main(["scenario", "show", str(bad), "--map", str(tmp_path / "m.png")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "terrain" in err
    assert not (tmp_path / "m.png").exists()


def test_terrain_info_on_a_synthetic_tile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tile = tmp_path / "N10E020.hgt"
    _write_hgt(tile, void_at=(5, 7))
    assert main(["terrain", "info", str(tile), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_voids"] == 1 and info["n_samples"] == 1201 * 1201
    assert info["lat_min_deg"] == 10.0 and info["lon_min_deg"] == 20.0
    assert info["max_m"] == 499.0 and info["min_m"] == 0.0


def test_terrain_info_bad_tile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tile = tmp_path / "N10E020.hgt"
    tile.write_bytes(b"\x00" * 1000)
    assert main(["terrain", "info", str(tile)]) == 2
    err = capsys.readouterr().err
    assert "N10E020.hgt" in err


def test_parser_lists_the_subcommands() -> None:
    p = build_parser()
    help_text = p.format_help()
    for cmd in ("scenario", "terrain", "plan"):
        assert cmd in help_text
