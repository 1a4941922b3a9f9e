"""Benchmark metrics: formulas, units and thresholds.

Joints are the 22 SMPL body joints, metres, in the dataset's world frame
(+y up, floor y = 0). ``S`` samples per sequence allow best-of-N.

MPJPE (cm)
    ``100 * mean_{t,j} |p_tj - g_tj|``; root-relative subtracts the pelvis
    (joint 0) from both first. With S samples the best sample counts.
Non-collision (%) and penetration (cm)
    A frame collides when any body-skin vertex lies inside the object deeper
    than ``tolerance_m`` (2 cm): signed distance of the vertex in the object
    frame from a precomputed distance field (:mod:`core.sdf`). Non-collision
    is the share of frames without collision; penetration is the mean over
    frames of the deepest vertex's depth, counted on colliding frames (0 on
    the others). Only skin that can reach the object is posed
    (:mod:`benchmark.collision`).
Foot slide (cm per step, cm/s)
    See :mod:`benchmark.footslide`: stance detected with hysteresis on height
    and horizontal speed, travel of the planted foot per step and per second.
Sample diversity (m)
    Between the S samples of a sequence: the mean over sample pairs of the
    mean per-joint distance of root-relative joints, averaged over frames. The
    benchmark's diversity across motions (APD) is :mod:`benchmark.apd`.
Jerk (m/s^3)
    Mean magnitude of the joints' third derivative on the motion resampled to 30 Hz.
Hand-object contact (counts for precision / recall / F1)
    A hand touches when its wrist lies within 10 cm of the object's surface,
    against the ground truth's contact labels.
Success (%) and execution time (s), online
    Success when, within ``time_limit_s`` (10 s), the required hands touch
    the object (wrist within ``wrist_contact_m`` = 12 cm of its surface: the
    palm lies ~8 cm beyond the wrist) and, when the submission gives the
    object's motion, the object has moved 20 cm horizontally (carry: or been
    lifted 10 cm) since those hands first touched it. Execution time: the
    first frame where both hold, in seconds.
Force feasibility (%), new
    Share of sequences / trials whose outcome matches physics: success where
    the resistance is within the person's capacity, giving up where it exceeds
    it (ground truth: the sequence's outcome, or the trial's capacity).
CoM-resistance correlation, new
    Pearson r between each sequence's mean horizontal centre-of-mass shift
    towards the object (joints-only centre of mass from de Leva's table) and
    its resistance.
"""

from __future__ import annotations

import numpy as np

from core.body.anthropometry import DE_LEVA_MALE
from core.resample import resample_linear

METRICS_VERSION = 5
"""Bump when a metric's definition changes (invalidates cached ground-truth values)."""
CM = 100.0
PELVIS, LEFT_FOOT, RIGHT_FOOT = 0, 10, 11
WRISTS = {"left": 20, "right": 21}


def _samples(pred: np.ndarray) -> np.ndarray:
    pred = np.asarray(pred, dtype=np.float64)
    return pred[None] if pred.ndim == 3 else pred


def mpjpe(pred: np.ndarray, gt: np.ndarray, root_relative: bool = False
          ) -> tuple[float, np.ndarray]:
    """pred : (S, T, 22, 3) or (T, 22, 3); gt : (T, 22, 3) metres.

    Returns (best-of-S MPJPE, per-sample MPJPE (S,)), centimetres.
    """
    p = _samples(pred)
    g = np.asarray(gt, dtype=np.float64)[None]
    if root_relative:
        p = p - p[:, :, :1]
        g = g - g[:, :, :1]
    per = CM * np.linalg.norm(p - g, axis=-1).mean(axis=(1, 2))
    return float(per.min()), per


def diversity(samples: np.ndarray) -> float | None:
    """Sample diversity (m): the mean pairwise distance of root-relative joints between
    the S >= 2 samples a method gives for one sequence (averaged over frames and
    joints). samples : (S, T, 22, 3) metres; None for a single sample."""
    x = _samples(samples)
    if x.shape[0] < 2:
        return None
    x = x - x[:, :, :1]
    d = [np.linalg.norm(x[a] - x[b], axis=-1).mean() for a in range(len(x))
         for b in range(a + 1, len(x))]
    return float(np.mean(d))


JERK_FPS = 30.0
"""jerk is measured on the motion resampled to this rate, so figures compare across
protocols (offline sequences at 60 Hz, online trials at 30 Hz)"""


def jerk(joints: np.ndarray, fps: float) -> float | None:
    """Mean jerk magnitude (m/s^3) of the 22 joints: the motion is resampled to
    ``JERK_FPS`` (linear interpolation), then the third finite difference of the
    positions times JERK_FPS^3 is averaged over frames and joints.
    joints : (T, 22, 3) metres at ``fps``; None for motions shorter than 4 samples."""
    j = np.asarray(joints, dtype=np.float64)
    t = np.arange(len(j)) / fps
    tq = np.arange(0.0, t[-1] + 1e-9, 1.0 / JERK_FPS) if len(j) else t
    if len(tq) < 4:
        return None
    d3 = np.diff(resample_linear(j, t, tq), n=3, axis=0)
    return float(np.linalg.norm(d3, axis=-1).mean() * JERK_FPS ** 3)


