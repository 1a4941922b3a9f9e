"""The FORCE release sample, imported: every 'done when' of the import issue
that needs real data (skipped without the sample)."""

import json
import tarfile

import numpy as np
import pytest

import schemas
from core.errors import ConfigError
from processing import dataset
from processing.kinematics import butterworth_derivatives, horizontal
from processing.sequence import load_sequence


def _seqs(root):
    return {p.stem: load_sequence(p) for p in dataset.sequence_paths(root)}


def test_all_sample_sequences_import_and_validate(imported_sample, force_sample):
    root = imported_sample["root"]
    names = sorted(p.stem for p in (force_sample / "force_npz").glob("*.npz"))
    assert [p.stem for p in dataset.sequence_paths(root)] == names
    for p in dataset.sequence_paths(root):
        assert schemas.validate_path(p) == ("processed", [])
    report = json.loads((root / "reports" / "import.json").read_text())
    assert report["imported"] == 24 and report["failed"] == {}
    assert len(report["annotated_without_npz"]) == 539 - 24
    assert "0630_1-1" in report["annotated_without_npz"]
    for name, row in report["sequences"].items():
        assert row["frames"] > 0 and 0 <= row["contact_fraction"] <= 1, name
    assert schemas.validate_path(root / "manifest.json", verify_files=True)[1] == []
    assert (root / "objects" / "suitcase.ply").is_file()
    assert (root / "objects" / "objects.json").is_file()


def test_feet_rest_on_the_floor(imported_sample):
    """Median lowest skin point within 2 cm of y = 0 on standing frames."""
    for name, seq in _seqs(imported_sample["root"]).items():
        _, vel, _ = butterworth_derivatives(seq["joints"][:, 0], seq.fps, 3.0)
        standing = np.linalg.norm(horizontal(vel), axis=1) < 0.1
        lowest = seq["extra/lowest_skin_height"][standing]
        assert abs(np.median(lowest)) < 0.02, (name, np.median(lowest))
        assert np.allclose(seq["world_from_source"][:3, :3], np.eye(3))  # the release is y up


def test_contacts_follow_the_carried_object(imported_sample):
    """On while a carried object moves with the hand; off while walking alone."""
    checked = 0
    for name, seq in _seqs(imported_sample["root"]).items():
        if str(seq["outcome"]) == "failed":
            continue
        obj = seq["obj_trans"].astype(np.float64)
        _, ov, _ = butterworth_derivatives(obj, seq.fps, 3.0)
        _, pv, _ = butterworth_derivatives(seq["joints"][:, 0], seq.fps, 3.0)
        hands = seq["joints"][:, 20:22].mean(axis=1)
        with_hand = (np.linalg.norm(ov, axis=1) > 0.3) & (
            np.linalg.norm(obj - hands, axis=1) < 0.5) & (obj[:, 1] > np.percentile(
                obj[:, 1], 5) + 0.1)
        if with_hand.sum() > 30:
            assert seq["contacts"][with_hand].any(axis=1).mean() > 0.9, name
            checked += 1
        alone = (np.linalg.norm(horizontal(pv), axis=1) > 0.5) & (
            np.linalg.norm(ov, axis=1) < 0.02) & (np.linalg.norm(obj - seq["joints"][:, 0],
                                                                 axis=1) > 1.5)
        assert not seq["contacts"][alone].any(), name
    assert checked >= 8


def test_peak_carry_force_grows_with_added_mass(imported_sample):
    suit = [(float(s["added_mass_kg"]), float(np.linalg.norm(s["human_force"], axis=1).max()))
            for s in _seqs(imported_sample["root"]).values()
            if str(s["obj_id"]) == "suitcase" and str(s["outcome"]) != "failed"]
    suit.sort()
    assert len(suit) >= 5
    peaks = [p for _, p in suit]
    assert all(b > a for a, b in zip(peaks, peaks[1:], strict=False)), suit
    for mass, peak in suit:  # at least the weight of object + added mass (3.5 kg own)
        assert peak >= (3.5 + mass) * 10.0 * 0.99


def test_failed_attempts_carry_the_class_maximum(imported_sample):
    report = json.loads((imported_sample["root"] / "reports" / "import.json").read_text())
    maxima = report["class_max_force_N"]
    table = {o["name"]: o["action"] for o in json.loads(
        (imported_sample["root"] / "objects" / "objects.json").read_text())["objects"]}
    failed = 0
    for name, seq in _seqs(imported_sample["root"]).items():
        f = np.linalg.norm(seq["human_force"], axis=1)
        if str(seq["outcome"]) == "failed":
            failed += 1
            peak = maxima[table[str(seq["obj_id"])]]
            assert f.max() == pytest.approx(peak, abs=0.01), name
            touching = seq["contacts"].any(axis=1)
            np.testing.assert_allclose(f[touching], f.max(), rtol=1e-5)
            assert (f[~touching] == 0).all()
        else:
            assert f.max() <= maxima[table[str(seq["obj_id"])]] + 0.01
    assert failed == 5


