"""Recording OAK-D devices (Luxonis, depthai 3) into the raw-session layout.

``record_oak`` builds, per connected device, a pipeline of the colour camera
(``CAM_A``) and stereo depth (``CAM_B`` + ``CAM_C``, aligned to colour) feeding
:class:`RawSessionWriter`, a host node that pairs each colour frame with the
depth frame of the same capture and writes them as the raw session's image
sequences (JPEG colour, 16-bit PNG depth in mm, ``timestamps.csv`` of device
microseconds), then the session's ``session.json``, ``rig.json`` (the device's
factory intrinsics) and ``take.json``. Without a device it raises
:class:`core.errors.CaptureError` (``forcekit record oak`` exits non-zero).

The writer is a plain depthai host node, so the same pipeline runs without
hardware from depthai's ``ReplayVideo`` node (colour from a video file) and a
host source of depth frames: that is how it is tested. The live device graph
has not been run against a physical OAK in this project's CI.
"""

from __future__ import annotations

import datetime
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.camera_model import Intrinsics
from core.atomic_io import atomic_write_bytes, atomic_write_json, atomic_write_text
from core.config import option
from core.errors import CaptureError
from core.optional import require


def _dai():
    return require("depthai", "recording OAK devices", "depthai")


@dataclass
class RecordOakConfig:
    """Configuration of ``forcekit record oak``."""

    out: Path = option(help="session folder to write")
    seconds: float = option(10.0, "how long to record (s)")
    fps: float = option(30.0, "frame rate of colour and depth")
    width: int = option(1280, "colour width (depth is aligned to colour)")
    height: int = option(720, "colour height")
    take: str = option("take_000", "take id")
    object_id: str = option("unknown", "object of the take (key of the object table)")


def _encode(path: Path, img: np.ndarray, jpeg: bool) -> None:
    cv2 = require("cv2", "writing images", "opencv-contrib-python-headless")
    params = [cv2.IMWRITE_JPEG_QUALITY, 90] if jpeg else []
    ok, buf = cv2.imencode(path.suffix, img, params)
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def make_writer_class():
    """The host node class (defined lazily: depthai is an optional dependency)."""
    dai = _dai()

    class RawSessionWriter(dai.node.ThreadedHostNode):
        """Pairs colour and depth frames and writes them under ``folder``
        (``color/``, ``depth/``, ``timestamps.csv``); ``frames`` counts pairs written,
        ``dropped`` the frames that found no partner within half a frame."""

        def __init__(self):
            super().__init__()
            self.color = self.createInput()
            self.depth = self.createInput()
            self.folder: Path | None = None
            self.max_frames = 0
            self.fps = 30.0
            self.stamps: list[int] = []
            self.pair_by = "timestamp"
            self.dropped = 0
            self.done = threading.Event()
            self.error: BaseException | None = None

        def setup(self, folder: Path, max_frames: int, fps: float,
                  pair_by: str = "timestamp") -> None:
            """pair_by : ``timestamp`` (device time within half a frame, the live
            default) or ``sequence`` (sequence numbers, for sources that count alike)."""
            self.folder, self.max_frames, self.fps = Path(folder), max_frames, fps
            self.pair_by = pair_by

        @staticmethod
        def _us(msg) -> int:
            ts = msg.getTimestampDevice() if hasattr(msg, "getTimestampDevice") else \
                msg.getTimestamp()
            return int(round(ts.total_seconds() * 1e6))

        def run(self):
            try:
                half = 0.5e6 / self.fps
                c = d = None
                while self.isRunning() and len(self.stamps) < self.max_frames:
                    c = c or self.color.get()
                    d = d or self.depth.get()
                    tc, td = self._us(c), self._us(d)
                    if self.pair_by == "sequence":
                        kc, kd = c.getSequenceNum(), d.getSequenceNum()
                        apart, older_is_color = kc != kd, kc < kd
                    else:
                        apart, older_is_color = abs(tc - td) > half, tc < td
                    if apart:  # no partner: drop the older one
                        self.dropped += 1
                        if older_is_color:
                            c = None
                        else:
                            d = None
                        continue
                    k = len(self.stamps)
                    _encode(self.folder / "color" / f"{k:06d}.jpg", c.getCvFrame(), True)
                    depth = np.asarray(d.getFrame())
                    if depth.dtype != np.uint16:
                        depth = depth.astype(np.uint16)
                    _encode(self.folder / "depth" / f"{k:06d}.png", depth, False)
                    self.stamps.append(tc)
                    c = d = None
            except BaseException as exc:  # noqa: BLE001 (reported by the caller)
                if self.isRunning() and len(self.stamps) < self.max_frames:
                    self.error = exc
            finally:
                self.done.set()

        def finish(self) -> None:
            rows = "".join(f"{i},{t}\n" for i, t in enumerate(self.stamps))
            atomic_write_text(self.folder / "timestamps.csv", "frame,device_time_us\n" + rows)

    return RawSessionWriter


