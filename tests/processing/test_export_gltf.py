"""glTF export read back with pygltflib and trimesh (readers this project did not write)."""

import numpy as np

from processing.export_gltf import export_gltf
from processing.sequence import body_model_for, load_sequence


def _accessor(gltf, index: int) -> np.ndarray:
    """An accessor's data as a numpy array (the glTF spec's layout, read independently)."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {5126: "<f4", 5123: "<u2", 5125: "<u4", 5121: "u1"}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    blob = gltf.binary_blob()
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    data = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return data.reshape(acc.count, width).astype(np.float64)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _world_transforms(gltf, frame: int) -> dict[int, np.ndarray]:
    """Every node's world matrix at a key frame, from the nodes and the animation."""
    trs = {i: {"translation": np.array(n.translation or [0.0, 0, 0]),
               "rotation": np.array(n.rotation or [0.0, 0, 0, 1])}
           for i, n in enumerate(gltf.nodes)}
    anim = gltf.animations[0]
    for ch in anim.channels:
        out = _accessor(gltf, anim.samplers[ch.sampler].output)
        trs[ch.target.node][ch.target.path] = out[frame]
    local = {}
    for i, v in trs.items():
        m = np.eye(4)
        m[:3, :3] = _quat_matrix(v["rotation"])
        m[:3, 3] = v["translation"]
        local[i] = m
    world = {}

    def visit(i, parent):
        world[i] = parent @ local[i]
        for c in gltf.nodes[i].children or []:
            visit(c, world[i])

    for root in gltf.scenes[gltf.scene].nodes:
        visit(root, np.eye(4))
    return world


def test_gltf_export_reads_back_joints_skin_and_object(imported_sample, tmp_path):
    import pygltflib
    import trimesh

    src = imported_sample["root"] / "sequences" / "0630_19-1.npz"
    out = export_gltf(src, tmp_path / "seq.glb")
    seq = load_sequence(src)
    model = body_model_for(seq)
    gltf = pygltflib.GLTF2().load(str(out))
    times = _accessor(gltf, gltf.animations[0].samplers[0].input)[:, 0]
    np.testing.assert_allclose(times, np.arange(seq.frames) / seq.fps, atol=1e-6)
    skin = gltf.skins[0]
    body = next(i for i, n in enumerate(gltf.nodes) if n.name == "body")
    obj = next(i for i, n in enumerate(gltf.nodes) if n.name == "object")
    prim = gltf.meshes[gltf.nodes[body].mesh].primitives[0]
    rest = _accessor(gltf, prim.attributes.POSITION)
    joints_of = _accessor(gltf, prim.attributes.JOINTS_0).astype(int)
    weights = _accessor(gltf, prim.attributes.WEIGHTS_0)
    ibm = _accessor(gltf, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    for frame in (0, 123, 350, seq.frames - 1):
        world = _world_transforms(gltf, frame)
        joints = np.array([world[n][:3, 3] for n in skin.joints])
        np.testing.assert_allclose(joints[:22], seq["joints"][frame], atol=1e-5)
        # glTF skinning: v = sum_k w_k (world_k @ ibm_k) v_rest
        mats = np.array([world[n] for n in skin.joints]) @ ibm
        vh = np.c_[rest, np.ones(len(rest))]
        posed = np.einsum("vk,vkij,vj->vi", weights, mats[joints_of], vh)[:, :3]
        kin = model.kinematics(seq["poses"][frame:frame + 1].astype(np.float64),
                               seq["betas"].astype(np.float64) if seq["betas"].size else None,
                               seq["trans"][frame:frame + 1].astype(np.float64))
        expect = model.skin_points(kin, np.zeros(len(rest), int), np.arange(len(rest)))
        np.testing.assert_allclose(posed, expect, atol=1e-5)
        np.testing.assert_allclose(world[obj][:3, 3], seq["obj_trans"][frame], atol=1e-5)
    extras = gltf.scenes[0].extras["forcekit"]
    assert extras["fps"] == seq.fps and len(extras["contacts"]) == seq.frames
    t = int(np.argmax(np.linalg.norm(seq["human_force"], axis=1)))
    np.testing.assert_allclose(extras["human_force_N"][t], seq["human_force"][t], atol=1e-3)
    scene = trimesh.load(out)                  # a second reader: both meshes are there
    assert len(scene.geometry) == 2
    sizes = sorted(len(g.vertices) for g in scene.geometry.values())
    assert model.num_vertices in sizes


def test_export_stage_writes_one_glb_per_sequence(imported_sample, tmp_path):
    from core.config import RunOptions
    from core.runner import run_stage
    from processing.export_stage import ExportConfig, ExportStage

    root = imported_sample["root"]
    cfg = ExportConfig(format="gltf", data=root, out=tmp_path / "gltf",
                       only=["0630_19-1", "0630_76-2"], run=RunOptions(progress=False))
    run_stage(ExportStage(), cfg)
    files = sorted(p.name for p in (tmp_path / "gltf").glob("*.glb"))
    assert files == ["0630_19-1.glb", "0630_76-2.glb"]
    head = (tmp_path / "gltf" / "0630_76-2.glb").read_bytes()[:12]
    assert head[:4] == b"glTF" and int.from_bytes(head[4:8], "little") == 2
    assert int.from_bytes(head[8:12], "little") == (tmp_path / "gltf" / "0630_76-2.glb"
                                                     ).stat().st_size
