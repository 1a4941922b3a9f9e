"""Object tracking against its template mesh.

- **Initialisation**, in this order:
  - from annotated keypoints when given (three or more template points and
    where they lie in the world in the first frame): their rigid fit (Kabsch),
    refined by ICP;
  - for an object at rest (how takes begin: on the floor, on a table, standing
    or lying on any face): the fused foreground is clustered (DBSCAN); every
    cluster no larger than the object gets hypotheses for each face it may rest
    on (the object axes at least as long as the cluster is tall, both ways up)
    times twelve yaws (the cluster's horizontal principal axis turned in steps of
    30 degrees) at two heights (bottom on the cluster's lowest point or the
    floor, top on its highest), scored as they are; the best few are refined by
    ICP, and the one that explains most of the scene and the template wins;
  - when that finds nothing good (fitness under ``good_fitness``), global
    registration: FPFH features of the scene and the template matched by
    RANSAC (open3d), refined by ICP; the better of the two is kept.
- **Tracking**: each frame's scene points near the predicted pose (constant
  velocity) are registered onto the template surface with point-to-plane ICP
  under a Tukey robust kernel (hands and arms on the object are outliers).
- **Quality**: a pose's fitness is the share of the scene points inside the
  object's bounding box at that pose (grown by the ICP distance) that lie within
  the ICP distance of the template (depth noise at 3 m is about 1.5 cm); those
  points are object surface and the hands on it, so a held object keeps a high
  fitness however close the body is.
- **Lost track**: a frame whose fitness or inlier RMSE is poor (or whose fitness
  falls well under that of the last frames), or whose pose jumps away from the
  prediction, is looked for again: first by wide ICP from the prediction and from
  the last pose (the FORCE release's object moves 13 cm in a frame at times), then
  by the rescue (:func:`rescue`: starts turned by 45 degrees about each axis and
  moved by up to a few frames' reach, for a swung bag), then by the initialisation
  around it (held to the fitness the object had before the loss, so that the person's
  points do not pass for it). A failed search is
  retried every ``retry_frames`` frames (the frames between are invalid), so a
  long occlusion costs little.
- **Backward pass**: a track lost forward (a bag swung down behind the legs) is often
  easy to follow backward from where the object is seen clearly again. When the
  forward pass lost the object anywhere, the last frame is searched afresh over the
  whole scene, and from it and from every frame the forward pass re-found, the object
  is tracked backward in time: lost frames are filled, and forward poses that explain
  the scene clearly less than the backward ones (a wrong pose picked up after a loss)
  are replaced, until the two passes agree.

Poses are world_from_object (4, 4): the template in its object frame
(bounding-box centre, the processed schema's convention) placed in the world.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from core.mesh import ObjectMesh
from core.optional import require


@dataclass
class ObjectTrackConfig:
    """icp_distance_m : correspondence distance; crop_margin_m : scene points kept
    beyond the template's bounding sphere; min_fitness / max_rmse_m : lost-track
    thresholds; min_points : fewest scene points on the object for a pose to count;
    min_coverage : least share of the template seen (:class:`Found`);
    max_jump_m / max_jump_deg : largest pose change from the prediction;
    samples : template points; search_points : scene points a search hypothesis is
    refined on (the winner is refined again on all of them); search_hypotheses : how
    many of the resting hypotheses (best scored first) are refined; good_fitness : below it
    the resting search is followed by global registration (FPFH + RANSAC on
    ``feature_voxel_m`` voxels,
    ``feature_tries`` seeded runs, the best after ICP); retry_frames : after a failed
    search, frames until the next, doubled after each further failed search up to
    ``retry_max_frames`` (the backward pass covers a long loss from where the object is
    seen again, so searching on costs time and buys little: the lost backpack of the
    standard evaluation session took 53 s to track with a search every 5 lost frames and
    34 s backing off, with the same errors); search_radius_m : how far from the prediction a
    lost object is looked for; icp_iterations / icp_relative_change : each ICP pass stops
    after this many iterations or when fitness and inlier RMSE change by less than this
    share (running on to the 1e-6 default costs 1.5x the time on the standard evaluation
    session and lets a lost track drift onto the person); drop_ratio : a pose whose
    fitness falls under this share of the median of the last ten tracked frames is
    rejected (forgotten after ``retry_frames`` lost frames); a pose that a search found
    after a loss is held to the frames before the loss for ``forget_frames`` lost frames
    (a wrong pose on the person explains less of the box than the object did, and a
    search soon after a loss finds such poses); rescue_hypotheses : how many of the
    rescue's starts (:func:`rescue`) are refined; backward : after the forward pass, track
    backward from the last frame and from every re-found one (:func:`_backward`), where
    a backward pose replaces a forward one that explains the scene less by more than
    ``backward_margin`` (a share), until the two agree for ``backward_agree`` frames;
    threads : the CPU threads open3d may use (:func:`open3d_threads`; 0: all). One makes a
    track reproducible bit for bit: open3d's parallel reductions sum in any order, and a
    lost object's searches turn those last-bit differences into different tracks (the
    standard evaluation session's backpack: 0.3 cm / 4 deg in one run, 5.5 cm / 10 deg in
    the next, from the same clouds). Parallelism comes from tracking takes in parallel
    worker processes instead (``--workers``)."""

    icp_distance_m: float = 0.03
    crop_margin_m: float = 0.08
    min_fitness: float = 0.5
    max_rmse_m: float = 0.02
    min_points: int = 50
    min_coverage: float = 0.25
    max_jump_m: float = 0.15
    max_jump_deg: float = 30.0
    samples: int = 6000
    search_points: int = 2500
    search_hypotheses: int = 16
    good_fitness: float = 0.7
    feature_voxel_m: float = 0.015
    feature_tries: int = 8
    retry_frames: int = 5
    retry_max_frames: int = 40
    drop_ratio: float = 0.85
    search_radius_m: float = 0.6
    rescue_hypotheses: int = 4
    forget_frames: int = 30
    icp_iterations: int = 30
    icp_relative_change: float = 3e-4
    backward: bool = True
    backward_margin: float = 0.05
    backward_agree: int = 3
    threads: int = 1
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


@dataclass
class Found:
    """A pose and its quality: fitness (share of the box-cropped scene points on the
    template), rmse_m (their RMS distance), inliers (how many), coverage (share of the
    template's points with a scene point within the ICP distance: a wall or a body
    explains a box put against it, but covers one face of it at most)."""

    pose: np.ndarray
    fitness: float
    rmse_m: float
    inliers: int
    coverage: float = 0.0

    def key(self) -> tuple:
        return (self.inliers * self.fitness * self.coverage, -self.rmse_m)


def _o3d():
    return require("open3d", "object tracking", "open3d-cpu")


@contextmanager
def open3d_threads(n: int):
    """Let open3d use at most ``n`` CPU threads (0: all) inside the block; the limit it had
    before is restored after. open3d's limit is process-wide."""
    o3d = _o3d()
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(n)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def template_cloud(mesh: ObjectMesh, samples: int, seed: int = 0):
    """Points with normals sampled on the template surface (object frame)."""
    o3d = _o3d()
    tm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                   o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
    tm.compute_triangle_normals()
    tm.compute_vertex_normals()
    o3d.utility.random.seed(seed)
    return tm.sample_points_uniformly(samples, use_triangle_normal=True)


