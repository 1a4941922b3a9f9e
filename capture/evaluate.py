"""Compare what the capture stages found with a simulated session's ``ground_truth/``
(``forcekit evaluate-capture``): how a rig setup is validated in simulation before
a real capture day. Only this module reads the ground truth.

Extrinsics are compared after the one alignment the world frame leaves free:
a rotation about the vertical and a translation (the calibrated world's heading
and origin are conventions; its up axis and floor are not), fitted to the
camera centres. The up axis is compared without any alignment.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from capture.camera_model import pose_from_json
from core.errors import ConfigError

KEYS = ("focal_error_pct", "reprojection_rms_px", "camera_position_error_mm",
        "camera_rotation_error_deg", "up_axis_error_deg", "sync_offset_error_ms",
        "sync_drift_error_ppm", "object_translation_error_cm", "object_rotation_error_deg",
        "body_mpjpe_cm", "body_mpjpe_fit_only_cm", "body_jitter_m_s2",
        "body_jitter_fit_only_m_s2", "contact_f1", "force_error_pct")
MOVING_M_S = 0.05
"""A ground-truth object faster than this moves (where force is compared)."""


def align_yaw(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(4, 4) rotation about +y and translation taking points ``src`` (N, 3) onto
    ``dst`` in the least-squares sense."""
    a, b = src - src.mean(axis=0), dst - dst.mean(axis=0)
    # maximise sum over points of (R a) . b with R about y: angle from the xz cross terms
    s = np.sum(a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2])
    c = np.sum(a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2])
    t = np.arctan2(s, c)
    r = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = dst.mean(axis=0) - r @ src.mean(axis=0)
    return m


def evaluate_calibration(session: Path, calibrated: Path | None = None) -> dict:
    """Calibration errors per camera and the worst of each (the JSON keys of
    :data:`KEYS`)."""
    session = Path(session)
    truth_path = session / "ground_truth" / "truth.json"
    if not truth_path.is_file():
        raise ConfigError(f"{session}: no ground_truth/truth.json (only simulated sessions "
                          "can be evaluated)")
    calibrated = Path(calibrated) if calibrated else session / "calibrated"
    if not (calibrated / "rig.json").is_file():
        raise ConfigError(f"{calibrated}: no calibrated rig.json; run forcekit calibrate "
                          f"--session {session} first")
    truth = {c["serial"]: c for c in json.loads(truth_path.read_text())["cameras"]}
    rig = {c["serial"]: c for c in json.loads((calibrated / "rig.json").read_text())["cameras"]}
    report = json.loads((calibrated / "calibration_report.json").read_text())
    serials = [s for s in rig if s in truth]
    est = {s: pose_from_json(rig[s]["world_from_camera"]) for s in serials}
    tru = {s: pose_from_json(truth[s]["world_from_camera"]) for s in serials}
    align = align_yaw(np.stack([est[s][:3, 3] for s in serials]),
                      np.stack([tru[s][:3, 3] for s in serials]))
    per = {}
    for s in serials:
        e, t = rig[s]["color"], truth[s]["color"]
        focal = 100 * max(abs(e["fx"] - t["fx"]) / t["fx"], abs(e["fy"] - t["fy"]) / t["fy"])
        a = align @ est[s]
        pos = 1000 * float(np.linalg.norm(a[:3, 3] - tru[s][:3, 3]))
        dr = a[:3, :3].T @ tru[s][:3, :3]
        rot = float(np.degrees(np.arccos(np.clip((np.trace(dr) - 1) / 2, -1, 1))))
        up_e, up_t = est[s][1, :3], tru[s][1, :3]  # world +y in the camera frame
        up = float(np.degrees(np.arccos(np.clip(up_e @ up_t, -1, 1))))
        cam = report["cameras"].get(s, {})
        per[s] = {"focal_error_pct": focal, "principal_point_error_px": float(np.hypot(
            e["cx"] - t["cx"], e["cy"] - t["cy"])),
            "reprojection_rms_px": cam.get("extrinsics_rms_px"),
            "intrinsics_rms_px": cam.get("intrinsics", {}).get("rms_px"),
            "camera_position_error_mm": pos, "camera_rotation_error_deg": rot,
            "up_axis_error_deg": up, "views_used": cam.get("views_used"),
            "accelerometer_vs_floor_deg": cam.get("accelerometer_vs_floor_deg")}
    out = {}
    for key in KEYS[:5]:
        vals = [v[key] for v in per.values() if v[key] is not None]
        out[key] = round(float(max(vals)), 4) if vals else None
    out["cameras"] = {s: {k: (round(v, 4) if isinstance(v, float) else v)
                          for k, v in d.items()} for s, d in per.items()}
    return out


