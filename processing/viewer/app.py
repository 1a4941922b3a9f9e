"""The interactive viewer: a viser server (a browser client, no GPU on the server)
that plays :class:`~processing.viewer.scene.Scene` objects.

The scene: the skinned body (blue; in a comparison the submission's body, and the
ground truth's in grey; in a captured take the body fit), the object (orange;
in a captured take the tracked object, hidden on frames without a valid fit), the
rig's cameras and the fused depth cloud of the frame (a captured take), each
wrist's contact marker (red
while the labels say the hand touches, grey otherwise), the human-force arrow at
the wrists' midpoint (1 m per ``FORCE_SCALE_N``), the centre of mass (yellow) with
its floor projection, and the floor grid. In a comparison, the submission's
joints are spheres coloured by their error (green 0 cm, red ``ERROR_RED_M`` and
beyond). The panel: a sequence (or take) picker, play / pause, a frame slider,
the speed, what the sequence is, the live frame's figures, and for a captured take
the tracking's per-frame quality as a chart.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from core.optional import require
from processing.viewer.scene import WRISTS, Body, Scene

FORCE_SCALE_N = 200.0
ERROR_RED_M = 0.10
BODY_RGB, REFERENCE_RGB, OBJECT_RGB = (90, 170, 240), (170, 170, 170), (240, 150, 60)
CONTACT_RGB, FREE_RGB, COM_RGB, FORCE_RGB = (230, 40, 40), (120, 120, 120), (240, 210, 40), \
    (200, 30, 160)
CAMERA_RGB, CLOUD_RGB = (40, 40, 40), (150, 150, 170)
QUALITY_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
SPEEDS = ("0.25x", "0.5x", "1x", "2x")
MAX_CLOUD_POINTS = 40_000


def _cloud(points: np.ndarray) -> np.ndarray:
    """A frame's cloud as float32, every k-th point beyond MAX_CLOUD_POINTS."""
    step = max(1, int(np.ceil(len(points) / MAX_CLOUD_POINTS)))
    out = np.asarray(points[::step], np.float32)
    return out if len(out) else np.zeros((1, 3), np.float32)


def error_colours(error_m: np.ndarray) -> np.ndarray:
    """(N,) metres -> (N, 3) uint8, green at 0 through yellow to red at ERROR_RED_M."""
    x = np.clip(np.asarray(error_m, np.float64) / ERROR_RED_M, 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2 * x), np.minimum(1.0, 2 * (1 - x)), np.zeros_like(x)], -1)
    return (255 * rgb).astype(np.uint8)


