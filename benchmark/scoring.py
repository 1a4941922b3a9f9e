"""Scoring a submission against a split (offline) or the online trials.

Every figure is a metric of :mod:`benchmark.metrics`; per-sequence rows and
per-action / per-added-mass breakdowns are kept for the reports. Mesh metrics
(non-collision, penetration) need ``<name>/poses`` and ``<name>/trans`` in the
submission and use the dataset's body model; without them they are ``None``.
"""

from __future__ import annotations

import functools
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from benchmark import bootstrap, collision, metrics, registry
from benchmark.apd import canonical_motion, pair_distances
from benchmark.checker import check_file
from benchmark.data import Dataset, TestSequence, content_sha256
from benchmark.footslide import foot_slide_steps
from benchmark.protocols import TrialSet, make_trials
from benchmark.table import Table, is_table_file, load_table, save_table
from core.atomic_io import atomic_save_npz, atomic_write_json
from core.errors import ConfigError, SchemaError
from core.hashing import sha256_file
from core.rotations import axis_angle_to_matrix
from core.stage import STAMP_DIR
from schemas import submission

CONTACT_THRESHOLD_M = 0.10
"""a wrist this close to the object's surface is in contact (hand-object contact F1)"""


def _stack(data: dict, key: str, per_sample_rank: int) -> np.ndarray | None:
    if key not in data:
        return None
    a = np.asarray(data[key], dtype=np.float64)
    return a[None] if a.ndim == per_sample_rank else a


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
               obj_rot_m, obj_trans, tolerance) -> collision.Penetration:
    tester = collision.CollisionTester(dataset.body_model(seq_model_id, gender),
                                     dataset.distance_field(obj), tolerance)
    return tester.run(poses, betas, trans, obj_rot_m, obj_trans)


def motion_values(joints: np.ndarray, fps: float, prefix: str = "") -> dict:
    """Row fields of one motion that need only its joints: foot slide (travel, steps,
    stance time, cm per step) and jerk. joints : (T, 22, 3) metres, world."""
    fs = foot_slide_steps(joints, fps)
    return {f"{prefix}foot_travel_m": float(fs.travel_m.sum()),
            f"{prefix}foot_steps": fs.steps, f"{prefix}foot_stance_s": fs.stance_s,
            f"{prefix}foot_slide_cm": fs.cm_per_step,
            f"{prefix}jerk_m_s3": metrics.jerk(joints, fps)}


def _contact_values(dataset: Dataset, seq: TestSequence, joints: np.ndarray,
                    prefix: str = "") -> dict:
    wd = metrics.wrist_distances(joints, dataset.object_mesh(str(seq["obj_id"])),
                                 seq.obj_rot_matrices,
                                 np.asarray(seq["obj_trans"], dtype=np.float64))
    tp, fp, fn = metrics.hand_contact_counts(wd, np.asarray(seq["contacts"], bool),
                                             CONTACT_THRESHOLD_M)
    return {f"{prefix}contact_tp": tp, f"{prefix}contact_fp": fp, f"{prefix}contact_fn": fn}


def ground_truth_values(dataset: Dataset, seq: TestSequence, tolerance_m: float) -> dict:
    """The data's own per-sequence figures (foot slide, jerk, collision, contacts, CoM
    shift), cached in ``<data>/.forcekit/benchmark/`` by the sequence file's hash, the
    tolerance and the metrics' version, so the ground truth is measured once per
    dataset."""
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
    vals = {**motion_values(gt, seq.fps, "gt_"), **_contact_values(dataset, seq, gt, "gt_"),
            "gt_non_collision_pct": pen.non_collision_pct,
            "gt_penetration_cm": pen.mean_depth_cm,
            "gt_com_shift_m": metrics.com_shift(gt, seq["obj_trans"], seq.active)}
    atomic_write_json(cache, vals)
    return vals


def _motions(joints: list[np.ndarray], actions: list[str]) -> tuple[np.ndarray, np.ndarray]:
    forms = np.stack([canonical_motion(j) for j in joints]) if joints else np.zeros(
        (0, 1, 22, 3))
    return pair_distances(forms), np.array(actions)


def _in_threads(fn, items: list, workers: int | None) -> list:
    """``[fn(x) for x in items]`` on a pool of ``workers`` threads (default: the CPUs
    this process may use); numpy and the distance-field lookups release the GIL."""
    workers = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                          else os.cpu_count() or 1)
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(min(workers, len(items))) as pool:
        return list(pool.map(fn, items))


