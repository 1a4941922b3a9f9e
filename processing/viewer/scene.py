"""What the viewer shows, as arrays: a processed sequence (or a submission beside its
ground truth) posed for every frame, ready to stream to a browser.

Everything is in the dataset's world frame (metres, y up, floor y = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.body import BodyModel
from core.rotations import axis_angle_to_matrix, matrix_to_quat
from processing.objects import ObjectMesh
from processing.sequence import Sequence, body_model_for, object_mesh_for

WRISTS = (20, 21)
INFLUENCES = 4


@dataclass
class Body:
    """A skinned body: rest mesh (V, 3) m and faces (F, 3); ``weights`` (V, J) skinning
    weights (4 influences, renormalised); ``rest_joints`` (J, 3) m; per frame the
    joints' world orientation ``wxyz`` (T, J, 4) and position ``joints`` (T, J, 3) m."""

    rest: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    rest_joints: np.ndarray
    wxyz: np.ndarray
    joints: np.ndarray


@dataclass
class Scene:
    """One sequence to play. ``obj_wxyz`` (T, 4), ``obj_trans`` (T, 3) m: the object's
    pose; ``contacts`` (T, 2) bool (left, right hand); ``human_force`` (T, 3) N;
    ``resistance`` (T,) N; ``com`` (T, 3) m or None; ``info``: what the side panel
    lists. A comparison adds ``reference`` (the ground truth's body), ``pred_joints``
    (T, 22, 3) m and ``joint_error`` (T, 22) m, and ``metrics``. A captured take adds
    ``cameras``, ``clouds`` (T arrays (N_t, 3) m, the fused depth), ``quality`` (name
    -> (T,) per-frame figures) and ``body_visible`` / ``object_visible`` (T,) bool
    (frames with a fit); it is not ``labelled`` (no contacts or forces yet)."""

    name: str
    fps: float
    frames: int
    body: Body | None
    object_mesh: ObjectMesh | None
    obj_wxyz: np.ndarray
    obj_trans: np.ndarray
    contacts: np.ndarray
    human_force: np.ndarray
    resistance: np.ndarray
    com: np.ndarray | None
    info: dict = field(default_factory=dict)
    reference: Body | None = None
    pred_joints: np.ndarray | None = None
    joint_error: np.ndarray | None = None
    metrics: dict = field(default_factory=dict)
    cameras: list[Camera] = field(default_factory=list)
    clouds: list[np.ndarray] | None = None
    quality: dict[str, np.ndarray] = field(default_factory=dict)
    body_visible: np.ndarray | None = None
    object_visible: np.ndarray | None = None
    labelled: bool = True


@dataclass
class Camera:
    """A rig camera: its serial, pose (``wxyz`` (4,), ``position`` (3,) m, world from
    camera, OpenCV axes: x right, y down, z forward) and vertical field of view (rad)
    and aspect (width / height) of its colour image."""

    name: str
    wxyz: np.ndarray
    position: np.ndarray
    fov: float
    aspect: float


def pose_body(model: BodyModel, poses: np.ndarray, betas: np.ndarray | None,
              trans: np.ndarray) -> Body:
    """Pose ``model`` on every frame: poses (T, P) axis-angle rad, betas (S,) or None,
    trans (T, 3) m, world."""
    poses = np.asarray(poses, dtype=np.float64)
    betas = None if betas is None or not np.size(betas) else np.asarray(betas, np.float64)
    rest_v, rest_j = model.shaped(betas[None] if betas is not None else np.zeros((1, 0)))
    kin = model.kinematics(poses, betas, np.asarray(trans, dtype=np.float64))
    idx, w = model.top_weights(INFLUENCES)
    weights = np.zeros((model.num_vertices, model.num_joints), np.float32)
    np.put_along_axis(weights, idx, w.astype(np.float32), axis=1)
    g = np.asarray(kin.transforms)
    return Body(rest_v[0].astype(np.float32), np.asarray(model.faces, np.int32), weights,
                rest_j[0].astype(np.float32), matrix_to_quat(g[..., :3, :3]).astype(np.float32),
                g[..., :3, 3].astype(np.float32))


def sequence_scene(seq: Sequence) -> Scene:
    """A processed sequence as a :class:`Scene`."""
    betas = np.asarray(seq["betas"], dtype=np.float64)
    body = pose_body(body_model_for(seq), seq["poses"], betas, seq["trans"])
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], dtype=np.float64))
    com = np.asarray(seq.data["extra/com"], np.float64) if "extra/com" in seq.data else None
    return Scene(
        name=seq.name, fps=float(seq.fps), frames=int(seq.frames), body=body,
        object_mesh=object_mesh_for(seq), obj_wxyz=matrix_to_quat(rot).astype(np.float32),
        obj_trans=np.asarray(seq["obj_trans"], np.float32),
        contacts=np.asarray(seq["contacts"], bool),
        human_force=np.asarray(seq["human_force"], np.float32),
        resistance=np.asarray(seq["resistance"], np.float32), com=com,
        info={"sequence": seq.name, "object": str(seq["obj_id"]),
              "outcome": str(seq["outcome"]), "hands": str(seq["hand_mode"]),
              "added mass": f"{float(seq['added_mass_kg']):g} kg",
              "frames": f"{int(seq.frames)} at {float(seq.fps):g} fps"})


def comparison_scene(seq: Sequence, pred_joints: np.ndarray, pred_poses: np.ndarray | None,
                     pred_trans: np.ndarray | None, metrics: dict | None = None) -> Scene:
    """A submission's motion beside its ground truth ``seq``: pred_joints (T, 22, 3) m
    (the best sample's), and its body when ``pred_poses`` (T, P) rad and
    ``pred_trans`` (T, 3) m are given; the ground truth's body becomes the reference."""
    scene = sequence_scene(seq)
    gt = np.asarray(seq["joints"], np.float64)
    pred = np.asarray(pred_joints, np.float64)
    scene.reference = scene.body
    scene.body = None
    if pred_poses is not None and pred_trans is not None:
        scene.body = pose_body(body_model_for(seq), pred_poses, None, pred_trans)
    scene.pred_joints = pred.astype(np.float32)
    scene.joint_error = np.linalg.norm(pred - gt, axis=-1).astype(np.float32)
    scene.metrics = dict(metrics or {})
    scene.info["MPJPE"] = f"{100 * scene.joint_error.mean():.1f} cm"
    return scene
