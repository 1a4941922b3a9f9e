"""Segment masses and centres of mass from a published anthropometric table.

Source: P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters", Journal of Biomechanics 29(9):1223-1230, 1996, Table 4 (males):
segment mass as a fraction of body mass, longitudinal segment length, and
the centre-of-mass position as a fraction of the length from the proximal
(for the head: from the vertex) landmark.

The table's segments are mapped onto SMPL joints: each segment is carried by
one *driver* joint (whose world transform moves it) and runs between two
landmarks, which are joints, the midpoint of two joints, or a mesh vertex
(the top of the head, the heel and the toe tip, found on the template).
Mass fractions sum to 1 exactly (100.0 % in the table).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.array_ns import as_array, namespace

DE_LEVA_MALE_STATURE_M = 1.741
"""Mean stature of the table's male sample (metres)."""

# name: (mass fraction, length in metres, CoM fraction from proximal landmark)
DE_LEVA_MALE: dict[str, tuple[float, float, float]] = {
    "head": (0.0694, 0.2033, 0.5976),          # vertex -> cervicale (C7)
    "upper_trunk": (0.1596, 0.1707, 0.5066),   # cervicale -> xiphoid
    "middle_trunk": (0.1633, 0.2155, 0.4502),  # xiphoid -> omphalion
    "lower_trunk": (0.1117, 0.1457, 0.6115),   # omphalion -> mid hip joint centres
    "upper_arm": (0.0271, 0.2817, 0.5772),     # shoulder -> elbow joint centre
    "forearm": (0.0162, 0.2689, 0.4574),       # elbow -> wrist (stylion)
    "hand": (0.0061, 0.0862, 0.7900),          # wrist -> 3rd metacarpale
    "thigh": (0.1416, 0.4222, 0.4095),         # hip -> knee joint centre
    "shank": (0.0433, 0.4340, 0.4459),         # knee -> lateral malleolus
    "foot": (0.0137, 0.2581, 0.4415),          # heel -> toe tip
}

BODY_DENSITY_KG_M3 = 1010.0
"""Whole-body density used to turn a closed body mesh's volume into a mass
(about 1.01 g/cm^3 for adults at normal lung volume)."""

# Landmarks: ("joint", i) | ("mid", i, j) | ("vertex", name). SMPL joint indices.
Landmark = tuple


@dataclass(frozen=True)
class Segment:
    """One table segment placed on the SMPL skeleton."""

    name: str
    table: str
    driver: int
    proximal: Landmark
    distal: Landmark

    @property
    def mass_fraction(self) -> float:
        return DE_LEVA_MALE[self.table][0]

    @property
    def com_fraction(self) -> float:
        return DE_LEVA_MALE[self.table][2]


def _sided(num_joints: int) -> list[Segment]:
    # MET3 (the middle finger's knuckle): SMPL-H middle1, else SMPL's hand joint.
    met3 = {"left": 25, "right": 40} if num_joints >= 52 else {"left": 22, "right": 23}
    out = []
    for side, o in (("left", 0), ("right", 1)):
        out += [
            Segment(f"{side}_thigh", "thigh", 1 + o, ("joint", 1 + o), ("joint", 4 + o)),
            Segment(f"{side}_shank", "shank", 4 + o, ("joint", 4 + o), ("joint", 7 + o)),
            Segment(f"{side}_foot", "foot", 7 + o, ("vertex", f"{side}_heel"),
                    ("vertex", f"{side}_toe")),
            Segment(f"{side}_upper_arm", "upper_arm", 16 + o, ("joint", 16 + o),
                    ("joint", 18 + o)),
            Segment(f"{side}_forearm", "forearm", 18 + o, ("joint", 18 + o), ("joint", 20 + o)),
            Segment(f"{side}_hand", "hand", 20 + o, ("joint", 20 + o), ("joint", met3[side])),
        ]
    return out


def segments_for(num_joints: int) -> list[Segment]:
    """The 16 de Leva segments on a 24- or 52-joint SMPL skeleton."""
    return [
        Segment("head", "head", 15, ("vertex", "head_top"), ("joint", 12)),
        Segment("upper_trunk", "upper_trunk", 9, ("joint", 12), ("joint", 9)),
        Segment("middle_trunk", "middle_trunk", 6, ("joint", 9), ("joint", 3)),
        Segment("lower_trunk", "lower_trunk", 0, ("joint", 3), ("mid", 1, 2)),
        *_sided(num_joints),
    ]


def landmark_vertices(v_template: np.ndarray, weights: np.ndarray) -> dict[str, int]:
    """Template vertex ids of the mesh landmarks the table needs.

    v_template : (V, 3) float, metres, rest pose (y up, facing +z)
    weights : (V, J) skinning weights
    Returns ids of the top of the head (highest vertex carried by the head
    joint) and each foot's heel and toe tip (rearmost / foremost vertex
    carried by the ankle or foot joint).
    """
    dom = np.argmax(weights, axis=1)

    def carried_by(*joints: int) -> np.ndarray:
        ids = np.flatnonzero(np.isin(dom, joints))
        if ids.size == 0:  # no vertex mostly on these joints: the ones weighted most to them
            ids = np.argsort(-weights[:, list(joints)].sum(axis=1))[:10]
        return ids

    out = {}
    head = carried_by(15)
    out["head_top"] = int(head[np.argmax(v_template[head, 1])])
    for side, ankle, foot in (("left", 7, 10), ("right", 8, 11)):
        ids = carried_by(ankle, foot)
        out[f"{side}_heel"] = int(ids[np.argmin(v_template[ids, 2])])
        out[f"{side}_toe"] = int(ids[np.argmax(v_template[ids, 2])])
    return out


def _landmark(lm: Landmark, joints, vertices, ids: dict[str, int]):
    if lm[0] == "joint":
        return joints[..., lm[1], :]
    if lm[0] == "mid":
        return 0.5 * (joints[..., lm[1], :] + joints[..., lm[2], :])
    return vertices[..., ids[lm[1]], :]


def segment_com_rest(segments: list[Segment], rest_joints, rest_vertices, ids: dict[str, int]):
    """Rest-pose centre of mass of every segment.

    rest_joints : (..., J, 3) metres; rest_vertices : (..., V, 3) metres
    Returns (..., S, 3) metres, same frame.
    """
    xp = namespace(rest_joints)
    pts = []
    for s in segments:
        p = _landmark(s.proximal, rest_joints, rest_vertices, ids)
        d = _landmark(s.distal, rest_joints, rest_vertices, ids)
        pts.append(p + s.com_fraction * (d - p))
    return xp.stack(pts, axis=-2)


def whole_body_com(segments: list[Segment], com_rest, rest_joints, transforms):
    """Mass-weighted centre of mass of the posed body.

    com_rest : (..., S, 3) rest segment CoMs; rest_joints : (..., J, 3);
    transforms : (..., J, 4, 4) world-from-joint transforms of the posed body
    (rotation = the joint's global rotation, translation = posed joint).
    Returns (..., 3) metres, world frame.
    """
    xp = namespace(com_rest)
    drv = [s.driver for s in segments]
    g = transforms[..., drv, :, :]
    local = com_rest - rest_joints[..., drv, :]
    posed = (g[..., :3, :3] @ local[..., None])[..., 0] + g[..., :3, 3]
    m = as_array([s.mass_fraction for s in segments], like=com_rest)
    return xp.sum(posed * m[:, None], axis=-2) / xp.sum(m)
