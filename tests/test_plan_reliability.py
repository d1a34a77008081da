"""``skyrelay plan`` and plan files under bad input, concurrency and interruption: forged plan
fields are refused, a second run into one --out is refused, a second signal publishes nothing
(also when both arrive while native code runs), an interrupted run never replaces a complete one,
killed runs' staging folders are cleaned up, and --time-limit takes only finite positive numbers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from baselines.plan import PLAN_JSON, PLAN_NPZ, Plan, PlanError
from baselines.planner import PlannerSettings, plan
from envs.core.fileio import MANIFEST, FolderLock, OutputError, RunFolder, write_atomic
from envs.scenario.model import default_scenario_path, scenario_from_dict
from test_reliability import _rewrite_npz

ROOT = Path(__file__).resolve().parents[1]


def _short_data() -> dict:
    d = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    d["time"]["horizon_s"] = 18.0  # N = 6
    return d


@pytest.fixture(scope="module")
def short_scenario():
    return scenario_from_dict(_short_data(), source_dir=default_scenario_path().parent)


@pytest.fixture(scope="module")
def one_plan(short_scenario):
    return plan(short_scenario, PlannerSettings(rule="fixed", time_limit_s=20.0, rel_gap=1e-3, max_iterations=1))


def _rewrite_json(folder: Path, edit) -> None:
    meta = json.loads((folder / PLAN_JSON).read_text())
    edit(meta)
    (folder / PLAN_JSON).write_text(json.dumps(meta))


# ------------------------------------------------------------------------------ Plan.load


def test_forged_plan_fields_are_refused_naming_the_field(one_plan, tmp_path):
    good = tmp_path / "good"
    one_plan.save(good)
    assert Plan.load(good, verify=True).n_steps == one_plan.n_steps  # a true plan passes every check
    b_chain = one_plan.b_chain.copy()
    b_chain[0] = 5
    flipped = ~one_plan.hop_up_itm
    nan_margin = one_plan.margin_db.copy()
    nan_margin[0, 0] = np.nan
    for name, change, needle in (
        ("b_chain", {"b_chain": b_chain}, r"b_chain must hold binaries 0 / 1, found 5"),
        ("hop_up", {"hop_up_itm": flipped}, "hop_up_itm disagrees with margin_db"),
        ("margin", {"margin_db": nan_margin}, "margin_db holds NaN"),
        ("hop_dtype", {"hop_up_itm": one_plan.hop_up_itm.astype(np.float64)}, "hop_up_itm must be boolean"),
        ("radius", {"r_con_next_m": -one_plan.r_con_next_m - 1.0}, "r_con_next_m holds a negative radius"),
        ("hist", {"it0/b_con": np.full_like(one_plan.history[0].b_con, 2)}, r"history\[0\]\.b_con must hold binaries"),
    ):
        d = tmp_path / name
        one_plan.save(d)
        _rewrite_npz(d, **change)
        with pytest.raises(PlanError, match=needle):
            Plan.load(d)
    for name, edit, needle in (
        ("cost", lambda m: m["cost_itm"].update(total=-99999.0), r"cost_itm\.total = -99999\.0 is not the sum"),
        ("drag", lambda m: m["cost_itm"].update(drag=-99999.0), r"cost_itm\.drag = -99999\.0 does not match"),
        ("chain", lambda m: m["cost_proxy"].update(chain=0.37), r"cost_proxy\.chain = 0\.37 is not gamma_chain"),
        ("termination", lambda m: m.update(termination="done"), "termination 'done' is not one of"),
        ("selected", lambda m: m.update(selected_iteration=7), "selected_iteration 7 is not an iteration"),
        ("offset", lambda m: m.update(step_offset=-1), "step_offset must be an integer >= 0"),
    ):
        d = tmp_path / name
        one_plan.save(d)
        _rewrite_json(d, edit)
        with pytest.raises(PlanError, match=needle):
            Plan.load(d)


def test_verify_recomputes_the_itm_verdict(one_plan, tmp_path):
    # hop_up_itm and margin_db flipped together stay consistent with each other: only ITM refutes them
    d = tmp_path / "both"
    one_plan.save(d)
    margin = -one_plan.margin_db
    margin[margin == 0] = -1.0
    _rewrite_npz(d, hop_up_itm=margin >= 0, margin_db=margin)
    cost = one_plan.cost_itm
    chain = float(one_plan.scenario_object().milp.gamma_chain) * float(np.sum(~np.all(margin >= 0, axis=0)))
    _rewrite_json(d, lambda m: m["cost_itm"].update(chain=chain, total=cost["drag"] + cost["acceleration"]
                                                    + cost["gravity"] + chain))
    Plan.load(d)  # the cheap checks cannot tell
    with pytest.raises(PlanError, match="hop_up_itm differs from ITM's verdict"):
        Plan.load(d, verify=True)
    d = tmp_path / "margin"
    one_plan.save(d)
    _rewrite_npz(d, margin_db=one_plan.margin_db + np.where(one_plan.margin_db >= 0, 0.5, -0.5))
    with pytest.raises(PlanError, match="margin_db differs from ITM's margins"):
        Plan.load(d, verify=True)


# ------------------------------------------------------------------------------ the lock


def test_a_second_run_into_one_folder_is_refused(tmp_path):
    target = tmp_path / "run"
    with RunFolder(target, lambda n: True, what="--out") as first:
        with pytest.raises(OutputError, match=rf"--out {target}: another run \(pid {os.getpid()}\) is writing it"):
            RunFolder(target, lambda n: True, what="--out").open()
        write_atomic(first.staging / "a.txt", lambda fh: fh.write(b"1"))
        first.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"], "lock file removed at the end"
    with RunFolder(target, lambda n: True):  # free again
        pass


def test_cli_refuses_a_second_plan_into_one_out(tmp_path, capsys):
    from agents.cli import main

    sc = tmp_path / "short.yaml"
    sc.write_text(yaml.safe_dump(_short_data()))
    out = tmp_path / "run"
    out.mkdir()
    (out / PLAN_JSON).write_text("previous")
    lock = FolderLock(tmp_path / ".run.lock", what="other").acquire()  # another run holds --out
    try:
        rc = main(["plan", str(sc), "--out", str(out)])
    finally:
        lock.release()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert f"--out {out}: another run (pid {os.getpid()}) is writing it" in err[0]
    assert (out / PLAN_JSON).read_text() == "previous"


# ------------------------------------------------------------------------------ stale staging


def test_staging_folders_of_killed_runs_are_removed(tmp_path):
    target = tmp_path / "kill"
    for name in (".kill.partial-abc", ".kill.old-123"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "plan.json").write_text("stale")
    (tmp_path / ".killer.partial-xyz").mkdir()  # another target's: not ours
    (tmp_path / ".kill.partial-mine").mkdir()
    (tmp_path / ".kill.partial-mine" / "notes.doc").write_text("not a run file")
    target.mkdir()
    with RunFolder(target, lambda n: n.endswith(".json")) as run:
        write_atomic(run.staging / "plan.json", lambda fh: fh.write(b"new"))
        run.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".kill.partial-mine", ".killer.partial-xyz", "kill"]
    # killed between moving the previous run aside and renaming its own: the previous run comes back
    os.rename(target, tmp_path / ".kill.old-0001")
    (tmp_path / ".kill.partial-0002").mkdir()
    with RunFolder(target, lambda n: n.endswith(".json")):
        assert (target / "plan.json").read_text() == "new"
    assert not (tmp_path / ".kill.old-0001").exists() and not (tmp_path / ".kill.partial-0002").exists()


# ------------------------------------------------------------------------------ signals


_MERGED = r"""
import hashlib, sys
from agents.cli.signals import Interrupted, StopSignals
with StopSignals() as stop, stop.in_mode("soft"):
    try:
        print("ready", flush=True)
        hashlib.pbkdf2_hmac("sha256", b"p", b"s", int(sys.argv[1]))  # native code: handlers wait
        for _ in range(100):
            pass
        print(f"recorded {stop.count}", flush=True)
    except Interrupted:
        print(f"interrupted {stop.count}", flush=True)