def test_usd_export_reads_back_the_same_joints(imported_sample, tmp_path):
    from processing.export_usd import export_usd, usd_joint_positions

    src = imported_sample["root"] / "sequences" / "0630_19-1.npz"
    out = export_usd(src, tmp_path / "seq.usda")
    seq = load_sequence(src)
    frames = [0, 123, 350, seq.frames - 1]
    joints = usd_joint_positions(out, frames)
    np.testing.assert_allclose(joints[:, :22], seq["joints"][frames], atol=1e-4)
    from pxr import Usd

    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == seq.fps
    root = stage.GetPrimAtPath("/Root")
    t = int(np.argmax(np.linalg.norm(seq["human_force"], axis=1)))
    f = root.GetAttribute("forcekit:humanForce").Get(t)
    np.testing.assert_allclose(list(f), seq["human_force"][t], rtol=1e-5)
    assert root.GetAttribute("forcekit:contactRight").Get(t) == bool(seq["contacts"][t, 1])
    assert root.GetAttribute("forcekit:resistance").Get(t) == pytest.approx(
        float(seq["resistance"][t]))
    xf = stage.GetPrimAtPath("/Root/Object")
    from pxr import UsdGeom

    m = np.array(UsdGeom.Xformable(xf).ComputeLocalToWorldTransform(t))
    np.testing.assert_allclose(m[3, :3], seq["obj_trans"][t], atol=1e-5)


def test_amass_export_keys_shapes_and_frame(imported_sample, tmp_path, standin):
    from processing.export_amass import Z_UP_FROM_Y_UP, export_amass

    src = imported_sample["root"] / "sequences" / "0630_7-3.npz"
    out = export_amass(src, tmp_path / "a.npz")
    seq = load_sequence(src)
    with np.load(out, allow_pickle=False) as z:
        assert sorted(z.files) == sorted(["poses", "trans", "betas", "gender",
                                          "mocap_framerate"])
        assert z["poses"].shape == (seq.frames, 156) and z["trans"].shape == (seq.frames, 3)
        assert z["betas"].shape == (16,) and z["mocap_framerate"].shape == ()
        assert float(z["mocap_framerate"]) == 60.0 and str(z["gender"]) == "neutral"
        posed = standin.forward(z["poses"][::50].astype(np.float64),
                                trans=z["trans"][::50].astype(np.float64))
    back = posed.joints[:, :22] @ Z_UP_FROM_Y_UP  # z up -> y up
    np.testing.assert_allclose(back, seq["joints"][::50], atol=1e-4)
    assert json.loads(out.with_suffix(".json").read_text())["up_axis"] == "+z"


def _parse_bvh(text):
    """A minimal BVH reader for the round trip: names, parents, offsets, channel values."""
    names, parents, offsets, stack = [], [], [], []
    lines = iter(text.splitlines())
    for line in lines:
        tok = line.split()
        if not tok:
            continue
        if tok[0] in ("ROOT", "JOINT"):
            names.append(tok[1])
            parents.append(stack[-1] if stack else -1)
        elif tok[0] == "End":
            names.append(None)
            parents.append(stack[-1])
        elif tok[0] == "{":
            stack.append(len(names) - 1)
        elif tok[0] == "}":
            stack.pop()
        elif tok[0] == "OFFSET":
            offsets.append([float(v) for v in tok[1:]])
        elif tok[0] == "MOTION":
            break
    next(lines)
    next(lines)
    motion = np.array([[float(v) for v in line.split()] for line in lines])
    return names, parents, np.array(offsets), motion


def test_bvh_export_round_trips(imported_sample, tmp_path, standin):
    from scipy.spatial.transform import Rotation

    from processing.export_bvh import export_bvh

    src = imported_sample["root"] / "sequences" / "0630_19-1.npz"
    seq = load_sequence(src)
    names, parents, offsets, motion = _parse_bvh(export_bvh(src, tmp_path / "s.bvh").read_text())
    joints = [i for i, n in enumerate(names) if n is not None]
    assert [names[i] for i in joints] == sorted(standin.joint_names, key=[
        names[i] for i in joints].index)
    assert motion.shape == (seq.frames, 3 + 3 * len(joints))
    for f in (0, 200, seq.frames - 1):
        world_r, world_p = {}, {}
        for k, j in enumerate(joints):
            r = Rotation.from_euler("ZXY", motion[f, 3 + 3 * k: 6 + 3 * k], degrees=True)
            p = parents[j]
            if p < 0:
                world_r[j], world_p[j] = r, motion[f, :3] / 100
            else:
                world_r[j] = world_r[p] * r
                world_p[j] = world_p[p] + world_r[p].apply(offsets[j] / 100)
        got = np.array([world_p[j] for j in joints])
        order = [standin.joint_names.index(names[j]) for j in joints]
        ref = np.zeros((52, 3))
        ref[order] = got
        np.testing.assert_allclose(ref[:22], seq["joints"][f], atol=1e-4)


