"""Layer 3 of ``envs``: the validated scenario model (:mod:`.model`) and the sampler of varied
scenarios (:mod:`.sampler`)."""
