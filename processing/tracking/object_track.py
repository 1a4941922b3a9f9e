"""Object tracking against its template mesh.

- **Initialisation**, in this order:
  - from annotated keypoints when given (three or more template points and
    where they lie in the world in the first frame): their rigid fit (Kabsch),
    refined by ICP;
  - for an object resting upright on the floor (how takes begin): the fused
    foreground is clustered (DBSCAN); every cluster no taller and no wider than
    the object gets twelve yaw hypotheses (its horizontal principal axis turned
    in steps of 30 degrees) at the floor, each refined by ICP; the one with the
    most scene points on the template wins;
  - when that finds nothing good (fitness under ``good_fitness``), global
    registration: FPFH features of the scene and the template matched by
    RANSAC (open3d), refined by ICP; the better of the two is kept.
- **Tracking**: each frame's scene points near the predicted pose (constant
  velocity) are registered onto the template surface with point-to-plane ICP
  under a Tukey robust kernel (hands and arms on the object are outliers).
- **Lost track**: a frame whose fitness (share of cropped scene points within
  the ICP distance of the template) or inlier RMSE is poor, or whose pose jumps
  away from the prediction, is marked invalid and the object is looked for
  again with the initialisation around the prediction.

Poses are world_from_object (4, 4): the template in its object frame
(bounding-box centre, the processed schema's convention) placed in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.mesh import ObjectMesh
from core.optional import require


@dataclass
class ObjectTrackConfig:
    """icp_distance_m : correspondence distance; crop_margin_m : scene points kept
    beyond the template's bounding sphere; min_fitness / max_rmse_m : lost-track
    thresholds; max_jump_m / max_jump_deg : largest pose change from the prediction;
    samples : template points; good_fitness : below it the upright search is followed by
    global registration (FPFH + RANSAC on ``feature_voxel_m`` voxels,
    ``feature_tries`` seeded runs, the best after ICP)."""

    icp_distance_m: float = 0.03
    crop_margin_m: float = 0.08
    min_fitness: float = 0.3
    max_rmse_m: float = 0.015
    max_jump_m: float = 0.15
    max_jump_deg: float = 30.0
    samples: int = 6000
    good_fitness: float = 0.5
    feature_voxel_m: float = 0.015
    feature_tries: int = 8
    seed: int = 0


@dataclass
class ObjectTrack:
    """poses (T, 4, 4) world_from_object; fitness (T,); rmse_m (T,); valid (T,) bool;
    reinitialised: frames where the track was looked for again."""

    poses: np.ndarray
    fitness: np.ndarray
    rmse_m: np.ndarray
    valid: np.ndarray
    reinitialised: list[int] = field(default_factory=list)


def _o3d():
    return require("open3d", "object tracking", "open3d-cpu")


def template_cloud(mesh: ObjectMesh, samples: int, seed: int = 0):
    """Points with normals sampled on the template surface (object frame)."""
    o3d = _o3d()
    tm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                   o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
    tm.compute_triangle_normals()
    tm.compute_vertex_normals()
    o3d.utility.random.seed(seed)
    return tm.sample_points_uniformly(samples, use_triangle_normal=True)


def _icp(scene: np.ndarray, template, init_obj_from_world: np.ndarray, dist: float):
    o3d = _o3d()
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene))
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane(
        o3d.pipelines.registration.TukeyLoss(k=dist / 2))
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=40)
    res = o3d.pipelines.registration.registration_icp(src, template, dist, init_obj_from_world,
                                                      est, crit)
    t = np.asarray(res.transformation)
    if not np.isfinite(t).all() or abs(np.linalg.det(t[:3, :3]) - 1) > 1e-3 or \
            res.fitness == 0:
        return np.asarray(init_obj_from_world), 0.0, float("inf")
    return t, float(res.fitness), float(res.inlier_rmse)


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def upright_init(scene: np.ndarray, mesh: ObjectMesh, template, cfg: ObjectTrackConfig,
                 near: np.ndarray | None = None, radius_m: float = 1.0
                 ) -> tuple[np.ndarray, float, float] | None:
    """world_from_object, fitness, rmse of the best upright placement, or None."""
    o3d = _o3d()
    if len(scene) < 30:
        return None
    ext = mesh.extent
    pts = scene
    if near is not None:
        pts = pts[np.linalg.norm(pts[:, [0, 2]] - near[[0, 2]], axis=1) < radius_m]
    if len(pts) < 30:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    labels = np.asarray(cloud.cluster_dbscan(eps=0.05, min_points=20))
    best = None
    span = float(np.hypot(ext[0], ext[2]))
    for lab in set(labels.tolist()) - {-1}:
        c = pts[labels == lab]
        if c[:, 1].max() > ext[1] + 0.08 or np.ptp(c[:, [0, 2]], axis=0).max() > span * 1.3:
            continue
        xz = c[:, [0, 2]]
        centre = 0.5 * (xz.min(axis=0) + xz.max(axis=0))
        evals, evecs = np.linalg.eigh(np.cov((xz - xz.mean(axis=0)).T))
        axis = evecs[:, -1]
        base = np.arctan2(axis[0], axis[1])
        crop = scene[np.linalg.norm(scene - np.array([centre[0], ext[1] / 2, centre[1]]),
                                    axis=1) < 0.5 * np.linalg.norm(ext) + cfg.crop_margin_m]
        for k in range(12):  # every 30 degrees: a square footprint has no main axis
            w = np.eye(4)
            w[:3, :3] = _yaw(base + k * np.pi / 6)
            w[:3, 3] = [centre[0], ext[1] / 2, centre[1]]
            pose, fit, rmse = _refine(crop, template, w, cfg)
            if best is None or (fit, -rmse) > (best[1], -best[2]):
                best = (pose, fit, rmse)
    return best


def _so3(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``m``."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def _angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def _refine(scene: np.ndarray, template, world_from_object: np.ndarray,
            cfg: ObjectTrackConfig) -> tuple[np.ndarray, float, float]:
    """The two ICP passes from a world_from_object guess: (pose, fitness, rmse)."""
    t, fit, rmse = _icp(scene, template, np.linalg.inv(world_from_object), cfg.icp_distance_m)
    t, fit, rmse = _icp(scene, template, t, cfg.icp_distance_m / 2)
    return np.linalg.inv(t), fit, rmse


def feature_init(scene: np.ndarray, template, cfg: ObjectTrackConfig
                 ) -> tuple[np.ndarray, float, float] | None:
    """Global registration of the template into ``scene`` (N, 3) world points: FPFH
    features, RANSAC over their matches, ICP. world_from_object, fitness, rmse, or None."""
    o3d = _o3d()
    reg = o3d.pipelines.registration
    v = cfg.feature_voxel_m
    if len(scene) < 30:
        return None

    def features(cloud):
        down = cloud.voxel_down_sample(v)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
        return down, reg.compute_fpfh_feature(
            down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100))

    src, f_src = features(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene)))
    dst, f_dst = features(template)
    best = None
    for k in range(cfg.feature_tries):  # boxy objects match many ways: ICP picks
        o3d.utility.random.seed(cfg.seed + k)
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            res = reg.registration_ransac_based_on_feature_matching(
                src, dst, f_src, f_dst, False, 1.5 * v,
                reg.TransformationEstimationPointToPoint(False), 3,
                [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                 reg.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
                reg.RANSACConvergenceCriteria(100_000, 0.999))
        guess = np.asarray(res.transformation)
        if res.fitness == 0 or not np.isfinite(guess).all():
            continue
        found = _refine(scene, template, np.linalg.inv(guess), cfg)
        if best is None or (found[1], -found[2]) > (best[1], -best[2]):
            best = found
    return best


def keypoint_init(scene: np.ndarray, template, object_pts: np.ndarray,
                  world_pts: np.ndarray, cfg: ObjectTrackConfig
                  ) -> tuple[np.ndarray, float, float]:
    """The rigid fit of annotated keypoints (object_pts, world_pts: (K >= 3, 3) metres, the
    template's frame and the world), refined by ICP: world_from_object, fitness, rmse."""
    a, b = np.asarray(object_pts, float), np.asarray(world_pts, float)
    h = (a - a.mean(0)).T @ (b - b.mean(0))
    r = _so3(h.T)
    guess = np.eye(4)
    guess[:3, :3] = r
    guess[:3, 3] = b.mean(0) - r @ a.mean(0)
    return _refine(scene, template, guess, cfg)


def _initialise(scene: np.ndarray, mesh: ObjectMesh, template, cfg: ObjectTrackConfig,
                near: np.ndarray | None = None):
    """Upright search, then global registration when that finds nothing good."""
    found = upright_init(scene, mesh, template, cfg, near=near)
    if found is None or found[1] < cfg.good_fitness:
        crop = scene if near is None else scene[np.linalg.norm(scene - near, axis=1) < 1.0]
        other = feature_init(crop, template, cfg)
        if other is not None and (found is None or (other[1], -other[2]) > (found[1], -found[2])):
            found = other
    return found


def track_object(clouds, mesh: ObjectMesh, cfg: ObjectTrackConfig | None = None,
                 keypoints: tuple[np.ndarray, np.ndarray] | None = None) -> ObjectTrack:
    """Track through ``clouds`` (an iterable of (N, 3) world points per frame);
    ``keypoints``: (object points, world points), each (K >= 3, 3) metres, annotated in
    the first frame."""
    cfg = cfg or ObjectTrackConfig()
    template = template_cloud(mesh, cfg.samples)
    radius = 0.5 * float(np.linalg.norm(mesh.extent)) + cfg.crop_margin_m
    poses, fits, rmses, valid, reinit = [], [], [], [], []
    prev = prev2 = None
    for k, scene in enumerate(clouds):
        if prev is None:
            if keypoints is not None and k == 0:
                found = keypoint_init(scene, template, *keypoints, cfg)
            else:
                found = _initialise(scene, mesh, template, cfg)
            if found is None or found[1] < cfg.min_fitness:
                poses.append(np.full((4, 4), np.nan))
                fits.append(0.0)
                rmses.append(np.nan)
                valid.append(False)
                continue
            pose, fit, rmse = found
            reinit.append(k)
        else:
            pred = prev.copy()
            if prev2 is not None and valid[-1]:  # constant velocity after a tracked frame
                pred[:3, 3] = prev[:3, 3] + (prev[:3, 3] - prev2[:3, 3])
                pred[:3, :3] = _so3((prev[:3, :3] @ prev2[:3, :3].T) @ prev[:3, :3])
            crop = scene[np.linalg.norm(scene - pred[:3, 3], axis=1) < radius]
            ok = len(crop) >= 30
            if ok:
                pose, fit, rmse = _refine(crop, template, pred, cfg)
                jump = np.linalg.norm(pose[:3, 3] - pred[:3, 3])
                turn = _angle_deg(pose[:3, :3] @ pred[:3, :3].T)
                ok = (fit >= cfg.min_fitness and rmse <= cfg.max_rmse_m and
                      jump <= cfg.max_jump_m and turn <= cfg.max_jump_deg)
            if not ok:
                found = _initialise(scene, mesh, template, cfg, near=pred[:3, 3])
                if found is not None and found[1] >= cfg.min_fitness:
                    pose, fit, rmse = found
                    reinit.append(k)
                else:
                    pose, fit, rmse = pred, 0.0, np.nan
                    poses.append(pose)
                    fits.append(fit)
                    rmses.append(rmse)
                    valid.append(False)
                    prev2, prev = prev, pred
                    continue
        poses.append(pose)
        fits.append(fit)
        rmses.append(rmse)
        valid.append(True)
        prev2, prev = prev, pose
    return ObjectTrack(np.array(poses), np.array(fits), np.array(rmses), np.array(valid),
                       reinit)
