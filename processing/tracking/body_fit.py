"""Body fitting: the body model (stand-in or SMPL) fitted to every frame's human points.

The human points are the fused foreground with the object's points taken out
(those near the template at its tracked pose). Per take:

1. **Start**: the suit's joint rotations (:mod:`processing.tracking.imu_body`) give
   every frame's pose up to the heading between the suit's world and the rig's;
   twelve headings are tried on a few frames (body placed on the points'
   centroid, scored by point-to-skin distance); the best is refined together with
   the body shape (betas) and the frames' translations, from between it and its
   neighbour where the two best are neighbours (:func:`start_headings`), else the
   two best are refined and the better kept (front and back look alike).
2. **Per frame**, in batches of consecutive frames (warm-started from the
   previous batch; frames without suit data start from the nearest frame that
   has it): global orientation, 21 joint rotations and translation minimise

   - a robust (Geman-McClure) point-to-surface distance from the human points to
     the skin (nearest skin vertex, point-to-plane along its normal, found again
     each round),
   - the IMU orientation term: chordal distance between the fitted global joint
     rotations and the suit's (turned by the heading),
   - a pose prior (small joint rotations), and
   - temporal smoothness (joint accelerations, across batch borders too),

   with L-BFGS (scipy's, on torch's gradients: :mod:`processing.tracking.lbfgs`).

Everything is in the calibrated world: metres, y up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.body import BodyModel
from core.config import option
from core.errors import CaptureError
from core.mesh import ObjectMesh
from core.optional import require
from core.rotations import matrix_to_axis_angle
from processing.tracking.imu_body import local_rotations, rot_y
from processing.tracking.lbfgs import minimize

NUM = 22


@dataclass
class BodyFitConfig:
    """Body fitting weights and sizes."""

    points: int = option(500, "human points per frame used by the fit")
    object_margin_m: float = option(0.03, "points this close to the tracked object are its")
    batch: int = option(50, "frames fitted together")
    rounds: int = option(3, "correspondence rounds per batch")
    iterations: int = option(12, "L-BFGS iterations per round")
    robust_m: float = option(0.03, "scale of the robust point-to-surface kernel (m)")
    w_imu: float = option(0.02, "weight of the IMU orientation term")
    w_prior: float = option(1e-4, "weight of the pose prior")
    w_smooth: float = option(0.05, "weight of the joint acceleration term (per m/frame^2)")
    w_bones: float = option(100.0, "weight of the suit's segment lengths in the body "
                            "shape (per m^2)")
    w_floor: float = option(1000.0, "weight of the lowest foot point on the floor (per m^2)")
    start_frames: int = option(6, "frames used to find the heading and the body shape")
    seed: int = option(0, "seed of the point subsampling")


@dataclass
class BodyFit:
    """A take's fitted body (T frames).

    poses : (T, 66) axis-angle radians, 22 SMPL body joints, calibrated world
    trans : (T, 3) metres, world; betas : (S,) shape; heading_rad : suit-to-rig yaw
    residual_m : (T,) median point-to-skin distance; points : (T,) human points
    imu_error_deg : (T,) mean angle between fitted and suit joint rotations (NaN: no suit)
    """

    poses: np.ndarray
    trans: np.ndarray
    betas: np.ndarray
    heading_rad: float
    residual_m: np.ndarray
    points: np.ndarray
    imu_error_deg: np.ndarray


def human_points(points: np.ndarray, world_from_object: np.ndarray, mesh: ObjectMesh,
                 margin_m: float, floor_m: float = 0.03, radius_m: float = 1.0) -> np.ndarray:
    """The person's points of a frame's fused foreground.

    points : (N, 3) metres, calibrated world (y up, floor y = 0). Dropped: points within
    ``margin_m`` of the object's surface (world_from_object (4, 4); NaN: not tracked),
    points below ``floor_m`` (the floor's depth noise that background subtraction lets
    through) and points farther than ``radius_m`` horizontally from the median of the
    points above 0.3 m (stray foreground elsewhere in the room).
    """
    if len(points) == 0:
        return points
    points = points[points[:, 1] > floor_m]
    if np.isfinite(world_from_object).all() and len(points):
        r, t = world_from_object[:3, :3], world_from_object[:3, 3]
        local = (points - t) @ r
        # only points in the mesh's box grown by the margin can lie within it
        lo, hi = mesh.vertices.min(axis=0) - margin_m, mesh.vertices.max(axis=0) + margin_m
        near = np.flatnonzero(((local >= lo) & (local <= hi)).all(axis=1))
        keep = np.ones(len(points), bool)
        if len(near):
            keep[near] = mesh.closest(local[near])[0] > margin_m
        points = points[keep]
    high = points[points[:, 1] > 0.3]
    if len(high):
        c = np.median(high[:, [0, 2]], axis=0)
        points = points[np.linalg.norm(points[:, [0, 2]] - c, axis=1) < radius_m]
    return points


def _sample(clouds: list[np.ndarray], n: int, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray]:
    """(T, n, 3) points and (T, n) weights (0 pads frames with fewer points)."""
    pts = np.zeros((len(clouds), n, 3))
    w = np.zeros((len(clouds), n))
    for k, c in enumerate(clouds):
        if len(c) == 0:
            continue
        idx = rng.choice(len(c), n, replace=False) if len(c) > n else np.arange(len(c))
        pts[k, :len(idx)], w[k, :len(idx)] = c[idx], 1.0
        pts[k, len(idx):] = c[idx[0]]
    return pts, w


class _Skin:
    """Vertex normals of posed meshes (a sparse vertex-face incidence)."""

    def __init__(self, faces: np.ndarray, v: int):
        from scipy import sparse

        f = faces.shape[0]
        rows = faces.ravel()
        cols = np.repeat(np.arange(f), 3)
        self.faces = faces
        self.incidence = sparse.csr_matrix((np.ones(3 * f), (rows, cols)), shape=(v, f))

    def normals(self, verts: np.ndarray) -> np.ndarray:
        """(B, V, 3) -> (B, V, 3) unit vertex normals."""
        f = self.faces
        fn = np.cross(verts[:, f[:, 1]] - verts[:, f[:, 0]], verts[:, f[:, 2]] - verts[:, f[:, 0]])
        b, nf = fn.shape[:2]
        vn = (self.incidence @ fn.transpose(1, 0, 2).reshape(nf, b * 3)).reshape(-1, b, 3)
        vn = vn.transpose(1, 0, 2)
        return vn / np.maximum(np.linalg.norm(vn, axis=-1, keepdims=True), 1e-12)


def _correspond(verts: np.ndarray, normals: np.ndarray, pts: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest skin vertex of every point: ((B, N) vertex ids, (B, N) distances)."""
    from scipy.spatial import cKDTree

    ids = np.zeros(pts.shape[:2], np.int64)
    dist = np.zeros(pts.shape[:2])
    for k in range(len(pts)):
        dist[k], ids[k] = cKDTree(verts[k]).query(pts[k])
    return ids, dist


