"""Denoising diffusion over a window of future frames (InterDiff), with the rollout's
interaction correction."""

from __future__ import annotations

import numpy as np

from baselines.families import Family, register


class DiffusionFamily(Family):
    name = "diffusion"
    description = "diffusion over short future windows with interaction correction (InterDiff)"
    windowed = True
    corrects_interaction = True

    def build(self, spec, n_in, n_out, gate):
        from baselines.networks import WindowDiffusion

        return WindowDiffusion(n_in, n_out, spec.window, spec.diffusion_steps, spec.hidden)

    def clip_length(self, spec) -> int:
        return spec.window

    def loss(self, spec, net, x, y, idx, gen, p, convert):
        import torch

        win = torch.cat([y[idx + k] for k in range(spec.window)], dim=1)
        tt = torch.randint(0, net.steps, (len(idx),), generator=gen).to(x.device)
        noise = torch.randn(win.shape, generator=gen).to(x.device)
        return net.loss(x[idx], win, tt, noise)

    def predict(self, spec, net, xn, rngs):
        import torch

        d = net.window * net.n_out
        noise = np.stack([r.standard_normal(d) for r in rngs]).astype(np.float32)
        yn = net.sample(xn, torch.from_numpy(noise).to(xn.device), spec.sample_steps)
        return yn.reshape(len(xn), net.window, net.n_out)


register(DiffusionFamily())
