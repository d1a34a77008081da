"""The command pipeline (envs.core.command) and its users: actions <-> velocities, the one-vector
polyhedral norm, and the replay of commanded velocities (envs.mission.trajectory.flown_velocities)
step for step as the environment flies them."""

from __future__ import annotations

import numpy as np
import pytest

from envs.core.command import actions_from_velocities, command_step, project_to_speed_set, velocities_from_actions
from envs.core.polyhedral import direction_set, polyhedral_norm, polyhedral_norm_xyz
from envs.mission.trajectory import Trajectory, flown_velocities
from envs.relay_env import parallel_env
from envs.scenario.model import default_scenario

DIRS8 = direction_set(8)
V_MIN, V_MAX, ALPHA = np.array([6.0, 6.0]), np.array([33.0, 25.0]), 1.05


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def test_polyhedral_norm_xyz_is_polyhedral_norm():
    rng = np.random.default_rng(0)
    for d in (4, 8, 12):
        dirs = direction_set(d)
        for v in rng.normal(size=(50, 3)) * 30.0:
            assert polyhedral_norm_xyz(v[0], v[1], v[2], dirs) == pytest.approx(polyhedral_norm(v, dirs), rel=1e-15)
    assert polyhedral_norm_xyz(1.0, 2.0, 3.0, np.zeros((0, 3))) == -np.inf


def test_actions_from_velocities_scales_and_clips():
    v = np.array([[[33.0, -16.5, 0.0], [50.0, -50.0, 12.5]]])  # (1, 2, 3)
    a = actions_from_velocities(v, V_MAX)
    assert a.dtype == np.float64 and a.shape == v.shape
    np.testing.assert_array_equal(a[0, 0], [1.0, -0.5, 0.0])
    np.testing.assert_array_equal(a[0, 1], [1.0, -1.0, 0.5])  # 50 / 25 clipped to the action box
    np.testing.assert_array_equal(actions_from_velocities(v[0], V_MAX), a[0])  # no step axis


def test_velocities_from_actions_round_trips_the_speed_set():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(40, 2, 3))
    target = rng.uniform(V_MIN / ALPHA * (1 + 1e-9), V_MAX * (1 - 1e-9), size=(40, 2))
    v = u * (target / polyhedral_norm(u, DIRS8))[..., None]
    vel, cmd, projected = velocities_from_actions(actions_from_velocities(v, V_MAX), V_MIN, V_MAX, ALPHA, DIRS8)
    assert not projected.any()
    np.testing.assert_allclose(vel, v, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(vel, cmd)


def test_velocities_from_actions_zero_command_keeps_the_previous_heading():
    a = np.zeros((2, 2, 3))
    vel, _, projected = velocities_from_actions(a, V_MIN, V_MAX, ALPHA, DIRS8)
    assert projected.all()
    np.testing.assert_allclose(vel[0], [[6.0 / 1.05, 0, 0]] * 2)  # east at the start
    prev = np.array([[0.0, 10.0, 0.0], [0.0, -10.0, 0.0]])
    vel, _, _ = velocities_from_actions(a, V_MIN, V_MAX, ALPHA, DIRS8, v_prev_mps=prev)
    np.testing.assert_allclose(vel[1] / np.linalg.norm(vel[1], axis=1, keepdims=True), [[0, 1, 0], [0, -1, 0]])


def test_velocities_from_actions_acceleration_limit():
    a = np.array([[[1.0, 0.0, 0.0]] * 2, [[-1.0, 0.0, 0.0]] * 2])
    lim = np.array([3.0, 3.0])
    vel, cmd, _ = velocities_from_actions(a, V_MIN, V_MAX, ALPHA, DIRS8, accel_lim_mps=lim)
    np.testing.assert_array_equal(cmd[0, :, 0], V_MAX)  # no limit at an episode's first step
    np.testing.assert_allclose(cmd[1, :, 0], vel[0, :, 0] - 3.0)
    prev = np.array([[10.0, 0.0, 0.0]] * 2)
    _, cmd, _ = velocities_from_actions(a[:1], V_MIN, V_MAX, ALPHA, DIRS8, v_prev_mps=prev, accel_lim_mps=lim)
    np.testing.assert_allclose(cmd[0, :, 0], 13.0)  # continuing: the limit holds from the first step


def test_velocities_from_actions_rejects_non_finite():
    a = np.zeros((3, 2, 3))
    a[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="step 2 for UAV 1"):
        velocities_from_actions(a, V_MIN, V_MAX, ALPHA, DIRS8)


def test_command_step_writes_its_outputs_and_reports_the_bad_uav():
    a = np.array([[2.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    cmd, v, changed = np.empty((2, 3)), np.empty((2, 3)), np.empty(2, dtype=np.bool_)
    assert command_step(a, np.zeros((2, 3)), V_MIN, V_MAX, ALPHA, DIRS8, np.full(2, -1.0), 0.0, cmd, v, changed) == -1
    np.testing.assert_array_equal(cmd, [[33.0, 0, 0], [0, 12.5, 0]])
    ref, ref_changed = project_to_speed_set(cmd, V_MIN, V_MAX, ALPHA, DIRS8)
    np.testing.assert_array_equal(v, ref)
    np.testing.assert_array_equal(changed, ref_changed)
    a[1, 2] = np.inf
    assert command_step(a, np.zeros((2, 3)), V_MIN, V_MAX, ALPHA, DIRS8, np.full(2, -1.0), 0.0, cmd, v, changed) == 1


def test_flown_velocities_are_what_the_environment_flies(paper):
    # commands outside the speed set, zeros, and feasible ones: the env's applied velocities
    rng = np.random.default_rng(3)
    commanded = rng.uniform(-40.0, 40.0, size=(12, 2, 3)) * [1.0, 1.0, 0.1]
    commanded[3] = 0.0
    commanded[7] *= 1e-3
    flown = flown_velocities(paper, commanded)
    e = parallel_env(scenario=paper, link_mode="proxy", itm_diagnostics=False, terminate_on=())
    e.reset(seed=0)
    for i in range(commanded.shape[0]):
        _, _, _, _, infos = e.step(e.actions_for_velocities(commanded[i]))
        np.testing.assert_array_equal(infos["uav_0"]["velocities_mps"], flown[i])
    prev = flown[-1]
    np.testing.assert_array_equal(flown_velocities(paper, np.zeros((1, 2, 3)), v_prev_mps=prev)[0] > 0, prev > 0)


def test_trajectory_actions_replay_it(paper):
    v = flown_velocities(paper, np.full((5, 2, 3), 10.0))
    tr = Trajectory.from_velocities(paper.starts_m, v, paper.time.dt_s)
    vmax = paper.uav_array("v_max_mps")
    np.testing.assert_array_equal(tr.actions(vmax), actions_from_velocities(v, vmax))
    np.testing.assert_array_equal(flown_velocities(paper, tr.velocities_mps), v)
