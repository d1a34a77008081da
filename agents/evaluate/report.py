"""The outputs of ``skyrelay evaluate``: per-run metrics, aggregates, the table and the plots.

Metrics per run (one row of ``per_scenario.csv``: scenario x method x seed; :func:`run_rows`):

- ``chain_up_frac``: steps with the whole chain up under ITM over the mission's ``N`` steps
  (steps not flown after a crash count as down); ``chain_up_steps`` the count.
- ``J_itm`` and its terms ``J_drag``, ``J_acceleration``, ``J_gravity``, ``J_chain`` (45), the
  chain judged by ITM; ``J_proxy``; ``penalty_total`` and each penalty (``pen_*``, including
  ``pen_early_end``, the chain cost of steps not flown).
- ``norm_score = (J_random - J_itm) / (J_random - J_planner)`` with ``J_random`` the mean
  ``J_itm`` of the random runs of the scenario and ``J_planner`` the planner's: 1 is the
  planner, 0 random, above 1 better than the planner (NaN when either is missing or they are
  within 1e-9 of each other). J alone does not charge a crash's lost steps; ``norm_cost`` is
  the same score on ``J_itm + penalty_total`` (minus the episode's return), which does.
- ``viol_<kind>``: UAV-steps with each violation (area, no_fly, collision, ground, crash).
- ``decision_p50_ms``, ``decision_p99_ms``: percentiles of the wall time per decision;
  ``episode_compute_s``: per episode; ``planner_wall_s``: the planner's wall time on the scenario
  (from its plan file), and ``compute_ratio = planner_wall_s / episode_compute_s``.
- ``shield_changed``: UAV-steps whose action the safety shield replaced (methods with ``shield``);
  ``shield_unsafe``: UAV-steps at which no candidate was safe (the least unsafe was sent).

Aggregates (``aggregate.csv``; :func:`aggregate_rows`): per method and metric, over its runs
(scenarios x seeds), the mean, median and IQM with 95 % stratified bootstrap intervals
(:mod:`agents.evaluate.stats`, strata = scenarios). ``table.md`` (:func:`table_markdown`) has one row per
method: its chain-up steps as a fraction of the planner's in aggregate (sums over the scenarios
both have, the method's seeds averaged per scenario), the normalised score's IQM [CI], the
chain-up fraction's IQM [CI], violations summed per kind, the median compute per episode and
the aggregate compute ratio to the planner (summed planner wall time over summed compute); then
(:func:`chain_by_scenario_markdown`) the chain-up steps of every method on each scenario where some
method held the chain, and their totals: where the aggregate fraction comes from.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate.methods import Run
from agents.evaluate.stats import aggregate, ratio_of_sums_interval
from envs.core.fileio import write_atomic
from envs.mission.rules import VIOLATIONS
from envs.mission.world import World
from envs.scenario.model import scenario_fingerprint

__all__ = [
    "AGGREGATED_METRICS",
    "ROW_FIELDS",
    "aggregate_rows",
    "bars_figure",
    "chain_by_scenario_markdown",
    "method_summary",
    "normalise",
    "run_rows",
    "table_markdown",
    "terrain_name",
    "trajectory_figure",
    "write_csv",
    "write_png",
]

ROW_FIELDS: tuple[str, ...] = (
    "scenario", "fingerprint", "method", "kind", "seed", "status", "reason", "n_uavs", "terrain", "n_steps", "steps_flown",
    "chain_up_steps", "chain_up_frac", "J_itm", "J_drag", "J_acceleration", "J_gravity", "J_chain", "J_proxy",
    "penalty_total", "pen_area", "pen_no_fly", "pen_collision", "pen_ground", "pen_early_end",
    *(f"viol_{k}" for k in VIOLATIONS), "terminated_at", "J_random", "J_planner", "norm_score", "norm_cost",
    "decisions", "decision_p50_ms", "decision_p99_ms", "episode_compute_s", "planner_wall_s", "compute_ratio",
    "chain_best_steps", "chain_bound_steps", "bound_proved", "scenario_class", "placement_search_s", "cache_hit", "termination", "replay_error_m", "checkpoint", "shield_changed", "shield_unsafe", "overlap",
)
"""Columns of ``per_scenario.csv``."""

AGGREGATED_METRICS: tuple[str, ...] = (
    "norm_score", "norm_cost", "chain_up_frac", "J_itm", "penalty_total", "episode_compute_s", "decision_p50_ms",
    "decision_p99_ms",
)
"""Metrics of ``aggregate.csv``."""

_NAN = float("nan")

NORM_SCORE_TEXT = "(J_random - J) / (J_random - J_planner): 1 = the planner, 0 = random"
"""What ``norm_score`` is, as ``table.md`` states it."""


def terrain_name(world: World) -> str:
    """The embedded crop's name (``N55W003_lothian``, ...) or the DEM file's stem."""
    dem = world.scenario.terrain.dem
    if isinstance(dem, str) and dem.startswith("embedded:"):
        return dem.split(":", 1)[1]
    return Path(dem if isinstance(dem, str) else dem[0]).stem


def run_rows(key: str, world: World, runs: Sequence[Run]) -> list[dict[str, Any]]:
    """One row (:data:`ROW_FIELDS`) per run of one scenario (the normalised scores are filled in
    by :func:`normalise`)."""
    sc = world.scenario
    pl = world.placement
    rows = []
    for r in runs:
        row: dict[str, Any] = dict.fromkeys(ROW_FIELDS, _NAN)
        row.update(chain_bound_steps=int(pl.chain_bound_steps), bound_proved=bool(pl.bound_proved),
                   scenario_class=str(pl.scenario_class), placement_search_s=float(pl.seconds))
        row.update(scenario=key, fingerprint=scenario_fingerprint(sc), method=r.method, kind=r.kind, seed=r.seed, status=r.status, reason=r.reason,
                   n_uavs=sc.n_uavs, terrain=terrain_name(world), n_steps=sc.n_steps,
                   cache_hit=r.meta.get("cache_hit", ""), termination=r.meta.get("termination", ""),
                   replay_error_m=r.meta.get("replay_error_m", _NAN), checkpoint=r.meta.get("checkpoint", ""),
                   planner_wall_s=r.planner_wall_s, terminated_at="", shield_changed=r.meta.get("shield_changed", ""),
                   shield_unsafe=r.meta.get("shield_unsafe", ""), overlap="")
        s = r.score
        if s is not None:
            c = s.costs_itm
            row.update(steps_flown=s.n_steps, chain_up_steps=s.steps_chain_up_itm,
                       chain_up_frac=s.steps_chain_up_itm / sc.n_steps, J_itm=s.J_itm, J_drag=c.drag,
                       J_acceleration=c.acceleration, J_gravity=c.gravity, J_chain=c.chain, J_proxy=s.J_proxy,
                       penalty_total=s.penalty_total,
                       terminated_at="" if s.terminated_at is None else s.terminated_at)
            for k in ("area", "no_fly", "collision", "ground", "early_end"):
                row[f"pen_{k}"] = float(s.penalties.get(k, 0.0))
            for k in VIOLATIONS:
                row[f"viol_{k}"] = int(s.violation_counts.get(k, 0))
            d = r.decision_s
            row["decisions"] = int(d.size)
            if d.size:
                row["decision_p50_ms"] = float(np.percentile(d, 50) * 1e3)
                row["decision_p99_ms"] = float(np.percentile(d, 99) * 1e3)
            row["episode_compute_s"] = r.episode_compute_s
        rows.append(row)
    return rows


def normalise(rows: list[dict[str, Any]], *, planner: str | None, random: str | None) -> None:
    """Fill ``J_random``, ``J_planner``, ``norm_score``, ``norm_cost``, ``planner_wall_s``,
    ``compute_ratio`` and ``chain_best_steps`` (the most chain-up steps any evaluated method held
    there, seeds averaged) of every row, per scenario, from the planner's and the random method's rows
    (their names; None: not evaluated, the scores stay NaN)."""
    by_scen: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_scen.setdefault(r["scenario"], []).append(r)

    def ok(rs: list[dict[str, Any]], name: str | None) -> list[dict[str, Any]]:
        return [r for r in rs if name is not None and r["method"] == name and r["status"] == "ok"]

    for rs in by_scen.values():
        rand, plan = ok(rs, random), ok(rs, planner)
        j_r = float(np.mean([r["J_itm"] for r in rand])) if rand else _NAN
        c_r = float(np.mean([r["J_itm"] + r["penalty_total"] for r in rand])) if rand else _NAN
        j_p = plan[0]["J_itm"] if plan else _NAN
        c_p = plan[0]["J_itm"] + plan[0]["penalty_total"] if plan else _NAN
        wall = plan[0]["planner_wall_s"] if plan else _NAN
        for r in rs:
            r["J_random"], r["J_planner"], r["planner_wall_s"] = j_r, j_p, wall
            if r["status"] != "ok":
                continue
            den, den_c = j_r - j_p, c_r - c_p
            r["norm_score"] = (j_r - r["J_itm"]) / den if abs(den) > 1e-9 else _NAN
            r["norm_cost"] = (c_r - (r["J_itm"] + r["penalty_total"])) / den_c if abs(den_c) > 1e-9 else _NAN
            comp = r["episode_compute_s"]
            r["compute_ratio"] = wall / comp if comp > 0 and math.isfinite(wall) else _NAN
        best = _best_chain_steps(rs)
        for r in rs:
            r["chain_best_steps"] = best


def _best_chain_steps(rs: list[dict[str, Any]]) -> float:
    """The most chain-up steps any method held on one scenario (its seeds averaged), over the
    successful rows ``rs`` of that scenario; NaN when none succeeded."""
    per: dict[str, list[float]] = {}
    for r in rs:
        if r["status"] == "ok":
            per.setdefault(r["method"], []).append(float(r["chain_up_steps"]))
    return max((float(np.mean(v)) for v in per.values()), default=_NAN)


def aggregate_rows(rows: list[dict[str, Any]], methods: Sequence[str], *, confidence: float, n_boot: int,
                   seed: int) -> list[dict[str, Any]]:
    """Per method and metric of :data:`AGGREGATED_METRICS`: mean, median, IQM and their intervals
    over the method's successful runs, stratified by scenario."""
    out = []
    for m in methods:
        mine = [r for r in rows if r["method"] == m and r["status"] == "ok"]
        strata = [r["scenario"] for r in mine]
        for metric in AGGREGATED_METRICS:
            a = aggregate([float(r[metric]) for r in mine], strata, confidence=confidence, n_boot=n_boot, seed=seed)
            out.append({"method": m, "metric": metric, **a.as_dict()})
    return out