def evaluate_sync(session: Path, synced: Path | None = None) -> dict:
    """Clock errors: per take, the fitted suit-minus-camera offset at the take's middle
    against the simulated clock's; the drift against the simulated drift."""
    session = Path(session)
    synced = Path(synced) if synced else session / "synced"
    truth = json.loads((session / "ground_truth" / "truth.json").read_text())["suit_clock"]
    rep = json.loads((synced / "sync.json").read_text())
    per = {}
    for t in rep["takes"]:
        mid = t["kinect_mid_s"]
        true = truth["epoch_ms"] / 1000 + truth["offset_s"] + 1e-6 * truth["drift_ppm"] * mid
        est = rep["offset_s"] + 1e-6 * rep["drift_ppm"] * mid if rep["drift_measured"] \
            else t["lag_s"]
        per[t["take_id"]] = {"offset_error_ms": round(1000 * abs(est - true), 4),
                             "lag_error_ms": round(1000 * abs(t["lag_s"] - true), 4),
                             "correlation": t["correlation"], "method": t["method"]}
    return {"sync_offset_error_ms": max(v["offset_error_ms"] for v in per.values()),
            "sync_drift_error_ppm": round(abs(rep["drift_ppm"] - truth["drift_ppm"]), 4)
            if rep["drift_measured"] else None, "takes": per}


def calibrated_to_truth(session: Path) -> np.ndarray:
    """(4, 4) truth_world_from_calibrated_world (yaw + translation, from the cameras)."""
    session = Path(session)
    truth = {c["serial"]: c for c in
             json.loads((session / "ground_truth" / "truth.json").read_text())["cameras"]}
    rig = {c["serial"]: c for c in
           json.loads((session / "calibrated" / "rig.json").read_text())["cameras"]}
    serials = [s for s in rig if s in truth]
    def centres(cams):
        return np.stack([pose_from_json(cams[s]["world_from_camera"])[:3, 3] for s in serials])

    return align_yaw(centres(rig), centres(truth))


NEAR_SYMMETRY_RMS_M = 0.01
"""A turn of the object that maps its surface onto itself (after the best shift) within
this RMS is one the depth cannot tell apart: Kinect depth noise at 3 m is about 1.5 cm
(the simulator's 1 mm + 1.5 mm/m^2), so a suitcase turned end over end, whose wheels
and handle differ by a few millimetres of surface, looks the same. Object errors are
taken modulo these near-symmetries (as BOP's visible-surface discrepancy is), and the
strict figures (exact symmetries only) are reported beside them."""


def object_symmetries(mesh_path: Path, tol_m: float = NEAR_SYMMETRY_RMS_M,
                      samples: int = 2000) -> list[dict]:
    """The turns by multiples of 90 degrees, about the object axes and about the principal
    axes of its surface, that map the mesh onto itself: per turn, ``transform`` (4, 4)
    object_from_object (the rotation and the shift that best aligns the turned surface
    with the original), ``rms_m`` (the surface distance left), ``exact`` (every surface
    sample within 3 mm of the surface after the turn about the object frame's origin).
    The identity comes first."""
    import trimesh

    from core.mesh import ObjectMesh
    from core.rotations import axis_angle_to_matrix

    mesh = ObjectMesh.load(mesh_path)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pts = trimesh.sample.sample_surface(tm, samples, seed=0)[0]
    centre = pts.mean(axis=0)
    # the turns about the object axes and about the surface's principal axes (a scan
    # need not be aligned with its own symmetry axes), through the surface's centre
    axes = list(np.eye(3)) + list(np.linalg.eigh(np.cov((pts - centre).T))[1].T)
    out: list[dict] = [{"transform": np.eye(4), "rms_m": 0.0, "exact": True,
                        "turn": "identity"}]
    for n, axis in enumerate(axes):
        for k in (1, 2, 3):
            r = axis_angle_to_matrix(axis * k * np.pi / 2)
            if any(np.allclose(r, q["transform"][:3, :3], atol=0.1) for q in out):
                continue
            shift = np.zeros(3)  # about the object frame's origin (its box centre)
            exact = bool(mesh.closest(pts @ r.T)[0].max() < 0.003)
            if not exact:
                # about the surface's centre, then ICP of the turned surface onto itself
                # (kept only while it stays near the turn)
                shift = centre - r @ centre
                t0 = np.eye(4)
                t0[:3, :3], t0[:3, 3] = r, shift
                fix = trimesh.registration.icp(pts @ r.T + shift, tm, max_iterations=30,
                                               reflection=False, scale=False)[0]
                t1 = fix @ t0
                if np.degrees(np.arccos(np.clip((np.trace(t1[:3, :3] @ r.T) - 1) / 2, -1,
                                                1))) < 15:
                    r, shift = t1[:3, :3], t1[:3, 3]
            rms = float(np.sqrt(np.mean(mesh.closest(pts @ r.T + shift)[0] ** 2)))
            if exact or rms < tol_m:
                t = np.eye(4)
                t[:3, :3] = r
                t[:3, 3] = shift
                name = f"{'xyz'[n]} axis" if n < 3 else \
                    f"principal axis ({', '.join(f'{c:.2f}' for c in axis)})"
                out.append({"transform": t, "rms_m": 0.0 if exact else rms, "exact": exact,
                            "turn": f"{90 * k} deg about the {name}"})
    return out