def _offline_row(data: dict, dataset: Dataset, seq: TestSequence, tolerance_m: float
                 ) -> tuple[dict, np.ndarray]:
    """One test sequence's row, and the best sample's joints (T, 22, 3)."""
    gt = np.asarray(seq["joints"], dtype=np.float64)
    pred = _stack(data, f"{seq.name}/joints", 3)
    best, per = metrics.mpjpe(pred, gt)
    best_rr, _ = metrics.mpjpe(pred, gt, root_relative=True)
    k = int(np.argmin(per))
    obj_rot_m = seq.obj_rot_matrices
    obj_trans = np.asarray(seq["obj_trans"], dtype=np.float64)
    model_id, gender = str(seq["body_model"]), str(seq["gender"])
    betas = np.asarray(seq["betas"], dtype=np.float64)
    betas = betas if betas.size else None
    pen = None
    poses, trans = _stack(data, f"{seq.name}/poses", 2), _stack(data, f"{seq.name}/trans", 2)
    if poses is not None and trans is not None:
        pb = data.get(f"{seq.name}/betas")
        if pb is None:
            pb = betas
        else:  # (B,) or (S, B): the first sample's; none given (B = 0) is the mean shape
            pb = np.asarray(pb, np.float64)
            pb = pb.reshape(-1, pb.shape[-1])[0] if pb.size else None
        pens = [_collision(dataset, model_id, gender, str(seq["obj_id"]), poses[i], pb,
                           trans[i], obj_rot_m, obj_trans, tolerance_m)
                for i in range(poses.shape[0])]
        pen = (float(np.mean([p.non_collision_pct for p in pens])),
               float(np.mean([p.mean_depth_cm for p in pens])))
    achieved = None
    obj_pred = _stack(data, f"{seq.name}/obj_trans", 2)
    if obj_pred is not None:
        moved = np.linalg.norm(obj_pred - obj_pred[:, :1], axis=-1).max(axis=1) > 0.2
        achieved = bool(moved[k])
    return {
        "sequence": seq.name, "action": seq.action, "object": str(seq["obj_id"]),
        "added_mass_kg": float(seq["added_mass_kg"]), "outcome": str(seq["outcome"]),
        "frames": seq.frames, "samples": int(pred.shape[0]),
        "mpjpe_cm": best, "mpjpe_root_relative_cm": best_rr,
        **motion_values(pred[k], seq.fps), **_contact_values(dataset, seq, pred[k]),
        "non_collision_pct": None if pen is None else pen[0],
        "penetration_cm": None if pen is None else pen[1],
        "sample_diversity": metrics.diversity(pred),
        **ground_truth_values(dataset, seq, tolerance_m),
        "resistance_N": float(seq["resistance"].max()),
        "com_shift_m": metrics.com_shift(pred[k], seq["obj_trans"], seq.active),
        "expected_success": str(seq["outcome"]) != "failed", "achieved_success": achieved,
    }, pred[k]


def offline_table(data: dict, dataset: Dataset, seqs: list[TestSequence],
                  tolerance_m: float = 0.02, workers: int | None = None) -> Table:
    """One row per test sequence, with the ground truth's own values beside (the
    sequences scored on ``workers`` threads, default one per CPU)."""
    out = _in_threads(lambda seq: _offline_row(data, dataset, seq, tolerance_m), seqs,
                      workers)
    rows = [r for r, _ in out]
    actions = [r["action"] for r in rows]
    return Table(rows, {"pred": _motions([p for _, p in out], actions),
                        "data": _motions([np.asarray(s["joints"], np.float64) for s in seqs],
                                         actions)})


def data_motions(dataset: Dataset, split: str = "train") -> tuple[np.ndarray, np.ndarray]:
    """The data's own motions for the online diversity: every sequence of ``split``
    (the split the trials' capacities come from), grouped by action. Their pair
    distances are cached in ``<data>/.forcekit/benchmark/`` by the files' hashes and
    the metrics' version (reading a whole split costs more than scoring a submission)."""
    import hashlib

    names = sorted(dataset.split(split))
    h = hashlib.sha256(f"{split}:v{metrics.METRICS_VERSION}\n".encode())
    for n in names:
        h.update(f"{n}:{sha256_file(dataset.root / 'sequences' / f'{n}.npz')}\n".encode())
    cache = dataset.root / STAMP_DIR / "benchmark" / f"motions.{split}.{h.hexdigest()[:16]}.npz"
    if cache.exists():
        with np.load(cache, allow_pickle=False) as z:
            return z["dist"], z["groups"]
    seqs = [dataset.sequence(n) for n in names]
    dist, groups = _motions([np.asarray(s["joints"], np.float64) for s in seqs],
                            [s.action for s in seqs])
    atomic_save_npz(cache, {"dist": dist, "groups": groups.astype(str)})
    return dist, groups


