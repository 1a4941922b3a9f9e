"""Shape library, mesh cleaning and augmentation (contact transfer + full-body IK),
checked on two carries: a synthetic two-handed box carry imported from the synthetic
FORCE-layout release (``tests/processing/release_builder.py``, always there) and a
two-handed suitcase carry of the FORCE sample (needs ``../shared``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from augmentation.library import build_library, load_catalogue
from augmentation.shapes import CATEGORIES, build_shape
from augmentation.stage import AugmentConfig, AugmentStage, finalize
from core.config import RunOptions
from core.errors import ConfigError, SchemaError
from core.runner import run_stage

SOURCES = {"synthetic": "s0",        # bench_data: the stand-in carries a box (200 frames)
           "sample": "040723_11_1_3"}  # a two-handed suitcase carry of the sample (977 frames)
LEGS_AND_PELVIS = [0, 1, 2, 4, 5, 7, 8, 10, 11]


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_category_is_one_closed_surface_and_seeded(category):
    a, b, c = build_shape(category, 1), build_shape(category, 1), build_shape(category, 2)
    mesh = trimesh.Trimesh(a.vertices, a.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(a.faces) <= 3000
    assert np.allclose(0.5 * (a.vertices.min(0) + a.vertices.max(0)), 0, atol=1e-9)
    assert np.array_equal(a.vertices, b.vertices) and a.params == b.params
    assert a.params != c.params
    assert 0.1 < np.ptp(a.vertices, axis=0).max() < 2.0  # metres, furniture-sized


def test_user_meshes_shapenet_tree_and_bad_meshes_are_catalogued(tmp_path):
    user = tmp_path / "user"
    shapenet = user / "03001627" / "1a2b3c4d5e6f" / "models"
    shapenet.mkdir(parents=True)
    trimesh.creation.box((0.5, 0.9, 0.5)).export(shapenet / "model_normalized.obj")
    (user / "tables").mkdir()
    trimesh.creation.cylinder(0.5, 0.7).export(user / "tables" / "round.stl")
    (user / "bags").mkdir()
    trimesh.creation.icosphere(4, radius=0.2).export(user / "bags" / "ball.glb")
    holed = trimesh.creation.box((0.4, 0.4, 0.4))
    holed = trimesh.Trimesh(holed.vertices, holed.faces[2:], process=False)  # one side open
    (user / "boxes").mkdir()
    holed.export(user / "boxes" / "open.ply")
    bad = user / "bad"
    bad.mkdir()
    (bad / "empty.obj").write_bytes(b"")
    (bad / "garbage.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01")
    (bad / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")  # degenerate only
    cat = build_library(tmp_path / "lib", ("box",), 1, 0, user)
    by_src = {Path(e.source).name: e for e in cat.entries if not e.source.startswith("proc")}
    assert by_src["model_normalized.obj"].category == "chair"
    assert by_src["round.stl"].category == "table" and by_src["round.stl"].watertight
    assert by_src["ball.glb"].category == "bag" and by_src["ball.glb"].faces <= 3000
    assert by_src["open.ply"].status == "ok" and by_src["open.ply"].watertight  # hole closed
    assert by_src["empty.obj"].status == "skipped" and "empty" in by_src["empty.obj"].reason
    assert by_src["garbage.ply"].status == "skipped"
    assert "unreadable" in by_src["garbage.ply"].reason or "no triangles" in \
        by_src["garbage.ply"].reason
    assert by_src["flat.obj"].status == "skipped" and "no faces" in by_src["flat.obj"].reason
    reloaded = load_catalogue(tmp_path / "lib")
    assert [e.id for e in reloaded.entries] == [e.id for e in cat.entries]
    doc = json.loads((tmp_path / "lib" / "catalogue.json").read_text())
    row = next(r for r in doc["entries"] if r["status"] == "skipped")
    assert set(row) >= {"category", "source", "size_m", "watertight", "faces", "reason"}


@pytest.fixture(scope="module", params=sorted(SOURCES))
def augmented(request, tmp_path_factory):
    """(config, finalize's result, the source dataset root, the source sequence's name)."""
    seq = SOURCES[request.param]
    root = request.getfixturevalue("bench_data" if request.param == "synthetic"
                                   else "imported_sample")
    root = root if request.param == "synthetic" else root["root"]
    if not (root / "sequences" / f"{seq}.npz").is_file():
        from tests.conftest import need

        need("data", f"{seq} is not in the FORCE sample here")
    out = tmp_path_factory.mktemp("aug") / "out"
    cfg = AugmentConfig(input=root, out=out, variants=3, seed=0, only=[seq], per_category=1,
                        categories=["table", "bag", "shelf", "chair", "basket"],
                        run=RunOptions(progress=False))
    report = run_stage(AugmentStage(), cfg)
    assert not report.failed, report.failed
    return cfg, finalize(cfg), root, seq


def _hand_gaps(seq, mesh_path):
    from core.mesh import ObjectMesh
    from core.rotations import axis_angle_to_matrix
    from processing.sequence import body_model_for

    model = body_model_for(seq)
    mesh = ObjectMesh.load(mesh_path)
    out = model.forward(np.asarray(seq["poses"], np.float64), np.asarray(seq["betas"]),
                        np.asarray(seq["trans"], np.float64))
    ids = model.hand_vertex_ids(160)
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64))
    gaps = np.zeros((seq.frames, 2))
    for h, side in enumerate(("left", "right")):
        local = np.einsum("tji,tnj->tni", rot, out.vertices[:, ids[side]] - seq["obj_trans"][:,
                          None])
        gaps[:, h] = mesh.closest(local)[0].min(axis=1)
    return gaps, out


def test_augmented_hands_meet_the_new_surface_and_legs_stay(augmented):
    from schemas.processed import ProcessedSequence

    cfg, res, root, seq = augmented
    src = ProcessedSequence.load(root / "sequences" / f"{seq}.npz")
    assert len(res["variants"]) == 3
    for v in res["variants"]:
        aug = ProcessedSequence.load(cfg.out / "sequences" / f"{v['variant_id']}.npz")
        gaps, _ = _hand_gaps(aug, cfg.out / "objects" / f"{v['variant_id']}.ply")
        contact = np.asarray(src["contacts"], bool)
        for h in (0, 1):
            assert gaps[contact[:, h], h].max() < 0.01, (v["variant_id"], h)  # within 1 cm
        moved = np.abs(aug["joints"][:, LEGS_AND_PELVIS] - src["joints"][:, LEGS_AND_PELVIS])
        assert moved.max() < 0.001  # less than 1 mm
        assert np.array_equal(aug["trans"], src["trans"])
        assert np.array_equal(aug["poses"][:, :3], src["poses"][:, :3])  # global orientation
        for key in ("resistance", "human_force", "obj_trans", "obj_rot", "actions"):
            assert np.array_equal(aug[key], src[key]), key
        assert str(aug["obj_id"]) == v["variant_id"]
        assert json.loads(str(aug["provenance"]))["augmentation"]["shape_id"] == v["shape_id"]


def test_penetration_does_not_grow(augmented):
    from benchmark.collision import CollisionTester
    from benchmark.data import Dataset
    from schemas.processed import ProcessedSequence

    cfg, res, root, seq = augmented
    src_ds, aug_ds = Dataset(root), Dataset(cfg.out)
    src = ProcessedSequence.load(root / "sequences" / f"{seq}.npz")
    model = src_ds.body_model(str(src["body_model"]), str(src["gender"]))

    def pen(ds, seq, obj):
        from core.rotations import axis_angle_to_matrix

        return CollisionTester(model, ds.distance_field(obj), 0.02).run(
            np.asarray(seq["poses"], np.float64), np.asarray(seq["betas"], np.float64),
            np.asarray(seq["trans"], np.float64),
            axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64)),
            np.asarray(seq["obj_trans"], np.float64))

    base = pen(src_ds, src, str(src["obj_id"]))
    for v in res["variants"]:
        aug = ProcessedSequence.load(cfg.out / "sequences" / f"{v['variant_id']}.npz")
        p = pen(aug_ds, aug, v["variant_id"])
        assert p.mean_depth_cm <= base.mean_depth_cm + 0.05, (v["variant_id"], p, base)
        assert p.non_collision_pct >= base.non_collision_pct - 0.5, (v["variant_id"], p, base)


def test_replaying_the_records_reproduces_every_variant(augmented, tmp_path):
    cfg, res, _, _ = augmented
    again = AugmentConfig(input=cfg.input, out=tmp_path / "replay", replay=cfg.out /
                          "augmentation.json", include_source=False,
                          per_category=1, categories=cfg.categories, run=RunOptions(progress=False))
    assert not run_stage(AugmentStage(), again).failed
    for v in res["variants"]:
        a = np.load(cfg.out / "sequences" / f"{v['variant_id']}.npz")
        b = np.load(again.out / "sequences" / f"{v['variant_id']}.npz")
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k


def test_augmented_dataset_validates_and_exports(augmented, tmp_path):
    from processing.export_stage import ExportConfig, ExportStage
    from schemas import validate_path

    cfg, res, _, _ = augmented
    for v in res["variants"]:
        assert validate_path(cfg.out / "sequences" / f"{v['variant_id']}.npz")[1] == []
    assert validate_path(cfg.out / "manifest.json", verify_files=True)[1] == []
    first = cfg.out / "sequences" / f"{res['variants'][0]['variant_id']}.npz"
    for fmt in ("amass", "usd"):
        rep = run_stage(ExportStage(), ExportConfig(format=fmt, data=first, out=tmp_path / fmt,
                                                    run=RunOptions(progress=False)))
        assert not rep.failed and all(p.is_file() for p in rep.outputs)
    table = json.loads((cfg.out / "objects" / "objects.json").read_text())
    row = next(o for o in table["objects"] if o["name"] == res["variants"][0]["variant_id"])
    assert row["action"] == "carry" and row["augmented_from"] == "suitcase"


def test_bad_requests_are_refused(augmented, tmp_path):
    cfg, res, _, _ = augmented
    with pytest.raises(ConfigError, match="must differ"):
        AugmentStage().plan(AugmentConfig(input=cfg.input, out=cfg.input,
                                          run=RunOptions(progress=False)))
    with pytest.raises(ConfigError, match="categories"):
        AugmentStage().plan(AugmentConfig(input=cfg.input, out=tmp_path / "x",
                                          categories=["spaceship"], run=RunOptions(progress=False)))
    rec = dict(res["variants"][0], source_sha256="0" * 64)
    bad = tmp_path / "rec.json"
    bad.write_text(json.dumps(rec))
    replay = AugmentConfig(input=cfg.input, out=tmp_path / "r", replay=bad,
                           per_category=1, categories=cfg.categories,
                           run=RunOptions(progress=False))
    stage = AugmentStage()
    item = stage.plan(replay)[0]
    with pytest.raises(SchemaError, match="source_sha256"):
        stage.process(item, replay)
    shutil.rmtree(tmp_path / "r", ignore_errors=True)


def test_a_non_manifold_fan_is_repaired_or_refused():
    from augmentation.cleaning import MeshRejected, clean

    # three triangles on one edge (0-1), plus a closed tetrahedron elsewhere
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1],
                  [3, 0, 0], [4, 0, 0], [3, 1, 0], [3, 0, 1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [5, 7, 6], [5, 6, 8], [5, 8, 7], [6, 7, 8]])
    try:
        c = clean(v, f)
    except MeshRejected as exc:
        assert "non-manifold" in str(exc) or "no faces" in str(exc)
        return
    edges = np.sort(trimesh.Trimesh(c.vertices, c.faces, process=False).edges, axis=1)
    assert np.unique(edges, axis=0, return_counts=True)[1].max() <= 2
