"""OAK-D recording without hardware: depthai's ReplayVideo (colour) and a host source of
depth frames feed the raw-session writer; without a device the command fails clearly."""

import datetime
import json

import numpy as np
import pytest

from tests.conftest import need

need("depthai")
import depthai as dai  # noqa: E402


def _video(path, frames):
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("ffv1", rate=30)
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "bgr0"
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in s.encode(None):
            c.mux(p)


def test_replayed_streams_are_written_as_a_raw_session(tmp_path):
    import cv2

    import schemas
    from capture.camera_model import Intrinsics
    from capture.oak import make_writer_class, run_pipeline, write_session_files

    n, w, h = 12, 160, 120
    rng = np.random.default_rng(0)
    colour = [np.full((h, w, 3), 20 * k, np.uint8) for k in range(n)]
    depth = [rng.integers(400, 5000, (h, w)).astype(np.uint16) for _ in range(n)]
    _video(tmp_path / "colour.avi", colour)

    class DepthSource(dai.node.ThreadedHostNode):
        def __init__(self):
            super().__init__()
            self.out = self.createOutput()

        def run(self):
            for k, d in enumerate(depth):
                if not self.isRunning():
                    break
                f = dai.ImgFrame()
                f.setCvFrame(d, dai.ImgFrame.Type.RAW16)
                f.setSequenceNum(k)
                f.setTimestamp(datetime.timedelta(seconds=k / 30))
                self.out.send(f)

    p = dai.Pipeline(False)
    replay = p.create(dai.node.ReplayVideo)
    replay.setReplayVideoFile(tmp_path / "colour.avi")
    replay.setOutFrameType(dai.ImgFrame.Type.BGR888i)
    replay.setLoop(False)
    replay.setFps(30)
    source = p.create(DepthSource)
    writer = p.create(make_writer_class())
    out = tmp_path / "session"
    writer.setup(out / "takes" / "take_000" / "oak" / "replay", n, 30.0, pair_by="sequence")
    replay.out.link(writer.color)
    source.out.link(writer.depth)
    run_pipeline(p, [writer], 30)
    lens = Intrinsics(w, h, 150.0, 150.0, w / 2 - 0.5, h / 2 - 0.5)
    write_session_files(out, "take_000", "box", [("replay", lens, lens, len(writer.stamps))],
                        30.0)
    assert schemas.validate_path(out) == ("session", [])
    folder = out / "takes" / "take_000" / "oak" / "replay"
    assert len(writer.stamps) == n and writer.dropped == 0
    for k in range(n):
        png = cv2.imread(str(folder / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(png, depth[k])
        jpg = cv2.imread(str(folder / "color" / f"{k:06d}.jpg"))
        assert abs(float(jpg.mean()) - 20 * k) < 3
    doc = json.loads((out / "takes" / "take_000" / "take.json").read_text())
    assert doc["streams"][0]["frames"] == n


def test_record_without_a_device_says_so(tmp_path, capsys):
    from forcekit.cli import main

    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK device is connected")
    assert main(["record", "oak", "--out", str(tmp_path / "s"), "--seconds", "1"]) == 1
    assert "no OAK device connected" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
