"""Kinect-Xsens synchronisation: the suit's clock against the cameras' clock.

Both sensors see the person move. From the cameras: the top of the person
among the foreground points (depth closer than the empty room by more than
``foreground_m``) of all calibrated cameras, in the world frame
(:func:`head_track`). From the suit: MVN's head segment. The motion signals are
the horizontal speed and the vertical velocity of each, smoothed with the same
zero-phase filter.

Per take, the lag (suit time minus camera time) is searched over
``+- search_s`` around the recordings' start difference by normalised
cross-correlation on a 240 Hz grid, then refined to sub-frame precision by
maximising the correlation over a continuous lag. A line through the takes'
lags gives the offset and the drift (ppm) of the suit's clock,
``t_suit = offset + (1 + drift 1e-6) t_kinect``; the report keeps each take's
correlation and per-window lag residuals. A take whose correlation stays weak
(or that overlaps too little) can be given a manual sync event instead (a clap
or a jump: ``TAKE:KINECT_FRAME:MVNX_INDEX``). The suit's streams are then
resampled onto every camera frame time.

It is a stage (:class:`SyncStage`): one work item, the session (the clock fit spans
its takes), whose inputs are the calibrated rig, each take's depth frames, timestamps
and MVNX and the empty-room depth; a second ``forcekit sync`` skips while they and its
outputs are unchanged, with the stamp in ``<out>/.forcekit/sync/``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.readers import registry
from capture.readers.image_sequence import take_streams
from capture.readers.mvnx import WORLD_FROM_MVN
from core.atomic_io import atomic_save_npz, atomic_write_json, read_json
from core.config import RunOptions, option, run_options
from core.errors import CaptureError, ConfigError
from core.stage import WorkItem

log = logging.getLogger(__name__)

GRID_HZ = 240.0
CHANNEL_WEIGHTS = np.array([1.0, 2.0])
"""Horizontal speed, vertical velocity: the head's vertical motion is the sharper clue."""


@dataclass
class SyncConfig:
    """Configuration of ``forcekit sync``."""

    session: Path = option(help="raw session folder (calibrated: <session>/calibrated/rig.json)")
    rig: Path | None = option(None, "calibrated rig.json (default <session>/calibrated/rig.json)")
    out: Path | None = option(None, "output folder (default <session>/synced)")
    search_s: float = option(3.0, "how far the lag is searched around the recordings' start "
                             "difference (s)")
    foreground_m: float = option(0.06, "depth closer than the empty room by this is the "
                                 "person or the object (m)")
    min_correlation: float = option(0.6, "a take whose correlation is weaker needs an --events "
                                    "entry")
    window_s: float = option(2.0, "window of the per-window lag residuals (s)")
    events: list[str] = option(default_factory=list, help="manual sync events "
                               "TAKE:KINECT_FRAME:MVNX_INDEX (the same instant in both)")
    run: RunOptions = run_options(progress=False)


def head_track(take_dir: Path, rig: dict, background: Path, foreground_m: float = 0.06,
               stride: int = 2, head_m: float = 0.22) -> tuple[np.ndarray, np.ndarray]:
    """(T,) camera device seconds and (T, 3) world track of the top of the person
    (metres, NaN where nothing moves): the height of the highest foreground points
    (99th percentile, all cameras fused) and the horizontal centroid of those within
    ``head_m`` below it. The head is seldom hidden by an object and moves with the
    body (walking bob, squats), so it is what both the cameras and the suit see."""
    from capture.foreground import DepthCamera

    cams = {c["serial"]: c for c in rig["cameras"]}
    streams = take_streams(take_dir)
    if not streams:
        raise CaptureError("sync", "no RGB-D stream in the take", file=take_dir)
    times = streams[0].timestamps
    per_frame: list[list[np.ndarray]] = [[] for _ in range(len(times))]
    for seq in streams:
        if seq.serial not in cams:
            raise CaptureError("sync", "not in the calibrated rig", seq.serial, take_dir)
        if len(seq) != len(times) or np.any(np.abs(seq.timestamps - times) > 2000):
            raise CaptureError("sync", "frames not hardware-synchronised with the first "
                               "camera's", seq.serial, seq.depth_dir)
        cam = DepthCamera.from_rig(cams[seq.serial], background, stride)
        for k in range(len(seq)):
            per_frame[k].append(cam.foreground(seq.depth(k), foreground_m, floor_m=0.1))
    track = np.full((len(times), 3), np.nan)
    for k, parts in enumerate(per_frame):
        w = np.concatenate(parts) if parts else np.zeros((0, 3))
        if len(w) < 50:
            continue
        top = np.percentile(w[:, 1], 99)
        head = w[w[:, 1] > top - head_m]
        track[k] = [head[:, 0].mean(), top, head[:, 2].mean()]
    return times / 1e6, track


