"""Package data of skyrelay's ``baselines``: the planner's default settings (``planner.yaml``)."""
