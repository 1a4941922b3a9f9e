"""The stage runner: skipping up-to-date work, reruns, failures, resume after a kill."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from core.config import RunOptions
from core.errors import StageError
from core.runner import run_stage
from core.stage import STAMP_DIR
from tests.conftest import REPO
from tests.forcekit.counting_stage import CountingConfig, CountingStage, executions


@pytest.fixture
def cfg(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for i in range(5):
        (src / f"take{i}.txt").write_text(f"take {i}")
    return CountingConfig(src=src, out=tmp_path / "work" / "out")


def test_runs_then_skips_up_to_date_work(cfg):
    first = run_stage(CountingStage(), cfg)
    assert sorted(first.ran) == [f"take{i}" for i in range(5)] and not first.skipped
    assert (cfg.out / "take3.out").read_text() == "TAKE 3"
    second = run_stage(CountingStage(), cfg)
    assert second.ran == [] and len(second.skipped) == 5
    assert len(executions(cfg)) == 5
    stamp = cfg.out / STAMP_DIR / "counting" / "take0.json"
    import json

    rec = json.loads(stamp.read_text())
    assert rec["stage_version"] == "1" and rec["code_version"].startswith("forcekit")
    assert list(rec["inputs"]) == [str(cfg.src / "take0.txt")]
    assert len(rec["outputs"][str(cfg.out / "take0.out")]["sha256"]) == 64


def test_reruns_what_changed(cfg):
    run_stage(CountingStage(), cfg)
    (cfg.src / "take1.txt").write_text("changed")          # input changed
    (cfg.out / "take2.out").write_text("tampered")         # output changed
    (cfg.out / "take3.out").unlink()                       # output gone
    report = run_stage(CountingStage(), cfg)
    assert sorted(report.ran) == ["take1", "take2", "take3"]
    assert (cfg.out / "take1.out").read_text() == "CHANGED"
    cfg.sleep = 0.01  # does not affect outputs: nothing reruns
    assert run_stage(CountingStage(), cfg).ran == []
    cfg.suffix = "!"  # affects outputs: everything reruns
    assert len(run_stage(CountingStage(), cfg).ran) == 5
    assert len(run_stage(CountingStage(), cfg, run=RunOptions(progress=False, rerun=True)).ran) == 5


def test_the_same_folders_named_relatively_or_absolutely_are_one_config(cfg, monkeypatch):
    import json

    from core.config import to_dict
    from core.hashing import sha256_json

    run_stage(CountingStage(), cfg)  # absolute paths
    monkeypatch.chdir(cfg.src.parent)
    rel = CountingConfig(src=Path("src"), out=Path("work/out"))
    again = run_stage(CountingStage(), rel)
    assert again.ran == [] and len(again.skipped) == 5
    # a stamp written before paths were made absolute (relative keys, the hash of the
    # paths as given) is still current
    stamp = cfg.out / STAMP_DIR / "counting" / "take0.json"
    rec = json.loads(stamp.read_text())
    rec["config_hash"] = sha256_json(to_dict(rel, only_output_fields=True))
    rec["inputs"] = {"src/take0.txt": rec["inputs"][str(cfg.src / "take0.txt")]}
    rec["outputs"] = {"work/out/take0.out": rec["outputs"][str(cfg.out / "take0.out")]}
    stamp.write_text(json.dumps(rec))
    assert run_stage(CountingStage(), rel).ran == []
    # another folder is another config
    other = CountingConfig(src=Path("src"), out=Path("work/other"))
    assert len(run_stage(CountingStage(), other).ran) == 5


def test_a_failing_item_does_not_stop_the_others(cfg):
    cfg.fail = "take2"
    with pytest.raises(StageError, match="take2: ValueError: cannot process take2") as info:
        run_stage(CountingStage(), cfg)
    assert len(info.value.report.ran) == 4
    assert not (cfg.out / "take2.out").exists()
    cfg.fail = ""
    assert run_stage(CountingStage(), cfg).ran == ["take2"]


def test_process_pool_gives_the_same_outputs(cfg, tmp_path):
    report = run_stage(CountingStage(), cfg, run=RunOptions(workers=2, progress=False))
    assert len(report.ran) == 5
    pids = {line.split()[1] for line in (cfg.out.parent / "executions.log").read_text()
            .splitlines()}
    assert str(os.getpid()) not in pids
    assert (cfg.out / "take4.out").read_text() == "TAKE 4"


def test_stages_given_one_pool_run_on_its_processes_and_a_broken_one_is_replaced(cfg):
    """process_pool: two stages run with the same pool execute in the same (at most two)
    processes, not this one, and the pool stays usable after them; a shared pool whose
    process died is replaced by a pool of the stage's own, and the stage still runs."""
    from dataclasses import replace

    from core.runner import process_pool

    run = RunOptions(workers=2, progress=False)
    second = replace(cfg, out=cfg.out.parent / "out2")
    with process_pool(2) as pool:
        a = run_stage(CountingStage(), cfg, run=run, pool=pool)
        b = run_stage(CountingStage(), second, run=run, pool=pool)
        assert len(a.ran) == len(b.ran) == 5
        pids = {line.split()[1] for line in (cfg.out.parent / "executions.log").read_text()
                .splitlines()}
        assert 1 <= len(pids) <= 2 and str(os.getpid()) not in pids
        assert pool.submit(os.getpid).result() in {int(p) for p in pids}
        os.kill(pool.submit(os.getpid).result(), signal.SIGKILL)  # the pool breaks
        time.sleep(0.5)
        c = run_stage(CountingStage(), replace(cfg, out=cfg.out.parent / "out3"), run=run,
                      pool=pool)
    assert len(c.ran) == 5 and (cfg.out.parent / "out3" / "take4.out").read_text() == "TAKE 4"