def hand_contact_counts(wrist_dist: np.ndarray, gt_contacts: np.ndarray,
                        threshold_m: float = 0.10) -> tuple[int, int, int]:
    """(true positives, false positives, false negatives) of hand-object contact over
    frames and both hands: a hand is in contact when its wrist lies within
    ``threshold_m`` of the object's surface (CHOIS's rule, with the wrist instead
    of a hand joint). wrist_dist : (T, 2) metres [left, right]; gt_contacts : (T, 2)
    bool, the ground truth's contact labels."""
    pred = np.asarray(wrist_dist) < threshold_m
    gt = np.asarray(gt_contacts, dtype=bool)
    return int((pred & gt).sum()), int((pred & ~gt).sum()), int((~pred & gt).sum())


# ---------------------------------------------------------------- centre of mass
_SEGMENTS_22 = (  # (table segment, proximal joint(s), distal joint(s)) on the 22 joints
    ("head", (15,), (12,)), ("upper_trunk", (12,), (9,)), ("middle_trunk", (9,), (3,)),
    ("lower_trunk", (3,), (1, 2)),
    ("thigh", (1,), (4,)), ("thigh", (2,), (5,)), ("shank", (4,), (7,)), ("shank", (5,), (8,)),
    ("foot", (7,), (10,)), ("foot", (8,), (11,)), ("upper_arm", (16,), (18,)),
    ("upper_arm", (17,), (19,)), ("forearm", (18,), (20,)), ("forearm", (19,), (21,)),
    ("hand", (20,), (20,)), ("hand", (21,), (21,)),
)


def com_from_joints(joints: np.ndarray) -> np.ndarray:
    """Whole-body centre of mass from the 22 joints alone (de Leva 1996 fractions).

    joints : (..., 22, 3) metres -> (..., 3). Segments whose landmarks are not
    joints use the nearest joints: the head's mass at 0.6 of the way from the
    neck joint past the head joint, a foot between ankle and ball, a hand at
    the wrist.
    """
    j = np.asarray(joints, dtype=np.float64)
    total = np.zeros(j.shape[:-2] + (3,))
    mass = 0.0
    for seg, prox, dist in _SEGMENTS_22:
        m, _, frac = DE_LEVA_MALE[seg]
        p = j[..., prox, :].mean(axis=-2)
        d = j[..., dist, :].mean(axis=-2)
        if seg == "head":
            c = d + 1.3 * (p - d)  # 40 % of the head's length above the neck
        else:
            c = p + frac * (d - p)
        total += m * c
        mass += m
    return total / mass


def com_shift(joints: np.ndarray, obj_trans: np.ndarray, active: np.ndarray) -> float | None:
    """Mean horizontal CoM shift (m) from the ankle midpoint towards the object.

    joints : (T, 22, 3); obj_trans : (T, 3); active : (T,) bool interaction frames.
    """
    if not np.any(active):
        return None
    j = np.asarray(joints, dtype=np.float64)[active]
    com = com_from_joints(j)
    base = 0.5 * (j[:, 7] + j[:, 8])
    u = np.asarray(obj_trans, dtype=np.float64)[active] - j[:, 0]
    u[:, 1] = 0.0
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    d = com - base
    d[:, 1] = 0.0
    return float(np.mean(np.einsum("ti,ti->t", d, u)))


# --------------------------------------------------------------------- online
def success_time(fps: float, hands: str, wrist_dist: np.ndarray, obj_trans: np.ndarray | None,
                 action: str, time_limit_s: float = 10.0, wrist_contact_m: float = 0.12,
                 move_m: float = 0.20, lift_m: float = 0.10) -> float | None:
    """Seconds until success, or None (see the module text).

    hands : left | right | both; wrist_dist : (T, 2) distance (m) of [left, right]
    wrist to the object's surface; obj_trans : (T, 3) m, world, the object's motion
    (None: the object is not moved by the method, so only the touch counts);
    action : carry | push | pull. Success is the first frame within the time limit
    where the required hands touch the object and, given its motion, the object has
    moved ``move_m`` horizontally (carry also: been lifted ``lift_m``) since the
    required hands first touched it.
    """
    need = [0, 1] if hands == "both" else [0 if hands == "left" else 1]
    touch = np.all(np.asarray(wrist_dist)[:, need] < wrist_contact_m, axis=1)
    ok = touch.copy()
    if obj_trans is not None and touch.any():
        o = np.asarray(obj_trans, dtype=np.float64)
        t0 = int(np.flatnonzero(touch)[0])
        moved = np.linalg.norm((o - o[t0])[:, [0, 2]], axis=1) >= move_m
        if action.startswith("carry"):
            moved |= (o[:, 1] - o[t0, 1]) >= lift_m
        ok &= moved
    limit = int(round(time_limit_s * fps))
    hit = np.flatnonzero(ok[: limit + 1])
    return None if hit.size == 0 else float(hit[0] / fps)


def wrist_distances(joints: np.ndarray, mesh, obj_rot_m: np.ndarray, obj_trans: np.ndarray
                    ) -> np.ndarray:
    """(T, 2) distance (m) of the [left, right] wrist to the object's surface.

    joints : (T, 22, 3) m, world; mesh : :class:`core.mesh.ObjectMesh` (object frame);
    obj_rot_m : (T, 3, 3) object-to-world; obj_trans : (T, 3) m, world.
    """
    j = np.asarray(joints, dtype=np.float64)
    out = np.zeros((len(j), 2))
    for h, k in enumerate((WRISTS["left"], WRISTS["right"])):
        local = np.einsum("tji,tj->ti", obj_rot_m, j[:, k] - obj_trans)
        out[:, h], _ = mesh.closest(local)
    return out


def feasibility(expected_success: list[bool], achieved: list[bool]) -> float | None:
    """Share (%) of outcomes that match physics."""
    if not expected_success:
        return None
    return float(100.0 * np.mean(np.array(expected_success) == np.array(achieved)))