def box_mask(scene: np.ndarray, world_from_object: np.ndarray, half_extent: np.ndarray,
             margin_m: float) -> np.ndarray:
    """(N,) bool: which ``scene`` (N, 3) world points lie inside the object's bounding
    box (``half_extent`` (3,) metres, object frame) placed at ``world_from_object``
    (4, 4), grown by ``margin_m`` on every side."""
    local = (scene - world_from_object[:3, 3]) @ world_from_object[:3, :3]
    return (np.abs(local) <= np.asarray(half_extent) + margin_m).all(axis=1)


def _icp(scene: np.ndarray, template, init_obj_from_world: np.ndarray, dist: float,
         cfg: ObjectTrackConfig):
    o3d = _o3d()
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene))
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane(
        o3d.pipelines.registration.TukeyLoss(k=dist / 2))
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=cfg.icp_relative_change, relative_rmse=cfg.icp_relative_change,
        max_iteration=cfg.icp_iterations)
    res = o3d.pipelines.registration.registration_icp(src, template, dist, init_obj_from_world,
                                                      est, crit)
    t = np.asarray(res.transformation)
    if not np.isfinite(t).all() or abs(np.linalg.det(t[:3, :3]) - 1) > 1e-3 or \
            res.fitness == 0:
        return np.asarray(init_obj_from_world)
    return t


