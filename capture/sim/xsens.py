"""Simulated Xsens MVN suit: 23 segments, 17 IMUs, written as MVNX (FORMATS.md).

Segments follow the body model (each MVN segment takes the pose of an SMPL
joint); the MVN world is z up, x forward (the forcekit world's +z) at
calibration: ``p_mvn = MVN_FROM_WORLD @ p_world``. What is simulated:

- per segment the position / orientation / velocity / acceleration / angular
  velocity that MVN's fusion outputs, with its slow position drift
  (a random walk of ``position_drift_m_per_sqrt_s``), and orientations off by
  the heading drift and a fixed per-segment error (``segment_orientation_deg``);
- per sensor the orientation (segment orientation times a small fixed mounting
  rotation, with noise and a slow heading drift about the vertical) and the
  free acceleration (segment acceleration with bias and noise);
- the suit's own clock: ``t_xsens = offset_s + (1 + drift_ppm 1e-6) t_kinect``,
  60 Hz, with optional dropped frames; calibration frames (identity, tpose,
  tpose-isb) come before the normal frames.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_bytes
from core.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quat

NS = "http://www.xsens.com/mvn/mvnx"
FPS = 60.0
MVN_FROM_WORLD = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
SEGMENTS = (  # MVN full-body segment -> SMPL joint carrying its pose
    ("Pelvis", 0), ("L5", 3), ("L3", 3), ("T12", 6), ("T8", 9), ("Neck", 12), ("Head", 15),
    ("RightShoulder", 14), ("RightUpperArm", 17), ("RightForeArm", 19), ("RightHand", 21),
    ("LeftShoulder", 13), ("LeftUpperArm", 16), ("LeftForeArm", 18), ("LeftHand", 20),
    ("RightUpperLeg", 2), ("RightLowerLeg", 5), ("RightFoot", 8), ("RightToe", 11),
    ("LeftUpperLeg", 1), ("LeftLowerLeg", 4), ("LeftFoot", 7), ("LeftToe", 10),
)
SENSORS = ("Pelvis", "T8", "Head", "RightShoulder", "RightUpperArm", "RightForeArm",
           "RightHand", "LeftShoulder", "LeftUpperArm", "LeftForeArm", "LeftHand",
           "RightUpperLeg", "RightLowerLeg", "RightFoot", "LeftUpperLeg", "LeftLowerLeg",
           "LeftFoot")
PARENT = {"L5": "Pelvis", "L3": "L5", "T12": "L3", "T8": "T12", "Neck": "T8", "Head": "Neck",
          "RightShoulder": "T8", "RightUpperArm": "RightShoulder",
          "RightForeArm": "RightUpperArm", "RightHand": "RightForeArm", "LeftShoulder": "T8",
          "LeftUpperArm": "LeftShoulder", "LeftForeArm": "LeftUpperArm",
          "LeftHand": "LeftForeArm", "RightUpperLeg": "Pelvis",
          "RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg",
          "RightToe": "RightFoot", "LeftUpperLeg": "Pelvis", "LeftLowerLeg": "LeftUpperLeg",
          "LeftFoot": "LeftLowerLeg", "LeftToe": "LeftFoot"}


@dataclass(frozen=True)
class SuitNoise:
    """IMU and fusion error model (defaults: consumer-grade MEMS IMUs)."""

    orientation_deg: float = 0.5
    segment_orientation_deg: float = 1.0
    heading_drift_deg_per_min: float = 1.0
    acc_noise_m_s2: float = 0.05
    acc_bias_m_s2: float = 0.02
    mounting_deg: float = 5.0
    position_drift_m_per_sqrt_s: float = 0.003
    drop_rate: float = 0.0


@dataclass(frozen=True)
class SuitClock:
    """The suit's clock against the Kinect clock: offset (s) and drift (ppm)."""

    offset_s: float
    drift_ppm: float

    def to_xsens(self, t_kinect_s: np.ndarray) -> np.ndarray:
        return self.offset_s + (1.0 + 1e-6 * self.drift_ppm) * np.asarray(t_kinect_s)


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in np.asarray(a).ravel())


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def suit_frames(joints: np.ndarray, rotations: np.ndarray, fps: float, noise: SuitNoise,
                rng: np.random.Generator) -> dict[str, np.ndarray]:
    """MVN outputs from body kinematics.

    joints : (T, J, 3) metres, forcekit world; rotations : (T, J, 3, 3) global joint
    rotations. Returns per-frame arrays in the MVN frame: orientation (T, 23, 4) wxyz,
    position / velocity / acceleration / angularVelocity (T, 23, 3),
    sensorOrientation (T, 17, 4), sensorFreeAcceleration (T, 17, 3).
    """
    ids = [j for _, j in SEGMENTS]
    m = MVN_FROM_WORLD
    r = m @ rotations[:, ids] @ m.T
    p = joints[:, ids] @ m.T
    t = p.shape[0]
    drift = np.cumsum(rng.normal(scale=noise.position_drift_m_per_sqrt_s / np.sqrt(fps),
                                 size=(t, 1, 3)), axis=0)
    drift[..., 2] = 0.0  # MVN's drift is horizontal: the floor keeps the height
    p_out = p + drift
    dt = 1.0 / fps
    vel = np.gradient(p_out, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    dr = np.einsum("tsji,tsjk->tsik", r[:-1], r[1:])  # body-frame increments
    w_body = matrix_to_axis_angle(dr) / dt
    w = np.einsum("tsij,tsj->tsi", r[:-1], w_body)
    w = np.concatenate([w, w[-1:]], axis=0)
    seg_names = [n for n, _ in SEGMENTS]
    sidx = [seg_names.index(n) for n in SENSORS]
    mount = axis_angle_to_matrix(rng.normal(scale=np.radians(noise.mounting_deg),
                                            size=(len(SENSORS), 3)))
    minutes = np.arange(t) / fps / 60.0
    heading = _rot_z(np.radians(noise.heading_drift_deg_per_min) * minutes)[:, None]
    jitter = axis_angle_to_matrix(rng.normal(scale=np.radians(noise.orientation_deg),
                                             size=(t, len(SENSORS), 3)))
    sensor_r = heading @ r[:, sidx] @ mount[None] @ jitter
    # MVN's fused segment orientations: the same heading drift, and a fixed per-segment
    # error left by its segment calibration
    seg_err = axis_angle_to_matrix(rng.normal(scale=np.radians(noise.segment_orientation_deg),
                                              size=(len(SEGMENTS), 3)))
    r_out = heading @ r @ seg_err[None]
    free = acc[:, sidx] + rng.normal(scale=noise.acc_bias_m_s2, size=(1, len(SENSORS), 3)) + \
        rng.normal(scale=noise.acc_noise_m_s2, size=(t, len(SENSORS), 3))
    return {"orientation": matrix_to_quat(r_out), "position": p_out, "velocity": vel,
            "acceleration": acc, "angularVelocity": w,
            "sensorOrientation": matrix_to_quat(sensor_r), "sensorFreeAcceleration": free}


def write_mvnx(path: str | Path, data: dict[str, np.ndarray], times_s: np.ndarray,
               epoch_ms: int, keep: np.ndarray | None = None) -> Path:
    """Write an MVNX 4 file.

    times_s : (T,) seconds on the suit's clock: ``time`` = ms since the first frame,
    ``ms`` = ``epoch_ms`` + the suit clock in ms, ``tc`` its timecode (hh:mm:ss:frame);
    keep : (T,) bool, frames to write (False: dropped).
    """
    ET.register_namespace("", NS)
    q = f"{{{NS}}}"
    root = ET.Element(q + "mvnx", version="4")
    subject = ET.SubElement(root, q + "subject", label="sim", frameRate=f"{FPS:g}",
                            segmentCount=str(len(SEGMENTS)), configuration="FullBody")
    segs = ET.SubElement(subject, q + "segments")
    for i, (name, _) in enumerate(SEGMENTS, start=1):
        s = ET.SubElement(segs, q + "segment", label=name, id=str(i))
        pts = ET.SubElement(s, q + "points")
        for pname in ("pOrigin", f"j{name}"):
            pt = ET.SubElement(pts, q + "point", label=pname)
            ET.SubElement(pt, q + "pos_b").text = "0.000000 0.000000 0.000000"
    sensors = ET.SubElement(subject, q + "sensors")
    for name in SENSORS:
        ET.SubElement(sensors, q + "sensor", label=name)
    joints = ET.SubElement(subject, q + "joints")
    for child, parent in PARENT.items():
        j = ET.SubElement(joints, q + "joint", label=f"j{parent}_{child}")
        ET.SubElement(j, q + "connector1").text = f"{parent}/j{child}"
        ET.SubElement(j, q + "connector2").text = f"{child}/pOrigin"
    frames = ET.SubElement(subject, q + "frames", segmentCount=str(len(SEGMENTS)),
                           sensorCount=str(len(SENSORS)), jointCount=str(len(PARENT)))
    ident = np.tile([1.0, 0, 0, 0], len(SEGMENTS))
    zeros = np.zeros(3 * len(SEGMENTS))
    for kind in ("identity", "tpose", "tpose-isb"):
        f = ET.SubElement(frames, q + "frame", time="0", tc="00:00:00:00",
                          ms=str(epoch_ms), type=kind)
        ET.SubElement(f, q + "orientation").text = _fmt(ident)
        ET.SubElement(f, q + "position").text = _fmt(zeros)
    keep = np.ones(len(times_s), bool) if keep is None else keep
    for k in np.flatnonzero(keep):
        rel = times_s[k] - times_s[0]  # ms since the recording started
        sec = int(times_s[k])
        sub = int((times_s[k] % 1) * FPS)
        tc = f"{sec // 3600:02d}:{sec // 60 % 60:02d}:{sec % 60:02d}:{sub:02d}"
        f = ET.SubElement(frames, q + "frame", time=str(int(round(rel * 1000))), index=str(k),
                          tc=tc, ms=str(epoch_ms + int(round(times_s[k] * 1000))),
                          type="normal")
        for key in ("orientation", "position", "velocity", "acceleration", "angularVelocity",
                    "sensorOrientation", "sensorFreeAcceleration"):
            ET.SubElement(f, q + key).text = _fmt(data[key][k])
    tree = ET.ElementTree(root)
    ET.indent(tree, space=" ")
    buf = io.BytesIO()
    tree.write(buf, encoding="utf-8", xml_declaration=True)  # noqa: S314 (writing, not parsing)
    return atomic_write_bytes(path, buf.getvalue())
