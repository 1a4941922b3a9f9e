"""Method families: how a kind of motion network is built, trained and sampled.

A method (:mod:`baselines.methods`) is a :class:`~baselines.methods.MethodSpec` naming
its family; everything else (features, the phase autoencoder, FORCE's contact network
and arm IK, the rollout and the benchmark) is shared. A family is a :class:`Family`
subclass, registered with :func:`register` when its module is imported; every module
of this package is imported on the first lookup, so a new family is one new module
here (or anywhere, registered on import) plus its test:

- :meth:`Family.build`: the network from the method's settings and the feature sizes;
- :meth:`Family.loss`: the training objective on a batch of sample starts;
- :meth:`Family.predict`: normalised outputs from normalised inputs at run time;
- ``clip_length`` (consecutive frames one training sample spans), ``frames_per_sample``
  (training frames it counts against a frame budget), ``windowed`` (``predict``
  returns a window of future outputs, played out over half its length) and
  ``corrects_interaction`` (the rollout pulls the hands to the object, InterDiff's
  interaction correction).

Shipped: ``moe`` (FORCE, NSM), ``cvae`` (SAMP), ``diffusion`` (InterDiff).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any, ClassVar

from core.errors import ConfigError


class Family:
    """The interface of a method family (subclass it and :func:`register` an instance)."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    windowed: ClassVar[bool] = False
    corrects_interaction: ClassVar[bool] = False
    folds_sensor: ClassVar[bool] = False
    """the network is a :class:`~baselines.common.moe.MixtureOfExperts` on the inputs
    as they come, so the rollout may fold the object's sensor into its first layer
    (:mod:`baselines.common.sensor_fold`) and pass ``predict`` that layer's product"""

    def build(self, spec: Any, n_in: int, n_out: int, gate: list[int]) -> Any:
        """The motion network (a ``torch.nn.Module``) for ``n_in`` inputs and ``n_out``
        outputs; ``gate`` are the input indices of the phase (the experts' gating)."""
        raise NotImplementedError

    def clip_length(self, spec: Any) -> int:
        return 1

    def frames_per_sample(self, spec: Any) -> int:
        return 1

    def loss(self, spec: Any, net: Any, x: Any, y: Any, idx: Any, gen: Any, p: float,
             convert: Any) -> Any:
        """Training loss on the samples starting at ``idx`` of normalised x (N, Din),
        y (N, Dout) tensors; ``gen`` a torch generator, ``p`` the scheduled-sampling
        probability, ``convert`` turns normalised outputs into normalised inputs
        (:class:`baselines.common.checkpoint.OutputsToInputs`). Default: MSE."""
        return ((net(x[idx]) - y[idx]) ** 2).mean()

    def predict(self, spec: Any, net: Any, xn: Any, rngs: list, first: Any = None) -> Any:
        """Normalised outputs (B, Dout), or (B, window, Dout) when ``windowed``, for
        normalised inputs ``xn`` (B, Din); ``rngs`` one numpy generator per row, for
        sampling noise; ``first`` (families that ``folds_sensor``) the first layer's
        product, computed by the caller."""
        return net(xn) if first is None else net(xn, first=first)


def fed_back_slices(spec: Any) -> list[tuple[slice, slice]]:
    """(input slice, output slice) pairs that scheduled sampling feeds back: the pose,
    joint rotations and phase, and for methods with a force input the force window's
    current and future samples (offsets 0 to 30), which the next frame's outputs are
    (the rollout writes them there online)."""
    from baselines.common.features import (
        FORCE_CHANNELS,
        FUTURE,
        has_force,
        input_layout,
        output_layout,
    )

    lin, lout = input_layout(spec.physics), output_layout(spec.physics)
    pairs = [(lin[k], lout[k]) for k in ("pose", "rotations", "phase")]
    if has_force(spec.physics):  # the window's last 1 + len(FUTURE) samples: offsets 0..30
        ahead = FORCE_CHANNELS * (1 + len(FUTURE))
        pairs.append((slice(lin["force"].stop - ahead, lin["force"].stop), lout["force"]))
    return pairs


def fed_back(spec: Any, x: Any, nxt: Any, pred: Any, p: float, gen: Any, convert: Any) -> Any:
    """The next inputs of a scheduled-sampling clip: ``x[nxt]`` (B, Din) with, in each
    row and with probability ``p``, the parts of :func:`fed_back_slices` replaced by
    the network's own normalised prediction ``pred`` (B, Dout). Inputs and outputs share
    those parts' definitions (the next frame in its own root frame), so the prediction
    drops in; ``convert`` (:class:`baselines.common.checkpoint.OutputsToInputs`) maps
    output normalisation to input normalisation. Gradients flow through the fed-back
    prediction."""
    import torch

    out = x[nxt].clone()
    use = (torch.rand((len(nxt), 1), generator=gen) < p).float().to(x.device)
    for sl_in, sl_out in fed_back_slices(spec):
        own = convert.convert(pred, sl_in, sl_out)
        out[:, sl_in] = use * own + (1 - use) * out[:, sl_in]
    return out


_FAMILIES: dict[str, Family] = {}
_DISCOVERED = False


def register(family: Family) -> Family:
    """Add ``family`` (an instance); a second family of the same name replaces it."""
    if not family.name:
        raise ConfigError(f"{type(family).__name__}: a family needs a name")
    _FAMILIES[family.name] = family
    return family


def _discover() -> None:
    global _DISCOVERED
    if not _DISCOVERED:
        _DISCOVERED = True
        for info in pkgutil.iter_modules(__path__, __name__ + "."):
            importlib.import_module(info.name)


def families() -> list[Family]:
    _discover()
    return [_FAMILIES[k] for k in sorted(_FAMILIES)]


def family(name: str) -> Family:
    """The registered family ``name``."""
    _discover()
    try:
        return _FAMILIES[name]
    except KeyError:
        raise ConfigError(f"unknown method family {name!r}: one of "
                          f"{', '.join(sorted(_FAMILIES))}") from None