def score(scene: np.ndarray, template, world_from_object: np.ndarray,
          half_extent: np.ndarray, cfg: ObjectTrackConfig) -> Found:
    """The quality of a pose: the scene points in its box (grown by the ICP distance)
    against the template."""
    o3d = _o3d()
    crop = scene[box_mask(scene, world_from_object, half_extent, cfg.icp_distance_m)]
    if len(crop) < cfg.min_points:
        return Found(world_from_object, 0.0, float("inf"), 0)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(crop))
    res = o3d.pipelines.registration.evaluate_registration(
        src, template, cfg.icp_distance_m, np.linalg.inv(world_from_object))
    n = len(np.asarray(res.correspondence_set))
    from scipy.spatial import cKDTree

    tpl = np.asarray(template.points) @ world_from_object[:3, :3].T + world_from_object[:3, 3]
    near = cKDTree(crop).query(tpl, distance_upper_bound=cfg.icp_distance_m)[0]
    return Found(world_from_object, float(res.fitness), float(res.inlier_rmse) if n else
                 float("inf"), n, float(np.isfinite(near).mean()))


def _refine(scene: np.ndarray, template, world_from_object: np.ndarray, half_extent,
            cfg: ObjectTrackConfig, wide: bool = False) -> Found:
    """ICP from a world_from_object guess (a wide first pass when ``wide``), scored."""
    t = np.linalg.inv(world_from_object)
    if wide:
        t = _icp(scene, template, t, 3 * cfg.icp_distance_m, cfg)
    t = _icp(scene, template, t, cfg.icp_distance_m, cfg)
    t = _icp(scene, template, t, cfg.icp_distance_m / 2, cfg)
    return score(scene, template, np.linalg.inv(t), half_extent, cfg)


def _within(points: np.ndarray, centre: np.ndarray, radius_m: float) -> np.ndarray:
    """The ``points`` (N, 3) closer than ``radius_m`` to ``centre`` (3,), same frame."""
    return points[np.linalg.norm(points - centre, axis=1) < radius_m]


def _subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """At most ``n`` of ``points`` (N, 3), a seeded random choice."""
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _resting(axis: int, sign: int) -> np.ndarray:
    """world_from_object rotation that turns object ``axis`` (times ``sign``) to the
    world's up (+y), a right-handed frame."""
    r = np.zeros((3, 3))
    others = [a for a in range(3) if a != axis]
    r[1, axis] = sign
    r[0, others[0]] = 1.0
    r[2, others[1]] = 1.0
    if np.linalg.det(r) < 0:
        r[2, others[1]] = -1.0
    return r


def _best(a: Found | None, b: Found | None) -> Found | None:
    if a is None:
        return b
    if b is None:
        return a
    return b if b.key() > a.key() else a


