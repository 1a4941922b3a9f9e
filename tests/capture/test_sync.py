"""Kinect-Xsens sync on a simulated session of 3 takes over 10 minutes (issue 6:
offset error under 8 ms in every take, drift error under 10 ppm)."""

import json
import os
import re

import numpy as np
import pytest

from capture.evaluate import evaluate_capture
from capture.readers.mvnx import WORLD_FROM_MVN
from capture.sync import SyncConfig, run_sync
from core.errors import CaptureError, ConfigError
from tests.conftest import kill_when_writing


@pytest.fixture(scope="module")
def synced(calibrated_session):
    run_sync(SyncConfig(session=calibrated_session))
    return calibrated_session


def test_sync_meets_its_targets(synced):
    res = evaluate_capture(synced)
    assert res["sync_offset_error_ms"] < 8.0
    assert res["sync_drift_error_ppm"] < 10.0
    rep = json.loads((synced / "synced" / "sync.json").read_text())
    assert rep["drift_measured"] and not rep["weak_takes"]
    spans = [t["kinect_mid_s"] for t in rep["takes"]]
    assert max(spans) - min(spans) >= 600                      # 10 minutes of clock
    for t in rep["takes"]:
        assert t["method"] == "correlation" and t["correlation"] > 0.9
        assert t["windows"] and all(abs(w["residual_ms"]) < 20 for w in t["windows"])


def test_suit_streams_resampled_onto_camera_frames(synced):
    truth = json.loads((synced / "ground_truth" / "truth.json").read_text())
    for take in truth["takes"]:
        z = np.load(synced / "synced" / take["take_id"] / "suit_on_kinect.npz")
        with np.load(synced / take["ground_truth"]) as gt:
            t_us = gt["extra/device_time_us"]
            joints = gt["joints"]
        np.testing.assert_allclose(z["kinect_time_s"], t_us / 1e6)
        valid = z["valid"]
        assert valid.mean() > 0.6                  # the suit starts up to 1.5 s apart
        head = z["mvn/position"][:, list(z["segments"]).index("Head")] @ WORLD_FROM_MVN.T
        err = np.linalg.norm(head[valid] - joints[valid, 15], axis=1)
        assert np.median(err) < 0.02, take["take_id"]          # MVN drift only


def test_manual_event_and_errors(synced, tmp_path):
    truth = json.loads((synced / "ground_truth" / "truth.json").read_text())
    clock = truth["suit_clock"]
    take = truth["takes"][1]
    from capture.readers.mvnx import read_mvnx

    rec = read_mvnx(synced / "takes" / take["take_id"] / "xsens" / "take.mvnx")
    with np.load(synced / take["ground_truth"]) as gt:
        t_k = gt["extra/device_time_us"][60] / 1e6
    s_true = clock["epoch_ms"] / 1000 + clock["offset_s"] + (1 + 1e-6 * clock["drift_ppm"]) * t_k
    idx = int(rec.index[np.argmin(np.abs(rec.time_s - s_true))])
    res = run_sync(SyncConfig(session=synced, out=tmp_path / "ev",
                              events=[f"{take['take_id']}:60:{idx}"]))
    t = [x for x in res["summary"]["takes"] if x["take_id"] == take["take_id"]][0]
    assert t["method"] == "event"
    true_lag = s_true - t_k
    assert abs(t["lag_s"] - true_lag) < 0.009                  # within one suit frame
    with pytest.raises(ConfigError, match="TAKE:KINECT_FRAME:MVNX_INDEX"):
        run_sync(SyncConfig(session=synced, events=["take_000:x"]))

    # a take whose suit recording lies two minutes away on the suit's clock
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("calibrated", "background", "rig.json", "session.json"):
        os.symlink(synced / name, bad / name)
    for tk in truth["takes"]:
        src, dst = synced / "takes" / tk["take_id"], bad / "takes" / tk["take_id"]
        (dst / "xsens").mkdir(parents=True)
        os.symlink(src / "kinect", dst / "kinect")
        (dst / "take.json").write_text((src / "take.json").read_text())
        text = (src / "xsens" / "take.mvnx").read_text()
        if tk["take_id"] == "take_000":
            text = re.sub(r'ms="(\d+)"', lambda m: f'ms="{int(m.group(1)) + 120_000}"', text)
        (dst / "xsens" / "take.mvnx").write_text(text)
    with pytest.raises(CaptureError, match="no overlap") as err:
        run_sync(SyncConfig(session=bad, out=tmp_path / "bad_out"))
    assert "take_000" in str(err.value.file) and "take.mvnx" in str(err.value.file)
    assert not (tmp_path / "bad_out").exists()                 # nothing half-written


def test_sync_is_a_stage_that_skips_and_resumes(synced, tmp_path, monkeypatch):
    import capture.sync as sync

    again = run_sync(SyncConfig(session=synced))
    assert again["run"].skipped == ["session"] and not again["run"].ran
    stamp = json.loads((synced / "synced" / ".forcekit" / "sync" / "session.json").read_text())
    assert any(p.endswith("take.mvnx") for p in stamp["inputs"])
    assert any("/depth/" in p for p in stamp["inputs"])
    assert str(synced / "calibrated" / "rig.json") in stamp["inputs"]

    kill_when_writing(monkeypatch, sync, "sync.json")  # after every take's suit streams
    cfg = SyncConfig(session=synced, out=tmp_path / "s")
    with pytest.raises(KeyboardInterrupt):
        run_sync(cfg)
    assert not (tmp_path / "s" / "sync.json").exists()
    monkeypatch.undo()
    res = run_sync(cfg)
    assert res["run"].ran == ["session"]
    ref = json.loads((synced / "synced" / "sync.json").read_text())
    assert {**res["summary"], "seconds": 0} == {**ref, "seconds": 0}
    for t in ref["takes"]:
        with np.load(tmp_path / "s" / t["take_id"] / "suit_on_kinect.npz") as a, \
                np.load(synced / "synced" / t["take_id"] / "suit_on_kinect.npz") as b:
            assert set(a.files) == set(b.files)
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert run_sync(cfg)["run"].skipped == ["session"]
