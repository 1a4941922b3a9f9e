"""OpenCV FileStorage camera files.

Multi-camera rigs: ``intri.yml`` (``names``, ``K_<cam>``, ``dist_<cam>``) and
``extri.yml`` (``R_<cam>`` Rodrigues, ``Rot_<cam>``, ``T_<cam>``), as EasyMocap and
similar tools use (:func:`read_cameras`, :func:`write_cameras`).

One camera's intrinsics, in the layouts people have (:func:`read_intrinsics`,
:data:`LAYOUTS`):

- ``opencv``: OpenCV's calibration sample and tutorial (``camera_matrix``,
  ``distortion_coefficients``, ``image_width``, ``image_height``);
- ``ros``: ROS ``camera_calibration`` / ``camera_info`` YAML (``camera_matrix`` and
  ``distortion_coefficients`` as maps with ``rows``, ``cols``, ``data``,
  ``image_width``, ``image_height``, ``distortion_model``);
- ``iai_kinect2``: the ROS iai_kinect2 bridge's ``calib_color.yaml`` /
  ``calib_ir.yaml`` (``cameraMatrix``, ``distortionCoefficients``, no image size);
- ``k_dist``: ``K`` and ``dist`` (the Azure Kinect SDK's OpenCV samples and similar;
  no image size).

A layout without an image size leaves ``size`` None: the user of the file (e.g.
``forcekit calibrate --intrinsics FILE``) takes the camera's stream size and says so.

Extrinsics map world points into the camera (``x_cam = R x_world + T``,
metres). Files are written through a temporary file and renamed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.readers.registry import Reader, register
from core.atomic_io import atomic_path
from core.errors import SchemaError
from core.optional import require


@dataclass
class CameraYaml:
    """One camera: K (3, 3), dist (1, N) OpenCV order, R (3, 3) and T (3,) world to
    camera (absent when only intrinsics were read)."""

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray | None = None
    T: np.ndarray | None = None


def _cv2():
    return require("cv2", "reading and writing OpenCV camera files",
                   "opencv-contrib-python-headless")


def _names(fs, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty():
        raise SchemaError(path, "names", "a list of camera names", "missing")
    return [node.at(i).string() for i in range(node.size())]


def _mat(fs, key: str, path: Path, shape: tuple[int, ...] | None = None) -> np.ndarray:
    m = fs.getNode(key).mat()
    if m is None:
        raise SchemaError(path, key, "a matrix", "missing")
    if shape is not None and m.size != int(np.prod(shape)):
        raise SchemaError(path, key, f"a {'x'.join(map(str, shape))} matrix", str(m.shape))
    return m.reshape(shape) if shape is not None else m


LAYOUTS = {
    "opencv": ("camera_matrix", "distortion_coefficients"),
    "ros": ("camera_matrix", "distortion_coefficients"),
    "iai_kinect2": ("cameraMatrix", "distortionCoefficients"),
    "k_dist": ("K", "dist"),
}
"""layout -> (camera matrix key, distortion key); ``ros`` stores them as maps of
``rows`` / ``cols`` / ``data`` rather than ``!!opencv-matrix`` nodes."""


@dataclass
class IntrinsicsFile:
    """One camera's intrinsics read from a file: K (3, 3), dist (1, N) OpenCV order,
    size (width, height) in pixels or None when the layout has none, and the layout."""

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int] | None
    layout: str


def _matrix_node(fs, key: str, path: Path, shape: tuple[int, ...] | None) -> np.ndarray | None:
    """A matrix stored as ``!!opencv-matrix`` or as a ROS map (rows, cols, data)."""
    node = fs.getNode(key)
    if node.empty():
        return None
    ros = node.isMap() and node.getNode("dt").empty()      # no !!opencv-matrix type
    m = None if ros else node.mat()
    if m is None and node.isMap():
        data = node.getNode("data")
        if not data.isSeq():
            raise SchemaError(path, key, "a matrix (!!opencv-matrix or rows/cols/data)",
                              "a map without data")
        m = np.array([data.at(i).real() for i in range(data.size())], np.float64)
    if m is None:
        raise SchemaError(path, key, "a matrix (!!opencv-matrix or rows/cols/data)",
                          "another node")
    m = np.asarray(m, np.float64)
    if shape is not None and m.size != int(np.prod(shape)):
        raise SchemaError(path, key, f"a {'x'.join(map(str, shape))} matrix", str(m.shape))
    return m.reshape(shape) if shape is not None else m.reshape(1, -1)


def read_intrinsics(path: str | Path) -> dict[str, IntrinsicsFile]:
    """Intrinsics by camera name from an OpenCV YAML file of any layout this module
    reads: a multi-camera ``intri.yml`` (its names; no image size) or a single-camera
    file of one of :data:`LAYOUTS` (named after the file's stem)."""
    cv2 = _cv2()
    path = Path(path)
    if not path.is_file():
        raise SchemaError(path, None, "an OpenCV camera YAML file", "no such file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise SchemaError(path, None, "an OpenCV FileStorage YAML file",
                          str(exc).strip().splitlines()[-1]) from exc
    try:
        if not fs.getNode("names").empty():
            return {n: IntrinsicsFile(c.K, c.dist, None, "easymocap")
                    for n, c in read_cameras(path).items()}
        for layout, (kkey, dkey) in LAYOUTS.items():
            K = _matrix_node(fs, kkey, path, (3, 3))
            if K is None:
                continue
            dist = _matrix_node(fs, dkey, path, None)
            if dist is None:
                raise SchemaError(path, dkey, "the distortion coefficients beside "
                                  f"{kkey}", "missing")
            if layout in ("opencv", "ros"):
                layout = "ros" if fs.getNode(kkey).getNode("dt").empty() else "opencv"
            w, h = fs.getNode("image_width"), fs.getNode("image_height")
            size = (int(w.real()), int(h.real())) if not w.empty() and not h.empty() \
                else None
            return {path.stem: IntrinsicsFile(K, dist, size, layout)}
    finally:
        fs.release()
    keys = ", ".join(f"{k} + {d}" for k, d in dict.fromkeys(LAYOUTS.values()))
    raise SchemaError(path, "names", f"a camera file: names + K_<cam> (EasyMocap) or one of "
                      f"{keys}", "none of these keys")


def read_cameras(intri: str | Path, extri: str | Path | None = None) -> dict[str, CameraYaml]:
    """Cameras by name from ``intri.yml`` (and ``extri.yml`` when given)."""
    cv2 = _cv2()
    intri = Path(intri)
    if not intri.is_file():
        raise SchemaError(intri, None, "an OpenCV intri.yml", "no such file")
    fs = cv2.FileStorage(str(intri), cv2.FILE_STORAGE_READ)
    try:
        out = {n: CameraYaml(_mat(fs, f"K_{n}", intri, (3, 3)),
                             _mat(fs, f"dist_{n}", intri).reshape(1, -1))
               for n in _names(fs, intri)}
    finally:
        fs.release()
    if extri is not None:
        extri = Path(extri)
        if not extri.is_file():
            raise SchemaError(extri, None, "an OpenCV extri.yml", "no such file")
        fs = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_READ)
        try:
            for n, cam in out.items():
                rot = fs.getNode(f"Rot_{n}").mat()
                cam.R = rot.reshape(3, 3) if rot is not None else \
                    cv2.Rodrigues(_mat(fs, f"R_{n}", extri, (3, 1)))[0]
                cam.T = _mat(fs, f"T_{n}", extri, (3, 1)).ravel()
        finally:
            fs.release()
    return out