def resting_init(scene: np.ndarray, mesh: ObjectMesh, template, cfg: ObjectTrackConfig,
                 near: np.ndarray | None = None, radius_m: float = 1.0) -> Found | None:
    """The best placement of the object at rest (``scene`` (N, 3) world points; ``near``
    (3,): look only within ``radius_m`` of it, horizontally), or None.

    Per cluster, hypotheses for each object axis at least as long as the cluster is
    tall, both ways up, twelve yaws, and two heights: the object's bottom on the
    cluster's lowest point (on the floor when that is within 10 cm of it: the
    foreground drops the points just above the floor) and its top on the cluster's
    highest (a chair whose legs the depth misses). All are scored without ICP; the
    ``search_hypotheses`` best are refined."""
    o3d = _o3d()
    ext = np.asarray(mesh.extent, float)
    pts = scene
    if near is not None:
        pts = pts[np.linalg.norm(pts[:, [0, 2]] - near[[0, 2]], axis=1) < radius_m]
    if len(pts) < cfg.min_points:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    labels = np.asarray(cloud.cluster_dbscan(eps=0.05, min_points=20))
    span = float(np.linalg.norm(ext))
    radius = 0.5 * span + cfg.crop_margin_m
    hypotheses = []  # (pre-score, pose, crop, subsample)
    for lab in set(labels.tolist()) - {-1}:
        c = pts[labels == lab]
        height = float(np.ptp(c[:, 1]))
        if len(c) < cfg.min_points or height > ext.max() + 0.08 or \
                np.ptp(c[:, [0, 2]], axis=0).max() > span * 1.15:
            continue
        xz = c[:, [0, 2]]
        centre = 0.5 * (xz.min(axis=0) + xz.max(axis=0))
        _, evecs = np.linalg.eigh(np.cov((xz - xz.mean(axis=0)).T))
        base = np.arctan2(evecs[0, -1], evecs[1, -1])
        low, high = float(c[:, 1].min()), float(c[:, 1].max())
        bottom = 0.0 if low < 0.1 else low
        for axis in [a for a in range(3) if ext[a] >= height - 0.05]:
            for y in {round(bottom + ext[axis] / 2, 3), round(high - ext[axis] / 2, 3)}:
                mid = np.array([centre[0], y, centre[1]])
                crop = _within(scene, mid, radius)
                few = _subsample(crop, cfg.search_points, cfg.seed)
                for sign in (1, -1):
                    for k in range(12):  # every 30 degrees: a square footprint has no axis
                        w = np.eye(4)
                        w[:3, :3] = _yaw(base + k * np.pi / 6) @ _resting(axis, sign)
                        w[:3, 3] = mid
                        hypotheses.append((score(few, template, w, ext / 2, cfg).key(), w,
                                           crop, few))
    best = None
    for _, w, crop, few in sorted(hypotheses, key=lambda h: h[0],
                                  reverse=True)[:cfg.search_hypotheses]:
        found = _refine(few, template, w, ext / 2, cfg, wide=True)
        if best is None or found.key() > best[0].key():
            best = (found, crop)
    if best is None:
        return None
    return _refine(best[1], template, best[0].pose, ext / 2, cfg)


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


def feature_init(scene: np.ndarray, template, cfg: ObjectTrackConfig,
                 half_extent: np.ndarray | None = None) -> Found | None:
    """Global registration of the template into ``scene`` (N, 3) world points: FPFH
    features, RANSAC over their matches, ICP; scored in the object's box
    (``half_extent`` (3,) metres; default the template's). The best, or None."""
    o3d = _o3d()
    reg = o3d.pipelines.registration
    v = cfg.feature_voxel_m
    if len(scene) < 30:
        return None
    if half_extent is None:
        half_extent = 0.5 * np.ptp(np.asarray(template.points), axis=0)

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
        best = _best(best, _refine(scene, template, np.linalg.inv(guess), half_extent, cfg))
    return best


