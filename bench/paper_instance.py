"""The paper scenario as a MILP instance, for ``bench/bench_milp.py --factory bench.paper_instance:paper_instance``.

``paper_instance(n_steps, r_con_m, j_chain_max=None)`` loads ``configs/paper.yaml`` on the embedded
terrain (its 16-vertex upper-bound TIN) with the horizon set to ``n_steps`` steps of 3 s and the
same radius on every hop and step, as in the paper's Tables II-IV (N = 100, R = 3500 or 3400).
"""

from __future__ import annotations

import os
import sys
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines.scenario_instance import instance_from_scenario  # noqa: E402
from envs.scenario.model import default_scenario_path, load_scenario, scenario_from_dict  # noqa: E402


def paper_instance(n_steps: int, r_con_m: float, **kwargs: Any):
    """The paper scenario with horizon ``n_steps * dt`` and radius ``r_con_m`` on every hop."""
    base = load_scenario(default_scenario_path())
    data = base.to_dict()
    data["time"] = {"dt_s": base.time.dt_s, "horizon_s": base.time.dt_s * n_steps}
    sc = scenario_from_dict(data)
    return instance_from_scenario(sc, r_con_m=float(r_con_m), n_steps=n_steps, **kwargs)
