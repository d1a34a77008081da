"""The run of ``skyrelay evaluate CONFIG --out DIR`` (:mod:`agents.cli.evaluate`): the benchmark of
every method on a held-out suite.

What it does (:func:`evaluate`): validate the config (:mod:`agents.evaluate.config`), load every
checkpoint, lock ``--out`` and (for the planner and the receding-horizon expert) the cache
(:func:`folder_lock`: a second run on either is refused, naming the holder's pid), build every
scenario once, check the suite against every training config's seeds and every checkpoint's
training scenarios and print the report (:func:`agents.evaluate.config.check_disjoint`; an overlap
is refused when learned methods are evaluated, unless ``allow_overlap``, which marks those rows),
compute the missing planner and receding-horizon cache entries on the backend (``--backend``,
``--workers``: :mod:`agents.evaluate.backend`), then fly every (scenario, method) pair with a tqdm bar
(:mod:`agents.evaluate.methods`), and write into ``--out`` as one unit
(:class:`envs.core.fileio.RunFolder`: the previous run or the new one, never a mix; the manifest
last): ``per_scenario.csv``, ``aggregate.csv``, ``table.md``, ``bars.png``,
``traj_<scenario>.png`` for the first ``trajectory_plots`` scenarios and ``evaluation.json``
(config, seed check, methods, cache). Metrics and the table: :mod:`agents.evaluate.report`.
Bad input raises :class:`agents.evaluate.config.EvaluationError` (or
:class:`envs.core.fileio.OutputError`) before anything is written to ``--out``.
"""

from __future__ import annotations

import json
import sys
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from agents.evaluate.backend import check_backend, fill_cache
from agents.evaluate.config import (
    DisjointReport,
    EvaluationError,
    HeldoutConfig,
    MethodSpec,
    check_disjoint,
    load_heldout_config,
)
from agents.evaluate.methods import Checkpoint, MethodContext, Run, load_checkpoint, run_method
from agents.evaluate.report import (
    ROW_FIELDS,
    aggregate_rows,
    bars_figure,
    chain_by_scenario_markdown,
    method_summary,
    normalise,
    run_rows,
    table_markdown,
    trajectory_figure,
    write_csv,
    write_png,
)
from agents.resumable import LOCK_FILE, FolderLock
from agents.suites import ScenarioTask, build_scenario
from envs.core.fileio import MANIFEST, RunFolder, check_output_folder, write_atomic
from envs.mission.world import World
from envs.scenario.model import Scenario, ScenarioError

__all__ = ["CACHED_KINDS", "EvaluationSummary", "evaluate", "folder_lock", "is_run_file"]

_OUTPUTS = ("per_scenario.csv", "aggregate.csv", "table.md", "bars.png", "evaluation.json")


def is_run_file(name: str) -> bool:
    """Whether a file name in ``--out`` belongs to a ``skyrelay evaluate`` run (or is a temporary
    file of one)."""
    if name in (*_OUTPUTS, MANIFEST):
        return True
    if name.startswith("traj_") and name.endswith(".png"):
        return True
    return name.startswith(".") and name.endswith(".tmp")


@dataclass
class EvaluationSummary:
    """What :func:`evaluate` did.

    Attributes:
        out: the output folder. rows: the per-run rows (``per_scenario.csv``). aggregates: the
            ``aggregate.csv`` rows. table: ``table.md``'s text. disjoint: the seed check's lines.
        n_ok, n_failed: runs. files: the files written.
    """

    out: Path
    rows: list[dict[str, Any]]
    aggregates: list[dict[str, Any]]
    table: str
    disjoint: list[str]
    n_ok: int
    n_failed: int
    files: list[str] = field(default_factory=list)


def _bar(total: int, progress: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="evaluate", unit="run", file=sys.stderr, dynamic_ncols=True, disable=not progress)


def _plot_panels(cfg: Any, specs: list[Any]) -> list[str]:
    """The methods drawn in ``traj_<scenario>.png``: the planner first, then ``plot_methods``, else
    the policies, else the straight-line heuristic."""
    names = [m.name for m in specs]
    first = [m.name for m in specs if m.kind == "planner"][:1]
    if cfg.plot_methods is not None:
        rest = [n for n in cfg.plot_methods if n in names and n not in first]
    else:
        rest = [m.name for m in specs if m.kind == "policy"] or [m.name for m in specs if m.kind == "straight_line"]
    return (first + rest)[:5]