def keypoint_init(scene: np.ndarray, template, object_pts: np.ndarray,
                  world_pts: np.ndarray, cfg: ObjectTrackConfig,
                  half_extent: np.ndarray | None = None) -> Found:
    """The rigid fit of annotated keypoints (object_pts, world_pts: (K >= 3, 3) metres, the
    template's frame and the world), refined by ICP."""
    a, b = np.asarray(object_pts, float), np.asarray(world_pts, float)
    h = (a - a.mean(0)).T @ (b - b.mean(0))
    r = _so3(h.T)
    guess = np.eye(4)
    guess[:3, :3] = r
    guess[:3, 3] = b.mean(0) - r @ a.mean(0)
    if half_extent is None:
        half_extent = 0.5 * np.ptp(np.asarray(template.points), axis=0)
    return _refine(scene, template, guess, half_extent, cfg)


def _turns() -> list[np.ndarray]:
    """The rescue's start rotations: none, and 45 degrees about each axis both ways."""
    from scipy.spatial.transform import Rotation

    out = [np.eye(3)]
    for axis in np.eye(3):
        for sign in (1, -1):
            out.append(Rotation.from_rotvec(sign * np.pi / 4 * axis).as_matrix())
    return out


def rescue(scene: np.ndarray, template, last: np.ndarray, half_extent: np.ndarray,
           cfg: ObjectTrackConfig, reach_m: float) -> Found | None:
    """Look for a moving object that ICP lost (a swung bag turns tens of degrees between
    frames): starts around ``last`` (4, 4) world_from_object, turned by
    :func:`_turns` about its centre and moved by up to ``reach_m`` along each world axis,
    scored as they are on a subsample of ``scene`` (N, 3); the best few refined by wide
    ICP. The best found, or None."""
    few = _subsample(scene, cfg.search_points, cfg.seed)
    steps = (-reach_m, 0.0, reach_m)
    starts = []
    for r in _turns():
        for dx in steps:
            for dy in steps:
                for dz in steps:
                    w = last.copy()
                    w[:3, :3] = r @ last[:3, :3]
                    w[:3, 3] = last[:3, 3] + (dx, dy, dz)
                    starts.append((score(few, template, w, half_extent, cfg).key(), w))
    best = None
    for _, w in sorted(starts, key=lambda h: h[0], reverse=True)[:cfg.rescue_hypotheses]:
        best = _best(best, _refine(scene, template, w, half_extent, cfg, wide=True))
    return best


def _good(found: Found | None, cfg: ObjectTrackConfig) -> bool:
    return found is not None and found.fitness >= cfg.min_fitness and \
        found.inliers >= cfg.min_points and found.rmse_m <= cfg.max_rmse_m and \
        found.coverage >= cfg.min_coverage


def _initialise(scene: np.ndarray, mesh: ObjectMesh, template, cfg: ObjectTrackConfig,
                near: np.ndarray | None = None) -> Found | None:
    """Resting search, then global registration when that finds nothing good; with
    ``near`` (3,) world, only poses within ``search_radius_m`` of it (a lost object is
    looked for near where it was)."""
    def close(found: Found | None) -> Found | None:
        if found is None or near is None or \
                np.linalg.norm(found.pose[:3, 3] - near) <= cfg.search_radius_m:
            return found
        return None

    found = close(resting_init(scene, mesh, template, cfg, near=near))
    if found is None or found.fitness < cfg.good_fitness:
        crop = scene if near is None else \
            _within(scene, near, cfg.search_radius_m + 0.5 * float(np.linalg.norm(mesh.extent)))
        found = _best(found, close(feature_init(crop, template, cfg,
                                                np.asarray(mesh.extent) / 2)))
    return found


def _crop_radius(half_extent: np.ndarray, cfg: ObjectTrackConfig) -> float:
    """How far from the object's centre scene points are kept (m): its bounding sphere
    (``half_extent`` (3,) m) grown by ``crop_margin_m``."""
    return float(np.linalg.norm(half_extent)) + cfg.crop_margin_m


@dataclass
class _Frame:
    """One frame's result in a pass: ``found`` when the pose is good (tracked), else None;
    ``pose`` (4, 4) world_from_object (the prediction, or NaN, when lost)."""

    found: Found | None
    pose: np.ndarray
    fitness: float
    rmse_m: float
    reinitialised: bool = False

    @property
    def valid(self) -> bool:
        return self.found is not None


