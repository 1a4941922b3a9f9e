"""Scoring speed: a submission of 30 sequences x 1000 frames (poses included, so the
collision metric runs), cut evenly from every sample sequence (a representative
mix of walking and interaction) and, separately, from six contact-heavy ones;
and the same collision metric done naively (every vertex, every frame, trimesh
signed distance) on a few frames, as a per-frame ratio. Targets (2 cores): the
contact-heavy submission under 3 s warm and 10 s cold; scored on one thread too,
in the same run, for the threads' share."""

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from core.config import RunOptions
from tests.conftest import FORCE_SAMPLE

SEQS, FRAMES, NAIVE_FRAMES = 30, 1000, 3
SOURCES = ["0630_76-2", "0630_37-3", "260923_10_1_1", "040723_9_1", "0630_31-2", "260923_08_1_3"]


def _source_dataset(tmp: Path) -> Path:
    from processing.import_force import ImportForceConfig, import_force

    if (FORCE_SAMPLE / "force_npz").is_dir():
        release, only = FORCE_SAMPLE, None
    else:
        from tests.processing.release_builder import synthetic_sequence, write_release

        seqs = {f"syn{i}": synthetic_sequence(frames=1200, seed=i) for i in range(3)}
        release = write_release(tmp / "release", seqs, [(n, 1, "B", "F", 1, 10) for n in seqs])
        only = list(seqs)
    out = tmp / "source"
    import_force(ImportForceConfig(release=release, out=out, model="standin", only=only,
                                   run=RunOptions(progress=False, workers=2)))
    return out


def _crop_dataset(src: Path, dst: Path, only: list[str] | None = None) -> list[str]:
    """30 processed sequences of 1000 frames cut from the source sequences."""
    from core.atomic_io import atomic_save_npz

    shutil.copytree(src / "objects", dst / "objects")
    (dst / "sequences").mkdir(parents=True)
    files = sorted(p for p in (src / "sequences").glob("*.npz") if only is None or p.stem in only)
    names = []
    for i in range(SEQS):
        z = dict(np.load(files[i % len(files)], allow_pickle=False))
        t = z["joints"].shape[0]
        start = (i * 137) % max(1, t - FRAMES)
        idx = np.arange(start, start + FRAMES) % t
        out = {k: (v[idx] if v.ndim and v.shape[0] == t else v) for k, v in z.items()}
        name = f"crop{i:02d}"
        out["sequence_id"] = np.array(name)
        atomic_save_npz(dst / "sequences" / f"{name}.npz", out)
        names.append(name)
    (dst / "splits.json").write_text(json.dumps({"train": [], "val": [], "test": names}))
    return names


_KERNEL_START = """
import sys
import time
t = time.perf_counter()
import numpy as np
from benchmark.collision import CollisionTester
from core.body.standin import load_standin
from core.sdf import DistanceField
field = DistanceField(np.zeros(3), 0.01, np.ones((8, 8, 8), np.float32))
tester = CollisionTester(load_standin(), field, backend=sys.argv[1])
tester.run(np.zeros((1, 156)), None, np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)))
print(time.perf_counter() - t)
"""


