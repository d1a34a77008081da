"""The evaluation at the end of ``skyrelay train CONFIG`` and its learning-curve plot.

:func:`evaluate` flies the final policy on the training scenarios (at most
``eval.max_train_scenarios``) and ``eval.scenarios``, one episode per seed, scored by
:func:`envs.mission.evaluate.score` through :func:`baselines.heuristics.run_episode` (the evaluator
of plans and heuristics), beside a seeded uniform-random policy (:class:`RandomPolicy`, also the
floor of ``skyrelay evaluate``; :mod:`baselines.heuristics`) on the same episodes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.learn.config import LearnConfig
from baselines.heuristics import RandomPolicy, run_episode
from envs.core.fileio import write_atomic

__all__ = ["evaluate", "plot_curves"]


def evaluate(cfg: LearnConfig, agent: Any, scenarios: list[tuple[str, Any]]) -> dict[str, Any]:
    """The policy (and a random policy) on each scenario and seed, scored by the one evaluator;
    ``scenarios``: ``(name, Scenario)`` pairs. Returns the rows, their means and the seconds taken."""
    from envs.relay_env import parallel_env

    def summary(s) -> dict[str, Any]:
        d = s.to_dict()
        keep = ("J_itm", "J_proxy", "steps_chain_up_itm", "steps_chain_up_proxy", "n_steps", "violation_counts",
                "penalty_total", "return_itm", "return_proxy", "terminated_at")
        return {k: d[k] for k in keep}

    rows = []
    t0 = time.perf_counter()
    for name, sc in scenarios:
        env = parallel_env(scenario=sc, **cfg.env_kwargs())
        for seed in cfg.eval.seeds:
            row = {"scenario": name, "n_uavs": sc.n_uavs, "seed": int(seed),
                   "policy": summary(run_episode(env, agent, seed=int(seed)).score)}
            if cfg.eval.random_baseline:
                row["random"] = summary(run_episode(env, RandomPolicy(int(seed)), seed=int(seed)).score)
            rows.append(row)
        env.close()

    def mean(who: str, key: str) -> float | None:
        vals = [r[who][key] for r in rows if who in r]
        return float(np.mean(vals)) if vals else None

    agg = {who: {k: mean(who, k) for k in ("J_itm", "steps_chain_up_itm", "return_itm")}
           for who in ("policy", "random") if any(who in r for r in rows)}
    return {"link_mode": cfg.link_mode, "seeds": list(cfg.eval.seeds), "rows": rows, "mean": agg,
            "seconds": time.perf_counter() - t0}


def plot_curves(cfg: LearnConfig, report: dict[str, Any], path: Path) -> None:
    """``learning_curve.png``: PPO episode returns; else the DAgger rounds or the BC losses."""
    from matplotlib.figure import Figure

    from agents.learn.ppo import plot_learning_curve

    if "ppo" in report:
        plot_learning_curve(report["ppo"]["episodes"], path,
                            title=f"{cfg.algo}: PPO episode returns ({cfg.link_mode}), seed {cfg.seed}")
        return
    fig = Figure(figsize=(7, 4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    bc = report["bc"]
    ep = [r["epoch"] for r in bc["epochs"]]
    ax.plot(ep, [r["train_loss"] for r in bc["epochs"]], label="BC training loss")
    ax.plot(ep, [r["val_loss"] for r in bc["epochs"]], label="BC validation loss")
    ax.axhline(bc["initial_val_loss"], color="r", ls="--", lw=1, label="untrained network")
    if "dagger" in report and report["dagger"]["rounds"]:
        x0 = ep[-1] if ep else 0
        rr = report["dagger"]["rounds"]
        ax.plot([x0 + k for k in range(1, len(rr) + 1)], [r["val_loss"] for r in rr], "o-",
                label="after each DAgger round (x: round after BC)")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"loss ({cfg.bc.loss})")
    ax.set_title(f"{cfg.algo}, seed {cfg.seed}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    write_atomic(path, lambda fh: fig.savefig(fh, format="png"))