def evaluate(config: str | Path, out: str | Path, *, cache_dir: str | Path | None = None,
             methods: list[str] | None = None, max_scenarios: int | None = None, progress: bool = True,
             stream: TextIO | None = None, allow_overlap: bool = False, backend: str = "process",
             workers: int = 1) -> EvaluationSummary:
    """Run the benchmark (see the module docstring) and write its outputs into ``out``.

    Args:
        config: held-out suite YAML. out: output folder. cache_dir: plan cache (default
            ``<parent of out>/evaluate_cache``). methods: method names (None: all).
        max_scenarios: evaluate only the first N scenarios. progress: tqdm bar on stderr.
        stream: where the seed check and the table are printed (default stdout).
        allow_overlap: evaluate learned methods on held-out scenarios they (or a training config)
            were trained on, marking those rows, instead of refusing.
        backend, workers: where the planner's and the receding-horizon expert's missing cache
            entries are computed before the flights (:func:`agents.evaluate.backend.fill_cache`):
            ``process`` with 1 worker (default) computes each when its scenario is flown.

    Raises:
        agents.evaluate.config.EvaluationError: bad config, method names or checkpoints; a held-out
            scenario a checkpoint or training config trained on (without ``allow_overlap``);
            another run holds ``out`` or the cache.
        envs.core.fileio.OutputError: ``out`` cannot be used.
    """
    started = _provenance_now()
    stream = stream if stream is not None else sys.stdout
    cfg = load_heldout_config(config)
    specs = cfg.selected_methods(methods)
    if max_scenarios is not None and max_scenarios < 1:
        raise EvaluationError(f"--max-scenarios must be >= 1, got {max_scenarios}")
    check_backend(backend, workers)
    out = Path(out)
    cache = Path(cache_dir) if cache_dir is not None else out.absolute().parent / "evaluate_cache"
    check_output_folder(cache, what="--cache")
    check_output_folder(out, what="--out")
    checkpoints = _load_checkpoints(cfg, specs)
    tasks = cfg.tasks()[: max_scenarios or None]
    with ExitStack() as locks:
        if any(m.kind in CACHED_KINDS for m in specs):
            locks.enter_context(folder_lock(cache, cache / LOCK_FILE, what="--cache"))
        # --out: RunFolder holds its lock (.<name>.lock beside it) from here to the end of the run
        with RunFolder(out, is_run_file, what="--out") as folder:
            assert folder.staging is not None
            scenarios: dict[str, Scenario | ScenarioError] = {}
            for source in ("file", "sampled"):  # files first: they take no sampling, so an overlap is refused early
                scenarios.update(_build_scenarios([t for t in tasks if t.source == source], workers=workers,
                                                  progress=progress))
                disjoint = _held_out_check(cfg, specs, scenarios, checkpoints, allow_overlap)
            for line in disjoint.lines():
                print(line, file=stream)
            failures = fill_cache(cfg, specs, tasks, scenarios, cache, backend=backend, workers=workers,
                                  progress=progress)
            rows = _fly(cfg, specs, tasks, scenarios, cache, checkpoints, folder.staging, progress, failures)
            _mark_overlaps(rows, disjoint)
            run_rec = _run_record(started)
            header = _table_header(config, tasks, specs, disjoint, run_rec)
            table, aggs = _write_results(folder.staging, cfg, specs, rows, header=header)
            meta = {
                "config": str(Path(config).resolve()),
                "validated_config": cfg.model_dump(mode="json"),
                "methods": [m.name for m in specs],
                "scenarios": [t.key for t in tasks],
                "cache": str(cache.resolve()),
                "disjoint": {"ok": disjoint.ok, "allowed": disjoint.allowed, "lines": disjoint.lines()},
                "run": run_rec,
            }
            text = json.dumps(meta, indent=1, default=str).encode("utf-8")
            write_atomic(folder.staging / "evaluation.json", lambda fh: fh.write(text))
            files = sorted(p.name for p in folder.staging.iterdir() if not p.name.startswith("."))
            n_ok = sum(1 for r in rows if r["status"] == "ok")
            folder.commit({"status": "done", "runs_ok": n_ok, "runs_failed": len(rows) - n_ok})
    print(table, file=stream)
    return EvaluationSummary(out=out, rows=rows, aggregates=aggs, table=table, disjoint=disjoint.lines(), n_ok=n_ok,
                             n_failed=len(rows) - n_ok, files=files)


CACHED_KINDS: tuple[str, ...] = ("planner", "receding")
"""Method kinds whose results live in the cache folder (locked while a run uses it)."""


