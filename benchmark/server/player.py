"""The public sequence player: a page that plays one sequence of a downloadable split
in the browser, fed from the files that split's download serves.

Only a sequence the split's download offers (an entry ``sequences/<name>.npz`` of
its manifest, never a path built from the request) is played, never one of a split
that a hidden phase scores against, and its data needs what the download needs
(a token with the download scope and the split's license accepted). The page is
self-contained (an inline 2D-canvas renderer, no script from elsewhere): the
skeleton, the object's mesh as a wireframe, the hands red while in contact, the
human force, the floor, and a timeline.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from benchmark.server.downloads import resolve
from core.body.skeleton import BODY_PARENTS
from core.mesh import ObjectMesh
from core.rotations import axis_angle_to_matrix
from schemas.processed import ProcessedSequence

MAX_EDGES = 3000


def playable(files: list[dict]) -> list[str]:
    """The sequences a split's download offers (manifest entries ``sequences/*.npz``)."""
    return sorted(Path(e["path"]).stem for e in files
                  if e["path"].startswith("sequences/") and e["path"].endswith(".npz"))


def _edges(faces: np.ndarray) -> np.ndarray:
    """The mesh's unique edges, every k-th beyond MAX_EDGES: (E, 2) int."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    return e[::max(1, int(np.ceil(len(e) / MAX_EDGES)))]


def player_data(root: str | Path, files: list[dict], name: str) -> dict | None:
    """The player's JSON for sequence ``name`` of a split offering ``files``, or None
    when the split offers no such sequence. Positions in metres (world, y up),
    rounded to 1 mm; forces in N."""
    path = resolve(root, files, f"sequences/{name}.npz")
    if path is None:
        return None
    seq = ProcessedSequence.load(path)
    mesh_path = resolve(root, files, f"objects/{seq['obj_id']}.ply")
    mesh = ObjectMesh.load(mesh_path, str(seq["obj_id"])) if mesh_path is not None else None
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64))
    r3 = lambda a, d=3: np.round(np.asarray(a, np.float64), d).tolist()  # noqa: E731
    return {
        "sequence": seq.name, "fps": seq.fps, "frames": seq.frames,
        "object": str(seq["obj_id"]), "outcome": str(seq["outcome"]),
        "parents": list(BODY_PARENTS),
        "joints": r3(np.asarray(seq["joints"])[:, :22]),
        "obj_rot": r3(rot.reshape(-1, 9), 4), "obj_trans": r3(seq["obj_trans"]),
        "contacts": np.asarray(seq["contacts"], bool).astype(int).tolist(),
        "human_force": r3(seq["human_force"], 1), "resistance": r3(seq["resistance"], 1),
        "mesh": None if mesh is None else {"vertices": r3(mesh.vertices, 4),
                                           "edges": _edges(mesh.faces).tolist()},
    }


def player_page(split: str, name: str) -> str:
    """The page: it reads the token from this browser's storage (or asks for one) and
    fetches :func:`player_data` from ``/api/splits/<split>/sequences/<name>/player``."""
    api = json.dumps(f"/api/splits/{split}/sequences/{name}/player")
    title = html.escape(f"{name} ({split})")
    return _PAGE.replace("%TITLE%", title).replace("%API%", api)


def index_page(split: str, names: list[str]) -> str:
    """The split's sequences, each linked to its player."""
    items = "".join(f'<li><a href="/splits/{html.escape(split)}/sequences/{html.escape(n)}">'
                    f"{html.escape(n)}</a></li>" for n in names)
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>'
            f"{html.escape(split)}: sequences</title></head><body><h1>Split "
            f"{html.escape(split)}</h1><p>{len(names)} sequences; each plays in the browser "
            f'(a token and the split\'s license are needed, as for the download). '
            f'<a href="/leaderboard">Leaderboard</a></p><ul id="sequences">{items}</ul>'
            "</body></html>")


