"""The skyrelay PettingZoo environment: UAVs forming a radio relay chain over real terrain.

``n_p`` UAVs (agents ``uav_0 .. uav_{n_p-1}``, in chain order: ``uav_0`` next to the base station)
fly the paper's vehicle model while the radio links between base, UAVs and target are judged by
Longley-Rice ITM over the scenario's terrain (or by the MILP's distance proxy). The team shares one
reward: minus the per-step share of the paper's objective (45) minus safety penalties. The MILP
planner (``baselines``) solves the same model, so a plan replayed as actions reproduces the plan's
positions and its objective.

Constructors::

    from envs.relay_env import parallel_env, env
    penv = parallel_env()                        # ParallelEnv, paper scenario, ITM on
    aenv = env(link_mode="proxy")                # AEC (parallel_to_aec + OrderEnforcingWrapper)
    penv = parallel_env_v1()                     # the same with the version-1 observation (old models)

Versioned constructors, PettingZoo style: ``parallel_env_v2`` / ``env_v2`` (= ``parallel_env`` /
``env``, observation version 2) and ``parallel_env_v1`` / ``env_v1`` (observation version 1).

Keyword arguments (both constructors and :class:`RelayEnv`):

==========================  ====================================================================
``scenario``                a :class:`envs.scenario.model.Scenario` or a YAML path; default the paper's
                            section V scenario (:func:`envs.scenario.model.default_scenario`).
``link_mode``               ``"itm"`` (default): a hop is up when ITM's loss ``L <= L_max`` (47);
                            ``"proxy"``: when ``polyhedral_norm(p_p - p_q; D_con) <= R_pqi``
                            (21)-(29), exactly the MILP's model.
``render_mode``             None (default), ``"rgb_array"`` or ``"human"`` (:mod:`envs.rendering.render`).
``r_con_m``                 proxy radii: scalar, ``(n_hops,)`` or ``(n_hops, N)`` for steps 1..N;
                            default ``milp.r_con_init_m`` of the scenario in use.
``max_accel_mps2``          optional acceleration limit (scalar or per UAV): each axis of
                            ``v_i - v_{i-1}`` is clipped to ``+-max_accel * dt`` before the speed
                            projection (which wins if they conflict). Not applied at step 0.
``terrain_lookahead_s``     times ahead (s) of the terrain look-ahead points, default (3, 9, 27).
``terminate_on``            violation kinds that end the episode (subset of ``area``, ``no_fly``,
                            ``collision``, ``ground``, ``crash``); default the scenario's
                            ``penalties.terminate_on`` (``("crash",)`` for the paper).
``randomize_starts``        radius (m) of a seeded perturbation of the starts; 0 (default) = off.
``sampler``                 an object with ``sample(seed) -> Scenario``: a new scenario every reset.
``speed_tolerance``         relative tolerance within which a command counts as inside the speed
                            set and is left unchanged (default 0; use ~1e-6 to replay a solver's
                            plan without touching it).
``itm_diagnostics``         in proxy mode, still run ITM each step for the infos (default True;
                            False makes proxy mode ITM-free and faster). Always on in ITM mode.
``link_model_factory``      ``f(scenario) -> link model`` (default: the world's
                            :attr:`envs.mission.world.World.link_model`).
``obs_version``             observation layout: 2 (default; fixed size for any fleet) or 1 (the
                            layout before issue 13, for old models); see *Observation*.
==========================  ====================================================================

Episode
-------
``reset(seed=None, options=None)`` is deterministic from ``seed`` (a ``numpy`` Generator; no global
RNG); ``seed=None`` continues the previous stream. Options (unknown keys are ignored):
``{"scenario": Scenario | path}`` swaps in another scenario with the **same number of UAVs**
(otherwise :class:`ValueError`) and keeps it for later resets; ``{"sampler": obj}`` draws one with
``obj.sample(seed)`` (the reset seed, or one drawn from the env's stream when ``seed`` is None);
``{"randomize_starts": radius_m}`` overrides the constructor's radius for this reset.

The state starts at the scenario's starts ``p_0``. The "previous velocity" is zero: the first step
has no acceleration cost, exactly as the MILP, whose sum (9) runs over ``v_0 -> v_1, ...``. Each
step ``i = 0..N-1`` applies ``v_i`` and moves by eq. (2), ``p_{i+1} = p_i + dt v_i``. After step
``N - 1`` every agent is truncated; a ``terminate_on`` violation terminates every agent (the chain
is a team). Then ``self.agents`` is empty (PettingZoo convention) and :meth:`step` raises until
:meth:`reset`.

Actions
-------
``Box(-1, 1, (3,), float32)`` per agent: the commanded velocity is ``a * V_max`` (per axis, the
UAV's own ``V_max``). Policy for bad actions: finite values outside ``[-1, 1]`` are clipped; NaN or
inf raise :class:`ValueError` naming the agent before any state changes; a missing or unknown agent,
or a shape other than 3 values, and actions that are not a dict or values that are not real numbers
(strings, booleans, complex) raise :class:`envs.mission.actions.ActionError` (a ``ValueError`` and a
``TypeError``). Actions are used in float64 (pass float64
to replay plans exactly). The command is then **projected onto the MILP's speed set**: the MILP
bounds ``V_approx`` with ``N(v) <= V_approx <= alpha_vel N(v)`` and ``V_min <= V_approx <= V_max``,
where ``N(v) = max_kl v . xi_kl`` over the ``D_vel`` directions (eqs. 4-7, 20), so the feasible
velocities are exactly ``N(v) <= V_max`` and ``alpha_vel N(v) >= V_min``. A command outside is
scaled along its ray onto the nearest boundary; a command inside is left unchanged. A zero command
becomes the slowest feasible velocity (``N(v) = V_min / alpha_vel``) along the previous velocity, or
east at step 0. That pipeline is :mod:`envs.core.command` (the projection alone:
:func:`envs.core.command.project_to_speed_set`).

Observation (per agent, float32, ``Box`` with finite bounds; ``n = n_p``, ``K`` look-ahead points)
-------------------------------------------------------------------------------------------------
Two layouts, chosen by ``obs_version`` (the constructors :func:`parallel_env_v2` /
:func:`parallel_env_v1` fix it): **version 2** (the default) has the same size for every fleet, so
one shared-parameter policy can fly any scenario with 1 to 6 UAVs; **version 1** is the layout
before issue 13, kept bit for bit for models trained on it (its size grows with ``n``).
:attr:`RelayEnv.observation_layout` maps the field names of the version in use to slices.
Extents ``E = area.upper - area.lower`` per axis; all values are clipped to the bounds listed.

What the policy sees, and why (version 2). A relay's job is local: keep its two chain hops up
(the nodes before and after it in the chain, and the four directed margins of those hops), stay
clear of the ground ahead (height above the terrain and the look-ahead points along its velocity),
and not collide with the other UAVs. Those are the chain neighbour vectors, the margins, the terrain
features and the ``NEIGHBOURS`` = 3 nearest other UAVs (relative position and relative velocity,
nearest first; a mask bit says which slots hold a UAV, empty slots are zeros: collisions are
decided by the closest UAVs, and a fixed count keeps the size independent of ``n``).
The global picture a relay needs to place itself along the corridor is the vectors to the base and
to the target (which version 1 gave only to the chain's ends). ``chain_index`` and ``fleet_size``
tell a slot of the shared policy where in which chain it flies; ``time_left`` the horizon; ``chain_up``
whether the whole chain (judged in ``link_mode``) is up, which no single agent sees otherwise.
Left out: the other UAVs' margins and any per-UAV identity beyond the chain index (they would tie
the size to ``n``).

Version 2, size ``48 + K`` (51 for K = 3):

==========================  =====  ==========================================================  ========
field                       size   value                                                       bounds
==========================  =====  ==========================================================  ========
``position``                3      ``2 (p - area.lower) / E - 1`` (in [-1, 1] inside the area)  +-2
``velocity``                3      last applied velocity ``v_{i-1} / V_max`` (0 at reset)       +-1
``to_prev``                 3      ``(previous node - p) / E`` (base station for ``uav_0``)     +-2
``to_next``                 3      ``(next node - p) / E`` (target for the last UAV)            +-2
``to_base``                 3      ``(base station - p) / E``                                   +-2
``to_target``               3      ``(target station - p) / E``                                 +-2
``near_pos``                3 x 3  ``(p_j - p) / E`` of the 3 nearest other UAVs (Euclidean     +-2
                                   distance, nearest first, ties to the lower index); 0 padded
``near_vel``                3 x 3  ``(v_j - v) / V_max`` (own ``V_max``) of the same UAVs        +-2
``near_mask``               3      1 for a slot holding a UAV, 0 for padding                    [0, 1]
``height_agl``              1      as version 1                                                 +-2
``lookahead``               K      as version 1                                                 +-2
``margins``                 4      as version 1                                                 +-1
``chain_up``                1      as version 1                                                 [0, 1]
``time_left``               1      ``(N - i) / N``                                              [0, 1]
``chain_index``             1      ``k / (n - 1)`` for ``uav_k`` (0 if n = 1)                    [0, 1]
``fleet_size``              1      ``min(n / 6, 1)``                                            [0, 1]
==========================  =====  ==========================================================  ========

Version 1, size ``20 + 3 (n - 1) + K`` (26 for the paper's 2 UAVs and K = 3):

==========================  =====  ==========================================================  ========
field                       size   value                                                       bounds
==========================  =====  ==========================================================  ========
``position``                3      ``2 (p - area.lower) / E - 1`` (in [-1, 1] inside the area)  +-2
``velocity``                3      last applied velocity ``v_{i-1} / V_max`` (0 at reset)       +-1
``to_prev``                 3      ``(previous node - p) / E`` (base station for ``uav_0``)     +-2
``to_next``                 3      ``(next node - p) / E`` (target for the last UAV)            +-2
``to_others``               3(n-1) ``(p_j - p) / E`` for every other UAV j, in chain order       +-2
``height_agl``              1      ``(z - h(x, y)) / E_z``, real terrain                         +-2
``lookahead``               K      ``(h(x + t_k v_x, y + t_k v_y) - z) / E_z``, ``t_k`` in        +-2
                                   ``terrain_lookahead_s``, ``v`` the last applied velocity
``margins``                 4      margins of hops prev->self, self->prev, self->next,          +-1
                                   next->self, dB, clipped to +-40 and / 40 (ITM ``L_max - L``;
                                   in proxy mode ``20 log10(R / N(chi))``, the same scale)
``chain_up``                1      1 if the whole chain is up (in ``link_mode``), else 0        [0, 1]
``time_left``               1      ``(N - i) / N``                                              [0, 1]
``chain_index``             1      ``k / (n - 1)`` for ``uav_k`` (0 if n = 1)                    [0, 1]
==========================  =====  ==========================================================  ========

:meth:`RelayEnv.state` is the global state (``state_space``): all
UAV positions (normalised as above), velocities / V_max, the two station positions, every hop's
margin / 40, every UAV's ``height_agl``, ``chain_up`` and ``time_left``.

Reward
------
Every agent gets the same team reward at step ``i``: ``-(J_i + P_i)``, both from
:func:`envs.mission.charges.step_charges` (the evaluator's bookkeeping too), where ``J_i`` is step ``i``'s
share of (45) from :mod:`envs.mission.cost` (drag of ``v_i``, acceleration ``v_{i-1} -> v_i``, gravity of the
move, ``gamma_chain`` if the chain is down at ``p_{i+1}``) and ``P_i`` the penalties at ``p_{i+1}``
(``scenario.penalties`` weights per violating UAV for area, no-fly, collision, ground; see
:mod:`envs.mission.rules` for the rules). A step that terminates the episode early also carries
``early_end = gamma_chain (N - i - 1)``: the chain cost of the steps the episode will not fly, so
that crashing never pays (``penalties.early_end_chain``).

Note on the objective: the paper's drag (3) is linearised about the cruise speed, so it is
negative below half the cruise speed (about -30 per UAV and step at the paper's minimum speed).
Loitering slowly is rewarded, and only ``gamma_chain`` pays for forming the chain. Summed over an episode, one agent's rewards equal
``score.episode_return(link_mode) = -(score.J(link_mode) + score.penalty_total)`` of
:func:`envs.mission.evaluate.score` on :meth:`RelayEnv.trajectory` (do not sum over agents: that counts the
team reward ``n_p`` times).

Infos
-----
``infos[agent]`` (a separate dict per agent, fresh arrays every step; the same keys at reset, with
zero costs) holds everything needed to rebuild the score: ``step`` (time index ``i`` of the
positions), ``positions_m`` ``(n_p, 3)``, ``velocities_mps`` (applied ``v_i``), ``commanded_mps``
(before the projection), ``projected`` ``(n_p,)``, ``chain_up`` (judged in ``link_mode``),
``chain_up_itm``, ``chain_up_proxy``, ``hop_up_itm``, ``hop_up_proxy``, ``loss_db``, ``l_max_db``,
``margin_db``, ``itm_warnings`` (``(n_hops,)``, hop order :func:`envs.core.chain.directed_hops`; the ITM
keys are absent in proxy mode with ``itm_diagnostics=False``), ``proxy_norm_m``, ``r_con_m``,
``proxy_margin_db``, ``costs`` (``drag``, ``acceleration``, ``gravity``, ``chain``, ``total``),
``violations`` (kind -> ``(n_p,)`` bool), ``clearance_m`` (``z - h``, real terrain), ``penalties``
(kind -> float), ``penalty_total``, ``reward``, ``terminated_by`` (kinds that ended the episode),
``agent`` and ``agent_index``.

Helpers and errors
------------------
:meth:`RelayEnv.trajectory` returns the episode so far as an :class:`envs.mission.trajectory.Trajectory`
(score it with :func:`envs.mission.evaluate.score_trajectory`); :meth:`RelayEnv.actions_for_velocities`
turns velocities (a plan's ``v_i``) into the float64 actions that replay them;
:attr:`RelayEnv.observation_layout` names the observation slices. A step that raises (a bad action, or an ITM ``LinkError`` from the link model)
leaves the episode exactly as it was. Rendering lives in :mod:`envs.rendering.render` (``rgb_array``: an
``(H, W, 3)`` uint8 top view and altitude panel; ``human``: a matplotlib window, or a warning and
nothing on a machine without a display).

Per step: one LinkModel call for all hops, one terrain call, compiled kernels for the command
(:func:`envs.core.command.command_step`), the rules (:func:`envs.mission.rules.chain_rules`) and the
observation, and :func:`envs.mission.charges.step_charges` for the step's costs and penalties. Nothing
is looked up in the pydantic scenario after reset: its numbers live in
:class:`envs.mission.rules.ScenarioArrays`, so a step costs the same on any scenario.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numba
import numpy as np
from gymnasium import logger as gym_logger
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from envs.core.command import actions_from_velocities, command_step
from envs.mission.actions import validate_actions
from envs.mission.charges import step_charges
from envs.mission.rules import MARGIN_CLIP_DB, PENALISED_VIOLATIONS, VIOLATIONS, ScenarioArrays, chain_rules, resolve_r_con
from envs.mission.trajectory import Trajectory
from envs.mission.world import World, as_world
from envs.scenario.model import Scenario, load_scenario

__all__ = [
    "GEOM_CLIP",
    "MAX_FLEET",
    "NEIGHBOURS",
    "OBS_VERSIONS",
    "RelayEnv",
    "env",
    "env_v1",
    "env_v2",
    "observation_size",
    "parallel_env",
    "parallel_env_v1",
    "parallel_env_v2",
]

GEOM_CLIP = 2.0
"""Bound of the geometric observation features (positions, vectors, heights)."""

DEFAULT_LOOKAHEAD_S = (3.0, 9.0, 27.0)

OBS_VERSIONS = (1, 2)
"""Observation layouts: 2 (default) has a fixed size for any fleet; 1 is the layout before issue 13."""
NEIGHBOURS = 3
"""Version 2: number of nearest other UAVs each agent sees (padded with zeros and masked)."""
MAX_FLEET = 6
"""Version 2: ``fleet_size = n_p / MAX_FLEET`` (the fleets a shared policy is meant for: 1 to 6 UAVs)."""


def _default_scenario() -> Scenario:
    """The paper scenario (loaded for each environment: no state is shared between instances)."""
    from envs.scenario.model import default_scenario

    return default_scenario()


def _as_world(s: World | Scenario | str | Path | None) -> World:
    """The world of a scenario given as a :class:`World`, a :class:`Scenario`, a YAML path or None
    (the paper's scenario)."""
    if s is None:
        return World(_default_scenario())
    if isinstance(s, (World, Scenario)):
        return as_world(s)
    if isinstance(s, (str, Path)):
        return World(load_scenario(s, check_terrain=False))
    raise TypeError(f"scenario must be a World, a Scenario or a path, got {type(s).__name__}")


def observation_size(n_uavs: int, n_lookahead: int, obs_version: int = 2) -> int:
    """Length of one agent's observation vector: ``48 + K`` in version 2 (any fleet size, with
    :data:`NEIGHBOURS` = 3), ``20 + 3 (n - 1) + K`` in version 1."""
    if obs_version == 2:
        return 27 + 7 * NEIGHBOURS + n_lookahead
    if obs_version == 1:
        return 20 + 3 * (n_uavs - 1) + n_lookahead
    raise ValueError(f"obs_version must be 1 or 2, got {obs_version!r}")


def _layout_fields(obs_version: int, n_uavs: int, n_lookahead: int) -> tuple[tuple[str, int, float, float], ...]:
    """``(name, size, low, high)`` of every observation field, in order (the docstring's tables)."""
    g, kk = GEOM_CLIP, n_lookahead
    if obs_version == 1:
        return (
            ("position", 3, -g, g), ("velocity", 3, -1.0, 1.0), ("to_prev", 3, -g, g), ("to_next", 3, -g, g),
            ("to_others", 3 * (n_uavs - 1), -g, g), ("height_agl", 1, -g, g), ("lookahead", kk, -g, g),
            ("margins", 4, -1.0, 1.0), ("chain_up", 1, 0.0, 1.0), ("time_left", 1, 0.0, 1.0),
            ("chain_index", 1, 0.0, 1.0),
        )
    m = NEIGHBOURS
    return (
        ("position", 3, -g, g), ("velocity", 3, -1.0, 1.0), ("to_prev", 3, -g, g), ("to_next", 3, -g, g),
        ("to_base", 3, -g, g), ("to_target", 3, -g, g), ("near_pos", 3 * m, -g, g), ("near_vel", 3 * m, -g, g),
        ("near_mask", m, 0.0, 1.0), ("height_agl", 1, -g, g), ("lookahead", kk, -g, g), ("margins", 4, -1.0, 1.0),
        ("chain_up", 1, 0.0, 1.0), ("time_left", 1, 0.0, 1.0), ("chain_index", 1, 0.0, 1.0),
        ("fleet_size", 1, 0.0, 1.0),
    )


@numba.njit(cache=True)
def _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index):
    """The terrain and link fields of UAV ``k``'s observation ``row``, both versions, from index
    ``c``: height_agl, lookahead (``n_look``), margins (4), chain_up, time_left, chain_index.
    ``heights (n + n n_look,)`` m: the ground under each UAV, then each UAV's lookahead points;
    ``margins (2 n + 2,)`` normalised hop margins. Returns the index after chain_index."""
    n = p.shape[0]
    row[c] = (p[k, 2] - heights[k]) / ext[2]
    c += 1
    for q in range(n_look):
        row[c] = (heights[n + k * n_look + q] - p[k, 2]) / ext[2]
        c += 1
    for q in range(4):
        row[c] = margins[2 * k + q]
        c += 1
    row[c] = 1.0 if chain_up else 0.0
    row[c + 1] = time_left
    row[c + 2] = chain_index[k]
    return c + 3