def folder_lock(folder: Path, lock_file: Path, *, what: str) -> FolderLock:
    """The exclusive lock of ``folder`` (an output or cache folder) on ``lock_file``: a second
    ``skyrelay evaluate`` on the same folder is refused, naming the folder and the holder's pid.

    Raises:
        EvaluationError: another run holds it.
    """
    return FolderLock(lock_file, error=EvaluationError,
                      message=f"{what} {folder}: another skyrelay evaluate run is using this folder")


def _build_one(task: ScenarioTask, _shared: Any = None) -> Scenario | ScenarioError:
    try:
        return build_scenario(task)
    except ScenarioError as exc:
        return exc


def _build_scenarios(tasks: list[ScenarioTask], *, workers: int = 1,
                     progress: bool = False) -> dict[str, Scenario | ScenarioError]:
    """Every task's scenario (built once, for the held-out check and the flights), or the error
    that refused it; on ``workers`` processes when more than one (a relay-task draw samples and
    searches placements until one poses the task: seconds each)."""
    if workers <= 1 or len(tasks) <= 1:
        return {t.key: _build_one(t) for t in tasks}
    from tqdm import tqdm

    from agents.scaleout import Lost, pool_map

    out: dict[str, Scenario | ScenarioError] = {}
    with tqdm(total=len(tasks), desc="scenarios", unit="scenario", file=sys.stderr, dynamic_ncols=True,
              disable=not progress) as bar:
        for task, res in pool_map(_build_one, tasks, None, workers=workers, max_retries=1, key=lambda t: t.key):
            out[task.key] = ScenarioError(f"worker lost while sampling: {res.why}") if isinstance(res, Lost) else res
            bar.update(1)
    return {t.key: out[t.key] for t in tasks}


def _held_out_check(cfg: HeldoutConfig, specs: list[MethodSpec], scenarios: dict[str, Scenario | ScenarioError],
                    checkpoints: dict[Path, Checkpoint], allow_overlap: bool) -> DisjointReport:
    """:func:`agents.evaluate.config.check_disjoint` against the training configs and the
    checkpoints' own training scenarios.

    Raises:
        EvaluationError: learned methods are evaluated, some held-out scenario overlaps, and
            ``allow_overlap`` is False.
    """
    built = {k: (None if isinstance(v, ScenarioError) else v) for k, v in scenarios.items()}
    report = check_disjoint(cfg, scenarios=built,
                            checkpoints={p: ck.meta for p, ck in checkpoints.items()} if checkpoints else None)
    report.shared = tuple(cfg.shared_scenarios)
    if not report.ok and any(m.kind == "policy" for m in specs):
        if not allow_overlap:
            raise EvaluationError(report.refusal())
        report.allowed = True
    return report


def _mark_overlaps(rows: list[dict[str, Any]], report: DisjointReport) -> None:
    """``overlap`` of every learned method's row on a scenario it (or a training config) trained on."""
    marks = report.marks()
    for r in rows:
        if r["kind"] == "policy":
            why = marks.get((r["scenario"], r["checkpoint"]), []) + marks.get((r["scenario"], None), [])
            r["overlap"] = "; ".join(why)
        else:
            r["overlap"] = ""


def _load_checkpoints(cfg: HeldoutConfig, specs: list[MethodSpec]) -> dict[Path, Checkpoint]:
    """Every checkpoint the policy methods name, loaded once (resolved path -> checkpoint)."""
    checkpoints = {}
    for m in specs:
        for raw in m.checkpoint_list():
            path = cfg.resolve(raw).resolve()
            checkpoints[path] = load_checkpoint(path)
    if checkpoints:
        import torch

        torch.set_num_threads(1)
    return checkpoints


