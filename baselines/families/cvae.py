"""Conditional VAE over a mixture of experts with scheduled sampling (SAMP)."""

from __future__ import annotations

import numpy as np

from baselines.families import Family, fed_back, register


class CvaeFamily(Family):
    name = "cvae"
    description = "conditional VAE over a mixture of experts, scheduled sampling (SAMP)"

    def build(self, spec, n_in, n_out, gate):
        from baselines.networks import MotionCVAE

        return MotionCVAE(n_in, n_out, gate, spec.experts, spec.hidden, spec.latent)

    def clip_length(self, spec) -> int:
        return spec.scheduled_clip

    def frames_per_sample(self, spec) -> int:
        return spec.scheduled_clip

    def loss(self, spec, net, x, y, idx, gen, p, convert):
        """SAMP's scheduled sampling over a clip: with probability ``p`` the next input's
        pose, rotations and phase are the network's own prediction instead of the ground
        truth (:func:`baselines.families.fed_back`)."""
        import torch

        from baselines.networks import kl_normal

        clip = self.clip_length(spec)
        cur = x[idx]
        loss = 0.0
        for k in range(clip):
            noise = torch.randn((len(idx), net.latent), generator=gen).to(x.device)
            pred, mu, logvar = net(cur, y[idx + k], noise)
            loss = loss + ((pred - y[idx + k]) ** 2).mean() + 0.1 * kl_normal(mu, logvar)
            if k == clip - 1:
                break
            cur = fed_back(spec, x, idx + k + 1, pred, p, gen, convert)
        return loss / clip

    def predict(self, spec, net, xn, rngs):
        import torch

        z = np.stack([r.standard_normal(net.latent) for r in rngs]).astype(np.float32)
        return net.decode(xn, torch.from_numpy(z).to(xn.device))


register(CvaeFamily())
