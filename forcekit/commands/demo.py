"""``forcekit demo``: run every stage that exists, end to end, check each against the
ground truth, and say where each output is. ``make demo`` is the quick run (about
3 minutes on 2 cores: a short session at 15 frames/s); ``make demo FULL=1`` the full
one (:data:`FULL`). Today:

1. the body model (stand-in unless ``FORCEKIT_BODY_MODELS`` has SMPL files)
   and its rest mesh;
2. a simulated raw session (``forcekit sim``: procedural takes of carrying,
   pushing (and with ``--full`` pulling), 4 RGB-D cameras as images and MKV, the
   Xsens MVNX, ChArUco captures, ground truth, the person unlike the fitting model),
   calibrated (``forcekit calibrate``) and synchronised (``forcekit sync``), tracked
   (``forcekit track``: objects, body fits, IMU fusion, labels), and all of it
   checked against the ground truth (``evaluate-capture``);
3. the tracked sequences as a processed dataset, split, exported to AMASS /
   USD / BVH, plotted and rendered;
4. the benchmark's two reference methods scored on it, offline and online, and
   FORCE (with ``--full`` NSM too) trained briefly on its train split and scored the
   same way; one take augmented with two shapes of the library (contact transfer and
   full-body IK); then the benchmark server hosting the dataset (SQLite), FORCE's
   files (``--full``: every benchmark file) submitted through the client, scored by
   the server's worker and read off its leaderboard;
5. with ``--release`` (the FORCE release or its sample): the ``body pose``
   stage (run twice: the rerun skips up-to-date work), the import of a few
   sequences with every label, splits and the reference methods offline (``--full``:
   the same dataset steps and benchmark as the simulated data, and a simulated take
   replaying an imported sequence).

A line is printed at least every :data:`TICK_S` seconds.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from core.atomic_io import atomic_save_npz
from core.config import RunOptions, option
from core.errors import ConfigError
from core.runner import run_stage
from forcekit.cli import Command
from forcekit.commands.body import BodyMeshConfig, body_info, run_mesh
from processing.motion_joints import BodyPoseConfig, BodyPoseStage
from schemas import validate_path

QUICK = {"takes": 3, "seconds": 5.0, "fps": 15.0, "sequences": 4}
"""The default demo: three takes (two-handed carry, push, one-handed carry) of 5 s at
15 frames/s, 12 calibration poses; FORCE trained briefly (not NSM too); four release
sequences, scored offline; two of the benchmark files go through the server. Every
stage runs, on fewer frames."""
FULL = {"takes": 4, "seconds": 6.0, "fps": 30.0, "sequences": 4}
"""``--full`` (``make demo FULL=1``): four takes of 6 s at 30 frames/s (the pull too),
four release sequences with exports, a render and both protocols, a take replaying one
of them, and every benchmark file through the server."""
MINUTES = {False: 2.5, True: 5.5}
"""What the demo takes on 2 quiet cores (measured; the README gives the figures)."""
PROTOCOLS = ("offline", "online")
TICK_S = 10.0
"""The demo prints a line at least this often while a step runs."""


@dataclass
class DemoConfig:
    """Configuration of ``forcekit demo``."""

    out: Path = option(Path("demo_out"), "folder for every output of the demo")
    release: Path | None = option(None, "a FORCE release folder (with force_npz/): also "
                                  "import a few of its sequences and run the dataset steps "
                                  "and the benchmark on them")
    full: bool = option(False, "the full run: 4 takes of 6 s at 30 frames/s, 4 release "
                        "sequences with exports and a render, and a simulated take "
                        "replaying one of them")
    sequences: int | None = option(None, "how many release sequences to import "
                                   "(default 3; 4 with --full)")
    takes: int | None = option(None, "simulated takes, cycling through two-handed carry, "
                               "push, one-handed carry and pull (default 3; 4 with --full)")
    seconds: float | None = option(None, "length of each simulated take (s; default 5; 6 "
                                   "with --full)")
    fps: float | None = option(None, "the simulated cameras' frame rate (15 by default, 30 "
                               "with --full: the Azure Kinect's modes)")
    scale: float = option(0.5, "simulated image resolution relative to the Azure Kinect")

    def preset(self, key: str):
        value = getattr(self, key)
        return (FULL if self.full else QUICK)[key] if value is None else value


class _Ticker:
    """Prints ``... <what>: N s`` every :data:`TICK_S` seconds until closed, so that a
    step that prints nothing for a while still shows it is working."""

    def __init__(self, what: str):
        import threading

        self.what, self.t0 = what, time.perf_counter()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(TICK_S):
            print(f"      ... {self.what}: {time.perf_counter() - self.t0:.0f} s", flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()


def run_demo(cfg: DemoConfig) -> int:
    out = Path(cfg.out)
    t0 = time.perf_counter()
    steps: list[tuple[str, str]] = []
    other = "" if cfg.full else f" (make demo FULL=1: the full run, about {MINUTES[True]} min)"
    print(f"forcekit demo{' --full' if cfg.full else ''}: about {MINUTES[cfg.full]} min on 2 "
          f"quiet cores{other}; a line at least every {TICK_S:.0f} s", flush=True)
    info = body_info()
    print(f"[1/4] body model: {info['id']} ({info['kind']}), {info['joints']} joints, "
          f"height {info['height_m']:.3f} m, mass {info['mass_kg']:.1f} kg")
    steps.append(("body model", info["source"]))
    mesh = out / "body" / f"{info['name']}_rest.ply"
    run_mesh(BodyMeshConfig(out=mesh))
    steps.append(("rest mesh", str(mesh)))

    ok = _simulated(cfg, out, steps)
    if cfg.release is not None:
        ok = _force_pipeline(cfg, out, steps) and ok
    else:
        print("[4/4] no --release: the FORCE import and its benchmark are skipped (make demo "
              "passes the release when ../shared/data has it)")
    print(f"done in {time.perf_counter() - t0:.0f} s. Outputs:")
    for what, where in steps:
        print(f"      {what:<40} {where}")
    print("      Host the benchmark with make serve (the data make baselines used when it "
          "is there, else the FORCE sample; the reference methods as its bounds).")
    looks = [where for what, where in steps if what in ("simulated processed dataset",
                                                         "FORCE: processed dataset")]
    if looks:
        print(f"      Look at the data in a browser: forcekit view {looks[-1]} "
              "(docs/looking-at-the-data.md)")
    return 0 if ok else 1


def _simulated(cfg: DemoConfig, out: Path, steps: list[tuple[str, str]]) -> bool:
    """Simulate a session; track it, check every step against its ground truth, and use
    the tracked sequences as the processed dataset."""
    from capture.sim.session import SimConfig, simulate

    t = time.perf_counter()
    takes, seconds, fps = cfg.preset("takes"), cfg.preset("seconds"), cfg.preset("fps")
    with _Ticker(f"simulating {takes} takes x 4 cameras, {seconds:g} s at {fps:g} frames/s"):
        session = simulate(SimConfig(out=out / "sim_session", takes=takes, seconds=seconds,
                                     fps=fps, scale=cfg.scale, cameras=4,
                                     calibration_poses=20 if cfg.full else 12, seed=0))
    errors = validate_path(session)[1]
    truth = json.loads((session / "ground_truth" / "truth.json").read_text())
    print(f"[2/4] simulated session in {time.perf_counter() - t:.0f} s: "
          f"{len(truth['takes'])} takes x 4 cameras (images + MKV) at {fps:g} frames/s + "
          f"Xsens MVNX, {'valid' if not errors else errors[0].message()}", flush=True)
    for take in truth["takes"]:
        print(f"      {take['take_id']}: {take['motion']}, {take['frames']} frames, "
              f"{take['outcome']}")
    steps += [("simulated raw session", str(session)),
              ("its ground truth", str(session / "ground_truth"))]
    from capture.evaluate import evaluate_calibration, evaluate_capture, evaluate_sync
    from processing.session_pipeline import process_session

    def report(step: str, res: dict) -> None:
        ev = {"calibrate": evaluate_calibration, "sync": evaluate_sync}.get(
            step, evaluate_capture)(session)
        if step == "calibrate":
            print(f"      calibration in {res['summary']['seconds']:.1f} s: worst focal error "
                  f"{ev['focal_error_pct']:.3f} %, reprojection {ev['reprojection_rms_px']:.2f}"
                  f" px, camera position {ev['camera_position_error_mm']:.1f} mm, rotation "
                  f"{ev['camera_rotation_error_deg']:.3f} deg, up axis "
                  f"{ev['up_axis_error_deg']:.3f} deg (against the ground truth)", flush=True)
            steps.append(("calibrated rig + report + picture", str(res["rig"].parent)))
        elif step == "sync":
            drift = (f"{ev['sync_drift_error_ppm']:.1f} ppm"
                     if ev["sync_drift_error_ppm"] is not None else "not measurable")
            print(f"      sync: suit clock offset and drift found in "
                  f"{res['summary']['seconds']:.1f} s; worst offset error "
                  f"{ev['sync_offset_error_ms']:.2f} ms, drift error {drift}", flush=True)
            steps.append(("sync report + suit on the camera frames", str(res["report"].parent)))
        else:
            print(f"      tracked in {sum(res['seconds'].values()):.0f} s "
                  f"({', '.join(f'{k} {v:.0f} s' for k, v in res['seconds'].items())}): object "
                  f"{ev['object_translation_error_cm']:.2f} cm / "
                  f"{ev['object_rotation_error_deg']:.2f} deg, body MPJPE "
                  f"{ev['body_mpjpe_cm']:.2f} cm after IMU fusion "
                  f"({ev['body_mpjpe_fit_only_cm']:.2f} cm fitted alone), contact F1 "
                  f"{ev['contact_f1']:.3f}, force error {ev['force_error_pct']:.1f} % "
                  "(worst take, against the ground truth)", flush=True)
            steps.extend([("object tracks, body fits, fused bodies", str(session / "tracked")),
                          ("tracking report + quality plot",
                           str(res["label"]["tracking_report"].parent))])

    with _Ticker("calibrate, sync, track (objects, body fits, IMU fusion, labels)"):
        process_session(session, run=RunOptions(workers=0, progress=False), on_step=report)
    data = out / "sim_dataset"
    for sub in ("sequences", "objects"):
        if (data / sub).exists():
            shutil.rmtree(data / sub)
        shutil.copytree(session / "processed" / sub, data / sub)
    print(f"[3/4] processed dataset tracked from the simulated session: {data}")
    steps.append(("simulated processed dataset", str(data)))
    _dataset_steps(data, out / "sim_render", steps, "sim",
                   methods=("force", "nsm") if cfg.full else ("force",))
    with _Ticker("augmenting a take with two library shapes"):
        _augment(data, out, steps)
    with _Ticker("benchmark server: start, upload, score, leaderboard"):
        _server(data, out, steps, every_file=cfg.full)
    return not errors


def _augment(data: Path, out: Path, steps: list[tuple[str, str]]) -> None:
    """Two new object shapes for the first simulated take (contact transfer + IK)."""
    from augmentation.stage import AugmentConfig, AugmentStage, finalize

    t = time.perf_counter()
    first = sorted((data / "sequences").glob("*.npz"))[0].stem
    cfg = AugmentConfig(input=data, out=out / "sim_augmented", variants=2, per_category=1,
                        only=[first], run=RunOptions(progress=False))
    report = run_stage(AugmentStage(), cfg)
    if report.failed:
        raise ConfigError(f"augmentation failed: {report.failed}")
    res = finalize(cfg)
    gaps = ", ".join(f"{v['shape_id']} {v['results']['hand_surface_max_mm']:.1f} mm"
                     for v in res["variants"])
    print(f"      augmented {first} with 2 library shapes in {time.perf_counter() - t:.0f} s "
          f"(worst hand-to-surface gap at contact frames: {gaps})")
    steps += [("sim: augmented dataset + records", str(cfg.out / "augmentation.json")),
              ("sim: shape library catalogue", str(cfg.out / "shapes" / "catalogue.json"))]


def _server(data: Path, out: Path, steps: list[tuple[str, str]], every_file: bool) -> None:
    """Host the simulated dataset on the benchmark server (SQLite, one scoring worker),
    submit the demo's benchmark files through the client (``every_file`` False: FORCE's
    offline and online ones) and read the leaderboard."""
    import signal
    import socket
    import subprocess
    import sys

    from benchmark.client import Client, ClientError
    from benchmark.server import admin
    from benchmark.server.db import Database, migrate
    from benchmark.server.settings import ServerSettings
    from forcekit.commands.server import settings_args

    t = time.perf_counter()
    settings = ServerSettings(data=data, state=out / "server")
    migrate(settings.database_url)
    db = Database(settings.database_url)
    admin.init(db, settings, test_quota=(20, 200))  # the demo submits 8 files at once
    try:
        token = admin.create_user(db, "demo", "demo-team")
    except ConfigError:  # a rerun of the demo
        token = admin.create_token(db, "demo")
    db.dispose()
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    log = open(out / "server" / "server.log", "ab")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "forcekit", "serve", *settings_args(settings),
                             "--port", str(port), "--workers", "1", "--no-migrate"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        with Client(url, token) as client:
            for _ in range(300):
                try:
                    client.leaderboard("test")
                    break
                except ClientError:
                    if proc.poll() is not None:
                        break
                    time.sleep(0.2)
            else:
                proc.kill()
            if proc.poll() is not None:
                raise ConfigError(f"the demo server did not start (see {log.name})")
            files = sorted((data.parent / "sim_benchmark").glob(
                "*.npz" if every_file else "force_*.npz"))
            ids = [client.submit(f, "test")["id"] for f in files]
            states = [client.wait(i, timeout_s=300)["state"] for i in ids]
            boards = {p: client.leaderboard("test", p) for p in ("offline", "online")}
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        log.close()
    print(f"      benchmark server: {len(ids)} submissions uploaded, "
          f"{states.count('scored')} scored by its worker in {time.perf_counter() - t:.0f} s; "
          "leaders: " + ", ".join(
              f"{p} {b['entries'][0]['method']}" for p, b in boards.items() if b["entries"]))
    steps += [("sim: server state (SQLite, uploads)", str(settings.state)),
              ("sim: server host token", str(Path(settings.state) / admin.ADMIN_TOKEN_FILE))]


def _dataset_steps(data: Path, render_dir: Path, steps: list[tuple[str, str]],
                   label: str, publish: bool = True, methods: tuple[str, ...] = ()) -> None:
    """Split, export, plot, render and benchmark a processed dataset (``publish``
    False: split and benchmark only; ``methods``: baselines to train briefly)."""
    t = time.perf_counter()
    written = []
    if publish:
        from processing.publish import publish_dataset

        with _Ticker(f"{label}: splits, exports (AMASS, USD, glTF, BVH), plots, video"):
            res = publish_dataset(data, render_dir)
        sp = res["splits"]
        written = [(f"{label}: exports (AMASS, USD, glTF, BVH)", str(res["exports"])),
                   (f"{label}: plots", str(res["plots"])),
                   (f"{label}: video", str(res["video"])),
                   (f"{label}: contact sheet", str(res["contact_sheet"]))]
    else:
        from processing.splits import SplitsConfig, run_splits

        sp = run_splits(SplitsConfig(data=data, test_fraction=0.25, val_fraction=0.25))
    print("      splits: " + ", ".join(f"{k} {len(v)}" for k, v in sp["splits"].items()) +
          (f"; exports, plots and a rendered video written in {time.perf_counter() - t:.0f} s"
           if publish else ""), flush=True)
    steps += [(f"{label}: splits + archives", str(data / "splits.json")),
              (f"{label}: manifest", str(sp["manifest"]))] + written
    with _Ticker(f"{label}: benchmark"):
        _benchmark(data, data.parent / f"{label}_benchmark", steps, label,
                   PROTOCOLS if publish or label == "sim" else ("offline",), methods)


def _force_pipeline(cfg: DemoConfig, out: Path, steps: list[tuple[str, str]]) -> bool:
    """Body pose stage, import of a few release sequences, dataset steps (with
    ``--full`` exports, a render and a replayed take)."""
    from processing.import_force import ImportForceConfig, import_force

    src = Path(cfg.release) / "force_npz"
    files = sorted(src.glob("*.npz"), key=lambda p: p.stat().st_size)[: cfg.preset("sequences")]
    if not files:
        raise ConfigError(f"{src}: no FORCE motion files (expected force_npz/*.npz)")
    motion_dir = out / "motion"
    motion_dir.mkdir(parents=True, exist_ok=True)
    for f in files:
        link = motion_dir / f.name
        if not link.exists():
            link.symlink_to(f.resolve())
    pose_cfg = BodyPoseConfig(motion=motion_dir, out=out / "body_pose",
                              run=RunOptions(progress=False))
    first_run = run_stage(BodyPoseStage(), pose_cfg)
    second_run = run_stage(BodyPoseStage(), pose_cfg)
    print(f"[4/4] FORCE release: {len(files)} sequence(s) from {src}")
    print(f"      body pose stage: {first_run.summary()}; rerun: {second_run.summary()}")
    steps.append(("FORCE: joints + centre of mass", str(pose_cfg.out)))
    data = out / "force"
    res = import_force(ImportForceConfig(release=Path(cfg.release), out=data,
                                         only=[f.stem for f in files],
                                         run=RunOptions(workers=2, progress=False)))
    print(f"      import: {res['assemble'].summary()}; "
          f"{len(res['plan'].index.annotated_without_npz)} annotated sequences lack an npz",
          flush=True)
    steps += [("FORCE: processed dataset", str(data)), ("FORCE: import report",
                                                         str(res["report"]))]
    _dataset_steps(data, out / "render", steps, "force", publish=cfg.full)
    errors = []
    if cfg.full:
        from capture.sim.session import SimConfig, simulate

        first = res["assemble"].outputs[0]
        with _Ticker(f"simulating a take replaying {first.stem}"):
            session = simulate(SimConfig(out=out / "sim_replay", motion=f"force:{first}",
                                         takes=1, seconds=1.0, scale=0.5,
                                         calibration_poses=20, seed=0))
        errors = validate_path(session)[1]
        print(f"      simulated take replaying {first.stem}: "
              f"{'valid' if not errors else errors[0].message()}")
        steps.append(("FORCE: replayed simulated session", str(session)))
    return not res["failures"] and not errors


def _baselines(ds, bench: Path, steps: list[tuple[str, str]], methods: tuple[str, ...]
               ) -> list[dict]:
    """Train ``methods`` briefly on the train split, roll them out offline and online,
    score them (small settings: the point is the pipeline, not the numbers)."""
    from baselines.common.checkpoint import save
    from baselines.common.rollout import rollout_arrays
    from baselines.common.trainer import TrainConfig, train
    from baselines.methods import method
    from benchmark.references import episodes
    from benchmark.scoring import score

    scores = []
    for name in methods:
        t = time.perf_counter()
        bundle = train(method(name), ds, cfg=TrainConfig(epochs=2, pae_epochs=2))
        ckpt = save(bundle, bench / "checkpoints" / f"{name}.pt")
        print(f"      trained {name} on {bundle.info['samples']} samples in "
              f"{time.perf_counter() - t:.0f} s (loss {bundle.info['loss'][0]:.3f} -> "
              f"{bundle.info['loss'][-1]:.3f})")
        for protocol in ("offline", "online"):
            sub = atomic_save_npz(bench / f"{name}_{protocol}.npz",
                                  rollout_arrays(bundle, ds, episodes(ds, protocol), protocol))
            scores.append(score(sub, ds.root))
        steps.append((f"sim: trained {name}", str(ckpt)))
    return scores


def _benchmark(data: Path, bench: Path, steps: list[tuple[str, str]], label: str,
               protocols: tuple[str, ...], methods: tuple[str, ...] = ()) -> None:
    """Score the two reference methods on ``protocols`` (the test split, the online
    trials) and, on the simulated data, the briefly trained baselines ``methods``."""
    from benchmark.data import Dataset
    from benchmark.references import score_references
    from benchmark.report import write_reports

    extra = f" and {' + '.join(methods)} trained briefly" if methods else ""
    print(f"      benchmark on the {label} test split: two reference methods{extra}, "
          f"{' + '.join(protocols)}", flush=True)
    scores = score_references(data, bench, protocols=protocols)
    if label == "sim":
        scores += _baselines(Dataset(data), bench, steps, methods)
    paths = write_reports(scores, bench)
    for s in scores:
        main = (f"MPJPE {s['mpjpe_cm']:.1f} cm" if s["protocol"] == "offline"
                else f"success {s['success_rate_pct']:.0f} %")
        print(f"      {s['method']:<20} {s['protocol']:<7} {main}")
    steps += [(f"{label}: benchmark submissions + scores", str(bench)),
              (f"{label}: benchmark report", str(paths["markdown"]))]


COMMANDS = [Command(("demo",), DemoConfig, run_demo,
                    "run every stage that exists on a small example and say where outputs are")]