@numba.njit(cache=True)
def _clip_row(row, low, high):
    """Clips ``row (D,)`` to ``[low, high]`` in place."""
    for j in range(row.shape[0]):
        if row[j] < low[j]:
            row[j] = low[j]
        elif row[j] > high[j]:
            row[j] = high[j]


@numba.njit(cache=True)
def _observe_kernel(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                    low, high, out):
    """Fills ``out (n, D)`` in the order of the module docstring's table, clipped to [low, high]."""
    n = p.shape[0]
    for k in range(n):
        row = out[k]
        c = 0
        for a in range(3):
            row[c + a] = 2.0 * (p[k, a] - lo[a]) / ext[a] - 1.0
        c += 3
        for a in range(3):
            row[c + a] = v[k, a] / v_max[k]
        c += 3
        for a in range(3):
            prev = stations[0, a] if k == 0 else p[k - 1, a]
            row[c + a] = (prev - p[k, a]) / ext[a]
        c += 3
        for a in range(3):
            nxt = stations[1, a] if k == n - 1 else p[k + 1, a]
            row[c + a] = (nxt - p[k, a]) / ext[a]
        c += 3
        for j in range(n):
            if j != k:
                for a in range(3):
                    row[c + a] = (p[j, a] - p[k, a]) / ext[a]
                c += 3
        _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index)
        _clip_row(row, low, high)



