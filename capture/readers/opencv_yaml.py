"""OpenCV FileStorage camera files of multi-camera rigs: ``intri.yml``
(``names``, ``K_<cam>``, ``dist_<cam>``) and ``extri.yml`` (``R_<cam>``
Rodrigues, ``Rot_<cam>``, ``T_<cam>``), as EasyMocap and similar tools use.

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
            cams = read_cameras(path)
            return {"format": "opencv_intrinsics", "path": str(path), "cameras": {
                n: {"K": c.K.tolist(), "dist": c.dist.ravel().tolist()}
                for n, c in cams.items()}}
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
