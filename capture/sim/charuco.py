"""The calibration board and its rendering into simulated colour images.

Board: ChArUco, OpenCV dictionary ``DICT_5X5_100``, 7 x 5 squares of
0.12 m with 0.09 m markers (0.84 x 0.60 m, an A0-size print). The board frame
has its origin at the board's top-left outer corner, x along the 7 squares,
y along the 5, z into the board (OpenCV's convention); the printed side faces -z.

Rendering casts each pixel's (undistorted) ray onto the board plane and samples
the printed pattern, so the image carries the camera's exact lens distortion.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from capture.sim.cameras import SimCamera

DICTIONARY = "DICT_5X5_100"
SQUARES = (7, 5)
SQUARE_M = 0.12
MARKER_M = 0.09
TEXTURE_PX_PER_M = 2500


@dataclass(frozen=True)
class BoardSpec:
    """What ``session.json`` records about the board."""

    dictionary: str = DICTIONARY
    squares_x: int = SQUARES[0]
    squares_y: int = SQUARES[1]
    square_m: float = SQUARE_M
    marker_m: float = MARKER_M

    def to_json(self) -> dict:
        return {"dictionary": self.dictionary, "squares_x": self.squares_x,
                "squares_y": self.squares_y, "square_m": self.square_m,
                "marker_m": self.marker_m}


def opencv_board():
    """The OpenCV ``CharucoBoard`` of the spec."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))
    return cv2.aruco.CharucoBoard(SQUARES, SQUARE_M, MARKER_M, d)


@functools.cache
def board_texture() -> np.ndarray:
    """(H, W) uint8 printed pattern, ``TEXTURE_PX_PER_M`` pixels per metre."""
    size = (int(SQUARES[0] * SQUARE_M * TEXTURE_PX_PER_M),
            int(SQUARES[1] * SQUARE_M * TEXTURE_PX_PER_M))
    return opencv_board().generateImage(size, marginSize=0)


def board_corners() -> np.ndarray:
    """(N, 3) inner ChArUco corners in the board frame (metres), OpenCV's id order."""
    return np.asarray(opencv_board().getChessboardCorners(), dtype=np.float64)


def board_poses(count: int, seed: int, camera_positions: np.ndarray | None = None
                ) -> list[np.ndarray]:
    """``count`` world_from_board poses (4, 4), as a person holds the board up:
    1.0-1.6 m high, turned towards a pair of neighbouring cameras (so that at least
    two see it at once), tilted 20-50 degrees up, with a little random roll.

    camera_positions : (C, 3) metres (default: 4 around the origin)
    """
    rng = np.random.default_rng(seed)
    if camera_positions is None:
        a = np.pi / 4 + np.arange(4) * np.pi / 2
        camera_positions = np.stack([2.8 * np.sin(a), np.full(4, 2.0), 2.8 * np.cos(a)], 1)
    cams = np.asarray(camera_positions, dtype=np.float64)
    w, h = SQUARES[0] * SQUARE_M, SQUARES[1] * SQUARE_M
    up = np.array([0.0, 1.0, 0.0])
    poses = []
    for i in range(count):
        k = int(rng.integers(len(cams)))
        pair = 0.5 * (cams[k] + cams[(k + 1) % len(cams)])
        toward = pair - np.array([0.0, pair[1], 0.0])
        toward /= np.linalg.norm(toward)
        centre = toward * rng.uniform(0.3, 1.2) + np.array([0.0, rng.uniform(1.0, 1.6), 0.0])
        centre[[0, 2]] += rng.normal(scale=0.2, size=2)
        n = pair - centre
        n[1] = 0.0
        n /= np.linalg.norm(n)
        tilt = np.radians(rng.uniform(20, 50))
        n = np.cos(tilt) * n + np.sin(tilt) * up          # printed side's normal
        z = -n                                            # board z points into the board
        x = np.cross(up, n)
        x /= np.linalg.norm(x)
        roll = rng.normal(scale=np.radians(10))
        x = np.cos(roll) * x + np.sin(roll) * np.cross(z, x)
        y = np.cross(z, x)
        m = np.eye(4)
        m[:3, :3] = np.stack([x, y, z], axis=1)
        m[:3, 3] = centre - m[:3, :3] @ np.array([w / 2, h / 2, 0.0])
        poses.append(m)
        del i
    return poses


