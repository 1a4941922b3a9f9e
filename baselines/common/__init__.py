"""Parts the baselines share: features, phase, mixture of experts, training, rollout."""