def motion_signal(t: np.ndarray, pos: np.ndarray, smooth_s: float = 0.15) -> np.ndarray:
    """(N, 2) horizontal speed and vertical velocity (m/s) of positions (N, 3), world
    (+y up), at times ``t`` (s), after a zero-phase Savitzky-Golay smoothing."""
    from scipy.signal import savgol_filter

    pos = np.asarray(pos, np.float64).copy()
    ok = np.isfinite(pos).all(axis=1)
    if ok.sum() < 10:
        raise CaptureError("sync", f"only {int(ok.sum())} frames with the person visible")
    for a in range(3):
        pos[~ok, a] = np.interp(t[~ok], t[ok], pos[ok, a])
    dt = float(np.median(np.diff(t)))
    win = max(5, int(round(smooth_s / dt)) | 1)
    v = savgol_filter(pos, win, 2, deriv=1, delta=dt, axis=0)
    return np.stack([np.hypot(v[:, 0], v[:, 2]), v[:, 1]], axis=1)


def _zscore(x):
    s = x.std(axis=0)
    return (x - x.mean(axis=0)) / np.where(s > 1e-9, s, 1.0)


def correlation(tk: np.ndarray, sk: np.ndarray, ts: np.ndarray, ss: np.ndarray,
                lag: float, keep: np.ndarray | None = None) -> float:
    """Mean over channels of the normalised correlation of the camera signal ``sk`` (at
    camera times ``tk``, those in ``keep``) with the suit signal ``ss`` (suit times
    ``ts``) interpolated at ``tk + lag``: a smooth function of a continuous lag."""
    sel = (tk + lag >= ts[0]) & (tk + lag <= ts[-1])
    if keep is not None:
        sel &= keep
    if sel.sum() < 10:
        return -1.0
    a = sk[sel]
    b = np.stack([np.interp(tk[sel] + lag, ts, ss[:, c]) for c in range(ss.shape[1])], 1)
    per = np.sum(_zscore(a) * _zscore(b), axis=0) / sel.sum()
    w = CHANNEL_WEIGHTS[: per.size]
    return float(np.sum(w * per) / np.sum(w))


def find_lag(tk, sk, ts, ss, guess: float, search_s: float,
             keep: np.ndarray | None = None) -> tuple[float, float]:
    """(lag, correlation): a search on a 1 / 240 s grid around ``guess``, then a 0.25 ms
    grid around the best, then a parabola through the top three."""
    lags = guess + np.arange(-search_s, search_s + 1e-9, 1 / GRID_HZ)
    scores = np.array([correlation(tk, sk, ts, ss, lag) for lag in lags])
    best = float(lags[int(np.argmax(scores))])
    if keep is None:  # the frames that stay in the overlap around the best lag
        keep = (tk + best - 0.05 >= ts[0]) & (tk + best + 0.05 <= ts[-1])
    fine = best + np.arange(-1 / GRID_HZ, 1 / GRID_HZ + 1e-12, 0.00025)
    fs = np.array([correlation(tk, sk, ts, ss, lag, keep) for lag in fine])
    i = int(np.clip(np.argmax(fs), 1, len(fine) - 2))
    y0, y1, y2 = fs[i - 1], fs[i], fs[i + 1]
    den = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return float(fine[i] + np.clip(shift, -1, 1) * 0.00025), float(y1)


@dataclass
class TakeSync:
    take_id: str
    kinect_mid_s: float
    lag_s: float
    correlation: float
    method: str
    windows: list[dict] = field(default_factory=list)


def _parse_events(events: list[str]) -> dict[str, tuple[int, int]]:
    out = {}
    for e in events:
        parts = e.split(":")
        try:
            out[parts[0]] = (int(parts[1]), int(parts[2]))
        except (IndexError, ValueError) as exc:
            raise ConfigError(f"--events {e!r}: expected TAKE:KINECT_FRAME:MVNX_INDEX") from exc
    return out


def _resample(rec, s: np.ndarray) -> dict[str, np.ndarray]:
    """The suit's fields at suit times ``s`` (linear; quaternions normalised)."""
    ts = rec.time_s
    out = {}
    for key, arr in rec.fields.items():
        flat = arr.reshape(len(ts), -1)
        res = np.stack([np.interp(s, ts, flat[:, c]) for c in range(flat.shape[1])], axis=1)
        res = res.reshape((len(s),) + arr.shape[1:])
        if key.endswith("rientation"):
            res /= np.linalg.norm(res, axis=-1, keepdims=True)
        out[key] = res
    return out