class _Pass:
    """The state of one tracking pass through frames in either direction: the last poses
    (constant-velocity prediction), the fitness of the last tracked frames, how long the
    track has been lost and when the next full search runs."""

    def __init__(self, mesh: ObjectMesh, template, cfg: ObjectTrackConfig,
                 search: bool = True):
        self.mesh, self.template, self.cfg = mesh, template, cfg
        self.search = search  # whether a lost object is looked for by _initialise
        self.half = np.asarray(mesh.extent, float) / 2
        self.radius = _crop_radius(self.half, cfg)
        self.recent: list[float] = []  # fitness of the last tracked frames
        self.before: list[float] = []  # their fitness when the track was lost
        self.prev = self.prev2 = None
        self.last_valid = False
        self.wait = self.lost = 0  # frames until the next full search; frames lost in a row
        self.failed = 0  # searches in a row that found nothing

    def start_from(self, found: Found) -> None:
        """Go on from a known good pose (a backward pass from its anchor)."""
        self.prev, self.prev2, self.last_valid = found.pose, None, True
        self.recent = self.before = [found.fitness]

    def good(self, found: Found | None) -> bool:
        """Good in itself, and about as good as the object looked lately (a pose that
        explains much less of it than the last frames did is a wrong one). Poses that ICP
        or the rescue find after a loss are not held to the frames before it, as the
        search's are: a carried container's fitness falls from 0.84 to 0.64 as the hands
        close on it, and so held it was lost for the rest of its take."""
        return _good(found, self.cfg) and (not self.recent or found.fitness >=
                                           self.cfg.drop_ratio * float(np.median(self.recent)))

    def _near(self, found: Found, pred: np.ndarray, slack: float) -> bool:
        cfg = self.cfg
        return np.linalg.norm(found.pose[:3, 3] - pred[:3, 3]) <= cfg.max_jump_m * slack \
            and _angle_deg(found.pose[:3, :3] @ pred[:3, :3].T) <= cfg.max_jump_deg * slack

    def step(self, scene: np.ndarray, keypoints=None) -> _Frame:
        """Track into the next frame's ``scene`` (N, 3) world points."""
        cfg, template, half, mesh = self.cfg, self.template, self.half, self.mesh
        found, reinit, pred = None, False, None
        prev, prev2 = self.prev, self.prev2
        if prev is None:
            if keypoints is not None:
                found = keypoint_init(scene, template, *keypoints, cfg, half)
            elif self.wait <= 0:
                found = _initialise(scene, mesh, template, cfg)
            reinit = self.good(found)
        else:
            pred = prev.copy()
            if prev2 is not None and self.last_valid:  # constant velocity after a tracked frame
                pred[:3, 3] = prev[:3, 3] + (prev[:3, 3] - prev2[:3, 3])
                pred[:3, :3] = _so3((prev[:3, :3] @ prev2[:3, :3].T) @ prev[:3, :3])
            dist = np.linalg.norm(scene - pred[:3, 3], axis=1)
            crop = scene[dist < self.radius]
            if len(crop) >= cfg.min_points:
                slack = 1 if self.last_valid else 2
                found = _refine(crop, template, pred, half, cfg, wide=not self.last_valid)
                if not self._near(found, pred, slack):
                    found = None
                if not self.good(found):  # a sudden move: wide ICP from the last pose and
                    for start in (pred, prev):  # the prediction
                        alt = _refine(crop, template, start, half, cfg, wide=True)
                        if self._near(alt, pred, 2):
                            found = _best(found, alt)
            if not self.good(found) and self.wait <= 0:
                reach = cfg.max_jump_m * min(self.lost + 1, 4)  # it moves on while lost
                near = scene[dist < self.radius + reach]
                if len(near) >= cfg.min_points:
                    alt = rescue(near, template, pred, half, cfg, reach)
                    if alt is not None and self._near(alt, pred, 2 + min(self.lost, 3)):
                        found = _best(found, alt)
            if not self.good(found) and self.wait <= 0 and self.search:
                alt = _initialise(scene, mesh, template, cfg, near=pred[:3, 3])
                if alt is not None and (not self.before or alt.fitness >= cfg.drop_ratio *
                                        float(np.median(self.before))):
                    found = _best(found, alt)
                reinit = self.good(found)
        if self.good(found):
            self.wait = self.lost = self.failed = 0
            self.recent = (self.recent + [found.fitness])[-10:]
            self.before = self.recent
            self.prev2, self.prev, self.last_valid = prev, found.pose, True
            return _Frame(found, found.pose, found.fitness, found.rmse_m, reinit)
        if self.wait <= 0:  # a search ran and failed: wait longer each time
            self.wait = min(cfg.retry_frames * 2 ** self.failed,
                            max(cfg.retry_frames, cfg.retry_max_frames))
            self.failed += 1
        self.wait -= 1
        self.lost += 1
        if self.lost >= cfg.retry_frames:  # lost for a while: the object may look different
            self.recent = []
        if self.lost >= cfg.forget_frames:
            self.before = []
        self.last_valid = False
        if prev is not None:
            self.prev2, self.prev = prev, pred
        return _Frame(None, np.full((4, 4), np.nan) if pred is None else pred,
                      0.0 if found is None else found.fitness, np.nan)


