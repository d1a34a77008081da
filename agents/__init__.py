"""Learning and benchmarking on the relay environment, in layers (each imports only those below it
and ``envs`` / ``baselines``): :mod:`agents.suites` (the scenario suite of a config) <
:mod:`agents.demos` (expert demonstrations) < :mod:`agents.learn` (training, saved policies) <
:mod:`agents.evaluate` (the held-out benchmark) < :mod:`agents.cli` (the ``skyrelay`` command)."""