def _online_row(data: dict, dataset: Dataset, trial, tolerance_m: float, model
                ) -> tuple[dict, np.ndarray]:
    """One online trial's row and its joints (T, 22, 3); ``model`` gives the dataset's
    body model (called only when the trial submits poses)."""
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
    wrist_dist = metrics.wrist_distances(pred, dataset.object_mesh(trial.object),
                                         obj_rot_m, obj_trans)
    t_success = metrics.success_time(trial.fps, trial.hands, wrist_dist,
                                     None if obj is None else obj[0], trial.action,
                                     trial.time_limit_s)
    pen = None
    poses, trans = (_stack(data, f"{trial.trial_id}/poses", 2),
                    _stack(data, f"{trial.trial_id}/trans", 2))
    if poses is not None and trans is not None:
        p = collision.CollisionTester(model(), dataset.distance_field(trial.object),
                                      tolerance_m).run(poses[0], None, trans[0], obj_rot_m,
                                                       obj_trans)
        pen = (p.non_collision_pct, p.mean_depth_cm)
    return {"trial": trial.trial_id, "action": trial.action, "hands": trial.hands,
            "object": trial.object, "added_mass_kg": trial.added_mass_kg,
            "success": t_success is not None, "execution_time_s": t_success,
            "expected_success": trial.feasible, "achieved_success": t_success is not None,
            **motion_values(pred, trial.fps),
            "non_collision_pct": None if pen is None else pen[0],
            "penetration_cm": None if pen is None else pen[1]}, pred


def online_table(data: dict, dataset: Dataset, trials: TrialSet, tolerance_m: float = 0.02,
                 workers: int | None = None) -> Table:
    """One row per online trial (scored on ``workers`` threads, default one per CPU)."""
    model = functools.lru_cache(maxsize=1)(  # read once, when a trial submits poses
        lambda: dataset.body_model(*_any_model(dataset)))
    out = _in_threads(lambda trial: _online_row(data, dataset, trial, tolerance_m, model),
                      trials.trials, workers)
    rows = [r for r, _ in out]
    return Table(rows, {"pred": _motions([j for _, j in out], [r["action"] for r in rows]),
                        "data": data_motions(dataset)})


BREAKDOWN = {"offline": ("mpjpe_cm", "mpjpe_root_relative_cm", "foot_slide_cm",
                         "non_collision_pct"),
             "online": ("success_rate_pct", "execution_time_s", "foot_slide_cm",
                        "non_collision_pct")}


def summarise(table: Table, protocol: str, resamples: int = bootstrap.RESAMPLES,
              seed: int = bootstrap.SEED) -> dict:
    """Every metric of the protocol, its ``<key>_ci95``, the data's own figures
    (``dataset``), per-action / per-added-mass breakdowns and the rows."""
    ms = registry.for_protocol(protocol)
    res: dict = registry.compute_all(table, protocol)
    for k, ci in bootstrap.intervals(table, ms, resamples, seed).items():
        res[f"{k}_ci95"] = ci
    res["dataset"] = registry.references(table, protocol)
    res["bootstrap"] = {"resamples": resamples, "seed": seed, "level": 0.95}
    for key, name in (("action", "per_action"), ("added_mass_kg", "per_mass")):
        labels = table.labels(key)
        res[name] = {}
        for value in sorted(set(labels), key=lambda v: (len(v), v)):
            idx = np.flatnonzero(labels == value)
            res[name][value] = {"n": int(idx.size), **{
                f: registry.BY_KEY[f].compute(table, idx) for f in BREAKDOWN[protocol]}}
    res["per_sequence"] = table.rows
    return res


def _rest_height(dataset: Dataset, obj: str) -> float:
    """Height of the object's centre when it rests on the floor (half its height)."""
    return float(0.5 * dataset.object_mesh(obj).extent[1])


