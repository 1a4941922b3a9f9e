"""Mixture of experts gated by the phase (FORCE's MNet, NSM): an MSE regression, one
step ahead from the data's own state, or (``MethodSpec.scheduled``) over clips of
``scheduled_clip`` frames through the network's own predictions, with scheduled
sampling as SAMP's."""

from __future__ import annotations

from baselines.families import Family, fed_back, register


class MixtureFamily(Family):
    name = "moe"
    description = "mixture of experts gated by the phase, trained by MSE (FORCE, NSM)"
    folds_sensor = True

    def build(self, spec, n_in, n_out, gate):
        from baselines.common.moe import MixtureOfExperts

        return MixtureOfExperts(n_in, n_out, gate, spec.experts, spec.hidden, spec.gate_hidden)

    def clip_length(self, spec) -> int:
        return spec.scheduled_clip if spec.scheduled else 1

    def frames_per_sample(self, spec) -> int:
        return self.clip_length(spec)

    def loss(self, spec, net, x, y, idx, gen, p, convert):
        """MSE of the next frame's outputs; with ``spec.scheduled``, averaged over a clip
        whose next input is, with probability ``p``, the network's own prediction
        (:func:`baselines.families.fed_back`)."""
        clip = self.clip_length(spec)
        cur = x[idx]
        if spec.history_noise > 0:
            import torch

            cur = cur.clone()
            cols = history_columns(spec)
            noise = torch.randn((len(idx), len(cols)), generator=gen, device="cpu")
            cur[:, cols] += spec.history_noise * noise.to(cur.device)
        loss = 0.0
        for k in range(clip):
            pred = net(cur)
            loss = loss + ((pred - y[idx + k]) ** 2).mean()
            if k == clip - 1:
                break
            cur = fed_back(spec, x, idx + k + 1, pred, p, gen, convert)
        return loss / clip


def history_columns(spec) -> list[int]:
    """The input columns of the motion's own history: pose (joints and velocities) and
    rotations."""
    from baselines.common.features import input_layout

    lin = input_layout(spec.physics)
    return [c for part in ("pose", "rotations") for c in range(lin[part].start, lin[part].stop)]


register(MixtureFamily())
