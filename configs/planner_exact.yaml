# Benchmark-grade settings of the iterative planner: the paper's fixed radius rule (section IV-D,
# r_con = the scenario's milp.r_con_step_m), a tight gap and generous limits. Expect hours on 2
# cores for the paper scenario (N = 50); use configs/planner.yaml for everyday runs.
solver: SCIP
formulation: compact
time_limit_s: 900.0
rel_gap: 0.0001
threads: 1
seed: 0
msg: false
max_iterations: 60
total_time_limit_s: null
rule: fixed
r_con_init_m: null
r_con_step_m: null
min_radius_m: 0.0
radius_margin_m: 0.01
epsilon_chain: scenario
retry_without_chain_bound: true
preprocess_comm: false
preprocess_tin: true
warm_start: true
carry_over_s: 10.0       # carry the previous plan over to the new radii (small MILP, motion binaries fixed); 0 = off
fast_forward: true        # apply the radius rule k times at once when the solves in between cannot change the plan
