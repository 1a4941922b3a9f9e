"""Headless rendering of a processed sequence: shaded body and object, the human
force as an arrow, hands in contact highlighted; an MP4 (PyAV) and a PNG
contact sheet of evenly spaced frames.

Rendering casts one ray per pixel into an open3d ``RaycastingScene`` (CPU,
no display or GPU needed) holding the posed body skin, the posed object, a
floor and the force arrow, and shades hits with a head light plus ambient
term. The camera orbits the sequence's centre: ``azimuth`` 0 looks along -z
(from +z, the body's front at rest), ``elevation`` lifts it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.config import option
from core.optional import require
from core.rotations import axis_angle_to_matrix
from processing.contacts import hand_vertex_ids
from processing.objects import ObjectMesh
from processing.sequence import Sequence, body_model_for

SKIN = np.array([0.85, 0.68, 0.58])
CONTACT = np.array([0.9, 0.15, 0.15])
OBJECT = np.array([0.45, 0.55, 0.75])
ARROW = np.array([1.0, 0.8, 0.1])
FLOOR_A, FLOOR_B = np.array([0.82, 0.82, 0.82]), np.array([0.7, 0.7, 0.7])
BACKGROUND = np.array([0.97, 0.97, 1.0])
N_PER_M = 400.0
"""Arrow scale: newtons per metre of arrow."""


@dataclass
class RenderConfig:
    """Configuration of ``forcekit render``."""

    sequence: Path = option(help="processed sequence .npz", positional=True)
    out: Path = option(help="output video (.mp4); a contact sheet .png is written beside it")
    width: int = option(480, "image width (px)")
    height: int = option(360, "image height (px)")
    azimuth: float = option(30.0, "camera azimuth around the vertical (degrees)")
    elevation: float = option(20.0, "camera elevation (degrees)")
    distance: float = option(4.5, "camera distance from the sequence centre (m)")
    fov: float = option(50.0, "vertical field of view (degrees)")
    stride: int = option(2, "render every n-th frame")
    sheet_frames: int = option(8, "frames in the contact sheet")
    start: int = option(0, "first frame")
    stop: int = option(-1, "last frame (exclusive; -1: the end)")
    progress: bool = option(True, "show progress (a bar on a terminal, plain lines in a log)",
                            affects_output=False)


def _arrow(origin: np.ndarray, vec: np.ndarray):
    """Triangles of an arrow from ``origin`` along ``vec`` (metres)."""
    o3d = require("open3d", "rendering", "open3d-cpu")
    length = float(np.linalg.norm(vec))
    if length < 1e-3:
        return None
    mesh = o3d.geometry.TriangleMesh.create_arrow(
        cylinder_radius=0.015, cone_radius=0.035, cylinder_height=max(length - 0.08, 0.01),
        cone_height=0.08)
    v = np.asarray(mesh.vertices)  # along +z from the origin
    z = vec / length
    x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=1)
    return v @ rot.T + origin, np.asarray(mesh.triangles)


class Renderer:
    """Renders frames of one sequence."""

    def __init__(self, seq: Sequence, cfg: RenderConfig):
        self.o3d = require("open3d", "rendering", "open3d-cpu")
        self.seq = seq
        self.cfg = cfg
        self.model = body_model_for(seq)
        self.object = ObjectMesh.load(seq.path.parent.parent / "objects" /
                                      f"{seq['obj_id']}.ply")
        betas = np.asarray(seq["betas"], dtype=np.float64)
        self.betas = betas if betas.size else None
        hands = hand_vertex_ids(self.model, 10 ** 6)
        face_hand = {}
        for side, ids in hands.items():
            mask = np.zeros(self.model.num_vertices, bool)
            mask[ids] = True
            face_hand[side] = mask[self.model.faces].any(axis=1)
        self.face_hand = face_hand
        self.obj_rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], dtype=np.float64))
        centre = np.concatenate([seq["joints"][:, 0], seq["obj_trans"]]).mean(axis=0)
        centre[1] = 0.8
        az, el = np.radians(cfg.azimuth), np.radians(cfg.elevation)
        eye = centre + cfg.distance * np.array([np.sin(az) * np.cos(el), np.sin(el),
                                                np.cos(az) * np.cos(el)])
        self.rays = self.o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            fov_deg=cfg.fov, center=centre.tolist(), eye=eye.tolist(), up=[0, 1, 0],
            width_px=cfg.width, height_px=cfg.height)
        self.view_dir = (centre - eye) / np.linalg.norm(centre - eye)
        span = np.ptp(np.concatenate([seq["joints"][:, 0], seq["obj_trans"]]), axis=0).max()
        s = max(4.0, span + 3.0)
        c = centre
        self.floor_v = np.array([[c[0] - s, 0, c[2] - s], [c[0] + s, 0, c[2] - s],
                                 [c[0] + s, 0, c[2] + s], [c[0] - s, 0, c[2] + s]])
        self.floor_f = np.array([[0, 2, 1], [0, 3, 2]])

    def frame(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of frame ``t``."""
        o3d, seq = self.o3d, self.seq
        pose = np.asarray(seq["poses"][t], dtype=np.float64)
        out = self.model.forward(pose, self.betas, np.asarray(seq["trans"][t], np.float64))
        scene = o3d.t.geometry.RaycastingScene()
        ids = {}

        def add(v, f, name):
            ids[scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)),
                                    o3d.core.Tensor(np.asarray(f, np.uint32)))] = name

        add(out.vertices, self.model.faces, "body")
        add(self.object.vertices @ self.obj_rot[t].T + seq["obj_trans"][t], self.object.faces,
            "object")
        add(self.floor_v, self.floor_f, "floor")
        force = np.asarray(seq["human_force"][t], np.float64)
        contacts = seq["contacts"][t]
        if contacts.any() and np.linalg.norm(force) > 1.0:
            hands = [20, 21]
            origin = np.mean([out.joints[hands[h]] for h in (0, 1) if contacts[h]], axis=0)
            arrow = _arrow(origin, force / N_PER_M)
            if arrow is not None:
                add(*arrow, "arrow")
        hit = scene.cast_rays(self.rays)
        geom = hit["geometry_ids"].numpy()
        prim = hit["primitive_ids"].numpy()
        normal = hit["primitive_normals"].numpy()
        t_hit = hit["t_hit"].numpy()
        img = np.broadcast_to(BACKGROUND, geom.shape + (3,)).copy()
        shade = np.clip(np.abs(np.einsum("hwc,c->hw", normal, self.view_dir)), 0, 1)
        shade = 0.35 + 0.65 * shade
        rays = self.rays.numpy()
        for gid, name in ids.items():
            m = geom == gid
            if not m.any():
                continue
            if name == "body":
                col = np.broadcast_to(SKIN, m.shape + (3,)).copy()
                for h, side in enumerate(("left", "right")):
                    if contacts[h]:
                        hm = m & np.isin(prim, np.flatnonzero(self.face_hand[side]))
                        col[hm] = CONTACT
                img[m] = col[m] * shade[m, None]
            elif name == "floor":
                p = rays[..., :3] + rays[..., 3:] * np.where(m, t_hit, 0.0)[..., None]
                check = (np.floor(p[..., 0] * 2) + np.floor(p[..., 2] * 2)) % 2 == 0
                img[m & check] = FLOOR_A
                img[m & ~check] = FLOOR_B
            else:
                img[m] = (OBJECT if name == "object" else ARROW) * shade[m, None]
        # open3d's pinhole rays start at the image's bottom right: turn it upright
        return (np.clip(img[::-1, ::-1], 0, 1) * 255).astype(np.uint8)


