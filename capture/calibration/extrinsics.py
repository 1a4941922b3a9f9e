"""Extrinsics of every camera from simultaneous board views.

1. **Per view**: the board's pose in each camera that sees it (PnP: IPPE, then
   Levenberg-Marquardt); views with a reprojection error over
   ``max_view_rms_px`` are rejected with the reason.
2. **Pose graph**: the camera with the most views is the reference; the others
   are placed outward from it along shared views (breadth first, the camera
   sharing the most views next), each from the rotation average (quaternion
   eigenvector) and the median translation of its estimates.
3. **Bundle adjustment**: camera and board poses refined together over every
   corner's reprojection error (``scipy.optimize.least_squares`` with a sparse
   Jacobian and a soft-L1 robust loss of 1 px scale); with ``refine_intrinsics``
   each camera's focal lengths and principal point too, under a weak prior on the
   intrinsics calibration (1 % focal, 4 px centre, against 0.2 px corner noise).
   Fixed intrinsics put a lens's error into the extrinsics: a focal length off by
   0.38 % (what 15 close-ups left on one camera of a seeded rig) moves a camera
   2.8 m from the boards by 8 mm; the boards that several cameras see at once pin
   the focal length down.

Poses are 4 x 4, metres: ``ref_from_cam[c]`` maps camera c's points into the
reference camera's frame (OpenCV camera frames: x right, y down, z forward).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from capture.calibration.intrinsics import View
from capture.camera_model import Intrinsics
from core.errors import CaptureError
from core.optional import require


def project(intr_params: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """Rational Brown-Conrady projection.

    intr_params : (N, 12) fx fy cx cy k1..k6 p1 p2 per point; points_cam : (N, 3) metres
    -> (N, 2) pixels
    """
    fx, fy, cx, cy = intr_params[:, 0], intr_params[:, 1], intr_params[:, 2], intr_params[:, 3]
    k1, k2, k3, k4, k5, k6 = (intr_params[:, i] for i in range(4, 10))
    p1, p2 = intr_params[:, 10], intr_params[:, 11]
    x = points_cam[:, 0] / points_cam[:, 2]
    y = points_cam[:, 1] / points_cam[:, 2]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def _params(intr: Intrinsics) -> np.ndarray:
    return np.array([intr.fx, intr.fy, intr.cx, intr.cy, *intr.k, *intr.p])


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.asarray(rvec).ravel()).as_matrix()
    m[:3, 3] = np.asarray(tvec).ravel()
    return m


def _average(poses: list[np.ndarray]) -> np.ndarray:
    """Rotation average (quaternion eigenvector) and median translation."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.stack([p[:3, :3] for p in poses])).as_quat()
    q *= np.sign(q @ q[0])[:, None]
    w, v = np.linalg.eigh(q.T @ q)
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(v[:, -1]).as_matrix()
    m[:3, 3] = np.median(np.stack([p[:3, 3] for p in poses]), axis=0)
    return m


@dataclass
class ExtrinsicsResult:
    """reference : serial of the reference camera; ref_from_cam : serial -> (4, 4);
    board_poses : view -> ref_from_board (4, 4); rms_px : serial -> RMS reprojection over
    its views after adjustment; view_rms_px : serial -> view -> RMS; rejected: views left
    out and why; initial_rms_px : the same before adjustment; intrinsics : the lenses
    the adjustment ended with."""

    reference: str
    ref_from_cam: dict[str, np.ndarray]
    board_poses: dict[str, np.ndarray]
    rms_px: dict[str, float]
    view_rms_px: dict[str, dict[str, float]]
    initial_rms_px: dict[str, float]
    rejected: list[dict] = field(default_factory=list)
    iterations: int = 0
    intrinsics: dict[str, Intrinsics] = field(default_factory=dict)
    """serial -> the lens after adjustment (the input's when not refined)."""