class BodyFitter:
    """Fits a body model to human points; see the module docstring."""

    def __init__(self, model: BodyModel, cfg: BodyFitConfig):
        self.torch = require("torch", "body fitting")
        # the fit turns the 22 body joints only: the model cut to them poses the same skin
        # and walks 22 joints instead of 52 (SMPL-H, the stand-in)
        self.model = model.body_only
        self.cfg = cfg
        self.skin = _Skin(model.faces, model.num_vertices)
        self.parents = model.parents[:NUM]
        dom = np.argmax(model.weights, axis=1)
        self.feet = self.torch.as_tensor(np.flatnonzero(np.isin(dom, (7, 8, 10, 11))))

    # ------------------------------------------------------------- posing
    def _forward(self, pose, betas, trans):
        out = self.model.forward(pose, betas, trans)
        return out.vertices, out.joints[:, :NUM], out.transforms[:, :NUM, :3, :3]

    def _forward_at(self, pose, betas, trans, ids):
        """The skin at each frame's vertices ``ids`` (B, K) only, with the joints and their
        global rotations: what the L-BFGS rounds differentiate (a fifth of the skin)."""
        kin = self.model.kinematics(pose, betas, trans)
        return (self.model.skin_at(kin, ids), kin.transforms[:, :NUM, :3, 3],
                kin.transforms[:, :NUM, :3, :3])

    def _data_term(self, v, pts, w, n):
        """v, n : (B, N, 3) the skin points and normals matched to pts (B, N, 3)."""
        b = v.shape[0]
        d = pts - v
        r2 = (d * n).sum(-1) ** 2 + 0.1 * (d * d).sum(-1)
        s2 = self._scale ** 2
        return ((r2 / (r2 + s2)) * w).sum() / max(float(w.sum()), 1.0) * b

    def _rounds(self, params, closure_terms, pts_np, pts, w, betas, rounds=None):
        """Alternate correspondences and L-BFGS on ``params``; returns the last loss.
        The robust kernel's scale shrinks from 4 times ``robust_m`` to ``robust_m``
        over the rounds (a wide basin first, then outlier rejection)."""
        torch = self.torch
        loss = float("nan")
        rounds = rounds or self.cfg.rounds
        for r in range(rounds):
            self._scale = self.cfg.robust_m * 4.0 ** (1 - r / max(rounds - 1, 1))
            with torch.no_grad():
                verts, _, _ = self._forward(*closure_terms["pose"](), betas,
                                            closure_terms["trans"]())
                vn = verts.numpy()
                normals = self.skin.normals(vn)
                ids, _ = _correspond(vn, normals, pts_np)
            n = ids.shape[1]
            # the matched vertices of each frame, then the feet's
            at = torch.cat([torch.from_numpy(ids), self.feet.expand(len(ids), -1)], 1)
            normals_t = torch.from_numpy(np.take_along_axis(
                normals, ids[..., None], 1).astype(np.float32))

            def closure(at=at, normals_t=normals_t, n=n):
                verts, joints, rots = self._forward_at(*closure_terms["pose"](), betas,
                                                       closure_terms["trans"](), at)
                loss = self._data_term(verts[:, :n], pts, w, normals_t)
                loss = loss + closure_terms["extra"](joints, rots)
                # the feet stand on the floor (y = 0): the lowest foot point on it
                low = verts[:, n:, 1].min(dim=1).values
                return loss + self.cfg.w_floor * (low ** 2).sum()

            loss = minimize(params, closure, self.cfg.iterations)
        return loss

    # ------------------------------------------------------------- start
    def start(self, pts: np.ndarray, w: np.ndarray, imu_local: np.ndarray,
              imu_root: np.ndarray, frames: np.ndarray, bones: np.ndarray | None = None
              ) -> tuple[float, np.ndarray, np.ndarray]:
        """Heading (rad), betas (S,) and translations (K, 3) on ``frames``.

        pts : (T, N, 3), w : (T, N); imu_local : (T, 22, 3) local axis-angle (root zero);
        imu_root : (T, 3, 3) suit-world root rotations; bones : (21,) metres, the suit's
        segment lengths (joint j to its parent), or None.
        """
        from scipy.spatial import cKDTree

        k = frames
        scores, shifts = [], {}
        for yaw in np.radians(np.arange(0, 360, 30)):
            pose = imu_local[k].copy()
            pose[:, 0] = matrix_to_axis_angle(rot_y(yaw) @ imu_root[k])
            verts = self.model.forward(pose.reshape(len(k), -1)).vertices
            score, found = 0.0, []
            for i, f in enumerate(k):
                p = pts[f, w[f] > 0]
                tree = cKDTree(verts[i])
                shift = p.mean(0) - verts[i].mean(0)
                for _ in range(6):  # translation-only ICP
                    d, j = tree.query(p - shift)
                    near = d < 0.15
                    shift = shift + (p[near] - shift - verts[i][j[near]]).mean(0)
                score += float(np.minimum(tree.query(p - shift)[0], 0.1).mean())
                found.append(shift)
            scores.append((score, yaw))
            shifts[yaw] = np.array(found)
        best = None
        for yaw0, shift in start_headings(scores, shifts):
            res = self._start_refine(pts, w, imu_local, imu_root, k, yaw0, shift, bones)
            if best is None or res[0] < best[0]:
                best = res
        return best[1:]

    def _start_refine(self, pts, w, imu_local, imu_root, k, yaw0, shifts, bones):
        torch = self.torch
        f32 = torch.float32
        yaw = torch.tensor([yaw0], dtype=f32, requires_grad=True)
        betas = torch.zeros(self.model.num_betas, dtype=f32, requires_grad=True)
        trans0 = shifts
        trans = torch.tensor(trans0, dtype=f32, requires_grad=True)
        local = torch.tensor(imu_local[k, 1:], dtype=f32)
        root_imu = torch.tensor(imu_root[k], dtype=f32)
        pts_t = torch.tensor(pts[k], dtype=f32)
        w_t = torch.tensor(w[k], dtype=f32)

        def pose():
            root = matrix_to_axis_angle(rot_y(yaw[0]) @ root_imu)
            return (torch.cat([root[:, None], local], 1),)

        parents = torch.as_tensor(self.parents[1:])
        bones_t = None if bones is None else torch.tensor(bones, dtype=f32)

        def extra(j, r):
            loss = 1e-3 * (betas ** 2).sum()
            if bones_t is not None:  # the suit's segment lengths
                length = torch.linalg.norm(j[:, 1:] - j[:, parents], dim=-1)
                loss = loss + self.cfg.w_bones * ((length - bones_t) ** 2).sum()
            return loss

        loss = self._rounds([yaw, betas, trans], {
            "pose": pose, "trans": lambda: trans, "extra": extra}, pts[k], pts_t, w_t, betas,
            rounds=self.cfg.rounds + 2)
        return loss, float(yaw.detach()[0]), betas.detach().numpy().astype(np.float64), \
            trans.detach().numpy().astype(np.float64)

    # ------------------------------------------------------------- batches
    def fit_batch(self, pts, w, init_pose, init_trans, betas, target_rot, target_w,
                  prev_joints):
        """One batch: (B, N, 3) points, (B, N) weights, (B, 22, 3) start poses, (B, 3)
        start translations, (S,) betas, (B, 22, 3, 3) suit rotations in the rig's world
        with (B,) weights (0: no suit), (2, 22, 3) fitted joints of the two frames before
        (or None). Returns poses (B, 22, 3), trans (B, 3), joints (B, 22, 3), rotations."""
        torch = self.torch
        f32 = torch.float32
        pose = torch.tensor(init_pose, dtype=f32, requires_grad=True)
        trans = torch.tensor(init_trans, dtype=f32, requires_grad=True)
        betas_t = torch.tensor(betas, dtype=f32)
        target = torch.tensor(target_rot, dtype=f32)
        tw = torch.tensor(target_w, dtype=f32)
        prev = None if prev_joints is None else torch.tensor(prev_joints, dtype=f32)
        cfg = self.cfg

        def extra(joints, rots):
            imu = ((rots - target) ** 2).sum((-1, -2)).sum(-1)
            loss = cfg.w_imu * (imu * tw).sum()
            loss = loss + cfg.w_prior * (pose[:, 1:] ** 2).sum()
            seq = joints if prev is None else torch.cat([prev, joints], 0)
            if seq.shape[0] >= 3:
                acc = seq[2:] - 2 * seq[1:-1] + seq[:-2]
                loss = loss + cfg.w_smooth * 1e3 * (acc ** 2).sum()
            return loss

        self._rounds([pose, trans], {"pose": lambda: (pose,), "trans": lambda: trans,
                                     "extra": extra},
                     pts, torch.tensor(pts, dtype=f32), torch.tensor(w, dtype=f32), betas_t)
        with torch.no_grad():
            verts, joints, rots = self._forward(pose, betas_t, trans)
        return (pose.detach().numpy().astype(np.float64),
                trans.detach().numpy().astype(np.float64),
                joints.numpy().astype(np.float64), rots.numpy().astype(np.float64),
                verts.numpy())


