"""Reliability: bad input gets one clear error, implausible input is refused, and work is
never lost (output checked before solving, a run written as one unit, SIGINT / SIGTERM handled).

CLI cases run ``python -m agents.cli`` in a subprocess and check the exit status, that stderr holds
one ``skyrelay: error:`` line and no traceback, and what the output folder holds afterwards.
"""

from __future__ import annotations

import json
import os
import select
import signal
import stat
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

from baselines.plan import PLAN_NPZ, Plan, PlanError
from baselines.planner import PlannerSettings, plan
from envs.core.fileio import MANIFEST, OutputError, RunFolder, check_output_folder, read_yaml, write_atomic
from envs.mission.world import World
from envs.mission.actions import ActionError, validate_actions
from envs.scenario.model import ScenarioError, ScenarioWarning, default_scenario, default_scenario_path, scenario_from_dict
from envs.terrain.dem import TerrainError, check_heights, hgt_info, read_hgt
from envs.terrain.geodesy import Origin
from envs.terrain.grid import Terrain

ROOT = Path(__file__).resolve().parents[1]
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
SHORT_STARTS = ((6000.0, 4500.0, 450.0), (6000.0, 5000.0, 450.0))


def _cli(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "agents.cli", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


def _assert_one_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("skyrelay: error:")]
    assert len(errors) == 1, r.stderr
    for n in needles:
        assert n in r.stderr, (n, r.stderr)


def _paper() -> dict:
    return yaml.safe_load(default_scenario_path().read_text())


def _write_scenario(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _swapped_tile(path: Path) -> Path:
    """An SRTM3 tile of plausible heights (0..499 m) written little-endian (the wrong byte order)."""
    (np.add.outer(np.arange(1201), np.arange(1201)) % 500).astype("<i2").tofile(path)
    return path


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.exists() else {}


def _short_data() -> dict:
    d = default_scenario().to_dict()
    d["time"]["horizon_s"] = 24.0
    d["milp"]["r_con_init_m"] = 4100.0
    for u, s in zip(d["uavs"], SHORT_STARTS):
        u["start_m"] = list(s)
    return d


# ------------------------------------------------------------------------------ YAML and strict types


def test_yaml_duplicate_keys_are_refused(tmp_path):
    p = tmp_path / "dup.yaml"
    p.write_text("a: 1\nb:\n  c: 2\n  c: 3\n")
    with pytest.raises(ValueError, match=r"dup\.yaml: malformed YAML: .*'c' appears twice \(lines 3 and 4\)"):
        read_yaml(p, what="thing")
    assert read_yaml(_write_scenario(tmp_path / "ok.yaml", {"a": {"b": 1}, "c": [1, 2]}), what="x") == {"a": {"b": 1}, "c": [1, 2]}


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        (("time", "dt_s"), True, "dt_s: expected a number, got the boolean True"),
        (("time", "horizon_s"), "150", "horizon_s: expected a number, got the string '150'"),
        (("uavs", 0, "start_m"), [6000.0, "5500", 250.0], "start_m: item 1: expected a number"),
        (("penalties", "early_end_chain"), 1, "early_end_chain: expected true or false, got 1"),
        (("radio", "itm", "pol"), True, "pol: expected a number, got the boolean True"),
        (("milp", "gamma_chain"), float("inf"), "gamma_chain: expected a finite number"),
        (("uavs", 0, "v_max_mps"), 1e12, "v_max_mps: Input should be less than or equal to 200"),
        (("terrain", "resolution_m"), 0.05, "resolution_m: Input should be greater than or equal to 1"),
        (("area", "x_max"), 2.0e6, "area.x_max: Input should be less than or equal to 1000000"),
        (("time", "dt_s"), 1e-6, "more than the 100000 allowed"),
    ],
)
def test_strict_types_and_plausible_magnitudes(path, value, needle):
    d = _paper()
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(d, source_dir=default_scenario_path().parent)
    assert needle in str(info.value)