def board_in_camera(view: View, intr: Intrinsics) -> tuple[np.ndarray, float]:
    """cam_from_board (4, 4) and the view's RMS reprojection error (px)."""
    cv2 = require("cv2", "calibration", "opencv-contrib-python-headless")
    k, d = intr.matrix, intr.dist
    ok, rvec, tvec = cv2.solvePnP(view.obj, view.img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(view.obj, view.img, k, d)
    rvec, tvec = cv2.solvePnPRefineLM(view.obj, view.img, k, d, rvec, tvec)
    px, _ = cv2.projectPoints(view.obj, rvec, tvec, k, d)
    rms = float(np.sqrt(np.mean(np.sum((px.reshape(-1, 2) - view.img) ** 2, axis=1))))
    return _pose(rvec, tvec), rms


PRIOR_FOCAL = 0.01
"""Prior standard deviation of a focal length in the adjustment (share of it)."""
PRIOR_CENTRE_PX = 4.0
"""Prior standard deviation of the principal point (px)."""
PRIOR_STD_SCALE = 3.0
"""The prior of a lens calibrated from close-ups: this many times the standard deviations
its calibration reports (those come from the Jacobian and understate the error: on a
seeded rig one camera's focal length was 0.38 % off against a reported 0.14 %)."""
CORNER_NOISE_PX = 0.2
"""Corner detection noise the priors are weighed against (px)."""


def calibrate_extrinsics(views: dict[str, dict[str, View]], intrinsics: dict[str, Intrinsics],
                         max_view_rms_px: float = 2.0, folders: dict[str, str] | None = None,
                         refine_intrinsics: bool = False,
                         intrinsics_std: dict[str, tuple[float, ...]] | None = None
                         ) -> ExtrinsicsResult:
    """views : serial -> view name -> detected board (the same name is the same moment
    in every camera); intrinsics : serial -> lens at the images' size;
    refine_intrinsics : adjust focal lengths and principal points too, each under a
    prior of ``PRIOR_STD_SCALE`` times its ``intrinsics_std`` (serial -> fx, fy, cx, cy
    standard deviations in px, from the intrinsics calibration); with
    ``intrinsics_std`` given, only those lenses are refined (a factory or file lens is
    kept as it is), else every lens under :data:`PRIOR_FOCAL` and
    :data:`PRIOR_CENTRE_PX`."""
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix
    from scipy.spatial.transform import Rotation

    folders = folders or {}
    rejected: list[dict] = []
    cam_from_board: dict[str, dict[str, np.ndarray]] = {}
    for serial, vs in views.items():
        cam_from_board[serial] = {}
        for name, v in vs.items():
            pose, rms = board_in_camera(v, intrinsics[serial])
            if rms > max_view_rms_px:
                rejected.append({"camera": serial, "view": name,
                                 "reason": f"PnP reprojection {rms:.2f} px over "
                                           f"{max_view_rms_px} px"})
                continue
            cam_from_board[serial][name] = pose
    for serial, poses in cam_from_board.items():
        if not poses:
            raise CaptureError("calibration", "the board was detected in none of its "
                               "calibration images", serial, folders.get(serial))
    serials = list(cam_from_board)
    seen_by = defaultdict(list)
    for s in serials:
        for name in cam_from_board[s]:
            seen_by[name].append(s)
    shared = [n for n, cams in seen_by.items() if len(cams) >= 2]
    for n, cams in seen_by.items():
        if len(cams) < 2:
            rejected.append({"camera": cams[0], "view": n,
                             "reason": "seen by no other camera"})
    reference = max(serials, key=lambda s: (len(cam_from_board[s]), -serials.index(s)))
    ref_from_cam = {reference: np.eye(4)}
    while len(ref_from_cam) < len(serials):
        best, best_n = None, 0
        for s in serials:
            if s in ref_from_cam:
                continue
            n = sum(1 for v in shared if s in seen_by[v] and
                    any(p in seen_by[v] for p in ref_from_cam))
            if n > best_n:
                best, best_n = s, n
        if best is None:
            lost = [s for s in serials if s not in ref_from_cam]
            raise CaptureError("calibration", "shares no board view with the calibrated "
                               f"cameras {sorted(ref_from_cam)}", lost[0], folders.get(lost[0]))
        est = [ref_from_cam[p] @ cam_from_board[p][v] @ np.linalg.inv(cam_from_board[best][v])
               for v in shared if best in seen_by[v] for p in seen_by[v] if p in ref_from_cam]
        ref_from_cam[best] = _average(est)
    board0 = {v: _average([ref_from_cam[s] @ cam_from_board[s][v] for s in seen_by[v]])
              for v in shared}

    # observations
    cam_index = {s: i for i, s in enumerate(serials)}
    view_index = {v: i for i, v in enumerate(shared)}
    obs_c, obs_b, pts, img, prm = [], [], [], [], []
    for s in serials:
        for v in shared:
            if v not in cam_from_board[s]:
                continue
            view = views[s][v]
            n = len(view.obj)
            obs_c.append(np.full(n, cam_index[s]))
            obs_b.append(np.full(n, view_index[v]))
            pts.append(view.obj.astype(np.float64))
            img.append(view.img.astype(np.float64))
            prm.append(np.tile(_params(intrinsics[s]), (n, 1)))
    obs_c, obs_b = np.concatenate(obs_c), np.concatenate(obs_b)
    pts, img, prm = np.concatenate(pts), np.concatenate(img), np.concatenate(prm)
    free = [s for s in serials if s != reference]
    free_index = {s: i for i, s in enumerate(free)}
    nc, nb = len(free), len(shared)
    refined = [] if not refine_intrinsics else serials if intrinsics_std is None else \
        [s for s in serials if intrinsics_std.get(s) is not None]
    ni = len(refined)
    lens_of = np.array([cam_index[s] for s in refined], int)  # refined lens -> camera
    base = np.stack([_params(intrinsics[s])[:4] for s in serials])  # fx fy cx cy
    prior_sd = np.concatenate([PRIOR_FOCAL * base[lens_of, :2], np.full((ni, 2),
                                                                        PRIOR_CENTRE_PX)],
                              axis=1)
    for i, s in enumerate(refined):
        if intrinsics_std is not None:
            prior_sd[i] = np.maximum(PRIOR_STD_SCALE * np.asarray(intrinsics_std[s][:4],
                                                                  float), 1e-3)

    def pack(ref_from, boards):
        x = []
        for s in free:
            m = np.linalg.inv(ref_from[s])  # cam_from_ref
            x += [*Rotation.from_matrix(m[:3, :3]).as_rotvec(), *m[:3, 3]]
        for v in shared:
            m = boards[v]
            x += [*Rotation.from_matrix(m[:3, :3]).as_rotvec(), *m[:3, 3]]
        return np.array(x + [0.0] * (4 * ni))

    def unpack(x):
        cams = x[: 6 * nc].reshape(nc, 6)
        brd = x[6 * nc:6 * (nc + nb)].reshape(nb, 6)
        rc = np.tile(np.eye(3), (len(serials), 1, 1))
        tc = np.zeros((len(serials), 3))
        for s, i in free_index.items():
            rc[cam_index[s]] = Rotation.from_rotvec(cams[i, :3]).as_matrix()
            tc[cam_index[s]] = cams[i, 3:]
        rb = Rotation.from_rotvec(brd[:, :3]).as_matrix()
        return rc, tc, rb, brd[:, 3:]

    def lens_delta(x):
        """(cameras, 4) pixels added to fx fy cx cy (zero for the lenses kept fixed)."""
        out = np.zeros((len(serials), 4))
        if ni:
            out[lens_of] = x[6 * (nc + nb):].reshape(ni, 4)
        return out

    def residuals(x):
        rc, tc, rb, tb = unpack(x)
        p_ref = np.einsum("nij,nj->ni", rb[obs_b], pts) + tb[obs_b]
        p_cam = np.einsum("nij,nj->ni", rc[obs_c], p_ref) + tc[obs_c]
        delta = lens_delta(x)
        if not ni:
            return (project(prm, p_cam) - img).ravel()
        lens = prm.copy()
        lens[:, :4] += delta[obs_c]
        prior = (CORNER_NOISE_PX * delta[lens_of] / prior_sd).ravel()
        return np.concatenate([(project(lens, p_cam) - img).ravel(), prior])

    sparsity = lil_matrix((2 * len(pts) + 4 * ni, 6 * (nc + nb) + 4 * ni), dtype=int)
    for c, cam in enumerate(lens_of):
        rows_all = np.arange(len(pts))[obs_c == cam]
        for k in range(4):
            for r in (0, 1):
                sparsity[2 * rows_all + r, 6 * (nc + nb) + 4 * c + k] = 1
            sparsity[2 * len(pts) + 4 * c + k, 6 * (nc + nb) + 4 * c + k] = 1
    rows = np.arange(len(pts))
    for k in range(6):
        for r in (0, 1):
            sparsity[2 * rows + r, 6 * nc + 6 * obs_b + k] = 1
    for s, i in free_index.items():
        sel = rows[obs_c == cam_index[s]]
        for k in range(6):
            for r in (0, 1):
                sparsity[2 * sel + r, 6 * i + k] = 1
    x0 = pack(ref_from_cam, board0)
    r0 = residuals(x0)[:2 * len(pts)].reshape(-1, 2)
    sol = least_squares(residuals, x0, jac_sparsity=sparsity, loss="soft_l1", f_scale=1.0,
                        x_scale="jac", method="trf", max_nfev=200)
    r1 = sol.fun[:2 * len(pts)].reshape(-1, 2)
    delta = lens_delta(sol.x)
    lenses = {}
    for s in serials:
        fx, fy, cx, cy = base[cam_index[s]] + delta[cam_index[s]]
        lenses[s] = Intrinsics(intrinsics[s].width, intrinsics[s].height, float(fx), float(fy),
                               float(cx), float(cy), tuple(intrinsics[s].k),
                               tuple(intrinsics[s].p))
    rc, tc, rb, tb = unpack(sol.x)
    out_cams = {}
    for s in serials:
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rc[cam_index[s]], tc[cam_index[s]]
        out_cams[s] = np.linalg.inv(m)
    boards = {}
    for v, i in view_index.items():
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rb[i], tb[i]
        boards[v] = m

    def rms(res, sel):
        return float(np.sqrt(np.mean(np.sum(res[sel] ** 2, axis=1)))) if sel.any() else 0.0

    view_rms = {s: {v: rms(r1, (obs_c == cam_index[s]) & (obs_b == i))
                    for v, i in view_index.items() if v in cam_from_board[s]} for s in serials}
    return ExtrinsicsResult(reference, out_cams, boards,
                            {s: rms(r1, obs_c == cam_index[s]) for s in serials}, view_rms,
                            {s: rms(r0, obs_c == cam_index[s]) for s in serials}, rejected,
                            int(sol.nfev), lenses)
