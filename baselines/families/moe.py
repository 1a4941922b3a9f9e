"""Mixture of experts gated by the phase (FORCE's MNet, NSM): a plain MSE regression."""

from __future__ import annotations

from baselines.families import Family, register


class MixtureFamily(Family):
    name = "moe"
    description = "mixture of experts gated by the phase, trained by MSE (FORCE, NSM)"

    def build(self, spec, n_in, n_out, gate):
        from baselines.common.moe import MixtureOfExperts

        return MixtureOfExperts(n_in, n_out, gate, spec.experts, spec.hidden, spec.gate_hidden)


register(MixtureFamily())