def _sync_takes(session: Path) -> list[tuple[str, Path, dict]]:
    """(take id, take folder, take.json) of every take that has a suit stream (a
    reader of role ``suit``: MVNX)."""
    doc = read_json(session / "session.json")
    takes = []
    for take in doc.get("takes", []):
        tdir = session / take["path"]
        tdoc = read_json(tdir / "take.json")
        if registry.streams_with_role(tdoc, "suit", tdir / "take.json"):
            takes.append((take["take_id"], tdir, tdoc))
    return takes


def sync_paths(cfg: SyncConfig) -> tuple[list[Path], list[Path]]:
    """(inputs, outputs) of ``forcekit sync``: inputs are ``session.json``, the calibrated
    rig, the empty-room depth and, per take with an MVNX, its ``take.json``, MVNX,
    timestamps and depth frames; outputs ``sync.json`` and each such take's
    ``<take>/suit_on_kinect.npz``."""
    session = Path(cfg.session)
    doc = read_json(session / "session.json")
    rig = Path(cfg.rig) if cfg.rig else session / "calibrated" / "rig.json"
    out = Path(cfg.out) if cfg.out else session / "synced"
    background = session / doc.get("background", "background")
    inputs = [session / "session.json", rig]
    if background.is_dir():
        inputs += sorted(p for p in background.rglob("*.png") if p.parent.name == "depth")
    outputs = [out / "sync.json"]
    for tid, tdir, tdoc in _sync_takes(session):
        inputs.append(tdir / "take.json")
        inputs += registry.stream_files(tdir, tdoc, ("suit", "camera"))
        outputs.append(out / tid / "suit_on_kinect.npz")
    return list(dict.fromkeys(inputs)), outputs


class SyncStage:
    """``sync`` as a stage: one item (the session) from its depth, timestamps and MVNX
    to ``sync.json`` and the suit's streams on each take's camera frame times."""

    name = "sync"
    version = "1"

    def plan(self, cfg: SyncConfig) -> list[WorkItem]:
        rig = Path(cfg.rig) if cfg.rig else Path(cfg.session) / "calibrated" / "rig.json"
        if not rig.is_file():
            raise ConfigError(f"{rig}: no calibrated rig; run forcekit calibrate --session "
                              f"{cfg.session} first")
        inputs, outputs = sync_paths(cfg)
        if len(outputs) == 1:
            raise CaptureError("sync", "no take has both camera streams and an MVNX",
                               file=cfg.session)
        return [WorkItem("session", inputs, outputs)]

    def process(self, item: WorkItem, cfg: SyncConfig) -> None:
        synchronise(cfg)


def run_sync(cfg: SyncConfig) -> dict:
    """Run the sync stage (skipped while up to date); returns {"report": sync.json,
    "summary": its content, "run": the runner's report}."""
    from core.runner import run_single

    report = run_single(SyncStage(), cfg)
    path = sync_paths(cfg)[1][0]
    return {"report": path, "summary": json.loads(path.read_text()), "run": report}


