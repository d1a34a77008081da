# Default settings of the iterative MILP + ITM planner (Algorithm 3), `skyrelay plan`.
#
# Chosen so that `skyrelay plan configs/paper.yaml --out runs/paper` finishes in a few minutes on
# 2 cores (see README / bench/bench_planner.py): each MILP solve stops at a time limit
# or a relative gap, whichever comes first, and the output states both and the gap reached.
# For benchmark-grade (near-exact) settings use configs/planner_exact.yaml.
solver: SCIP            # far ahead of CBC and HiGHS at finding plans for this MILP
formulation: compact    # same optimum as the paper's, fewer binaries and rows
time_limit_s: 30.0      # per MILP solve (wall clock)
rel_gap: 0.01           # a solve may stop at 1 % relative gap
threads: 1              # PuLP's SCIP interface is single-threaded
seed: 0
msg: false
max_iterations: 12
total_time_limit_s: 300.0   # no new solve starts after 5 minutes
rule: fixed             # the paper's IV-D rule (with fast_forward below); "adaptive" (see baselines/planner/radius_rules.py)
                        # gave worse plans on the paper scenario in the benchmark runs (bench/results/planner.md,
                        # README); solves that stop at their time limit make results vary from run to run
r_con_init_m: null      # null: the scenario's milp.r_con_init_m (4500 m for the paper)
free_space_radii: true  # raise a hop's initial radius to its link's free-space reach where that is longer (not for
                        # the paper: its links reach 4.1 and 2.9 km)
r_con_step_m: null      # null: the scenario's milp.r_con_step_m (r_con = 100 m, section V-C)
min_radius_m: 0.0       # the paper stops when some R_pqi reaches 0
radius_margin_m: 0.01   # the solver gets R - 1 cm: its feasibility tolerance is relative (1e-6 x R)
epsilon_chain: scenario # bound (46): the scenario's milp.epsilon_chain (null = off for the paper)
retry_without_chain_bound: true
preprocess_comm: false  # Algorithm 1: no gain in the paper (Table II)
preprocess_tin: true    # Algorithm 2: the paper's Table III gain
warm_start: true        # each solve starts from the previous plan, the first from the constructive plan
carry_over_s: 10.0       # carry the previous plan over to the new radii (small MILP, motion binaries fixed); 0 = off
reuse_model: true         # one MILP per run: only the radii and bound (46) change between solves (set_radii)
no_chain_check: true      # a scenario where no chain closes anywhere (free space, ITM at candidate placements,
                          # the straight-line heuristic) is planned without one in a single solve
fast_forward: true        # apply the radius rule k times at once when the solves in between cannot change the plan
link_floors:              # (ours) a claim ITM refutes because the terrain blocks the hop raises the UAVs' altitude
  enabled: true           # floor at that step instead of shrinking the radius (baselines/link_floors.py)
  excess_db: 6.0          # obstructed: ITM loss above free space over the hop's 3-D length by more than this
  fraction: 0.5           # one update raises a floor by half the gap from the planned altitude to the cap
  min_raise_m: 25.0
  neighbour_steps: 2      # the same floor at 2 steps either side
  ceiling_margin_m: 2.0   # cap: the area's ceiling less this
anchors:                  # (ours) the chain may also be claimed with every UAV in a box about the straight-line relay
  enabled: true           # heuristic's ITM-verified relay positions (baselines/anchors.py); ITM still checks every claim
  pad_m: 5.0              # margin around the heuristic's verified positions (its last verified steps) ...
  max_extent_m: 400.0     # ... as many as keep every UAV's box within 400 m horizontally
  max_z_extent_m: 60.0    # ... and 60 m vertically
  warm_start: true        # the heuristic's flight is a warm-start candidate of the first solve
adaptive:
  margin_db: 0.1
  loss_slope_db_per_decade: 20.0
  max_shrink_fraction: 0.1     # at most 10 % below the planned hop length per update (0.3 overshoots)
  min_step_m: null      # null: r_con
  neighbour_steps: 3
solve_limits:             # (ours) solves stop when they stall (baselines/planner/settings.py, SolveLimits)
  enabled: true           # false: every solve gets time_limit_s and carry_over_s, as in the paper's loop
  stall_s: 3.0            # a far solve (the run's first, or while ITM refutes many claims) stops after 3 s without a new incumbent
  carry_over_far_s: 2.0   # ... and its carry-over gets at most 2 s
  near_failing_hops: 10   # near convergence: the last ITM check refuted at most this many claimed hops ...
  near_stall_s: 5.0       # ... there a solve stops after 5 s without a new incumbent
                          # (bench/results/planner_speed.md: SCIP returned the warm start unchanged in every solve
                          # measured; the carry-over, a HiGHS MILP, is what improves the plan near convergence)
  near_carry_over_nodes: 1  # ... and its carry-over runs HiGHS's root node to its end (a fixed amount of work:
                          # the same plan whatever else runs on the machine); null: it stops at carry_over_s
  near_carry_over_max_s: 120.0  # ... within this safety limit (s)
  near_carry_over_passes: 4   # ... and runs again from its own plan while J improves, at most 4 times in all
  near_carry_over_sub_mips: false  # ... without HiGHS's RINS and RENS sub-MIPs: the same plans on the cases measured,
                          # a third less time in HiGHS on the paper scenario (bench/results/planner_speed_sub_mips.md)
