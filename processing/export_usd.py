"""USD export: a UsdSkel body (skeleton, animation, skinned mesh), the object
mesh with its animated transform, and the labels as time-sampled attributes.

Layout of the stage (y up, metres, time codes = frames at the sequence fps)::

    /Root                      Xform; attributes forcekit:humanForce (float3, N),
                               forcekit:resistance (float, N), forcekit:contactLeft /
                               forcekit:contactRight (bool), forcekit:contactPoints
                               (float3[2], object frame, m), forcekit:actions (float[5])
    /Root/Body                 SkelRoot
    /Root/Body/Skeleton        Skeleton: joint paths, bind (world rest) and rest transforms
    /Root/Body/Anim            SkelAnimation: per-frame local translations and rotations
    /Root/Body/Mesh            skinned Mesh (the shaped rest skin; 4 influences per vertex)
    /Root/Object               Xform with the object's per-frame transform
    /Root/Object/Mesh          the object mesh in its object frame

Joint world positions computed by UsdSkel from this stage equal the
sequence's joints (the same forward kinematics).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic_io import atomic_path
from core.optional import require
from core.rotations import axis_angle_to_matrix, matrix_to_quat
from processing.sequence import Sequence, body_model_for, load_sequence, object_mesh_for

INFLUENCES = 4


def joint_paths(names: tuple[str, ...], parents: np.ndarray) -> list[str]:
    """UsdSkel joint paths (``pelvis/left_hip/left_knee``...)."""
    paths: list[str] = []
    for j, name in enumerate(names):
        paths.append(name if parents[j] < 0 else f"{paths[parents[j]]}/{name}")
    return paths


def _top_influences(weights: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    idx = np.argsort(-weights, axis=1)[:, :k]
    w = np.take_along_axis(weights, idx, axis=1)
    w = w / w.sum(axis=1, keepdims=True)
    return idx.astype(np.int32), w.astype(np.float32)


def _matrix(gf, rot: np.ndarray, trans: np.ndarray):
    m = np.eye(4)
    m[:3, :3] = rot.T  # USD matrices are row-vector: translation in the last row
    m[3, :3] = trans
    return gf.Matrix4d(*m.ravel().tolist())


def skeleton_motion(model, seq: Sequence
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What a skeletal export needs of a sequence posed on ``model``: the shaped rest
    mesh (V, 3) and joints (J, 3) m, every joint's local rotation per frame (T, J, 3, 3;
    joints the poses do not give stay unrotated) and each joint's rest offset from its
    parent (J, 3) m (the root's: its rest position)."""
    betas = np.asarray(seq["betas"], dtype=np.float64)
    rest_v, rest_j = model.shaped(betas[None] if betas.size else np.zeros((1, 0)))
    rest_v, rest_j = rest_v[0], rest_j[0]
    poses = np.asarray(seq["poses"], dtype=np.float64)
    t_count, jn = poses.shape[0], model.num_joints
    pose_j = min(poses.shape[1] // 3, jn)
    rot = np.tile(np.eye(3), (t_count, jn, 1, 1))
    rot[:, :pose_j] = axis_angle_to_matrix(poses.reshape(t_count, -1, 3)[:, :pose_j])
    parents = np.asarray(model.parents)
    rel = rest_j - np.where(parents[:, None] >= 0, rest_j[np.maximum(parents, 0)], 0.0)
    return rest_v, rest_j, rot, rel


def write_usd(seq: Sequence, out: Path) -> Path:
    require("pxr", "USD export", "usd-core")
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt
    model = body_model_for(seq)
    rest_v, rest_j, rot, rel = skeleton_motion(model, seq)
    t_count, jn = rot.shape[:2]
    quats = matrix_to_quat(rot)  # (T, J, 4) w x y z
    parents = model.parents
    trans = np.asarray(seq["trans"], dtype=np.float64)

    with atomic_path(out) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(seq.fps)
        stage.SetFramesPerSecond(seq.fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(t_count - 1)
        root = UsdGeom.Xform.Define(stage, "/Root")
        stage.SetDefaultPrim(root.GetPrim())
        UsdSkel.Root.Define(stage, "/Root/Body")
        skel = UsdSkel.Skeleton.Define(stage, "/Root/Body/Skeleton")
        paths = Vt.TokenArray(joint_paths(model.joint_names, parents))
        skel.CreateJointsAttr(paths)
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray(
            [_matrix(Gf, np.eye(3), rest_j[j]) for j in range(jn)]))
        skel.CreateRestTransformsAttr(Vt.Matrix4dArray(
            [_matrix(Gf, np.eye(3), rel[j]) for j in range(jn)]))
        anim = UsdSkel.Animation.Define(stage, "/Root/Body/Anim")
        anim.CreateJointsAttr(paths)
        t_attr = anim.CreateTranslationsAttr()
        r_attr = anim.CreateRotationsAttr()
        anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * jn))
        for t in range(t_count):
            loc = rel.copy()
            loc[0] = rest_j[0] + trans[t]
            t_attr.Set(Vt.Vec3fArray.FromNumpy(loc.astype(np.float32)), t)
            r_attr.Set(Vt.QuatfArray([Gf.Quatf(*map(float, q)) for q in quats[t]]), t)
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
            [anim.GetPath()])
        mesh = UsdGeom.Mesh.Define(stage, "/Root/Body/Mesh")
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(rest_v.astype(np.float32)))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * model.faces.shape[0]))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
            model.faces.astype(np.int32).ravel()))
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        idx, w = _top_influences(model.weights, INFLUENCES)
        binding.CreateJointIndicesPrimvar(False, INFLUENCES).Set(Vt.IntArray.FromNumpy(idx.ravel()))
        binding.CreateJointWeightsPrimvar(False, INFLUENCES).Set(
            Vt.FloatArray.FromNumpy(w.ravel()))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        obj = object_mesh_for(seq)
        obj_x = UsdGeom.Xform.Define(stage, "/Root/Object")
        op = obj_x.AddTransformOp()
        obj_rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], dtype=np.float64))
        obj_tr = np.asarray(seq["obj_trans"], dtype=np.float64)
        for t in range(t_count):
            op.Set(_matrix(Gf, obj_rot[t], obj_tr[t]), t)
        om = UsdGeom.Mesh.Define(stage, "/Root/Object/Mesh")
        om.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(obj.vertices.astype(np.float32)))
        om.CreateFaceVertexCountsAttr(Vt.IntArray([3] * obj.faces.shape[0]))
        om.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(obj.faces.astype(np.int32).ravel()))
        prim = root.GetPrim()
        attrs = {
            "humanForce": (Sdf.ValueTypeNames.Float3, seq["human_force"]),
            "resistance": (Sdf.ValueTypeNames.Float, seq["resistance"]),
            "contactLeft": (Sdf.ValueTypeNames.Bool, seq["contacts"][:, 0]),
            "contactRight": (Sdf.ValueTypeNames.Bool, seq["contacts"][:, 1]),
        }
        for name, (typ, values) in attrs.items():
            a = prim.CreateAttribute(f"forcekit:{name}", typ)
            for t in range(t_count):
                v = values[t]
                a.Set(Gf.Vec3f(*map(float, v)) if typ == Sdf.ValueTypeNames.Float3 else
                      (bool(v) if typ == Sdf.ValueTypeNames.Bool else float(v)), t)
        cp = prim.CreateAttribute("forcekit:contactPoints", Sdf.ValueTypeNames.Float3Array)
        ac = prim.CreateAttribute("forcekit:actions", Sdf.ValueTypeNames.FloatArray)
        points = np.nan_to_num(np.asarray(seq["contact_points"], dtype=np.float32), nan=0.0)
        for t in range(t_count):
            cp.Set(Vt.Vec3fArray.FromNumpy(points[t]), t)
            ac.Set(Vt.FloatArray.FromNumpy(np.asarray(seq["actions"][t], np.float32)), t)
        prim.CreateAttribute("forcekit:sequence", Sdf.ValueTypeNames.String).Set(seq.name)
        prim.CreateAttribute("forcekit:bodyModel", Sdf.ValueTypeNames.String).Set(model.id)
        stage.GetRootLayer().Save()
    return out


def export_usd(path: str | Path, out: str | Path) -> Path:
    """Export the processed sequence at ``path`` to ``out`` (.usd, .usda or .usdc)."""
    return write_usd(load_sequence(path), Path(out))


def usd_joint_positions(path: str | Path, frames: list[int]) -> np.ndarray:
    """Read a forcekit USD back: (len(frames), J, 3) joint world positions by UsdSkel."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Root/Body"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Root/Body/Skeleton")))
    out = []
    for t in frames:
        xf = UsdGeom.XformCache(Usd.TimeCode(t))
        mats = query.ComputeJointWorldTransforms(xf)
        out.append([list(m.ExtractTranslation()) for m in mats])
    return np.asarray(out)