def _any_model(dataset: Dataset) -> tuple[str, str]:
    """The dataset's body model (id, gender), read from its first test sequence (any
    sequence of a folder without a test split, e.g. a downloaded train split): online
    poses are evaluated with the model the dataset was made with."""
    try:
        name = dataset.split("test")[0]
    except (SchemaError, ConfigError, IndexError):
        files = sorted((dataset.root / "sequences").glob("*.npz"))
        if not files:
            raise ConfigError(f"{dataset.root}: no sequence to read the body model from "
                              "(sequences/ is empty)") from None
        name = files[0].stem
    seq = dataset.sequence(name)
    return str(seq["body_model"]), str(seq["gender"])


def dataset_num_betas(dataset: Dataset) -> int:
    """Shape coefficients of the dataset's body model (what a submission's ``betas`` may
    hold at most)."""
    return int(dataset.body_model(*_any_model(dataset)).num_betas)


def protocol_targets(dataset: Dataset, protocol: str, split: str = "test"
                     ) -> tuple[list[TestSequence] | TrialSet, dict[str, int]]:
    """What a protocol scores against (the split's sequences, or the online trials) and
    the frame count expected for each name."""
    if protocol == "offline":
        seqs = dataset.sequences(split)
        return seqs, {s.name: s.frames for s in seqs}
    trials = online_trials(dataset)
    return trials, {t.trial_id: t.frames for t in trials.trials}


def score_table(path: str | Path, data_root: str | Path, split: str = "test",
                tolerance_m: float = 0.02, workers: int | None = None) -> tuple[dict, Table]:
    """Check and score a submission: (the scores, the scoring rows as a Table); raises
    the first SchemaError of an invalid one. ``workers``: threads scoring the sequences
    or trials (default: one per CPU this process may use)."""
    start = time.perf_counter()
    dataset = Dataset(data_root)
    betas = dataset_num_betas(dataset)
    # the server's checker first (headers, then values one array at a time), so that
    # what it passes is what the scorer takes
    loaded = {}   # the protocol's targets, read once for the checker and the scorer

    def expected(p: str) -> dict[str, int]:
        loaded[p] = loaded.get(p) or protocol_targets(dataset, p, split)
        return loaded[p][1]

    _, errors = check_file(path, expected, num_betas=betas)
    if errors:
        raise errors[0]
    data, errors = submission.CONTRACT.load(path)  # checked above: read only
    if errors:
        raise errors[0]
    protocol = str(data["meta/protocol"])
    expected(protocol)
    targets = loaded[protocol][0]
    if protocol == "offline":
        table = offline_table(data, dataset, targets, tolerance_m, workers)
        res = summarise(table, protocol)
    else:
        table = online_table(data, dataset, targets, tolerance_m, workers)
        res = summarise(table, protocol)
        res["trials_seed"] = targets.seed
    meta = {k[5:]: str(v) for k, v in data.items() if k.startswith("meta/")}
    return ({"method": meta.get("method"), "protocol": protocol, "split": split,
             "submission": str(path), "meta": meta, "tolerance_m": tolerance_m,
             "metrics_version": metrics.METRICS_VERSION, "sequences": len(table), **res,
             "seconds": round(time.perf_counter() - start, 3)}, table)


def score(path: str | Path, data_root: str | Path, split: str = "test",
          tolerance_m: float = 0.02, workers: int | None = None) -> dict:
    """Check and score a submission; raises the first SchemaError of an invalid one."""
    return score_table(path, data_root, split, tolerance_m, workers)[0]


def rows_meta(res: dict, data_root: str | Path) -> dict[str, str]:
    """The meta of a scored submission's saved rows (:func:`save_rows`): what it is
    and the ground truth it was scored on."""
    return {"protocol": res["protocol"], "split": res["split"],
            "method": str(res.get("method")), "tolerance_m": repr(res["tolerance_m"]),
            "metrics_version": str(metrics.METRICS_VERSION),
            "targets_sha256": targets_sha256(data_root, res["protocol"], res["split"]),
            "submission": Path(res["submission"]).name}


def save_rows(res: dict, table: Table, data_root: str | Path, path: str | Path) -> Path:
    """Save the scoring rows of :func:`score_table`'s result (``res``, ``table``), so
    that :func:`compare` pairs them later without the submission."""
    return save_table(table, path, rows_meta(res, data_root))