def frame_indices(seq: Sequence, cfg: RenderConfig) -> range:
    stop = seq.frames if cfg.stop < 0 else min(cfg.stop, seq.frames)
    return range(max(0, cfg.start), stop, max(1, cfg.stride))


def write_video(frames, out: Path, fps: float) -> Path:
    """Encode RGB frames (iterable of (H, W, 3) uint8) to H.264 MP4, atomically."""
    from core.atomic_io import atomic_path

    av = require("av", "writing videos")
    with atomic_path(out) as tmp, av.open(str(tmp), "w") as container:
        stream = None
        for img in frames:
            if stream is None:
                stream = container.add_stream("libx264", rate=int(round(fps)))
                stream.width, stream.height = img.shape[1] // 2 * 2, img.shape[0] // 2 * 2
                stream.pix_fmt = "yuv420p"
            frame = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(img[: stream.height, : stream.width]), format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        if stream is not None:
            for packet in stream.encode():
                container.mux(packet)
    return out


def contact_sheet(images: list[np.ndarray], labels: list[str], out: Path, cols: int = 4
                  ) -> Path:
    """Tile images into one PNG with a label on each tile."""
    import io

    from PIL import Image, ImageDraw

    from core.atomic_io import atomic_write_bytes

    h, w = images[0].shape[:2]
    rows = (len(images) + cols - 1) // cols
    sheet = Image.new("RGB", (cols * w, rows * h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, (img, label) in enumerate(zip(images, labels, strict=True)):
        x, y = (i % cols) * w, (i // cols) * h
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 6, y + 4), label, fill=(20, 20, 20))
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    return atomic_write_bytes(out, buf.getvalue())


def render_sequence(seq: Sequence, cfg: RenderConfig) -> tuple[Path, Path]:
    """Write the video and the contact sheet; returns their paths."""
    from core.progress import bar

    renderer = Renderer(seq, cfg)
    idx = list(frame_indices(seq, cfg))
    picks = np.linspace(idx[0], idx[-1], min(cfg.sheet_frames, len(idx))).round().astype(int)
    with bar(total=len(idx) + len(picks), desc=f"render {seq.name}", unit="frame",
             disable=not cfg.progress) as progress:
        def frames(ts):
            for t in ts:
                yield renderer.frame(int(t))
                progress.update(1)

        video = write_video(frames(idx), Path(cfg.out), seq.fps / max(1, cfg.stride))
        images = list(frames(picks))
    labels = [f"{seq.name}  t={t / seq.fps:.1f}s  |F|={np.linalg.norm(seq['human_force'][t]):.0f}N"
              for t in picks]
    sheet = contact_sheet(images, labels, Path(cfg.out).with_suffix(".png"))
    return video, sheet