def test_low_ceiling_is_reported_and_impossible_start_refused():
    d = _paper()
    d["area"]["z_max"] = 340.0  # the area's terrain rises to 252 m; d_TIN = 100 m
    sc = scenario_from_dict(d, source_dir=default_scenario_path().parent)
    with pytest.warns(ScenarioWarning, match=r"z_max = 340 m is below the highest terrain \+ safety.d_tin_m"):
        World(sc)
    d["area"]["z_max"] = 260.0
    d["safety"]["d_tin_m"] = 300.0  # no start can be 300 m above ground under a 260 m ceiling
    for u in d["uavs"]:
        u["start_m"][2] = 255.0
    with pytest.raises(ScenarioError, match="less than safety.d_tin_m|no room under area.z_max"):
        World(scenario_from_dict(d, source_dir=default_scenario_path().parent))


# ------------------------------------------------------------------------------ terrain


def test_dem_heights_are_checked(tmp_path):
    tile = _swapped_tile(tmp_path / "N55W003.hgt")
    for read in (read_hgt, hgt_info):
        with pytest.raises(TerrainError, match=r"N55W003\.hgt: .* outside the plausible heights -500\.\.9000 m.*byte order\?"):
            read(tile)
    noise = np.random.default_rng(0).integers(-32767, 32767, (50, 50)).astype(np.int16)
    with pytest.raises(TerrainError, match="is this elevation data"):
        check_heights(noise, what="noise")
    ok = np.full((4, 4), 100, dtype=np.int16)
    ok[0, 0] = -32768  # a void is not a height
    check_heights(ok, what="ok")
    check_heights(np.array([[np.nan, 8800.0], [-420.0, 0.0]]), what="floats", void_value=None)