@numba.njit(cache=True)
def _observe_kernel_v2(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                       fleet_size, n_near, low, high, out):
    """Version 2: fills ``out (n, D)`` in the order of the version-2 table, clipped to [low, high].

    The ``n_near`` nearest other UAVs (Euclidean distance in metres; ties to the lower index) fill
    the neighbour slots nearest first; empty slots stay zero with mask 0."""
    n = p.shape[0]
    taken = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        row = out[k]
        row[:] = 0.0
        for a in range(3):
            row[a] = 2.0 * (p[k, a] - lo[a]) / ext[a] - 1.0
            row[3 + a] = v[k, a] / v_max[k]
            prev = stations[0, a] if k == 0 else p[k - 1, a]
            nxt = stations[1, a] if k == n - 1 else p[k + 1, a]
            row[6 + a] = (prev - p[k, a]) / ext[a]
            row[9 + a] = (nxt - p[k, a]) / ext[a]
            row[12 + a] = (stations[0, a] - p[k, a]) / ext[a]
            row[15 + a] = (stations[1, a] - p[k, a]) / ext[a]
        c_pos = 18
        c_vel = c_pos + 3 * n_near
        c_mask = c_vel + 3 * n_near
        taken[:] = False
        taken[k] = True
        for slot in range(min(n_near, n - 1)):
            best = -1
            best_d = 0.0
            for j in range(n):
                if not taken[j]:
                    d = (p[j, 0] - p[k, 0]) ** 2 + (p[j, 1] - p[k, 1]) ** 2 + (p[j, 2] - p[k, 2]) ** 2
                    if best < 0 or d < best_d:
                        best, best_d = j, d
            taken[best] = True
            for a in range(3):
                row[c_pos + 3 * slot + a] = (p[best, a] - p[k, a]) / ext[a]
                row[c_vel + 3 * slot + a] = (v[best, a] - v[k, a]) / v_max[k]
            row[c_mask + slot] = 1.0
        c = c_mask + n_near
        c = _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index)
        row[c] = fleet_size
        _clip_row(row, low, high)

