"""Per-frame world point clouds of a take: every calibrated camera's foreground
(:mod:`capture.foreground`), fused and voxel-downsampled."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from capture.foreground import DepthCamera
from capture.readers.image_sequence import take_streams
from core.errors import CaptureError
from core.optional import require


def fused_clouds(take_dir: Path, rig: dict, background: Path, voxel_m: float = 0.01,
                 stride: int = 1, margin_m: float = 0.05
                 ) -> Iterator[tuple[int, int, np.ndarray]]:
    """Yield (frame, device_time_us, (N, 3) world points) for each frame of a take."""
    o3d = require("open3d", "fusing point clouds", "open3d-cpu")
    cams = {c["serial"]: c for c in rig["cameras"]}
    streams = take_streams(take_dir)
    if not streams:
        raise CaptureError("segmentation", "no RGB-D stream in the take", file=take_dir)
    depth_cams = []
    for seq in streams:
        if seq.serial not in cams:
            raise CaptureError("segmentation", "not in the calibrated rig", seq.serial, take_dir)
        depth_cams.append(DepthCamera.from_rig(cams[seq.serial], background, stride))
    for k in range(len(streams[0])):
        pts = np.concatenate([cam.foreground(seq.depth(k), margin_m)
                              for cam, seq in zip(depth_cams, streams, strict=True)])
        if len(pts) and voxel_m > 0:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            pts = np.asarray(cloud.voxel_down_sample(voxel_m).points)
        yield k, int(streams[0].timestamps[k]), pts


def load_rig(session: Path) -> dict:
    path = Path(session) / "calibrated" / "rig.json"
    if not path.is_file():
        raise CaptureError("tracking", "no calibrated rig; run forcekit calibrate first",
                           file=path)
    return json.loads(path.read_text())
