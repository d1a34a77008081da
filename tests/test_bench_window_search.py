"""bench/bench_window_search.py: the motion binaries a window frees, the nearest-approach solve
on the small instance, the report and the argument checks (a search around a real plan is the
benchmark's, minutes; not run here)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pulp
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines.milp.model import build_model  # noqa: E402
from bench.bench_window_search import main, markdown, motion_binaries, nearest  # noqa: E402


def test_windows_free_exactly_their_steps_and_cover_every_motion_binary(small_milp):
    inst, _ = small_milp
    model = build_model(inst, formulation="compact")
    n = inst.n_steps
    conn = {v.name for v in model.connectivity_binaries()}
    binaries = {v.name for v in model.problem.variables() if v.cat == pulp.LpInteger}
    every = {v.name for v in motion_binaries(model, 0, n)}
    assert every and every.isdisjoint(conn)
    assert every | conn == binaries  # connectivity and motion binaries are all the binaries there are
    first = {v.name for v in motion_binaries(model, 0, 2)}
    rest = {v.name for v in motion_binaries(model, 2, n)}
    assert first and rest and first.isdisjoint(rest) and first | rest == every
    # b_vel row j (the velocity flown from step j) belongs to the window of rows 0..1
    assert any(name.startswith("b_vel_1_0_") for name in first)
    assert not any(name.startswith("b_vel_1_2_") for name in first)
    assert motion_binaries(model, n, n + 3) == []


def test_nearest_approach_is_no_longer_than_the_plan_and_is_a_real_hop_length(small_milp):
    inst, (pos, vel) = small_milp
    model = build_model(inst, formulation="compact")
    hop, step = 0, 3  # base -> UAV 1 at step 3
    rec = SimpleNamespace(r_con_m=np.asarray(inst.r_con_m, dtype=float))
    plan = SimpleNamespace(positions_m=pos, velocities_mps=vel, margin_db=np.zeros_like(rec.r_con_m))
    out = nearest({"model": model, "plan": plan, "inst": inst, "record": rec}, hop, step, limit_s=20.0)
    xi = np.asarray(model.con_directions, dtype=float)
    plan_len = float(np.max(xi @ (pos[step, 0] - inst.base_m)))
    assert out["plan_length_m"] == pytest.approx(plan_len)
    assert out["nearest_m"] is not None and out["nearest_m"] <= plan_len + 1e-6
    solved = np.array([[float(model.p[step, 0, j].varValue) for j in range(3)]])[0]
    assert out["nearest_m"] >= float(np.max(xi @ (solved - inst.base_m))) - 1e-4
    assert out["bound_m"] is None or out["bound_m"] <= out["nearest_m"] + 1e-6


def test_nearest_rejects_a_hop_or_step_out_of_range(small_milp):
    inst, (pos, vel) = small_milp
    model = build_model(inst, formulation="compact")
    ctx = {"model": model, "plan": SimpleNamespace(positions_m=pos, velocities_mps=vel), "inst": inst,
           "record": SimpleNamespace(r_con_m=np.asarray(inst.r_con_m))}
    with pytest.raises(SystemExit, match="hop must be 0..5 and step 1..6"):
        nearest(ctx, 6, 1, 1.0)
    with pytest.raises(SystemExit, match="step 1..6"):
        nearest(ctx, 0, 0, 1.0)


def test_markdown_lists_every_window_and_the_verdict():
    res = {"command": "python bench/bench_window_search.py runs/paper", "date": "2026-01-01T00:00Z", "commit": "abc",
           "machine": "2 cores, X", "load_before": [1.0, 1.0, 1.0], "plan": "runs/paper", "iteration": 6, "build_s": 0.7,
           "search": {"start": {"J": -10.0, "J_itm": -9.0, "chain_up_itm": 4, "verified": 4},
                      "carry_over": {"J": -11.0, "seconds": 1.0, "found": True},
                      "windows": [{"sweep": 1, "steps": [1, 10], "seconds": 2.0, "J": None, "improved": False},
                                  {"sweep": 1, "steps": [6, 15], "seconds": 2.0, "J": -12.0, "improved": True}],
                      "end": {"J": -12.0, "J_itm": -12.0, "chain_up_itm": 5, "verified": 5}},
           "nearest": {"hop": [1, 0], "step": 5, "radius_m": 4100.0, "plan_length_m": 4166.7, "nearest_m": 4165.0,
                       "bound_m": 4005.0, "status": "feasible", "seconds": 60.0, "plan_margin_db": -0.1}}
    text = "\n".join(markdown(res))
    assert "| 1 | 1-10 | 2.0 | - | no |" in text and "| 1 | 6-15 | 2.0 | -12.0 | yes |" in text
    assert "hop 1->0 at step 5" in text and "4165.0 m (bound 4005.0 m)" in text and "radius 4100.0 m" in text
    assert "| -12.0 | 5 (5) |" in text


@pytest.mark.parametrize("args, message", [
    (["x", "--window", "0"], "--window"),
    (["x", "--nearest", "1"], "HOP,STEP"),
])
def test_bad_arguments_are_refused_with_their_name(args, message, capsys):
    with pytest.raises(SystemExit):
        main(args)
    assert message in capsys.readouterr().err