def _kernel_start() -> tuple[float, float, float]:
    """Seconds a fresh process takes to import, compile and run the collision kernel on
    one frame with an empty numba cache; then with the cache that run wrote (what every
    scoring subprocess of the server pays); and the numpy path's start, for the
    imports' share."""
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp())
    return tuple(float(subprocess.run([sys.executable, "-c", _KERNEL_START, backend],
                                      env=env, check=True, capture_output=True, text=True
                                      ).stdout.split()[-1])
                 for backend in ("compiled", "compiled", "numpy"))


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    compile_s, load_s, numpy_s = _kernel_start()
    from benchmark import collision
    from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
    from benchmark.data import Dataset
    from benchmark.scoring import score
    from core.atomic_io import atomic_save_npz

    tmp = Path(tempfile.mkdtemp())
    source = _source_dataset(tmp)
    timings = {}
    for label, only in (("all", None), ("heavy", SOURCES)):
        names = _crop_dataset(source, tmp / label, only if (FORCE_SAMPLE / "force_npz").is_dir()
                              else None)
        ds = Dataset(tmp / label)
        sub = run_protocol(GroundTruthReplay(ds),
                           [offline_episode(s) for s in ds.sequences("test")], "offline")
        rng = np.random.default_rng(0)
        for k in [k for k in sub if k.endswith(("/joints", "/poses"))]:
            sub[k] = (sub[k] + rng.normal(scale=0.01, size=sub[k].shape)).astype(np.float32)
        path = atomic_save_npz(tmp / f"sub_{label}.npz", sub)
        t = time.perf_counter()
        score(path, tmp / label)  # cold: also measures the ground truth's own figures
        cold = time.perf_counter() - t
        t = time.perf_counter()
        res = score(path, tmp / label)  # warm: ground-truth figures cached, as on a server
        warm = time.perf_counter() - t
        t = time.perf_counter()
        score(path, tmp / label, workers=1)
        timings[label] = (warm, cold, time.perf_counter() - t)
    # the collision metric alone, culled, on every frame of the prediction
    seq = ds.sequence(names[0])
    model = ds.body_model(str(seq["body_model"]), str(seq["gender"]))
    field = ds.distance_field(str(seq["obj_id"]))
    tester = collision.CollisionTester(model, field)
    poses = sub[f"{names[0]}/poses"].astype(np.float64)
    trans = sub[f"{names[0]}/trans"].astype(np.float64)
    rot, obj = seq.obj_rot_matrices, seq["obj_trans"].astype(np.float64)
    t = time.perf_counter()
    tested = tester.run(poses, None, trans, rot, obj).vertices_tested
    culled = (time.perf_counter() - t) / FRAMES
    mesh = ds.object_mesh(str(seq["obj_id"]))
    frames = np.linspace(0, FRAMES - 1, NAIVE_FRAMES).astype(int)
    t = time.perf_counter()
    collision.naive_penetration(model, mesh.vertices, mesh.faces, poses[frames], None,
                              trans[frames], rot[frames], obj[frames])
    naive = (time.perf_counter() - t) / NAIVE_FRAMES
    t = time.perf_counter()
    field_s = 0.0
    from core.sdf import build_distance_field

    build_distance_field(mesh)
    field_s = time.perf_counter() - t
    return [
        {"figure": f"score {SEQS} sequences x {FRAMES} frames cut from every sample sequence "
                   "(offline, collision included; ground-truth figures cached)",
         "value": round(timings["all"][0], 2), "unit": "s", "target": "< 10 s"},
        {"figure": "the same, cold (the ground truth's collision measured too)",
         "value": round(timings["all"][1], 2), "unit": "s"},
        {"figure": f"score {SEQS} x {FRAMES} frames cut from 6 contact-heavy sequences "
                   "(warm / cold)", "value": f"{timings['heavy'][0]:.2f} / "
                                              f"{timings['heavy'][1]:.2f}", "unit": "s",
         "target": "< 3 s / < 10 s"},
        {"figure": "the same, warm, on one thread (every sample sequence / contact-heavy)",
         "value": f"{timings['all'][2]:.2f} / {timings['heavy'][2]:.2f}", "unit": "s"},
        {"figure": "collision metric, culled + distance field (compiled kernel)",
         "value": round(1e3 * culled, 3), "unit": "ms/frame"},
        {"figure": "  a fresh process's first frame: kernel compiled (empty numba cache) / "
                   "loaded from the cache / numpy path", "value": f"{compile_s:.2f} / "
                   f"{load_s:.2f} / {numpy_s:.2f}", "unit": "s"},
        {"figure": "  skin vertices looked up per frame (of the model's)",
         "value": f"{tested / FRAMES:.0f} of {model.num_vertices}", "unit": ""},
        {"figure": f"collision metric, naive trimesh (all vertices, {NAIVE_FRAMES} frames)",
         "value": round(1e3 * naive, 1), "unit": "ms/frame"},
        {"figure": "naive / culled per-frame ratio", "value": round(naive / culled, 1),
         "unit": "x"},
        {"figure": "distance field build (once per object)", "value": round(field_s, 2),
         "unit": "s"},
        {"figure": "MPJPE of the noisy submission (sanity)", "value": round(res["mpjpe_cm"], 3),
         "unit": "cm"},
    ]
