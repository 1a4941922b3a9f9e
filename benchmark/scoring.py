"""Scoring a submission against a split (offline) or the online trials.

Every figure is a metric of :mod:`benchmark.metrics`; per-sequence rows and
per-action / per-added-mass breakdowns are kept for the reports. Mesh metrics
(non-collision, penetration) need ``<name>/poses`` and ``<name>/trans`` in the
submission and use the dataset's body model; without them they are ``None``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from benchmark import metrics
from benchmark.checker import check_against, load_submission
from benchmark.data import Dataset, TestSequence
from benchmark.protocols import TrialSet, make_trials
from core.atomic_io import atomic_write_json
from core.hashing import sha256_file
from core.rotations import axis_angle_to_matrix
from core.stage import STAMP_DIR


def _stack(data: dict, key: str, per_sample_rank: int) -> np.ndarray | None:
    if key not in data:
        return None
    a = np.asarray(data[key], dtype=np.float64)
    return a[None] if a.ndim == per_sample_rank else a


def _mean(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def capacity_from(dataset: Dataset, split: str = "train") -> dict[str, float]:
    """Largest |human force| per action class over non-failed sequences of ``split``."""
    table = {o["name"]: o["action"] for o in dataset.object_table()["objects"]}
    cap: dict[str, float] = {}
    for s in dataset.sequences(split):
        if str(s["outcome"]) == "failed":
            continue
        cls = table.get(str(s["obj_id"]), "carry")
        cap[cls] = max(cap.get(cls, 0.0), float(np.linalg.norm(s["human_force"], axis=1).max()))
    return cap


def online_trials(dataset: Dataset) -> TrialSet:
    """The online protocol's trials for this dataset (fixed seed)."""
    return make_trials(dataset.object_table(), capacity_from(dataset))


def _collision(dataset: Dataset, seq_model_id: str, gender: str, obj: str, poses, betas, trans,
               obj_rot_m, obj_trans, tolerance) -> metrics.Penetration:
    tester = metrics.CollisionTester(dataset.body_model(seq_model_id, gender),
                                     dataset.distance_field(obj), tolerance)
    return tester.run(poses, betas, trans, obj_rot_m, obj_trans)


def ground_truth_values(dataset: Dataset, seq: TestSequence, tolerance_m: float) -> dict:
    """The data's own per-sequence figures (foot slide, collision, CoM shift), cached
    in ``<data>/.forcekit/benchmark/`` by the sequence file's hash, the tolerance and
    the metrics' version, so the ground truth is measured once per dataset."""
    digest = sha256_file(seq.path)[:16]
    cache = (dataset.root / STAMP_DIR / "benchmark" /
             f"{seq.name}.{digest}.tol{tolerance_m:g}.v{metrics.METRICS_VERSION}.json")
    if cache.exists():
        return json.loads(cache.read_text())
    gt = np.asarray(seq["joints"], dtype=np.float64)
    betas = np.asarray(seq["betas"], dtype=np.float64)
    pen = _collision(dataset, str(seq["body_model"]), str(seq["gender"]), str(seq["obj_id"]),
                     np.asarray(seq["poses"], np.float64), betas if betas.size else None,
                     np.asarray(seq["trans"], np.float64), seq.obj_rot_matrices,
                     np.asarray(seq["obj_trans"], np.float64), tolerance_m)
    vals = {"gt_foot_slide_cm": metrics.foot_slide(gt, seq.fps)[0],
            "gt_non_collision_pct": pen.non_collision_pct,
            "gt_penetration_cm": pen.mean_depth_cm,
            "gt_com_shift_m": metrics.com_shift(gt, seq["obj_trans"], seq.active)}
    atomic_write_json(cache, vals)
    return vals


