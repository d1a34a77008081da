"""The held-out benchmark (``skyrelay evaluate``).

- :mod:`agents.evaluate.config`: the held-out suite config and the training-seed check.
- :mod:`agents.evaluate.methods`: every method (planner, receding-horizon expert, heuristics,
  random, learned policies) flown on one scenario.
- :mod:`agents.evaluate.report`: rows, aggregates, the table and the figures.
- :mod:`agents.evaluate.stats`: interquartile means and bootstrap intervals.
- :mod:`agents.evaluate.run`: the whole benchmark into one run folder (:func:`~agents.evaluate.run.evaluate`).
"""