def turned(scene: np.ndarray, template, found: Found, half_extent: np.ndarray,
           cfg: ObjectTrackConfig) -> Found:
    """The best of ``found`` and its half turns about each object axis, refined by wide
    ICP on the ``scene`` (N, 3) points near it (a bag found upside down sits 8-9 cm off
    its centre as well): a global search puts a bag upside down or
    back to front as readily as the right way round (half_extent (3,) m)."""
    from scipy.spatial.transform import Rotation

    centre = found.pose[:3, 3]
    crop = _within(scene, centre, _crop_radius(half_extent, cfg))
    best = found
    for axis in np.eye(3):
        w = found.pose.copy()
        w[:3, :3] = found.pose[:3, :3] @ Rotation.from_rotvec(np.pi * axis).as_matrix()
        best = _best(best, _refine(crop, template, w, half_extent, cfg, wide=True))
    return best


def _clearly_better(a: Found, b: Found | None, margin: float) -> bool:
    """Whether ``a`` explains the object by more than ``margin`` (a share) than ``b``:
    fitness times coverage, both shares. Not :meth:`Found.key`, which counts inliers: a
    wrong pose whose box is full of the person's points has twice the inliers of the
    right one (a carried backpack: 2,683 against 1,082 at fitness 0.56 against 0.95)."""
    return b is None or a.fitness * a.coverage > (1 + margin) * b.fitness * b.coverage


def _drop_below(frames: list[_Frame], k: int, like_tracked) -> None:
    """Mark invalid the forward poses before frame ``k`` that explain the object less than
    the tracked frames did (``like_tracked`` false), back to the first that does or that
    is invalid already: the rest of a wrong track whose later frames a backward pass
    replaced with poses somewhere else (the poses stay, as a lost frame's prediction)."""
    for j in range(k - 1, -1, -1):
        f = frames[j]
        if not f.valid or like_tracked(f.found):
            return
        frames[j] = _Frame(None, f.pose, f.fitness, np.nan)


