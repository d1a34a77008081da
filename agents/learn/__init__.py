"""Learned relay policies (``skyrelay train``).

- :mod:`agents.learn.config`: the train config (:class:`~agents.learn.config.LearnConfig`).
- :mod:`agents.learn.runner`: the run, stage by stage (:func:`~agents.learn.runner.train`).
- :mod:`agents.learn.stages`: the run folder and its checkpoints, the demonstrations, BC and DAgger stages.
- :mod:`agents.learn.rl`: the PPO stage (from scratch or from BC, with its anchor to the demonstrations).
- :mod:`agents.learn.final_evaluation`: the evaluation at the end of a run and its learning curve.
- :mod:`agents.learn.bc`, :mod:`agents.learn.dagger`: behaviour cloning and DAgger rounds.
- :mod:`agents.learn.ppo`: PPO hyperparameters, the model builder, the episode log.
- :mod:`agents.learn.vec_env`: the shared-parameter SB3 vec env (one slot per UAV).
- :mod:`agents.learn.policy_io`: saved policies (``policy.zip`` + ``policy.json``) and
  :class:`~agents.learn.policy_io.PolicyAgent`, the adapter every evaluation flies.
"""
