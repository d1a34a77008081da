"""agents.warmup: the numba kernels compiled into their cache by setup.sh."""

from __future__ import annotations

from pathlib import Path

from agents import warmup

ROOT = Path(__file__).resolve().parent.parent


def test_warm_kernels_runs_the_env_the_shield_and_a_short_plan(monkeypatch):
    import baselines.planner as planner

    seen = []
    real = planner.plan

    def counting(scenario, settings=None, **kw):
        seen.append((scenario.time.n_steps, settings.max_iterations))
        return real(scenario, settings, **kw)

    monkeypatch.setattr(planner, "plan", counting)
    t = warmup.warm_kernels()
    assert t > 0.0 and seen == [(4, 1)]


def test_main_refuses_arguments_and_setup_runs_it(capsys):
    assert warmup.main(["--now"]) == 2
    assert "no arguments" in capsys.readouterr().err
    assert ".venv/bin/python -m agents.warmup" in (ROOT / "setup.sh").read_text()
