"""DAgger's recovery labels (agents/dagger.py::recovery_label): a state the planner cannot plan from
because a UAV is below its safe height is labelled with a climb for that UAV."""

from __future__ import annotations

import numpy as np

from agents.learn.dagger import DAggerReport, recovery_label
from envs.mission.world import World
from envs.scenario.model import default_scenario


def test_recovery_label_climbs_the_low_uavs_and_holds_the_others():
    w = World(default_scenario())
    d_tin = float(w.scenario.safety.d_tin_m)
    v_max = np.array([u.v_max_mps for u in w.scenario.uavs])
    vel = np.array([[10.0, -5.0, 0.0], [3.0, 4.0, -2.0]])
    info = {"clearance_m": np.array([d_tin + 10.0, d_tin + 500.0]), "velocities_mps": vel}
    act = recovery_label(w, info, 50.0)
    np.testing.assert_allclose(act[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(act[1], vel[1] / v_max[1])
    # nobody low: no recovery label (the failed call stays unlabelled)
    info["clearance_m"] = np.array([d_tin + 60.0, d_tin + 500.0])
    assert recovery_label(w, info, 50.0) is None


def test_report_counts_recovery_labels_and_round_trips():
    r = DAggerReport(budget=5, calls=3, failed=2, recovery=1, label_seconds=[0.1, 0.2, 0.3])
    assert r.summary()["recovery_labels"] == 1
    assert DAggerReport.from_dict(r.as_dict()) == r
