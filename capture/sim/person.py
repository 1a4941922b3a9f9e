"""The person the simulated cameras see, when it is not the model the fitter fits.

With ``--body model`` the rig renders the very stand-in body that ``fit-bodies``
fits, which makes tracking figures optimistic. With ``--body mismatch`` (what the
evaluation uses) the rendered person differs from the fitting model in three ways:

- **proportions** outside the model's shape space: each bone group (thighs, shins,
  upper arms, forearms, spine, neck, collars, hips) is lengthened or shortened by a
  factor drawn from ``±proportion`` (default 7 %, about the spread of adult segment
  length ratios in anthropometric surveys at fixed stature), independently of the 5
  shape components. The skeleton and its bare skin move together (the skin of a limb
  stretches along its bone), so the person's joints are well defined: they are the
  ground truth, and the suit is worn on this skeleton;
- **clothing**: a smooth outward displacement of 1 to 3 cm along the surface normal
  (half of it on the head), carried by the skeleton's skin transforms;
- **hands and feet** the depth sees differently: shoes 12 % wider and longer than
  the foot (soles kept on the floor) and hands drawn 10 % towards their centre
  (a closed, gloved hand).

The person's :attr:`Person.model` poses the skeleton (motion, ground-truth joints,
suit); :meth:`Person.surface` gives the clothed surface the cameras render.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from core.body.model import BodyModel

BONE_GROUPS = {
    "thigh": (4, 5), "shin": (7, 8), "upper_arm": (18, 19), "forearm": (20, 21),
    "spine": (3, 6, 9), "neck": (12, 15), "collar": (13, 14, 16, 17), "hips": (1, 2)}
"""group -> the joints whose bone (from the parent joint) the group's factor scales."""
LIMB_CHILD = {1: 4, 2: 5, 4: 7, 5: 8, 16: 18, 17: 19, 18: 20, 19: 21, 3: 6, 6: 9, 12: 15,
              13: 16, 14: 17}
"""joint -> the child its skin stretches towards (a vertex follows the bone it lies on)."""
FEET = (7, 8, 10, 11)
HANDS = (20, 21, *range(22, 52))
HEAD = (15,)


@dataclass
class Person:
    """A rendered person: ``model`` (the skeleton, posed like any body model) and the
    rest-frame surface ``offset`` (V, 3) metres that clothing, shoes and hands add."""

    model: BodyModel
    offset: np.ndarray
    settings: dict = field(default_factory=dict)

    def surface(self, poses: np.ndarray, betas: np.ndarray | None, trans: np.ndarray,
                chunk: int = 64) -> np.ndarray:
        """(N, V, 3) metres, world: the clothed surface at poses (N, P) axis-angle,
        betas (S,) and trans (N, 3), skinned by the skeleton's joints."""
        out = []
        w = self.model.weights
        for s in range(0, len(poses), chunk):
            kin = self.model.kinematics(poses[s:s + chunk], betas, trans[s:s + chunk])
            rest = np.asarray(kin.rest_vertices) + self.offset          # (B, V, 3)
            a = np.einsum("vj,bjmn->bvmn", w, np.asarray(kin.skin))     # (B, V, 3, 4)
            out.append(np.einsum("bvmn,bvn->bvm", a[..., :3], rest) + a[..., 3])
        return np.concatenate(out)


def _stretch(model: BodyModel, scale: np.ndarray) -> np.ndarray:
    """The rest template with each bone scaled by ``scale`` (J,), the skin stretched
    along it."""
    v = model.v_template
    j = model.J_regressor @ v
    parents = model.parents
    j_new = j.copy()
    for k in range(1, len(parents)):
        p = parents[k]
        j_new[k] = j_new[p] + scale[k] * (j[k] - j[p])
    disp = np.zeros((len(parents),) + v.shape)                        # per joint, per vertex
    for k in range(len(parents)):
        d = np.broadcast_to(j_new[k] - j[k], v.shape).copy()
        c = LIMB_CHILD.get(k)
        if c is not None:
            bone = j[c] - j[k]
            t = np.clip((v - j[k]) @ bone / (bone @ bone), 0.0, 1.0)[:, None]
            d += t * ((j_new[c] - j_new[k]) - bone)
        disp[k] = d
    return v + np.einsum("vj,jvc->vc", model.weights, disp)


def _normals(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    for i in range(3):
        np.add.at(n, faces[:, i], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def make_person(model: BodyModel, rng: np.random.Generator, proportion: float = 0.07,
                clothing_m: tuple[float, float] = (0.01, 0.03), shoes: float = 0.12,
                hands: float = 0.10) -> Person:
    """A person unlike ``model``: bone groups scaled by factors in ``1 ± proportion``
    (0: the model's own proportions, as for replayed motion whose contacts were
    measured on the original body), clothing ``clothing_m`` thick, shoes ``shoes``
    larger than the feet, hands ``hands`` closed (see the module text)."""
    scale = np.ones(model.num_joints)
    factors = {}
    for group, joints in BONE_GROUPS.items():
        f = float(1.0 + rng.uniform(-proportion, proportion)) if proportion > 0 else 1.0
        factors[group] = round(f, 4)
        scale[list(joints)] = factors[group]
    template = _stretch(model, scale)
    skeleton = dataclasses.replace(model, v_template=template)
    dom = model.weights.argmax(axis=1)
    offset = np.zeros_like(template)
    # clothing: a smooth field over the body, 1-3 cm thick
    k = rng.normal(size=(3, 3)) * (2 * np.pi / 0.7)
    phase = rng.uniform(0, 2 * np.pi, 3)
    smooth = 0.5 + 0.5 * np.mean(np.sin(template @ k.T + phase), axis=1)
    thick = clothing_m[0] + (clothing_m[1] - clothing_m[0]) * smooth
    thick[np.isin(dom, HEAD)] *= 0.5
    clothed = ~np.isin(dom, FEET + HANDS)
    offset[clothed] = (_normals(template, model.faces) * thick[:, None])[clothed]
    # shoes: the feet widened and lengthened about their own centre, soles on the floor
    for side in ((7, 10), (8, 11)):
        sel = np.isin(dom, side)
        centre = template[sel].mean(axis=0)
        grow = (template[sel] - centre) * shoes
        grow[:, 1] = 0.0
        offset[sel] = grow
    # hands: drawn towards the hand's centre
    for side in ((20, *range(22, 37)), (21, *range(37, 52))):
        sel = np.isin(dom, side)
        centre = template[sel].mean(axis=0)
        offset[sel] = (centre - template[sel]) * hands
    settings = {"body": "mismatch", "bone_factors": factors,
                "clothing_m": list(clothing_m), "shoes": shoes, "hands_closed": hands,
                "fitting_model": model.id, "person_model": skeleton.id}
    return Person(skeleton, offset, settings)