_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>%TITLE%</title>
<style>body{font-family:sans-serif;margin:12px}canvas{border:1px solid #ccc;cursor:grab}
#bar{display:flex;gap:10px;align-items:center;margin:8px 0}#frame{width:600px}</style>
</head><body><h1 id="title">%TITLE%</h1>
<div id="login" hidden><p id="why"></p><input id="token" size="50" placeholder="token">
<button id="use">Use this token</button></div>
<canvas id="view" width="900" height="560"></canvas>
<div id="bar"><button id="play">Play</button><input id="frame" type="range" min="0" max="0"
value="0"><span id="label">frame 0</span></div><p id="status">loading</p>
<script>
"use strict";
const API = %API%;
let D = null, t = 0, playing = false, az = 0.8, el = 0.35, last = 0;
const cv = document.getElementById("view"), cx = cv.getContext("2d");
const slider = document.getElementById("frame"), label = document.getElementById("label");
function ask(why) {
  document.getElementById("login").hidden = false;
  document.getElementById("why").textContent = why;
}
document.getElementById("use").onclick = () => {
  localStorage.setItem("forcekit_token", document.getElementById("token").value.trim());
  location.reload();
};
async function load() {
  const token = localStorage.getItem("forcekit_token");
  if (!token) { ask("This sequence plays for a token with the download scope."); return; }
  const r = await fetch(API, {headers: {Authorization: "Bearer " + token}});
  if (!r.ok) {
    const body = await r.json().catch(() => ({}));
    ask("The server says (HTTP " + r.status + "): " + (body.detail || r.statusText));
    document.getElementById("status").textContent = "not loaded";
    return;
  }
  D = await r.json();
  slider.max = D.frames - 1;
  document.getElementById("status").textContent = D.frames + " frames at " + D.fps +
    " fps; object " + D.object + "; outcome " + D.outcome;
  draw();
}
function centre() {
  const j = D.joints[t][0];
  return [j[0], 0.9, j[2]];
}
function project(p, c) {
  const x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
  const xr = Math.cos(az) * x - Math.sin(az) * z, zr = Math.sin(az) * x + Math.cos(az) * z;
  const yr = Math.cos(el) * y - Math.sin(el) * zr, zd = Math.sin(el) * y + Math.cos(el) * zr;
  const s = 600 / (4.0 + zd);
  return [cv.width / 2 + s * xr, cv.height / 2 - s * yr];
}
function line(a, b, colour, width) {
  cx.strokeStyle = colour; cx.lineWidth = width;
  cx.beginPath(); cx.moveTo(a[0], a[1]); cx.lineTo(b[0], b[1]); cx.stroke();
}
function draw() {
  if (!D) return;
  const c = centre();
  cx.fillStyle = "#fff"; cx.fillRect(0, 0, cv.width, cv.height);
  for (let k = -8; k <= 8; k++) {            // the floor, 25 cm cells
    const u = c[0] + k * 0.25, w = c[2] + k * 0.25;
    line(project([u, 0, c[2] - 2], c), project([u, 0, c[2] + 2], c), "#ddd", 1);
    line(project([c[0] - 2, 0, w], c), project([c[0] + 2, 0, w], c), "#ddd", 1);
  }
  if (D.mesh) {                              // the object, wireframe, at its pose
    const R = D.obj_rot[t], T = D.obj_trans[t];
    const v = D.mesh.vertices.map(p => project([
      R[0] * p[0] + R[1] * p[1] + R[2] * p[2] + T[0],
      R[3] * p[0] + R[4] * p[1] + R[5] * p[2] + T[1],
      R[6] * p[0] + R[7] * p[1] + R[8] * p[2] + T[2]], c));
    for (const e of D.mesh.edges) line(v[e[0]], v[e[1]], "rgba(230,130,40,0.55)", 1);
  }
  const J = D.joints[t].map(p => project(p, c));
  for (let j = 1; j < J.length; j++) line(J[D.parents[j]], J[j], "#2a7ad2", 5);
  for (const [k, j] of [[0, 20], [1, 21]]) {  // the hands, red in contact
    cx.fillStyle = D.contacts[t][k] ? "#e02828" : "#888";
    cx.beginPath(); cx.arc(J[j][0], J[j][1], 7, 0, 2 * Math.PI); cx.fill();
  }
  const f = D.human_force[t], n = Math.hypot(f[0], f[1], f[2]);
  if (n > 1) {                               // the human force, 1 m per 200 N
    const w = D.joints[t][20].map((a, i) => (a + D.joints[t][21][i]) / 2);
    line(project(w, c), project(w.map((a, i) => a + f[i] / 200), c), "#c81ea0", 3);
  }
  label.textContent = "frame " + t + " / " + (D.frames - 1) + ", force " + n.toFixed(0) +
    " N, resistance " + D.resistance[t].toFixed(0) + " N";
}
slider.oninput = () => { t = +slider.value; draw(); };
document.getElementById("play").onclick = (ev) => {
  playing = !playing; ev.target.textContent = playing ? "Pause" : "Play";
};
let drag = null;
cv.onmousedown = (e) => { drag = [e.clientX, e.clientY, az, el]; };
window.onmouseup = () => { drag = null; };
cv.onmousemove = (e) => {
  if (!drag) return;
  az = drag[2] + (e.clientX - drag[0]) / 200;
  el = Math.max(-0.2, Math.min(1.4, drag[3] + (e.clientY - drag[1]) / 200));
  draw();
};
function tick(now) {
  if (D && playing && now - last > 1000 / D.fps) {
    last = now; t = (t + 1) % D.frames; slider.value = t; draw();
  }
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);
load();
</script></body></html>"""
