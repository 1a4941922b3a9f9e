"""Calibration boards: ChArUco (OpenCV 5's ``CharucoDetector``) or a plain chessboard.

A board spec on the command line is ``charuco:7x5:0.12:0.09:DICT_5X5_100``
(squares across x down, square and marker size in metres, OpenCV dictionary) or
``chessboard:9x6:0.025`` (inner corners across x down, square size in metres).
Board points are in the board frame (metres, z = 0 on the board).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import ConfigError
from core.optional import require


def _cv2():
    return require("cv2", "calibration boards", "opencv-contrib-python-headless")


@dataclass(frozen=True)
class Board:
    """kind : ``charuco`` or ``chessboard``; squares : (x, y) squares for ChArUco,
    inner corners for a chessboard; sizes in metres."""

    kind: str
    squares: tuple[int, int]
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""

    @classmethod
    def from_json(cls, doc: dict) -> Board:
        """From session.json's ``calibration.board`` (always ChArUco)."""
        return cls("charuco", (int(doc["squares_x"]), int(doc["squares_y"])),
                   float(doc["square_m"]), float(doc["marker_m"]), str(doc["dictionary"]))

    @classmethod
    def parse(cls, spec: str) -> Board:
        parts = str(spec).split(":")
        try:
            if parts[0] == "charuco" and len(parts) == 5:
                x, y = (int(v) for v in parts[1].lower().split("x"))
                return cls("charuco", (x, y), float(parts[2]), float(parts[3]), parts[4])
            if parts[0] == "chessboard" and len(parts) == 3:
                x, y = (int(v) for v in parts[1].lower().split("x"))
                return cls("chessboard", (x, y), float(parts[2]))
        except ValueError as exc:
            raise ConfigError(f"board spec {spec!r}: {exc}") from exc
        raise ConfigError(f"board spec {spec!r}: expected charuco:7x5:0.12:0.09:DICT_5X5_100 "
                          "or chessboard:9x6:0.025")

    def _opencv(self):
        cv2 = _cv2()
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"unknown ArUco dictionary {self.dictionary!r}")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, d)

    def detector(self) -> BoardDetector:
        return BoardDetector(self)


class BoardDetector:
    """Finds the board in grey images; ``detect`` returns board points (N, 3) float32
    metres, image points (N, 2) float32 pixels and point ids (N,), or None."""

    def __init__(self, board: Board, min_points: int = 6):
        self.board, self.min_points = board, min_points
        cv2 = _cv2()
        if board.kind == "charuco":
            self._cv_board = board._opencv()
            self._det = cv2.aruco.CharucoDetector(self._cv_board)
        else:
            nx, ny = board.squares
            grid = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2)
            self._points = np.concatenate([grid * board.square_m, np.zeros((len(grid), 1))],
                                          axis=1).astype(np.float32)

    def detect(self, gray: np.ndarray):
        cv2 = _cv2()
        if self.board.kind == "charuco":
            corners, ids, _, _ = self._det.detectBoard(gray)
            if ids is None or len(ids) < self.min_points:
                return None
            obj, img = self._cv_board.matchImagePoints(corners, ids)
            return (obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32),
                    ids.ravel().astype(np.int64))
        ok, corners = cv2.findChessboardCornersSB(gray, self.board.squares)
        if not ok:
            return None
        return self._points, corners.reshape(-1, 2).astype(np.float32), \
            np.arange(len(self._points))
