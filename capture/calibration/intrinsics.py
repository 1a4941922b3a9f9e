"""Camera intrinsics from board views (OpenCV's ``calibrateCamera``, rational
Brown-Conrady model, as the Azure Kinect's factory calibration uses).

Views whose own reprojection error stands out (over ``max(3 x median, 1 px)``)
are rejected with the reason recorded, and the calibration is run again
without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.calibration.board import Board
from capture.camera_model import Intrinsics
from core.errors import CaptureError
from core.optional import require

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass
class View:
    """A detected board in one image: board points (N, 3) m, image points (N, 2) px."""

    name: str
    obj: np.ndarray
    img: np.ndarray
    ids: np.ndarray


@dataclass
class IntrinsicsResult:
    """intrinsics; rms_px : RMS reprojection; view_rms_px : per view; rejected : views
    left out and why; std : standard deviations of fx, fy, cx, cy (px, OpenCV's
    estimate from the Jacobian; None when not computed)."""

    intrinsics: Intrinsics
    rms_px: float
    view_rms_px: dict[str, float]
    rejected: list[dict] = field(default_factory=list)
    std: tuple[float, float, float, float] | None = None

    def to_json(self) -> dict:
        return {"intrinsics": self.intrinsics.to_json(), "rms_px": round(self.rms_px, 4),
                **({"std_fx_fy_cx_cy_px": [round(v, 4) for v in self.std]} if self.std
                   else {}),
                "views_used": len(self.view_rms_px),
                "view_rms_px": {k: round(v, 4) for k, v in self.view_rms_px.items()},
                "rejected": self.rejected}


def detect_views(files: list[Path], board: Board, camera: str | None = None
                 ) -> tuple[list[View], list[dict], tuple[int, int] | None]:
    """Detect the board in image files; returns views, the files rejected (with the
    reason) and the image size (w, h)."""
    cv2 = require("cv2", "calibration", "opencv-contrib-python-headless")
    det = board.detector()
    views, rejected, size = [], [], None
    for f in files:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            rejected.append({"view": f.name, "reason": "unreadable image"})
            continue
        if size is None:
            size = (gray.shape[1], gray.shape[0])
        elif (gray.shape[1], gray.shape[0]) != size:
            raise CaptureError("calibration images", f"size {gray.shape[1]}x{gray.shape[0]}, "
                               f"the others {size[0]}x{size[1]}", camera, f)
        found = det.detect(gray)
        if found is None:
            rejected.append({"view": f.name, "reason": "board not found (or fewer than "
                             f"{det.min_points} points)"})
            continue
        views.append(View(f.name, *found))
    return views, rejected, size


def _view_rms(views, k, d, rvecs, tvecs) -> list[float]:
    import cv2

    out = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        px, _ = cv2.projectPoints(v.obj, r, t, k, d)
        out.append(float(np.sqrt(np.mean(np.sum((px.reshape(-1, 2) - v.img) ** 2, axis=1)))))
    return out


OUTLIER_FACTOR = 3.0
"""A view whose reprojection RMS exceeds this many times the median view's is left out
and the lens calibrated again (at most twice)."""
OUTLIER_FLOOR_PX = 0.5
"""...unless its RMS is under this (px): when every view fits to a tenth of a pixel, three
times the median is no sign of a bad view. It was 1.0 px: on a seeded rig (seed 11) one
close-up of 15 fitted at 0.75 px against a median of 0.13 (some corners 1.7 px off) and
pulled the principal point 2.4 px and the focal length 0.37 % away; without it 0.4 px
and 0.19 %. Good ChArUco close-ups fit at 0.1-0.3 px, so 0.5 px keeps them all."""


def calibrate(views: list[View], size: tuple[int, int], camera: str | None = None,
              rational: bool = True, min_views: int = 4) -> IntrinsicsResult:
    """Intrinsics from board views of one camera (image size (w, h))."""
    cv2 = require("cv2", "calibration", "opencv-contrib-python-headless")
    if len(views) < min_views:
        raise CaptureError("intrinsics", f"{len(views)} usable board views, need at least "
                           f"{min_views}", camera)
    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    rejected: list[dict] = []
    for _ in range(2):
        rms, k, d, rvecs, tvecs, sd, *_ = cv2.calibrateCameraExtended(
            [v.obj for v in views], [v.img for v in views], size, None, None, flags=flags)
        per = _view_rms(views, k, d, rvecs, tvecs)
        limit = max(OUTLIER_FACTOR * float(np.median(per)), OUTLIER_FLOOR_PX)
        bad = [i for i, e in enumerate(per) if e > limit]
        if not bad or len(views) - len(bad) < min_views:
            break
        rejected += [{"view": views[i].name, "reason": f"reprojection {per[i]:.2f} px over "
                      f"{limit:.2f} px"} for i in bad]
        views = [v for i, v in enumerate(views) if i not in bad]
    intr = Intrinsics.from_opencv(size[0], size[1], k, d)
    std = tuple(float(v) for v in np.asarray(sd).ravel()[:4])
    return IntrinsicsResult(intr, float(rms), {v.name: e for v, e in zip(views, per,
                                                                         strict=True)}, rejected,
                            std)


def image_files(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def calibrate_folder(folder: Path, board: Board, camera: str | None = None,
                     rational: bool = True) -> tuple[IntrinsicsResult, list[dict]]:
    """Intrinsics from a folder of photos of one camera; returns the result and the
    images rejected at detection."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CaptureError("intrinsics", "no such folder", camera, folder)
    files = image_files(folder)
    if not files:
        raise CaptureError("intrinsics", "no images (.png, .jpg, ...)", camera, folder)
    views, rejected, size = detect_views(files, board, camera)
    if not views:
        raise CaptureError("intrinsics", f"the board was found in none of the {len(files)} "
                           "images", camera, folder)
    res = calibrate(views, size, camera, rational)
    res.rejected = rejected + res.rejected
    return res, rejected
