"""A trained method (networks, normalisation statistics, what it was trained on)
and its checkpoint file.

A checkpoint is a ``torch.save`` archive of tensors, numbers and JSON strings
only, read back with ``weights_only=True`` (no pickled code runs). It records
the method's settings, the training settings, the training data's hash and the
code version.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from baselines.common.features import input_layout, output_layout
from baselines.common.phase import PeriodicAutoencoder
from baselines.families import family
from baselines.methods import MethodSpec
from baselines.networks import ContactVAE
from core.atomic_io import atomic_path
from core.errors import ConfigError, SchemaError

FORMAT = "forcekit.baseline/4"
"""4: each force sample has a fourth channel, its horizontal part's length
(``features.force_features``); 3: a method given the resistance and the force (FORCE)
has its force in units of the episode's resistance (``features.force_unit``); 2: joint
rotations in the features, ``rest_rotations``, constant output dimensions"""


@dataclass
class Stats:
    """Per-dimension mean and standard deviation (float32 numpy).

    A dimension that does not vary in the data (std < ``MIN_STD``, e.g. the pelvis'
    x/z in its own root frame) is normalised with a unit divisor, but it is
    *constant*: ``denorm`` returns its mean whatever the network outputs there, so
    a network's stray output on it cannot come back in metres.
    """

    mean: np.ndarray
    std: np.ndarray

    MIN_STD = 1e-4

    @classmethod
    def of(cls, values: np.ndarray) -> Stats:
        std = values.std(axis=0)
        return cls(values.mean(axis=0).astype(np.float32),
                   np.where(std < cls.MIN_STD, 0.0, std).astype(np.float32))

    @property
    def divisor(self) -> np.ndarray:
        """The std with constant dimensions' zeros replaced by 1 (for ``norm``)."""
        return np.where(self.std > 0, self.std, 1.0).astype(np.float32)

    @property
    def constant(self) -> np.ndarray:
        """(D,) bool: dimensions that did not vary in the data."""
        return self.std <= 0

    def norm(self, v):
        if isinstance(v, torch.Tensor):
            return (v - torch.from_numpy(self.mean).to(v.device)) / torch.from_numpy(
                self.divisor).to(v.device)
        return (v - self.mean) / self.divisor

    def denorm(self, v):
        """Back to data units; constant dimensions come back as their mean."""
        if isinstance(v, torch.Tensor):
            return v * torch.from_numpy(self.std).to(v.device) + torch.from_numpy(
                self.mean).to(v.device)
        return v * self.std + self.mean


class OutputsToInputs:
    """Turns normalised outputs' slices into normalised inputs' (SAMP's scheduled
    sampling feeds its own predictions back)."""

    def __init__(self, xs: Stats, ys: Stats):
        self.xs, self.ys = xs, ys

    def convert(self, pred: torch.Tensor, sl_in: slice, sl_out: slice) -> torch.Tensor:
        dev = pred.device
        raw = pred[:, sl_out] * torch.from_numpy(self.ys.std[sl_out]).to(dev) + \
            torch.from_numpy(self.ys.mean[sl_out]).to(dev)
        return (raw - torch.from_numpy(self.xs.mean[sl_in]).to(dev)) / torch.from_numpy(
            self.xs.divisor[sl_in]).to(dev)


def gate_columns(spec: MethodSpec) -> list[int]:
    """The input columns the mixture's gating network sees (``spec.gate_inputs``)."""
    lin = input_layout(spec.physics)
    cols = []
    for part in (p.strip() for p in spec.gate_inputs.split(",") if p.strip()):
        if part not in lin:
            raise ConfigError(f"method {spec.name!r}: gate_inputs names {part!r}, which is not "
                              f"one of its inputs ({', '.join(n for n, _ in lin.parts)})")
        cols += list(range(lin[part].start, lin[part].stop))
    if not cols:
        raise ConfigError(f"method {spec.name!r}: gate_inputs names no input")
    return cols


def build_motion_net(spec: MethodSpec) -> torch.nn.Module:
    """The method's motion network, built by its family for the feature layout of its
    physics inputs."""
    lin, lout = input_layout(spec.physics), output_layout(spec.physics)
    gate = gate_columns(spec)
    return family(spec.family).build(spec, lin.size, lout.size, gate)