def start_headings(scores: list[tuple[float, float]], shifts: dict[float, np.ndarray]
                   ) -> list[tuple[float, np.ndarray]]:
    """Where the start's refinement begins: (heading rad, translations (K, 3)) pairs.

    scores : (score, heading) of the coarse headings, evenly spaced over the circle;
    shifts : each heading's translations. When the two best are neighbours, they lie
    either side of one minimum, and both refinements end at the same heading. So
    there is one start, at the vertex of the parabola through the best and its two
    neighbours (with the best one's translations). Otherwise, as with
    front and back, which look alike, both are refined and the better one is kept.
    """
    ranked = sorted(scores)
    step = 2 * np.pi / len(scores)
    (s0, y0), (_, y1) = ranked[0], ranked[1]
    gap = abs(np.angle(np.exp(1j * (y1 - y0))))
    if gap > 1.5 * step:
        return [(y0, shifts[y0]), (y1, shifts[y1])]
    n = len(scores)
    by = {round(y / step) % n: sc for sc, y in scores}  # grid index -> score
    i = round(y0 / step) % n
    lo, hi = by[(i - 1) % n], by[(i + 1) % n]
    curve = lo - 2 * s0 + hi
    offset = 0.0 if curve <= 0 else float(np.clip(0.5 * (lo - hi) / curve, -0.5, 0.5))
    return [(y0 + offset * step, shifts[y0])]


