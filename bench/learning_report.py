"""The headline training runs side by side: what each `skyrelay train` run folder's ``report.json``
says, as one Markdown table, and its curves copied beside it.

    python bench/learning_report.py runs/bc_headline_s0 runs/bc_headline_s1 ... --out bench/results/learning

For every run folder (``report.json``, ``learning_curve.png``, ``bc_curves.png`` as `skyrelay train`
writes them): the algorithm and seed, the wall time of the whole run (s; the budget is 30 min
on 2 cores), the demonstrations (episodes, training / validation split by scenario), BC's best epoch
and validation MSE, DAgger's expert calls (failed, recovery labels, seconds per label), PPO's
timesteps, its MSE to the expert's actions before and after and its last returns, and the run's
final evaluation (J under ITM and steps with the chain up under ITM, mean over the evaluated
scenarios, beside a random policy's). Writes ``OUT/learning.md`` and ``OUT/<run>_<curve>.png``: the
learning curve of the first run of each config (run folders named ``<config>_s<seed>``) and BC's
loss curves of the first run; nothing is written when a folder lacks its report (the error names
it).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

CURVES = ("learning_curve.png", "bc_curves.png")


def read_report(run: Path) -> dict:
    """``run/report.json`` as a dict; SystemExit naming the folder when it is missing or not JSON."""
    f = Path(run) / "report.json"
    if not f.is_file():
        raise SystemExit(f"{run}: no report.json (not a finished `skyrelay train` run folder)")
    try:
        return json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise SystemExit(f"{f}: not JSON ({e})")


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def row(run: Path, r: dict) -> str:
    """One Markdown table row of a run's report (see the module docstring for the columns)."""
    demos, bc, dg, ppo = r.get("demos", {}), r.get("bc", {}), r.get("dagger"), r.get("ppo")
    ev = r.get("evaluation", {}).get("mean", {})
    pol, rnd = ev.get("policy", {}), ev.get("random", {})
    spl = (dg or {}).get("seconds_per_label") or {}
    dagger = (f"{dg['calls']} ({dg['failed']} failed, {dg['recovery_labels']} recovery), "
              f"{_f(spl.get('median'), '.1f')} / {_f(spl.get('mean'), '.1f')} / {_f(spl.get('max'), '.1f')} s a label "
              "(median / mean / max)" if dg else "-")
    if dg and any(rd.get("shielded") for rd in dg.get("rounds", [])):
        dagger += f", shielded ({sum(rd.get('shield_changed', 0) for rd in dg['rounds'])} UAV-steps replaced)"
    ppo_s = (f"{ppo['sb3_timesteps']:,}; MSE {ppo['demo_mse_before']:.4f} -> {ppo['demo_mse_after']:.4f}; "
             f"last returns {ppo['mean_return_last_20']:.0f}" if ppo else "-")
    split = f"{demos.get('episodes', '-')} ({demos.get('train_episodes', '-')} / {demos.get('val_episodes', '-')})"
    return (f"| {run.name} | {r.get('algo')} | {r.get('seed')} | {_f(r.get('seconds'), '.0f')} | {split} "
            f"| {bc.get('best_epoch', '-')} | {_f(bc.get('best_val_loss'), '.4f')} | {dagger} | {ppo_s} "
            f"| {_f(pol.get('J_itm'), '.1f')} | {_f(pol.get('steps_chain_up_itm'), '.1f')} "
            f"| {_f(rnd.get('J_itm'), '.1f')} | {_f(rnd.get('steps_chain_up_itm'), '.1f')} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="`skyrelay train` output folders")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "learning"), help="output folder")
    ap.add_argument("--title", default="The training runs", help="the Markdown file's heading")
    args = ap.parse_args(argv)
    runs = [Path(p) for p in args.runs]
    reports = [read_report(p) for p in runs]  # every folder checked before anything is written
    lines = [
        f"# {args.title}", "",
        "`python bench/learning_report.py " + " ".join(p.name for p in runs) + "` (from each run's `report.json`).",
        "", "Columns: wall time of the whole run; demonstrations (training / validation episodes, split by "
        "scenario); BC's best epoch and its validation MSE; DAgger's expert calls; PPO's SB3 timesteps and "
        "MSE to the expert's actions; the run's final evaluation (mean over its evaluated scenarios: up to 4 "
        "training scenarios and `eval.scenarios`) of the policy and of a random policy, J under ITM and steps "
        "with the chain up under ITM.", "",
        "| run | algo | seed | wall [s] | demos (train / val) | BC best epoch | BC val MSE | DAgger calls | PPO "
        "| J ITM | chain-up steps | random: J ITM | random: chain-up steps |",
        "|---|---|---:|---:|---|---:|---:|---|---|---:|---:|---:|---:|",
        *(row(p, r) for p, r in zip(runs, reports)), "",
    ]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seen: set[str] = set()
    bc_done = False
    for p in runs:
        group = re.sub(r"_s\d+$", "", p.name)  # one run per config: runs/bc_headline_s0 .. s2 -> bc_headline
        first = group not in seen
        seen.add(group)
        # the learning curve of each config's first run; BC's curves once (every algorithm but PPO from
        # scratch starts with the same BC), from the first run that has them
        for c, want in ((CURVES[0], first), (CURVES[1], not bc_done)):
            if want and (p / c).is_file():
                shutil.copyfile(p / c, out / f"{p.name}_{c}")
                lines.append(f"![{p.name} {c}]({p.name}_{c})")
                bc_done = bc_done or c == CURVES[1]
    (out / "learning.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
