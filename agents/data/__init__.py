"""Package data of skyrelay's ``agents``: the default PPO training config (``ppo.yaml``)."""
