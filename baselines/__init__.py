"""The four methods of the FORCE comparison (FORCE, NSM, SAMP, InterDiff):
features, training, prediction (the baselines issue builds them)."""
