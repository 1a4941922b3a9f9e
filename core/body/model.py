"""The SMPL-family body model: shape and pose blend shapes, joint regressor,
forward kinematics along the kinematic tree, linear blend skinning.

One implementation serves numpy (evaluation, float64) and torch (fitting,
autograd; any float dtype and device): pass numpy arrays and get numpy back,
pass tensors and get tensors. Both follow SMPL (Loper et al. 2015):

    v_shaped = v_template + shapedirs . betas
    J        = J_regressor . v_shaped                     (rest joints)
    v_posed  = v_shaped + posedirs . (R_j - I)_{j >= 1}   (pose blend shapes)
    G_j      = G_parent(j) . [R_j | J_j - J_parent(j)]    (forward kinematics)
    v        = sum_j w_vj (G_j - [0 | G_j J_j]) v_posed + trans

Frame: metres, world y up; the model's rest pose faces +z (SMPL's T-pose).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from array_api_compat import device, is_torch_array

from core.array_ns import as_array, eye, namespace, to_numpy
from core.body import anthropometry
from core.body.skeleton import NUM_BODY_JOINTS, joint_names_for
from core.errors import BodyModelError
from core.hashing import sha256_arrays
from core.rotations import axis_angle_to_matrix
from core.transforms import make_transform


def _broadcast_rows(a) -> bool:
    """Whether the rows of a (B, S) array are one row broadcast (stride 0), as a single
    shape given for a batch is: then the shape is computed once."""
    try:
        st = a.stride(0) if is_torch_array(a) else a.strides[0]
    except (AttributeError, TypeError):
        return False
    return st == 0


@dataclass
class BodyOutput:
    """Result of posing a body model (batch size B; numpy or torch).

    vertices : (B, V, 3) metres, world
    joints : (B, J, 3) metres, world (posed joint centres)
    transforms : (B, J, 4, 4) world-from-joint: global joint rotation, posed joint position
    rest_joints : (B, J, 3) metres, model frame, shaped rest pose (no translation)
    rest_vertices : (B, V, 3) metres, shaped rest pose (no pose, no translation)
    """

    vertices: Any
    joints: Any
    transforms: Any
    rest_joints: Any
    rest_vertices: Any

    @property
    def body_joints(self):
        """(B, 22, 3): the 22 SMPL body joints (what the benchmark scores)."""
        return self.joints[..., :NUM_BODY_JOINTS, :]


@dataclass
class Kinematics:
    """Forward kinematics of a batch (no skin).

    rotations : (B, J, 3, 3) local joint rotations
    transforms : (B, J, 4, 4) world-from-joint (global rotation, posed joint, with trans)
    skin : (B, J, 3, 4) skinning transforms: world position of a rest-pose point
        carried rigidly by joint j is ``skin[..., :3] @ p + skin[..., 3]``
    rest_joints : (B, J, 3), rest_vertices : (B, V, 3) shaped rest pose, metres
    """

    rotations: Any
    transforms: Any
    skin: Any
    rest_joints: Any
    rest_vertices: Any


@dataclass(eq=False)
class BodyModel:
    """A loaded SMPL, SMPL-H or stand-in model (arrays as numpy, float64).

    v_template : (V, 3) metres, rest pose, y up, facing +z
    shapedirs : (V, 3, S) metres per unit beta
    posedirs : (V, 3, 9 (J-1)) or None (no pose blend shapes)
    J_regressor : (J, V) joint = J_regressor @ vertices
    weights : (V, J) skinning weights, rows sum to 1
    parents : (J,) int, -1 for the root
    faces : (F, 3) int, vertex indices, outward (counter-clockwise) winding
    """

    name: str
    kind: str
    gender: str
    v_template: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray | None
    J_regressor: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    faces: np.ndarray
    source: str = ""
    joint_names: tuple[str, ...] = field(default=())

    def __post_init__(self):
        v = self.v_template.shape[0]
        j = self.parents.shape[0]
        checks = {
            "v_template": (self.v_template.shape, (v, 3)),
            "shapedirs": (self.shapedirs.shape[:2], (v, 3)),
            "J_regressor": (self.J_regressor.shape, (j, v)),
            "weights": (self.weights.shape, (v, j)),
        }
        if self.posedirs is not None:
            checks["posedirs"] = (self.posedirs.shape, (v, 3, 9 * (j - 1)))
        for key, (got, want) in checks.items():
            if tuple(got) != tuple(want):
                raise BodyModelError(f"{self.source or self.name}: '{key}' has shape {got}, "
                                     f"expected {want}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or self.faces.max() >= v:
            raise BodyModelError(f"{self.source or self.name}: 'f' must be (F, 3) indices < {v}")
        for j_, p in enumerate(self.parents[1:], start=1):
            if not 0 <= p < j_:
                raise BodyModelError(f"{self.source or self.name}: joint {j_} has parent {p}; "
                                     "parents must precede their children")
        if not self.joint_names:
            self.joint_names = joint_names_for(j)

    # ------------------------------------------------------------------ facts
    @property
    def num_joints(self) -> int:
        return int(self.parents.shape[0])

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    @functools.cached_property
    def hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the arrays that define the model."""
        arrays = {
            "v_template": self.v_template, "shapedirs": self.shapedirs,
            "J_regressor": self.J_regressor, "weights": self.weights,
            "parents": self.parents, "faces": self.faces,
        }
        if self.posedirs is not None:
            arrays["posedirs"] = self.posedirs
        return sha256_arrays(arrays)[:16]

    @property
    def id(self) -> str:
        """``name@hash``: what every output records as its body model."""
        return f"{self.name}@{self.hash}"

    @functools.cached_property
    def segments(self) -> list[anthropometry.Segment]:
        return anthropometry.segments_for(self.num_joints)

    def hand_vertex_ids(self, per_hand: int) -> dict[str, np.ndarray]:
        """Skin vertex ids of each hand, ``{'left', 'right'}: (<= per_hand,) int``: the
        vertices whose dominant skinning weight is the wrist or a finger joint (SMPL's
        hand joints 22 / 23 without fingers), evenly thinned to at most ``per_hand``."""
        dom = np.argmax(self.weights, axis=1)
        if self.num_joints >= 52:
            joints = {"left": (20, *range(22, 37)), "right": (21, *range(37, 52))}
        else:
            joints = {"left": (20, 22), "right": (21, 23)}
        out = {}
        for side, js in joints.items():
            ids = np.flatnonzero(np.isin(dom, js))
            step = max(1, len(ids) // per_hand)
            out[side] = ids[::step][:per_hand]
        return out

    @functools.cached_property
    def landmarks(self) -> dict[str, int]:
        return anthropometry.landmark_vertices(self.v_template, self.weights)

    @functools.cached_property
    def body_only(self) -> BodyModel:
        """This model cut to its 22 body joints (SMPL's order), for poses whose other joints
        (SMPL's hand joints 22 / 23, SMPL-H's fingers) do not turn.

        The cut joints' skinning weights go to their nearest body ancestor (the wrist);
        their pose blend shapes are dropped. For such poses it gives exactly the skin and
        body joints of the whole model: a joint whose chain from the wrist does not turn
        has the wrist's skinning transform, and a joint that does not turn adds no pose
        blend shape. Posing it walks 22 joints instead of 24 or 52, which is what body
        fitting needs. The model itself when it has 22 joints already.
        """
        n = NUM_BODY_JOINTS
        if self.num_joints == n:
            return self
        if self.num_joints < n:
            raise BodyModelError(f"{self.name}: {self.num_joints} joints, fewer than the "
                                 f"{n} body joints")
        owner = np.arange(self.num_joints)
        for j in range(n, self.num_joints):
            owner[j] = owner[self.parents[j]]  # parents precede their children
        weights = np.zeros((self.num_vertices, n))
        np.add.at(weights.T, owner, self.weights.T)
        posedirs = None if self.posedirs is None else self.posedirs[:, :, :9 * (n - 1)]
        return BodyModel(f"{self.name}-body", self.kind, self.gender, self.v_template,
                         self.shapedirs, posedirs, self.J_regressor[:n], weights,
                         self.parents[:n], self.faces, self.source, self.joint_names[:n])

    # ---------------------------------------------------------------- arrays
    def _arrays(self, like: Any) -> dict[str, Any]:
        if not is_torch_array(like):
            return self._np_arrays
        key = (like.dtype, like.device)
        cache = self.__dict__.setdefault("_torch_cache", {})
        if key not in cache:
            cache[key] = {k: as_array(v, like=like) for k, v in self._np_arrays.items()}
        return cache[key]

    @functools.cached_property
    def _np_arrays(self) -> dict[str, np.ndarray]:
        v, s = self.num_vertices, self.num_betas
        out = {
            "v_template": self.v_template,
            "shapedirs": np.ascontiguousarray(self.shapedirs.reshape(v * 3, s).T),
            "J_regressor": self.J_regressor,
            "weights": self.weights,
        }
        if self.posedirs is not None:
            out["posedirs"] = np.ascontiguousarray(self.posedirs.reshape(v * 3, -1).T)
        return out

    # ------------------------------------------------------------------ posing
    def _prepare(self, pose, betas, trans):
        pose = as_array(pose)
        xp = namespace(pose)
        single = pose.ndim == 1
        if single:
            pose = pose[None]
        b = pose.shape[0]
        pose = xp.reshape(pose, (b, -1, 3))
        pose = self._fit_joint_count(pose, xp)
        if betas is None:
            betas = xp.zeros((b, 0), dtype=pose.dtype)
        betas = as_array(betas, like=pose)
        if betas.ndim == 1:
            betas = xp.broadcast_to(betas[None], (b, betas.shape[0]))
        if betas.shape[-1] > self.num_betas:
            raise BodyModelError(f"{self.name}: {betas.shape[-1]} shape coefficients given, "
                                 f"the model has {self.num_betas}")
        if trans is None:
            trans = xp.zeros((b, 3), dtype=pose.dtype)
        trans = as_array(trans, like=pose)
        if trans.ndim == 1:
            trans = xp.broadcast_to(trans[None], (b, 3))
        return pose, betas, trans, single, xp

    def _fit_joint_count(self, pose, xp):
        j, jm = pose.shape[1], self.num_joints
        if j == jm:
            return pose
        if j < jm and j >= NUM_BODY_JOINTS:
            if j == 24 and jm == 52:  # SMPL pose on SMPL-H: SMPL's hand joints carry no fingers
                pose = pose[:, :NUM_BODY_JOINTS]
            pad = xp.zeros((pose.shape[0], jm - pose.shape[1], 3), dtype=pose.dtype)
            return xp.concat([pose, pad], axis=1)
        if j == 52 and jm == 24:  # SMPL-H pose on SMPL: drop the fingers
            pad = xp.zeros((pose.shape[0], 2, 3), dtype=pose.dtype)
            return xp.concat([pose[:, :NUM_BODY_JOINTS], pad], axis=1)
        raise BodyModelError(f"{self.name}: pose has {j} joints, the model has {jm} "
                             f"(accepted: {NUM_BODY_JOINTS} to {jm}, or 24/52 SMPL/SMPL-H)")

    def shaped(self, betas, like: Any = None):
        """Rest-pose vertices and joints for shape coefficients.

        betas : (B, S') with S' <= num_betas  ->  ((B, V, 3), (B, J, 3)) metres.
        """
        betas = as_array(betas, like=like)
        if betas.ndim == 1:
            betas = betas[None]
        a = self._arrays(betas)
        xp = namespace(betas)
        s = betas.shape[-1]
        v = a["v_template"] + xp.reshape(betas @ a["shapedirs"][:s], (betas.shape[0], -1, 3))
        return v, a["J_regressor"] @ v

    def rest_pose(self, pose, betas=None, trans=None):
        """The inputs of forward kinematics, checked and broadcast (batched only).

        Arguments as :meth:`forward`. Returns pose (B, J, 3) axis-angle radians (this
        model's J joints), trans (B, 3) metres, and the shaped rest pose:
        rest_vertices (B, V, 3) and rest_joints (B, J, 3) metres. One shape for the
        whole batch (the usual case) is shaped once and broadcast (zero stride).
        """
        pose, betas, trans, _, xp = self._prepare(pose, betas, trans)
        b = pose.shape[0]
        shared = betas.shape[-1] == 0 or b == 1 or _broadcast_rows(betas) or (
            not is_torch_array(betas) and bool(np.all(betas == betas[:1])))
        v_shaped, rest_j = self.shaped(betas[:1] if shared else betas, like=pose)
        if v_shaped.shape[0] != b:
            v_shaped = xp.broadcast_to(v_shaped, (b, *v_shaped.shape[1:]))
            rest_j = xp.broadcast_to(rest_j, (b, *rest_j.shape[1:]))
        return pose, trans, v_shaped, rest_j

    def kinematics(self, pose, betas=None, trans=None) -> Kinematics:
        """Forward kinematics only (no skin): see :class:`Kinematics`.

        Arguments as :meth:`forward` (batched only).
        """
        pose, trans, v_shaped, rest_j = self.rest_pose(pose, betas, trans)
        xp = namespace(pose)
        j = self.num_joints
        rot = axis_angle_to_matrix(pose)
        parents = self.parents
        rel = xp.concat([rest_j[:, :1], rest_j[:, 1:] - rest_j[:, parents[1:]]], axis=1)
        local = make_transform(rot, rel)
        chain = [local[:, 0]]
        for k in range(1, j):
            chain.append(chain[int(parents[k])] @ local[:, k])
        g = xp.stack(chain, axis=1)
        posed_j = g[:, :, :3, 3] + trans[:, None, :]
        corr = (g[:, :, :3, :3] @ rest_j[..., None])[..., 0]
        skin = xp.concat([g[:, :, :3, :3], (posed_j - corr)[..., None]], axis=-1)  # (B,J,3,4)
        return Kinematics(rot, make_transform(g[..., :3, :3], posed_j), skin, rest_j, v_shaped)

    def forward(self, pose, betas=None, trans=None) -> BodyOutput:
        """Pose the model.

        pose : (B, J'*3) or (B, J', 3) axis-angle radians, SMPL joint order,
            J' = 22 (body only), 24 (SMPL) or 52 (SMPL-H); missing joints are zero.
            A single unbatched pose (J'*3,) is accepted and returns unbatched arrays.
        betas : (B, S') or (S',) shape coefficients, S' <= num_betas (missing: zero)
        trans : (B, 3) or (3,) metres, world translation of the model frame
        numpy in -> numpy (float64) out; torch in -> torch out, differentiable.
        """
        single = as_array(pose).ndim == 1
        if single:
            pose = as_array(pose)[None]
            trans = None if trans is None else as_array(trans, like=pose)
        k = self.kinematics(pose, betas, trans)
        xp = namespace(k.skin)
        a = self._arrays(k.skin)
        b, j = k.skin.shape[0], self.num_joints
        v_posed = k.rest_vertices
        if "posedirs" in a:
            feat = xp.reshape(k.rotations[:, 1:] - eye(3, like=k.rotations), (b, 9 * (j - 1)))
            v_posed = v_posed + xp.reshape(feat @ a["posedirs"], (b, -1, 3))
        t = xp.reshape(a["weights"] @ xp.reshape(k.skin, (b, j, 12)), (b, -1, 3, 4))
        verts = (t[..., :3] @ v_posed[..., None])[..., 0] + t[..., 3]
        out = BodyOutput(verts, k.transforms[..., :3, 3], k.transforms, k.rest_joints,
                         k.rest_vertices)
        if single:
            out = BodyOutput(*(x[0] for x in (out.vertices, out.joints, out.transforms,
                                              out.rest_joints, out.rest_vertices)))
        return out

    def skin_at(self, kin: Kinematics, vertex_ids):
        """Exactly the vertices :meth:`forward` gives, at chosen vertices of each frame
        (numpy or torch, differentiable, as ``kin``).

        kin : from :meth:`kinematics`; vertex_ids : (B, K) int, the vertices of each
        frame (an int array or tensor of ``kin``'s library).
        Returns (B, K, 3) metres, world. Costs O(B K J) instead of O(B V J): what a fit
        needs whose residuals touch a few vertices of each frame.
        """
        xp = namespace(kin.skin)
        a = self._arrays(kin.skin)
        b, j = kin.skin.shape[:2]
        k = vertex_ids.shape[1]
        flat = xp.reshape(vertex_ids, (-1,))
        t = xp.reshape(xp.reshape(xp.take(a["weights"], flat, axis=0), (b, k, j))
                       @ xp.reshape(kin.skin, (b, j, 12)), (b, k, 3, 4))
        rest_v = kin.rest_vertices
        shared = rest_v.shape[0] == 1 or _broadcast_rows(rest_v)
        if shared:
            rest = xp.reshape(xp.take(rest_v[0], flat, axis=0), (b, k, 3))
        else:
            rows = xp.reshape(xp.reshape(xp.arange(b, device=device(flat)), (b, 1))
                              * rest_v.shape[1] + vertex_ids, (-1,))
            rest = xp.reshape(xp.take(xp.reshape(rest_v, (-1, 3)), rows, axis=0), (b, k, 3))
        if "posedirs" in a:
            feat = xp.reshape(kin.rotations[:, 1:] - eye(3, like=kin.rotations),
                              (b, 1, 9 * (j - 1)))
            dirs = xp.reshape(a["posedirs"], (9 * (j - 1), -1, 3))
            cols = xp.take(dirs, flat, axis=1)                  # (P, B K, 3)
            cols = xp.permute_dims(xp.reshape(cols, (9 * (j - 1), b, k * 3)), (1, 0, 2))
            rest = rest + xp.reshape(feat @ cols, (b, k, 3))
        return (t[..., :3] @ rest[..., None])[..., 0] + t[..., 3]

    def _posed_rest(self, kin: Kinematics, vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """Rest vertices with the pose blend shapes, (B or 1, N, 3) numpy (all vertices
        for ``vertex_ids=None``)."""
        rest = np.asarray(kin.rest_vertices)
        if vertex_ids is not None:
            rest = rest[:, vertex_ids]
        if self.posedirs is None:
            return rest
        b, j = kin.rotations.shape[:2]
        feat = (np.asarray(kin.rotations)[:, 1:] - np.eye(3)).reshape(b, 9 * (j - 1))
        dirs = self.posedirs if vertex_ids is None else self.posedirs[vertex_ids]
        return rest + np.einsum("vcp,bp->bvc", dirs, feat)

    @staticmethod
    def _shared_rest(kin: Kinematics) -> np.ndarray | None:
        """The (V, 3) rest mesh when every frame of ``kin`` has the same one (one shape
        for the batch: :meth:`kinematics` broadcasts it), else None."""
        rest_v = np.asarray(kin.rest_vertices)
        return rest_v[0] if rest_v.shape[0] == 1 or rest_v.strides[0] == 0 else None

    @functools.cached_property
    def _sparse_weights(self):
        """The (V, J) skinning weights as a CSR matrix (a vertex has a few influences)."""
        from scipy.sparse import csr_matrix

        return csr_matrix(self.weights)

    def skin_vertices(self, kin: Kinematics, vertex_ids: np.ndarray) -> np.ndarray:
        """Exactly the vertices :meth:`forward` gives, for chosen vertex ids only (numpy).

        kin : from :meth:`kinematics` (numpy); vertex_ids : (N,) int
        Returns (B, N, 3) metres, world. Costs O(B N J) instead of O(B V J).
        """
        b, j = kin.skin.shape[:2]
        skin = np.asarray(kin.skin).reshape(b, j, 12).transpose(1, 0, 2).reshape(j, b * 12)
        t = (self.weights[vertex_ids] @ skin).reshape(-1, b, 3, 4)    # (N, B, 3, 4)
        rest = np.broadcast_to(self._posed_rest(kin, vertex_ids), (b, len(vertex_ids), 3))
        out = t[..., 3].copy()
        for c in range(3):
            out += t[..., c] * rest.transpose(1, 0, 2)[:, :, c:c + 1]
        return out.transpose(1, 0, 2)

    def skin_coordinate(self, kin: Kinematics, axis: int) -> np.ndarray:
        """One world coordinate of every skin vertex, exactly as :meth:`forward` (numpy).

        kin : from :meth:`kinematics` (numpy); axis : 0, 1 or 2 (x, y, z)
        Returns (B, V) metres. A third of the skinning, with the sparse weights: what
        the lowest skin point along an axis needs, at a small part of the cost.
        """
        b, j = kin.skin.shape[:2]
        rows = np.asarray(kin.skin)[:, :, axis, :]                     # (B, J, 4)
        shared = self._shared_rest(kin)
        if self.posedirs is None and shared is not None:
            # one rest mesh for the batch: coordinate = M @ rows, with the sparse
            # M[v, 4 j + c] = w_vj [rest_v, 1]_c (a few influences per vertex)
            from scipy.sparse import csr_matrix

            w = self._sparse_weights
            vh = np.concatenate([shared, np.ones((shared.shape[0], 1))], axis=1)
            owner = np.repeat(np.arange(w.shape[0]), np.diff(w.indptr))
            data = (w.data[:, None] * vh[owner]).ravel()
            cols = (w.indices[:, None] * 4 + np.arange(4)).ravel()
            m = csr_matrix((data, cols, w.indptr * 4), shape=(w.shape[0], 4 * j))
            return (m @ rows.reshape(b, 4 * j).T).T  # (B, V), a transposed view
        t = self._sparse_weights @ rows.transpose(1, 0, 2).reshape(j, b * 4)
        t = t.reshape(-1, b, 4)                                        # (V, B, 4)
        rest = self._posed_rest(kin).transpose(1, 0, 2)                # (V, B or 1, 3)
        out = t[..., 3].copy()
        for c in range(3):
            out += t[..., c] * rest[..., c]
        return out.T

    def skin_points(self, kin: Kinematics, frames: np.ndarray, vertex_ids: np.ndarray,
                    influences: int = 4, skin: np.ndarray | None = None) -> np.ndarray:
        """Posed positions of chosen skin vertices on chosen frames (numpy).

        kin : from :meth:`kinematics`; frames, vertex_ids : (N,) int pairs.
        Uses each vertex's ``influences`` largest weights (renormalised) and no
        pose blend shapes, so it costs O(N) instead of O(T V J). ``skin``
        replaces ``kin.skin`` (e.g. the transforms composed into another frame).
        Returns (N, 3) metres, world (or the frame of ``skin``).
        """
        idx, w = self.top_weights(influences)
        skin = kin.skin if skin is None else skin
        t, j = skin.shape[:2]
        flat = np.asarray(skin, dtype=np.float32).reshape(t * j, 12)
        vi, wv = idx[vertex_ids], w[vertex_ids].astype(np.float32)
        base = np.asarray(frames) * j
        # blend the k influences' transforms (one flat gather each), then apply once
        blend = flat.take(base + vi[:, 0], axis=0)
        blend *= wv[:, :1]
        for k in range(1, idx.shape[1]):
            rows = np.flatnonzero(wv[:, k] > 0)
            blend[rows] += wv[rows, k:k + 1] * flat.take(base[rows] + vi[rows, k], axis=0)
        shared = self._shared_rest(kin)
        if shared is not None:  # one shape for every frame
            rest = shared.astype(np.float32, copy=False).take(vertex_ids, axis=0)
        else:
            rest = np.asarray(np.asarray(kin.rest_vertices)[frames, vertex_ids],
                              dtype=np.float32)
        b = blend.reshape(-1, 3, 4)
        return (b[..., 0] * rest[:, :1] + b[..., 1] * rest[:, 1:2] + b[..., 2] * rest[:, 2:3]
                + b[..., 3])

    @functools.lru_cache(maxsize=4)  # noqa: B019  (models live for the whole run)
    def top_weights(self, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """(V, k) joint indices and renormalised weights of each vertex's top influences."""
        idx = np.argsort(-self.weights, axis=1)[:, :k]
        w = np.take_along_axis(self.weights, idx, axis=1)
        return idx, w / w.sum(axis=1, keepdims=True)

    __call__ = forward

    def forward_chunks(self, pose, betas=None, trans=None, chunk: int = 256):
        """Yield ``(slice, BodyOutput)`` over a long sequence, ``chunk`` frames at a time.

        pose : (T, J'*3); betas : (S',) shared by all frames; trans : (T, 3).
        Keeps memory bounded for sequences of thousands of frames.
        """
        for s in range(0, pose.shape[0], chunk):
            sl = slice(s, s + chunk)
            yield sl, self.forward(pose[sl], betas, None if trans is None else trans[sl])

    def regress_joints(self, vertices):
        """vertices : (..., V, 3) metres  ->  (..., J, 3) = J_regressor @ vertices."""
        return self._arrays(as_array(vertices))["J_regressor"] @ as_array(vertices)

    # ------------------------------------------------------------ mass, CoM
    def center_of_mass(self, out: BodyOutput):
        """Whole-body centre of mass of a posed body, from de Leva's segment table.

        out : a :class:`BodyOutput` of this model  ->  (B, 3) metres, world
        (unbatched (3,) for an unbatched output).
        """
        xp = namespace(out.joints)
        ids = self.landmarks
        com_rest = anthropometry.segment_com_rest(self.segments, out.rest_joints,
                                                  out.rest_vertices, ids)
        return anthropometry.whole_body_com(self.segments, com_rest, out.rest_joints,
                                            out.transforms) + xp.zeros_like(out.joints[..., 0, :])

    def segment_mass_fractions(self) -> dict[str, float]:
        """Segment name -> fraction of body mass (sums to 1)."""
        return {s.name: s.mass_fraction for s in self.segments}

    def rest_height(self, betas=None) -> float:
        """Vertical extent of the rest mesh (metres): head top to sole."""
        v, _ = self.shaped(np.zeros((1, 0)) if betas is None else betas)
        v = to_numpy(v)[0]
        return float(v[:, 1].max() - v[:, 1].min())

    def volume(self, betas=None) -> float:
        """Volume of the closed rest mesh (cubic metres), by the divergence theorem."""
        v, _ = self.shaped(np.zeros((1, 0)) if betas is None else betas)
        tri = to_numpy(v)[0][self.faces]
        return float(abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum())
                     / 6.0)

    def mass_kg(self, betas=None) -> float:
        """Body mass estimated from the mesh volume at the table's body density."""
        return self.volume(betas) * anthropometry.BODY_DENSITY_KG_M3