def fit_bodies(clouds: list[np.ndarray], model: BodyModel, cfg: BodyFitConfig,
               imu_rot: np.ndarray | None = None, imu_valid: np.ndarray | None = None,
               imu_pos: np.ndarray | None = None, progress=None) -> BodyFit:
    """Fit ``model`` to a take's human points.

    clouds : T arrays (N_t, 3) metres, calibrated world (y up), the human points
    imu_rot : (T, 22, 3, 3) global SMPL joint rotations from the suit, suit world (y up)
    imu_valid : (T,) bool, frames with suit data
    imu_pos : (T, 22, 3) metres, suit world (y up), the SMPL joints' segment positions
        (segment lengths for the body shape, pelvis motion for the start of each frame)
    """
    from scipy.spatial import cKDTree

    torch = require("torch", "body fitting")
    torch.manual_seed(cfg.seed)
    t = len(clouds)
    rng = np.random.default_rng(cfg.seed)
    pts, w = _sample(clouds, cfg.points, rng)
    fitter = BodyFitter(model, cfg)
    if imu_rot is None or imu_valid is None or not np.any(imu_valid):
        raise CaptureError("body fitting", "the suit's orientations are needed on some frames")
    valid = np.asarray(imu_valid, bool) & (w.sum(1) > 50)
    # every frame borrows the suit rotations of the nearest frame that has them
    vidx = np.flatnonzero(valid)
    near = vidx[np.abs(np.arange(t)[:, None] - vidx[None]).argmin(axis=1)]
    rot = imu_rot[near]
    local = matrix_to_axis_angle(local_rotations(rot, model.parents[:NUM]))
    local[:, 0] = 0.0
    start = vidx[np.linspace(0, len(vidx) - 1, min(cfg.start_frames, len(vidx))).astype(int)]
    bones = None
    if imu_pos is not None:
        p = imu_pos[valid]
        bones = np.median(np.linalg.norm(p[:, 1:] - p[:, model.parents[1:NUM]], axis=-1), 0)
    yaw, betas, start_trans = fitter.start(pts, w, local, rot[:, 0], start, bones)
    target = rot_y(yaw) @ rot
    init = local.copy()
    init[:, 0] = matrix_to_axis_angle(target[:, 0])
    # translation start: the suit's pelvis motion (else the points' centroid) plus the
    # start frames' mean offset
    cloud = np.stack([pts[k, w[k] > 0].mean(0) if w[k].any() else np.zeros(3)
                      for k in range(t)])
    centroid = cloud + (start_trans - cloud[start]).mean(0)
    if imu_pos is not None:
        suit = imu_pos[:, 0] @ rot_y(yaw).T
        centroid[valid] = suit[valid] + (start_trans - suit[start]).mean(0)
    offset = np.zeros(3)
    poses = np.zeros((t, NUM, 3))
    trans = np.zeros((t, 3))
    joints = np.zeros((t, NUM, 3))
    rots = np.zeros((t, NUM, 3, 3))
    residual = np.full(t, np.nan)
    prev = None
    last_delta = None
    for a in range(0, t, cfg.batch):
        b = min(t, a + cfg.batch)
        sl = slice(a, b)
        p0 = init[sl].copy()
        t0 = centroid[sl] + offset
        if last_delta is not None:  # warm start: keep the previous batch's correction
            t0 = t0 + last_delta
        p, tr, jo, ro, verts = fitter.fit_batch(pts[sl], w[sl], p0, t0, betas, target[sl],
                                                valid[sl].astype(float), prev)
        poses[sl], trans[sl], joints[sl], rots[sl] = p, tr, jo, ro
        last_delta = (tr - (centroid[sl] + offset)).mean(0)
        prev = jo[-2:]
        for i, k in enumerate(range(a, b)):
            sel = w[k] > 0
            if sel.any():
                residual[k] = float(np.median(cKDTree(verts[i]).query(pts[k, sel])[0]))
        if progress:
            progress(b - a)
    cosang = (np.einsum("tjab,tjab->tj", rots, target) - 1) / 2
    err = np.degrees(np.arccos(np.clip(cosang, -1, 1))).mean(axis=1)
    err[~np.asarray(imu_valid, bool)] = np.nan
    return BodyFit(poses.reshape(t, -1), trans, betas, yaw, residual, w.sum(1), err)