def write_cameras(cameras: dict[str, CameraYaml], intri: str | Path,
                  extri: str | Path | None = None) -> list[Path]:
    """Write ``intri.yml`` (and ``extri.yml`` for cameras with R and T) atomically."""
    cv2 = _cv2()
    written = []
    with atomic_path(Path(intri)) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("names", list(cameras))
        for n, cam in cameras.items():
            fs.write(f"K_{n}", np.asarray(cam.K, np.float64).reshape(3, 3))
            fs.write(f"dist_{n}", np.asarray(cam.dist, np.float64).reshape(1, -1))
        fs.release()
    written.append(Path(intri))
    if extri is not None:
        with atomic_path(Path(extri)) as tmp:
            fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
            fs.write("names", list(cameras))
            for n, cam in cameras.items():
                if cam.R is None or cam.T is None:
                    raise ValueError(f"camera {n} has no extrinsics to write")
                r = np.asarray(cam.R, np.float64).reshape(3, 3)
                fs.write(f"R_{n}", cv2.Rodrigues(r)[0])
                fs.write(f"Rot_{n}", r)
                fs.write(f"T_{n}", np.asarray(cam.T, np.float64).reshape(3, 1))
            fs.release()
        written.append(Path(extri))
    return written


class OpenCvYamlReader(Reader):
    """OpenCV camera YAML: intrinsics (``K_<name>``, ``dist_<name>``) or extrinsics
    (``Rot_<name>`` / ``R_<name>``, ``T_<name>``), as EasyMocap and others write them."""

    name = "opencv_yaml"
    description = "OpenCV camera YAML (intri.yml / extri.yml)"
    suffixes = (".yml", ".yaml")

    def open(self, path: Path) -> dict[str, CameraYaml]:
        return read_cameras(path)

    def inspect(self, path: Path) -> dict:
        try:
            cams = read_intrinsics(path)
            return {"format": "opencv_intrinsics", "path": str(path), "cameras": {
                n: {"layout": c.layout, "K": c.K.tolist(), "dist": c.dist.ravel().tolist(),
                    "size": list(c.size) if c.size else None} for n, c in cams.items()}}
        except SchemaError as exc:
            if exc.key is None or not str(exc.key).startswith("K_"):
                raise
        cv2 = _cv2()
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        try:
            out = {}
            for n in _names(fs, Path(path)):
                t = fs.getNode(f"T_{n}").mat()
                if t is None:
                    raise SchemaError(path, f"T_{n}", "a 3 x 1 translation", "missing")
                out[n] = {"T": t.ravel().tolist(), "has_rotation":
                          fs.getNode(f"Rot_{n}").mat() is not None or
                          fs.getNode(f"R_{n}").mat() is not None}
        finally:
            fs.release()
        return {"format": "opencv_extrinsics", "path": str(path), "cameras": out}


register(OpenCvYamlReader())