@dataclass
class Bundle:
    """A trained method, ready to run."""

    spec: MethodSpec
    net: torch.nn.Module
    pae: PeriodicAutoencoder
    x_stats: Stats
    y_stats: Stats
    rest_pose: np.ndarray
    """(22, 3) metres, root frame: the mean first-frame pose of the training data"""
    capacity: dict[str, float]
    """largest human force (N) per action class in the training data"""
    rest_rotations: np.ndarray | None = None
    """(22, 6) the mean first-frame joint rotations (pelvis in the root frame)"""
    cnet: ContactVAE | None = None
    cnet_stats: dict[str, Stats] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    """training settings, data hash, code version, loss history"""

    def eval(self) -> Bundle:
        for m in (self.net, self.pae, self.cnet):
            if m is not None:
                m.eval()
        return self


def _stats_tensors(prefix: str, s: Stats) -> dict[str, torch.Tensor]:
    return {f"{prefix}.mean": torch.from_numpy(s.mean), f"{prefix}.std": torch.from_numpy(s.std)}


def save(bundle: Bundle, path: str | Path) -> Path:
    """Write ``bundle`` to ``path`` atomically."""
    tensors = {**_stats_tensors("x", bundle.x_stats), **_stats_tensors("y", bundle.y_stats),
               "rest_pose": torch.from_numpy(np.asarray(bundle.rest_pose, np.float32)),
               "rest_rotations": torch.from_numpy(np.asarray(bundle.rest_rotations,
                                                             np.float32))}
    for k, s in bundle.cnet_stats.items():
        tensors.update(_stats_tensors(f"cnet.{k}", s))
    doc = {"format": FORMAT, "method": bundle.spec.name, "spec": json.dumps(asdict(bundle.spec)),
           "capacity": json.dumps(bundle.capacity), "info": json.dumps(bundle.info),
           "net": bundle.net.state_dict(), "pae": bundle.pae.state_dict(),
           "cnet": {} if bundle.cnet is None else bundle.cnet.state_dict(),
           "cnet_stats": json.dumps(sorted(bundle.cnet_stats)), "tensors": tensors}
    with atomic_path(path) as tmp:
        torch.save(doc, tmp)
    return Path(path)


def load(path: str | Path, expect_method: str | None = None) -> Bundle:
    """Read a checkpoint (no code runs: ``weights_only``); ``expect_method`` checks the
    method it was trained for."""
    path = Path(path)
    if not path.is_file():
        raise SchemaError(path, None, "a baseline checkpoint", "no such file")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (any unreadable archive)
        raise SchemaError(path, None, "a torch checkpoint of tensors", f"unreadable: {exc}"
                          ) from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SchemaError(path, "format", FORMAT, repr(doc.get("format") if isinstance(
            doc, dict) else type(doc).__name__))
    if expect_method is not None and doc["method"] != expect_method:
        raise SchemaError(path, "method", f"a checkpoint of {expect_method!r}",
                          f"one of {doc['method']!r}")
    spec = MethodSpec(**json.loads(doc["spec"]))
    info = json.loads(doc["info"])
    net = build_motion_net(spec)
    pae = PeriodicAutoencoder()
    for key, module in (("net", net), ("pae", pae)):
        try:
            module.load_state_dict(doc[key])
        except RuntimeError as exc:  # written by a code version with other feature sizes
            raise SchemaError(path, key, "weights of this code version's network layout "
                              "(retrain the method)", f"a checkpoint of "
                              f"{info.get('code_version', 'another version')}: "
                              f"{str(exc).splitlines()[-1].strip()}") from None
    t = doc["tensors"]

    def stats(prefix):
        return Stats(t[f"{prefix}.mean"].numpy(), t[f"{prefix}.std"].numpy())

    cnet = None
    cnet_stats = {}
    if doc["cnet"]:
        cnet = ContactVAE()
        cnet.load_state_dict(doc["cnet"])
        cnet_stats = {k: stats(f"cnet.{k}") for k in json.loads(doc["cnet_stats"])}
    return Bundle(spec, net, pae, stats("x"), stats("y"), t["rest_pose"].numpy().astype(
        np.float64), json.loads(doc["capacity"]), t["rest_rotations"].numpy().astype(
        np.float64), cnet, cnet_stats, info).eval()
