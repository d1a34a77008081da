"""Expert demonstrations (``skyrelay demos``, ``docs/dataset.md``).

- :mod:`agents.demos.config`: the demonstrations config (:class:`~agents.demos.config.DemosConfig`;
  its scenarios are an :mod:`agents.suites` suite).
- :mod:`agents.demos.generate`: record one episode per scenario (the expert's plan replayed in the
  environment), in worker processes, resumably (:func:`~agents.demos.generate.generate`).
- :mod:`agents.demos.ray_backend`: the same tasks on a Ray cluster.
- :mod:`agents.demos.format`: the dataset folder (header, shards, the append-only manifest).
- :mod:`agents.demos.data`: reading a dataset as transitions (:class:`~agents.demos.data.DemoDataset`).
- :mod:`agents.demos.minari_export`: the single-agent view as a Minari dataset.
"""