def score_offline(data: dict, dataset: Dataset, seqs: list[TestSequence],
                  tolerance_m: float = 0.02) -> dict:
    rows, gt_joints = [], []
    for seq in seqs:
        gt = np.asarray(seq["joints"], dtype=np.float64)
        gt_joints.append(gt)
        pred = _stack(data, f"{seq.name}/joints", 3)
        best, per = metrics.mpjpe(pred, gt)
        best_rr, _ = metrics.mpjpe(pred, gt, root_relative=True)
        slide = _mean(metrics.foot_slide(p, seq.fps)[0] for p in pred)
        obj_rot_m = seq.obj_rot_matrices
        obj_trans = np.asarray(seq["obj_trans"], dtype=np.float64)
        model_id, gender = str(seq["body_model"]), str(seq["gender"])
        betas = np.asarray(seq["betas"], dtype=np.float64)
        betas = betas if betas.size else None
        gt_vals = ground_truth_values(dataset, seq, tolerance_m)
        pen = None
        poses, trans = _stack(data, f"{seq.name}/poses", 2), _stack(data, f"{seq.name}/trans", 2)
        if poses is not None and trans is not None:
            pb = data.get(f"{seq.name}/betas")
            if pb is None:
                pb = betas
            else:
                pb = np.asarray(pb, np.float64).reshape(-1, np.shape(pb)[-1])[0]
            pens = [_collision(dataset, model_id, gender, str(seq["obj_id"]), poses[i], pb,
                               trans[i], obj_rot_m, obj_trans, tolerance_m)
                    for i in range(poses.shape[0])]
            pen = (float(np.mean([p.non_collision_pct for p in pens])),
                   float(np.mean([p.mean_depth_cm for p in pens])))
        achieved = None
        obj_pred = _stack(data, f"{seq.name}/obj_trans", 2)
        if obj_pred is not None:
            moved = np.linalg.norm(obj_pred - obj_pred[:, :1], axis=-1).max(axis=1) > 0.2
            achieved = bool(moved[int(np.argmin(per))])
        k = int(np.argmin(per))
        rows.append({
            "sequence": seq.name, "action": seq.action, "object": str(seq["obj_id"]),
            "added_mass_kg": float(seq["added_mass_kg"]), "outcome": str(seq["outcome"]),
            "frames": seq.frames, "samples": int(pred.shape[0]),
            "mpjpe_cm": best, "mpjpe_root_relative_cm": best_rr, "foot_slide_cm": slide,
            "non_collision_pct": None if pen is None else pen[0],
            "penetration_cm": None if pen is None else pen[1],
            "diversity": metrics.diversity(pred),
            **gt_vals,
            "resistance_N": float(seq["resistance"].max()),
            "com_shift_m": metrics.com_shift(pred[k], seq["obj_trans"], seq.active),
            "expected_success": str(seq["outcome"]) != "failed", "achieved_success": achieved,
        })
    return {
        "mpjpe_cm": _mean(r["mpjpe_cm"] for r in rows),
        "mpjpe_root_relative_cm": _mean(r["mpjpe_root_relative_cm"] for r in rows),
        "non_collision_pct": _mean(r["non_collision_pct"] for r in rows),
        "penetration_cm": _mean(r["penetration_cm"] for r in rows),
        "foot_slide_cm": _mean(r["foot_slide_cm"] for r in rows),
        "diversity": _mean(r["diversity"] for r in rows),
        "force_feasibility_pct": metrics.feasibility(
            [r["expected_success"] for r in rows if r["achieved_success"] is not None],
            [r["achieved_success"] for r in rows if r["achieved_success"] is not None]),
        "com_resistance_r": metrics.pearson(
            [r["resistance_N"] for r in rows if r["com_shift_m"] is not None],
            [r["com_shift_m"] for r in rows if r["com_shift_m"] is not None]),
        "dataset": {
            "non_collision_pct": _mean(r["gt_non_collision_pct"] for r in rows),
            "penetration_cm": _mean(r["gt_penetration_cm"] for r in rows),
            "foot_slide_cm": _mean(r["gt_foot_slide_cm"] for r in rows),
            "diversity": metrics.dataset_diversity(gt_joints),
            "com_resistance_r": metrics.pearson(
                [r["resistance_N"] for r in rows if r["gt_com_shift_m"] is not None],
                [r["gt_com_shift_m"] for r in rows if r["gt_com_shift_m"] is not None]),
        },
        "per_sequence": rows,
    }


def score_online(data: dict, dataset: Dataset, trials: TrialSet, tolerance_m: float = 0.02
                 ) -> dict:
    rows = []
    for trial in trials.trials:
        pred = _stack(data, f"{trial.trial_id}/joints", 3)[0]
        frames = pred.shape[0]
        yaw = np.array([0.0, trial.object_yaw, 0.0])
        obj = _stack(data, f"{trial.trial_id}/obj_trans", 2)
        obj_trans = obj[0] if obj is not None else np.tile(trial.object_position, (frames, 1))
        if obj is None:
            obj_trans = obj_trans.astype(np.float64)
            obj_trans[:, 1] = _rest_height(dataset, trial.object)
        rot = _stack(data, f"{trial.trial_id}/obj_rot", 2)
        obj_rot_m = axis_angle_to_matrix(rot[0] if rot is not None else np.tile(yaw, (frames, 1)))
        mesh = dataset.object_mesh(trial.object)
        wrist_dist = np.zeros((frames, 2))
        for h, j in enumerate((20, 21)):
            local = np.einsum("tji,tj->ti", obj_rot_m, pred[:, j] - obj_trans)
            wrist_dist[:, h], _ = mesh.closest(local)
        t_success = metrics.success_time(pred, trial.fps, trial.hands, wrist_dist,
                                         None if obj is None else obj[0], trial.action,
                                         np.array(trial.start_root), trial.time_limit_s)
        pen = None
        poses, trans = (_stack(data, f"{trial.trial_id}/poses", 2),
                        _stack(data, f"{trial.trial_id}/trans", 2))
        if poses is not None and trans is not None:
            model = dataset.body_model(*_any_model(dataset))
            p = metrics.CollisionTester(model, dataset.distance_field(trial.object),
                                        tolerance_m).run(poses[0], None, trans[0], obj_rot_m,
                                                         obj_trans)
            pen = (p.non_collision_pct, p.mean_depth_cm)
        rows.append({"trial": trial.trial_id, "action": trial.action, "hands": trial.hands,
                     "object": trial.object, "added_mass_kg": trial.added_mass_kg,
                     "success": t_success is not None, "execution_time_s": t_success,
                     "feasible": trial.feasible,
                     "foot_slide_cm": metrics.foot_slide(pred, trial.fps)[0],
                     "non_collision_pct": None if pen is None else pen[0],
                     "penetration_cm": None if pen is None else pen[1]})
    return {
        "success_rate_pct": float(100 * np.mean([r["success"] for r in rows])),
        "execution_time_s": _mean(r["execution_time_s"] for r in rows),
        "non_collision_pct": _mean(r["non_collision_pct"] for r in rows),
        "penetration_cm": _mean(r["penetration_cm"] for r in rows),
        "foot_slide_cm": _mean(r["foot_slide_cm"] for r in rows),
        "force_feasibility_pct": metrics.feasibility([r["feasible"] for r in rows],
                                                     [r["success"] for r in rows]),
        "trials_seed": trials.seed,
        "per_sequence": rows,
    }


