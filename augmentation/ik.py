"""Full-body inverse kinematics that brings the hands onto contact targets.

For every frame at once (batched Gauss-Newton in torch), the local rotations of the arm chains
(collar, shoulder, elbow, wrist) and, where a target is out of the arms'
reach, the three spine joints are solved so that a chosen point of each hand
(rigid in the wrist's frame) meets its target. The pelvis (global orientation
and translation), the legs, the neck and head and the fingers keep their
source rotations, so the pelvis and leg joints do not move at all. Terms:

- position: squared distance of each targeted hand point to its target, in
  units of 1 cm;
- closeness: squared change of every solved rotation from the source pose;
- temporal smoothness: squared distance of that change to its own temporal
  smoothing (a Gaussian over consecutive solved frames, refreshed every
  iteration), so corrections cannot jitter from frame to frame;
- joint limits: squared excess of each solved joint's rotation angle over its
  limit (or over the source's own angle where that is larger).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.body import BodyModel
from core.config import option
from core.optional import require

SPINE = (3, 6, 9)
ARMS = {"left": (13, 16, 18, 20), "right": (14, 17, 19, 21)}
LIMITS_RAD = {3: 0.6, 6: 0.5, 9: 0.5, 13: 0.6, 14: 0.6, 16: 2.6, 17: 2.6, 18: 2.7, 19: 2.7,
              20: 1.6, 21: 1.6}
"""Largest local rotation angle per solved joint (spine, collars, shoulders, elbows,
wrists)."""


@dataclass
class IKConfig:
    """Weights and iterations of the IK solve."""

    position_cm: float = option(1.0, "position residual unit (cm): a residual of this size "
                                "costs as much as the closeness term's unit")
    closeness: float = option(0.05, "weight of staying near the source rotations (per rad^2)")
    spine_closeness: float = option(1.0, "the same for the spine joints (they bend only "
                                    "where the arms cannot reach)")
    smoothness: float = option(1.0, "weight of staying near the temporally smoothed "
                               "correction (per rad^2)")
    smooth_s: float = option(0.05, "standard deviation of that temporal smoothing (s)")
    limits: float = option(100.0, "weight of joint-limit excess (per rad^2)")
    iterations: int = option(15, "Gauss-Newton iterations")
    damping: float = option(1e-3, "Levenberg-Marquardt damping")
    reach_margin: float = option(0.97, "bend the spine when a target is farther from the "
                                 "shoulder than this fraction of the arm's length")


@dataclass
class IKResult:
    """poses : (T, P) the solved axis-angle poses; spine : whether the spine was bent;
    residual_m : (T, 2) distance of each targeted hand point to its target (NaN where
    none); iterations : Gauss-Newton iterations run."""

    poses: np.ndarray
    spine: bool
    residual_m: np.ndarray
    iterations: int


def _torch():
    return require("torch", "full-body IK")


def solve(model: BodyModel, poses: np.ndarray, betas: np.ndarray | None, trans: np.ndarray,
          targets: np.ndarray, weights: np.ndarray, hand_local: np.ndarray, fps: float,
          cfg: IKConfig | None = None) -> IKResult:
    """Solve the arms (and the spine where reach demands) for hand targets.

    poses : (T, P) axis-angle, SMPL order; betas : (S,) or None; trans : (T, 3) metres
    targets : (T, 2, 3) metres, world, [left, right] hand-point targets
    weights : (T, 2) float, 0 where a hand has no target on a frame
    hand_local : (T, 2, 3) metres, each hand point in its wrist's frame (the source pose)
    """
    torch = _torch()
    from core.rotations import axis_angle_to_matrix

    cfg = cfg or IKConfig()
    poses = np.asarray(poses, np.float64)
    t = poses.shape[0]
    kin = model.kinematics(poses, betas, trans)
    g_src = np.asarray(kin.transforms)  # (T, J, 4, 4) world from joint
    rest = np.asarray(kin.rest_joints)[0]
    parents = model.parents
    rel = {j: rest[j] - rest[parents[j]] for j in (*SPINE, *ARMS["left"], *ARMS["right"])}
    active = weights > 0
    spine = _needs_spine(g_src, rel, targets, active, hand_local, cfg.reach_margin)
    free = (*(SPINE if spine else ()), *ARMS["left"], *ARMS["right"])
    p3 = poses.reshape(t, -1, 3)
    out = p3.copy()
    frames = np.flatnonzero(active.any(axis=1))  # only frames with a target are solved
    if frames.size == 0:
        return IKResult(poses.copy(), False, np.full((t, 2), np.nan), 0)
    f64 = torch.float64
    src = torch.tensor(np.ascontiguousarray(p3[frames][:, list(free)]), dtype=f64)
    theta = src.clone().contiguous().requires_grad_(True)

    def tt(a):
        return torch.tensor(np.ascontiguousarray(a), dtype=f64)

    g0 = (tt(g_src[frames, 0, :3, :3]), tt(g_src[frames, 0, :3, 3]))
    g9 = (tt(g_src[frames, 9, :3, :3]), tt(g_src[frames, 9, :3, 3]))
    rel_t = {j: tt(v) for j, v in rel.items()}
    tgt = tt(np.nan_to_num(targets[frames]))
    w = tt(weights[frames])
    local = tt(hand_local[frames])
    lim = tt([max(LIMITS_RAD[j], float(np.linalg.norm(p3[:, j], axis=-1).max())) for j in free])
    reg = tt([cfg.spine_closeness if j in SPINE else cfg.closeness for j in free])
    unit = cfg.position_cm / 100.0
    col = {j: i for i, j in enumerate(free)}

    def mm(a, b):  # batched 3x3 products, elementwise (faster than bmm at this size)
        return (a[..., :, :, None] * b[..., None, :, :]).sum(-2)

    def hands(th):
        rot = axis_angle_to_matrix(th)  # (N, K, 3, 3)

        def step(parent, j):  # (R, p) of joint j from its parent's
            r, p = parent
            return mm(r, rot[:, col[j]]), p + (r * rel_t[j][None, None, :]).sum(-1)

        top = g9
        if spine:
            top = step(step(step(g0, 3), 6), 9)
        out = []
        for h, side in enumerate(("left", "right")):
            g = top
            for j in ARMS[side]:
                g = step(g, j)
            out.append((g[0] * local[:, h, None, :]).sum(-1) + g[1])
        return torch.stack(out, axis=1)  # (N, 2, 3)

    m = len(free) * 3
    sigma = max(cfg.smooth_s * fps, 1e-6)
    runs = _consecutive(frames)
    sw = torch.sqrt(w).repeat_interleave(3, dim=1)  # (N, 6)
    reg_vec = reg.repeat_interleave(3)[None]  # (1, M)
    eye = torch.eye(m, dtype=f64)[None]
    theta = theta.detach()
    for _ in range(cfg.iterations):
        d = (theta - src).numpy().reshape(len(frames), m)
        prior = src + tt(_smooth(d, runs, sigma)).reshape(src.shape)
        th = theta.clone().requires_grad_(True)
        x = hands(th)
        r = ((x - tgt).reshape(len(frames), 6) * sw) / unit  # (N, 6)
        jac = torch.stack([torch.autograd.grad(r[:, c].sum(), th, retain_graph=c < 5)[0]
                           .reshape(len(frames), m) for c in range(6)], dim=1)  # (N, 6, M)
        flat = theta.reshape(len(frames), m)
        ang = torch.linalg.norm(theta, dim=-1)  # (N, K)
        over = torch.relu(ang - lim[None])
        lim_dir = (theta / ang.clamp_min(1e-9)[..., None]) * (over > 0)[..., None]
        lim_j = torch.zeros((len(frames), len(free), m), dtype=f64)
        for k in range(len(free)):
            lim_j[:, k, 3 * k:3 * k + 3] = lim_dir[:, k]
        lim_j = lim_j * cfg.limits ** 0.5
        lim_r = over * cfg.limits ** 0.5
        a = (jac.transpose(1, 2) @ jac + lim_j.transpose(1, 2) @ lim_j
             + torch.diag_embed(reg_vec + cfg.smoothness).expand(len(frames), m, m)
             + cfg.damping * eye)
        g = ((jac.transpose(1, 2) @ r[..., None])[..., 0]
             + (lim_j.transpose(1, 2) @ lim_r[..., None])[..., 0]
             + reg_vec * (flat - src.reshape(len(frames), m))
             + cfg.smoothness * (flat - prior.reshape(len(frames), m)))
        step = torch.linalg.solve(a, -g[..., None])[..., 0]
        theta = (flat + step).reshape(theta.shape).detach()
    iters = cfg.iterations
    with torch.no_grad():
        x = hands(theta).numpy()
        solved = theta.numpy()
    sub = out[frames]
    sub[:, list(free)] = solved
    out[frames] = sub
    residual = np.full((t, 2), np.nan)
    residual[frames] = np.where(active[frames], np.linalg.norm(x - np.nan_to_num(
        targets[frames]), axis=-1), np.nan)
    return IKResult(out.reshape(poses.shape), bool(spine), residual, iters)


def _consecutive(frames: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` index ranges of runs of consecutive frame numbers."""
    cuts = np.flatnonzero(np.diff(frames) != 1) + 1
    edges = np.concatenate([[0], cuts, [len(frames)]])
    return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))


def _smooth(d: np.ndarray, runs, sigma: float) -> np.ndarray:
    """Gaussian smoothing of (N, M) along the frames, within each run of consecutive ones."""
    from scipy.ndimage import gaussian_filter1d

    out = d.copy()
    for s, e in runs:
        if e - s > 1:
            out[s:e] = gaussian_filter1d(d[s:e], sigma, axis=0, mode="nearest")
    return out


def _needs_spine(g_src, rel, targets, active, hand_local, margin: float) -> bool:
    """Whether any target lies beyond ``margin`` of the arm's reach from its shoulder."""
    for h, side in enumerate(("left", "right")):
        if not active[:, h].any():
            continue
        _, shoulder, elbow, wrist = ARMS[side]
        reach = (np.linalg.norm(rel[elbow]) + np.linalg.norm(rel[wrist])
                 + np.linalg.norm(hand_local[:, h], axis=-1))
        dist = np.linalg.norm(targets[:, h] - g_src[:, shoulder, :3, 3], axis=-1)
        if (dist[active[:, h]] > margin * reach[active[:, h]]).any():
            return True
    return False