def test_terrain_grid_size_is_checked_before_allocating():
    from envs.terrain.dem import load_embedded_dem

    d = load_embedded_dem("N55W003_lothian")
    origin = Origin(55.88, -2.3717)
    tracemalloc.start()
    try:
        with pytest.raises(TerrainError, match=r"7,601 x 7,601 samples, more than the 16,000,000 allowed"):
            Terrain.from_dem(d, origin, (0.0, 7000.0), (0.0, 7000.0), resolution_m=1.0, margin_m=300.0)
        # 3,501 x 3,501 samples are allowed, but the window lies outside the DEM: refused from its edges
        with pytest.raises(TerrainError, match="outside the DEM"):
            Terrain.from_dem(d, origin, (0.0, 350_000.0), (0.0, 350_000.0), resolution_m=100.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, f"{peak / 1e6:.0f} MB allocated before the refusal"


# ------------------------------------------------------------------------------ actions


def test_actions_must_be_a_dict_of_real_triples():
    agents = ["uav_0", "uav_1"]
    z = np.zeros(3)
    cases = [
        ([z, z], "actions must be a dict"),
        (None, "actions must be a dict"),
        ({"uav_0": ["0.5", 0, 0], "uav_1": z}, "real numbers, got str"),
        ({"uav_0": [True, 0.0, 0.0], "uav_1": z}, "real numbers, got bool"),
        ({"uav_0": [0.5 + 1j, 0, 0], "uav_1": z}, "real numbers, got complex"),
        ({"uav_0": np.array([0.5 + 1j, 0, 0]), "uav_1": z}, "dtype complex128"),
        ({"uav_0": np.array(["0.5", "0", "0"]), "uav_1": z}, "dtype <U3"),
        ({"uav_0": np.array([True, False, True]), "uav_1": z}, "dtype bool"),
        ({"uav_0": "0.5 0 0", "uav_1": z}, "got str"),
        ({"uav_0": z}, "no action for live agent 'uav_1'"),
        ({"uav_0": np.zeros(2), "uav_1": z}, "must have 3 values"),
        ({"uav_0": z, "uav_1": z, "uav_9": z}, "unknown or finished agent(s) ['uav_9']"),
    ]
    for actions, needle in cases:
        with pytest.raises(ActionError) as info:
            validate_actions(actions, agents)
        assert needle in str(info.value), (actions, str(info.value))
        assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    out = validate_actions({"uav_0": [1, 0, -1], "uav_1": np.array([0.5, 0, 0], dtype=np.float32)}, agents)
    assert out.dtype == np.float64 and out.tolist() == [[1.0, 0.0, -1.0], [0.5, 0.0, 0.0]]


def test_env_step_refuses_bad_actions_without_changing_state():
    from envs.relay_env import parallel_env

    env = parallel_env(link_mode="proxy", itm_diagnostics=False)
    env.reset(seed=0)
    for bad in ([np.zeros(3), np.zeros(3)], None, {"uav_0": ["1", "0", "0"], "uav_1": np.zeros(3)}):
        with pytest.raises(ActionError, match=r"step\(\): "):
            env.step(bad)
    assert env.step_index == 0
    env.step({"uav_0": np.zeros(3), "uav_1": [0, 0, 0]})
    assert env.step_index == 1


# ------------------------------------------------------------------------------ plans


@pytest.fixture(scope="module")
def short_scenario():
    return scenario_from_dict(_short_data(), source_dir=default_scenario_path().parent)


@pytest.fixture(scope="module")
def one_plan(short_scenario):
    return plan(short_scenario, PlannerSettings(rule="fixed", time_limit_s=20.0, rel_gap=1e-3, max_iterations=1))


def _rewrite_npz(folder: Path, **changes: np.ndarray) -> None:
    with np.load(folder / PLAN_NPZ) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    with open(folder / PLAN_NPZ, "wb") as fh:
        np.savez(fh, **arrays)


def test_plan_load_refuses_nan_and_inconsistent_positions(one_plan, tmp_path):
    for name, change, needle in (
        ("nan", "velocities_mps", "velocities_mps holds NaN"),
        ("moved", "positions_m", r"do not follow eq\. \(2\)"),
        ("shape", "b_chain", "b_chain has shape"),
    ):
        d = tmp_path / name
        one_plan.save(d)
        a = getattr(one_plan, change).copy()
        if name == "nan":
            a[1, 0, 0] = np.nan
        elif name == "moved":
            a[3, 1, 2] += 0.5
        else:
            a = a[:-1]
        _rewrite_npz(d, **{change: a})
        with pytest.raises(PlanError, match=needle):
            Plan.load(d)
    d = tmp_path / "edited"
    one_plan.save(d)
    meta = json.loads((d / "plan.json").read_text())
    meta["scenario"]["time"]["horizon_s"] = 30.0
    (d / "plan.json").write_text(json.dumps(meta))
    with pytest.raises(PlanError, match="does not match its fingerprint"):
        Plan.load(d)


def test_plan_consumers_check_the_scenario(one_plan, short_scenario, tmp_path):
    acts = one_plan.to_actions(short_scenario)
    assert len(acts) == short_scenario.n_steps == one_plan.n_steps
    assert len(one_plan.to_actions()) == one_plan.n_steps  # its own scenario
    longer = _short_data()
    longer["time"]["horizon_s"] = 60.0
    sc_long = scenario_from_dict(longer, source_dir=default_scenario_path().parent)
    with pytest.raises(PlanError, match="fingerprint"):
        one_plan.to_actions(sc_long)
    from baselines.plots import write_figures

    with pytest.raises(PlanError, match="fingerprint"):
        write_figures(one_plan, sc_long, tmp_path / "figs")
    assert not (tmp_path / "figs").exists()

    from envs.mission.evaluate import score

    p, v = one_plan.positions_m, one_plan.velocities_mps
    with pytest.raises(ValueError, match="not the scenario's start"):
        score(short_scenario, p + np.array([50.0, 0.0, 0.0]), v)
    s = score(short_scenario, p + np.array([50.0, 0.0, 0.0]), v, start_tol_m=None)
    assert s.n_steps == one_plan.n_steps


# ------------------------------------------------------------------------------ files


def test_files_respect_the_umask(one_plan, tmp_path):
    old = os.umask(0o027)
    try:
        write_atomic(tmp_path / "a.txt", lambda fh: fh.write(b"x"))
        one_plan.save(tmp_path / "p")
        run = RunFolder(tmp_path / "run", lambda name: True)
        staging = run.open()
        write_atomic(staging / "f.txt", lambda fh: fh.write(b"y"))
        run.commit()
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(tmp_path / "a.txt") == 0o640
    assert mode(tmp_path / "p" / "plan.json") == mode(tmp_path / "p" / PLAN_NPZ) == 0o640
    assert mode(tmp_path / "run") == 0o750 and mode(tmp_path / "run" / "f.txt") == 0o640


def test_run_folder_is_one_unit(tmp_path):
    target = tmp_path / "deep" / "er" / "run"
    with RunFolder(target, lambda n: n.endswith(".txt")) as run:
        write_atomic(run.staging / "a.txt", lambda fh: fh.write(b"one"))
        run.commit({"status": "complete"})
    assert sorted(p.name for p in target.iterdir()) == ["a.txt", MANIFEST]
    assert json.loads((target / MANIFEST).read_text()) == {"files": {"a.txt": 3}, "status": "complete"}
    # a second run replaces the first as a whole
    with RunFolder(target, lambda n: n.endswith(".txt") or n == MANIFEST) as run:
        write_atomic(run.staging / "b.txt", lambda fh: fh.write(b"two"))
        run.commit()
    assert sorted(p.name for p in target.iterdir()) == ["b.txt", MANIFEST]
    # a run that fails part-way leaves everything as it was, no staging folder behind
    before = _snapshot(target)
    with pytest.raises(RuntimeError):
        with RunFolder(target, lambda n: True) as run:
            write_atomic(run.staging / "c.txt", lambda fh: fh.write(b"three"))
            raise RuntimeError("boom")
    assert _snapshot(target) == before
    assert sorted(p.name for p in target.parent.iterdir()) == ["run"]
    # parents created for a run that never commits are removed again
    with RunFolder(tmp_path / "new" / "run", lambda n: True):
        pass
    assert not (tmp_path / "new").exists()
    # a folder with foreign files is refused, untouched
    (target / "notes.doc").write_text("mine")
    with pytest.raises(OutputError, match=r"holds files that are not a previous run's \(notes.doc\)"):
        RunFolder(target, lambda n: n.endswith(".txt") or n == MANIFEST).open()
    assert (target / "notes.doc").read_text() == "mine"


def test_check_output_folder(tmp_path, monkeypatch):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        check_output_folder(f)
    with pytest.raises(OutputError, match="is a file, so no folder can be made below it"):
        check_output_folder(f / "sub" / "run")
    check_output_folder(tmp_path / "a" / "b")
    assert not (tmp_path / "a").exists()
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(OutputError, match="is not writable"):
        check_output_folder(tmp_path / "a" / "b")


# ------------------------------------------------------------------------------ CLI: one clear error, exit 2


def test_cli_terrain_errors(tmp_path):
    swapped = _swapped_tile(tmp_path / "N55W003.hgt")
    _assert_one_error(_cli("terrain", "info", str(swapped), cwd=tmp_path), "byte order?")
    _assert_one_error(_cli("terrain", "info", str(tmp_path / "missing.tif"), cwd=tmp_path), "missing.tif: no such file")
    (tmp_path / "dem.tif").write_bytes(b"II*\x00")
    has_rasterio = subprocess.run([sys.executable, "-c", "import rasterio"], capture_output=True).returncode == 0
    r = _cli("terrain", "info", str(tmp_path / "dem.tif"), cwd=tmp_path)
    _assert_one_error(r, "dem.tif: cannot read as GeoTIFF" if has_rasterio else "needs the optional dependency 'rasterio'")
    (tmp_path / "N10E020.hgt").mkdir()
    _assert_one_error(_cli("terrain", "info", str(tmp_path / "N10E020.hgt"), cwd=tmp_path), "not a file")


@pytest.mark.skipif(IS_ROOT, reason="root reads and writes any file: permissions cannot be tested")
def test_cli_permission_errors(tmp_path):
    tile = tmp_path / "N10E020.hgt"
    tile.write_bytes(b"\x00" * (2 * 1201 * 1201))
    tile.chmod(0)
    _assert_one_error(_cli("terrain", "info", str(tile), cwd=tmp_path), "cannot read", "ermission denied")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        paper = str(ROOT / "configs" / "paper.yaml")
        _assert_one_error(_cli("scenario", "show", paper, "--map", str(locked / "m.png"), cwd=tmp_path), "not writable")
        _assert_one_error(_cli("plan", paper, "--out", str(locked / "run"), cwd=tmp_path), "not writable")
        assert not any(locked.iterdir())
    finally:
        locked.chmod(0o700)


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("swapped_dem", "byte order?"),
        ("duplicate_key", "'time' appears twice"),
        ("bool_dt", "dt_s: expected a number, got the boolean True"),
        ("fine_grid", "more than the 16,000,000 allowed"),
        ("huge_area", "area.x_max: Input should be less than or equal to 1000000"),
        ("map_below_a_file", "maps exists and is not a folder"),
    ],
)
def test_cli_scenario_errors(tmp_path, case, needle):
    d = _paper()
    d["terrain"]["dem"] = "embedded:N55W003_lothian"
    map_path = tmp_path / "maps" / "m.png"
    if case == "swapped_dem":
        _swapped_tile(tmp_path / "N55W003.hgt")
        d["terrain"]["dem"] = "N55W003.hgt"
    elif case == "bool_dt":
        d["time"]["dt_s"] = True
    elif case == "fine_grid":
        d["terrain"]["resolution_m"] = 1.0
    elif case == "huge_area":
        d["area"]["x_max"] = 2.0e6
    elif case == "map_below_a_file":
        (tmp_path / "maps").write_text("a file")
    cfg = _write_scenario(tmp_path / "sc.yaml", d)
    if case == "duplicate_key":
        cfg.write_text(cfg.read_text() + "time: {dt_s: 3.0, horizon_s: 30.0}\n")
    r = _cli("scenario", "show", str(cfg), "--map", str(map_path), cwd=tmp_path)
    _assert_one_error(r, needle)
    assert not map_path.exists() and not list(tmp_path.rglob("*.tmp"))


