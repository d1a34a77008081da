"""The reference planner's MILP: Grøtli & Johansen, eqs. (2)-(46), in a paper-faithful and a compact
formulation, with the paper's preprocessing (Algorithms 1, 2), valid travel cuts, a constructive
warm start, three solvers through PuLP (and a neighbourhood re-optimisation of a start), and an
independent plan checker.

Typical use::

    from baselines.milp import build_model, SolverOptions, constructive_start, check_solution
    from baselines.milp.solve import solve

    model = build_model(instance, formulation="compact")
    sol = solve(model, SolverOptions(solver="SCIP", time_limit_s=120), warm_start=constructive_start(instance))
    report = check_solution(instance, sol)

Modules: :mod:`.instance` (the data), :mod:`.model` (+ ``model_base``, ``model_dynamics``, ``model_safety``,
``model_connectivity``: the constraint families), :mod:`.preprocess`, :mod:`.travel` (valid cuts), :mod:`.solve`,
:mod:`.constructive`, :mod:`.check`, :mod:`.synthetic` (a stand-in scenario for tests and benchmarks).
"""

from .check import PlanCheck, Violation, check_plan, check_solution
from .constructive import ConstructiveError, constructive_plan, constructive_start
from .instance import InstanceError, MILPInstance
from .model import MILPModel, build_model
from .preprocess import CommFixings, TerrainFixings, preprocess_communication, preprocess_terrain
from .solve import MILPSolution, SolverOptions, available_solvers
from .travel import TravelBounds, chain_travel_bounds

# ``solve`` (the function) is deliberately not re-exported here: it would shadow the submodule
# ``baselines.milp.solve`` (``import baselines.milp.solve as m`` would then give the function).

__all__ = [
    "MILPInstance",
    "InstanceError",
    "MILPModel",
    "build_model",
    "SolverOptions",
    "MILPSolution",
    "available_solvers",
    "constructive_start",
    "constructive_plan",
    "ConstructiveError",
    "check_plan",
    "check_solution",
    "PlanCheck",
    "Violation",
    "preprocess_communication",
    "preprocess_terrain",
    "CommFixings",
    "TerrainFixings",
    "TravelBounds",
    "chain_travel_bounds",
]