"""


def test_two_signals_during_native_code_are_two(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import hashlib; hashlib.pbkdf2_hmac('sha256', b'p', b's', 200000)"],
                   check=True)
    rounds = int(200000 * 2.0 / max(time.perf_counter() - t0, 0.05))  # about 2 s of native code
    proc = subprocess.Popen([sys.executable, "-c", _MERGED, str(rounds)], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert out.strip() == "interrupted 2", out


def test_commit_after_a_second_signal_leaves_the_target(tmp_path):
    from agents.cli.signals import Interrupted, StopSignals

    target = tmp_path / "run"
    target.mkdir()
    (target / "plan.json").write_text("previous")
    stop = StopSignals()
    stop.signum, stop.count = int(signal.SIGTERM), 2
    with pytest.raises(Interrupted):
        with RunFolder(target, lambda n: True) as run:
            write_atomic(run.staging / "plan.json", lambda fh: fh.write(b"new"))
            run.commit({"status": "interrupted"}, before_rename=stop.check_second)
    assert sorted(p.name for p in target.iterdir()) == ["plan.json"]
    assert (target / "plan.json").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.fixture
def sigint_default():
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def test_an_interrupted_run_never_replaces_a_complete_one(tmp_path, one_plan, monkeypatch, capsys, sigint_default):
    import baselines.planner
    from agents.cli import main

    monkeypatch.setattr(baselines.planner, "plan", lambda *a, **k: one_plan)
    real_save = Plan.save

    def save(self, directory):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # hold mode: recorded only
        return real_save(self, directory)

    sc = tmp_path / "short.yaml"
    sc.write_text(yaml.safe_dump(_short_data()))
    out = tmp_path / "run"
    out.mkdir()
    (out / PLAN_JSON).write_text("complete")
    (out / MANIFEST).write_text(json.dumps({"files": {PLAN_JSON: 8}, "status": "complete"}))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    monkeypatch.setattr(Plan, "save", save)
    rc = main(["plan", str(sc), "--out", str(out), "--max-iterations", "1"])
    assert rc == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    beside = tmp_path / "run.interrupted"
    assert json.loads((beside / MANIFEST).read_text())["status"] == "interrupted"
    monkeypatch.setattr(Plan, "save", real_save)
    assert Plan.load(beside).n_steps == one_plan.n_steps
    assert f"{out} keeps its complete run" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.interrupted", "short.yaml"]


# ------------------------------------------------------------------------------ --time-limit


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "-5", "0", "-1e3"])
def test_time_limit_must_be_finite_and_positive(value, capsys):
    from agents.cli import build_parser

    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["plan", "x.yaml", "--out", "o", "--time-limit", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument --time-limit: must be a finite number of seconds > 0, got '{value}'" in err
    assert build_parser().parse_args(["plan", "x.yaml", "--out", "o", "--time-limit", "2.5"]).time_limit == 2.5