def test_cli_warning_is_one_line(tmp_path):
    d = _paper()
    d["terrain"]["dem"] = "embedded:N55W003_lothian"
    d["area"]["z_max"] = 340.0
    r = _cli("scenario", "show", str(_write_scenario(tmp_path / "sc.yaml", d)), "--map", str(tmp_path / "m.png"),
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("skyrelay: warning: scenario 'paper': area.z_max = 340 m"), lines


def test_cli_plan_refuses_bad_out_before_solving(tmp_path):
    paper = str(ROOT / "configs" / "paper.yaml")
    f = tmp_path / "file"
    f.write_text("x")
    t0 = time.perf_counter()
    _assert_one_error(_cli("plan", paper, "--out", str(f / "run"), cwd=tmp_path), "is a file")
    _assert_one_error(_cli("plan", paper, "--out", str(f), cwd=tmp_path), "exists and is not a folder")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    _assert_one_error(_cli("plan", paper, "--out", str(mine), cwd=tmp_path), "not a previous run's (thesis.tex)")
    assert time.perf_counter() - t0 < 120, "refused before any solve"
    assert _snapshot(mine) == {"thesis.tex": b"precious"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "mine"]


def test_cli_one_parser_for_every_subcommand(tmp_path):
    from agents.cli import build_parser
    from agents.cli.train import run as train_run

    args = build_parser().parse_args(["train", "--seed", "3", "--no-progress"])
    assert args.func is train_run and args.seed == 3 and args.no_progress and args.config is None
    r = _cli("train", "--help", cwd=tmp_path)
    assert r.returncode == 0 and "--output-dir" in r.stdout and r.stdout.startswith("usage: skyrelay train")
    r = _cli("train", "--bogus", cwd=tmp_path)
    assert r.returncode == 2 and "unrecognized arguments: --bogus" in r.stderr


# ------------------------------------------------------------------------------ interruption


def _plan_inputs(folder: Path) -> tuple[Path, Path]:
    sc = _write_scenario(folder / "short.yaml", _short_data())
    pl = folder / "planner.yaml"
    pl.write_text(yaml.safe_dump({"rule": "fixed", "fast_forward": False, "carry_over_s": 0.0, "time_limit_s": 20.0,
                                  "rel_gap": 1e-3, "max_iterations": 6}))
    return sc, pl


def _signal_plan(tmp_path: Path, out: Path, sig: int, marker: str, *, delay: float = 0.2, again: float | None = None):
    """Run ``skyrelay plan`` and send ``sig`` once ``marker`` appears on its stderr (progress bar)."""
    sc, pl = _plan_inputs(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "agents.cli", "plan", str(sc), "--out", str(out), "--planner", str(pl)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    err = b""
    os.set_blocking(proc.stderr.fileno(), False)
    t0 = time.monotonic()
    while marker.encode() not in err:
        assert proc.poll() is None, err.decode()[-2000:]
        assert time.monotonic() - t0 < 300, "marker never seen"
        select.select([proc.stderr], [], [], 0.2)
        err += proc.stderr.read() or b""
    time.sleep(delay)
    proc.send_signal(sig)
    if again is not None:
        time.sleep(again)
        proc.send_signal(sig)
    os.set_blocking(proc.stderr.fileno(), True)
    out_b, rest = proc.communicate(timeout=300)
    return proc.returncode, (err + rest).decode()


def _assert_complete_run(out: Path, status: str) -> dict:
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == status
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([*manifest["files"], MANIFEST])
    for name, size in manifest["files"].items():
        assert (out / name).stat().st_size == size
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], "staging folder left behind"
    return manifest


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_planner_keeps_the_best_plan(tmp_path, sig):
    out = tmp_path / "run"
    rc, err = _signal_plan(tmp_path, out, sig, "it 1: solving")
    assert rc == 128 + sig, err[-2000:]
    assert "Traceback" not in err
    manifest = _assert_complete_run(out, "interrupted")
    assert manifest["termination"] == "interrupted" and manifest["figures"] == []
    p = Plan.load(out)
    assert p.termination == "interrupted" and any("interrupted" in f for f in p.flags)
    assert 1 <= p.n_iterations < 6
    assert "figures not drawn" in (out / "report.md").read_text()


def test_second_signal_stops_at_once_and_leaves_the_folder(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "plan.json").write_text("previous run")
    before = _snapshot(out)
    rc, err = _signal_plan(tmp_path, out, signal.SIGTERM, "it 0: solving", delay=0.0, again=0.3)
    assert rc == 143, err[-2000:]
    assert "nothing written" in err and "Traceback" not in err
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["planner.yaml", "run", "short.yaml"]


@pytest.fixture
def sigint_default():
    """SIGINT as an interactive Python has it (KeyboardInterrupt): a test run started in the
    background by a shell (``nohup``, ``cmd &``) inherits SIGINT ignored, which StopSignals rightly
    leaves alone, so the in-process signal tests set it for their duration."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _run_in_process(tmp_path: Path, one_plan: Plan, monkeypatch, *, patch_save: bool = False,
                    patch_draw: bool = False) -> int:
    """``skyrelay plan`` in this process with the planner replaced by ``one_plan``; SIGINT sent to
    ourselves during the save or the drawing."""
    import baselines.planner
    import baselines.plots
    from agents.cli import main

    monkeypatch.setattr(baselines.planner, "plan", lambda *a, **k: one_plan)
    if patch_save:
        real_save = Plan.save

        def save(self, directory):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here (hold mode: recorded only)
            return real_save(self, directory)

        monkeypatch.setattr(Plan, "save", save)
    if patch_draw:
        real_draw = baselines.plots.write_figures

        def draw(plan_, scenario, out_dir, **kw):
            write_atomic(Path(out_dir) / baselines.plots.FIGURE_FILES["fig5"], lambda fh: fh.write(b"half"))
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)  # interrupted here
            return real_draw(plan_, scenario, out_dir, **kw)

        monkeypatch.setattr(baselines.plots, "write_figures", draw)
    sc, pl = _plan_inputs(tmp_path)
    old = signal.getsignal(signal.SIGINT)
    rc = main(["plan", str(sc), "--out", str(tmp_path / "run"), "--planner", str(pl)])
    assert signal.getsignal(signal.SIGINT) is old, "handlers restored"
    return rc


def test_signal_while_saving_finishes_the_unit(tmp_path, one_plan, monkeypatch, capsys, sigint_default):
    rc = _run_in_process(tmp_path, one_plan, monkeypatch, patch_save=True)
    assert rc == 130
    manifest = _assert_complete_run(tmp_path / "run", "interrupted")
    assert set(manifest["files"]) == {"plan.json", "plan.npz", "report.md"}
    assert Plan.load(tmp_path / "run").n_steps == one_plan.n_steps


def test_signal_while_drawing_keeps_the_plan(tmp_path, one_plan, monkeypatch, capsys, sigint_default):
    rc = _run_in_process(tmp_path, one_plan, monkeypatch, patch_draw=True)
    assert rc == 130
    manifest = _assert_complete_run(tmp_path / "run", "interrupted")
    assert set(manifest["files"]) == {"plan.json", "plan.npz", "report.md"}, "no half-drawn figures"
    assert "interrupted" in capsys.readouterr().err


def test_stop_signals_modes(sigint_default):
    from agents.cli.signals import Interrupted, StopSignals

    before = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    with StopSignals() as stop:
        with stop.in_mode("hold"):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
        assert stop.signum == signal.SIGTERM and stop.exit_code == 143
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)
    fresh = StopSignals()
    assert fresh.exit_code == 130
    with fresh, fresh.in_mode("soft"):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert fresh.signum == signal.SIGINT
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_permission_errors_simulated(tmp_path, monkeypatch, capsys):
    """The permission cases of :func:`test_cli_permission_errors`, with the denial simulated (they
    also run as root)."""
    from agents.cli import main

    tile = tmp_path / "N10E020.hgt"
    tile.write_bytes(b"\x00" * (2 * 1201 * 1201))

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    with monkeypatch.context() as m:
        m.setattr(Path, "read_bytes", denied)
        assert main(["terrain", "info", str(tile)]) == 2
    assert capsys.readouterr().err.strip() == f"skyrelay: error: {tile}: cannot read (Permission denied)"
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    paper = str(ROOT / "configs" / "paper.yaml")
    assert main(["scenario", "show", paper, "--map", str(tmp_path / "maps" / "m.png")]) == 2
    assert "is not writable" in capsys.readouterr().err
    assert main(["plan", paper, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("skyrelay: error: --out ") and "is not writable" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["N10E020.hgt"]


def test_training_config_types_are_strict():
    from pydantic import ValidationError

    from agents.learn.config import LearnConfig

    for bad, needle in (({"rl": {"total_timesteps": True}}, "expected a number, got the boolean True"),
                        ({"eval": {"seeds": [0, "1"]}}, "seeds: item 1: expected a number"),
                        ({"progress": "yes"}, "progress: expected true or false"),
                        ({"ppo": {"learning_rate": "3e-4"}}, "learning_rate: expected a number")):
        with pytest.raises(ValidationError, match=needle):
            LearnConfig.model_validate({"algo": "ppo", **bad})
    cfg = LearnConfig.model_validate({"algo": "ppo", "rl": {"total_timesteps": 64}, "eval": {"seeds": [0, 1]}})
    assert cfg.rl.total_timesteps == 64


def test_planner_stops_when_asked(short_scenario, monkeypatch):
    from baselines.planner import TERMINATIONS

    settings = PlannerSettings(rule="fixed", fast_forward=False, carry_over_s=0.0, time_limit_s=20.0, rel_gap=1e-3,
                               max_iterations=4)
    with pytest.raises(KeyboardInterrupt, match="interrupted after 0 iteration"):
        plan(short_scenario, settings, should_stop=lambda: True)
    done: list[int] = []
    p = plan(short_scenario, settings, on_iteration=lambda rec: done.append(rec.index), should_stop=lambda: bool(done))
    assert p.termination == "interrupted" in TERMINATIONS and p.n_iterations == 1 and not p.converged
    assert p.flags[0].startswith("not converged (interrupted)")

    import baselines.milp.solve as solve_mod

    real = solve_mod.solve
    calls: list[int] = []

    def scip_caught_ctrl_c(model, options=None, warm_start=None):
        sol = real(model, options, warm_start)
        calls.append(1)
        if len(calls) == 2:
            sol.solver_status = "userinterrupt"
        return sol

    monkeypatch.setattr(solve_mod, "solve", scip_caught_ctrl_c)
    p = plan(short_scenario, settings)
    assert p.termination == "interrupted" and "during the solve of iteration 1" in p.message and p.n_iterations == 1


def test_other_commands_stop_cleanly_on_a_signal(monkeypatch, capsys):
    import agents.cli as cli
    import agents.cli.terrain as terrain

    def slow(args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.5)
        return 0

    monkeypatch.setattr(terrain, "info", slow)
    assert cli.main(["terrain", "info", "x.hgt"]) == 143
    assert capsys.readouterr().err.strip() == "skyrelay: SIGTERM: interrupted"
