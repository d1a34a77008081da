"""Layer 4 of ``envs``: what the mission is judged by: the cost terms (:mod:`.cost`), trajectories
(:mod:`.trajectory`), the per-step rules (:mod:`.rules`) and the one evaluator (:mod:`.evaluate`)."""