def test_splits_are_stratified_deterministic_and_archived(imported_sample):
    from processing.splits import SplitsConfig, make_splits, sequence_strata

    root = imported_sample["root"]
    doc = json.loads((root / "splits.json").read_text())
    assert doc["seed"] == 0 and doc["stratified_by"] == ["obj_id", "outcome", "hand_mode",
                                                         "added_mass_kg"]
    all_names = sorted(doc["train"] + doc["val"] + doc["test"])
    assert all_names == [p.stem for p in dataset.sequence_paths(root)]
    assert len(doc["test"]) == round(24 * 30 / 398) and len(doc["val"]) == 2
    strata = sequence_strata(dataset.sequence_paths(root))
    again = make_splits(strata, 0, SplitsConfig.test_fraction, SplitsConfig.val_fraction)
    assert again == {k: doc[k] for k in ("train", "val", "test")}
    other = make_splits(strata, 1, SplitsConfig.test_fraction, SplitsConfig.val_fraction)
    assert other["test"] != doc["test"] or other["val"] != doc["val"]
    # by count (the paper's 30-sequence test split on the full release)
    counted = make_splits(strata, 0, 0.1, 0.1, test_count=6, val_count=4)
    assert (len(counted["test"]), len(counted["val"]), len(counted["train"])) == (6, 4, 14)
    assert len({s[0] for n, s in strata.items() if n in counted["test"]}) >= 3  # spread
    with pytest.raises(ConfigError, match="cannot hold 20 test and 4 val"):
        make_splits(strata, 0, 0.1, 0.1, test_count=20, val_count=4)
    with tarfile.open(root / "archives" / "test.tar.gz") as tar:
        members = tar.getnames()
    assert sorted(m for m in members if m.startswith("sequences/")) == [
        f"sequences/{n}.npz" for n in doc["test"]]
    assert "objects/objects.json" in members
    manifest = json.loads((root / "manifest.json").read_text())
    split_of = {e["path"]: e.get("split") for e in manifest["files"]}
    assert split_of[f"sequences/{doc['test'][0]}.npz"] == "test"
    assert schemas.validate_path(root / "manifest.json", verify_files=True)[1] == []


def test_rerun_skips_everything(imported_sample):
    from processing.import_force import import_force

    res = import_force(imported_sample["config"])
    assert res["analyse"].ran == [] and res["assemble"].ran == []
    assert len(res["assemble"].skipped) == 24