def closeup_poses(camera: SimCamera, count: int, rng: np.random.Generator
                  ) -> list[np.ndarray]:
    """``count`` world_from_board poses of the board held close in front of one camera
    (0.9-1.5 m), its centre spread over the image (a 3 x 3 grid of targets, then random
    ones), facing the camera with up to 40 degrees of tilt and 20 of roll: the views an
    intrinsic calibration wants."""
    from core.rotations import axis_angle_to_matrix

    w, h = SQUARES[0] * SQUARE_M, SQUARES[1] * SQUARE_M
    intr = camera.color
    grid = [(u, v) for v in (0.3, 0.5, 0.7) for u in (0.3, 0.5, 0.7)]
    poses = []
    for i in range(count):
        fu, fv = grid[i] if i < len(grid) else rng.uniform(0.3, 0.7, 2)
        ray = np.array([(fu * intr.width - intr.cx) / intr.fx,
                        (fv * intr.height - intr.cy) / intr.fy, 1.0])
        centre_c = ray / np.linalg.norm(ray) * rng.uniform(0.9, 1.5)
        tilt = axis_angle_to_matrix(np.array([rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7),
                                              rng.uniform(-0.35, 0.35)]))
        r_c = tilt                     # board axes in the camera frame: x right, y down,
        m_c = np.eye(4)                # z away from the camera (printed side towards it)
        m_c[:3, :3] = r_c
        m_c[:3, 3] = centre_c - r_c @ np.array([w / 2, h / 2, 0.0])
        poses.append(camera.world_from_color @ m_c)
    return poses


def render_board(camera: SimCamera, world_from_board: np.ndarray,
                 background: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Render the board into the colour camera.

    Returns (H, W, 3) uint8 image and (H, W) bool mask of board pixels; pixels
    off the board keep ``background`` (mid grey when None).
    """
    import cv2

    intr = camera.color
    cam = camera.world_from_color
    board_from_world = np.linalg.inv(world_from_board)
    m = board_from_world @ cam
    img = np.full((intr.height, intr.width, 3), 128, np.uint8) if background is None else \
        background.copy()
    full = np.zeros((intr.height, intr.width), bool)
    # only the pixels around the board's projection are cast (the rest keep the background)
    w, h = SQUARES[0] * SQUARE_M, SQUARES[1] * SQUARE_M
    corners_b = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0.0]])
    cam_from_board = np.linalg.inv(m)
    corners_c = corners_b @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
    edge = np.concatenate([corners_c + t * (np.roll(corners_c, -1, 0) - corners_c)
                           for t in np.linspace(0, 1, 9)])
    px = intr.project(edge) if np.all(corners_c[:, 2] > 0.05) else None
    # a board reaching out of the view may fold back through the lens model: cast it all
    if px is not None and np.all((px >= 0) & (px <= (intr.width - 1, intr.height - 1))):
        u0, v0 = np.floor(px.min(axis=0)).astype(int) - 3
        u1, v1 = np.ceil(px.max(axis=0)).astype(int) + 4
        u0, v0 = max(u0, 0), max(v0, 0)
        u1, v1 = min(u1, intr.width), min(v1, intr.height)
        if u0 >= u1 or v0 >= v1:
            return img, full
    else:
        u0, v0, u1, v1 = 0, 0, intr.width, intr.height
    rays_c = intr.pixel_rays()[v0:v1, u0:u1]
    origin = m[:3, 3]
    dirs = rays_c @ m[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -origin[2] / dirs[..., 2]
    hit = origin + dirs * t[..., None]
    tex = board_texture()
    u = hit[..., 0] * TEXTURE_PX_PER_M - 0.5
    v = hit[..., 1] * TEXTURE_PX_PER_M - 0.5
    facing = dirs[..., 2] > 0  # seen from the printed (-z) side
    mask = (t > 0) & facing & (u >= 0) & (v >= 0) & (u <= tex.shape[1] - 1) & (
        v <= tex.shape[0] - 1)
    # supersampled lookup: average a 3 x 3 footprint of the pixel on the texture
    scale = np.abs(t) / intr.fx * TEXTURE_PX_PER_M
    acc = np.zeros(mask.shape, np.float32)
    for du in (-1 / 3, 0, 1 / 3):
        for dv in (-1 / 3, 0, 1 / 3):
            acc += cv2.remap(tex, (u + du * scale).astype(np.float32),
                             (v + dv * scale).astype(np.float32), cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    gray = acc / 9.0
    shade = 0.35 + 0.6 * gray[mask] / 255.0  # paper under room light: not pure black/white
    roi = img[v0:v1, u0:u1]
    roi[mask] = np.clip(shade * 255.0, 0, 255).astype(np.uint8)[:, None]
    full[v0:v1, u0:u1] = mask
    mask = full
    return img, mask