def synchronise(cfg: SyncConfig) -> dict:
    """Estimate the suit's clock against the cameras'; write the report and each take's
    suit streams on the camera frame times (what the stage's one item does)."""
    t0 = time.perf_counter()
    session = Path(cfg.session)
    doc = json.loads((session / "session.json").read_text())
    rig_path = Path(cfg.rig) if cfg.rig else session / "calibrated" / "rig.json"
    if not rig_path.is_file():
        raise ConfigError(f"{rig_path}: no calibrated rig; run forcekit calibrate --session "
                          f"{session} first")
    rig = json.loads(rig_path.read_text())
    out = Path(cfg.out) if cfg.out else session / "synced"
    events = _parse_events(cfg.events)
    background = session / doc.get("background", "background")
    loaded = []
    for tid, tdir, tdoc in _sync_takes(session):
        stream, reader = registry.streams_with_role(tdoc, "suit", tdir / "take.json")[0]
        path = reader.stream_path(tdir, stream)
        rec = reader.open_stream(tdir, stream)
        if len(rec) < 10 or "position" not in rec.fields:
            raise CaptureError("sync", "the MVNX has no segment positions to synchronise on",
                               file=path)
        if "Head" not in rec.segments:
            raise CaptureError("sync", f"no Head segment in the suit's configuration "
                               f"({rec.configuration})", file=path)
        tk, top = head_track(tdir, rig, background, cfg.foreground_m)
        loaded.append((tid, tdir, path, rec, tk, top))
    if not loaded:
        raise CaptureError("sync", "no take has both camera streams and an MVNX", file=session)
    # the recordings' start differences agree across takes up to how far apart an operator
    # starts them: a take that lies elsewhere on the suit's clock does not overlap its cameras
    guesses = np.array([rec.time_s[0] - tk[0] for _, _, _, rec, tk, _ in loaded])
    session_guess = float(np.median(guesses))
    takes, data = [], {}
    for (tid, tdir, path, rec, tk, top), guess in zip(loaded, guesses, strict=True):
        ts = rec.time_s
        if len(loaded) >= 3:
            lo, hi = tk[0] + session_guess, tk[-1] + session_guess
            if min(hi, ts[-1]) - max(lo, ts[0]) + 2 * cfg.search_s < 1.0:
                raise CaptureError(
                    "sync", f"take {tid}: the suit's recording ({ts[0]:.3f}-{ts[-1]:.3f} s on "
                    f"its clock) and the cameras' ({tk[0]:.3f}-{tk[-1]:.3f} s, that is "
                    f"{lo:.3f}-{hi:.3f} s through the other takes' clock offset) have no "
                    "overlap in time", file=path)
        head = rec.fields["position"][:, rec.segment("Head")] @ WORLD_FROM_MVN.T
        sk, ss = motion_signal(tk, top), motion_signal(ts, head)
        if tid in events:
            kf, mi = events[tid]
            idx = np.flatnonzero(rec.index == mi)
            if not (0 <= kf < len(tk)) or not idx.size:
                raise CaptureError("sync", f"event frames {kf} / {mi} not in the take",
                                   file=tdir, frame=kf)
            lag = float(ts[idx[0]] - tk[kf])
            corr, method = correlation(tk, sk, ts, ss, lag), "event"
        else:
            lag, corr = find_lag(tk, sk, ts, ss, float(guess), cfg.search_s)
            method = "correlation"
        ts_ = TakeSync(tid, float(0.5 * (tk[0] + tk[-1])), lag, corr, method)
        w = cfg.window_s
        for a in np.arange(tk[0], tk[-1] - w + 1e-9, w):
            sel = (tk >= a) & (tk < a + w)
            if sel.sum() < 10:
                continue
            wl, wc = find_lag(tk, sk, ts, ss, lag, 0.05, keep=sel)
            ts_.windows.append({"start_s": round(float(a - tk[0]), 3), "lag_s": wl,
                                "correlation": round(wc, 4)})
        takes.append(ts_)
        data[tid] = (tk, rec)
    good = [t for t in takes if t.method == "event" or t.correlation >= cfg.min_correlation]
    weak = [t for t in takes if t not in good]
    for t in weak:
        log.warning("sync: take %s correlates weakly (%.2f < %.2f): not used in the clock fit; "
                    "give a manual event with --events if it matters", t.take_id,
                    t.correlation, cfg.min_correlation)
    if not good:
        best = max(t.correlation for t in takes)
        raise CaptureError("sync", f"no take correlates (best {best:.2f}"
                           f" < {cfg.min_correlation}); give a manual sync event with --events "
                           "TAKE:KINECT_FRAME:MVNX_INDEX", file=session)
    x = np.array([t.kinect_mid_s for t in good])
    y = np.array([t.lag_s for t in good])
    if len(good) >= 2 and np.ptp(x) > 60:
        drift, offset = np.polyfit(x, y, 1)
    else:
        drift, offset = 0.0, float(np.mean(y - 0.0 * x))
    fit = lambda t: offset + drift * t  # noqa: E731
    report = {"session": str(session), "model": "t_suit = offset_s + (1 + drift_ppm 1e-6) "
              "t_kinect (seconds; suit: MVNX ms / 1000, kinect: device time)",
              "offset_s": float(offset), "drift_ppm": float(drift * 1e6),
              "drift_measured": bool(len(good) >= 2 and np.ptp(x) > 60),
              "takes": [], "weak_takes": [t.take_id for t in weak]}
    for t in takes:
        res_ms = 1000 * (t.lag_s - fit(t.kinect_mid_s))
        report["takes"].append({
            "take_id": t.take_id, "method": t.method, "lag_s": t.lag_s,
            "correlation": round(t.correlation, 4), "kinect_mid_s": t.kinect_mid_s,
            "residual_ms": round(res_ms, 3), "used_in_fit": t in good,
            "windows": [{**w, "residual_ms": round(1000 * (w["lag_s"] - fit(t.kinect_mid_s)), 3)}
                        for w in t.windows]})
        tk, rec = data[t.take_id]
        s = offset + (1 + drift) * tk if report["drift_measured"] else tk + t.lag_s
        resampled = _resample(rec, s)
        valid = (s >= rec.time_s[0]) & (s <= rec.time_s[-1])
        atomic_save_npz(out / t.take_id / "suit_on_kinect.npz", {
            "kinect_time_s": tk, "suit_time_s": s, "valid": valid,
            "segments": np.array(rec.segments), "sensors": np.array(rec.sensors),
            **{f"mvn/{k}": v.astype(np.float32) for k, v in resampled.items()}})
    report["seconds"] = round(time.perf_counter() - t0, 3)
    path = atomic_write_json(out / "sync.json", report)
    return {"report": path, "summary": report}
