"""The baselines' networks: the motion mixture of experts (FORCE's MNet, NSM), the
conditional VAE over a mixture of experts (SAMP), the window diffusion model
(InterDiff) and FORCE's contact network (CNet).

All take and return normalised feature vectors (:mod:`baselines.common.features`,
statistics in :mod:`baselines.common.normalise`); shapes are (B, D) float32.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from baselines.common.moe import MixtureOfExperts


def mlp(sizes: list[int]) -> nn.Sequential:
    """Fully connected layers with ELU between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


def kl_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), mean over the batch."""
    return (-0.5 * (1 + logvar - mu ** 2 - logvar.exp()).sum(-1)).mean()


class MotionCVAE(nn.Module):
    """SAMP's motion network: an encoder of (state, next state) to a latent z and a
    mixture-of-experts decoder of (state, z) whose gating sees the phase and z."""

    def __init__(self, n_in: int, n_out: int, gate_index: list[int], experts: int = 6,
                 hidden: int = 512, latent: int = 32, enc_hidden: int = 256):
        super().__init__()
        self.latent = latent
        self.encoder = mlp([n_in + n_out, enc_hidden, enc_hidden, 2 * latent])
        self.decoder = MixtureOfExperts(n_in + latent, n_out, gate_index, experts, hidden,
                                        extra_gate=latent)

    def forward(self, x: torch.Tensor, y: torch.Tensor, noise: torch.Tensor):
        mu, logvar = self.encoder(torch.cat([x, y], 1)).chunk(2, dim=1)
        z = mu + noise * torch.exp(0.5 * logvar)
        return self.decode(x, z), mu, logvar

    def decode(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat([x, z], 1), gate_extra=z)


def _timestep_embedding(t: torch.Tensor, dim: int = 64) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32,
                                                        device=t.device) / half)
    a = t.float()[:, None] * freqs[None]
    return torch.cat([torch.sin(a), torch.cos(a)], dim=1)


class WindowDiffusion(nn.Module):
    """InterDiff's motion model, sized for a CPU: a denoising diffusion model over a
    window of ``window`` future output vectors conditioned on the current input,
    predicting the clean window (x0) from a noisy one; cosine noise schedule of
    ``steps`` steps, deterministic DDIM sampling in ``sample_steps``."""

    def __init__(self, n_in: int, n_out: int, window: int = 8, steps: int = 50,
                 hidden: int = 512, cond: int = 256):
        super().__init__()
        self.window, self.n_out, self.steps = window, n_out, steps
        self.cond = mlp([n_in, 512, cond])
        self.time = nn.Linear(64, cond)
        self.net = mlp([window * n_out + cond, hidden, hidden, hidden, window * n_out])
        s = 0.008
        x = torch.linspace(0, steps, steps + 1)
        ac = torch.cos(((x / steps) + s) / (1 + s) * math.pi / 2) ** 2
        ac = (ac / ac[0]).clamp(1e-5, 1.0)
        self.register_buffer("alpha_bar", ac[1:].float())

    def denoise(self, x: torch.Tensor, noisy: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        h = self.cond(x) + self.time(_timestep_embedding(t))
        return self.net(torch.cat([noisy, h], 1))

    def loss(self, x: torch.Tensor, window: torch.Tensor, t: torch.Tensor,
             noise: torch.Tensor) -> torch.Tensor:
        """window : (B, window * n_out) clean targets; t : (B,) steps; noise like window."""
        ab = self.alpha_bar[t][:, None]
        noisy = ab.sqrt() * window + (1 - ab).sqrt() * noise
        return ((self.denoise(x, noisy, t) - window) ** 2).mean()

    @torch.no_grad()
    def sample(self, x: torch.Tensor, noise: torch.Tensor, sample_steps: int = 10
               ) -> torch.Tensor:
        """x : (B, n_in); noise : (B, window * n_out) the starting sample -> clean window."""
        ts = torch.linspace(self.steps - 1, 0, sample_steps).round().long()
        cur = noise
        for i, t in enumerate(ts):
            tt = torch.full((len(x),), int(t), dtype=torch.long, device=x.device)
            x0 = self.denoise(x, cur, tt)
            ab = self.alpha_bar[int(t)]
            if i == len(ts) - 1:
                cur = x0
                break
            eps = (cur - ab.sqrt() * x0) / (1 - ab).sqrt()
            ab_next = self.alpha_bar[int(ts[i + 1])]
            cur = ab_next.sqrt() * x0 + (1 - ab_next).sqrt() * eps
        return cur


class ContactVAE(nn.Module):
    """FORCE's CNet: a conditional VAE over the two hand contact points (object frame).

    Condition: the object's geometry (voxel occupancy in the object frame, 512) through
    512-512-64, and resistance, joints in the object frame and target action
    (1 + 66 + 5) through a separate 512-512-64 branch; latent size 6.
    """

    def __init__(self, n_geometry: int = 512, n_state: int = 72, latent: int = 6,
                 hidden: int = 512, feature: int = 64):
        super().__init__()
        self.latent = latent
        self.geometry = mlp([n_geometry, hidden, hidden, feature])
        self.state = mlp([n_state, hidden, hidden, feature])
        self.encoder = mlp([2 * feature + 6, 256, 2 * latent])
        self.decoder = mlp([2 * feature + latent, 256, 256, 6])

    def condition(self, geometry: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return torch.cat([nn.functional.elu(self.geometry(geometry)),
                          nn.functional.elu(self.state(state))], 1)

    def forward(self, geometry, state, points, noise):
        c = self.condition(geometry, state)
        mu, logvar = self.encoder(torch.cat([c, points], 1)).chunk(2, dim=1)
        z = mu + noise * torch.exp(0.5 * logvar)
        return self.decoder(torch.cat([c, z], 1)), mu, logvar

    @torch.no_grad()
    def sample(self, geometry, state, z) -> torch.Tensor:
        """-> (B, 6): left then right contact point, metres, object frame."""
        return self.decoder(torch.cat([self.condition(geometry, state), z], 1))
