"""A periodic autoencoder (DeepPhase, Starke et al. 2022) that learns the phase
channels the motion networks are gated on.

Input: a window of 61 frames (``t-30 .. t+30`` at the model rate) of the 22
joints' velocities in the root frame of frame ``t`` (m/s). The encoder's
convolutions give 4 latent curves; each is fitted by a sinusoid through its FFT
(frequency = power-weighted mean, amplitude from the power, offset = the mean)
and a learned phase shift; the decoder reconstructs the input from those
sinusoids. The phase feature of frame ``t`` is ``(A sin 2 pi phi, A cos 2 pi phi)``
per channel, (8,).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

CHANNELS = 4
WINDOW = 61
J3 = 66


class PeriodicAutoencoder(nn.Module):
    def __init__(self, n_in: int = J3, channels: int = CHANNELS, window: int = WINDOW,
                 hidden: int = 32, fps: float = 30.0):
        super().__init__()
        self.window, self.channels = window, channels
        k = 25
        self.encoder = nn.Sequential(nn.Conv1d(n_in, hidden, k, padding=k // 2), nn.ELU(),
                                     nn.Conv1d(hidden, channels, k, padding=k // 2))
        self.shift = nn.ModuleList(nn.Linear(window, 2) for _ in range(channels))
        self.decoder = nn.Sequential(nn.Conv1d(channels, hidden, k, padding=k // 2), nn.ELU(),
                                     nn.Conv1d(hidden, n_in, k, padding=k // 2))
        duration = window / fps
        self.register_buffer("freqs", torch.fft.rfftfreq(window, d=1.0 / fps)[1:])
        self.register_buffer("times", torch.linspace(-duration / 2, duration / 2, window))

    def parameters_of(self, x: torch.Tensor):
        """x : (B, 66, 61) -> latent curves and (phase, frequency, amplitude, offset),
        each (B, C)."""
        lat = self.encoder(x)
        spec = torch.fft.rfft(lat, dim=2)
        power = spec.real[..., 1:] ** 2 + spec.imag[..., 1:] ** 2
        freq = (power * self.freqs).sum(-1) / power.sum(-1).clamp_min(1e-9)
        amp = 2 * torch.sqrt(power.sum(-1)) / self.window
        offset = spec.real[..., 0] / self.window
        sxy = torch.stack([self.shift[c](lat[:, c]) for c in range(self.channels)], dim=1)
        phase = torch.atan2(sxy[..., 1], sxy[..., 0]) / (2 * np.pi)
        return lat, phase, freq, amp, offset

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, phase, freq, amp, offset = self.parameters_of(x)
        curves = amp[..., None] * torch.sin(2 * np.pi * (freq[..., None] * self.times
                                                         - phase[..., None])) + offset[..., None]
        return self.decoder(curves)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """x : (B, 66, 61)  ->  (B, 8) phase features."""
        _, phase, _, amp, _ = self.parameters_of(x)
        ang = 2 * np.pi * phase
        return torch.stack([amp * torch.sin(ang), amp * torch.cos(ang)], -1).reshape(len(x), -1)


def windows_for(joints: np.ndarray, origin: np.ndarray, yaw: np.ndarray, fps: float,
                frames: np.ndarray | None = None) -> np.ndarray:
    """PAE input windows of one sequence.

    joints (T, 22, 3) world metres; origin (T, 3), yaw (T,) its root frames;
    frames : the centre frames (default all)  ->  (N, 66, 61) float32, joint
    velocities (m/s) in the centre frame's root frame, edges repeated.
    """
    from baselines.common.frames import yaw_matrix

    t_all = len(joints)
    frames = np.arange(t_all) if frames is None else np.asarray(frames)
    vel = np.diff(joints, axis=0, prepend=joints[:1]) * fps  # (T, 22, 3) world
    idx = np.clip(frames[:, None] + np.arange(-(WINDOW // 2), WINDOW // 2 + 1), 0, t_all - 1)
    r = yaw_matrix(yaw[frames])  # (N, 3, 3)
    w = np.einsum("nji,ntkj->ntki", r, vel[idx])  # (N, 61, 22, 3)
    return np.ascontiguousarray(w.reshape(len(frames), WINDOW, -1).transpose(0, 2, 1),
                                dtype=np.float32)