def method_summary(rows: list[dict[str, Any]], method: str, planner: str | None, *, confidence: float = 0.95,
                   n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """The aggregate facts of ``table.md`` for one method (see the module docstring): its chain-up
    steps (seeds averaged per scenario) summed and divided by the planner's on the scenarios both
    flew (``chain_vs_planner``), by the best any method held on each scenario it flew
    (``chain_vs_best``, ``chain_best_steps`` of the rows) and by the upper bound there
    (``chain_vs_bound``, ``chain_bound_steps``); each ``*_ci`` is its interval when whole
    scenarios are resampled (:func:`agents.evaluate.stats.ratio_of_sums_interval`)."""
    mine = [r for r in rows if r["method"] == method and r["status"] == "ok"]
    failures = [r for r in rows if r["method"] == method and r["status"] != "ok"]
    failed = len(failures)
    plan = {r["scenario"]: r for r in rows if planner is not None and r["method"] == planner and r["status"] == "ok"}
    per_scen: dict[str, list[float]] = {}
    for r in mine:
        per_scen.setdefault(r["scenario"], []).append(float(r["chain_up_steps"]))
    common = [k for k in per_scen if k in plan]
    p_per = [float(plan[k]["chain_up_steps"]) for k in common]
    m_per = [float(np.mean(per_scen[k])) for k in common]
    p_steps, m_steps = sum(p_per), sum(m_per)
    ratio_ci = ratio_of_sums_interval(m_per, p_per, confidence=confidence, n_boot=n_boot, seed=seed)
    first = {r["scenario"]: r for r in mine}
    flown = list(per_scen)
    own = [float(np.mean(per_scen[k])) for k in flown]
    refs = {}
    for ref in ("chain_best_steps", "chain_bound_steps"):
        den = [float(first[k].get(ref, _NAN)) for k in flown]
        ok = [i for i, d in enumerate(den) if math.isfinite(d)]
        num_ok, den_ok = [own[i] for i in ok], [den[i] for i in ok]
        total = sum(den_ok)
        refs[ref] = (sum(num_ok) / total if total > 0 else _NAN,
                     ratio_of_sums_interval(num_ok, den_ok, confidence=confidence, n_boot=n_boot, seed=seed),
                     total)
    comp = [float(r["episode_compute_s"]) for r in mine if math.isfinite(float(r["episode_compute_s"]))]
    wall = sum(float(plan[k]["planner_wall_s"]) for k in common)
    m_comp = sum(float(np.mean([r["episode_compute_s"] for r in mine if r["scenario"] == k])) for k in common)
    return {
        "runs": len(mine),
        "failed": failed,
        "reasons": sorted({str(r.get("reason", "")) for r in failures}),
        "overlap_runs": sum(1 for r in mine if r.get("overlap")),
        "scenarios": len(per_scen),
        "chain_vs_planner": m_steps / p_steps if p_steps > 0 else _NAN,
        "chain_vs_planner_ci": ratio_ci,
        "chain_steps": m_steps,
        "planner_chain_steps": p_steps,
        "chain_vs_best": refs["chain_best_steps"][0],
        "chain_vs_best_ci": refs["chain_best_steps"][1],
        "best_chain_steps": refs["chain_best_steps"][2],
        "chain_vs_bound": refs["chain_bound_steps"][0],
        "chain_vs_bound_ci": refs["chain_bound_steps"][1],
        "bound_chain_steps": refs["chain_bound_steps"][2],
        "violations": {k: int(sum(int(r[f"viol_{k}"]) for r in mine)) for k in VIOLATIONS},
        "compute_median_s": float(np.median(comp)) if comp else _NAN,
        "compute_ratio": wall / m_comp if m_comp > 0 else _NAN,
        "decision_p50_ms": float(np.median([r["decision_p50_ms"] for r in mine])) if mine else _NAN,
        "decision_p99_ms": float(np.max([r["decision_p99_ms"] for r in mine])) if mine else _NAN,
    }


def _fmt(x: float, nd: int = 2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _ci(agg: dict[str, Any] | None, nd: int = 2) -> str:
    if agg is None or agg["n"] == 0:
        return "–"
    return (f"{_fmt(agg['iqm'], nd)} [{_fmt(agg['iqm_lo'], nd)}, {_fmt(agg['iqm_hi'], nd)}] "
            f"({_fmt(agg['iqm_strata_lo'], nd)}, {_fmt(agg['iqm_strata_hi'], nd)})")


def _ratio(x: float) -> str:
    if not math.isfinite(x):
        return "–"
    return f"{x:,.0f}x" if x >= 10 else f"{x:.2g}x"


def _time(s: float) -> str:
    if not math.isfinite(s):
        return "–"
    return f"{s:.1f} s" if s >= 1.0 else f"{s * 1e3:.2f} ms"


def table_markdown(rows: list[dict[str, Any]], aggs: list[dict[str, Any]], methods: Sequence[str], *,
                   planner: str | None, header_lines: Sequence[str] = (), confidence: float = 0.95,
                   n_boot: int = 2000, seed: int = 0, summaries: dict[str, dict[str, Any]] | None = None) -> str:
    """``table.md``: the header lines, then one row per method (see the module docstring);
    ``summaries``: the methods' :func:`method_summary` when the caller has them already."""
    idx = {(a["method"], a["metric"]): a for a in aggs}
    out = [*header_lines, ""] if header_lines else []
    out += [
        ("| method | runs (failed) | chain-up steps, of the planner's (95 % CI over scenarios) | of the best on each "
         "scenario (CI) | of the upper bound (CI) | chain-up fraction IQM [95 % CI] (over scenarios) | "
         "normalised score IQM [95 % CI] (over scenarios) | violations (area / no-fly / collision / ground / crash) | "
         "compute per episode (median) | planner / compute | decision p50 / p99 |"),
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    overlap = False
    for m in methods:
        s = (summaries or {}).get(m) or method_summary(rows, m, planner, confidence=confidence, n_boot=n_boot,
                                                       seed=seed)
        out.append(_method_line(m, s, idx))
        overlap = overlap or s["overlap_runs"] > 0
    out += [
        "",
        "Chain-up steps under ITM, summed over the scenarios both flew (seeds averaged per scenario), as a fraction",
        "of the planner's; in parentheses its 95 % interval, in per cent, when whole scenarios are resampled (draws",
        "in which the planner holds no chain step are left out). Of the best: the same sums over the most chain-up",
        "steps any evaluated method held on each scenario the method flew; of the upper bound: over the bound of",
        "envs.mission.placement (no flight holds more), each with its interval over scenarios.",
        f"Normalised score {NORM_SCORE_TEXT} per run. IQM = interquartile mean over runs (scenarios x seeds); [95 % CI] from a stratified bootstrap",
        "(runs resampled within each scenario: the spread over training seeds, zero for a method with one run per",
        "scenario); (over scenarios): 95 % interval when whole scenarios are resampled. Violations: UAV-steps summed",
        "over runs. planner / compute: summed planner wall time over summed compute per episode on the same",
        "scenarios. Decision: wall time of one act call (all UAVs of one step), median of the runs' p50 / largest",
        "p99 (receding: one planner call). A method whose every run failed shows why instead of metrics.",
    ]
    if overlap:
        out += ["", "†: runs on held-out scenarios the checkpoint (or a training config) was trained on, evaluated "
                    "with --allow-overlap (column overlap of per_scenario.csv); they are in the aggregates."]
    return "\n".join(out) + "\n"


def _cell(text: str, limit: int = 160) -> str:
    """``text`` as one Markdown table cell: on one line, ``|`` escaped, at most ``limit`` characters."""
    t = " ".join(text.split()).replace("|", "\\|")
    return t if len(t) <= limit else t[: limit - 3] + "..."


def _percent(x: float, ci: tuple[float, float]) -> str:
    """A fraction as ``12.3 % (lo-hi)`` in per cent (``–`` when undefined)."""
    if not math.isfinite(x):
        return "–"
    lo, hi = ci
    return f"{100 * x:.1f} % ({100 * lo:.0f}-{100 * hi:.0f})" if math.isfinite(lo) else f"{100 * x:.1f} %"


def _method_line(m: str, s: dict[str, Any], idx: dict[tuple[str, str], dict[str, Any]]) -> str:
    """One method's row of ``table.md`` (:func:`table_markdown`): its metrics, or, when every run
    failed, ``failed (n of n runs): reason`` and no metrics."""
    name = f"{m} † ({s['overlap_runs']} run(s) on training scenarios)" if s["overlap_runs"] else m
    if s["runs"] == 0:
        n = s["failed"]
        why = "; ".join(s["reasons"]) or "no run"
        return f"| {name} | failed ({n} of {n} runs): {_cell(why)} |" + " – |" * 9
    v = s["violations"]
    frac, best, bound = (_percent(s[k], s[f"{k}_ci"]) for k in ("chain_vs_planner", "chain_vs_best", "chain_vs_bound"))
    ratio = _ratio(s["compute_ratio"])
    dec = (f"{_fmt(s['decision_p50_ms'], 3)} / {_fmt(s['decision_p99_ms'], 3)} ms"
           if math.isfinite(s["decision_p50_ms"]) else "–")
    return (f"| {name} | {s['runs']} ({s['failed']}) | {frac} | {best} | {bound} | {_ci(idx.get((m, 'chain_up_frac')))} | "
            f"{_ci(idx.get((m, 'norm_score')))} | {v['area']} / {v['no_fly']} / {v['collision']} / {v['ground']} / "
            f"{v['crash']} | {_time(s['compute_median_s'])} | {ratio} | {dec} |")


def chain_by_scenario_markdown(rows: list[dict[str, Any]], methods: Sequence[str], *,
                               max_methods: int | None = None) -> str:
    """Where the chain-up steps of ``table.md`` come from: one row per scenario on which some method
    of ``methods[:max_methods]`` (all of them for None) held the chain up under ITM (its steps, seeds averaged; ``-`` where
    it did not fly), then the totals over every scenario (``failed`` for a method whose every run
    failed, ``-`` for one without runs); ``†`` marks a scenario a learned method was trained on. A method's total over the planner's is the
    table's *chain-up steps, of the planner's* when both flew the same scenarios."""
    ms = list(methods)[:max_methods]
    steps: dict[str, dict[str, list[float]]] = {}
    marked: set[str] = set()
    failed = {r["method"] for r in rows if r["status"] != "ok"}
    for r in rows:
        if r["method"] in ms and r["status"] == "ok":
            steps.setdefault(r["scenario"], {}).setdefault(r["method"], []).append(float(r["chain_up_steps"]))
            if r.get("overlap"):
                marked.add(r["scenario"])
    mean = {k: {m: float(np.mean(v)) for m, v in d.items()} for k, d in steps.items()}
    out = ["Chain-up steps under ITM by scenario (seeds averaged), where any of these methods held the chain:", "",
           "| scenario | " + " | ".join(ms) + " |", "|---|" + "---:|" * len(ms)]
    for k, d in mean.items():
        if any(v > 0 for v in d.values()):
            name = f"{k} †" if k in marked else k
            out.append(f"| {name} | " + " | ".join(f"{d[m]:.1f}" if m in d else "-" for m in ms) + " |")
    flew = {m for d in mean.values() for m in d}
    totals = [f"{sum(d.get(m, 0.0) for d in mean.values()):.1f}" if m in flew else "failed" if m in failed else "-"
              for m in ms]
    out.append("| all scenarios | " + " | ".join(totals) + " |")
    return "\n".join(out) + "\n"


def write_csv(path: Path, rows: list[dict[str, Any]], fields: Sequence[str]) -> Path:
    """Write ``rows`` as CSV (atomically); floats with ``repr`` precision, NaN as empty."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()})
    data = buf.getvalue().encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data))


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def write_png(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Write a figure as PNG atomically."""
    return write_atomic(path, lambda fh: fig.savefig(fh, dpi=dpi, format="png"))


def bars_figure(aggs: list[dict[str, Any]], methods: Sequence[str], *,
                chain_vs_planner: dict[str, tuple[float, float, float]] | None = None,
                target: float | None = 0.9) -> Any:
    """Per-method bars (IQM) with their intervals: normalised score and chain-up fraction, and with
    ``chain_vs_planner`` (method -> (ratio, lo, hi)) a third panel: the chain-up steps as a fraction of
    the planner's, the interval over scenarios, and ``target`` (the fraction a method should reach,
    the config's ``chain_target``; None: no line) as a dashed line."""
    panels = 3 if chain_vs_planner else 2
    fig = _figure(max(6.0, (0.6 * panels) * len(methods) + 3.0), 4.0)
    idx = {(a["method"], a["metric"]): a for a in aggs}
    x = np.arange(len(methods))
    for j, (metric, label) in enumerate((("norm_score", "normalised score (1 = planner, 0 = random)"),
                                         ("chain_up_frac", "fraction of steps with the chain up (ITM)"))):
        ax = fig.add_subplot(1, panels, j + 1)
        vals = np.array([idx[(m, metric)]["iqm"] if (m, metric) in idx else np.nan for m in methods], dtype=float)
        lo = np.array([idx[(m, metric)]["iqm_lo"] if (m, metric) in idx else np.nan for m in methods], dtype=float)
        hi = np.array([idx[(m, metric)]["iqm_hi"] if (m, metric) in idx else np.nan for m in methods], dtype=float)
        shown = np.nan_to_num(vals)
        err = np.vstack([np.nan_to_num(shown - lo), np.nan_to_num(hi - shown)])
        ax.bar(x, shown, color="tab:blue", alpha=0.75)
        ax.errorbar(x, shown, yerr=np.clip(err, 0.0, None), fmt="none", ecolor="k", capsize=4, lw=1)
        for k, v in enumerate(vals):
            if not np.isfinite(v):
                ax.annotate("n/a", (x[k], 0.0), ha="center", va="bottom", fontsize=7)
        ax.axhline(0.0, color="k", lw=0.6)
        if metric == "norm_score":
            ax.axhline(1.0, color="tab:red", lw=0.8, ls="--")
        ax.set_xticks(x, list(methods), rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{label}: IQM, 95 % CI", fontsize=9)
    if chain_vs_planner:
        ax = fig.add_subplot(1, panels, panels)
        r = np.array([chain_vs_planner.get(m, (np.nan,) * 3) for m in methods], dtype=float)
        shown = np.nan_to_num(r[:, 0])
        err = np.vstack([np.nan_to_num(shown - r[:, 1]), np.nan_to_num(r[:, 2] - shown)])
        ax.bar(x, shown, color="tab:green", alpha=0.75)
        ax.errorbar(x, shown, yerr=np.clip(err, 0.0, None), fmt="none", ecolor="k", capsize=4, lw=1)
        ax.axhline(1.0, color="k", lw=0.6)
        if target is not None:
            ax.axhline(target, color="tab:red", lw=0.8, ls="--", label=f"target {target:g}")
            ax.legend(fontsize=7, loc="upper left")
        ax.set_xticks(x, list(methods), rotation=30, ha="right", fontsize=8)
        ax.set_title("chain-up steps (ITM), of the planner's: 95 % CI over scenarios", fontsize=9)
    return fig


def trajectory_figure(world: World, key: str, panels: Sequence[tuple[str, Run]]) -> Any:
    """The flown paths of a scenario, one panel per method on the same map (Fig. 5 style): each
    UAV's path, filled markers where the chain is up under ITM."""
    from envs.rendering.scenario_map import draw_scenario

    n = max(1, len(panels))
    fig = _figure(5.2 * n, 4.8)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
    for j, (name, run) in enumerate(panels):
        ax = fig.add_subplot(1, n, j + 1)
        draw_scenario(ax, world, tin=False)
        if run.positions_m is not None and run.score is not None:
            p = run.positions_m / 1e3
            up = np.concatenate([[False], np.asarray(run.score.chain_up_itm, dtype=bool)])
            for k in range(p.shape[1]):
                c = colours[k % len(colours)]
                ax.plot(p[:, k, 0], p[:, k, 1], color=c, lw=1.4, zorder=6)
                ax.scatter(p[up, k, 0], p[up, k, 1], color=c, s=10, zorder=7)
            s = run.score
            ax.set_title(f"{name}: chain up {s.steps_chain_up_itm}/{s.horizon_steps} steps, J_itm {s.J_itm:.0f}",
                         fontsize=9)
        else:
            ax.set_title(f"{name}: {run.status} ({run.reason[:60]})", fontsize=8)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    fig.suptitle(f"{key}: paths (dots: chain up under ITM)", fontsize=10)
    return fig
