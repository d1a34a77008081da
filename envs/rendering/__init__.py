"""Layer 5 of ``envs``: drawing (the environment's frames, :mod:`.render`; scenario maps,
:mod:`.scenario_map`), kept out of the dynamics."""
