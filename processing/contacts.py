"""Hand-object contact labels and contact points.

A hand is in contact when its skin comes close to the object's surface:
the smallest distance from the hand's skin vertices (those skinned mostly to
the wrist or a finger joint) to the mesh surface. Hysteresis keeps labels
from flickering: contact starts below ``on_m`` and ends above ``off_m``;
runs shorter than ``min_frames`` are dropped.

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
    min_frames: int = option(6, "shorter contact runs are dropped (frames)")
    hand_vertices: int = option(160, "hand skin vertices sampled per hand")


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
                  obj_trans: np.ndarray, mesh: ObjectMesh, cfg: ContactConfig
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts, contact points and distances for both hands.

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
        local = np.einsum("tji,tnj->tni", obj_rot, hand_world[side] - obj_trans[:, None])
        d, closest = mesh.closest(local)
        best = np.argmin(d, axis=1)
        dists[:, h] = d[np.arange(t), best]
        contacts[:, h] = hysteresis(dists[:, h], cfg.on_m, cfg.off_m, cfg.min_frames)
        pts = closest[np.arange(t), best]
        points[contacts[:, h], h] = pts[contacts[:, h]]
    return contacts, points, dists