def write_session_files(out: Path, take: str, object_id: str,
                        cameras: list[tuple[str, Intrinsics, Intrinsics, int]],
                        fps: float) -> None:
    """session.json, rig.json and take.json for recorded ``cameras``
    [(serial, colour lens, depth lens, frames)] (depth aligned to colour)."""
    streams, rig_cams = [], []
    for serial, color, depth, frames in cameras:
        streams.append({"kind": "rgbd", "serial": serial, "color": f"oak/{serial}/color",
                        "depth": f"oak/{serial}/depth",
                        "timestamps": f"oak/{serial}/timestamps.csv", "frames": frames,
                        "fps": fps})
        rig_cams.append({"serial": serial, "model": "oak_d", "color": color.to_json(),
                         "depth": depth.to_json(), "depth_scale_m": 0.001,
                         "depth_to_color": {"R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]}})
    atomic_write_json(out / "takes" / take / "take.json", {
        "schema_version": "forcekit.take/1", "take_id": take, "object_id": object_id,
        "streams": streams, "notes": "recorded with forcekit record oak"})
    atomic_write_json(out / "rig.json", {
        "schema_version": "forcekit.rig/1", "rig_id": "oak", "calibrated": False,
        "world_frame": {"up": "+y", "units": "m"}, "cameras": rig_cams,
        "sync": {"clock": "software", "master": cameras[0][0], "frame_rate": fps}})
    atomic_write_json(out / "session.json", {
        "schema_version": "forcekit.raw_session/1", "session_id": out.name or "oak",
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "source": "rig", "rig": "rig.json", "takes": [{"take_id": take,
                                                       "path": f"takes/{take}"}]})


def run_pipeline(pipeline, writers: list, timeout_s: float) -> None:
    """Start ``pipeline``, wait for every writer to finish (or the timeout), stop it and
    raise what a writer raised."""
    pipeline.start()
    try:
        for w in writers:
            if not w.done.wait(timeout_s):
                raise CaptureError("record oak", f"no frames for {timeout_s:.0f} s",
                                   file=w.folder)
    finally:
        pipeline.stop()
    for w in writers:
        if w.error is not None:
            raise CaptureError("record oak", f"writing frames failed: {w.error!r}",
                               file=w.folder)
        w.finish()


def record_oak(cfg: RecordOakConfig) -> Path:
    """Record every connected OAK device; returns the session folder."""
    dai = _dai()
    devices = dai.Device.getAllAvailableDevices()
    if not devices:
        raise CaptureError("record oak", "no OAK device connected (depthai sees none); "
                           "check the USB / PoE connection")
    out = Path(cfg.out)
    frames = int(round(cfg.seconds * cfg.fps))
    writer_cls = make_writer_class()
    recorded = []
    for info in devices:
        device = dai.Device(info)
        serial = info.getDeviceId()
        p = dai.Pipeline(device)
        cam = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
        color = cam.requestOutput((cfg.width, cfg.height), dai.ImgFrame.Type.BGR888i,
                                  fps=cfg.fps)
        left = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
        right = p.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
        stereo = p.create(dai.node.StereoDepth)
        left.requestOutput((640, 400), fps=cfg.fps).link(stereo.left)
        right.requestOutput((640, 400), fps=cfg.fps).link(stereo.right)
        stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
        stereo.setOutputSize(cfg.width, cfg.height)
        writer = p.create(writer_cls)
        writer.setup(out / "takes" / cfg.take / "oak" / serial, frames, cfg.fps)
        color.link(writer.color)
        stereo.depth.link(writer.depth)
        run_pipeline(p, [writer], cfg.seconds + 30)
        calib = device.readCalibration()
        k = np.array(calib.getCameraIntrinsics(dai.CameraBoardSocket.CAM_A, cfg.width,
                                               cfg.height))
        dist = np.array(calib.getDistortionCoefficients(dai.CameraBoardSocket.CAM_A))[:8]
        lens = Intrinsics.from_opencv(cfg.width, cfg.height, k, dist)
        recorded.append((serial, lens, lens, len(writer.stamps)))
    write_session_files(out, cfg.take, cfg.object_id, recorded, cfg.fps)
    return out
