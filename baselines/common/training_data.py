"""What a method trains on: the ground-truth tracks of the training split (and of the
validation split) at the model rate, with the dataset facts the trained method keeps.

Built from a processed dataset (:meth:`TrainingData.from_dataset`) or read from a
training pack (:mod:`baselines.common.pack`), so that training needs neither the
sequence files nor the object meshes: a machine with only numpy and torch (a lent
GPU) can train from a pack.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from baselines.common.data import (
    geometry_for,
    nearest,
    resample_sequence,
    resample_times,
    tracks_from,
)
from baselines.common.features import Tracks
from core.errors import ConfigError, SchemaError


@dataclass
class TrainingData:
    """The training split of a dataset, ready to train on.

    tracks : the split's Tracks at the model rate (phases zero until a phase
    autoencoder fills them); contact_points : per episode (T_b, 2, 3) float, metres,
    object frame, the hands' contact points at the model rate (NaN where a hand does not
    touch); val : the validation split's Tracks, or None; capacity : N, the strongest
    human force per action class (:func:`benchmark.scoring.capacity_from`); data_hash :
    the split's hash (:func:`benchmark.data.split_hash`); data : the dataset folder as
    recorded; body_model : the sequences' body model; sequences, val_sequences : the
    splits' names.
    """

    tracks: Tracks
    contact_points: list[np.ndarray]
    val: Tracks | None
    capacity: dict[str, float]
    data_hash: str
    data: str
    body_model: str
    sequences: list[str] = field(default_factory=list)
    val_sequences: list[str] = field(default_factory=list)

    @classmethod
    def from_dataset(cls, dataset, split: str = "train", val_split: str = "") -> TrainingData:
        """The ``split`` of a :class:`benchmark.data.Dataset` (and ``val_split``, where
        it names a split the dataset has)."""
        from benchmark.data import split_hash
        from benchmark.scoring import capacity_from

        seqs, arrays, tracks = split_tracks(dataset, split)
        points = [nearest(np.asarray(s["contact_points"], np.float64), s.fps,
                          resample_times(s.frames, s.fps)) for s in seqs]
        val, val_names = None, []
        if val_split and has_split(dataset, val_split):
            val, val_names = split_tracks(dataset, val_split)[2], list(dataset.split(val_split))
        return cls(tracks, points, val, capacity_from(dataset, split),
                   split_hash(dataset, split), str(dataset.root), str(seqs[0]["body_model"]),
                   list(dataset.split(split)), val_names)


def has_split(dataset, split: str) -> bool:
    """Whether ``dataset`` has a non-empty ``split``."""
    try:
        return bool(dataset.split(split))
    except SchemaError:  # a dataset without that split
        return False


def split_tracks(dataset, split: str):
    """(sequences, resampled arrays, Tracks) of a split at the model rate."""
    seqs = list(dataset.sequences(split))
    if not seqs:
        raise ConfigError(f"{dataset.root}: split {split!r} has no sequences to train on")
    arrays = [resample_sequence(s) for s in seqs]
    geoms = {}
    for s in seqs:
        obj = str(s["obj_id"])
        if obj not in geoms:
            geoms[obj] = geometry_for(dataset, obj)
    return seqs, arrays, tracks_from(arrays, [geoms[str(s["obj_id"])] for s in seqs])
