"""A training pack: everything ``forcekit baselines`` trains on, in one compact file.

A lent accelerator receives at most 64 MiB of working tree, and has numpy and torch
but none of the mesh, USD or server libraries; the full release's processed folder is
hundreds of megabytes. A pack holds the train and validation splits as the trainer sees
them (:class:`~baselines.common.training_data.TrainingData` at the model rate), the
shared phase autoencoder, the training settings and the dataset facts a checkpoint
records, so that ``forcekit baselines-train --pack PACK`` trains there what
``forcekit baselines`` would train here, and the checkpoints it writes are reused by a
later ``forcekit baselines`` with the same ``--out`` (which then only rolls out and
scores).

Layout (an NPZ, loaded with ``allow_pickle=False``; F the split's real frames
concatenated over its episodes, B its episodes, G its distinct objects)::

    meta                      uint8 JSON: version, capacity, data_hash, data, body_model,
                              sequences, model_fps, train (the TrainConfig), code_version
    <split>/length            (B,) int32 frames per episode           (split: train, val)
    <split>/pelvis            (F, 3) float32 m, world
    <split>/joints            (F, 21, 3) int16: the other joints relative to the pelvis in
                              JOINT_Q m, delta-coded over each episode's time (mod 2^16)
    <split>/rotations         (F, 22, 3) int16: axis-angle in ROT_Q rad, delta-coded
    <split>/yaw, resistance   (F,) float32 rad, N
    <split>/actions           (F, 5) float32
    <split>/force, obj_trans  (F, 3) float32 N, m, world
    <split>/obj_rot           (F, 6) float32 6D rotation, object to world
    <split>/contacts          (F, 2) uint8
    <split>/goal              (B, 3) float64
    <split>/geometry          (B,) int32 index into the split's objects
    <split>/centres           (G, 512, 3) float32 m, object frame
    <split>/occupancy         (G, 512) uint8
    train/contact_points      (F, 2, 3) float32 m, object frame, NaN where no contact
    pae/<parameter>           the phase autoencoder's state (float32)

Decoded, joints are within JOINT_Q / 2 per coordinate of the dataset's and rotations
within about ROT_Q rad; the rest to float32 precision.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from baselines.common.data import MODEL_FPS, tracks_from
from baselines.common.features import Geometry, Tracks
from baselines.common.train_config import TrainConfig
from baselines.common.training_data import TrainingData
from core.errors import ConfigError, SchemaError

PACK_VERSION = 1
JOINT_Q = 1e-4
"""metres per step of the packed joint offsets (0.1 mm)"""
ROT_Q = 1e-4
"""radians per step of the packed axis-angle rotations"""
_WRAP = 1 << 16


@dataclass
class Pack:
    """A training pack read back: the data, the phase autoencoder's state dict (or
    None), the training settings it was made for, and its meta record."""

    data: TrainingData
    pae_state: dict | None
    train: TrainConfig
    meta: dict


def _delta(q: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Integer steps q (F, ...) into int16 deltas over time, restarting (absolute) at
    each episode's first frame; exact modulo 2^16."""
    d = np.diff(q, axis=0, prepend=np.zeros_like(q[:1]))
    d[starts] = q[starts]
    return ((d + _WRAP // 2) % _WRAP - _WRAP // 2).astype(np.int16)


def _undelta(d: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_delta` (int64 steps)."""
    out = np.empty(d.shape, np.int64)
    s = 0
    for n in length:
        c = np.cumsum(d[s:s + n].astype(np.int64), axis=0)
        out[s:s + n] = (c + _WRAP // 2) % _WRAP - _WRAP // 2
        s += n
    return out


def _quantise(x: np.ndarray, step: float, what: str, names: list[str], length) -> np.ndarray:
    q = np.rint(np.asarray(x, np.float64) / step).astype(np.int64)
    bad = np.abs(q) >= _WRAP // 2
    if bad.any():
        f = int(np.argwhere(bad.reshape(len(q), -1).any(axis=1))[0, 0])
        ep = int(np.searchsorted(np.cumsum(length), f, side="right"))
        raise ConfigError(f"sequence {names[ep] if ep < len(names) else ep}: {what} of "
                          f"{np.abs(x[f]).max():.3f} at a frame is beyond what a pack holds "
                          f"({(_WRAP // 2 - 1) * step:.3f})")
    return q


def _real(a: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Padded (B, T, ...) into the real frames (F, ...) concatenated."""
    return np.concatenate([a[b, :n] for b, n in enumerate(length)])


def encode_tracks(tracks: Tracks, prefix: str, names: list[str]) -> dict[str, np.ndarray]:
    """The arrays of ``tracks`` under ``prefix/`` (the module's layout)."""
    from core.rotations import matrix_to_axis_angle, matrix_to_rot6d, rot6d_to_matrix

    length = np.asarray(tracks.length, np.int64)
    starts = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
    joints = _real(tracks.joints, length)
    rel = joints[:, 1:] - joints[:, :1]
    rot = rot6d_to_matrix(_real(tracks.rotations, length))
    aa = matrix_to_axis_angle(rot)
    geoms, index, keys = [], [], {}
    for g in tracks.geometry:
        k = (np.asarray(g.centres, np.float32).tobytes(),
             np.asarray(g.occupancy, np.uint8).tobytes())
        if k not in keys:
            keys[k] = len(geoms)
            geoms.append(g)
        index.append(keys[k])
    f32 = np.float32
    out = {"length": length.astype(np.int32), "pelvis": joints[:, 0].astype(f32),
           "joints": _delta(_quantise(rel, JOINT_Q, "a joint's distance from the pelvis (m)",
                                      names, length), starts),
           "rotations": _delta(_quantise(aa, ROT_Q, "a rotation angle (rad)", names, length),
                               starts),
           "yaw": _real(tracks.yaw, length).astype(f32),
           "resistance": _real(tracks.resistance, length).astype(f32),
           "actions": _real(tracks.actions, length).astype(f32),
           "force": _real(tracks.force, length).astype(f32),
           "obj_trans": _real(tracks.obj_trans, length).astype(f32),
           "obj_rot": matrix_to_rot6d(_real(tracks.obj_rot, length)).astype(f32),
           "contacts": _real(tracks.contacts, length).astype(np.uint8),
           "goal": np.asarray(tracks.goal, np.float64),
           "geometry": np.asarray(index, np.int32),
           "centres": np.stack([np.asarray(g.centres, f32) for g in geoms]),
           "occupancy": np.stack([np.asarray(g.occupancy, np.uint8) for g in geoms])}
    return {f"{prefix}/{k}": v for k, v in out.items()}


def decode_tracks(z, prefix: str, path) -> Tracks:
    """The Tracks stored under ``prefix/`` of the open NPZ ``z`` (phase zero)."""
    from core.rotations import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix

    a = {k: _get(z, f"{prefix}/{k}", path) for k in (
        "length", "pelvis", "joints", "rotations", "yaw", "resistance", "actions", "force",
        "obj_trans", "obj_rot", "contacts", "goal", "geometry", "centres", "occupancy")}
    length = a["length"].astype(np.int64)
    frames = int(length.sum())
    for k in ("pelvis", "joints", "rotations", "yaw", "resistance", "actions", "force",
              "obj_trans", "obj_rot", "contacts"):
        if len(a[k]) != frames:
            raise SchemaError(path, f"{prefix}/{k}", f"{frames} frames (the sum of "
                              f"{prefix}/length)", f"{len(a[k])}")
    if len(a["goal"]) != len(length) or len(a["geometry"]) != len(length):
        raise SchemaError(path, f"{prefix}/goal", f"{len(length)} episodes",
                          f"goal {len(a['goal'])}, geometry {len(a['geometry'])}")
    if len(length) and (a["geometry"].min() < 0 or a["geometry"].max() >= len(a["centres"])):
        raise SchemaError(path, f"{prefix}/geometry", f"indices below {len(a['centres'])}",
                          f"{a['geometry'].min()}..{a['geometry'].max()}")
    pelvis = a["pelvis"].astype(np.float64)
    rel = _undelta(a["joints"], length) * JOINT_Q
    joints = np.concatenate([pelvis[:, None], pelvis[:, None] + rel], axis=1)
    rot6 = matrix_to_rot6d(axis_angle_to_matrix(_undelta(a["rotations"], length) * ROT_Q))
    obj_rot = rot6d_to_matrix(a["obj_rot"].astype(np.float64))
    geoms = [Geometry(c.astype(np.float64), o.astype(np.float32))
             for c, o in zip(a["centres"], a["occupancy"], strict=True)]
    arrays, s = [], 0
    for b, n in enumerate(length):
        sl = slice(s, s + n)
        arrays.append({"joints": joints[sl], "rotations": rot6[sl],
                       "yaw": a["yaw"][sl].astype(np.float64),
                       "actions": a["actions"][sl].astype(np.float64),
                       "human_force": a["force"][sl].astype(np.float64),
                       "contacts": a["contacts"][sl].astype(np.float64),
                       "resistance": a["resistance"][sl].astype(np.float64),
                       "obj_trans": a["obj_trans"][sl].astype(np.float64),
                       "obj_rot": obj_rot[sl], "goal": a["goal"][b]})
        s += n
    return tracks_from(arrays, [geoms[i] for i in a["geometry"]])


def _get(z, key: str, path) -> np.ndarray:
    if key not in z.files:
        raise SchemaError(path, key, "an array of a forcekit training pack", "missing")
    return z[key]


def write_pack(data: TrainingData, path, train: TrainConfig, pae_state: dict | None = None
               ) -> Path:
    """Write ``data`` (with the phase autoencoder's ``pae_state`` dict of tensors, where
    given, and the settings ``train`` it was made for) as a pack at ``path``,
    atomically."""
    from core.atomic_io import atomic_save_npz
    from core.provenance import code_version

    arrays = encode_tracks(data.tracks, "train", data.sequences)
    arrays["train/contact_points"] = np.concatenate(
        [p[:n] for p, n in zip(data.contact_points, data.tracks.length, strict=True)]
    ).astype(np.float32)
    if data.val is not None:
        arrays.update(encode_tracks(data.val, "val", data.val_sequences))
    for k, v in (pae_state or {}).items():
        arrays[f"pae/{k}"] = v.detach().cpu().numpy().astype(np.float32)
    meta = {"version": PACK_VERSION, "capacity": data.capacity, "data_hash": data.data_hash,
            "data": data.data, "body_model": data.body_model, "sequences": data.sequences,
            "val_sequences": data.val_sequences, "model_fps": MODEL_FPS,
            "train": asdict(train), "code_version": code_version(),
            "pae": pae_state is not None}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    return atomic_save_npz(path, arrays)


def read_meta(path) -> dict:
    """The meta record of the pack at ``path`` (checked: a pack of this version)."""
    with _open(path) as z:
        return _meta(z, path)


def _open(path):
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no training pack there (forcekit baselines-pack writes one)")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise SchemaError(path, None, "a training pack (NPZ)", f"unreadable: {err}") from err


def _meta(z, path) -> dict:
    raw = _get(z, "meta", path)
    try:
        meta = json.loads(raw.astype(np.uint8).tobytes().decode())
    except (ValueError, UnicodeDecodeError) as err:
        raise SchemaError(path, "meta", "UTF-8 JSON", f"unreadable: {err}") from err
    if not isinstance(meta, dict) or meta.get("version") != PACK_VERSION:
        raise SchemaError(path, "meta.version", f"{PACK_VERSION}",
                          f"{meta.get('version') if isinstance(meta, dict) else meta!r}")
    if meta.get("model_fps") != MODEL_FPS:
        raise SchemaError(path, "meta.model_fps", f"{MODEL_FPS} (this code's model rate)",
                          f"{meta.get('model_fps')}")
    for k in ("capacity", "data_hash", "data", "body_model", "sequences", "train"):
        if k not in meta:
            raise SchemaError(path, f"meta.{k}", "present", "missing")
    return meta


def read_pack(path) -> Pack:
    """Read the pack at ``path``; a file that is not one (or another version's) is a
    :class:`~core.errors.SchemaError` naming the file and the key."""
    import torch

    path = Path(path)
    with _open(path) as z:
        meta = _meta(z, path)
        tracks = decode_tracks(z, "train", path)
        pts = _get(z, "train/contact_points", path).astype(np.float64)
        if pts.shape != (int(tracks.length.sum()), 2, 3):
            raise SchemaError(path, "train/contact_points",
                              f"({int(tracks.length.sum())}, 2, 3)", f"{pts.shape}")
        ends = np.cumsum(tracks.length)
        points = np.split(pts, ends[:-1])
        val = decode_tracks(z, "val", path) if "val/length" in z.files else None
        pae = {k[4:]: torch.from_numpy(np.array(z[k])) for k in z.files
               if k.startswith("pae/")} or None
    names = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(meta["train"]) - names)
    if unknown:
        raise SchemaError(path, "meta.train", "TrainConfig settings", f"unknown {unknown}")
    data = TrainingData(tracks, points, val, {k: float(v) for k, v in meta["capacity"].items()},
                        meta["data_hash"], meta["data"], meta["body_model"],
                        list(meta["sequences"]), list(meta.get("val_sequences", [])))
    return Pack(data, pae, TrainConfig(**meta["train"]), meta)