def _fly(cfg: HeldoutConfig, specs: list[MethodSpec], tasks: list[ScenarioTask],
         scenarios: dict[str, Scenario | ScenarioError], cache: Path, checkpoints: dict[Path, Checkpoint],
         staging: Path, progress: bool, failures: dict[str, dict[str, str]] | None = None) -> list[dict[str, Any]]:
    """Every (scenario, method) pair flown, the rows of ``per_scenario.csv`` (normalised); the
    trajectory figures of the first ``trajectory_plots`` scenarios written into ``staging``;
    ``failures``: the cache entries :func:`agents.evaluate.backend.fill_cache` found no plan for."""
    panels = _plot_panels(cfg, specs)
    rows: list[dict[str, Any]] = []
    plotted = 0
    bar = _bar(len(tasks) * len(specs), progress)
    try:
        for task in tasks:
            try:
                sc = scenarios[task.key]
                if isinstance(sc, ScenarioError):
                    raise sc
                world = World(sc)
            except ScenarioError as exc:
                for m in specs:
                    rows.append({**dict.fromkeys(ROW_FIELDS, float("nan")), "scenario": task.key, "method": m.name,
                                 "kind": m.kind, "seed": 0, "status": "failed", "reason": f"scenario: {exc}"})
                    bar.update(1)
                continue
            ctx = MethodContext(config=cfg, world=world, reset_seed=task.seed, cache_dir=cache, checkpoints=checkpoints,
                                failures=dict((failures or {}).get(task.key, {})))
            runs: dict[str, list[Run]] = {}
            for m in specs:
                bar.set_postfix_str(f"{task.key} {m.name}", refresh=False)
                runs[m.name] = run_method(m, ctx)
                rows += run_rows(task.key, world, runs[m.name])
                bar.update(1)
            if plotted < cfg.trajectory_plots and panels:
                fig = trajectory_figure(world, task.key, [(n, runs[n][0]) for n in panels if runs.get(n)])
                write_png(fig, staging / f"traj_{task.key}.png")
                plotted += 1
    finally:
        bar.close()
    planner = next((m.name for m in specs if m.kind == "planner"), None)
    random = next((m.name for m in specs if m.kind == "random" and not m.shield), None)
    normalise(rows, planner=planner, random=random)
    return rows


def _table_header(config: str | Path, tasks: list[ScenarioTask], specs: list[MethodSpec], disjoint: DisjointReport,
                  run_rec: dict[str, Any]) -> list[str]:
    """The lines above ``table.md``'s table: what was run, when, on which code, under which load."""
    return [f"# skyrelay evaluate {Path(config).name}: {len(tasks)} scenario(s), {len(specs)} method(s)", "",
            f"run: {run_rec['started_utc']}, code {run_rec['code']}, {run_rec['wall_s']:.0f} s, load "
            f"{run_rec['load_before']} before and {run_rec['load_after']} after (plans from the cache keep "
            f"their own timings)", "", *disjoint.lines()]


def _write_results(staging: Path, cfg: HeldoutConfig, specs: list[MethodSpec], rows: list[dict[str, Any]], *,
                   header: list[str]) -> tuple[str, list[dict[str, Any]]]:
    """``per_scenario.csv``, ``aggregate.csv``, ``table.md`` and ``bars.png`` into ``staging``;
    returns the table's text and the aggregate rows."""
    names = [m.name for m in specs]
    planner = next((m.name for m in specs if m.kind == "planner"), None)
    st = cfg.stats
    aggs = aggregate_rows(rows, names, confidence=st.confidence, n_boot=st.n_boot, seed=st.seed)
    summaries = {m: method_summary(rows, m, planner, confidence=st.confidence, n_boot=st.n_boot, seed=st.seed)
                 for m in names}
    table = table_markdown(rows, aggs, names, planner=planner, header_lines=header, summaries=summaries)
    table += "\n" + chain_by_scenario_markdown(rows, names)
    write_csv(staging / "per_scenario.csv", rows, ROW_FIELDS)
    write_csv(staging / "aggregate.csv", aggs, list(aggs[0]) if aggs else ["method", "metric"])
    write_atomic(staging / "table.md", lambda fh: fh.write(table.encode("utf-8")))
    ratios = {m: (sm["chain_vs_planner"], *sm["chain_vs_planner_ci"]) for m, sm in summaries.items()}
    write_png(bars_figure(aggs, names, chain_vs_planner=ratios if planner is not None else None,
                          target=cfg.chain_target), staging / "bars.png")
    return table, aggs


def _provenance_now() -> dict[str, Any]:
    """Start time (UTC), monotonic clock and load averages, for :func:`_run_record`."""
    import time

    from envs.core.provenance import load_average

    return {"utc": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime()), "t0": time.perf_counter(), "load": load_average()}


def _run_record(started: dict[str, Any]) -> dict[str, Any]:
    """What a reader needs to trust the timings: when the run started, the code it ran
    (:func:`envs.core.provenance.code_version`), its wall time so far (s) and the load averages
    before and now."""
    import time

    from envs.core.provenance import code_version

    now = _provenance_now()
    return {"started_utc": started["utc"], "code": code_version(), "wall_s": time.perf_counter() - started["t0"],
            "load_before": started["load"], "load_after": now["load"]}
