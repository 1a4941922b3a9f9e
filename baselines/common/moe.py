"""Mixture-of-experts layers whose weights are the gating-weighted blend of the
experts' weights (mode-adaptive networks, as in NSM and FORCE).

For one layer with experts ``(W_k, b_k)`` and gating weights ``g`` the blended layer
is ``W = sum_k g_k W_k``, ``b = sum_k g_k b_k``, then ``y = x W + b``. Because the
layer is linear before its activation, ``x W = sum_k g_k (x W_k)``: the layer
computes the experts' outputs with one matrix product over the stacked weights
(``(in, K * out)``, contiguous) and blends those, which equals blending the weights
(:meth:`ExpertLinear.blended_weights` builds them explicitly; the tests compare)
without materialising a ``(B, in, out)`` tensor per batch.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class ExpertLinear(nn.Module):
    """K experts of an ``n_in -> n_out`` linear layer.

    weight : (n_in, K, n_out) float32; bias : (K, n_out)
    """

    def __init__(self, experts: int, n_in: int, n_out: int):
        super().__init__()
        self.experts, self.n_in, self.n_out = experts, n_in, n_out
        bound = math.sqrt(6.0 / (n_in + n_out))
        self.weight = nn.Parameter(torch.empty(n_in, experts, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(experts, n_out))

    def forward(self, x: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """x : (B, n_in); gate : (B, K) blending weights  ->  (B, n_out)."""
        return self.blend(self.product(x), gate)

    @property
    def stacked(self) -> torch.Tensor:
        """The experts' weights side by side: (n_in, K * n_out), a view."""
        return self.weight.reshape(self.n_in, -1)

    def product(self, x: torch.Tensor) -> torch.Tensor:
        """Every expert's product at once: x (B, n_in) -> (B, K * n_out)."""
        return x @ self.stacked

    def blend(self, product: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """The experts' products (B, K * n_out) blended by ``gate`` (B, K), with the
        blended bias -> (B, n_out)."""
        y = product.reshape(len(product), self.experts, self.n_out)
        return torch.einsum("bk,bko->bo", gate, y) + gate @ self.bias

    def blended_weights(self, gate: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The blended layer per sample: ((B, n_in, n_out), (B, n_out))."""
        return torch.einsum("bk,iko->bio", gate, self.weight), gate @ self.bias

    def forward_blended(self, x: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """The same value as :meth:`forward`, by blending the weights first (the
        textbook form; the benchmark times both)."""
        w, b = self.blended_weights(gate)
        return torch.einsum("bi,bio->bo", x, w) + b


class Gating(nn.Module):
    """Gating network: 3 fully connected layers (ELU) ending in a softmax over K."""

    def __init__(self, n_in: int, experts: int, hidden: int = 128):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(n_in, hidden), nn.ELU(), nn.Linear(hidden, hidden),
                                 nn.ELU(), nn.Linear(hidden, experts))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.net(x), dim=-1)


class MixtureOfExperts(nn.Module):
    """Gated experts of ``layers`` blended linear layers (ELU between them).

    gate_index : input columns the gating network sees (e.g. the phase)
    """

    def __init__(self, n_in: int, n_out: int, gate_index: list[int], experts: int = 8,
                 hidden: int = 512, gate_hidden: int = 128, layers: int = 3,
                 extra_gate: int = 0):
        super().__init__()
        self.register_buffer("gate_index", torch.as_tensor(gate_index, dtype=torch.long))
        self.gating = Gating(len(gate_index) + extra_gate, experts, gate_hidden)
        sizes = [n_in] + [hidden] * (layers - 1) + [n_out]
        self.layers = nn.ModuleList(ExpertLinear(experts, a, b)
                                    for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        self.blend_weights = False

    def gate(self, x: torch.Tensor, gate_extra: torch.Tensor | None = None) -> torch.Tensor:
        g_in = x[:, self.gate_index]
        if gate_extra is not None:
            g_in = torch.cat([g_in, gate_extra], dim=1)
        return self.gating(g_in)

    def forward(self, x: torch.Tensor, gate_extra: torch.Tensor | None = None,
                first: torch.Tensor | None = None) -> torch.Tensor:
        """x : (B, n_in) -> (B, n_out). ``first`` (B, K * hidden), where given, is the
        first layer's product ``layers[0].product(x)`` computed by the caller (the
        rollout folds the object's sensor into it, :mod:`baselines.common.sensor_fold`);
        the gate still reads ``x``."""
        g = self.gate(x, gate_extra)
        h = x
        for i, layer in enumerate(self.layers):
            if i == 0 and first is not None:
                h = layer.blend(first, g)
            else:
                h = layer.forward_blended(h, g) if self.blend_weights else layer(h, g)
            if i < len(self.layers) - 1:
                h = nn.functional.elu(h)
        return h
