"""A toy baseline, one module registered on import: a new family (a linear map from
the state to the next state) and a method using it. The registry test expects it in
``forcekit train --help`` and trains, rolls out and scores it with no other file
touched."""

from __future__ import annotations

from baselines.families import Family, register
from baselines.methods import MethodSpec, register_method


class LinearFamily(Family):
    name = "toy-linear"
    description = "one linear layer from the state to the next frame (a toy)"

    def build(self, spec, n_in, n_out, gate):
        import torch

        return torch.nn.Linear(n_in, n_out)


register(LinearFamily())
TOY = register_method(MethodSpec("toy", "toy-linear", description="toy: a linear "
                                 "next-frame regressor", paper="forcekit tests",
                                 url="https://example.org/toy"))
