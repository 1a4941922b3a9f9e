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
