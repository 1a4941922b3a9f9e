"""glTF export: one binary glTF 2.0 file (``.glb``) per processed sequence, a skinned
and animated body plus the animated object, which opens in any browser viewer, in
Blender and in three.js.

Layout (y up, metres, as the sequence; glTF's own convention)::

    scene "<sequence id>"
      node pelvis ... (one node per body-model joint, the kinematic tree; the rest
                       pose's offsets as translations, animated rotations, and the
                       root's animated translation)
      node "body"     the skinned mesh: the shaped rest skin, 4 influences per
                      vertex, inverse bind matrices at the rest joints
      node "object"   the object mesh (its own frame), animated translation and rotation
    animation "motion": LINEAR samplers at the sequence's frame times

Linear blend skinning of glTF is the body model's without pose blend shapes
(a licensed SMPL-H's corrective shapes are left out, as in the USD export); the
joints' world positions that a glTF reader computes equal the sequence's joints
(the same forward kinematics, within float32). The scene's ``extras`` carry the
labels a viewer may show: fps, per-frame hand contacts, human force (N) and
resistance (N).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_bytes
from core.rotations import axis_angle_to_matrix, matrix_to_quat
from processing.export_usd import INFLUENCES, skeleton_motion
from processing.sequence import Sequence, body_model_for, load_sequence, object_mesh_for

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY, _ELEMENTS = 34962, 34963


class _Buffer:
    """The binary chunk being built, with its buffer views and accessors."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
            bounds: bool = False) -> int:
        """Append ``array`` (rows of one element each) and return its accessor index."""
        dtype = {_FLOAT: "<f4", _USHORT: "<u2", _UINT: "<u4"}[component]
        raw = np.ascontiguousarray(array, dtype=dtype).tobytes()
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.data.extend(raw)
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": component,
               "count": int(array.shape[0]), "type": kind}
        if bounds:
            flat = np.asarray(array, dtype=np.float64).reshape(array.shape[0], -1)
            acc["min"] = flat.min(axis=0).tolist()
            acc["max"] = flat.max(axis=0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _xyzw(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4) quaternions x y z w (glTF's order)."""
    q = matrix_to_quat(rot)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _glb(doc: dict, binary: bytes) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = binary + b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON")
            + js + struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def gltf_bytes(seq: Sequence) -> bytes:
    """The sequence as a binary glTF (see the module text)."""
    model = body_model_for(seq)
    rest_v, rest_j, rot, rel = skeleton_motion(model, seq)
    t_count, jn = rot.shape[:2]
    parents = np.asarray(model.parents)
    trans = np.asarray(seq["trans"], dtype=np.float64)
    buf = _Buffer()
    times = buf.add(np.arange(t_count, dtype=np.float64)[:, None] / seq.fps, "SCALAR",
                    _FLOAT, bounds=True)

    nodes = [{"name": str(model.joint_names[j]), "translation": rel[j].tolist()}
             for j in range(jn)]
    for j in range(1, jn):
        nodes[int(parents[j])].setdefault("children", []).append(j)
    samplers, channels = [], []

    def animate(node: int, path: str, values: np.ndarray, kind: str) -> None:
        samplers.append({"input": times, "output": buf.add(values, kind, _FLOAT),
                         "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    quats = _xyzw(rot)                                                  # (T, J, 4)
    for j in range(jn):
        animate(j, "rotation", quats[:, j], "VEC4")
    animate(0, "translation", rest_j[0] + trans, "VEC3")

    idx, w = model.top_weights(INFLUENCES)
    ibm = np.tile(np.eye(4), (jn, 1, 1))
    ibm[:, :3, 3] = -rest_j                                  # rest joints are unrotated
    body = {"name": "body", "primitives": [{"attributes": {
        "POSITION": buf.add(rest_v, "VEC3", _FLOAT, _ARRAY, bounds=True),
        "JOINTS_0": buf.add(idx, "VEC4", _USHORT, _ARRAY),
        "WEIGHTS_0": buf.add(w, "VEC4", _FLOAT, _ARRAY)},
        "indices": buf.add(model.faces.reshape(-1, 1), "SCALAR", _UINT, _ELEMENTS),
        "material": 0}]}
    obj = object_mesh_for(seq)
    obj_mesh = {"name": str(seq["obj_id"]), "primitives": [{"attributes": {
        "POSITION": buf.add(obj.vertices, "VEC3", _FLOAT, _ARRAY, bounds=True)},
        "indices": buf.add(obj.faces.reshape(-1, 1), "SCALAR", _UINT, _ELEMENTS),
        "material": 1}]}
    skin = {"joints": list(range(jn)), "skeleton": 0, "inverseBindMatrices": buf.add(
        ibm.transpose(0, 2, 1).reshape(jn, 16), "MAT4", _FLOAT)}   # column-major
    body_node = len(nodes)
    nodes.append({"name": "body", "mesh": 0, "skin": 0})
    obj_node = len(nodes)
    nodes.append({"name": "object", "mesh": 1})
    obj_rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], dtype=np.float64))
    animate(obj_node, "translation", np.asarray(seq["obj_trans"], dtype=np.float64), "VEC3")
    animate(obj_node, "rotation", _xyzw(obj_rot), "VEC4")
    contacts = np.asarray(seq["contacts"], bool)
    doc = {
        "asset": {"version": "2.0", "generator": "forcekit export gltf"},
        "scene": 0,
        "scenes": [{"name": seq.name, "nodes": [0, body_node, obj_node], "extras": {
            "forcekit": {"sequence": seq.name, "fps": seq.fps, "body_model": model.id,
                         "frames": t_count,
                         "contacts": contacts.astype(int).tolist(),
                         "human_force_N": np.round(np.asarray(seq["human_force"], float),
                                                   3).tolist(),
                         "resistance_N": np.round(np.asarray(seq["resistance"], float),
                                                  3).tolist()}}}],
        "nodes": nodes,
        "meshes": [body, obj_mesh],
        "skins": [skin],
        "materials": [
            {"name": "skin", "pbrMetallicRoughness": {
                "baseColorFactor": [0.35, 0.75, 1.0, 1.0], "metallicFactor": 0.0}},
            {"name": "object", "pbrMetallicRoughness": {
                "baseColorFactor": [0.95, 0.6, 0.25, 1.0], "metallicFactor": 0.0}}],
        "animations": [{"name": "motion", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": len(buf.data)}],
        "bufferViews": buf.views,
        "accessors": buf.accessors,
    }
    return _glb(doc, bytes(buf.data))


def export_gltf(path: str | Path, out: str | Path) -> Path:
    """Export the processed sequence at ``path`` to ``out`` (.glb), atomically."""
    return atomic_write_bytes(out, gltf_bytes(load_sequence(path)))
