"""Settings of the iterative planner (:mod:`baselines.planner`): :class:`PlannerSettings`, validated
from YAML, every field not given taken from the shipped defaults (``baselines/data/planner.yaml``,
package data; ``configs/planner.yaml`` is a link to it), and the planner's error classes.

``plan(scenario)`` from Python and ``skyrelay plan`` resolve the same settings through
:func:`load_planner_settings` (tests/test_shipped_defaults.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

from pydantic import Field, model_validator

from envs.core.fileio import read_package_yaml, read_yaml, validate_spec, with_defaults
from envs.core.spec import SpecModel

from baselines.anchors import AnchorSettings
from baselines.link_floors import LinkFloorSettings

if TYPE_CHECKING:  # pragma: no cover
    from envs.scenario.model import Scenario

__all__ = [
    "PlannerError",
    "PlannerConfigError",
    "PlannerDefaultsError",
    "AdaptiveSettings",
    "SolveLimits",
    "OPTIONAL_OPTIONS",
    "neutral_overrides",
    "PlannerSettings",
    "DEFAULTS_PACKAGE",
    "DEFAULTS_FILE",
    "load_planner_settings",
    "shipped_defaults",
    "settings_from_dict",
]

class PlannerError(RuntimeError):
    """Base class of the planner's errors."""


class PlannerConfigError(ValueError):
    """Invalid planner settings; the message names the field and the reason."""


class PlannerDefaultsError(PlannerError):
    """The shipped default settings are missing or broken (an install problem, not a user's
    settings: the settings' validation does not catch it)."""


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


DEFAULTS_PACKAGE = "baselines.data"
DEFAULTS_FILE = "planner.yaml"
"""The planner's default settings ship as package data: ``baselines/data/planner.yaml`` (also
``configs/planner.yaml``, a link to it). Every field of :class:`PlannerSettings` not given takes its
value from that file, so ``plan(scenario)`` behaves exactly as ``skyrelay plan``."""


def shipped_defaults() -> dict[str, Any]:
    """The shipped default settings, read from the package data (a fresh dict on each call).

    Raises:
        PlannerDefaultsError: the file is missing from the installed package, unreadable, or not a
            mapping of settings.
    """
    data = read_package_yaml(DEFAULTS_PACKAGE, DEFAULTS_FILE, what="planner default settings", error=PlannerDefaultsError)
    if not isinstance(data, dict):
        raise PlannerDefaultsError(f"{DEFAULTS_PACKAGE}/{DEFAULTS_FILE}: expected a mapping of settings, got {type(data).__name__}")
    return data


def _with_shipped_block(block: str, data: Any) -> Any:
    """``data`` (a settings block) with the fields it leaves out taken from the shipped defaults'
    ``block:`` (data that is not a mapping is left for the validation to refuse)."""
    if not isinstance(data, dict):
        return data
    base = shipped_defaults().get(block)
    return with_defaults(base, data) if isinstance(base, dict) else data


class AdaptiveSettings(SpecModel):
    """Parameters of the ``adaptive`` radius rule (see the module docstring); fields not given
    take the shipped defaults (``adaptive:`` of :func:`shipped_defaults`).

    Attributes:
        margin_db: aim this far below the budget (dB) when converting the excess loss to a distance.
        loss_slope_db_per_decade: how fast the loss is assumed to fall with distance: 20 is free
            space (the largest shrink; diffraction over terrain falls faster, i.e. needs less).
        max_shrink_fraction: never shrink below ``(1 - f) d`` in one update.
        min_step_m: the fixed part of the cut (every failing radius drops at least this); None: ``r_con``.
        neighbour_steps: known-good distances of this hop at steps ``i +- k`` count too.
    """

    margin_db: float = Field(ge=0.0, le=20.0)
    loss_slope_db_per_decade: float = Field(ge=10.0, le=80.0)
    max_shrink_fraction: float = Field(gt=0.0, lt=1.0)
    min_step_m: float | None = Field(gt=0.0)
    neighbour_steps: int = Field(ge=0, le=20)

    @model_validator(mode="before")
    @classmethod
    def _fill_defaults(cls, data: Any) -> Any:
        return _with_shipped_block("adaptive", data)


