"""The methods that ship with the benchmark: FORCE (MNet + CNet), its ablations, NSM,
SAMP (and the FORCE paper's NSM+ / SAMP+) and InterDiff — features, networks,
training, checkpoints, autoregressive rollout and the benchmark's controller
interface (see :mod:`baselines.methods`)."""