def _backward(clouds, frames: list[_Frame], mesh: ObjectMesh, template,
              cfg: ObjectTrackConfig) -> None:
    """Mend ``frames`` (the forward pass's, in place) by tracking backward in time.

    Anchors: the last frame, looked for afresh over the whole scene when the forward pass
    lost the object anywhere (with its half turns, :func:`turned`; kept where it explains
    the scene better than the forward pose and about as well as the object was explained
    where it was tracked: a pose on the person explains less of its box), and every frame
    where the forward pass found the object again after losing it, as well. From each
    anchor, latest first, a backward pass fills the frames the forward pass lost and
    replaces poses that explain the object less than the tracked frames did (below the
    floor below) or that it explains clearly better (:func:`_clearly_better`, by
    ``backward_margin``), following the object by ICP and the rescue (no search of the
    wider scene, which is what picks up wrong poses after a loss), until it loses the
    object itself or the forward pass agrees for ``backward_agree`` frames in a row. Where
    it loses the object after replacing forward poses that lay elsewhere (beyond the largest
    frame-to-frame jump: a wrong track), the rest of that wrong track is dropped
    (:func:`_drop_below`): the backpack of the standard session with the model's body sat
    on the person 0.8 m off for 11 frames before the backward pass's reach. Its
    poses are used only where they explain the object as well as the tracked frames did
    (fitness at least ``drop_ratio`` of their median)."""
    last = len(frames) - 1
    if last < 1 or all(f.valid for f in frames):
        return
    seen = [f.fitness for f in frames if f.valid]  # how the object looked where tracked
    floor = cfg.drop_ratio * float(np.median(seen)) if seen else 0.0

    def like_tracked(found: Found | None) -> bool:
        return found is not None and found.fitness >= floor

    fresh = _initialise(clouds[last], mesh, template, cfg)
    if fresh is not None:
        fresh = turned(clouds[last], template, fresh, np.asarray(mesh.extent, float) / 2, cfg)
    if _good(fresh, cfg) and like_tracked(fresh) and \
            _clearly_better(fresh, frames[last].found, cfg.backward_margin):
        frames[last] = _Frame(fresh, fresh.pose, fresh.fitness, fresh.rmse_m, True)
    anchors = {last} | {k for k in range(1, len(frames))
                        if frames[k].valid and not frames[k - 1].valid}
    reached = len(frames)  # the earliest frame a backward pass has looked at
    for a in sorted(anchors, reverse=True):
        if a >= reached or not like_tracked(frames[a].found):
            continue
        back = _Pass(mesh, template, cfg, search=False)  # ICP and the rescue only
        back.start_from(frames[a].found)
        agree, replaced, elsewhere = 0, None, False
        for k in range(a - 1, -1, -1):
            reached = k
            b = back.step(clouds[k])
            if not b.valid:
                if elsewhere:  # the forward track it replaced was a different, wrong one
                    _drop_below(frames, replaced, like_tracked)
                break
            if not like_tracked(b.found):
                continue  # followed, but not to be trusted here
            if not like_tracked(frames[k].found) or _clearly_better(
                    b.found, frames[k].found, cfg.backward_margin):
                elsewhere = frames[k].valid and not back._near(frames[k].found, b.pose, 1)
                frames[k], replaced = b, k
                agree = 0
            else:
                agree += 1
                if agree >= cfg.backward_agree:
                    break


def track_object(clouds, mesh: ObjectMesh, cfg: ObjectTrackConfig | None = None,
                 keypoints: tuple[np.ndarray, np.ndarray] | None = None) -> ObjectTrack:
    """Track through ``clouds`` (a sequence of (N, 3) world points per frame), forward and
    then backward (:func:`_backward`, unless ``cfg.backward`` is off); ``keypoints``:
    (object points, world points), each (K >= 3, 3) metres, annotated in the first
    frame."""
    cfg = cfg or ObjectTrackConfig()
    scenes, frames = [], []
    with open3d_threads(cfg.threads):
        template = template_cloud(mesh, cfg.samples)
        forward = _Pass(mesh, template, cfg)
        for k, scene in enumerate(clouds):  # taken as they come (a generator may make them)
            scenes.append(scene)
            frames.append(forward.step(scene, keypoints if k == 0 else None))
        if cfg.backward:
            _backward(scenes, frames, mesh, template, cfg)
    return ObjectTrack(np.array([f.pose for f in frames]),
                       np.array([f.fitness for f in frames]),
                       np.array([f.rmse_m for f in frames]),
                       np.array([f.valid for f in frames]),
                       [k for k, f in enumerate(frames) if f.reinitialised])