def test_pool_workers_share_the_cpus_and_zero_means_one_per_cpu(cfg, monkeypatch):
    """Each of N pool workers gets cpu_count // N BLAS threads (not one per CPU each,
    which spin against each other); ``workers=0`` is one worker per CPU; a negative
    count is refused."""
    import numpy  # noqa: F401  (OpenBLAS loaded, so that its threads can be counted)

    from core.errors import ConfigError

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    run_stage(CountingStage(), cfg, run=RunOptions(workers=0, progress=False))
    lines = [line.split() for line in (cfg.out.parent / "executions.log").read_text()
             .splitlines()]
    assert len(lines) == 5 and 1 <= len({pid for _, pid, _ in lines}) <= 2
    assert all(pid != str(os.getpid()) for _, pid, _ in lines)  # a pool, not in-process
    assert {blas for _, _, blas in lines} == {"1"}
    with pytest.raises(ConfigError, match="workers -1"):
        run_stage(CountingStage(), cfg, run=RunOptions(workers=-1, progress=False))


def test_resumes_after_a_kill(cfg):
    """Kill a slow run after two items finished; the rerun does only the rest."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "tests.forcekit.counting_stage",
                             str(cfg.src), str(cfg.out), "0.4"], cwd=REPO, env=env)
    stamps = cfg.out / STAMP_DIR / "counting"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(stamps.glob("*.json"))) < 2:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.stem for p in stamps.glob("*.json"))
    assert 2 <= len(done) < 5
    # no partial output under a real name: every .out present is complete
    for out in cfg.out.glob("*.out"):
        assert out.read_text() == (cfg.src / f"{out.stem}.txt").read_text().upper()
    before = executions(cfg)
    report = run_stage(CountingStage(), cfg)
    assert sorted(report.skipped) == done
    assert sorted(report.ran) == sorted(set(f"take{i}" for i in range(5)) - set(done))
    assert len(executions(cfg)) == len(before) + len(report.ran)


def test_missing_inputs_fail_clearly(cfg):
    class Missing(CountingStage):
        def plan(self, config):
            items = super().plan(config)
            items[0].inputs.append(Path(config.src) / "gone.txt")
            return items

    with pytest.raises(StageError, match=r"missing input\(s\).*gone.txt"):
        run_stage(Missing(), cfg)
