"""IMU fusion: the suit's motion, held to the Kinect fits' absolute accuracy.

The FORCE paper's second tracking stage: the suit's motion is smooth but
drifts (position, heading) and carries per-segment calibration errors; the
per-frame fits to the depth are absolute but noisy. The fused body takes
its joint rotations from the suit and solves, over the whole take, for

- a translation correction ``d(t)`` (metres, world) added to the suit's pelvis path,
- a heading correction ``dpsi(t)`` (radians about +y) on top of the fitted heading,
- a constant rotation correction per joint ``c_j`` (axis-angle, in the joint frame),

minimising a robust distance between the fused joints and the fitted joints
plus strong penalties on the second differences of ``d`` and ``dpsi`` (so the
suit's smoothness stays) and a small one on ``c``. L-BFGS (scipy's, on torch's
gradients: :mod:`processing.tracking.lbfgs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.body import BodyModel
from core.config import option
from core.optional import require
from core.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from processing.tracking.imu_body import rot_y
from processing.tracking.lbfgs import minimize

NUM = 22


@dataclass
class FusionConfig:
    """IMU fusion weights."""

    robust_m: float = option(0.05, "scale of the robust joint distance (m)")
    w_translation: float = option(1e4, "smoothness of the translation correction "
                                  "(per (m/frame^2)^2)")
    w_heading: float = option(1e4, "smoothness of the heading correction (per (rad/frame^2)^2)")
    w_joint: float = option(1.0, "size of the per-joint rotation corrections (per rad^2)")
    iterations: int = option(60, "L-BFGS iterations")


@dataclass
class Fused:
    """The fused body of a take (T frames): poses (T, 66) axis-angle, trans (T, 3) metres,
    world; translation_correction_m (T,) |d(t)|; heading_correction_deg (T,);
    joint_correction_deg (22,); fit_distance_m (T,) mean fused-to-fit joint distance."""

    poses: np.ndarray
    trans: np.ndarray
    translation_correction_m: np.ndarray
    heading_correction_deg: np.ndarray
    joint_correction_deg: np.ndarray
    fit_distance_m: np.ndarray


def fuse(model: BodyModel, betas: np.ndarray, heading_rad: float, imu_rot: np.ndarray,
         imu_pelvis: np.ndarray, fit_joints: np.ndarray, fit_weight: np.ndarray,
         cfg: FusionConfig) -> Fused:
    """Fuse a take.

    imu_rot : (T, 22, 3, 3) global joint rotations from the suit, suit world (y up)
    imu_pelvis : (T, 3) metres, suit world, the suit's pelvis position
    fit_joints : (T, 22, 3) metres, calibrated world, the fitted joints
    fit_weight : (T,) how much each frame's fit counts (0: ignore the frame)
    """
    torch = require("torch", "IMU fusion")
    model = model.body_only  # the 22 body joints: the same joints, a shorter chain
    f64 = torch.float64
    t = len(imu_rot)
    parents = model.parents[:NUM]
    ry = rot_y(heading_rad)
    g = torch.tensor(ry @ imu_rot, dtype=f64)
    pelvis = torch.tensor(imu_pelvis @ ry.T, dtype=f64)
    target = torch.tensor(fit_joints, dtype=f64)
    wt = torch.tensor(fit_weight, dtype=f64)
    betas_t = torch.tensor(betas, dtype=f64)[None]
    rest_pelvis = model.shaped(betas_t)[1][0, 0]
    fit_pelvis = torch.tensor(fit_joints[:, 0], dtype=f64)
    d0 = ((fit_pelvis - pelvis) * wt[:, None]).sum(0) / wt.sum().clamp(min=1e-9)
    d = torch.zeros((t, 3), dtype=f64, requires_grad=True)
    dpsi = torch.zeros(t, dtype=f64, requires_grad=True)
    c = torch.zeros((NUM, 3), dtype=f64, requires_grad=True)
    par = torch.as_tensor(parents[1:])

    def pose():
        glob = rot_y(dpsi)[:, None] @ g @ axis_angle_to_matrix(c)[None]
        local = torch.cat([glob[:, :1], glob[:, par].transpose(-1, -2) @ glob[:, 1:]], 1)
        root_pos = pelvis + d0 + d
        return matrix_to_axis_angle(local).reshape(t, -1), root_pos - rest_pelvis

    def joints():
        p, tr = pose()
        return model.kinematics(p, betas_t.expand(t, -1), tr).transforms[:, :NUM, :3, 3]

    s2 = cfg.robust_m ** 2

    def closure():
        e2 = ((joints() - target) ** 2).sum(-1)
        loss = ((e2 / (e2 + s2)).mean(-1) * wt).sum()
        if t >= 3:
            loss = loss + cfg.w_translation * ((d[2:] - 2 * d[1:-1] + d[:-2]) ** 2).sum()
            loss = loss + cfg.w_heading * ((dpsi[2:] - 2 * dpsi[1:-1] + dpsi[:-2]) ** 2).sum()
        return loss + cfg.w_joint * (c ** 2).sum()

    minimize([d, dpsi, c], closure, cfg.iterations)
    with torch.no_grad():
        p, tr = pose()
        j = joints()
        dist = torch.linalg.norm(j - target, dim=-1).mean(-1)
        total = d + d0
    return Fused(p.numpy(), tr.numpy(), torch.linalg.norm(total, dim=-1).numpy(),
                 np.degrees(dpsi.detach().numpy()),
                 np.degrees(np.linalg.norm(c.detach().numpy(), axis=-1)), dist.numpy())
