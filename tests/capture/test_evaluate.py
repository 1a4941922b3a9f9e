"""The per-take, per-action and worst-take breakdown of evaluate-capture."""

from capture.evaluate import breakdown, take_action


def test_breakdown_takes_the_worst_take_of_each_action():
    takes = [{"take_id": "a", "scenario": {"action": "carry", "hands": "both"}},
             {"take_id": "b", "scenario": {"action": "carry", "hands": "right"}},
             {"take_id": "c", "scenario": {"action": "push"}},
             {"take_id": "d", "motion": "force:0630_1-1 (pull)"},
             {"take_id": "e", "scenario": {"action": "push"}}]
    assert [take_action(t) for t in takes] == ["carry (both hands)", "carry (one hand)",
                                               "push", "pull", "push"]
    res = {"bodies": {"a": {"fused_mpjpe_cm": 1.0, "contact_f1": 0.99},
                      "c": {"fused_mpjpe_cm": 2.5, "contact_f1": 0.91},
                      "e": {"fused_mpjpe_cm": 1.5, "contact_f1": 0.97}},
           "objects": {"a": {"translation_cm_mean": 0.3}, "d": {"translation_cm_mean": 0.9}}}
    out = breakdown(res, takes)
    assert out["per_action"]["push"] == {"takes": 2, "body_mpjpe_cm": 2.5, "contact_f1": 0.91}
    assert out["per_action"]["pull"] == {"takes": 1, "object_translation_error_cm": 0.9}
    assert "carry (one hand)" not in out["per_action"]          # nothing evaluated there
    assert out["worst_take"]["contact_f1"] == {"take": "c", "action": "push", "value": 0.91}
    assert out["worst_take"]["object_translation_error_cm"]["take"] == "d"
    assert out["per_take"]["b"] == {"action": "carry (one hand)"}


def _mesh_file(tmp_path, name, parts):
    import trimesh

    m = trimesh.util.concatenate([trimesh.creation.box(size).apply_translation(at)
                                  for size, at in parts])
    m.apply_translation(-m.bounds.mean(axis=0))
    path = tmp_path / f"{name}.ply"
    m.export(path)
    return path


def test_near_symmetries_of_a_box_a_case_and_an_l_shape(tmp_path):
    """A plain box: every half turn is exact. A case with a 5 x 3 x 2 cm handle at one
    end: the half turns that move the handle are near-symmetries (the rest of the
    surface lands on itself after a shift), found with that shift. An L: none."""
    import numpy as np

    from capture.evaluate import NEAR_SYMMETRY_RMS_M, object_symmetries

    box = object_symmetries(_mesh_file(tmp_path, "box", [((0.6, 0.4, 0.2), (0, 0, 0))]))
    assert all(s["exact"] for s in box) and len(box) == 4  # identity and three half turns
    case = object_symmetries(_mesh_file(tmp_path, "case", [
        ((0.6, 0.4, 0.2), (0, 0, 0)), ((0.03, 0.05, 0.02), (0.315, 0.0, 0.0))]))
    assert case[0]["exact"] and np.allclose(case[0]["transform"], np.eye(4))
    about_y = [s for s in case if s["turn"] == "180 deg about the y axis"]
    assert about_y and not about_y[0]["exact"] and about_y[0]["rms_m"] < NEAR_SYMMETRY_RMS_M
    # the body (60 cm of the 63 cm case) lines up again: a shift of about 3 cm along x
    assert abs(abs(about_y[0]["transform"][0, 3]) - 0.03) < 0.01
    ell = object_symmetries(_mesh_file(tmp_path, "ell", [
        ((0.4, 0.1, 0.1), (0, 0, 0)), ((0.1, 0.3, 0.1), (-0.15, 0.2, 0)),
        ((0.1, 0.1, 0.2), (0.15, 0, 0.15))]))
    assert len(ell) == 1


def test_object_errors_modulo_a_near_symmetry_and_strict():
    """A pose turned end over end by the case's near-symmetry scores (near) zero error,
    and the strict figure shows the 180 degrees."""
    import numpy as np

    from capture.evaluate import _pose_errors

    sym = {"transform": np.eye(4), "exact": True}
    flip = np.diag([-1.0, 1.0, -1.0, 1.0])
    flip[0, 3] = 0.03
    near = {"transform": flip, "exact": False}
    truth = np.eye(4)[None].repeat(2, axis=0)
    truth[:, :3, 3] = (1.0, 0.5, 2.0)
    poses = truth @ flip
    t, r = _pose_errors(poses, truth, [sym, near])
    assert np.allclose(t, 0) and np.allclose(r, 0, atol=1e-6)
    t, r = _pose_errors(poses, truth, [sym])
    assert np.allclose(r, 180) and np.allclose(t, 3.0)
