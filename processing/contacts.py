"""Hand-object contact labels and contact points.

A hand is in contact when its skin comes close to the object's surface:
the smallest distance from the hand's skin vertices (those skinned mostly to
the wrist or a finger joint) to the mesh surface. Hysteresis keeps labels
from flickering: contact starts below ``on_m`` and ends above ``off_m``;
runs shorter than ``min_s`` seconds are dropped (a duration, so that labels mean
the same at the release's 60 Hz and at a tracked take's 30, 15 or 5 frames/s).

Defaults (5 cm on, 8 cm off). In the FORCE release, posed with the stand-in
body, hand skin lies within 0-4 cm of a carried object's surface on 90 % of
the frames where the object moves, and within about 7 cm of the push/pull
objects (the stand-in's arms follow de Leva's lengths, not the subject's),
while a hand away from the object is more than 20 cm from it. 5 cm takes the
first two in and leaves the last out; 8 cm rides over fitting noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.body import BodyModel
from core.config import option
from core.runs import true_runs
from processing.objects import ObjectMesh


@dataclass
class ContactConfig:
    """Contact thresholds."""

    on_m: float = option(0.05, "contact starts when hand skin is this close to the object (m)")
    off_m: float = option(0.08, "contact ends when hand skin is farther than this (m)")
    min_s: float = option(0.1, "shorter contact runs are dropped (seconds; 6 frames at "
                          "the release's 60 Hz)")
    hand_vertices: int = option(160, "hand skin vertices sampled per hand")

    def min_frames(self, fps: float) -> int:
        """The shortest kept run at ``fps`` (frames, at least 1)."""
        return max(1, int(round(self.min_s * fps)))


def hand_vertex_ids(model: BodyModel, per_hand: int) -> dict[str, np.ndarray]:
    """Skin vertex ids of each hand: :meth:`core.body.BodyModel.hand_vertex_ids`."""
    return model.hand_vertex_ids(per_hand)


def hysteresis(dist: np.ndarray, on: float, off: float, min_frames: int) -> np.ndarray:
    """(T,) distances -> (T,) bool: on below ``on``, held until above ``off``."""
    out = np.zeros(dist.shape[0], dtype=bool)
    state = False
    for t, d in enumerate(dist):
        state = d < on if not state else d <= off
        out[t] = state
    for s, e in true_runs(out):
        if e - s < min_frames:
            out[s:e] = False
    return out


def hand_contacts(hand_world: dict[str, np.ndarray], obj_rot: np.ndarray,
                  obj_trans: np.ndarray, mesh: ObjectMesh, cfg: ContactConfig, fps: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts, contact points and distances for both hands at ``fps`` frames/s.

    hand_world : {'left', 'right'}: (T, N, 3) metres, world hand skin vertices
    obj_rot : (T, 3, 3) object-to-world rotations; obj_trans : (T, 3) metres
    Returns contacts (T, 2) bool [left, right], points (T, 2, 3) metres in the
    object frame (NaN without contact), distances (T, 2) metres.
    """
    t = obj_trans.shape[0]
    contacts = np.zeros((t, 2), bool)
    points = np.full((t, 2, 3), np.nan)
    dists = np.zeros((t, 2))
    for h, side in enumerate(("left", "right")):
        local = (hand_world[side] - obj_trans[:, None]) @ obj_rot  # R^T (p - t), per frame
        d, pts = _hand_distance(local, mesh, cfg.off_m)
        dists[:, h] = d
        contacts[:, h] = hysteresis(dists[:, h], cfg.on_m, cfg.off_m, cfg.min_frames(fps))
        points[contacts[:, h], h] = pts[contacts[:, h]]
    return contacts, points, dists


COARSE_STEP = 8
"""Every ``COARSE_STEP``-th hand vertex is measured on every frame (see
:func:`_hand_distance`)."""


def _hand_distance(local: np.ndarray, mesh: ObjectMesh, exact_within_m: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Smallest distance from a hand's skin to the surface, and the closest surface point.

    local : (T, N, 3) metres, the hand's vertices in the object frame.
    Returns (T,) metres and (T, 3) metres, object frame.

    Exact wherever the hand may be within ``exact_within_m`` of the surface; beyond,
    a bound that shows it is farther (no contact can start or hold there). A frame
    whose hand is farther than that from the mesh's bounding box keeps the distance to
    the box (a lower bound: no closest point, NaN). The others first measure a coarse
    subset of the vertices. A vertex ``v`` lies ``|v - c|`` from its coarse neighbour
    ``c`` on that frame, so its distance is at least ``d(c) - |v - c|`` (distance is
    1-Lipschitz), and the coarse minimum bounds the answer from above. Frames whose
    lower bound is beyond ``exact_within_m`` keep the coarse figures (an upper bound,
    within the largest such gap of the truth); on the others only the vertices whose
    bound does not exceed the coarse minimum can be nearest, and only they are
    measured. The labels are those of measuring every vertex on every frame, at a
    fraction of the cost.
    """
    t, n = local.shape[:2]
    # the distance to the mesh's bounding box never exceeds the distance to the mesh:
    # frames whose whole hand is farther than exact_within_m from the box are decided
    dist = np.linalg.norm(np.maximum(np.maximum(mesh.vertices.min(axis=0) - local,
                                                local - mesh.vertices.max(axis=0)), 0.0),
                          axis=2).min(axis=1)
    point = np.full((t, 3), np.nan)
    todo = np.flatnonzero(dist <= exact_within_m)
    if todo.size:
        dist[todo], point[todo] = _hand_distance_near(local[todo], mesh, exact_within_m)
    return dist, point


def _hand_distance_near(local: np.ndarray, mesh: ObjectMesh, exact_within_m: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_hand_distance` on frames near the object's bounding box."""
    t, n = local.shape[:2]
    coarse = np.arange(0, n, COARSE_STEP)
    # each vertex's coarse neighbour: the nearest on the first frame (any choice keeps
    # the bound exact, since the gap is measured on every frame; a near one keeps it small)
    first = local[0]
    column = np.argmin(np.linalg.norm(first[:, None] - first[coarse][None], axis=2), axis=1)
    d_coarse, closest = mesh.closest(local[:, coarse])
    best = np.argmin(d_coarse, axis=1)
    rows = np.arange(t)
    dist, point = d_coarse[rows, best], closest[rows, best]
    gap = np.linalg.norm(local - local[:, coarse[column]], axis=2)          # (T, N)
    near = np.flatnonzero(dist - gap.max(axis=1) <= exact_within_m)
    if not near.size:
        return dist, point
    bound = d_coarse[near][:, column] - gap[near]                           # (F, N)
    frame, vertex = np.nonzero(bound <= dist[near, None])
    d, pts = mesh.closest(local[near[frame], vertex])
    order = np.lexsort((d, frame))  # by frame, nearest first
    first_of = order[np.r_[True, frame[order][1:] != frame[order][:-1]]]
    hit = near[frame[first_of]]
    better = d[first_of] < dist[hit]
    dist[hit[better]] = d[first_of][better]
    point[hit[better]] = pts[first_of][better]
    return dist, point