def test_plots_and_render(imported_sample, tmp_path, capsys):
    import av

    from processing.plots import com_table, plot_com_vs_resistance, plot_timeline
    from processing.render import RenderConfig, render_sequence

    root = imported_sample["root"]
    seq = load_sequence(root / "sequences" / "260923_10_1_1.npz")
    png = plot_timeline(seq, tmp_path / "t.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = com_table(dataset.sequence_paths(root))
    assert len(rows) == 24 and {r["action"] for r in rows} >= {"carry", "push", "pull"}
    assert plot_com_vs_resistance(rows, tmp_path / "c.png").stat().st_size > 10_000
    cfg = RenderConfig(sequence=seq.path, out=tmp_path / "r.mp4", width=96, height=72,
                       stride=60, sheet_frames=4)
    video, sheet = render_sequence(seq, cfg)
    with av.open(str(video)) as c:
        frames = sum(1 for _ in c.decode(video=0))
    assert frames == len(range(0, seq.frames, 60))
    # progress: off a terminal, plain lines (the last one when it ends), no escape codes
    err = capsys.readouterr().err
    assert f"render 260923_10_1_1: {frames + 4}/{frames + 4} frame (100 %)" in err
    assert "\r" not in err and "\x1b" not in err
    from PIL import Image

    with Image.open(sheet) as im:
        assert im.size == (4 * 96, 72)
        px = np.asarray(im.convert("RGB"), dtype=np.int32)
    assert (np.abs(px - px[0, 0]).sum(axis=2) > 60).mean() > 0.05  # something was drawn


def test_validate_recognises_every_export_and_the_dataset_folder(imported_sample, tmp_path):
    """``forcekit validate`` knows what the toolkit writes: an AMASS export is not a
    processed sequence with 20 missing keys, nor a dataset folder a raw session."""
    import schemas
    from processing.export_amass import export_amass
    from processing.export_bvh import export_bvh
    from processing.export_usd import export_usd

    src = imported_sample["root"] / "sequences" / "0630_19-1.npz"
    outs = {"amass": export_amass(src, tmp_path / "a.npz"),
            "bvh": export_bvh(src, tmp_path / "s.bvh"),
            "usd": export_usd(src, tmp_path / "s.usda")}
    for kind, path in outs.items():
        assert schemas.validate_path(path) == (kind, []), kind
    assert schemas.validate_path(imported_sample["root"]) == ("dataset", [])
    # broken ones name what is wrong
    lines = outs["bvh"].read_text().splitlines()
    (tmp_path / "cut.bvh").write_text("\n".join(lines[:-3]) + "\n")
    kind, errors = schemas.validate_path(tmp_path / "cut.bvh")
    assert kind == "bvh" and errors[0].key == "MOTION" and "frame lines" in errors[0].expected
    with np.load(outs["amass"]) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["poses"] = arrays["poses"][:, :60]
    np.savez(tmp_path / "bad.npz", **arrays)
    kind, errors = schemas.validate_path(tmp_path / "bad.npz")
    assert kind == "amass" and [e.key for e in errors] == ["poses"]
    kind, errors = schemas.validate_path(tmp_path / "nothing-here")
    assert kind == "unknown" and errors[0].actual == "no such file or folder"
    (tmp_path / "empty").mkdir()
    kind, errors = schemas.validate_path(tmp_path / "empty")
    assert "dataset folder (manifest.json)" in errors[0].expected


def test_a_resting_hand_labels_contacts_as_the_release_fingers_do(imported_sample):
    """Tracked bodies have no measured fingers (core/body/hand_pose.py). On the
    sample's pushed and pulled sequences (chairs, huge boxes: hands flat on large
    surfaces, where fingers matter most), the release's bodies posed with the resting
    hand give contacts closer to those of their real fingers than flat hands do
    (measured: pooled F1 0.92 flat, 0.98 resting)."""
    from core.body.hand_pose import relaxed_hand_pose, with_hands
    from core.body.loaders import load_body_model_by_id
    from core.mesh import ObjectMesh
    from core.rotations import axis_angle_to_matrix
    from processing.contacts import ContactConfig, hand_contacts

    root, cfg = imported_sample["root"], ContactConfig()
    counts = {"flat": [0, 0], "resting": [0, 0]}
    seen = 0
    for p in dataset.sequence_paths(root):
        with np.load(p) as z:
            if str(z["obj_id"]) not in ("chair", "huge_box"):
                continue
            s = {k: z[k] for k in ("poses", "betas", "trans", "obj_rot", "obj_trans",
                                    "contacts", "fps", "body_model", "obj_id")}
        seen += 1
        model = load_body_model_by_id(str(s["body_model"]))
        mesh = ObjectMesh.load(next((root / "objects").glob(f"{s['obj_id']}.*")))
        rot = axis_angle_to_matrix(s["obj_rot"].astype(np.float64))
        ids = model.hand_vertex_ids(cfg.hand_vertices)
        for name, hand in (("flat", np.zeros((30, 3))), ("resting", relaxed_hand_pose())):
            out = model.forward(with_hands(s["poses"][:, :66], hand), s["betas"], s["trans"])
            c, _, _ = hand_contacts({k: out.vertices[:, v] for k, v in ids.items()}, rot,
                                    s["obj_trans"].astype(np.float64), mesh, cfg,
                                    float(s["fps"]))
            counts[name][0] += int((c & s["contacts"]).sum())
            counts[name][1] += int((c ^ s["contacts"]).sum())
    assert seen >= 4
    f1 = {k: 2 * tp / (2 * tp + wrong) for k, (tp, wrong) in counts.items()}
    assert f1["resting"] >= 0.97 and f1["resting"] > f1["flat"] + 0.02, f1


def test_import_matches_the_reference_made_before_vectorisation(imported_sample):
    """The sample imported now, array by array, against a fingerprint of its import
    by the code before the import was vectorised (2fcecd1, one worker): every array
    within 1e-6 of its units (``tests/processing/import_fingerprint.py``), the
    integers, flags, strings and meshes exactly; the hand distances up to ``off_m``."""
    from pathlib import Path

    from tests.processing import import_fingerprint

    ref = import_fingerprint.load(Path(__file__).parent / "data"
                                  / "force_sample_import_fingerprint.npz")
    assert import_fingerprint.compare(
        ref, import_fingerprint.fingerprint(imported_sample["root"])) == []