def _pose_errors(poses: np.ndarray, truth: np.ndarray, syms: list[dict]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per frame (translation cm, rotation deg) of ``poses`` against ``truth`` (T, 4, 4)
    world_from_object, the smallest over ``syms`` (truth turned by each)."""
    terr = np.full(len(poses), np.inf)
    rerr = np.full(len(poses), np.inf)
    for s in syms:
        turned = truth @ s["transform"]
        rel = np.einsum("tij,tkj->tik", poses[:, :3, :3], turned[:, :3, :3])
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        dist = 100 * np.linalg.norm(poses[:, :3, 3] - turned[:, :3, 3], axis=1)
        better = ang < rerr
        rerr[better], terr[better] = ang[better], dist[better]
    return terr, rerr


def evaluate_objects(session: Path, tracked: Path | None = None) -> dict:
    """Object pose errors of ``tracked/<take>/object_track.npz`` against the ground
    truth, over the valid frames: translation (cm) and rotation (degrees), each modulo
    the object's near-symmetries (:data:`NEAR_SYMMETRY_RMS_M`), mean and worst per
    take, with the strict figures (exact symmetries only) and the near-symmetries
    used; the keys take the worst take's mean."""
    from core.rotations import axis_angle_to_matrix

    session = Path(session)
    tracked = Path(tracked) if tracked else session / "tracked"
    truth = json.loads((session / "ground_truth" / "truth.json").read_text())
    align = calibrated_to_truth(session)
    per, sym_cache = {}, {}
    for take in truth["takes"]:
        path = tracked / take["take_id"] / "object_track.npz"
        if not path.is_file():
            continue
        z = np.load(path)
        with np.load(session / take["ground_truth"]) as gt:
            gt_pose = np.tile(np.eye(4), (len(gt["obj_trans"]), 1, 1))
            gt_pose[:, :3, :3] = axis_angle_to_matrix(gt["obj_rot"].astype(np.float64))
            gt_pose[:, :3, 3] = gt["obj_trans"].astype(np.float64)
        v = z["valid"]
        poses = np.einsum("ij,tjk->tik", align, z["world_from_object"][v])
        oid = take["object_id"]
        if oid not in sym_cache:
            sym_cache[oid] = object_symmetries(session / "ground_truth" / "objects" /
                                               f"{oid}.ply")
        syms = sym_cache[oid]
        terr, rerr = _pose_errors(poses, gt_pose[v], syms)
        st, sr = _pose_errors(poses, gt_pose[v], [s for s in syms if s["exact"]])
        def stat(err: np.ndarray, how) -> float | None:
            return round(float(how(err)), 4) if len(err) else None

        row = {"valid_frames_pct": round(100 * float(v.mean()), 2)}
        for name, err, strict in (("translation_cm", terr, st), ("rotation_deg", rerr, sr)):
            row[f"{name}_mean"] = stat(err, np.mean)
            row[f"{name}_max"] = stat(err, np.max)
            row[f"{name}_mean_strict"] = stat(strict, np.mean)
        row["near_symmetries"] = [
            f"{s['turn']} (shift {100 * np.linalg.norm(s['transform'][:3, 3]):.1f} cm, "
            f"surface RMS {1000 * s['rms_m']:.1f} mm)" for s in syms if not s["exact"]]
        per[take["take_id"]] = row
    if not per:
        return {}
    worst = [p for p in per.values() if p["translation_cm_mean"] is not None]
    if not worst:
        return {"objects": per}
    return {"object_translation_error_cm": max(p["translation_cm_mean"] for p in worst),
            "object_rotation_error_deg": max(p["rotation_deg_mean"] for p in worst),
            "object_rotation_error_deg_strict": max(p["rotation_deg_mean_strict"]
                                                    for p in worst),
            "objects": per}


def _acc(x: np.ndarray, fps: float) -> np.ndarray:
    return (x[2:] - 2 * x[1:-1] + x[:-2]) * fps * fps


def evaluate_bodies(session: Path, tracked: Path | None = None,
                    processed: Path | None = None) -> dict:
    """Body, contact and force errors of the tracked takes against the ground truth.

    - MPJPE (22 joints, cm) of the fused bodies (``fused.npz``) and of the fits alone
      (``body_fit.npz``), in the truth's world (after the calibrated world's yaw and
      origin); jitter as the mean error of the joint accelerations (m/s^2) against the
      truth's; the keys take the worst take's mean;
    - contact F1 over both hands and every tracked frame of every take (processed
      sequences against the truth);
    - force error: sum over frames of | |F| - |F_true| | over the sum of |F_true|, on
      the frames where the truth has a hand in contact and the object moving (faster
      than :data:`MOVING_M_S`); on static contact frames the force is a convention
      (an interpolation in FORCE), not a measurement, and is reported apart
      (``force_error_static_contact_pct``).
    """
    session = Path(session)
    tracked = Path(tracked) if tracked else session / "tracked"
    processed = Path(processed) if processed else session / "processed"
    truth = json.loads((session / "ground_truth" / "truth.json").read_text())
    align = calibrated_to_truth(session)
    per, tp, fp, fn = {}, 0, 0, 0
    f_err = {"moving": [0.0, 0.0], "static": [0.0, 0.0]}
    for take in truth["takes"]:
        tid = take["take_id"]
        fused_p, fit_p = tracked / tid / "fused.npz", tracked / tid / "body_fit.npz"
        if not (fused_p.is_file() and fit_p.is_file()):
            continue
        with np.load(session / take["ground_truth"]) as gt:
            gt = {k: gt[k] for k in ("joints", "contacts", "human_force", "obj_trans", "fps")}
        fps = float(gt["fps"])
        row = {}
        for name, path in (("fused", fused_p), ("fit", fit_p)):
            with np.load(path) as z:
                frames = z["frames"]
                j = z["joints"] @ align[:3, :3].T + align[:3, 3]
            g = gt["joints"][frames].astype(np.float64)
            row[f"{name}_mpjpe_cm"] = round(100 * float(np.linalg.norm(j - g, axis=-1).mean()), 4)
            row[f"{name}_jitter_m_s2"] = round(float(np.linalg.norm(
                _acc(j, fps) - _acc(g, fps), axis=-1).mean()), 4)
        seq = processed / "sequences" / f"{tid}.npz"
        if seq.is_file():
            with np.load(seq) as z:
                c, force = z["contacts"], np.linalg.norm(z["human_force"], axis=1)
            gc = gt["contacts"][frames]
            tp += int((c & gc).sum())
            fp += int((c & ~gc).sum())
            fn += int((~c & gc).sum())
            ft = np.linalg.norm(gt["human_force"][frames], axis=1)
            speed = np.linalg.norm(np.gradient(gt["obj_trans"].astype(np.float64), 1 / fps,
                                               axis=0), axis=1)[frames]
            touching = gc.any(axis=1)
            for key, sel in (("moving", touching & (speed > MOVING_M_S)),
                             ("static", touching & (speed <= MOVING_M_S))):
                f_err[key][0] += float(np.abs(force - ft)[sel].sum())
                f_err[key][1] += float(ft[sel].sum())
            row["contact_f1"] = round(float(2 * (c & gc).sum() / max(c.sum() + gc.sum(), 1)), 4)
            moving = touching & (speed > MOVING_M_S)
            if ft[moving].sum() > 0:
                row["force_error_pct"] = round(100 * float(np.abs(force - ft)[moving].sum()
                                                           / ft[moving].sum()), 3)
        per[tid] = row
    if not per:
        return {}
    out = {"body_mpjpe_cm": max(p["fused_mpjpe_cm"] for p in per.values()),
           "body_mpjpe_fit_only_cm": max(p["fit_mpjpe_cm"] for p in per.values()),
           "body_jitter_m_s2": max(p["fused_jitter_m_s2"] for p in per.values()),
           "body_jitter_fit_only_m_s2": max(p["fit_jitter_m_s2"] for p in per.values()),
           "bodies": per}
    if tp + fp + fn:
        out["contact_f1"] = round(2 * tp / (2 * tp + fp + fn), 4)
    for key, name in (("moving", "force_error_pct"), ("static", "force_error_static_contact_pct")):
        if f_err[key][1] > 0:
            out[name] = round(100 * f_err[key][0] / f_err[key][1], 3)
    return out


PER_TAKE = {"object_translation_error_cm": ("objects", "translation_cm_mean", "max"),
            "object_rotation_error_deg": ("objects", "rotation_deg_mean", "max"),
            "body_mpjpe_cm": ("bodies", "fused_mpjpe_cm", "max"),
            "body_mpjpe_fit_only_cm": ("bodies", "fit_mpjpe_cm", "max"),
            "body_jitter_m_s2": ("bodies", "fused_jitter_m_s2", "max"),
            "contact_f1": ("bodies", "contact_f1", "min"),
            "force_error_pct": ("bodies", "force_error_pct", "max"),
            "sync_offset_error_ms": ("takes", "offset_error_ms", "max")}
"""figure -> (section, per-take key, which end is worst) of the per-take figures."""


def take_action(take: dict) -> str:
    """The action class of a simulated take: ``carry (both hands)``, ``carry (one
    hand)``, ``push`` or ``pull`` (from its scenario, else the ``action`` / ``hands`` a
    replayed sequence records, else its motion text)."""
    sc = take.get("scenario") or {}
    action = sc.get("action") or take.get("action") or next(
        (a for a in ("carry", "push", "pull") if a in str(take.get("motion", ""))), "other")
    if action == "carry":
        hands = sc.get("hands") or take.get("hands") or \
            ("both" if "both" in str(take.get("motion")) else "one")
        return "carry (both hands)" if hands == "both" else "carry (one hand)"
    return action


def breakdown(res: dict, takes: list[dict]) -> dict:
    """Per take (its action and every per-take figure), per action (the worst take's
    value of each figure) and the worst take of each figure, from the sections of
    :func:`evaluate_capture`'s result."""
    actions = {t["take_id"]: take_action(t) for t in takes}
    per_take: dict[str, dict] = {tid: {"action": a} for tid, a in actions.items()}
    for figure, (section, key, _) in PER_TAKE.items():
        for tid, row in (res.get(section) or {}).items():
            if tid in per_take and row.get(key) is not None:
                per_take[tid][figure] = row[key]
    per_action: dict[str, dict] = {}
    worst_take: dict[str, dict] = {}
    for figure, (_, _, end) in PER_TAKE.items():
        rows = [(tid, r[figure]) for tid, r in per_take.items() if figure in r]
        if not rows:
            continue
        pick = max if end == "max" else min
        tid, value = pick(rows, key=lambda x: x[1])
        worst_take[figure] = {"take": tid, "action": actions[tid], "value": value}
        for action in sorted(set(actions.values())):
            vals = [v for t, v in rows if actions[t] == action]
            if vals:
                per_action.setdefault(action, {"takes": sum(
                    1 for a in actions.values() if a == action)})[figure] = pick(vals)
    return {"per_take": per_take, "per_action": per_action, "worst_take": worst_take}


def evaluate_capture(session: Path) -> dict:
    """Every evaluation that the session's outputs allow; keys without a result are
    null (sync: until ``forcekit sync`` has run; drift: with takes less than a minute
    apart). Beside the overall figures: ``per_take``, ``per_action`` (the worst take of
    each action class) and ``worst_take`` (which take, of which action, is worst for
    each figure), see :func:`breakdown`."""
    out = {k: None for k in KEYS}
    out.update(evaluate_calibration(session))
    if (Path(session) / "synced" / "sync.json").is_file():
        out.update(evaluate_sync(session))
    if (Path(session) / "tracked").is_dir():
        out.update(evaluate_objects(session))
        out.update(evaluate_bodies(session))
    truth = json.loads((Path(session) / "ground_truth" / "truth.json").read_text())
    out.update(breakdown(out, truth["takes"]))
    return out