class SolveLimits(SpecModel):
    """Solves that stop when they stall, while the loop is far from convergence (ours). A solve is
    *far* when it is its run's first or follows an ITM check that refuted more than
    ``near_failing_hops`` claimed hops: it stops once it has gone ``stall_s`` seconds without a new
    incumbent (SCIP; :attr:`~baselines.milp.solve.SolverOptions.stall_s`), within
    ``time_limit_s``, and its carry-over gets at most ``carry_over_far_s``. While ITM still
    refutes many claims the next radii change the plan anyway, and a solver that has stopped
    improving on its warm start rarely returns a better plan by running on; a solve that keeps
    improving runs to its time limit. Near convergence a solve stops after ``near_stall_s``
    without a new incumbent (None: runs to ``time_limit_s``), and its carry-over, the search that
    improves the plan there, stops after ``near_carry_over_nodes`` branch-and-bound nodes (1: HiGHS's
    root node, its cuts and heuristics run to their end) with ``near_carry_over_max_s`` as a safety
    limit: a fixed amount of work, so the converged plan does not depend on what else runs on the
    machine (a wall-clock limit there returned J -1672.8 instead of -1761.3 on the paper scenario
    with one other busy process on the 2 cores). Fields not given take the shipped defaults
    (``solve_limits:`` of :func:`shipped_defaults`).

    Attributes:
        enabled: off (False): every solve gets ``time_limit_s`` and ``carry_over_s``, no stall stop.
        stall_s: a far solve stops after this many seconds without a new incumbent.
        carry_over_far_s: the limit of a far solve's carry-over (s); never more than ``carry_over_s``.
        near_failing_hops: at most this many refuted claimed hops make the next solve a near one.
        near_stall_s: a near solve stops after this many seconds without a new incumbent (None: no
            stall stop near convergence).
        near_carry_over_nodes: a near solve's carry-over stops after this many nodes (None: at
            ``carry_over_s``, a wall-clock limit, as far solves' do).
        near_carry_over_max_s: with ``near_carry_over_nodes``, the carry-over's time limit (s).
        near_carry_over_passes: a near solve's carry-over is run again from its own plan (its motion
            binaries read anew from the trajectory, so the neighbourhood moves with it) until J
            improves by less than 0.01 %, at most this many times in all (1: once).
        near_carry_over_sub_mips: a near solve's carry-over runs HiGHS's RINS and RENS heuristics
            (sub-MIPs around the LP solution). Off: the same plans on the paper scenario and the
            planner suite's cases measured, with a third less time in HiGHS on the paper scenario
            (bench/results/planner_speed_sub_mips.md); on the small test instance of
            tests/test_milp_solve.py they find a better plan.
    """

    enabled: bool
    stall_s: float = Field(gt=0.0)
    carry_over_far_s: float = Field(ge=0.0)
    near_failing_hops: int = Field(ge=0)
    near_stall_s: float | None = Field(gt=0.0)
    near_carry_over_nodes: int | None = Field(ge=1)
    near_carry_over_max_s: float = Field(gt=0.0)
    near_carry_over_passes: int = Field(ge=1, le=100)
    near_carry_over_sub_mips: bool

    @model_validator(mode="before")
    @classmethod
    def _fill_defaults(cls, data: Any) -> Any:
        return _with_shipped_block("solve_limits", data)


class Limits(NamedTuple):
    """The limits of one solve (:meth:`PlannerSettings.limits`)."""

    time_limit_s: float
    """The MILP solve's time limit (s)."""
    carry_over_s: float
    """The carry-over's time limit (s; 0: no carry-over)."""
    stall_s: float | None
    """The solve stops after this many seconds without a new incumbent (None: no stall stop)."""
    carry_over_nodes: int | None = None
    """The carry-over stops after this many branch-and-bound nodes (None: no node limit)."""
    carry_over_passes: int = 1
    """The carry-over runs at most this many times, each from the plan of the one before."""
    carry_over_sub_mips: bool = True
    """The carry-over runs HiGHS's RINS and RENS sub-MIP heuristics."""


OPTIONAL_OPTIONS: tuple[str, ...] = ("solve_limits",)
"""Options whose ``enabled: false`` leaves the plan as if the planner had no such option:
:meth:`PlannerSettings.identity` leaves them out then."""