class Viewer:
    """A viser server showing one of ``names`` at a time, loaded by ``load(name)``.

    host, port : where the server listens; names : the sequences to pick from;
    load : builds a :class:`Scene` for a name (called when it is picked).
    """

    def __init__(self, names: list[str], load: Callable[[str], Scene],
                 host: str = "127.0.0.1", port: int = 8080, title: str = "forcekit view"):
        viser = require("viser", "forcekit view", "viser (pip install 'forcekit[view]')")
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        self.server.scene.set_up_direction("+y")
        self.names, self.load = names, load
        self.scene: Scene | None = None
        self.frame = 0
        self._lock = threading.RLock()
        self._handles: dict = {}
        self._gui_extra: list = []
        self._stop = threading.Event()
        gui = self.server.gui
        self.picker = gui.add_dropdown("Sequence", names, initial_value=names[0])
        self.playing = gui.add_checkbox("Play", False)
        self.slider = gui.add_slider("Frame", 0, 1, 1, 0)
        self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
        self.about = gui.add_markdown("")
        self.live = gui.add_markdown("")
        self.picker.on_update(lambda _: self.show(self.picker.value))
        self.slider.on_update(lambda _: self.set_frame(int(self.slider.value)))
        self.server.scene.add_grid("/floor", width=8.0, height=8.0, plane="xz",
                                   cell_size=0.25, section_size=1.0)
        self.show(names[0])
        self._player = threading.Thread(target=self._play, daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ scene
    def _add_body(self, name: str, body: Body, rgb, opacity: float | None = None):
        rest_wxyz = np.tile([1.0, 0, 0, 0], (len(body.rest_joints), 1))
        return self.server.scene.add_mesh_skinned(
            name, body.rest, body.faces, bone_wxyzs=rest_wxyz, bone_positions=body.rest_joints,
            skin_weights=body.weights, color=rgb, opacity=opacity)

    def show(self, name: str) -> None:
        """Load and show the sequence ``name`` from its first frame."""
        with self._lock:
            scene = self.load(name)
            for h in self._handles.values():
                h.remove()
            sc, h = self.server.scene, {}
            if scene.body is not None:
                h["body"] = self._add_body("/body", scene.body, BODY_RGB)
            if scene.reference is not None:
                h["reference"] = self._add_body("/reference", scene.reference, REFERENCE_RGB,
                                                opacity=0.45)
            mesh = scene.object_mesh
            if mesh is not None:
                h["object"] = sc.add_mesh_simple("/object", mesh.vertices.astype(np.float32),
                                                 mesh.faces.astype(np.int32), color=OBJECT_RGB)
            for k, side in enumerate(("left", "right")):
                h[f"hand_{k}"] = sc.add_icosphere(f"/contacts/{side}", radius=0.045,
                                                  color=FREE_RGB, opacity=0.8)
            h["force"] = sc.add_arrows("/force", np.zeros((1, 2, 3), np.float32), FORCE_RGB,
                                       shaft_radius=0.012, head_radius=0.03, head_length=0.06)
            if scene.com is not None:
                h["com"] = sc.add_icosphere("/com/centre", radius=0.035, color=COM_RGB)
                h["com_floor"] = sc.add_icosphere("/com/floor", radius=0.04, color=COM_RGB,
                                                  scale=(1.0, 0.15, 1.0))
                h["com_line"] = sc.add_line_segments("/com/line", np.zeros((1, 2, 3),
                                                     np.float32), COM_RGB, thickness=0.006)
            for cam in scene.cameras:
                h[f"camera_{cam.name}"] = sc.add_camera_frustum(
                    f"/rig/{cam.name}", fov=cam.fov, aspect=cam.aspect, scale=0.25,
                    color=CAMERA_RGB, wxyz=cam.wxyz, position=cam.position)
            if scene.clouds is not None:
                h["cloud"] = sc.add_point_cloud("/fused_depth", _cloud(scene.clouds[0]),
                                                CLOUD_RGB, point_size=0.007)
            for g in self._gui_extra:
                g.remove()
            self._gui_extra = []
            if scene.quality:
                x = np.arange(scene.frames, dtype=np.float64)
                names = list(scene.quality)
                self._gui_extra.append(self.server.gui.add_uplot(
                    (x, *[np.asarray(scene.quality[n], np.float64) for n in names]),
                    ({"label": "frame"}, *[{"label": n, "width": 1.5, "stroke": QUALITY_COLOURS[
                        i % len(QUALITY_COLOURS)]} for i, n in enumerate(names)]),
                    title="tracking quality per frame", aspect=1.6,
                    scales={"x": {"time": False}}))
            if scene.pred_joints is not None:
                h["pred_joints"] = sc.add_point_cloud(
                    "/prediction/joints", scene.pred_joints[0], error_colours(
                        scene.joint_error[0]), point_size=0.05, point_shape="circle")
            self.scene, self._handles = scene, h
            self.slider.max = max(1, scene.frames - 1)
            self.about.content = "\n".join(f"- **{k}**: {v}" for k, v in scene.info.items())
            if scene.metrics:
                self.about.content += "\n\n**Scores of this sequence**\n\n" + "\n".join(
                    f"- {k}: {_fmt(v)}" for k, v in scene.metrics.items())
            # look at where the hands meet the object, from beside the person
            body = scene.body or scene.reference
            touching = scene.contacts.any(axis=1)
            if body is not None:
                at = (body.joints[touching, 0] if touching.any() else body.joints[:, 0]
                      ).mean(axis=0)
            elif scene.object_mesh is None and scene.clouds and len(scene.clouds[0]) > 1:
                at = np.median(scene.clouds[0], axis=0)
            else:
                at = scene.obj_trans.mean(axis=0)
            facing = (scene.obj_trans[touching] if touching.any() else scene.obj_trans
                      ).mean(axis=0) - at
            facing[1] = 0.0
            facing /= max(float(np.linalg.norm(facing)), 1e-6)
            side = np.cross([0.0, 1.0, 0.0], facing)
            eye = at + 2.6 * side - 0.8 * facing
            self.server.initial_camera.look_at = (float(at[0]), 0.9, float(at[2]))
            self.server.initial_camera.position = (float(eye[0]), 1.7, float(eye[2]))
            self.frame = -1
            self.set_frame(0)
            self.slider.value = 0

    @staticmethod
    def _pose(handle, body: Body, t: int) -> None:
        for j, bone in enumerate(handle.bones):
            bone.wxyz = body.wxyz[t, j]
            bone.position = body.joints[t, j]

    def set_frame(self, t: int) -> None:
        """Pose everything on frame ``t`` (clamped to the sequence)."""
        with self._lock:
            s, h = self.scene, self._handles
            if s is None:
                return
            t = int(np.clip(t, 0, s.frames - 1))
            if t == self.frame:
                return
            self.frame = t
            with self.server.atomic():
                for key, body in (("body", s.body), ("reference", s.reference)):
                    if body is not None:
                        self._pose(h[key], body, t)
                if "object" in h:
                    h["object"].position = s.obj_trans[t]
                    h["object"].wxyz = s.obj_wxyz[t]
                if s.object_visible is not None and "object" in h:
                    h["object"].visible = bool(s.object_visible[t])
                if s.body_visible is not None and "body" in h:
                    h["body"].visible = bool(s.body_visible[t])
                if s.clouds is not None:
                    h["cloud"].points = _cloud(s.clouds[t])
                    h["cloud"].colors = np.tile(np.array(CLOUD_RGB, np.uint8),
                                                (len(h["cloud"].points), 1))
                body = s.body if s.body is not None else s.reference
                wrists = None if body is None else body.joints[t, list(WRISTS)]
                for k in range(2):
                    h[f"hand_{k}"].visible = wrists is not None
                    if wrists is not None:
                        h[f"hand_{k}"].position = wrists[k]
                        h[f"hand_{k}"].color = CONTACT_RGB if s.contacts[t, k] else FREE_RGB
                f = s.human_force[t]
                if wrists is not None:
                    start = wrists.mean(axis=0)
                    h["force"].points = np.array([[start, start + f / FORCE_SCALE_N]],
                                                 np.float32)
                h["force"].visible = bool(wrists is not None and np.linalg.norm(f) > 1.0)
                if s.com is not None:
                    c = s.com[t]
                    ground = np.array([c[0], 0.0, c[2]])
                    h["com"].position, h["com_floor"].position = c, ground
                    h["com_line"].points = np.array([[c, ground]], np.float32)
                if s.pred_joints is not None:
                    h["pred_joints"].points = s.pred_joints[t]
                    h["pred_joints"].colors = error_colours(s.joint_error[t])
            lines = [f"**frame** {t} / {s.frames - 1} ({t / s.fps:.2f} s)"]
            if s.labelled:
                lines += [f"**contact** left {'yes' if s.contacts[t, 0] else 'no'}, "
                          f"right {'yes' if s.contacts[t, 1] else 'no'}",
                          f"**human force** {np.linalg.norm(s.human_force[t]):.0f} N, "
                          f"**resistance** {float(s.resistance[t]):.0f} N"]
            for name, series in s.quality.items():
                v = float(series[t])
                lines.append(f"**{name}** {'-' if np.isnan(v) else f'{v:.2f}'}")
            if s.joint_error is not None:
                lines.append(f"**joint error** {100 * s.joint_error[t].mean():.1f} cm "
                             f"(worst {100 * s.joint_error[t].max():.1f} cm)")
            self.live.content = "\n\n".join(lines)

    # ------------------------------------------------------------------ playback
    def _play(self) -> None:
        last = time.perf_counter()
        pos = 0.0
        while not self._stop.is_set():
            time.sleep(1 / 60)
            now = time.perf_counter()
            dt, last = now - last, now
            s = self.scene
            if s is None or not self.playing.value:
                pos = float(self.frame)
                continue
            pos += dt * s.fps * float(self.speed.value.rstrip("x"))
            if pos > s.frames - 1:
                pos = 0.0
            if int(pos) != self.frame:
                self.set_frame(int(pos))
                self.slider.value = int(pos)

    def close(self) -> None:
        self._stop.set()
        self.server.stop()


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)