def scored_rows(path: str | Path, data_root: str | Path, split: str = "test",
                tolerance_m: float = 0.02) -> tuple[dict, Table]:
    """({protocol, method, submission}, the scoring rows) of a submission (scored now)
    or of a file of saved rows (:func:`save_rows`); saved rows must have been scored on
    this ground truth (the same ``targets_sha256``, split, tolerance and metrics
    version), else a SchemaError names what differs."""
    if not is_table_file(path):
        res, table = score_table(path, data_root, split, tolerance_m)
        return {"protocol": res["protocol"], "method": res["method"],
                "submission": str(path)}, table
    table, meta = load_table(path)
    protocol = meta.get("protocol")
    if protocol not in ("offline", "online"):
        raise SchemaError(path, "meta/protocol", "offline or online", repr(protocol))
    scored_split = split if protocol == "offline" else str(meta.get("split"))
    want = {"split": scored_split, "tolerance_m": repr(tolerance_m),  # online: any split
            "metrics_version": str(metrics.METRICS_VERSION),
            "targets_sha256": targets_sha256(data_root, protocol, scored_split)}
    for key, value in want.items():
        if meta.get(key) != value:
            raise SchemaError(path, f"meta/{key}", f"{value} (this ground truth and scorer)",
                              f"{meta.get(key)}: scored on other data or code; score the "
                              "submission again")
    return {"protocol": protocol, "method": meta.get("method"), "submission": str(path)}, table


def compare(path_a: str | Path, path_b: str | Path, data_root: str | Path,
            split: str = "test", tolerance_m: float = 0.02,
            resamples: int = bootstrap.RESAMPLES, seed: int = bootstrap.SEED) -> dict:
    """Paired comparison of two submissions of the same protocol: per metric, both
    figures, the difference A - B and its 95 % bootstrap interval over the shared
    sequences or trials. Either may be a file of saved scoring rows
    (:func:`save_rows`) in place of the submission."""
    res_a, ta = scored_rows(path_a, data_root, split, tolerance_m)
    res_b, tb = scored_rows(path_b, data_root, split, tolerance_m)
    if res_a["protocol"] != res_b["protocol"]:
        raise ConfigError(f"{path_a} is {res_a['protocol']} but {path_b} is "
                          f"{res_b['protocol']}: only submissions of one protocol compare")
    protocol = res_a["protocol"]
    return {"protocol": protocol, "split": split, "a": {"submission": str(path_a),
                                                        "method": res_a["method"]},
            "b": {"submission": str(path_b), "method": res_b["method"]},
            "rows": len(ta), "bootstrap": {"resamples": resamples, "seed": seed,
                                           "level": 0.95},
            "metrics": bootstrap.paired(ta, tb, registry.for_protocol(protocol), resamples,
                                        seed)}


def targets_sha256(data_root: str | Path, protocol: str, split: str = "test",
                   content: bool = True) -> str:
    """SHA-256 over what a protocol's scores depend on: the split's sequences
    (offline) or the train split that sets the trials' capacities (online), plus the
    object table and meshes. Recorded with every score the server keeps.

    content : a sequence counts by its content (:func:`benchmark.data.content_sha256`:
    not the importer's code version, so two imports of one release hash alike); False:
    by its file's bytes, as until 2026-12-24 (results recorded then)."""
    import hashlib

    dataset = Dataset(data_root)
    names = dataset.split(split if protocol == "offline" else "train")
    files = [dataset.root / "sequences" / f"{n}.npz" for n in sorted(names)]
    files += sorted((dataset.root / "objects").glob("*"))
    h = hashlib.sha256(f"{protocol}:{split}\n".encode())
    for p in files:
        if p.is_file():
            digest = (content_sha256(p)[0] if content and p.suffix == ".npz"
                      and p.parent.name == "sequences" else sha256_file(p))
            h.update(f"{p.relative_to(dataset.root).as_posix()}:{digest}\n".encode())
    return h.hexdigest()


def detect_success(dataset: Dataset, seq: TestSequence) -> float | None:
    """The online success detector run on a recorded sequence (its own hand mode and
    action, no time limit): seconds until success, or None. Validates the detector
    against the release's outcome labels."""
    joints = np.asarray(seq["joints"], dtype=np.float64)
    obj = np.asarray(seq["obj_trans"], dtype=np.float64)
    wd = metrics.wrist_distances(joints, dataset.object_mesh(str(seq["obj_id"])),
                                 seq.obj_rot_matrices, obj)
    return metrics.success_time(seq.fps, str(seq["hand_mode"]), wd, obj, seq.action,
                                time_limit_s=seq.frames / seq.fps)