class RelayEnv(ParallelEnv):
    """The relay-chain ParallelEnv; see the module docstring for spaces, dynamics, reward and infos."""

    metadata = {
        "render_modes": ["rgb_array", "human"],
        "name": "skyrelay_relay_v0",
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: World | Scenario | str | Path | None = None,
        *,
        link_mode: str = "itm",
        render_mode: str | None = None,
        r_con_m: Any = None,
        max_accel_mps2: float | Sequence[float] | None = None,
        terrain_lookahead_s: Sequence[float] = DEFAULT_LOOKAHEAD_S,
        terminate_on: Sequence[str] | None = None,
        randomize_starts: float = 0.0,
        sampler: Any = None,
        speed_tolerance: float = 0.0,
        itm_diagnostics: bool = True,
        link_model_factory: Callable[[Scenario], Any] | None = None,
        obs_version: int = 2,
    ) -> None:
        if obs_version not in OBS_VERSIONS or isinstance(obs_version, bool):
            raise ValueError(f"obs_version must be one of {OBS_VERSIONS}, got {obs_version!r}")
        if link_mode not in ("itm", "proxy"):
            raise ValueError(f"link_mode must be 'itm' or 'proxy', got {link_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        look = np.asarray(terrain_lookahead_s, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(look)) or np.any(look <= 0):
            raise ValueError(f"terrain_lookahead_s must be positive times in seconds, got {terrain_lookahead_s}")
        if terminate_on is not None:
            bad = set(terminate_on) - set(VIOLATIONS)
            if bad:
                raise ValueError(f"terminate_on: unknown kind(s) {sorted(bad)}; choose from {VIOLATIONS}")
        if not (randomize_starts >= 0 and math.isfinite(randomize_starts)):
            raise ValueError(f"randomize_starts must be a radius >= 0 in metres, got {randomize_starts}")
        if not (speed_tolerance >= 0):
            raise ValueError(f"speed_tolerance must be >= 0, got {speed_tolerance}")
        if sampler is not None and not callable(getattr(sampler, "sample", None)):
            raise TypeError("sampler must have a sample(seed) -> Scenario method")

        self.link_mode = link_mode
        self.render_mode = render_mode
        self.obs_version = int(obs_version)
        self._r_con_arg = r_con_m
        self._terminate_arg = None if terminate_on is None else tuple(terminate_on)
        self._lookahead = look
        self._randomize = float(randomize_starts)
        self._sampler = sampler
        self._speed_tol = float(speed_tolerance)
        self._use_itm = link_mode == "itm" or bool(itm_diagnostics)
        self._link_factory = link_model_factory
        self._link_cache: dict[int, tuple[Scenario, Any]] = {}

        world = _as_world(scenario)
        self._n = world.scenario.n_uavs
        self._accel_arg = max_accel_mps2
        self.possible_agents = [f"uav_{k}" for k in range(self._n)]
        self.agents: list[str] = []
        self._load(world)

        # Spaces: declared once, one object per agent.
        n, kk = self._n, look.size
        self._obs_dim = observation_size(n, kk, self.obs_version)
        layout: dict[str, slice] = {}
        bounds: list[tuple[float, float, int]] = []
        pos = 0
        for name, size, lo, hi in _layout_fields(self.obs_version, n, kk):
            layout[name] = slice(pos, pos + size)
            bounds.append((lo, hi, size))
            pos += size
        assert pos == self._obs_dim
        self.observation_layout: dict[str, slice] = layout
        low = np.concatenate([np.full(s, lo) for lo, _, s in bounds]).astype(np.float32)
        high = np.concatenate([np.full(s, hi) for _, hi, s in bounds]).astype(np.float32)
        self._obs_low, self._obs_high = low, high
        self._observation_spaces = {
            a: spaces.Box(low=low.copy(), high=high.copy(), dtype=np.float32) for a in self.possible_agents
        }
        self._action_spaces = {
            a: spaces.Box(low=-1.0, high=1.0, shape=(3,), dtype=np.float32) for a in self.possible_agents
        }
        # The same objects as dicts, for wrappers that still read these attributes.
        self.observation_spaces = dict(self._observation_spaces)
        self.action_spaces = dict(self._action_spaces)
        nh = 2 * (n + 1)
        s_low = np.concatenate(
            [np.full(3 * n, -GEOM_CLIP), np.full(3 * n, -1.0), np.full(6, -GEOM_CLIP), np.full(nh, -1.0),
             np.full(n, -GEOM_CLIP), [0.0, 0.0]]
        ).astype(np.float32)
        s_high = np.concatenate(
            [np.full(3 * n, GEOM_CLIP), np.full(3 * n, 1.0), np.full(6, GEOM_CLIP), np.full(nh, 1.0),
             np.full(n, GEOM_CLIP), [1.0, 1.0]]
        ).astype(np.float32)
        self._state_low, self._state_high = s_low, s_high
        self.state_space = spaces.Box(low=s_low, high=s_high, dtype=np.float32)

        self._chain_index = np.arange(n) / (n - 1) if n > 1 else np.zeros(n)

        self._rng: np.random.Generator | None = None
        self._renderer = None
        self._t = 0
        self._started = False

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    @property
    def scenario(self) -> Scenario:
        """The scenario in use (it may change at reset with a sampler or a ``scenario`` option)."""
        return self._sc

    @property
    def world(self) -> World:
        """The derived objects of the scenario in use (terrain, TIN, arrays, link model)."""
        return self._world

    @property
    def terrain_lookahead_s(self) -> tuple[float, ...]:
        """The look-ahead times (s) of the observation's ``lookahead`` field."""
        return tuple(float(t) for t in self._lookahead)

    @property
    def n_steps(self) -> int:
        """The horizon ``N`` of the scenario in use."""
        return self._N

    @property
    def speed_change_limit_mps(self) -> np.ndarray:
        """``(n_p,)`` the largest change per axis and step of the applied velocity (``max_accel_mps2``
        times ``dt``), m/s; negative: no limit. Not applied at step 0. A copy."""
        return self._accel_lim.copy()

    @property
    def speed_tolerance(self) -> float:
        """The ``speed_tolerance`` of the command pipeline (see the constructor's arguments)."""
        return self._speed_tol

    @property
    def step_index(self) -> int:
        """Steps taken in the current episode (time index ``i`` of the current positions)."""
        return self._t

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        elif self._rng is None:
            self._rng = np.random.default_rng()
        options = options or {}
        new_sc = None
        sampler = options.get("sampler", self._sampler)
        if "scenario" in options and options["scenario"] is not None:
            new_sc = options["scenario"]
            if not isinstance(new_sc, World) and new_sc is self._sc:
                new_sc = None  # the scenario in use: keep its world
        elif sampler is not None:
            if not callable(getattr(sampler, "sample", None)):
                raise TypeError("options['sampler'] must have a sample(seed) -> Scenario method")
            s = int(seed) if seed is not None else int(self._rng.integers(0, 2**63 - 1))
            new_sc = sampler.sample(s)
            if not isinstance(new_sc, Scenario):
                raise TypeError(f"sampler.sample returned {type(new_sc).__name__}, not a Scenario")
        if new_sc is not None and new_sc is not self._sc and new_sc is not self._world:
            new_world = _as_world(new_sc)
            if new_world.scenario.n_uavs != self._n:
                raise ValueError(
                    f"this environment has {self._n} UAV(s) (its spaces are fixed); the new scenario "
                    f"{new_world.scenario.name!r} has {new_world.scenario.n_uavs}. Make a new environment for a "
                    "different UAV count."
                )
            self._load(new_world)
        radius = float(options.get("randomize_starts", self._randomize))
        if not (radius >= 0 and math.isfinite(radius)):
            raise ValueError(f"randomize_starts must be a radius >= 0 in metres, got {radius}")

        n = self._n
        starts = self._w.starts.copy() if radius == 0 else self._perturbed_starts(radius)
        zeros = np.zeros((n, 3))
        self._pos[0] = starts
        self._P = self._pos[0]
        self._V = zeros
        self._t = 0
        obs, link, rules = self._evaluate_state(starts, zeros, 0)
        self._commit_link(0, link, rules)
        costs = {"drag": 0.0, "acceleration": 0.0, "gravity": 0.0, "chain": 0.0, "total": 0.0}
        pens = dict.fromkeys(PENALISED_VIOLATIONS, 0.0)
        infos = self._infos(0, starts, zeros, zeros.copy(), np.zeros(n, dtype=bool), link, rules, costs, pens,
                            0.0, 0.0, ())
        self.agents = self.possible_agents[:]
        self._started = True
        return {a: obs[k] for k, a in enumerate(self.possible_agents)}, infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
        n, w, i = self._n, self._w, self._t
        agents = self.possible_agents

        # 1. Validate every action before touching any state.
        a_all = validate_actions(actions, agents)

        # 2. The command pipeline (envs.core.command), then eq. (2).
        cmd = np.empty((n, 3))
        v = np.empty((n, 3))
        projected = np.empty(n, dtype=np.bool_)
        bad = command_step(a_all, self._V, w.v_min, w.v_max, w.alpha_vel, w.vel_dirs,
                           self._accel_lim if i > 0 else self._no_accel_lim, self._speed_tol, cmd, v, projected)
        if bad >= 0:
            bad_agents = [agents[k] for k in range(n) if not np.all(np.isfinite(a_all[k]))]
            raise ValueError(f"step(): non-finite action (NaN or inf) for agent(s) {bad_agents}; the state is unchanged")
        p_new = self._P + w.dt_s * v
        # Staged in the history slots after the current step: not part of the state until the commit.
        self._pos[i + 1] = p_new
        self._vel[i] = v

        # 3. Links, terrain, rules (envs.mission.rules), the step's charges (envs.mission.charges), observation.
        obs, link, rules = self._evaluate_state(p_new, v, i + 1)
        charges = step_charges(w, self._pos[i : i + 2], self._vel[i : i + 1], np.array([link["chain_up"]]),
                               rules["violation_flags"], step_offset=i,
                               v_prev_mps=self._vel[i - 1] if i > 0 else None, terminate_on=self._terminate_on)
        costs = charges.cost_terms.as_dict()
        pens, pen_total = charges.penalties, charges.penalty_total
        reward = -(costs["total"] + pen_total)
        ended_by = charges.terminated_by
        terminated = bool(ended_by)
        truncated = i + 1 >= self._N

        # 4. Commit.
        self._t = i + 1
        self._P = self._pos[i + 1]
        self._V = self._vel[i]
        self._commit_link(i + 1, link, rules)
        infos = self._infos(i + 1, p_new, v, cmd, projected, link, rules, costs, pens, pen_total, reward, ended_by)
        observations = {a: obs[k] for k, a in enumerate(agents)}
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state vector (see the module docstring and ``state_space``)."""
        if not self._started:
            raise RuntimeError("call reset() before state()")
        w = self._w
        p, v = self._P, self._V
        parts = (
            (2.0 * (p - w.area_lo) / self._extent - 1.0).ravel(),
            (v / w.v_max[:, None]).ravel(),
            (2.0 * (w.stations - w.area_lo) / self._extent - 1.0).ravel(),
            self._last_margins_obs,
            self._last_clearance / self._extent[2],
            [1.0 if self._last_chain else 0.0, (self._N - self._t) / self._N],
        )
        s = np.concatenate(parts).astype(np.float32)
        return np.clip(s, self._state_low, self._state_high, out=s)

    def render(self):
        if self.render_mode is None:
            gym_logger.warn(
                "You are calling render method without specifying any render mode. "
                "Pass render_mode='rgb_array' or 'human' to the constructor."
            )
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from envs.rendering.render import RelayRenderer

            self._renderer = RelayRenderer(self.render_mode)
        return self._renderer.render(self.render_data, fps=float(self.metadata.get("render_fps", 10)))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ public helpers
    def trajectory(self) -> Trajectory:
        """The episode so far: positions ``p_0..p_t`` and velocities ``v_0..v_{t-1}`` (copies)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        t = self._t
        return Trajectory(self._pos[: t + 1], self._vel[:t], self._w.dt_s)

    def actions_for_velocities(self, velocities_mps: np.ndarray) -> dict[str, np.ndarray]:
        """Float64 actions ``v / V_max`` that command the velocities ``(n_p, 3)`` (e.g. a MILP plan's ``v_i``)."""
        a = actions_from_velocities(np.asarray(velocities_mps, dtype=np.float64).reshape(self._n, 3), self._w.v_max)
        return {agent: a[k] for k, agent in enumerate(self.possible_agents)}

    @property
    def render_data(self) -> dict[str, Any]:
        """What the renderer draws (read-only views of the episode so far)."""
        t = self._t
        return {
            "scenario": self._sc,
            "arrays": self._w,
            "positions_m": self._pos[: t + 1],
            "margin_db": self._margin_hist[: t + 1],
            "chain_up": self._chain_hist[: t + 1],
            "clearance_m": self._clear_hist[: t + 1],
            "step": t,
            "n_steps": self._N,
            "link_mode": self.link_mode,
            "agents": self.possible_agents,
        }

    # ------------------------------------------------------------------ internals
    def _load(self, world: World) -> None:
        """Take the world's arrays (no pydantic access after this)."""
        # Everything that can fail comes first, so that a failed swap leaves the env as it was.
        sc = world.scenario
        w: ScenarioArrays = world.arrays
        r_con = resolve_r_con(self._r_con_arg, w.n_hops, w.n_steps, w.r_con_default)
        no_lim = np.full(self._n, -1.0)
        if self._accel_arg is None:
            lim = no_lim
        else:
            a = np.broadcast_to(np.asarray(self._accel_arg, dtype=np.float64), (self._n,))
            if not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise ValueError(f"max_accel_mps2 must be positive, got {self._accel_arg}")
            lim = np.ascontiguousarray(a * w.dt_s)
        link = self._link_model(world) if self._use_itm else None
        self._world = world
        self._sc = sc
        self._w = w
        self._N = w.n_steps
        self._n_hops = w.n_hops
        self._r_con = r_con
        self._r_con_t = np.ascontiguousarray(r_con.T)  # (N, n_hops): row i - 1 is step i
        self._terminate_on = self._terminate_arg if self._terminate_arg is not None else w.terminate_on
        self._extent = w.area_hi - w.area_lo
        self._no_accel_lim, self._accel_lim = no_lim, lim
        self._link = link
        if link is not None:
            self._l_max = np.array(link.l_max_db, dtype=np.float64).reshape(w.n_hops)
            self._l_max.flags.writeable = False
        big_n = w.n_steps
        self._pos = np.zeros((big_n + 1, self._n, 3))
        self._vel = np.zeros((big_n, self._n, 3))
        self._margin_hist = np.zeros((big_n + 1, w.n_hops))
        self._chain_hist = np.zeros(big_n + 1, dtype=bool)
        self._clear_hist = np.zeros((big_n + 1, self._n))
        self._look_pts = np.zeros((self._n * (1 + self._lookahead.size), 2))
        self._nodes = w.nodes(np.zeros((self._n, 3))).copy()  # rows 0 and -1: the stations
        self._P = self._pos[0]
        self._V = np.zeros((self._n, 3))

    def _link_model(self, world: World):
        if self._link_factory is None:
            return world.link_model
        sc = world.scenario
        hit = self._link_cache.get(id(sc))
        if hit is None or hit[0] is not sc:
            if len(self._link_cache) >= 8:
                self._link_cache.clear()
            hit = (sc, self._link_factory(sc))
            self._link_cache[id(sc)] = hit
        return hit[1]

    def _evaluate_state(self, p: np.ndarray, v: np.ndarray, t: int):
        """Links (one LinkModel call for every hop), terrain, rules and observation at positions
        ``p`` reached at time ``t`` with last velocity ``v``. Touches no state."""
        w, n = self._w, self._n
        # Ground under the UAVs and at the look-ahead points: one terrain call.
        pts = self._look_pts
        pts[:n] = p[:, :2]
        pts[n:] = (p[:, None, :2] + self._lookahead[None, :, None] * v[:, None, :2]).reshape(-1, 2)
        heights = w.terrain.height(pts[:, 0], pts[:, 1])
        # The rules of envs.mission.rules, for this one step.
        row = max(t, 1) - 1  # R_pqi is defined for i = 1..N; at reset the proxy uses step 1's radii
        r = self._r_con_t[row : row + 1]
        found = chain_rules(p.reshape(1, n, 3), heights[:n].reshape(1, n), w, r)
        rules = {
            "violation_flags": found["violation_flags"],
            "violations": dict(zip(VIOLATIONS, found["violation_flags"][:, 0])),
            "clearance_m": found["clearance_m"][0],
            "proxy_norm_m": found["proxy_norm_m"][0],
            "hop_up_proxy": found["hop_up_proxy"][0],
            "proxy_margin_db": found["proxy_margin_db"][0],
            "chain_up_proxy": bool(found["chain_up_proxy"][0]),
            "r_con_m": r[0].copy(),
        }
        link: dict[str, Any] = {}
        if self._link is not None:
            nodes = self._nodes
            nodes[1:-1] = p
            rep = self._link.evaluate(nodes)
            link["loss_db"] = rep.loss_db[0]
            link["l_max_db"] = self._l_max
            link["margin_db"] = rep.margin_db[0]
            link["itm_warnings"] = rep.warnings[0]
            link["hop_up_itm"] = rep.hop_up[0]
            link["chain_up_itm"] = bool(rep.chain_up[0])
        if self.link_mode == "itm":
            m, link["chain_up"] = link["margin_db"], link["chain_up_itm"]
        else:
            m, link["chain_up"] = rules["proxy_margin_db"], rules["chain_up_proxy"]
        link["margin_judged_db"] = m
        margins_obs = np.minimum(np.maximum(m, -MARGIN_CLIP_DB), MARGIN_CLIP_DB) / MARGIN_CLIP_DB  # np.clip, faster
        link["margins_obs"] = margins_obs
        obs = np.empty((n, self._obs_dim), dtype=np.float32)
        if self.obs_version == 2:
            _observe_kernel_v2(p, v, w.v_max, w.stations, w.area_lo, self._extent, heights, self._lookahead.size,
                               margins_obs, link["chain_up"], (self._N - t) / self._N, self._chain_index,
                               min(n / MAX_FLEET, 1.0), NEIGHBOURS, self._obs_low, self._obs_high, obs)
        else:
            _observe_kernel(p, v, w.v_max, w.stations, w.area_lo, self._extent, heights, self._lookahead.size,
                            margins_obs, link["chain_up"], (self._N - t) / self._N, self._chain_index, self._obs_low,
                            self._obs_high, obs)
        return obs, link, rules

    def _commit_link(self, t: int, link: dict[str, Any], rules: dict[str, Any]) -> None:
        self._last_margins_obs = link["margins_obs"]
        self._last_chain = link["chain_up"]
        self._last_clearance = rules["clearance_m"]
        self._margin_hist[t] = link["margin_judged_db"]
        self._chain_hist[t] = link["chain_up"]
        self._clear_hist[t] = rules["clearance_m"]

    _ITM_KEYS = ("chain_up_itm", "hop_up_itm", "loss_db", "l_max_db", "margin_db", "itm_warnings")

    def _infos(self, t, p, v, cmd, projected, link, rules, costs, pens, pen_total, reward, ended_by):
        common = {
            "step": t,
            "positions_m": p.copy(),
            "velocities_mps": v.copy(),
            "commanded_mps": cmd,
            "projected": projected,
            "chain_up": link["chain_up"],
            "chain_up_proxy": rules["chain_up_proxy"],
            "hop_up_proxy": rules["hop_up_proxy"],
            "proxy_norm_m": rules["proxy_norm_m"],
            "r_con_m": rules["r_con_m"],
            "proxy_margin_db": rules["proxy_margin_db"],
            "costs": costs,
            "violations": rules["violations"],
            "clearance_m": rules["clearance_m"],
            "penalties": pens,
            "penalty_total": pen_total,
            "reward": reward,
            "terminated_by": ended_by,
        }
        if self._link is not None:
            for key in self._ITM_KEYS:
                common[key] = link[key]
        infos = {}
        for k, agent in enumerate(self.possible_agents):
            d = dict(common)
            d["agent"] = agent
            d["agent_index"] = k
            infos[agent] = d
        return infos

    def _perturbed_starts(self, radius: float) -> np.ndarray:
        """Starts moved by a seeded uniform offset in a ball of ``radius``; each stays valid (inside
        the area, outside no-fly boxes, ``d_TIN`` above the real terrain, clear of the UAVs placed
        before it), else after 100 tries it keeps its nominal start."""
        w, rng = self._w, self._rng
        out = w.starts.copy()
        r = self._r_con[:, :1].T
        for k in range(self._n):
            for _ in range(100):
                d = rng.normal(size=3)
                d *= radius * rng.random() ** (1.0 / 3.0) / max(float(np.linalg.norm(d)), 1e-300)
                c = w.starts[k] + d
                trial = out.copy()
                trial[k] = c
                ground = w.terrain.height(trial[:, 0], trial[:, 1])
                f = chain_rules(trial[None], ground[None], w, r)["violations"]
                clash = bool(np.any(np.all(np.abs(out[:k] - c) < w.collision_box, axis=-1)))  # UAVs placed so far
                if not (f["area"][0, k] or f["no_fly"][0, k] or f["ground"][0, k] or clash):
                    out[k] = c
                    break
        return out


def parallel_env(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv (paper scenario, ITM on, no rendering by default); kwargs as :class:`RelayEnv`."""
    return RelayEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC version: ``parallel_to_aec(parallel_env(**kwargs))`` (includes ``OrderEnforcingWrapper``)."""
    return parallel_to_aec(parallel_env(**kwargs))


def _versioned(kwargs: dict[str, Any], version: int) -> dict[str, Any]:
    if kwargs.get("obs_version", version) != version:
        raise ValueError(f"this constructor builds obs_version={version}, got obs_version={kwargs['obs_version']}")
    return {**kwargs, "obs_version": version}


def parallel_env_v2(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv with the version-2 observation (fixed size for any fleet; the default)."""
    return RelayEnv(**_versioned(kwargs, 2))


def parallel_env_v1(**kwargs: Any) -> RelayEnv:
    """The ParallelEnv with the version-1 observation (its size depends on ``n_p``; for old models)."""
    return RelayEnv(**_versioned(kwargs, 1))


def env_v2(**kwargs: Any):
    """The AEC version of :func:`parallel_env_v2`."""
    return parallel_to_aec(parallel_env_v2(**kwargs))


def env_v1(**kwargs: Any):
    """The AEC version of :func:`parallel_env_v1`."""
    return parallel_to_aec(parallel_env_v1(**kwargs))