def neutral_overrides(overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` of planner settings without the entries that turn an
    :data:`OPTIONAL_OPTIONS` option off (``{enabled: false}``): a config that says so describes
    the same planner, with the same digest, as one written without the option."""
    return {k: v for k, v in overrides.items()
            if not (k in OPTIONAL_OPTIONS and isinstance(v, dict) and v.get("enabled") is False)}


class PlannerSettings(SpecModel):
    """Settings of the iterative planner. Every field not given takes the shipped default
    (:func:`shipped_defaults`, ``baselines/data/planner.yaml``), which says why each value is so.

    Attributes:
        solver: MILP solver (SCIP is far ahead at finding plans here, see the MILP notes).
        formulation: ``compact`` (same optimum, fewer binaries) or ``paper``.
        time_limit_s: wall-clock limit of each MILP solve.
        rel_gap: relative gap at which a solve may stop (reported as optimal).
        threads: solver threads (PuLP's SCIP interface is single-threaded).
        seed: solver random seed.
        msg: show the solver log.
        max_iterations: cap on MILP solves.
        total_time_limit_s: stop before starting a solve once this much wall time has passed
            (None: no budget).
        rule: radius update rule, ``fixed`` (paper IV-D) or ``adaptive``.
        r_con_init_m: initial radius; None: the scenario's ``milp.r_con_init_m``.
        free_space_radii: when :func:`plan` is given no radii, raise each directed hop's initial
            radius to its link's free-space reach (:func:`free_space_reach_m` of the smaller budget
            of its two directions) where that is longer: a radius below it would exclude
            placements at which ITM may well close the link.
        r_con_step_m: the fixed rule's ``r_con``; None: the scenario's ``milp.r_con_step_m``.
        min_radius_m: stop ("radius exhausted") when an update takes some ``R_pqi`` to or below it.
        radius_margin_m: the solver gets ``R - radius_margin_m`` (see the module docstring).
        epsilon_chain: the bound (46) from the second iteration on: an integer, None (off), or
            ``"scenario"`` (the scenario's ``milp.epsilon_chain``, itself None = off by default).
        retry_without_chain_bound: on an infeasible / empty solve under (46), retry once without it.
        preprocess_comm, preprocess_tin: Algorithms 1 and 2.
        warm_start: start each solve from the previous plan (the first from the constructive plan).
        fast_forward: apply the radius rule ``k`` times at once when the ``k - 1`` solves in between
            could not change the plan (:func:`fast_forward_steps`); the record says ``k``.
        no_chain_check: before the first solve of a whole mission, check whether a chain can close
            at all (free-space bound, ITM at candidate placements, the straight-line heuristic);
            where none does, plan without a chain in one solve (termination ``no_chain``).
        carry_over_s: time limit (s) of the neighbourhood solve that carries the previous plan over
            to the new radii (its motion binaries fixed, the chain re-decided; see the module
            docstring); 0 turns it off. Counted in the iteration's build time.
        reuse_model: build the MILP once per run and change only what Algorithm 3 changes between
            solves (the radii ``R_pqi`` and bound (46): :meth:`~baselines.milp.model.MILPModel.set_radii`,
            :meth:`~baselines.milp.model.MILPModel.set_chain_bound`); False builds it anew for every solve.
        adaptive: parameters of the adaptive rule.
        link_floors: the link-floor rule (:mod:`baselines.link_floors`): a claimed hop that ITM
            refutes because the terrain blocks it raises its UAVs' altitude floors at that step
            instead of shrinking its radius. ``compact`` only.
        anchors: anchored claims (:mod:`baselines.anchors`): the MILP may also claim the chain with
            every UAV in a box about the straight-line relay heuristic's ITM-verified relay
            positions, and the first solve may start from the heuristic's flight. ``compact`` only.
        solve_limits: per-solve limits that follow the loop (:class:`SolveLimits`).
    """

    solver: Literal["SCIP", "HIGHS", "CBC"]
    formulation: Literal["compact", "paper"]
    time_limit_s: float = Field(gt=0.0)
    rel_gap: float = Field(ge=0.0, le=1.0)
    threads: int = Field(ge=1, le=256)
    seed: int | None
    msg: bool
    max_iterations: int = Field(ge=1, le=10000)
    total_time_limit_s: float | None = Field(gt=0.0)
    rule: Literal["fixed", "adaptive"]
    r_con_init_m: float | None = Field(gt=0.0)
    free_space_radii: bool
    r_con_step_m: float | None = Field(gt=0.0)
    min_radius_m: float = Field(ge=0.0)
    radius_margin_m: float = Field(ge=0.0, le=10.0)
    epsilon_chain: int | None | Literal["scenario"]
    retry_without_chain_bound: bool
    preprocess_comm: bool
    preprocess_tin: bool
    warm_start: bool
    fast_forward: bool
    no_chain_check: bool
    carry_over_s: float = Field(ge=0.0)
    reuse_model: bool
    adaptive: AdaptiveSettings
    link_floors: LinkFloorSettings
    anchors: AnchorSettings
    solve_limits: SolveLimits

    @model_validator(mode="before")
    @classmethod
    def _fill_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        return with_defaults(shipped_defaults(), data)

    @model_validator(mode="before")
    @classmethod
    def _strict_types(cls, data: Any) -> Any:
        """:class:`~envs.core.spec.SpecModel`'s strict check, except for ``epsilon_chain: scenario``:
        the one string a number field takes (any other string or a boolean there is an error)."""
        strict = SpecModel._strict_types.__func__  # type: ignore[attr-defined]
        if isinstance(data, dict) and data.get("epsilon_chain") == "scenario":
            strict(cls, {k: v for k, v in data.items() if k != "epsilon_chain"})
            return data
        return strict(cls, data)

    @model_validator(mode="after")
    def _check(self) -> "PlannerSettings":
        if isinstance(self.epsilon_chain, int) and not isinstance(self.epsilon_chain, bool) and self.epsilon_chain < 0:
            raise ValueError(f"epsilon_chain must be a non-negative integer, None or 'scenario', got {self.epsilon_chain}")
        if self.link_floors.enabled and self.formulation != "compact":
            raise ValueError("link_floors.enabled needs formulation 'compact' (set link_floors: {enabled: false} for 'paper')")
        if self.anchors.enabled and self.formulation != "compact":
            raise ValueError("anchors.enabled needs formulation 'compact' (set anchors: {enabled: false} for 'paper')")
        return self

    def limits(self, first: bool, last_failing_chain: int | None) -> Limits:
        """The limits of a solve that is ``first`` of its run, or follows an ITM check that refuted
        ``last_failing_chain`` claimed hops (:class:`SolveLimits`)."""
        sl = self.solve_limits
        far = first or last_failing_chain is None or last_failing_chain > sl.near_failing_hops
        if not sl.enabled:
            return Limits(self.time_limit_s, self.carry_over_s, None)
        if not far:
            passes, sub_mips = sl.near_carry_over_passes, sl.near_carry_over_sub_mips
            if sl.near_carry_over_nodes is not None and self.carry_over_s > 0:
                return Limits(self.time_limit_s, sl.near_carry_over_max_s, sl.near_stall_s, sl.near_carry_over_nodes,
                              passes, sub_mips)
            return Limits(self.time_limit_s, self.carry_over_s, sl.near_stall_s, None, passes, sub_mips)
        return Limits(self.time_limit_s, min(sl.carry_over_far_s, self.carry_over_s), sl.stall_s)

    def identity(self) -> dict[str, Any]:
        """The settings that decide a plan, JSON-ready: :meth:`model_dump` without the
        :data:`OPTIONAL_OPTIONS` that are off, so that turning one off gives the digest of a
        planner without it (caches and dataset digests key on this)."""
        d = self.model_dump(mode="json")
        for k in OPTIONAL_OPTIONS:
            if isinstance(d.get(k), dict) and d[k].get("enabled") is False:
                d.pop(k)
        return d

    def with_overrides(self, **changes: Any) -> "PlannerSettings":
        """A validated copy with some fields changed (None values are ignored)."""
        data = self.model_dump()
        for k, v in changes.items():
            if v is None:
                continue
            if k not in data:
                raise PlannerConfigError(f"unknown planner setting {k!r}")
            data[k] = v
        return settings_from_dict(data)

    def resolved(self, scenario: "Scenario") -> dict[str, Any]:
        """The values in force for a scenario (scenario defaults filled in)."""
        d = self.model_dump()
        m = scenario.milp
        d["r_con_init_m"] = float(self.r_con_init_m if self.r_con_init_m is not None else m.r_con_init_m)
        d["r_con_step_m"] = float(self.r_con_step_m if self.r_con_step_m is not None else m.r_con_step_m)
        d["epsilon_chain"] = m.epsilon_chain if self.epsilon_chain == "scenario" else self.epsilon_chain
        return d


def settings_from_dict(data: Any, *, source: str = "planner settings") -> PlannerSettings:
    """Validate plain data into :class:`PlannerSettings` (fields not given: the shipped defaults;
    errors name every bad field)."""
    return validate_spec(PlannerSettings, {} if data is None else data, title=f"{source}: invalid planner settings",
                         error=PlannerConfigError, root="(settings)")


def load_planner_settings(path: str | Path | None = None) -> PlannerSettings:
    """Load planner settings from YAML; None: the shipped defaults (what ``PlannerSettings()`` is).

    The file holds the settings at top level or under a ``planner:`` key; settings it leaves out
    take the shipped defaults.

    Raises:
        PlannerConfigError: unreadable or malformed YAML, unknown keys, values out of range.
        PlannerDefaultsError: the shipped defaults are missing from the installed package.
    """
    if path is None:
        return settings_from_dict({}, source=f"{DEFAULTS_PACKAGE}/{DEFAULTS_FILE}")
    p = Path(path)
    data = read_yaml(p, what="planner settings", error=PlannerConfigError)
    if isinstance(data, dict) and set(data) == {"planner"}:
        data = data["planner"]
    return settings_from_dict(data, source=str(p))