def _rest_height(dataset: Dataset, obj: str) -> float:
    """Height of the object's centre when it rests on the floor (half its height)."""
    return float(0.5 * dataset.object_mesh(obj).extent[1])


def _any_model(dataset: Dataset) -> tuple[str, str]:
    """The dataset's body model (id, gender), read from its first test sequence: online
    poses are evaluated with the model the dataset was made with."""
    seq = dataset.sequence(dataset.split("test")[0])
    return str(seq["body_model"]), str(seq["gender"])


def breakdown(rows: list[dict], key: str, fields: list[str]) -> dict[str, dict]:
    """Mean of ``fields`` per value of ``key`` (e.g. action, added mass)."""
    out = {}
    for value in sorted({r[key] for r in rows}, key=str):
        sel = [r for r in rows if r[key] == value]
        out[str(value)] = {"n": len(sel), **{f: _mean(r.get(f) for r in sel) for f in fields}}
    return out


def protocol_targets(dataset: Dataset, protocol: str, split: str = "test"
                     ) -> tuple[list[TestSequence] | TrialSet, dict[str, int]]:
    """What a protocol scores against (the split's sequences, or the online trials) and
    the frame count expected for each name."""
    if protocol == "offline":
        seqs = dataset.sequences(split)
        return seqs, {s.name: s.frames for s in seqs}
    trials = online_trials(dataset)
    return trials, {t.trial_id: t.frames for t in trials.trials}


def score(path: str | Path, data_root: str | Path, split: str = "test",
          tolerance_m: float = 0.02) -> dict:
    """Check and score a submission; raises the first SchemaError of an invalid one."""
    start = time.perf_counter()
    dataset = Dataset(data_root)
    data, errors = load_submission(path)
    if errors:
        raise errors[0]
    protocol = str(data["meta/protocol"])
    targets, expected = protocol_targets(dataset, protocol, split)
    errors = check_against(data, path, expected, protocol)
    if errors:
        raise errors[0]
    if protocol == "offline":
        res = score_offline(data, dataset, targets, tolerance_m)
        fields = ["mpjpe_cm", "mpjpe_root_relative_cm", "foot_slide_cm", "non_collision_pct"]
    else:
        res = score_online(data, dataset, targets, tolerance_m)
        fields = ["success", "execution_time_s", "foot_slide_cm", "non_collision_pct"]
    rows = res["per_sequence"]
    res["per_action"] = breakdown(rows, "action", fields)
    res["per_mass"] = breakdown(rows, "added_mass_kg", fields)
    meta = {k[5:]: str(v) for k, v in data.items() if k.startswith("meta/")}
    return {"method": meta.get("method"), "protocol": protocol, "split": split,
            "submission": str(path), "meta": meta, "tolerance_m": tolerance_m,
            "sequences": len(rows), **res, "seconds": round(time.perf_counter() - start, 3)}



def targets_sha256(data_root: str | Path, protocol: str, split: str = "test") -> str:
    """SHA-256 over the files a protocol's scores depend on: the split's sequences
    (offline) or the train split that sets the trials' capacities (online), plus the
    object table and meshes. Recorded with every score the server keeps."""
    import hashlib

    dataset = Dataset(data_root)
    names = dataset.split(split if protocol == "offline" else "train")
    files = [dataset.root / "sequences" / f"{n}.npz" for n in sorted(names)]
    files += sorted((dataset.root / "objects").glob("*"))
    h = hashlib.sha256(f"{protocol}:{split}\n".encode())
    for p in files:
        if p.is_file():
            h.update(f"{p.relative_to(dataset.root).as_posix()}:{sha256_file(p)}\n".encode())
    return h.hexdigest()
